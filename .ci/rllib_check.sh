#!/usr/bin/env bash
# CI step: the optional RLlib extra (pip install -e ".[rllib]") in its own virtual environment,
# which pins gymnasium 1.2.2 (the main environment keeps the newest gymnasium):
#   - the env test files under gymnasium 1.2.2,
#   - tests_rllib/: one RLlib PPO training iteration with 2 env runners (and a short SAC run)
#     through `fourws train --backend rllib`, reloaded with agents.load_policy and compared
#     with RLlib's own deterministic actions, and `fourws evaluate` on the reloaded policy.
# The environment is kept between runs on one machine (FOURWS_RLLIB_VENV; pip then only checks
# it); a new machine builds it (about 2 minutes here).
set -euo pipefail
cd "$(dirname "$0")/.."
t0=$SECONDS
source .ci/extra_venv.sh  # Ray and gymnasium 1.2.2, which shadows the newest
extra_venv "${FOURWS_RLLIB_VENV:-${TMPDIR:-/tmp}/fourws-rllib-venv}" "rllib,dev"
echo "rllib venv ready in $((SECONDS - t0)) s: $("$PY" -c 'import gymnasium, ray, torch
print(f"ray {ray.__version__}, gymnasium {gymnasium.__version__}, torch {torch.__version__}")')"
"$PY" -c 'import gymnasium; assert gymnasium.__version__ == "1.2.2", gymnasium.__version__'
export MPLBACKEND=Agg RAY_USAGE_STATS_ENABLED=0
"$PY" -m pytest -q -p no:cacheprovider tests/test_env.py tests/test_scenarios.py tests_rllib
echo "rllib check: $((SECONDS - t0)) s in all"
