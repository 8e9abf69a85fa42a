"""``FourWS-Curve-v0``: a four-wheel-steering car negotiates a curve at constant speed (the
paper's manoeuvre, §3); with ``mu_patches``, a curve whose friction drops on part of the arc
(``FourWS-CurveSplitMu-v0``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from .base import FourWSEnv, env_doc
from .config import RADIUS_LIMITS, CourseConfig, RandomConfig, num, pair
from .course import Course, curve_course
from .scenario import Scenario

_DEG = math.pi / 180.0


@dataclass(frozen=True)
class CurveCourse(CourseConfig):
    """The curve: arc ``radius`` (m) and angle, entry straight and clothoid lengths (m),
    optional exit clothoid and straight; ``mu_patches`` ((s_start, s_end, factor), ...):
    stretches, measured from the start of the arc (m), where the road's friction is
    ``factor`` times the scenario's mu (a wet patch)."""

    radius: float = 100.0
    arc_angle_deg: float = 90.0
    entry: float = 30.0
    transition: float = 30.0
    exit_transition: float = 0.0
    exit: float = 0.0
    mu_patches: tuple = ()

    def check(self):
        super().check()
        num("radius", self.radius, *RADIUS_LIMITS)
        num("arc_angle_deg", self.arc_angle_deg, 0.0, 360.0, lo_open=True)
        for name in ("entry", "transition", "exit_transition", "exit"):
            num(name, getattr(self, name), 0.0)
        if not isinstance(self.mu_patches, tuple | list):
            raise TypeError(f"mu_patches must be a sequence of (s_start, s_end, factor), got "
                            f"{self.mu_patches!r}")  # fmt: skip
        for i, patch in enumerate(self.mu_patches):
            if not (isinstance(patch, tuple | list) and len(patch) == 3):
                raise TypeError(f"mu_patches[{i}] must be (s_start, s_end, factor), got {patch!r}")
            a, b = pair(f"mu_patches[{i}] (s_start, s_end)", patch[:2], 0.0)
            if a == b:
                raise ValueError(f"mu_patches[{i}] must have s_start < s_end, got {patch!r}")
            num(f"mu_patches[{i}] factor", patch[2], 0.05, 2.0)


@dataclass(frozen=True)
class CurveRandom(RandomConfig):
    """Randomised curves: also the radius, uniform over ``radius_range`` (m)."""

    radius_range: tuple = (60.0, 250.0)

    def check(self):
        super().check()
        pair("radius_range", self.radius_range, *RADIUS_LIMITS)


class CurveScenario(Scenario):
    """Curves of radius R (the scenario key ``radius``), turning either way."""

    name = "curve"
    course_config = CurveCourse
    random_config = CurveRandom
    keys = ("radius",)
    course_keys = ("radius", "direction")

    def check_keys(self, scenario, where):
        return {"radius": num(f"{where}radius", scenario["radius"], *RADIUS_LIMITS)}

    def draw_keys(self, rng):
        return {"radius": rng.uniform(*self.config.randomization.radius_range)}

    def lateral_acc(self, scenario):
        return scenario["speed"] ** 2 / scenario["radius"]

    def friction_floor(self):
        # the patches are measured from the arc's start: each lies on the arc (the sharpest
        # part) or after it, so its factor bounds the demand from above
        return min((f for _, _, f in self.config.course.mu_patches), default=1.0)

    def course(self, scenario) -> Course:
        c = self.config.course
        return curve_course(
            scenario["radius"], c.arc_angle_deg * _DEG, c.entry, c.transition,
            c.exit_transition, c.exit, scenario["direction"], c.band, c.mu_patches,
        )  # fmt: skip

    def max_course(self) -> Course:
        rc = self.config.randomization
        r = max(self.nominal["radius"], rc.radius_range[1]) if rc.randomize else None
        return self.course(dict(self.nominal, radius=r or self.nominal["radius"]))


class FourWSCurveEnv(FourWSEnv):
    scenario_class = CurveScenario
    __doc__ = env_doc(
        description="""
    A car drives at constant speed U along a reference path, a straight entry, a clothoid
    transition and a circular arc (optionally a transition and a straight out), and must
    stay within +/-1.5 m of it (Spentzas, Alkhazali, Demic 2001, §3). A driver model steers
    the front wheels through eq 43, delta_f = k1f theta_s + k2f dtheta_s/dt. The default
    ``driver="tracking"`` (MODEL.md §9.1) follows the path whatever the rear axle does: an
    outer loop turns the lateral and course errors into a curvature command, an inner loop
    inverts the generalised kinematic relation (eq 45) at the car's actual slip angles and
    rear angle. ``driver="kinematic"`` is the paper's open-loop driver (eq 45 with zero slip
    and delta_r = 0, MODEL.md §7); ``driver="preview"`` adds error feedback to it. The agent
    is the four-wheel-steering controller: it steers the rear wheels. The vehicle is the
    paper's Model III (or Models I, II) integrated by RK4 in a compiled kernel. Small
    sideslip and a non-negative F_yx (no drag from the tyres' lateral forces) conflict in a
    steady curve (MODEL.md §8): the reward weighs the two.

    ``FourWS-CurveSplitMu-v0`` is the same curve with the road's friction halved from 20 m
    to 80 m into the arc (``mu_patches=((20, 80, 0.5),)``), at 20 m/s (0.82 of the patch's
    adhesion): the car meets the wet patch in the steady part of the curve and leaves it
    there. The friction under the car is the
    one at its centre of gravity's position along the path (all four wheels).
""",
        starting_state="""
    On the path's start, aligned with it, V = p = r = phi = 0, delta_r = 0. With
    ``randomize=True`` each reset draws U, R, mu (and the curve's direction) from
    ``self.np_random``: uniform over ``speed_range`` (15-35 m/s), ``radius_range``
    (60-250 m), ``mu_range`` (0.5-1.0), rejecting U^2/R > ``max_lateral_acc`` mu f g
    (0.9: up to the adhesion limit; f the least factor of ``mu_patches``, 1 without any, so
    that on the split-mu curve the patch's mu bounds the demand).
    ``reset(options={"speed": .., "radius": .., "mu": .., "direction": ..})`` sets a scenario
    explicitly (U^2/R <= 1.2 mu g).
""",
        episode_end="""
    The band is +/-``band`` (1.5 m) along the whole path.""",
        arguments="""
    ``gym.make("FourWS-Curve-v0", **kwargs)``: any field of the configuration
    (:class:`~fourws_gym.envs.config.EnvConfig`), flat, or by section in ``config=``.

    | section | argument | default |
    |---|---|---|
    | vehicle | ``model`` | "III" ("I", "II") |
    |  | ``tire`` | "magic" ("calspan", "linear") |
    |  | ``vehicle`` | "reference" (a shipped car or a vehicle file) |
    |  | ``params`` | None (a VehicleParams) |
    |  | ``n_newton`` | 1 |
    |  | ``dt``, ``control_period`` | 0.005 s, 0.05 s |
    | course | ``speed``, ``mu``, ``direction`` | 25 m/s, 1.0, "left" |
    |  | ``radius``, ``arc_angle_deg`` | 100 m, 90 |
    |  | ``entry``, ``transition`` | 30 m, 30 m |
    |  | ``exit_transition``, ``exit`` | 0, 0 |
    |  | ``band``, ``mu_patches`` | 1.5 m, () |
    |  | ``preview_distances`` | (10, 25) m |
    |  | ``road_mu_factor`` | 1.0 |
    | driver | ``driver`` | "tracking" ("kinematic", "preview") |
    |  | ``k1f``, ``k2f`` | 1/n, 0 |
    |  | ``preview_time`` | 0.3 s |
    |  | ``driver_omega``, ``driver_zeta``, ``driver_lag`` | 1.3 rad/s, 0.9, 0.1 s |
    | actuator | ``action_mode`` | "gains" ("delta_r") |
    |  | ``k1r_range``, ``k2r_range`` | +/-1/16, +/-0.1 s |
    |  | ``delta_r_max_deg``, ``delta_r_rate_deg`` | 5, 30 |
    | observation | ``observe_mu`` | True (False: the hidden-mu setting, above) |
    | reward | ``w_<term>`` and the scales of the Rewards table | (the table) |
    |  | ``term_clip``, ``beta_max_deg`` | 4, 20 |
    | randomization | ``randomize``, ``randomize_direction`` | False, True |
    |  | ``speed_range``, ``radius_range`` | (15, 35) m/s, (60, 250) m |
    |  | ``mu_range``, ``max_lateral_acc`` | (0.5, 1.0), 0.9 |
    |  | ``limit_share``, ``limit_demand`` (a share of draws above it) | 0, 0.75 |

    ``road_mu_factor``: the road's mu is this factor times the scenario's mu, which the told-mu
    observation reports (a plant the controller does not know). ``render_mode``:
    "rgb_array" or "human".
""",
        version_history="""
    * v0: initial release; the tracking driver, the cost-only reward (w_error = 0) and the
      whole-path termination penalty are its defaults since the study of the rear-steer
      task (earlier: the open-loop driver, w_error = 0.5, a penalty over the rest of the
      path). Courses as data (varying band, friction patches) since the lane change.
""",
    )
