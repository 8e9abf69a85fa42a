"""Validated, nested configuration of the fourws-gym tasks, shared by the single and the
vector env of every scenario.

:class:`EnvConfig` has seven sections: ``vehicle`` (the plant and its integration),
``course`` (the scenario's course and nominal episode; each scenario has its own),
``driver``, ``actuator`` (the agent's action and the rear-steer limits), ``observation``
(what the agent is told), ``reward`` (and the termination thresholds) and
``randomization`` (each scenario its own). The env's
keyword arguments are the fields' names, flat (``gym.make(id, speed=20, driver_lag=0.1)``),
or whole sections as dicts in ``config=`` (``gym.make(id, config={"driver":
{"driver_lag": 0.1}})``); :data:`ALIASES` maps the two flat names that differ from their
field. Each value is checked once, here, with an error naming the field and the rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, make_dataclass
from pathlib import Path

import numpy as np

from .. import kernel as K
from ..checks import boolean, choice, direction_sign, integer, num, pair
from ..params import VehicleParams
from ..tires import TIRES
from . import layout
from .course import DS
from .layout import REWARD_CONFIG_FIELDS, REWARD_NAMES, REWARD_TERMS

_DEG = math.pi / 180.0
G = 9.81

#: Physical limits of the scenario values, shared by the env arguments and reset options.
SPEED_LIMITS = (1.0, 60.0)  # m/s: below 1 m/s the slip angles and beta = atan(V/U) degenerate
RADIUS_LIMITS = (10.0, 10_000.0)  # m: the path buffer grows with R (0.5 m samples)
MU_LIMITS = (0.05, 1.5)  # road friction: 1.5 is beyond dry asphalt with racing tyres


def speed_and_mu(U, mu, where="") -> tuple[float, float]:
    """The physical limits of a scenario's speed U (m/s) and road friction mu."""
    return num(f"{where}speed", U, *SPEED_LIMITS), num(f"{where}mu", mu, *MU_LIMITS)


def feasible(a_y, mu, limit, where="", what="this course") -> None:
    """ValueError unless the steady lateral acceleration ``a_y`` <= ``limit`` mu g."""
    if a_y > limit * mu * G:
        raise ValueError(
            f"{where}speed^2 x curvature = {a_y:.3g} m/s^2 exceeds what the road can carry "
            f"({limit:g} mu g = {limit * mu * G:.3g}): no car makes {what}"
        )


# --- sections ------------------------------------------------------------------------------
class _Section:
    """A frozen dataclass section: ``check()`` validates every field."""

    def check(self):  # pragma: no cover - every section overrides it
        raise NotImplementedError


@dataclass(frozen=True)
class VehicleConfig(_Section):
    """The plant: model, car, tyre and integration.

    ``name`` (flat argument ``vehicle``): a shipped car or a vehicle file
    (:meth:`VehicleParams.from_name`); ``params`` a :class:`VehicleParams` instead.
    """

    model: str = "III"
    tire: str = "magic"
    name: str = "reference"
    params: VehicleParams | None = None
    n_newton: int = 1
    dt: float = 0.005
    control_period: float = 0.05

    def check(self):
        choice("model", self.model, K.MODELS)
        choice("tire", self.tire, tuple(TIRES))
        if not isinstance(self.name, str | Path):
            raise TypeError(f"vehicle must be a shipped name or a file path, got {self.name!r}")
        if self.params is not None and not isinstance(self.params, VehicleParams):
            raise TypeError(f"params must be a VehicleParams, got {type(self.params).__name__}")
        integer("n_newton", self.n_newton, 1)
        num("dt", self.dt, 0.0, 0.05, lo_open=True)
        num("control_period", self.control_period, 0.0, 1.0, lo_open=True)
        ratio = self.control_period / self.dt
        if abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ValueError(
                f"control_period must be a whole multiple of dt, got {self.control_period} / "
                f"{self.dt} = {ratio:.6g}"
            )

    @property
    def n_sub(self) -> int:
        return int(round(self.control_period / self.dt))

    def build(self) -> VehicleParams:
        if self.params is not None:
            return self.params
        if self.name == "reference":
            return VehicleParams.reference(self.tire)
        return VehicleParams.from_name(self.name, tire=self.tire)


@dataclass(frozen=True)
class DriverConfig(_Section):
    """The driver model steering the front wheels (``kind``: flat argument ``driver``)."""

    kind: str = "tracking"
    k1f: float | None = None
    k2f: float = 0.0
    preview_time: float = 0.3
    driver_omega: float = 1.3
    driver_zeta: float = 0.9
    driver_lag: float = 0.1

    def check(self, control_period=0.05):
        choice("driver", self.kind, layout.DRIVERS)
        if self.k1f is not None:
            num("k1f", self.k1f, 0.0, lo_open=True)
        num("k2f", self.k2f)
        num("preview_time", self.preview_time, 0.0)
        num("driver_omega", self.driver_omega, 0.0, 10.0, lo_open=True)
        num("driver_zeta", self.driver_zeta, 0.0, 5.0, lo_open=True)
        num("driver_lag", self.driver_lag, control_period, 5.0)


@dataclass(frozen=True)
class ActuatorConfig(_Section):
    """The agent's action (``action_mode``) and the rear-steer actuator's limits."""

    action_mode: str = "gains"
    k1r_range: tuple = (-0.0625, 0.0625)
    k2r_range: tuple = (-0.1, 0.1)
    delta_r_max_deg: float = 5.0
    delta_r_rate_deg: float = 30.0

    def check(self):
        choice("action_mode", self.action_mode, ("gains", "delta_r"))
        pair("k1r_range", self.k1r_range)
        pair("k2r_range", self.k2r_range)
        num("delta_r_max_deg", self.delta_r_max_deg, 0.0, 30.0, lo_open=True)
        num("delta_r_rate_deg", self.delta_r_rate_deg, 0.0, lo_open=True)

    def gains_to_action(self, k1r, k2r):
        """The ``gains`` action that gives rear gains (k1r, k2r): the inverse of the compiled
        step's linear map of [-1, 1] onto ``k1r_range`` and ``k2r_range`` (unclipped: the env
        clips actions to [-1, 1]). The one gain -> action mapping (classical laws, tuning)."""
        (lo1, hi1), (lo2, hi2) = self.k1r_range, self.k2r_range
        a0 = 2.0 * (k1r - lo1) / (hi1 - lo1) - 1.0 if hi1 > lo1 else 0.0 * k1r
        a1 = 2.0 * (k2r - lo2) / (hi2 - lo2) - 1.0 if hi2 > lo2 else 0.0 * k2r
        return a0, a1


@dataclass(frozen=True)
class ObservationConfig(_Section):
    """What the agent is told: the information setting, shared by every scenario.

    ``observe_mu`` (default True, the "told mu" setting): the observation's ``mu`` entry is
    the scenario's road friction. With False (the "hidden mu" setting) it is the constant
    :data:`fourws_gym.envs.layout.MU_NOMINAL` (1.0, a dry road) for every scenario and
    step, so the agent sees only what on-board sensors and a sideslip estimator give; the
    road's mu still varies per scenario and along the road (the friction patches),
    unannounced. The plant is the same in both settings: only the observation differs.

    Its own section rather than a field of ``course`` (each scenario's, about the road) or
    ``actuator`` (the agent's action): it is neither the road nor the action, and it is
    the one section that settings of the agent's information belong to.
    """

    observe_mu: bool = True

    def check(self):
        boolean("observe_mu", self.observe_mu)


def _check_reward(self):
    weights = [f"w_{name}" for name in REWARD_NAMES]
    for name in weights:
        num(name, getattr(self, name), 0.0, 1e6)  # (bounded: every reward stays finite)
    if sum(getattr(self, name) for name in weights) <= 0:
        raise ValueError("reward weights must not all be zero")
    for name in (*(f for t in REWARD_TERMS for f, _ in t.fields), "term_clip"):
        num(name, getattr(self, name), 0.0, lo_open=True)
    num("beta_max_deg", self.beta_max_deg, 0.0, 90.0, lo_open=True, hi_open=True)


#: Reward weights and scales, and the termination thresholds (MODEL.md §9): the fields of
#: :data:`fourws_gym.envs.layout.REWARD_CONFIG_FIELDS` (a weight ``w_<term>`` per reward
#: term, the terms' scales, ``term_clip`` and ``beta_max_deg``), generated from the terms.
RewardConfig = make_dataclass(
    "RewardConfig", [(n, "float", dflt) for n, dflt in REWARD_CONFIG_FIELDS], bases=(_Section,),
    frozen=True, namespace={"check": _check_reward, "__module__": __name__},
)  # fmt: skip
RewardConfig.__doc__ = (
    "Reward weights and scales, and the termination thresholds (MODEL.md §9): "
    + ", ".join(f"``{n}`` = {d:g}" for n, d in REWARD_CONFIG_FIELDS) + "."
)


@dataclass(frozen=True)
class CourseConfig(_Section):
    """Fields every scenario's course section has; a scenario subclasses it with its own.

    ``speed`` (m/s) and ``mu`` are the nominal episode's; ``direction`` the manoeuvre's
    side; ``band`` the default half-width of the tolerance band (m); ``preview_distances``
    where the observation reads the path's curvature ahead (m); ``road_mu_factor`` the
    road's mu as a factor on the scenario's mu, for robustness tests.
    """

    speed: float = 25.0
    mu: float = 1.0
    direction: str | int = "left"
    band: float = 1.5
    preview_distances: tuple = (10.0, 25.0)
    road_mu_factor: float = 1.0

    def check(self):
        speed_and_mu(self.speed, self.mu)
        direction_sign("direction", self.direction)
        num("band", self.band, 0.0, lo_open=True)
        pd = pair("preview_distances", self.preview_distances, 0.0)
        if pd[0] == pd[1]:
            raise ValueError("preview_distances must be two different distances")
        num("road_mu_factor", self.road_mu_factor, 0.0, 2.0, lo_open=True)


@dataclass(frozen=True)
class LaneCourseConfig(CourseConfig):
    """The fields of an ISO 3888 lane course (the lane change's and the obstacle
    avoidance's: lanes 1, 3 and 5 joined by two S-curves): ``overlap`` (m) of each S-curve
    into the lanes it joins, ``clothoid`` (m) the length of each of its clothoids,
    ``run_up`` / ``run_out`` (m) of straight before lane 1 and after lane 5. A course sets
    its bounds of the first two (:meth:`overlap_range`, :meth:`clothoid_max`)."""

    overlap: float = 0.0
    clothoid: float = 2.0
    run_up: float = 20.0
    run_out: float = 20.0

    def overlap_range(self) -> tuple[float, float]:  # pragma: no cover - abstract
        raise NotImplementedError

    def clothoid_max(self) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    def check(self):
        super().check()
        num("overlap", self.overlap, *self.overlap_range())
        num("clothoid", self.clothoid, 0.1, self.clothoid_max())
        num("run_up", self.run_up, 0.0)
        num("run_out", self.run_out, 0.0)


@dataclass(frozen=True)
class RandomConfig(_Section):
    """Fields every scenario's randomisation section has: ``randomize`` draws each episode's
    speed and mu uniformly over the ranges (rejecting draws whose steady lateral acceleration
    exceeds ``max_lateral_acc`` mu g, mu on the course's slipperiest friction patch: by
    default 0.9 mu g, up to the adhesion limit; ``Scenario.demand``), and its side with
    ``randomize_direction``. With ``limit_share`` > 0, that share of the draws (each
    decided by one more number from the rng) is also rejected until its demand exceeds
    ``limit_demand``: a training distribution weighted toward the limit (on the curve,
    ``limit_share=0.25`` puts about a third of the draws above 0.75 mu g, as in the study's
    test sets); 0 (the default) draws as before, number for number. A scenario may override
    the rule (the obstacle avoidance draws without rejection, and refuses ``limit_share``)."""

    randomize: bool = False
    speed_range: tuple = (15.0, 35.0)
    mu_range: tuple = (0.5, 1.0)
    max_lateral_acc: float = 0.9
    randomize_direction: bool = True
    limit_share: float = 0.0
    limit_demand: float = 0.75

    def check(self):
        boolean("randomize", self.randomize)
        boolean("randomize_direction", self.randomize_direction)
        pair("speed_range", self.speed_range, *SPEED_LIMITS)
        pair("mu_range", self.mu_range, *MU_LIMITS)
        num("max_lateral_acc", self.max_lateral_acc, 0.0, 1.0, lo_open=True)
        num("limit_share", self.limit_share, 0.0, 1.0)
        num("limit_demand", self.limit_demand, 0.0, 1.0, lo_open=True)
        if self.limit_share > 0 and not self.limit_demand < self.max_lateral_acc:
            raise ValueError(f"limit_demand must be < max_lateral_acc where limit_share > 0 "
                             f"(no draw lies between them), got limit_demand = "
                             f"{self.limit_demand!r}, max_lateral_acc = "
                             f"{self.max_lateral_acc!r}")  # fmt: skip


#: Flat argument names that differ from their field's name: flat name -> (section, field).
ALIASES = {"vehicle": ("vehicle", "name"), "driver": ("driver", "kind")}
SECTIONS = ("vehicle", "course", "driver", "actuator", "observation", "reward",
            "randomization")  # fmt: skip


@dataclass(frozen=True)
class EnvConfig:
    """Every setting of a fourws-gym env, in seven sections (module doc)."""

    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    course: CourseConfig = field(default_factory=CourseConfig)
    driver: DriverConfig = field(default_factory=DriverConfig)
    actuator: ActuatorConfig = field(default_factory=ActuatorConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    randomization: RandomConfig = field(default_factory=RandomConfig)

    def __post_init__(self):
        for name in SECTIONS:
            if name != "driver":
                getattr(self, name).check()
        self.driver.check(self.vehicle.control_period)

    @classmethod
    def from_kwargs(cls, course_cls=CourseConfig, random_cls=RandomConfig, config=None,
                    **kwargs) -> EnvConfig:  # fmt: skip
        """Build from flat keyword arguments and/or ``config`` (a dict of section dicts, or
        an EnvConfig); flat arguments override ``config``. ``course_cls`` / ``random_cls``
        are the scenario's own sections."""
        classes = {"vehicle": VehicleConfig, "course": course_cls, "driver": DriverConfig,
                   "actuator": ActuatorConfig, "observation": ObservationConfig,
                   "reward": RewardConfig,
                   "randomization": random_cls}  # fmt: skip
        values: dict[str, dict] = {name: {} for name in SECTIONS}
        if isinstance(config, EnvConfig):
            for name in SECTIONS:
                sec = getattr(config, name)
                values[name] = {f.name: getattr(sec, f.name) for f in fields(sec)}
        elif config is not None:
            if not isinstance(config, dict):
                raise TypeError(f"config must be a dict of sections or an EnvConfig, got "
                                f"{type(config).__name__}")  # fmt: skip
            for name, sec in config.items():
                if name not in classes:
                    raise ValueError(f"config has no section {name!r}; sections: {SECTIONS}")
                if not isinstance(sec, dict):
                    raise TypeError(f"config[{name!r}] must be a dict, got {sec!r}")
                known = {f.name for f in fields(classes[name])}
                bad = sorted(set(sec) - known)
                if bad:
                    raise TypeError(f"unknown field(s) of config[{name!r}]: {', '.join(bad)}; "
                                    f"its fields: {', '.join(sorted(known))}")  # fmt: skip
                values[name].update(sec)
        place = {f.name: (name, f.name) for name, c in classes.items() for f in fields(c)}
        place.update(ALIASES)
        for flat in ("name", "kind"):  # only reachable through their aliases
            place.pop(flat, None)
        if kwargs.get("params") is not None and "tire" in kwargs:
            raise ValueError(
                "pass either params (a VehicleParams, whose tyres are used) or tire, not both; "
                "for another tyre on your car, build the VehicleParams with it"
            )
        unknown = sorted(k for k in kwargs if k not in place)
        if unknown:
            hint = _moved(unknown[0])
            raise TypeError(f"unknown env argument(s): {', '.join(unknown)}{hint}")
        for k, v in kwargs.items():
            sec, name = place[k]
            values[sec][name] = v
        return cls(**{name: classes[name](**values[name]) for name in SECTIONS})

    def with_values(self, **kwargs) -> EnvConfig:
        """A copy with flat arguments changed (same scenario sections)."""
        return EnvConfig.from_kwargs(type(self.course), type(self.randomization), config=self,
                                     **kwargs)  # fmt: skip

    def flat(self) -> dict:
        """Every field as a flat argument (inverse of :meth:`from_kwargs`)."""
        out = {}
        inverse = {v: k for k, v in ALIASES.items()}
        for name in SECTIONS:
            sec = getattr(self, name)
            for f in fields(sec):
                out[inverse.get((name, f.name), f.name)] = getattr(sec, f.name)
        return out

    # --- derived --------------------------------------------------------------------------
    def pack(self, params: VehicleParams) -> np.ndarray:
        """The compiled configuration vector ``C`` (layout.C_* layout)."""
        v, d, a, r, c = self.vehicle, self.driver, self.actuator, self.reward, self.course
        C = np.zeros(layout.N_C)
        C[layout.C_MODEL] = K.MODELS[v.model]
        C[layout.C_DT] = v.dt
        C[layout.C_NSUB] = v.n_sub
        C[layout.C_MODE] = layout.MODE_GAINS if a.action_mode == "gains" else layout.MODE_DELTA_R
        C[layout.C_DRIVER] = layout.DRIVERS.index(d.kind)
        C[layout.C_K1F] = 1.0 / params.steering_ratio if d.k1f is None else d.k1f
        C[layout.C_K2F] = d.k2f
        C[layout.C_NSTEER] = params.steering_ratio
        C[layout.C_WB] = params.L
        C[layout.C_TPREV] = d.preview_time
        C[layout.C_DRV_OMEGA], C[layout.C_DRV_ZETA] = d.driver_omega, d.driver_zeta
        C[layout.C_DRV_LAG] = d.driver_lag
        C[layout.C_DFMAX] = params.delta_f_max
        C[layout.C_DRMAX] = a.delta_r_max_deg * _DEG
        C[layout.C_DRRATE] = a.delta_r_rate_deg * _DEG
        C[layout.C_K1R_LO], C[layout.C_K1R_HI] = a.k1r_range
        C[layout.C_K2R_LO], C[layout.C_K2R_HI] = a.k2r_range
        for t in REWARD_TERMS:  # (layout.REWARD_TERMS: a weight and a scale each)
            C[layout.C_INDEX[f"w_{t.name}"]] = getattr(r, f"w_{t.name}")
            C[layout.C_INDEX[f"{t.name}_scale"]] = t.scale(self)
        C[layout.C_CLIP] = r.term_clip
        C[layout.C_BANDCHK] = 1.0
        C[layout.C_BMAX] = r.beta_max_deg * _DEG
        C[layout.C_PREV1], C[layout.C_PREV2] = c.preview_distances
        C[layout.C_DS] = DS  # (every course's sampling step)
        C[layout.C_TMAX] = max(params.t_f, params.t_r)
        C[layout.C_MUROAD] = c.road_mu_factor
        C[layout.C_OBSMU] = 1.0 if self.observation.observe_mu else 0.0
        return C


def _moved(name: str) -> str:
    """A hint for a misspelt argument: the closest field name."""
    import difflib

    sections = (VehicleConfig, DriverConfig, ActuatorConfig, ObservationConfig, RewardConfig,
                CourseConfig, RandomConfig)  # fmt: skip
    names = [f.name for c in sections for f in fields(c)] + list(ALIASES)
    close = difflib.get_close_matches(name, names, n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


__all__ = [
    "EnvConfig", "VehicleConfig", "CourseConfig", "DriverConfig", "ActuatorConfig",
    "ObservationConfig", "RewardConfig", "RandomConfig", "ALIASES", "num", "boolean",
    "integer", "choice", "pair", "direction_sign", "speed_and_mu", "feasible",
]  # fmt: skip
