"""env.step of FourWS-Curve-v0 beside CartPole-v1 for several checkouts of the project, in
alternating processes on the same machine.

Run: ``python benchmarks/bench_versions.py CHECKOUT[=CACHE_DIR] ... [--rounds 5]
[--make '{"driver": "kinematic"}'] [--clock cpu]``, e.g.
``git worktree add /tmp/old 17db02d`` and then
``python benchmarks/bench_versions.py /tmp/old=/tmp/old_cache .`` (a checkout of another
commit wants a numba cache of its own: ``NUMBA_CACHE_DIR``; its first run compiles).

Each round runs one fresh process per checkout, in turn; each process imports that
checkout's ``fourws_gym`` and times ``gym.make("FourWS-Curve-v0")`` (random actions drawn
ahead) and ``gym.make("CartPole-v1")`` in alternating rounds of its own
(:func:`bench_env.time_pair`'s method). Printed per checkout: the best of its processes'
best µs per step, and the median of their FourWS / CartPole ratios (each ratio from one
process: the figure to read on a shared machine; ``--clock cpu`` times each round by the
timing thread's CPU time, without the time it waited for a core). ``FOURWS_AOT`` and the
other settings of the environment are passed on (``FOURWS_AOT=0``: numba's JIT where a
checkout has an ahead-of-time build).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

#: The child's code: one checkout's env.step beside CartPole-v1's, as JSON.
CHILD = """
import json, sys
sys.path.insert(0, sys.argv[1])
sys.path.insert(1, sys.argv[5])
import gymnasium as gym
import numpy as np
import fourws_gym
from timing import CLOCKS, run_steps

def run(env, actions):
    return run_steps(env, actions, CLOCKS[sys.argv[6]]) / len(actions)

steps, rounds, kwargs = int(sys.argv[2]), int(sys.argv[3]), json.loads(sys.argv[4])
rng = np.random.default_rng(0)
cart, four = gym.make("CartPole-v1"), gym.make("FourWS-Curve-v0", **kwargs)
cart_actions = [int(a) for a in rng.integers(0, 2, steps)]
four_actions = list(rng.uniform(-1, 1, (steps, 2)).astype(np.float32))
cart.reset(seed=0)
four.reset(seed=0)
run(four, four_actions[:200])  # compile / load the cache
best_c = best_f = float("inf")
ratios = []
for _ in range(rounds):
    tc, tf = run(cart, cart_actions), run(four, four_actions)
    best_c, best_f = min(best_c, tc), min(best_f, tf)
    ratios.append(tf / tc)
print(json.dumps({"package": fourws_gym.__file__, "cart": best_c * 1e6, "four": best_f * 1e6,
                  "ratio": float(np.median(ratios))}))
"""


def measure(checkout: Path, cache: str | None, steps: int, rounds: int, kwargs: str,
            clock: str = "wall") -> dict:  # fmt: skip
    """One process's figures for ``checkout`` (numba's cache in ``cache`` where given;
    ``kwargs`` the JSON of ``gym.make``'s keyword arguments; ``clock`` a key of
    ``timing.CLOCKS``)."""
    env = dict(os.environ)
    if cache:
        env["NUMBA_CACHE_DIR"] = cache
    out = subprocess.run(
        [sys.executable, "-c", CHILD, str(checkout), str(steps), str(rounds), kwargs,
         str(Path(__file__).resolve().parent), clock],
        capture_output=True, text=True, env=env, cwd=checkout, check=True,
    )  # fmt: skip
    result = json.loads(out.stdout.strip().splitlines()[-1])
    expected = (checkout / "fourws_gym" / "__init__.py").resolve()
    if Path(result["package"]).resolve() != expected:
        raise RuntimeError(f"{checkout}: imported {result['package']}, not {expected}")
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkouts", nargs="+", help="CHECKOUT or CHECKOUT=NUMBA_CACHE_DIR")
    ap.add_argument("--rounds", type=int, default=5, help="processes per checkout")
    ap.add_argument("--steps", type=int, default=2000, help="steps per round of a process")
    ap.add_argument("--inner", type=int, default=7, help="alternating rounds in a process")
    ap.add_argument("--make", default="{}", help='gym.make\'s keyword arguments, JSON: '
                    '\'{"driver": "kinematic"}\'')  # fmt: skip
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="time rounds by wall time or by the thread's CPU time")  # fmt: skip
    args = ap.parse_args()
    specs = []
    for spec in args.checkouts:
        path, _, cache = spec.partition("=")
        specs.append((Path(path).resolve(), cache or None))
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_env import cpu_model

    print(f"CPU: {cpu_model()}; FOURWS_AOT={os.environ.get('FOURWS_AOT', '1')}; "
          f"FourWS-Curve-v0 with {json.loads(args.make)}; {args.clock} clock")  # fmt: skip
    runs: dict = {spec: [] for spec in specs}
    for _ in range(args.rounds):
        for spec in specs:
            runs[spec].append(measure(*spec, args.steps, args.inner, args.make, args.clock))
    print(f"{'checkout':<40}{'FourWS us':>10}{'CartPole us':>12}{'ratio':>8}")
    for (path, _), rs in runs.items():
        four = min(r["four"] for r in rs)
        cart = min(r["cart"] for r in rs)
        ratio = float(np.median([r["ratio"] for r in rs]))
        print(f"{str(path):<40}{four:>10.2f}{cart:>12.2f}{ratio:>8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
