"""What a scenario is: a course family, its nominal episode and its randomisation.

A scenario file (``curve.py``, ``lane_change.py``, ...) subclasses :class:`Scenario` with
its own configuration sections (:class:`~fourws_gym.envs.config.CourseConfig`,
:class:`~fourws_gym.envs.config.RandomConfig` subclasses), says how to build the course
of an episode from a scenario dict and how to draw one, defines its env class (a
:class:`~fourws_gym.envs.base.FourWSEnv` with its docstring) and is registered with one
entry in :mod:`fourws_gym.envs`. Everything else (the compiled step, observation,
reward, info, rendering, vector env, SB3 adapter) is shared.

A scenario dict always has ``speed`` (m/s), ``mu`` and ``direction`` (+1 left, -1 right),
plus the scenario's own keys (the curve's ``radius``, say); ``reset(options=...)``
accepts any subset of them.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from .config import (
    CourseConfig,
    EnvConfig,
    G,
    RandomConfig,
    direction_sign,
    feasible,
    speed_and_mu,
)
from .course import Course


class Scenario:
    """Base class of the scenarios (module doc). Subclasses set the class attributes and
    override :meth:`course`, :meth:`lateral_acc` and, for keys beyond speed, mu and
    direction, :meth:`check_keys` and :meth:`draw_keys`."""

    name: ClassVar[str] = ""
    course_config: ClassVar[type[CourseConfig]] = CourseConfig
    random_config: ClassVar[type[RandomConfig]] = RandomConfig
    #: The scenario dict's own keys (beyond speed, mu, direction).
    keys: ClassVar[tuple[str, ...]] = ()
    #: Keys the course depends on (the sampled path is rebuilt only when they change).
    course_keys: ClassVar[tuple[str, ...]] = ("direction",)
    #: The scenario's defaults for env arguments of the shared sections (the driver's, say).
    defaults: ClassVar[dict[str, Any]] = {}

    def __init__(self, config: EnvConfig, vehicle):
        self.config = config
        self.vehicle = vehicle
        nominal = {"speed": config.course.speed, "mu": config.course.mu,
                   "direction": direction_sign("direction", config.course.direction)}  # fmt: skip
        nominal.update({k: getattr(config.course, k) for k in self.keys})
        self.nominal = self.check(nominal)
        if config.randomization.randomize:
            self._check_dt(config.randomization.speed_range[0], "speed_range[0] ")

    # --- to override ------------------------------------------------------------------------
    def course(self, scenario: dict[str, Any]) -> Course:
        """The course of an episode."""
        raise NotImplementedError

    def lateral_acc(self, scenario: dict[str, Any]) -> float:
        """The steady lateral acceleration the course asks at its sharpest (m/s^2)."""
        raise NotImplementedError

    def friction_floor(self) -> float:
        """The least factor on the scenario's mu along the course (its friction patches'; 1
        without any): where the course asks its :meth:`lateral_acc` of the road, at most."""
        return 1.0

    def check_keys(self, scenario: dict[str, Any], where: str) -> dict[str, Any]:
        """Validate the scenario's own keys (all present)."""
        return scenario

    def draw_keys(self, rng: np.random.Generator) -> dict[str, Any]:
        """Draw the scenario's own keys (randomised episodes)."""
        return {}

    def max_course(self) -> Course:
        """The longest course any episode of this env can have (sizes the path buffer)."""
        return self.course(self.nominal)

    # --- shared -----------------------------------------------------------------------------
    def check(self, scenario: dict[str, Any], where: str = "") -> dict[str, Any]:
        """A complete scenario dict, validated: the physical limits and the feasibility of
        its sharpest part, U^2 kappa <= 1.2 mu g."""
        U, mu = speed_and_mu(scenario["speed"], scenario["mu"], where)
        self._check_dt(U, f"{where}speed ")
        out = {"speed": U, "mu": mu,
               "direction": direction_sign(f"{where}direction", scenario["direction"])}  # fmt: skip
        out.update(self.check_keys({k: scenario[k] for k in self.keys}, where))
        feasible(self.lateral_acc(out), mu, 1.2, where, f"this {self.name or 'course'}")
        return out

    def _check_dt(self, U: float, what: str) -> None:
        """ValueError unless RK4 at the env's ``dt`` is stable at speed ``U`` (the car's
        fastest linear mode: :func:`fourws_gym.simulate.max_stable_dt`)."""
        from ..simulate import max_stable_dt

        dt, h = self.config.vehicle.dt, max_stable_dt(self.vehicle, U)
        if dt > h:
            raise ValueError(f"{what}{U:g} m/s needs dt <= {h:.3g} s for a stable RK4 step "
                             f"(the car's fastest mode), got dt = {dt:g} s")  # fmt: skip

    def demand(self, scenario: dict[str, Any]) -> float:
        """The scenario's peak steady demand on the road's adhesion: :meth:`lateral_acc` /
        (mu :meth:`friction_floor` g), the sharpest part counted on the slipperiest road."""
        return self.lateral_acc(scenario) / (scenario["mu"] * self.friction_floor() * G)

    def draw(self, rng: np.random.Generator | None) -> dict[str, Any]:
        """The scenario of one episode: nominal, or drawn from ``rng``: uniform over the
        ranges, rejected until its :meth:`demand` is at most ``max_lateral_acc`` (on a course
        with a friction patch, the patch's mu bounds it) and, for the draws of the limit
        share (``limit_share``), above ``limit_demand``."""
        rc = self.config.randomization
        if not rc.randomize:
            return dict(self.nominal)
        # (a draw of the limit share: one more number, only where the share is set)
        least = rc.limit_demand if rc.limit_share > 0 and rng.random() < rc.limit_share else 0
        for _ in range(1000 if least == 0 else 100_000):
            sc = {"speed": rng.uniform(*rc.speed_range)}
            sc.update(self.draw_keys(rng))
            sc["mu"] = rng.uniform(*rc.mu_range)
            d = self.nominal["direction"]
            # demand(sc) <= max_lateral_acc as a product: on a course without friction
            # patches, the plain rule U^2 kappa <= max_lateral_acc mu g bit for bit
            acc = self.lateral_acc(sc)
            if acc <= rc.max_lateral_acc * sc["mu"] * self.friction_floor() * G and (
                    least == 0 or acc > least * sc["mu"] * self.friction_floor() * G):
                if rc.randomize_direction:
                    d = 1 if rng.random() < 0.5 else -1
                sc["direction"] = d
                return {k: sc[k] for k in ("speed", *self.keys, "mu", "direction")}
        raise ValueError(
            "randomisation ranges admit no scenario whose peak steady demand (lateral "
            "acceleration / (mu g), on the course's slipperiest patch) is <= max_lateral_acc"
            + (" and > limit_demand" if least else "") + f": {rc}"
        )

    def from_options(self, scenario: dict[str, Any], options: dict) -> dict[str, Any]:
        """``scenario`` with the values of ``reset(options=...)``, validated."""
        if not isinstance(options, dict):
            raise TypeError(f"options must be a dict, got {type(options).__name__}")
        allowed = {"speed", "mu", "direction", *self.keys}
        odd = [k for k in options if not isinstance(k, str)]
        if odd:
            raise TypeError(f"reset option names must be strings (this env's: "
                            f"{', '.join(sorted(allowed))}), got {odd[0]!r}")  # fmt: skip
        unknown = set(options) - allowed
        if unknown:
            raise ValueError(f"unknown reset option(s): {', '.join(sorted(unknown))}; "
                             f"this env's: {', '.join(sorted(allowed))}")  # fmt: skip
        return self.check({**scenario, **options}, where="options: ")

    def course_key(self, scenario: dict[str, Any]) -> tuple:
        return tuple(scenario[k] for k in self.course_keys)


class LaneScenario(Scenario):
    """A scenario on an ISO 3888 lane course (the lane change, the obstacle avoidance): the
    car's width sets the lanes, and the course of each side is built once, by the
    subclass's ``_build`` from the course section and the side (+1 a change to the
    left). ``title`` names the manoeuvre in the errors."""

    title: ClassVar[str] = "the lane course"
    #: An alert test driver: a tighter error loop (2 rad/s instead of 1.3), a shorter
    #: preview (0.25 s instead of 0.3) and lag (0.05 s instead of 0.1). With it the 2WS car
    #: keeps within the ISO 3888-1 lanes from 60 to 90 km/h at mu = 1 (at most 0.93 of the
    #: band); with the curve's driver it touches lane 3's cones at every speed from 60 to
    #: 90 km/h.
    defaults = {"driver_omega": 2.0, "preview_time": 0.25, "driver_lag": 0.05}

    def __init__(self, config: EnvConfig, vehicle):
        width = getattr(vehicle, "width", None)
        if width is None:
            raise ValueError(f"{self.title} needs the car's width: give the VehicleParams a "
                             "width (m), or use a shipped vehicle")  # fmt: skip
        self.width = float(width)
        self._courses = {d: self._build(config.course, d) for d in (1, -1)}
        self._kmax = max(np.max(np.abs(c.breakpoints()[1])) for c in self._courses.values())
        super().__init__(config, vehicle)

    def _build(self, c: CourseConfig, d: int) -> Course:  # pragma: no cover - abstract
        """The course of side ``d`` from the course section ``c``."""
        raise NotImplementedError

    def lateral_acc(self, scenario):
        return scenario["speed"] ** 2 * self._kmax

    def course(self, scenario) -> Course:
        return self._courses[scenario["direction"]]
