"""Every speed figure of the project in one run, each as a ratio to its reference measured in
the same run (the README's Speed table is this script's output).

Run: ``python benchmarks/bench_speed.py [--quick] [--no-compare] [--no-train]``.

In this order, on one thread unless stated (numba, torch and XLA):

1. **Cold start**: two fresh processes, the first with an empty numba cache
   (``NUMBA_CACHE_DIR`` a new folder), the second with the cache the first filled; seconds
   (wall and CPU) to the first ``env.step`` of ``FourWS-Curve-v0``
   (:mod:`bench_cold_start`), then the first step of the SIMD vector env and of its
   two-thread form. With the entries the install compiled ahead of time
   (:mod:`fourws_gym.compiled.aot`), and with numba alone (``FOURWS_AOT=0``). Ratios: cold / warm,
   and cold / the 20 s budget.
2. **The first ``fourws compare``** with an empty cache, then again with the cache it
   filled (wall seconds; ``--workers`` the CPU count), with the ahead-of-time entries and
   with numba alone. Ratios: cold / warm, cold / 60 s.
3. **env.step** of ``gym.make("FourWS-Curve-v0")`` beside ``CartPole-v1``, alternating rounds
   (:func:`bench_env.time_pair`). Ratio: FourWS / CartPole.
4. **The vector env** at N = 64, 256, 1024, 4096 cars, per car-step, in its forms (SIMD
   blocks on one thread and on two, car by car) beside Gymnasium's ``CartPoleVectorEnv`` at
   the same N, alternating rounds (:func:`bench_env.time_vec`). Ratios: SIMD / CartPole,
   car by car / SIMD, one thread / two. Then the serial part of the step at N = 1024 (CPU
   time outside the compiled step, and in the restarts of the cars that ended,
   :func:`bench_env.serial_part`) and the two-thread speed-up it bounds.
5. **The kernel alone** at N = 1024 (``kernel.step_block`` and ``kernel.step_batch``, no env
   code). Ratio: car by car / SIMD.
6. **Training**: PPO (``ppo.yml``'s settings: 16 envs, n_steps 256, batch 256, 10 epochs)
   on the native vector env beside the same PPO on 16 CartPole-v1 (SB3's DummyVecEnv, the
   usual way to train CartPole); SAC's shipped settings (``sac.yml`` on SBX where
   ``sbx-rl`` is installed) beside ``sac.yml`` on SB3 and SB3's defaults
   (:func:`bench_train.bench_sac`). Ratios: FourWS / CartPole steps per second; each SAC
   setting / ``sac.yml, sb3``.

``--quick`` shortens every part (fewer rounds; a smoke run, not figures to quote). The
machine's load average is printed before and after: on a shared machine the ratios are the
figures to read.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

COLD_BUDGET_S, COMPARE_BUDGET_S = 20.0, 60.0


def _load() -> str:
    return "load average {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


def _row(rows: list, what: str, measured: str, ratio: str) -> None:
    rows.append((what, measured, ratio))
    print(f"  {what}: {measured}  [{ratio}]", flush=True)


def cold_start(rows: list) -> None:
    import bench_cold_start

    from fourws_gym.compiled import aot

    print(" ", aot.status(), flush=True)
    with tempfile.TemporaryDirectory() as d, tempfile.TemporaryDirectory() as e:
        cold, warm = bench_cold_start.measure(d), bench_cold_start.measure(d)
        jit, jit_warm = bench_cold_start.measure(e, aot=False), bench_cold_start.measure(e, False)
    for label, c, w in (("", cold, warm), (", numba alone (FOURWS_AOT=0)", jit, jit_warm)):
        _row(rows, f"cold start: empty numba cache to the first `env.step`{label} (wall; CPU)",
             f"{c['first_step']:.1f} s; {c['first_step_cpu']:.1f} s "
             f"(warm: {w['first_step']:.2f} s)",
             f"{c['first_step'] / w['first_step']:.1f}x warm; "
             f"{c['first_step'] / COLD_BUDGET_S:.2f}x the {COLD_BUDGET_S:.0f} s "
             "budget")  # fmt: skip
    _row(rows, "numba alone: + first step of the SIMD vector env; of its 2-thread form (CPU)",
         f"{jit['simd_cpu']:.1f} s; {jit['threads_cpu']:.1f} s",
         f"{jit['simd_cpu'] / jit['first_step_cpu']:.2f}x; "
         f"{jit['threads_cpu'] / jit['first_step_cpu']:.2f}x the first step's")  # fmt: skip
    _row(rows, "with the ahead-of-time entries: + the 2-thread SIMD form's first step (CPU)",
         f"{cold['threads_cpu']:.1f} s",
         f"{cold['threads_cpu'] / jit['threads_cpu']:.2f}x numba alone's")  # fmt: skip


def first_compare(rows: list, quick: bool) -> None:
    what = "first `fourws compare`" + (" (--n-test 2 --no-figures)" if quick else "")
    for label, aot in (("", "1"), (", numba alone (FOURWS_AOT=0)", "0")):
        times = []
        with tempfile.TemporaryDirectory() as d:
            env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(d) / "cache"), MPLBACKEND="Agg",
                       FOURWS_AOT=aot)  # fmt: skip
            cmd = [sys.executable, "-m", "experiments.cli", "compare", "--out",
                   str(Path(d) / "r")]  # fmt: skip
            if quick:
                cmd += ["--n-test", "2", "--no-figures"]
            for _ in range(2):  # cold, then warm
                t0 = time.perf_counter()
                subprocess.run(cmd, env=env, cwd=HERE.parent, check=True, capture_output=True)
                times.append(time.perf_counter() - t0)
        cold, warm = times
        _row(rows, f"{what}, empty cache{label} (wall)", f"{cold:.0f} s (warm: {warm:.0f} s)",
             f"{cold / warm:.2f}x warm; {cold / COMPARE_BUDGET_S:.2f}x the "
             f"{COMPARE_BUDGET_S:.0f} s budget")  # fmt: skip


def single_env(rows: list, quick: bool) -> None:
    import bench_env
    import gymnasium as gym

    steps, rounds = (500, 4) if quick else (2000, 20)
    rng = np.random.default_rng(0)
    cart = gym.make("CartPole-v1")
    cart_actions = [int(a) for a in rng.integers(0, 2, steps)]
    four = gym.make("FourWS-Curve-v0")
    four_actions = list(rng.uniform(-1, 1, (steps, 2)).astype(np.float32))
    four.reset(seed=0)
    bench_env.run_steps(four, four_actions[:100])  # load the cache
    t_cart, t_four, median = bench_env.time_pair(cart, cart_actions, four, four_actions, rounds)
    _row(rows, "`env.step` of `gym.make(\"FourWS-Curve-v0\")` / CartPole-v1",
         f"{t_four:.2f} µs vs {t_cart:.2f} µs (best of {rounds} alternating rounds)",
         f"{median:.2f}x (median of the rounds' ratios; of the bests "
         f"{t_four / t_cart:.2f}x)")  # fmt: skip


def vector_env(rows: list, quick: bool) -> None:
    import bench_env

    sizes, rounds = ((64, 1024), 2) if quick else ((64, 256, 1024, 4096), 5)
    for n in sizes:
        b = bench_env.time_vec(n, rounds)
        simd, two, cars = b["SIMD, 1 thread"], b["SIMD, 2 threads"], b["car by car"]
        cart = b["CartPoleVectorEnv"]
        _row(rows, f"vector env, N = {n}, µs per car-step: SIMD on 1 thread; on 2; car by car; "
             "CartPoleVectorEnv", f"{simd:.2f}; {two:.2f}; {cars:.2f}; {cart:.3f}",
             f"SIMD {simd / cart:.1f}x CartPoleVectorEnv; car by car {cars / simd:.2f}x SIMD; "
             f"2 threads {simd / two:.2f}x faster")  # fmt: skip
    n = 1024
    steps = 60 if quick else 300
    s1, r1, k1, ends = bench_env.serial_part(n, steps)
    s2, r2, _, _ = bench_env.serial_part(n, steps, num_threads=2)
    _row(rows, f"vector env, N = {n}: the step's serial part (CPU time outside the compiled "
         "step; the restarts of the cars that ended, beside the other thread's blocks on 2 "
         "threads), µs per step: 1 thread; 2 threads", f"{s1:.0f} + {r1:.0f}; {s2:.0f} + "
         f"{r2:.0f} ({ends:.2f} cars restarted per step)", f"{s1 / (s1 + r1 + k1):.0%} of the "
         f"1-thread step; 2 threads at most {(s1 + r1 + k1) / (s1 + (r1 + k1) / 2):.2f}x "
         "(Amdahl)")  # fmt: skip


def kernel(rows: list, quick: bool) -> None:
    import bench_kernel as bk
    import numba as nb

    from fourws_gym import VehicleParams
    from fourws_gym import kernel as K

    n, reps = 1024, (2 if quick else 5)
    P = K.pack_params(VehicleParams.reference())
    W, X, OUT = np.zeros((5, K.N_STATE)), np.zeros((n, K.N_STATE)), np.empty((n, K.N_OUT))
    DF, DR, U, MU = np.full(n, 0.02), np.zeros(n), np.full(n, bk.U), np.ones(n)
    ZZ = np.zeros((n // K.BLOCK, K.BLOCK_LEN))
    for name, v in (("delta_f", 0.02), ("U", bk.U), ("mu", 1.0)):
        ZZ[:, K.BLOCK_ROW[name] : K.BLOCK_ROW[name] + K.BLOCK] = v
    nb.set_num_threads(1)
    K.step_batch(3, X, DF, DR, U, MU, P, bk.H, bk.N_SUB, W, OUT)
    bk._blocks(ZZ, P, 1)
    t_b, t_s = float("inf"), float("inf")
    for _ in range(reps):  # alternating
        t_b = min(t_b, bk.best_of(lambda: K.step_batch(3, X, DF, DR, U, MU, P, bk.H, bk.N_SUB,
                                                       W, OUT), 1))  # fmt: skip
        t_s = min(t_s, bk.best_of(lambda: bk._blocks(ZZ, P, 1), 1))
    t_b, t_s = t_b / n * 1e6, t_s / n * 1e6
    _row(rows, "kernel alone, N = 1024, µs per car-step: SIMD blocks; car by car",
         f"{t_s:.2f}; {t_b:.2f}", f"car by car {t_b / t_s:.2f}x SIMD")  # fmt: skip


def training(rows: list, quick: bool) -> None:
    import bench_train as bt
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    torch.set_num_threads(1)
    n, steps = 16, (4096 if quick else 16384)
    four, _ = bt.bench_ppo("native", n, steps)
    venv = DummyVecEnv([lambda: gym.make("CartPole-v1") for _ in range(n)])
    venv.seed(0)
    model = PPO("MlpPolicy", venv, n_steps=256, batch_size=256, n_epochs=10, seed=0,
                device="cpu")  # fmt: skip
    model.learn(n * 256)
    cart = bt.time_learn(model, steps)  # steps/s
    _row(rows, "PPO learn, 16 envs (n_steps 256, batch 256, 10 epochs): native FourWS / "
         "CartPole-v1 (DummyVecEnv)", f"{four:.0f} vs {cart:.0f} steps/s",
         f"{four / cart:.2f}x CartPole's rate")  # fmt: skip
    print("  SAC:", flush=True)
    sac = bt.bench_sac(2000 if quick else 8000, 1 if quick else 3)
    for name, (rate, ratio, share) in sac.items():
        _row(rows, f"SAC learn, {name} (native env)", f"{rate:.0f} steps/s, {share:.0%} of "
             "the time in the gradient updates", f"{ratio:.2f}x sac.yml on SB3")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a short smoke run")
    ap.add_argument("--no-compare", action="store_true", help="skip the first fourws compare")
    ap.add_argument("--no-train", action="store_true", help="skip PPO and SAC")
    args = ap.parse_args()
    import numba as nb

    nb.set_num_threads(1)  # (the two-thread forms set their own count)
    print(_load(), flush=True)
    rows: list = []
    cold_start(rows)
    if not args.no_compare:
        first_compare(rows, args.quick)
    single_env(rows, args.quick)
    vector_env(rows, args.quick)
    kernel(rows, args.quick)
    if not args.no_train:
        training(rows, args.quick)
    print(_load())
    print("\n| figure | measured | ratio |\n|---|---|---|")
    for what, measured, ratio in rows:
        print(f"| {what} | {measured} | {ratio} |")


if __name__ == "__main__":
    main()
