"""``FourWS-ObstacleAvoidance-v0``: the ISO 3888-2 obstacle avoidance (a severe lane change
round an obstacle in the car's lane, the "moose test") at a constant speed."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..checks import integer
from ..compiled import stepper
from .base import FourWSEnv, env_doc
from .config import LaneCourseConfig, RandomConfig, direction_sign, num, pair, speed_and_mu
from .course import DS as P_DS
from .course import Course, Segment, s_curve, split, straight
from .path import N_ROWS, PPSI, PX, PY, TAIL
from .scenario import LaneScenario

#: ISO 3888-2:2011 sections (m): lane 1, gap, lane 3, gap, lane 5 (ground lengths).
SECTION_LENGTHS = (12.0, 13.5, 11.0, 12.5, 12.0)
#: Lane 3's near-side cones lie this far beyond lane 1's far-side cones (m).
LANE_3_CLEARANCE = 1.0
#: Lane 5's least width (m).
LANE_5_MIN_WIDTH = 3.0
#: The highest entry speed a scenario of this course may have (m/s, 144 km/h): above the
#: pass speed of every controller, the range of the pass-speed search.
MAX_SPEED = 40.0


def lane_widths(b: float) -> tuple[float, float, float]:
    """Widths of lanes 1, 3 and 5 (m) for a car of width ``b`` (m): 1.1 b + 0.25, b + 1 and
    1.3 b + 0.25 but at least 3 m."""
    return 1.1 * b + 0.25, b + 1.0, max(1.3 * b + 0.25, LANE_5_MIN_WIDTH)


def lane_centres(b: float, d: int = 1) -> tuple[float, float, float]:
    """Lateral positions of the centre lines of lanes 1, 3 and 5 (m, + left; ``d`` +1 a
    change to the left): lane 3 ``LANE_3_CLEARANCE`` beyond lane 1, lane 5's near-side
    cones in line with lane 1's."""
    w1, w3, w5 = lane_widths(b)
    return 0.0, d * (0.5 * w1 + LANE_3_CLEARANCE + 0.5 * w3), d * 0.5 * (w5 - w1)


@dataclass(frozen=True)
class ObstacleCourse(LaneCourseConfig):
    """The obstacle avoidance: ``cut`` the share of each lane's room, (width - b)/2, by
    which the path runs off the lane's centre line towards the manoeuvre (the inside of
    each change: it shortens the lateral travel, and the band keeps the rest); ``overlap``
    (m) of each S-curve into the lanes it joins, ``clothoid`` (m) the length of each of its
    clothoids; ``run_up`` / ``run_out`` (m) of straight before lane 1 and after lane 5;
    ``band`` the half-width of the tolerance band off the lanes (m). Nominal speed
    50 km/h."""

    speed: float = 50.0 / 3.6
    cut: float = 0.0

    def overlap_range(self):
        return 0.0, 0.5 * SECTION_LENGTHS[2]

    def clothoid_max(self):
        return 0.25 * SECTION_LENGTHS[3]

    def check(self):
        super().check()
        num("speed", self.speed, hi=MAX_SPEED)
        num("cut", self.cut, 0.0, 0.9)


@dataclass(frozen=True)
class ObstacleRandom(RandomConfig):
    """Randomised obstacle avoidances: speed and mu (40-80 km/h, 0.5-1.0), uniform.

    A speed curriculum (for training): with ``curriculum_episodes`` > 0 the upper end of
    the speed range starts at ``curriculum_start_max`` (m/s) and widens linearly to
    ``speed_range``'s over the first ``curriculum_episodes`` episodes the env draws (all
    the cars of a vector env together, in their reset order); the lower end stays.
    """

    speed_range: tuple = (40.0 / 3.6, 80.0 / 3.6)
    curriculum_episodes: int = 0
    curriculum_start_max: float = 50.0 / 3.6

    def check(self):
        super().check()
        if self.limit_share > 0:
            raise ValueError(f"limit_share must be 0 on the obstacle avoidance (its draws have "
                             f"no demand rule), got {self.limit_share!r}")  # fmt: skip
        pair("speed_range", self.speed_range, 1.0, MAX_SPEED)
        integer("curriculum_episodes", self.curriculum_episodes, 0)
        if self.curriculum_episodes > 0:
            num("curriculum_start_max", self.curriculum_start_max, self.speed_range[0],
                self.speed_range[1], lo_open=True)  # fmt: skip

    def speed_range_at(self, episode: int) -> tuple[float, float]:
        """The speed range (m/s) of the env's ``episode``-th draw (from 0) under the
        curriculum: ``speed_range`` without one or once it has run its course."""
        lo, hi = self.speed_range
        if self.curriculum_episodes <= 0 or episode >= self.curriculum_episodes:
            return (lo, hi)
        f = episode / self.curriculum_episodes
        return (lo, self.curriculum_start_max + f * (hi - self.curriculum_start_max))


def _s_curve_over(x_length, offset, ramp) -> tuple[Segment, ...]:
    """:func:`~fourws_gym.envs.course.s_curve` whose ground length (along its start's
    heading) is ``x_length``: its arc length solved by fixed-point steps (the S is longer
    along the path than on the ground)."""
    length = x_length
    for _ in range(20):
        pieces = s_curve(length, offset, ramp=ramp * x_length / length)
        c = Course(pieces)
        ds = length / 4000.0
        P = np.zeros((N_ROWS, int(math.ceil((length + TAIL) / ds)) + 2))
        SB, KB = c.breakpoints()
        stepper.build_path(P, SB, KB, ds)
        x = P[PX, int(round(length / ds))]
        if abs(x - x_length) < 1e-9:
            break
        length += x_length - x
    return pieces


def _samples(course: Course) -> tuple[np.ndarray, int]:
    """The course's array and its number of samples."""
    P = np.zeros((N_ROWS, course.capacity()))
    return P, course.fill(P)


class ObstacleScenario(LaneScenario):
    """The ISO 3888-2 course for the env's car (its width sets the lanes)."""

    name = "obstacle"
    title = "the obstacle avoidance"
    course_config = ObstacleCourse
    random_config = ObstacleRandom

    def __init__(self, config, vehicle):
        self.axles = (float(vehicle.a), -float(vehicle.b))  # CG to the axles (m, + ahead)
        #: scenarios drawn so far by :meth:`draw` with ``randomize`` (the curriculum's clock)
        self.draws = 0
        super().__init__(config, vehicle)

    def check(self, scenario, where=""):
        """A complete scenario dict, validated: the physical limits and U <= ``MAX_SPEED``.
        The course asks more than the road can carry at most speeds (the limit is what is
        measured here): no steady lateral acceleration rule."""
        U, mu = speed_and_mu(scenario["speed"], scenario["mu"], where)
        if U > MAX_SPEED:
            raise ValueError(f"{where}speed must be <= {MAX_SPEED:g} m/s on the obstacle "
                             f"avoidance (the pass-speed search's range), got {U:g}")  # fmt: skip
        self._check_dt(U, f"{where}speed ")
        d = direction_sign(f"{where}direction", scenario["direction"])
        return {"speed": U, "mu": mu, "direction": d}

    def draw(self, rng):
        """The nominal scenario, or one drawn from ``rng``: speed and mu uniform over their
        ranges (no rejection; the speed's under the curriculum,
        :meth:`ObstacleRandom.speed_range_at` of :attr:`draws`, the scenarios drawn so
        far), the side with ``randomize_direction``."""
        rc = self.config.randomization
        if not rc.randomize:
            return dict(self.nominal)
        speeds = rc.speed_range_at(self.draws)
        self.draws += 1
        sc = {"speed": rng.uniform(*speeds), "mu": rng.uniform(*rc.mu_range)}
        d = self.nominal["direction"]
        if rc.randomize_direction:
            d = 1 if rng.random() < 0.5 else -1
        return {**sc, "direction": d}

    def lanes(self, c: ObstacleCourse, d: int):
        """(start x, end x, centre y, width) of lanes 1, 3 and 5 (m, on the ground; y to
        the left)."""
        x, ends = c.run_up, []
        for length in SECTION_LENGTHS:
            ends.append((x, x + length))
            x += length
        w, y = lane_widths(self.width), lane_centres(self.width, d)
        return [(*ends[k], y[i], w[i]) for i, k in enumerate((0, 2, 4))]

    def path_offsets(self, c: ObstacleCourse, d: int) -> tuple[float, float, float]:
        """The path's lateral position in lanes 1, 3 and 5: each lane's centre line moved
        ``cut`` of its room towards the inside of the changes (left in lanes 1 and 5,
        right in lane 3, for a change to the left)."""
        (_, _, y1, w1), (_, _, y3, w3), (_, _, y5, w5) = self.lanes(c, d)
        room = [0.5 * (w - self.width) for w in (w1, w3, w5)]
        return (y1 + d * c.cut * room[0], y3 - d * c.cut * room[1], y5 + d * c.cut * room[2])

    def _build(self, c: ObstacleCourse, d: int) -> Course:
        p1, p3, p5 = self.path_offsets(c, d)
        # the path starts at y = 0: the lanes in its frame, lane 1's path position at 0
        lanes = [(a, b, yc - p1, w) for a, b, yc, w in self.lanes(c, d)]
        o, gap2, gap4 = c.overlap, SECTION_LENGTHS[1], SECTION_LENGTHS[3]
        s1 = _s_curve_over(gap2 + 2 * o, p3 - p1, c.clothoid / (gap2 + 2 * o))
        s2 = _s_curve_over(gap4 + 2 * o, p5 - p3, c.clothoid / (gap4 + 2 * o))
        segs = [straight(c.run_up), straight(SECTION_LENGTHS[0] - o), *s1,
                straight(SECTION_LENGTHS[2] - 2 * o), *s2, straight(SECTION_LENGTHS[4] - o),
                straight(c.run_out)]  # fmt: skip
        P, n = _samples(Course(tuple(segs), band=c.band))
        s_of = np.arange(n) * P_DS
        lane_s = [(float(np.interp(a, P[PX, :n], s_of)), float(np.interp(b, P[PX, :n], s_of)))
                  for a, b, _, _ in lanes]  # (x increases along the path: headings < 90 deg)
        segs = split(segs, {s for pair_ in lane_s for s in pair_})
        geometry = Course(tuple(segs), band=c.band)
        P, n = _samples(geometry)
        SB = geometry.breakpoints()[0]
        bands = [c.band] * len(segs)
        cones = []
        for (a, b), (xa, xb, yc, w) in zip(lane_s, lanes, strict=True):
            margin = self.body_margin(P[:, :n], xa, xb, yc, w)
            if margin <= 0:
                raise ValueError("the obstacle avoidance's lanes are too narrow for this "
                                 f"course (cut {c.cut:g}, overlap {c.overlap:g} m)")  # fmt: skip
            for k in range(len(segs)):
                if SB[k] >= a - 1e-9 and SB[k + 1] <= b + 1e-9:
                    bands[k] = margin
            for s in (a, 0.5 * (a + b), b):
                yp = float(np.interp(s, s_of, P[PY, :n]))
                cones += [(s, yc + 0.5 * w - yp), (s, yc - 0.5 * w - yp)]
        segs = [Segment(g.length, g.kappa_end, bands[k], g.mu) for k, g in enumerate(segs)]
        return Course(tuple(segs), band=c.band, cones=tuple(cones), name="obstacle")

    def body_room(self, s, e_y, e_psi, d: int = 1) -> float:
        """The least room (m; negative: past a cone) between the cones and the body of a
        car along a trajectory given in path coordinates (arc length ``s``, lateral error
        ``e_y``, heading error ``e_psi``: arrays, m, m, rad) on the course of side ``d``:
        its four corners at the axles, with the car's own heading, wherever a corner lies
        within a lane on the ground. The env's band holds a car aligned with the path;
        this also counts its yaw. +inf when no corner is ever in a lane."""
        c = self.config.course
        course = self._courses[d]
        P, n = _samples(course)
        grid = np.arange(n) * P_DS
        s, e_y, e_psi = (np.asarray(v, dtype=float) for v in (s, e_y, e_psi))
        xp, yp, pp = (np.interp(s, grid, P[row, :n]) for row in (PX, PY, PPSI))
        X, Y, psi = xp - e_y * np.sin(pp), yp + e_y * np.cos(pp), pp + e_psi
        p1 = self.path_offsets(c, d)[0]
        room = np.inf
        half = 0.5 * self.width
        for x in self.axles:
            for side in (1.0, -1.0):
                cx = X + x * np.cos(psi) - side * half * np.sin(psi)
                cy = Y + x * np.sin(psi) + side * half * np.cos(psi)
                for xa, xb, yc, w in self.lanes(c, d):
                    inside = (cx >= xa) & (cx < xb)
                    if inside.any():
                        room = min(room, float(np.min(0.5 * w - np.abs(cy[inside] - yc + p1))))
        return room

    def body_margin(self, P, xa, xb, yc, w) -> float:
        """The least room (m) between the cones of the lane [``xa``, ``xb``] (centre ``yc``,
        width ``w``) and the body of a car on the path, aligned with it: its width at the
        axles (4 corners) at every sample whose CG lies in the lane."""
        sel = (P[PX] >= xa) & (P[PX] <= xb)
        y, psi = P[PY, sel], P[PPSI, sel]
        half = 0.5 * self.width
        corners = np.stack([y + x * np.sin(psi) + side * half * np.cos(psi)
                            for x in self.axles for side in (1.0, -1.0)])  # fmt: skip
        return float(min(np.min(yc + 0.5 * w - corners), np.min(corners - (yc - 0.5 * w))))


class FourWSObstacleEnv(FourWSEnv):
    scenario_class = ObstacleScenario
    __doc__ = env_doc(
        description="""
    The ISO 3888-2 obstacle avoidance (ISO 3888-2:2011, "Passenger cars - Test track for
    a severe lane-change manoeuvre - Part 2: Obstacle avoidance"): the car enters lane 1
    at a set speed U, swerves into lane 3, offset to the side beyond an obstacle, and
    returns at once to lane 5. The lanes are marked by cones. Dimensions, for a car of
    width b (those of Project Chrono's ``ISO3888_Helper``, which sets lane 5 to 3 m):

    | section | length | lane width |
    |---|---|---|
    | 1 (lane 1) | 12 m | 1.1 b + 0.25 m |
    | 2 (change) | 13.5 m | - |
    | 3 (lane 3) | 11 m | b + 1 m, its near-side cones 1 m beyond lane 1's far-side ones |
    | 4 (change) | 12.5 m | - |
    | 5 (lane 5) | 12 m | 1.3 b + 0.25 m, at least 3 m; its near-side cones in line with lane 1's |

    The standard's procedure is an entry at the set speed, then a coast; here the speed
    stays U throughout (the model has no longitudinal dynamics): a constant-speed pass is
    the harder test. The reference path runs in each lane ``cut`` (0) of the lane's
    room, (width - b)/2, off its centre line towards the inside of the changes, and
    changes lanes by S-curves of clothoids (2 m) and arcs
    (:func:`~fourws_gym.envs.course.s_curve`) whose ground length is the gap plus
    ``overlap`` (0 m) inside each lane they join; straight run-up and run-out (20 m)
    frame the course. Touching a cone: in each lane the band is the least room between the
    cones and the body of a car on the path aligned with it (its width at the front and
    rear axles), over the lane's samples; a CG off the path by more than the band puts a
    corner of the body past a cone (ignoring the body's yaw relative to the path, which
    :meth:`ObstacleScenario.body_room` counts for a trajectory). For
    the reference car (b = 1.61 m): 0.206, 0.500 and 0.695 m in lanes 1, 3 and 5 (the
    defaults keep the path on the lanes' centre lines, straight in the lanes; a ``cut`` or
    an ``overlap`` narrows the bands: with cut 0.5 and overlap 1 m, or overlap 2 m, the
    2WS car touches lane 1's cones at 30 km/h). The sharpest curvature is 0.0991 1/m: as
    a steady turn the path asks 2 g at 50 km/h, so passing depends on the controller and
    the driver's anticipation. The vehicle, action and reward are those of
    ``FourWS-Curve-v0``: the agent steers the rear wheels; the driver is the tracking
    driver as the alert test driver of ``FourWS-LaneChange-v0`` (``driver_omega``
    2 rad/s, ``preview_time`` 0.25 s, ``driver_lag`` 0.05 s).
""",
        starting_state="""
    At the start of the run-up, aligned with it, V = p = r = phi = 0, delta_r = 0. With
    ``randomize=True`` (``FourWS-ObstacleAvoidanceRandom-v0``) each reset draws U and mu
    from ``self.np_random``, uniform over ``speed_range`` (40-80 km/h) and ``mu_range``
    (0.5-1.0), without a lateral-acceleration rule, and the side
    (``randomize_direction``). ``reset(options={"speed": .., "mu": .., "direction": ..})``
    sets a scenario explicitly: any speed up to 40 m/s (144 km/h).
""",
        episode_end="""
    The band narrows to the lanes' room in sections 1, 3 and 5 (``info``'s
    ``band_half_width``): touching a cone is a ``"band_exit"``.""",
        arguments="""
    ``gym.make("FourWS-ObstacleAvoidance-v0", **kwargs)``: every argument of
    ``FourWS-Curve-v0`` except its curve geometry and radius (range); the course section
    has ``speed`` (13.9 m/s, at most 40), ``mu``, ``direction`` ("left": lane 3 to the
    left), ``cut`` (0), ``overlap`` (0 m), ``clothoid`` (2 m), ``run_up``, ``run_out``
    (20 m), ``band`` (1.5 m), ``preview_distances``, ``road_mu_factor``; the randomization
    section ``randomize``, ``speed_range`` ((11.1, 22.2) m/s), ``mu_range``,
    ``randomize_direction``, and a speed curriculum for training: ``curriculum_episodes``
    (0: none) and ``curriculum_start_max`` (13.9 m/s), the upper end of the speed range
    at the first episode, widened linearly to ``speed_range``'s over that many episodes
    (:class:`ObstacleRandom`). The lanes follow the car's width.
""",
        version_history="""
    * v0: initial release.
""",
    )
