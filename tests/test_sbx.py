"""The optional SBX backend of SAC training (``--backend sbx``) and its conversion to SB3.

The training test needs ``sbx-rl`` (the optional extra ``sbx``) and lives in
``tests_sbx/``, which ``.ci/sbx_check.sh`` runs in an environment with the extra; the error
for a missing SBX is tested here."""

from __future__ import annotations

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
