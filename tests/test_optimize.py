"""The paper's optimisation, the classical baselines and the Models I-III comparison."""

import json
import math

import gymnasium as gym
import numpy as np
import pytest

import fourws_gym  # noqa: F401
from agents.baselines import BoxTunedPolicy, TwoWSPolicy, ZeroSideslipPolicy, _default_box_file
from agents.tuning import MAXFEV, tune_constant
from experiments.optimize import BAND_MARGIN, TuningRollout, optimize
from experiments.reproduce_paper import compare, simulate_models
from fourws_gym import zero_sideslip_ratio


def run_episode(env, policy):
    obs, _ = env.reset(seed=0)
    betas = []
    while True:
        action, _ = policy.predict(obs)
        obs, _, te, tr, info = env.step(action)
        betas.append(info["beta"])
        if te or tr:
            return info, np.array(betas)


def test_rear_gain_tuning_is_reproducible_and_matches_the_shipped_gains():
    a = tune_constant(seed=0)
    b = tune_constant(seed=0)
    assert a["success"] and a["gains"] == b["gains"] and a["nfev"] <= MAXFEV
    m = a["runs"][0]
    assert m.completed and m.max_abs_e_y <= 1.5 - BAND_MARGIN
    shipped = json.loads(_default_box_file().read_text())
    assert shipped["rear"]["k1r"] == pytest.approx(a["gains"]["k1r"], rel=1e-6)
    assert shipped["rear"]["k2r"] == pytest.approx(a["gains"]["k2r"], rel=1e-6)
    assert shipped["metrics"]["cost"] == pytest.approx(m.cost, rel=1e-6)
    # the optimum beats 2WS and the eq 9 law on the cost it was tuned for
    roll = TuningRollout()
    k9 = zero_sideslip_ratio(roll.env.params, 25.0) / roll.env.params.steering_ratio
    assert m.cost < roll.run(k1r=0.0).cost and m.cost < roll.run(k1r=k9).cost


def test_paper_strict_reading_reported_infeasible():
    r = optimize("strict", seed=0, maxfev=400)
    assert not r["success"] and "infeasible" in r["message"]
    assert r["nfev"] <= 400 and r["env_kwargs"]["driver"] == "kinematic"
    least = r["least_violating"]  # what the README's "best min F_yx" quotes
    assert set(least["gains"]) == {"k1f", "k2f", "k1r", "k2r"}
    assert least["metrics"]["min_F_yx"] < 0.0


def test_rear_gains_alone_cannot_meet_the_mean_f_yx_constraint():
    from experiments.optimize import REAR_FYX

    r = optimize("mean", seed=0, maxfev=300, **REAR_FYX)
    assert not r["success"] and r["problem"] == "rear-fyx"
    assert r["env_kwargs"]["driver"] == "tracking" and set(r["bounds"]) == {"k1r", "k2r"}
    assert r["least_violating"]["metrics"]["mean_F_yx"] < 0.0


def test_box_baseline_reproduces_in_the_env():
    env = gym.make("FourWS-Curve-v0")
    shipped = json.loads(_default_box_file().read_text())
    info, betas = run_episode(env, BoxTunedPolicy(env))
    assert info["termination"] == "" and info["s"] >= env.unwrapped.course.length
    # the policy acts in float32, the optimiser in float64: agreement to float32 precision
    assert info["episode_rms_beta"] == pytest.approx(shipped["metrics"]["rms_beta"], rel=1e-5)
    # delta_r mode with the same law gives the same run up to the action quantisation
    env_d = gym.make("FourWS-Curve-v0", action_mode="delta_r")
    info_d, _ = run_episode(env_d, BoxTunedPolicy(env_d))
    assert info_d["episode_rms_beta"] == pytest.approx(info["episode_rms_beta"], rel=2e-3)


def test_two_ws_leaves_the_band_with_the_open_loop_driver():
    env = gym.make("FourWS-Curve-v0", driver="kinematic")
    info, _ = run_episode(env, TwoWSPolicy(env))
    assert info["termination"] == "band_exit"


def test_zero_sideslip_policy_gives_zero_steady_sideslip_in_model_I():
    """Eq 9 in the closed loop: linear bicycle, preview driver, steady arc -> beta = 0."""
    env = gym.make("FourWS-Curve-v0", model="I", tire="linear", driver="preview",
                   speed=15.0, arc_angle_deg=180.0)  # fmt: skip
    info, betas = run_episode(env, ZeroSideslipPolicy(env))
    assert info["termination"] == ""
    assert np.max(np.abs(betas[-20:])) < math.radians(0.01)
    two, b2 = run_episode(env, TwoWSPolicy(env))
    assert np.max(np.abs(b2[-20:])) > math.radians(0.1)  # 2WS: 0.2 deg there


def test_policies_follow_the_sb3_protocol():
    env = gym.make("FourWS-CurveRandom-v0")
    obs, _ = env.reset(seed=0)
    batch = np.stack([obs, obs, obs])
    for pol in (TwoWSPolicy(env), ZeroSideslipPolicy(env), BoxTunedPolicy(env, gains=(0.01, 0))):
        a, state = pol.predict(obs, state=None, episode_start=None, deterministic=True)
        assert a.shape == (2,) and a.dtype == np.float32 and state is None
        ab, _ = pol.predict(batch)
        assert ab.shape == (3, 2)
        np.testing.assert_array_equal(ab[1], a)
    with pytest.raises(ValueError, match="16 entries"):
        TwoWSPolicy(env).predict(np.zeros(5))
    with pytest.raises(TypeError, match="fourws-gym env"):
        TwoWSPolicy(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="finite"):
        BoxTunedPolicy(env, gains=(float("nan"), 0.0))


def test_rollout_measures_the_band_without_ending_the_run():
    roll = TuningRollout(driver="kinematic")
    m = roll.run()  # 2WS: the kinematic driver runs wide
    assert m.completed and m.max_abs_e_y > 1.5 and m.termination == ""
    assert m.mean_F_yx < 0  # a steady 2WS curve has F_yx < 0 (MODEL.md §8)


def test_models_I_II_III_comparison():
    gains = {"k1f": 0.032, "k2f": 0.0, "k1r": -0.04, "k2r": 0.0}
    series = simulate_models(gains)
    for s in series.values():
        assert all(np.all(np.isfinite(v)) for v in s.values())
    c = compare(series)
    assert c["phi"]["arc_mean"]["I"] == 0.0 and c["phi"]["arc_mean"]["III"] > 0
    # weight transfer costs Model III lateral grip: less a_y than Model II on the arc
    assert c["a_y"]["arc_mean"]["III"] < c["a_y"]["arc_mean"]["II"]
