"""Microseconds per env step (10 RK4 substeps of 5 ms) of the compiled Model III kernel.

Run: ``python benchmarks/bench_kernel.py [--tire magic|calspan|linear] [--n-newton 1]``.
Single vehicle: one ``kernel.step`` call per env step (dispatch included) and the same
loop inside compiled code (pure kernel cost). Batched: ``kernel.step_batch`` (car by car)
and ``kernel.step_block`` (the SIMD blocks, for Model III with Magic Formula tyres) at N
cars on one thread, reported per car-step, in alternating rounds.
"""

from __future__ import annotations

import argparse
import time

import numba as nb
import numpy as np

from fourws_gym import VehicleParams
from fourws_gym import kernel as K

H, N_SUB, U = 0.005, 10, 25.0


@nb.njit(cache=True)
def _blocks(ZZ, P, reps):
    for _ in range(reps):
        for b in range(ZZ.shape[0]):
            K.step_block(ZZ[b], P, H, N_SUB)


@nb.njit(cache=True)
def _loop(model, x, P, W, out, n):
    for i in range(n):
        df = 0.03 * np.sin(0.01 * i)
        K.step(model, x, df, 0.2 * df, U, 1.0, P, H, N_SUB, W, out)


def best_of(fn, repeats=5):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tire", default="magic", choices=["magic", "calspan", "linear"])
    ap.add_argument("--n-newton", type=int, default=1)
    ap.add_argument("--model", default="III", choices=["I", "II", "III"])
    args = ap.parse_args()
    nb.set_num_threads(1)
    P = K.pack_params(VehicleParams.reference(tire=args.tire), n_newton=args.n_newton)
    model = K.MODELS[args.model]
    W, out = np.zeros((5, K.N_STATE)), np.empty(K.N_OUT)
    x = np.zeros(K.N_STATE)
    steers = 0.03 * np.sin(0.01 * np.arange(20000))
    _loop(model, x, P, W, out, 10)
    K.step(model, x, 0.01, 0.0, U, 1.0, P, H, N_SUB, W, out)

    n = 20000

    def single_py():
        for df in steers:
            K.step(model, x, df, 0.2 * df, U, 1.0, P, H, N_SUB, W, out)

    t_py = best_of(single_py) / n * 1e6
    t_nb = best_of(lambda: _loop(model, x, P, W, out, n)) / n * 1e6
    print(f"Model {args.model}, tyre {args.tire}, n_newton {args.n_newton}, "
          f"{N_SUB} RK4 substeps of {H * 1e3:g} ms per env step")  # fmt: skip
    print(f"{'path':<34}{'us per env step':>18}")
    print(f"{'single, kernel only':<34}{t_nb:>18.2f}")
    print(f"{'single, from Python':<34}{t_py:>18.2f}")
    simd = K.batch_supported(model, P)
    for N in (1, 64, 1024):
        X = np.zeros((N, K.N_STATE))
        DF = np.full(N, 0.02)
        DR = np.zeros(N)
        Us = np.full(N, U)
        MU = np.ones(N)
        OUT = np.empty((N, K.N_OUT))
        ZZ = np.zeros((-(-N // K.BLOCK), K.BLOCK_LEN))
        for name, v in (("delta_f", 0.02), ("U", U), ("mu", 1.0)):
            ZZ[:, K.BLOCK_ROW[name] : K.BLOCK_ROW[name] + K.BLOCK] = v
        K.step_batch(model, X, DF, DR, Us, MU, P, H, N_SUB, W, OUT)
        if simd:
            _blocks(ZZ, P, 1)
        reps = max(1, 20000 // N)

        def batch(X=X, DF=DF, DR=DR, Us=Us, MU=MU, OUT=OUT, reps=reps):
            for _ in range(reps):
                K.step_batch(model, X, DF, DR, Us, MU, P, H, N_SUB, W, OUT)

        best = {"car": float("inf"), "simd": float("inf")}
        for _ in range(5):  # alternating rounds
            best["car"] = min(best["car"], best_of(batch, 1) / (reps * N) * 1e6)
            if simd:
                t = best_of(lambda ZZ=ZZ, reps=reps: _blocks(ZZ, P, reps), 1)
                best["simd"] = min(best["simd"], t / (reps * N) * 1e6)
        print(f"{'batched N=' + str(N) + ', per car-step':<34}{best['car']:>18.2f}")
        if simd:
            label = f"SIMD blocks N={N}"
            print(f"{label + ', per car-step':<34}{best['simd']:>18.2f}")


if __name__ == "__main__":
    main()
