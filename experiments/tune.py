"""Hyperparameter sweeps of PPO / SAC with Optuna (``fourws tune``).

::

    fourws tune --algo ppo --trials 20 --timesteps 100000 --out runs/tune_ppo

Each trial trains the algorithm from the hyperparameter file of ``fourws train`` (the
shipped ``experiments/hyperparams/<algo>.yml`` or ``--hyperparams-file``) with the searched
hyperparameters replaced by the trial's sample, for ``--timesteps`` env steps, through the
same code as ``fourws train`` (:func:`experiments.train.build`, the same seeds). Its
objective is the one ``fourws train`` records: the mean return of ``--eval-episodes``
deterministic episodes on the fixed validation scenarios (seeds ``VALIDATION_SEED + i``, the
env's default reward), evaluated ``--n-evaluations`` times during the trial; each
evaluation is reported to the pruner (``median``: Optuna's MedianPruner, ``halving``:
successive halving, ``none``), which stops a trial below the others; the last
evaluation is the trial's value (maximised). ``--backend sbx`` trains SAC trials with SBX
(JAX), as ``fourws train --backend sbx`` does.

The search space (:data:`SPACES`) follows the RL Zoo's samplers (``rl_zoo3.hyperparams_opt``):
the same parameter names and forms (``one_minus_gamma`` log-uniform, ``batch_size_pow`` and
``n_steps_pow`` powers of two, categorical ``clip_range``, ``n_epochs`` and ``net_arch``),
with ranges sized for this task's vector env (16 PPO cars, 8 SAC cars). PPO: learning_rate,
n_steps, batch_size (at most one rollout), n_epochs, gamma, gae_lambda, clip_range,
ent_coef, the width of the policy and value nets; SAC: learning_rate, batch_size, tau,
gamma, train_freq, gradient_steps, the net width. A learning-rate schedule of the file
(``lin_<x>``) keeps its form with the sampled initial value; ``--hyperparams KEY=VALUE``
fixes a value and takes it out of the search.

The study lives in ``--storage`` (default: SQLite ``<out>/study.db``) under
``--study-name`` (default ``<algo>-<env id>``): running the command again resumes it and
adds ``--trials`` trials; a resumed study must have the same settings (algorithm, env,
budget, evaluations, seed, fixed hyperparameters), else the command refuses. Each call
writes ``<out>/best_hyperparams.yml``: the file's hyperparameters with the best trial's
values, in the RL Zoo's format (``fourws train --hyperparams-file`` reads it, and so does
``python -m rl_zoo3.train -conf``; ``n_timesteps`` stays the file's), and
``<out>/trials.csv`` (every trial: number, state, value, evaluations, parameters).

Ctrl-C (or SIGTERM) stops the sweep at once: the running trial is stored as FAIL, the
files are written for the trials so far, and the command ends in one line with status 130
(143). Each trial records the process that runs it (user attribute ``owner``: host, pid
and the process's start time); a trial left RUNNING by a process that is gone (killed)
is marked FAIL when the study is next resumed, with a line saying so.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import os
import socket
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from experiments import atomic
from experiments import runs as R
from experiments import train as T
from experiments.checks import int_at_least, output_dir, positive_int, usage_error


@dataclass(frozen=True)
class Dim:
    """One searched parameter: its Optuna name, distribution and the hyperparameter it sets.

    ``kind``: ``"int"`` (``low`` .. ``high``), ``"log"`` (log-uniform float), ``"cat"``
    (one of ``choices``)."""

    name: str
    kind: str
    sets: str
    low: float = 0.0
    high: float = 0.0
    choices: tuple = ()

    def suggest(self, trial):
        if self.kind == "int":
            return trial.suggest_int(self.name, int(self.low), int(self.high))
        if self.kind == "log":
            return trial.suggest_float(self.name, self.low, self.high, log=True)
        return trial.suggest_categorical(self.name, list(self.choices))


#: Net widths of the RL Zoo's samplers: PPO's separate policy and value nets, SAC's nets.
PPO_NETS = {"tiny": [64], "small": [64, 64], "medium": [256, 256]}
SAC_NETS = {"small": [64, 64], "medium": [256, 256], "big": [400, 300]}
#: The search space per algorithm (RL Zoo's names and forms; see the module docstring).
SPACES: dict[str, tuple[Dim, ...]] = {
    "ppo": (
        Dim("batch_size_pow", "int", "batch_size", 5, 10),  # 32 .. 1024
        Dim("n_steps_pow", "int", "n_steps", 5, 10),  # 32 .. 1024 per car
        Dim("one_minus_gamma", "log", "gamma", 1e-4, 0.03),
        Dim("one_minus_gae_lambda", "log", "gae_lambda", 1e-4, 0.1),
        Dim("learning_rate", "log", "learning_rate", 1e-5, 2e-3),
        Dim("ent_coef", "log", "ent_coef", 1e-8, 0.1),
        Dim("clip_range", "cat", "clip_range", choices=(0.1, 0.2, 0.3, 0.4)),
        Dim("n_epochs", "cat", "n_epochs", choices=(1, 5, 10, 20)),
        Dim("net_arch", "cat", "policy_kwargs", choices=tuple(PPO_NETS)),
    ),
    "sac": (
        Dim("one_minus_gamma", "log", "gamma", 1e-4, 0.03),
        Dim("batch_size_pow", "int", "batch_size", 5, 11),  # 32 .. 2048
        Dim("learning_rate", "log", "learning_rate", 1e-5, 2e-3),
        Dim("train_freq", "int", "train_freq", 1, 10),
        Dim("gradient_steps", "int", "gradient_steps", 1, 10),
        Dim("tau", "log", "tau", 1e-3, 0.08),
        Dim("net_arch", "cat", "policy_kwargs", choices=tuple(SAC_NETS)),
    ),
}
PRUNERS = ("median", "halving", "none")
#: The training backends a trial can use (those of ``fourws train`` that run in-process).
TUNE_BACKENDS = ("sb3", "sbx")
SAMPLERS = ("tpe", "random")


# --- hyperparameters of a trial ---------------------------------------------------------------
def _like(base: Any, value: float) -> Any:
    """``value`` in the form of ``base``: a linear schedule ``lin_<x>`` stays one."""
    if isinstance(base, str) and base.startswith("lin_"):
        return f"lin_{value!r}"
    return value


def _literal(v: Any) -> str:
    """Python text of a policy_kwargs value, as the Zoo's files write it (``dict(...)``)."""
    if isinstance(v, dict):
        return "dict(" + ", ".join(f"{k}={_literal(x)}" for k, x in v.items()) + ")"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_literal(x) for x in v) + "]"
    if isinstance(v, bool | int | float | str) or v is None:
        return repr(v)
    if isinstance(v, type) and v.__module__.startswith("torch.nn"):
        return f"nn.{v.__name__}"
    raise ValueError(f"policy_kwargs: cannot write {v!r} back as text")


def _with_net(policy_kwargs: Any, algo: str, name: str) -> Any:
    """``policy_kwargs`` (text or mapping) with the net width ``name``; text stays text."""
    text = isinstance(policy_kwargs, str)
    kw = dict(R.eval_string(policy_kwargs) if text else policy_kwargs or {})
    if algo == "ppo":
        kw["net_arch"] = {"pi": list(PPO_NETS[name]), "vf": list(PPO_NETS[name])}
    else:
        kw["net_arch"] = list(SAC_NETS[name])
    return _literal(kw) if text else kw


def space(algo: str, fixed: set[str]) -> tuple[Dim, ...]:
    """The searched dimensions of ``algo`` less those setting a key in ``fixed``."""
    return tuple(d for d in SPACES[algo] if d.sets not in fixed)


def sampled_hyperparams(algo: str, params: dict[str, Any], base: dict[str, Any]) -> dict[str, Any]:
    """The hyperparameters (raw values, as in the file) set by the Optuna ``params`` of
    one trial over ``base``: powers of two, ``1 - one_minus_*``, the net width in
    ``policy_kwargs``, PPO's batch at most one rollout (``n_steps x n_envs``)."""
    out: dict[str, Any] = {}
    for name, v in params.items():
        if name == "batch_size_pow":
            out["batch_size"] = 2**v
        elif name == "n_steps_pow":
            out["n_steps"] = 2**v
        elif name.startswith("one_minus_"):
            out[name.removeprefix("one_minus_")] = 1.0 - v
        elif name == "net_arch":
            out["policy_kwargs"] = _with_net(base.get("policy_kwargs"), algo, v)
        elif name == "learning_rate":
            out[name] = _like(base.get(name), v)
        else:
            out[name] = v
    if algo == "ppo" and "batch_size" in out:
        n_steps = int(float(out.get("n_steps", base.get("n_steps", 2048))))
        rollout = n_steps * int(float(base.get("n_envs", 1)))
        out["batch_size"] = min(out["batch_size"], rollout)
    return out


# --- the study ---------------------------------------------------------------------------------
def _optuna():
    try:
        import optuna
    except ImportError:
        usage_error("fourws tune needs Optuna: pip install 'fourws-gym[tune]'")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def _pruner(optuna, name: str, n_startup: int, n_evaluations: int):
    if name == "median":  # the RL Zoo's settings
        return optuna.pruners.MedianPruner(n_startup_trials=n_startup,
                                           n_warmup_steps=n_evaluations // 3)  # fmt: skip
    if name == "halving":
        return optuna.pruners.SuccessiveHalvingPruner(min_resource=1, reduction_factor=4)
    return optuna.pruners.NopPruner()


def _sampler(optuna, name: str, seed: int, n_startup: int):
    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    return optuna.samplers.TPESampler(n_startup_trials=n_startup, seed=seed, multivariate=True)


def _report_callback(trial):
    """An SB3 callback run after each validation: reports the mean return to the trial
    (step = the evaluation's index, 1, 2, ...) and stops the training if the pruner says so."""
    from stable_baselines3.common.callbacks import BaseCallback

    class ReportToTrial(BaseCallback):
        def __init__(self):
            super().__init__()
            self.index = 0
            self.pruned = False

        def _on_step(self) -> bool:
            self.index += 1
            trial.report(float(self.parent.last_mean_reward), self.index)
            self.pruned = trial.should_prune()
            return not self.pruned

    return ReportToTrial()


def objective(optuna, args: argparse.Namespace, base: dict[str, Any], dims: tuple[Dim, ...]):
    """The study's objective: one trial trains and returns its last validation return."""

    def run_trial(trial) -> float:
        trial.set_user_attr("owner", owner())
        params = {d.name: d.suggest(trial) for d in dims}
        hp = {**base, **sampled_hyperparams(args.algo, params, base)}
        hp["n_timesteps"] = args.timesteps
        trial.set_user_attr("hyperparams", R.jsonable(hp))
        algo_kwargs, run = T.prepare(args, hp)
        try:
            model, env, eval_env = T.build(args.algo, args.env, args.seed, algo_kwargs, run,
                                           min(args.eval_episodes, 10),
                                           backend=args.backend)  # fmt: skip
        except ValueError as e:
            trial.set_user_attr("error", str(e))
            raise optuna.TrialPruned(str(e)) from None
        report = _report_callback(trial)
        freq = max(run["n_envs"], args.timesteps // args.n_evaluations)
        cb = T.validation_callback(eval_env, args.eval_episodes, freq, run["n_envs"],
                                   after_eval=report)  # fmt: skip
        try:
            model.learn(args.timesteps, callback=cb)
        except (AssertionError, ValueError) as e:  # e.g. a NaN in the networks (as the Zoo)
            trial.set_user_attr("error", str(e))
            raise optuna.TrialPruned(f"training failed: {e}") from None
        finally:
            env.close()
            eval_env.close()
        trial.set_user_attr("n_timesteps_trained", int(model.num_timesteps))
        if report.pruned:
            raise optuna.TrialPruned(f"pruned after evaluation {report.index}")
        value = float(cb.last_mean_reward)
        if report.index == 0 or not math.isfinite(value):
            trial.set_user_attr("error", "no finite validation return")
            raise optuna.TrialPruned("no finite validation return")
        return value

    return run_trial


def _start_time(pid: int) -> int | None:
    """The start time of the running process ``pid`` (clock ticks since boot, /proc); None
    where it has ended (a zombie included) or cannot be read."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return None if fields[0] in "ZX" else int(fields[19])
    except (OSError, IndexError, ValueError):
        return None


def owner() -> dict[str, Any]:
    """This process, as a trial records the process that runs it."""
    return {"host": socket.gethostname(), "pid": os.getpid(), "started": _start_time(os.getpid())}


def _gone(rec: Any) -> bool:
    """Whether the process of an ``owner`` record has ended (False where that cannot be
    known: another host). A RUNNING trial without a record was never started by a
    trial function of this module (its process was killed between the two): gone."""
    if not isinstance(rec, dict) or not isinstance(rec.get("pid"), int):
        return True
    if rec.get("host") != socket.gethostname():
        return False
    if os.path.isdir("/proc"):  # the same pid and start time: the same process
        started = _start_time(rec["pid"])
        return started is None or started != rec.get("started")
    try:
        os.kill(rec["pid"], 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        pass
    return False


def fail_stale_trials(optuna, study) -> list[int]:
    """Mark FAIL the RUNNING trials whose process has ended (:func:`_gone`); their
    numbers."""
    stale = [t.number for t in study.get_trials(deepcopy=False,
                                                 states=(optuna.trial.TrialState.RUNNING,))
             if _gone(t.user_attrs.get("owner"))]  # fmt: skip
    for number in stale:
        study.tell(number, state=optuna.trial.TrialState.FAIL, skip_if_finished=True)
    return stale


class _NoInterruptTraceback(logging.Filter):
    """Drops Optuna's warning (with a traceback) about a trial that failed by a
    KeyboardInterrupt: the command says it in one line."""

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        return not isinstance(exc, KeyboardInterrupt)


#: Settings a resumed study must share with the call that resumes it.
STUDY_KEYS = ("algo", "backend", "env", "timesteps", "n_evaluations", "eval_episodes", "seed")
#: The value of a setting in a study stored before the setting existed.
STUDY_DEFAULTS = {"backend": "sb3"}


def _study_settings(args: argparse.Namespace, base: dict[str, Any]) -> dict[str, Any]:
    return {**{k: getattr(args, k) for k in STUDY_KEYS}, "base": R.jsonable(base)}


def _check_resumed(study, settings: dict[str, Any]) -> None:
    """Store ``settings`` in a new study; usage error if a stored study has other ones."""
    old = study.user_attrs.get("settings")
    if old is None:
        study.set_user_attr("settings", settings)
        return
    for k, v in settings.items():
        if old.get(k, STUDY_DEFAULTS.get(k)) == v:
            continue
        if k == "base":
            keys = sorted(x for x in {*v, *old[k]} if v.get(x) != old[k].get(x))
            what = "hyperparameters (" + ", ".join(
                f"{x}: {old[k].get(x)!r}, now {v.get(x)!r}" for x in keys) + ")"  # fmt: skip
        else:
            what = f"--{k.replace('_', '-')} ({old.get(k)!r}, now {v!r})"
        usage_error(f"--study-name {study.study_name!r}: the stored study was run with other "
                    f"{what}; resume it with the same settings or choose another "
                    "--study-name")  # fmt: skip


def best_file_text(study, args: argparse.Namespace, base: dict[str, Any]) -> str:
    """The RL-Zoo file of the best trial: ``base`` with the trial's values."""
    best = study.best_trial
    hp = {**base, **{k: v for k, v in best.user_attrs["hyperparams"].items()
                     if k != "n_timesteps"}}  # fmt: skip
    done = [t for t in study.trials if t.state.name == "COMPLETE"]
    header = (f"Best trial of the Optuna study {study.study_name!r} ({args.storage}): trial "
              f"{best.number} of {len(study.trials)} ({len(done)} complete), validation mean "
              f"return {best.value:.4f} after {args.timesteps} steps ({args.algo}, "
              f"seed {args.seed}).\nWritten by `fourws tune`; train with it: fourws train "
              f"--algo {args.algo} --hyperparams-file <this file>")  # fmt: skip
    return T.zoo_file_text(args.env, hp, header)


def write_trials_csv(path: Path, study) -> None:
    import io

    names = list(dict.fromkeys(k for t in study.trials for k in t.params))
    f = io.StringIO(newline="")
    w = csv.writer(f)
    w.writerow(["number", "state", "value", "n_evaluations", "last_evaluation", *names])
    for t in study.trials:
        inter = t.intermediate_values
        last = inter[max(inter)] if inter else ""
        w.writerow([t.number, t.state.name, "" if t.value is None else t.value, len(inter),
                    last, *[t.params.get(k, "") for k in names]])  # fmt: skip
    atomic.write_text(path, f.getvalue())


# --- command line ------------------------------------------------------------------------------
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--algo", choices=T.ALGOS, required=True)
    p.add_argument("--backend", choices=TUNE_BACKENDS, default="sb3",
                   help="sb3, or sbx (SAC on JAX, the optional extra fourws-gym[sbx]), as in "
                   "fourws train")  # fmt: skip
    p.add_argument("--env", default="FourWS-CurveRandom-v0", choices=T.ENV_IDS,
                   help=f"one of {', '.join(T.ENV_IDS)} (also as fourws_gym:<id>)",
                   metavar="ENV_ID", type=R.base_env_id)  # fmt: skip
    p.add_argument(
        "--trials",
        type=positive_int,
        required=True,
        help="trials to run in this call (> 0), added to those of a resumed study",
    )
    p.add_argument(
        "--timesteps",
        type=positive_int,
        default=100_000,
        help="env steps per trial (> 0; whole rollouts, as in fourws train)",
    )
    p.add_argument(
        "--n-evaluations",
        type=positive_int,
        default=5,
        help="validations per trial, each reported to the pruner",
    )
    p.add_argument(
        "--eval-episodes", type=positive_int, default=10, help="validation episodes per evaluation"
    )
    p.add_argument("--pruner", choices=PRUNERS, default="median")
    p.add_argument("--sampler", choices=SAMPLERS, default="tpe")
    p.add_argument(
        "--n-startup-trials",
        type=positive_int,
        default=5,
        help="trials sampled at random before TPE and before the median pruner acts",
    )
    p.add_argument("--seed", type=int_at_least(0, T.TRAIN_SEED_STRIDE), default=0,
                   help="training seed of every trial; the sampler's seed is seed + the "
                   "number of trials already in the study")  # fmt: skip
    p.add_argument("--out", default=None, help="output folder (default runs/tune_<algo>)")
    p.add_argument(
        "--storage", default=None, help="Optuna storage URL (default sqlite:///<out>/study.db)"
    )
    p.add_argument("--study-name", default=None, help="default <algo>-<env id>")
    p.add_argument("--hyperparams-file", default=None, help="default hyperparams/<algo>.yml")
    p.add_argument(
        "--hyperparams",
        nargs="*",
        metavar="KEY=VALUE",
        help="fix hyperparameters (values as YAML): a fixed key is not searched",
    )
    p.add_argument(
        "--env-kwargs",
        nargs="*",
        metavar="KEY=VALUE",
        help="override env_kwargs of the training env (values as YAML)",
    )
    p.add_argument("--n-envs", type=positive_int, default=None, help="override n_envs")


def run(args: argparse.Namespace) -> int:
    import torch

    torch.set_num_threads(1)
    optuna = _optuna()
    base = T.resolve_hyperparams(args)
    R.algo_class(args.algo, args.backend)  # usage error: SBX for PPO, or SBX not installed
    T.prepare(args, base)  # the file's values and the env arguments are valid
    if args.env_kwargs:  # into the trials' (and the best file's) env_kwargs
        base["env_kwargs"] = {**(base.get("env_kwargs") or {}),
                              **R.parse_pairs(args.env_kwargs, "--env-kwargs")}  # fmt: skip
        args.env_kwargs = None
    fixed = set(R.parse_pairs(args.hyperparams, "--hyperparams"))
    dims = space(args.algo, fixed)
    if not dims:
        usage_error("--hyperparams fixes every searched hyperparameter; nothing to search")
    out = output_dir(args.out or f"runs/tune_{args.algo}")
    args.storage = args.storage or f"sqlite:///{(out / 'study.db').resolve()}"
    if "://" not in args.storage:
        usage_error(f"--storage {args.storage!r}: expected a database URL such as "
                    "sqlite:///path/study.db")  # fmt: skip
    args.study_name = args.study_name or f"{args.algo}-{args.env}"
    try:
        storage = optuna.storages.RDBStorage(args.storage)
    except Exception as e:  # noqa: BLE001 - SQLAlchemy's many errors: one line for the user
        first = (str(e).strip().splitlines() or [""])[0]  # (SQLAlchemy adds lines of help)
        usage_error(f"--storage {args.storage}: cannot open it ({type(e).__name__}: {first})")
    probe = optuna.create_study(storage=storage, study_name=args.study_name,
                                direction="maximize", load_if_exists=True)  # fmt: skip
    _check_resumed(probe, _study_settings(args, base))
    stale = fail_stale_trials(optuna, probe)
    if stale:
        print(f"{args.study_name}: trial(s) {', '.join(map(str, stale))} were left RUNNING by "
              "a process that has ended (killed); marked FAIL")  # fmt: skip
    n_before = len(probe.trials)
    study = optuna.load_study(
        study_name=args.study_name,
        storage=storage,
        sampler=_sampler(optuna, args.sampler, args.seed + n_before, args.n_startup_trials),
        pruner=_pruner(optuna, args.pruner, args.n_startup_trials, args.n_evaluations),
    )
    print(f"{args.study_name}: {n_before} trial(s) stored in {args.storage}; running "
          f"{args.trials} more of {args.timesteps} steps, searching "
          f"{', '.join(d.name for d in dims)}")  # fmt: skip

    def log(study, t):
        value = "" if t.value is None else f" validation return {t.value:.3f}"
        steps = len(t.intermediate_values)
        print(f"  trial {t.number}: {t.state.name.lower()}{value} ({steps} evaluation(s)) "
              + json.dumps(t.params), flush=True)  # fmt: skip

    quiet = _NoInterruptTraceback()
    logging.getLogger("optuna.study._optimize").addFilter(quiet)
    try:
        study.optimize(objective(optuna, args, base, dims), n_trials=args.trials,
                       callbacks=[log], gc_after_trial=True)  # fmt: skip
    except KeyboardInterrupt as e:
        mine = owner()
        running = [t.number for t in study.get_trials(deepcopy=False)
                   if t.state.name == "RUNNING" and t.user_attrs.get("owner") == mine]
        for number in running:  # (Optuna stores a trial that it interrupts as FAIL itself)
            study.tell(number, state=optuna.trial.TrialState.FAIL, skip_if_finished=True)
        write_trials_csv(out / "trials.csv", study)
        raise type(e)(f"the running trial is stored as FAIL; {out / 'trials.csv'} written; "
                      "the same command resumes the study") from None  # fmt: skip
    finally:
        logging.getLogger("optuna.study._optimize").removeFilter(quiet)
    write_trials_csv(out / "trials.csv", study)
    if not any(t.state.name == "COMPLETE" for t in study.trials):
        print(f"no trial completed (all pruned or failed); wrote {out / 'trials.csv'}")
        return 1
    best_path = out / "best_hyperparams.yml"
    atomic.write_text(best_path, best_file_text(study, args, base))
    b = study.best_trial
    print(f"best: trial {b.number}, validation return {b.value:.3f}; wrote {best_path} and "
          f"{out / 'trials.csv'}")  # fmt: skip
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.tune",
                                description=__doc__.split("\n")[0])  # fmt: skip
    add_arguments(p)
    from experiments.checks import guarded

    return guarded(run, p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
