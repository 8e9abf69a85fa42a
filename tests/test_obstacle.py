"""The ISO 3888-2 obstacle avoidance (``FourWS-ObstacleAvoidance-v0``) and the pass-speed
search (``experiments.study.passspeed``, ``fourws compare --scenario obstacle``)."""

from __future__ import annotations

import csv

import gymnasium as gym
import numpy as np
import pytest
from episodes import drive

import fourws_gym  # noqa: F401
from experiments.study import passspeed as PS
from fourws_gym.envs.obstacle import (
    MAX_SPEED,
    SECTION_LENGTHS,
    ObstacleScenario,
    lane_centres,
    lane_widths,
)
from fourws_gym.envs.path import PPSI, PX, PY

ID = "FourWS-ObstacleAvoidance-v0"


def _scenario(**kw):
    env = gym.make(ID, **kw).unwrapped
    return env, ObstacleScenario(env.config, env.params)


# --- the course ------------------------------------------------------------------------------
def test_lane_dimensions_follow_iso_3888_2_for_the_cars_width():
    # b = 1.61 m (the reference car): 1.1 b + 0.25, b + 1, 1.3 b + 0.25 = 2.343 -> 3 m
    assert lane_widths(1.61) == pytest.approx((2.021, 2.61, 3.0), abs=1e-12)
    # lane 3's centre: 2.021/2 + 1 + 2.61/2; lane 5's: (3 - 2.021)/2
    assert lane_centres(1.61) == pytest.approx((0.0, 3.3155, 0.4895), abs=1e-12)
    assert lane_centres(1.61, -1) == pytest.approx((0.0, -3.3155, -0.4895), abs=1e-12)
    # a wider car: lane 5 = 1.3 b + 0.25 once that exceeds 3 m
    assert lane_widths(2.2) == pytest.approx((2.67, 3.2, 3.11), abs=1e-12)
    assert SECTION_LENGTHS == (12.0, 13.5, 11.0, 12.5, 12.0)


def test_lanes_on_the_ground_and_their_cones():
    env, sc = _scenario()
    c = env.config.course
    lanes = sc.lanes(c, 1)
    assert [(a, b) for a, b, _, _ in lanes] == [(20.0, 32.0), (45.5, 56.5), (69.0, 81.0)]
    right = [yc - 0.5 * w for _, _, yc, w in lanes]
    left = [yc + 0.5 * w for _, _, yc, w in lanes]
    assert right[1] - left[0] == pytest.approx(1.0)  # lane 3 1 m beyond lane 1's cones
    assert right[2] == pytest.approx(right[0])  # lanes 1 and 5 share their near side
    course = sc.course(sc.nominal)
    P = course.sample()
    s = np.arange(P.shape[1]) * course.ds
    n = int(course.length / course.ds)
    # each lane's cones: at its start, middle and end on the ground (x), beside the path
    cones = np.array(course.cones)
    assert len(cones) == 18
    x = np.interp(cones[:, 0], s[:n], P[PX, :n])
    y = np.interp(cones[:, 0], s[:n], P[PY, :n]) + cones[:, 1]
    for k, (a, b, yc, w) in enumerate(lanes):
        xs = x[6 * k : 6 * k + 6 : 2]
        assert xs == pytest.approx([a, 0.5 * (a + b), b], abs=1e-6)
        assert y[6 * k : 6 * k + 6] == pytest.approx([yc + 0.5 * w, yc - 0.5 * w] * 3, abs=1e-6)


def test_bands_keep_the_body_at_the_axles_inside_the_cones():
    for kw in ({}, {"cut": 0.4, "overlap": 1.0}, {"vehicle": "vw_vanagon"}):
        env, sc = _scenario(**kw)
        course = sc.course(sc.nominal)
        P = course.sample()
        n = int(course.length / course.ds)
        s = np.arange(n) * course.ds
        half = 0.5 * env.params.width
        tight = []
        p1 = sc.path_offsets(env.config.course, 1)[0]  # the path starts at y = 0
        for a, b, yc, w in sc.lanes(env.config.course, 1):
            yc -= p1
            i = np.flatnonzero((P[PX, :n] >= a) & (P[PX, :n] < b))  # [start, end)
            band = course.band_at(s[i])
            assert len(set(band)) == 1 and band[0] > 0
            y, psi = P[PY, i], P[PPSI, i]
            worst = -np.inf
            for e in (band, -band):  # the CG anywhere within the band
                for x in (env.params.a, -env.params.b):
                    for side in (1.0, -1.0):
                        yy = y + e + x * np.sin(psi) + side * half * np.cos(psi)
                        assert np.all(np.abs(yy - yc) <= 0.5 * w + 1e-9)
                        worst = max(worst, float(np.max(np.abs(yy - yc))))
            tight.append(worst - 0.5 * w)
        assert tight == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)  # the band is the least room
        if not kw:  # path on the centre lines, straight in the lanes: the room (w - b)/2
            bands = sorted({g.band for g in course.segments})
            assert bands == pytest.approx([0.2055, 0.5, 0.695, 1.5], abs=1e-6)  # (0.5 m steps)


def test_path_offsets_and_a_course_too_narrow():
    env, sc = _scenario(cut=0.5)
    p = sc.path_offsets(env.config.course, 1)
    assert p == pytest.approx((0.5 * 0.2055, 3.3155 - 0.25, 0.4895 + 0.3475), abs=1e-12)
    with pytest.raises(ValueError, match="lanes are too narrow for this course"):
        gym.make(ID, cut=0.9, overlap=5.0)
    with pytest.raises(ValueError, match="cut must be <= 0.9"):
        gym.make(ID, cut=1.0)


def test_speeds_up_to_40_m_s_are_accepted_and_above_refused():
    env = gym.make(ID)
    for mu in (1.0, 0.3):  # no steady lateral-acceleration rule
        _, info = env.reset(options={"speed": MAX_SPEED, "mu": mu, "direction": -1})
        assert info["scenario"] == {"speed": 40.0, "mu": mu, "direction": -1}
    with pytest.raises(ValueError, match=r"options: speed must be <= 40 m/s on the obstacle "
                                         r"avoidance \(the pass-speed search's range\), got 40.5"):
        env.reset(options={"speed": 40.5})
    with pytest.raises(ValueError, match="speed must be <= 40"):
        gym.make(ID, speed=41.0)
    with pytest.raises(ValueError, match=r"speed_range\[1\] must be <= 40"):
        gym.make("FourWS-ObstacleAvoidanceRandom-v0", speed_range=(10.0, 41.0))


def test_random_variant_draws_speed_and_mu_uniformly_without_rejection():
    env = gym.make("FourWS-ObstacleAvoidanceRandom-v0").unwrapped
    draws = [env.scenario_of(seed) for seed in range(200)]
    v = np.array([d["speed"] for d in draws])
    mu = np.array([d["mu"] for d in draws])
    assert v.min() >= 40 / 3.6 and v.max() <= 80 / 3.6 and v.max() > 75 / 3.6
    assert mu.min() >= 0.5 and mu.max() <= 1.0
    assert {d["direction"] for d in draws} == {1, -1}
    assert draws[3] == env.scenario_of(3)


def test_2ws_passes_at_40_km_h_and_touches_lane_3s_cones_at_65():
    env = gym.make(ID)
    slow = drive(env, options={"speed": 40 / 3.6})
    assert slow[-1]["termination"] == "" and slow[-1]["s"] >= env.unwrapped.course.length
    fast = drive(env, options={"speed": 65 / 3.6})
    assert fast[-1]["termination"] == "band_exit"
    assert fast[-1]["band_half_width"] == pytest.approx(0.5, abs=1e-6)  # lane 3: (b + 1 - b)/2


def test_right_change_mirrors_the_left():
    left = drive(gym.make(ID), options={"direction": 1})
    right = drive(gym.make(ID), options={"direction": -1})
    assert len(left) == len(right)
    for a, b in zip(left, right, strict=True):
        assert a["lateral_error"] == pytest.approx(-b["lateral_error"], abs=1e-9)


def test_vector_env_one_car_per_speed_equals_single_envs_bit_for_bit():
    speeds = [30 / 3.6, 55 / 3.6, 70 / 3.6]  # passes, passes, touches a cone (2WS, mu 1)
    scen = [{"speed": v, "mu": 1.0, "direction": 1} for v in speeds]
    vec = gym.make_vec(ID, num_envs=3, vectorization_mode="vector_entry_point")
    obs_v, _ = vec.reset(seed=[0] * 3, options={"scenarios": scen})
    singles = [gym.make(ID).unwrapped for _ in speeds]
    obs_s = [e.reset(seed=0, options=sc)[0] for e, sc in zip(singles, scen, strict=True)]
    np.testing.assert_array_equal(obs_v, np.stack(obs_s))
    done = np.zeros(3, dtype=bool)
    act = np.zeros((3, 2), np.float32)
    ends = set()
    while not done.all():
        o, r, te, tr, info = vec.step(act)
        for i, e in enumerate(singles):
            if done[i]:
                continue
            o1, r1, te1, tr1, info1 = e.step(act[i])
            assert np.array_equal(o[i], o1) and r[i] == r1 and te[i] == te1 and tr[i] == tr1
            for k in ("beta", "F_yx", "lateral_error", "band_half_width", "s"):
                assert info[k][i] == info1[k]
            if te1 or tr1:
                done[i] = True
                ends.add(info1["termination"])
    assert ends == {"", "band_exit"}


# --- the pass-speed search -------------------------------------------------------------------
def _counting(rule):
    calls = []

    def passes(speeds):
        calls.append(list(speeds))
        return [rule(v) for v in speeds]

    return passes, calls


def test_search_bisects_a_monotone_limit_to_a_quarter_km_h():
    passes, calls = _counting(lambda v: v <= 57.3)
    r = PS.search(passes)
    assert calls[0] == list(PS.GRID_KMH)  # the grid in one batch, then one speed a call
    assert all(len(c) == 1 for c in calls[1:])
    assert r.pass_kmh <= 57.3 < r.fail_kmh and r.fail_kmh - r.pass_kmh <= 0.25
    assert 55.0 <= r.pass_kmh and r.fail_kmh <= 60.0 and r.passes_above == ()
    assert r.evaluated[r.pass_kmh] and not r.evaluated[r.fail_kmh]


def test_search_reports_the_lowest_failure_and_passes_above_it():
    # fails on a window of speeds, passes again above it: the first failure is bisected
    rule = lambda v: v < 47.1 or 80.0 <= v <= 90.0  # noqa: E731
    r = PS.search(_counting(rule)[0])
    assert r.pass_kmh < 47.1 <= r.fail_kmh and r.fail_kmh - r.pass_kmh <= 0.25
    assert r.passes_above == (80.0, 85.0, 90.0)
    # a window narrower than the grid's step is not seen: the grid finds what it finds
    r = PS.search(_counting(lambda v: not 61.0 < v < 63.0)[0])
    assert r.pass_kmh == 140.0 and r.fail_kmh is None
    r = PS.search(_counting(lambda v: False)[0])
    assert r.pass_kmh is None and r.fail_kmh == 20.0
    with pytest.raises(ValueError, match="grid must be increasing speeds"):
        PS.search(_counting(rule)[0], grid=(50.0, 40.0))


def test_compare_obstacle_writes_the_pass_speed_table(tmp_path, monkeypatch):
    from experiments.cli import main

    monkeypatch.setattr(PS, "GRID_KMH", (30.0, 50.0, 70.0))
    monkeypatch.setattr(PS, "CONTROLLERS", ("2ws",))
    assert main(["compare", "--scenario", "obstacle", "--out", str(tmp_path),
                 "--no-figures"]) == 0  # fmt: skip
    rows = list(csv.DictReader((tmp_path / "passspeed.csv").open()))
    assert [(r["controller"], float(r["mu"])) for r in rows] == [("2ws", 1.0), ("2ws", 0.5)]
    at1 = rows[0]
    assert 50.0 <= float(at1["pass_kmh"]) < float(at1["fail_kmh"]) <= 70.0
    assert float(at1["fail_kmh"]) - float(at1["pass_kmh"]) <= 0.25
    assert float(rows[1]["pass_kmh"]) < float(at1["pass_kmh"])  # less grip, a lower limit
    for r in rows:  # the body criterion is the band's and more
        assert float(r["pass_kmh"]) <= float(r["band_pass_kmh"]) + 5.0
        assert float(r["body_room_cm"]) >= 0.0
    assert all(np.isfinite(float(r[k])) for r in rows
               for k in ("max_abs_beta_deg", "min_F_yx_N", "max_abs_e_y_m"))  # fmt: skip
    md = (tmp_path / "passspeed.md").read_text()
    assert md.startswith(f"## {PS.TITLE}\n")
    assert ("| controller | pass km/h (μ 1) | lowest fail km/h (μ 1) | band alone km/h (μ 1) "
            "| max \\|β\\| ° (μ 1) |") in md
    assert f"| 2ws | {float(at1['pass_kmh']):.2f} | {float(at1['fail_kmh']):.2f} |" in md


def test_table_marks_a_pass_above_the_first_failure_and_a_missing_pass():
    rows = [{"agent": "a", "mu": 1.0, "pass_kmh": 47.0, "fail_kmh": 47.15625,
             "passes_above": "80 85", "band_pass_kmh": 48.5, "max_abs_beta_deg": 3.21,
             "min_F_yx_N": -512.3},
            {"agent": "a", "mu": 0.5, "pass_kmh": None, "fail_kmh": 20.0, "passes_above": ""}]
    lines = PS.table(rows).splitlines()
    assert lines[0].count(" | ") == 10  # the controller and 5 columns per mu
    assert lines[2] == ("| a | 47.00 | 47.16 (passes again at 80 85) | 48.50 | 3.2 | -512 "
                        "| – | 20.00 | – | – | – |")


def test_answer_states_the_gain_over_2ws_and_the_target():
    rows = [{"controller": "2ws", "agent": "2ws", "mu": 1.0, "pass_kmh": 50.0},
            {"controller": "box", "agent": "box", "mu": 1.0, "pass_kmh": 53.0},
            {"controller": "ppo", "agent": "ppo_seed0", "mu": 1.0, "pass_kmh": 51.0},
            {"controller": "ppo", "agent": "ppo_seed1", "mu": 1.0, "pass_kmh": 52.5},
            {"controller": "2ws", "agent": "2ws", "mu": 0.5, "pass_kmh": 30.0},
            {"controller": "box", "agent": "box", "mu": 0.5, "pass_kmh": 31.0},
            {"controller": "sac", "agent": "sac_seed0", "mu": 0.5, "pass_kmh": None},
            {"controller": "sac", "agent": "sac_seed1", "mu": 0.5, "pass_kmh": 30.5}]
    text = PS.answer(rows)
    assert "At μ 1, 2ws passes up to 50.00 km/h and the best rear-steer controller, box, up " \
           "to 53.00 km/h (+6.0 %)." in text
    assert "At μ 0.5, 2ws passes up to 30.00 km/h" in text and "(+3.3 %)" in text
    assert "at every μ): not met. At μ 1 the best learned agent" in text
    # the learned agents against the best classical law (2ws is not one), with each
    # group's mean over seeds (a seed without a pass speed counts as 0)
    assert ("At μ 1 the best learned agent, ppo_seed1, passes up to 52.50 km/h, -0.50 km/h "
            "against the best classical law, box (mean over seeds: ppo 51.75).") in text
    assert ("At μ 0.5 the best learned agent, sac_seed1, passes up to 30.50 km/h, -0.50 km/h "
            "against the best classical law, box (mean over seeds: sac 15.25).") in text
    assert text.endswith("Target (the best learned agent within 1 km/h of the best classical "
                         "law, or faster, at every μ): met.")  # fmt: skip
    one = PS.answer([r for r in rows if r["mu"] == 1.0])
    assert "at every μ): met. At μ 1" in one
    slow = [dict(r, pass_kmh=40.0) if r["agent"] == "ppo_seed1" else r for r in rows]
    assert PS.answer(slow).endswith("or faster, at every μ): not met.")


def test_body_room_counts_the_cars_yaw():
    env, sc = _scenario()
    course = sc.course(sc.nominal)
    s = np.arange(0.0, course.length, 0.5)
    zero = np.zeros_like(s)
    # on the path, aligned: in lane 1 the room is its band, (w - b)/2; over the course less
    # (a corner enters lane 3 and leaves it while the car still turns)
    i = (s > 21.0) & (s < 31.0)
    assert sc.body_room(s[i], zero[i], zero[i]) == pytest.approx(0.2055, abs=1e-6)
    assert 0.1 < sc.body_room(s, zero, zero) < 0.2055
    # shifted by lane 1's band: a corner on the cone line
    assert sc.body_room(s[i], zero[i] + 0.2055, zero[i]) == pytest.approx(0.0, abs=1e-6)
    # yawed by 2 degrees in lane 1: the rear corners (b > a from the CG) move b sin(2 deg)
    # to the side
    yaw = np.radians(2.0)
    room = sc.body_room(s[i], zero[i], zero[i] + yaw)
    x, half = max(env.params.a, env.params.b), 0.5 * env.params.width
    assert room == pytest.approx(1.0105 - (x * np.sin(yaw) + half * np.cos(yaw)), abs=1e-9)
