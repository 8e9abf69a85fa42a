"""The compiled physics kernel: right-hand sides of Models I, II, III and classical RK4.

One definition of the equations (:func:`rhs`) serves the single-vehicle step, the
batched step and the fixed-step integrator behind :func:`fourws_gym.simulate`.
Everything here is compiled by numba and cached (the package's ``njit``:
:mod:`fourws_gym.compiled.cache`); parameters come pre-derived in one float64 vector
built once by :func:`pack_params`, so a step allocates nothing and re-derives nothing.
Model III's four wheels are one loop over a wheel table in that vector (:func:`_wheel`),
branch-free and with only reductions, which the compiler turns into 4-lane SIMD: the
wheels' chains of divisions and arctangents run side by side. The hot functions run
without numba's reference counting (``fastmath.NO_NRT``).

State vector (ISO 8855, MODEL.md §1), indices in :data:`STATE_FIELDS`:
``V`` lateral velocity, ``p`` roll rate, ``r`` yaw rate, ``phi`` roll angle, ``X, Y, psi``
ground-frame pose of the CG. Model I leaves ``p`` and ``phi`` at zero.

Weight-transfer loop (MODEL.md §4). Model III's normal loads depend on
a_y = dV/dt + U r, which depends on the tyre forces, which depend on the loads. The loads
are affine in a_y (eqs 31-42), so the kernel resolves the loop explicitly by Newton's
method on a_y: around a point a_y* it evaluates each tyre's force F_j and its analytic
load sensitivity dF_j/dF_z, writes Sum F_y and Sum M_z as affine functions of a_y, and
solves eqs (19, 20) for (dV/dt, dp/dt) with the loop closed to first order. The start
a_y* is the lateral acceleration carried by the suspension, from the body-roll state:
eq (20) with dp/dt = 0 gives a_y* = -Sum M_x / (m_s h_ra). Against a tightly iterated
reference over a curve entry to a_y ~ 6 m/s^2, one Newton step (the default,
``n_newton=1``) leaves a residual below 2e-4 m/s^2 in dV/dt (and in dp/dt h_ra, dr/dt L),
two steps below 1e-7 and three below 1e-11 (``tests/test_models.py`` checks the three).
The right-hand side stays a pure function of the state, so RK4 keeps its order. Model II
has no load transfer and Model I is linear: both are exact.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from .compiled.cache import njit
from .fastmath import FM as _FM
from .fastmath import NO_NRT, acc, fatan, fcos, fsincos, mul
from .fields import index
from .tires import MAGIC, TIRE_NCOEF, mf52, tire_eval

# --- state ---------------------------------------------------------------------------------
STATE_FIELDS = ("V", "p", "r", "phi", "X", "Y", "psi")
_S = index(STATE_FIELDS)
S_V, S_P, S_R, S_PHI, S_X, S_Y, S_PSI = (_S[n] for n in STATE_FIELDS)
N_STATE = len(STATE_FIELDS)

MODELS = {"I": 1, "II": 2, "III": 3}
#: The kernel's ``model`` argument for Model III with Magic Formula tyres on every wheel
#: (:func:`magic_formula_only`: every registered env's vehicle): None, passed as a constant,
#: compiles a specialisation that holds no other model's or tyre's code (numba prunes the
#: branches on a None argument). Its results are Model III's, bit for bit.
MODEL_III_MF = None

# --- outputs (written by rhs at the evaluated state) ------------------------------------------
OUTPUT_FIELDS = (
    "beta", "a_y", "F_yx", "sum_Fy", "sum_Mz", "sum_Mx", "F_traction", "lift_off",
    "dV", "dp", "dr",
    "alpha_1", "alpha_2", "alpha_3", "alpha_4",
    "Fz_1", "Fz_2", "Fz_3", "Fz_4",
    "Fy_1", "Fy_2", "Fy_3", "Fy_4",
)  # fmt: skip
_O = index(OUTPUT_FIELDS)
O_BETA, O_AY, O_FYX, O_SFY, O_SMZ = _O["beta"], _O["a_y"], _O["F_yx"], _O["sum_Fy"], _O["sum_Mz"]
O_SMX, O_FTRAC, O_LIFT = _O["sum_Mx"], _O["F_traction"], _O["lift_off"]
O_DV, O_DP, O_DR = _O["dV"], _O["dp"], _O["dr"]
O_ALPHA, O_FZ, O_FY = _O["alpha_1"], _O["Fz_1"], _O["Fy_1"]  # (wheels 1-4 follow each)
N_OUT = len(OUTPUT_FIELDS)

# --- packed parameters -------------------------------------------------------------------
_PARAM_FIELDS = (
    "m", "m_s", "I_z", "I_xs", "a", "b", "L", "t_f", "t_r", "h_ra", "K_roll", "D_roll",
    "msgh",        # m_s g h_ra
    "fzs_f",       # static load of one front wheel
    "fzs_r",       # static load of one rear wheel
    "wf_phi",      # front transfer per unit a_y from body roll, times 1/cos(phi): eq (33)
    "wf_0",        # front transfer per unit a_y from roll centre + unsprung mass: (35, 37)
    "wr_phi",      # rear, eq (34)
    "wr_0",        # rear, eqs (36, 38)
    "C_F", "C_R",  # Model I axle cornering stiffnesses
    "n_newton",
    "inv_Iz",      # 1 / I_z
    "inv_mh",      # 1 / (m_s h_ra)
    "n_wheel",     # 4: the wheel loop's trip count, read at run time, bound by 4 (_wheel_sums)
)  # fmt: skip
_P = index(_PARAM_FIELDS)
P_M, P_MS, P_IZ, P_IXS, P_A, P_B = _P["m"], _P["m_s"], _P["I_z"], _P["I_xs"], _P["a"], _P["b"]
P_L, P_TF, P_TR, P_HRA = _P["L"], _P["t_f"], _P["t_r"], _P["h_ra"]
P_KROLL, P_DROLL, P_MSGH = _P["K_roll"], _P["D_roll"], _P["msgh"]
P_FZSF, P_FZSR = _P["fzs_f"], _P["fzs_r"]
P_WF_PHI, P_WF_0, P_WR_PHI, P_WR_0 = _P["wf_phi"], _P["wf_0"], _P["wr_phi"], _P["wr_0"]
P_CF, P_CR, P_NNEWTON = _P["C_F"], _P["C_R"], _P["n_newton"]
P_INV_IZ, P_INV_MH, P_NWHEEL = _P["inv_Iz"], _P["inv_mh"], _P["n_wheel"]
P_TIRE_F = len(_PARAM_FIELDS)
P_TIRE_R = P_TIRE_F + TIRE_NCOEF
# Wheel table: row k of wheel j (0 front left, 1 front right, 2 rear left, 3 rear right)
# at P[P_WHEEL + 4 k + j], so that the kernel's loop over the wheels reads each row as one
# 4-wide vector. Rows: front axle (1/0), side (-1 left, +1 right: the sign of the load
# transfer), x of the axle (a, -b), signed half track (the U -/+ t r of eqs 26-29), static
# load, offset of the tyre's block in P, then the tyre's TIRE_NCOEF coefficients.
_WHEEL_ROWS = ("front", "side", "x_axle", "track", "fz_static", "tire_offset")
_WR = index(_WHEEL_ROWS)
W_FRONT, W_SIDE, W_X, W_TRACK = _WR["front"], _WR["side"], _WR["x_axle"], _WR["track"]
W_FZS, W_OFF = _WR["fz_static"], _WR["tire_offset"]
W_TIRE = len(_WHEEL_ROWS)
P_WHEEL = P_TIRE_R + TIRE_NCOEF
N_PARAM = P_WHEEL + 4 * (W_TIRE + TIRE_NCOEF)


def pack_params(params, n_newton: int = 1) -> np.ndarray:
    """Derive, once, every constant the kernel needs from a :class:`VehicleParams`.

    ``n_newton`` is the number of Newton steps on the weight-transfer loop (module doc).
    """
    if not isinstance(n_newton, int) or n_newton < 1:
        raise ValueError(f"n_newton must be an integer >= 1, got {n_newton!r}")
    p = params
    P = np.zeros(N_PARAM)
    P[P_M], P[P_MS], P[P_IZ], P[P_IXS] = p.m, p.m_s, p.I_z, p.I_xs
    P[P_A], P[P_B], P[P_L], P[P_TF], P[P_TR] = p.a, p.b, p.L, p.t_f, p.t_r
    P[P_HRA], P[P_KROLL], P[P_DROLL] = p.h_ra, p.K_roll, p.D_roll
    P[P_MSGH] = p.m_s * p.g * p.h_ra
    P[P_FZSF], P[P_FZSR] = p.fz_static_front, p.fz_static_rear
    P[P_WF_PHI] = p.m_s * p.h_ra * (p.K_f / p.K_roll) / (2 * p.t_f)  # (33)
    P[P_WF_0] = (p.m_s * (p.b / p.L) * p.h_f + p.m_uf * p.h_uf) / (2 * p.t_f)  # (35, 37)
    P[P_WR_PHI] = p.m_s * p.h_ra * (p.K_r / p.K_roll) / (2 * p.t_r)  # (34), with K_r
    P[P_WR_0] = (p.m_s * (p.a / p.L) * p.h_r + p.m_ur * p.h_ur) / (2 * p.t_r)  # (36, 38)
    P[P_CF], P[P_CR] = p.C_F, p.C_R
    P[P_NNEWTON] = n_newton
    P[P_INV_IZ] = 1.0 / p.I_z
    P[P_INV_MH] = 1.0 / (p.m_s * p.h_ra)
    P[P_NWHEEL] = 4
    P[P_TIRE_F : P_TIRE_F + TIRE_NCOEF] = p.tire_front.kernel_coeffs()
    P[P_TIRE_R : P_TIRE_R + TIRE_NCOEF] = p.tire_rear.kernel_coeffs()
    wheel = P[P_WHEEL:].reshape(W_TIRE + TIRE_NCOEF, 4)  # a view: row k, wheel j
    wheel[W_FRONT] = (1.0, 1.0, 0.0, 0.0)
    wheel[W_SIDE] = (-1.0, 1.0, -1.0, 1.0)
    wheel[W_X] = (p.a, p.a, -p.b, -p.b)
    wheel[W_TRACK] = (-p.t_f, p.t_f, -p.t_r, p.t_r)
    wheel[W_FZS] = (p.fz_static_front,) * 2 + (p.fz_static_rear,) * 2
    wheel[W_OFF] = (P_TIRE_F,) * 2 + (P_TIRE_R,) * 2
    for j, off in enumerate((P_TIRE_F, P_TIRE_F, P_TIRE_R, P_TIRE_R)):
        wheel[W_TIRE:, j] = P[off : off + TIRE_NCOEF]
    return P


_f8, _i8, _vec = nb.float64, nb.int64, nb.float64[::1]
#: The wheel functions take ``generic``: None for Magic Formula tyres on every wheel, known
#: when compiled (numba prunes the branches on a None argument: no other tyre's code is
#: compiled, :data:`MODEL_III_MF`), or a run-time flag (any tyre, by its code).


@njit(error_model="numpy", fastmath=_FM, forceinline=True, **NO_NRT)
def _wheel(P, j, generic, V, r, U, df, dr, ay, wf, wr, mu):
    """Wheel ``j`` of Model III at the lateral acceleration ``ay``.

    Slip angle, eqs (26)-(29); normal load, eqs (39)-(42) with the transfer ``wf``, ``wr``
    per unit a_y; tyre force F and its a_y sensitivity g = dF/dF_z * dF_z/da_y (zero for a
    lifted wheel). Returns (alpha, dF_z/da_y, F, g). ``generic`` (True) selects the tyre by
    its code (:func:`tire_eval`); otherwise (False, None) the tyre is Magic Formula, read
    from the wheel table.
    """
    t = P_WHEEL + j
    front = P[t + 4 * W_FRONT]
    rear = 1.0 - front
    side = P[t + 4 * W_SIDE]
    alpha = front * df + rear * dr - fatan((V + P[t + 4 * W_X] * r) / (U + P[t + 4 * W_TRACK] * r))
    dfz = side * (front * wf + rear * wr)
    fz = P[t + 4 * W_FZS] + dfz * ay
    if generic is not None and generic:
        F, dF = tire_eval(P, int(P[t + 4 * W_OFF]), alpha, max(fz, 0.0), mu)
    else:
        F, dF = mf52(P, t + 4 * W_TIRE, 4, alpha, fz, mu)
    return alpha, dfz, F, (dfz * dF if fz > 0.0 else 0.0)


@njit(error_model="numpy", fastmath=_FM, forceinline=True, **NO_NRT)
def _axle_add(P, j, F, g, ff, fr, xf, xr, gf, gr, yf, yr):
    """Wheel ``j``'s force ``F`` and sensitivity ``g`` added to the axle sums (F_front,
    F_rear, right - left F_front, right - left F_rear, and the same four of g). The masks
    are 0 or 1 and the sides +-1: every term is exact and each sum has two non-zero terms,
    so that any order of the additions gives the same bits (:func:`acc`)."""
    front = P[P_WHEEL + 4 * W_FRONT + j]
    rear = 1.0 - front
    side = P[P_WHEEL + 4 * W_SIDE + j]
    return (acc(ff, front * F), acc(fr, rear * F), acc(xf, front * side * F),
            acc(xr, rear * side * F), acc(gf, front * g), acc(gr, rear * g),
            acc(yf, front * side * g), acc(yr, rear * side * g))  # fmt: skip


@njit(error_model="numpy", fastmath=_FM, forceinline=True, **NO_NRT)
def _wheel_sums(P, generic, V, r, U, df, dr, ay, wf, wr, mu):
    """Axle sums (:func:`_axle_add`) over the four wheels of :func:`_wheel`. A loop over
    the wheels with only reductions (no stores), which the compiler turns into 4-lane SIMD.
    Its trip count is ``min(P[n_wheel], 4)`` (always 4), known to LLVM as at most 4 but not
    as a constant:

    - a constant count lets LLVM unroll the loop before it inlines the wheel (a
      ``forceinline`` call), and the unrolled copies then stay scalar;
    - an unbounded run-time count lets the loop vectoriser pick the CPU's widest vectors:
      with AVX-512 on AMD Zen 4/5 (where LLVM does not prefer 256-bit vectors) 8 lanes, a
      vector loop for 8 or more wheels: four wheels take its scalar remainder, at 2.5-3x
      the time of the whole env step;
    - the bound caps the vector width at the 4 wheels (LLVM clamps it to the largest trip
      count): one pass of the 4-lane loop on every CPU with AVX.

    The small functions of the hot path are inlined by LLVM (``forceinline``), not by
    numba (``inline="always"``): numba re-runs its front end on every inlined body at every
    level of nesting, a compile time that grows with the depth of the calls."""
    ff = fr = xf = xr = gf = gr = yf = yr = 0.0
    for j in range(min(int(P[P_NWHEEL]), 4)):
        F, g = _wheel(P, j, generic, V, r, U, df, dr, ay, wf, wr, mu)[2:]
        ff, fr, xf, xr, gf, gr, yf, yr = _axle_add(P, j, F, g, ff, fr, xf, xr, gf, gr, yf, yr)
    return ff, fr, xf, xr, gf, gr, yf, yr


@njit(error_model="numpy", fastmath=_FM, forceinline=True, **NO_NRT)
def _wheel_row(P, j, generic, V, r, U, df, dr, ay_lin, ay, dlt, wf, wr, mu):
    """Wheel ``j``'s outputs at the resolved a_y: slip angle, force (first order in
    a_y - a_y*), load clamped at lift-off, and whether it lifted."""
    alpha, dfz, F, g = _wheel(P, j, generic, V, r, U, df, dr, ay_lin, wf, wr, mu)
    fz = P[P_WHEEL + 4 * W_FZS + j] + dfz * ay
    return alpha, F + mul(g, dlt), max(fz, 0.0), fz <= 0.0


@njit(error_model="numpy", fastmath=_FM, forceinline=True, **NO_NRT)
def _pick(s, j, x):
    """The four sums ``s`` with ``x`` added to sum ``j`` and -0.0 to the others: each sum,
    started at -0.0, ends as its one wheel's value, exactly (x + -0.0 = x for every x), in
    any order of the additions (:func:`acc`)."""
    return (acc(s[0], x if j == 0 else -0.0), acc(s[1], x if j == 1 else -0.0),
            acc(s[2], x if j == 2 else -0.0), acc(s[3], x if j == 3 else -0.0))  # fmt: skip


@njit(error_model="numpy", fastmath=_FM, **NO_NRT)
def _wheel_outputs(P, generic, V, r, U, df, dr, ay_lin, ay, dlt, wf, wr, mu, out):
    """Per-wheel outputs at the resolved a_y (once per env step: not inlined). The wheel
    loop of :func:`_wheel_sums` (4 SIMD lanes), with only reductions: each output a sum
    that picks its wheel's value (:func:`_pick`), stored after the loop (a store in the
    loop would need a run-time check that ``out`` is not ``P``, which LLVM does not add
    to a loop this short)."""
    lifted = False
    al = fy = fz = (-0.0, -0.0, -0.0, -0.0)
    for j in range(min(int(P[P_NWHEEL]), 4)):
        alpha, Fy, Fz, lift = _wheel_row(P, j, generic, V, r, U, df, dr, ay_lin, ay, dlt, wf, wr,
                                         mu)  # fmt: skip
        lifted |= lift
        al, fy, fz = _pick(al, j, alpha), _pick(fy, j, Fy), _pick(fz, j, Fz)
    for j in range(4):
        out[O_ALPHA + j] = al[j]
        out[O_FY + j] = fy[j]
        out[O_FZ + j] = fz[j]
    return lifted


@njit(error_model="numpy", fastmath=_FM, forceinline=True, **NO_NRT)
def _solve_roll(P, ff, fr, gf, gr, cdf, cdr, ay_lin, smx):
    """Eqs (19, 20) with Sum F_y = s0 + s1 (a_y - a_y*) from the axle sums (eq 23 and its
    a_y sensitivity), solved for (a_y, dp/dt)."""
    s0 = ff * cdf + mul(fr, cdr)
    s1 = gf * cdf + mul(gr, cdr)
    m, Ixs = P[P_M], P[P_IXS]
    mh = P[P_MS] * P[P_HRA]
    rhs1 = s0 - s1 * ay_lin
    inv_det = 1.0 / ((m - s1) * Ixs - mul(mh, mh))
    return (rhs1 * Ixs + mul(mh, smx)) * inv_det, ((m - s1) * smx + mul(mh, rhs1)) * inv_det


@njit(error_model="numpy", fastmath=_FM, **NO_NRT)
def _newton_more(P, generic, V, r, U, df, dr, cdf, cdr, ay, wf, wr, mu, smx):
    """Newton steps 2..n_newton from the a_y of step 1 (not inlined: the default runs one
    step)."""
    dp = 0.0
    ay_lin = ay
    ff = fr = xf = xr = gf = gr = yf = yr = 0.0
    for _ in range(int(P[P_NNEWTON]) - 1):
        ay_lin = ay
        ff, fr, xf, xr, gf, gr, yf, yr = _wheel_sums(P, generic, V, r, U, df, dr, ay, wf, wr, mu)
        ay, dp = _solve_roll(P, ff, fr, gf, gr, cdf, cdr, ay_lin, smx)
    return ay, dp, ay_lin, ff, fr, xf, xr, gf, gr, yf, yr


@njit(error_model="numpy", fastmath=_FM, forceinline=True, **NO_NRT)
def _newton(P, generic, V, r, U, df, dr, cdf, cdr, ay, wf, wr, mu, smx):
    """The weight-transfer loop of Model III (module doc): ``n_newton`` Newton steps on
    a_y from ``ay``. Returns (a_y, dp/dt, a_y* of the last step, the wheel sums there).
    The first step is written out: the default single step runs no loop."""
    ay_lin = ay
    ff, fr, xf, xr, gf, gr, yf, yr = _wheel_sums(P, generic, V, r, U, df, dr, ay, wf, wr, mu)
    ay, dp = _solve_roll(P, ff, fr, gf, gr, cdf, cdr, ay_lin, smx)
    if P[P_NNEWTON] > 1.0:
        return _newton_more(P, generic, V, r, U, df, dr, cdf, cdr, ay, wf, wr, mu, smx)
    return ay, dp, ay_lin, ff, fr, xf, xr, gf, gr, yf, yr


@njit(error_model="numpy", fastmath=_FM, **NO_NRT)
def _newton_generic(P, V, r, U, df, dr, cdf, cdr, ay, wf, wr, mu, smx):
    """:func:`_newton` for tyres other than the Magic Formula (a call: keeps rhs small), with
    ``generic`` the run-time flag read from ``P`` (the wheel functions' generic form)."""
    generic = not (P[P_TIRE_F] == MAGIC and P[P_TIRE_R] == MAGIC)
    return _newton(P, generic, V, r, U, df, dr, cdf, cdr, ay, wf, wr, mu, smx)


@njit(error_model="numpy", fastmath=_FM, forceinline=True, **NO_NRT)
def _roll_moment(P, phi, p):
    """Sum M_x, eq (24) (= the right side of eq 12)."""
    return (P[P_MSGH] - P[P_KROLL]) * phi - mul(P[P_DROLL], p)


@njit(error_model="numpy", fastmath=_FM, forceinline=True, **NO_NRT)
def _transfer(P, p, phi):
    """Model III before its wheels: (Sum M_x, the front and rear lateral load transfer per
    unit a_y, the Newton start a_y*)."""
    smx = _roll_moment(P, phi, p)
    # Lateral load transfer per unit a_y, eqs (31)-(38); left wheels unload in a left turn.
    cphi = fcos(phi)
    wf = P[P_WF_PHI] * cphi + P[P_WF_0]
    wr = P[P_WR_PHI] * cphi + P[P_WR_0]
    # Newton start: a_y carried by the suspension, quasi-static eq (20) (dp/dt = 0)
    return smx, wf, wr, -smx * P[P_INV_MH]


@njit(error_model="numpy", fastmath=_FM, forceinline=True, **NO_NRT)
def _resolved(P, ay, ay_lin, ff, fr, xf, xr, gf, gr, yf, yr, cdf, sdf, cdr, sdr):
    """Model III's forces at the resolved a_y (first order in a_y - a_y*): (a_y - a_y*,
    Sum F_y, Sum M_z, F_yx)."""
    dlt = ay - ay_lin
    ff += gf * dlt
    fr += gr * dlt
    xf += yf * dlt
    xr += yr * dlt
    sfy = ff * cdf + mul(fr, cdr)
    # Sum M_z, eq (25) (per-axle track terms, MODEL.md §4; x = right - left); F_yx, eq (22)
    smz = P[P_A] * ff * cdf - mul(P[P_B] * fr, cdr) - P[P_TF] * xf * sdf - P[P_TR] * xr * sdr
    fyx = -(ff * sdf + mul(fr, sdr))
    return dlt, sfy, smz, fyx


@njit(error_model="numpy", fastmath=_FM, forceinline=True, **NO_NRT)
def _derivatives(model, P, V, p, r, psi, U, ay, dp, smz):
    """The state's time derivative (STATE_FIELDS order) from a_y, dp/dt and Sum M_z
    (``model`` as :func:`rhs`'s):
    dV/dt = a_y - U r, eq (2) / (11) / (21) for r, and the ground-frame kinematics."""
    spsi, cpsi = fsincos(psi)
    return (ay - U * r, dp, smz * P[P_INV_IZ], p if (model is None or model != 1) else 0.0,
            U * cpsi - mul(V, spsi), U * spsi + mul(V, cpsi), r)  # fmt: skip


@njit(error_model="numpy", fastmath=_FM, forceinline=True, **NO_NRT)
def _outputs(P, V, p, r, U, ay, fyx, sfy, smz, smx, dV, dp, dr_, lifted, out, o, st):
    """The outputs every model writes (OUTPUT_FIELDS but the wheels'), output k at
    ``out[o + k * st]`` (a car's own array: 0, 1; a block's rows: its column, BLOCK)."""
    out[o + O_LIFT * st] = 1.0 if lifted else 0.0
    out[o + O_BETA * st] = fatan(V / U)
    out[o + O_AY * st] = ay
    out[o + O_FYX * st] = fyx
    out[o + O_SFY * st] = sfy
    out[o + O_SMZ * st] = smz
    out[o + O_SMX * st] = smx
    # Eq (18) at dU/dt = 0: traction the drive must supply, Sum F_x = F_yx + F_traction.
    out[o + O_FTRAC * st] = -P[P_M] * V * r + mul(P[P_MS] * P[P_HRA] * p, r) - fyx
    out[o + O_DV * st] = dV
    out[o + O_DP * st] = dp
    out[o + O_DR * st] = dr_


@njit(error_model="numpy", fastmath=_FM, forceinline=True, **NO_NRT)
def _model3(P, generic, V, p, r, phi, U, df, dr, cdf, sdf, cdr, sdr, mu, out, full):
    """Model III: four wheels, lateral load transfer per unit a_y (:func:`_transfer`); wheel
    slip angles (26)-(29), loads (39)-(42) (W_L = 0: A_x = 0 at constant U, eq 30), forces;
    eqs (19, 20) resolved for (a_y, dp/dt) by Newton steps; the forces there; with
    ``full``, the per-wheel outputs. ``generic`` as the wheel functions'. Returns (a_y,
    dp/dt, Sum F_y, Sum M_z, F_yx, Sum M_x, lifted). (The batched step,
    :func:`_stage_block`, runs the same functions.)"""
    smx, wf, wr, ay = _transfer(P, p, phi)
    if generic is not None and generic:  # (a call: one inlined wheel loop, the MF's, in rhs)
        ay, dp, ay_lin, ff, fr, xf, xr, gf, gr, yf, yr = _newton_generic(
            P, V, r, U, df, dr, cdf, cdr, ay, wf, wr, mu, smx
        )
    else:
        ay, dp, ay_lin, ff, fr, xf, xr, gf, gr, yf, yr = _newton(
            P, None, V, r, U, df, dr, cdf, cdr, ay, wf, wr, mu, smx
        )
    dlt, sfy, smz, fyx = _resolved(P, ay, ay_lin, ff, fr, xf, xr, gf, gr, yf, yr, cdf, sdf,
                                   cdr, sdr)  # fmt: skip
    lifted = False
    if full != 0.0:  # per-wheel outputs; loads at the resolved a_y, clamped at lift-off
        lifted = _wheel_outputs(P, generic, V, r, U, df, dr, ay_lin, ay, dlt, wf, wr, mu, out)
    return ay, dp, sfy, smz, fyx, smx, lifted


#: The thin wrappers around rhs below (rhs_at, rk4_step, step) are inlined by numba into
#: their callers (``inline="always"``; small bodies, no nested inlining): a compiled
#: function of their own would link, optimise and generate rhs's machine code once more.
#: rhs compiles on first use, once for ``model`` None (:data:`MODEL_III_MF`) and once for
#: an integer model, never per RK4 stage: the stage indices and the ``full`` flag are
#: floats, which numba does not specialise on (an integer or boolean constant argument is a
#: type of its own: each stage would compile this large function anew).


@njit(error_model="numpy", fastmath=_FM, **NO_NRT)
def rhs(model, x, W, k_in, c, k_out, df, dr, cdf, sdf, cdr, sdr, U, mu, P, out, full):
    """Time derivative at the state ``x + c * W[k_in]``, written to ``W[k_out]`` (the RK4
    stages need no temporary state vector or array views); with ``full`` non-zero, also the
    outputs ``out`` there (an RK4 stage needs none of them). ``k_in``, ``k_out``, ``full``:
    floats (above).

    ``model`` is 1, 2 or 3 (:data:`MODELS`), or None: Model III with Magic Formula tyres,
    compiled without the other models' and tyres' code (:data:`MODEL_III_MF`); ``df``,
    ``dr`` front / rear wheel steer (rad) with their cosines and sines ``cdf, sdf, cdr,
    sdr`` (computed once per steer value by the caller); ``U`` forward speed (m/s,
    constant); ``mu`` road friction.
    """
    ki, ko = int(k_in), int(k_out)
    V, p, r, phi, psi = x[S_V], x[S_P], x[S_R], x[S_PHI], x[S_PSI]
    if c != 0.0:  # (never read W otherwise: it may hold anything)
        V += c * W[ki, S_V]
        p += c * W[ki, S_P]
        r += c * W[ki, S_R]
        phi += c * W[ki, S_PHI]
        psi += c * W[ki, S_PSI]
    lifted = False
    af = ar = Ff = Fr = 0.0  # per-axle values of Models I, II (outputs)
    if model is None:  # Model III, Magic Formula (known when compiled: this branch alone)
        ay, dp, sfy, smz, fyx, smx, lifted = _model3(P, None, V, p, r, phi, U, df, dr, cdf,
                                                     sdf, cdr, sdr, mu, out, full)  # fmt: skip
    elif model == 1:
        # Model I, eqs (1)-(6): linear bicycle, axle stiffnesses, small angles.
        a, b = P[P_A], P[P_B]
        af = df - (V + a * r) / U
        ar = dr - (V - b * r) / U
        Ff = P[P_CF] * af
        Fr = P[P_CR] * ar
        sfy = Ff + Fr
        smz = a * Ff - b * Fr
        fyx = -(Ff * df + Fr * dr)
        ay = sfy / P[P_M]
        dp = 0.0
        smx = 0.0
    elif model == 2:
        # Model II, eqs (13)-(17): per axle, nonlinear tyre at static load. (The tyres'
        # offsets come from the wheel table, front-left and rear-left: run-time values, so
        # that tire_eval compiles once.)
        m, Ixs, a, b = P[P_M], P[P_IXS], P[P_A], P[P_B]
        mh = P[P_MS] * P[P_HRA]
        smx = _roll_moment(P, phi, p)
        af = df - fatan((V + a * r) / U)
        ar = dr - fatan((V - b * r) / U)
        Ff = 2.0 * tire_eval(P, int(P[P_WHEEL + 4 * W_OFF]), af, P[P_FZSF], mu)[0]
        Fr = 2.0 * tire_eval(P, int(P[P_WHEEL + 4 * W_OFF + 2]), ar, P[P_FZSR], mu)[0]
        sfy = Ff * cdf + Fr * cdr
        smz = a * Ff * cdf - b * Fr * cdr
        fyx = -(Ff * sdf + Fr * sdr)
        det = m * Ixs - mh * mh
        ay = (sfy * Ixs + mh * smx) / det
        dp = (m * smx + mh * sfy) / det
    else:  # Model III, any tyres (by their codes, at run time)
        generic = not (P[P_TIRE_F] == MAGIC and P[P_TIRE_R] == MAGIC)
        ay, dp, sfy, smz, fyx, smx, lifted = _model3(P, generic, V, p, r, phi, U, df, dr, cdf,
                                                     sdf, cdr, sdr, mu, out, full)  # fmt: skip
    dV, dp, dr_, dphi, dX, dY, dpsi = _derivatives(model, P, V, p, r, psi, U, ay, dp, smz)
    W[ko, S_V] = dV
    W[ko, S_P] = dp
    W[ko, S_R] = dr_
    W[ko, S_PHI] = dphi
    W[ko, S_X] = dX
    W[ko, S_Y] = dY
    W[ko, S_PSI] = dpsi
    if full == 0.0:
        return
    if model == 1 or model == 2:  # one slip angle and force per axle (at the static loads)
        for j in range(4):
            out[O_ALPHA + j] = af if j < 2 else ar
            out[O_FY + j] = 0.5 * (Ff if j < 2 else Fr)
            out[O_FZ + j] = P[P_FZSF] if j < 2 else P[P_FZSR]
    _outputs(P, V, p, r, U, ay, fyx, sfy, smz, smx, dV, dp, dr_, lifted, out, 0, 1)


@njit(inline="always", error_model="numpy", fastmath=_FM, **NO_NRT)
def rhs_at(model, x, df, dr, U, mu, P, W, out):
    """:func:`rhs` at ``x`` itself (derivative in ``W[0]``), steer trigonometry done here."""
    sf, cf = fsincos(df)
    sr, cr = fsincos(dr)
    rhs(model, x, W, 0.0, 0.0, 0.0, df, dr, cf, sf, cr, sr, U, mu, P, out, 1.0)


@njit(error_model="numpy", fastmath=_FM, forceinline=True, **NO_NRT)
def _rk4_update(x, h, k1, k2, k3, k4):
    """Classical RK4's update of one state variable ``x`` from its four stage slopes. (A
    function with the kernel's own flags: rk4_step's body is inlined by numba into callers
    compiled without fast-math, such as the env's step.)"""
    return x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


@njit(inline="always", error_model="numpy", fastmath=_FM, **NO_NRT)
def rk4_step(model, x, df0, dfm, df1, dr0, drm, dr1, U, mu, P, h, W, out):
    """One classical RK4 step of size ``h``, in place on ``x``.

    Steer inputs at the start, middle and end of the step (``df0, dfm, df1`` and likewise
    for the rear). ``W`` is a (>= 4, N_STATE) work array holding the stages k1..k4;
    ``out`` is scratch.
    """
    s0, c0 = fsincos(df0)
    s1, c1 = fsincos(dr0)
    rhs(model, x, W, 0.0, 0.0, 0.0, df0, dr0, c0, s0, c1, s1, U, mu, P, out, 0.0)
    if dfm != df0 or drm != dr0:
        s0, c0 = fsincos(dfm)
        s1, c1 = fsincos(drm)
    rhs(model, x, W, 0.0, 0.5 * h, 1.0, dfm, drm, c0, s0, c1, s1, U, mu, P, out, 0.0)
    rhs(model, x, W, 1.0, 0.5 * h, 2.0, dfm, drm, c0, s0, c1, s1, U, mu, P, out, 0.0)
    if df1 != dfm or dr1 != drm:
        s0, c0 = fsincos(df1)
        s1, c1 = fsincos(dr1)
    rhs(model, x, W, 2.0, h, 3.0, df1, dr1, c0, s0, c1, s1, U, mu, P, out, 0.0)
    for i in range(N_STATE):
        x[i] = _rk4_update(x[i], h, W[0, i], W[1, i], W[2, i], W[3, i])


@njit(inline="always", error_model="numpy", fastmath=_FM, **NO_NRT)
def step(model, x, df, dr, U, mu, P, h, n_sub, W, out):
    """``n_sub`` RK4 steps of size ``h`` with steer held (one env control period).

    Leaves in ``out`` the outputs at the final state.
    """
    for _ in range(n_sub):
        rk4_step(model, x, df, df, df, dr, dr, dr, U, mu, P, h, W, out)
    rhs_at(model, x, df, dr, U, mu, P, W, out)


@njit(error_model="numpy", fastmath=_FM, **NO_NRT)
def step_batch(model, X, DF, DR, U, MU, P, h, n_sub, W, OUT):
    """:func:`step` for N vehicles: rows of ``X`` (N, N_STATE), ``OUT`` (N, N_OUT)."""
    for i in range(X.shape[0]):
        step(model, X[i], DF[i], DR[i], U[i], MU[i], P, h, n_sub, W, OUT[i])


# --- the batched path: blocks of cars side by side in SIMD lanes ------------------------------
#: Cars per block of the batched path (:func:`step_block`; a multiple of every SIMD width).
BLOCK = 32
_SUMS = ("F_front", "F_rear", "dF_front", "dF_rear", "g_front", "g_rear", "dg_front", "dg_rear")
#: Rows of a block's work array, one column per car (structure of arrays): the state, the
#: four RK4 slopes, the state a stage evaluates, Model III's
#: intermediate values (the transfer, the axle sums of :func:`_axle_add`, a_y - a_y*), the
#: step's inputs (steer angles with their cosines and sines, speed, road friction) and the
#: outputs at the final state.
BLOCK_FIELDS = (
    *STATE_FIELDS,
    *(f"k{k}_{name}" for k in range(1, 5) for name in STATE_FIELDS),
    *(f"at_{name}" for name in STATE_FIELDS),  # (X, Y unused)
    "sum_Mx", "w_front", "w_rear", "a_y_lin", *_SUMS, "d_a_y",
    "delta_f", "delta_r", "cos_delta_f", "sin_delta_f", "cos_delta_r", "sin_delta_r", "U", "mu",
    *OUTPUT_FIELDS,
)  # fmt: skip
#: A block is one flat float64 array of BLOCK_LEN: the rows of BLOCK_FIELDS, each BLOCK
#: long, row ``name`` at BLOCK_ROW[name]. Constant offsets only: the compiler sees that the
#: loops over the cars never store where they read (and needs no run-time alias checks).
BLOCK_ROW = {name: k * BLOCK for k, name in enumerate(BLOCK_FIELDS)}
BLOCK_LEN = len(BLOCK_FIELDS) * BLOCK
#: The offsets of the rows the task's batched step fills and reads (``envs/task.py``): ZX
#: (the state, from V), ZDF, ZDR, ZU, ZMU and ZOUT (the outputs); the others are the
#: kernel's own.
ZX, _ZK1, _ZK2 = (BLOCK_ROW[k] for k in ("V", "k1_V", "k2_V"))
_ZK3, _ZK4, _ZAT, _ZSMX = (BLOCK_ROW[k] for k in ("k3_V", "k4_V", "at_V", "sum_Mx"))
_ZWF, _ZWR, _ZAYL, _ZS, _ZDLT = (BLOCK_ROW[k] for k in ("w_front", "w_rear", "a_y_lin",
                                                       "F_front", "d_a_y"))  # fmt: skip
ZDF, ZDR, _ZCDF, _ZSDF = (BLOCK_ROW[k] for k in ("delta_f", "delta_r", "cos_delta_f",
                                                   "sin_delta_f"))  # fmt: skip
_ZCDR, _ZSDR, ZU, ZMU = (BLOCK_ROW[k] for k in ("cos_delta_r", "sin_delta_r", "U", "mu"))
ZOUT = BLOCK_ROW[OUTPUT_FIELDS[0]]
#: A lane without a car (a block's unused lanes, a held car's): the state at rest, no
#: steer, this speed (m/s) and road friction; finite, so that it costs what a car costs.
IDLE_U, IDLE_MU = 20.0, 1.0
_BS = BLOCK  # (the block size: lanes per SIMD block)


def magic_formula_only(model: int, P: np.ndarray) -> bool:
    """Whether this vehicle runs on the kernel's :data:`MODEL_III_MF` specialisation: Model
    III with Magic Formula tyres on both axles (the default of every registered env)."""
    return model == 3 and P[P_TIRE_F] == MAGIC and P[P_TIRE_R] == MAGIC


def batch_supported(model: int, P: np.ndarray) -> bool:
    """Whether :func:`step_block` runs this vehicle: :func:`magic_formula_only` with one
    Newton step (the default of every registered env); other configurations take
    :func:`step` car by car."""
    return magic_formula_only(model, P) and P[P_NNEWTON] == 1


@njit(error_model="numpy", fastmath=_FM, forceinline=True, **NO_NRT)
def _block_wheels(Z, P):
    """Model III's state-dependent part up to its Newton step for the cars of block ``Z``,
    at the states in its rows ``at_*``: the transfer (:func:`_transfer`), then the axle sums
    (:func:`_axle_add`) of the four wheels, wheel by wheel.

    Each loop runs over the cars (the innermost loop, which LLVM vectorises: its body is
    branch-free); the wheel loop is outside, so that one wheel's code (not four) is in the
    compiled loop."""
    for i in range(_BS):
        smx, wf, wr, ay = _transfer(P, Z[_ZAT + S_P * _BS + i], Z[_ZAT + S_PHI * _BS + i])
        Z[_ZSMX + i], Z[_ZWF + i], Z[_ZWR + i], Z[_ZAYL + i] = smx, wf, wr, ay
        for k in range(8):
            Z[_ZS + k * _BS + i] = 0.0
    for j in range(4):
        for i in range(_BS):
            F, g = _wheel(P, j, None, Z[_ZAT + S_V * _BS + i], Z[_ZAT + S_R * _BS + i],
                          Z[ZU + i], Z[ZDF + i], Z[ZDR + i], Z[_ZAYL + i], Z[_ZWF + i],
                          Z[_ZWR + i], Z[ZMU + i])[2:]  # fmt: skip
            s = _axle_add(P, j, F, g, Z[_ZS + i], Z[_ZS + _BS + i], Z[_ZS + 2 * _BS + i],
                          Z[_ZS + 3 * _BS + i], Z[_ZS + 4 * _BS + i], Z[_ZS + 5 * _BS + i],
                          Z[_ZS + 6 * _BS + i], Z[_ZS + 7 * _BS + i])  # fmt: skip
            for k in range(8):
                Z[_ZS + k * _BS + i] = s[k]


@njit(error_model="numpy", fastmath=_FM, forceinline=True, **NO_NRT)
def _block_resolve(Z, P, i):
    """Car ``i``'s Newton step and forces from the rows :func:`_block_wheels` filled:
    (a_y, dp/dt, a - a_y*, Sum F_y, Sum M_z, F_yx)."""
    cdf, sdf, cdr, sdr = Z[_ZCDF + i], Z[_ZSDF + i], Z[_ZCDR + i], Z[_ZSDR + i]
    ff, fr, xf, xr = Z[_ZS + i], Z[_ZS + _BS + i], Z[_ZS + 2 * _BS + i], Z[_ZS + 3 * _BS + i]
    gf, gr, yf, yr = (Z[_ZS + 4 * _BS + i], Z[_ZS + 5 * _BS + i], Z[_ZS + 6 * _BS + i],
                      Z[_ZS + 7 * _BS + i])  # fmt: skip
    ay_lin = Z[_ZAYL + i]
    ay, dp = _solve_roll(P, ff, fr, gf, gr, cdf, cdr, ay_lin, Z[_ZSMX + i])
    dlt, sfy, smz, fyx = _resolved(P, ay, ay_lin, ff, fr, xf, xr, gf, gr, yf, yr, cdf, sdf, cdr,
                                   sdr)  # fmt: skip
    return ay, dp, dlt, sfy, smz, fyx


@njit(error_model="numpy", fastmath=_FM, **NO_NRT)
def _stage_block(Z, c, P):
    """One RK4 stage for the cars of block ``Z``: :func:`rhs` of Model III (Magic Formula,
    one Newton step) at the states ``x + c * k``, ``k`` the slopes in the rows ``k4`` (those
    of the stage before), written to the rows ``k4``."""
    shift = c != 0.0  # (as rhs: the slopes are never read otherwise)
    for i in range(_BS):
        for s in (S_V, S_P, S_R, S_PHI, S_PSI):
            x = Z[ZX + s * _BS + i]
            Z[_ZAT + s * _BS + i] = x + c * Z[_ZK4 + s * _BS + i] if shift else x
    _block_wheels(Z, P)
    for i in range(_BS):
        ay, dp, dlt, sfy, smz, fyx = _block_resolve(Z, P, i)
        d = _derivatives(None, P, Z[_ZAT + S_V * _BS + i], Z[_ZAT + S_P * _BS + i],
                         Z[_ZAT + S_R * _BS + i], Z[_ZAT + S_PSI * _BS + i], Z[ZU + i], ay, dp,
                         smz)  # fmt: skip
        for s in range(N_STATE):
            Z[_ZK4 + s * _BS + i] = d[s]


@njit(error_model="numpy", fastmath=_FM, **NO_NRT)
def _outputs_block(Z, P):
    """The outputs of :func:`rhs` (``full``) at the states of block ``Z``, into its rows of
    OUTPUT_FIELDS (the slopes there go to the rows ``k4``)."""
    for i in range(_BS):
        for s in (S_V, S_P, S_R, S_PHI, S_PSI):
            Z[_ZAT + s * _BS + i] = Z[ZX + s * _BS + i]
    _block_wheels(Z, P)
    for i in range(_BS):
        ay, dp, dlt, sfy, smz, fyx = _block_resolve(Z, P, i)
        V, p, r = Z[ZX + S_V * _BS + i], Z[ZX + S_P * _BS + i], Z[ZX + S_R * _BS + i]
        U = Z[ZU + i]
        d = _derivatives(None, P, V, p, r, Z[ZX + S_PSI * _BS + i], U, ay, dp, smz)
        for s in range(N_STATE):
            Z[_ZK4 + s * _BS + i] = d[s]
        Z[_ZDLT + i] = dlt
        Z[ZOUT + O_AY * _BS + i] = ay
        _outputs(P, V, p, r, U, ay, fyx, sfy, smz, Z[_ZSMX + i], d[S_V], dp, d[S_R], False,
                 Z, ZOUT + i, _BS)  # fmt: skip
    for j in range(4):  # per-wheel outputs at the resolved a_y, as _wheel_outputs
        for i in range(_BS):
            alpha, Fy, Fz, lift = _wheel_row(
                P, j, None, Z[ZX + S_V * _BS + i], Z[ZX + S_R * _BS + i], Z[ZU + i],
                Z[ZDF + i], Z[ZDR + i], Z[_ZAYL + i], Z[ZOUT + O_AY * _BS + i], Z[_ZDLT + i],
                Z[_ZWF + i], Z[_ZWR + i], Z[ZMU + i],
            )  # fmt: skip
            Z[ZOUT + (O_ALPHA + j) * _BS + i] = alpha
            Z[ZOUT + (O_FY + j) * _BS + i] = Fy
            Z[ZOUT + (O_FZ + j) * _BS + i] = Fz
            if lift:
                Z[ZOUT + O_LIFT * _BS + i] = 1.0


@njit(error_model="numpy", fastmath=_FM, forceinline=True, **NO_NRT)
def _copy_k4(Z, dst):
    for m in range(N_STATE * _BS):
        Z[dst + m] = Z[_ZK4 + m]


@njit(error_model="numpy", fastmath=_FM, **NO_NRT)
def step_block(Z, P, h, n_sub):
    """:func:`step` for the BLOCK cars of block ``Z`` side by side (a flat array of
    BLOCK_LEN, rows BLOCK_FIELDS; the caller fills the states and the inputs delta_f,
    delta_r, U, mu of every column). Leaves there the final states and the outputs at them.

    The same equations in the same order as :func:`step`, through the functions they share,
    for Model III with Magic Formula tyres and one Newton step (:func:`batch_supported`):
    the same bits. Columns of unused cars must hold a finite state and inputs."""
    for i in range(_BS):  # the steer's trigonometry, as rk4_step (held over the step)
        Z[_ZSDF + i], Z[_ZCDF + i] = fsincos(Z[ZDF + i])
        Z[_ZSDR + i], Z[_ZCDR + i] = fsincos(Z[ZDR + i])
    for _ in range(n_sub):
        _stage_block(Z, 0.0, P)  # each stage's slopes in the rows k4, copied to k1..k3
        _copy_k4(Z, _ZK1)
        _stage_block(Z, 0.5 * h, P)
        _copy_k4(Z, _ZK2)
        _stage_block(Z, 0.5 * h, P)
        _copy_k4(Z, _ZK3)
        _stage_block(Z, h, P)
        for m in range(N_STATE * _BS):  # (state variable m // BLOCK of car m % BLOCK)
            Z[ZX + m] = _rk4_update(Z[ZX + m], h, Z[_ZK1 + m], Z[_ZK2 + m], Z[_ZK3 + m],
                                     Z[_ZK4 + m])  # fmt: skip
    _outputs_block(Z, P)


@njit(error_model="numpy", fastmath=_FM)
def integrate(model, x0, df0, dr0, DF, DR, U, mu, P, h, XS, OUTS):
    """Fixed-step RK4 from ``x0`` (steer ``df0, dr0`` at t = 0); ``DF``, ``DR`` (n, 3): steer
    at the start, middle and end of each step.

    Writes states (n + 1, N_STATE) to ``XS`` and outputs (n + 1, N_OUT) to ``OUTS``.
    """
    W = np.zeros((5, N_STATE))
    n = DF.shape[0]
    XS[0, :] = x0
    x = x0.copy()
    rhs_at(model, x, df0, dr0, U, mu, P, W, OUTS[0])
    for k in range(n):
        rk4_step(
            model, x, DF[k, 0], DF[k, 1], DF[k, 2], DR[k, 0], DR[k, 1], DR[k, 2],
            U, mu, P, h, W, OUTS[k + 1],
        )  # fmt: skip
        XS[k + 1, :] = x
        rhs_at(model, x, DF[k, 2], DR[k, 2], U, mu, P, W, OUTS[k + 1])
