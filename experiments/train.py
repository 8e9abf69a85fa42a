"""Train a PPO or SAC agent on a registered env (``fourws train``).

::

    python -m experiments.train --algo ppo --env FourWS-CurveRandom-v0 --seed 0 \\
        --timesteps 300000 --out runs/ppo_s0

Hyperparameters come from ``experiments/hyperparams/{ppo,sac}.yml`` in the RL Zoo's format:
the top-level key is the env id (every registered id has an entry: the split-mu curve and
the lane change reuse the curve's); ``n_timesteps``, ``policy``, ``n_envs``, ``normalize``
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
``--from-run --checkpoint`` converts the checkpoint it ships). With SBX the hyperparameters
``caps_spatial``, ``caps_temporal`` and ``caps_sigma`` (recorded as ``run.json``'s ``caps``)
add CAPS's smoothness terms to the actor's loss (:func:`experiments.backend_sbx.caps_sac`).
The eval env uses the env's
default reward (only the non-reward ``env_kwargs`` such as ``action_mode`` carry over) and
a fixed validation set of scenarios (seeds ``VALIDATION_SEED + i``), the same at every
evaluation. ``--ship NAME`` also copies the final model to ``agents/pretrained/NAME.zip``
with ``NAME.json`` (its provenance and its recorded evaluation on the nominal scenario);
NAME is ``<algo>_seed<seed>`` of the run (checked before anything runs or is written), and
an agent already shipped under it is replaced only with ``--overwrite``.

``--residual BASE`` trains a residual agent (:mod:`agents.residual`): the policy's action
corrects the classical law BASE's (``state-feedback``, ``box-scheduled``, ...; never
``box-oracle``) by at most ``--residual-scale`` (default 0.25) of the action range, the
env in BASE's action mode; the record keeps ``residual: {base, scale}``, a shipped one is
named ``<algo>-residual-<family>_seed<k>``, and ``agents.load_policy`` drives it as BASE
plus the correction. Not with ``--backend rllib``.

``--backend rllib`` trains with Ray RLlib instead (:mod:`experiments.train_rllib`; the
optional extra ``pip install -e ".[rllib]"``): the same YAML, seeds, validation scenarios and
``run.json`` fields, ``--num-env-runners``, ``--num-envs-per-env-runner`` and ``--address``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents import residual
from agents.rl import AGENT_FAMILIES
from experiments import atomic
from experiments.checks import (
    check_interrupted,
    guarded,
    int_at_least,
    positive_int,
    read_text,
    usage_error,
)
from experiments.runs import (  # noqa: F401  (re-exported: train's own API)
    ALGOS,
    BACKENDS,
    CAPS_KEYS,
    CLI_SET,
    COUNTS,
    ENV_IDS,
    HYPERPARAMS_DIR,
    MAKE_KEYS,
    NORMALIZE_KEYS,
    PRETRAINED_DIR,
    PROJECT_KEYS,
    PROJECT_SECTION,
    REALS,
    REWARD_KEYS,
    RUN_KEYS,
    RUN_OUTPUTS,
    TRAIN_SEED_STRIDE,
    VALIDATION_SEED,
    algo_class,
    algo_keys,
    base_env_id,
    cfg_names,
    check_env_kwargs,
    check_hyperparam_keys,
    command_line,
    eval_env_kwargs,
    eval_string,
    git_commit,
    jsonable,
    linear_schedule,
    load_hyperparams,
    make_vec_env,
    parse_pairs,
    parse_value,
    process_hyperparams,
    run_folder,
    versions,
    zoo_file_text,
)
from experiments.study.family import setting_of

#: The default of ``--residual-scale``.
DEFAULT_RESIDUAL_SCALE = 0.25
#: The name of a shipped agent: ``<algo>[-<family>]_seed<seed>`` of the run it comes from
#: (``agents.rl.AGENT_FAMILIES``; no family: the curve's first agents), the form that
#: ``agents.load_policy`` and ``fourws evaluate --controllers`` resolve.
_SHIP_NAME = re.compile(
    rf"(ppo|sac)(-residual|-told)?(?:-({'|'.join(AGENT_FAMILIES)}))?_seed(\d+)"
)  # fmt: skip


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
            check_interrupted()  # (a Ctrl-C that Python dropped ends the training here)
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
    overrides = parse_pairs(args.hyperparams, "--hyperparams")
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
    run["env_kwargs"].update(parse_pairs(args.env_kwargs, "--env-kwargs"))
    check_env_kwargs(args.env, run["env_kwargs"], "--env-kwargs")
    run["residual"] = residual_settings(args, run["env_kwargs"])
    return algo_kwargs, run


def residual_settings(args: argparse.Namespace, env_kwargs: dict[str, Any]) -> dict | None:
    """``{"base", "scale"}`` of ``--residual`` / ``--residual-scale`` (None without
    ``--residual``), with ``env_kwargs``' action mode set to the base law's; usage error for
    a base, a scale or an action mode that does not fit (:mod:`agents.residual`)."""
    base = getattr(args, "residual", None)
    if base is None:
        if getattr(args, "residual_scale", None) is not None:
            usage_error("--residual-scale needs --residual BASE")
        return None
    scale = args.residual_scale if args.residual_scale is not None else DEFAULT_RESIDUAL_SCALE
    try:
        settings = residual.check_settings({"base": base, "scale": scale})
    except ValueError as e:
        usage_error(f"--residual: {e}")
    mode = residual.base_action_mode(settings["base"])
    if env_kwargs.get("action_mode", mode) != mode:
        usage_error(f"--residual {base}: the base law acts with action_mode={mode!r}, the "
                    f"env_kwargs set action_mode={env_kwargs['action_mode']!r}")  # fmt: skip
    env_kwargs["action_mode"] = mode
    return settings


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
    if run.get("residual"):  # raw observations for the base law: inside VecNormalize
        base = residual.make_base(run["residual"]["base"], env_id, ekw)
        env = residual.residual_vec_env(env, base, run["residual"]["scale"])
        eval_env = residual.residual_vec_env(eval_env, base, run["residual"]["scale"])
    if run["normalize_kwargs"]:
        env = VecNormalize(env, gamma=algo_kwargs.get("gamma", 0.99), **run["normalize_kwargs"])
        eval_env = VecNormalize(
            eval_env,
            training=False,
            norm_reward=False,
            norm_obs=run["normalize_kwargs"].get("norm_obs", True),
        )
    Algo = algo_class(algo, backend)
    if run.get("caps"):  # SAC on SBX (check_hyperparam_keys): the CAPS terms in the actor loss
        from experiments.backend_sbx import caps_sac

        Algo = caps_sac(*(run["caps"][k] for k in CAPS_KEYS))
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
                   type=base_env_id)  # fmt: skip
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
    p.add_argument("--residual", default=None, metavar="BASE",
                   help="train a residual agent: the policy's action corrects the classical "
                   "law BASE (e.g. state-feedback, box-scheduled; not box-oracle), the env "
                   "in BASE's action mode (agents.residual)")  # fmt: skip
    p.add_argument("--residual-scale", type=float, default=None, metavar="S",
                   help="with --residual: the share of the action range, in (0, 1], that the "
                   f"policy may move BASE's action by (default {DEFAULT_RESIDUAL_SCALE})",
                   )  # fmt: skip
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



def _run_meta(args: argparse.Namespace, run: dict[str, Any], out: Path) -> dict[str, Any]:
    """The record kept beside each model a run saves before its end (checkpoints,
    ``best_model.zip``): what ``agents.load_policy`` needs to drive it."""
    ekw = eval_env_kwargs(run["env_kwargs"])
    return {"algo": args.algo, "backend": getattr(args, "backend", "sb3"),
            "env_id": base_env_id(args.env), "seed": args.seed, "run": str(out),
            "normalize": run["normalize_kwargs"], "eval_env_kwargs": ekw,
            "action_mode": ekw.get("action_mode", "gains"),
            residual.RECORD_KEY: run.get("residual")}  # fmt: skip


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
        "command": command_line(),
        "cwd_relative_out": str(out),
        "algo": args.algo,
        "backend": backend,
        "env_id": base_env_id(args.env),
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
        "hyperparams": jsonable(raw),
        "algo_kwargs": jsonable(algo_kwargs),
        "versions": versions(backend),
        "git_commit": git_commit(),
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
        residual.RECORD_KEY: run.get("residual"),
        "caps": run.get("caps"),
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
                    overwrite: bool = False, env_id: str | None = None,
                    is_residual: bool | None = None,
                    setting: str | None = None) -> None:  # fmt: skip
    """Usage error unless ``name`` is ``<algo>[-residual|-told][-<family>]_seed<seed>`` (of
    the run shipped, when ``algo`` and ``seed`` are given; the family that of ``env_id``,
    when given; ``-residual`` exactly when ``is_residual``, a residual agent's run; where
    ``setting`` (``experiments.study.family.setting_of`` of the run's env arguments) is
    given, ``-told-<family>`` for a family's told-mu agent, ``<algo>-<family>`` for its
    hidden-mu one, and ``<algo>`` alone for the curve's told-mu agents) and, without
    ``overwrite``, names no shipped agent."""
    m = _SHIP_NAME.fullmatch(name)
    want = f"{algo or '<algo>'}[-<family>]_seed{'<seed>' if seed is None else seed}"
    if m is None or (algo is not None and (m.group(1), int(m.group(4))) != (algo, seed)):
        here = f" (here {want})" if algo is not None else ""
        usage_error(f"--ship {name!r}: a shipped agent is named <algo>[-residual|-told]"
                    f"[-<family>]_seed<seed> after the run it comes from{here}, the name "
                    "agents.load_policy and fourws evaluate --controllers resolve (<family>: "
                    f"{', '.join(AGENT_FAMILIES)})")  # fmt: skip
    residual_name, told_name, tag = m.group(2) == "-residual", m.group(2) == "-told", m.group(3)
    if told_name and tag in (None, "curve"):
        usage_error(f"--ship {name!r}: the curve's told-mu agents are named "
                    f"{m.group(1)}_seed<seed>; -told names another family's "
                    f"({', '.join(t for t in AGENT_FAMILIES if t != 'curve')})")  # fmt: skip
    if is_residual is not None and residual_name != is_residual:
        usage_error(f"--ship {name!r}: the run " + (
            "trains a residual agent (--residual): name it "
            f"{m.group(1)}-residual-{tag or 'curve'}_seed{m.group(4)}" if is_residual
            else "is not a residual agent's (no --residual): drop '-residual'"))  # fmt: skip
    if env_id is not None:
        fam = tag or "curve"
        if env_id not in AGENT_FAMILIES[fam]:
            fams = [t for t, ids in AGENT_FAMILIES.items() if env_id in ids]
            usage_error(f"--ship {name!r}: the run trained on {env_id}, not on the {fam} "
                        f"family ({' or '.join(AGENT_FAMILIES[fam])}); name it "
                        f"{algo}{m.group(2) or ''}-{fams[0] if fams else '<family>'}"
                        f"_seed{seed}")  # fmt: skip
    if setting is not None and not residual_name:
        told = setting == "told-mu"
        if told != (told_name or tag is None):
            fam = tag or "curve"
            right = (f"{m.group(1)}_seed{m.group(4)}" if fam == "curve"
                     else f"{m.group(1)}-told-{fam}_seed{m.group(4)}") if told else (
                     f"{m.group(1)}-{fam}_seed{m.group(4)}")  # fmt: skip
            usage_error(f"--ship {name!r}: the run was trained with mu "
                        f"{'told' if told else 'hidden (observe_mu=false)'}: name it "
                        f"{right}")  # fmt: skip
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

    check_ship_name(name, record["algo"], record["seed"], overwrite, record["env_id"],
                    bool(record.get(residual.RECORD_KEY)),
                    setting_of(record.get("env_kwargs") or {}))  # fmt: skip
    PRETRAINED_DIR.mkdir(parents=True, exist_ok=True)
    dst = PRETRAINED_DIR / f"{name}.zip"
    meta = {k: record[k] for k in SHIP_KEYS}
    meta["backend"] = record.get("backend", "sb3")  # the model file is SB3's either way
    meta["shipped_with"] = command_line()
    meta["obs_normalization"] = record.get("obs_normalization")
    meta["action_mode"] = record["eval_env_kwargs"].get("action_mode", "gains")
    if record.get(residual.RECORD_KEY):
        meta[residual.RECORD_KEY] = record[residual.RECORD_KEY]
    with tempfile.TemporaryDirectory(prefix=".ship-", dir=PRETRAINED_DIR) as tmp:
        staged = Path(tmp) / f"{name}.zip"
        inference_copy(run_dir / "final_model.zip", staged, record["algo"])
        atomic.write_json(staged.with_suffix(".json"), meta)
        meta["nominal_eval"] = nominal_record(str(staged), tolerance=True)
        meta["nominal_eval_git_commit"] = git_commit()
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
        meta["nominal_eval_git_commit"] = git_commit()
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
    if args.backend == "rllib" and getattr(args, "residual", None) is not None:
        usage_error("--residual trains with SB3 or SBX (--backend sb3 or sbx), not rllib")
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
        check_ship_name(args.ship, rec["algo"], rec["seed"], args.overwrite, rec["env_id"],
                        bool(rec.get(residual.RECORD_KEY)),
                        setting_of(rec.get("env_kwargs") or {}))  # fmt: skip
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
        check_ship_name(args.ship, args.algo, args.seed, args.overwrite,
                        args.env.split(":", 1)[-1], args.residual is not None)  # fmt: skip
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
