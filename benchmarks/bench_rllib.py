"""RLlib PPO against SB3 PPO: training env steps per second, in one run, interleaved.

Run in the environment of the RLlib extra (``pip install -e ".[rllib]"``, e.g. the one
``.ci/rllib_check.sh`` builds)::

    python benchmarks/bench_rllib.py [--rounds 3] [--iters 2] [--runners 2,0]

Both train ``experiments/hyperparams/ppo.yml`` (16 cars of the native vector env, rollouts
of 256 steps = 4096 env steps per update, minibatches of 256, 10 epochs, separate 64x64
tanh actor and critic, rewards normalised) with one torch thread in the learner:

- SB3: ``PPO`` on :class:`fourws_gym.sb3.NativeVecEnv` with ``VecNormalize(norm_obs=False)``,
  ``model.learn(iters x 4096)``;
- RLlib: the Algorithm that ``fourws train --backend rllib`` builds
  (:func:`experiments.train_rllib.build_algorithm`), ``iters`` calls of ``algo.train()``
  (one iteration = 4096 env steps), for each ``--runners`` count (2: two env runners of 8
  cars each, in parallel processes; 0: the 16 cars in the driver). ``--probe`` also times
  ``sample()`` inside the runners, all at once and each alone.

Warm-up (numba caches, Ray's start, the first update) is left out and the setup time is
printed apart. Rounds alternate SB3 and each RLlib setting; the table gives each one's
median over the rounds and the ratio to SB3 of the same round (median, range). RLlib's own
timers (smoothed over its iterations) split an iteration into sampling (the env runners)
and the learner's update (s per 4096 steps, medians).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def _args(algo: str, runners: int):
    from experiments import train as T

    p = argparse.ArgumentParser()
    T.add_arguments(p)
    return p.parse_args(["--backend", "rllib", "--algo", algo,
                         "--num-env-runners", str(runners)])  # fmt: skip


def sb3_model():
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from experiments import train as T

    torch.set_num_threads(1)
    raw = T.load_hyperparams("ppo", "FourWS-CurveRandom-v0")
    algo_kwargs, run = T.process_hyperparams(raw, "ppo")
    env = T.make_vec_env("FourWS-CurveRandom-v0", run["n_envs"], 0, "native")
    env = VecNormalize(env, gamma=algo_kwargs.get("gamma", 0.99), **run["normalize_kwargs"])
    model = PPO(run["policy"], env, seed=0, device="cpu", verbose=0, **algo_kwargs)
    return model, run["n_envs"] * algo_kwargs["n_steps"]


def time_sb3(model, steps: int) -> float:
    t0 = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - t0)


def time_rllib(algo, iters: int) -> tuple[float, float, float]:
    """(env steps/s, sampling s per iteration, learner update s per iteration)."""
    before = None
    t0 = time.perf_counter()
    sample = learn = 0.0
    for _ in range(iters):
        r = algo.train()
        steps = int(r["env_runners"]["num_env_steps_sampled_lifetime"])
        before = steps - int(r["env_runners"]["num_env_steps_sampled"]) if before is None \
            else before  # fmt: skip
        timers = r.get("timers", {})
        sample += float(timers.get("env_runner_sampling_timer", np.nan))
        learn += float(timers.get("learner_update_timer", np.nan))
    wall = time.perf_counter() - t0
    return (steps - before) / wall, sample / iters, learn / iters


def _timed_sample(env_runner):
    t0 = time.perf_counter()
    episodes = env_runner.sample()
    return time.perf_counter() - t0, sum(len(e) for e in episodes)


def probe_runners(algo, n: int, repeats: int = 2) -> None:
    """Time ``sample()`` inside each env runner: all at once, then each alone."""
    group = algo.env_runner_group
    for _ in range(repeats):
        res = group.foreach_env_runner(_timed_sample, local_env_runner=False)
        print("  all runners at once: " + ", ".join(f"{t:.2f} s for {k} steps" for t, k in res))
    for w in range(1, n + 1):
        (t, k), = group.foreach_env_runner(_timed_sample, remote_worker_ids=[w],
                                           local_env_runner=False)  # fmt: skip
        print(f"  runner {w} alone: {t:.2f} s for {k} steps")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--iters", type=int, default=2, help="updates (of 4096 steps) per round")
    ap.add_argument("--runners", default="2,0", help="RLlib env-runner counts to time")
    ap.add_argument("--probe", action="store_true",
                    help="also time sample() inside the runners, together and one at a time")
    args = ap.parse_args()
    import os

    import ray

    from experiments import train_rllib as R

    runner_counts = [int(x) for x in args.runners.split(",")]
    t0 = time.perf_counter()
    model, per_update = sb3_model()
    model.learn(per_update)  # warm-up
    print(f"SB3 setup + 1 warm-up update: {time.perf_counter() - t0:.1f} s", flush=True)
    R.ray_init(None, max(runner_counts))
    algos = {}
    for n in runner_counts:
        t0 = time.perf_counter()
        a = _args("ppo", n)
        _, run, rs = R.prepare(a)
        algos[n] = R.build_algorithm(a, run, rs)
        algos[n].train()  # warm-up
        print(f"RLlib {n} env runners: build + 1 warm-up iteration "
              f"{time.perf_counter() - t0:.1f} s", flush=True)  # fmt: skip
    rates: dict[str, list[float]] = {"sb3": []}
    split: dict[int, list[tuple[float, float]]] = {n: [] for n in runner_counts}
    for n in runner_counts:
        rates[f"rllib{n}"] = []
    for k in range(args.rounds):
        rates["sb3"].append(time_sb3(model, args.iters * per_update))
        for n, algo in algos.items():
            rate, sample, learn = time_rllib(algo, args.iters)
            rates[f"rllib{n}"].append(rate)
            split[n].append((sample, learn))
        print(f"round {k + 1}: " + ", ".join(f"{key} {v[-1]:.0f}" for key, v in rates.items()),
              flush=True)
    if args.probe:
        for n, algo in algos.items():
            if n:
                print(f"RLlib {n} env runners, sample() of one iteration inside the runners:")
                probe_runners(algo, n)
    for algo in algos.values():
        algo.stop()
    ray.shutdown()
    base = statistics.median(rates["sb3"])
    print(f"\nPPO, ppo.yml (16 cars, 4096 steps an update, 10 epochs of 256-minibatches), "
          f"{args.rounds} rounds x {args.iters} updates, {os.cpu_count()} CPUs")
    print(f"{'trainer':<44}{'env steps/s':>12}{'vs SB3 (range)':>22}{'sample / learn s':>18}")
    print(f"{'SB3 PPO, NativeVecEnv (16 cars)':<44}{base:>12.0f}{'1':>22}{'':>18}")
    for n in runner_counts:
        med = statistics.median(rates[f"rllib{n}"])
        ratios = [r / b for r, b in zip(rates[f"rllib{n}"], rates["sb3"], strict=True)]
        rng = f"{statistics.median(ratios):.2f} ({min(ratios):.2f}-{max(ratios):.2f})"
        s, lr = (statistics.median(x) for x in zip(*split[n], strict=True))
        label = (f"RLlib PPO, {n} env runners x {16 // n} cars" if n
                 else "RLlib PPO, 0 env runners (16 cars in driver)")  # fmt: skip
        print(f"{label:<44}{med:>12.0f}{rng:>22}{f'{s:.2f} / {lr:.2f}':>18}")
    print("all rounds: " + "; ".join(f"{k}: {', '.join(f'{x:.0f}' for x in v)}"
                                     for k, v in rates.items()))  # fmt: skip


if __name__ == "__main__":
    main()
