"""CAPS on SBX's SAC (``--backend sbx --hyperparams caps_spatial=... caps_temporal=...``):
the smoothness terms' values, their place in the actor's loss, and a run that records them;
run by ``.ci/sbx_check.sh`` with ``sbx-rl`` installed."""

from __future__ import annotations

import json

import gymnasium as gym
import jax.numpy as jnp
import numpy as np
import pytest
import torch

import fourws_gym  # noqa: F401
from experiments.backend_sbx import caps_penalty, caps_sac
from tests.test_rl import _train_args

torch.set_num_threads(1)


def test_caps_penalty_is_zero_for_a_constant_actor():
    rng = np.random.default_rng(0)
    obs, nxt, noise = (jnp.asarray(rng.normal(size=(16, 5)), jnp.float32) for _ in range(3))

    def const(o):
        return jnp.broadcast_to(jnp.array([0.3, -0.7]), (o.shape[0], 2))

    assert float(caps_penalty(const, obs, nxt, noise, 5.0, 5.0)) == 0.0


def test_caps_penalty_of_a_linear_actor_by_hand():
    """a(s) = s W: the spatial term is lambda_S mean_b ||n_b W||^2, the temporal one
    lambda_T mean_b ||(s_b - s'_b) W||^2 (squared norm over the action, mean over rows)."""
    w = jnp.array([[1.0, 0.0], [0.0, 2.0]])

    def act(o):
        return o @ w

    obs = jnp.array([[0.5, -1.0], [2.0, 1.0]])
    noise = jnp.array([[1.0, 0.0], [0.0, 1.0]])  # ||n W||^2 = 1, 4: mean 2.5
    nxt = obs + jnp.array([[0.0, 1.0], [3.0, 0.0]])  # ||(s - s') W||^2 = 4, 9: mean 6.5
    assert float(caps_penalty(act, obs, nxt, noise, 2.0, 0.0)) == pytest.approx(5.0)
    assert float(caps_penalty(act, obs, nxt, noise, 0.0, 3.0)) == pytest.approx(19.5)
    assert float(caps_penalty(act, obs, nxt, noise, 2.0, 3.0)) == pytest.approx(24.5)
    rng = np.random.default_rng(1)
    w = rng.normal(size=(5, 3))
    o, o2, n = (rng.normal(size=(32, 5)) for _ in range(3))
    want = 0.7 * np.mean(np.sum((n @ w) ** 2, 1)) + 1.3 * np.mean(np.sum(((o - o2) @ w) ** 2, 1))
    got = caps_penalty(lambda x: x @ jnp.asarray(w, jnp.float32), *(jnp.asarray(x, jnp.float32)
                       for x in (o, o2, n)), 0.7, 1.3)  # fmt: skip
    assert float(got) == pytest.approx(want, rel=1e-5)


def test_caps_class_per_setting_and_bad_settings():
    assert caps_sac(1.0, 0.5, 0.05) is caps_sac(1.0, 0.5, 0.05)
    assert caps_sac(1.0, 0.5, 0.05) is not caps_sac(1.0, 0.5, 0.1)
    assert caps_sac(1.0, 0.5, 0.05).caps == {"caps_spatial": 1.0, "caps_temporal": 0.5,
                                             "caps_sigma": 0.05}  # fmt: skip
    with pytest.raises(ValueError, match="CAPS needs spatial >= 0, temporal >= 0 and sigma > 0"):
        caps_sac(1.0, 0.0, 0.0)


def test_the_temporal_term_enters_the_actor_loss_with_its_weight():
    """Two CAPS classes differing only in lambda_T, one actor step from the same state and
    key: their losses differ by (difference of lambda_T) * mean ||a(s) - a(s')||^2 of the
    actor before the step, and not at all when s' = s."""
    from experiments import runs as T

    model = T.algo_class("sac", "sbx")("MlpPolicy", gym.make("FourWS-Curve-v0"), seed=0,
                                       policy_kwargs={"net_arch": [16, 16]})  # fmt: skip
    p = model.policy
    rng = np.random.default_rng(0)
    obs = jnp.asarray(rng.normal(size=(8, *model.observation_space.shape)), jnp.float32)
    nxt = obs + 0.5 * jnp.asarray(rng.normal(size=obs.shape), jnp.float32)
    key = model.key

    def loss(lam, next_obs):
        out = caps_sac(0.0, lam, 0.05).update_actor_and_temperature(
            p.actor_state, p.qf_state, model.ent_coef_state, obs, next_obs, -1.0, key)
        return float(out[3])

    def mode(o):
        return p.actor_state.apply_fn(p.actor_state.params, o).mode()

    gap = float(jnp.mean(jnp.sum((mode(obs) - mode(nxt)) ** 2, axis=-1)))
    assert gap > 0
    assert loss(10.0, nxt) - loss(1.0, nxt) == pytest.approx(9.0 * gap, rel=1e-4, abs=1e-6)
    assert loss(10.0, obs) == pytest.approx(loss(1.0, obs), abs=1e-6)


def test_caps_run_records_its_settings_and_ships_an_sb3_model(tmp_path):
    """A tiny run with the CAPS keys: run.json records them (defaults filled in); the
    final_model.zip is an SB3 SAC acting as the SBX model and loads with agents.load_policy."""
    from sbx import SAC as SbxSAC
    from stable_baselines3 import SAC

    from agents import load_policy
    from experiments import runs as T
    from experiments import train

    assert set(T.CAPS_KEYS) <= set(T.algo_keys("sac", "sbx"))
    rec = train.train(_train_args(
        tmp_path, "sac", backend="sbx", timesteps=200, n_envs=2,
        hyperparams=["learning_starts=50", "batch_size=32", "caps_spatial=2", "caps_temporal=1"],
    ))  # fmt: skip
    out = tmp_path / "sac"
    caps = {"caps_spatial": 2.0, "caps_temporal": 1.0, "caps_sigma": 0.05}
    assert rec["caps"] == caps
    saved = json.loads((out / "run.json").read_text())
    assert saved["caps"] == caps and saved["hyperparams"]["caps_spatial"] == 2
    assert not any(k.startswith("caps") for k in saved["algo_kwargs"])
    x = SbxSAC.load(out / "final_model_sbx.zip")
    s = SAC.load(out / "final_model.zip", device="cpu")
    obs = np.random.default_rng(0).normal(size=(16, *x.observation_space.shape)).astype(np.float32)
    np.testing.assert_allclose(
        s.predict(obs, deterministic=True)[0], x.predict(obs, deterministic=True)[0], atol=1e-5
    )
    policy = load_policy(str(out / "final_model.zip"), gym.make("FourWS-Curve-v0"))
    np.testing.assert_allclose(
        policy.predict(obs[:3])[0], x.predict(obs[:3], deterministic=True)[0], atol=1e-5
    )
