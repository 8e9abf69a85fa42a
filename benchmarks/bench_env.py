"""env.step of FourWS-Curve-v0 beside CartPole-v1, and the native vector env per car-step
beside Gymnasium's CartPoleVectorEnv.

Run: ``python benchmarks/bench_env.py [--skip-single] [--sizes 64 256 1024 4096]``. The
single envs come from ``gym.make`` (with its wrappers) and are timed in the same process,
in alternating rounds, with pre-generated actions (``Box.sample`` alone costs ~19 us).

The vector env (``FourWS-CurveRandom-v0``, resets included) is timed per car-step at each
N in four forms, in alternating rounds of the same process: the SIMD blocks on one thread
and on two, the car-by-car step (``simd=False``) and ``CartPoleVectorEnv`` at the same N;
each form's best round, and the ratios of the bests. Then the serial part of the SIMD
form's step at each N (:func:`serial_part`): the CPU time of the calling thread outside
the compiled step, and in the restarts of the cars whose episode ended (on two threads they
run beside the other thread's share of the step), per step, on one thread and on two.

The run starts with the CPU's model name (``lscpu``) and which compiled entries are in use
(:func:`fourws_gym.compiled.aot.status`), and ends with the figures against their targets:
``env.step`` at most 1.5x CartPole-v1 (AMD) / 1.2x (Intel), the car-by-car step at most
2.5x the SIMD step per car at N = 1024, two threads at least 1.8x one at N = 1024.
On a shared machine the ratios (the two sides timed in alternating rounds of one process)
are the figures to read.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import gymnasium as gym
import numba as nb
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # this checkout's package

from timing import CLOCKS, run_steps  # noqa: E402  (benchmarks/timing.py)

import fourws_gym  # noqa: E402, F401
from fourws_gym.compiled import aot  # noqa: E402
from fourws_gym.envs.task import INFO_FIELDS  # noqa: E402

#: Targets (issue 23): env.step / CartPole-v1 on AMD and on Intel CPUs, car by car / SIMD
#: per car-step at N = 1024, one thread / two at N = 1024.
TARGET_STEP = {"AMD": 1.5, "Intel": 1.2}
TARGET_CARS, TARGET_THREADS, TARGET_N = 2.5, 1.8, 1024


def cpu_model() -> str:
    """The CPU's model name as ``lscpu`` reports it (``platform.processor()`` without it)."""
    try:
        text = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return platform.processor() or "unknown CPU"
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "Model name":
            return value.strip()
    return platform.processor() or "unknown CPU"


def time_pair(cart, cart_actions, four, four_actions, rounds, clock=time.perf_counter):
    """Best us per step of each env over ``rounds`` alternating rounds (CartPole, FourWS,
    CartPole, ...) by ``clock``: the two see the same machine state, which on a shared
    machine drifts by tens of percent over seconds. Returns (cart, four, median of the
    per-round ratios)."""
    cart.reset(seed=0)
    four.reset(seed=0)
    best_c = best_f = float("inf")
    ratios = []
    for _ in range(rounds):
        tc = run_steps(cart, cart_actions, clock) / len(cart_actions)
        tf = run_steps(four, four_actions, clock) / len(four_actions)
        best_c, best_f = min(best_c, tc), min(best_f, tf)
        ratios.append(tf / tc)
    return best_c * 1e6, best_f * 1e6, float(np.median(ratios))


#: The vector env's forms (label, make_vec arguments); CartPoleVectorEnv is added to them.
VECTOR_FORMS = (
    ("SIMD, 1 thread", {"simd": True}),
    ("SIMD, 2 threads", {"simd": True, "num_threads": 2}),
    ("car by car", {"simd": False}),
)


def time_vec(n, rounds):
    """Best us per car-step of each form at ``n`` cars over ``rounds`` alternating rounds
    (and of the two-thread ceiling's, :class:`Halves`), and each round's figures."""
    from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

    steps = max(5, 40000 // n)
    rng = np.random.default_rng(0)
    envs = {}
    for label, kw in VECTOR_FORMS:
        envs[label] = gym.make_vec(
            "FourWS-CurveRandom-v0", num_envs=n, vectorization_mode="vector_entry_point", **kw
        )
    envs["CartPoleVectorEnv"] = CartPoleVectorEnv(num_envs=n)
    acts = {label: rng.uniform(-1, 1, (steps, n, 2)).astype(np.float32) for label in envs}
    acts["CartPoleVectorEnv"] = rng.integers(0, 2, (steps, n))
    for label, env in envs.items():
        env.reset(seed=0)
        env.step(acts[label][0])  # compile / load the cache
    halves = Halves(n, acts["SIMD, 1 thread"])
    per_round = []
    for _ in range(rounds):
        us = {}
        for label, env in envs.items():
            t0 = time.perf_counter()
            for a in acts[label]:
                env.step(a)
            us[label] = (time.perf_counter() - t0) / (steps * n) * 1e6
        for label, parallel in CEILING.items():
            us[label] = halves.time(parallel) / (steps * n) * 1e6
        per_round.append(us)
    halves.close()
    for env in envs.values():
        env.close()
    return {label: min(us[label] for us in per_round) for label in per_round[0]}, per_round


#: The machine's ceiling for two threads (:class:`Halves`): labels, whether in parallel.
CEILING = {"halves one after the other": False, "halves at once": True}


class Halves:
    """The two-thread ceiling of this machine at ``n`` cars: two vector envs of n / 2 cars
    each (the SIMD form, one thread each), their compiled steps alone
    (:meth:`~fourws_gym.compiled.stepper.Stepper.step_cars`, no car held, nothing restarted,
    nothing outside the step) one after the other, or at once on this thread and a pool's.
    What two threads gain on these is what the machine gives: the env's two-thread step
    (with its restarts and its serial part) is read against it."""

    def __init__(self, n, acts):
        sizes = (n // 2, n - n // 2)
        mode = "vector_entry_point"
        self.envs = [gym.make_vec("FourWS-CurveRandom-v0", num_envs=m, simd=True,
                                  vectorization_mode=mode) for m in sizes]  # fmt: skip
        self.acts = [np.ascontiguousarray(part, dtype=np.float64)
                     for part in (acts[:, : sizes[0]], acts[:, sizes[0] :])]  # fmt: skip
        self.hold = [np.zeros(m, dtype=bool) for m in sizes]
        self.info = [np.empty((len(INFO_FIELDS), m)) for m in sizes]
        self.pool = ThreadPoolExecutor(1)
        self.time(True)  # (compile / load the cache)

    def _run(self, k):
        stepper, hold, info = self.envs[k].stepper, self.hold[k], self.info[k]
        for a in self.acts[k]:
            stepper.step_cars(a, hold, info)

    def time(self, parallel: bool) -> float:
        """Seconds for the halves' steps, from fresh episodes (reset outside the time)."""
        for k, env in enumerate(self.envs):
            env.reset(seed=k)
        t0 = time.perf_counter()
        if parallel:
            other = self.pool.submit(self._run, 1)
            self._run(0)
            other.result()
        else:
            self._run(0)
            self._run(1)
        return time.perf_counter() - t0

    def close(self):
        self.pool.shutdown()
        for env in self.envs:
            env.close()


def serial_part(n, steps=200, **kw):
    """The serial part of the vector env's step at ``n`` cars (``FourWS-CurveRandom-v0``,
    the SIMD form, ``kw`` to ``make_vec``), by this thread's CPU clock, in µs per step: the
    part outside the compiled step (:meth:`~fourws_gym.compiled.stepper.Stepper.step_cars`,
    timed by wrapping it), the restarts of the cars whose episode ended (each one a scenario
    draw, a course and its path built, the compiled reset: the step's ``meanwhile``, which
    on two threads runs beside the other thread's blocks), this thread's compiled step; and
    the cars restarted per step. CPU time, so that a loaded machine's waits do not count."""
    clock = time.thread_time
    env = gym.make_vec("FourWS-CurveRandom-v0", num_envs=n, vectorization_mode="vector_entry_point",
                       simd=True, **kw)  # fmt: skip
    stepper = env.stepper
    inner = stepper.step_cars
    spent = {"step": 0.0, "restarts": 0.0}

    def timed(a, hold, info, meanwhile=None):
        def restarts():
            t0 = clock()
            meanwhile()
            spent["restarts"] += clock() - t0

        t0 = clock()
        inner(a, hold, info, None if meanwhile is None else restarts)
        spent["step"] += clock() - t0

    stepper.step_cars = timed
    acts = np.random.default_rng(0).uniform(-1, 1, (steps + 20, n, 2)).astype(np.float32)
    env.reset(seed=0)
    for a in acts[:20]:  # compile / load the cache, and let episodes start ending
        env.step(a)
    spent.update(step=0.0, restarts=0.0)
    ends = 0
    t0 = clock()
    for a in acts[20:]:
        _, _, te, tr, _ = env.step(a)
        ends += int(np.count_nonzero(te | tr))
    total = clock() - t0
    env.close()
    us = 1e6 / steps
    return ((total - spent["step"]) * us, spent["restarts"] * us,
            (spent["step"] - spent["restarts"]) * us, ends / steps)  # fmt: skip


def cpu_ticks() -> tuple[int, int] | None:
    """(steal, all) CPU ticks since boot from ``/proc/stat`` (Linux; None elsewhere): the
    time a virtual machine's CPUs were ready but the host ran something else."""
    try:
        with open("/proc/stat") as f:
            fields = [int(v) for v in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return (fields[7] if len(fields) > 7 else 0), sum(fields)


def steal_share(before, after) -> str:
    """The share of CPU time stolen by the host between two :func:`cpu_ticks`."""
    if before is None or after is None or after[1] <= before[1]:
        return "unknown"
    return f"{(after[0] - before[0]) / (after[1] - before[1]):.0%}"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000, help="steps per round and env")
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--vec-rounds", type=int, default=5, help="rounds per vector env size")
    ap.add_argument("--sizes", type=int, nargs="+", default=[64, 256, 1024, 4096])
    ap.add_argument("--skip-single", action="store_true", help="the vector envs only")
    ap.add_argument("--clock", choices=tuple(CLOCKS), default="wall",
                    help="the single env's rounds by wall time or by this thread's CPU time "
                    "(the vector env's by wall time: its second thread)")  # fmt: skip
    args = ap.parse_args()
    nb.set_num_threads(1)  # (the two-thread form sets its own count for its steps)
    cpu = cpu_model()
    print(f"CPU: {cpu}; {aot.status()}")
    print()
    ticks = cpu_ticks()
    print(f"load average at the start: {os.getloadavg()[0]:.2f}")
    ratio = single(args) if not args.skip_single else None
    ratios = vector(args)
    print(f"CPU time stolen by the host during the run: {steal_share(ticks, cpu_ticks())} "
          "(a two-thread figure needs both cores: read it on a machine where this is ~0)")
    print()
    print("targets")
    kind = "AMD" if "AMD" in cpu else "Intel" if "Intel" in cpu else None
    if ratio is not None and kind is not None:
        limit = TARGET_STEP[kind]
        print(f"  env.step / CartPole-v1: {ratio:.2f}x, target <= {limit}x on {kind}: "
              f"{_met(ratio <= limit)}")  # fmt: skip
    if TARGET_N in ratios:
        cars, threads, ceiling = ratios[TARGET_N]
        print(f"  car by car / SIMD at N = {TARGET_N}: {cars:.2f}x, target <= {TARGET_CARS}x: "
              f"{_met(cars <= TARGET_CARS)}")  # fmt: skip
        print(f"  1 / 2 threads at N = {TARGET_N}: {threads:.2f}x, target >= {TARGET_THREADS}x "
              f"on an idle machine: {_met(threads >= TARGET_THREADS)} (this machine's "
              f"ceiling in the same rounds: {ceiling:.2f}x; the env reaches "
              f"{(threads - 1) / (ceiling - 1) if ceiling > 1 else float('nan'):.0%} of its "
              "gain)")  # fmt: skip


def _met(ok: bool) -> str:
    return "met" if ok else "NOT met"


def single(args):
    """Print env.step of FourWS-Curve-v0 beside CartPole-v1; return the ratio of the bests."""
    rng = np.random.default_rng(0)
    cart = gym.make("CartPole-v1")
    cart_actions = [int(a) for a in rng.integers(0, 2, args.steps)]
    four = gym.make("FourWS-Curve-v0")
    four_actions = list(rng.uniform(-1, 1, (args.steps, 2)).astype(np.float32))
    four.reset(seed=0)
    run_steps(four, four_actions[:100])  # compile / load the cache
    t_cart, t_four, ratio = time_pair(cart, cart_actions, four, four_actions, args.rounds,
                                      CLOCKS[args.clock])  # fmt: skip
    what = f"env.step (best of {args.rounds} alternating rounds, {args.clock} clock)"
    print(f"{what:<40}{'us':>10}")
    print(f"{'CartPole-v1':<40}{t_cart:>10.2f}")
    print(f"{'FourWS-Curve-v0 (Model III, MF, 10 RK4)':<40}{t_four:>10.2f}")
    print(f"{'ratio of the bests':<40}{t_four / t_cart:>10.2f}")
    print(f"{'median of the per-round ratios':<40}{ratio:>10.2f}")
    print()
    return t_four / t_cart


def vector(args):
    """Print the vector env's table; return {N: (car by car / SIMD, 1 / 2 threads)}."""
    ratios = {}
    labels = [label for label, _ in VECTOR_FORMS] + ["CartPoleVectorEnv"]
    print(f"vector env FourWS-CurveRandom-v0, us per car-step (best of {args.vec_rounds} "
          "alternating rounds)")  # fmt: skip
    head = ["N", *labels, "SIMD / CartPole", "car by car / SIMD", "1 / 2 threads",
            "ceiling 1 / 2"]  # fmt: skip
    print("| " + " | ".join(head) + " |")
    print("|" + "---:|" * len(head))
    medians = {}
    for n in args.sizes:
        b, per_round = time_vec(n, args.vec_rounds)
        simd, two, cars, cart = (b[label] for label in labels)
        ceiling = b["halves one after the other"] / b["halves at once"]
        cells = [f"{n}", *(f"{b[label]:.2f}" for label in labels), f"{simd / cart:.1f}x",
                 f"{cars / simd:.2f}x", f"{simd / two:.2f}x", f"{ceiling:.2f}x"]  # fmt: skip
        print("| " + " | ".join(cells) + " |", flush=True)
        ratios[n] = (cars / simd, simd / two, ceiling)
        medians[n] = [float(np.median([us[a] / us[b] for us in per_round]))
                      for a, b in (("SIMD, 1 thread", "SIMD, 2 threads"),
                                   ("halves one after the other", "halves at once"))]  # fmt: skip
    print("(ceiling 1 / 2: two envs of N / 2 cars, their compiled steps alone, one after the "
          "other against both at once on two threads: what this machine's two cores give)")
    for n, (env_m, ceiling_m) in medians.items():
        print(f"N = {n}, medians of the per-round ratios: 1 / 2 threads {env_m:.2f}x, "
              f"ceiling {ceiling_m:.2f}x")  # fmt: skip
    print()
    print("the serial part of the SIMD form's step (this thread's CPU time, us per step: "
          "outside the compiled step; the restarts of the cars that ended, which on two "
          "threads run beside the other thread's blocks; this thread's compiled step)")  # fmt: skip
    head = ["N", "threads", "serial us/step", "restarts us/step", "compiled us/step",
            "serial share", "cars restarted/step"]  # fmt: skip
    print("| " + " | ".join(head) + " |")
    print("|" + "---:|" * len(head))
    for n in args.sizes:
        for threads in (1, 2):
            serial, restarts, inner, ends = serial_part(n, max(20, 200000 // n),
                                                        num_threads=threads)  # fmt: skip
            share = serial / (serial + restarts + inner)
            print(f"| {n} | {threads} | {serial:.0f} | {restarts:.0f} | {inner:.0f} | "
                  f"{share:.0%} | {ends:.2f} |", flush=True)
    return ratios


if __name__ == "__main__":
    main()
