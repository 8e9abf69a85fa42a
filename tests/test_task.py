"""The rear-steer task: the tracking driver holds the path whatever the rear axle does, the
rear axle has authority over beta, leaving never pays, and the classical baselines are tuned
on the cost the agents are judged on."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import fourws_gym as F
from agents.baselines import BoxOraclePolicy, BoxScheduledPolicy, BoxTunedPolicy
from agents.tuning import (
    BAND_MARGIN,
    TuningRollout,
    scheduled_gains,
    training_scenarios,
    tune_constant,
)
from experiments import evaluate as E
from experiments import metrics as M
from fourws_gym import kernel as K
from fourws_gym.envs import task
from fourws_gym.envs.curve import FourWSCurveEnv


@pytest.fixture(scope="module")
def roll():
    return TuningRollout(randomize=True)


@pytest.fixture(scope="module")
def scenarios():
    """Eight curves of the random distribution held to the lower stratum (max_lateral_acc
    0.75 mu g, short of the adhesion limit: where every classical law keeps the band)."""
    env = gym.make("FourWS-CurveRandom-v0", max_lateral_acc=0.75).unwrapped
    return [env.scenario_of(E.TEST_SEED + i) for i in range(8)]


def _k9(car, speed):
    return F.zero_sideslip_ratio(car, speed) / car.steering_ratio


def test_default_driver_keeps_every_classical_law_in_the_band(roll, scenarios):
    car = roll.env.params
    box = BoxTunedPolicy(roll.env)
    for sc in [None, *scenarios]:
        u = 25.0 if sc is None else sc["speed"]
        for k1r, k2r in ((0.0, 0.0), (_k9(car, u), 0.0), (box.k1r, box.k2r)):
            m = roll.run(k1r=k1r, k2r=k2r, scenario=sc)
            assert m.completed and m.max_abs_e_y < 1.0, (sc, k1r, m)


def test_open_loop_paper_driver_is_still_available():
    """driver="kinematic" (eq 45 with zero slip, no feedback): 2WS runs wide out of the band."""
    env = FourWSCurveEnv(driver="kinematic")
    env.reset(seed=0)
    lo, hi = env.config.actuator.k1r_range
    a0 = 2 * (0.0 - lo) / (hi - lo) - 1
    while True:
        _, _, te, tr, info = env.step(np.array([a0, 0.0]))
        if te or tr:
            break
    assert info["termination"] == "band_exit"


def test_rear_axle_has_authority_over_beta(roll):
    """Constant k1r (k2r = 0) from -0.03 to eq 9's ratio: every run completes in the band and
    RMS beta changes by more than 5x; drag work rises as beta falls (MODEL.md §8)."""
    car = roll.env.params
    runs = [roll.run(k1r=k, k2r=0.0) for k in np.linspace(-0.03, _k9(car, 25.0), 7)]
    assert all(m.completed for m in runs)
    betas = np.array([m.rms_beta for m in runs])
    drags = np.array([m.drag_work for m in runs])
    assert betas[0] / betas[-1] > 5.0
    assert np.all(np.diff(betas) < 0) and np.all(np.diff(drags) > 0)


def _offset_response(speed, k1r):
    """e_y after starting 0.5 m left of a long straight (the tracking driver's error loop)."""
    env = FourWSCurveEnv(speed=speed, radius=400.0, entry=400.0)
    env.reset(seed=0)
    B = env._B
    B[K.S_Y] = 0.5
    task.env_step_info(B, env._C, env._PATH, env._P, env._W, env._out, env._obs, 0.0, 0.0, True)
    lo, hi = env.config.actuator.k1r_range
    a0 = 2 * (k1r - lo) / (hi - lo) - 1
    ey = []
    for _ in range(int(250 / (speed * 0.05))):
        task.env_step_info(B, env._C, env._PATH, env._P, env._W, env._out, env._obs, a0, 0.0,
                           False)  # fmt: skip
        ey.append(B[task.B_EY])
    return np.array(ey)


@pytest.mark.parametrize("speed", [15.0, 25.0, 35.0])
def test_tracking_driver_error_loop_is_well_damped(speed):
    """Overshoot below 5 % (damping ratio > 0.69) and settling inside 5 cm within 3 s, for
    counter-phase, 2WS and in-phase rear gains."""
    for k1r in (-0.03, 0.0, 0.03):
        ey = _offset_response(speed, k1r)
        assert -ey.min() < 0.05 * 0.5, (speed, k1r)
        assert np.all(np.abs(ey[int(3.0 / 0.05) :]) < 0.05)


def test_steady_curvature_is_exact_whatever_the_rear_axle_does(roll):
    """Inner loop (eq 45 with the actual slip angles): on the arc, r / U = kappa whatever
    constant rear gain is applied."""
    for k1r in (-0.03, 0.0, 0.03):
        env = FourWSCurveEnv(arc_angle_deg=180.0)
        env.reset(seed=0)
        lo, hi = env.config.actuator.k1r_range
        a = np.array([2 * (k1r - lo) / (hi - lo) - 1, 0.0])
        for _ in range(240):  # 12 s: well onto the arc, short of the path's end
            env.step(a)
        r = env.state["r"]
        assert r / 25.0 == pytest.approx(1 / 100.0, rel=2e-3)
        assert abs(env._B[task.B_EY]) < 0.01


def _episode_return(env, act, scenario):
    env.reset(seed=0, options=scenario)
    total = 0.0
    while True:
        a = act(env)
        _, r, te, tr, info = env.step(a)
        total += r
        if te or tr:
            return total, info["termination"] == ""


@pytest.mark.parametrize(
    "scenario, band",
    [
        ({"speed": 35.0, "radius": 250.0, "mu": 0.7}, 1.5),
        ({"speed": 35.0, "radius": 250.0, "mu": 0.7}, 0.3),
        ({"speed": 30.0, "radius": 150.0, "mu": 0.85}, 0.3),
    ],
)
def test_leaving_never_pays(scenario, band):
    """Every policy that ends its episode early (band exit, spin-out) returns less than the
    worst policy that completes the path: constant rear angles from -5 to +5 deg and random
    rear steering, on scenarios near the friction limit (the tracking driver completes even
    a constant +-5 deg rear angle on easier ones)."""
    env = FourWSCurveEnv(randomize=True, band=band, action_mode="delta_r")
    completed, exited = [], []
    for level in np.linspace(-1.0, 1.0, 9):
        ret, done = _episode_return(env, lambda e, v=level: np.array([v, 0.0]), scenario)
        (completed if done else exited).append(ret)
    rng = np.random.default_rng(0)
    for _ in range(4):
        ret, done = _episode_return(env, lambda e, g=rng: g.uniform(-1, 1, 2), scenario)
        (completed if done else exited).append(ret)
    assert len(completed) >= 3 and len(exited) >= 2
    assert max(exited) < min(completed)


def test_termination_penalty_covers_the_whole_path_at_the_clip():
    env = FourWSCurveEnv(band=0.05, action_mode="delta_r")
    env.reset(seed=0)
    cfg = env.config
    while True:
        _, r, te, tr, info = env.step(np.array([1.0, 0.0]))
        if te or tr:
            break
    assert info["termination"] == "band_exit"
    wsum = cfg.reward.w_beta + cfg.reward.w_drag + cfg.reward.w_error + cfg.reward.w_rate
    steps = env.course.length / (task.PROGRESS_FLOOR * 25.0 * 0.05)
    terms = sum(info["rewards"].values())
    assert r == pytest.approx(terms - wsum * cfg.reward.term_clip * (1 + steps), rel=1e-12)


def test_env_cost_equals_the_metric_from_info():
    """J accumulated by the compiled step equals metrics.task_cost over the info samples."""
    env = FourWSCurveEnv(randomize=True)
    env.reset(seed=3)
    beta, fyx = [], []
    while True:
        _, _, te, tr, info = env.step(np.array([0.4, 0.1]))
        beta.append(info["beta"])
        fyx.append(info["F_yx"])
        if te or tr:
            break
    j = M.task_cost(beta, fyx, **M.cost_weights(env.config))
    assert env._B[task.B_COST] / env._B[task.B_NSTEPS] == pytest.approx(j, rel=1e-12)


def test_oracle_beats_the_nominal_gains_on_its_own_scenario(roll, scenarios):
    box = BoxTunedPolicy(roll.env)
    sc = scenarios[0]
    r = tune_constant(sc, seed=0, rollout=roll)
    assert r["success"] and r["runs"][0].max_abs_e_y <= roll.cfg.course.band - BAND_MARGIN
    nominal = roll.run(k1r=box.k1r, k2r=box.k2r, scenario=sc)
    assert r["cost"] <= nominal.cost
    # the policy drives the env to the same cost as the tuning run
    env = gym.make("FourWS-CurveRandom-v0")
    pol = BoxOraclePolicy(env)
    env.reset(seed=0, options=sc)
    obs = env.reset(seed=0, options=sc)[0]
    beta, fyx = [], []
    while True:
        a, _ = pol.predict(obs)
        obs, _, te, tr, info = env.step(a)
        beta.append(info["beta"])
        fyx.append(info["F_yx"])
        if te or tr:
            break
    assert info["termination"] == ""
    j = M.task_cost(beta, fyx, **M.cost_weights(env.unwrapped.config))
    assert j == pytest.approx(r["cost"], rel=1e-4)


def test_shipped_oracle_gains_are_the_tuned_ones(roll):
    """The shipped oracle table (the test set's per-scenario gains) re-tunes exactly."""
    from agents.baselines import _ORACLE_CACHE, default_oracle_key, scenario_key

    env = gym.make("FourWS-CurveRandom-v0")
    BoxOraclePolicy(env)  # loads the table
    sc = E.test_scenarios(1)[0]
    key = (default_oracle_key(), scenario_key(sc), 0)
    assert key in _ORACLE_CACHE
    r = tune_constant(sc, seed=0, rollout=roll)
    assert _ORACLE_CACHE[key] == pytest.approx((r["gains"]["k1r"], r["gains"]["k2r"]), rel=1e-9)


def test_the_evaluation_reads_the_shipped_oracle_table():
    """The oracle of the test set's env, and of the robustness plants (tuned on the
    reference plant), looks its gains up under the key the shipped table is loaded with."""
    from agents.baselines import default_oracle_key

    assert BoxOraclePolicy(gym.make("FourWS-CurveRandom-v0")).config_key == default_oracle_key()
    for name in E.PLANT_LABELS:
        env = gym.make("FourWS-CurveRandom-v0", **E.plant_kwargs(name))
        assert BoxOraclePolicy(env, plant={}).config_key == default_oracle_key(), name


def test_scheduled_law_uses_only_observed_speed_and_mu():
    env = gym.make("FourWS-CurveRandom-v0")
    pol = BoxScheduledPolicy(env)
    obs, _ = env.reset(seed=E.TEST_SEED)
    sc = env.unwrapped.scenario
    k1r, k2r = scheduled_gains(pol.coef, sc["speed"], sc["mu"])
    a, _ = pol.predict(obs)
    lo, hi = env.unwrapped.config.actuator.k1r_range
    assert a[0] == pytest.approx(np.clip(2 * (k1r - lo) / (hi - lo) - 1, -1, 1), abs=1e-6)
    with pytest.raises(ValueError, match="k1r needs 5 coefficients"):
        scheduled_gains({"k1r": [0.0], "k2r": [0.0, 0.0, 0.0]}, 25.0, 1.0)


def test_training_scenarios_are_disjoint_from_the_test_set():
    train = training_scenarios()
    test = E.test_scenarios()
    key = [tuple(s.values()) for s in train]
    assert not set(key) & {tuple(s.values()) for s in test}
    assert len(set(key)) == len(train) >= 20


def test_robust_plants_change_the_physics():
    from experiments.evaluate import plant_kwargs

    base = FourWSCurveEnv()
    for name in ("calspan", "heavy", "low-mu"):
        env = FourWSCurveEnv(**plant_kwargs(name))
        for e in (base, env):
            e.reset(seed=0)
            for _ in range(120):
                e.step(np.array([0.0, 0.0]))
        assert env.state["V"] != pytest.approx(base.state["V"], rel=1e-3), name
    low = FourWSCurveEnv(road_mu_factor=0.8)
    obs, _ = low.reset(seed=0)
    assert obs[task.OBS_INDEX["mu"]] == pytest.approx(1.0)  # observed mu is the scenario's
    assert math.isclose(low._C[task.C_MUROAD], 0.8)


def _ep(controller, seed, sid, cost, completed=True, rms=0.01):
    m = {"cost": cost, "rms_beta": rms, "drag_work": 1000.0 * cost, "max_abs_beta": rms,
         "max_abs_e_y": 0.1, "completed": completed,
         "termination": "" if completed else "band_exit"}  # fmt: skip
    return E.Episode(controller, f"{controller}{seed}", seed, "test", sid, {}, m)


def test_protocol_pairs_metrics_over_the_scenarios_all_complete():
    """Completion first; headline metrics only over the scenarios every controller
    completes; RL as mean +/- std over seeds; J relative to the references paired."""
    eps = []
    for sid, (j_sched, j_or) in enumerate([(0.2, 0.1), (0.4, 0.3), (0.6, 0.5)]):
        eps.append(_ep("box-scheduled", None, sid, j_sched))
        eps.append(_ep("box-oracle", None, sid, j_or))
    # seed 0 completes everything; seed 1 fails scenario 2 (with a flattering cost there)
    for sid, j in enumerate([0.18, 0.36, 0.54]):
        eps.append(_ep("ppo", 0, sid, j))
    for sid, j in enumerate([0.16, 0.32, 0.0]):
        eps.append(_ep("ppo", 1, sid, j, completed=sid != 2))
    rows = {r["controller"]: r for r in E.summarize(eps)}
    ppo = rows["ppo"]
    assert ppo["n_paired"] == 2 and ppo["n_seeds"] == 2
    assert ppo["completed"] == 2.5 and ppo["completed_std"] == pytest.approx(math.sqrt(0.5))
    # J over scenarios 0 and 1 only: seed 0 0.27, seed 1 0.24
    assert ppo["cost"] == pytest.approx(0.255) and ppo["cost_std"] == pytest.approx(
        np.std([0.27, 0.24], ddof=1)
    )
    assert rows["box-scheduled"]["cost"] == pytest.approx(0.3)  # not 0.4: scenario 2 is out
    # its own J, over the scenarios each seed completes: seed 0 0.36 (3), seed 1 0.24 (2)
    assert ppo["own_cost"] == pytest.approx(0.30)
    assert rows["box-scheduled"]["own_cost"] == pytest.approx(0.4)
    # vs box-scheduled paired per seed: seed 0 over {0,1,2}: 1.08/1.2 - 1; seed 1 over {0,1}
    d0, d1 = 1.08 / 1.2 - 1, 0.48 / 0.6 - 1
    assert ppo["dJ_vs_box-scheduled"] == pytest.approx(np.mean([d0, d1]))
    text = E.markdown_table(E.summarize(eps))
    assert "ΔJ paired; 2 that every controller completes" in text
    assert "| ppo | 2 | 2.5 ± 0.707 / 3 |" in text  # own J: seed 0 over 3, seed 1 over 2
    report = E.target_report(E.summarize(eps))
    assert "criterion: at least 10 % below" in report and "issue" not in report


def test_oracle_tunings_over_two_processes_equal_the_serial_ones():
    """The per-scenario oracle tunings run in worker processes give exactly the serial gains."""
    scenarios = E.test_scenarios(3, seed=2_100_000)  # not the shipped table's scenarios
    env = gym.make("FourWS-CurveRandom-v0")
    serial = [BoxOraclePolicy(env).gains_for(sc, retune=True) for sc in scenarios]
    parallel = BoxOraclePolicy(env).tune_many(scenarios, workers=2)
    assert parallel == serial
