"""Rear-steer laws tuned for the limit: the highest entry speed at which the car passes the
ISO 3888-2 obstacle avoidance (``FourWS-ObstacleAvoidance-v0``) without touching a cone.

The pass speed of a law at one friction mu is the search of the pass-speed table
(:func:`search`, :mod:`experiments.study.passspeed`: a grid, then the first failure
bisected), on a coarser grid (:data:`TUNING_GRID_KMH`, 20-100 km/h, bisected to
:data:`TUNING_TOL_KMH`), at every tuning mu in lockstep (:func:`search_many`,
:func:`law_pass_speeds`: the grids of both mu in one batch of runs, then each bisection
step of both mu in one batch), each run judged as the table judges it: the env's band kept
and no corner of the body past a cone (``ObstacleScenario.body_room``). A law's runs are
its runner's (:class:`PassRunner`): :class:`GainsRunner` for a law of rear gains (one car
after the other, each the env's compiled step under the law's constant ``gains`` action,
:class:`PassRollout`), :class:`FeedbackPassRollout` for the state-feedback law (a batch in
one episode of the native vector env, one car per run). Tuning is lexicographic
(:func:`tune_pass_speed`, the one method of every law here), with
:func:`agents.box.minimize` twice on one budget (:data:`MAXFEV_PER_PARAM` distinct points
per parameter, as every Box law of the project; two thirds for the first phase):

1. from 2WS (all parameters 0: delta_r = 0, the complex's first vertex, so that the tuned
   law never passes slower than 2WS at a tuning mu), maximise
   P(x) = min_mu rho_mu + MEAN_WEIGHT mean_mu rho_mu, rho_mu the pass speed
   relative to 2WS's at tuning mu ``mu`` (:data:`TUNING_MUS`): the worst mu first (the
   target is a gain at every mu), then a gain at one mu where the other holds (bounds
   only);
2. minimise J (the task's cost, the paper's beta and F_yx terms: the env's reward weights)
   averaged over the runs at phase 1's pass speeds, subject to the pass speed at every
   tuning mu being at least phase 1's (the constraint; phase 1's optimum is feasible).

The laws (:data:`TUNINGS`):

- ``box-obstacle``: constant (k1r, k2r), in the gains action space (``k1r_range``,
  ``k2r_range``);
- ``box-scheduled-obstacle``: k1r = c0 + c1 u + c2 u^2, k2r = d0 + d1 u with
  u = (U - 12.5 m/s) / 5 m/s (:data:`SCHEDULE_TERMS`), in the gains action space:
  scheduled on the observed speed U alone, never on mu, so it is the same law in the
  told-mu and the hidden-mu settings;
- ``state-feedback-obstacle``: the state-feedback law of :mod:`agents.state_feedback`
  (delta_r = k1(U) theta_s + k2 dtheta_s/dt + K_beta beta + K_r (r - U kappa), its five
  gains in :data:`agents.state_feedback.BOUNDS`, ``action_mode="delta_r"``), mu never read.

All are tuned at the table's conditions: mu 1.0 and 0.5 (the ends of
``FourWS-ObstacleAvoidanceRandom-v0``'s mu range), lane 3 to the left. The shipped files
(``agents/pretrained/box_obstacle.json``, ``box_scheduled_obstacle.json``,
``state_feedback_obstacle.json``) are written by ``fourws optimize --problem obstacle
--write-baseline`` (``scheduled-obstacle``, ``feedback-obstacle``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Generator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from agents.baselines import BoxTunedPolicy, RearSteerPolicy
from agents.box import minimize
from agents.registry import BASELINES, pretrained_file
from agents.state_feedback import BOUNDS as FEEDBACK_BOUNDS
from agents.state_feedback import PARAMS as FEEDBACK_PARAMS
from agents.state_feedback import StateFeedbackPolicy
from agents.tuning import GAIN_BOUNDS, MAXFEV_PER_PARAM, UNCLIPPED
from fourws_gym.envs import layout

ENV_ID = "FourWS-ObstacleAvoidance-v0"
#: The frictions the laws are tuned at (the pass-speed table's).
TUNING_MUS = (1.0, 0.5)
#: The tuning's pass-speed search: a coarser grid than the table's, the same bisection.
TUNING_GRID_KMH = tuple(float(v) for v in range(20, 101, 5))
TUNING_TOL_KMH = 0.25
#: Weight of the mean relative pass speed in phase 1's objective (the least one weighs 1).
MEAN_WEIGHT = 0.25
#: Share of the budget spent on phase 1 (the pass speed); phase 2 (J) gets the rest.
PHASE1_SHARE = 2.0 / 3.0
#: ``box-scheduled-obstacle``: k = c . terms(u), u = (U - U_CENTRE) / U_SCALE.
U_CENTRE, U_SCALE = 12.5, 5.0
SCHEDULE_TERMS = {"k1r": ("1", "u", "u^2"), "k2r": ("1", "u")}
SCHEDULE_BOUNDS = {
    "k1r": (GAIN_BOUNDS["k1r"], (-0.04, 0.04), (-0.02, 0.02)),
    "k2r": (GAIN_BOUNDS["k2r"], (-0.05, 0.05)),
}
#: The limit-tuned laws' shipped files, as :mod:`agents.registry` lists them.
FILES = {b.name: b.file for b in BASELINES.values() if b.tuned_on == "pass speed"}
#: The observation's heading error (the body criterion's yaw) and its scale.
_E_PSI = layout.OBS_INDEX["e_psi"]
_E_PSI_SCALE = float(layout.OBS_SCALES[_E_PSI])


#: The pass-speed table's search (:mod:`experiments.study.passspeed`): its grid (km/h) and
#: the tolerance of its bisection.
GRID_KMH = tuple(float(v) for v in range(20, 141, 5))
TOL_KMH = 0.25


@dataclass
class PassSpeed:
    """The outcome of a pass-speed search (km/h): ``pass_kmh`` the highest passing speed
    below the first failure (None: the grid's first speed fails), ``fail_kmh`` the lowest
    failing speed (None: the whole grid passes), ``passes_above`` the grid speeds above
    the first failure that pass, ``evaluated`` every speed run and its outcome."""

    pass_kmh: float | None
    fail_kmh: float | None
    passes_above: tuple[float, ...] = ()
    evaluated: dict[float, bool] = field(default_factory=dict, repr=False)


def _checked_grid(grid, tol) -> list[float]:
    grid = [float(v) for v in (GRID_KMH if grid is None else grid)]
    if len(grid) < 1 or any(b <= a for a, b in zip(grid, grid[1:], strict=False)):
        raise ValueError(f"grid must be increasing speeds, got {grid}")
    if not tol > 0:
        raise ValueError(f"tol must be > 0, got {tol!r}")
    return grid


def _search_steps(grid: list[float], tol: float) -> Generator[list[float], list, PassSpeed]:
    """The search of :func:`search` as a generator: it yields the speeds (km/h) to run next
    and is sent their outcomes (pass or fail, in order); it returns the :class:`PassSpeed`."""
    results = yield list(grid)
    ok = dict(zip(grid, (bool(v) for v in results), strict=True))
    first_fail = next((i for i, v in enumerate(grid) if not ok[v]), None)
    if first_fail is None:
        return PassSpeed(grid[-1], None, (), ok)
    above = tuple(v for v in grid[first_fail + 1 :] if ok[v])
    if first_fail == 0:
        return PassSpeed(None, grid[0], above, ok)
    lo, hi = grid[first_fail - 1], grid[first_fail]
    while hi - lo > tol + 1e-9:
        mid = 0.5 * (lo + hi)
        (res,) = yield [mid]
        ok[mid] = bool(res)
        lo, hi = (mid, hi) if res else (lo, mid)
    return PassSpeed(lo, hi, above, ok)


def search(passes: Callable[[list[float]], list[bool]], grid=None,
           tol: float = TOL_KMH) -> PassSpeed:  # fmt: skip
    """The pass speed of ``passes`` (speeds in km/h -> pass or fail, one batch per call):
    the grid (default :data:`GRID_KMH`) in one call, then bisection of the first failure's
    bracket to ``tol``."""
    return search_many(lambda want: {k: passes(v) for k, v in want.items()}, (0,), grid,
                       tol)[0]  # fmt: skip


def search_many(passes: Callable[[dict], dict], keys, grid=None,
                tol: float = TOL_KMH) -> dict[Any, PassSpeed]:  # fmt: skip
    """:func:`search` of each of ``keys`` (the tuning mu, say) in lockstep, one batch of
    every key's runs per round: ``passes({key: speeds}) -> {key: outcomes}`` is called with
    the grid of every key, then with one bisection step of each key still bisecting (the
    same runs, and the same results, as one :func:`search` per key)."""
    grid = _checked_grid(grid, tol)
    steps = {k: _search_steps(grid, tol) for k in keys}
    want = {k: next(g) for k, g in steps.items()}
    found: dict[Any, PassSpeed] = {}
    while want:
        got = passes(want)
        ahead = {}
        for k, speeds in want.items():
            res = list(got[k])
            if len(res) != len(speeds):
                raise ValueError(f"passes gave {len(res)} outcomes for {len(speeds)} speeds "
                                 f"({k!r})")  # fmt: skip
            try:
                ahead[k] = steps[k].send(res)
            except StopIteration as done:
                found[k] = done.value
        want = ahead
    return {k: found[k] for k in keys}


def shipped_file(name: str) -> Path:
    """The shipped file of the limit-tuned law ``name`` (:data:`FILES`)."""
    return pretrained_file(FILES[name])


def schedule_gains(coef: dict[str, list[float]], U) -> tuple[np.ndarray, np.ndarray]:
    """(k1r, k2r) of ``box-scheduled-obstacle`` with coefficients ``coef`` (per gain, in
    :data:`SCHEDULE_TERMS` order) at the observed speed ``U`` (m/s)."""
    u = (np.asarray(U, dtype=np.float64) - U_CENTRE) / U_SCALE
    f = {"1": np.ones_like(u), "u": u, "u^2": u * u}
    out = []
    for gain in ("k1r", "k2r"):
        c = coef[gain]
        if len(c) != len(SCHEDULE_TERMS[gain]):
            raise ValueError(f"{gain} needs {len(SCHEDULE_TERMS[gain])} coefficients "
                             f"({', '.join(SCHEDULE_TERMS[gain])}), got {len(c)}")  # fmt: skip
        out.append(sum(ci * f[t] for ci, t in zip(c, SCHEDULE_TERMS[gain], strict=True)))
    return out[0], out[1]


class PassRollout:
    """Pass-or-fail runs of a rear-steer law on the obstacle avoidance, in the env's
    compiled step (``env_kwargs`` configure the env; the action mode is ``gains``)."""

    def __init__(self, env_id: str = ENV_ID, **env_kwargs):
        self.env = gym.make(env_id, **dict(env_kwargs, action_mode="gains")).unwrapped
        self.scn = self.env.scenario_class(self.env.config, self.env.params)
        self.n_runs = 0

    def action(self, k1r, k2r) -> np.ndarray:
        """The ``gains`` action of (k1r, k2r), as a classical policy sends it (clipped to
        [-1, 1], float32)."""
        a = self.env.config.actuator.gains_to_action(float(k1r), float(k2r))
        return np.clip(np.array(a, dtype=np.float64), -1.0, 1.0).astype(np.float32)

    def run(self, gains_of, kmh: float, mu: float, direction: int = 1) -> dict[str, Any]:
        """One run at entry speed ``kmh`` (km/h): ``gains_of(U) -> (k1r, k2r)``. Returns
        ``passed`` (the band kept and ``body_room`` >= 0), ``band`` (the band kept),
        ``body_room`` (m), ``J`` (the task's cost, mean over the steps), ``max_abs_beta``
        (rad) and ``min_F_yx`` (N)."""
        U = kmh / 3.6
        r = self.env.rollout(self.action(*gains_of(U)),
                             scenario={"speed": U, "mu": mu, "direction": direction},
                             record=("s", "e_y", "e_psi"))  # fmt: skip
        self.n_runs += 1
        sr = r.series
        band = bool(r.truncated)
        room = self.scn.body_room(sr["s"], sr["e_y"], sr["e_psi"], direction)
        return {"passed": band and room >= 0.0, "band": band, "body_room": room,
                "J": r.sum_cost / max(1, r.steps), "max_abs_beta": r.max_abs_beta,
                "min_F_yx": r.min_F_yx}  # fmt: skip

    def pass_speed(self, gains_of, mu: float, grid=TUNING_GRID_KMH, tol=TUNING_TOL_KMH,
                   direction: int = 1):  # fmt: skip
        """The pass speed of ``gains_of`` at ``mu`` by the table's search (:func:`search`)
        and the runs by speed."""
        runs: dict[float, dict] = {}

        def passes(speeds):
            for v in speeds:
                if v not in runs:
                    runs[v] = self.run(gains_of, v, mu, direction)
            return [runs[v]["passed"] for v in speeds]

        return search(passes, grid, tol), runs


def _clipped(k1r, k2r) -> tuple[float, float]:
    """Gains as the action space holds them (the action is clipped to [-1, 1])."""
    (lo1, hi1), (lo2, hi2) = GAIN_BOUNDS["k1r"], GAIN_BOUNDS["k2r"]
    return float(np.clip(k1r, lo1, hi1)), float(np.clip(k2r, lo2, hi2))


class GainsRunner:
    """The runs of a law of rear gains ``gains_of(x, U) -> (k1r, k2r)`` on parameters ``x``
    (the gains clipped to the action range), one car after the other in the compiled loop
    of ``rollout`` (a :class:`PassRollout`): a runner of :func:`tune_pass_speed`."""

    def __init__(self, gains_of, rollout: PassRollout | None = None, direction: int = 1):
        self.gains_of = gains_of
        self.rollout = rollout or PassRollout()
        self.direction = direction

    @property
    def n_runs(self) -> int:
        return self.rollout.n_runs

    def law(self, x):
        """``U -> (k1r, k2r)`` of parameters ``x``."""
        return lambda U: _clipped(*self.gains_of(x, U))

    def run(self, x, cars) -> list[dict[str, Any]]:
        """One run per (speed km/h, mu) of ``cars``: :meth:`PassRollout.run`'s result."""
        f = self.law(x)
        return [self.rollout.run(f, kmh, mu, self.direction) for kmh, mu in cars]


class FeedbackPassRollout:
    """The runs of the state-feedback law (:class:`agents.state_feedback.StateFeedbackPolicy`,
    its gains :data:`agents.state_feedback.PARAMS` in that order) on the obstacle
    avoidance, a batch at once: one car per (speed, mu) in one episode of the native vector
    env of ``env_id`` (``action_mode="delta_r"``, the reward clip at
    :data:`agents.tuning.UNCLIPPED`, ``env_kwargs`` for the rest; a vector env per
    batch size, made on first use), the actions from the law's
    :meth:`~agents.state_feedback.StateFeedbackPolicy.predict` on all the cars'
    observations, one call of the batched step per control step: a runner of
    :func:`tune_pass_speed`.

    Each run is judged as the pass-speed table judges it: the course completed (the env's
    band kept, no spin-out, to the end of the path) and no corner of the body past a cone
    (``ObstacleScenario.body_room`` of the run's ``s``, ``e_y`` and the observed
    ``e_psi``); J is the mean over the run's steps of the reward's cost terms
    (``layout.REWARD_TERMS`` with ``cost``), unclipped: the task's cost, as
    :meth:`PassRollout.run`'s.
    """

    def __init__(self, env_id: str = ENV_ID, direction: int = 1, **env_kwargs):
        self.env_id, self.direction = env_id, int(direction)
        self.env_kwargs = dict(env_kwargs, action_mode="delta_r", term_clip=UNCLIPPED)
        env = gym.make(env_id, **self.env_kwargs).unwrapped
        self.scn = env.scenario_class(env.config, env.params)
        self.policy = StateFeedbackPolicy(env, gains=dict.fromkeys(FEEDBACK_PARAMS, 0.0))
        self.cost_terms = tuple(t.name for t in layout.REWARD_TERMS if t.cost)
        self.envs: dict[int, Any] = {}
        self.n_runs = 0

    def _env(self, n: int):
        if n not in self.envs:
            self.envs[n] = gym.make_vec(self.env_id, num_envs=n,
                                        vectorization_mode="vector_entry_point",
                                        **self.env_kwargs)  # fmt: skip
        return self.envs[n]

    def close(self) -> None:
        for env in self.envs.values():
            env.close()
        self.envs.clear()

    def run(self, x, cars) -> list[dict[str, Any]]:
        """One run per (speed km/h, mu) of ``cars`` under the gains ``x``, all in one
        episode: per run ``passed``, ``band`` (the course completed), ``body_room`` (m,
        +inf where not completed: not computed), ``J`` and ``steps``."""
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (len(FEEDBACK_PARAMS),):
            raise ValueError(f"x must hold the {len(FEEDBACK_PARAMS)} gains "
                             f"{', '.join(FEEDBACK_PARAMS)}, got shape {x.shape}")  # fmt: skip
        if not cars:
            return []
        self.policy.set_gains(dict(zip(FEEDBACK_PARAMS, (float(v) for v in x), strict=True)))
        n = len(cars)
        env = self._env(n)
        scen = [{"speed": kmh / 3.6, "mu": mu, "direction": self.direction} for kmh, mu in cars]
        obs, _ = env.reset(seed=0, options={"scenarios": scen})
        length = np.array([c.length for c in env.unwrapped.courses])
        dt = env.unwrapped.config.vehicle.control_period
        U = np.array([sc["speed"] for sc in scen])
        # (s, e_y, e_psi) of every car at every step: room for the slowest car's path
        tr = np.empty((int(np.max(length / (U * dt))) + 8, 3, n))
        active = np.ones(n, dtype=bool)
        steps, cost, end_s = np.zeros(n, dtype=np.int64), np.zeros(n), np.zeros(n)
        kept = np.zeros(n, dtype=bool)
        k = 0
        while active.any():
            act, _ = self.policy.predict(obs)
            obs, _, term, trunc, info = env.step(act)
            if k == len(tr):
                tr = np.concatenate([tr, np.empty_like(tr)])
            tr[k, 0], tr[k, 1] = info["s"], info["lateral_error"]
            np.multiply(obs[:, _E_PSI], _E_PSI_SCALE, out=tr[k, 2], dtype=np.float64)
            k += 1
            a = active
            steps += a
            np.subtract(cost, sum(info["rewards"][t] for t in self.cost_terms), out=cost,
                        where=a)  # fmt: skip
            done = a & (term | trunc)
            np.copyto(end_s, info["s"], where=done)
            kept |= done & trunc & ~term
            active &= ~done
        self.n_runs += n
        out = []
        for i in range(n):
            band = bool(kept[i] and end_s[i] >= length[i])
            room = math.inf
            if band:
                k = int(steps[i])
                room = self.scn.body_room(tr[:k, 0, i], tr[:k, 1, i], tr[:k, 2, i],
                                          self.direction)  # fmt: skip
            out.append({"passed": band and room >= 0.0, "band": band, "body_room": room,
                        "J": float(cost[i] / max(1, steps[i])),
                        "steps": int(steps[i])})  # fmt: skip
        return out


class PassRunner(Protocol):
    """What :func:`tune_pass_speed` runs a law with (:class:`GainsRunner`,
    :class:`FeedbackPassRollout`): ``run(x, cars)`` one run of the law of parameters ``x``
    per (speed km/h, mu) of ``cars``, each a dict with ``passed`` and ``J``; ``n_runs`` the
    runs so far."""

    n_runs: int

    def run(self, x, cars) -> list[dict[str, Any]]: ...


def law_pass_speeds(runner: PassRunner, x, mus=TUNING_MUS, grid=TUNING_GRID_KMH,
                    tol=TUNING_TOL_KMH, at=None) -> tuple[dict, dict]:  # fmt: skip
    """The pass speed (:class:`PassSpeed`) of the law ``x`` of ``runner`` at each mu of
    ``mus``, by :func:`search_many` (one ``runner.run`` per round: the grid at every mu,
    then the bisection steps of every mu together) and, with ``at`` ({mu: km/h}), J of a
    run at each of those speeds, in the first round's batch. Returns both dicts, by mu."""
    extra = [] if at is None else [(float(at[mu]), mu) for mu in mus]
    J: dict[float, float] = {}

    def passes(want):
        nonlocal extra
        cars = [(v, mu) for mu, speeds in want.items() for v in speeds]
        res = runner.run(x, cars + extra)
        J.update({mu: r["J"] for (_, mu), r in zip(extra, res[len(cars):], strict=True)})
        extra = []
        out, k = {}, 0
        for mu, speeds in want.items():
            out[mu] = [r["passed"] for r in res[k : k + len(speeds)]]
            k += len(speeds)
        return out

    return search_many(passes, mus, grid, tol), J


def tune_pass_speed(runner: PassRunner, bounds, seed: int = 0, maxfev: int | None = None,
                    mus=TUNING_MUS, log=None, grid=TUNING_GRID_KMH,
                    tol=TUNING_TOL_KMH) -> dict[str, Any]:  # fmt: skip
    """The lexicographic tuning of the module docstring of the law of ``runner``
    (:class:`PassRunner`) on parameters ``x`` within ``bounds``, ``x = 0`` being 2WS
    (delta_r = 0); ``maxfev`` distinct points in all (default :data:`MAXFEV_PER_PARAM` per
    parameter), each pass speed searched over ``grid`` to ``tol`` (km/h) at every mu of
    ``mus`` (:func:`law_pass_speeds`). Returns ``x``, the pass speeds (km/h) per tuning mu
    (``pass_kmh``, phase 1's ``phase1_kmh``), 2WS's, ``J``, ``nfev``, each phase's message
    and the runs."""
    maxfev = MAXFEV_PER_PARAM * len(bounds) if maxfev is None else int(maxfev)

    def speeds(x, at=None):
        p, J = law_pass_speeds(runner, x, mus, grid, tol, at)
        kmh = {mu: (p[mu].pass_kmh or 0.0) for mu in mus}
        return kmh, (float(np.mean([J[mu] for mu in mus])) if at is not None else None)

    ref = {mu: p.pass_kmh for mu, p in
           law_pass_speeds(runner, np.zeros(len(bounds)), mus, grid, tol)[0].items()}  # fmt: skip
    if any(v is None for v in ref.values()):
        raise RuntimeError(f"2ws fails at the tuning grid's first speed: {ref}")

    def share(p):
        rho = [p[mu] / ref[mu] for mu in mus]
        return float(min(rho) + MEAN_WEIGHT * np.mean(rho))

    n1 = max(2 * len(bounds) + 1, int(round(PHASE1_SHARE * maxfev)))
    res1 = minimize(lambda x: -share(speeds(x)[0]), bounds, x0=np.zeros(len(bounds)),
                    seed=seed, maxfev=n1)  # fmt: skip
    x1 = np.asarray(res1.x, dtype=float)
    p1, _ = speeds(x1)
    if log:
        log(f"  phase 1 (pass speed): {res1.nfev} points, "
            + ", ".join(f"mu {mu:g} {p1[mu]:.2f} km/h (2ws {ref[mu]:.2f})" for mu in mus))

    def fun(x):
        p, J = speeds(x, at=p1)
        return J, np.array([p[mu] - p1[mu] for mu in mus])

    res2 = minimize(fun, bounds, x0=x1, combined=True, seed=seed + 1,
                    maxfev=max(2 * len(bounds) + 1, maxfev - int(res1.nfev)))  # fmt: skip
    ok2 = res2.constraint_violation == 0.0 and math.isfinite(res2.fun)
    x = np.asarray(res2.x if ok2 else x1, dtype=float)
    p, J = speeds(x, at=p1)
    if log:
        log(f"  phase 2 (J at those speeds): {res2.nfev} points, J {J:.4f} "
            f"(phase 1's {speeds(x1, at=p1)[1]:.4f})")
    return {"x": [float(v) for v in x], "pass_kmh": {f"{mu:g}": p[mu] for mu in mus},
            "phase1_kmh": {f"{mu:g}": p1[mu] for mu in mus},
            "ref_2ws_kmh": {f"{mu:g}": ref[mu] for mu in mus}, "J": J,
            "nfev": int(res1.nfev) + int(res2.nfev),
            "message": [str(res1.message), str(res2.message)], "runs": runner.n_runs}  # fmt: skip


def tune_constant(seed: int = 0, maxfev: int | None = None, log=None,
                  rollout: PassRollout | None = None, **kwargs) -> dict[str, Any]:  # fmt: skip
    """``box-obstacle``: constant (k1r, k2r) by :func:`tune_pass_speed` (``kwargs``: its
    own), run by :class:`GainsRunner` over ``rollout``."""
    bounds = [GAIN_BOUNDS["k1r"], GAIN_BOUNDS["k2r"]]
    runner = GainsRunner(lambda x, U: (x[0], x[1]), rollout)
    r = tune_pass_speed(runner, bounds, seed, maxfev, log=log, **kwargs)
    r["rear"] = {"k1r": r["x"][0], "k2r": r["x"][1]}
    return r


def tune_scheduled(seed: int = 0, maxfev: int | None = None, log=None,
                   rollout: PassRollout | None = None, **kwargs) -> dict[str, Any]:  # fmt: skip
    """``box-scheduled-obstacle``: the coefficients of :data:`SCHEDULE_TERMS` by
    :func:`tune_pass_speed` (``kwargs``: its own), run by :class:`GainsRunner` over
    ``rollout``."""
    n1 = len(SCHEDULE_TERMS["k1r"])
    bounds = [*SCHEDULE_BOUNDS["k1r"], *SCHEDULE_BOUNDS["k2r"]]

    def gains_of(x, U):
        return schedule_gains({"k1r": x[:n1], "k2r": x[n1:]}, U)

    r = tune_pass_speed(GainsRunner(gains_of, rollout), bounds, seed, maxfev, log=log, **kwargs)
    r["coef"] = {"k1r": r["x"][:n1], "k2r": r["x"][n1:]}
    return r


def tune_feedback(seed: int = 0, maxfev: int | None = None, log=None,
                  rollout: FeedbackPassRollout | None = None,
                  **kwargs) -> dict[str, Any]:  # fmt: skip
    """``state-feedback-obstacle``: the five gains of the state-feedback law
    (:data:`agents.state_feedback.PARAMS` in :data:`agents.state_feedback.BOUNDS`) by
    :func:`tune_pass_speed` (``kwargs``: its own), run batched by
    :class:`FeedbackPassRollout` (``rollout``)."""
    bounds = [FEEDBACK_BOUNDS[p] for p in FEEDBACK_PARAMS]
    runner = rollout or FeedbackPassRollout()
    try:
        r = tune_pass_speed(runner, bounds, seed, maxfev, log=log, **kwargs)
    finally:
        if rollout is None:
            runner.close()
    r["gains"] = dict(zip(FEEDBACK_PARAMS, r["x"], strict=True))
    return r


#: The limit-tuned laws' tunings, by name.
TUNINGS = {"box-obstacle": tune_constant, "box-scheduled-obstacle": tune_scheduled,
           "state-feedback-obstacle": tune_feedback}  # fmt: skip


class BoxObstaclePolicy(BoxTunedPolicy):
    """``box-obstacle``: constant rear gains (k1r, k2r) tuned by Box's Complex method for
    the highest pass speed on the ISO 3888-2 obstacle avoidance, J the tie-break
    (:mod:`agents.limit`; ``agents/pretrained/box_obstacle.json``)."""

    name = "box-obstacle"

    def __init__(self, env, gains=None, path=None):
        super().__init__(env, gains, path or shipped_file(self.name))


class BoxScheduledObstaclePolicy(RearSteerPolicy):
    """``box-scheduled-obstacle``: rear gains scheduled on the observed speed U alone
    (:data:`SCHEDULE_TERMS`), tuned as ``box-obstacle``
    (``agents/pretrained/box_scheduled_obstacle.json``). It does not read mu: the same law
    in the told-mu and the hidden-mu settings."""

    name = "box-scheduled-obstacle"

    def __init__(self, env, coef=None, path=None):
        super().__init__(env)
        if coef is None:
            data = json.loads(Path(path or shipped_file(self.name)).read_text())
            coef = data["coef"]
        self.coef = {k: [float(c) for c in v] for k, v in coef.items()}
        for k, v in self.coef.items():
            if not all(math.isfinite(c) for c in v):
                raise ValueError(f"coef[{k!r}] must be finite, got {v!r}")
        schedule_gains(self.coef, 0.0)  # the counts of coefficients

    def gains(self, obs):
        return schedule_gains(self.coef, self._obs(obs, "U"))
