"""The public rollout API (``FourWSEnv.rollout``, ``compiled_entries``, ``arc_length``)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import fourws_gym  # noqa: F401  (registers the envs)

ACTION = (0.3, -0.2)


def _stepped(env, action, options=None):
    """The episode driven through ``env.step``: (steps, rewards' info, last info)."""
    env.reset(seed=0, options=options)
    n, fyx, beta = 0, [], []
    while True:
        _, _, te, tr, info = env.step(np.array(action))
        n += 1
        fyx.append(info["F_yx"])
        beta.append(abs(info["beta"]))
        if te or tr:
            return n, fyx, beta, info, te, tr


def test_rollout_is_the_episode_that_step_drives():
    env = gym.make("FourWS-Curve-v0").unwrapped
    run = env.rollout(ACTION)
    n, fyx, beta, info, te, tr = _stepped(env, ACTION, env.scenario_of(0))
    assert run.steps == n
    assert run.truncated == tr and run.termination == info["termination"]
    assert run.min_F_yx == min(fyx) and run.max_abs_beta == max(beta)
    assert run.sum_F_yx == pytest.approx(sum(fyx), rel=1e-12)
    for k, v in run.episode.items():
        assert v == info[k]
    assert run.progress == 1.0 and run.series is None
    assert math.isfinite(run.sum_cost) and run.sum_cost > 0.0


def test_rollout_record_drives_the_same_steps_as_the_compiled_loop():
    env = gym.make("FourWS-Curve-v0").unwrapped
    fast = env.rollout(ACTION, band_check=False)
    rec = env.rollout(ACTION, band_check=False, record=("t", "s", "beta", "X"))
    assert rec.steps == fast.steps and rec.sum_cost == fast.sum_cost
    assert rec.min_F_yx == fast.min_F_yx and rec.worst_e_y == fast.worst_e_y
    assert set(rec.series) == {"t", "s", "beta", "X"}
    assert all(len(v) == rec.steps for v in rec.series.values())
    assert rec.series["t"][-1] == pytest.approx(rec.episode["episode_time"])
    assert np.all(np.diff(rec.series["s"]) > 0.0)


def test_rollout_options_apply_to_its_episode_only():
    # the open-loop driver: a weaker front gain understeers the car out of the band
    env = gym.make("FourWS-Curve-v0", driver="kinematic").unwrapped
    before = _stepped(env, (0.0, 0.0))
    own = env.rollout((0.0, 0.0))
    weak = env.rollout((0.0, 0.0), front_gains=(0.5 / 16.0, 0.0))
    wide = env.rollout((0.0, 0.0), front_gains=(0.5 / 16.0, 0.0), band_check=False)
    assert own.termination == weak.termination == "band_exit"
    assert own.steps == before[0] and weak.steps != own.steps
    assert wide.truncated and wide.termination == "" and wide.steps > weak.steps
    assert wide.worst_e_y > wide.worst_band  # by how much the run left the band
    after = _stepped(env, (0.0, 0.0))  # the configuration is the env's own again
    assert after[0] == before[0] and after[3] == before[3]
    with pytest.raises(gym.error.ResetNeeded):  # a rollout's episode is over
        env.rollout((0.0, 0.0), max_steps=2)
        env.step(np.zeros(2))


def test_rollout_refuses_bad_arguments():
    env = gym.make("FourWS-Curve-v0").unwrapped
    with pytest.raises(ValueError, match=r"record: unknown row field\(s\) \['speed'\]"):
        env.rollout(ACTION, record=("s", "speed"))
    for bad in (0, -3, 2.5, True, "10"):
        with pytest.raises(ValueError, match="max_steps must be a positive integer"):
            env.rollout(ACTION, max_steps=bad)
    with pytest.raises(ValueError, match="action must be finite"):
        env.rollout((math.nan, 0.0))
    assert env.rollout(ACTION, max_steps=3).steps == 3


def test_compiled_entries_name_the_parts_that_run():
    env = gym.make("FourWS-Curve-v0").unwrapped
    assert list(env.compiled_entries()) == ["reset"]
    assert list(env.compiled_entries(rollout=True)) == ["reset", "rollout"]
    for simd, part in ((False, "cars"), (True, "simd")):
        vec = gym.make_vec("FourWS-Curve-v0", num_envs=2, vectorization_mode="vector_entry_point",
                           simd=simd).unwrapped  # fmt: skip
        entries = vec.compiled_entries()
        assert list(entries) == ["reset", part]
        assert entries["reset"] is env.compiled_entries()["reset"]
        vec.close()


def test_the_margin_rule_binds_over_the_whole_path_not_at_the_nearest_edge():
    """On the lane change (bands 0.154, 0.219, 0.300 m) with these gains the step closest to
    a band's edge lies in lane 3 and keeps its margin; lane 5's step breaks it. The rollout's
    ``margin`` reads the least room band - min(m0, share band) - |e_y| over every step, and
    the tuning's constraint is that least room."""
    from agents.tuning import BAND_MARGIN, TuningRollout, band_constraints, band_margin

    env = gym.make("FourWS-LaneChange-v0", randomize=True, action_mode="gains").unwrapped
    action = env.config.actuator.gains_to_action(0.0224, -0.0066)
    sc = {"speed": 22.2, "mu": 0.92, "direction": 1}
    rec = env.rollout(action, scenario=sc, band_check=False, record=("band", "e_y"))
    band, ey = rec.series["band"], np.abs(rec.series["e_y"])
    room = band - np.minimum(BAND_MARGIN, 0.1 * band) - ey
    edge = env.rollout(action, scenario=sc, band_check=False)  # default (0, 0)
    bind = env.rollout(action, scenario=sc, band_check=False, margin=(BAND_MARGIN, 0.1))
    i0, i1 = int(np.argmin(band - ey)), int(np.argmin(room))
    assert (edge.worst_band, edge.worst_e_y) == (band[i0], ey[i0])
    assert (bind.worst_band, bind.worst_e_y) == (band[i1], ey[i1])
    assert edge.worst_band == pytest.approx(0.219, abs=1e-3)  # lane 3 ...
    assert bind.worst_band == pytest.approx(0.300, abs=1e-3)  # ... and lane 5
    assert room[i0] > 1e-4 and room[i1] < -1e-3  # the nearest edge keeps the margin: not enough
    m = TuningRollout(env_id="FourWS-LaneChange-v0", randomize=True).run(k1r=0.0224, k2r=-0.0066,
                                                                         scenario=sc)
    assert m.room == pytest.approx(float(room.min()), abs=1e-12)
    assert m.room == m.worst_band - band_margin(m.worst_band) - m.worst_e_y
    assert band_constraints([m])[0] == m.room < 0.0


@pytest.mark.parametrize("bad, match", [
    ((-0.01, 0.1), r"margin \(m0, share\) needs m0 >= 0 \(m\) and 0 <= share < 1"),
    ((0.05, 1.0), r"margin \(m0, share\) needs m0 >= 0 \(m\) and 0 <= share < 1"),
    ((0.05, math.nan), r"margin \(m0, share\) needs"),
    ("0.05", r"margin must be \(m0, share\), two real numbers, got '0.05'"),
    ((True, 0.1), r"margin must be \(m0, share\), two real numbers"),
])  # fmt: skip
def test_rollout_margin_is_checked(bad, match):
    env = gym.make("FourWS-Curve-v0").unwrapped
    with pytest.raises(ValueError, match=match):
        env.rollout(ACTION, margin=bad)
