#!/usr/bin/env bash
# CI step: the optional SBX extra (pip install -e ".[sbx]", JAX on the CPU) in its own virtual
# environment: tests_sbx/ trains SAC for a few steps with `fourws train --backend sbx` and
# checks the shipped SB3 conversion against SBX's own actions and critics.
# The environment is kept between runs on one machine (FOURWS_SBX_VENV).
set -euo pipefail
cd "$(dirname "$0")/.."
t0=$SECONDS
VENV="${FOURWS_SBX_VENV:-${TMPDIR:-/tmp}/fourws-sbx-venv}"
# --system-site-packages: torch, numba, SB3 ... come from the main environment (installed by
# .ci/run just before); the extra adds sbx-rl and jax.
[ -x "$VENV/bin/python" ] || python3 -m venv --system-site-packages "$VENV"
PY="$VENV/bin/python"
"$PY" -m pip install -q -e ".[sbx,dev]"
"$PY" -c 'import sbx, jax; print(f"sbx venv ready: sbx {sbx.__version__}, jax {jax.__version__}")'
export MPLBACKEND=Agg
"$PY" -m pytest -q -p no:cacheprovider tests_sbx
echo "sbx check: $((SECONDS - t0)) s in all"
