"""The RLlib backend's pure-Python parts, without Ray: the missing-extra error, the mapping of
the Zoo hyperparameters onto RLlib's settings, the runners' env and car seeds, ``run.json``,
and the torch-only reload of an exported actor. Training with Ray itself runs in
``.ci/rllib_check.sh`` (``tests_rllib/``)."""

from __future__ import annotations

import argparse
import json
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch

import fourws_gym  # noqa: F401
from agents import load_policy
from agents.rl import RLlibPolicy, agent_meta, policy_env_kwargs
from experiments import train as T
from experiments import train_rllib as R
from fourws_gym.envs.vector import FourWSVectorEnv

torch.set_num_threads(1)


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    T.add_arguments(p)
    return p.parse_args(list(argv))


def _shipped(algo: str, runners: int = 2, per_runner: int | None = None) -> dict:
    raw = T.load_hyperparams(algo, "FourWS-CurveRandom-v0")
    algo_kwargs, run = T.process_hyperparams(raw, algo)
    runners, per = R.split_cars(run["n_envs"], runners, per_runner)
    mapped = {k: v for k, v in raw.items() if k not in R.RUN_KEYS}
    return R.rllib_settings(algo, mapped, algo_kwargs.get("policy_kwargs"), run["n_timesteps"],
                            runners, per, run["normalize_kwargs"])  # fmt: skip


# --- the missing extra ------------------------------------------------------------------------
def test_backend_rllib_without_ray_names_the_extra(monkeypatch, capsys, tmp_path):
    from experiments import cli

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(SystemExit) as e:
        cli.main(["train", "--backend", "rllib", "--algo", "ppo", "--out", str(tmp_path / "r")])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--backend rllib needs Ray RLlib" in err and "pip install -e '.[rllib]'" in err
    assert not (tmp_path / "r").exists()  # nothing started


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--algo", "ppo", "--num-env-runners", "2"], "--num-env-runners needs --backend rllib"),
        (["--algo", "ppo", "--address", "auto"], "--address needs --backend rllib"),
        (["--backend", "rllib", "--ship", "x"], "--ship is for the SB3 backend"),
        (["--backend", "rllib", "--record-nominal", "ppo_seed0"], "--record-nominal is for"),
    ],
)
def test_backend_option_errors(argv, message, capsys):
    with pytest.raises(SystemExit) as e:
        T.run(_args(*argv))
    assert e.value.code == 2 and message in capsys.readouterr().err


def test_sb3_backend_is_the_default():
    assert _args("--algo", "ppo").backend == "sb3"


# --- the hyperparameter mapping ---------------------------------------------------------------
def test_shipped_ppo_maps_onto_rllib():
    """ppo.yml: 16 cars x 256 steps a rollout, minibatches of 256, 10 epochs, the linear
    learning-rate decay over the whole run, separate 64x64 tanh actor and critic, a free
    log-std from -1, rewards normalised as VecNormalize(norm_reward=True) does."""
    rs = _shipped("ppo")
    assert rs["env_runners"] == {"num_env_runners": 2, "num_envs_per_env_runner": 8,
                                 "rollout_fragment_length": 256}  # fmt: skip
    t = rs["training"]
    assert t["train_batch_size_per_learner"] == 256 * 16 and rs["cars"] == 16
    assert (t["minibatch_size"], t["num_epochs"]) == (256, 10)
    assert (t["gamma"], t["lambda_"], t["clip_param"]) == (0.99, 0.95, 0.2)
    assert (t["entropy_coeff"], t["vf_loss_coeff"], t["grad_clip"]) == (0.0, 0.5, 0.5)
    assert t["grad_clip_by"] == "global_norm"
    assert t["lr"] == [[0, 3e-4], [1_000_000, 0.0]]
    assert t["use_kl_loss"] is False and t["vf_clip_param"] == R.VF_CLIP_OFF
    assert rs["model_config"] == {"fcnet_hiddens": [64, 64], "fcnet_activation": "tanh",
                                  "head_fcnet_hiddens": [], "vf_share_layers": False,
                                  "free_log_std": True}  # fmt: skip
    assert rs["log_std_init"] == -1.0
    assert rs["reward_normalization"] == {"gamma": 0.99, "clip": 10.0, "epsilon": 1e-8}


def test_shipped_sac_maps_onto_rllib():
    """sac.yml: 8 cars, 4 updates of 256 samples every 2 vector steps (16 transitions), as
    RLlib 2.60 counts them: round(training_intensity / native) updates per training step,
    native = batch / (rollout_fragment_length x cars per runner x (runners + 1))."""
    for runners in (0, 1, 2, 4):
        rs = _shipped("sac", runners)
        t, er = rs["training"], rs["env_runners"]
        native = 256 / (er["rollout_fragment_length"] * er["num_envs_per_env_runner"]
                        * (er["num_env_runners"] + 1))  # fmt: skip
        assert round(t["training_intensity"] / native) == 4
        assert er["rollout_fragment_length"] == 2 and rs["cars"] == 8
    assert (t["actor_lr"], t["critic_lr"], t["alpha_lr"]) == (3e-4, 3e-4, 3e-4)
    assert t["replay_buffer_config"] == {"type": "EpisodeReplayBuffer", "capacity": 300_000}
    assert t["num_steps_sampled_before_learning_starts"] == 5000
    assert (t["train_batch_size_per_learner"], t["tau"], t["gamma"]) == (256, 0.005, 0.99)
    assert t["initial_alpha"] == 1.0 and t["target_entropy"] == "auto"
    assert rs["model_config"] == {"fcnet_hiddens": [64, 64], "fcnet_activation": "relu",
                                  "head_fcnet_hiddens": []}  # fmt: skip
    assert rs["log_std_init"] is None


def test_cars_split_over_runners():
    assert R.split_cars(16, 2, None) == (2, 8)
    assert R.split_cars(16, 3, None) == (3, 6)  # 18 cars: whole cars per runner
    assert R.split_cars(16, 0, None) == (0, 16)  # sampling in the driver
    assert R.split_cars(16, 4, 2) == (4, 2)


@pytest.mark.parametrize(
    ("algo", "hp", "policy_kwargs", "normalize", "message"),
    [
        ("ppo", {"target_kl": 0.01}, None, None, "hyperparameter target_kl: no RLlib mapping"),
        ("sac", {"use_sde": True}, None, None, "hyperparameter use_sde: no RLlib mapping"),
        ("ppo", {}, {"net_arch": {"pi": [64], "vf": [32]}}, None, "the same layers"),
        ("ppo", {}, {"ortho_init": False}, None, "policy_kwargs: no RLlib mapping for ortho_init"),
        ("ppo", {}, {"net_arch": []}, None, "a list of layer widths"),
        ("ppo", {}, None, {"norm_obs": True, "norm_reward": True}, "normalises rewards only"),
        ("sac", {"ent_coef": 0.1}, None, None, "always learns the entropy coefficient"),
        ("sac", {"gradient_steps": -1}, None, None, "gradient_steps=-1"),
        ("sac", {"train_freq": [1, "episode"]}, None, None, "maps only [n, 'step']"),
    ],
)
def test_unmapped_hyperparameters_are_named(algo, hp, policy_kwargs, normalize, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        R.rllib_settings(algo, hp, policy_kwargs, 1000, 2, 4, normalize)


def test_rllib_options_map_unknown_keys_to_a_usage_error(capsys, monkeypatch, tmp_path):
    """A key without an RLlib counterpart stops the run before Ray starts."""
    monkeypatch.setattr(R, "require_ray", lambda: None)
    monkeypatch.setitem(sys.modules, "ray", None)
    args = _args("--backend", "rllib", "--algo", "ppo", "--hyperparams", "target_kl=0.02",
                 "--out", str(tmp_path / "r"))  # fmt: skip
    with pytest.raises(SystemExit):
        R.train(args)
    assert "hyperparameter target_kl: no RLlib mapping for ppo" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


# --- the runners' env -------------------------------------------------------------------------
def test_car_seeds_are_the_sb3_runs_cars():
    """Runner w (1-based) of R runners x n cars seeds base + (w - 1) n ... : together
    exactly the SB3 run's cars base + 0 ... base + R n - 1, disjoint."""
    seeds = [s for w in (1, 2) for s in R.car_seeds(7000, w, 8)]
    assert seeds == list(range(7000, 7016))
    assert R.car_seeds(7000, 0, 16) == list(range(7000, 7016))  # the driver's own runner


def test_runner_env_seeds_and_empty_info():
    """RLlib resets runner w with seed rllib_seed + w; its cars start as the native vector
    env's cars seeded car_seed + (w - 1) n + j, and info stays empty."""
    cfg = {"env_id": "FourWS-CurveRandom-v0", "env_kwargs": {}, "car_seed": 3000,
           "rllib_seed": 3, "reward_normalization": None, "num_envs": 4}  # fmt: skip
    env = R.make_runner_env(cfg)
    obs, info = env.reset(seed=3 + 2)  # runner 2
    ref = gym.make_vec("FourWS-CurveRandom-v0", num_envs=4, vectorization_mode="vector_entry_point")
    ref_obs, _ = ref.reset(seed=[3004, 3005, 3006, 3007])
    np.testing.assert_array_equal(obs, ref_obs)
    assert info == {} and isinstance(env.unwrapped, FourWSVectorEnv)
    a = np.zeros((4, 2))
    o1, r1, *_, i1 = env.step(a)
    o2, r2, *_ = ref.step(a)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)
    assert i1 == {}


def test_runner_env_normalises_rewards_as_vecnormalize():
    """With reward_normalization the reward is r / sqrt(var(discounted return) + eps),
    clipped at +-10 (SB3's VecNormalize(norm_reward=True) defaults)."""
    cfg = {"env_id": "FourWS-CurveRandom-v0", "env_kwargs": {}, "car_seed": 0, "rllib_seed": 0,
           "reward_normalization": {"gamma": 0.99, "clip": 10.0, "epsilon": 1e-8},
           "num_envs": 2}  # fmt: skip
    env, ref = R.make_runner_env(cfg), R.make_runner_env({**cfg, "reward_normalization": None})
    env.reset(seed=1)
    ref.reset(seed=1)
    ret = np.zeros(2)
    returns = []
    for _ in range(5):
        a = np.full((2, 2), 0.3)
        _, r, term, *_ = env.step(a)
        _, raw, *_ = ref.step(a)
        ret = ret * 0.99 * (1 - term) + raw
        returns.append(ret.copy())
    var = np.var(np.concatenate(returns))
    # gymnasium's running moments start from count 1e-4 (as SB3's RunningMeanStd)
    np.testing.assert_allclose(r, np.clip(raw / np.sqrt(var + 1e-8), -10, 10), rtol=2e-3)


# --- run.json ---------------------------------------------------------------------------------
def test_run_record_has_the_sb3_fields(tmp_path):
    """Every field of the SB3 path's run.json (from a tiny SB3 run), plus backend, the
    RLlib section and valid JSON (no inf/NaN)."""
    sb3 = T.train(_args("--algo", "ppo", "--timesteps", "64", "--n-envs", "2", "--hyperparams",
                        "n_steps=32", "batch_size=32", "n_epochs=1", "--eval-episodes", "1",
                        "--eval-freq", "64", "--no-progress", "--no-tensorboard",
                        "--out", str(tmp_path / "sb3")))  # fmt: skip
    assert sb3["backend"] == "sb3"
    args = _args("--backend", "rllib", "--algo", "ppo", "--seed", "3")
    raw = T.load_hyperparams("ppo", args.env)
    algo_kwargs, run = T.process_hyperparams(raw, "ppo")
    rs = _shipped("ppo")
    rec = R.run_record(args, raw, run, rs, out=tmp_path / "rl", address=None, steps=4106,
                       iterations=1, wall_s=20.0, returns=np.array([-1.0, -3.0]),
                       lengths=np.array([400, 380]), best_return=-2.0, obs_shape=[16],
                       action_shape=[2], versions={"ray": "2.60.0"}, torch_threads=1)  # fmt: skip
    assert set(sb3) - {"shipped"} <= set(rec)
    assert rec["backend"] == "rllib" and rec["train_env_seed"] == 3000 and rec["n_envs"] == 16
    assert rec["steps_per_s"] == 205.3
    assert rec["final_eval"] == {"validation_seed": T.VALIDATION_SEED, "n_episodes": 2,
                                 "mean_return": -2.0, "std_return": 1.0,
                                 "mean_length": 390.0}  # fmt: skip
    assert rec["rllib"]["module_checkpoint"] == (
        "final_checkpoint/learner_group/learner/rl_module/default_policy"
    )
    json.loads(json.dumps(rec, allow_nan=False))


# --- the exported actor, reloaded with torch alone --------------------------------------------
class _Head(torch.nn.Module):
    def __init__(self, n_in, n_out):
        super().__init__()
        self.net = torch.nn.Sequential(torch.nn.Linear(n_in, n_out))


class _Encoder(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.net = torch.nn.Sequential(torch.nn.Linear(16, 8), torch.nn.Tanh())


class _FakeModule(torch.nn.Module):
    """The attributes of RLlib's default PPO / SAC modules that the actor reads."""

    def __init__(self, algo, out):
        super().__init__()
        torch.manual_seed(0)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = gym.spaces.Box(-10.0, 10.0, (16,), np.float32)
        if algo == "ppo":
            self.encoder = torch.nn.Module()
            self.encoder.actor_encoder = _Encoder()
        else:
            self.pi_encoder = _Encoder()
        self.pi = _Head(8, out)


@pytest.mark.parametrize(("algo", "out"), [("ppo", 2), ("ppo", 4), ("sac", 4)])
def test_exported_actor_reloads_through_load_policy(algo, out, tmp_path):
    """The .pt2 of a run folder is the module's actor: the location (first half of the
    distribution inputs), tanh for SAC, clipped to the action space; load_policy and
    fourws evaluate's controller list take the folder."""
    from experiments import evaluate as E

    module = _FakeModule(algo, out)
    run = tmp_path / f"rllib_{algo}"
    run.mkdir()
    R.export_actor(module, algo, run / R.POLICY_FILE, 16)
    (run / "run.json").write_text(json.dumps({"backend": "rllib", "algo": algo, "seed": 5,
                                              "eval_env_kwargs": {}, "action_mode": "gains",
                                              "rllib": {"observation_shape": [16],
                                                        "action_shape": [2]}}))  # fmt: skip
    obs = np.random.default_rng(1).uniform(-10, 10, (33, 16)).astype(np.float32)
    enc = module.encoder.actor_encoder if algo == "ppo" else module.pi_encoder
    with torch.no_grad():
        loc = module.pi.net(enc.net(torch.as_tensor(obs))).numpy()[:, :2]
    expected = np.clip(np.tanh(loc) if algo == "sac" else loc, -1, 1)
    env = gym.make("FourWS-Curve-v0")
    policy = load_policy(run, env)
    assert isinstance(policy, RLlibPolicy) and policy.name == run.name
    act, state = policy.predict(obs)
    np.testing.assert_allclose(act, expected, rtol=0, atol=1e-6)
    assert state is None and np.abs(act).max() <= 1.0
    if algo == "ppo":
        assert np.abs(act).max() == 1.0  # this untrained net saturates: clipped, not squashed
    one, _ = policy.predict(obs[0])
    np.testing.assert_allclose(one, act[0], rtol=0, atol=1e-6)  # float32 BLAS
    assert load_policy(run / R.POLICY_FILE).name == f"{run.name}/final_policy"
    assert agent_meta(run)["seed"] == 5 and policy_env_kwargs(run) == {"action_mode": "gains"}
    agents = E.expand_controllers([str(run)])
    assert [(a.controller, a.seed) for a in agents] == [(run.name, 5)]
    with pytest.raises(ValueError, match="action_mode='gains'"):
        load_policy(run, gym.make("FourWS-Curve-v0", action_mode="delta_r"))
    with pytest.raises(ValueError, match="deterministic actor only"):
        policy.predict(obs, deterministic=False)


def test_rllib_folder_errors(tmp_path, capsys):
    from experiments import evaluate as E

    run = tmp_path / "rl"
    run.mkdir()
    (run / "run.json").write_text(json.dumps({"backend": "rllib"}))
    with pytest.raises(FileNotFoundError, match="no such RLlib policy"):
        load_policy(run)
    with pytest.raises(SystemExit):
        E.expand_controllers([str(run)])
    assert "no such file" in capsys.readouterr().err
    (run / R.POLICY_FILE).write_bytes(b"not a program")
    with pytest.raises(ValueError, match="not a readable torch.export program"):
        load_policy(run)
