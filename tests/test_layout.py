"""The task's layouts (fourws_gym/envs/layout.py): reward terms declared once generate the row,
the configuration, ``info["rewards"]`` and the docstring; a new term is one entry there."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from dataclasses import fields
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import fourws_gym  # noqa: F401  (registers the envs)
from fourws_gym.envs import base, layout
from fourws_gym.envs.config import RewardConfig

ROOT = Path(__file__).resolve().parents[1]


def test_the_terms_generate_the_row_the_configuration_and_the_info():
    names = layout.REWARD_NAMES
    assert names == ("beta", "drag", "error", "rate")
    assert layout.B_FIELDS[layout.B_RW0 : layout.B_RW1] == tuple(f"rw_{n}" for n in names)
    assert all(f"w_{n}" in layout.C_INDEX and f"{n}_scale" in layout.C_INDEX for n in names)
    assert [(f.name, f.default) for f in fields(RewardConfig)] == list(
        layout.REWARD_CONFIG_FIELDS
    )
    assert [f.name for f in fields(RewardConfig)][:4] == [f"w_{n}" for n in names]
    env = gym.make("FourWS-Curve-v0", w_error=0.25)
    doc = type(env.unwrapped).__doc__
    for t in layout.REWARD_TERMS:
        assert f"| {t.name} | {t.doc} | ``w_{t.name}`` ({t.weight:g}) |" in doc
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.array([0.2, -0.1]))
    assert tuple(info["rewards"]) == names
    assert reward == pytest.approx(sum(info["rewards"].values()), rel=1e-12)
    e_y = info["lateral_error"]
    assert info["rewards"]["error"] == pytest.approx(-0.25 * min((e_y / 1.5) ** 2, 4.0))


def test_a_reward_configuration_field_is_checked_by_name():
    with pytest.raises(ValueError, match="drag_scale"):
        gym.make("FourWS-Curve-v0", drag_scale=0.0)
    with pytest.raises(ValueError, match="w_rate"):
        gym.make("FourWS-Curve-v0", w_rate=-1.0)
    with pytest.raises(ValueError, match="reward weights must not all be zero"):
        gym.make("FourWS-Curve-v0", w_beta=0.0, w_drag=0.0, w_rate=0.0)


#: docs/EXTENDING.md's worked example: the whole change, one entry in layout.py.
YAW_TERM = """\
    RewardTerm("yaw", "(r / scale) ** 2", 0.0, (("yaw_scale", 0.5),),
               lambda cfg: cfg.reward.yaw_scale, "(r / yaw_scale (rad/s))^2: the yaw rate"),
"""

_PROBE = textwrap.dedent("""\
    import json, gymnasium as gym, numpy as np
    import fourws_gym
    from fourws_gym.envs.config import RewardConfig
    from experiments.runs import REWARD_KEYS
    out = {"fields": [f for f in RewardConfig.__dataclass_fields__],
           "file": fourws_gym.__file__, "reward_keys": list(REWARD_KEYS)}
    for w in (0.0, 0.5):
        env = gym.make("FourWS-Curve-v0", w_yaw=w)
        env.reset(seed=0)
        for _ in range(60):  # into the curve: a yaw rate
            _, reward, _, _, info = env.step(np.array([0.3, 0.0]))
        out[str(w)] = {"reward": reward, "rewards": info["rewards"],
                       "r": env.unwrapped.state["r"]}
    out["doc"] = type(env.unwrapped).__doc__
    try:
        gym.make("FourWS-Curve-v0", yaw_scale=-1.0)
    except ValueError as e:
        out["error"] = str(e)
    print(json.dumps(out))
""")


def test_a_new_reward_term_is_one_entry_in_the_layout(tmp_path):
    """The worked example of docs/EXTENDING.md in a copy of the package: the entry added to
    ``REWARD_TERMS`` alone gives the term its configuration fields, its check, its place in
    ``info["rewards"]`` and the docstring, and its share of the reward (compiled anew, in
    the copy's own numba cache)."""
    pkg = tmp_path / "fourws_gym"
    shutil.copytree(ROOT / "fourws_gym", pkg,
                    ignore=shutil.ignore_patterns("__pycache__", "*.so", "*.pyd"))  # fmt: skip
    shutil.copytree(ROOT / "experiments", tmp_path / "experiments",
                    ignore=shutil.ignore_patterns("__pycache__"))  # (its REWARD_KEYS: derived)
    src = (pkg / "envs" / "layout.py").read_text()
    start = src.index("REWARD_TERMS = (")
    end = src.index(")  # fmt: skip", start)
    (pkg / "envs" / "layout.py").write_text(src[:end] + YAW_TERM + src[end:])
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "PYTHONPATH": ""}
    res = subprocess.run([sys.executable, "-c", _PROBE], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=900)  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert Path(out["file"]).is_relative_to(tmp_path)  # the copy, not the install
    assert "w_yaw" in out["fields"] and "yaw_scale" in out["fields"]
    # the training's evaluation env leaves the new term's arguments at their defaults
    assert {"w_yaw", "yaw_scale"} <= set(out["reward_keys"]) and "beta_max_deg" in out["fields"]
    assert "beta_max_deg" not in out["reward_keys"]  # (the spin-out threshold: the task's)
    off, on = out["0.0"], out["0.5"]
    assert list(on["rewards"]) == ["beta", "drag", "error", "rate", "yaw"]
    assert off["rewards"]["yaw"] == 0.0 and off["r"] == on["r"]  # the weight moves no car
    term = min((on["r"] / 0.5) ** 2, 4.0)
    assert term > 0.0
    assert on["rewards"]["yaw"] == pytest.approx(-0.5 * term, rel=1e-12)
    assert on["reward"] - off["reward"] == pytest.approx(-0.5 * term, rel=1e-9)
    assert "| yaw | (r / yaw_scale (rad/s))^2: the yaw rate | ``w_yaw`` (0) |" in out["doc"]
    assert "yaw_scale" in out["error"]


def test_the_worked_example_is_the_tested_entry():
    """docs/EXTENDING.md shows the entry that the test above adds, and names one file."""
    doc = (ROOT / "docs" / "EXTENDING.md").read_text()
    assert "## A reward term (1 file)" in doc
    assert YAW_TERM.strip().splitlines()[0].strip() in doc


def test_the_training_s_reward_keys_are_the_layout_s_shaping_fields():
    from experiments.runs import REWARD_KEYS, eval_env_kwargs

    assert REWARD_KEYS == tuple(name for name, _ in layout.REWARD_SHAPING_FIELDS)
    assert layout.REWARD_CONFIG_FIELDS[: len(REWARD_KEYS)] == layout.REWARD_SHAPING_FIELDS
    assert [f for f, _ in layout.REWARD_CONFIG_FIELDS[len(REWARD_KEYS) :]] == ["beta_max_deg"]
    kw = {"w_beta": 2.0, "error_scale": 3.0, "term_clip": 1.0, "beta_max_deg": 15.0, "mu": 0.8}
    assert eval_env_kwargs(kw) == {"beta_max_deg": 15.0, "mu": 0.8}


def test_info_keys_follow_the_layout():
    assert tuple(base.REWARD_KEYS.values()) == tuple(f"rw_{n}" for n in layout.REWARD_NAMES)
