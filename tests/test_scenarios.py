"""Courses as data and the scenarios built on them: the course abstraction (any segments, a
band and a friction per segment), the ISO 3888-1 lane change, the split-mu curve, the nested
configuration and the one info builder of the single env, the vector env and SB3."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from episodes import drive
from gymnasium.utils.env_checker import check_env

import fourws_gym
from fourws_gym.envs import ENVS, task
from fourws_gym.envs.base import EPISODE_KEYS, INFO_KEYS
from fourws_gym.envs.config import EnvConfig
from fourws_gym.envs.course import Course, Segment, arc, clothoid, curve_course, s_curve, straight
from fourws_gym.envs.lane_change import LANE_WIDTH, SECTION_LENGTHS
from fourws_gym.envs.path import PPSI, PX, PY


# --- the course abstraction ------------------------------------------------------------------
def test_curve_course_has_the_paper_curves_breakpoints():
    c = curve_course(100.0, math.pi / 2, 30.0, 30.0, 0.0, 0.0, direction=1)
    SB, KB = c.breakpoints()
    assert SB.tolist() == pytest.approx([0, 30, 60, 60 + 50 * math.pi, 60 + 50 * math.pi,
                                         60 + 50 * math.pi])  # fmt: skip
    assert KB.tolist() == [0.0, 0.0, 0.01, 0.01, 0.01, 0.01]
    P = c.sample()
    # heading is exact: the clothoid turns L / (2 R), then the arc 1/R per metre
    i = np.arange(int(60.0 / c.ds), int(c.length / c.ds))
    assert P[PPSI, i] == pytest.approx(30.0 / 200.0 + (i * c.ds - 60.0) / 100.0, abs=1e-12)


def test_any_number_of_segments_with_their_own_band_and_friction():
    segs = (straight(10.0), clothoid(10.0, 0.02, band=0.5), arc(20.0, 0.02, mu=0.5),
            clothoid(10.0, -0.02), Segment(0.0, 0.01), arc(10.0, 0.01, band=2.0))  # fmt: skip
    c = Course(segs, band=1.0)
    s = np.array([5.0, 15.0, 30.0, 45.0, 55.0, 200.0])
    assert c.band_at(s).tolist() == [1.0, 0.5, 1.0, 1.0, 2.0, 2.0]
    assert c.mu_at(s).tolist() == [1.0, 1.0, 0.5, 1.0, 1.0, 1.0]
    # the curvature is linear within a clothoid and steps at a zero-length segment
    assert c.curvature([15.0, 45.0, 50.0 - 1e-9, 50.0 + 1e-9]) == pytest.approx(
        [0.01, 0.0, -0.02, 0.01], abs=1e-6
    )


def test_s_curve_shifts_by_its_offset_and_keeps_its_heading():
    for L, h in ((40.0, 3.6), (35.0, -3.4), (20.0, 0.5)):
        segs = s_curve(L, h, ramp=0.05)
        c = Course((straight(5.0), *segs, straight(5.0)))
        P = c.sample()
        i = int(round((L + 10.0) / c.ds))
        assert P[PY, i] == pytest.approx(h, abs=1e-6)
        assert P[PPSI, i] == pytest.approx(0.0, abs=1e-12)
        assert c.breakpoints()[1][-1] == 0.0


def test_course_validation_names_the_field():
    with pytest.raises(ValueError, match="segment length must be >= 0"):
        Segment(-1.0)
    with pytest.raises(ValueError, match="segment kappa_end"):
        Segment(1.0, 0.5)
    with pytest.raises(ValueError, match="segment mu \\(a factor\\) must be >= 0.05"):
        Segment(1.0, 0.0, mu=0.0)
    with pytest.raises(TypeError, match="course segments"):
        Course(())


# --- the ISO 3888-1 lane change ---------------------------------------------------------------
@pytest.fixture(scope="module")
def lane_env():
    return gym.make("FourWS-LaneChange-v0").unwrapped


def test_lane_change_follows_iso_3888_1(lane_env):
    sc = lane_env._scn
    b = lane_env.params.width
    lanes = sc.lanes(lane_env.config.course, 1)
    # lengths: lanes 15, 25, 15 m with gaps of 30 and 25 m between them
    assert [round(b1 - a1, 9) for a1, b1, _, _ in lanes] == [15.0, 25.0, 15.0]
    assert lanes[1][0] - lanes[0][1] == SECTION_LENGTHS[1] == 30.0
    assert lanes[2][0] - lanes[1][1] == SECTION_LENGTHS[3] == 25.0
    widths = [w for *_, w in lanes]
    assert widths == pytest.approx([1.1 * b + 0.25, 1.2 * b + 0.25, 1.3 * b + 0.25])
    assert LANE_WIDTH == {1: (0.25, 1.1), 3: (0.25, 1.2), 5: (0.25, 1.3)}
    right = [yc - 0.5 * w for _, _, yc, w in lanes]
    assert right[1] - right[0] == pytest.approx(3.5)  # lane 3 is offset by 3.5 m
    assert right[2] == pytest.approx(right[0])  # lane 5 in line with lane 1


def test_lane_change_cones_and_bands_keep_the_body_inside(lane_env):
    course = lane_env.course if lane_env._scenario else None
    lane_env.reset(seed=0)
    course = lane_env.course
    assert course is not None and len(course.cones) == 18  # 3 pairs in each of 3 lanes
    P = course.sample()
    b = lane_env.params.width
    for a, e, yc, w in lane_env._scn.lanes(lane_env.config.course, 1):
        s = np.arange(a + 0.25, e, 0.5)  # inside the lane
        i = np.round(s / 0.5).astype(int)
        band = course.band_at(s)
        # at every point of a lane, the car's CG anywhere within the band keeps the body
        # (width b) inside the cones
        assert np.all(np.abs(P[PY, i] - yc) + band + 0.5 * b <= 0.5 * w + 1e-9)
        assert np.all(band > 0.1)
    assert course.band_at(np.array([60.0])) == pytest.approx(1.5)  # off the lanes


def test_lane_change_2ws_completes_and_info_reports_band_and_mu():
    env = gym.make("FourWS-LaneChange-v0")
    infos = drive(env)
    assert infos[-1]["termination"] == "" and infos[-1]["s"] >= env.unwrapped.course.length
    course = env.unwrapped.course
    s = np.array([i["s"] for i in infos])
    band = np.array([i["band_half_width"] for i in infos])
    assert band == pytest.approx(course.band_at(s))
    assert {round(v, 3) for v in band} >= {1.5, round(float(course.band_at([30.0])[0]), 3)}
    assert max(abs(i["lateral_error"]) / i["band_half_width"] for i in infos) < 1.0
    assert all(i["mu"] == 1.0 for i in infos)


def test_lane_change_touching_a_cone_ends_the_episode():
    # the paper's open-loop driver does not correct: a full rear angle drifts the car out
    env = gym.make("FourWS-LaneChange-v0", action_mode="delta_r", driver="kinematic")
    infos = drive(env, action=(1.0, 0.0))
    assert infos[-1]["termination"] == "band_exit"
    assert abs(infos[-1]["lateral_error"]) > infos[-1]["band_half_width"]
    assert infos[-1]["band_half_width"] < 0.5  # inside a lane, between its cones


def test_lane_change_mirrors_for_a_right_change():
    left = drive(gym.make("FourWS-LaneChange-v0"), options={"direction": 1})
    right = drive(gym.make("FourWS-LaneChange-v0"), options={"direction": -1})
    assert len(left) == len(right)
    for a, b in zip(left, right, strict=True):
        assert a["lateral_error"] == pytest.approx(-b["lateral_error"], abs=1e-9)
        assert a["beta"] == pytest.approx(-b["beta"], abs=1e-9)


def test_lane_change_lanes_follow_the_vehicle_width():
    narrow = gym.make("FourWS-LaneChange-v0").unwrapped
    wide = gym.make("FourWS-LaneChange-v0", vehicle="vw_vanagon").unwrapped
    assert wide.params.width > narrow.params.width
    w_n = narrow._scn.lanes(narrow.config.course, 1)[0][3]
    w_w = wide._scn.lanes(wide.config.course, 1)[0][3]
    assert w_w - w_n == pytest.approx(1.1 * (wide.params.width - narrow.params.width))


def test_lane_change_random_draws_feasible_speeds_and_mu():
    env = gym.make("FourWS-LaneChangeRandom-v0").unwrapped
    kmax = env._scn._kmax
    seen = set()
    for seed in range(30):
        env.reset(seed=seed)
        sc = env.scenario
        assert 60 / 3.6 <= sc["speed"] <= 90 / 3.6 and 0.5 <= sc["mu"] <= 1.0
        assert sc["speed"] ** 2 * kmax <= 0.9 * sc["mu"] * 9.81 + 1e-9  # max_lateral_acc
        seen.add(sc["direction"])
    assert seen == {1, -1}
    env.reset(seed=3)
    a = env.scenario
    env.reset(seed=3)
    assert env.scenario == a


def test_lane_change_reset_options_are_checked():
    env = gym.make("FourWS-LaneChange-v0")
    with pytest.raises(ValueError, match="unknown reset option.*radius"):
        env.reset(options={"radius": 100.0})
    with pytest.raises(ValueError, match="exceeds what the road can carry"):
        env.reset(options={"speed": 40.0, "mu": 0.3})


def test_the_limit_share_of_the_draws_lies_above_limit_demand_and_the_rest_draws_as_before():
    """limit_share = 0 (the default) draws number for number as before; with a share, that
    share of the draws (a Bernoulli draw each) is held above limit_demand, and every draw
    stays within max_lateral_acc."""
    def demands(**kw):
        env = gym.make("FourWS-CurveRandom-v0", **kw).unwrapped
        scn = env.scenario_class(env.config, env.params)
        scs = [env.scenario_of(9_000_000 + i) for i in range(600)]
        return scs, np.array([scn.demand(sc) for sc in scs])

    plain, d0 = demands()
    same, _ = demands(limit_share=0.0, limit_demand=0.5)
    assert same == plain  # (limit_demand unused without a share)
    _, d1 = demands(limit_share=1.0)
    assert d1.min() > 0.75 and d1.max() <= 0.9 + 1e-12
    _, dq = demands(limit_share=0.25)
    p = 0.25 + 0.75 * np.mean(d0 > 0.75)  # the share, and the rest as the plain draws
    assert abs(np.mean(dq > 0.75) - p) < 4 * np.sqrt(p * (1 - p) / len(dq))
    assert dq.max() <= 0.9 + 1e-12 and np.mean(d0 > 0.75) < 0.2
    # the same seed, the same draw
    _, again = demands(limit_share=0.25)
    np.testing.assert_array_equal(dq, again)
    with pytest.raises(ValueError, match="limit_share must be 0 on the obstacle avoidance"):
        gym.make("FourWS-ObstacleAvoidanceRandom-v0", limit_share=0.25)


# --- split-mu ---------------------------------------------------------------------------------
def test_split_mu_curve_lowers_the_friction_on_its_patch_only():
    wet = drive(gym.make("FourWS-CurveSplitMu-v0"))  # (20 m/s: 0.82 of the patch's adhesion)
    dry = drive(gym.make("FourWS-Curve-v0", speed=20.0))
    arc0 = 60.0
    on = [i for i in wet if arc0 + 20.0 + 1.0 < i["s"] < arc0 + 80.0 - 1.0]
    assert on and all(i["mu"] == 0.5 for i in on)
    assert all(i["mu"] == 1.0 for i in wet if i["s"] < arc0 + 20.0 - 1.0)
    # identical until the car meets the patch, different after
    n0 = next(k for k, i in enumerate(wet) if i["mu"] < 1.0)
    assert [i["beta"] for i in wet[:n0]] == [i["beta"] for i in dry[:n0]]
    later = slice(n0 + 5, n0 + 40)
    assert max(abs(i["beta"]) for i in wet[later]) > 1.2 * max(abs(i["beta"]) for i in dry[later])


def test_the_split_mu_draws_are_bounded_by_the_patch_s_adhesion():
    """max_lateral_acc bounds the demand on the slipperiest patch: U^2/R <= 0.9 (0.5 mu) g on
    the split-mu curve, U^2/R <= 0.9 mu g on the plain one."""
    from fourws_gym.envs.config import G

    for env_id, floor in (("FourWS-CurveSplitMuRandom-v0", 0.5), ("FourWS-CurveRandom-v0", 1.0)):
        env = gym.make(env_id).unwrapped
        scn = env.scenario_class(env.config, env.params)
        assert scn.friction_floor() == floor
        draws = [env.scenario_of(k) for k in range(400)]
        d = np.array([sc["speed"] ** 2 / sc["radius"] / (sc["mu"] * floor * G) for sc in draws])
        assert d.max() <= 0.9 and d.max() > 0.85  # up to the limit, never beyond it
        np.testing.assert_allclose([scn.demand(sc) for sc in draws], d, rtol=1e-15)


def test_mu_patches_are_validated():
    with pytest.raises(ValueError, match=r"mu_patches\[0\] factor must be >= 0.05"):
        gym.make("FourWS-Curve-v0", mu_patches=((0.0, 10.0, 0.0),))
    with pytest.raises(ValueError, match=r"mu_patches\[0\] must have s_start < s_end"):
        gym.make("FourWS-Curve-v0", mu_patches=((5.0, 5.0, 0.5),))


# --- every registered id ----------------------------------------------------------------------
@pytest.mark.parametrize("env_id", sorted(ENVS))
def test_every_registered_env_passes_the_checkers(env_id):
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check(gym.make(env_id), warn=True)


@pytest.mark.parametrize("env_id", ["FourWS-LaneChangeRandom-v0", "FourWS-CurveSplitMu-v0"])
def test_vector_env_equals_single_envs(env_id):
    n = 3
    vec = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync")
    o1, _ = vec.reset(seed=7)
    o2, _ = sync.reset(seed=7)
    np.testing.assert_array_equal(o1, o2)
    rng = np.random.default_rng(0)
    fresh = np.zeros(n, dtype=bool)  # cars autoresetting this step (sync: no step info)
    for _ in range(200):
        a = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        r1 = vec.step(a)
        r2 = sync.step(a)
        for x, y in zip(r1[:4], r2[:4], strict=True):
            np.testing.assert_array_equal(x, y)
        for k in ("band_half_width", "mu", "lateral_error"):
            np.testing.assert_array_equal(r1[4][k][~fresh], r2[4][k][~fresh])
        fresh = r1[2] | r1[3]


def test_info_has_the_same_keys_in_the_single_env_vector_env_and_sb3():
    from fourws_gym.sb3 import NativeVecEnv

    env = gym.make("FourWS-LaneChange-v0")
    env.reset(seed=0)
    single = env.step(np.zeros(2, np.float32))[4]
    vec = gym.make_vec("FourWS-LaneChange-v0", num_envs=2, vectorization_mode="vector_entry_point")
    vec.reset(seed=0)
    batched = vec.step(np.zeros((2, 2), np.float32))[4]
    venv = NativeVecEnv("FourWS-LaneChange-v0", n_envs=2, seed=0)
    venv.reset()
    venv.step_async(np.zeros((2, 2), np.float32))
    sb3 = venv.step_wait()[3][0]
    keys = {"rewards", "lift_off", "termination", *INFO_KEYS, *EPISODE_KEYS}
    assert set(single) == keys
    assert keys <= set(batched)
    assert keys <= set(sb3) and set(sb3) - keys <= {"TimeLimit.truncated"}
    assert set(single["rewards"]) == set(batched["rewards"]) == set(sb3["rewards"])
    assert single["band_half_width"] == sb3["band_half_width"] == batched["band_half_width"][0]


# --- the nested configuration -----------------------------------------------------------------
def test_nested_and_flat_arguments_build_the_same_config():
    flat = gym.make("FourWS-Curve-v0", speed=20.0, driver_lag=0.15, w_rate=0.1, model="II",
                    driver="preview", vehicle="bmw_320i").unwrapped.config  # fmt: skip
    nested = gym.make("FourWS-Curve-v0", config={
        "course": {"speed": 20.0}, "driver": {"driver_lag": 0.15, "kind": "preview"},
        "reward": {"w_rate": 0.1}, "vehicle": {"model": "II", "name": "bmw_320i"},
    }).unwrapped.config  # fmt: skip
    assert flat == nested
    assert flat.course.speed == 20.0 and flat.driver.kind == "preview"
    assert flat.vehicle.model == "II" and flat.reward.w_rate == 0.1
    # flat() is the inverse of the flat arguments
    again = EnvConfig.from_kwargs(type(flat.course), type(flat.randomization), **flat.flat())
    assert again == flat


def test_config_errors_name_the_section_or_the_field():
    with pytest.raises(ValueError, match="config has no section 'drivers'"):
        gym.make("FourWS-Curve-v0", config={"drivers": {}})
    with pytest.raises(TypeError, match=r"unknown field\(s\) of config\['driver'\]: lag"):
        gym.make("FourWS-Curve-v0", config={"driver": {"lag": 0.1}})
    with pytest.raises(TypeError, match="unknown env argument.*did you mean 'driver_lag'"):
        gym.make("FourWS-Curve-v0", driver_lagg=0.1)
    with pytest.raises(TypeError, match="unknown env argument.*radius"):
        gym.make("FourWS-LaneChange-v0", radius=100.0)


def test_vehicle_argument_selects_a_shipped_car_or_a_file(tmp_path):
    van = gym.make("FourWS-Curve-v0", vehicle="vw_vanagon").unwrapped
    assert van.params == fourws_gym.VehicleParams.from_name("vw_vanagon", tire="magic")
    assert van.params.m != gym.make("FourWS-Curve-v0").unwrapped.params.m
    with pytest.raises(ValueError, match="unknown vehicle"):
        gym.make("FourWS-Curve-v0", vehicle="trabant")


def test_scenario_dicts_are_named():
    env = gym.make("FourWS-Curve-v0")
    _, info = env.reset(seed=0)
    assert info["scenario"] == {"speed": 25.0, "mu": 1.0, "direction": 1, "radius": 100.0}
    _, info = gym.make("FourWS-LaneChange-v0").reset(seed=0)
    assert info["scenario"] == {"speed": pytest.approx(80 / 3.6), "mu": 1.0, "direction": 1}


def test_time_limit_truncation_has_the_episode_statistics():
    """Gymnasium's TimeLimit wrapper truncates outside the env: the statistics so far are in
    every step's info, so they are there."""
    env = gym.make("FourWS-Curve-v0", entry=0.0, max_episode_steps=5)  # (straight into the curve)
    env.reset(seed=0)
    for _ in range(5):
        *_, te, tr, info = env.step(np.full(2, 0.5, np.float32))
    assert tr and not te
    assert info["episode_time"] == pytest.approx(0.25)
    assert info["episode_rms_beta"] > 0 and set(EPISODE_KEYS) <= set(info)


def test_cone_positions_are_on_the_ground_beside_the_path(lane_env):
    from fourws_gym.envs.base import _cone_xy

    lane_env.reset(seed=0)
    course = lane_env.course
    n = int(lane_env._B[task.B_NPATH])
    xy = _cone_xy(lane_env._PATH, n, course)
    assert xy.shape == (18, 2)
    s0, off0 = course.cones[0]
    i = int(round(s0 / course.ds))
    assert xy[0] == pytest.approx([lane_env._PATH[PX, i], lane_env._PATH[PY, i] + off0])


def test_single_and_batched_info_read_the_same_fields():
    """The single env's generated info builder and the batched one agree field by field."""
    from fourws_gym.envs.base import car_info, step_info

    values = [float(i) + 0.25 for i in range(len(task.INFO_FIELDS))]
    values[task.INFO_FIELDS.index("reason")] = 2.0  # spin_out
    values = tuple(values)
    single = step_info(values)
    batched = car_info(step_info(np.array([values, values])), 1)
    assert single == batched
    assert single["lateral_error"] == values[task.INFO_FIELDS.index("e_y")]
    assert single["mu"] == values[task.INFO_FIELDS.index("mu_road")]
    assert single["rewards"]["rate"] == values[task.INFO_FIELDS.index("rw_rate")]
    assert single["termination"] == "spin_out"


def test_gains_to_action_inverts_the_compiled_step():
    env = gym.make("FourWS-Curve-v0", k1r_range=(-0.05, 0.03), k2r_range=(-0.2, 0.1)).unwrapped
    env.reset(seed=0)
    a = env.config.actuator.gains_to_action(0.0123, -0.0456)
    env.step(np.array(a, dtype=np.float64))
    assert env._B[task.B_K1R] == pytest.approx(0.0123, rel=1e-12)
    assert env._B[task.B_K2R] == pytest.approx(-0.0456, rel=1e-12)


@pytest.mark.parametrize("env_id", [k for k in gym.registry if k.startswith("FourWS-")])
def test_scenario_of_is_the_scenario_reset_drives(env_id):
    env = gym.make(env_id).unwrapped
    for seed, options in ((0, None), (7, None), (2_000_049, None), (3, {"speed": 21.0})):
        before = env.np_random.bit_generator.state
        sc = env.scenario_of(seed, options)
        assert env.np_random.bit_generator.state == before  # the env's generator untouched
        env.reset(seed=seed, options=options)
        assert sc == env.scenario
        assert list(sc) == list(env.scenario)
    with pytest.raises(TypeError, match="seed must be an integer, got 1.5"):
        env.scenario_of(1.5)
