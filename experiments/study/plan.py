"""The study's plan: the episodes of an evaluation as chunks over worker processes.

:func:`episode_chunks` cuts every episode of one family into chunks in the serial order
(per agent the nominal episode alone, then per set the scenarios: one chunk for an RL
agent, blocks of :data:`BLOCK` for a classical controller); :func:`compile_plan` lists the
compiled entries they need first; :func:`evaluate_families` runs the chunks of one or more
families over one pool (:mod:`experiments.parallel`) and assembles the episodes in the
serial order, so the files are byte for byte those of ``--workers 1``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import gymnasium as gym

import fourws_gym  # noqa: F401  (registers the envs)
from experiments import parallel
from experiments.study.family import CURVE, SETTINGS, TEST_SEED, Family, plant_kwargs
from experiments.study.family import stratum as stratum_of
from experiments.study.protocol import Agent, Episode, oracle_failure_metrics, run_episodes

#: Scenarios per chunk of a classical controller's episodes (:func:`episode_chunks`).
BLOCK = 25
#: What worker processes import once, in the fork server, when RL agents are evaluated
#: (torch's optimiser, built when SB3 loads a model, imports torch._dynamo).
RL_MODULES = ("torch", "torch._dynamo", "stable_baselines3")



@dataclass(frozen=True)
class Chunk:
    """Episodes evaluated together: one agent, one set, scenarios ``first`` .. of that set
    (``[None]``: the env's own default scenario), on the robustness plant ``plant``, of the
    family ``family`` in the information setting ``setting``."""

    agent: Agent
    set: str
    env_id: str
    first: int
    scenarios: tuple
    plant: str | None = None
    traces: bool = False
    #: box-oracle gains tuned beforehand: cache key -> (k1r, k2r) (see :func:`_oracle_gains`)
    oracle: tuple = ()
    family: str = "curve"
    setting: str = "told-mu"


def episode_chunks(agents: list[Agent], nominal, scenarios, plants=(), traces=True,
                   block: int = BLOCK, fam: Family = CURVE,
                   setting: str = "told-mu") -> list[Chunk]:  # fmt: skip
    """Every episode of one family in :func:`evaluate_families`, in its serial order, as
    chunks: per agent the nominal episode alone, then per set (the test set, each plant's)
    the scenarios in one chunk for an RL agent and in blocks of ``block`` for a classical
    controller."""
    out = []
    sets = [("test", None)] + [(f"plant:{p}", p) for p in plants]
    for agent in agents:
        out.append(Chunk(agent, "nominal", fam.nominal_env, 0, (None,), None, traces,
                         family=fam.name, setting=setting))  # fmt: skip
        size = block if agent.classical else max(1, len(scenarios))
        for set_, plant in sets if scenarios else ():
            for a in range(0, len(scenarios), size):
                out.append(Chunk(agent, set_, fam.random_env, a, tuple(scenarios[a : a + size]),
                                 plant, traces and plant is None, family=fam.name,
                                 setting=setting))  # fmt: skip
    return out


def chunk_plant(chunk: Chunk) -> dict[str, Any] | None:
    """The extra env arguments of ``chunk``'s episodes: its setting's and its plant's."""
    kw = {**SETTINGS[chunk.setting], **(plant_kwargs(chunk.plant) if chunk.plant else {})}
    return kw or None


def run_chunk(chunk: Chunk) -> tuple[list, float]:
    """The episodes of ``chunk`` (:func:`run_episodes`) and the seconds they took; in a worker
    process or a Ray task as in this process (an RL agent's with one torch thread)."""
    if chunk.oracle:
        from agents import baselines

        baselines.load_shipped_oracle()
        baselines.oracle_cache_put([(k, g) for k, g in chunk.oracle if g is not None])
    if not chunk.agent.classical:
        import torch

        torch.set_num_threads(1)
    t0 = time.perf_counter()
    plant = chunk_plant(chunk)
    # an oracle's scenario without in-band gains is an oracle failure, not driven
    drive = [j for j in range(len(chunk.scenarios))
             if not chunk.oracle or chunk.oracle[j][1] is not None]  # fmt: skip
    runs = run_episodes(chunk.agent, [chunk.scenarios[j] for j in drive], chunk.env_id, None,
                        chunk.traces, plant) if drive else []  # fmt: skip
    done = dict(zip(drive, runs, strict=True))
    runs = [done.get(j) or (oracle_failure_metrics(), {}) for j in range(len(chunk.scenarios))]
    return runs, time.perf_counter() - t0


#: Oracle cache keys of the scenarios on which its tuning found no in-band gains (this
#: process's evaluations: not tuned again).
_FAILED: set = set()


def _oracle_gains(chunks: list[Chunk], pool: parallel.Workers, log=None) -> list[Chunk]:
    """Tune ``box-oracle`` on every scenario of its chunks not yet tuned (over ``pool``) and
    give each oracle chunk the gains of its scenarios. A scenario on which no constant gains
    keep the band and its margin gets None: an oracle failure (:data:`ORACLE_FAILURE`, not
    driven; ``log`` names them)."""
    from dataclasses import replace

    from agents import baselines

    oracle_chunks = [c for c in chunks if c.agent.name == "box-oracle"]
    if not oracle_chunks:
        return chunks
    todo: dict[str, tuple] = {}  # tuning configuration -> (oracle, {scenario key: scenario})
    keys: dict[int, list] = {}
    seen: dict[tuple, dict] = {}  # every oracle scenario's cache key -> the scenario
    for c in oracle_chunks:
        env = gym.make(c.env_id, **c.agent.env_kwargs, **(chunk_plant(c) or {}))
        oracle = baselines.BoxOraclePolicy(env, plant={} if c.plant else None)
        scs = []
        for sc in c.scenarios:  # the scenario as the episode's env reads it (run_episodes)
            env.reset(seed=0, options=sc) if sc else env.reset(seed=0)
            scs.append(env.unwrapped.scenario)
        env.close()
        cfg = todo.setdefault(oracle.config_key, (oracle, {}))
        keys[id(c)] = [oracle.cache_key(sc) for sc in scs]
        for sc, k in zip(scs, keys[id(c)], strict=True):
            seen.setdefault(k, sc)
            if baselines.oracle_cache_get(k) is None and k not in _FAILED:
                cfg[1][k[1]] = sc
    for oracle, missing in todo.values():
        if missing:
            scs = list(missing.values())
            got = oracle.tune_many(scs, pool.workers, mapper=pool.map, strict=False)
            for sc, g in zip(scs, got, strict=True):
                if g is None:
                    _FAILED.add(oracle.cache_key(sc))
    untuned = [sc for k, sc in seen.items() if k in _FAILED]
    if untuned and log:
        log(f"box-oracle: no constant gains keep the band and its margin on {len(untuned)} "
            "scenario(s), reported as oracle failures: " + "; ".join(
                ", ".join(f"{k} {v:.4g}" for k, v in sc.items()) for sc in untuned[:4])
            + ("; ..." if len(untuned) > 4 else ""))  # fmt: skip
    get = baselines.oracle_cache_get
    return [replace(c, oracle=tuple((k, get(k)) for k in keys[id(c)])) if id(c) in keys else c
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
    compiled rollout, :class:`agents.tuning.TuningRollout`)."""
    part, env_id, kw, n = task
    if part == "rollout":
        from agents.tuning import TuningRollout

        TuningRollout(randomize=True).compile()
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
    from agents.tuning import TuningRollout
    from fourws_gym.compiled import stepper

    tasks: dict = {}  # entry -> task
    seen: set = set()
    with stepper.quiet():  # (the envs are built to ask which entries they run)
        for c in chunks:
            kw = {**c.agent.env_kwargs, **(chunk_plant(c) or {})}
            n = len(c.scenarios)
            key = repr((c.env_id, sorted(kw.items(), key=lambda kv: kv[0]), n))
            if key in seen:
                continue
            seen.add(key)
            vec = gym.make_vec(c.env_id, num_envs=n, vectorization_mode="vector_entry_point",
                               **kw).unwrapped  # fmt: skip
            for part, entry in vec.pending_compiles().items():
                if entry not in tasks:
                    tasks[entry] = (part, c.env_id, kw, n)
            vec.close()
        if scan:
            pending = TuningRollout(randomize=True).env.pending_compiles(rollout=True)
            if "rollout" in pending:
                tasks[pending["rollout"]] = ("rollout", None, {}, 1)
    return sorted(tasks.values(), key=lambda t: -_COMPILE_SECONDS[t[0]])


@dataclass
class Study:
    """One family's part of an evaluation: ``agents`` on its nominal scenario, on its test
    set (``scenarios``, or ``n_test`` drawn from ``test_seed``: ``Family.test_set``, a third
    above the stratum limit; their seeds in ``seeds``) and on the test set of each plant in
    ``plants``, in the information setting ``setting``."""

    fam: Family
    agents: list[Agent]
    n_test: int | None = None
    test_seed: int = TEST_SEED
    plants: tuple[str, ...] = ()
    setting: str = "told-mu"
    scenarios: list[dict[str, Any]] | None = None
    seeds: list[int] | None = None

    def draw(self) -> list[dict[str, Any]]:
        """The test set's scenarios (drawn once: ``scenarios`` and ``seeds`` filled)."""
        if self.scenarios is None:
            pairs = self.fam.test_set(self.n_test, self.test_seed)
            self.seeds = [s for s, _ in pairs]
            self.scenarios = [sc for _, sc in pairs]
        return self.scenarios


def evaluate_families(
    studies: list[Study],
    traces: bool = True,
    log=print,
    workers: int = 1,
    backend: str = "process",
    block: int = BLOCK,
) -> list[tuple[list[Episode], list[dict[str, Any]]]]:
    """The episodes of every study over one pool of ``workers`` processes or Ray tasks
    (``backend``, :mod:`experiments.parallel`; 1: this process), in chunks of ``block``
    scenarios for the classical controllers (:func:`episode_chunks`): per study (episodes,
    test scenarios), the episodes those of the serial run, in its order."""
    chunks: list[Chunk] = []
    parts = []
    for st in studies:
        if st.setting not in SETTINGS:
            raise ValueError(f"unknown information setting {st.setting!r}; valid: "
                             f"{', '.join(SETTINGS)}")  # fmt: skip
        nominal = st.fam.nominal_scenario()
        scenarios = st.draw()
        mine = episode_chunks(st.agents, nominal, scenarios, st.plants, traces, block, st.fam,
                              st.setting)  # fmt: skip
        parts.append((nominal, scenarios, len(mine)))
        chunks += mine
    rl = any(not a.classical for st in studies for a in st.agents)
    preload = ["experiments.evaluate", *(RL_MODULES if rl else ())]
    with parallel.Workers(workers, backend, preload) as pool:
        if pool.workers > 1:  # what compiles (first run only) compiles once, over the workers
            plan = compile_plan(chunks, scan=any(st.fam is CURVE for st in studies))
            if len(plan) > 1:  # (one task: as fast where it runs)
                pool.map(compile_task, plan, costs=[_COMPILE_SECONDS[t[0]] for t in plan])
        chunks = _oracle_gains(chunks, pool, log)
        results = pool.map(run_chunk, chunks, costs=[len(c.scenarios) for c in chunks])
    out = []
    at = 0
    for st, (nominal, scenarios, n_chunks) in zip(studies, parts, strict=True):
        episodes: list[Episode] = []
        seconds: dict[str, float] = {}
        strata: dict[int, str] = {}
        for c, (runs, dt) in zip(chunks[at : at + n_chunks], results[at : at + n_chunks],
                                 strict=True):  # fmt: skip
            seconds[c.agent.name] = seconds.get(c.agent.name, 0.0) + dt
            for j, (m, tr) in enumerate(runs):
                sc = nominal if c.set == "nominal" else c.scenarios[j]
                i = c.first + j
                if c.set == "nominal":
                    strat = stratum_of(st.fam.nominal_env, nominal)
                else:
                    strat = strata.get(i) or strata.setdefault(i, stratum_of(c.env_id, sc))
                episodes.append(Episode(c.agent.controller, c.agent.name, c.agent.seed, c.set, i,
                                        sc, m, tr, st.fam.name, st.setting, strat))  # fmt: skip
        at += n_chunks
        if log:
            if len(studies) > 1:
                log(f" {st.fam.name}:")
            for name, dt in seconds.items():
                log(f"  {name:<16} {dt:6.1f} s")
        bad = [e for e in episodes if e.metrics["rms_beta"] is not None
               and not math.isfinite(e.metrics["rms_beta"])]  # fmt: skip
        if bad and log:
            log(
                f"WARNING: {len(bad)} episode(s) with a non-finite state (the physics returned "
                "NaN): " + ", ".join(f"{e.agent}/{e.set}#{e.scenario_id} "
                                     f"({e.metrics['length']} steps)" for e in bad[:8])
                + ("" if len(bad) <= 8 else ", ...")
                + "; they count as not completed"
            )  # fmt: skip
        out.append((episodes, scenarios))
    return out


def evaluate(
    agents: list[Agent],
    n_test: int | None = None,
    test_seed: int = TEST_SEED,
    traces: bool = True,
    plants: tuple[str, ...] = (),
    log=print,
    workers: int = 1,
    backend: str = "process",
    block: int = BLOCK,
    fam: Family = CURVE,
    setting: str = "told-mu",
) -> tuple[list[Episode], list[dict[str, Any]]]:
    """Every agent on ``fam``'s nominal scenario, on its test set (``n_test`` scenarios,
    default the family's) and on the test set of each plant in ``plants`` (set
    ``"plant:<name>"``): :func:`evaluate_families` of one :class:`Study`."""
    ((episodes, scenarios),) = evaluate_families(
        [Study(fam, agents, n_test, test_seed, plants, setting)], traces, log, workers, backend,
        block)  # fmt: skip
    return episodes, scenarios
