"""The paper's optimisation (§3): steering gains tuned by Box's Complex method.

Minimise the sideslip angle (measure: RMS beta over the run) of the car negotiating the
curve of ``FourWS-Curve-v0``, subject to F_yx >= 0 and |e_y| <= 1.5 m (kept 5 cm inside:
``BAND_MARGIN``), in the very simulation the env runs (its compiled step, driver and
actuator limits).

- ``paper``: the four gains (k1f, k2f, k1r, k2r) of eqs 43-44, as in the paper.
- ``rear``: (k1r, k2r) alone, for the env's default driver (k1f = 1/n, k2f = 0): the
  Box baseline that the RL agents face (written to ``agents/pretrained/box_gains.json``).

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
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import fourws_gym  # noqa: F401
from agents.box import minimize
from fourws_gym import kernel as K
from fourws_gym.envs import core
from fourws_gym.envs.curve import FourWSCurveEnv

#: Search ranges of the gains (n = 16: k1f = 1/n reproduces the kinematic steer).
PAPER_BOUNDS = {
    "k1f": (0.02, 0.12),
    "k2f": (-0.05, 0.05),
    "k1r": (-0.15, 0.15),
    "k2r": (-0.1, 0.1),
}
REAR_BOUNDS = {"k1r": (-0.0625, 0.0625), "k2r": (-0.1, 0.1)}
PHASE1_STARTS = 4
#: Series recorded by ``CurveRollout.run(record=True)``.
SERIES = ("t", "s", "V", "r", "phi", "beta", "a_y", "F_yx", "e_y", "delta_f", "delta_r", "X", "Y")


@dataclass
class RunMetrics:
    """What one closed-loop run of the curve gives the optimiser."""

    rms_beta: float
    max_abs_beta: float
    min_F_yx: float
    mean_F_yx: float
    drag_work: float
    max_abs_e_y: float
    completed: bool
    progress: float
    termination: str

    def as_dict(self):
        return dict(self.__dict__)


class CurveRollout:
    """Runs the env's compiled step with constant steering gains (no Python env plumbing).

    ``env_kwargs`` configure the scenario (default: the nominal FourWS-Curve-v0). The gains
    are written straight into the packed configuration, so one env serves every
    evaluation; the rear gains use the ``gains`` action mode with ranges wide enough for
    ``k1r_bounds`` / ``k2r_bounds``.
    """

    def __init__(self, k1r_bounds=(-0.15, 0.15), k2r_bounds=(-0.1, 0.1), **env_kwargs):
        env_kwargs = dict(env_kwargs, action_mode="gains", k1r_range=tuple(k1r_bounds),
                          k2r_range=tuple(k2r_bounds))  # fmt: skip
        self.env = FourWSCurveEnv(**env_kwargs)
        self.cfg = self.env.config
        self.n_evals = 0
        self.max_steps = 10 * int(
            self.cfg.path().length / (self.cfg.speed * self.cfg.control_period) + 10
        )

    def _action(self, k1r, k2r):
        lo1, hi1 = self.cfg.k1r_range
        lo2, hi2 = self.cfg.k2r_range
        return 2 * (k1r - lo1) / (hi1 - lo1) - 1, 2 * (k2r - lo2) / (hi2 - lo2) - 1

    def run(self, k1f=None, k2f=None, k1r=0.0, k2r=0.0, record=False):
        """One run; returns :class:`RunMetrics` (and the per-step series if ``record``)."""
        env = self.env
        C = env._C
        # Drive the whole path even outside the band, so that max |e_y| measures by how much
        # a run violates the band (a smooth constraint for the optimiser).
        C[core.C_BAND] = 1e9
        C[core.C_K1F] = 1.0 / env.params.steering_ratio if k1f is None else k1f
        C[core.C_K2F] = 0.0 if k2f is None else k2f
        env.reset(seed=0)
        B = env._B
        a0, a1 = self._action(k1r, k2r)
        fyx_min, fyx_sum, beta_max, n = math.inf, 0.0, 0.0, 0
        series = []
        while True:
            core.env_step(B, C, env._PATH, env._P, env._W, env._out, env._obs, a0, a1)
            f = B[core.B_FYX]
            fyx_min = min(fyx_min, f)
            fyx_sum += f
            beta_max = max(beta_max, abs(B[core.B_BETA]))
            n += 1
            if record:
                series.append([B[core.B_T], B[core.B_S], B[K.S_V], B[K.S_R], B[K.S_PHI],
                               B[core.B_BETA], B[core.B_AY], f, B[core.B_EY], B[core.B_DF],
                               B[core.B_DR], B[K.S_X], B[K.S_Y]])  # fmt: skip
            if B[core.B_TERM] > 0.5 or B[core.B_TRUNC] > 0.5 or n >= self.max_steps:
                break
        self.n_evals += 1
        t = max(B[core.B_T], 1e-12)
        m = RunMetrics(
            rms_beta=math.sqrt(B[core.B_SB2] / t),
            max_abs_beta=beta_max,
            min_F_yx=fyx_min,
            mean_F_yx=fyx_sum / n,
            drag_work=B[core.B_DRAG],
            max_abs_e_y=B[core.B_MAXEY],
            completed=bool(B[core.B_TRUNC] > 0.5),
            progress=min(1.0, B[core.B_S] / B[core.B_SEND]),
            termination=core.REASONS[int(B[core.B_REASON])],
        )
        if record:
            return m, dict(zip(SERIES, np.array(series).T, strict=True))
        return m


#: Margin (m) kept inside the band by the optimised gains, so that a run reproduced by the
#: env (which ends an episode at |e_y| > band) does not end on the band's edge.
BAND_MARGIN = 0.05


def _constraints(m: RunMetrics, reading: str, band: float):
    """g >= 0 means feasible: [F_yx reading, band, share of the path driven - 1]."""
    g_f = {"strict": m.min_F_yx, "mean": m.mean_F_yx, "none": 1.0}[reading]
    return np.array([g_f, band - m.max_abs_e_y, 0.0 if m.completed else m.progress - 1.0])


class _Feasible(Exception):
    def __init__(self, x):
        self.x = x


def _violation(g):
    """Scalar constraint violation of :func:`_constraints` (0 = feasible): the share of the
    path not driven dominates, then metres beyond the band, then newtons of negative F_yx."""
    return 10.0 * max(0.0, -g[2]) + max(0.0, -g[1]) + max(0.0, -g[0]) / 50.0


def optimize(problem="rear", reading="strict", seed=0, maxfev=4000, progress=None, **env_kwargs):
    """Box-Complex tuning; returns a JSON-able dict with the gains and their metrics.

    Box's method needs a feasible first vertex, and the feasible set here is a thin sliver
    (an open-loop driver stays in a 3 m band only for nearly exact gains), which random
    draws almost never hit. Phase 1 therefore minimises the constraint violation with the
    same Box optimiser and stops at the first feasible point; phase 2 is Box's method
    from there. Both phases count toward ``nfev``.
    """
    bounds = PAPER_BOUNDS if problem == "paper" else REAR_BOUNDS
    names = list(bounds)
    roll = CurveRollout(k1r_bounds=bounds["k1r"], k2r_bounds=bounds["k2r"], **env_kwargs)
    band = roll.cfg.band - BAND_MARGIN
    box = [bounds[n] for n in names]

    def evaluate(x):
        m = roll.run(**dict(zip(names, x, strict=True)))
        if progress is not None:
            progress()
        return m, _constraints(m, reading, band)

    def phase1(x):
        m, g = evaluate(x)
        v = _violation(g)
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
        "env_kwargs": {k: v for k, v in env_kwargs.items()},
    }
    if res.success:
        gains = dict(zip(names, (float(v) for v in res.x), strict=True))
        m = roll.run(**gains)
        g = _constraints(m, reading, band)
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


def paper_optimisation(seed=0, progress=None, **env_kwargs):
    """The paper's 4-gain problem, strict reading first, then the mean reading."""
    strict = optimize("paper", "strict", seed=seed, progress=progress, **env_kwargs)
    if strict["success"]:
        return strict, None
    return strict, optimize("paper", "mean", seed=seed, progress=progress, **env_kwargs)


def rear_baseline(seed=0, progress=None, **env_kwargs):
    """(k1r, k2r) for the default driver: strict reading, else mean, else band only."""
    tried = []
    for reading in ("strict", "mean", "none"):
        r = optimize("rear", reading, seed=seed, progress=progress, **env_kwargs)
        tried.append(r)
        if r["success"]:
            return r, tried
    return tried[-1], tried


# --- CLI ------------------------------------------------------------------------------------
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="results/optimize", help="output directory")
    p.add_argument("--seed", type=int, default=0, help="seed of the Box optimiser")
    p.add_argument("--problem", choices=["both", "paper", "rear"], default="both")
    p.add_argument(
        "--write-baseline",
        action="store_true",
        help="also write the rear gains to agents/pretrained/box_gains.json (the shipped baseline)",
    )


def run(args) -> int:
    from tqdm import tqdm

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report = {}
    with tqdm(desc="Box evaluations", unit="run", disable=None, mininterval=0.5) as bar:
        if args.problem in ("both", "paper"):
            strict, mean = paper_optimisation(seed=args.seed, progress=bar.update)
            report["paper_strict"] = strict
            if mean is not None:
                report["paper_mean"] = mean
        if args.problem in ("both", "rear"):
            best, tried = rear_baseline(seed=args.seed, progress=bar.update)
            report["rear"] = best
            report["rear_tried"] = [t["reading"] + (": ok" if t["success"] else ": infeasible")
                                    for t in tried]  # fmt: skip
    (out / "optimize.json").write_text(json.dumps(report, indent=2))
    for key, r in report.items():
        if not isinstance(r, dict):
            continue
        status = "feasible" if r["success"] else "INFEASIBLE"
        print(f"{key:<14} {status:<10} nfev={r['nfev']:<5} wall={r['wall_time_s']:.1f}s")
        if r["success"]:
            g = ", ".join(f"{k}={v:+.5f}" for k, v in r["gains"].items())
            m = r["metrics"]
            print(f"  gains: {g}")
            print(f"  RMS beta {math.degrees(m['rms_beta']):.3f} deg,"
                  f" min F_yx {m['min_F_yx']:.1f} N, mean F_yx {m['mean_F_yx']:.1f} N,"
                  f" max|e_y| {m['max_abs_e_y']:.3f} m,"
                  f" active: {r['active_constraints'] or 'none'}")  # fmt: skip
        else:
            print(f"  {r['message']}")
    if getattr(args, "write_baseline", False) and report.get("rear", {}).get("success"):
        from importlib import resources

        target = Path(str(resources.files("agents").joinpath("pretrained/box_gains.json")))
        rear = report["rear"]
        target.write_text(json.dumps({
            "rear": {"k1r": rear["gains"]["k1r"], "k2r": rear["gains"]["k2r"]},
            "reading": rear["reading"], "metrics": rear["metrics"], "seed": rear["seed"],
            "command": f"fourws optimize --problem rear --seed {rear['seed']} --write-baseline",
        }, indent=2))  # fmt: skip
        print(f"wrote {target}")
    print(f"report: {out / 'optimize.json'}")
    return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(parser)
    raise SystemExit(run(parser.parse_args()))
