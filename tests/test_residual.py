"""Residual agents (agents.residual): the action is the base law's plus a bounded learned
correction, in the base law's action space; they see only what every agent sees."""

import json

import gymnasium as gym
import numpy as np
import pytest

import fourws_gym  # noqa: F401
from agents import load_policy, residual
from agents.registry import load_baseline
from agents.rl import family_tag, is_group
from fourws_gym.envs import layout


class Constant:
    """A learned policy's stand-in: the same residual for every observation."""

    def __init__(self, a):
        self.a = np.asarray(a, dtype=np.float32)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation)
        return np.broadcast_to(self.a, (*obs.shape[:-1], 2)).copy(), state


def test_combine_adds_the_scaled_residual_and_clips_both_to_the_action_range():
    base = np.array([[0.5, -0.2], [0.9, 0.0], [-0.95, 0.3]])
    res = np.array([[1.0, -1.0], [3.0, 0.0], [-1.0, 2.0]])  # 3.0 and 2.0 clip to 1
    out = residual.combine(base, res, 0.25)
    np.testing.assert_allclose(out, [[0.75, -0.45], [1.0, 0.0], [-1.0, 0.55]], atol=1e-15)


@pytest.mark.parametrize("base, mode", [("state-feedback", "delta_r"),
                                        ("box-scheduled-lanechange", "gains")])  # fmt: skip
def test_policy_is_its_base_plus_scale_times_the_learned_action(base, mode):
    assert residual.base_action_mode(base) == mode
    env = gym.make("FourWS-CurveRandom-v0", action_mode=mode, observe_mu=False)
    law = load_baseline(base, env)
    obs = np.stack([env.reset(seed=s)[0] for s in range(4)])
    obs[:, layout.OBS_INDEX["beta"]] = [0.0, 0.5, -0.5, 1.0]  # the feedback terms act
    pol = residual.ResidualPolicy(law, Constant([0.4, -0.8]), 0.1)
    act, _ = pol.predict(obs)
    want = np.clip(law.predict(obs)[0].astype(np.float64) + [0.04, -0.08], -1.0, 1.0)
    assert act.dtype == np.float32 and act.shape == (4, 2)
    np.testing.assert_allclose(act, want, atol=1e-7)
    one, _ = pol.predict(obs[1])  # a single observation
    np.testing.assert_array_equal(one, act[1])
    env.close()


def test_the_training_env_drives_the_car_with_the_base_law_where_the_residual_is_zero():
    from fourws_gym.sb3 import NativeVecEnv

    kw = {"action_mode": "delta_r", "observe_mu": False}
    raw = NativeVecEnv("FourWS-CurveRandom-v0", n_envs=3, seed=11, **kw)
    law = residual.make_base("state-feedback", "FourWS-CurveRandom-v0", kw)
    wrapped = residual.residual_vec_env(
        NativeVecEnv("FourWS-CurveRandom-v0", n_envs=3, seed=11, **kw), law, 0.3)
    o_raw, o_res = raw.reset(), wrapped.reset()
    np.testing.assert_array_equal(o_raw, o_res)
    moved = 0.0
    for _ in range(40):
        act = law.predict(o_raw)[0]
        o_raw, r_raw, d_raw, _ = raw.step(act)
        o_res, r_res, d_res, _ = wrapped.step(np.zeros((3, 2), dtype=np.float32))
        np.testing.assert_array_equal(o_res, o_raw)
        np.testing.assert_array_equal(r_res, r_raw)
        moved = max(moved, float(np.abs(act[:, 0]).max()))
    assert moved > 1e-3  # the base law steered: the test compares something
    # a residual of +1 moves the rear angle command by scale * delta_r_max
    o_next, *_ = wrapped.step(np.ones((3, 2), dtype=np.float32))
    assert np.abs(o_next - raw.step(law.predict(o_raw)[0])[0]).max() > 0
    raw.close()
    wrapped.close()


@pytest.mark.parametrize("name, msg", [
    ("box-oracle", "the oracle reads the scenario, which no agent may"),
    ("nope", "is not a classical controller; valid: box, "),
])  # fmt: skip
def test_a_base_must_be_a_law_of_the_observation(name, msg):
    with pytest.raises(ValueError, match=msg):
        residual.check_base(name)


@pytest.mark.parametrize("scale", [0, -0.1, 1.5, float("nan"), "x", None])
def test_the_scale_is_in_0_1(scale):
    with pytest.raises(ValueError, match=r"residual scale must be (a number )?in \(0, 1\]"):
        residual.check_scale(scale)


def test_residual_groups_are_named_after_their_family():
    assert is_group("ppo-residual-curve") and is_group("sac-residual-lanechange")
    assert not is_group("ppo-residual-moon") and not is_group("residual")
    assert family_tag("ppo-residual-lanechange") == "lanechange"
    assert family_tag("ppo-lanechange") == "lanechange"
    assert family_tag("ppo-residual") == "curve" and family_tag("ppo") == "curve"
    assert family_tag("ppo-told-splitmu") == "splitmu"


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """An (untrained) PPO saved with a residual agent's run record beside it."""
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    from fourws_gym.sb3 import NativeVecEnv

    folder = tmp_path_factory.mktemp("res")
    kw = {"action_mode": "delta_r", "observe_mu": False}
    venv = NativeVecEnv("FourWS-CurveRandom-v0", n_envs=2, seed=0, **kw)
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=8, seed=0, device="cpu")
    model.save(folder / "final_model.zip")
    venv.close()
    record = {"algo": "ppo", "env_id": "FourWS-CurveRandom-v0", "eval_env_kwargs": kw,
              "action_mode": "delta_r", "residual": {"base": "state-feedback", "scale": 0.2}}
    (folder / "run.json").write_text(json.dumps(record))
    return folder


def test_a_saved_residual_agent_loads_as_its_base_plus_its_model(saved):
    env = gym.make("FourWS-Curve-v0", action_mode="delta_r", observe_mu=False)
    pol = load_policy(str(saved / "final_model.zip"), env)
    assert isinstance(pol, residual.ResidualPolicy) and pol.scale == 0.2
    assert pol.base.name == "state-feedback"
    obs, _ = env.reset(seed=3)
    learned, _ = pol.learned.predict(obs)
    act, _ = pol.predict(obs)
    want = residual.combine(pol.base.predict(obs)[0], learned, 0.2)
    np.testing.assert_allclose(act, want, atol=1e-7)
    # without an env, the base law is made for the record's env
    alone = load_policy(str(saved / "final_model.zip"))
    np.testing.assert_array_equal(alone.predict(obs)[0], act)
    env.close()


def test_a_record_with_a_bad_residual_entry_is_refused_naming_it(saved, tmp_path):
    import shutil

    shutil.copy(saved / "final_model.zip", tmp_path / "final_model.zip")
    rec = json.loads((saved / "run.json").read_text())
    for bad, msg in (({"base": "box-oracle", "scale": 0.2}, "the oracle reads the scenario"),
                     ({"base": "state-feedback"}, "the record's 'residual' must be"),
                     ({"base": "state-feedback", "scale": 2}, r"scale must be in \(0, 1\]")):
        (tmp_path / "run.json").write_text(json.dumps(rec | {"residual": bad}))
        with pytest.raises(ValueError, match=msg):
            load_policy(str(tmp_path / "final_model.zip"))
