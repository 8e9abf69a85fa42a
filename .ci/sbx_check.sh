#!/usr/bin/env bash
# CI step: the optional SBX extra (pip install -e ".[sbx]", JAX on the CPU) in its own virtual
# environment: tests_sbx/ trains SAC for a few steps with `fourws train --backend sbx` and
# checks the shipped SB3 conversion against SBX's own actions and critics.
# The environment is kept between runs on one machine (FOURWS_SBX_VENV).
set -euo pipefail
cd "$(dirname "$0")/.."
t0=$SECONDS
source .ci/extra_venv.sh  # sbx-rl and jax
extra_venv "${FOURWS_SBX_VENV:-${TMPDIR:-/tmp}/fourws-sbx-venv}" "sbx,dev"
"$PY" -c 'import sbx, jax; print(f"sbx venv ready: sbx {sbx.__version__}, jax {jax.__version__}")'
export MPLBACKEND=Agg
"$PY" -m pytest -q -p no:cacheprovider tests_sbx
echo "sbx check: $((SECONDS - t0)) s in all"
