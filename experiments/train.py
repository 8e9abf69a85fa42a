"""Train a PPO or SAC agent on the curve task (``fourws train`` / ``python -m experiments.train``).

::

    python -m experiments.train --algo ppo --env FourWS-CurveRandom-v0 --seed 0 \\
        --timesteps 300000 --out runs/ppo_s0

Hyperparameters come from ``experiments/hyperparams/{ppo,sac}.yml`` in the RL Zoo's format:
the top-level key is the env id; ``n_timesteps``, ``policy``, ``n_envs``, ``normalize``
(bool or a string such as ``"dict(norm_obs=False, norm_reward=True)"``), ``policy_kwargs``
(a string, evaluated with ``dict`` and ``nn`` = ``torch.nn``), ``lin_<x>`` linear schedules
for ``learning_rate`` / ``clip_range``, ``train_freq`` as an int or ``[n, "step"]``; every
other key goes to the algorithm's constructor; ``env_kwargs`` are the arguments of the training
env (e.g. reward weights or ``action_mode``), as in the Zoo. The shipped files run unchanged
through plain RL Zoo (``python -m rl_zoo3.train --gym-packages fourws_gym -conf
experiments/hyperparams/ppo.yml ...``): the one setting of this script that the Zoo would pass
to the algorithm, ``vec_env`` (``native``, the default: :class:`fourws_gym.sb3.NativeVecEnv`;
``dummy``; ``subproc``), lives in a top-level section :data:`PROJECT_SECTION` that the Zoo
never reads (``fourws: {<env id>: {vec_env: native}}``); :func:`load_hyperparams` merges it
into the env's entry (a ``vec_env`` in the entry itself is read too).
``--hyperparams key=value`` and ``--env-kwargs key=value`` override the file
(values are parsed as YAML). Unknown keys, values the algorithm or the env refuses,
missing files and bad counts end in one line on stderr and exit status 2
(:mod:`experiments.checks`).

SB3 trains whole rollouts: ``--timesteps`` is rounded up to a multiple of
``n_steps x n_envs`` (PPO) or ``train_freq x n_envs`` (SAC); the printout and
``run.json`` (``n_timesteps``; ``n_timesteps_requested``) report the steps trained.

The run writes to ``--out``: ``final_model.zip``, ``best_model.zip`` (EvalCallback),
``vecnormalize.pkl`` when normalising, ``checkpoints/``, TensorBoard logs in ``tb/``,
``evaluations.npz`` and, last, ``run.json`` (exact command, seed, versions, hyperparameters,
wall time, steps/s, final evaluation). Every file is written atomically
(:mod:`experiments.atomic`): a kill leaves whole files, and a folder without ``run.json``
is a partial run. Beside each model saved before the end (``best_model.zip``,
``checkpoints/<algo>_<N>_steps.zip``) a record ``<model>.json`` keeps the VecNormalize
observation statistics of that moment, which ``agents.load_policy`` applies (SB3's
``<algo>_vecnormalize_<N>_steps.pkl`` is kept too). A ``--out`` that holds a finished or
partial run is refused unless ``--overwrite``, which removes that run's outputs first.
``--backend sbx`` trains SAC with SBX, the JAX version of
SB3 (the optional extra ``sbx``; :mod:`experiments.backend_sbx`): ~4x the steps/s of SB3 at
the same settings; ``final_model.zip`` is then the SB3 model of the same weights and
``final_model_sbx.zip`` SBX's own (``best_model.zip`` and ``checkpoints/`` are SBX files;
``--from-run --checkpoint`` converts the checkpoint it ships). The eval env uses the env's
default reward (only the non-reward ``env_kwargs`` such as ``action_mode`` carry over) and
a fixed validation set of scenarios (seeds ``VALIDATION_SEED + i``), the same at every
evaluation. ``--ship NAME`` also copies the final model to ``agents/pretrained/NAME.zip``
with ``NAME.json`` (its provenance and its recorded evaluation on the nominal scenario);
NAME is ``<algo>_seed<seed>`` of the run (checked before anything runs or is written), and
an agent already shipped under it is replaced only with ``--overwrite``.

``--backend rllib`` trains with Ray RLlib instead (:mod:`experiments.train_rllib`; the
optional extra ``pip install -e ".[rllib]"``): the same YAML, seeds, validation scenarios and
``run.json`` fields, ``--num-env-runners``, ``--num-envs-per-env-runner`` and ``--address``.
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import os
import platform
import re
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from experiments import atomic
from experiments.checks import (
    guarded,
    int_at_least,
    output_dir,
    positive_int,
    read_text,
    usage_error,
)

HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"
PRETRAINED_DIR = Path(__file__).resolve().parent.parent / "agents" / "pretrained"
#: Validation scenarios (EvalCallback) are seeded VALIDATION_SEED + i; training cars are
#: seeded seed * 1000 + i (seed < 1000); the held-out test set uses another range
#: (``experiments.evaluate.TEST_SEED``). The three never overlap.
VALIDATION_SEED = 1_000_000
TRAIN_SEED_STRIDE = 1000
#: Env arguments that shape the reward only: the eval env leaves them at their defaults.
REWARD_KEYS = ("w_beta", "w_drag", "w_error", "w_rate", "beta_scale_deg", "drag_scale", "term_clip")
ALGOS = ("ppo", "sac")
BACKENDS = ("sb3", "sbx", "rllib")
#: The name of a shipped agent: ``<algo>_seed<seed>`` of the run it comes from, the form
#: that ``agents.load_policy`` and ``fourws evaluate --controllers`` resolve.
_SHIP_NAME = re.compile(r"(ppo|sac)_seed(\d+)")
#: What a run writes into ``--out`` (glob patterns): a folder holding any of them is a
#: finished run (with ``run.json``) or a partial one, which ``train`` refuses to mix with a
#: new run unless ``--overwrite`` clears them first.
RUN_OUTPUTS = ("run.json", "final_model.zip", "final_model_sbx.zip", "best_model.zip",
               "best_model.json", "vecnormalize.pkl", "evaluations.npz",
               ".evaluations.partial.npz", "checkpoints", "checkpoint_*", "tb",
               atomic.TEMP_GLOB)  # fmt: skip
#: Every registered id (``fourws_gym.envs.ENVS``, tied by a test), the random ones first;
#: each has an entry in the shipped hyperparameter files.
ENV_IDS = ("FourWS-CurveRandom-v0", "FourWS-Curve-v0", "FourWS-CurveSplitMuRandom-v0",
           "FourWS-CurveSplitMu-v0", "FourWS-LaneChangeRandom-v0", "FourWS-LaneChange-v0")
#: Hyperparameter keys read by this script itself (the rest go to the algorithm).
RUN_KEYS = ("n_timesteps", "policy", "n_envs", "normalize", "env_kwargs", "vec_env")
#: The top-level section of a hyperparameter file with this script's own settings per env id,
#: which the RL Zoo ignores (it reads only the env id's entry), and the keys it may hold.
PROJECT_SECTION = "fourws"
PROJECT_KEYS = ("vec_env",)
#: The VecNormalize arguments ``normalize`` may set (its gamma is the algorithm's).
NORMALIZE_KEYS = ("norm_obs", "norm_reward", "clip_obs", "clip_reward", "epsilon")
#: Constructor arguments the command line sets itself.
CLI_SET = {"env": "--env", "seed": "--seed", "device": "cpu", "verbose": "0",
           "tensorboard_log": "--no-tensorboard / --out"}  # fmt: skip
#: Arguments of the training env that are not fields of the env's configuration.
MAKE_KEYS = ("max_episode_steps",)


# --- hyperparameters --------------------------------------------------------------------------
def _parse_value(text: str) -> Any:
    return yaml.safe_load(text)


def _parse_pairs(pairs: list[str] | None, what: str) -> dict[str, Any]:
    out = {}
    for p in pairs or []:
        k, eq, v = p.partition("=")
        if not eq or not k.strip():
            usage_error(f"{what}: expected key=value, got {p!r}")
        try:
            out[k.strip()] = _parse_value(v)
        except yaml.YAMLError as e:
            usage_error(f"{what} {p!r}: the value is not valid YAML ({getattr(e, 'problem', e)})")
    return out


def algo_class(algo: str, backend: str = "sb3"):
    """The algorithm's class: SB3's ``PPO`` / ``SAC``, or SBX's ``SAC`` (``backend="sbx"``,
    :mod:`experiments.backend_sbx`); a usage error when SBX is asked for and missing."""
    if backend == "sbx":
        from experiments.backend_sbx import sbx_sac

        if algo != "sac":
            usage_error(f"--backend sbx: SAC only (got --algo {algo})")
        try:
            return sbx_sac()
        except ImportError as e:
            usage_error(str(e))
    from stable_baselines3 import PPO, SAC

    return {"ppo": PPO, "sac": SAC}[algo]


def algo_keys(algo: str, backend: str = "sb3") -> list[str]:
    """The hyperparameter keys valid for ``algo``: this script's own (:data:`RUN_KEYS`) and
    the algorithm's constructor arguments, less those the command line sets."""
    sig = inspect.signature(algo_class(algo, backend).__init__)
    own = [k for k in sig.parameters if k not in ("self", "_init_setup_model", "policy", *CLI_SET)]
    return sorted({*RUN_KEYS, *own})


def check_hyperparam_keys(
    algo: str, hp: dict[str, Any], where: str, backend: str = "sb3"
) -> None:
    """Usage error for a key of ``hp`` that ``algo`` does not take (``where``: its source)."""
    valid = algo_keys(algo, backend)
    for key in hp:
        if key in CLI_SET:
            usage_error(f"{where}: {key} is set by the command line ({CLI_SET[key]}), not here")
        if key not in valid:
            usage_error(
                f"{where}: unknown hyperparameter {key!r} for {algo}; valid: {', '.join(valid)}"
            )


def check_env_kwargs(env_id: str, env_kwargs: dict[str, Any], where: str) -> None:
    """Usage error unless the env accepts ``env_kwargs``: they are validated by building the
    env's configuration (:func:`fourws_gym.envs.base.make_config`) with the registered id's
    own arguments."""
    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    from fourws_gym.envs.base import make_config

    spec = gym.spec(_base_env_id(env_id))
    env_class = load_env_creator(spec.entry_point)
    kw = {k: v for k, v in env_kwargs.items() if k not in MAKE_KEYS}
    base = {k: v for k, v in spec.kwargs.items() if k != "scenario"}
    try:
        make_config(env_class.scenario_class, None, {**base, **kw})
    except (TypeError, ValueError) as e:
        msg = f"{where}: {e}"
        if "unknown env argument" in str(e):
            msg += (
                f"; valid (documented in {env_class.__module__}.{env_class.__name__}'s "
                f"docstring): {', '.join([*cfg_names(env_class), *MAKE_KEYS])}"
            )
        usage_error(msg)


def cfg_names(env_class) -> list[str]:
    """The flat argument names of ``env_class``'s configuration."""
    from fourws_gym.envs.base import make_config

    return list(make_config(env_class.scenario_class, None, {}).flat())


def _base_env_id(env_id: str) -> str:
    return env_id.split(":", 1)[-1]


def load_hyperparams(algo: str, env_id: str, path: str | Path | None = None) -> dict[str, Any]:
    """The Zoo-format hyperparameters of ``algo`` for ``env_id`` (a copy)."""
    flag = "--hyperparams-file"
    path = Path(path) if path else HYPERPARAMS_DIR / f"{algo}.yml"
    try:
        data = yaml.safe_load(read_text(path, flag))
    except yaml.YAMLError as e:
        usage_error(f"{flag} {path}: not valid YAML ({getattr(e, 'problem', e)})")
    key = _base_env_id(env_id)
    if not isinstance(data, dict) or not isinstance(data.get(key), dict):
        has = ", ".join(map(str, data)) if isinstance(data, dict) else "no env ids"
        usage_error(f"{flag} {path}: no mapping of hyperparameters for {key!r} (has {has})")
    hp = dict(data[key])
    section = data.get(PROJECT_SECTION) or {}
    if not isinstance(section, dict):
        usage_error(f"{flag} {path}: {PROJECT_SECTION} must be a mapping of env ids to "
                    f"settings ({', '.join(PROJECT_KEYS)}), got {section!r}")  # fmt: skip
    own = section.get(key)
    where = f"{flag} {path}: {PROJECT_SECTION}.{key}"
    if own is None:
        return hp
    if not isinstance(own, dict):
        usage_error(f"{where}: must be a mapping of {', '.join(PROJECT_KEYS)}")
    for k in own:
        if k not in PROJECT_KEYS:
            usage_error(f"{where}: unknown setting {k!r}; valid: {', '.join(PROJECT_KEYS)}")
        if k in hp:
            usage_error(f"{where}: {k} is also set in the entry {key!r}; set it once")
    return {**hp, **own}


def zoo_file_text(env_id: str, hp: dict[str, Any], header: str = "") -> str:
    """A hyperparameter file in the RL Zoo's format for ``env_id`` holding ``hp`` (raw
    values as :func:`load_hyperparams` returns them): this script's own settings
    (:data:`PROJECT_KEYS`) go to :data:`PROJECT_SECTION`, so plain RL Zoo runs the entry."""
    key = _base_env_id(env_id)
    entry = {k: v for k, v in hp.items() if k not in PROJECT_KEYS}
    own = {k: v for k, v in hp.items() if k in PROJECT_KEYS}
    data: dict[str, Any] = {key: entry}
    if own:
        data[PROJECT_SECTION] = {key: own}
    comment = "".join(f"# {line}\n".replace("# \n", "#\n") for line in header.splitlines())
    return comment + yaml.safe_dump(data, sort_keys=False, default_flow_style=False, width=1000)


def linear_schedule(initial: float):
    def schedule(progress_remaining: float) -> float:
        return progress_remaining * initial

    schedule.__qualname__ = f"linear_schedule({initial})"
    return schedule


def _eval_string(text: str) -> Any:
    import torch.nn as nn

    return eval(text, {"__builtins__": {}}, {"dict": dict, "nn": nn, "list": list})  # noqa: S307


def _count(key: str, v: Any, minimum: int) -> int:
    """An integer hyperparameter (``1e6`` and ``"1e6"`` allowed) >= ``minimum``."""
    try:
        x = float(v) if not isinstance(v, bool) else math.nan
    except (TypeError, ValueError):
        x = math.nan
    if not (math.isfinite(x) and x == int(x) and x >= minimum):
        rule = "> 0" if minimum == 1 else f">= {minimum}"
        raise ValueError(f"must be an integer {rule}, got {v!r}")
    return int(x)


def _converted(key: str, fn, value):
    """``fn(value)``; ValueError naming the hyperparameter when the value does not fit."""
    try:
        return fn(value)
    except (TypeError, ValueError, SyntaxError, NameError, AttributeError, KeyError) as e:
        raise ValueError(f"hyperparameter {key}={value!r}: {e}") from None


def _normalize(v: Any) -> dict[str, Any] | None:
    norm = _eval_string(v) if isinstance(v, str) else v
    if norm is True:
        norm = {"norm_obs": True, "norm_reward": True}
    if not (norm is False or norm is None or isinstance(norm, dict)):
        raise TypeError("must be true, false or a dict(...) of VecNormalize arguments")
    for k, x in (norm or {}).items():
        if k not in NORMALIZE_KEYS:
            raise ValueError(f"{k!r} is not a VecNormalize argument here; valid: "
                             f"{', '.join(NORMALIZE_KEYS)}")  # fmt: skip
        flag = k.startswith("norm_")
        if flag and not isinstance(x, bool):
            raise TypeError(f"{k} must be true or false, got {x!r}")
        if not flag and (isinstance(x, bool) or not isinstance(x, int | float)
                         or not math.isfinite(x) or x <= 0):  # fmt: skip
            raise ValueError(f"{k} must be a finite number > 0, got {x!r}")
    return dict(norm) if norm else None


def _schedule(v: Any):
    if isinstance(v, str):
        return linear_schedule(float(v[4:])) if v.startswith("lin_") else float(v)
    return v


#: Real-valued hyperparameters (``None`` allowed where the algorithm takes it).
REALS = ("gamma", "gae_lambda", "vf_coef", "max_grad_norm", "tau", "target_kl", "clip_range_vf",
         "ent_coef")  # fmt: skip


def _real_or_none(key: str, v: Any, algo: str | None) -> bool:
    if v is None:
        return key in ("target_kl", "clip_range_vf")
    if key == "ent_coef" and isinstance(v, str):
        return algo != "ppo" and v.startswith("auto")
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


#: Integer hyperparameters and their least value.
COUNTS = {"batch_size": 1, "n_steps": 1, "n_epochs": 1, "buffer_size": 1, "learning_starts": 0,
          "gradient_steps": -1}  # fmt: skip


def _train_freq(v: Any):
    if isinstance(v, list | tuple) and len(v) == 2 and v[1] in ("step", "episode"):
        return (_count("train_freq", v[0], 1), v[1])
    if isinstance(v, list | tuple):
        raise ValueError(f"must be an integer or [n, 'step' | 'episode'], got {v!r}")
    return _count("train_freq", v, 1)


def process_hyperparams(
    hp: dict[str, Any], algo: str | None = None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split Zoo hyperparameters into (algorithm kwargs, run settings); ValueError naming
    the key for a value that does not fit (``algo`` refines the check of ``ent_coef``)."""
    hp = dict(hp)
    run = {
        "n_timesteps": _converted(
            "n_timesteps", lambda v: _count("n_timesteps", v, 1), hp.pop("n_timesteps", 100_000)
        ),
        "policy": hp.pop("policy", "MlpPolicy"),
        "n_envs": _converted("n_envs", lambda v: _count("n_envs", v, 1), hp.pop("n_envs", 1)),
        "normalize": hp.pop("normalize", False),
        "env_kwargs": _converted("env_kwargs", lambda v: dict(v or {}), hp.pop("env_kwargs", None)),
        "vec_env": hp.pop("vec_env", "native"),
    }
    if run["vec_env"] not in ("native", "dummy", "subproc"):
        raise ValueError(f"hyperparameter vec_env={run['vec_env']!r}: must be native, dummy or "
                         "subproc")  # fmt: skip
    for key in REALS:
        v = hp.get(key)
        if key in hp and not _real_or_none(key, v, algo):
            auto = key == "ent_coef" and algo != "ppo"
            raise ValueError(f"hyperparameter {key}={v!r}: must be a real number"
                             + (" or 'auto[_<initial>]'" if auto else ""))  # fmt: skip
    run["normalize_kwargs"] = _converted("normalize", _normalize, run["normalize"])
    if "policy_kwargs" in hp and isinstance(hp["policy_kwargs"], str):
        hp["policy_kwargs"] = _converted("policy_kwargs", _eval_string, hp["policy_kwargs"])
    for key in ("learning_rate", "clip_range"):
        if key in hp:
            hp[key] = _converted(key, _schedule, hp[key])
    if "train_freq" in hp:
        hp["train_freq"] = _converted("train_freq", _train_freq, hp["train_freq"])
    for key, least in COUNTS.items():
        if key in hp:
            hp[key] = _converted(key, lambda v, k=key, m=least: _count(k, v, m), hp[key])
    return hp, run


# --- environments ----------------------------------------------------------------------------
def eval_env_kwargs(env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The training env's arguments less the reward shaping (evaluation uses the default)."""
    return {k: v for k, v in env_kwargs.items() if k not in REWARD_KEYS}


def make_vec_env(
    env_id: str, n_envs: int, seed: int, kind: str = "native", env_kwargs: dict | None = None
):
    """An SB3 VecEnv of ``n_envs`` cars, car i seeded ``seed + i`` at the first reset."""
    env_kwargs = dict(env_kwargs or {})
    if kind == "native":
        from fourws_gym.sb3 import NativeVecEnv

        return NativeVecEnv(env_id, n_envs=n_envs, seed=seed, **env_kwargs)
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    module_id = env_id if ":" in env_id else f"fourws_gym:{env_id}"

    def make():
        return Monitor(gym.make(module_id, **env_kwargs))

    if kind == "dummy":
        venv = DummyVecEnv([make] * n_envs)
    elif kind == "subproc":
        venv = SubprocVecEnv([make] * n_envs, start_method="forkserver")
    else:
        raise ValueError(f"vec_env must be native, dummy or subproc, got {kind!r}")
    venv.seed(seed)
    return venv


def _command_line() -> str:
    """The command as typed: ``python -m experiments.train ...`` or ``fourws train ...``."""
    prog = Path(sys.argv[0]).name
    if prog in ("train.py", "__main__.py"):
        prog = "python -m experiments.train"
    return " ".join([prog, *(shlex.quote(a) for a in sys.argv[1:])])


def _git_commit() -> str | None:
    """HEAD of the checkout (read only; None outside git). The working tree may differ."""
    import subprocess

    try:
        r = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            cwd=Path(__file__).resolve().parent,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() or None


def _versions(backend: str = "sb3") -> dict[str, str]:
    import gymnasium
    import stable_baselines3
    import torch

    import fourws_gym

    out = {
        "python": platform.python_version(),
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": np.__version__,
        "fourws_gym": fourws_gym.__version__,
    }
    if backend == "sbx":
        from experiments.backend_sbx import versions

        out.update(versions())
    return out


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, bool | int | float | str) or v is None:
        return v
    if isinstance(v, np.generic):
        return v.item()
    return repr(v) if not callable(v) else getattr(v, "__qualname__", repr(v))


def obs_statistics(venv) -> dict[str, Any] | None:
    """VecNormalize's observation statistics of ``venv`` as ``agents.rl.SB3Policy`` applies
    them (``{"mean", "var", "clip_obs", "epsilon"}``); None when it does not normalise
    observations."""
    from stable_baselines3.common.vec_env import VecNormalize

    if not isinstance(venv, VecNormalize) or not venv.norm_obs:
        return None
    return {"mean": venv.obs_rms.mean.tolist(), "var": venv.obs_rms.var.tolist(),
            "clip_obs": venv.clip_obs, "epsilon": venv.epsilon}  # fmt: skip


def save_with_record(model, path: Path, meta: dict[str, Any]) -> None:
    """Save ``model`` to ``path`` (a ``.zip``) with its record ``path.with_suffix(".json")``
    (``meta``, the steps trained and the observation statistics of this moment), both
    atomically, the record first: ``agents.load_policy`` reads the record beside a
    ``.zip`` and normalises the observations with these statistics."""
    rec = {**meta, "n_timesteps": int(model.num_timesteps),
           "obs_normalization": obs_statistics(model.get_vec_normalize_env())}  # fmt: skip
    atomic.write_json(path.with_suffix(".json"), rec)
    atomic.save_model(model, path)


def _fixed_seed_eval_callback():
    from stable_baselines3.common.callbacks import EvalCallback

    class FixedSeedEvalCallback(EvalCallback):
        """EvalCallback on the same validation scenarios at every evaluation. With an
        output folder ``out`` it writes ``evaluations.npz`` and, on a new best, the model
        ``best_model.zip`` with its record ``best_model.json`` (:func:`save_with_record`:
        the observation statistics it was evaluated with), each atomically."""

        def __init__(self, *args, eval_seed: int = VALIDATION_SEED, out: Path | None = None,
                     meta: dict[str, Any] | None = None, **kwargs):  # fmt: skip
            super().__init__(*args, best_model_save_path=None,
                             log_path=None if out is None else str(out), **kwargs)  # fmt: skip
            self.eval_seed = eval_seed
            self.out = None if out is None else Path(out)
            self.meta = dict(meta or {})
            if self.out is not None:  # np.savez writes here; then renamed (atomic.move_into)
                self.log_path = str(self.out / ".evaluations.partial.npz")

        def _on_step(self) -> bool:
            due = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
            if due:
                self.eval_env.seed(self.eval_seed)
            best = self.best_mean_reward
            go_on = super()._on_step()
            if due and self.out is not None:
                atomic.move_into(self.log_path, self.out / "evaluations.npz")
                if self.best_mean_reward > best:
                    save_with_record(self.model, self.out / "best_model.zip", self.meta)
            return go_on

    return FixedSeedEvalCallback


def checkpoint_callback(save_freq: int, folder: Path, algo: str, meta: dict[str, Any]):
    """SB3's CheckpointCallback, every ``save_freq`` vector steps, writing atomically:
    ``<algo>_vecnormalize_<N>_steps.pkl`` (when the run normalises), the record
    ``<algo>_<N>_steps.json`` and the model ``<algo>_<N>_steps.zip``
    (:func:`save_with_record`), the model last."""
    from stable_baselines3.common.callbacks import CheckpointCallback

    class AtomicCheckpoints(CheckpointCallback):
        def _on_step(self) -> bool:
            if self.n_calls % self.save_freq == 0:
                vn = self.model.get_vec_normalize_env()
                if vn is not None:
                    atomic.write_pickle(self._checkpoint_path("vecnormalize_", "pkl"), vn)
                save_with_record(self.model, Path(self._checkpoint_path(extension="zip")), meta)
            return True

    return AtomicCheckpoints(save_freq, str(folder), name_prefix=algo, save_vecnormalize=True)


def validation_callback(eval_env, n_episodes: int, eval_freq: int, n_envs: int,
                        out: Path | None = None, after_eval=None,
                        meta: dict[str, Any] | None = None):  # fmt: skip
    """The EvalCallback of a run: every ``eval_freq`` env steps (``n_envs`` per vector step),
    ``n_episodes`` deterministic episodes on the fixed validation scenarios (seeds
    ``VALIDATION_SEED + i``); ``out``: where it saves ``best_model.zip`` (with
    ``best_model.json``: ``meta`` and the observation statistics) and ``evaluations.npz``;
    ``after_eval``: an SB3 callback run after each evaluation (it reads
    ``self.parent.last_mean_reward``; returning False stops the training)."""
    return _fixed_seed_eval_callback()(
        eval_env,
        n_eval_episodes=n_episodes,
        eval_freq=max(1, eval_freq // n_envs),
        out=out,
        meta=meta,
        deterministic=True,
        verbose=0,
        callback_after_eval=after_eval,
    )


def resolve_hyperparams(args: argparse.Namespace, timesteps: int | None = None) -> dict[str, Any]:
    """The raw hyperparameters of a run: ``--hyperparams-file`` (or the shipped file) of
    ``args.algo`` for ``args.env``, then ``--hyperparams``, ``timesteps`` (``n_timesteps``) and
    ``--n-envs``; the keys are checked (usage error), the values are not yet (:func:`prepare`)."""
    backend = getattr(args, "backend", "sb3")
    raw = load_hyperparams(args.algo, args.env, args.hyperparams_file)
    where = str(args.hyperparams_file or f"{args.algo}.yml")
    check_hyperparam_keys(args.algo, raw, where, backend)
    overrides = _parse_pairs(args.hyperparams, "--hyperparams")
    check_hyperparam_keys(args.algo, overrides, "--hyperparams", backend)
    raw.update(overrides)
    if timesteps is not None:
        raw["n_timesteps"] = timesteps
    if args.n_envs is not None:
        raw["n_envs"] = args.n_envs
    return raw


def prepare(args: argparse.Namespace, raw: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(algorithm kwargs, run settings) of ``raw`` (:func:`process_hyperparams`) with the env
    arguments of the file and of ``--env-kwargs`` checked against the env; usage error for a
    value that does not fit."""
    try:
        algo_kwargs, run = process_hyperparams(raw, args.algo)
    except ValueError as e:
        usage_error(str(e))
    check_env_kwargs(args.env, run["env_kwargs"], "env_kwargs of the hyperparameters")
    run["env_kwargs"].update(_parse_pairs(args.env_kwargs, "--env-kwargs"))
    check_env_kwargs(args.env, run["env_kwargs"], "--env-kwargs")
    return algo_kwargs, run


def build(algo: str, env_id: str, seed: int, algo_kwargs: dict[str, Any], run: dict[str, Any],
          n_eval_envs: int, tensorboard_log: str | None = None, backend: str = "sb3"):  # fmt: skip
    """The training env (cars seeded ``seed * TRAIN_SEED_STRIDE + i``), the validation env
    (:data:`VALIDATION_SEED`, the default reward, normalised observations when training
    normalises them) and the model (:func:`algo_class` of ``backend``): (model, env,
    eval_env). ValueError, with both envs closed, when the algorithm refuses the
    hyperparameters."""
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

    set_random_seed(seed)
    env = make_vec_env(env_id, run["n_envs"], seed * TRAIN_SEED_STRIDE, run["vec_env"],
                       run["env_kwargs"])  # fmt: skip
    ekw = eval_env_kwargs(run["env_kwargs"])
    eval_env = make_vec_env(env_id, n_eval_envs, VALIDATION_SEED, "native", ekw)
    if run["normalize_kwargs"]:
        env = VecNormalize(env, gamma=algo_kwargs.get("gamma", 0.99), **run["normalize_kwargs"])
        eval_env = VecNormalize(
            eval_env,
            training=False,
            norm_reward=False,
            norm_obs=run["normalize_kwargs"].get("norm_obs", True),
        )
    Algo = algo_class(algo, backend)
    try:
        model = Algo(run["policy"], env, seed=seed, device="cpu", verbose=0,
                     tensorboard_log=tensorboard_log, **algo_kwargs)  # fmt: skip
    except (TypeError, ValueError, KeyError, AssertionError) as e:
        env.close()
        eval_env.close()
        raise ValueError(f"{Algo.__name__} refused the hyperparameters: {e}") from None
    return model, env, eval_env


# --- the run ---------------------------------------------------------------------------------
def add_arguments(p: argparse.ArgumentParser) -> None:
    from experiments import train_rllib

    p.add_argument("--algo", choices=ALGOS, help="required unless --record-nominal")
    p.add_argument("--env", default="FourWS-CurveRandom-v0", choices=ENV_IDS,
                   help=f"one of {', '.join(ENV_IDS)} (also as fourws_gym:<id>)", metavar="ENV_ID",
                   type=_base_env_id)  # fmt: skip
    p.add_argument("--seed", type=int_at_least(0, TRAIN_SEED_STRIDE), default=0,
                   help=f"0 <= seed < {TRAIN_SEED_STRIDE}")  # fmt: skip
    p.add_argument(
        "--timesteps",
        type=positive_int,
        default=None,
        help="override n_timesteps (> 0); SB3 trains whole rollouts, so training rounds this "
        "up to a multiple of n_steps x n_envs (PPO) or train_freq x n_envs (SAC); the printout "
        "and run.json report the steps actually trained",
    )
    p.add_argument("--n-envs", type=positive_int, default=None, help="override n_envs")
    p.add_argument("--backend", choices=BACKENDS, default="sb3",
                   help="sb3 (stable-baselines3, default); for SAC, sbx: SBX's JAX SAC (the "
                   "optional extra fourws-gym[sbx]; its final_model.zip is converted to SB3); "
                   "rllib: Ray RLlib (experiments/train_rllib.py, needs "
                   f"{train_rllib.RLLIB_INSTALL})")  # fmt: skip
    p.add_argument("--out", default=None, help="run folder (default runs/<algo>_s<seed>)")
    p.add_argument("--hyperparams-file", default=None, help="default hyperparams/<algo>.yml")
    p.add_argument("--hyperparams", nargs="*", metavar="KEY=VALUE",
                   help="override hyperparams: the algorithm's constructor arguments and "
                   f"{', '.join(RUN_KEYS)} (values as YAML)")  # fmt: skip
    p.add_argument("--env-kwargs", nargs="*", metavar="KEY=VALUE",
                   help="override env_kwargs: the env's arguments, documented in "
                   "fourws_gym.envs.curve.FourWSCurveEnv (values as YAML)")  # fmt: skip
    p.add_argument("--eval-freq", type=positive_int, default=20_000,
                   help="env steps between evals")  # fmt: skip
    p.add_argument("--eval-episodes", type=positive_int, default=20)
    p.add_argument("--checkpoint-freq", type=positive_int, default=100_000, help="env steps")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.add_argument("--no-tensorboard", action="store_true")
    p.add_argument(
        "--record-nominal",
        nargs="+",
        metavar="NAME",
        help="no training: re-run and store the nominal evaluation of shipped agents "
        "(agents/pretrained/NAME.json), e.g. after a change of the physics",
    )
    p.add_argument(
        "--from-run",
        metavar="RUN_DIR",
        help="no training: ship (--ship NAME) the final model of a finished run; its "
        "run.json keeps the exact command that trained it",
    )
    p.add_argument(
        "--checkpoint",
        type=positive_int,
        metavar="STEPS",
        help="with --from-run: ship the run's checkpoint after STEPS env steps instead of its "
        "final model (the same as a run of STEPS steps when no schedule depends on the total, "
        "as for the shipped SAC settings); its evaluation at STEPS becomes the final one",
    )
    p.add_argument(
        "--ship",
        default=None,
        metavar="NAME",
        help="copy the final model to agents/pretrained/NAME.zip (+ NAME.json); NAME is "
        "<algo>_seed<seed> of the run",
    )
    p.add_argument("--overwrite", action="store_true",
                   help="replace the run in --out (its outputs are removed first) and a "
                   "shipped agent of the --ship name")  # fmt: skip
    train_rllib.add_arguments(p)


def run_folder(path: str | Path, overwrite: bool = False,
               outputs: tuple[str, ...] = RUN_OUTPUTS) -> Path:  # fmt: skip
    """The run folder ``--out``, created now: usage error when it holds a run's outputs
    (``outputs``, glob patterns: a finished run, or the partial one of a killed run) unless
    ``overwrite``, which removes them first (nothing else in the folder is touched)."""
    import shutil

    out = output_dir(path)
    found = sorted({p.name for pat in outputs for p in out.glob(pat)})
    if found and not overwrite:
        what = ("a finished run" if "run.json" in found
                else "a partial run (no run.json: it was killed or failed)")  # fmt: skip
        usage_error(f"--out {out}: holds {what}: {', '.join(found)}; pass --overwrite to "
                    "replace it, or choose another --out")  # fmt: skip
    for name in found:
        p = out / name
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink(missing_ok=True)
    return out


def _run_meta(args: argparse.Namespace, run: dict[str, Any], out: Path) -> dict[str, Any]:
    """The record kept beside each model a run saves before its end (checkpoints,
    ``best_model.zip``): what ``agents.load_policy`` needs to drive it."""
    ekw = eval_env_kwargs(run["env_kwargs"])
    return {"algo": args.algo, "backend": getattr(args, "backend", "sb3"),
            "env_id": _base_env_id(args.env), "seed": args.seed, "run": str(out),
            "normalize": run["normalize_kwargs"], "eval_env_kwargs": ekw,
            "action_mode": ekw.get("action_mode", "gains")}  # fmt: skip


def train(args: argparse.Namespace) -> dict[str, Any]:
    import torch

    torch.set_num_threads(1)
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.vec_env import VecNormalize

    backend = getattr(args, "backend", "sb3")
    raw = resolve_hyperparams(args, args.timesteps)
    algo_kwargs, run = prepare(args, raw)
    out = run_folder(args.out or f"runs/{args.algo}_s{args.seed}",
                     getattr(args, "overwrite", False))  # fmt: skip
    ekw = eval_env_kwargs(run["env_kwargs"])
    try:
        model, env, eval_env = build(
            args.algo, args.env, args.seed, algo_kwargs, run, min(args.eval_episodes, 10),
            None if args.no_tensorboard else str(out / "tb"), backend,
        )  # fmt: skip
    except ValueError as e:
        usage_error(str(e))
    n_envs = run["n_envs"]
    meta = _run_meta(args, run, out)
    eval_cb = validation_callback(eval_env, args.eval_episodes, args.eval_freq, n_envs, out,
                                  meta=meta)  # fmt: skip
    ckpt_cb = checkpoint_callback(max(1, args.checkpoint_freq // n_envs), out / "checkpoints",
                                  args.algo, meta)  # fmt: skip
    t0 = time.perf_counter()
    try:
        model.learn(
            run["n_timesteps"],
            callback=CallbackList([eval_cb, ckpt_cb]),
            progress_bar=not args.no_progress,
            tb_log_name=args.algo,
        )
    except KeyboardInterrupt as e:
        env.close()
        eval_env.close()
        raise type(e)(f"{out} holds the partial run (no run.json); fourws train --overwrite "
                      "starts it again") from None  # fmt: skip
    wall = time.perf_counter() - t0
    trained = int(model.num_timesteps)  # whole rollouts: >= the requested n_timesteps
    # the statistics before the model: a final_model.zip is never read with stale ones
    obs_rms = obs_statistics(env)
    if isinstance(env, VecNormalize):
        atomic.write_pickle(out / "vecnormalize.pkl", env)
    if backend == "sbx":  # final_model.zip: the same weights as an SB3 model
        from experiments.backend_sbx import to_sb3

        atomic.save_model(model, out / "final_model_sbx.zip")
        atomic.save_model(to_sb3(model, env), out / "final_model.zip")
    else:
        atomic.save_model(model, out / "final_model.zip")

    # final evaluation on the validation set (same scenarios as the EvalCallback)
    from stable_baselines3.common.evaluation import evaluate_policy

    eval_env.seed(VALIDATION_SEED)
    if isinstance(env, VecNormalize) and env.norm_obs:
        eval_env.obs_rms = env.obs_rms
    rets, lens = evaluate_policy(
        model,
        eval_env,
        n_eval_episodes=args.eval_episodes,
        deterministic=True,
        return_episode_rewards=True,
    )
    env.close()
    eval_env.close()
    evals = np.load(out / "evaluations.npz") if (out / "evaluations.npz").exists() else None
    record = {
        "command": _command_line(),
        "cwd_relative_out": str(out),
        "algo": args.algo,
        "backend": backend,
        "env_id": _base_env_id(args.env),
        "seed": args.seed,
        "train_env_seed": args.seed * TRAIN_SEED_STRIDE,
        "n_timesteps": trained,
        "n_timesteps_requested": run["n_timesteps"],
        "n_envs": n_envs,
        "vec_env": run["vec_env"],
        "policy": run["policy"],
        "normalize": run["normalize_kwargs"],
        "env_kwargs": run["env_kwargs"],
        "eval_env_kwargs": ekw,
        "hyperparams": _jsonable(raw),
        "algo_kwargs": _jsonable(algo_kwargs),
        "versions": _versions(backend),
        "git_commit": _git_commit(),
        "cpu": {"torch_threads": torch.get_num_threads(), "os_cpu_count": os.cpu_count()},
        "wall_time_s": round(wall, 2),
        "steps_per_s": round(trained / wall, 1),
        "final_eval": {
            "validation_seed": VALIDATION_SEED,
            "n_episodes": len(rets),
            "mean_return": float(np.mean(rets)),
            "std_return": float(np.std(rets)),
            "mean_length": float(np.mean(lens)),
        },
        "best_eval_mean_return": (
            float(evals["results"].mean(axis=1).max()) if evals is not None else None
        ),
        "obs_normalization": obs_rms,
    }
    atomic.write_json(out / "run.json", record)
    if args.ship:
        record["shipped"] = ship(out, args.ship, record, getattr(args, "overwrite", False))
        atomic.write_json(out / "run.json", record)
    return record


def inference_copy(src: Path, dst: Path, algo: str) -> None:
    """Save ``src`` to ``dst`` with fresh (empty) optimizer states: the same weights and
    predictions at about half the size; the copy still loads (and could resume training
    with a fresh Adam state)."""
    import torch
    from stable_baselines3 import PPO, SAC

    model = {"ppo": PPO, "sac": SAC}[algo].load(src, device="cpu")
    for owner, attr in (
        (model.policy, "optimizer"),
        (getattr(model, "actor", None), "optimizer"),
        (getattr(model, "critic", None), "optimizer"),
    ):
        opt = getattr(owner, attr, None) if owner is not None else None
        if isinstance(opt, torch.optim.Optimizer):
            opt.state.clear()
    opt = getattr(model, "ent_coef_optimizer", None)
    if isinstance(opt, torch.optim.Optimizer):
        opt.state.clear()
    atomic.save_model(model, dst)


def _load_npz(path: Path, flag: str) -> dict[str, np.ndarray]:
    try:
        with np.load(path) as z:
            data = {k: z[k] for k in ("timesteps", "results", "ep_lengths")}
    except FileNotFoundError:
        usage_error(f"{flag}: the run has no {path}")
    except (OSError, ValueError, KeyError, EOFError) as e:
        usage_error(f"{flag}: {path} is not a run's evaluations file ({type(e).__name__}: {e})")
    return data


def _checkpoint_statistics(run_dir: Path, rec: dict[str, Any], steps: int):
    """(observation statistics, VecNormalize pickle or None) of a run's checkpoint at
    ``steps``: those saved with the checkpoint (its record ``<algo>_<N>_steps.json``, else
    SB3's ``<algo>_vecnormalize_<N>_steps.pkl``); usage error when the run normalises its
    observations and the checkpoint has no statistics of its own."""
    import pickle

    folder, algo, flag = run_dir / "checkpoints", rec["algo"], f"--checkpoint {steps}"
    pkl = folder / f"{algo}_vecnormalize_{steps}_steps.pkl"
    side = folder / f"{algo}_{steps}_steps.json"
    stats = None
    if side.is_file():
        try:
            stats = json.loads(side.read_text())["obs_normalization"]
        except (ValueError, KeyError, TypeError, UnicodeDecodeError) as e:
            usage_error(f"{flag}: {side} is not a checkpoint record ({type(e).__name__}: {e})")
    elif pkl.is_file():
        try:
            with open(pkl, "rb") as f:
                stats = obs_statistics(pickle.load(f))  # noqa: S301 - the run's own output
        except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ValueError) as e:
            usage_error(f"{flag}: {pkl} is not a VecNormalize file ({type(e).__name__}: {e})")
    elif rec.get("obs_normalization"):
        usage_error(f"{flag}: the run normalises its observations but its checkpoint has no "
                    f"statistics of its own ({side.name} or {pkl.name}); the final ones "
                    "would misread it")  # fmt: skip
    return stats, (pkl if pkl.is_file() else None)


def checkpoint_record(run_dir: Path, rec: dict[str, Any], steps: int) -> dict[str, Any]:
    """The provenance of a run's checkpoint after ``steps`` env steps: the checkpoint is
    staged as ``final_model.zip`` of ``run_dir/checkpoint_<steps>/`` with the observation
    statistics saved with it (``obs_normalization`` and ``vecnormalize.pkl``), and the
    EvalCallback's evaluation at ``steps`` (the same validation scenarios) becomes
    ``final_eval``."""
    zip_path = run_dir / "checkpoints" / f"{rec['algo']}_{steps}_steps.zip"
    if not zip_path.exists():
        have = sorted(p.name for p in (run_dir / "checkpoints").glob("*_steps.zip"))
        usage_error(f"--checkpoint {steps}: no {zip_path}; the run has {have}")
    ev = _load_npz(run_dir / "evaluations.npz", f"--checkpoint {steps}")
    hit = np.flatnonzero(ev["timesteps"] == steps)
    if not hit.size:
        usage_error(f"--checkpoint {steps}: the run was not evaluated at {steps} steps")
    res, lens = ev["results"][hit[0]], ev["ep_lengths"][hit[0]]
    stats, pkl = _checkpoint_statistics(run_dir, rec, steps)
    stage = run_dir / f"checkpoint_{steps}"
    stage.mkdir(exist_ok=True)
    if pkl is not None:
        atomic.copy(pkl, stage / "vecnormalize.pkl")
    else:
        (stage / "vecnormalize.pkl").unlink(missing_ok=True)
    if rec.get("backend") == "sbx":  # ship SB3's file of the same weights
        from experiments.backend_sbx import to_sb3
        from fourws_gym.sb3 import NativeVecEnv

        spaces = NativeVecEnv(rec["env_id"], n_envs=1, **rec.get("env_kwargs", {}))
        model = algo_class("sac", "sbx").load(zip_path)
        atomic.save_model(to_sb3(model, spaces), stage / "final_model.zip")
        spaces.close()
    else:
        atomic.copy(zip_path, stage / "final_model.zip")
    rec = dict(rec, n_timesteps=steps, obs_normalization=stats, _ship_dir=str(stage))
    rec["command"] = f"{rec['command']}  (shipped: its checkpoint at {steps} steps)"
    rec["wall_time_s"] = None  # the run's wall time covers more steps than shipped
    rec["final_eval"] = {
        "validation_seed": VALIDATION_SEED, "n_episodes": int(res.size),
        "mean_return": float(res.mean()), "std_return": float(res.std()),
        "mean_length": float(lens.mean()), "at_steps": steps,
    }  # fmt: skip
    return rec


#: The fields of a run's record that a shipped agent's JSON keeps.
SHIP_KEYS = ("command", "algo", "env_id", "seed", "train_env_seed", "n_timesteps", "n_envs",
             "normalize", "env_kwargs", "eval_env_kwargs", "hyperparams", "versions",
             "git_commit", "wall_time_s", "steps_per_s", "final_eval")  # fmt: skip


def check_ship_name(name: str, algo: str | None = None, seed: int | None = None,
                    overwrite: bool = False) -> None:  # fmt: skip
    """Usage error unless ``name`` is ``<algo>_seed<seed>`` (of the run shipped, when
    ``algo`` and ``seed`` are given) and, without ``overwrite``, names no shipped agent."""
    m = _SHIP_NAME.fullmatch(name)
    want = f"{algo or '<algo>'}_seed{'<seed>' if seed is None else seed}"
    if m is None or (algo is not None and (m.group(1), int(m.group(2))) != (algo, seed)):
        here = f" (here {want})" if algo is not None else ""
        usage_error(f"--ship {name!r}: a shipped agent is named <algo>_seed<seed> after the "
                    f"run it comes from{here}, the name agents.load_policy and fourws "
                    "evaluate --controllers resolve")  # fmt: skip
    if not overwrite and (PRETRAINED_DIR / f"{name}.zip").exists():
        usage_error(f"--ship {name}: {PRETRAINED_DIR / name}.zip is a shipped agent already; "
                    "pass --overwrite to replace it")  # fmt: skip


def ship(run_dir: Path, name: str, record: dict[str, Any], overwrite: bool = False
         ) -> dict[str, Any]:  # fmt: skip
    """Copy ``run_dir/final_model.zip`` (:func:`inference_copy`) to agents/pretrained/NAME.zip
    and write NAME.json with the provenance and the recorded deterministic evaluation on the
    nominal scenario. Both are made and evaluated in a temporary folder beside them, then
    renamed into place: a failure leaves the shipped agents as they were."""
    import tempfile

    from experiments.evaluate import nominal_record

    check_ship_name(name, record["algo"], record["seed"], overwrite)
    PRETRAINED_DIR.mkdir(parents=True, exist_ok=True)
    dst = PRETRAINED_DIR / f"{name}.zip"
    meta = {k: record[k] for k in SHIP_KEYS}
    meta["backend"] = record.get("backend", "sb3")  # the model file is SB3's either way
    meta["shipped_with"] = _command_line()
    meta["obs_normalization"] = record.get("obs_normalization")
    meta["action_mode"] = record["eval_env_kwargs"].get("action_mode", "gains")
    with tempfile.TemporaryDirectory(prefix=".ship-", dir=PRETRAINED_DIR) as tmp:
        staged = Path(tmp) / f"{name}.zip"
        inference_copy(run_dir / "final_model.zip", staged, record["algo"])
        atomic.write_json(staged.with_suffix(".json"), meta)
        meta["nominal_eval"] = nominal_record(str(staged), tolerance=True)
        meta["nominal_eval_git_commit"] = _git_commit()
        atomic.write_json(staged.with_suffix(".json"), meta)
        os.replace(staged, dst)
        os.replace(staged.with_suffix(".json"), dst.with_suffix(".json"))
    return {"zip": str(dst), "json": str(dst.with_suffix(".json"))}


def record_nominal(names: list[str]) -> dict[str, dict[str, Any]]:
    """Re-run the deterministic nominal evaluation of shipped agents and store it."""
    from experiments.evaluate import nominal_record

    out = {}
    for name in names:
        path = PRETRAINED_DIR / f"{name}.json"
        meta = json.loads(path.read_text())
        meta["nominal_eval"] = out[name] = nominal_record(name, tolerance=True)
        meta["nominal_eval_git_commit"] = _git_commit()
        atomic.write_json(path, meta)
    return out


def _run_record(run_dir: Path) -> dict[str, Any]:
    """The ``run.json`` of ``--from-run``: usage error unless it is a run's record with the
    fields a shipped agent keeps."""
    path = run_dir / "run.json"
    try:
        rec = json.loads(read_text(path, "--from-run"))
    except ValueError as e:
        usage_error(f"--from-run {path}: not a valid run record ({e})")
    missing = [k for k in SHIP_KEYS if not isinstance(rec, dict) or k not in rec]
    if missing:
        usage_error(f"--from-run {path}: not a valid run record (no {', '.join(missing)})")
    if rec["algo"] not in ALGOS or isinstance(rec["seed"], bool) or not isinstance(
            rec["seed"], int) or not isinstance(rec["eval_env_kwargs"], dict):  # fmt: skip
        usage_error(f"--from-run {path}: not a valid run record (algo {rec['algo']!r}, seed "
                    f"{rec['seed']!r}, eval_env_kwargs {rec['eval_env_kwargs']!r})")  # fmt: skip
    return rec


def run(args: argparse.Namespace) -> int:
    from experiments import train_rllib

    train_rllib.check_backend_args(args)
    if args.backend == "rllib":
        return train_rllib.run(args)
    if args.ship is not None:  # the form now; the run's algo and seed once they are known
        check_ship_name(args.ship, overwrite=True)
    if args.checkpoint is not None and not args.from_run:
        usage_error("--checkpoint needs --from-run RUN_DIR")
    if args.record_nominal:
        have = sorted(p.stem for p in PRETRAINED_DIR.glob("*_seed*.json"))
        for name in args.record_nominal:
            path = PRETRAINED_DIR / f"{name}.json"
            if not (_SHIP_NAME.fullmatch(name) and path.is_file()
                    and path.with_suffix(".zip").is_file()):  # fmt: skip
                usage_error(f"--record-nominal {name}: no shipped agent {name!r} (have {have})")
            try:
                if not isinstance(json.loads(path.read_text()), dict):
                    raise ValueError("not an object")
            except (ValueError, UnicodeDecodeError) as e:
                usage_error(f"--record-nominal {name}: {path} is not a shipped agent's "
                            f"record ({e})")  # fmt: skip
        for name, m in record_nominal(args.record_nominal).items():
            print(
                f"{name}: nominal RMS beta {math.degrees(m['rms_beta']):.4f} deg, return "
                f"{m['return']:.3f}, band exit {m['band_exit']}"
            )
        return 0
    if args.from_run:
        if not args.ship:
            usage_error("--from-run needs --ship NAME")
        run_dir = Path(args.from_run)
        rec = _run_record(run_dir)
        check_ship_name(args.ship, rec["algo"], rec["seed"], args.overwrite)
        if not (run_dir / "final_model.zip").is_file() and args.checkpoint is None:
            usage_error(f"--from-run {run_dir}: the run has no final_model.zip")
        if args.checkpoint is not None:
            rec = checkpoint_record(run_dir, rec, args.checkpoint)
            run_dir = Path(rec.pop("_ship_dir"))
        try:
            rec["shipped"] = ship(run_dir, args.ship, rec, args.overwrite)
        except ValueError as e:  # a model file load_policy cannot read
            usage_error(f"--from-run {run_dir}: {e}")
        atomic.write_json(run_dir / "run.json", rec)
        print(f"shipped {run_dir} as {rec['shipped']['zip']}")
        return 0
    if args.algo is None:
        usage_error("--algo is required (ppo or sac)")
    if args.ship is not None:
        check_ship_name(args.ship, args.algo, args.seed, args.overwrite)
    rec = train(args)
    fe = rec["final_eval"]
    rounded = rec["n_timesteps"] != rec["n_timesteps_requested"]
    print(
        f"{rec['algo']} seed {rec['seed']}: {rec['n_timesteps']} steps"
        + (
            f" ({rec['n_timesteps_requested']} requested, rounded up to whole rollouts)"
            if rounded
            else ""
        )  # fmt: skip
        + f" in "
        f"{rec['wall_time_s']:.0f} s ({rec['steps_per_s']:.0f} steps/s); validation return "
        f"{fe['mean_return']:.2f} +/- {fe['std_return']:.2f}"
    )
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m experiments.train", description=__doc__.split("\n")[0]
    )
    add_arguments(p)
    return guarded(run, p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
