"""Inlined double-precision atan and sin/cos for the kernel's hot path (Cephes algorithms).

libm's atan/sin/cos are opaque calls (~8 ns each here) that serialise the four wheels'
tyre evaluations; these inline into the caller (LLVM's ``alwaysinline``, numba's
``forceinline``), where the compiler interleaves and pipelines them (~1 ns each).
Accuracy: within 2 ulp of numpy over the tested ranges (``tests/test_fastmath.py``);
sin/cos for |x| < 1e8 (a libm fallback beyond would be speculated by LLVM into the hot
path and cost 6x). Cephes Mathematical Library, S. L. Moshier, atan.c, sin.c.
"""

from __future__ import annotations

import math

import numba.core.cpu as _cpu

from .compiled.cache import njit

#: LLVM fast-math flags of the compiled physics (no "nnan"/"ninf": NaN must propagate).
#: No "reassoc" either: every expression is evaluated in the order it is written, so that
#: one function gives the same bits inlined into the single-car step and into the loop over
#: the cars of the batched step (LLVM regroups reassociable expressions by the rank of
#: their operands, which the surrounding code sets). "contract" fuses a * b + c into an FMA
#: where one operand of the addition is a product; :func:`mul` keeps a product out of it
#: where both are (which product LLVM fuses depends on their order: the same rank again).
#: The functions below are compiled with them: atan, sin and cos evaluate Cephes' exact
#: argument reduction and their polynomials in the order written.
FM = {"nsz", "arcp", "contract", "afn"}
#: FM with "reassoc", for :func:`acc` alone (a reduction the compiler vectorises).
FM_SUM = FM | {"reassoc"}

#: numba options of the hot path's compiled functions, which never allocate: no reference
#: counting. Where a function's control flow branches, numba's refcount pruning leaves
#: its array arguments' incref / decref in place: non-inlined calls with an atomic add,
#: about 330 per env step (tens of percent of the step) without this. (A numba option
#: of long standing but underscored: where a numba lacks it, the code runs with NRT.)
NO_NRT = {"_nrt": False} if hasattr(_cpu.CPUTargetOptions, "_nrt") else {}


@njit(error_model="numpy", fastmath=False, forceinline=True, **NO_NRT)
def mul(a, b):
    """``a * b`` rounded on its own, never fused into an FMA (compiled without fast-math,
    set explicitly: numba's callees inherit their caller's flags where they set none).

    Used in the sums of two products, ``c * d + mul(a, b)``, which LLVM would otherwise
    fuse on either side depending on the order in which the surrounding code leaves the
    operands: here always into the FMA of ``c * d`` and the rounded ``a b``."""
    return a * b


@njit(error_model="numpy", fastmath=FM_SUM, forceinline=True, **NO_NRT)
def acc(s, x):
    """``s + x`` that LLVM may reassociate: the accumulation of a reduction that the
    compiler vectorises (the wheel loop's axle sums: exact terms, two of them non-zero,
    whose sum is the same in any order)."""
    return s + x


_P0, _P1, _P2, _P3, _P4 = (
    -8.750608600031904122785e-01, -1.615753718733365076637e1, -7.500855792314704667340e1,
    -1.228866684490136173410e2, -6.485021904942025371773e1,
)  # fmt: skip
_Q0, _Q1, _Q2, _Q3, _Q4 = (
    2.485846490142306297962e1, 1.650270098316988542046e2, 4.328810604912902668951e2,
    4.853903996359136964868e2, 1.945506571482613964425e2,
)  # fmt: skip
_T3P8 = 2.41421356237309504880  # tan(3 pi / 8)
_MOREBITS = 6.123233995736765886130e-17

_S0, _S1, _S2, _S3, _S4, _S5 = (
    1.58962301576546568060e-10, -2.50507477628578072866e-8, 2.75573136213857245213e-6,
    -1.98412698295895385996e-4, 8.33333333332211858878e-3, -1.66666666666666307295e-1,
)  # fmt: skip
_C0, _C1, _C2, _C3, _C4, _C5 = (
    -1.13585365213876817300e-11, 2.08757008419747316778e-9, -2.75573141792967388112e-7,
    2.48015872888517045348e-5, -1.38888888888730564116e-3, 4.16666666666665929218e-2,
)  # fmt: skip
_DP1, _DP2, _DP3 = 7.85398125648498535156e-1, 3.77489470793079817668e-8, 2.69515142907905952645e-15
_FOPI = 1.27323954473516268615  # 4 / pi


@njit(fastmath=FM, error_model="numpy", forceinline=True, **NO_NRT)
def fatan(x):
    """arctan(x), all finite x; NaN propagates.

    Branch-free (one-level selects only), so that a loop over the four wheels of a car
    compiles to SIMD: Cephes' three ranges are chosen by selects, not by jumps.
    """
    ax = abs(x)
    big = ax > _T3P8
    mid = ax > 0.66
    num = ax - 1.0 if mid else ax
    num = -1.0 if big else num
    den = ax + 1.0 if mid else 1.0
    den = ax if big else den
    y = 0.25 * math.pi if mid else 0.0
    y = 0.5 * math.pi if big else y
    extra = 0.5 * _MOREBITS if mid else 0.0
    extra = _MOREBITS if big else extra
    z = num / den
    zz = z * z
    z6 = zz * zz * zz
    # Cephes' P(zz) (degree 4) and Q(zz) (monic, degree 5) by Estrin's scheme: the same
    # polynomials with a shorter dependency chain than Horner's
    p = (_P0 * zz + _P1) * z6 + ((_P2 * zz + _P3) * zz + _P4)
    q = ((zz + _Q0) * zz + _Q1) * z6 + ((_Q2 * zz + _Q3) * zz + _Q4)
    r = y + (z * zz * p / q + z + extra)
    return math.copysign(r, x)


@njit(fastmath=FM, error_model="numpy", forceinline=True, **NO_NRT)
def fsincos(x):
    """(sin x, cos x) for |x| < 1e8 (Cephes' reduction holds to ~1e9); NaN propagates.

    Cephes' reduction to |z| <= pi/4 by the even multiple y of pi/4 next above
    floor(4|x|/pi), done in floating point (no integer conversion, which costs more than
    the polynomials here); the octant is picked by selects (branch-free, as :func:`fatan`).
    """
    ax = abs(x)
    y = 2.0 * math.floor(0.5 * (ax * _FOPI) + 0.5)  # even multiple of pi/4
    q = y - 8.0 * math.floor(y * 0.125)  # octant 0, 2, 4 or 6
    z = ((ax - y * _DP1) - y * _DP2) - y * _DP3
    zz = z * z
    ps = z + z * zz * (((((_S0 * zz + _S1) * zz + _S2) * zz + _S3) * zz + _S4) * zz + _S5)
    pc = (
        1.0
        - 0.5 * zz
        + zz * zz * (((((_C0 * zz + _C1) * zz + _C2) * zz + _C3) * zz + _C4) * zz + _C5)
    )
    # octant 0: (ps, pc); 2: (pc, -ps); 4: (-ps, -pc); 6: (-pc, ps)
    swap = (q == 2.0) | (q == 6.0)
    neg_c = (q == 2.0) | (q == 4.0)
    s = pc if swap else ps
    c = ps if swap else pc
    s = -s if q >= 4.0 else s
    c = -c if neg_c else c
    return (-s if x < 0.0 else s), c


@njit(fastmath=FM, error_model="numpy", forceinline=True, **NO_NRT)
def fcos(x):
    """cos x as :func:`fsincos`, with a short path for |x| <= pi/4 (a body roll angle):
    there the polynomial applies to x itself, without the reduction's latency."""
    if abs(x) <= 0.25 * math.pi:
        zz = x * x
        return (
            1.0
            - 0.5 * zz
            + zz * zz * (((((_C0 * zz + _C1) * zz + _C2) * zz + _C3) * zz + _C4) * zz + _C5)
        )
    return fsincos(x)[1]
