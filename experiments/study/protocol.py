"""The study's protocol: who drives what, one episode at a time, and how episodes pair.

:func:`run_episodes` drives one controller over scenarios of one env in lockstep (the native
vector env), :func:`nominal_record` is a shipped agent's recorded nominal evaluation and
:func:`summarize` reduces episodes to one row per (family, setting, set[, stratum],
controller): the completion count, each metric over the scenarios that every controller of
the set completes (paired), the same metrics over the scenarios the controller itself
completes (``own_*``) and J relative to each reference over the scenarios both complete.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import fourws_gym  # noqa: F401  (registers the envs)
from agents.rl import CLASSICAL
from experiments import metrics as M
from experiments.checks import usage_error
from experiments.study.family import CURVE, FAMILIES, Family, setting_of
from fourws_gym.envs.task import OBS_INDEX, OBS_SCALES, REASONS

NOMINAL_ENV = CURVE.nominal_env
RANDOM_ENV = CURVE.random_env
CONTROLLERS = CURVE.controllers
TRACE_KEYS = ("beta", "F_yx", "lateral_error", "s", "delta_f", "delta_r")
SCENARIO_KEYS = CURVE.scenario_keys


@dataclass
class Episode:
    """One evaluated episode: who, where (family, information setting, set, scenario), its
    metrics and (optionally) its traces."""

    controller: str
    agent: str
    seed: int | None
    set: str
    scenario_id: int
    scenario: dict[str, Any]
    metrics: dict[str, Any]
    trace: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    family: str = "curve"
    setting: str = "told-mu"
    stratum: str = ""

    def row(self) -> dict[str, Any]:
        fam = FAMILIES[self.family]
        return {
            "controller": self.controller,
            "agent": self.agent,
            "seed": "" if self.seed is None else self.seed,
            "set": self.set,
            "scenario_id": self.scenario_id,
            **{fam.units.get(k, k): self.scenario[k] for k in fam.scenario_keys},
            **{M.UNITS.get(k, k): v for k, v in self.metrics.items()},
            "family": self.family,
            "setting": self.setting,
            "stratum": self.stratum,
        }


# --- controllers -----------------------------------------------------------------------------
@dataclass
class Agent:
    controller: str  # table label: box, 2ws, zero-sideslip, ppo, sac, or a file stem
    name: str  # what load_policy takes
    seed: int | None = None
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    #: constant (k1r, k2r) of a controller the study tunes itself (``Family.tuned``)
    gains: tuple | None = None
    #: the information setting it was tuned or trained in (``family.SETTINGS``), where it is
    #: evaluated; None: every setting (it reads no mu)
    setting: str | None = None

    @property
    def classical(self) -> bool:
        """A classical controller (gains computed row by row, no network)."""
        return self.name in CLASSICAL or self.gains is not None

    def runs_in(self, setting: str) -> bool:
        """Whether it is evaluated in the information setting ``setting``."""
        return self.setting is None or self.setting == setting


def tune_on_nominal(fam: Family, seed: int = 0) -> dict:
    """Constant (k1r, k2r) tuned on ``fam``'s nominal scenario by the same method and budget
    as ``box`` on the curve (``box-lane`` on the lane change); RuntimeError when no gains
    keep the band."""
    from agents.tuning import TuningRollout, tune_constant

    r = tune_constant(None, seed=seed, rollout=TuningRollout(env_id=fam.nominal_env))
    if not r["success"]:
        raise RuntimeError(f"{fam.name}: no in-band constant gains: {r['message']}")
    return r


def expand_controllers(names, seeds=None, fam: Family = CURVE, log=None) -> list[Agent]:
    """Agents to evaluate: ``ppo`` / ``sac`` expand to every shipped seed (or ``seeds``),
    ``ppo_seed1`` (a name of ``agents.rl.valid_names``, in any case) is that shipped seed;
    an agent named twice is evaluated once. A name of ``fam.tuned`` (``box-lane``) is tuned
    here (:func:`tune_on_nominal`). Each agent declares its information setting
    (``Agent.setting``): an RL agent's from its recorded env arguments
    (``family.setting_of``); a classical controller runs in every setting (a scheduled
    law schedules on U and mu where mu is told and on U alone where it is hidden,
    :mod:`agents.registry`; the oracle reads its scenario)."""
    from agents import load_policy
    from agents.rl import agent_meta, policy_env_kwargs, shipped_agents, shipped_groups

    out = []
    stems = {s.lower(): s for s in shipped_agents()}
    groups = ("ppo", "sac", *shipped_groups())
    for name in names:
        key = str(name).lower()
        if key in CLASSICAL or key in groups:
            name = key
        if key in fam.tuned:
            r = tune_on_nominal(fam)
            if log:
                log(f"  {key} gains k1r {r['gains']['k1r']:+.4f}, k2r {r['gains']['k2r']:+.4f} "
                    f"(J {r['cost']:.4f} on the nominal scenario, {r['nfev']} runs)")
            out.append(Agent(key, key, gains=(r["gains"]["k1r"], r["gains"]["k2r"])))
        elif key in stems:
            stem = stems[key]
            algo, seed = stem.rsplit("_seed", 1)
            if seeds is not None and int(seed) not in seeds:
                usage_error(f"--controllers {name}: seed {seed} is not among --seeds "
                            f"{' '.join(map(str, seeds))}")  # fmt: skip
            kw = policy_env_kwargs(stem)
            out.append(Agent(algo, stem, int(seed), kw, setting=setting_of(kw)))
        elif name in CLASSICAL:
            out.append(Agent(name, name, None, policy_env_kwargs(name)))
        elif name in groups:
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
                    kw = policy_env_kwargs(stem)
                    out.append(Agent(name, stem, s, kw, setting=setting_of(kw)))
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
                load_policy(p, gym.make(fam.nominal_env, **policy_env_kwargs(p)))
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
            kw = policy_env_kwargs(p)
            out.append(Agent(label, str(p), meta.get("seed"), kw, setting=setting_of(kw)))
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
        elif agent.gains is not None:
            from agents.baselines import BoxTunedPolicy

            policy = BoxTunedPolicy(env0, gains=agent.gains)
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
    obs_keys: tuple[str, ...] = (),
) -> list[tuple[dict[str, Any], dict[str, np.ndarray]]]:
    """Run one deterministic episode per scenario (``None`` = the env's own default) in
    lockstep on the plant ``plant`` (extra env arguments); return (metrics, traces) per
    scenario. A plant-perturbed ``box-oracle`` is tuned on the nominal plant. With
    ``traces``, ``obs_keys`` (names of ``task.OBS_FIELDS``, e.g. ``e_psi``) are traced
    too, from each step's observation in physical units (float32 precision).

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
    hist: dict[str, list[np.ndarray]] = {k: [] for k in (*TRACE_KEYS, *obs_keys, "reward")}
    cols = [OBS_INDEX[k] for k in obs_keys]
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
        for k, c in zip(obs_keys, cols, strict=True):
            hist[k].append(obs[:, c].astype(np.float64) * OBS_SCALES[c])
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
                              completed=done, delta_r=d["delta_r"])  # fmt: skip
        m["termination"] = reasons[i]
        if traces:
            d["t"] = dt * np.arange(1, len(d["beta"]) + 1)
        out.append((m, d if traces else {}))
    return out


#: The termination of a ``box-oracle`` episode not driven: no constant gains keep the band
#: and its margin on the scenario (an oracle failure, never completed).
ORACLE_FAILURE = "oracle_failure"


def oracle_failure_metrics() -> dict[str, Any]:
    """The metrics of an oracle failure: not completed, no step driven, no figure of merit
    (None: an empty cell in the files)."""
    return {**dict.fromkeys((*M.METRICS, M.RATE_METRIC)), "band_exit": False,
            "completed": False, "length": 0, "time": 0.0,
            "termination": ORACLE_FAILURE}  # fmt: skip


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
    from agents.rl import nominal_env_of, policy_env_kwargs

    agent = Agent(name, name, None, policy_env_kwargs(name))
    env_id = nominal_env_of(name)  # (the nominal scenario of the agent's family)
    ((m, _),) = run_episodes(agent, [None], env_id)
    rec = {"env_id": env_id, "deterministic": True, **_clean(m)}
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
    from agents.rl import nominal_env_of, policy_env_kwargs

    record = record or nominal_record(name)
    agent = Agent(name, name, None, policy_env_kwargs(name))
    env_id = nominal_env_of(name)
    env = gym.make(env_id, **agent.env_kwargs)
    spread = dict.fromkeys(RECORDED_METRICS, 0.0)
    for seed in seeds:
        policy = UlpNoise(load_policy(name, env), seed)
        ((m, _),) = run_episodes(agent, [None], env_id, policy=policy)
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


# --- pairing ---------------------------------------------------------------------------------
#: (metric, column header, scale, format) of the tables (the rear-steer rate in step 4's
#: units: degrees per control step)
COLUMNS = (
    ("cost", "J", 1.0, "{:.4f}"),
    ("rms_beta", "RMS β (deg)", 180 / math.pi, "{:.3f}"),
    ("drag_work", "drag work (kJ)", 1e-3, "{:.2f}"),
    ("max_abs_beta", "max \\|β\\| (deg)", 180 / math.pi, "{:.3f}"),
    ("max_abs_e_y", "max \\|e_y\\| (m)", 1.0, "{:.3f}"),
    (M.RATE_METRIC, "δr rate RMS (deg/step)", 180 / math.pi, "{:.4f}"),
)
REFERENCES = ("box-scheduled", "box-oracle")


def _where(e: Episode) -> tuple[str, str, str]:
    return (e.family, e.setting, e.set)


def groups_of(episodes: list[Episode], where) -> dict[str, dict[str, dict[int, Episode]]]:
    """controller -> agent (seed) -> scenario_id -> episode, for one (family, setting, set)
    (or one set name: of the curve family)."""
    if isinstance(where, str):
        where = ("curve", "told-mu", where)
    out: dict[str, dict[str, dict[int, Episode]]] = {}
    for e in episodes:
        if _where(e) == where:
            out.setdefault(e.controller, {}).setdefault(e.agent, {})[e.scenario_id] = e
    return out


def is_completed(e: Episode) -> bool:
    return bool(e.metrics["completed"]) and math.isfinite(e.metrics["cost"])


def common_ids(per_agent_groups) -> set[int]:
    """Scenario ids completed by every agent of every given controller."""
    sets = [
        {i for i, e in eps.items() if is_completed(e)}
        for per_agent in per_agent_groups
        for eps in per_agent.values()
    ]
    return set.intersection(*sets) if sets else set()


def mean_over(eps: dict[int, Episode], ids, key: str) -> float:
    """The mean of metric ``key`` over the episodes ``ids`` (NaN for none, or for episodes
    recorded without that metric)."""
    vals = [eps[i].metrics.get(key, math.nan) for i in ids]
    return float(np.mean(vals)) if vals else math.nan


def summarize(episodes: list[Episode], stratum: str | None = None) -> list[dict[str, Any]]:
    """One row per (family, setting, set, controller): the completion count; each metric's
    mean over the scenarios that every controller of the set completes (``n_paired`` of
    them); the same over the scenarios the controller completes itself (``own_<metric>``);
    and J relative to each reference over the scenarios both complete. RL: mean and std
    over seeds of each seed's value. ``stratum`` (``below`` / ``above``): only the episodes
    of that stratum (a set without any gives no rows)."""

    if stratum is not None:
        episodes = [e for e in episodes if e.stratum == stratum]
    rows = []
    for where in dict.fromkeys(_where(e) for e in episodes):
        groups = groups_of(episodes, where)
        common = common_ids(groups.values())
        for controller, per_agent in groups.items():
            n_total = len(next(iter(per_agent.values())))
            row: dict[str, Any] = {
                "controller": controller, "set": where[2], "n_seeds": len(per_agent),
                "n_episodes": n_total, "n_paired": len(common),
            }  # fmt: skip
            done = [sum(is_completed(e) for e in eps.values()) for eps in per_agent.values()]
            row["completed"], row["completed_std"] = M.mean_std(done)
            for k, *_ in COLUMNS:
                vals = [mean_over(eps, common, k) for eps in per_agent.values()]
                row[k], row[k + "_std"] = M.mean_std(vals)
            for ref in REFERENCES:
                if ref not in groups or ref == controller:
                    continue
                pair = common_ids([per_agent, groups[ref]])
                ref_eps = next(iter(groups[ref].values()))
                rel = [
                    M.relative_change(mean_over(eps, pair, "cost"),
                                      mean_over(ref_eps, pair, "cost"))
                    if pair
                    else math.nan
                    for eps in per_agent.values()
                ]  # fmt: skip
                row[f"dJ_vs_{ref}"], row[f"dJ_vs_{ref}_std"] = M.mean_std(rel)
                row[f"n_pair_{ref}"] = len(pair)
            for k, *_ in COLUMNS:
                vals = [mean_over(eps, [i for i, e in eps.items() if is_completed(e)], k)
                        for eps in per_agent.values()]  # fmt: skip
                row["own_" + k], row["own_" + k + "_std"] = M.mean_std(vals)
            row["family"], row["setting"] = where[0], where[1]
            if stratum is not None:
                row["stratum"] = stratum
            rows.append(row)
    return rows
