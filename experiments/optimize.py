"""Box's Complex method on the curve: the paper's optimisation (§3) and the baselines.

- ``paper``: the four gains (k1f, k2f, k1r, k2r) of eqs 43-44, as in the paper, with the
  paper's open-loop driver (``driver="kinematic"``): minimise the sideslip angle (RMS beta
  over the run) subject to F_yx >= 0 and |e_y| <= 1.5 m (kept 5 cm inside:
  ``BAND_MARGIN``), in the very simulation the env runs.
- ``rear-fyx``: the paper's constraints (F_yx >= 0, strict then mean, and the band) on
  constant rear gains (k1r, k2r) alone in the agents' action range, with the env's default
  (tracking) driver; the report gives the least violating point when none meets them.
- ``rear``: the ``box`` baseline, constant (k1r, k2r) for the env's default driver, and
  ``scheduled``: the ``box-scheduled`` baseline, both tuned on the task's cost J with
  band-keeping as the constraint (:mod:`agents.tuning`); ``--write-baseline`` writes them
  to ``agents/pretrained/box_gains.json`` / ``box_scheduled.json``.

Two readings of "F_yx non-negative" (MODEL.md §8): ``strict`` (F_yx >= 0 at every
instant, g = min_t F_yx) and ``mean`` (the time average of F_yx >= 0, i.e. the tyres'
lateral forces add no net drag over the run). The strict reading is tried first; the
report states whether it is feasible, and which constraints are active at the optimum.

Run: ``fourws optimize --out results/optimize`` (``--help`` for options).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import numpy as np

import fourws_gym  # noqa: F401
from agents.box import minimize
from agents.registry import BASELINES
from agents.tuning import (
    BAND_MARGIN,
    GAIN_BOUNDS,
    RunMetrics,
    TuningRollout,
    tune_constant,
)
from experiments import atomic, parallel
from experiments.checks import nonnegative_int, output_dir, positive_int, usage_error

__all__ = ["BAND_MARGIN", "TuningRollout", "RunMetrics", "optimize", "paper_optimisation"]

#: Search ranges of the gains (n = 16: k1f = 1/n reproduces the kinematic steer).
PAPER_BOUNDS = {
    "k1f": (0.02, 0.12),
    "k2f": (-0.05, 0.05),
    "k1r": (-0.15, 0.15),
    "k2r": (-0.1, 0.1),
}
PHASE1_STARTS = 4
#: The paper's problem runs the paper's open-loop driver (eq 45 with zero slip, MODEL.md §7).
PAPER_DRIVER = {"driver": "kinematic"}


def _constraints(m: RunMetrics, reading: str):
    """g >= 0 means feasible: [F_yx reading, least (band - margin) - |e_y| along the path
    (``RunMetrics.room``, the rollout's margin rule over every step),
    share of the path driven - 1]."""
    g_f = {"strict": m.min_F_yx, "mean": m.mean_F_yx, "none": 1.0}[reading]
    return np.array([g_f, m.room, 0.0 if m.completed else m.progress - 1.0])


class _Feasible(Exception):
    def __init__(self, x):
        self.x = x


def _violation(g):
    """Scalar constraint violation of :func:`_constraints` (0 = feasible): the share of the
    path not driven dominates, then metres beyond the band, then newtons of negative F_yx."""
    return 10.0 * max(0.0, -g[2]) + max(0.0, -g[1]) + max(0.0, -g[0]) / 50.0


def optimize(reading="strict", seed=0, maxfev=4000, progress=None, gains=None, problem="paper",
             **env_kwargs):  # fmt: skip
    """The paper's problem by Box-Complex tuning; returns a JSON-able dict with the gains
    and their metrics. ``env_kwargs`` default to the paper's driver (:data:`PAPER_DRIVER`);
    ``gains`` maps the tuned gains to their search ranges (default :data:`PAPER_BOUNDS`; a
    gain left out keeps the env's value). An infeasible result reports the least violating
    point found.

    Box's method needs a feasible first vertex, and the feasible set here is a thin sliver
    (an open-loop driver stays in a 3 m band only for nearly exact gains), which random
    draws almost never hit. Phase 1 therefore minimises the constraint violation with the
    same Box optimiser and stops at the first feasible point; phase 2 is Box's method
    from there. Both phases count toward ``nfev``.
    """
    env_kwargs = {**PAPER_DRIVER, **env_kwargs}
    bounds = dict(PAPER_BOUNDS if gains is None else gains)
    names = list(bounds)
    roll = TuningRollout(k1r_bounds=bounds["k1r"], k2r_bounds=bounds["k2r"], margin=BAND_MARGIN,
                        **env_kwargs)  # fmt: skip
    box = [bounds[n] for n in names]

    def evaluate(x):
        m = roll.run(**dict(zip(names, x, strict=True)))
        if progress is not None:
            progress()
        return m, _constraints(m, reading)

    least_seen = {"violation": math.inf}

    def phase1(x):
        m, g = evaluate(x)
        v = _violation(g)
        if v < least_seen["violation"]:
            least_seen.update(violation=v, x=list(map(float, x)), metrics=m)
        if v <= 0.0:
            raise _Feasible(np.array(x, dtype=float))
        return v

    def fun(x):
        m, g = evaluate(x)
        return m.rms_beta, g

    t0 = time.perf_counter()
    x0, least = None, math.inf
    for attempt in range(PHASE1_STARTS):  # multi-start: the violation has local minima
        try:
            r1 = minimize(phase1, box, seed=seed + 1000 * attempt, maxfev=maxfev // 4, tol=0.0)
            least = min(least, float(r1.fun))
        except _Feasible as found:
            x0 = found.x
            break
    nfev1 = roll.n_evals
    if x0 is None:
        wall = time.perf_counter() - t0
        return {
            "problem": problem, "reading": reading, "seed": seed, "success": False,
            "message": f"infeasible: phase 1 found no point meeting the constraints in "
                       f"{nfev1} runs from {PHASE1_STARTS} starts (least violation {least:.4g})",
            "nfev": nfev1, "wall_time_s": wall, "bounds": {n: list(bounds[n]) for n in names},
            "env_kwargs": dict(env_kwargs),
            "least_violating": {"gains": dict(zip(names, least_seen["x"], strict=True)),
                                "metrics": least_seen["metrics"].as_dict()},
        }  # fmt: skip
    res = minimize(fun, box, x0=x0, combined=True, seed=seed, maxfev=maxfev)
    wall = time.perf_counter() - t0
    out = {
        "problem": problem,
        "reading": reading,
        "seed": seed,
        "success": bool(res.success),
        "message": str(res.message),
        "nfev": nfev1 + int(res.nfev),
        "nfev_phase1": nfev1,
        "wall_time_s": wall,
        "bounds": {n: list(bounds[n]) for n in names},
        "env_kwargs": dict(env_kwargs),
    }
    if res.success:
        gains = dict(zip(names, (float(v) for v in res.x), strict=True))
        m = roll.run(**gains)
        g = _constraints(m, reading)
        out["gains"] = gains
        out["metrics"] = m.as_dict()
        # active: within 5 N of F_yx = 0, within 2 cm of the band edge
        out["active_constraints"] = [
            name
            for name, gi, tol in (("F_yx", g[0], 5.0), ("band", g[1], 0.02))
            if gi <= tol and not (name == "F_yx" and reading == "none")
        ]
        out["bound_active"] = [
            n for n in names
            if min(abs(gains[n] - bounds[n][0]), abs(gains[n] - bounds[n][1]))
            < 1e-3 * (bounds[n][1] - bounds[n][0])
        ]  # fmt: skip
    return out


def paper_optimisation(seed=0, progress=None, **kwargs):
    """The paper's 4-gain problem, strict reading first, then the mean reading (``kwargs``:
    of :func:`optimize`)."""
    strict = optimize("strict", seed=seed, progress=progress, **kwargs)
    if strict["success"]:
        return strict, None
    return strict, optimize("mean", seed=seed, progress=progress, **kwargs)


#: The registry's laws tuned on their family's training scenarios (``--problem baseline``).
TUNED_BASELINES = tuple(n for n, b in BASELINES.items() if b.tuned_on == "training")

#: ``rear-fyx``: the paper's constraints on constant rear gains with the default driver, in
#: the agents' action range (:data:`agents.tuning.GAIN_BOUNDS`).
REAR_FYX = {"gains": GAIN_BOUNDS, "problem": "rear-fyx", "driver": "tracking"}


# --- CLI ------------------------------------------------------------------------------------
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="results/optimize", help="output directory")  # fmt: skip
    p.add_argument("--seed", type=nonnegative_int, default=0,
                   help="seed of the Box optimiser (>= 0)")  # fmt: skip
    p.add_argument("--problem", choices=["all", "paper", "rear-fyx", "rear", "scheduled",
                   "oracle", "baseline", *LIMIT_PROBLEMS], default="all",
                   help="paper: the paper's 4 gains (open-loop driver); rear-fyx: the paper's "
                   "constraints on constant rear gains alone (default driver); rear: constant "
                   "rear gains (box); scheduled: rear gains scheduled on U and mu "
                   "(box-scheduled); oracle: constant gains re-tuned on each held-out test "
                   "scenario (box-oracle); obstacle, scheduled-obstacle, feedback-obstacle: "
                   "constant or U-scheduled rear gains or the state-feedback law for the "
                   "highest pass speed on the ISO 3888-2 obstacle avoidance (box-obstacle, "
                   "box-scheduled-obstacle, state-feedback-obstacle); baseline: the "
                   "law of --controller on its family's training scenarios (not part of "
                   "'all')")  # fmt: skip
    p.add_argument("--controller", choices=TUNED_BASELINES, default=None,
                   help="--problem baseline: the law to tune (agents.registry)")  # fmt: skip
    p.add_argument("--hidden-mu", action="store_true",
                   help="--problem baseline, a scheduled law: its hidden-mu setting's "
                   "coefficients (scheduled on U alone)")  # fmt: skip
    p.add_argument(
        "--write-baseline",
        action="store_true",
        help="also write the tuned rear laws to agents/pretrained/ (the shipped baselines)",
    )
    p.add_argument("--workers", type=positive_int, default=None,
                   help="worker processes of the oracle's per-scenario tunings (default: the "
                   "CPU count; the results equal the serial ones)")  # fmt: skip


#: The laws tuned for the pass speed (:mod:`agents.limit`): problem -> controller name.
LIMIT_PROBLEMS = {"obstacle": "box-obstacle", "scheduled-obstacle": "box-scheduled-obstacle",
                  "feedback-obstacle": "state-feedback-obstacle"}
OBSTACLE_OBJECTIVE = ("the pass speed on FourWS-ObstacleAvoidance-v0 relative to 2ws: the "
                      "least over the tuning mu plus a quarter of the mean; then J at those "
                      "speeds, the pass speeds held (agents.limit)")  # fmt: skip


def _limit(problem: str, name: str, args, command: str) -> dict:
    """One limit-tuned law (:mod:`agents.limit`), written to agents/pretrained/ with
    ``--write-baseline``."""
    from agents import limit

    t0 = time.perf_counter()
    r = limit.TUNINGS[name](seed=args.seed, log=print)
    r["wall_time_s"] = time.perf_counter() - t0
    speeds = ", ".join(f"mu {mu} {v:.2f} km/h (2ws {r['ref_2ws_kmh'][mu]:.2f})"
                       for mu, v in r["pass_kmh"].items())  # fmt: skip
    print(f"{problem:<18} nfev={r['nfev']} wall={r['wall_time_s']:.1f}s: {speeds}, "
          f"J {r['J']:.4f}, {r['runs']} runs")  # fmt: skip
    if args.write_baseline:
        law = {k: r[k] for k in ("rear", "coef", "gains") if k in r}
        data = {**law, "objective": OBSTACLE_OBJECTIVE,
                "tuning_mus": list(limit.TUNING_MUS), "grid_kmh": list(limit.TUNING_GRID_KMH),
                "tol_kmh": limit.TUNING_TOL_KMH, "pass_kmh": r["pass_kmh"],
                "ref_2ws_kmh": r["ref_2ws_kmh"], "J": r["J"], "nfev": r["nfev"],
                "seed": args.seed, "command": command}  # fmt: skip
        path = _pretrained(limit.FILES[name])
        atomic.write_text(path, json.dumps(data, indent=2) + "\n")
        print(f"wrote {path}")
    return r
def tune_baseline(name: str, hidden_mu: bool = False, seed: int = 0) -> tuple[dict, dict]:
    """Tune the registry's law ``name`` (a name of :data:`TUNED_BASELINES`) on its family's
    training scenarios (``agents.tuning.training_scenarios`` of the family's env, less those
    that no constant gains drive in the band: ``agents.tuning.in_band_scenarios``, recorded
    as ``excluded_scenarios``) by Box's Complex method, the budget
    :data:`agents.tuning.MAXFEV_PER_PARAM` per parameter: constant gains
    (:func:`agents.tuning.tune_shared`), the scheduled law in U and mu or, with
    ``hidden_mu``, in U alone (:func:`agents.tuning.tune_scheduled`), or the state-feedback
    law (:func:`agents.state_feedback.tune_state_feedback`). Returns the tuning's result
    and the JSON of its shipped file (empty when it failed)."""
    from agents.registry import baseline
    from agents.state_feedback import tune_state_feedback
    from agents.tuning import (
        SCHEDULE_TERMS,
        SCHEDULE_TERMS_U,
        in_band_scenarios,
        training_scenarios,
        tune_scheduled,
        tune_shared,
    )
    from experiments.study.family import FAMILIES

    b = baseline(name)
    if b.name not in TUNED_BASELINES:
        raise ValueError(f"{name}: not tuned on training scenarios; tunable: "
                         f"{', '.join(TUNED_BASELINES)}")  # fmt: skip
    if hidden_mu and b.kind != "scheduled":
        raise ValueError(f"--hidden-mu: {name}'s law does not read mu (one law serves both "
                         "settings); only a scheduled law has a hidden-mu setting")  # fmt: skip
    env_id = FAMILIES[b.family].nominal_env
    roll = TuningRollout(env_id=env_id, randomize=True)
    scenarios, excluded = in_band_scenarios(training_scenarios(env_id=env_id), seed, roll)
    if b.kind == "constant":
        r = tune_shared(scenarios, seed, rollout=roll)
        law = {"rear": r.get("gains")}
    elif b.kind == "scheduled":
        terms = SCHEDULE_TERMS_U if hidden_mu else SCHEDULE_TERMS
        r = tune_scheduled(scenarios, seed, terms=terms, rollout=roll)
        law = {"coef": r.get("coef"), "terms": r["terms"]}
    else:
        r = tune_state_feedback(scenarios, seed, env_id=env_id)
        law = {"gains": r.get("gains")}
    if not r["success"]:
        return r, {}
    command = (f"fourws optimize --problem baseline --controller {b.name}"
               f"{' --hidden-mu' if hidden_mu else ''} --seed {seed} --write-baseline")  # fmt: skip
    data = {**law, "family": b.family, "setting": "hidden-mu" if hidden_mu else "told-mu",
            "env_id": env_id, "objective": "mean J over the training scenarios",
            "cost": r["cost"], "nfev": r["nfev"], "seed": seed,
            "training_scenarios": scenarios, "command": command}  # fmt: skip
    if excluded:  # (the family's draws that no constant gains drive in the band)
        data["excluded_scenarios"] = excluded
    return r, data


def _pretrained(name: str) -> Path:
    from importlib import resources

    return Path(str(resources.files("agents").joinpath(f"pretrained/{name}")))


def run(args) -> int:
    from tqdm import tqdm

    from agents.registry import baseline
    from agents.tuning import tune_scheduled

    if args.problem != "baseline" and (args.controller is not None or args.hidden_mu):
        usage_error("--controller and --hidden-mu go with --problem baseline")
    if args.problem == "baseline" and args.controller is None:
        usage_error(f"--problem baseline needs --controller (one of "
                    f"{', '.join(TUNED_BASELINES)})")  # fmt: skip
    if args.hidden_mu and baseline(args.controller).kind != "scheduled":
        usage_error(f"--hidden-mu: {args.controller}'s law does not read mu (one law serves "
                    "both settings); only a scheduled law has a hidden-mu setting")  # fmt: skip
    out = output_dir(args.out)
    report = {}
    for problem, kwargs in (("paper", {}), ("rear-fyx", REAR_FYX)):
        if args.problem not in ("all", problem):
            continue
        with tqdm(desc="Box evaluations", unit="run", disable=None, mininterval=0.5) as bar:
            strict, mean = paper_optimisation(seed=args.seed, progress=bar.update, **kwargs)
        key = problem.replace("-", "_")
        report[f"{key}_strict"] = strict
        if mean is not None:
            report[f"{key}_mean"] = mean
    for key, r in report.items():
        status = "feasible" if r["success"] else "INFEASIBLE"
        print(f"{key:<18} {status:<10} nfev={r['nfev']:<5} wall={r['wall_time_s']:.1f}s")
        if r["success"]:
            g = ", ".join(f"{k}={v:+.5f}" for k, v in r["gains"].items())
            m = r["metrics"]
            print(f"  gains: {g}")
            print(f"  RMS beta {math.degrees(m['rms_beta']):.3f} deg,"
                  f" min F_yx {m['min_F_yx']:.2f} N, mean F_yx {m['mean_F_yx']:.2f} N,"
                  f" max|e_y| {m['max_abs_e_y']:.3f} m,"
                  f" active: {r['active_constraints'] or 'none'}")  # fmt: skip
        else:
            print(f"  {r['message']}")
            lv = r["least_violating"]
            g = ", ".join(f"{k}={v:+.5f}" for k, v in lv["gains"].items())
            m = lv["metrics"]
            print(f"  least violating gains: {g}: min F_yx {m['min_F_yx']:.2f} N, mean F_yx"
                  f" {m['mean_F_yx']:.2f} N, max|e_y| {m['max_abs_e_y']:.3f} m,"
                  f" path driven {100 * m['progress']:.0f} %")  # fmt: skip
    command = f"fourws optimize --problem {{}} --seed {args.seed} --write-baseline"
    if args.problem in ("all", "rear"):
        t0 = time.perf_counter()
        r = tune_constant(seed=args.seed)
        wall = time.perf_counter() - t0
        m = r["runs"][0] if r["success"] else None
        report["rear"] = {k: v for k, v in r.items() if k != "runs"}
        report["rear"].update(wall_time_s=wall, metrics=m.as_dict() if m else None)
        print(f"rear (box)     {'feasible' if r['success'] else 'INFEASIBLE'} nfev={r['nfev']} "
              f"wall={wall:.1f}s")  # fmt: skip
        if m:
            print(f"  k1r={r['gains']['k1r']:+.5f}, k2r={r['gains']['k2r']:+.5f}: J {m.cost:.4f}, "
                  f"RMS beta {math.degrees(m.rms_beta):.3f} deg, mean F_yx {m.mean_F_yx:.1f} N,"
                  f" drag work {m.drag_work / 1e3:.2f} kJ, max|e_y| {m.max_abs_e_y:.3f} m"
                  )  # fmt: skip
        if args.write_baseline and m:
            data = {"rear": r["gains"], "objective": "J", "metrics": m.as_dict(),
                    "nfev": r["nfev"], "seed": args.seed,
                    "command": command.format("rear")}  # fmt: skip
            atomic.write_text(_pretrained("box_gains.json"), json.dumps(data, indent=2) + "\n")
            print(f"wrote {_pretrained('box_gains.json')}")
    if args.problem in ("all", "scheduled"):
        t0 = time.perf_counter()
        r = tune_scheduled(seed=args.seed)
        wall = time.perf_counter() - t0
        report["scheduled"] = {k: v for k, v in r.items() if k != "runs"}
        report["scheduled"].update(wall_time_s=wall)
        print(f"scheduled      {'feasible' if r['success'] else 'INFEASIBLE'} nfev={r['nfev']} "
              f"wall={wall:.1f}s")  # fmt: skip
        if r["success"]:
            print(f"  coefficients {r['coef']}: mean J over {len(r['scenarios'])} training "
                  f"scenarios {r['cost']:.4f}")  # fmt: skip
        if args.write_baseline and r["success"]:
            data = {"coef": r["coef"], "objective": "mean J over the training scenarios",
                    "cost": r["cost"], "nfev": r["nfev"], "seed": args.seed,
                    "training_scenarios": r["scenarios"],
                    "command": command.format("scheduled")}  # fmt: skip
            atomic.write_text(_pretrained("box_scheduled.json"), json.dumps(data, indent=2) + "\n")
            print(f"wrote {_pretrained('box_scheduled.json')}")
    if args.problem in ("all", "oracle"):
        from agents.baselines import BoxOraclePolicy
        from experiments.study.family import CURVE, TEST_SEED
        from fourws_gym.envs.curve import FourWSCurveEnv

        t0 = time.perf_counter()
        oracle = BoxOraclePolicy(FourWSCurveEnv(), seed=args.seed)
        scenarios = [sc for _, sc in CURVE.test_set()]  # (the study's, stratified)
        workers = args.workers or parallel.default_workers()
        with parallel.Workers(workers, "process") as pool:  # (its workers die with this one)
            gains = oracle.tune_many(scenarios, workers=workers, mapper=pool.map)
        entries = [{"scenario": sc, "k1r": k1r, "k2r": k2r}
                   for sc, (k1r, k2r) in zip(scenarios, gains, strict=True)]  # fmt: skip
        wall = time.perf_counter() - t0
        report["oracle"] = {"scenarios": entries, "wall_time_s": wall, "workers": args.workers}
        print(f"oracle         {len(entries)} test scenarios tuned in {wall:.1f}s "
              f"({args.workers or os.cpu_count()} worker processes)")  # fmt: skip
        if args.write_baseline:
            data = {"seed": args.seed, "test_seed": TEST_SEED, "scenarios": entries,
                    "command": command.format("oracle")}  # fmt: skip
            atomic.write_text(_pretrained("box_oracle.json"), json.dumps(data, indent=2) + "\n")
            print(f"wrote {_pretrained('box_oracle.json')}")
    for problem, name in LIMIT_PROBLEMS.items():
        if args.problem in ("all", problem):
            report[problem] = _limit(problem, name, args, command.format(problem))
    if args.problem == "baseline":
        b = baseline(args.controller)
        t0 = time.perf_counter()
        r, data = tune_baseline(b.name, args.hidden_mu, args.seed)
        wall = time.perf_counter() - t0
        key = f"{b.name}{' (hidden mu)' if args.hidden_mu else ''}"
        report[key] = {k: v for k, v in r.items() if k != "runs"}
        report[key].update(wall_time_s=wall)
        print(f"{key}: {'feasible' if r['success'] else 'INFEASIBLE'} nfev={r['nfev']} "
              f"wall={wall:.1f}s")  # fmt: skip
        if r["success"]:
            law = {k: data[k] for k in ("rear", "coef", "gains") if k in data}
            print(f"  {law}: mean J over {len(data['training_scenarios'])} training scenarios "
                  f"{r['cost']:.4f}")  # fmt: skip
        else:
            print(f"  {r['message']}")
        if args.write_baseline and data:
            file = _pretrained(b.hidden_file if args.hidden_mu else b.file)
            atomic.write_text(file, json.dumps(data, indent=2) + "\n")
            print(f"wrote {file}")
    atomic.write_text(out / "optimize.json", json.dumps(report, indent=2, default=str))
    print(f"report: {out / 'optimize.json'}")
    return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(parser)
    raise SystemExit(run(parser.parse_args()))
