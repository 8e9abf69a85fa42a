"""Per-episode metrics of the curve task, as pure functions of the per-step ``info`` arrays.

One control step of length ``dt`` (the env's ``control_period``, 50 ms) gives one sample
``x_k`` of each quantity, taken at the end of the step (what ``info`` reports). Time
integrals and time shares use the rectangle rule over those samples: ``int f dt = sum f_k dt``
and "share of time" = share of samples. (The env's own ``episode_rms_beta`` and
``episode_drag_work`` integrate over every RK4 sub-step, so they differ slightly.)

- ``rms_beta`` = sqrt(mean(beta_k^2)) (rad), ``max_abs_beta`` = max |beta_k|
- ``frac_fyx_neg`` = share of samples with F_yx < 0; ``mean_fyx_neg`` = mean of F_yx over
  those samples (N, NaN when there are none)
- ``drag_work`` = sum max(0, -F_yx_k) U_k dt (J): the work done against the tyres' drag
- ``cost`` = J, the task's cost: mean over the samples of w_beta (beta_k / beta_0)^2 +
  w_drag max(0, -F_yx_k) / F_0 (the env's reward weights and scales, unclipped;
  :func:`task_cost`)
- ``max_abs_e_y`` = max |e_y| (m); ``band_exit`` = the episode ended with ``"band_exit"``;
  ``completed`` = the car reached the end of the path (no termination)
- ``return`` = sum of the rewards; ``length`` = number of steps; ``time`` = length * dt (s)
- ``rear_rate_rms`` (when the rear steer angle is given) = sqrt(mean((delta_r_k -
  delta_r_{k-1})^2)) (rad per control step): the rear steer's chatter (:func:`step_rate_rms`)
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

#: Metric names, in table order.
METRICS = (
    "cost",
    "rms_beta",
    "max_abs_beta",
    "frac_fyx_neg",
    "mean_fyx_neg",
    "drag_work",
    "max_abs_e_y",
    "band_exit",
    "completed",
    "return",
    "length",
    "time",
)


#: Column names with units, for files (``episodes.csv``).
UNITS = {
    "rms_beta": "rms_beta_rad",
    "max_abs_beta": "max_abs_beta_rad",
    "frac_fyx_neg": "share_fyx_neg",
    "mean_fyx_neg": "mean_fyx_neg_N",
    "drag_work": "drag_work_J",
    "max_abs_e_y": "max_abs_e_y_m",
    "time": "time_s",
    "length": "length_steps",
    "rear_rate_rms": "rear_rate_rms_rad",
}
#: The metric of the rear steer angle's per-step change (:func:`episode_metrics`'s
#: ``delta_r``).
RATE_METRIC = "rear_rate_rms"


def _arr(x) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    return a


def rms(x) -> float:
    """Root mean square of the samples (0 for none)."""
    a = _arr(x)
    return float(np.sqrt(np.mean(a * a))) if a.size else 0.0


def step_rate_rms(x) -> float:
    """RMS of the per-step change of the samples, sqrt(mean((x_k - x_{k-1})^2)) (0 for
    fewer than two samples)."""
    a = _arr(x)
    return rms(np.diff(a)) if a.size > 1 else 0.0


def max_abs(x) -> float:
    a = _arr(x)
    return float(np.max(np.abs(a))) if a.size else 0.0


def frac_negative(x) -> float:
    """Share of samples below zero."""
    a = _arr(x)
    return float(np.mean(a < 0.0)) if a.size else 0.0


def mean_negative(x) -> float:
    """Mean over the samples below zero (NaN when there are none)."""
    a = _arr(x)
    neg = a[a < 0.0]
    return float(neg.mean()) if neg.size else math.nan


def drag_work(F_yx, speed, dt: float) -> float:
    """sum_k max(0, -F_yx_k) U_k dt (J); ``speed`` is a scalar or one value per sample."""
    f = _arr(F_yx)
    u = np.broadcast_to(np.asarray(speed, dtype=np.float64), f.shape)
    return float(np.sum(np.maximum(0.0, -f) * u) * dt)


def cost_weights(config) -> dict[str, float]:
    """The weights and scales of the task's cost J from an env's :class:`EnvConfig`."""
    r = config.reward
    return {
        "w_beta": float(r.w_beta),
        "beta_scale": math.radians(r.beta_scale_deg),
        "w_drag": float(r.w_drag),
        "drag_scale": float(r.drag_scale),
    }


def task_cost(beta, F_yx, w_beta: float, beta_scale: float, w_drag: float,
              drag_scale: float) -> float:  # fmt: skip
    """J = mean_k [w_beta (beta_k / beta_scale)^2 + w_drag max(0, -F_yx_k) / drag_scale]
    (0 for no samples): the cost the controllers are judged on."""
    b, f = _arr(beta), _arr(F_yx)
    if not b.size:
        return 0.0
    drag = np.maximum(0.0, -f) / drag_scale
    return float(np.mean(w_beta * (b / beta_scale) ** 2 + w_drag * drag))


def episode_metrics(
    beta,
    F_yx,
    lateral_error,
    rewards,
    speed,
    dt: float,
    termination: str = "",
    weights: Mapping[str, float] | None = None,
    completed: bool | None = None,
    delta_r=None,
) -> dict[str, float]:
    """Every metric of one episode from its per-step arrays (see the module docstring).
    ``weights`` are those of :func:`cost_weights` (the env's defaults when omitted);
    ``completed`` defaults to "no termination"; ``delta_r`` (the rear steer angle, rad, one
    value per step) adds :data:`RATE_METRIC`."""
    n = _arr(beta).size
    if not (_arr(F_yx).size == _arr(lateral_error).size == _arr(rewards).size == n):
        raise ValueError("beta, F_yx, lateral_error and rewards must have one value per step")
    if delta_r is not None and _arr(delta_r).size != n:
        raise ValueError("delta_r must have one value per step")
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt!r}")
    if weights is None:
        from fourws_gym.envs.config import EnvConfig

        weights = cost_weights(EnvConfig())
    w = dict(weights)
    return {
        "cost": task_cost(beta, F_yx, **w),
        "rms_beta": rms(beta),
        "max_abs_beta": max_abs(beta),
        "frac_fyx_neg": frac_negative(F_yx),
        "mean_fyx_neg": mean_negative(F_yx),
        "drag_work": drag_work(F_yx, speed, dt),
        "max_abs_e_y": max_abs(lateral_error),
        "band_exit": bool(termination == "band_exit"),
        "completed": bool(termination == "") if completed is None else bool(completed),
        "return": float(np.sum(_arr(rewards))),
        "length": int(n),
        "time": float(n * dt),
        **({} if delta_r is None else {RATE_METRIC: step_rate_rms(delta_r)}),
    }


def summarize(rows: Iterable[Mapping], keys: Sequence[str] = METRICS) -> dict[str, float]:
    """Mean of each metric over episodes (``band_exit``, ``completed``: the count; NaNs
    ignored);
    ``n`` = number of episodes."""
    rows = list(rows)
    out: dict[str, float] = {"n": len(rows)}
    for k in keys:
        v = np.array([float(r[k]) for r in rows], dtype=np.float64)
        if k in ("band_exit", "completed"):
            out[k] = float(v.sum())
        else:
            finite = v[np.isfinite(v)]
            out[k] = float(finite.mean()) if finite.size else math.nan
    return out


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof=1; 0 for one value), NaNs ignored;
    (NaN, NaN) when empty."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if not v.size:
        return math.nan, math.nan
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0


def relative_change(new: float, ref: float) -> float:
    """(new - ref) / |ref| (NaN when ref is 0)."""
    return (new - ref) / abs(ref) if ref else math.nan
