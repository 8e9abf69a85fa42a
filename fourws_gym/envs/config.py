"""Validated configuration of the curve task, shared by the single and the vector env."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from .. import kernel as K
from ..params import VehicleParams
from . import core
from .path import CurvePath

_DEG = math.pi / 180.0


def _num(name, v, lo=None, hi=None, lo_open=False, hi_open=False):
    if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
        raise TypeError(f"{name} must be a real number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v!r}")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise ValueError(f"{name} must be {'>' if lo_open else '>='} {lo}, got {v!r}")
    if hi is not None and (v > hi or (hi_open and v == hi)):
        raise ValueError(f"{name} must be {'<' if hi_open else '<='} {hi}, got {v!r}")
    return v


#: Physical limits of the scenario values, shared by the env arguments and reset options.
SPEED_LIMITS = (1.0, 60.0)  # m/s: below 1 m/s the slip angles and beta = atan(V/U) degenerate
RADIUS_LIMITS = (10.0, 10_000.0)  # m: the path buffer grows with R (0.5 m samples)
MU_LIMITS = (0.05, 1.5)  # road friction: 1.5 is beyond dry asphalt with racing tyres
G = 9.81


def _bool(name, v):
    if not isinstance(v, bool | np.bool_):
        raise TypeError(f"{name} must be True or False, got {v!r}")
    return bool(v)


def _int(name, v, lo=None):
    if isinstance(v, bool | np.bool_) or not isinstance(v, int | np.integer):
        raise TypeError(f"{name} must be an integer, got {v!r}")
    if lo is not None and v < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
    return int(v)


def direction_sign(name, v) -> int:
    """+1 for "left" or 1, -1 for "right" or -1; anything else raises ValueError."""
    if isinstance(v, str) and v in ("left", "right"):
        return 1 if v == "left" else -1
    if not isinstance(v, bool | np.bool_) and isinstance(v, int | np.integer) and v in (1, -1):
        return int(v)
    raise ValueError(f"{name} must be 'left', 'right', 1 or -1, got {v!r}")


def check_scenario(U, R, mu, where="") -> tuple[float, float, float]:
    """Validate one scenario (speed U, radius R, mu): the physical limits and the curve's
    feasibility U^2 / R <= 1.2 mu g. ``where`` prefixes the field names."""
    U = _num(f"{where}speed", U, *SPEED_LIMITS)
    R = _num(f"{where}radius", R, *RADIUS_LIMITS)
    mu = _num(f"{where}mu", mu, *MU_LIMITS)
    if U * U / R > 1.2 * mu * G:
        raise ValueError(
            f"{where}speed^2 / {where}radius = {U * U / R:.3g} m/s^2 exceeds what the road can "
            f"carry (1.2 {where}mu g = {1.2 * mu * G:.3g}): no car makes this curve"
        )
    return U, R, mu


def _range(name, v, lo, hi):
    if not (isinstance(v, tuple | list) and len(v) == 2):
        raise TypeError(f"{name} must be a (low, high) pair, got {v!r}")
    a = _num(f"{name}[0]", v[0], lo, hi)
    b = _num(f"{name}[1]", v[1], lo, hi)
    if a > b:
        raise ValueError(f"{name} must have low <= high, got {v!r}")
    return (a, b)


@dataclass(frozen=True)
class CurveConfig:
    """Every setting of ``FourWS-Curve-v0``; the env's keyword arguments (see its docstring).

    Units: SI, angles in degrees where the name says ``_deg``.
    """

    model: str = "III"
    tire: str = "magic"
    params: VehicleParams | None = None
    speed: float = 25.0
    radius: float = 100.0
    mu: float = 1.0
    direction: str | int = "left"
    arc_angle_deg: float = 90.0
    entry: float = 30.0
    transition: float = 30.0
    exit_transition: float = 0.0
    exit: float = 0.0
    dt: float = 0.005
    control_period: float = 0.05
    n_newton: int = 1
    driver: str = "tracking"
    k1f: float | None = None
    k2f: float = 0.0
    preview_time: float = 0.3
    driver_omega: float = 1.3
    driver_zeta: float = 0.9
    driver_lag: float = 0.1
    action_mode: str = "gains"
    k1r_range: tuple = (-0.0625, 0.0625)
    k2r_range: tuple = (-0.1, 0.1)
    delta_r_max_deg: float = 5.0
    delta_r_rate_deg: float = 30.0
    w_beta: float = 1.0
    w_drag: float = 0.5
    w_error: float = 0.0
    w_rate: float = 0.05
    beta_scale_deg: float = 2.0
    drag_scale: float = 500.0
    term_clip: float = 4.0
    band: float = 1.5
    beta_max_deg: float = 20.0
    preview_distances: tuple = (10.0, 25.0)
    road_mu_factor: float = 1.0
    randomize: bool = False
    speed_range: tuple = (15.0, 35.0)
    radius_range: tuple = (60.0, 250.0)
    mu_range: tuple = (0.5, 1.0)
    max_lateral_acc: float = 0.75
    randomize_direction: bool = True
    extra: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        if self.extra:
            raise TypeError(f"unknown env argument(s): {', '.join(sorted(self.extra))}")
        choices = {
            "model": ("I", "II", "III"),
            "tire": ("magic", "calspan", "linear"),
            "driver": core.DRIVERS,
            "action_mode": ("gains", "delta_r"),
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if self.params is not None and not isinstance(self.params, VehicleParams):
            raise TypeError(f"params must be a VehicleParams, got {type(self.params).__name__}")
        direction_sign("direction", self.direction)
        check_scenario(self.speed, self.radius, self.mu)
        _bool("randomize", self.randomize)
        _bool("randomize_direction", self.randomize_direction)
        _num("arc_angle_deg", self.arc_angle_deg, 0.0, 360.0, lo_open=True)
        for name in ("entry", "transition", "exit_transition", "exit", "k2f", "preview_time"):
            _num(name, getattr(self, name), 0.0 if name != "k2f" else None)
        _num("dt", self.dt, 0.0, 0.05, lo_open=True)
        _num("control_period", self.control_period, 0.0, 1.0, lo_open=True)
        ratio = self.control_period / self.dt
        if abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ValueError(
                f"control_period must be a whole multiple of dt, got {self.control_period} / "
                f"{self.dt} = {ratio:.6g}"
            )
        _int("n_newton", self.n_newton, 1)
        if self.k1f is not None:
            _num("k1f", self.k1f, 0.0, lo_open=True)
        _num("driver_omega", self.driver_omega, 0.0, 10.0, lo_open=True)
        _num("driver_zeta", self.driver_zeta, 0.0, 5.0, lo_open=True)
        _num("driver_lag", self.driver_lag, self.control_period, 5.0)
        _range("k1r_range", self.k1r_range, None, None)
        _range("k2r_range", self.k2r_range, None, None)
        _num("delta_r_max_deg", self.delta_r_max_deg, 0.0, 30.0, lo_open=True)
        _num("delta_r_rate_deg", self.delta_r_rate_deg, 0.0, lo_open=True)
        for name in ("w_beta", "w_drag", "w_error", "w_rate"):
            _num(name, getattr(self, name), 0.0)
        if self.w_beta + self.w_drag + self.w_error + self.w_rate <= 0:
            raise ValueError("reward weights must not all be zero")
        _num("beta_scale_deg", self.beta_scale_deg, 0.0, lo_open=True)
        _num("drag_scale", self.drag_scale, 0.0, lo_open=True)
        _num("term_clip", self.term_clip, 0.0, lo_open=True)
        _num("band", self.band, 0.0, lo_open=True)
        _num("beta_max_deg", self.beta_max_deg, 0.0, 90.0, lo_open=True, hi_open=True)
        pd = _range("preview_distances", self.preview_distances, 0.0, None)
        if pd[0] == pd[1]:
            raise ValueError("preview_distances must be two different distances")
        _num("road_mu_factor", self.road_mu_factor, 0.0, 2.0, lo_open=True)
        _range("speed_range", self.speed_range, *SPEED_LIMITS)
        _range("radius_range", self.radius_range, *RADIUS_LIMITS)
        _range("mu_range", self.mu_range, *MU_LIMITS)
        _num("max_lateral_acc", self.max_lateral_acc, 0.0, 1.0, lo_open=True)

    @classmethod
    def from_kwargs(cls, **kwargs) -> CurveConfig:
        names = {f.name for f in fields(cls)} - {"extra"}
        if "params" in kwargs and "tire" in kwargs:
            raise ValueError(
                "pass either params (a VehicleParams, whose tyres are used) or tire, not both; "
                "for another tyre on your car, build the VehicleParams with it"
            )
        known = {k: v for k, v in kwargs.items() if k in names}
        extra = {k: v for k, v in kwargs.items() if k not in names}
        return cls(**known, extra=extra)

    # --- derived --------------------------------------------------------------------------
    def vehicle(self) -> VehicleParams:
        return self.params if self.params is not None else VehicleParams.reference(self.tire)

    @property
    def n_sub(self) -> int:
        return int(round(self.control_period / self.dt))

    def path(self, radius=None, direction=None) -> CurvePath:
        return CurvePath(
            radius=self.radius if radius is None else radius,
            arc_angle=self.arc_angle_deg * _DEG,
            entry=self.entry,
            transition=self.transition,
            exit_transition=self.exit_transition,
            exit=self.exit,
            direction=direction_sign(
                "direction", self.direction if direction is None else direction
            ),
        )

    def path_capacity(self) -> int:
        r_max = max(self.radius, self.radius_range[1]) if self.randomize else self.radius
        return self.path(radius=r_max).capacity()

    def pack(self, params: VehicleParams) -> np.ndarray:
        """The compiled configuration vector ``C`` (core.C_* layout)."""
        C = np.zeros(core.N_C)
        C[core.C_MODEL] = K.MODELS[self.model]
        C[core.C_DT] = self.dt
        C[core.C_NSUB] = self.n_sub
        C[core.C_MODE] = core.MODE_GAINS if self.action_mode == "gains" else core.MODE_DELTA_R
        C[core.C_DRIVER] = core.DRIVERS.index(self.driver)
        C[core.C_K1F] = 1.0 / params.steering_ratio if self.k1f is None else self.k1f
        C[core.C_K2F] = self.k2f
        C[core.C_NSTEER] = params.steering_ratio
        C[core.C_WB] = params.L
        C[core.C_TPREV] = self.preview_time
        C[core.C_DRV_OMEGA], C[core.C_DRV_ZETA] = self.driver_omega, self.driver_zeta
        C[core.C_DRV_LAG] = self.driver_lag
        C[core.C_DFMAX] = 1.066  # MODEL.md §6 steer limit of the reference car
        C[core.C_DRMAX] = self.delta_r_max_deg * _DEG
        C[core.C_DRRATE] = self.delta_r_rate_deg * _DEG
        C[core.C_K1R_LO], C[core.C_K1R_HI] = self.k1r_range
        C[core.C_K2R_LO], C[core.C_K2R_HI] = self.k2r_range
        C[core.C_WBETA], C[core.C_WDRAG] = self.w_beta, self.w_drag
        C[core.C_WERR], C[core.C_WRATE] = self.w_error, self.w_rate
        C[core.C_BSCALE] = self.beta_scale_deg * _DEG
        C[core.C_FSCALE] = self.drag_scale
        C[core.C_RSCALE] = self.delta_r_rate_deg * _DEG * self.control_period
        C[core.C_CLIP] = self.term_clip
        C[core.C_BAND] = self.band
        C[core.C_BMAX] = self.beta_max_deg * _DEG
        C[core.C_PREV1], C[core.C_PREV2] = self.preview_distances
        C[core.C_DS] = self.path().ds
        C[core.C_TMAX] = max(params.t_f, params.t_r)
        C[core.C_MUROAD] = self.road_mu_factor
        return C

    def draw_scenario(self, rng: np.random.Generator | None):
        """(U, R, mu, direction) for one episode: nominal, or drawn from ``rng``.

        Randomised draws are uniform over the ranges and rejected until the steady lateral
        acceleration U^2 / R is at most ``max_lateral_acc * mu * g`` (physically feasible).
        """
        d = direction_sign("direction", self.direction)
        if not self.randomize:
            return self.speed, self.radius, self.mu, d
        for _ in range(1000):
            U = rng.uniform(*self.speed_range)
            R = rng.uniform(*self.radius_range)
            mu = rng.uniform(*self.mu_range)
            if U * U / R <= self.max_lateral_acc * mu * G:
                if self.randomize_direction:
                    d = 1 if rng.random() < 0.5 else -1
                return U, R, mu, d
        raise ValueError(
            "randomisation ranges admit no scenario with U^2/R <= max_lateral_acc mu g: "
            f"speed_range={self.speed_range}, radius_range={self.radius_range}, "
            f"mu_range={self.mu_range}"
        )
