# Sourced by the CI steps of the optional extras: extra_venv DIR EXTRAS builds (once: it is kept
# between runs on one machine) a virtual environment in DIR with the project installed with
# EXTRAS, and sets PY to its python. --system-site-packages: torch, numba, SB3 ... come from
# the main environment (installed by .ci/run just before); the extra adds its own packages,
# which shadow the main environment's where they differ.
extra_venv() {
    [ -x "$1/bin/python" ] || python3 -m venv --system-site-packages "$1"
    PY="$1/bin/python"
    "$PY" -m pip install -q -e ".[$2]"
}
