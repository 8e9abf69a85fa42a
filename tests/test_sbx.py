"""The optional SBX backend of SAC training (``--backend sbx``) and its conversion to SB3.

The training test needs ``sbx-rl`` (the optional extra ``sbx``) and lives in
``tests_sbx/``, which ``.ci/sbx_check.sh`` runs in an environment with the extra; the error
for a missing SBX is tested here."""

from __future__ import annotations

import re
import sys

import pytest
import torch

import fourws_gym  # noqa: F401
from tests.test_rl import _train_args

torch.set_num_threads(1)


def test_missing_sbx_is_a_usage_error_naming_the_extra(monkeypatch, tmp_path, capsys):
    from experiments import train

    monkeypatch.setitem(sys.modules, "sbx", None)  # import sbx raises ImportError
    with pytest.raises(SystemExit) as e:
        train.train(_train_args(tmp_path, "sac", backend="sbx", timesteps=64))
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--backend sbx needs the optional extra sbx: pip install 'fourws-gym[sbx]'" in err


def test_sbx_is_sac_only(tmp_path, capsys):
    from experiments import train

    with pytest.raises(SystemExit):
        train.train(_train_args(tmp_path, "ppo", backend="sbx", timesteps=64))
    assert "--backend sbx: SAC only (got --algo ppo)" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("algo", "backend", "where"),
    [("sac", "sb3", "--hyperparams"), ("ppo", "sb3", "--hyperparams"),
     ("sac", "sb3", "file")],
)  # fmt: skip
def test_caps_keys_need_sac_on_sbx(tmp_path, capsys, algo, backend, where):
    """The CAPS hyperparameters are SBX SAC's: with SB3 or for PPO, from the command line or
    from a file, a usage error names the key and what it needs (no model is built)."""
    from experiments import train

    over = {"backend": backend, "timesteps": 64}
    if where == "file":
        f = tmp_path / "hp.yml"
        f.write_text("FourWS-CurveRandom-v0:\n  caps_temporal: 1.0\n")
        over["hyperparams_file"] = str(f)
        key, src = "caps_temporal", str(f)
    else:
        over["hyperparams"] = ["caps_spatial=1"]
        key, src = "caps_spatial", "--hyperparams"
    with pytest.raises(SystemExit) as e:
        train.train(_train_args(tmp_path, algo, **over))
    assert e.value.code == 2
    assert (f"{src}: {key} (the CAPS smoothness terms) needs --algo sac --backend sbx "
            f"(got --algo {algo} --backend {backend})") in capsys.readouterr().err  # fmt: skip
    assert not (tmp_path / algo).exists()


def test_caps_settings_fill_the_defaults_and_leave_the_algorithm_kwargs():
    from experiments import runs as T

    kwargs, run = T.process_hyperparams({"caps_temporal": 2, "tau": 0.01}, "sac")
    assert kwargs == {"tau": 0.01}
    assert run["caps"] == {"caps_spatial": 0.0, "caps_temporal": 2.0, "caps_sigma": 0.05}
    _, run = T.process_hyperparams({"caps_spatial": 0.5, "caps_sigma": 0.2}, "sac")
    assert run["caps"] == {"caps_spatial": 0.5, "caps_temporal": 0.0, "caps_sigma": 0.2}
    assert T.process_hyperparams({"tau": 0.01}, "sac")[1]["caps"] is None
    # both weights 0: plain SAC
    _, run = T.process_hyperparams({"caps_spatial": 0, "caps_temporal": 0.0}, "sac")
    assert run["caps"] is None


@pytest.mark.parametrize(
    ("hp", "message"),
    [({"caps_spatial": -1}, "hyperparameter caps_spatial=-1: must be a real number >= 0"),
     ({"caps_temporal": "big"}, "hyperparameter caps_temporal='big': must be a real number >= 0"),
     ({"caps_temporal": float("nan")}, "hyperparameter caps_temporal=nan: must be a real"),
     ({"caps_spatial": True}, "hyperparameter caps_spatial=True: must be a real number >= 0"),
     ({"caps_spatial": 1, "caps_sigma": 0},
      "hyperparameter caps_sigma=0: must be a real number > 0"),
     ({"caps_temporal": 1, "caps_sigma": 0.1},
      "hyperparameter caps_sigma=0.1: the spatial term's noise, needs caps_spatial > 0")],
)  # fmt: skip
def test_bad_caps_values_are_refused_naming_the_key(hp, message):
    from experiments import runs as T

    with pytest.raises(ValueError, match=re.escape(message)):
        T.process_hyperparams(hp, "sac")
