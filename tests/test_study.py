"""The study's machinery over every scenario family: training on every registered id, the
family registry, ``fourws compare --scenario``, the rear-steer rate column and the strata."""

import json

import pytest

from experiments import train as T


def test_train_accepts_every_registered_id_with_hyperparameters_for_each():
    from fourws_gym.envs import ENVS

    assert set(T.ENV_IDS) == set(ENVS)
    for algo in T.ALGOS:
        curve = T.load_hyperparams(algo, "FourWS-CurveRandom-v0")
        for env_id in ENVS:
            hp = T.load_hyperparams(algo, env_id)
            assert hp["n_timesteps"] > 0 and hp["policy"] == "MlpPolicy"
            if env_id.endswith("Random-v0"):  # the curve's entry, reused (see the file)
                assert hp == curve


@pytest.mark.parametrize("env_id", ["FourWS-LaneChangeRandom-v0", "FourWS-CurveSplitMuRandom-v0"])
def test_tiny_train_on_another_family(env_id, tmp_path):
    from experiments.cli import main

    out = tmp_path / "run"
    main(["train", "--algo", "ppo", "--env", env_id, "--timesteps", "64", "--n-envs", "2",
          "--eval-episodes", "1", "--eval-freq", "64", "--no-progress", "--no-tensorboard",
          "--out", str(out)])  # fmt: skip
    rec = json.loads((out / "run.json").read_text())
    assert rec["env_id"] == env_id
    assert rec["n_timesteps"] >= 64
    assert (out / "final_model.zip").is_file()


def test_train_refuses_an_unregistered_id(capsys):
    from experiments.cli import main

    with pytest.raises(SystemExit) as e:
        main(["train", "--algo", "ppo", "--env", "FourWS-Nope-v0"])
    assert e.value.code == 2
    assert "invalid choice: 'FourWS-Nope-v0'" in capsys.readouterr().err
