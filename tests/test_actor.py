"""agents.actor: an SB3 MLP actor in float64, in a fixed order, the same bits on any CPU."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import fourws_gym  # noqa: F401
from agents.actor import MLPActor, mlp_actor
from agents.rl import SB3Policy, load_sb3_policy, pretrained_dir, shipped_agents

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]
SHIPPED = shipped_agents()


def _obs(n, seed=0):
    return np.random.default_rng(seed).normal(0.0, 1.5, (n, 16)).astype(np.float32)


def _torch64(model, obs):
    """The deterministic action of SB3's own networks, evaluated in float64 by torch."""
    import copy

    policy = copy.deepcopy(model.policy).double()
    x = torch.as_tensor(np.asarray(obs, dtype=np.float64))
    with torch.no_grad():
        if hasattr(policy, "actor"):  # SAC: tanh(mu), rescaled (the space is [-1, 1])
            return torch.tanh(policy.actor.mu(policy.actor.latent_pi(x))).numpy()
        latent = policy.mlp_extractor.forward_actor(x)
        return policy.action_net(latent).clamp(-1, 1).numpy()


def _small_model(algo, **policy_kwargs):
    from stable_baselines3 import PPO, SAC

    env = gym.make("FourWS-Curve-v0")
    cls = {"ppo": PPO, "sac": SAC}[algo]
    return cls("MlpPolicy", env, seed=1, device="cpu", policy_kwargs=policy_kwargs or None)


@pytest.mark.parametrize("name", SHIPPED or ["none"])
def test_shipped_actor_equals_torch_in_float64_and_sb3_in_float32(name):
    if name == "none":
        pytest.skip("no shipped RL agents")
    whole = load_sb3_policy(pretrained_dir() / f"{name}.zip")
    pol = getattr(whole, "learned", whole)  # a residual agent's own model (agents.residual)
    assert pol.actor is not None
    obs = _obs(200)
    ours = pol.actor(obs)
    np.testing.assert_allclose(ours, _torch64(pol.model, obs), rtol=0, atol=1e-12)
    sb3, _ = pol.model.predict(obs, deterministic=True)
    np.testing.assert_allclose(ours, sb3, rtol=0, atol=2e-5)
    act, state = whole.predict(obs[0])
    assert act.shape == (2,) and act.dtype == np.float32 and state is None


@pytest.mark.parametrize(("algo", "kw"), [("ppo", {}), ("sac", {}),
                                          ("ppo", {"activation_fn": torch.nn.ReLU}),
                                          ("sac", {"net_arch": [32, 16, 8]})])  # fmt: skip
def test_actor_of_fresh_models_of_every_supported_form(algo, kw):
    model = _small_model(algo, **kw)
    actor = mlp_actor(model)
    assert actor is not None
    obs = _obs(64, seed=2)
    np.testing.assert_allclose(actor(obs), _torch64(model, obs), rtol=0, atol=1e-12)


def test_actions_do_not_depend_on_batch_size_row_order_or_memory_layout():
    model = _small_model("sac")
    actor = mlp_actor(model)
    obs = _obs(97, seed=4)
    whole = actor(obs)
    one_by_one = np.stack([actor(o) for o in obs])
    np.testing.assert_array_equal(whole, one_by_one)
    for size in (3, 4, 16):
        parts = np.concatenate([actor(obs[i : i + size]) for i in range(0, len(obs), size)])
        np.testing.assert_array_equal(whole, parts)
    perm = np.random.default_rng(0).permutation(len(obs))
    np.testing.assert_array_equal(whole[perm], actor(obs[perm]))
    np.testing.assert_array_equal(whole, actor(np.asfortranarray(obs)))
    np.testing.assert_array_equal(whole, actor(obs.astype(np.float64)))


def test_actions_are_the_same_bits_when_compiled_for_another_cpu(tmp_path):
    """numba compiled for a generic x86-64 (SSE2, no AVX, no FMA) gives the bits it gives
    compiled for this CPU: the order of operations is fixed, not left to the target."""
    model = _small_model("ppo")
    actor = mlp_actor(model)
    obs = _obs(50, seed=5)
    np.savez(tmp_path / "actor.npz", params=actor.params, dims=actor.dims, obs=obs)
    here = actor(obs)
    script = (
        "import numpy as np, sys\n"
        "from agents.actor import MLPActor\n"
        "d = np.load(sys.argv[1])\n"
        "dims, p = d['dims'], d['params']\n"
        "layers, off = [], 0\n"
        "for i in range(len(dims) - 1):\n"
        "    n_in, n_out = int(dims[i]), int(dims[i + 1])\n"
        "    w = p[off:off + n_in * n_out].reshape(n_out, n_in); off += n_in * n_out\n"
        "    layers.append((w, p[off:off + n_out])); off += n_out\n"
        "a = MLPActor(layers, 'tanh', False, -1.0, 1.0)(d['obs'])\n"
        "np.save(sys.argv[2], a)\n"
    )
    env = dict(os.environ, NUMBA_CPU_NAME="generic", NUMBA_CPU_FEATURES="",
               NUMBA_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=str(ROOT))  # fmt: skip
    subprocess.run([sys.executable, "-c", script, str(tmp_path / "actor.npz"),
                    str(tmp_path / "generic.npy")], env=env, check=True, cwd=ROOT)  # fmt: skip
    np.testing.assert_array_equal(here, np.load(tmp_path / "generic.npy"))


def test_unsupported_policies_fall_back_to_sb3():
    model = _small_model("ppo", activation_fn=torch.nn.LeakyReLU)
    assert mlp_actor(model) is None
    pol = SB3Policy(model)
    obs = _obs(1)[0]
    np.testing.assert_array_equal(pol.predict(obs)[0], model.predict(obs, deterministic=True)[0])
    sde = _small_model("ppo", log_std_init=-1.0)
    sde.policy.use_sde = True
    assert mlp_actor(sde) is None


def test_actor_errors_name_the_rule():
    actor = mlp_actor(_small_model("ppo"))
    with pytest.raises(ValueError, match=r"expected \(16,\) or \(n, 16\)"):
        actor(np.zeros(15))
    with pytest.raises(ValueError, match="activation must be one of"):
        MLPActor([(np.eye(2), np.zeros(2))], "gelu", False, -1, 1)
    with pytest.raises(ValueError, match="do not follow"):
        MLPActor([(np.eye(2), np.zeros(2)), (np.eye(3), np.zeros(3))], "tanh", False, -1, 1)
    pol = SB3Policy(_small_model("sac"))
    with pytest.raises(ValueError, match=r"expected \(16,\) or \(n, 16\)"):
        pol.predict(np.zeros((2, 3, 16)))


def test_shipped_records_state_their_tolerance_and_how_it_was_measured():
    for name in SHIPPED:
        rec = json.loads((pretrained_dir() / f"{name}.json").read_text())["nominal_eval"]
        tol = rec["tolerance"]
        assert "1-ulp" in tol["measured_by"]
        for k, spread in tol["spread"].items():
            assert tol["rel"][k] >= spread and np.isfinite(tol["rel"][k]), (name, k)
