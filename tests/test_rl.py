"""The SB3 adapter, training, agent loading and the evaluation harness (tiny budgets)."""

from __future__ import annotations

import argparse
import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import fourws_gym  # noqa: F401
from agents import load_policy, shipped_agents
from agents.rl import agent_meta, pretrained_dir
from fourws_gym.sb3 import NativeVecEnv

torch.set_num_threads(1)

ENV = "FourWS-CurveRandom-v0"
STEP_KEYS = ("beta", "F_yx", "lateral_error", "delta_f", "delta_r", "a_y", "termination")


def _dummy(n, seed, **kw):
    venv = DummyVecEnv([lambda: Monitor(gym.make(ENV, **kw)) for _ in range(n)])
    venv.seed(seed)
    return venv


# --- adapter ---------------------------------------------------------------------------------
@pytest.mark.parametrize("max_steps", [None, 37])
def test_adapter_equals_dummy_vec_env(max_steps):
    """Same seeds, same actions: identical obs, rewards, dones, terminal observations,
    TimeLimit flags, Monitor episode records and per-step physics."""
    n = 4
    # the paper's open-loop driver, so that noisy rear steering leaves the band sometimes
    kw = {"driver": "kinematic"} if max_steps is None else {"max_episode_steps": max_steps}
    a = NativeVecEnv(ENV, n_envs=n, seed=11, **kw)
    b = _dummy(n, 11, **kw)
    oa, ob = a.reset(), b.reset()
    np.testing.assert_array_equal(oa, ob)
    rng = np.random.default_rng(1)
    counts = {"done": 0, "term": 0, "time_limit": 0}
    for _ in range(500 if max_steps is None else 200):
        act = np.clip(rng.normal(0.0, 0.4, (n, 2)), -1, 1).astype(np.float32)
        oa, ra, da, ia = a.step(act)
        ob, rb, db, ib = b.step(act)
        np.testing.assert_array_equal(oa, ob)
        assert ra.dtype == np.float32 and da.dtype == bool
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(da, db)
        for x, y in zip(ia, ib, strict=True):
            assert x["TimeLimit.truncated"] == y["TimeLimit.truncated"]
            for k in STEP_KEYS:
                assert x[k] == y[k], k
            assert ("terminal_observation" in x) == ("terminal_observation" in y)
            assert ("episode" in x) == ("episode" in y)
            if "terminal_observation" in x:
                np.testing.assert_array_equal(x["terminal_observation"], y["terminal_observation"])
                assert x["episode"]["l"] == y["episode"]["l"]
                assert x["episode"]["r"] == pytest.approx(y["episode"]["r"], abs=2e-6)
                assert set(x["episode"]) == {"r", "l", "t"}
                for k in ("episode_rms_beta", "episode_drag_work", "episode_max_abs_e_y"):
                    if k in y:
                        assert x[k] == y[k]
                counts["done"] += 1
                counts["time_limit"] += x["TimeLimit.truncated"]
                counts["term"] += x["termination"] != ""
    # the rollouts covered terminations, and (with the short limit) time-limit truncations
    assert counts["done"] >= 4
    if max_steps is None:
        assert counts["term"] >= 1  # band exits under the noisy actions
    else:
        assert counts["time_limit"] >= 4
    a.close()
    b.close()


def test_adapter_seeding_and_vecenv_methods():
    from gymnasium.wrappers import TimeLimit

    a = NativeVecEnv(ENV, n_envs=3, seed=5)
    o1 = a.reset()
    a.seed(5)
    np.testing.assert_array_equal(a.reset(), o1)  # same seeds, same scenarios
    assert not np.array_equal(a.reset(), o1)  # seeds are used once
    assert a.env_is_wrapped(Monitor) == [True] * 3
    assert a.env_is_wrapped(TimeLimit) == [True] * 3  # registered max_episode_steps
    assert a.env_is_wrapped(gym.wrappers.RecordEpisodeStatistics) == [False] * 3
    assert a.get_attr("render_mode") == [None] * 3
    assert a.get_attr("max_episode_steps", indices=[0, 2]) == [1000, 1000]
    a.set_attr("max_episode_steps", 500)
    assert a.get_attr("max_episode_steps", 1) == [500]
    with pytest.raises(ValueError):
        a.set_attr("max_episode_steps", 10, indices=[0])
    res = a.env_method("reset", seed=5)  # acts on the batched env once
    assert len(res) == 3
    np.testing.assert_array_equal(res[0][0], o1)
    with pytest.raises(ValueError):
        a.env_method("reset", indices=1)
    with pytest.raises(ValueError):
        NativeVecEnv(gym.make_vec(ENV, num_envs=2, vectorization_mode="vector_entry_point"))
    a.close()


def test_ppo_learns_identically_through_adapter_and_dummy_vec_env():
    from stable_baselines3 import PPO

    params = []
    for venv in (NativeVecEnv(ENV, n_envs=4), _dummy(4, None)):
        model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=2, seed=3, device="cpu")
        model.learn(256)
        params.append(torch.nn.utils.parameters_to_vector(model.policy.parameters()).detach())
        venv.close()
    torch.testing.assert_close(params[0], params[1], rtol=0, atol=0)


# --- training + the evaluation harness end to end ----------------------------------------------
def _train_args(tmp_path, algo, **over):
    from experiments import train

    p = argparse.ArgumentParser()
    train.add_arguments(p)
    argv = [
        "--algo",
        algo,
        "--seed",
        "7",
        "--out",
        str(tmp_path / algo),
        "--no-progress",
        "--eval-freq",
        "128",
        "--eval-episodes",
        "2",
        "--checkpoint-freq",
        "256",
    ]
    for k, v in over.items():
        flag = "--" + k.replace("_", "-")
        argv += [flag, *v] if isinstance(v, list) else [flag, str(v)]
    return p.parse_args(argv)


def test_train_and_evaluate_end_to_end(tmp_path):
    from experiments import evaluate as E
    from experiments import train

    rec = train.train(
        _train_args(
            tmp_path,
            "ppo",
            timesteps=256,
            n_envs=4,
            hyperparams=["n_steps=32", "batch_size=64", "n_epochs=2"],
        )
    )
    out = tmp_path / "ppo"
    for f in ("final_model.zip", "best_model.zip", "run.json", "evaluations.npz"):
        assert (out / f).exists(), f
    assert rec["seed"] == 7 and rec["n_timesteps"] == 256 and rec["algo"] == "ppo"
    assert rec["versions"]["stable_baselines3"] and rec["final_eval"]["n_episodes"] == 2
    assert json.loads((out / "run.json").read_text())["command"]
    assert any((out / "tb").rglob("events.out.tfevents*"))

    rec_sac = train.train(
        _train_args(
            tmp_path,
            "sac",
            timesteps=200,
            n_envs=2,
            hyperparams=["learning_starts=50", "batch_size=32"],
        )
    )
    assert (tmp_path / "sac" / "final_model.zip").exists() and rec_sac["algo"] == "sac"

    names = [
        "box",
        "box-scheduled",
        "box-oracle",
        "2ws",
        "zero-sideslip",
        str(out / "final_model.zip"),
        str(tmp_path / "sac" / "final_model.zip"),
    ]
    agents = E.expand_controllers(names)
    if shipped_agents("ppo") and shipped_agents("sac"):
        agents += E.expand_controllers(["ppo", "sac"], seeds=[0])
    episodes, scenarios = E.evaluate(agents, n_test=2, log=None)
    assert len(scenarios) == 2 and len(episodes) == 3 * len(agents)
    res = E.write_results(episodes, scenarios, tmp_path / "results")
    for f in ("summary.md", "summary.csv", "episodes.csv", "test_scenarios.csv"):
        assert (tmp_path / "results" / f).exists(), f
    for f in res["figures"]:
        assert f.exists() and f.stat().st_size > 10_000
    labels = {a.controller for a in agents}
    assert labels >= {"box", "box-scheduled", "box-oracle", "2ws", "zero-sideslip",
                      "ppo/final_model", "sac/final_model"}  # fmt: skip
    for label in labels:
        assert f"| {label} |" in res["table"]
    assert E.read_scenarios_csv(tmp_path / "results" / "test_scenarios.csv") == scenarios


def test_train_reports_the_steps_actually_trained(tmp_path, capsys):
    # SB3 trains whole rollouts: 100 requested steps with 2 cars x 32 steps are 2 rollouts
    from experiments import train

    args = _train_args(tmp_path, "ppo", timesteps=100, n_envs=2,
                       hyperparams=["n_steps=32", "batch_size=32", "n_epochs=1"])  # fmt: skip
    args.no_tensorboard = True
    assert train.run(args) == 0
    rec = json.loads((tmp_path / "ppo" / "run.json").read_text())
    assert (rec["n_timesteps"], rec["n_timesteps_requested"]) == (128, 100)
    assert "128 steps (100 requested, rounded up to whole rollouts)" in capsys.readouterr().out


def test_test_set_is_fixed_and_disjoint_from_training_seeds():
    from experiments import evaluate as E
    from experiments import train

    s1, s2 = E.test_scenarios(5), E.test_scenarios(5)
    assert s1 == s2 and len({tuple(s.values()) for s in s1}) == 5
    max_train_seed = (train.TRAIN_SEED_STRIDE - 1) * train.TRAIN_SEED_STRIDE + 999
    assert max_train_seed < train.VALIDATION_SEED < train.VALIDATION_SEED + 1000 < E.TEST_SEED


# --- agents ----------------------------------------------------------------------------------
def test_load_policy_names_and_errors():
    env = gym.make("FourWS-Curve-v0")
    obs, _ = env.reset(seed=0)
    for name in ("box", "box-scheduled", "box-oracle", "2ws", "zero-sideslip"):
        act, state = load_policy(name, env).predict(obs, deterministic=True)
        assert act.shape == (2,) and state is None and np.all(np.abs(act) <= 1)
    with pytest.raises(ValueError, match="box.*box-scheduled.*box-oracle.*2ws.*ppo.*sac"):
        load_policy("nope", env)
    with pytest.raises(ValueError):
        load_policy("nope")
    with pytest.raises(ValueError):
        load_policy("box")  # classical controllers need the env


def test_sb3_policy_applies_obs_normalisation(tmp_path):
    from stable_baselines3 import PPO

    from agents.rl import SB3Policy

    env = gym.make("FourWS-Curve-v0")
    model = PPO("MlpPolicy", env, n_steps=16, batch_size=16, seed=0, device="cpu")
    rms = {
        "mean": np.linspace(-1, 1, 16),
        "var": np.linspace(0.5, 2, 16),
        "clip_obs": 5.0,
        "epsilon": 1e-8,
    }
    pol = SB3Policy(model, rms)
    obs, _ = env.reset(seed=0)
    obs = obs + 3.0
    norm = np.clip((obs - rms["mean"]) / np.sqrt(rms["var"] + 1e-8), -5, 5).astype(np.float32)
    act = pol.predict(obs)[0]
    np.testing.assert_array_equal(act, pol.actor(norm).astype(np.float32))
    np.testing.assert_allclose(act, model.predict(norm, deterministic=True)[0], atol=2e-5)
    assert not np.allclose(act, pol.actor(obs), atol=1e-3)  # the statistics were applied


SHIPPED = shipped_agents()


@pytest.mark.skipif(not SHIPPED, reason="no shipped RL agents")
def test_shipped_agents_load_by_name():
    env = gym.make("FourWS-Curve-v0", **_mode_kwargs("ppo"))
    obs, _ = env.reset(seed=0)
    for name in ("ppo", "sac", "ppo:1", "sac_seed2", str(pretrained_dir() / "ppo_seed0.zip")):
        env = gym.make("FourWS-Curve-v0", **_mode_kwargs(name))
        pol = load_policy(name, env)
        act, _ = pol.predict(obs, deterministic=True)
        assert act.shape == (2,)
        meta = agent_meta(name)
        assert meta["command"] and isinstance(meta["seed"], int) and "nominal_eval" in meta


def _mode_kwargs(name):
    from agents.rl import policy_env_kwargs

    return policy_env_kwargs(name)


@pytest.mark.parametrize("name", SHIPPED or ["none"])
def test_shipped_agent_reproduces_its_recorded_nominal_evaluation(name):
    """Within the tolerance its record states: last-bit differences of the physics between
    CPUs move a chattering closed loop's metrics far more than a smooth one's."""
    if name == "none":
        pytest.skip("no shipped RL agents")
    from experiments.evaluate import RECORDED_EXACT, RECORDED_METRICS, nominal_record

    recorded = agent_meta(name)["nominal_eval"]
    rel = recorded["tolerance"]["rel"]
    now = nominal_record(name)
    for k in RECORDED_EXACT:
        assert now[k] == recorded[k], k
    for k in RECORDED_METRICS:
        assert now[k] == pytest.approx(recorded[k], rel=rel[k], abs=1e-9), k


@pytest.mark.parametrize("name", SHIPPED or ["none"])
def test_recorded_tolerance_covers_a_one_ulp_perturbation(name):
    """Seeds of the 1-ulp observation noise that the recorded tolerance was not measured
    with stay inside it, and keep the episode's length and completion."""
    if name == "none":
        pytest.skip("no shipped RL agents")
    from experiments import evaluate as E

    recorded = agent_meta(name)["nominal_eval"]
    rel = recorded["tolerance"]["rel"]
    assert set(rel) == set(E.RECORDED_METRICS) and min(rel.values()) >= E.MIN_REL_TOLERANCE
    seeds = [1000 + k for k in range(4)]
    assert not set(seeds) & set(E.ULP_SEEDS)
    spread = E.nominal_spread(name, recorded, seeds=seeds)
    for k in E.RECORDED_METRICS:
        assert spread[k] <= rel[k], k


def test_ulp_noise_moves_each_observation_by_at_most_one_ulp():
    from experiments.evaluate import UlpNoise

    class Echo:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return obs, state

    obs = np.random.default_rng(0).normal(size=(50, 16)).astype(np.float32)
    seen, _ = UlpNoise(Echo(), seed=3).predict(obs)
    ulps = np.abs(seen.view(np.int32).astype(np.int64) - obs.view(np.int32))
    assert ulps.max() == 1 and 0.5 < (ulps == 1).mean() < 0.8  # 2 of 3 elements move
    again, _ = UlpNoise(Echo(), seed=3).predict(obs)
    np.testing.assert_array_equal(seen, again)


def test_figures_mark_an_episode_that_ended_early(tmp_path, monkeypatch):
    import dataclasses

    from experiments import evaluate as E

    agents = E.expand_controllers(["2ws", "box"])
    agents += E.expand_controllers(["ppo"], seeds=[0, 1]) if shipped_agents("ppo") else []
    episodes, _ = E.evaluate(agents, n_test=0, log=None)
    cut = episodes[0]  # 2ws, cut short as if it had left the band at half the path
    half = len(cut.trace["t"]) // 2
    episodes[0] = dataclasses.replace(
        cut,
        metrics={**cut.metrics, "completed": False, "termination": "band_exit"},
        trace={k: v[:half] for k, v in cut.trace.items()},
    )
    seen = []
    from experiments.study import figures as F

    save = F.save_figure

    def record(fig, path):
        legends = [ax.get_legend() for ax in fig.axes]
        texts = [t.get_text() for lg in legends if lg for t in lg.get_texts()]
        styles = {(lg_line.get_label(), lg_line.get_linestyle()) for ax in fig.axes
                  for lg_line in ax.get_lines()}  # fmt: skip
        crosses = [ln for ax in fig.axes for ln in ax.get_lines() if ln.get_marker() == "x"]
        seen.append((path.name, texts, styles, crosses))
        return save(fig, path)

    monkeypatch.setattr(F, "save_figure", record)
    paths = E.make_figures(episodes, E.summarize(episodes), tmp_path)
    assert all(p.exists() for p in paths)
    per_episode = {name: (texts, styles, crosses) for name, texts, styles, crosses in seen
                   if name in ("nominal_beta_fyx.png", "nominal_paths.png")}  # fmt: skip
    assert len(per_episode) == 2
    for texts, styles, crosses in per_episode.values():
        assert "2ws (ended: band_exit)" in texts and "episode ended early" in texts
        assert crosses and all(len(c.get_xdata()) == 1 for c in crosses)
        if shipped_agents("ppo"):  # the seeds' line styles, each in the legend
            assert {"ppo seed 0", "ppo seed 1"} <= set(texts)
            assert ("ppo seed 0", "-") in styles and ("ppo seed 1", "--") in styles


def test_checkpoints_keep_their_own_observation_statistics_and_ship_them(tmp_path, monkeypatch):
    """A normalize=true run: each checkpoint and best_model.zip keep the VecNormalize
    statistics of their moment (a record beside them, read by load_policy); --from-run
    --checkpoint ships the checkpoint's, and its recorded nominal evaluation is that of the
    checkpoint loaded by itself (the same weights, the same statistics)."""
    import pickle

    from experiments import evaluate as E
    from experiments import train

    args = _train_args(tmp_path, "ppo", timesteps=256, n_envs=4, checkpoint_freq=128,
                       hyperparams=["n_steps=32", "batch_size=64", "n_epochs=2",
                                    "normalize=true"])  # fmt: skip
    args.no_tensorboard = True
    rec = train.train(args)
    out = tmp_path / "ppo"
    ckpt = out / "checkpoints" / "ppo_128_steps.zip"
    side = json.loads(ckpt.with_suffix(".json").read_text())
    with open(out / "checkpoints" / "ppo_vecnormalize_128_steps.pkl", "rb") as f:
        assert side["obs_normalization"] == train.obs_statistics(pickle.load(f))
    assert (side["algo"], side["seed"], side["n_timesteps"]) == ("ppo", 7, 128)
    assert side["obs_normalization"]["mean"] != rec["obs_normalization"]["mean"]
    # load_policy normalises a checkpoint with its own statistics
    env = gym.make("FourWS-CurveRandom-v0")
    obs, _ = env.reset(seed=0)
    rms = side["obs_normalization"]
    want = np.clip((obs - np.array(rms["mean"])) / np.sqrt(np.array(rms["var"]) + rms["epsilon"]),
                   -rms["clip_obs"], rms["clip_obs"]).astype(np.float32)  # fmt: skip
    np.testing.assert_array_equal(load_policy(ckpt, env).normalize(obs), want)
    best = json.loads((out / "best_model.json").read_text())
    at = out / "checkpoints" / f"ppo_{best['n_timesteps']}_steps.json"
    assert best["obs_normalization"] == json.loads(at.read_text())["obs_normalization"]
    # shipping the checkpoint: its statistics, its evaluation
    monkeypatch.setattr(train, "PRETRAINED_DIR", tmp_path / "pretrained")
    ship = argparse.Namespace(**{**vars(args), "from_run": str(out), "checkpoint": 128,
                                 "ship": "ppo_seed7", "timesteps": None})  # fmt: skip
    assert train.run(ship) == 0
    meta = json.loads((tmp_path / "pretrained" / "ppo_seed7.json").read_text())
    assert meta["obs_normalization"] == side["obs_normalization"] and meta["n_timesteps"] == 128
    alone = E.nominal_record(str(ckpt))  # (the record adds the tolerance it is held to)
    assert {k: v for k, v in meta["nominal_eval"].items() if k != "tolerance"} == alone
    from agents.rl import SB3Policy  # (the final statistics would read it otherwise)

    stale = SB3Policy(load_policy(ckpt, env).model, rec["obs_normalization"])
    assert not np.array_equal(stale.normalize(obs), want)
    assert sorted(p.name for p in (tmp_path / "pretrained").iterdir()) == [
        "ppo_seed7.json", "ppo_seed7.zip"]  # nothing staged is left
    with pytest.raises(SystemExit):  # replacing a shipped agent needs --overwrite
        train.run(ship)
    ship.overwrite = True
    assert train.run(ship) == 0


def test_load_policy_refuses_a_run_of_another_action_mode(tmp_path):
    """A run folder's run.json (``eval_env_kwargs``) names the action mode, as a shipped
    agent's JSON does: a gains env refuses a policy trained on delta_r, and the env
    arguments the policy needs say delta_r."""
    from stable_baselines3 import PPO

    from agents.rl import policy_env_kwargs

    env = gym.make("FourWS-Curve-v0", action_mode="delta_r")
    PPO("MlpPolicy", env, n_steps=16, batch_size=16, seed=0, device="cpu").save(
        tmp_path / "final_model.zip"
    )
    (tmp_path / "run.json").write_text(json.dumps(
        {"algo": "ppo", "env_kwargs": {}, "eval_env_kwargs": {"action_mode": "delta_r"}}
    ))  # fmt: skip
    path = tmp_path / "final_model.zip"
    assert policy_env_kwargs(path) == {"action_mode": "delta_r"}
    with pytest.raises(ValueError, match="action_mode='delta_r', the env uses 'gains'"):
        load_policy(str(path), gym.make("FourWS-Curve-v0"))
    act, _ = load_policy(str(path), env).predict(env.reset(seed=0)[0])
    assert act.shape == (2,)


def test_a_record_without_all_observation_statistics_is_refused(tmp_path):
    from agents.rl import load_sb3_policy

    (tmp_path / "m.zip").write_bytes((pretrained_dir() / "ppo_seed0.zip").read_bytes())
    (tmp_path / "m.json").write_text(json.dumps(
        {"algo": "ppo", "obs_normalization": {"mean": [0.0] * 16, "clip_obs": 10.0}}
    ))  # fmt: skip
    with pytest.raises(ValueError, match="obs_normalization lacks var, epsilon"):
        load_sb3_policy(tmp_path / "m.zip")


def test_an_agent_runs_in_its_family_and_information_setting(tmp_path):
    """A run's provenance decides the env an agent is evaluated in: the nominal scenario of
    the family it trained on and, trained with mu hidden, mu hidden."""
    from agents.rl import AGENT_FAMILIES, nominal_env_of, policy_env_kwargs

    z = tmp_path / "agent.zip"
    z.write_bytes(b"PK")
    meta = {"env_id": "FourWS-LaneChangeRandom-v0", "action_mode": "gains",
            "eval_env_kwargs": {"observe_mu": False, "max_lateral_acc": 0.9}}  # fmt: skip
    z.with_suffix(".json").write_text(json.dumps(meta))
    assert nominal_env_of(z) == "FourWS-LaneChange-v0"
    assert policy_env_kwargs(z) == {"action_mode": "gains", "observe_mu": False}
    z.with_suffix(".json").write_text(json.dumps({**meta, "eval_env_kwargs": {}}))
    assert policy_env_kwargs(z) == {"action_mode": "gains"}  # (mu told: the env's default)
    assert nominal_env_of("box") == "FourWS-Curve-v0"
    for ids in AGENT_FAMILIES.values():  # every family's ids are registered envs
        for env_id in ids:
            gym.spec(env_id)
