"""The state-feedback rear-steer law of production 4WS, Box-tuned per scenario family.

The law (the structure of production rear-steer systems: a speed-dependent feedforward of
the steering wheel, plus sideslip and yaw-rate feedback)::

    delta_r = k1(U) theta_s + k2 dtheta_s/dt + K_beta beta + K_r (r - U kappa)
    k1(U)   = k1_0 + k1_u u,          u = (U - 25 m/s) / 10 m/s

with theta_s, dtheta_s/dt the steering wheel's angle and rate (eq 43's inputs), beta the
sideslip, r the yaw rate and U kappa the yaw rate of the path at the car (kappa: the path's
curvature there). Every quantity is read from the observation, entry times its scale
(``fourws_gym.envs.layout.OBS_FIELDS`` / ``OBS_SCALES``: ``theta_s``, ``dtheta_s``, ``beta``,
``r``, ``U``, ``kappa``), the same observation the agents get; mu is never read, so the law
is the same in the told-mu and the hidden-mu setting. It acts through
``action_mode="delta_r"``: ``action[0] = delta_r / delta_r_max_deg``, clipped to [-1, 1]
(the actuator's angle and rate limits then apply, as for every controller).

The five gains (:data:`PARAMS`, in :data:`BOUNDS`) are tuned by :func:`tune_state_feedback`
as every classical baseline is (:mod:`agents.tuning`): Box's Complex method
(:func:`agents.tuning.tune_runs`) on the task's cost J, mean over a family's training
scenarios, with band-keeping on each as the constraint
(:func:`agents.tuning.band_constraints`), at most
``MAXFEV_PER_PARAM * 5`` evaluations. Each evaluation drives every training scenario at
once in the native vector env (:class:`FeedbackRollout`), the law computed by
:meth:`StateFeedbackPolicy.predict` from the env's observations.

Shipped gains: ``agents/pretrained/state_feedback.json`` (the curve's),
``state_feedback_lanechange.json``, ``state_feedback_splitmu.json``, written by
``fourws optimize --problem baseline --controller <name> --write-baseline``; and
``state_feedback_obstacle.json`` (``state-feedback-obstacle``), the same law tuned for the
pass speed on the ISO 3888-2 obstacle avoidance (:mod:`agents.limit`), written by
``fourws optimize --problem feedback-obstacle --write-baseline``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from fourws_gym.envs import layout

from .baselines import RearSteerPolicy
from .registry import pretrained_file
from .tuning import (
    GAIN_BOUNDS,
    MAXFEV_PER_PARAM,
    BatchRollout,
    RunMetrics,
    tune_runs,
)

#: The law's gains, in this order.
PARAMS = ("k1_0", "k1_u", "k2", "K_beta", "K_r")
#: Search box of the gains: k1_0 and k2 in the agents' gain ranges (``k1r_range``,
#: ``k2r_range``), k1_u as the scheduled law's U term; K_beta (rad/rad) and K_r (s) such
#: that a sideslip of 1 deg or a yaw-rate error of 0.09 rad/s alone reaches the 5 deg limit.
BOUNDS = {
    "k1_0": GAIN_BOUNDS["k1r"],
    "k1_u": (-0.04, 0.04),
    "k2": GAIN_BOUNDS["k2r"],
    "K_beta": (-5.0, 5.0),
    "K_r": (-1.0, 1.0),
}
#: The observation entries the law reads, and their scales.
_LAW = np.array([layout.OBS_INDEX[k] for k in ("theta_s", "dtheta_s", "beta", "r", "U", "kappa")])
_LAW_SCALES = layout.OBS_SCALES[_LAW]


def check_gains(gains: dict[str, Any]) -> np.ndarray:
    """The gains of :data:`PARAMS` as an array (in that order); ValueError naming a missing,
    unknown or non-finite one."""
    if not isinstance(gains, dict):
        raise TypeError(f"gains must be a dict of {', '.join(PARAMS)}, got {gains!r}")
    missing = [p for p in PARAMS if p not in gains]
    unknown = [k for k in gains if k not in PARAMS]
    if missing or unknown:
        raise ValueError(f"gains need exactly {', '.join(PARAMS)}; missing "
                         f"{missing or 'none'}, unknown {unknown or 'none'}")  # fmt: skip
    out = np.array([float(gains[p]) for p in PARAMS])
    bad = [p for p, v in zip(PARAMS, out, strict=True) if not math.isfinite(v)]
    if bad:
        raise ValueError(f"gains must be finite: {', '.join(bad)} = "
                         f"{', '.join(str(gains[p]) for p in bad)}")  # fmt: skip
    return out


class StateFeedbackPolicy(RearSteerPolicy):
    """delta_r = k1(U) theta_s + k2 dtheta_s/dt + K_beta beta + K_r (r - U kappa) from the
    observation (module doc), in an env of ``action_mode="delta_r"``.

    ``StateFeedbackPolicy(env)`` loads the curve's shipped gains
    (``agents/pretrained/state_feedback.json``), ``path=`` another file, ``gains=`` a dict
    of :data:`PARAMS`.
    """

    name = "state-feedback"
    FILE = "state_feedback.json"

    def __init__(self, env, gains: dict | None = None, path=None):
        super().__init__(env)
        mode = self._act.action_mode
        if mode != "delta_r":
            raise ValueError(f"{self.name} acts through action_mode='delta_r' (its law is "
                             f"not one of rear gains); the env has action_mode={mode!r}: "
                             "make it with action_mode='delta_r'")  # fmt: skip
        if gains is None:
            gains = json.loads(Path(path or pretrained_file(self.FILE)).read_text())["gains"]
        self.set_gains(gains)

    def set_gains(self, gains: dict) -> None:
        """Use ``gains`` (a dict of :data:`PARAMS`) from now on."""
        self.k = check_gains(gains)
        self.gains_dict = dict(zip(PARAMS, (float(v) for v in self.k), strict=True))

    def gains(self, obs):
        raise TypeError(f"{self.name} is not a law of rear gains (k1r, k2r): use predict")

    def delta_r(self, obs: np.ndarray) -> np.ndarray:
        """The law's rear angle (rad) for each observation of ``obs`` (..., N_OBS)."""
        k1_0, k1_u, k2, k_beta, k_r = self.k
        o = obs[..., _LAW] * _LAW_SCALES  # theta_s, dtheta_s, beta, r, U, kappa
        theta, dtheta, beta, r, U, kappa = np.moveaxis(o, -1, 0)
        k1 = k1_0 + k1_u * ((U - 25.0) / 10.0)
        return k1 * theta + k2 * dtheta + k_beta * beta + k_r * (r - U * kappa)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation, dtype=np.float64)
        if obs.shape[-1:] != (layout.N_OBS,):
            raise ValueError(f"observation must have {layout.N_OBS} entries, got shape "
                             f"{obs.shape}")  # fmt: skip
        dr = self.delta_r(obs)
        act = np.stack([dr / self._dr_max, np.zeros_like(dr)], axis=-1)
        return np.clip(act, -1.0, 1.0).astype(np.float32), state


class FeedbackRollout(BatchRollout):
    """The state-feedback law on ``scenarios``, all at once (:class:`agents.tuning.BatchRollout`
    of ``env_id`` in ``action_mode="delta_r"``, ``env_kwargs`` for the rest), the actions
    from :meth:`StateFeedbackPolicy.predict` on the cars' observations; :meth:`run` gives
    one :class:`agents.tuning.RunMetrics` per scenario."""

    def __init__(self, scenarios: list[dict], env_id: str = "FourWS-Curve-v0", **env_kwargs):
        super().__init__(scenarios, env_id, **dict(env_kwargs, action_mode="delta_r"))
        self.policy = StateFeedbackPolicy(self.env, gains=dict.fromkeys(PARAMS, 0.0))

    def run(self, gains: dict) -> list[RunMetrics]:
        """One episode of every scenario under the law of ``gains``."""
        self.policy.set_gains(gains)
        return self.drive(lambda obs, s: self.policy.predict(obs)[0])


def tune_state_feedback(scenarios: list[dict], seed: int = 0, maxfev: int | None = None,
                        env_id: str = "FourWS-Curve-v0", **env_kwargs) -> dict:  # fmt: skip
    """The law's gains tuned on ``scenarios`` (a family's training scenarios) in ``env_id``
    (module doc): :func:`agents.tuning.tune_runs`'s result with ``"gains"`` (a dict of
    :data:`PARAMS`) and ``"scenarios"``; budget :data:`MAXFEV_PER_PARAM` per gain."""
    roll = FeedbackRollout(scenarios, env_id, **env_kwargs)
    bounds = [BOUNDS[p] for p in PARAMS]
    maxfev = MAXFEV_PER_PARAM * len(PARAMS) if maxfev is None else maxfev
    r = tune_runs(lambda x: roll.run(dict(zip(PARAMS, x, strict=True))), bounds, seed, maxfev)
    if r["success"]:
        r["gains"] = dict(zip(PARAMS, r["x"], strict=True))
    r["scenarios"] = roll.scenarios
    return r
