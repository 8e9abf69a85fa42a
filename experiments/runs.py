"""What every training backend shares (``fourws train``, ``--backend rllib``, ``fourws
tune``): the hyperparameter files and their checks, the env arguments, the vector env of a
run, the run folder and the run's provenance (command line, git commit, versions).

Hyperparameters come from ``experiments/hyperparams/{ppo,sac}.yml`` in the RL Zoo's format
(the top-level key is the env id; every registered id has an entry) plus the section
``fourws`` of this project's own settings per env id (:func:`load_hyperparams`).
"""

from __future__ import annotations

import inspect
import math
import platform
import shlex
import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from experiments import atomic
from experiments.checks import output_dir, read_text, usage_error
from fourws_gym.envs.layout import REWARD_SHAPING_FIELDS

HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"
PRETRAINED_DIR = Path(__file__).resolve().parent.parent / "agents" / "pretrained"
#: Validation scenarios (EvalCallback) are seeded VALIDATION_SEED + i; training cars are
#: seeded seed * 1000 + i (seed < 1000); the held-out test set uses another range
#: (``experiments.evaluate.TEST_SEED``). The three never overlap.
VALIDATION_SEED = 1_000_000
TRAIN_SEED_STRIDE = 1000
#: Env arguments that shape the reward only (every reward term's weight and fields, and the
#: clip: ``fourws_gym.envs.layout``): the eval env leaves them at their defaults.
REWARD_KEYS = tuple(name for name, _ in REWARD_SHAPING_FIELDS)
ALGOS = ("ppo", "sac")
BACKENDS = ("sb3", "sbx", "rllib")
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
           "FourWS-CurveSplitMu-v0", "FourWS-LaneChangeRandom-v0", "FourWS-LaneChange-v0",
           "FourWS-ObstacleAvoidanceRandom-v0", "FourWS-ObstacleAvoidance-v0")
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
#: The CAPS smoothness terms of SAC's actor loss (``--backend sbx`` only:
#: :func:`experiments.backend_sbx.caps_sac`) and their defaults: the spatial weight lambda_S,
#: the temporal weight lambda_T and the spatial perturbation's standard deviation (in the
#: units of the observation the actor sees). A run sets them as hyperparameters.
CAPS_KEYS = {"caps_spatial": 0.0, "caps_temporal": 0.0, "caps_sigma": 0.05}
#: Arguments of the training env that are not fields of the env's configuration.
MAKE_KEYS = ("max_episode_steps",)


# --- hyperparameters --------------------------------------------------------------------------
def parse_value(text: str) -> Any:
    return yaml.safe_load(text)


def parse_pairs(pairs: list[str] | None, what: str) -> dict[str, Any]:
    out = {}
    for p in pairs or []:
        k, eq, v = p.partition("=")
        if not eq or not k.strip():
            usage_error(f"{what}: expected key=value, got {p!r}")
        try:
            out[k.strip()] = parse_value(v)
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
    caps = CAPS_KEYS if (algo, backend) == ("sac", "sbx") else ()
    return sorted({*RUN_KEYS, *own, *caps})


def check_hyperparam_keys(
    algo: str, hp: dict[str, Any], where: str, backend: str = "sb3"
) -> None:
    """Usage error for a key of ``hp`` that ``algo`` does not take (``where``: its source)."""
    for key in hp:
        if key in CAPS_KEYS and (algo, backend) != ("sac", "sbx"):
            usage_error(f"{where}: {key} (the CAPS smoothness terms) needs --algo sac "
                        f"--backend sbx (got --algo {algo} --backend {backend})")  # fmt: skip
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

    spec = gym.spec(base_env_id(env_id))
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


def base_env_id(env_id: str) -> str:
    return env_id.split(":", 1)[-1]


def load_hyperparams(algo: str, env_id: str, path: str | Path | None = None) -> dict[str, Any]:
    """The Zoo-format hyperparameters of ``algo`` for ``env_id`` (a copy)."""
    flag = "--hyperparams-file"
    path = Path(path) if path else HYPERPARAMS_DIR / f"{algo}.yml"
    try:
        data = yaml.safe_load(read_text(path, flag))
    except yaml.YAMLError as e:
        usage_error(f"{flag} {path}: not valid YAML ({getattr(e, 'problem', e)})")
    key = base_env_id(env_id)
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
    key = base_env_id(env_id)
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


def eval_string(text: str) -> Any:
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
    norm = eval_string(v) if isinstance(v, str) else v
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


def caps_settings(hp: dict[str, Any]) -> dict[str, float] | None:
    """The CAPS settings (:data:`CAPS_KEYS`, defaults filled in) that ``hp`` sets, popped
    from it; None when it sets none or both weights are 0. ValueError naming the key for a
    weight that is not a finite real >= 0, a ``caps_sigma`` that is not > 0, or a
    ``caps_sigma`` without ``caps_spatial`` > 0 (it perturbs only the spatial term)."""
    given = {k: hp.pop(k) for k in CAPS_KEYS if k in hp}
    if not given:
        return None
    for key, v in given.items():
        least = "> 0" if key == "caps_sigma" else ">= 0"
        if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                and (v > 0 if key == "caps_sigma" else v >= 0)):  # fmt: skip
            raise ValueError(f"hyperparameter {key}={v!r}: must be a real number {least}")
    caps = {k: float(given.get(k, d)) for k, d in CAPS_KEYS.items()}
    if "caps_sigma" in given and not caps["caps_spatial"]:
        raise ValueError(f"hyperparameter caps_sigma={given['caps_sigma']!r}: the spatial "
                         "term's noise, needs caps_spatial > 0")  # fmt: skip
    return caps if caps["caps_spatial"] or caps["caps_temporal"] else None


def process_hyperparams(
    hp: dict[str, Any], algo: str | None = None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split Zoo hyperparameters into (algorithm kwargs, run settings); ValueError naming
    the key for a value that does not fit (``algo`` refines the check of ``ent_coef``).
    The run settings' ``caps`` are :func:`caps_settings`."""
    hp = dict(hp)
    caps = caps_settings(hp)
    run = {
        "n_timesteps": _converted(
            "n_timesteps", lambda v: _count("n_timesteps", v, 1), hp.pop("n_timesteps", 100_000)
        ),
        "policy": hp.pop("policy", "MlpPolicy"),
        "n_envs": _converted("n_envs", lambda v: _count("n_envs", v, 1), hp.pop("n_envs", 1)),
        "normalize": hp.pop("normalize", False),
        "env_kwargs": _converted("env_kwargs", lambda v: dict(v or {}), hp.pop("env_kwargs", None)),
        "vec_env": hp.pop("vec_env", "native"),
        "caps": caps,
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
        hp["policy_kwargs"] = _converted("policy_kwargs", eval_string, hp["policy_kwargs"])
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
#: Arguments of a training curriculum (``FourWS-ObstacleAvoidanceRandom-v0``'s speed
#: curriculum): evaluation draws from the full ranges.
CURRICULUM_KEYS = ("curriculum_episodes", "curriculum_start_max")


def eval_env_kwargs(env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The training env's arguments less the reward shaping and the curriculum (evaluation
    uses the default reward and the full ranges)."""
    return {k: v for k, v in env_kwargs.items() if k not in REWARD_KEYS + CURRICULUM_KEYS}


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


def command_line() -> str:
    """The command as typed: ``python -m experiments.train ...`` or ``fourws train ...``."""
    prog = Path(sys.argv[0]).name
    if prog in ("train.py", "__main__.py"):
        prog = "python -m experiments.train"
    return " ".join([prog, *(shlex.quote(a) for a in sys.argv[1:])])


def git_commit() -> str | None:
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


def versions(backend: str = "sb3") -> dict[str, str]:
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


def jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [jsonable(x) for x in v]
    if isinstance(v, bool | int | float | str) or v is None:
        return v
    if isinstance(v, np.generic):
        return v.item()
    return repr(v) if not callable(v) else getattr(v, "__qualname__", repr(v))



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

