"""Courses as data: a reference path of any number of segments, with a tolerance band and a
road friction that may change from one segment to the next.

A :class:`Course` is a tuple of :class:`Segment` s. Each segment continues the path for
``length`` metres with its curvature changing linearly from the previous segment's end
value to ``kappa_end`` (a straight or an arc keeps it, a clothoid ramps it; a segment of
zero length steps it). Each segment carries the half-width of the tolerance band on it
(the car's centre of gravity must stay within it of the path) and the factor on the
road's friction there. Cones (optional) mark gates for the renderer, at (s, lateral
offset) in path coordinates. The compiled step reads a course only through its array
``PATH`` (:func:`Course.sample`, layout in :mod:`fourws_gym.envs.path`): it never learns
which scenario it runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from itertools import accumulate

import numpy as np

from ..checks import num
from ..compiled import stepper
from .path import N_ROWS, PMU, PSB, PY, TAIL, kappa_at, segment_at

DS = 0.5  # m: the sampling step of every course


def _length(name, v, positive=False):
    return num(name, v, 0.0, lo_open=positive)


@dataclass(frozen=True)
class Segment:
    """One piece of a course.

    Attributes
    ----------
    length : arc length (m), >= 0 (0: a step of the curvature).
    kappa_end : curvature at the segment's end (1/m, positive = turning left).
    band : half-width of the tolerance band on the segment (m); None: the course's.
    mu : factor on the road's friction on the segment (1: the scenario's mu).
    """

    length: float
    kappa_end: float = 0.0
    band: float | None = None
    mu: float = 1.0

    def __post_init__(self):
        _length("segment length", self.length)
        num("segment kappa_end (|kappa| <= 0.2 1/m: R >= 5 m)", abs(self.kappa_end), hi=0.2)
        if self.band is not None:
            _length("segment band", self.band, positive=True)
        num("segment mu (a factor)", self.mu, 0.05, 2.0)


def straight(length, **kw) -> Segment:
    """A straight of ``length`` m (after a straight or a clothoid ending at zero curvature)."""
    return Segment(length, 0.0, **kw)


def clothoid(length, kappa_end, **kw) -> Segment:
    """A clothoid: the curvature ramps linearly to ``kappa_end`` over ``length`` m."""
    return Segment(length, kappa_end, **kw)


def arc(length, kappa, **kw) -> Segment:
    """An arc of curvature ``kappa`` (reached before it) over ``length`` m."""
    return Segment(length, kappa, **kw)


@dataclass(frozen=True)
class Course:
    """A reference path with its band and friction along it (module doc).

    Attributes
    ----------
    segments : the segments, in driving order (at least one of non-zero length).
    band : default half-width of the tolerance band (m), for segments without their own.
    kappa0 : curvature at the start (1/m).
    cones : (s, lateral offset) of each cone, in path coordinates (m), for rendering.
    name : a label.
    """

    segments: tuple[Segment, ...]
    band: float = 1.5
    kappa0: float = 0.0
    cones: tuple[tuple[float, float], ...] = field(default=(), repr=False)
    name: str = ""

    def __post_init__(self):
        segs = tuple(self.segments)
        if not segs or not all(isinstance(g, Segment) for g in segs):
            raise TypeError("course segments must be a non-empty sequence of Segment")
        if sum(g.length for g in segs) <= 0:
            raise ValueError("course must have a positive length")
        object.__setattr__(self, "segments", segs)
        object.__setattr__(self, "cones", tuple((float(s), float(o)) for s, o in self.cones))
        _length("course band", self.band, positive=True)

    @property
    def length(self) -> float:
        """Arc length from start to end (m)."""
        return float(sum(g.length for g in self.segments))

    @property
    def ds(self) -> float:
        return DS

    @property
    def n_break(self) -> int:
        return len(self.segments) + 1

    def breakpoints(self) -> tuple[np.ndarray, np.ndarray]:
        """(SB, KB): arc lengths and curvatures of the breakpoints (one more than segments)."""
        SB = np.concatenate(([0.0], np.cumsum([g.length for g in self.segments])))
        KB = np.array([self.kappa0] + [g.kappa_end for g in self.segments], dtype=float)
        return SB, KB

    def segment_values(self) -> tuple[np.ndarray, np.ndarray]:
        """(band, mu) of each segment."""
        band = np.array([self.band if g.band is None else g.band for g in self.segments])
        return band, np.array([float(g.mu) for g in self.segments])

    def capacity(self) -> int:
        """Columns a course array needs: the samples (or the breakpoints, if more)."""
        return max(int(math.ceil((self.length + TAIL) / DS)) + 2, self.n_break)

    def fill(self, PATH: np.ndarray) -> int:
        """Write this course into ``PATH`` (N_ROWS, >= capacity()), a writable, aligned,
        C-ordered float64 array (what the compiled code writes and reads, unchecked); returns
        the number of samples."""
        if not (isinstance(PATH, np.ndarray) and PATH.dtype == np.float64
                and PATH.flags.c_contiguous and PATH.flags.aligned and PATH.flags.writeable
                and PATH.ndim == 2 and PATH.shape[0] == N_ROWS
                and PATH.shape[1] >= self.capacity()):  # fmt: skip
            got = getattr(PATH, "shape", type(PATH).__name__)
            if isinstance(PATH, np.ndarray):
                got = (f"{got!r}, {PATH.dtype}, "
                       + ", ".join(f"{k}={PATH.flags[k]}" for k in ("C", "A", "W")))  # fmt: skip
            raise ValueError(f"PATH must be a writable, aligned, C-ordered float64 array of "
                             f"shape ({N_ROWS}, >= {self.capacity()}), got {got}")  # fmt: skip
        # the rows PSB, PKB, PBAND, PMU (consecutive) in one array: (SB, KB) as
        # :meth:`breakpoints` (the arc lengths as floats summed in order, as numpy's cumsum
        # sums them), (band, mu) as :meth:`segment_values`, continued at the last breakpoint
        segs = self.segments
        band, mu = self.band, [float(g.mu) for g in segs]
        band = [band if g.band is None else g.band for g in segs]
        rows = np.array([(0.0, *accumulate(float(g.length) for g in segs)),
                         (self.kappa0, *(g.kappa_end for g in segs)),
                         (*band, band[-1]), (*mu, mu[-1])], dtype=np.float64)  # fmt: skip
        PATH[PSB : PMU + 1, : rows.shape[1]] = rows
        return stepper.build_path(PATH, rows[0], rows[1], DS)

    def sample(self) -> np.ndarray:
        """The course array, shape (N_ROWS, capacity); samples in the first columns."""
        PATH = np.zeros((N_ROWS, self.capacity()))
        self.fill(PATH)
        return PATH

    # --- values along the path (vectorised, for analysis and rendering) --------------------
    def curvature(self, s):
        """kappa(s) (1/m)."""
        SB, KB = self.breakpoints()
        return np.vectorize(lambda v: kappa_at(float(v), SB, KB))(s)

    def _per_segment(self, values, s):
        SB = self.breakpoints()[0]
        return np.vectorize(lambda v: values[segment_at(float(v), SB)])(s)

    def band_at(self, s):
        """Half-width of the tolerance band at arc length ``s`` (m)."""
        return self._per_segment(self.segment_values()[0], s)

    def mu_at(self, s):
        """Factor on the road's friction at arc length ``s``."""
        return self._per_segment(self.segment_values()[1], s)


def curve_course(radius, arc_angle, entry=30.0, transition=30.0, exit_transition=0.0,
                 exit=0.0, direction=1, band=1.5, mu_patches=()) -> Course:  # fmt: skip
    """The paper's curve (§3): a straight entry, a clothoid into an arc of ``radius`` (m)
    turning ``arc_angle`` (rad), optionally a clothoid and a straight out; ``direction`` +1
    turns left. ``mu_patches``: ((s_start, s_end, factor), ...) stretches where the road's
    friction is ``factor`` times the scenario's, s measured from the start of the arc."""
    k = direction / radius
    k_end = 0.0 if (exit_transition > 0 or exit > 0) else k
    segs = [
        straight(entry),
        clothoid(transition, k),
        arc(radius * arc_angle, k),
        clothoid(exit_transition, k_end),
        straight(exit) if k_end == 0 else arc(exit, k),
    ]
    if mu_patches:
        segs = _with_patches(segs, entry + transition, mu_patches)
    return Course(tuple(segs), band=band, name="curve")  # fmt: skip


def split(segs, cuts, kappa0=0.0) -> list[Segment]:
    """``segs`` (starting at curvature ``kappa0``) split at the arc lengths ``cuts``: the
    same path, each piece keeping its segment's band and friction."""
    out, s, k_prev = [], 0.0, kappa0
    for g in segs:
        end = s + g.length
        a = s
        for b in [c for c in sorted(cuts) if s < c < end] + [end]:
            frac = (b - s) / g.length if g.length > 0 else 1.0
            kb = k_prev + (g.kappa_end - k_prev) * frac  # linear ramp within the segment
            out.append(Segment(b - a, kb if b < end else g.kappa_end, g.band, g.mu))
            a = b
        s, k_prev = end, g.kappa_end
    return out


def _mid(segs):
    """Arc length of the middle of each segment."""
    ends = np.cumsum([g.length for g in segs])
    return ends - 0.5 * np.array([g.length for g in segs])


def _with_patches(segs, s0, patches):
    """``segs`` split at the patches' ends, each piece with the friction factor of the patch
    that covers it (s of the patches measured from ``s0``)."""
    segs = split(segs, {s0 + a for a, _, _ in patches} | {s0 + b for _, b, _ in patches})
    out = []
    for g, mid in zip(segs, _mid(segs) - s0, strict=True):
        f = next((m for lo, hi, m in patches if lo <= mid < hi), 1.0)
        out.append(Segment(g.length, g.kappa_end, g.band, g.mu * f))
    return out


def s_curve(length, offset, ramp=0.125, band=None) -> tuple[Segment, ...]:
    """A lateral shift by ``offset`` m (positive to the left) over ``length`` m, heading
    unchanged: clothoid, arc, clothoid to zero, and the same mirrored, each clothoid
    ``ramp * length`` long. The peak curvature is solved so that the exact path (heading
    integrated in closed form, positions by Simpson's rule) ends ``offset`` to the side."""
    lc, la = ramp * length, (0.5 - 2.0 * ramp) * length

    def pieces(k):
        return (clothoid(lc, k, band=band), arc(la, k, band=band), clothoid(lc, 0.0, band=band),
                clothoid(lc, -k, band=band), arc(la, -k, band=band),
                clothoid(lc, 0.0, band=band))  # fmt: skip

    def shift(k):
        c = Course(pieces(k))
        ds = length / 4000.0
        P = np.zeros((N_ROWS, int(math.ceil((length + TAIL) / ds)) + 2))
        SB, KB = c.breakpoints()
        stepper.build_path(P, SB, KB, ds)
        return P[PY, int(round(length / ds))]

    k0, y0 = 0.0, 0.0  # secant steps on the peak curvature from y(0) = 0
    k = 6.0 * offset / (length * length)
    for _ in range(30):
        y = shift(k)
        if abs(y - offset) < 1e-9 or y == y0:
            break
        k, k0, y0 = k + (offset - y) * (k - k0) / (y - y0), k, y
    return pieces(k)
