"""Evaluate controllers on the nominal curve, a held-out randomised test set and perturbed
plants (``fourws evaluate``; ``fourws compare`` is the README's main job on the shipped
controllers).

Every controller (``box``, ``box-scheduled``, ``box-oracle``, ``2ws``, ``zero-sideslip``,
the shipped ``ppo`` / ``sac`` agents of every seed, the path of an SB3 ``.zip`` or of an
RLlib run folder) drives, deterministically:

(a) the nominal scenario: ``FourWS-Curve-v0`` at its defaults (U = 25 m/s, R = 100 m,
    mu = 1, a left curve);
(b) the test set: ``--n-test`` (50) scenarios of ``FourWS-CurveRandom-v0``, scenario i
    drawn by the env's own randomisation from seed ``TEST_SEED + i`` (2,000,000 + i;
    training cars use seeds < 1,000,000, the validation set 1,000,000 + i and the
    scheduled law's tuning scenarios 500,000 + i), saved as ``test_scenarios.csv``;
(c) with ``--robustness`` (on in ``compare``), the test set on plants no controller was
    tuned or trained on (:data:`PLANTS`): the CALSPAN tyre instead of the Magic Formula,
    mass and yaw inertia +15 %, and a road whose mu is 20 % below the observed value.

The protocol, in this order (``summary.md``):
1. completion rate: the share of episodes that drive the whole path (no band exit, spin-out
   or lift-off);
2. over the scenarios that every compared controller (every seed) completes, paired: the
   task's cost J (the mean over the path of w_beta (beta/beta_0)^2 + w_drag max(0, -F_yx)/F_0,
   the env's reward weights), RMS beta and the drag work; plus J of each controller against
   ``box-scheduled`` and ``box-oracle`` paired over the scenarios both complete. Metrics of
   truncated episodes never enter a headline figure.
RL rows are mean +/- std (ddof 1) over training seeds of each seed's mean.

Outputs in ``--out`` (``results/``): ``summary.md``, ``summary.csv``, ``episodes.csv`` (one row
per controller, seed, set and episode, units in the column names), ``test_scenarios.csv``,
``scan_nominal.csv`` and ``scan_test.csv`` (the constant-gain family, with the figures) and
figures ``nominal_beta_fyx.png``, ``nominal_paths.png``, ``tradeoff.png`` (every controller on
the (drag work, RMS beta) plane with the curve of constant k1r, k2r = 0, from -0.03 to eq 9's
zero-sideslip ratio) and ``frame.png`` (a rendered frame of ``box-scheduled`` on the nominal
curve). ``fourws compare --docs docs`` also writes the tables into ``docs/RESULTS.md`` and
copies three figures there (:func:`write_docs`).

Episodes of one controller run in lockstep (one batched ``predict`` per step over all its
scenarios); the nominal episode runs alone, as :func:`nominal_record` does, so that a
shipped agent's recorded nominal evaluation is reproduced bit for bit. ``box-oracle`` is
one policy per env (it reads its env's scenario). A shipped agent's recorded nominal
evaluation holds the tolerance it is reproduced to, measured by a 1-ulp perturbation of
its observations (:func:`nominal_record`).

``--workers N`` (default: the CPU count) runs the episodes over N worker processes, or Ray
tasks (``--backend``; :mod:`experiments.parallel`), in chunks (:func:`episode_chunks`): an
RL agent's episodes of one set stay one chunk (a network that SB3's torch forward computes,
one of another architecture than :class:`agents.actor.MLPActor` serves, depends in its last
bits on the batch it is computed in), a classical controller's are cut into blocks of
:data:`BLOCK` scenarios (its gains are computed row by row, the same in any batch; tested).
The results are assembled in the serial order, and the files are byte for byte those of
``--workers 1`` (which runs the same chunks in this process). Before the episodes,
``box-oracle``'s tunings of the scenarios not yet tuned run over the same workers
(:meth:`agents.baselines.BoxOraclePolicy.tune_many`).
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import fourws_gym  # noqa: F401  (registers the envs)
from experiments import atomic, parallel
from experiments import metrics as M
from experiments.checks import nonnegative_int, output_dir, positive_int, usage_error
from fourws_gym.envs.core import REASONS

TEST_SEED = 2_000_000
N_TEST = 50
NOMINAL_ENV = "FourWS-Curve-v0"
RANDOM_ENV = "FourWS-CurveRandom-v0"
CLASSICAL = ("box", "box-scheduled", "box-oracle", "2ws", "zero-sideslip")
CONTROLLERS = (*CLASSICAL, "ppo", "sac")
TRACE_KEYS = ("beta", "F_yx", "lateral_error", "s", "delta_f", "delta_r")
SCENARIO_KEYS = ("speed", "radius", "mu", "direction")
#: Plants for the robustness sets: env arguments no controller was tuned or trained with.
PLANT_LABELS = {
    "calspan": "CALSPAN tyre instead of the Magic Formula",
    "heavy": "mass and yaw inertia +15 %",
    "low-mu": "road mu 20 % below the observed value",
}


def plant_kwargs(name: str) -> dict[str, Any]:
    """Env arguments of a robustness plant (:data:`PLANT_LABELS`)."""
    if name == "calspan":
        return {"tire": "calspan"}
    if name == "heavy":
        from dataclasses import replace

        car = fourws_gym.VehicleParams.reference()
        f = 1.15
        return {"params": replace(car, m=car.m * f, m_s=car.m_s * f, m_uf=car.m_uf * f,
                                  m_ur=car.m_ur * f, I_z=car.I_z * f)}  # fmt: skip
    if name == "low-mu":
        return {"road_mu_factor": 0.8}
    raise ValueError(f"unknown plant {name!r}; valid: {', '.join(PLANT_LABELS)}")


@dataclass
class Episode:
    """One evaluated episode: who, where, its metrics and (optionally) its traces."""

    controller: str
    agent: str
    seed: int | None
    set: str
    scenario_id: int
    scenario: dict[str, Any]
    metrics: dict[str, Any]
    trace: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def row(self) -> dict[str, Any]:
        units = {"speed": "speed_m_s", "radius": "radius_m"}
        return {
            "controller": self.controller,
            "agent": self.agent,
            "seed": "" if self.seed is None else self.seed,
            "set": self.set,
            "scenario_id": self.scenario_id,
            **{units.get(k, k): self.scenario[k] for k in SCENARIO_KEYS},
            **{M.UNITS.get(k, k): v for k, v in self.metrics.items()},
        }


# --- scenarios -------------------------------------------------------------------------------


def _save(fig, path):
    """Lay out, write and close a figure; returns its path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, dpi=120, format=Path(path).suffix.lstrip(".") or "png")
    plt.close(fig)
    atomic.write_bytes(path, buf.getvalue())
    return path


def nominal_scenario() -> dict[str, Any]:
    """The nominal curve's scenario: ``FourWS-Curve-v0.reset(seed=0)``'s."""
    return gym.make(NOMINAL_ENV).unwrapped.scenario_of(0)


def test_scenarios(n: int = N_TEST, seed: int = TEST_SEED) -> list[dict[str, Any]]:
    """The held-out scenarios: scenario i from ``FourWS-CurveRandom-v0.reset(seed=seed + i)``
    (drawn without running the car: :meth:`~fourws_gym.envs.base.FourWSEnv.scenario_of`)."""
    env = gym.make(RANDOM_ENV).unwrapped
    return [env.scenario_of(seed + i) for i in range(n)]


# --- controllers -----------------------------------------------------------------------------
@dataclass
class Agent:
    controller: str  # table label: box, 2ws, zero-sideslip, ppo, sac, or a file stem
    name: str  # what load_policy takes
    seed: int | None = None
    env_kwargs: dict[str, Any] = field(default_factory=dict)


def expand_controllers(names, seeds=None) -> list[Agent]:
    """Agents to evaluate: ``ppo`` / ``sac`` expand to every shipped seed (or ``seeds``),
    ``ppo_seed1`` (a name of ``agents.rl.valid_names``, in any case) is that shipped seed;
    an agent named twice is evaluated once."""
    from agents import load_policy
    from agents.rl import agent_meta, policy_env_kwargs, shipped_agents

    out = []
    stems = {s.lower(): s for s in shipped_agents()}
    for name in names:
        key = str(name).lower()
        if key in CLASSICAL or key in ("ppo", "sac"):
            name = key
        if key in stems:
            stem = stems[key]
            algo, seed = stem.split("_seed")
            if seeds is not None and int(seed) not in seeds:
                usage_error(f"--controllers {name}: seed {seed} is not among --seeds "
                            f"{' '.join(map(str, seeds))}")  # fmt: skip
            out.append(Agent(algo, stem, int(seed), policy_env_kwargs(stem)))
        elif name in CLASSICAL:
            out.append(Agent(name, name))
        elif name in ("ppo", "sac"):
            shipped = shipped_agents(name)
            if not shipped:
                usage_error(f"--controllers {name}: no shipped {name} agents in agents/pretrained/")
            have = {int(stem.rsplit("seed", 1)[1]): stem for stem in shipped}
            missing = sorted(set(seeds or ()) - set(have))
            if missing:
                usage_error(f"--seeds {' '.join(map(str, missing))}: no shipped {name} agent of "
                            f"that seed (have {', '.join(map(str, have))})")  # fmt: skip
            for s, stem in have.items():
                if seeds is None or s in seeds:
                    out.append(Agent(name, stem, s, policy_env_kwargs(stem)))
        else:
            from agents.rl import rllib_policy_file

            p = Path(name)
            pt2 = rllib_policy_file(p)
            if p.suffix != ".zip" and pt2 is None:
                from agents.rl import valid_names

                usage_error(
                    f"--controllers: unknown controller {name!r}; valid: "
                    f"{', '.join(valid_names())} or the path of an SB3 .zip or of an RLlib "
                    "run folder"
                )
            if not (pt2 or p).is_file():
                usage_error(f"--controllers {name}: no such file" + (f" ({pt2})" if pt2 else ""))
            try:
                meta = agent_meta(p)
                load_policy(p, gym.make(NOMINAL_ENV, **policy_env_kwargs(p)))
            except ValueError as e:
                usage_error(f"--controllers {name}: {e}")
            except (KeyError, TypeError, AttributeError) as e:  # a record's field that is off
                usage_error(f"--controllers {name}: its record (run.json or {p.stem}.json) "
                            f"does not fit the model ({type(e).__name__}: {e})")  # fmt: skip
            if pt2 is not None and pt2 != p:
                label = p.name  # an RLlib run folder
            elif p.stem in ("final_model", "best_model", "final_policy", "best_policy"):
                label = f"{p.parent.name}/{p.stem}"
            else:
                label = p.stem
            out.append(Agent(label, str(p), meta.get("seed"), policy_env_kwargs(p)))
    return list({a.name: a for a in out}.values())


# --- episodes --------------------------------------------------------------------------------
def _policies(agent: Agent, scenarios, env_id, kw, policy=None, oracle_plant=None) -> list:
    """One policy for all cars (batched ``predict``), or one per scenario for controllers
    that read their env (``per_env``, the oracle: each gets a single env reset to its
    scenario, as the vector env's car is)."""
    from agents import load_policy

    def env_at(sc):
        e = gym.make(env_id, **kw)
        e.reset(seed=0, options=sc)
        return e

    env0 = env_at(scenarios[0])
    if policy is None:
        if agent.name == "box-oracle" and oracle_plant is not None:
            from agents.baselines import BoxOraclePolicy

            policy = BoxOraclePolicy(env0, plant=oracle_plant)
        else:
            policy = load_policy(agent.name, env0)
    if not getattr(policy, "per_env", False):
        return [policy]
    return [policy.for_env(env0 if k == 0 else env_at(sc)) for k, sc in enumerate(scenarios)]


def run_episodes(
    agent: Agent,
    scenarios: list[dict[str, Any] | None],
    env_id: str = RANDOM_ENV,
    policy=None,
    traces: bool = False,
    plant: dict[str, Any] | None = None,
) -> list[tuple[dict[str, Any], dict[str, np.ndarray]]]:
    """Run one deterministic episode per scenario (``None`` = the env's own default) in
    lockstep on the plant ``plant`` (extra env arguments); return (metrics, traces) per
    scenario. A plant-perturbed ``box-oracle`` is tuned on the nominal plant.

    The cars are the native vector env's (one batched step for all of them: the SIMD path
    where the configuration has it), each reset as a single env ``reset(seed=0,
    options=scenario)``, with the single env's results (tested). A car that has ended runs
    on unrecorded."""
    plant = plant or {}
    kw = {**agent.env_kwargs, **plant}
    n = len(scenarios)
    policies = _policies(agent, scenarios, env_id, kw, policy, oracle_plant={} if plant else None)
    vec = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    obs, _ = vec.reset(seed=[0] * n, options={"scenarios": list(scenarios)})
    cfg = vec.unwrapped.config
    dt = cfg.vehicle.control_period
    weights = M.cost_weights(cfg)
    speeds = vec.unwrapped.scenarios["speed"]
    ends = [c.length for c in vec.unwrapped.courses]
    active = np.ones(n, dtype=bool)
    last = np.zeros(n, dtype=np.int64)  # each car's last recorded step
    reasons = [""] * n
    hist: dict[str, list[np.ndarray]] = {k: [] for k in (*TRACE_KEYS, "reward")}
    actions = np.zeros((n, 2), dtype=np.float32)
    gains = None  # per-env policies of constant gains (the oracle): one call for all cars
    if len(policies) > 1 and all(hasattr(p, "episode_gains") for p in policies):
        gains = np.array([p.episode_gains() for p in policies], dtype=np.float64)
    while active.any():
        idx = np.flatnonzero(active)
        if len(policies) == 1:
            act, _ = policies[0].predict(obs[idx], deterministic=True)
        elif gains is not None:  # (the actions of each car's own predict, bit for bit)
            act = policies[0].actions(obs[idx].astype(np.float64), gains[idx, 0], gains[idx, 1])
        else:
            act = np.stack([policies[i].predict(obs[i], deterministic=True)[0] for i in idx])
        actions[idx] = np.asarray(act).reshape(len(idx), -1)
        obs, rew, term, trunc, info = vec.step(actions)
        for k in TRACE_KEYS:
            hist[k].append(info[k])
        hist["reward"].append(rew)
        for i in idx[(term | trunc)[idx]]:
            active[i] = False
            reasons[i] = REASONS[int(info["termination"][i])]
        last[idx] = len(hist["reward"]) - 1
    vec.close()
    series = {k: np.asarray(v, dtype=np.float64) for k, v in hist.items()}  # (steps, cars)
    out = []
    for i in range(n):
        d = {k: v[: last[i] + 1, i].copy() for k, v in series.items()}
        done = reasons[i] == "" and d["s"][-1] >= ends[i]
        m = M.episode_metrics(d["beta"], d["F_yx"], d["lateral_error"], d["reward"],
                              float(speeds[i]), dt, reasons[i], weights=weights,
                              completed=done)  # fmt: skip
        m["termination"] = reasons[i]
        if traces:
            d["t"] = dt * np.arange(1, len(d["beta"]) + 1)
        out.append((m, d if traces else {}))
    return out


#: The metrics of a recorded nominal evaluation that are compared within its tolerance,
#: and those that must reproduce exactly.
RECORDED_METRICS = ("cost", "rms_beta", "max_abs_beta", "drag_work", "max_abs_e_y", "return",
                    "frac_fyx_neg")  # fmt: skip
RECORDED_EXACT = ("length", "band_exit", "completed")
#: The perturbation a recorded tolerance is measured with: these seeds of :class:`UlpNoise`.
ULP_SEEDS = tuple(range(16))
#: A recorded relative tolerance is this factor times the largest relative change that the
#: perturbation seeds gave, and at least :data:`MIN_REL_TOLERANCE`.
TOLERANCE_FACTOR = 4.0
MIN_REL_TOLERANCE = 1e-6


class UlpNoise:
    """A controller that sees each observation element moved by one unit in the last place
    of float32 (up, down, or not at all, drawn from ``seed``): the size of a last-bit
    difference of the env's physics between two CPUs or two compilers."""

    def __init__(self, policy, seed: int):
        self.policy = policy
        self.rng = np.random.default_rng(seed)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        x = np.asarray(observation, dtype=np.float32)
        step = self.rng.integers(-1, 2, size=x.shape)
        x = np.where(step > 0, np.nextafter(x, np.float32(np.inf)),
                     np.where(step < 0, np.nextafter(x, np.float32(-np.inf)), x))  # fmt: skip
        return self.policy.predict(x, state, episode_start, deterministic)


def nominal_record(name: str, tolerance: bool = False) -> dict[str, Any]:
    """Deterministic metrics of a controller (``load_policy`` name) on the nominal scenario,
    the record a shipped agent's JSON keeps and the tests reproduce.

    With ``tolerance``, the record also holds ``tolerance``: per metric of
    :data:`RECORDED_METRICS` the relative tolerance a reproduction is held to, from
    :func:`nominal_spread` (a closed loop that amplifies last-bit differences gets a wide
    one, and the record says how wide)."""
    from agents.rl import policy_env_kwargs

    agent = Agent(name, name, None, policy_env_kwargs(name))
    ((m, _),) = run_episodes(agent, [None], NOMINAL_ENV)
    rec = {"env_id": NOMINAL_ENV, "deterministic": True, **_clean(m)}
    if tolerance:
        spread = nominal_spread(name, rec)
        rec["tolerance"] = {
            "rel": {k: max(MIN_REL_TOLERANCE, TOLERANCE_FACTOR * v) for k, v in spread.items()},
            "spread": spread,
            "measured_by": f"{len(ULP_SEEDS)} runs with a 1-ulp float32 noise on every "
            f"observation (experiments.evaluate.UlpNoise); tolerance = max("
            f"{MIN_REL_TOLERANCE:g}, {TOLERANCE_FACTOR:g} x the largest relative change)",
        }
    return rec


def nominal_spread(name: str, record: dict[str, Any] | None = None,
                   seeds=ULP_SEEDS) -> dict[str, float]:  # fmt: skip
    """The largest relative change of each metric of :data:`RECORDED_METRICS` from
    ``record`` (the unperturbed nominal evaluation) over runs of the controller with
    :class:`UlpNoise` of each seed. ValueError when a perturbation changes one of
    :data:`RECORDED_EXACT` (the episode's length, exit or completion)."""
    from agents import load_policy
    from agents.rl import policy_env_kwargs

    record = record or nominal_record(name)
    agent = Agent(name, name, None, policy_env_kwargs(name))
    env = gym.make(NOMINAL_ENV, **agent.env_kwargs)
    spread = dict.fromkeys(RECORDED_METRICS, 0.0)
    for seed in seeds:
        policy = UlpNoise(load_policy(name, env), seed)
        ((m, _),) = run_episodes(agent, [None], NOMINAL_ENV, policy=policy)
        for k in RECORDED_EXACT:
            if m[k] != record[k]:
                raise ValueError(f"{name}: a 1-ulp observation noise (seed {seed}) changes "
                                 f"{k} from {record[k]!r} to {m[k]!r}")  # fmt: skip
        for k in RECORDED_METRICS:
            ref = record[k]
            spread[k] = max(spread[k], abs(m[k] - ref) / max(abs(ref), 1e-300))
    env.close()
    return spread


def _clean(m: dict[str, Any]) -> dict[str, Any]:
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in m.items()}


#: Scenarios per chunk of a classical controller's episodes (:func:`episode_chunks`).
BLOCK = 25
#: What worker processes import once, in the fork server, when RL agents are evaluated
#: (torch's optimiser, built when SB3 loads a model, imports torch._dynamo).
RL_MODULES = ("torch", "torch._dynamo", "stable_baselines3")


@dataclass(frozen=True)
class Chunk:
    """Episodes evaluated together: one agent, one set, scenarios ``first`` .. of that set
    (``[None]``: the env's own default scenario), on the robustness plant ``plant``."""

    agent: Agent
    set: str
    env_id: str
    first: int
    scenarios: tuple
    plant: str | None = None
    traces: bool = False
    #: box-oracle gains tuned beforehand: cache key -> (k1r, k2r) (see :func:`_oracle_gains`)
    oracle: tuple = ()


def episode_chunks(agents: list[Agent], nominal, scenarios, plants=(), traces=True,
                   block: int = BLOCK) -> list[Chunk]:  # fmt: skip
    """Every episode of :func:`evaluate`, in its serial order, as chunks: per agent the
    nominal episode alone, then per set (the test set, each plant's) the scenarios in one
    chunk for an RL agent and in blocks of ``block`` for a classical controller."""
    out = []
    sets = [("test", None)] + [(f"plant:{p}", p) for p in plants]
    for agent in agents:
        out.append(Chunk(agent, "nominal", NOMINAL_ENV, 0, (None,), None, traces))
        size = block if agent.name in CLASSICAL else max(1, len(scenarios))
        for set_, plant in sets if scenarios else ():
            for a in range(0, len(scenarios), size):
                out.append(Chunk(agent, set_, RANDOM_ENV, a, tuple(scenarios[a : a + size]),
                                 plant, traces and plant is None))  # fmt: skip
    return out


def run_chunk(chunk: Chunk) -> tuple[list, float]:
    """The episodes of ``chunk`` (:func:`run_episodes`) and the seconds they took; in a worker
    process or a Ray task as in this process (an RL agent's with one torch thread)."""
    if chunk.oracle:
        from agents import baselines

        baselines._load_shipped_oracle()
        baselines._ORACLE_CACHE.update(dict(chunk.oracle))
    if chunk.agent.name not in CLASSICAL:
        import torch

        torch.set_num_threads(1)
    t0 = time.perf_counter()
    plant = plant_kwargs(chunk.plant) if chunk.plant else None
    runs = run_episodes(chunk.agent, list(chunk.scenarios), chunk.env_id, None, chunk.traces,
                        plant)  # fmt: skip
    return runs, time.perf_counter() - t0


def _oracle_gains(chunks: list[Chunk], pool: parallel.Workers) -> list[Chunk]:
    """Tune ``box-oracle`` on every scenario of its chunks not yet tuned (over ``pool``) and
    give each oracle chunk the gains of its scenarios."""
    from dataclasses import replace

    from agents import baselines

    oracle_chunks = [c for c in chunks if c.agent.name == "box-oracle"]
    if not oracle_chunks:
        return chunks
    todo: dict[str, tuple] = {}  # tuning configuration -> (oracle, {scenario key: scenario})
    keys: dict[int, list] = {}
    for c in oracle_chunks:
        env = gym.make(c.env_id, **c.agent.env_kwargs, **(plant_kwargs(c.plant) if c.plant else {}))
        oracle = baselines.BoxOraclePolicy(env, plant={} if c.plant else None)
        scs = []
        for sc in c.scenarios:  # the scenario as the episode's env reads it (run_episodes)
            env.reset(seed=0, options=sc) if sc else env.reset(seed=0)
            scs.append(env.unwrapped.scenario)
        env.close()
        cfg = todo.setdefault(oracle._key, (oracle, {}))
        keys[id(c)] = [(oracle._key, baselines._scenario_key(sc), oracle.seed) for sc in scs]
        for sc, k in zip(scs, keys[id(c)], strict=True):
            if k not in baselines._ORACLE_CACHE:
                cfg[1][k[1]] = sc
    for oracle, missing in todo.values():
        if missing:
            oracle.tune_many(list(missing.values()), pool.workers, mapper=pool.map)
    cache = baselines._ORACLE_CACHE
    return [replace(c, oracle=tuple((k, cache[k]) for k in keys[id(c)])) if id(c) in keys else c
            for c in chunks]  # fmt: skip


# --- compiling once, over the workers -------------------------------------------------------
#: Rough seconds each compiled entry takes from an empty cache (the plan's order, largest
#: first): the cars' reset / the single env's step, the vector env's SIMD or car-by-car step,
#: the gain scan's rollout.
_COMPILE_SECONDS = {"reset": 20.0, "simd": 10.0, "cars": 3.0, "rollout": 3.0}


def compile_task(task: tuple) -> None:
    """Compile one entry, or load it from numba's cache, without running it: ``task`` is
    (part, env id, env arguments, cars), part ``"reset"`` (the cars' reset: the single env's
    entry), ``"simd"`` / ``"cars"`` (the vector env's step) or ``"rollout"`` (the gain scan's
    compiled rollout, :class:`agents.tuning.CurveRollout`)."""
    part, env_id, kw, n = task
    if part == "rollout":
        from agents.tuning import CurveRollout

        CurveRollout(randomize=True).compile()
    elif part == "reset":
        gym.make(env_id, **kw).unwrapped.compile()
    else:
        vec = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kw)
        vec.unwrapped.compile(reset=False)
        vec.close()


def compile_plan(chunks: list[Chunk], scan: bool = True) -> list[tuple]:
    """The :func:`compile_task` tasks that ``chunks`` need first, largest first: every
    compiled entry that their envs run (each chunk's cars reset through the single env's
    entry and step through the vector env's) and, with ``scan``, the gain scan's rollout,
    each once, where numba's cache does not hold it yet. The entries compile independently
    of each other: on two workers, the first run's compile takes about half as long. Empty
    where everything is cached."""
    from agents.tuning import CurveRollout
    from fourws_gym import _cache

    tasks: dict = {}  # entry -> task
    seen: set = set()
    with _cache.quiet():  # (the envs are built to ask which entries they run)
        for c in chunks:
            kw = {**c.agent.env_kwargs, **(plant_kwargs(c.plant) if c.plant else {})}
            n = len(c.scenarios)
            key = repr((c.env_id, sorted(kw.items(), key=lambda kv: kv[0]), n))
            if key in seen:
                continue
            seen.add(key)
            vec = gym.make_vec(c.env_id, num_envs=n, vectorization_mode="vector_entry_point",
                               **kw).unwrapped  # fmt: skip
            for part, entry in vec.compiled_entries().items():
                if entry not in tasks and not _cache.is_compiled(entry):
                    tasks[entry] = (part, c.env_id, kw, n)
            vec.close()
        if scan:
            run = CurveRollout(randomize=True).env.compiled_entries(rollout=True)["rollout"]
            if not _cache.is_compiled(run):
                tasks[run] = ("rollout", None, {}, 1)
    return sorted(tasks.values(), key=lambda t: -_COMPILE_SECONDS[t[0]])


def evaluate(
    agents: list[Agent],
    n_test: int = N_TEST,
    test_seed: int = TEST_SEED,
    traces: bool = True,
    plants: tuple[str, ...] = (),
    log=print,
    workers: int = 1,
    backend: str = "process",
    block: int = BLOCK,
) -> tuple[list[Episode], list[dict[str, Any]]]:
    """Every agent on the nominal scenario, on the test set, and on the test set of each
    plant in ``plants`` (set ``"plant:<name>"``), over ``workers`` processes or Ray tasks
    (``backend``, :mod:`experiments.parallel`; 1: this process), in chunks of ``block``
    scenarios for the classical controllers (:func:`episode_chunks`); the episodes are those
    of the serial run, in its order."""
    nominal = nominal_scenario()
    scenarios = test_scenarios(n_test, test_seed)
    chunks = episode_chunks(agents, nominal, scenarios, plants, traces, block)
    rl = any(a.name not in CLASSICAL for a in agents)
    preload = ["experiments.evaluate", *(RL_MODULES if rl else ())]
    with parallel.Workers(workers, backend, preload) as pool:
        if pool.workers > 1:  # what compiles (first run only) compiles once, over the workers
            plan = compile_plan(chunks)
            if len(plan) > 1:  # (one task: as fast where it runs)
                pool.map(compile_task, plan, costs=[_COMPILE_SECONDS[t[0]] for t in plan])
        chunks = _oracle_gains(chunks, pool)
        results = pool.map(run_chunk, chunks, costs=[len(c.scenarios) for c in chunks])
    episodes: list[Episode] = []
    seconds: dict[str, float] = {}
    for c, (runs, dt) in zip(chunks, results, strict=True):
        seconds[c.agent.name] = seconds.get(c.agent.name, 0.0) + dt
        for j, (m, tr) in enumerate(runs):
            sc = nominal if c.set == "nominal" else c.scenarios[j]
            ep = Episode(c.agent.controller, c.agent.name, c.agent.seed, c.set, c.first + j, sc,
                         m, tr)  # fmt: skip
            episodes.append(ep)
    if log:
        for name, dt in seconds.items():
            log(f"  {name:<16} {dt:6.1f} s")
    bad = [e for e in episodes if not math.isfinite(e.metrics["rms_beta"])]
    if bad and log:
        log(
            f"WARNING: {len(bad)} episode(s) with a non-finite state (the physics returned NaN): "
            + ", ".join(
                f"{e.agent}/{e.set}#{e.scenario_id} ({e.metrics['length']} steps)" for e in bad[:8]
            )
            + ("" if len(bad) <= 8 else ", ...")
            + "; they count as not completed"
        )
    return episodes, scenarios


# --- the constant-gain family ----------------------------------------------------------------
def gain_scan(scenarios: list[dict[str, Any] | None], n: int = 13) -> list[dict[str, float]]:
    """Constant k1r (k2r = 0) from -0.03 to eq 9's zero-sideslip ratio k(U) / n_steer,
    point f of ``n`` at k1r = -0.03 + f (k(U) / n_steer + 0.03) on each scenario; per point
    the mean RMS beta, drag work and J over ``scenarios`` and how many complete."""
    from agents.tuning import CurveRollout

    roll = CurveRollout(randomize=any(s is not None for s in scenarios))
    car = roll.env.params
    out = []
    for f in np.linspace(0.0, 1.0, n):
        runs = []
        for sc in scenarios:
            u = roll.cfg.course.speed if sc is None else sc["speed"]
            k9 = fourws_gym.zero_sideslip_ratio(car, u) / car.steering_ratio
            runs.append(roll.run(k1r=-0.03 + f * (k9 + 0.03), k2r=0.0, scenario=sc))
        out.append({
            "fraction": float(f),
            "k1r": float(-0.03 + f * (k9 + 0.03)),
            "rms_beta": float(np.mean([m.rms_beta for m in runs])),
            "drag_work": float(np.mean([m.drag_work for m in runs])),
            "cost": float(np.mean([m.cost for m in runs])),
            "completed": int(sum(m.completed for m in runs)),
            "max_abs_e_y": float(max(m.max_abs_e_y for m in runs)),
        })  # fmt: skip
    return out


# --- tables ----------------------------------------------------------------------------------
#: (metric, column header, scale, format) of the paired table
COLUMNS = (
    ("cost", "J", 1.0, "{:.4f}"),
    ("rms_beta", "RMS β (deg)", 180 / math.pi, "{:.3f}"),
    ("drag_work", "drag work (kJ)", 1e-3, "{:.2f}"),
    ("max_abs_beta", "max \\|β\\| (deg)", 180 / math.pi, "{:.3f}"),
    ("max_abs_e_y", "max \\|e_y\\| (m)", 1.0, "{:.3f}"),
)
REFERENCES = ("box-scheduled", "box-oracle")


def _groups(episodes: list[Episode], set_: str) -> dict[str, dict[str, dict[int, Episode]]]:
    """controller -> agent (seed) -> scenario_id -> episode, for one set."""
    out: dict[str, dict[str, dict[int, Episode]]] = {}
    for e in episodes:
        if e.set == set_:
            out.setdefault(e.controller, {}).setdefault(e.agent, {})[e.scenario_id] = e
    return out


def _done(e: Episode) -> bool:
    return bool(e.metrics["completed"]) and math.isfinite(e.metrics["cost"])


def _common(per_agent_groups) -> set[int]:
    """Scenario ids completed by every agent of every given controller."""
    sets = [
        {i for i, e in eps.items() if _done(e)}
        for per_agent in per_agent_groups
        for eps in per_agent.values()
    ]
    return set.intersection(*sets) if sets else set()


def summarize(episodes: list[Episode]) -> list[dict[str, Any]]:
    """One row per (controller, set): the completion count, then each metric's mean over the
    scenarios that every controller of the set completes (``n_paired`` of them), and J
    relative to each reference over the scenarios both complete. RL: mean and std over
    seeds of each seed's value."""
    rows = []
    sets = list(dict.fromkeys(e.set for e in episodes))
    for set_ in sets:
        groups = _groups(episodes, set_)
        common = _common(groups.values())
        for controller, per_agent in groups.items():
            n_total = len(next(iter(per_agent.values())))
            row: dict[str, Any] = {
                "controller": controller, "set": set_, "n_seeds": len(per_agent),
                "n_episodes": n_total, "n_paired": len(common),
            }  # fmt: skip
            done = [sum(_done(e) for e in eps.values()) for eps in per_agent.values()]
            row["completed"], row["completed_std"] = M.mean_std(done)
            for k, *_ in COLUMNS:
                vals = [
                    float(np.mean([eps[i].metrics[k] for i in common])) if common else math.nan
                    for eps in per_agent.values()
                ]
                row[k], row[k + "_std"] = M.mean_std(vals)
            for ref in REFERENCES:
                if ref not in groups or ref == controller:
                    continue
                pair = _common([per_agent, groups[ref]])
                ref_eps = next(iter(groups[ref].values()))
                rel = [
                    M.relative_change(
                        float(np.mean([eps[i].metrics["cost"] for i in pair])),
                        float(np.mean([ref_eps[i].metrics["cost"] for i in pair])),
                    )
                    if pair
                    else math.nan
                    for eps in per_agent.values()
                ]
                row[f"dJ_vs_{ref}"], row[f"dJ_vs_{ref}_std"] = M.mean_std(rel)
                row[f"n_pair_{ref}"] = len(pair)
            rows.append(row)
    return rows


def _cell(row, key, scale, fmt) -> str:
    v, s = row.get(key), row.get(key + "_std")
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    text = fmt.format(v * scale)
    if row["n_seeds"] > 1:
        text += " ± " + fmt.replace("+", "").format(s * scale)
    return text


SET_TITLES = {
    "nominal": "Nominal curve (U 25 m/s, R 100 m, μ 1)",
    "lane:nominal": "Nominal ISO 3888-1 lane change (80 km/h, μ 1)",
    "lane:test": "Held-out randomised lane changes (60-90 km/h, μ 0.5-1)",
    "test": "Held-out test set",
    **{f"plant:{k}": f"Test set on a plant nobody was tuned or trained on: {v}"
       for k, v in PLANT_LABELS.items()},
}  # fmt: skip


def markdown_table(rows: list[dict[str, Any]]) -> str:
    lines = []
    for set_ in dict.fromkeys(r["set"] for r in rows):
        sel = [r for r in rows if r["set"] == set_]
        n, n_pair = sel[0]["n_episodes"], sel[0]["n_paired"]
        title = SET_TITLES.get(set_, set_)
        lines.append(f"**{title}** ({n} scenario{'s' if n > 1 else ''}; metrics over the "
                     f"{n_pair} that every controller completes)")  # fmt: skip
        lines.append("")
        refs = [r for r in REFERENCES if any(x["controller"] == r for x in sel)]
        head = ["controller", "seeds", "completed", *[c[1] for c in COLUMNS]]
        head += [f"ΔJ vs {r} (paired)" for r in refs]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|")
        for r in sel:
            cells = [r["controller"], str(r["n_seeds"]),
                     _cell(r, "completed", 1.0, "{:.3g}") + f" / {r['n_episodes']}"]  # fmt: skip
            cells += [_cell(r, k, sc, f) for k, _, sc, f in COLUMNS]
            for ref in refs:
                key = f"dJ_vs_{ref}"
                cells.append("–" if key not in r else _cell(r, key, 100.0, "{:+.1f}") + " %")
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    lines.append(
        "completed: episodes that drive the whole path. J = mean over the path of "
        "w_β (β/2°)² + w_drag max(0, −F_yx)/500 N (w_β = 1, w_drag = 0.5). RL rows: mean ± "
        "std (ddof 1) over training seeds. ΔJ: relative to the reference over the scenarios "
        "both complete."
    )
    return "\n".join(lines)


def target_report(rows: list[dict[str, Any]]) -> str:
    """The study's criteria for a learned controller on the test set, each stated with its
    result: it completes every scenario; its J is at least 10 % below box-scheduled's; its
    J is within 2 % of box-oracle's (both paired over the scenarios both complete)."""
    by = {(r["controller"], r["set"]): r for r in rows}
    out = []
    for algo in ("ppo", "sac"):
        a = by.get((algo, "test"))
        if a is None:
            continue
        parts = [f"{algo}: completes {a['completed']:.3g} of {a['n_episodes']} test "
                 f"scenarios (criterion: all)"]  # fmt: skip
        for ref, crit, ok in (
            ("box-scheduled", "at least 10 % below", lambda d: d <= -0.10),
            ("box-oracle", "within 2 %", lambda d: abs(d) <= 0.02 or d < 0),
        ):
            d = a.get(f"dJ_vs_{ref}")
            if d is not None and math.isfinite(d):
                parts.append(f"J {100 * d:+.1f} ± {100 * a[f'dJ_vs_{ref}_std']:.1f} % vs {ref} "
                             f"(criterion: {crit}: {'met' if ok(d) else 'not met'})")  # fmt: skip
        out.append("; ".join(parts))
    return "\n".join(out)


# --- files -----------------------------------------------------------------------------------
def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    if not rows:
        return
    keys = list(rows[0])
    for r in rows[1:]:
        keys += [k for k in r if k not in keys]
    text = io.StringIO(newline="")
    w = csv.DictWriter(text, fieldnames=keys)
    w.writeheader()
    w.writerows(rows)
    atomic.write_text(path, text.getvalue())


def read_scenarios_csv(path: str | Path) -> list[dict[str, Any]]:
    with open(path, newline="") as f:
        return [
            {
                "speed": float(r["speed"]),
                "radius": float(r["radius"]),
                "mu": float(r["mu"]),
                "direction": int(r["direction"]),
            }
            for r in csv.DictReader(f)
        ]


def _colors(names):
    import matplotlib

    cmap = matplotlib.colormaps["tab10"]
    return {n: cmap(i % 10) for i, n in enumerate(names)}


def _style(e: Episode) -> tuple[str, float, float]:
    """Line style, width and alpha: RL seeds 0, 1, 2, ... solid, dashed, dotted ..."""
    if e.seed is None:
        return "-", 1.6, 1.0
    return ("-", "--", ":", "-.")[e.seed % 4], 1.1, 0.8


def _mark_end(ax, e: Episode, x, y, color) -> None:
    """An × at the last point of an episode that ended early (band exit, spin-out ...)."""
    if not e.metrics["completed"]:
        ax.plot(x[-1], y[-1], "x", color=color, ms=9, mew=2)


def _end_legend(ax, nominal: list[Episode], **kw) -> None:
    """The legend, with an "× episode ended early" entry when one did."""
    from matplotlib.lines import Line2D

    handles, labels = ax.get_legend_handles_labels()
    if any(not e.metrics["completed"] for e in nominal):
        handles.append(Line2D([], [], ls="", marker="x", color="k", ms=8, mew=2))
        labels.append("episode ended early")
    ax.legend(handles, labels, **kw)


def make_figures(episodes: list[Episode], rows: list[dict[str, Any]], out: Path,
                 scans: dict[str, list[dict]] | None = None) -> list[Path]:  # fmt: skip
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    controllers = list(dict.fromkeys(e.controller for e in episodes))
    col = _colors(controllers)
    nominal = [e for e in episodes if e.set == "nominal" and e.trace]
    paths = []

    def label(e):  # RL seeds: their line style (_style) is in the legend
        end = e.metrics["termination"] or "time limit"
        end = "" if e.metrics["completed"] else f" (ended: {end})"
        return e.controller + ("" if e.seed is None else f" seed {e.seed}") + end

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 7.5), sharex=True)
    for e in nominal:
        ls, lw, alpha = _style(e)
        t = e.trace["t"]
        kw = dict(color=col[e.controller], ls=ls, lw=lw, alpha=alpha)
        ax1.plot(t, np.degrees(e.trace["beta"]), label=label(e), **kw)
        ax2.plot(t, e.trace["F_yx"], **kw)
        _mark_end(ax1, e, t, np.degrees(e.trace["beta"]), col[e.controller])
        _mark_end(ax2, e, t, e.trace["F_yx"], col[e.controller])
    ax1.set_ylabel("β (deg)")
    ax2.set_ylabel("F_yx (N)")
    ax2.axhline(0.0, color="k", lw=0.6)
    ax2.set_xlabel("t (s)")
    _end_legend(ax1, nominal, fontsize=7, ncol=3)
    ax1.set_title("Nominal curve (U 25 m/s, R 100 m, μ 1); × = episode ended early")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    paths.append(_save(fig, out / "nominal_beta_fyx.png"))

    fig, ax = plt.subplots(figsize=(9, 4.5))
    for e in nominal:
        ls, lw, alpha = _style(e)
        ax.plot(e.trace["s"], e.trace["lateral_error"], color=col[e.controller], ls=ls, lw=lw,
                alpha=alpha, label=label(e))  # fmt: skip
        _mark_end(ax, e, e.trace["s"], e.trace["lateral_error"], col[e.controller])
    for y in (-1.5, 1.5):
        ax.axhline(y, color="k", ls="--", lw=0.9)
    ax.set_xlabel("s along the path (m)")
    ax.set_ylabel("e_y (m)")
    ax.set_title("Lateral error inside the ±1.5 m band, nominal curve; × = episode ended early")
    _end_legend(ax, nominal, fontsize=7, ncol=3)
    ax.grid(alpha=0.3)
    paths.append(_save(fig, out / "nominal_paths.png"))

    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    for ax, set_ in zip(axes, ("nominal", "test"), strict=True):
        groups = _groups(episodes, set_)
        common = sorted(_common(groups.values()))
        scan = (scans or {}).get(set_)
        if scan:
            ax.plot([p["drag_work"] / 1e3 for p in scan], [np.degrees(p["rms_beta"]) for p in scan],
                    "-", color="0.5", lw=1.2, marker=".", label="constant k1r (k2r = 0), "
                    "−0.03 → eq 9 ratio")  # fmt: skip
        for c, per_agent in groups.items():
            for eps in per_agent.values():
                if len(per_agent) > 1 and common:
                    x = np.mean([eps[i].metrics["drag_work"] for i in common]) / 1e3
                    y = np.degrees(np.mean([eps[i].metrics["rms_beta"] for i in common]))
                    ax.scatter(x, y, color=col[c], s=20, alpha=0.5)
        for r in rows:
            if r["set"] == set_ and math.isfinite(r["rms_beta"]):
                ax.errorbar(r["drag_work"] / 1e3, np.degrees(r["rms_beta"]),
                            xerr=r["drag_work_std"] / 1e3, yerr=np.degrees(r["rms_beta_std"]),
                            fmt="o", ms=7, color=col[r["controller"]], label=r["controller"],
                            capsize=3)  # fmt: skip
        ax.set_xlabel("drag work (kJ)")
        ax.set_ylabel("RMS β (deg)")
        title = "nominal curve" if set_ == "nominal" else "test set"
        n = len(common)
        ax.set_title(f"{title} (mean over the {n} scenario{'s' if n != 1 else ''} all complete)")
        ax.grid(alpha=0.3)
    if axes[0].get_legend_handles_labels()[0]:  # nothing to label without a test set
        axes[0].legend(fontsize=7)
    fig.suptitle("Sideslip vs drag work: lower left dominates (small dots: one RL seed)")
    paths.append(_save(fig, out / "tradeoff.png"))
    return paths


def write_frame(out: Path, controller: str = "box-scheduled", step: int = 120) -> Path:
    """A rendered frame of ``controller`` on the nominal curve after ``step`` control steps
    (the README's env picture): ``frame.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from agents import load_policy

    env = gym.make(NOMINAL_ENV, render_mode="rgb_array")
    policy = load_policy(controller, env)
    obs, _ = env.reset(seed=0)
    for _ in range(step):
        obs, *_ = env.step(policy.predict(obs)[0])
    path = out / "frame.png"
    buf = io.BytesIO()
    plt.imsave(buf, env.render(), format="png")
    atomic.write_bytes(path, buf.getvalue())
    env.close()
    return path


def write_results(episodes, scenarios, out: Path, figures: bool = True,
                  scans: dict[str, list[dict]] | None = None) -> dict[str, Any]:  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    rows = summarize(episodes)
    table = markdown_table(rows)
    target = target_report(rows)
    atomic.write_text(out / "summary.md", table + ("\n\n" + target + "\n" if target else "\n"))
    write_csv(out / "summary.csv", rows)
    write_csv(out / "episodes.csv", [e.row() for e in episodes])
    write_csv(
        out / "test_scenarios.csv",
        [{"scenario_id": i, "seed": TEST_SEED + i, **s} for i, s in enumerate(scenarios)],
    )
    for set_, scan in (scans or {}).items():
        write_csv(out / f"scan_{set_}.csv", scan)
    figs = [*make_figures(episodes, rows, out, scans), write_frame(out)] if figures else []
    return {"rows": rows, "table": table, "target": target, "figures": figs}


RESULTS_HEAD = """# Results

The study's tables as the commands write them: each section below is written by the command
it names (its `--docs DIR` writes `DIR/RESULTS.md`), never by hand. The protocol is in the
docstring of `experiments/evaluate.py`.
"""
DOCS_FIGURES = ("nominal_beta_fyx.png", "tradeoff.png", "frame.png")  # compare --docs copies


def cpu_name() -> str:
    """The CPU's model name (``/proc/cpuinfo``; else what :mod:`platform` knows)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def write_docs(docs: Path, command: str, title: str, summary: str, figures=()) -> Path:
    """Write ``summary`` (a command's ``summary.md``) as the section ``title`` of
    ``docs/RESULTS.md``, between two markers naming ``command`` (that section replaced, the
    others kept), with the CPU it ran on, and copy ``figures`` into ``docs``."""
    path = docs / "RESULTS.md"
    begin, end = (f"<!-- written by {command}: {m} -->" for m in ("begin", "end"))
    block = (f"{begin}\n## {title}\n\nWritten by `{command} --docs {docs}` on {cpu_name()} "
             "(a chattering closed loop, SAC's, carries the physics' last bits, which can differ "
             "from CPU to CPU: docs/STUDY.md).\n\n"
             f"{summary.strip()}\n{end}")  # fmt: skip
    text = path.read_text() if path.exists() else RESULTS_HEAD
    if begin in text and end in text:
        text = text[: text.index(begin)] + block + text[text.index(end) + len(end) :]
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    atomic.write_text(path, text)
    for f in figures:
        atomic.copy(f, docs / Path(f).name)
    return path


# --- command line ----------------------------------------------------------------------------
def _common_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="results", help="output folder")
    p.add_argument("--n-test", type=nonnegative_int, default=N_TEST,
                   help="held-out test scenarios (>= 0)")  # fmt: skip
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="worker processes or Ray tasks for the episodes and the box-oracle's "
                   "tunings (default: the CPU count; 1: this process); the results are "
                   "those of --workers 1")  # fmt: skip
    p.add_argument("--backend", choices=parallel.BACKENDS, default="auto",
                   help="process: worker processes; ray: Ray tasks (the 'ray' extra); auto: "
                   "ray when installed, else process")  # fmt: skip


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--controllers",
        nargs="+",
        default=list(CONTROLLERS),
        help=f"{' '.join(CONTROLLERS)}, or paths of SB3 .zip files or RLlib run folders",
    )
    p.add_argument(
        "--seeds",
        type=nonnegative_int,
        nargs="+",
        default=None,
        help="shipped RL seeds to evaluate (default: all)",
    )
    p.add_argument("--test-seed", type=nonnegative_int, default=TEST_SEED,
                   help="first test-set seed (>= 0)")  # fmt: skip
    p.add_argument("--robustness", action="store_true",
                   help="also evaluate on the perturbed plants (" + "; ".join(
                       PLANT_LABELS.values()).replace("%", "%%") + ")")  # fmt: skip
    _common_arguments(p)


def add_compare_arguments(p: argparse.ArgumentParser) -> None:
    _common_arguments(p)
    p.add_argument("--docs", default=None, metavar="DIR",
                   help="also write the tables into DIR/RESULTS.md and copy the figures "
                   "to DIR (the project's docs/: --docs docs)")  # fmt: skip


def run(args: argparse.Namespace) -> int:
    out = output_dir(args.out)
    backend = parallel.resolve_backend(args.backend)
    workers = args.workers or parallel.default_workers()
    agents = expand_controllers(args.controllers, getattr(args, "seeds", None))
    test_seed = getattr(args, "test_seed", TEST_SEED)
    plants = tuple(PLANT_LABELS) if getattr(args, "robustness", False) else ()
    t0 = time.perf_counter()
    print(
        f"Evaluating {len(agents)} agents on the nominal scenario + {args.n_test} test "
        f"scenarios (seeds {test_seed}..{test_seed + args.n_test - 1})"
        + (f" + the test set on {len(plants)} perturbed plants" if plants else "")
        + (f", over {workers} {'Ray tasks' if backend == 'ray' else 'processes'}"
           if workers > 1 else ", in one process")
    )  # fmt: skip
    episodes, scenarios = evaluate(agents, args.n_test, test_seed, plants=plants,
                                   workers=workers, backend=backend)  # fmt: skip
    scans = None
    if not args.no_figures:
        scans = {"nominal": gain_scan([None]), "test": gain_scan(scenarios) if scenarios else []}
    res = write_results(episodes, scenarios, out, figures=not args.no_figures,
                        scans=scans)  # fmt: skip
    print()
    print(res["table"])
    if res["target"]:
        print()
        print(res["target"])
    print()
    print(f"Wrote {out / 'summary.md'}, {out / 'episodes.csv'}, {out / 'test_scenarios.csv'}")
    for f in res["figures"]:
        print(f"Figure: {f}")
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


def run_compare(args: argparse.Namespace) -> int:
    """The README's main job: every shipped controller, nominal + held-out test set, and the
    test set on the perturbed plants."""
    args.controllers = list(CONTROLLERS)
    args.seeds = None
    args.test_seed = TEST_SEED
    args.robustness = True
    docs = output_dir(args.docs, "--docs") if args.docs else None
    rc = run(args)
    if docs is not None:
        out = Path(args.out)
        figs = [] if args.no_figures else [out / f for f in DOCS_FIGURES]
        path = write_docs(docs, "fourws compare", "The curve: learned vs Box-tuned rear steering",
                          (out / "summary.md").read_text(), figs)  # fmt: skip
        print(f"Wrote {path}" + (f" and copied {', '.join(DOCS_FIGURES)}" if figs else ""))
    return rc


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m experiments.evaluate", description=__doc__.split("\n")[0]
    )
    add_arguments(p)
    from experiments.checks import guarded

    return guarded(run, p.parse_args(argv))


if __name__ == "__main__":
    import sys

    sys.exit(main())
