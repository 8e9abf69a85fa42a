"""The ahead-of-time compiled entries (fourws_gym.compiled.aot): the same bits as numba's compiled
dispatchers, entry by entry, over whole episodes; the argument types the package passes are
the exports' signatures; a build from other sources, another compiler or CPU is refused."""

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numba as nb
import numpy as np
import pytest

import fourws_gym as F
from fourws_gym import kernel as K
from fourws_gym.compiled import aot
from fourws_gym.compiled import cache as _cache
from fourws_gym.envs import task
from fourws_gym.envs.path import N_ROWS


@pytest.fixture(scope="session")
def build_dir(pytestconfig, tmp_path_factory):
    """A folder with modules built from these sources and their record: pytest's cache
    folder's, built there now where it holds none of these sources, compiler and CPU (a
    minute or two), else kept (aot.py builds nothing where they are up to date)."""
    cache = getattr(pytestconfig, "cache", None)
    out = cache.mkdir("aot_build") if cache is not None else tmp_path_factory.mktemp("aot")
    subprocess.run([sys.executable, aot.__file__, str(out)], check=True)
    stamp = json.loads((out / aot.STAMP.name).read_text())
    assert {k: v for k, v in stamp.items() if k != "modules"} == aot.record()
    return Path(out)


@pytest.fixture(scope="module")
def built(build_dir):
    """The modules the install built (the wide one first, where the CPU has AVX-512); where
    they are not usable in this process (a source edited since the install, say), those of
    :func:`build_dir`, loaded as aot loads the install's (its record checked)."""
    modules = aot._load()
    if modules:
        return modules
    stamp, state = aot.STAMP, dict(aot._STATE)
    try:
        aot.STAMP = build_dir / aot.STAMP.name
        aot._STATE.clear()
        modules = aot._load()
        assert modules, aot.status()
    finally:
        aot.STAMP = stamp
        aot._STATE.clear()
        aot._STATE.update(state)
    return modules


def _lane_change_course():
    scn = gym.make("FourWS-LaneChange-v0").unwrapped._scn
    return scn.course(scn.nominal)


def _use(monkeypatch, modules):
    """Make aot.entry hand out ``modules``' functions (empty: numba's dispatchers)."""
    monkeypatch.setattr(aot, "_STATE", {"modules": modules, "why": "off in this test"})


def _both(monkeypatch, built, run):
    """``run()`` on the ahead-of-time entries, then on the dispatchers."""
    _use(monkeypatch, built)
    a = run()
    _use(monkeypatch, [])
    b = run()
    return a, b


def _drive_car(env_id, kw, steps=400, seed=5):
    env = gym.make(env_id, **kw).unwrapped
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    rows, out = [obs], []
    for _ in range(steps):
        a = np.array([0.3, 0.0]) + rng.uniform(-0.3, 0.3, 2)
        obs, r, term, trunc, info = env.step(a.astype(np.float32))
        rows.append(obs)
        out.append([r, info["beta"], info["F_yx"], info["lateral_error"], env._B[K.S_R]])
        if term or trunc:
            obs, _ = env.reset()
            rows.append(obs)
    return np.array(rows), np.array(out)


@pytest.mark.parametrize("env_id, kw", [
    ("FourWS-CurveRandom-v0", {}),
    ("FourWS-CurveRandom-v0", {"tire": "calspan"}),
    ("FourWS-Curve-v0", {"model": "II"}),
    ("FourWS-LaneChangeRandom-v0", {"tire": "linear"}),
    ("FourWS-CurveSplitMuRandom-v0", {"observe_mu": False}),
])  # fmt: skip
def test_the_single_env_gives_the_same_bits(monkeypatch, built, env_id, kw):
    (obs_a, out_a), (obs_b, out_b) = _both(monkeypatch, built, lambda: _drive_car(env_id, kw))
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(out_a, out_b)
    if kw.get("observe_mu") is False:  # (the compiled observation reads C's observe_mu)
        assert np.all(obs_a[:, task.OBS_INDEX["mu"]] == 1.0)
    assert np.abs(out_a[:, 4]).max() > 0.02  # (the cars turned)


@pytest.mark.parametrize("n, simd", [(3, False), (40, True)])
def test_the_vector_env_gives_the_same_bits(monkeypatch, built, n, simd):
    def run():
        vec = gym.make_vec("FourWS-CurveRandom-v0", num_envs=n, simd=simd,
                           vectorization_mode="vector_entry_point")  # fmt: skip
        assert vec.unwrapped.simd == simd
        obs, _ = vec.reset(seed=2)
        rng = np.random.default_rng(2)
        hist = [obs]
        for _ in range(250):
            obs, r, term, trunc, _ = vec.step(rng.uniform(-1, 1, (n, 2)))
            hist.append(np.column_stack([obs, r, term, trunc]))
        return np.concatenate(hist[1:]), vec.unwrapped._BB.copy()

    (h_a, b_a), (h_b, b_b) = _both(monkeypatch, built, run)
    np.testing.assert_array_equal(h_a, h_b)
    np.testing.assert_array_equal(b_a, b_b)


#: Actions of every memory layout, byte order and real dtype, and the C-ordered float64
#: array of the same values (what the compiled step reads).
ACTION_FORMS = {
    "fortran": (np.asfortranarray, lambda a: a),
    "vstack_T": (lambda a: np.vstack([a[:, 0], a[:, 1]]).T, lambda a: a),
    "strided": (lambda a: np.repeat(a, 2, axis=1)[:, ::2], lambda a: a),
    "reversed": (lambda a: a[::-1].copy()[::-1], lambda a: a),
    "big_endian": (lambda a: a.astype(">f8"), lambda a: a),
    "float32": (lambda a: a.astype(np.float32), lambda a: a.astype(np.float32).astype(float)),
    "int": (lambda a: np.rint(a).astype(np.int32), lambda a: np.rint(a)),
}


@pytest.mark.parametrize("form", ACTION_FORMS)
@pytest.mark.parametrize("n, simd", [(3, False), (40, True)])
def test_the_vector_env_reads_actions_of_any_layout_and_dtype(monkeypatch, built, form, n,
                                                              simd):  # fmt: skip
    """The ahead-of-time step reads its arguments unchecked: actions of any layout and
    real dtype give what the C-ordered float64 array of their values gives."""
    _use(monkeypatch, built)
    odd, values = ACTION_FORMS[form]
    acts = np.random.default_rng(4).uniform(-1, 1, (60, n, 2)) * (1.6 if form == "int" else 1)
    assert not odd(acts[0]).flags.c_contiguous or odd(acts[0]).dtype != np.float64
    runs = []
    for make in (odd, lambda a: np.ascontiguousarray(values(a), dtype=np.float64)):
        vec = gym.make_vec("FourWS-CurveRandom-v0", num_envs=n, simd=simd,
                           vectorization_mode="vector_entry_point")  # fmt: skip
        entry = vec.unwrapped.compiled_entries()["simd" if simd else "cars"]
        assert entry in [getattr(m, entry.__name__, None) for m in built]
        obs, _ = vec.reset(seed=3)
        hist = [obs]
        for a in acts:
            hist.append(vec.step(make(a))[0])
        runs.append(np.array(hist))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert np.abs(runs[1][-1, :, 13]).max() > 0.05  # (the rear wheels steered)


def test_the_rollout_the_course_and_simulate_give_the_same_bits(monkeypatch, built):
    from agents.tuning import TuningRollout

    def run():
        roll = TuningRollout(randomize=True)
        metrics = [roll.run(k1r=k, k2r=0.01) for k in (-0.02, 0.1)]
        course = _lane_change_course()
        path = np.zeros((N_ROWS, course.capacity()))
        n = course.fill(path)
        res = F.simulate(F.VehicleParams.reference(), model="III", speed=25.0, t_end=2.0,
                         delta_f=lambda t: 0.03 * np.clip(t, 0, 1), dt=0.005)  # fmt: skip
        return metrics, n, path, res

    (m_a, n_a, p_a, r_a), (m_b, n_b, p_b, r_b) = _both(monkeypatch, built, run)
    assert m_a == m_b and m_a[0].cost != m_a[1].cost
    assert n_a == n_b > 100
    np.testing.assert_array_equal(p_a, p_b)
    for name in ("beta", "r", "a_y", "F_yx", "Fz", "X", "Y"):
        np.testing.assert_array_equal(getattr(r_a, name), getattr(r_b, name))


def test_the_callers_pass_the_exports_argument_types(monkeypatch):
    """What the package passes each export is exactly its signature's types (the
    ahead-of-time functions do not check them, as numba's dispatchers do)."""
    from agents.tuning import TuningRollout

    sigs = aot._signatures()
    seen = {}
    real_entry = aot.entry

    def recording(dispatcher):
        fn = real_entry(dispatcher)
        py = dispatcher.py_func
        if (py.__module__, py.__name__) not in aot.EXPORTS:
            return fn

        def call(*args):
            seen.setdefault(py.__name__, set()).add(tuple(nb.typeof(a) for a in args))
            return fn(*args)

        return call

    monkeypatch.setattr(aot, "entry", recording)
    for kw in ({}, {"tire": "calspan"}):
        env = gym.make("FourWS-CurveRandom-v0", **kw)
        env.reset(seed=0)
        env.step(np.zeros(2, np.float32))
        for n, simd in ((2, False), (33, None)):  # (None: SIMD blocks for MF tyres)
            vec = gym.make_vec("FourWS-CurveRandom-v0", num_envs=n, simd=simd,
                               vectorization_mode="vector_entry_point", **kw)  # fmt: skip
            vec.reset(seed=0)
            vec.step(np.zeros((n, 2), np.float32))
            for odd, _ in ACTION_FORMS.values():  # (any layout and dtype: C-ordered float64)
                vec.step(odd(np.full((n, 2), 0.5)))
        TuningRollout(randomize=True, **kw).run(k1r=0.05)
    F.simulate(F.VehicleParams.reference(), speed=20, delta_f=0.01, t_end=0.1)
    for signal in (lambda t: np.asfortranarray(0.01 * t), lambda t: (0.01 * t.T).T,
                   lambda t: (0.01 * t).astype(">f8"), lambda t: np.float32(0.01) * t):  # fmt: skip
        F.simulate(F.VehicleParams.reference(), speed=20, delta_f=signal, t_end=0.1)
    names = {name: kind for (_, name), kind in aot.EXPORTS.items()}
    assert set(seen) == set(names)
    for name, types in seen.items():
        assert types == {sigs[names[name]].args}, name


def test_each_export_is_compiled_with_its_dispatchers_flags():
    """pycc compiles every export with the flags numba's JIT compiles its dispatcher with
    (its error model, fastmath, reference counting: the same code), not pycc's one set for
    all; only the SIMD step releases the GIL (the vector env's threads)."""
    import importlib

    from numba.core.compiler import Flags

    pycc = Flags()  # (what pycc's build sets: no machine code yet, reference counting on)
    pycc.no_compile, pycc.nrt = True, True
    assert aot.NOGIL == (("fourws_gym.envs.task", "env_step_blocks"),)
    for module, fn in aot.EXPORTS:
        dispatcher = getattr(importlib.import_module(module), fn)
        nogil = (module, fn) in aot.NOGIL
        jit = dispatcher.targetdescr.options.parse_as_flags(Flags(), dispatcher.targetoptions)
        got = aot.export_flags(pycc, dispatcher, nogil)
        assert got.values() == dict(jit.values(), no_compile=True, release_gil=nogil), fn
    step = aot.export_flags(pycc, task.env_step_info_mf, False)
    assert step.error_model == "numpy" and not step.nrt and not step.release_gil
    assert aot.export_flags(pycc, K.integrate, False).nrt  # (it allocates its work array)
    assert aot.export_flags(pycc, task.env_step_blocks, True).release_gil


def test_an_entry_not_exported_is_the_dispatcher_itself():
    assert aot.entry(task.env_step_blocks_threads) is task.env_step_blocks_threads
    assert aot.entry(K.step_batch) is K.step_batch


def test_ahead_of_time_entries_count_as_compiled(monkeypatch, built, capsys):
    _use(monkeypatch, built)
    fn = aot.entry(task.env_step_info_mf)
    assert fn is built[-1].env_step_info_mf and aot.status().startswith("ahead-of-time compiled")
    assert aot.entry(task.env_step_blocks) is built[0].env_step_blocks  # (the wide one's)
    assert _cache.is_compiled(fn)
    assert not _cache.first_compile_notice(fn, "the env's step", 20)
    env = gym.make("FourWS-Curve-v0").unwrapped
    assert env.compiled_entries()["reset"] is fn and env.pending_compiles(rollout=True) == {}
    env.compile()  # (nothing to compile: returns)
    assert capsys.readouterr().err == ""


def test_a_build_for_anything_else_is_refused(monkeypatch, tmp_path):
    stamp = tmp_path / aot.STAMP.name
    monkeypatch.setattr(aot, "STAMP", stamp)

    def status():
        monkeypatch.setattr(aot, "_STATE", {})
        return aot.status()

    assert "not built" in status() and aot.entry(task.env_run_mf) is task.env_run_mf
    module = {aot.MODULE: {"file": f"{aot.MODULE}.so", "sha256": "0" * 64}}
    now = {**aot.record(), "modules": module}
    for key, value in (("sources", {**now["sources"], "kernel.py": "0" * 64}),
                       ("numba", "0.1"), ("cpu", "i486"), ("exports", "edited")):  # fmt: skip
        stamp.write_text(json.dumps({**now, key: value}))
        assert f"built from other {key} than this process's" in status(), key
        assert aot.entry(task.env_step_info_mf) is task.env_step_info_mf
    stamp.write_text("{not json")
    assert "invalid record _aot.json (not JSON: " in status()
    monkeypatch.setenv("FOURWS_AOT", "0")
    stamp.write_text(json.dumps(now))
    assert status() == ("ahead-of-time compiled entries not in use: turned off (FOURWS_AOT=0); "
                        "numba compiles them")  # fmt: skip


def test_a_course_fills_only_an_array_the_compiled_code_reads():
    course = _lane_change_course()
    ok = np.zeros((N_ROWS, course.capacity()))
    assert course.fill(ok) > 0
    read_only = np.zeros_like(ok)
    read_only.flags.writeable = False
    raw = bytearray(ok.nbytes + 1)
    unaligned = np.frombuffer(raw, np.float64, ok.size, 1).reshape(ok.shape)
    assert not unaligned.flags.aligned and unaligned.flags.c_contiguous
    for bad in (ok.astype(np.float32), np.asfortranarray(ok), ok[:, : course.capacity() - 1],
                np.zeros((N_ROWS + 1, course.capacity())), ok.tolist(), ok.astype(">f8"),
                read_only, unaligned):  # fmt: skip
        with pytest.raises(ValueError, match="PATH must be a writable, aligned, C-ordered "
                                             "float64 array of shape"):  # fmt: skip
            course.fill(bad)
    assert not read_only.any() and not any(raw)  # (nothing written)


@pytest.mark.parametrize("n, threads", [(0, 1), (3, 1), (33, 1), (70, 2)])  # n 0: single
def test_envs_holding_ahead_of_time_entries_pickle_and_copy(monkeypatch, built, n, threads):
    import copy
    import pickle

    _use(monkeypatch, built)
    if n == 0:
        env = gym.make("FourWS-Curve-v0").unwrapped
        env.reset(seed=1)
        act = np.full(2, 0.2, np.float32)
    else:
        env = gym.make_vec("FourWS-CurveRandom-v0", num_envs=n, num_threads=threads,
                           vectorization_mode="vector_entry_point").unwrapped  # fmt: skip
        env.reset(seed=1)
        act = np.full((n, 2), 0.2)
    for clone in (pickle.loads(pickle.dumps(env)), copy.deepcopy(env)):
        np.testing.assert_array_equal(clone.step(act)[0], copy.deepcopy(env).step(act)[0])
        assert clone.compiled_entries() == env.compiled_entries()  # (chosen anew: the same)
        if threads > 1:  # (its own pool, over its own arrays)
            ours, theirs = clone._stepper, env._stepper
            assert ours._pool is not theirs._pool and ours._parts[0][0][0].base is clone._BB


def test_threads_on_the_ahead_of_time_step_give_one_threads_bits(monkeypatch, built):
    """num_threads > 1 with the ahead-of-time SIMD step: contiguous runs of blocks on
    Python threads (the step releases the GIL), the bits of one thread."""
    _use(monkeypatch, built)
    runs = {}
    for threads in (1, 3):
        vec = gym.make_vec("FourWS-CurveRandom-v0", num_envs=100, num_threads=threads,
                           vectorization_mode="vector_entry_point").unwrapped  # fmt: skip
        if threads > 1:  # 4 blocks: runs of 2, 1 and 1 (the last one 4 cars)
            parts, pool = vec._stepper._parts, vec._stepper._pool
            assert [(lo, hi) for _, lo, hi in parts] == [(0, 64), (64, 96), (96, 100)]
            assert pool is not None and vec.compiled_entries()["simd"] is aot.entry(
                task.env_step_blocks)  # fmt: skip
        obs, _ = vec.reset(seed=9)
        rng = np.random.default_rng(9)
        hist = [obs]
        for _ in range(200):
            obs, r, term, trunc, _ = vec.step(rng.uniform(-1, 1, (100, 2)))
            hist.append(np.column_stack([obs, r, term, trunc]))
        runs[threads] = np.concatenate(hist[1:])
        if threads > 1:
            vec.close()
            with pytest.raises(RuntimeError, match="shutdown"):
                vec.step(np.zeros((100, 2)))
    np.testing.assert_array_equal(runs[1], runs[3])


def test_the_blocks_split_follows_the_restarts_and_changes_no_bit(monkeypatch, built):
    """Two threads on the ahead-of-time SIMD step: the calling thread restarts the cars that
    ended while the pool steps its blocks, and takes fewer blocks the more cars it restarts;
    whatever the split (forced here from none of the blocks to all), the bits of one
    thread."""
    _use(monkeypatch, built)
    n, steps = 160, 120  # 5 blocks
    runs = {}
    for label, threads, force in (("one", 1, None), ("auto", 2, None), ("none", 2, 0),
                                  ("two", 2, 2), ("all", 2, 5)):  # fmt: skip
        vec = gym.make_vec("FourWS-CurveRandom-v0", num_envs=n, num_threads=threads,
                           vectorization_mode="vector_entry_point").unwrapped  # fmt: skip
        st = vec.stepper
        if threads > 1:
            assert st._first(0) == 3 and st._first(1) == 2 and st._first(40) == 0
            if force is not None:
                monkeypatch.setattr(st, "_first", lambda held, f=force: f)
        rng = np.random.default_rng(3)
        obs, _ = vec.reset(seed=3)
        hist, ends = [obs], 0
        for _ in range(steps):
            obs, r, term, trunc, _ = vec.step(rng.uniform(-1, 1, (n, 2)))
            hist.append(np.column_stack([obs, r, term, trunc]))
            ends += int(np.count_nonzero(term | trunc))
        assert ends > 10  # (cars restarted while the pool stepped)
        if threads > 1 and force is None:
            assert set(st._splits) - {3}  # (a split other than the even one was taken)
        runs[label] = np.concatenate(hist[1:])
        vec.close()
    for label in ("auto", "none", "two", "all"):
        np.testing.assert_array_equal(runs[label], runs["one"])
