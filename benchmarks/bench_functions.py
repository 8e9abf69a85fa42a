"""Nanoseconds per call of the single-car kernel's functions, for one checkout: the wheel
loop (``kernel._wheel_sums``, four Magic Formula tyres), one RK4 stage's right-hand side
(``kernel.rhs``), the right-hand side with the outputs (the final state's), and one env
control period (``kernel.step``: 10 RK4 steps of 5 ms and the outputs).

Run: ``python benchmarks/bench_functions.py [CHECKOUT] [--rounds 7]`` (CHECKOUT: this one by
default; another commit's checkout wants a numba cache of its own, ``NUMBA_CACHE_DIR``).
Each function is called in a compiled loop (no Python between calls), best of the rounds.
The kernel's arguments are constants of the loop: the figures are the functions' own
cost, not the env step's (``bench_env.py``). Works on the checkouts of commit 17db02d
(``rhs`` with integer stage indices and model 3) and later (``rhs`` on the Magic Formula
specialisation, model None).
"""

from __future__ import annotations

import argparse
import inspect
import json
import sys
import time
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkout", nargs="?", default=str(Path(__file__).resolve().parent.parent))
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args()
    sys.path.insert(0, str(Path(args.checkout).resolve()))
    import numba as nb
    import numpy as np

    import fourws_gym
    from fourws_gym import kernel as K
    from fourws_gym.params import VehicleParams

    P = K.pack_params(VehicleParams.reference())
    mf = hasattr(K, "MODEL_III_MF")  # the Magic Formula specialisation (model None)
    model, tyres = (None, None) if mf else (3, False)
    idx = 0.0 if "full" in inspect.signature(K.rhs.py_func).parameters and mf else 0
    stage, full = (0.0, 1.0) if mf else (False, True)

    @nb.njit(cache=False)
    def wheels(P, n):
        s = 0.0
        for i in range(n):
            r = K._wheel_sums(P, tyres, 0.1 + 1e-9 * i, 0.2, 20.0, 0.05, 0.01, 2.0, 300.0, 250.0,
                              1.0)  # fmt: skip
            s += r[0] + r[4]
        return s

    @nb.njit(cache=False)
    def rhs(P, n, x, W, out, flag):
        for _ in range(n):
            x[0] += 1e-12
            K.rhs(model, x, W, idx, 0.0, idx, 0.05, 0.01, 0.99, 0.05, 1.0, 0.01, 20.0, 1.0, P,
                  out, flag)  # fmt: skip

    @nb.njit(cache=False)
    def step(P, n, x, W, out):
        for _ in range(n):
            K.step(model, x, 0.05, 0.01, 20.0, 1.0, P, 0.005, 10, W, out)

    x = np.zeros(K.N_STATE)
    W, out = np.zeros((5, K.N_STATE)), np.zeros(K.N_OUT)
    cases = {
        "wheel loop": (lambda n: wheels(P, n), 20000),
        "rhs (stage)": (lambda n: rhs(P, n, x, W, out, stage), 20000),
        "rhs (outputs)": (lambda n: rhs(P, n, x, W, out, full), 20000),
        "step (10 RK4)": (lambda n: step(P, n, x, W, out), 2000),
    }
    best = dict.fromkeys(cases, float("inf"))
    for _ in range(args.rounds):
        for name, (fn, n) in cases.items():
            x[:] = 0.0
            x[0], x[2], x[3] = 0.1, 0.2, 0.01
            fn(1)
            t0 = time.perf_counter()
            fn(n)
            best[name] = min(best[name], (time.perf_counter() - t0) / n * 1e9)
    print(json.dumps({"package": fourws_gym.__file__, **{k: round(v, 1) for k, v in best.items()}}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
