"""Open-loop simulation of Models I, II and III: :func:`simulate` and :class:`SimResult`."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import kernel as K
from .checks import num
from .compiled import stepper
from .params import VehicleParams


@dataclass(frozen=True)
class SimResult:
    """Time series of one run; every array has one entry per time in ``t``.

    Per-wheel arrays (``alpha``, ``Fz``, ``Fy``) have shape (n, 4), wheels 1 FL, 2 FR,
    3 RL, 4 RR. ``beta`` is atan(V/U); ``a_y`` = dV/dt + U r; ``F_yx`` is eq (22);
    ``F_traction`` the drive force of eq (18); ``lift_off`` is True where a wheel load
    reached zero (Model III, clamped there).
    """

    model: str
    speed: float
    t: np.ndarray
    V: np.ndarray
    p: np.ndarray
    r: np.ndarray
    phi: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    psi: np.ndarray
    beta: np.ndarray
    a_y: np.ndarray
    F_yx: np.ndarray
    sum_Fy: np.ndarray
    sum_Mz: np.ndarray
    F_traction: np.ndarray
    alpha: np.ndarray
    Fz: np.ndarray
    Fy: np.ndarray
    lift_off: np.ndarray
    delta_f: np.ndarray
    delta_r: np.ndarray

    def as_dict(self) -> dict[str, np.ndarray]:
        """Scalar series by name (per-wheel arrays split as ``alpha_1`` ... ``Fy_4``)."""
        out = {}
        for name in ("t", "V", "p", "r", "phi", "X", "Y", "psi", "beta", "a_y", "F_yx",
                     "sum_Fy", "sum_Mz", "F_traction", "delta_f", "delta_r"):  # fmt: skip
            out[name] = getattr(self, name)
        for name in ("alpha", "Fz", "Fy"):
            for j in range(4):
                out[f"{name}_{j + 1}"] = getattr(self, name)[:, j]
        out["lift_off"] = self.lift_off.astype(float)
        return out


def _positive_finite(name, value):
    return num(name, value, 0.0, lo_open=True)


def _run_arguments(params, model, speed, mu) -> tuple[float, float]:
    """The arguments :func:`simulate` and :func:`derivatives` share, checked: the vehicle,
    the model's name, and the speed U (m/s) and road friction mu returned as floats."""
    if not isinstance(params, VehicleParams):
        raise TypeError(f"params must be a VehicleParams, got {type(params).__name__}")
    if model not in K.MODELS:
        raise ValueError(f"model must be one of {sorted(K.MODELS)}, got {model!r}")
    return _positive_finite("speed", speed), _positive_finite("mu", mu)


def _sample(name, signal, times):
    """Evaluate a steer input (constant or callable of time) at ``times``."""
    if callable(signal):
        try:
            vals = np.asarray(signal(times), dtype=np.float64)
            if vals.shape != times.shape:
                raise TypeError
        except (TypeError, ValueError):
            vals = np.empty(times.size)
            for i, t in enumerate(times.ravel()):
                v = signal(float(t))
                if np.ndim(v) != 0 or isinstance(v, bool | str | bytes):
                    raise TypeError(
                        f"{name}(t) must return one number for a time t (or an array shaped "
                        f"like an array of times), got {v!r} at t = {t:.6g} s"
                    ) from None
                vals[i] = float(v)
            vals = vals.reshape(times.shape)
    else:
        if isinstance(signal, bool) or not isinstance(signal, int | float | np.floating):
            raise TypeError(f"{name} must be a number or a callable of time, got {signal!r}")
        vals = np.full(times.shape, float(signal))
    bad = ~np.isfinite(vals)
    if bad.any():
        t_bad = times[bad].flat[0]
        raise ValueError(f"{name} is not finite at t = {t_bad:.6g} s")
    big = np.abs(vals) > STEER_LIMIT
    if big.any():
        raise ValueError(
            f"{name} must stay within +-{STEER_LIMIT:.4f} rad (90 deg) of straight ahead, got "
            f"{vals[big].flat[0]!r} at t = {times[big].flat[0]:.6g} s"
        )
    return vals


def _state(name, value):
    """The state vector (``kernel.STATE_FIELDS`` order) from a mapping or a sequence."""
    if isinstance(value, dict):
        unknown = set(value) - set(K.STATE_FIELDS)
        if unknown:
            raise ValueError(f"unknown {name} field(s) {sorted(unknown)}; use {K.STATE_FIELDS}")
        for k, v in value.items():
            if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
                raise TypeError(f"{name}[{k!r}] must be a real number, got {v!r}")
        value = [value.get(k, 0.0) for k in K.STATE_FIELDS]
    try:
        x = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        x = None
    if x is None or x.shape != (K.N_STATE,) or not np.all(np.isfinite(x)):
        raise ValueError(
            f"{name} must be {K.N_STATE} finite values {K.STATE_FIELDS}, got {value!r}"
        )
    return x


def _steer_value(name, value) -> float:
    """One steer angle (rad) for :func:`derivatives`: a real number, finite, within limits."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise TypeError(f"{name} must be a number (rad), got {value!r}")
    return float(_sample(name, float(value), np.zeros(1))[0])


#: Largest |steer angle| (rad) a wheel can take: a quarter turn.
STEER_LIMIT = math.pi / 2
#: RK4's stability bound on the real axis is |lambda| dt < 2.785; keep a margin.
RK4_STABLE = 2.5
#: Largest RK4 step (s) accepted at any speed: the roll mode (~10 rad/s) and the yaw
#: transients need a few steps per tenth of a second to be resolved.
DT_MAX = 0.05
#: Most RK4 steps of one run (about 300 bytes of arrays each: 0.6 GB at the limit).
MAX_STEPS = 2_000_000


def max_stable_dt(params: VehicleParams, speed: float) -> float:
    """The largest RK4 step (s) for which the fastest linear tyre mode of the car at speed U
    stays stable: lambda ~ (C_F + C_R) / (m U) + (a^2 C_F + b^2 C_R) / (I_z U) (the lateral
    and yaw damping of Model I), dt <= 2.5 / lambda, and never above ``DT_MAX``."""
    p = params
    lam = (p.C_F + p.C_R) / (p.m * speed) + (p.a**2 * p.C_F + p.b**2 * p.C_R) / (p.I_z * speed)
    return min(DT_MAX, RK4_STABLE / lam)


def simulate(
    params: VehicleParams,
    model: str = "III",
    speed: float = 25.0,
    delta_f=0.0,
    delta_r=0.0,
    t_end: float = 5.0,
    dt: float = 0.005,
    mu: float = 1.0,
    x0=None,
) -> SimResult:
    """Integrate Model I, II or III with classical RK4 at a constant forward speed.

    Parameters
    ----------
    params : the vehicle.
    model : "I" (linear bicycle, eqs 1-6), "II" (3-DOF, axle tyres, eqs 10-17) or "III"
        (3-DOF, four wheels with weight transfer, eqs 18-42).
    speed : forward speed U (m/s), constant.
    delta_f, delta_r : wheel steer angles (rad), constants or callables of time (a callable
        may take a numpy array of times). For the paper's Model II use
        ``delta_r = k * delta_f`` (eq 17), e.g. with :func:`zero_sideslip_ratio`.
    t_end : duration (s), >= 0.  dt : RK4 step (s), > 0 and at most
        :func:`max_stable_dt` (0.05 s, less below 5 m/s); t_end is rounded to whole steps,
        at most :data:`MAX_STEPS` of them.
        Steer angles must stay within +-pi/2 rad.
    mu : road friction coefficient, > 0.
    x0 : initial state (V, p, r, phi, X, Y, psi), a sequence or a mapping by name, zeros
        by default.
    """
    U, mu = _run_arguments(params, model, speed, mu)
    h = _positive_finite("dt", dt)
    h_max = max_stable_dt(params, U)
    if h > h_max:
        raise ValueError(
            f"dt = {h!r} s is too large for RK4 at speed {U:.4g} m/s: the car's fastest tyre "
            f"mode needs dt <= {h_max:.3g} s (max_stable_dt)"
        )
    if isinstance(t_end, bool) or not isinstance(t_end, int | float | np.floating):
        raise TypeError(f"t_end must be a real number, got {t_end!r}")
    if not math.isfinite(t_end) or t_end < 0:
        raise ValueError(f"t_end must be finite and >= 0, got {t_end!r}")
    n = int(round(t_end / h))
    if n > MAX_STEPS:
        raise ValueError(
            f"t_end / dt = {t_end!r} / {h!r} = {n} steps exceeds MAX_STEPS = {MAX_STEPS} (the "
            "series are kept in memory): shorten t_end or split the run (x0 = its last state)"
        )
    x = np.zeros(K.N_STATE) if x0 is None else _state("x0", x0)
    t = np.arange(n + 1) * h
    stage_t = t[:-1, None] + np.array([0.0, 0.5, 1.0]) * h
    DF = _sample("delta_f", delta_f, stage_t)
    DR = _sample("delta_r", delta_r, stage_t)
    df0 = _sample("delta_f", delta_f, np.zeros(1))[0]
    dr0 = _sample("delta_r", delta_r, np.zeros(1))[0]
    XS = np.empty((n + 1, K.N_STATE))
    O = np.empty((n + 1, K.N_OUT))
    # (ahead-of-time compiled where the install built it: fourws_gym.compiled; it reads aligned
    # C-ordered float64 arrays, unchecked, as a signal's own array, a broadcast or
    # transposed one say, need not be)
    DF, DR = (np.require(v, np.float64, ("C", "A")) for v in (DF, DR))
    stepper.integrate(K.MODELS[model], x, df0, dr0, DF, DR, U, mu, K.pack_params(params), h, XS, O)
    bad = ~np.all(np.isfinite(XS), axis=1)
    if bad.any():
        raise ValueError(
            f"the integration diverged at t = {t[np.argmax(bad)]:.6g} s (non-finite state); "
            "reduce dt or the steer input"
        )
    return SimResult(
        model=model,
        speed=U,
        t=t,
        V=XS[:, K.S_V], p=XS[:, K.S_P], r=XS[:, K.S_R], phi=XS[:, K.S_PHI],
        X=XS[:, K.S_X], Y=XS[:, K.S_Y], psi=XS[:, K.S_PSI],
        beta=O[:, K.O_BETA], a_y=O[:, K.O_AY], F_yx=O[:, K.O_FYX],
        sum_Fy=O[:, K.O_SFY], sum_Mz=O[:, K.O_SMZ], F_traction=O[:, K.O_FTRAC],
        alpha=O[:, K.O_ALPHA : K.O_ALPHA + 4], Fz=O[:, K.O_FZ : K.O_FZ + 4],
        Fy=O[:, K.O_FY : K.O_FY + 4], lift_off=O[:, K.O_LIFT] > 0.5,
        delta_f=np.concatenate([[df0], DF[:, 2]]), delta_r=np.concatenate([[dr0], DR[:, 2]]),
    )  # fmt: skip


def derivatives(
    params: VehicleParams,
    state,
    delta_f: float,
    delta_r: float = 0.0,
    speed: float = 25.0,
    model: str = "III",
    mu: float = 1.0,
    n_newton: int = 1,
) -> tuple[dict[str, float], dict[str, float]]:
    """Right-hand side of Model I, II or III at one state: ``(d/dt state, outputs)``.

    ``state`` is a mapping with the keys of ``kernel.STATE_FIELDS`` (missing keys are 0)
    or a sequence in that order. Returns the time derivative of every state field and the
    outputs of ``kernel.OUTPUT_FIELDS`` (beta, a_y, F_yx, Sum F_y, Sum M_z, per-wheel slip
    angles, loads and forces, traction force, lift-off flag), both by name. This is the
    compiled kernel's own right-hand side (the one RK4 integrates), for inspection.
    """
    U, mu = _run_arguments(params, model, speed, mu)
    x = _state("state", state)
    df = _steer_value("delta_f", delta_f)
    dr = _steer_value("delta_r", delta_r)
    if isinstance(n_newton, bool):
        raise TypeError(f"n_newton must be an integer >= 1, got {n_newton!r}")
    W, out = np.zeros((5, K.N_STATE)), np.empty(K.N_OUT)
    K.rhs_at(K.MODELS[model], x, df, dr, U, mu, K.pack_params(params, n_newton), W, out)
    dx = {name: float(W[0, i]) for i, name in enumerate(K.STATE_FIELDS)}
    return dx, {name: float(out[i]) for i, name in enumerate(K.OUTPUT_FIELDS)}
