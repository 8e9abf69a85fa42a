"""Compiled geometry of a course's reference path: sampling, curvature and projection.

A path is described by its curvature kappa(s), piecewise linear in the arc length s
between any number of breakpoints (a clothoid is a linear ramp of kappa, an arc or a
straight a constant; :class:`fourws_gym.envs.course.Course` builds them from segments).
Heading is its exact integral; positions are integrated by Simpson's rule and sampled
every ``ds`` metres, beyond the end of the path by a tail that continues the last
curvature, so that the projection of a car near the end stays well defined.

One float64 array ``PATH`` (``N_ROWS``, capacity) holds a course for the compiled step:
the samples (rows ``PX, PY, PPSI, PKAPPA``, sample i at s = i ds) and, in their first
``n_brk`` columns, the breakpoints (``PSB`` arc length, ``PKB`` curvature) and the values
of each segment k between breakpoints k and k + 1 (``PBAND`` the band's half-width,
``PMU`` the road's friction factor). The compiled builders and the projection serve the
single and the vector env alike.
"""

from __future__ import annotations

import math

from ..compiled.cache import njit
from ..fastmath import NO_NRT

#: Rows of a course array ``PATH`` (shape (N_ROWS, capacity)): the samples, then the
#: breakpoints and the per-segment values (module doc).
ROW_FIELDS = ("x", "y", "psi", "kappa", "s_break", "kappa_break", "band", "mu")
ROW = {name: i for i, name in enumerate(ROW_FIELDS)}
PX, PY, PPSI, PKAPPA = ROW["x"], ROW["y"], ROW["psi"], ROW["kappa"]
PSB, PKB, PBAND, PMU = ROW["s_break"], ROW["kappa_break"], ROW["band"], ROW["mu"]
N_ROWS = len(ROW_FIELDS)
TAIL = 60.0  # m of path sampled beyond its end


@njit(**NO_NRT)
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


@njit(**NO_NRT)
def dkappa_ds(s, SB, KB):
    """d kappa / d s at ``s`` (the clothoid's sharpness; zero on straights and arcs)."""
    n = SB.shape[0]
    for i in range(n - 1):
        if SB[i] <= s < SB[i + 1]:
            L = SB[i + 1] - SB[i]
            return (KB[i + 1] - KB[i]) / L if L > 0.0 else 0.0
    return 0.0


@njit(**NO_NRT)
def segment_at(s, SB):
    """Index k of the segment [SB[k], SB[k + 1]) holding arc length ``s``, skipping
    segments of zero length (the first segment before the start, the last non-empty one
    from the end on)."""
    for k in range(SB.shape[0] - 2, 0, -1):
        if s >= SB[k] and SB[k + 1] > SB[k]:
            return k
    return 0


@njit()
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


@njit()
def _psi_walk(s, SB, KB, k, pre, g):
    """:func:`_psi_at` for a stream of non-decreasing ``s``, the same bits without its
    division per segment: ``k`` the segment of the last ``s`` (the first non-empty one
    that reaches it; ``n - 1`` past the end), ``pre`` the heading at its start (the full
    segments' terms summed in order, as :func:`_psi_at` sums them), ``g`` its
    0.5 (kappa_k+1 - kappa_k) / L_k. Returns (psi, k, pre, g)."""
    n = SB.shape[0]
    while k < n - 1:
        L = SB[k + 1] - SB[k]
        if L > 0.0 and s <= SB[k + 1]:
            break
        if L > 0.0:
            pre += KB[k] * L + g * L * L  # the segment in full (u = L)
        k += 1
        if k < n - 1 and SB[k + 1] - SB[k] > 0.0:
            g = 0.5 * (KB[k + 1] - KB[k]) / (SB[k + 1] - SB[k])
    if k == n - 1:
        return pre + KB[n - 1] * (s - SB[n - 1]), k, pre, g
    u = min(max(s - SB[k], 0.0), SB[k + 1] - SB[k])
    return pre + (KB[k] * u + g * u * u), k, pre, g


@njit()
def build_path(PATH, SB, KB, ds):
    """Sample the path into ``PATH`` (N_ROWS, capacity); returns the number of samples."""
    n = min(PATH.shape[1], int(math.ceil((SB[SB.shape[0] - 1] + TAIL) / ds)) + 1)
    x = 0.0
    y = 0.0
    # the headings at s + ds / 2 and s + ds (:func:`_psi_at`): two non-decreasing streams
    g0 = 0.5 * (KB[1] - KB[0]) / (SB[1] - SB[0]) if SB[1] > SB[0] else 0.0
    km, prem, gm = 0, 0.0, g0
    k1, pre1, g1 = 0, 0.0, g0
    psi, k1, pre1, g1 = _psi_walk(0.0, SB, KB, k1, pre1, g1)
    c0 = math.cos(psi)
    s0 = math.sin(psi)
    for i in range(n):
        s = i * ds
        if i > 0 and s != (i - 1) * ds + ds:  # (else the last sample's end is this s)
            psi = _psi_at(s, SB, KB)
            c0 = math.cos(psi)
            s0 = math.sin(psi)
        PATH[PX, i] = x
        PATH[PY, i] = y
        PATH[PPSI, i] = psi
        PATH[PKAPPA, i] = kappa_at(s, SB, KB)
        # Simpson's rule over [s, s + ds] for dx/ds = cos psi, dy/ds = sin psi
        pm, km, prem, gm = _psi_walk(s + 0.5 * ds, SB, KB, km, prem, gm)
        p1, k1, pre1, g1 = _psi_walk(s + ds, SB, KB, k1, pre1, g1)
        c1 = math.cos(p1)
        s1 = math.sin(p1)
        x += ds / 6.0 * (c0 + 4.0 * math.cos(pm) + c1)
        y += ds / 6.0 * (s0 + 4.0 * math.sin(pm) + s1)
        psi, c0, s0 = p1, c1, s1
    return n


@njit(**NO_NRT)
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
