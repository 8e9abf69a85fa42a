"""``FourWS-LaneChange-v0``: the ISO 3888-1 double lane change at constant speed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import FourWSEnv, env_doc
from .config import LaneCourseConfig, RandomConfig, num
from .course import Course, Segment, s_curve, split, straight
from .path import PY
from .scenario import LaneScenario

#: ISO 3888-1 sections (m): lane 1, gap, lane 3, gap, lane 5; lane widths a + b * width.
SECTION_LENGTHS = (15.0, 30.0, 25.0, 25.0, 15.0)
LANE_WIDTH = {1: (0.25, 1.1), 3: (0.25, 1.2), 5: (0.25, 1.3)}  # (a, b): a + b * width (m)


@dataclass(frozen=True)
class LaneChangeCourse(LaneCourseConfig):
    """The lane change: ``lane_offset`` (m, ISO 3888-1: 3.5) between the right-hand cones of
    lanes 1 and 3 (a left change); ``overlap`` (m) of each S-curve into the lanes it joins and
    ``clothoid`` (m) the length of each of its clothoids;
    ``run_up`` / ``run_out`` (m) of straight before lane 1 and after lane 5; ``band`` the
    half-width of the tolerance band off the lanes (m). Nominal speed 80 km/h."""

    speed: float = 80.0 / 3.6
    overlap: float = 4.0
    lane_offset: float = 3.5

    def overlap_range(self):
        return 0.5, 7.5

    def clothoid_max(self):
        return 0.25 * (SECTION_LENGTHS[3] + 2 * self.overlap)

    def check(self):
        super().check()
        num("lane_offset", self.lane_offset, 0.5, 10.0)


@dataclass(frozen=True)
class LaneChangeRandom(RandomConfig):
    """Randomised lane changes: speed and mu (60-90 km/h, 0.5-1.0)."""

    speed_range: tuple = (60.0 / 3.6, 90.0 / 3.6)


class LaneChangeScenario(LaneScenario):
    """The ISO 3888-1 course for the env's car (its width sets the lanes; the alert test
    driver of :class:`~fourws_gym.envs.scenario.LaneScenario`)."""

    name = "lane_change"
    title = "the lane change"
    course_config = LaneChangeCourse
    random_config = LaneChangeRandom

    def lanes(self, c: LaneChangeCourse, d: int):
        """(start s, end s, centre y, width) of lanes 1, 3 and 5 (m; y to the left)."""
        widths = {k: a + b * self.width for k, (a, b) in LANE_WIDTH.items()}
        y3 = d * (c.lane_offset + 0.5 * (widths[3] - widths[1]))  # right cones 3.5 m apart
        y5 = d * 0.5 * (widths[5] - widths[1])  # lanes 1 and 5 share their outer cones
        s, ends = c.run_up, []
        for length in SECTION_LENGTHS:
            ends.append((s, s + length))
            s += length
        return [(*ends[0], 0.0, widths[1]), (*ends[2], y3, widths[3]), (*ends[4], y5, widths[5])]

    def _build(self, c: LaneChangeCourse, d: int) -> Course:
        (a1, b1, y1, w1), (a3, b3, y3, w3), (a5, b5, y5, w5) = self.lanes(c, d)
        o = c.overlap
        lc = c.clothoid
        s1 = s_curve(a3 - b1 + 2 * o, y3 - y1, ramp=lc / (a3 - b1 + 2 * o))
        s2 = s_curve(a5 - b3 + 2 * o, y5 - y3, ramp=lc / (a5 - b3 + 2 * o))
        # segments: run-up | lane 1: straight + first clothoid of s1 | s1's middle | lane 3:
        # its last clothoid, straight, s2's first clothoid | s2's middle | lane 5 | run-out
        segs = [straight(c.run_up), straight(b1 - a1 - o), *s1, straight(b3 - a3 - 2 * o), *s2,
                straight(b5 - a5 - o), straight(c.run_out)]  # fmt: skip
        lanes = ((a1, b1, y1, w1), (a3, b3, y3, w3), (a5, b5, y5, w5))
        segs = split(segs, {s for a, b, _, _ in lanes for s in (a, b)})  # lanes start and end
        geometry = Course(tuple(segs), band=c.band)
        y, ds = geometry.sample()[PY], geometry.ds  # the path's lateral position every ds
        # the band in each lane: the car's CG keeps its body inside the cones where the
        # path runs off the lane's centre by at most dev
        SB = geometry.breakpoints()[0]
        bands = [c.band] * len(segs)
        cones = []
        for a, b, yc, w in lanes:
            i0, i1 = int(round(a / ds)), int(round(b / ds))
            dev = float(np.max(np.abs(y[i0 : i1 + 1] - yc)))
            half = 0.5 * (w - self.width) - dev
            if half <= 0:
                raise ValueError("the lane change's lanes are too narrow for this course")
            for k in range(len(segs)):
                if SB[k] >= a - 1e-9 and SB[k + 1] <= b + 1e-9:
                    bands[k] = half
            for s in (a, 0.5 * (a + b), b):
                yp = y[int(round(s / ds))]
                cones += [(s, yc + 0.5 * w - yp), (s, yc - 0.5 * w - yp)]
        segs = [Segment(g.length, g.kappa_end, bands[k], g.mu) for k, g in enumerate(segs)]
        return Course(tuple(segs), band=c.band, cones=tuple(cones), name="lane_change")


class FourWSLaneChangeEnv(FourWSEnv):
    scenario_class = LaneChangeScenario
    __doc__ = env_doc(
        description="""
    The ISO 3888-1 severe lane change (double lane change) at constant speed U, nominally
    80 km/h: the car leaves lane 1, changes into lane 3, offset to the side, and returns to
    lane 5 in line with lane 1. The lanes are marked by cones. Dimensions (ISO 3888-1:1999,
    "Passenger cars - Test track for a severe lane-change manoeuvre - Part 1: Double
    lane-change"; the lengths and widths are also those of Project Chrono's
    ``ISO3888_Helper``, which reads the 3.5 m offset from lane 1's centre line instead):

    | section | length | lane width (b: the car's width) |
    |---|---|---|
    | 1 (lane 1) | 15 m | 1.1 b + 0.25 m |
    | 2 (change) | 30 m | - |
    | 3 (lane 3) | 25 m | 1.2 b + 0.25 m, its right-hand cones 3.5 m left of lane 1's |
    | 4 (change) | 25 m | - |
    | 5 (lane 5) | 15 m | 1.3 b + 0.25 m, its outer cones in line with lane 1's |

    The reference path follows each lane's centre line and changes lanes by S-curves of
    clothoids and arcs (:func:`~fourws_gym.envs.course.s_curve`) that begin and end
    ``overlap`` (4 m) inside the lanes they join; a straight run-up and run-out (20 m)
    frame the course. Lengths are measured along the path. In each lane the tolerance band
    is what keeps the car's body inside the cones, (lane width - b)/2, less the path's
    largest offset from the lane's centre there (for the reference car, b = 1.61 m: 0.154,
    0.219 and 0.300 m in lanes 1, 3 and 5); off the lanes it is ``band`` (1.5 m). The
    sharpest curvature is 0.0144 1/m (7.1 m/s^2 at 80 km/h). The vehicle, action and reward
    are those of ``FourWS-Curve-v0``: the agent steers the rear wheels. The driver is the
    tracking driver as an alert test driver (``driver_omega`` 2 rad/s, ``preview_time``
    0.25 s, ``driver_lag`` 0.05 s, the scenario's defaults): with it the 2WS car keeps to
    its lanes at 60-90 km/h on mu = 1 and in 30 of 30 held-out randomised scenarios.
""",
        starting_state="""
    At the start of the run-up, aligned with it, V = p = r = phi = 0, delta_r = 0. With
    ``randomize=True`` (``FourWS-LaneChangeRandom-v0``) each reset draws U and mu from
    ``self.np_random``, uniform over ``speed_range`` (60-90 km/h) and ``mu_range``
    (0.5-1.0), rejecting draws whose sharpest steady lateral acceleration U^2 kappa_max
    exceeds ``max_lateral_acc`` mu g (0.9 mu g), and the side (``randomize_direction``).
    U^2 kappa_max is the demand of the S-curves' arcs held in steady state; their arcs are
    too short for the car to reach it, so it bounds the peak lateral acceleration from above
    (the 2WS car at 60-88 km/h: peak |a_y| 0.51-0.70 mu g where U^2 kappa_max is 0.68-0.88
    mu g), and the lanes' bands bind first.
    ``reset(options={"speed": .., "mu": .., "direction": ..})`` sets a scenario explicitly.
""",
        episode_end="""
    The band narrows to the lanes' half-widths in sections 1, 3 and 5 (``info``'s
    ``band_half_width``): touching a cone is a ``"band_exit"``.""",
        arguments="""
    ``gym.make("FourWS-LaneChange-v0", **kwargs)``: every argument of ``FourWS-Curve-v0``
    except its curve geometry and radius (range); the course section has ``speed``
    (22.2 m/s), ``mu``, ``direction`` ("left": lane 3 to the left), ``lane_offset``
    (3.5 m), ``overlap`` (4 m), ``run_up``, ``run_out`` (20 m), ``band`` (1.5 m),
    ``preview_distances``, ``road_mu_factor``; the randomization section ``randomize``,
    ``speed_range`` ((16.7, 25) m/s), ``mu_range``, ``max_lateral_acc``, ``limit_share``,
    ``limit_demand``, ``randomize_direction``. The driver's defaults differ from the curve's
    (above). The lanes follow the car's width: ``vehicle="vw_vanagon"`` gets wider lanes.
""",
        version_history="""
    * v0: initial release.
""",
    )
