"""The optional SBX backend of SAC training (``--backend sbx``), with ``sbx-rl`` installed:
run by ``.ci/sbx_check.sh`` in its own environment (the main suite has no JAX)."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import torch

import fourws_gym  # noqa: F401
from tests.test_rl import _train_args

torch.set_num_threads(1)


def test_sbx_run_ships_an_sb3_model_with_the_same_actions_and_values(tmp_path):
    """A tiny SBX run: final_model.zip is an SB3 SAC whose deterministic actions and both
    critics equal the SBX model's (final_model_sbx.zip) to float32 rounding; it loads
    through agents.load_policy; run.json records the backend and SBX's version."""
    from sbx import SAC as SbxSAC
    from stable_baselines3 import SAC

    from agents import load_policy
    from experiments import train

    rec = train.train(
        _train_args(
            tmp_path, "sac", backend="sbx", timesteps=200, n_envs=2,
            hyperparams=["learning_starts=50", "batch_size=32"],
        )
    )  # fmt: skip
    out = tmp_path / "sac"
    assert rec["backend"] == "sbx" and rec["versions"]["sbx"] and rec["versions"]["jax"]
    assert json.loads((out / "run.json").read_text())["backend"] == "sbx"
    x = SbxSAC.load(out / "final_model_sbx.zip")
    s = SAC.load(out / "final_model.zip", device="cpu")
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(64, *x.observation_space.shape)).astype(np.float32)
    act = rng.uniform(-1, 1, size=(64, *x.action_space.shape)).astype(np.float32)
    np.testing.assert_allclose(
        s.predict(obs, deterministic=True)[0], x.predict(obs, deterministic=True)[0], atol=1e-5
    )
    q_x = np.asarray(x.policy.qf.apply(x.policy.qf_state.params, obs, act))
    q_t = np.asarray(x.policy.qf.apply(x.policy.qf_state.target_params, obs, act))
    with torch.no_grad():
        o, a = torch.as_tensor(obs), torch.as_tensor(act)
        q_s = torch.stack(s.critic(o, a)).numpy()
        q_st = torch.stack(s.critic_target(o, a)).numpy()
    np.testing.assert_allclose(q_s, q_x, atol=1e-5)
    np.testing.assert_allclose(q_st, q_t, atol=1e-5)
    assert s.num_timesteps == x.num_timesteps == rec["n_timesteps"]
    policy = load_policy(str(out / "final_model.zip"), gym.make("FourWS-Curve-v0"))
    np.testing.assert_allclose(
        policy.predict(obs[:3])[0], x.predict(obs[:3], deterministic=True)[0], atol=1e-5
    )


def test_tune_with_sbx_trains_its_trials_on_sbx_and_keeps_the_backend_with_the_study(tmp_path):
    """``fourws tune --backend sbx``: the trial trains SBX's SAC; the study records the
    backend, and resuming it with SB3 is refused."""
    import contextlib
    import io

    import optuna
    import pytest

    from experiments.cli import main

    out = tmp_path / "sweep"
    argv = ["tune", "--algo", "sac", "--backend", "sbx", "--trials", "1", "--out", str(out),
            "--timesteps", "64", "--n-evaluations", "1", "--eval-episodes", "1", "--n-envs", "2",
            "--env-kwargs", "max_episode_steps=20", "--hyperparams", "learning_starts=16",
            "batch_size=32"]  # fmt: skip
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(argv) == 0
    storage = f"sqlite:///{(out / 'study.db').resolve()}"
    study = optuna.load_study(study_name="sac-FourWS-CurveRandom-v0", storage=storage)
    assert study.user_attrs["settings"]["backend"] == "sbx"
    assert [t.state.name for t in study.trials] == ["COMPLETE"]
    with pytest.raises(SystemExit) as e, contextlib.redirect_stderr(io.StringIO()) as err:
        main([a for a in argv if a not in ("--backend", "sbx")])
    assert e.value.code == 2
    assert "the stored study was run with other --backend ('sbx', now 'sb3')" in err.getvalue()
