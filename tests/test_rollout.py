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
