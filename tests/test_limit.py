"""The rear-steer laws tuned for the pass speed on the ISO 3888-2 obstacle avoidance
(:mod:`agents.limit`: ``box-obstacle``, ``box-scheduled-obstacle``; the state-feedback law's
``state-feedback-obstacle`` in test_feedback_obstacle.py)."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import fourws_gym  # noqa: F401
from agents import limit as L
from agents import load_policy
from agents.registry import baseline
from agents.rl import valid_names
from experiments.study import passspeed as PS
from fourws_gym.envs.task import OBS_INDEX, OBS_SCALES

ID = "FourWS-ObstacleAvoidance-v0"
SMALL_GRID = (25.0, 30.0, 35.0)


@pytest.fixture(scope="module")
def roll():
    return L.PassRollout()


def test_the_limit_laws_load_by_name_from_their_shipped_files():
    assert set(L.FILES) == set(L.TUNINGS)
    for name in L.FILES:
        assert name in valid_names() and name in PS.CONTROLLERS
        data = json.loads(L.shipped_file(name).read_text())
        assert data["command"].startswith("fourws optimize --problem ")
        assert data["command"].endswith(" --write-baseline")
        env = gym.make(ID, **baseline(name).env_kwargs)
        p = load_policy(name, env)
        assert p.name == name
        obs, _ = env.reset(seed=0)
        act, _ = p.predict(obs)
        assert act.shape == (2,) and act.dtype == np.float32 and np.all(np.abs(act) <= 1.0)
    env = gym.make(ID)
    rear = json.loads(L.shipped_file("box-obstacle").read_text())["rear"]
    p = load_policy("box-obstacle", env)
    assert (p.k1r, p.k2r) == (rear["k1r"], rear["k2r"])
    with pytest.raises(ValueError, match=r"load_policy\('box-obstacle'\) needs the env"):
        load_policy("box-obstacle")


def test_the_scheduled_law_reads_the_speed_and_never_mu():
    env = gym.make(ID)
    p = load_policy("box-scheduled-obstacle", env)
    obs = np.zeros((3, len(OBS_INDEX)), dtype=np.float32)
    U = np.array([9.0, 12.5, 16.0])
    obs[:, OBS_INDEX["U"]] = U / OBS_SCALES[OBS_INDEX["U"]]
    obs[:, OBS_INDEX["theta_s"]] = 0.3 / OBS_SCALES[OBS_INDEX["theta_s"]]
    a1, _ = p.predict(obs)
    k1r, k2r = p.gains(obs)
    np.testing.assert_allclose(k1r, L.schedule_gains(p.coef, U)[0], rtol=1e-6)
    obs[:, OBS_INDEX["mu"]] = np.array([1.0, 0.5, 0.7]) / OBS_SCALES[OBS_INDEX["mu"]]
    a2, _ = p.predict(obs)
    np.testing.assert_array_equal(a1, a2)  # mu changes nothing: the same law when hidden
    # at U_CENTRE the gains are the constant terms
    k1, k2 = L.schedule_gains(p.coef, L.U_CENTRE)
    assert k1 == pytest.approx(p.coef["k1r"][0]) and k2 == pytest.approx(p.coef["k2r"][0])


def test_schedule_and_policy_refuse_bad_coefficients():
    with pytest.raises(ValueError, match=r"k1r needs 3 coefficients \(1, u, u\^2\), got 2"):
        L.schedule_gains({"k1r": [0.0, 0.0], "k2r": [0.0, 0.0]}, 10.0)
    env = gym.make(ID)
    with pytest.raises(ValueError, match=r"coef\['k2r'\] must be finite"):
        L.BoxScheduledObstaclePolicy(env, coef={"k1r": [0.0] * 3, "k2r": [np.nan, 0.0]})


def test_the_compiled_pass_speed_is_the_tables(roll):
    """The tuning's pass speed (the compiled rollout) equals the table's search over the
    vector env (the same grid and tolerance), for each limit-tuned law at both mu."""
    rear = json.loads(L.shipped_file("box-obstacle").read_text())["rear"]
    coef = json.loads(L.shipped_file("box-scheduled-obstacle").read_text())["coef"]
    laws = {"box-obstacle": lambda U: (rear["k1r"], rear["k2r"]),
            "box-scheduled-obstacle": lambda U: L.schedule_gains(coef, U)}  # fmt: skip
    rows, _ = PS.pass_speeds(tuple(laws), grid=SMALL_GRID, tol=1.0, log=None)
    assert len(rows) == 4
    for row in rows:
        ours, runs = roll.pass_speed(laws[row["agent"]], row["mu"], SMALL_GRID, 1.0)
        assert (ours.pass_kmh, ours.fail_kmh) == (row["pass_kmh"], row["fail_kmh"])
        assert len(runs) == row["runs"]


def test_pass_rollout_judges_by_band_and_body(roll):
    r = roll.run(lambda U: (0.0, 0.0), 30.0, 1.0)  # 2WS at 30 km/h: well inside
    assert r["passed"] and r["band"] and r["body_room"] > 0.05
    assert np.isfinite(r["J"]) and r["J"] > 0.0 and r["min_F_yx"] < 0.0
    r = roll.run(lambda U: (0.0, 0.0), 90.0, 1.0)  # far past the limit
    assert not r["passed"] and not r["band"]
    a = roll.action(1.0, -1.0)  # gains beyond the action range: the range's ends
    assert a.dtype == np.float32 and a.tolist() == [1.0, -1.0]


def test_tuning_is_lexicographic_on_a_tiny_budget(roll):
    """Phase 2 (J) never gives up phase 1's pass speed at any tuning mu, nor phase 1 2WS's."""
    r = L.tune_constant(seed=3, maxfev=14, rollout=roll, grid=SMALL_GRID, tol=1.0)
    assert r["nfev"] <= 14 + 1 and len(r["x"]) == 2
    lo, hi = L.GAIN_BOUNDS["k1r"]
    assert lo <= r["rear"]["k1r"] <= hi
    for mu in ("1", "0.5"):  # phase 1 starts at 2WS; phase 2 keeps phase 1's speeds
        assert r["pass_kmh"][mu] >= r["phase1_kmh"][mu] >= r["ref_2ws_kmh"][mu]
    ref = roll.pass_speed(lambda U: (0.0, 0.0), 0.5, SMALL_GRID, 1.0)[0].pass_kmh
    assert r["ref_2ws_kmh"]["0.5"] == ref
    assert np.isfinite(r["J"]) and r["J"] > 0.0


# --- the speed curriculum of FourWS-ObstacleAvoidanceRandom-v0 ---------------------------------
RANDOM_ID = "FourWS-ObstacleAvoidanceRandom-v0"


def test_the_curriculum_widens_the_speed_range_over_the_first_episodes():
    n, start = 8, 45.0 / 3.6
    env = gym.make(RANDOM_ID, curriculum_episodes=n, curriculum_start_max=start).unwrapped
    rc = env.config.randomization
    lo, hi = rc.speed_range
    assert rc.speed_range_at(0) == (lo, start) and rc.speed_range_at(n) == (lo, hi)
    tops = [rc.speed_range_at(k)[1] for k in range(n + 3)]
    assert all(b > a for a, b in zip(tops[:n], tops[1:n + 1], strict=True))  # widening
    assert tops[n:] == [hi] * 3
    speeds = []
    for k in range(40):
        env.reset(seed=100 + k)
        assert env.unwrapped.scenario["speed"] <= rc.speed_range_at(k)[1]
        speeds.append(env.unwrapped.scenario["speed"])
    assert max(speeds[:n]) <= tops[n - 1] and max(speeds[n:]) > start
    # without a curriculum the same seeds draw from the full range from the first episode
    full = gym.make(RANDOM_ID).unwrapped
    assert full.config.randomization.speed_range_at(0) == (lo, hi)


def test_the_curriculum_clock_counts_draws_not_lookups():
    env = gym.make(RANDOM_ID, curriculum_episodes=5).unwrapped
    env.reset(seed=1)
    ahead = env.scenario_of(7)  # what reset(seed=7) drives next: the clock stays
    assert env.scenario_of(7) == ahead
    env.reset(seed=7)
    assert env.scenario == ahead
    vec = gym.make_vec(RANDOM_ID, num_envs=3, vectorization_mode="vector_entry_point",
                       curriculum_episodes=6, curriculum_start_max=42.0 / 3.6)  # fmt: skip
    vec.reset(seed=0)
    assert np.all(vec.unwrapped.scenarios["speed"] <= 42.0 / 3.6 + 3 / 6 * (38.0 / 3.6))


def test_the_curriculum_refuses_bad_settings_and_stays_out_of_evaluation():
    from experiments.runs import eval_env_kwargs

    with pytest.raises(ValueError, match=r"curriculum_start_max must be <= 22.2"):
        gym.make(RANDOM_ID, curriculum_episodes=10, curriculum_start_max=100 / 3.6)
    with pytest.raises(ValueError, match=r"curriculum_start_max must be > 11.1"):
        gym.make(RANDOM_ID, curriculum_episodes=10, curriculum_start_max=30 / 3.6)
    with pytest.raises(TypeError, match=r"curriculum_episodes must be an integer, got 2.5"):
        gym.make(RANDOM_ID, curriculum_episodes=2.5)
    with pytest.raises(ValueError, match=r"curriculum_episodes must be an integer >= 0"):
        gym.make(RANDOM_ID, curriculum_episodes=-1)
    kw = {"curriculum_episodes": 100, "curriculum_start_max": 13.0, "action_mode": "delta_r"}
    assert eval_env_kwargs(kw) == {"action_mode": "delta_r"}


def test_a_tiny_training_run_with_the_curriculum(tmp_path):
    import argparse

    from experiments import train

    p = argparse.ArgumentParser()
    train.add_arguments(p)
    args = p.parse_args(["--algo", "ppo", "--seed", "3", "--out", str(tmp_path / "ppo"),
                         "--env", RANDOM_ID, "--no-progress", "--no-tensorboard",
                         "--eval-freq", "128", "--eval-episodes", "1",
                         "--checkpoint-freq", "256", "--timesteps", "128", "--n-envs", "2",
                         "--hyperparams", "n_steps=64", "batch_size=64", "n_epochs=1",
                         "--env-kwargs", "curriculum_episodes=50",
                         "curriculum_start_max=12.5"])  # fmt: skip
    rec = train.train(args)
    assert rec["env_kwargs"]["curriculum_episodes"] == 50
    assert "curriculum_episodes" not in rec["eval_env_kwargs"]
    assert (tmp_path / "ppo" / "final_model.zip").exists()
