"""Compiled step of the curve task: driver, rear-steer actuator, Model I/II/III, path errors,
observation and reward, for one car (:func:`env_step`) or a batch (:func:`env_step_batch`).

All per-car mutable values live in one float64 row ``B`` (layout: the ``B_*`` indices);
the task configuration in one float64 vector ``C`` (the ``C_*`` indices), built once per
env. The physics is :func:`fourws_gym.kernel.step`: one definition of the equations.
This module is compiled WITHOUT fast-math: its NaN checks (numerical trouble ends an
episode, and no NaN reaches an observation) must not be optimised away.
"""

from __future__ import annotations

import math

import numba as nb

from .. import kernel as K
from ..compiled.cache import njit
from ..fastmath import NO_NRT
from .layout import (  # noqa: F401  - the layout's names, as this module's
    B_ACT0,
    B_ACT1,
    B_AY,
    B_BAND,
    B_BETA,
    B_COST,
    B_DDR,
    B_DF,
    B_DR,
    B_DRAG,
    B_DTHETA,
    B_EPSI,
    B_EY,
    B_EYINT,
    B_FBPREV,
    B_FIELDS,
    B_FYX,
    B_INDEX,
    B_INFO,
    B_INFO_END,
    B_K1R,
    B_K2R,
    B_LIFT,
    B_MAXEY,
    B_MU,
    B_MUROAD,
    B_NBRK,
    B_NPATH,
    B_NSTEPS,
    B_REASON,
    B_REWARD,
    B_RMSB,
    B_RW0,
    B_RW1,
    B_S,
    B_SB2,
    B_SEG,
    B_SEND,
    B_STATE,
    B_T,
    B_TERM,
    B_THETA,
    B_TRUNC,
    B_U,
    B_WBAND,
    B_WEY,
    C_BANDCHK,
    C_BMAX,
    C_CLIP,
    C_DFMAX,
    C_DRIVER,
    C_DRMAX,
    C_DRRATE,
    C_DRV_LAG,
    C_DRV_OMEGA,
    C_DRV_ZETA,
    C_DS,
    C_DT,
    C_EDGE,
    C_EDGESHR,
    C_K1F,
    C_K1R_HI,
    C_K1R_LO,
    C_K2F,
    C_K2R_HI,
    C_K2R_LO,
    C_MODE,
    C_MODEL,
    C_MUROAD,
    C_NSTEER,
    C_NSUB,
    C_OBSMU,
    C_PREV1,
    C_PREV2,
    C_TMAX,
    C_TPREV,
    C_WB,
    DRIVER_PREVIEW,
    DRIVER_TRACKING,
    DRIVERS,
    INFO_FIELDS,
    MODE_DELTA_R,
    MODE_GAINS,
    MU_NOMINAL,
    N_B,
    N_C,
    N_OBS,
    OBS_CLIP,
    OBS_INDEX,
    OBS_SCALES,
    REASON_BAND_EXIT,
    REASON_LIFT_OFF,
    REASON_NONE,
    REASON_NUMERICAL,
    REASON_SPIN_OUT,
    REASONS,
    REWARD_TERMS,
    STEP_VALUES,
    info_source,
    reward_source,
)
from .path import PBAND, PKB, PMU, PSB, dkappa_ds, kappa_at, project, segment_at

#: Lower bound on a completing car's progress along the path, as a share of U: the
#: termination penalty counts the whole path's steps at this pace.
PROGRESS_FLOOR = 0.8
assert B_FIELDS[B_STATE : B_STATE + K.N_STATE] == K.STATE_FIELDS


def _generated(src: str, name: str):
    """The function ``name`` of the source ``src`` (:mod:`.layout`'s generated code, compiled
    as this module's: numba inlines it into its callers, whose cached code follows the
    layout's hash, ``fourws_gym._cache``)."""
    ns: dict = {}
    exec(compile(src, __file__, "exec"), globals(), ns)  # noqa: S102 - from the layout's specs
    return nb.njit(inline="always", error_model="numpy", **NO_NRT)(ns[name])


#: ``reward, wsum, cost = _rewards(B, C, *layout.STEP_VALUES)`` (:func:`.layout.reward_source`)
_rewards = _generated(reward_source(), "_rewards")
#: ``_info(B)``: the row's info block as a tuple (:func:`.layout.info_source`)
_info = _generated(info_source(), "_info")


@njit(error_model="numpy", **NO_NRT)
def _clip(v, lo, hi):
    return lo if v < lo else (hi if v > hi else v)


@njit(error_model="numpy", **NO_NRT)
def _breaks(B, PATH):
    """The course's breakpoints (arc lengths, curvatures): views of ``PATH``."""
    n = int(B[B_NBRK])
    return PATH[PSB, :n], PATH[PKB, :n]


@njit(error_model="numpy", **NO_NRT)
def _at_car(B, C, PATH):
    """Band half-width and road friction at the car's arc length (its segment's values)."""
    k = segment_at(B[B_S], _breaks(B, PATH)[0])
    B[B_BAND] = PATH[PBAND, k]
    B[B_MUROAD] = B[B_MU] * C[C_MUROAD] * PATH[PMU, k]


@njit(error_model="numpy", **NO_NRT)
def _driver(B, C, PATH, out):
    """The steering-wheel angle theta_s and its rate for the next control period.

    ``kinematic`` (the paper's open-loop driver, MODEL.md §7): eq (45) with zero slip and
    delta_r = 0 at a preview point U * preview_time ahead, tan delta_f = L kappa,
    theta_s = n delta_f. ``preview`` adds feedback on the lateral and course errors to it.

    ``tracking`` (MODEL.md §9), the default: an outer loop turns the path errors into a
    curvature command, an inner loop inverts eq (45) for the front angle that gives that
    curvature at the car's actual slip angles and rear angle:

        kappa_c = kappa(s + U t_p) - (w^2 e_y + 2 zeta w U e_chi) / U^2           (outer)
        delta_f* = alpha_f + atan(L kappa_c / cos beta + tan(delta_r - alpha_r))   (eq 45)
        theta_s <- theta_s + (T / tau) (delta_f* - delta_f) / k1f                 (lag tau)

    For a car that follows the commanded curvature, e_y'' + 2 zeta w e_y' + w^2 e_y = 0
    (e_y' = U e_chi, e_chi' = U (kappa_car - kappa_path)). The inner loop integrates the
    curvature error (delta_f* - delta_f ~ L (kappa_c - r / U)), so the steady curvature is
    exact whatever the rear axle does; the driver's lag tau sets its damping.
    ``out`` holds the kernel's outputs at the current state (per-wheel slip angles).
    """
    SB, KB = _breaks(B, PATH)
    U = B[B_U]
    n, L = C[C_NSTEER], C[C_WB]
    T = C[C_DT] * C[C_NSUB]
    sp = B[B_S] + U * C[C_TPREV]
    kp = kappa_at(sp, SB, KB)
    driver = C[C_DRIVER]
    e_chi = B[B_EPSI] + math.atan2(B[B_STATE + K.S_V], U)  # course error (velocity vs path)
    w, zeta = C[C_DRV_OMEGA], C[C_DRV_ZETA]
    if driver == DRIVER_TRACKING:
        kc = kp - (w * w * B[B_EY] + 2.0 * zeta * w * U * e_chi) / (U * U)
        if B[B_NSTEPS] > 0:  # eq (45) with the axle means of the wheels' slip angles
            af = 0.5 * (out[K.O_ALPHA] + out[K.O_ALPHA + 1])
            ar = 0.5 * (out[K.O_ALPHA + 2] + out[K.O_ALPHA + 3])
            target = af + math.atan(L * kc / math.cos(B[B_BETA]) + math.tan(B[B_DR] - ar))
            theta = B[B_THETA] + T / C[C_DRV_LAG] * (target - B[B_DF]) / C[C_K1F]
            dtheta = (theta - B[B_THETA]) / T
        else:  # at rest on the path: eq (45) with zero slip, no lag
            theta = math.atan(L * kc) / C[C_K1F]
            dtheta = 0.0
        lim = C[C_DFMAX] / C[C_K1F]  # the front steer limit, without wind-up
        B[B_THETA] = _clip(theta, -lim, lim)
        B[B_DTHETA] = dtheta
        return
    lk = L * kp
    theta = n * math.atan(lk)
    dtheta = n * L * dkappa_ds(sp, SB, KB) * U / (1.0 + lk * lk)
    if driver == DRIVER_PREVIEW:
        # A second-order error loop e_y'' + 2 zeta w e_y' + w^2 e_y = 0 for a kinematic car
        # (e_y' = U e_chi, e_chi' = U delta / L): gains scheduled with the speed.
        # An integral term w/3 removes the steady offset that understeer would leave.
        if B[B_NSTEPS] > 0:
            B[B_EYINT] += B[B_EY] * T
        e_i = B[B_EY] + w / 3.0 * B[B_EYINT]
        fb = -n * L * (w * w * e_i / (U * U) + 2.0 * zeta * w * e_chi / U)
        if B[B_NSTEPS] > 0:
            dtheta += (fb - B[B_FBPREV]) / T
        B[B_FBPREV] = fb
        theta += fb
    B[B_THETA] = theta
    B[B_DTHETA] = dtheta


@njit(error_model="numpy", **NO_NRT)
def _observe(B, C, PATH, obs):
    SB, KB = _breaks(B, PATH)
    s = B[B_S]
    # the scenario's mu where it is observed, else the nominal dry road (no information)
    mu = B[B_MU] if C[C_OBSMU] != 0.0 else MU_NOMINAL
    vals = (
        B[B_BETA], B[B_STATE + K.S_R], B[B_STATE + K.S_V], B[B_STATE + K.S_P],
        B[B_STATE + K.S_PHI], B[B_EY], B[B_EPSI], kappa_at(s, SB, KB),
        kappa_at(s + C[C_PREV1], SB, KB), kappa_at(s + C[C_PREV2], SB, KB),
        B[B_THETA], B[B_DTHETA], B[B_DF], B[B_DR], B[B_U], mu,
    )  # fmt: skip
    i = 0
    for v in vals:
        o = v / OBS_SCALES[i]
        if not math.isfinite(o):
            o = 0.0
        obs[i] = _clip(o, -OBS_CLIP, OBS_CLIP)
        i += 1


@njit(error_model="numpy", **NO_NRT)
def _follow_path(B, C, PATH, out, x):
    """The car at state ``x`` on the path: its arc length, lateral and heading errors and
    the road where it is, then the driver's steering wheel and front angle for the next
    control period (eq 43, clipped to the car's steer limit)."""
    s, ey, psi_p, seg = project(PATH, int(B[B_NPATH]), C[C_DS], B[B_SEG], x[K.S_X], x[K.S_Y])
    B[B_S], B[B_EY], B[B_SEG] = s, ey, seg
    B[B_EPSI] = math.atan2(math.sin(x[K.S_PSI] - psi_p), math.cos(x[K.S_PSI] - psi_p))
    _at_car(B, C, PATH)
    _driver(B, C, PATH, out)
    B[B_DF] = _clip(C[C_K1F] * B[B_THETA] + C[C_K2F] * B[B_DTHETA], -C[C_DFMAX], C[C_DFMAX])


#: env_observe and env_step are inlined by numba into their compiled callers
#: (``inline="always"``) rather than compiled on their own: the Python-facing entry of both,
#: :func:`env_step_info`, then holds the one linked copy of the kernel's machine code that
#: it needs (each compiled function links, optimises and generates the machine code of
#: every function it calls: three entries cost three copies, most of a cold start).
#: ``model`` is the kernel's: ``int(C[C_MODEL])``, or the constant None (K.MODEL_III_MF).
@njit(inline="always", error_model="numpy", **NO_NRT)
def env_observe(model, B, C, PATH, P, W, out, obs):
    """Project the car on the path, run the driver, and write the observation (reset)."""
    x = B[B_STATE : B_STATE + K.N_STATE]
    _follow_path(B, C, PATH, out, x)
    K.rhs_at(model, x, B[B_DF], B[B_DR], B[B_U], B[B_MUROAD], P, W, out)
    B[B_BETA], B[B_FYX], B[B_AY] = out[K.O_BETA], out[K.O_FYX], out[K.O_AY]
    _observe(B, C, PATH, obs)


@njit(error_model="numpy", **NO_NRT)
def _rear_steer(B, C, act0, act1):
    """The rear wheel angle of this control period under the action (``act0``, ``act1``):
    the command (eq 44, or delta_r directly) through the actuator's limits."""
    T = C[C_DT] * C[C_NSUB]
    # Rear steer command (eq 44, or delta_r directly), then the actuator limits.
    a0 = _clip(act0, -1.0, 1.0)
    a1 = _clip(act1, -1.0, 1.0)
    B[B_ACT0], B[B_ACT1] = a0, a1
    if C[C_MODE] == MODE_GAINS:
        k1r = C[C_K1R_LO] + 0.5 * (a0 + 1.0) * (C[C_K1R_HI] - C[C_K1R_LO])
        k2r = C[C_K2R_LO] + 0.5 * (a1 + 1.0) * (C[C_K2R_HI] - C[C_K2R_LO])
        B[B_K1R], B[B_K2R] = k1r, k2r
        cmd = k1r * B[B_THETA] + k2r * B[B_DTHETA]
    else:
        cmd = a0 * C[C_DRMAX]
    dmax = C[C_DRRATE] * T
    dr_prev = B[B_DR]
    dr = _clip(dr_prev + _clip(cmd - dr_prev, -dmax, dmax), -C[C_DRMAX], C[C_DRMAX])
    B[B_DR] = dr
    B[B_DDR] = dr - dr_prev
    return dr


@njit(inline="always", error_model="numpy", **NO_NRT)
def env_step(model, B, C, PATH, P, W, out, obs, act0, act1):
    """One control period of one car under the action (``act0``, ``act1``)."""
    dr = _rear_steer(B, C, act0, act1)
    # Vehicle: n_sub RK4 steps with the steer held, on the road's friction where the car is:
    # road_mu_factor x the scenario's mu (observed where observe_mu) x the segment's factor.
    x = B[B_STATE : B_STATE + K.N_STATE]
    K.step(model, x, B[B_DF], dr, B[B_U], B[B_MUROAD], P, C[C_DT], int(C[C_NSUB]),
           W, out)  # fmt: skip
    _env_after(B, C, PATH, out, obs)


@njit(error_model="numpy", **NO_NRT)
def _env_after(B, C, PATH, out, obs):
    """The rest of :func:`env_step` once the vehicle has moved (its outputs in ``out``):
    the path errors, the driver, the reward, the episode's end, the observation."""
    x = B[B_STATE : B_STATE + K.N_STATE]
    T = C[C_DT] * C[C_NSUB]
    U = B[B_U]
    B[B_T] += T
    B[B_NSTEPS] += 1.0
    beta, fyx = out[K.O_BETA], out[K.O_FYX]
    B[B_BETA], B[B_FYX], B[B_AY], B[B_LIFT] = beta, fyx, out[K.O_AY], out[K.O_LIFT]
    # Path errors, then the driver's steering for the next period (eq 43).
    _follow_path(B, C, PATH, out, x)
    s, ey = B[B_S], B[B_EY]
    # Reward terms (layout.REWARD_TERMS), each bounded by term_clip.
    clip = C[C_CLIP]
    reward, wsum, cost = _rewards(B, C, beta, fyx, ey, B[B_DDR], out[K.O_AY], U, x[K.S_R])
    # Termination: band exit, spin-out, wheel lift-off, numerical trouble.
    finite = math.isfinite(fyx) and math.isfinite(ey) and math.isfinite(beta)
    for i in range(K.N_STATE):
        if not math.isfinite(x[i]):
            finite = False
    if finite:  # episode statistics over the valid steps
        B[B_SB2] += beta * beta * T
        B[B_RMSB] = math.sqrt(B[B_SB2] / max(B[B_T], 1e-12))
        B[B_DRAG] += max(0.0, -fyx) * U * T
        B[B_MAXEY] = max(B[B_MAXEY], abs(ey))
        # the binding step: the least room band - margin(band) - |e_y| inside the band, the
        # margin min(edge_margin, edge_share band) (0: the step closest to the band's edge)
        room = B[B_BAND] - min(C[C_EDGE], C[C_EDGESHR] * B[B_BAND]) - abs(ey)
        wb = B[B_WBAND]  # (reset sets worst_band to +inf)
        if math.isinf(wb) or room < wb - min(C[C_EDGE], C[C_EDGESHR] * wb) - B[B_WEY]:
            B[B_WBAND], B[B_WEY] = B[B_BAND], abs(ey)
        # the task's cost J, unclipped: w_beta (beta/beta_0)^2 + w_drag max(0, -F_yx)/F_0
        B[B_COST] += cost
    else:  # no NaN leaves the env: the failed step reports zeros (and "numerical")
        B[B_BETA] = B[B_FYX] = B[B_AY] = B[B_EY] = B[B_EPSI] = 0.0
        for i in range(B_RW0, B_RW1):
            B[i] = 0.0
    reason = REASON_NONE
    if not finite:
        reason = REASON_NUMERICAL
    elif abs(beta) > C[C_BMAX] or abs(x[K.S_R]) * C[C_TMAX] > 0.5 * U:
        reason = REASON_SPIN_OUT
    elif B[B_LIFT] > 0.5:
        reason = REASON_LIFT_OFF
    elif abs(ey) > B[B_BAND] and C[C_BANDCHK] > 0.5:
        reason = REASON_BAND_EXIT
    B[B_REASON] = reason
    B[B_TERM] = 1.0 if reason > 0 else 0.0
    if reason > 0:
        # Leaving never pays: the penalty is what the whole path costs with every term at its
        # clip, at a progress of PROGRESS_FLOOR * U (more steps than any completing car
        # needs), so an early end returns less than any completed episode.
        penalty = wsum * clip * (1.0 + B[B_SEND] / (PROGRESS_FLOOR * U * T))
        reward = -penalty if reason == REASON_NUMERICAL else reward - penalty
    B[B_REWARD] = reward
    B[B_TRUNC] = 1.0 if (reason == 0 and s >= B[B_SEND]) else 0.0
    _observe(B, C, PATH, obs)


@njit(inline="always", error_model="numpy", **NO_NRT)
def _env_car(model, B, C, PATH, P, W, out, obs, act0, act1, reset):
    if reset:
        env_observe(model, B, C, PATH, P, W, out, obs)
    else:
        env_step(model, B, C, PATH, P, W, out, obs, act0, act1)
    return _info(B)


def _entry_pair(name: str, args: str, inner: str, doc: str, **options):
    """The compiled entry ``name`` and its ``_mf`` form, generated from one definition:
    ``return inner(model, args)`` with ``model = int(C[C_MODEL])`` (any model and tyre) and
    with the constant ``model = None`` (the kernel's ``MODEL_III_MF``: Model III with Magic
    Formula tyres alone, compiled without the other models' and tyres' code; on such a
    vehicle the two give the same bits, ``tests/test_env.py``).
    :class:`fourws_gym.compiled.stepper.Stepper` picks one. Compiled as this module's (numba
    caches them with it)."""
    out = []
    for suffix, model, what in (("", "int(C[C_MODEL])", "Any model and tyre."),
                                ("_mf", "None", "On the kernel's ``MODEL_III_MF``.")):  # fmt: skip
        src = (f"def {name}{suffix}({args}):\n    {(doc + ' ' + what)!r}\n"
               f"    return {inner}({model}, {args})\n")  # fmt: skip
        ns: dict = {}
        exec(compile(src, __file__, "exec"), globals(), ns)  # noqa: S102 - the template above
        out.append(njit(**options, **NO_NRT)(ns[name + suffix]))
    return tuple(out)


#: :func:`env_step`, or with ``reset`` :func:`env_observe` (the reset's observation; the
#: action is not read), returning the row's info block (``INFO_FIELDS``) as a tuple: the
#: envs' one compiled entry for a car (one boxed tuple is cheaper than a slice and
#: ``tolist``); ``env_step_info_mf`` what a registered env compiles for its first step.
env_step_info, env_step_info_mf = _entry_pair(
    "env_step_info", "B, C, PATH, P, W, out, obs, act0, act1, reset", "_env_car",
    "env_step (or with reset env_observe) of one car, returning its info block.",
    error_model="numpy",
)  # fmt: skip


@njit(inline="always", error_model="numpy", **NO_NRT)
def _env_batch(model, BB, C, PATHS, P, W, out, OBS, ACT, HOLD, INFO, at):
    for i in range(BB.shape[0]):
        if not HOLD[i]:
            env_step(model, BB[i], C, PATHS[i], P, W, out, OBS[i], ACT[i, 0], ACT[i, 1])
            _info_column(BB[i], INFO, at + i)


#: :func:`env_step` for every row of ``BB`` (N, N_B), paths (N, rows, capacity), actions
#: ``ACT`` (N, 2), car by car, but the held cars (``HOLD`` (N,) True): their row, course
#: array and observation are neither read nor written. Car i's info block goes to column
#: ``at + i`` of ``INFO`` (len(INFO_FIELDS), >= at + N) as well, while its row is at hand.
env_step_batch, env_step_batch_mf = _entry_pair(
    "env_step_batch", "BB, C, PATHS, P, W, out, OBS, ACT, HOLD, INFO, at", "_env_batch",
    "env_step for every row of BB that HOLD does not hold, car by car.",
)  # fmt: skip


#: Rows of a kernel block (kernel.BLOCK_FIELDS) that the batched step fills and reads.
_BS = K.BLOCK


@njit(inline="always", **NO_NRT)
def _info_column(B, INFO, j):
    """Row ``B``'s info block into column ``j`` of ``INFO`` (the vector env's info arrays)."""
    for m in range(B_INFO_END - B_INFO):
        INFO[m, j] = B[B_INFO + m]


@njit(error_model="numpy", **NO_NRT)
def _env_block(BB, C, PATHS, P, Z, out, OBS, ACT, HOLD, INFO, at, lo):
    """:func:`env_step` for cars ``lo`` .. ``lo + BLOCK - 1`` (those that exist) through one
    block of the SIMD kernel (:func:`fourws_gym.kernel.step_block`): the same functions
    before and after the vehicle, and the kernel's same bits. A held car's lane runs an
    idle car (``kernel.IDLE_U``, ``IDLE_MU``); its row, course array and observation are
    neither read nor written (the lanes are independent: the others' bits are the same)."""
    n = min(_BS, BB.shape[0] - lo)
    for k in range(n):
        i = lo + k
        if HOLD[i]:
            for s in range(K.N_STATE):
                Z[K.ZX + s * _BS + k] = 0.0
            Z[K.ZDF + k], Z[K.ZDR + k], Z[K.ZU + k], Z[K.ZMU + k] = 0.0, 0.0, K.IDLE_U, K.IDLE_MU
            continue
        B = BB[i]
        dr = _rear_steer(B, C, ACT[i, 0], ACT[i, 1])
        for s in range(K.N_STATE):
            Z[K.ZX + s * _BS + k] = B[B_STATE + s]
        Z[K.ZDF + k], Z[K.ZDR + k], Z[K.ZU + k], Z[K.ZMU + k] = B[B_DF], dr, B[B_U], B[B_MUROAD]
    K.step_block(Z, P, C[C_DT], int(C[C_NSUB]))
    for k in range(n):
        i = lo + k
        if HOLD[i]:
            continue
        B = BB[i]
        for s in range(K.N_STATE):
            B[B_STATE + s] = Z[K.ZX + s * _BS + k]
        for m in range(K.N_OUT):
            out[m] = Z[K.ZOUT + m * _BS + k]
        _env_after(B, C, PATHS[i], out, OBS[i])
        _info_column(B, INFO, at + i)


@njit(**NO_NRT)
def env_step_blocks(BB, C, PATHS, P, ZZ, OUTS, OBS, ACT, HOLD, INFO, at):
    """:func:`env_step_batch` through the SIMD kernel, block by block, on one thread: ``ZZ``
    (n_blocks, kernel.BLOCK_LEN) the blocks' work arrays, ``OUTS`` (n_blocks, N_OUT) their
    outputs' scratch. For the configurations of :func:`fourws_gym.kernel.batch_supported`."""
    for b in range(ZZ.shape[0]):
        _env_block(BB, C, PATHS, P, ZZ[b], OUTS[b], OBS, ACT, HOLD, INFO, at, b * _BS)


@njit(parallel=True, **NO_NRT)
def env_step_blocks_threads(BB, C, PATHS, P, ZZ, OUTS, OBS, ACT, HOLD, INFO, at, n_threads):
    """:func:`env_step_blocks` with the blocks shared out over ``n_threads`` threads (block
    b on thread b mod n_threads). Each car's arithmetic is that of one thread: the same
    bits."""
    nb_ = ZZ.shape[0]
    for t in nb.prange(n_threads):
        for b in range(t, nb_, n_threads):
            _env_block(BB, C, PATHS, P, ZZ[b], OUTS[b], OBS, ACT, HOLD, INFO, at, b * _BS)


@njit(inline="always", error_model="numpy", **NO_NRT)
def _env_run(model, B, C, PATH, P, W, out, obs, act0, act1, max_steps):
    fmin, fsum, bmax = math.inf, 0.0, 0.0
    n = 0
    while n < max_steps:
        env_step(model, B, C, PATH, P, W, out, obs, act0, act1)
        n += 1
        f = B[B_FYX]
        fmin = min(fmin, f)
        fsum += f
        bmax = max(bmax, abs(B[B_BETA]))
        if B[B_TERM] > 0.5 or B[B_TRUNC] > 0.5:
            break
    return n, fmin, fsum, bmax


#: :func:`env_step` under a constant action until the episode ends or ``max_steps`` (the
#: envs' ``rollout``, the tuning runs of the classical laws). Returns (steps, min F_yx,
#: sum F_yx, max |beta|).
env_run, env_run_mf = _entry_pair(
    "env_run", "B, C, PATH, P, W, out, obs, act0, act1, max_steps", "_env_run",
    "env_step under a constant action until the episode ends or max_steps.",
)  # fmt: skip
