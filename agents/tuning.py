"""Box-Complex tuning of the classical rear-steer laws on the cost the agents are judged on.

Every classical baseline is tuned with :func:`agents.box.minimize` on the task's cost

    J = mean over the episode's control steps of  w_beta (beta / beta_0)^2
                                                 + w_drag max(0, -F_yx) / F_0

(the env's reward weights and scales, unclipped), with band-keeping as the constraint:
min over every step of (band(s) - margin(band(s)) - |e_y(s)|) >= 0 (the band where the car
is; :func:`band_margin`; the minimum kept by the compiled rollout) and the whole path
driven, on every tuning scenario.
Each run is the env's own compiled step (driver, actuator limits, Model III), driven
through the same action space as the agents (the gains are clipped to ``k1r_range`` /
``k2r_range``).

- ``box``: constant (k1r, k2r) tuned on the nominal curve (the paper's method);
- ``box-scheduled``: (k1r, k2r) as low-order polynomials of the observed U and mu
  (:data:`SCHEDULE_TERMS`), tuned on :data:`N_TRAIN_SCENARIOS` training scenarios
  (seeds ``SCHEDULE_SEED + i``, disjoint from the validation and test sets);
- ``box-oracle``: constant gains re-tuned on each scenario itself (the paper's method, once
  per manoeuvre): the bound on every constant-gain law;
- per family (:mod:`agents.registry`): ``box-<family>`` (one constant pair on all of the
  family's training scenarios, :func:`tune_shared`), ``box-scheduled-<family>``
  (:func:`tune_scheduled`) and the state-feedback law (:mod:`agents.state_feedback`), on
  the family's training draws that some constant gains drive in the band
  (:func:`in_band_scenarios`). In the hidden-mu setting a scheduled law is in U alone
  (:data:`SCHEDULE_TERMS_U`).

Every tuning gets the same optimiser settings: at most :data:`MAXFEV_PER_PARAM` distinct
points per tuned parameter (600 for constant gains, 2400 for the 8 coefficients of the
scheduled law), Box's complex of 2n vertices, the refined variant of :mod:`agents.box`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from agents.box import minimize
from fourws_gym.envs import layout
from fourws_gym.envs.config import ActuatorConfig

#: Margin (m) kept inside the band by tuned gains, so that a run reproduced by the env
#: (which ends an episode at |e_y| > band) does not end on the band's edge; where the band
#: is narrower than ten margins (a lane change's lanes), a tenth of the band.
BAND_MARGIN = 0.05
#: ... and the share of the band it is at most.
MARGIN_SHARE = 0.1


def band_margin(band: float, margin: float = BAND_MARGIN) -> float:
    """The margin kept inside a band of half-width ``band`` (m): :data:`BAND_MARGIN` or a
    tenth of the band, whichever is less."""
    return min(margin, MARGIN_SHARE * band)


#: Distinct points Box's method may evaluate per tuning problem, per tuned parameter.
MAXFEV_PER_PARAM = 300
MAXFEV = 2 * MAXFEV_PER_PARAM  # the constant gains (k1r, k2r)
#: Search box of constant rear gains: the agents' action range (``k1r_range``, ``k2r_range``).
GAIN_BOUNDS = {"k1r": ActuatorConfig().k1r_range, "k2r": ActuatorConfig().k2r_range}
#: Training scenarios of the scheduled law: ``FourWS-CurveRandom-v0.reset(seed=SCHEDULE_SEED
#: + i)``. RL training cars use seeds < 1,000,000, validation 1,000,000 + i, test 2,000,000 + i.
SCHEDULE_SEED = 500_000
N_TRAIN_SCENARIOS = 24
#: The scheduled law: k = c . terms(u, m) with u = (U - 25 m/s) / 10 m/s, m = (mu - 0.75) / 0.25.
SCHEDULE_TERMS = {"k1r": ("1", "u", "u^2", "m", "u m"), "k2r": ("1", "u", "m")}
SCHEDULE_BOUNDS = {
    "k1r": ((-0.0625, 0.0625), (-0.04, 0.04), (-0.02, 0.02), (-0.02, 0.02), (-0.02, 0.02)),
    "k2r": ((-0.1, 0.1), (-0.05, 0.05), (-0.05, 0.05)),
}
#: The scheduled law of the hidden-mu setting (``observe_mu=False``): the terms of
#: :data:`SCHEDULE_TERMS` in U alone, with the same search bounds.
SCHEDULE_TERMS_U = {"k1r": ("1", "u", "u^2"), "k2r": ("1", "u")}
#: Series recorded by ``TuningRollout.run(record=True)``.
SERIES = ("t", "s", "V", "r", "phi", "beta", "a_y", "F_yx", "e_y", "delta_f", "delta_r", "X", "Y")


def schedule_features(U, mu=None) -> dict[str, np.ndarray]:
    """The terms of :data:`SCHEDULE_TERMS` at speed ``U`` (m/s) and friction ``mu``; with
    ``mu=None`` those in U alone (:data:`SCHEDULE_TERMS_U`)."""
    u = (np.asarray(U, dtype=np.float64) - 25.0) / 10.0
    out = {"1": np.ones_like(u), "u": u, "u^2": u * u}
    if mu is not None:
        m = (np.asarray(mu, dtype=np.float64) - 0.75) / 0.25
        out.update({"m": m, "u m": u * m})
    return out


def schedule_bounds(terms: dict[str, tuple[str, ...]] = SCHEDULE_TERMS) -> list[tuple]:
    """The search bounds of the coefficients of ``terms`` (k1r's, then k2r's): each term's
    bounds in :data:`SCHEDULE_BOUNDS`."""
    out = []
    for gain in ("k1r", "k2r"):
        known = dict(zip(SCHEDULE_TERMS[gain], SCHEDULE_BOUNDS[gain], strict=True))
        out.extend(known[t] for t in terms[gain])
    return out


def scheduled_gains(coef: dict[str, list[float]], U, mu=None,
                    terms: dict[str, tuple[str, ...]] = SCHEDULE_TERMS):  # fmt: skip
    """(k1r, k2r) of the scheduled law with coefficients ``coef`` (per gain, in the order
    of ``terms``: :data:`SCHEDULE_TERMS`, or :data:`SCHEDULE_TERMS_U` with ``mu=None``) at
    the observed ``U`` and ``mu``."""
    f = schedule_features(U, mu)
    out = []
    for gain in ("k1r", "k2r"):
        c = coef[gain]
        if len(c) != len(terms[gain]):
            raise ValueError(
                f"{gain} needs {len(terms[gain])} coefficients "
                f"({', '.join(terms[gain])}), got {len(c)}"
            )
        missing = [t for t in terms[gain] if t not in f]
        if missing:
            raise ValueError(f"{gain}: the term(s) {', '.join(missing)} need mu (got mu=None)")
        out.append(sum(ci * f[t] for ci, t in zip(c, terms[gain], strict=True)))
    return out[0], out[1]


@dataclass
class RunMetrics:
    """What one closed-loop run of a course gives the optimiser."""

    cost: float
    rms_beta: float
    max_abs_beta: float
    min_F_yx: float
    mean_F_yx: float
    drag_work: float
    max_abs_e_y: float
    worst_band: float  # the band's half-width at the binding step (m) ...
    worst_e_y: float  # ... and |e_y| there (m)
    #: the least room band(s) - band_margin(band(s)) - |e_y(s)| over every step (m; < 0: the
    #: run breaks the margin rule), at the binding step above
    room: float
    completed: bool
    progress: float
    termination: str

    def as_dict(self):
        return dict(self.__dict__)


class TuningRollout:
    """Runs the env's compiled step with constant steering gains (no Python env plumbing).

    ``env_kwargs`` configure the env (default: FourWS-Curve-v0's defaults); ``run(...,
    scenario=...)`` drives any scenario the env's path buffer holds (build it with
    ``randomize=True`` for the randomised ranges; ``scenario=None`` is the configuration's
    own speed, radius, mu and direction, randomised or not). The gains are written straight into
    the packed configuration (front) or mapped to the ``gains`` action (rear), so one env
    serves every evaluation. ``k1r_bounds`` / ``k2r_bounds`` set the action range; ``margin``
    the margin rule's :data:`BAND_MARGIN` that :attr:`RunMetrics.room` is measured with.
    """

    def __init__(self, k1r_bounds=GAIN_BOUNDS["k1r"], k2r_bounds=GAIN_BOUNDS["k2r"],
                 env_id="FourWS-Curve-v0", margin: float = BAND_MARGIN,
                 **env_kwargs):  # fmt: skip
        env_kwargs = dict(env_kwargs, action_mode="gains", k1r_range=tuple(k1r_bounds),
                          k2r_range=tuple(k2r_bounds))  # fmt: skip
        self.env_id = env_id
        self.margin = float(margin)
        self.env = gym.make(env_id, **env_kwargs).unwrapped
        self.cfg = self.env.config
        self.n_evals = 0

    def compile(self) -> None:
        """Compile the compiled rollout of :meth:`run` for this machine, or load it from
        numba's cache, without running it (as the env's ``compile``)."""
        self.env.compile_rollout()

    def run(self, k1f=None, k2f=None, k1r=0.0, k2r=0.0, record=False, scenario=None):
        """One run; returns :class:`RunMetrics` (and the per-step series if ``record``)."""
        env = self.env
        k1f = 1.0 / env.params.steering_ratio if k1f is None else k1f
        # Drive the whole path even outside the band, so that the worst |e_y| measures by how
        # much a run violates the band (a smooth constraint for the optimiser).
        # The binding step of the margin rule, over the whole path, from the compiled step.
        run = env.rollout(self.cfg.actuator.gains_to_action(k1r, k2r), scenario=scenario,
                          front_gains=(k1f, 0.0 if k2f is None else k2f), band_check=False,
                          record=SERIES if record else (),
                          margin=(self.margin, MARGIN_SHARE))  # fmt: skip
        self.n_evals += 1
        n = run.steps
        m = RunMetrics(
            cost=run.sum_cost / n,
            rms_beta=run.episode["episode_rms_beta"],
            max_abs_beta=run.max_abs_beta,
            min_F_yx=run.min_F_yx,
            mean_F_yx=run.sum_F_yx / n,
            drag_work=run.episode["episode_drag_work"],
            max_abs_e_y=run.episode["episode_max_abs_e_y"],
            worst_band=run.worst_band,
            worst_e_y=run.worst_e_y,
            room=(run.worst_band - band_margin(run.worst_band, self.margin)) - run.worst_e_y,
            completed=run.truncated,
            progress=run.progress,
            termination=run.termination,
        )
        return (m, run.series) if record else m


#: The reward clip of a tuning env: large, so that its reward terms are the unclipped
#: terms of the task's cost J.
UNCLIPPED = 1e12


class BatchRollout:
    """Every scenario of ``scenarios`` at once: one car per scenario in the native vector env
    of ``env_id`` (the randomised ranges' path buffer, the reward clip :data:`UNCLIPPED`,
    ``env_kwargs`` for the rest, e.g. the action mode), one call of the batched step per
    control step.

    :meth:`drive` gives one :class:`RunMetrics` per scenario: J as the mean over the
    episode's steps of the cost terms of the reward (``layout.REWARD_TERMS`` with
    ``cost``), and as its step nearest the band's edge the step of least (band -
    :func:`band_margin`) - |e_y| over the whole path. A run ends where the env ends it
    (band exit, spin-out, ... or the end of the path).
    """

    def __init__(self, scenarios: list[dict], env_id: str = "FourWS-Curve-v0", **env_kwargs):
        if not scenarios:
            raise ValueError(f"{type(self).__name__} needs at least one scenario")
        self.scenarios = [dict(sc) for sc in scenarios]
        kw = dict(env_kwargs, randomize=True, term_clip=UNCLIPPED)
        self.env = gym.make_vec(env_id, num_envs=len(self.scenarios),
                                vectorization_mode="vector_entry_point", **kw)  # fmt: skip
        self.cost_terms = tuple(t.name for t in layout.REWARD_TERMS if t.cost)
        self.n_evals = 0

    def lengths(self) -> np.ndarray:
        """The path length (m) of each scenario's course."""
        self.env.reset(seed=0, options={"scenarios": self.scenarios})
        return np.array([c.length for c in self.env.unwrapped.courses])

    def drive(self, act_of) -> list[RunMetrics]:
        """One episode of every scenario, the actions ``act_of(obs, s)`` of the cars'
        observations (n, N_OBS) and arc lengths s (n,; m, 0 at the start), shape (n, 2)."""
        env, n = self.env, len(self.scenarios)
        obs, _ = env.reset(seed=0, options={"scenarios": self.scenarios})
        length = np.array([c.length for c in env.unwrapped.courses])
        active = np.ones(n, dtype=bool)
        steps = np.zeros(n)
        s_now = np.zeros(n)
        cost, sum_fyx = np.zeros(n), np.zeros(n)
        min_fyx, max_beta = np.full(n, np.inf), np.zeros(n)
        slack = np.full(n, np.inf)
        w_band, w_ey = np.full(n, np.inf), np.zeros(n)
        margins = _Margins()
        #: the info entries read where each run ends
        keys = {"s": "s", "reason": "termination", "rms": "episode_rms_beta",
                "drag": "episode_drag_work", "ey": "episode_max_abs_e_y"}  # fmt: skip
        end = {k: np.zeros(n) for k in (*keys, "term", "trunc")}
        while active.any():
            act = act_of(obs, s_now)
            obs, _, term, trunc, info = env.step(act)
            a = active
            steps += a
            s_now = info["s"]
            cost += np.where(a, -sum(info["rewards"][t] for t in self.cost_terms), 0.0)
            fyx = info["F_yx"]
            sum_fyx += np.where(a, fyx, 0.0)
            min_fyx = np.where(a, np.minimum(min_fyx, fyx), min_fyx)
            max_beta = np.where(a, np.maximum(max_beta, np.abs(info["beta"])), max_beta)
            band, ey = info["band_half_width"], np.abs(info["lateral_error"])
            sl = band - margins(band) - ey
            worse = a & (sl < slack)
            slack = np.where(worse, sl, slack)
            w_band, w_ey = np.where(worse, band, w_band), np.where(worse, ey, w_ey)
            done = a & (term | trunc)
            if done.any():
                last = {k: info[v] for k, v in keys.items()} | {"term": term, "trunc": trunc}
                for k, v in last.items():
                    end[k] = np.where(done, v, end[k])
            active = a & ~done
        self.n_evals += 1
        progress = np.minimum(1.0, end["s"] / length)
        out = []
        for i in range(n):
            completed = bool(end["trunc"][i]) and not end["term"][i] and progress[i] >= 1.0
            out.append(RunMetrics(
                cost=float(cost[i] / steps[i]), rms_beta=float(end["rms"][i]),
                max_abs_beta=float(max_beta[i]), min_F_yx=float(min_fyx[i]),
                mean_F_yx=float(sum_fyx[i] / steps[i]), drag_work=float(end["drag"][i]),
                max_abs_e_y=float(end["ey"][i]), worst_band=float(w_band[i]),
                worst_e_y=float(w_ey[i]), room=float(slack[i]), completed=completed,
                progress=float(progress[i]),
                termination=layout.REASONS[int(end["reason"][i])],
            ))  # fmt: skip
        return out


class _Margins:
    """:func:`band_margin` of each car's band, computed again only when a band changes (a
    course has few distinct bands)."""

    def __init__(self):
        self.band = self.margin = None

    def __call__(self, band: np.ndarray) -> np.ndarray:
        if self.band is None or not np.array_equal(band, self.band):
            self.band = band.copy()
            self.margin = np.array([band_margin(float(b)) for b in band])
        return self.margin


def band_constraints(runs: list[RunMetrics]) -> np.ndarray:
    """g >= 0 means feasible: [the least over the runs and over every step of their paths of
    band(s) - margin(band(s)) - |e_y(s)| (band: where the car is; margin: :func:`band_margin`
    of the rollout's ``margin``; :attr:`RunMetrics.room`), worst share of the path driven -
    1]."""
    return np.array([
        min(m.room for m in runs),
        min(0.0 if m.completed else m.progress - 1.0 for m in runs),
    ])  # fmt: skip


def violation(g) -> float:
    """Scalar violation of :func:`band_constraints` (0 = feasible): the share of the path not
    driven dominates, then metres beyond the band."""
    return 10.0 * max(0.0, -g[1]) + max(0.0, -g[0])


class _Feasible(Exception):
    def __init__(self, x):
        self.x = x


def tune(
    gains_of,
    bounds: list[tuple[float, float]],
    scenarios: list[dict[str, Any] | None],
    seed: int = 0,
    maxfev: int = MAXFEV,
    rollout: TuningRollout | None = None,
    x0=None,
) -> dict[str, Any]:
    """Minimise the mean cost J over ``scenarios`` subject to band-keeping on each.

    ``gains_of(x, scenario) -> (k1r, k2r)`` maps the parameters ``x`` (within ``bounds``)
    to the rear gains used on a scenario; each run is ``rollout``'s (:func:`tune_runs`).
    """
    roll = rollout or TuningRollout(randomize=True)

    def runs_at(x):
        out = []
        for sc in scenarios:
            k1r, k2r = gains_of(x, sc)
            out.append(roll.run(k1r=float(k1r), k2r=float(k2r), scenario=sc))
        return out

    return tune_runs(runs_at, bounds, seed, maxfev, x0)


def tune_runs(runs_at, bounds: list[tuple[float, float]], seed: int = 0, maxfev: int = MAXFEV,
              x0=None, feasible_only: bool = False) -> dict[str, Any]:  # fmt: skip
    """Minimise the mean cost J of the runs ``runs_at(x) -> list[RunMetrics]`` (one per
    tuning scenario) subject to band-keeping on each (:func:`band_constraints`).

    A phase 1 minimises the constraint violation with the same optimiser and stops at the
    first feasible point (unless ``x0`` is given and feasible); Box's method starts from
    there. Both phases count toward ``maxfev`` (calls of ``runs_at``); ``feasible_only``
    stops after phase 1 (``"x"``: the first feasible point, or None).
    Returns ``{"success", "converged", "x", "cost", "runs", "nfev", "message"}`` (success: a
    feasible point within the budget; converged: Box's method also met its tolerance).
    """
    calls = [0]

    def counted(x):
        calls[0] += 1
        return runs_at(x)

    def fun(x):
        runs = counted(x)
        return float(np.mean([m.cost for m in runs])), band_constraints(runs)

    def phase1(x):
        runs = counted(x)
        v = violation(band_constraints(runs))
        if v <= 0.0:
            raise _Feasible(np.array(x, dtype=float))
        return v

    start = None
    if x0 is not None and violation(band_constraints(counted(x0))) <= 0.0:
        start = np.asarray(x0, dtype=float)
    attempt = 0
    while start is None and attempt < 4:
        budget = max(50, maxfev // 4)
        try:
            minimize(phase1, bounds, seed=seed + 1000 * attempt, maxfev=budget, tol=0.0)
        except _Feasible as found:
            start = found.x
        attempt += 1
    used = calls[0]
    if feasible_only:
        return {"success": start is not None, "nfev": used,
                "x": None if start is None else [float(v) for v in start]}  # fmt: skip
    if start is None:
        return {
            "success": False,
            "x": None,
            "cost": math.nan,
            "runs": [],
            "nfev": used,
            "message": "infeasible: no parameters kept every tuning run in the band",
        }
    res = minimize(fun, bounds, x0=start, combined=True, seed=seed, maxfev=max(maxfev - used, 50))
    # the best feasible point within the budget counts, converged or not (phase 1 found one)
    ok = bool(res.success) or (res.constraint_violation == 0.0 and math.isfinite(res.fun))
    runs = runs_at(res.x) if ok else []
    return {
        "success": ok,
        "converged": bool(res.success),
        "x": [float(v) for v in res.x] if ok else None,
        "cost": float(res.fun) if ok else math.nan,
        "runs": runs,
        "nfev": used + int(res.nfev),
        "message": str(res.message),
    }


def tune_constant(scenario: dict[str, Any] | None = None, seed: int = 0, maxfev: int = MAXFEV,
                  rollout: TuningRollout | None = None,
                  candidates=()) -> dict[str, Any]:  # fmt: skip
    """Constant (k1r, k2r) tuned on one scenario (``None``: the env's nominal curve).

    ``candidates``: (k1r, k2r) pairs (clipped to :data:`GAIN_BOUNDS`), each run once after
    the tuning; where one keeps the band and the margin rule with a J below the tuned gains'
    (or no tuned gains kept it), Box's method runs again from the best of them, with the
    same budget, and the result is the better of the two, never above that candidate's J:
    the tuned gains bound every candidate that keeps the rule on this scenario."""
    roll = rollout or TuningRollout(randomize=scenario is not None)
    bounds = [GAIN_BOUNDS["k1r"], GAIN_BOUNDS["k2r"]]
    r = tune(lambda x, sc: (x[0], x[1]), bounds, [scenario], seed, maxfev, roll)
    best = None  # (J, gains, run) of the best candidate that keeps the rule
    for k1r, k2r in candidates:
        x = [float(np.clip(k1r, *bounds[0])), float(np.clip(k2r, *bounds[1]))]
        m = roll.run(k1r=x[0], k2r=x[1], scenario=scenario)
        if violation(band_constraints([m])) <= 0.0 and (best is None or m.cost < best[0]):
            best = (m.cost, x, m)
    r["nfev"] += len(candidates)
    if best is not None and (not r["success"] or best[0] < r["cost"]):
        again = tune(lambda x, sc: (x[0], x[1]), bounds, [scenario], seed, maxfev, roll,
                     x0=best[1])  # fmt: skip
        nfev = r["nfev"] + again["nfev"]
        if again["success"] and again["cost"] <= best[0]:
            r = again
        else:  # (a guard: Box's best vertex is at most its first)
            r = {"success": True, "converged": False, "x": best[1], "cost": best[0],
                 "runs": [best[2]], "message": "the best candidate"}  # fmt: skip
        r["nfev"] = nfev
        r["message"] += " (from the best candidate)"
    if r["success"]:
        r["gains"] = {"k1r": r["x"][0], "k2r": r["x"][1]}
    return r


def tune_shared(scenarios: list[dict[str, Any]], seed: int = 0, maxfev: int = MAXFEV,
                rollout: TuningRollout | None = None) -> dict[str, Any]:  # fmt: skip
    """One pair of constant (k1r, k2r) tuned on all of ``scenarios`` at once (a family's
    ``box-<family>``: its mean J over them, every run in the band), in ``rollout``'s env."""
    roll = rollout or TuningRollout(randomize=True)
    bounds = [GAIN_BOUNDS["k1r"], GAIN_BOUNDS["k2r"]]
    r = tune(lambda x, sc: (x[0], x[1]), bounds, scenarios, seed, maxfev, roll)
    if r["success"]:
        r["gains"] = {"k1r": r["x"][0], "k2r": r["x"][1]}
    r["scenarios"] = scenarios
    return r


def in_band_scenarios(scenarios: list[dict[str, Any]], seed: int = 0,
                      rollout: TuningRollout | None = None) -> tuple[list[dict], list[dict]]:
    """``scenarios`` split into those that some constant rear gains drive in the band (the
    margin kept; phase 1 of :func:`tune_runs` on the scenario alone, at most :data:`MAXFEV`
    runs) and those that none does (e.g. a split-mu curve whose low-friction patch lies
    beyond the adhesion limit): a law tuned over a distribution is tuned on the first, as no
    law keeps the band on the second."""
    roll = rollout or TuningRollout(randomize=True)
    bounds = [GAIN_BOUNDS["k1r"], GAIN_BOUNDS["k2r"]]
    kept, dropped = [], []
    for sc in scenarios:
        def runs_at(x, sc=sc):
            return [roll.run(k1r=float(x[0]), k2r=float(x[1]), scenario=sc)]

        ok = tune_runs(runs_at, bounds, seed, MAXFEV, feasible_only=True)["success"]
        (kept if ok else dropped).append(sc)
    return kept, dropped


def training_scenarios(n: int = N_TRAIN_SCENARIOS, seed: int = SCHEDULE_SEED,
                       env_id: str = "FourWS-Curve-v0") -> list[dict]:  # fmt: skip
    """The tuning scenarios of the laws tuned over a distribution, drawn by ``env_id``'s own
    randomisation (``gym.make(env_id, randomize=True)``, e.g. a family's randomised env)
    from seeds ``seed + i``."""
    env = gym.make(env_id, randomize=True).unwrapped
    out = []
    for i in range(n):
        env.reset(seed=seed + i)
        out.append(env.scenario)
    return out


def tune_scheduled(scenarios: list[dict] | None = None, seed: int = 0,
                   maxfev: int | None = None, terms: dict = SCHEDULE_TERMS,
                   rollout: TuningRollout | None = None) -> dict[str, Any]:  # fmt: skip
    """The scheduled law's coefficients, tuned on ``scenarios`` (default
    :func:`training_scenarios`) in ``rollout``'s env (default: the curve's). ``terms``:
    :data:`SCHEDULE_TERMS` (U and mu, the told-mu setting) or :data:`SCHEDULE_TERMS_U` (U
    alone, the hidden-mu setting: the gains of a scenario are computed from its speed only).
    The budget is :data:`MAXFEV_PER_PARAM` per coefficient."""
    scenarios = training_scenarios() if scenarios is None else scenarios
    n1 = len(terms["k1r"])
    bounds = schedule_bounds(terms)
    uses_mu = any(t not in schedule_features(0.0) for g in terms.values() for t in g)

    def gains_of(x, sc):
        coef = {"k1r": x[:n1], "k2r": x[n1:]}
        return scheduled_gains(coef, sc["speed"], sc["mu"] if uses_mu else None, terms)

    maxfev = MAXFEV_PER_PARAM * len(bounds) if maxfev is None else maxfev
    r = tune(gains_of, bounds, scenarios, seed, maxfev, rollout)
    if r["success"]:
        r["coef"] = {"k1r": r["x"][:n1], "k2r": r["x"][n1:]}
    r["scenarios"] = scenarios
    r["terms"] = {g: list(t) for g, t in terms.items()}
    return r
