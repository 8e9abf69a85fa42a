"""Reference path of the curve task (paper §3): straight entry, clothoid, arc, optional exit.

The path is described by its curvature kappa(s), piecewise linear in the arc length s
between breakpoints (a clothoid is a linear ramp of kappa). Heading is its exact integral;
positions are integrated by Simpson's rule and sampled every ``ds`` metres, beyond the end
of the path by a tail that continues the last curvature, so that the projection of a car
near the end stays well defined. Compiled builders and the projection serve the single and
the vector env alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from ..fastmath import NO_NRT

#: Rows of a sampled path array (shape (N_ROWS, capacity)); sample i is at s = i * ds.
PX, PY, PPSI, PKAPPA = range(4)
N_ROWS = 4
N_BREAK = (
    6  # breakpoints: start, end of entry, end of clothoid, end of arc, end of exit clothoid, end
)
TAIL = 60.0  # m of path sampled beyond its end


@nb.njit(cache=True, **NO_NRT)
def kappa_at(s, SB, KB):
    """Curvature (1/m) at arc length ``s``: linear between breakpoints, constant outside."""
    n = SB.shape[0]
    if s <= SB[0]:
        return KB[0]
    for i in range(n - 1):
        if s <= SB[i + 1]:
            L = SB[i + 1] - SB[i]
            if L <= 0.0:
                return KB[i + 1]
            return KB[i] + (KB[i + 1] - KB[i]) * (s - SB[i]) / L
    return KB[n - 1]


@nb.njit(cache=True, **NO_NRT)
def dkappa_ds(s, SB, KB):
    """d kappa / d s at ``s`` (the clothoid's sharpness; zero on straights and arcs)."""
    n = SB.shape[0]
    for i in range(n - 1):
        if SB[i] <= s < SB[i + 1]:
            L = SB[i + 1] - SB[i]
            return (KB[i + 1] - KB[i]) / L if L > 0.0 else 0.0
    return 0.0


@nb.njit(cache=True)
def _psi_at(s, SB, KB):
    """Heading (rad), the exact integral of the piecewise-linear curvature."""
    psi = 0.0
    n = SB.shape[0]
    for i in range(n - 1):
        L = SB[i + 1] - SB[i]
        if L <= 0.0:
            continue
        u = min(max(s - SB[i], 0.0), L)
        psi += KB[i] * u + 0.5 * (KB[i + 1] - KB[i]) / L * u * u
        if s <= SB[i + 1]:
            return psi
    return psi + KB[n - 1] * (s - SB[n - 1])


@nb.njit(cache=True)
def build_path(PATH, SB, KB, ds):
    """Sample the path into ``PATH`` (N_ROWS, capacity); returns the number of samples."""
    n = min(PATH.shape[1], int(math.ceil((SB[SB.shape[0] - 1] + TAIL) / ds)) + 1)
    x = 0.0
    y = 0.0
    for i in range(n):
        s = i * ds
        psi = _psi_at(s, SB, KB)
        PATH[PX, i] = x
        PATH[PY, i] = y
        PATH[PPSI, i] = psi
        PATH[PKAPPA, i] = kappa_at(s, SB, KB)
        # Simpson's rule over [s, s + ds] for dx/ds = cos psi, dy/ds = sin psi
        pm = _psi_at(s + 0.5 * ds, SB, KB)
        p1 = _psi_at(s + ds, SB, KB)
        x += ds / 6.0 * (math.cos(psi) + 4.0 * math.cos(pm) + math.cos(p1))
        y += ds / 6.0 * (math.sin(psi) + 4.0 * math.sin(pm) + math.sin(p1))
    return n


@nb.njit(cache=True, **NO_NRT)
def project(PATH, n, ds, idx, px, py):
    """Project point (px, py) on the sampled path, searching from segment ``idx``.

    Returns ``(s, e_y, psi_path, idx)``: arc length of the foot point, signed lateral
    error (positive = left of the path), path heading there, and the segment index. The
    search walks segment by segment from the previous one, so the projection never jumps
    between distant parts of the path.
    """
    i = int(idx)
    if i < 0:
        i = 0
    if i > n - 2:
        i = n - 2
    t = 0.0
    for _ in range(n):
        dx = PATH[PX, i + 1] - PATH[PX, i]
        dy = PATH[PY, i + 1] - PATH[PY, i]
        t = ((px - PATH[PX, i]) * dx + (py - PATH[PY, i]) * dy) / (dx * dx + dy * dy)
        if t > 1.0 and i < n - 2:
            i += 1
        elif t < 0.0 and i > 0:
            i -= 1
        else:
            break
    dx = PATH[PX, i + 1] - PATH[PX, i]
    dy = PATH[PY, i + 1] - PATH[PY, i]
    ln = math.sqrt(dx * dx + dy * dy)
    e_y = (dx * (py - PATH[PY, i]) - dy * (px - PATH[PX, i])) / ln
    psi = PATH[PPSI, i] + t * (PATH[PPSI, i + 1] - PATH[PPSI, i])
    return (i + t) * ds, e_y, psi, i


@dataclass(frozen=True)
class CurvePath:
    """The reference path: entry straight, clothoid transition, arc, optional exit.

    Attributes
    ----------
    radius : arc radius R (m).  arc_angle : angle turned on the arc (rad).
    entry, transition : lengths (m) of the entry straight and the entry clothoid.
    exit_transition, exit : lengths (m) of the exit clothoid and exit straight (0 = none).
    direction : +1 left-hand curve, -1 right-hand curve.
    ds : sampling step (m) of the polyline used for projection.
    """

    radius: float = 100.0
    arc_angle: float = math.pi / 2
    entry: float = 30.0
    transition: float = 30.0
    exit_transition: float = 0.0
    exit: float = 0.0
    direction: int = 1
    ds: float = 0.5

    def __post_init__(self):
        for name in ("radius", "arc_angle", "ds"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"path {name} must be finite and > 0, got {v!r}")
        for name in ("entry", "transition", "exit_transition", "exit"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"path {name} must be finite and >= 0, got {v!r}")
        if self.direction not in (1, -1):
            raise ValueError(
                f"path direction must be +1 (left) or -1 (right), got {self.direction!r}"
            )

    @property
    def length(self) -> float:
        """Arc length of the path from start to end (m)."""
        return (self.entry + self.transition + self.radius * self.arc_angle
                + self.exit_transition + self.exit)  # fmt: skip

    def breakpoints(self):
        """(SB, KB): arc lengths and curvatures of the N_BREAK breakpoints."""
        k = self.direction / self.radius
        s1 = self.entry
        s2 = s1 + self.transition
        s3 = s2 + self.radius * self.arc_angle
        s4 = s3 + self.exit_transition
        s5 = s4 + self.exit
        SB = np.array([0.0, s1, s2, s3, s4, s5])
        k_end = 0.0 if (self.exit_transition > 0 or self.exit > 0) else k
        KB = np.array([0.0, 0.0, k, k, k_end, k_end])
        return SB, KB

    def capacity(self) -> int:
        """Samples needed for this path."""
        return int(math.ceil((self.length + TAIL) / self.ds)) + 2

    def sample(self) -> np.ndarray:
        """The sampled path, shape (N_ROWS, n)."""
        SB, KB = self.breakpoints()
        PATH = np.zeros((N_ROWS, self.capacity()))
        n = build_path(PATH, SB, KB, self.ds)
        return PATH[:, :n]

    def curvature(self, s):
        """kappa(s) (1/m), vectorised."""
        SB, KB = self.breakpoints()
        return np.vectorize(lambda v: kappa_at(float(v), SB, KB))(s)
