"""Soak test: random steps of every scenario's env over randomised configurations.

Run: ``python benchmarks/soak.py [--steps 1000000] [--seed 0]``. Not part of the test suite.

Every combination of model (I, II, III), tyre (magic, calspan, linear), action mode
(gains, delta_r), driver (tracking, kinematic, preview) and env id (``FourWS-Curve-v0`` with
a random scenario in its arguments, and the randomised curve, split-mu curve and lane
change) runs as a native vector env
(``gym.make_vec(..., vectorization_mode="vector_entry_point")``, most of the steps, both
autoreset modes) and as a single ``gym.make`` env (random reset options). Actions come from
a seeded ``numpy.random.Generator``: uniform in [-1.2, 1.2] (a little beyond the range, which
the env clips), with 2 % of the rows at +-1e3 and full-scale bang-bang rows. Checked at every
step: observations, rewards and every float of ``info`` finite, every observation inside the
observation space. Prints the counts (steps, episodes, episode ends by reason, failures) and
exits with status 1 on any failure ("truncated": the path's end or the time limit).
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
import time
from collections import Counter
from collections.abc import Mapping
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import fourws_gym  # noqa: E402, F401
from fourws_gym.envs import task  # noqa: E402
from fourws_gym.envs.config import G  # noqa: E402

MODELS = ("I", "II", "III")
TIRES = ("magic", "calspan", "linear")
MODES = ("gains", "delta_r")
DRIVERS = ("tracking", "kinematic", "preview")
IDS = ("FourWS-Curve-v0", "FourWS-CurveRandom-v0", "FourWS-CurveSplitMuRandom-v0",
       "FourWS-LaneChangeRandom-v0")  # fmt: skip
MAX_FAILURES_SHOWN = 20


def scenario(rng: np.random.Generator, r_max: float = 600.0, env=None) -> dict[str, float]:
    """A random feasible scenario (U^2 / R <= 0.75 mu g) over wide ranges, R <= r_max; for a
    course without a radius (the lane change), speed and mu within its feasibility."""
    if env is not None and "radius" not in env.unwrapped.scenario:
        scn = env.unwrapped._scn
        while True:
            sc = {"speed": rng.uniform(5.0, 30.0), "mu": rng.uniform(0.3, 1.3)}
            if scn.lateral_acc(sc) <= 0.75 * sc["mu"] * G:
                return sc
    while True:
        U, R, mu = rng.uniform(5.0, 45.0), rng.uniform(30.0, r_max), rng.uniform(0.3, 1.3)
        if U * U / R <= 0.75 * mu * G:
            return {"speed": U, "radius": R, "mu": mu}


def env_kwargs(combo, rng: np.random.Generator) -> dict:
    model, tire, mode, driver, env_id = combo
    kw = {"model": model, "tire": tire, "action_mode": mode, "driver": driver,
          "road_mu_factor": float(rng.choice([0.8, 1.0, 1.2])),
          "n_newton": int(rng.choice([1, 2]))}  # fmt: skip
    if env_id == "FourWS-Curve-v0":  # (the randomised ids draw their own)
        kw.update(scenario(rng), direction=int(rng.choice([-1, 1])))
    return kw


def actions(rng: np.random.Generator, shape) -> np.ndarray:
    a = rng.uniform(-1.2, 1.2, shape)
    rows = a.reshape(-1, 2)
    u = rng.random(rows.shape[0])
    rows[u < 0.02] = rng.choice([-1e3, 1e3], size=(int((u < 0.02).sum()), 2))
    rows[(u >= 0.02) & (u < 0.04)] = rng.choice([-1.0, 1.0], size=2)
    return a


def floats(x, path="info"):
    """(path, value) of every float in a nest of dicts and arrays (bools and ints skipped)."""
    if isinstance(x, Mapping):
        for k, v in x.items():
            yield from floats(v, f"{path}[{k!r}]")
    elif isinstance(x, np.ndarray) and x.dtype.kind == "f":
        yield path, x
    elif isinstance(x, float):
        yield path, np.asarray(x)


class Soak:
    def __init__(self):
        self.steps = Counter()  # single / vector car-steps
        self.episodes = Counter()  # by end reason
        self.failures: list[str] = []

    def check(self, where, obs, reward, info, space) -> None:
        bad = []
        if not np.all(np.isfinite(obs)):
            bad.append("non-finite observation")
        elif not space.contains(obs):
            lo, hi = space.low, space.high
            out = np.flatnonzero(((obs < lo) | (obs > hi)).reshape(-1, obs.shape[-1]).any(0))
            bad.append(f"observation outside the space (entries {out.tolist()}, "
                       f"dtype {obs.dtype})")  # fmt: skip
        if not np.all(np.isfinite(reward)):
            bad.append("non-finite reward")
        for path, v in floats(info):
            if not np.all(np.isfinite(v)):
                bad.append(f"non-finite {path}")
        if bad:
            self.failures.append(f"{where}: {'; '.join(bad)}")

    def vector(self, combo, rng, n_envs, n_steps, autoreset) -> None:
        kw = env_kwargs(combo, rng)
        vec = gym.make_vec(combo[-1], num_envs=n_envs, vectorization_mode="vector_entry_point",
                           autoreset_mode=autoreset, **kw)  # fmt: skip
        obs, info = vec.reset(seed=int(rng.integers(2**31)))
        where = f"vector {combo} {kw}"
        self.check(where + " reset", obs, np.zeros(1), info, vec.observation_space)
        for t in range(n_steps):
            obs, rew, term, trunc, info = vec.step(actions(rng, (n_envs, 2)))
            self.check(f"{where} step {t}", obs, rew, info, vec.observation_space)
            done = term | trunc
            for code in info["termination"][done].astype(int):
                self.episodes[task.REASONS[code] or "truncated"] += 1
        self.steps["vector"] += n_envs * n_steps
        vec.close()

    def single(self, combo, rng, n_steps) -> None:
        kw = env_kwargs(combo, rng)
        env = gym.make(combo[-1], **kw)
        where = f"single {combo} {kw}"
        obs, info = env.reset(seed=int(rng.integers(2**31)))
        cfg = env.unwrapped.config
        radius = getattr(cfg.course, "radius", 0.0)
        r_max = (
            max(radius, cfg.randomization.radius_range[1])
            if cfg.randomization.randomize and radius
            else radius
        )
        options = scenario(rng, r_max, env) if rng.random() < 0.5 else None
        obs, info = env.reset(seed=int(rng.integers(2**31)), options=options)
        self.check(where + " reset", obs, 0.0, info, env.observation_space)
        for t in range(n_steps):
            obs, rew, term, trunc, info = env.step(actions(rng, 2))
            self.check(f"{where} step {t}", obs, rew, info, env.observation_space)
            if term or trunc:
                self.episodes[info["termination"] or "truncated"] += 1
                options = scenario(rng, r_max, env) if rng.random() < 0.5 else None
                obs, info = env.reset(options=options)
                self.check(where + " reset", obs, 0.0, info, env.observation_space)
        self.steps["single"] += n_steps
        env.close()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=1_000_000, help="car-steps in all (>= 1000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-envs", type=int, default=8, help="cars per vector env")
    opts = p.parse_args(argv)
    if opts.steps < 1000 or opts.n_envs < 1:
        p.error("--steps must be >= 1000 and --n-envs >= 1")
    rng = np.random.default_rng(opts.seed)
    combos = list(itertools.product(MODELS, TIRES, MODES, DRIVERS, IDS))
    # 92 % of the steps in vector envs (two per combination: both autoreset modes), 8 % single
    per_combo = opts.steps / len(combos)
    vec_steps = max(1, math.ceil(0.46 * per_combo / opts.n_envs))
    single_steps = max(1, math.ceil(0.08 * per_combo))
    soak = Soak()
    t0 = time.perf_counter()
    for i, combo in enumerate(combos):
        for mode in ("next_step", "same_step"):
            soak.vector(combo, rng, opts.n_envs, vec_steps, mode)
        soak.single(combo, rng, single_steps)
        if (i + 1) % 18 == 0:
            print(f"  {i + 1}/{len(combos)} configurations, {sum(soak.steps.values())} steps, "
                  f"{len(soak.failures)} failures, {time.perf_counter() - t0:.0f} s",
                  flush=True)  # fmt: skip
    total = sum(soak.steps.values())
    print(f"{total} car-steps ({soak.steps['vector']} in vector envs of {opts.n_envs} cars, "
          f"{soak.steps['single']} in single envs) over {len(combos)} configurations x "
          f"(2 vector envs + 1 single env) in {time.perf_counter() - t0:.0f} s")  # fmt: skip
    ends = ", ".join(f"{k} {v}" for k, v in soak.episodes.most_common())
    print(f"{sum(soak.episodes.values())} episodes ended: {ends}")
    print(f"{len(soak.failures)} failures")
    for f in soak.failures[:MAX_FAILURES_SHOWN]:
        print("  " + f)
    if len(soak.failures) > MAX_FAILURES_SHOWN:
        print(f"  ... and {len(soak.failures) - MAX_FAILURES_SHOWN} more")
    return 1 if soak.failures else 0


if __name__ == "__main__":
    sys.exit(main())
