"""Benchmark one candidate of the pass-speed tuning (agents/limit.py): the lockstep search of
a law's pass speed at both tuning mu (the grid of both mu in one batch, then the bisection
steps of both together) and J at two speeds, for each runner: the state-feedback law in the
vector env (``FeedbackPassRollout``) and constant gains car by car (``GainsRunner``).

Run: ``python benchmarks/bench_limit.py [--candidates 20] [--seed 0]``.

Per runner, two sets of candidates: the shipped limit-tuned law (every grid speed up to
its pass speed passes: the dearest kind of candidate, where a tuning ends up) and points
drawn uniformly in the law's search box (what a tuning's first complex holds; many fail
early). Printed: wall and CPU seconds per candidate (the CPU time of this thread: on a
shared machine, the time the search ran), runs per candidate, the 1-minute load average,
and the wall time of a full tuning at that rate (MAXFEV_PER_PARAM points per parameter
plus the four searches outside Box's budget: 2WS, phase 1's optimum twice, the result).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents import limit as L  # noqa: E402
from agents.state_feedback import BOUNDS, PARAMS  # noqa: E402
from agents.tuning import GAIN_BOUNDS, MAXFEV_PER_PARAM  # noqa: E402


def _time(runner, xs, at) -> tuple[float, float, float]:
    """Mean wall s, CPU s and runs per candidate of ``xs``."""
    n0 = runner.n_runs
    w0, c0 = time.perf_counter(), time.thread_time()
    for x in xs:
        L.law_pass_speeds(runner, x, at=at)
    n = len(xs)
    return ((time.perf_counter() - w0) / n, (time.thread_time() - c0) / n,
            (runner.n_runs - n0) / n)  # fmt: skip


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--candidates", type=int, default=20, help="candidates per set (> 0)")
    p.add_argument("--seed", type=int, default=0, help="seed of the drawn candidates")
    args = p.parse_args()
    if args.candidates < 1:
        p.error("--candidates must be > 0")
    rng = np.random.default_rng(args.seed)
    fb = json.loads(L.shipped_file("state-feedback-obstacle").read_text())["gains"]
    rear = json.loads(L.shipped_file("box-obstacle").read_text())["rear"]
    laws = {
        "state-feedback (vector env)": (L.FeedbackPassRollout(), [fb[k] for k in PARAMS],
                                        [BOUNDS[k] for k in PARAMS]),
        "constant gains (car by car)": (L.GainsRunner(lambda x, U: (x[0], x[1])),
                                        [rear["k1r"], rear["k2r"]],
                                        [GAIN_BOUNDS["k1r"], GAIN_BOUNDS["k2r"]]),
    }  # fmt: skip
    at = {1.0: 58.0, 0.5: 32.0}
    print(f"{os.cpu_count()} CPUs; per candidate: the lockstep search at mu "
          f"{', '.join(f'{m:g}' for m in L.TUNING_MUS)} ({len(L.TUNING_GRID_KMH)} grid "
          f"speeds, to {L.TUNING_TOL_KMH} km/h) and J at {at}")  # fmt: skip
    for name, (runner, shipped, bounds) in laws.items():
        L.law_pass_speeds(runner, np.zeros(len(bounds)), at=at)  # (compiles, makes the envs)
        lo, hi = np.array(bounds).T
        sets = {"shipped law": [np.array(shipped)] * args.candidates,
                "drawn in the box": list(lo + (hi - lo) * rng.random((args.candidates,
                                                                      len(bounds))))}  # fmt: skip
        full = MAXFEV_PER_PARAM * len(bounds) + 4
        for label, xs in sets.items():
            wall, cpu, runs = _time(runner, xs, at)
            print(f"{name:<28} {label:<17} {wall:.3f} s wall, {cpu:.3f} s CPU, {runs:.0f} runs"
                  f" per candidate (load {os.getloadavg()[0]:.1f}); {full} candidates: "
                  f"{full * wall / 60:.1f} min")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
