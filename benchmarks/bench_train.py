"""PPO / SAC training throughput (env steps per second) through the different VecEnvs.

Run: ``python benchmarks/bench_train.py [--steps 16384] [--n-envs 16] [--sac [--no-ppo]]``.
Times ``model.learn`` of SB3's PPO (``experiments/hyperparams/ppo.yml``'s n_steps 256, batch
256, 10 epochs, 64x64 nets) collecting from: the native batched env through
:class:`fourws_gym.sb3.NativeVecEnv`, SB3's ``DummyVecEnv`` and ``SubprocVecEnv`` of single
envs. With ``--sac`` it also times SAC in interleaved rounds in one process
(``SAC_SETTINGS``): ``experiments/hyperparams/sac.yml`` on the SBX backend (the shipped
settings; left out when ``sbx-rl`` is not installed), the same file on SB3 (the settings
before SBX) and SB3's defaults, each with its ratio to ``sac.yml, sb3`` in the same round
and its split of the time between the gradient updates (``train()``) and collection (the
env step, the policy's forward pass, the replay buffer, VecNormalize, callbacks). One torch
thread and one XLA thread throughout.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import fourws_gym  # noqa: F401
from fourws_gym.sb3 import NativeVecEnv

ENV_ID = "fourws_gym:FourWS-CurveRandom-v0"


def _single():
    return Monitor(gym.make(ENV_ID))


def make_venv(kind: str, n: int, seed: int = 0):
    if kind == "native":
        return NativeVecEnv(ENV_ID, n_envs=n, seed=seed)
    cls = DummyVecEnv if kind == "dummy" else SubprocVecEnv
    kwargs = {"start_method": "forkserver"} if kind == "subproc" else {}
    venv = cls([_single for _ in range(n)], **kwargs)
    venv.seed(seed)
    return venv


def time_learn(model, steps: int) -> float:
    t0 = time.perf_counter()
    model.learn(steps)
    return steps / (time.perf_counter() - t0)


def bench_ppo(kind: str, n: int, steps: int) -> tuple[float, float]:
    """(steps/s of learn, steps/s of rollout collection alone)."""
    venv = make_venv(kind, n)
    model = PPO("MlpPolicy", venv, n_steps=256, batch_size=256, n_epochs=10, seed=0, device="cpu")
    model.learn(n * 256)  # warm-up: compile / load numba caches, first update
    total = time_learn(model, steps)
    # rollout collection only: deterministic actions of the policy, as in collect_rollouts
    obs = venv.reset()
    n_iter = max(1, steps // n)
    t0 = time.perf_counter()
    for _ in range(n_iter):
        with torch.no_grad():
            act, _, _ = model.policy(torch.as_tensor(obs))
        obs, *_ = venv.step(act.numpy().clip(-1, 1))
    collect = n_iter * n / (time.perf_counter() - t0)
    venv.close()
    return total, collect


def _timed_train(model) -> dict[str, float]:
    """Wrap ``model.train`` (the gradient updates: buffer sampling, forward/backward,
    optimizer, target update) to accumulate its seconds in the returned dict."""
    acc = {"train": 0.0}
    inner = model.train

    def train(*args, **kwargs):
        t0 = time.perf_counter()
        out = inner(*args, **kwargs)
        acc["train"] += time.perf_counter() - t0
        return out

    model.train = train
    return acc


def sac_model(setting: str, seed: int = 0):
    """A SAC model of ``setting`` (:data:`SAC_SETTINGS`) on the native env."""
    from stable_baselines3.common.vec_env import VecNormalize

    from experiments.train import algo_class, load_hyperparams, process_hyperparams

    if setting == "defaults":
        return SAC("MlpPolicy", make_venv("native", 1, seed), learning_starts=500, seed=seed,
                   device="cpu")  # fmt: skip
    kw, run = process_hyperparams(load_hyperparams("sac", "FourWS-CurveRandom-v0"), "sac")
    venv = make_venv("native", run["n_envs"], seed)
    if run["normalize_kwargs"]:
        venv = VecNormalize(venv, gamma=kw.get("gamma", 0.99), **run["normalize_kwargs"])
    kw["learning_starts"] = 500
    Algo = algo_class("sac", "sbx" if setting == "sac.yml, sbx" else "sb3")
    return Algo(run["policy"], venv, seed=seed, device="cpu", **kw)


#: SAC settings timed by ``--sac``: the shipped ones (sac.yml on SBX), sac.yml on SB3 (the
#: settings before SBX) and SB3's defaults (1 env, train_freq 1, gradient_steps 1, 256x256).
SAC_SETTINGS = ("sac.yml, sbx", "sac.yml, sb3", "defaults")


def bench_sac(steps: int, rounds: int) -> dict[str, tuple[float, float, float]]:
    """Interleaved rounds of ``learn(steps)`` per setting (one process, one thread): steps/s,
    the ratio to ``sac.yml, sb3`` in the same round, and the share of time in updates.
    Prints them and returns them per setting: (steps/s, ratio, share in updates)."""
    try:
        from experiments.backend_sbx import sbx_sac

        sbx_sac()
        settings = SAC_SETTINGS
    except ImportError as e:
        print(f"(sac.yml, sbx left out: {e})")
        settings = SAC_SETTINGS[1:]
    models, acc = {}, {}
    for name in settings:
        models[name] = sac_model(name)
        models[name].learn(1000)  # past learning_starts: numba caches, JAX compilation
        acc[name] = _timed_train(models[name])
    rates = {k: [] for k in settings}
    shares = {k: [] for k in settings}
    for _ in range(rounds):
        for name, model in models.items():
            n = steps if name != "defaults" else max(500, steps // 8)
            acc[name]["train"] = 0.0
            t0 = time.perf_counter()
            model.learn(n, reset_num_timesteps=False)
            wall = time.perf_counter() - t0
            rates[name].append(n / wall)
            shares[name].append(acc[name]["train"] / wall)
    ref = rates["sac.yml, sb3"]
    print(f"{'setting':<16}{'steps/s':>10}{'x sac.yml, sb3':>16}{'updates':>10}{'collection':>12}")
    out = {}
    for name in settings:
        ratio = [a / b for a, b in zip(rates[name], ref, strict=True)]
        share = float(np.mean(shares[name]))
        out[name] = (float(np.mean(rates[name])), float(np.mean(ratio)), share)
        print(f"{name:<16}{np.mean(rates[name]):>10.0f}{np.mean(ratio):>9.2f} "
              f"[{min(ratio):.2f}-{max(ratio):.2f}]{share:>10.0%}{1 - share:>12.0%}",
              flush=True)  # fmt: skip
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=16384)
    ap.add_argument("--n-envs", type=int, default=16)
    ap.add_argument("--kinds", default="native,dummy,subproc")
    ap.add_argument("--sac", action="store_true")
    ap.add_argument("--sac-steps", type=int, default=8000)
    ap.add_argument("--sac-rounds", type=int, default=3)
    ap.add_argument("--no-ppo", action="store_true", help="time SAC only")
    args = ap.parse_args()
    torch.set_num_threads(1)
    kinds = [] if args.no_ppo else args.kinds.split(",")
    if kinds:
        print(f"PPO, {args.n_envs} envs, n_steps=256, batch 256, 10 epochs, {args.steps} steps")
        print(f"{'VecEnv':<28}{'learn steps/s':>16}{'collect steps/s':>18}")
    for kind in kinds:
        total, collect = bench_ppo(kind, args.n_envs, args.steps)
        print(f"{kind:<28}{total:>16.0f}{collect:>18.0f}", flush=True)
    if args.sac:
        print(
            f"\nSAC (native env), {args.sac_rounds} interleaved rounds of {args.sac_steps} "
            "steps (SB3's defaults: 1/8 of them); updates: share of the time in train()"
        )
        bench_sac(args.sac_steps, args.sac_rounds)


if __name__ == "__main__":
    main()
