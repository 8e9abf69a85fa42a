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
    monkeypatch.setattr(baselines.load_shipped_oracle, "done", False, raising=False)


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
    # the stratified test set from seed 49: scenario 49 (0.53 mu g, in the oracle's shipped
    # table) and 52 (0.78 mu g, not), the low-mu plant; blocks of 1 cut the classical
    # controllers' episodes
    kw = dict(agents=agents, n_test=2, test_seed=E.TEST_SEED + 49, plants=("low-mu",), block=1)
    _fresh_oracle_cache(monkeypatch)
    two = _files(tmp_path, "two", workers=2, backend="process", **kw)
    # the oracle's gains of the nominal curve and scenario 52 were tuned over the workers
    # (equal to the serial tunings: test_task.py) and are now in this process's cache
    import gymnasium as gym

    nominal = baselines.BoxOraclePolicy(gym.make(E.NOMINAL_ENV)).config_key
    for k, sc in (
        (nominal, E.nominal_scenario()),
        (baselines.default_oracle_key(), E.test_scenarios(1, E.TEST_SEED + 52)[0]),
    ):
        assert (k, baselines.scenario_key(sc), 0) in baselines._ORACLE_CACHE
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
    from fourws_gym.compiled import stepper
    from fourws_gym.envs import task

    agents = E.expand_controllers(["2ws", "box"])
    scs = E.test_scenarios(20, E.TEST_SEED)
    chunks = E.episode_chunks(agents, E.nominal_scenario(), scs, plants=("calspan", "heavy"),
                              block=20)  # fmt: skip
    monkeypatch.setattr(stepper, "is_compiled", lambda dispatcher: False)  # an empty cache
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
    monkeypatch.setattr(stepper, "is_compiled", lambda dispatcher: True)  # all cached
    assert E.compile_plan(chunks) == []
    monkeypatch.undo()
    for planned in E.compile_plan(E.episode_chunks(agents, E.nominal_scenario(), scs, block=20)):
        E.compile_task(planned)
    assert E.compile_plan(E.episode_chunks(agents, E.nominal_scenario(), scs, block=20)) == []
    assert stepper.is_compiled(task.env_step_blocks) and stepper.is_compiled(task.env_step_info_mf)


def test_compile_gives_the_signature_a_run_uses(numba_only):
    import gymnasium as gym
    import numpy as np

    from agents.tuning import TuningRollout
    from fourws_gym.envs import task

    env = gym.make("FourWS-Curve-v0").unwrapped
    vec = gym.make_vec("FourWS-CurveRandom-v0", num_envs=20,
                       vectorization_mode="vector_entry_point").unwrapped  # fmt: skip
    cars = gym.make_vec("FourWS-CurveRandom-v0", num_envs=2,
                        vectorization_mode="vector_entry_point").unwrapped  # fmt: skip
    roll = TuningRollout(randomize=True)
    for x in (env, vec, cars, roll):
        x.compile()
    entries = (task.env_step_info_mf, task.env_step_blocks, task.env_step_batch_mf,
               task.env_run_mf)  # fmt: skip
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


# --- faults: a worker that dies, a parent that is killed or interrupted ----------------------
def _kill_self(i):
    """A task whose worker dies (SIGKILL) on task 1."""
    import os
    import signal

    if i == 1:
        os.kill(os.getpid(), signal.SIGKILL)
    return i


def test_a_worker_that_dies_is_one_clear_error(capsys):
    from experiments.checks import CommandFailed, guarded

    # the worker that killed itself, or (when the pool's other worker is the one it saw die
    # first, the killed one not yet started when the pool noted its workers) that one's status
    died = r"a worker process died \(pid \d+: (killed by SIGKILL|exit status \d+)"
    with pytest.raises(CommandFailed, match=died):
        parallel.ordered_map(_kill_self, range(4), workers=2, backend="process")

    def run(_):
        return parallel.ordered_map(_kill_self, range(4), workers=2, backend="process")

    assert guarded(run, None) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fourws: error: a worker process died (pid ")


EVALUATE = [sys.executable, "-m", "experiments.cli", "evaluate", "--controllers", "2ws",
            "--n-test", "200", "--robustness", "--workers", "2", "--backend", "process",
            "--no-figures"]  # fmt: skip


def _tree() -> dict[int, int]:
    """pid -> parent pid of every process (from /proc)."""
    import os

    out = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    out[int(d)] = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                pass
    return out


def _descendants(pid: int) -> dict[int, int]:
    """Every descendant of ``pid`` -> its depth below ``pid`` (1: a child)."""
    tree, out, todo = _tree(), {}, [(pid, 0)]
    while todo:
        p, depth = todo.pop()
        for c, parent in tree.items():
            if parent == p and c not in out:
                out[c] = depth + 1
                todo.append((c, depth + 1))
    return out


def _running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _start_evaluate(tmp_path):
    """A real ``fourws evaluate`` over 2 worker processes (its own session, as a shell
    job), once both workers run: (process, its descendants)."""
    import subprocess
    import time
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    proc = subprocess.Popen([*EVALUATE, "--out", str(tmp_path / "ev")], cwd=root,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # fmt: skip
    deadline = time.monotonic() + 600  # (a cold numba cache compiles first)
    while True:
        kids = _descendants(proc.pid)
        if sum(d == 2 for d in kids.values()) >= 2:  # the fork server's two workers
            return proc, kids
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"evaluate ended or never started its workers: {proc.stderr.read()}")
        time.sleep(0.05)


def _left(pids, seconds: float = 10.0) -> list[int]:
    """Those of ``pids`` still running after ``seconds`` (then killed: the test leaves no
    process behind either)."""
    import os
    import signal
    import time

    deadline = time.monotonic() + seconds
    while any(_running(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = [p for p in pids if _running(p)]
    for p in left:
        os.kill(p, signal.SIGKILL)
    return left


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", ["SIGKILL", "SIGTERM", "SIGINT"])
def test_evaluate_leaves_no_process_behind_when_killed_or_interrupted(tmp_path, sig):
    """SIGKILL or SIGTERM to the parent, or Ctrl-C (SIGINT to the process group): within
    seconds no worker, fork server or resource tracker is left; SIGTERM and Ctrl-C end in
    one line and status 143 / 130."""
    import os
    import signal

    proc, kids = _start_evaluate(tmp_path)
    signum = getattr(signal, sig)
    if sig == "SIGINT":
        os.killpg(proc.pid, signum)
    else:
        os.kill(proc.pid, signum)
    rc = proc.wait(60)
    assert _left(kids) == []
    err = proc.stderr.read().strip().splitlines()
    if sig == "SIGKILL":
        assert rc == -signal.SIGKILL
    else:
        assert rc == 128 + signum
        assert err[-1:] == [f"fourws: interrupted ({sig})"], err
        assert not any("Traceback" in line for line in err), err
    assert not (tmp_path / "ev" / "summary.md").exists()


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_signal_while_workers_start_is_raised_after_they_have(sig):
    """Ctrl-C or SIGTERM while a worker starts (``Workers`` holds them there): nothing is
    raised inside the block, the signal's exception at its end, through the handler in place."""
    import os
    import signal

    from experiments.checks import Terminated, check_interrupted, guarded, signals_held

    steps = []

    def command(_):
        with signals_held():
            os.kill(os.getpid(), getattr(signal, sig))
            steps.append("the block ran to its end")
        steps.append("after the block")

    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    try:
        assert guarded(command, None) == 128 + getattr(signal, sig)
        assert steps == ["the block ran to its end"]  # the exception came at the block's end
        check_interrupted()  # the command's signal ended with it
        # outside guarded: Python's own Ctrl-C handler, put back after the block
        signal.signal(signal.SIGINT, signal.default_int_handler)
        with pytest.raises(KeyboardInterrupt), signals_held():
            os.kill(os.getpid(), signal.SIGINT)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(Terminated()))
        with pytest.raises(Terminated), signals_held():
            os.kill(os.getpid(), signal.SIGTERM)
    finally:
        signal.signal(signal.SIGINT, before[0])
        signal.signal(signal.SIGTERM, before[1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_evaluate_whose_worker_is_killed_fails_in_one_line(tmp_path):
    import os
    import signal

    proc, kids = _start_evaluate(tmp_path)
    worker = max(p for p, d in kids.items() if d == 2)
    os.kill(worker, signal.SIGKILL)
    rc = proc.wait(60)
    assert _left(kids) == []
    err = proc.stderr.read().strip().splitlines()
    assert rc == 1
    assert err[-1].startswith(f"fourws: error: a worker process died (pid {worker}: killed by "
                              "SIGKILL)"), err  # fmt: skip
    assert not any("Traceback" in line for line in err), err
    assert not (tmp_path / "ev" / "summary.md").exists()
