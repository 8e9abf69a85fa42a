"""The RLlib backend end to end, with Ray installed (``.ci/rllib_check.sh`` runs this file in
its own virtual environment with ``pip install -e ".[rllib]"``; the main suite, without Ray,
does not collect it: ``testpaths = ["tests"]``).

One PPO training iteration (2 env runners x 8 cars of the native vector env, 4096 steps) on
an existing Ray cluster (``--address``: a head node this file starts on this machine) and a
short SAC run on a local Ray (the default) through ``fourws train --backend rllib``; then the
run folder's provenance,
its reload through ``agents.load_policy`` (torch only) against RLlib's own deterministic
action pipeline, and ``fourws evaluate`` on the reloaded PPO policy.
"""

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
from agents import load_policy
from agents.rl import RLlibPolicy
from experiments import train_rllib

REPO = Path(__file__).resolve().parent.parent
#: The SB3 path's run.json fields (experiments.train.train), all of which RLlib's writes.
SB3_FIELDS = {
    "command", "cwd_relative_out", "backend", "algo", "env_id", "seed", "train_env_seed",
    "n_timesteps", "n_timesteps_requested", "n_envs", "vec_env", "policy", "normalize",
    "env_kwargs", "eval_env_kwargs", "hyperparams", "algo_kwargs", "versions", "git_commit",
    "cpu", "wall_time_s", "steps_per_s", "final_eval", "best_eval_mean_return",
    "obs_normalization",
}  # fmt: skip


def _train(tmp: Path, algo: str, *extra: str) -> Path:
    out = tmp / f"rllib_{algo}"
    cmd = [sys.executable, "-m", "experiments.cli", "train", "--backend", "rllib", "--algo",
           algo, "--num-env-runners", "2", "--eval-episodes", "2", "--no-progress", "--out",
           str(out), *extra]  # fmt: skip
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900, check=False)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert f"rllib {algo} seed 0:" in r.stdout
    return out


@pytest.fixture(scope="module")
def cluster():
    """A one-node Ray cluster on this machine (at its own node address, as a local Ray),
    ended after the module's tests."""
    from ray.cluster_utils import Cluster

    c = Cluster(initialize_head=True, head_node_args={
        "num_cpus": 2, "include_dashboard": False, "object_store_memory": 256 * 2**20})  # fmt: skip
    yield c
    c.shutdown()


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory, cluster) -> Path:
    return _train(tmp_path_factory.mktemp("ppo"), "ppo", "--timesteps", "4096", "--address",
                  cluster.address)  # fmt: skip


@pytest.fixture(scope="module")
def sac_run(tmp_path_factory) -> Path:
    return _train(tmp_path_factory.mktemp("sac"), "sac", "--timesteps", "320",
                  "--hyperparams", "learning_starts=160", "--eval-freq", "1000000")  # fmt: skip


def _module(run: Path):
    from ray.rllib.core.rl_module.rl_module import RLModule

    rec = json.loads((run / "run.json").read_text())
    return RLModule.from_checkpoint(str(run / rec["rllib"]["module_checkpoint"]))


def _rllib_deterministic(module, obs: np.ndarray) -> np.ndarray:
    """RLlib's own env-runner path: forward_inference, the inference distribution's
    deterministic sample, then the module-to-env unsquash and clip (normalize_actions)."""
    from ray.rllib.utils.spaces.space_utils import unsquash_action

    with torch.no_grad():
        logits = module.forward_inference({"obs": torch.as_tensor(obs)})["action_dist_inputs"]
        dist = module.get_inference_action_dist_cls().from_logits(logits).to_deterministic()
        return unsquash_action(dist.sample().numpy(), module.action_space)


def test_ppo_run_record(ppo_run, cluster):
    rec = json.loads((ppo_run / "run.json").read_text())
    assert SB3_FIELDS <= set(rec)
    assert rec["backend"] == "rllib" and rec["algo"] == "ppo"
    assert rec["rllib"]["address"] == cluster.address  # the cluster, not a local Ray
    assert rec["rllib"]["num_env_runners"] == 2 and rec["rllib"]["num_envs_per_env_runner"] == 8
    assert rec["n_envs"] == 16 and rec["n_timesteps"] >= 4096
    assert rec["rllib"]["iterations"] == 1  # one training iteration: 256 steps x 16 cars
    assert rec["versions"]["ray"] == train_rllib.RAY_VERSION
    assert rec["versions"]["gymnasium"] == gym.__version__
    assert rec["final_eval"]["n_episodes"] == 2
    assert np.isfinite(rec["final_eval"]["mean_return"])
    t = rec["algo_kwargs"]["training"]
    assert t["train_batch_size_per_learner"] == 4096 and t["minibatch_size"] == 256
    ev = np.load(ppo_run / "evaluations.npz")
    assert ev["results"].shape == (1, 2) and ev["timesteps"][0] == rec["n_timesteps"]
    json.loads((ppo_run / "run.json").read_text(), parse_constant=pytest.fail)  # no inf/NaN


def test_ppo_log_std_init(ppo_run):
    """SB3's log_std_init=-1 became the free log-std's start value (one iteration moves it
    by at most lr x epochs x minibatches under Adam: 3e-4 x 160 < 0.05)."""
    log_std = _module(ppo_run).pi.log_std.detach().numpy()
    np.testing.assert_allclose(log_std, -1.0, atol=0.05)


@pytest.mark.parametrize("which", ["ppo", "sac"])
def test_reload_equals_rllib_pipeline(which, ppo_run, sac_run):
    run = {"ppo": ppo_run, "sac": sac_run}[which]
    env = gym.make("FourWS-Curve-v0")
    policy = load_policy(run, env)
    assert isinstance(policy, RLlibPolicy)
    module = _module(run)
    rng = np.random.default_rng(0)
    obs = rng.uniform(-3, 3, size=(256, 16)).astype(np.float32)
    act, state = policy.predict(obs, deterministic=True)
    assert state is None and act.shape == (256, 2) and act.dtype == np.float32
    assert np.all(np.abs(act) <= 1.0)
    expected = _rllib_deterministic(module, obs)
    if which == "sac":
        # RLlib 2.60's deterministic SquashedGaussian sample is the location before the
        # tanh, which its env runner clips; the exported actor squashes it instead (the
        # mode of the distribution SAC trained, as SB3's SAC acts)
        loc = _loc(module, obs)
        np.testing.assert_allclose(expected, np.clip(loc, -1, 1), rtol=0, atol=1e-6)
        expected = np.tanh(loc)
    np.testing.assert_allclose(act, expected, rtol=0, atol=1e-6)
    one, _ = policy.predict(obs[0])
    np.testing.assert_allclose(one, act[0], rtol=0, atol=1e-6)  # float32 BLAS
    with pytest.raises(ValueError, match="deterministic actor only"):
        policy.predict(obs, deterministic=False)


def _loc(module, obs):
    with torch.no_grad():
        logits = module.forward_inference({"obs": torch.as_tensor(obs)})["action_dist_inputs"]
    return logits[:, :2].numpy()


def test_sac_run_record(sac_run):
    rec = json.loads((sac_run / "run.json").read_text())
    assert rec["rllib"]["address"] is None and rec["n_envs"] == 8  # a local Ray; sac.yml's cars
    t = rec["algo_kwargs"]["training"]
    assert t["num_steps_sampled_before_learning_starts"] == 160 and rec["n_timesteps"] >= 320


def test_evaluate_reloaded_policy(ppo_run, tmp_path):
    """``fourws evaluate`` takes the run folder like any controller (the nominal episode)."""
    cmd = [sys.executable, "-m", "experiments.cli", "evaluate", "--controllers", "2ws",
           str(ppo_run), "--n-test", "0", "--no-figures", "--out", str(tmp_path / "ev")]
    env = dict(os.environ, MPLBACKEND="Agg")
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600, env=env,
                       check=False)  # fmt: skip
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert f"| {ppo_run.name} |" in r.stdout
    import csv

    rows = list(csv.DictReader((tmp_path / "ev" / "episodes.csv").open()))
    assert {row["controller"] for row in rows} == {"2ws", ppo_run.name}
