"""The headroom over the oracle: how far below ``box-oracle``'s J rear steering gets on a
scenario when everything about it is known and the rear steer may vary along the path.

On each scenario, with ``box-oracle``'s constant gains (k1r, k2r) for it
(:meth:`agents.baselines.BoxOraclePolicy.gains_for`), the action follows the path::

    mode "gains":    a(s) = a_oracle + D(s)                      (action_mode="gains")
    mode "delta_r":  delta_r(s) = k1r theta_s + k2r dtheta_s     (action_mode="delta_r",
                                  + D(s) delta_r_max              any rear angle)

D piecewise linear in the arc length s, :data:`KNOTS` knots per action from the path's
start to its end (action units; the actuator's angle and rate limits apply as for every
controller). In mode "gains" D = 0 is the oracle's very run; in mode "delta_r" it is the
oracle's law through the rear angle. The oracle's own run is a candidate in either mode, so
the result is never above the oracle's J.

The search is the cross-entropy method: per scenario a population of D (the best so far
always among them), the next one drawn around the mean and spread of its best quarter;
every scenario's population is driven at once in one :class:`agents.tuning.BatchRollout`,
with the margin rule of every tuning as the constraint
(:func:`agents.tuning.band_constraints`: the whole path driven, band - margin - abs(e_y)
>= 0 at every step). A candidate that breaks it ranks below every one that keeps it. All
randomness comes from ``seed``.

What this measures: with full knowledge, rear steering reaches at least this far below
the oracle, so where it is about nothing the oracle's J is what control can reach on that
scenario. It is a point found, not the optimum: another parametrisation, more knots or a
larger budget could go lower. Nothing here is an agent's information: it is a measurement
of the task, beside the study's controllers (``fourws headroom``,
:mod:`experiments.headroom`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from .tuning import BatchRollout, band_constraints, violation

#: Knots per gain along the path.
KNOTS = 12
#: Candidates per scenario and generation (the best quarter of them, the elites, is what the
#: next draw follows), generations.
POPULATION = 24
GENERATIONS = 60
#: The first spread of D and its floor (action units: the gains' range is [-1, 1]).
SIGMA0 = 0.15
SIGMA_MIN = 0.005
#: What the profile adds to (``search(mode=...)``): ``"gains"``, the oracle's gains action
#: (D = 0 is the oracle's very run); ``"delta_r"``, the rear angle of the oracle's law from
#: the observation (delta_r = k1r theta_s + k2r dtheta_s + D(s) delta_r_max: any rear angle
#: along the path).
MODES = ("gains", "delta_r")
#: The rank of a candidate that breaks the margin rule: above every J.
_INFEASIBLE = 1e6


@dataclass
class Headroom:
    """One scenario's result: the oracle's gains (k1r, k2r) and J, and the best profile
    found (``d``: (2, KNOTS), action units) with its J; ``oracle_ok`` / ``ok``: whether each
    keeps the margin rule over the whole path. Where the oracle finds no constant gains
    that keep it, ``oracle_ok`` is False, its J NaN, and the search starts from 2WS."""

    scenario: dict
    gains: np.ndarray
    j_oracle: float
    oracle_ok: bool
    j_best: float
    ok: bool
    d: np.ndarray

    @property
    def delta(self) -> float:
        """J of the best profile relative to the oracle's (NaN unless both keep the rule)."""
        if not (self.ok and self.oracle_ok):
            return float("nan")
        return self.j_best / self.j_oracle - 1.0


def oracle_gains(scenarios: list[dict], env_id: str) -> np.ndarray:
    """``box-oracle``'s constant rear gains (k1r, k2r) for each scenario: (n, 2); NaN where
    no constant gains keep the margin rule (an oracle failure)."""
    from .baselines import BoxOraclePolicy

    env = gym.make(env_id)
    rows = []
    try:
        oracle = BoxOraclePolicy(env)
        for sc in scenarios:
            try:
                rows.append(oracle.gains_for(sc))
            except RuntimeError:  # no in-band gains
                rows.append((math.nan, math.nan))
    finally:
        env.close()
    return np.array(rows, dtype=np.float64)


def oracle_runs(scenarios: list[dict], env_id: str, a0: np.ndarray):
    """(J, keeps the margin rule) of ``box-oracle``'s constant gains actions ``a0`` on each
    scenario, in ``action_mode="gains"``."""
    roll = BatchRollout(scenarios, env_id, action_mode="gains")
    runs = roll.drive(lambda obs, s: a0)
    roll.env.close()
    ok = np.array([violation(band_constraints([m])) == 0.0 for m in runs])
    return np.array([m.cost for m in runs]), ok


def profile(d: np.ndarray, frac: np.ndarray) -> np.ndarray:
    """D at the path fractions ``frac`` (m,) of the knot values ``d`` (m, 2, K): (m, 2)."""
    k = d.shape[-1]
    x = np.clip(frac, 0.0, 1.0) * (k - 1)
    lo = np.minimum(np.floor(x).astype(np.int64), k - 2)
    w = (x - lo)[:, None]
    rows = np.arange(d.shape[0])
    return d[rows, :, lo] * (1.0 - w) + d[rows, :, lo + 1] * w


def search(scenarios: list[dict], env_id: str, seed: int = 0, knots: int = KNOTS,
           population: int = POPULATION, elites: int | None = None,
           generations: int = GENERATIONS,
           gains: np.ndarray | None = None, mode: str = "gains") -> list[Headroom]:  # fmt: skip
    """The search of the module doc on ``scenarios`` of ``env_id`` (a nominal env's id; the
    randomised ranges' path buffer is used); randomness from ``seed`` alone."""
    elites = max(1, population // 4) if elites is None else elites
    if not 1 <= elites <= population or knots < 2 or generations < 1:
        raise ValueError(f"need 1 <= elites <= population, knots >= 2, generations >= 1; got "
                         f"elites {elites}, population {population}, knots {knots}, "
                         f"generations {generations}")  # fmt: skip
    if mode not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    n, p = len(scenarios), population
    k = oracle_gains(scenarios, env_id) if gains is None else np.asarray(gains, dtype=float)
    found = np.isfinite(k).all(axis=1)
    k = np.where(found[:, None], k, 0.0)  # an oracle failure: the search starts from 2WS
    from .baselines import RearSteerPolicy

    cars = [sc for sc in scenarios for _ in range(p)]
    roll = BatchRollout(cars, env_id, action_mode=mode)
    a0 = np.array([roll.env.unwrapped.config.actuator.gains_to_action(*g) for g in k])
    j_oracle, oracle_ok = oracle_runs(scenarios, env_id, a0)
    j_oracle, oracle_ok = np.where(found, j_oracle, np.nan), oracle_ok & found
    length = roll.lengths()
    law = RearSteerPolicy(roll.env)  # the oracle's gains in the env's action mode (eq 44)
    k1r, k2r = np.repeat(k, p, axis=0).T
    rng = np.random.default_rng(seed)
    mean = np.zeros((n, 2, knots))
    sigma = np.full((n, 2, knots), SIGMA0)
    best_d = np.zeros((n, 2, knots))
    best_key = np.full(n, np.inf)
    best_j = np.full(n, np.nan)
    for _ in range(generations):
        d = mean[:, None] + sigma[:, None] * rng.standard_normal((n, p, 2, knots))
        d[:, 0] = best_d  # (D = 0, the oracle, in the first generation)
        flat = d.reshape(n * p, 2, knots)

        def act_of(obs, s, flat=flat):
            return np.clip(law.raw_actions(obs, k1r, k2r) + profile(flat, s / length), -1, 1)

        runs = roll.drive(act_of)
        j = np.array([m.cost for m in runs]).reshape(n, p)
        viol = np.array([violation(band_constraints([m])) for m in runs]).reshape(n, p)
        key = np.where(viol == 0.0, j, _INFEASIBLE + viol)
        i_best = np.argmin(key, axis=1)
        better = key[np.arange(n), i_best] < best_key
        best_key = np.where(better, key[np.arange(n), i_best], best_key)
        best_j = np.where(better, j[np.arange(n), i_best], best_j)
        best_d[better] = d[np.flatnonzero(better), i_best[better]]
        top = np.argsort(key, axis=1, kind="stable")[:, :elites]
        e = d[np.arange(n)[:, None], top]  # (n, elites, 2, knots)
        mean = e.mean(axis=1)
        sigma = np.maximum(e.std(axis=1), SIGMA_MIN)
    roll.env.close()
    ok = best_key < _INFEASIBLE
    # the oracle's own run is a candidate too (in mode "delta_r", D = 0 is its law through
    # the rear angle, not its very run): the result is never above it
    keep = oracle_ok & (~ok | (j_oracle <= best_j))
    best_j, ok = np.where(keep, j_oracle, best_j), ok | keep
    best_d[keep] = 0.0
    return [Headroom(dict(sc), k[i], float(j_oracle[i]), bool(oracle_ok[i]),
                     float(best_j[i]), bool(ok[i]), best_d[i])
            for i, sc in enumerate(scenarios)]  # fmt: skip
