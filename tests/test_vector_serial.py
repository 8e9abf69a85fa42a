"""The serial part of the vector env's step: the course sampling of a reset
(:func:`fourws_gym.envs.path.build_path`, which walks the segments and takes each sample's
heading from the last sample's end) gives the bits of Simpson's rule with every heading
evaluated anew by ``_psi_at``, and the vector env's stepper is public for its timing."""

import math

import gymnasium as gym
import numpy as np
import pytest
from numba import njit

from fourws_gym.compiled import stepper
from fourws_gym.envs import path, task
from fourws_gym.envs.course import DS, Course, Segment, arc, clothoid, curve_course, straight


@njit
def _reference_build_path(PATH, SB, KB, ds):
    """Every sample's three headings evaluated anew (Simpson's rule over [s, s + ds])."""
    n = min(PATH.shape[1], int(math.ceil((SB[SB.shape[0] - 1] + path.TAIL) / ds)) + 1)
    x = 0.0
    y = 0.0
    for i in range(n):
        s = i * ds
        psi = path._psi_at(s, SB, KB)
        PATH[path.PX, i] = x
        PATH[path.PY, i] = y
        PATH[path.PPSI, i] = psi
        PATH[path.PKAPPA, i] = path.kappa_at(s, SB, KB)
        pm = path._psi_at(s + 0.5 * ds, SB, KB)
        p1 = path._psi_at(s + ds, SB, KB)
        x += ds / 6.0 * (math.cos(psi) + 4.0 * math.cos(pm) + math.cos(p1))
        y += ds / 6.0 * (math.sin(psi) + 4.0 * math.sin(pm) + math.sin(p1))
    return n


COURSES = [
    curve_course(60.0, math.pi / 2),
    curve_course(247.3, math.pi / 2, direction=-1, exit_transition=20.0, exit=15.0),
    Course((straight(10.0), clothoid(7.3, 0.05), arc(0.0, -0.01), arc(33.3, -0.01))),
    Course((arc(0.0, 0.02), arc(20.0, 0.02), clothoid(10.0, 0.0), straight(0.0))),
]


@pytest.mark.parametrize("ds", [DS, 0.1, 0.37, 117.3 / 4000.0])
@pytest.mark.parametrize("course", COURSES, ids=["R60", "R247-exit", "steps", "step-at-start"])
def test_build_path_gives_the_bits_of_three_headings_per_sample(course, ds):
    SB, KB = course.breakpoints()
    cols = int(math.ceil((course.length + path.TAIL) / ds)) + 2
    got, want = np.full((2, path.N_ROWS, cols), np.nan)
    n_got = stepper.build_path(got, SB, KB, ds)
    n_want = _reference_build_path(want, SB, KB, ds)
    assert n_got == n_want == cols - 1
    if ds != DS:  # the fallback is taken: some (i - 1) ds + ds differs from i ds
        i = np.arange(1, n_got)
        assert np.any((i - 1) * ds + ds != i * ds)
    rows = [path.PX, path.PY, path.PPSI, path.PKAPPA]
    assert np.array_equal(got[rows, :n_got], want[rows, :n_got])
    assert np.all(np.isnan(got[rows, n_got:]))


def test_fill_writes_the_breakpoints_and_segment_values():
    odd = Course((Segment(np.float32(10.1), np.float32(0.01)), Segment(7, 0.01, band=2),
                  Segment(np.float64(20.3), 0.0, mu=np.float32(0.7))), band=1.2)  # fmt: skip
    for course in [*COURSES, odd]:
        PATH = np.full((path.N_ROWS, course.capacity()), np.nan)
        n = course.fill(PATH)
        SB, KB = course.breakpoints()
        band, mu = course.segment_values()
        nb = course.n_break
        assert path.PSB + 1 == path.PKB and path.PKB + 1 == path.PBAND == path.PMU - 1
        for row, want in ((path.PSB, SB), (path.PKB, KB), (path.PBAND, [*band, band[-1]]),
                          (path.PMU, [*mu, mu[-1]])):  # fmt: skip
            np.testing.assert_array_equal(PATH[row, :nb], want)
            assert np.all(np.isnan(PATH[row, max(nb, n) :]))
        np.testing.assert_array_equal(PATH[path.PX, :n], course.sample()[path.PX, :n])


def test_the_vector_envs_stepper_is_the_one_that_steps_its_cars():
    env = gym.make_vec("FourWS-CurveRandom-v0", num_envs=4,
                       vectorization_mode="vector_entry_point", simd=False)  # fmt: skip
    env.reset(seed=0)
    calls = []
    step_cars = env.stepper.step_cars
    env.stepper.step_cars = lambda a, h, info, m=None: (calls.append((a.copy(), h.copy(), m)),
                                                        step_cars(a, h, info, m))  # fmt: skip
    actions = np.linspace(-1, 1, 8).reshape(4, 2)
    env.step(actions)
    assert len(calls) == 1 and np.array_equal(calls[0][0], actions)
    assert not calls[0][1].any() and calls[0][2] is None  # (no car to restart)
    assert env.stepper.entries() == env.compiled_entries()
    env.close()


@pytest.mark.parametrize("simd", [False, True])
def test_an_autoreset_steps_info_is_the_reset_cars_row(simd):
    """NEXT_STEP: the step that restarts a car reports its reset row (s = 0, time 0, the new
    scenario's friction), reward 0 and no flags; the other steps their own step's."""
    n, limit = 3, 3
    vec = gym.make_vec("FourWS-CurveRandom-v0", num_envs=n, simd=simd, max_episode_steps=limit,
                       vectorization_mode="vector_entry_point")  # fmt: skip
    vec.reset(seed=1)
    mu_first = vec.scenarios["mu"]
    for k in range(1, limit + 2):
        _, r, te, tr, info = vec.step(np.full((n, 2), 0.3, np.float32))
        if k <= limit:
            np.testing.assert_allclose(info["episode_time"], 0.05 * k, rtol=1e-12)
            assert np.all(info["s"] > 0.0)
            np.testing.assert_array_equal(info["mu"], mu_first)
            np.testing.assert_array_equal(tr, k == limit)
    mu = vec.scenarios["mu"]
    assert not np.any(mu == mu_first)  # new scenarios drawn
    np.testing.assert_array_equal(info["mu"], mu)
    np.testing.assert_array_equal(info["s"], 0.0)
    np.testing.assert_array_equal(info["episode_time"], 0.0)
    np.testing.assert_array_equal(info["termination"], 0)
    np.testing.assert_array_equal(r, 0.0)
    assert not np.any(te | tr)
    vec.close()


def _lane_buffers(n):
    from fourws_gym.envs.base import CarBuffers, make_config
    from fourws_gym.envs.lane_change import LaneChangeScenario

    cfg = make_config(LaneChangeScenario, None, {"randomize": True})
    return CarBuffers(LaneChangeScenario(cfg, cfg.vehicle.build()), n)


def test_a_course_another_car_holds_is_copied_with_the_bits_of_its_fill(monkeypatch):
    fills = []
    fill = Course.fill
    monkeypatch.setattr(Course, "fill", lambda self, P: fills.append(self) or fill(self, P))
    shared, alone = _lane_buffers(2), _lane_buffers(1)
    fills.clear()
    left, right = (dict(shared.scenario.nominal, direction=d) for d in (1, -1))
    shared.reset_car(0, left)
    shared.reset_car(1, right)
    shared.reset_car(1, left)  # car 0 holds it: copied, not sampled
    assert len(fills) == 2
    alone.reset_car(0, right)
    alone.reset_car(0, left)  # sampled over the right course, as car 1's array was
    assert len(fills) == 4
    np.testing.assert_array_equal(shared.PATHS[1], alone.PATHS[0])
    np.testing.assert_array_equal(shared.BB[1], alone.BB[0])
    np.testing.assert_array_equal(shared.OBS[1], alone.OBS[0])
    assert shared.courses[1] is shared.courses[0]
    shared.reset_car(0, right)  # no car holds it: sampled; car 1 still holds the left one
    assert len(fills) == 5
    shared.reset_car(0, left)  # copied from car 1
    assert len(fills) == 5
    np.testing.assert_array_equal(shared.PATHS[0], alone.PATHS[0])


@pytest.mark.parametrize("simd", [False, True])
def test_the_step_neither_reads_nor_writes_a_held_car(simd):
    """``Stepper.step_cars`` with ``HOLD``: a held car's row, course array, observation and
    info column (NaN here) are left as they are, and every other car gets the bits of a step
    with no car held (a held car's SIMD lane runs an idle car), its info column its row's
    info block."""
    n, held = 40, [3, 33]  # (two blocks of 32: one held car in each)
    kw = {"num_envs": n, "simd": simd, "vectorization_mode": "vector_entry_point"}
    envs = [gym.make_vec("FourWS-CurveRandom-v0", **kw).unwrapped for _ in range(2)]
    rng = np.random.default_rng(4)
    for env in envs:
        env.reset(seed=4)
    for _ in range(5):
        a = rng.uniform(-0.3, 0.3, (n, 2))
        for env in envs:
            env.step(a)
    hold, free = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
    hold[held] = True
    ours, theirs = (env.stepper for env in envs)
    for arr in (ours.BB, ours.PATHS, ours.OBS):
        arr[held] = np.nan
    a = rng.uniform(-0.3, 0.3, (n, 2))
    info_ours, info_theirs = np.full((2, len(task.INFO_FIELDS), n), np.nan)
    ours.step_cars(a, hold, info_ours)
    theirs.step_cars(a, free, info_theirs)
    for arr in (ours.BB, ours.PATHS, ours.OBS, info_ours.T):
        assert np.all(np.isnan(arr[held]))
    others = ~hold
    for mine, want in ((ours.BB, theirs.BB), (ours.OBS, theirs.OBS), (info_ours.T, info_theirs.T)):
        assert np.array_equal(mine[others], want[others])
    # each stepped car's info column is its row's info block
    assert np.array_equal(info_theirs, theirs.BB[:, task.B_INFO : task.B_INFO_END].T)
    for env in envs:
        env.close()


def test_the_restarts_run_before_a_one_thread_step_and_an_error_in_them_stops_it():
    """NEXT_STEP: the cars that ended are held and restarted in the step's ``meanwhile``
    (on one thread before the compiled step); an error raised there propagates, the step
    not taken."""
    env = gym.make_vec("FourWS-CurveRandom-v0", num_envs=4, simd=False,
                       vectorization_mode="vector_entry_point").unwrapped  # fmt: skip
    env.reset(seed=0)
    stepper = env.stepper
    order = []
    batch = stepper.step_cars

    def boom():
        order.append("meanwhile")
        raise RuntimeError("boom")

    hold = np.array([True, False, False, False])
    before = stepper.BB.copy()
    with pytest.raises(RuntimeError, match="boom"):
        batch(np.zeros((4, 2)), hold, np.zeros((len(task.INFO_FIELDS), 4)), boom)
    assert order == ["meanwhile"] and np.array_equal(stepper.BB, before)
    env.close()
