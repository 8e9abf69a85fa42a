"""Evaluation over worker processes or Ray tasks (``fourws evaluate --workers N --backend``):
the same episodes, the same files, byte for byte, as in one process."""

from __future__ import annotations

import contextlib
import io
import sys
import types

import pytest

from agents import baselines
from agents.rl import shipped_agents
from experiments import evaluate as E
from experiments import parallel


def _fresh_oracle_cache(monkeypatch):
    """An empty box-oracle cache (the shipped table is loaded again on first use)."""
    monkeypatch.setattr(baselines, "_ORACLE_CACHE", {})
    monkeypatch.setattr(baselines._load_shipped_oracle, "done", False, raising=False)


def _files(tmp_path, name, **kw):
    episodes, scenarios = E.evaluate(kw.pop("agents"), log=None, **kw)
    out = tmp_path / name
    E.write_results(episodes, scenarios, out, figures=False)
    return {f: (out / f).read_bytes() for f in ("episodes.csv", "summary.csv", "summary.md")}


def test_two_workers_give_the_files_of_one(tmp_path, monkeypatch):
    names = ["2ws", "box-scheduled", "box-oracle"]
    agents = E.expand_controllers(names)
    if shipped_agents("ppo"):
        agents += E.expand_controllers(["ppo"], seeds=[0])
    # test scenarios 49 (in the oracle's shipped table) and 50 (not), the low-mu plant;
    # blocks of 1 cut the classical controllers' episodes
    kw = dict(agents=agents, n_test=2, test_seed=E.TEST_SEED + 49, plants=("low-mu",), block=1)
    _fresh_oracle_cache(monkeypatch)
    two = _files(tmp_path, "two", workers=2, backend="process", **kw)
    # the oracle's gains of the nominal curve and scenario 50 were tuned over the workers
    # (equal to the serial tunings: test_task.py) and are now in this process's cache
    import gymnasium as gym

    nominal = baselines.BoxOraclePolicy(gym.make(E.NOMINAL_ENV))._key
    for k, sc in (
        (nominal, E.nominal_scenario()),
        (baselines.default_oracle_key(), E.test_scenarios(1, E.TEST_SEED + 50)[0]),
    ):
        assert (k, baselines._scenario_key(sc), 0) in baselines._ORACLE_CACHE
    one = _files(tmp_path, "one", workers=1, **kw)
    assert two == one
    rows = one["episodes.csv"].decode().splitlines()
    assert len(rows) == 1 + len(agents) * (1 + 2 + 2)  # nominal, test set, low-mu plant


def test_chunks_keep_the_serial_order_and_split_only_classical_runs():
    agents = [E.Agent("2ws", "2ws"), E.Agent("ppo", "ppo_seed0", 0)]
    scs = [{"speed": 20.0 + i, "radius": 100.0, "mu": 1.0, "direction": 1} for i in range(5)]
    chunks = E.episode_chunks(agents, None, scs, plants=("heavy",), block=2)
    got = [(c.agent.name, c.set, c.first, len(c.scenarios), c.traces) for c in chunks]
    assert got == [
        ("2ws", "nominal", 0, 1, True),
        ("2ws", "test", 0, 2, True), ("2ws", "test", 2, 2, True), ("2ws", "test", 4, 1, True),
        ("2ws", "plant:heavy", 0, 2, False), ("2ws", "plant:heavy", 2, 2, False),
        ("2ws", "plant:heavy", 4, 1, False),
        ("ppo_seed0", "nominal", 0, 1, True), ("ppo_seed0", "test", 0, 5, True),
        ("ppo_seed0", "plant:heavy", 0, 5, False),
    ]  # fmt: skip
    assert [sc for c in chunks[1:4] for sc in c.scenarios] == scs


def test_the_compile_plan_compiles_each_entry_once(monkeypatch):
    from fourws_gym import _cache
    from fourws_gym.envs import core

    agents = E.expand_controllers(["2ws", "box"])
    scs = E.test_scenarios(20, E.TEST_SEED)
    chunks = E.episode_chunks(agents, E.nominal_scenario(), scs, plants=("calspan", "heavy"),
                              block=20)  # fmt: skip
    monkeypatch.setattr(_cache, "is_compiled", lambda dispatcher: False)  # an empty cache
    # every entry once, largest first: the cars' reset (Magic Formula, any tyre), the test
    # set's SIMD step (20 cars), the car-by-car steps (the nominal car alone; the calspan
    # plant's 20 cars), the gain scan's rollout. The heavy plant's entries are planned already.
    calspan = {"tire": "calspan"}
    assert E.compile_plan(chunks) == [
        ("reset", "FourWS-Curve-v0", {}, 1), ("reset", "FourWS-CurveRandom-v0", calspan, 20),
        ("simd", "FourWS-CurveRandom-v0", {}, 20), ("cars", "FourWS-Curve-v0", {}, 1),
        ("cars", "FourWS-CurveRandom-v0", calspan, 20), ("rollout", None, {}, 1),
    ]  # fmt: skip
    assert E.compile_plan(chunks, scan=False)[-1][0] == "cars"
    monkeypatch.setattr(_cache, "is_compiled", lambda dispatcher: True)  # all cached
    assert E.compile_plan(chunks) == []
    monkeypatch.undo()
    for task in E.compile_plan(E.episode_chunks(agents, E.nominal_scenario(), scs, block=20)):
        E.compile_task(task)
    assert E.compile_plan(E.episode_chunks(agents, E.nominal_scenario(), scs, block=20)) == []
    assert _cache.is_compiled(core.env_step_blocks) and _cache.is_compiled(core.env_step_info_mf)


def test_compile_gives_the_signature_a_run_uses():
    import gymnasium as gym
    import numpy as np

    from agents.tuning import CurveRollout
    from fourws_gym.envs import core

    env = gym.make("FourWS-Curve-v0").unwrapped
    vec = gym.make_vec("FourWS-CurveRandom-v0", num_envs=20,
                       vectorization_mode="vector_entry_point").unwrapped  # fmt: skip
    cars = gym.make_vec("FourWS-CurveRandom-v0", num_envs=2,
                        vectorization_mode="vector_entry_point").unwrapped  # fmt: skip
    roll = CurveRollout(randomize=True)
    for x in (env, vec, cars, roll):
        x.compile()
    entries = (core.env_step_info_mf, core.env_step_blocks, core.env_step_batch_mf,
               core.env_run_mf)  # fmt: skip
    before = [list(d.signatures) for d in entries]
    assert all(before)
    env.reset(seed=0)
    env.step(np.zeros(2, np.float32))
    for v in (vec, cars):
        v.reset(seed=0)
        v.step(np.zeros((v.num_envs, 2)))
    roll.run(k1r=0.0, k2r=0.0)
    assert [list(d.signatures) for d in entries] == before  # nothing compiled anew


@pytest.mark.parametrize("name", ["box", "box-scheduled", "2ws", "zero-sideslip"])
def test_classical_episodes_do_not_depend_on_their_batch(name):
    """A classical controller's episodes in blocks equal the episodes run all in one batch
    (its gains are computed row by row), which is why its runs may be cut into chunks."""
    scs = E.test_scenarios(5, E.TEST_SEED + 10)
    agent = E.Agent(name, name)
    whole = E.run_episodes(agent, scs, traces=True)
    blocks = [r for a in (0, 2, 4) for r in E.run_episodes(agent, scs[a : a + 2], traces=True)]
    for (m1, t1), (m2, t2) in zip(whole, blocks, strict=True):
        assert m1 == m2
        assert all((t1[k] == t2[k]).all() for k in t1)


def test_ordered_map_returns_the_tasks_order_on_both_backends(monkeypatch):
    tasks = list(range(7))
    costs = [1, 5, 2, 7, 3, 0, 4]
    assert parallel.ordered_map(abs, [-t for t in tasks], 2, "process", costs) == tasks
    # the Ray path, on a stand-in for Ray that runs the tasks here (in the order submitted)
    calls = []
    fake = types.SimpleNamespace(
        is_initialized=lambda: False,
        init=lambda **kw: calls.append(("init", kw["num_cpus"])),
        shutdown=lambda: calls.append(("shutdown",)),
        get=lambda ref: ref,
    )

    def remote(**opts):
        def wrap(fn):
            def submit(task):
                calls.append(("task", task))
                return fn(task)

            return types.SimpleNamespace(remote=submit)

        return wrap

    fake.remote = remote
    monkeypatch.setitem(sys.modules, "ray", fake)
    assert parallel.resolve_backend("auto") == "ray"
    assert parallel.ordered_map(abs, [-t for t in tasks], 3, "ray", costs) == tasks
    order = [c[1] for c in calls if c[0] == "task"]
    assert order == [-3, -1, -6, -4, -2, 0, -5]  # largest cost first
    assert calls[0] == ("init", 3) and calls[-1] == ("shutdown",)


def test_ray_backend_without_ray_is_a_clear_error(monkeypatch, tmp_path):
    from experiments.cli import main

    # a folder named ray on the path (Ray's /tmp/ray, run from /tmp): a namespace package
    (tmp_path / "ray").mkdir()
    monkeypatch.delitem(sys.modules, "ray", raising=False)
    monkeypatch.syspath_prepend(str(tmp_path))
    assert parallel.resolve_backend("auto") == "process"
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    assert parallel.resolve_backend("auto") == "process"
    err = io.StringIO()
    with contextlib.redirect_stderr(err), pytest.raises(SystemExit) as e:
        main(["evaluate", "--backend", "ray", "--controllers", "2ws", "--n-test", "0",
              "--out", str(tmp_path)])  # fmt: skip
    assert e.value.code == 2
    assert err.getvalue().strip().splitlines()[-1] == (
        "fourws: error: --backend ray: Ray is not installed (pip install 'fourws-gym[ray]'); "
        "--backend process runs the same tasks over worker processes"
    )
