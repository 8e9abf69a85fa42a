"""The task's layouts, in one place and without numba: the car's row ``B``, the configuration
vector ``C``, the observation, the termination reasons, and the reward terms.

The compiled step (:mod:`fourws_gym.envs.task`), the envs' info builder
(:mod:`fourws_gym.envs.base`) and the configuration (:mod:`fourws_gym.envs.config`) read
these names and nothing else. Each array has ONE tuple of field names and its constants are
that tuple's positions (:func:`fourws_gym.fields.index`; ``tests/test_fields.py``).

Reward terms are declared once, in :data:`REWARD_TERMS`: each entry gives the term's row
field (``rw_<name>``, in the info block), its weight and scale in ``C`` (``w_<name>``,
``<name>_scale``), its configuration fields (``RewardConfig``: ``w_<name>`` and the scale's
own), its key in ``info["rewards"]``, its line of the envs' docstring table, and its value in
the compiled step (an expression that :mod:`fourws_gym.envs.task` compiles in). Adding a
term is one entry here; the ahead-of-time build and numba's cache follow this file's hash.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..fields import index

_DEG = math.pi / 180.0


@dataclass(frozen=True)
class RewardTerm:
    """One term of the per-step reward, ``-w_<name> * min(value, term_clip)``.

    ``value`` is the term's value before the clip: an expression, compiled into the step, of
    the step's values :data:`STEP_VALUES` and ``scale`` (the term's packed scale,
    ``C[<name>_scale]``). ``weight`` is the default of the configuration's ``w_<name>``;
    ``fields`` the configuration fields the scale is made from (name, default), each
    checked > 0; ``scale(cfg)`` the packed scale of an :class:`EnvConfig` ``cfg``. With
    ``cost`` the term, unclipped and weighted, is part of the task's cost J that
    controllers are compared on. ``doc``: the term's line in the envs' docstring.
    """

    name: str
    value: str
    weight: float
    fields: tuple[tuple[str, float], ...]
    scale: Callable
    doc: str
    cost: bool = False


#: The values of the step that a term's ``value`` may read (rad, N, m, rad, m/s^2, m/s, rad/s):
#: sideslip, the tyres' total longitudinal force in the path's frame, lateral error, the
#: rear angle's change over the period, lateral acceleration, speed U, yaw rate.
STEP_VALUES = ("beta", "F_yx", "e_y", "ddelta_r", "a_y", "U", "r")

REWARD_TERMS = (
    RewardTerm("beta", "(beta / scale) ** 2", 1.0, (("beta_scale_deg", 2.0),),
               lambda cfg: cfg.reward.beta_scale_deg * _DEG,
               "(beta / beta_scale_deg)^2: the sideslip", cost=True),
    RewardTerm("drag", "max(0.0, -F_yx) / scale", 0.5, (("drag_scale", 500.0),),
               lambda cfg: cfg.reward.drag_scale,
               "max(0, -F_yx) / drag_scale (N): the tyres' drag", cost=True),
    RewardTerm("error", "(e_y / scale) ** 2", 0.0, (("error_scale", 1.5),),
               lambda cfg: cfg.reward.error_scale,
               "(e_y / error_scale (m))^2: the lateral error"),
    RewardTerm("rate", "(ddelta_r / scale) ** 2", 0.05, (),
               lambda cfg: cfg.actuator.delta_r_rate_deg * _DEG * cfg.vehicle.control_period,
               "(d delta_r / the actuator's largest step per period)^2"),
)  # fmt: skip
REWARD_NAMES = tuple(t.name for t in REWARD_TERMS)
#: The reward section's fields that shape the reward, with their defaults: the weights, the
#: terms' own fields, then the clip of every term.
REWARD_SHAPING_FIELDS = (
    *((f"w_{t.name}", t.weight) for t in REWARD_TERMS),
    *(f for t in REWARD_TERMS for f in t.fields),
    ("term_clip", 4.0),
)
#: The configuration's reward fields with their defaults, in ``RewardConfig``'s order: the
#: shaping fields, then the spin-out threshold (it ends an episode: the task, not a shaping).
REWARD_CONFIG_FIELDS = (*REWARD_SHAPING_FIELDS, ("beta_max_deg", 20.0))

# --- per-car row B -------------------------------------------------------------------------
B_FIELDS = (
    "V", "p", "r", "phi", "X", "Y", "psi",           # vehicle state (kernel.STATE_FIELDS)
    # the step's info block, contiguous (one conversion per step): INFO_FIELDS
    "beta", "F_yx", "e_y", "delta_f", "delta_r", "a_y", "s", "lift_off", "band", "mu_road",
    *(f"rw_{name}" for name in REWARD_NAMES), "reward", "terminated", "truncated", "reason",
    "rms_beta", "drag_work", "max_abs_ey", "t",      # the episode's statistics so far
    "act0", "act1",                                  # the action applied, in [-1, 1]
    "theta_s", "dtheta_s", "k1r", "k2r", "ddelta_r", "seg", "e_psi",
    "U", "mu", "n_path", "n_break", "s_end", "fb_prev", "e_y_int",
    "sum_beta2", "worst_band", "worst_e_y", "n_steps", "sum_cost",
)  # fmt: skip
#: Index of each field of the row ``B`` by name.
B_INDEX = index(B_FIELDS)
_b = B_INDEX
N_B = len(B_FIELDS)
B_STATE = _b["V"]
B_ACT0, B_ACT1 = _b["act0"], _b["act1"]
B_DF, B_DR, B_THETA, B_DTHETA = _b["delta_f"], _b["delta_r"], _b["theta_s"], _b["dtheta_s"]
B_K1R, B_K2R, B_DDR = _b["k1r"], _b["k2r"], _b["ddelta_r"]
B_S, B_SEG, B_EY, B_EPSI, B_T = _b["s"], _b["seg"], _b["e_y"], _b["e_psi"], _b["t"]
B_U, B_MU, B_NPATH, B_NBRK, B_SEND = _b["U"], _b["mu"], _b["n_path"], _b["n_break"], _b["s_end"]
B_FBPREV, B_EYINT = _b["fb_prev"], _b["e_y_int"]
B_BETA, B_FYX, B_AY, B_LIFT = _b["beta"], _b["F_yx"], _b["a_y"], _b["lift_off"]
B_BAND, B_MUROAD = _b["band"], _b["mu_road"]
#: The reward terms' fields (in :data:`REWARD_TERMS` order): ``B[B_RW0:B_RW1]``.
B_RW0 = _b[f"rw_{REWARD_NAMES[0]}"]
B_RW1 = B_RW0 + len(REWARD_NAMES)
B_REWARD = _b["reward"]
B_TERM, B_TRUNC, B_REASON = _b["terminated"], _b["truncated"], _b["reason"]
B_SB2, B_DRAG, B_MAXEY, B_NSTEPS = _b["sum_beta2"], _b["drag_work"], _b["max_abs_ey"], _b["n_steps"]
B_COST, B_WBAND, B_WEY = _b["sum_cost"], _b["worst_band"], _b["worst_e_y"]
B_RMSB = _b["rms_beta"]
B_INFO, B_INFO_END = _b["beta"], _b["t"] + 1
INFO_FIELDS = B_FIELDS[B_INFO:B_INFO_END]

#: Why an episode ended (``info["termination"]``), indexed by ``B[B_REASON]``.
REASONS = ("", "band_exit", "spin_out", "lift_off", "numerical")
_r = index(REASONS)
REASON_NONE, REASON_BAND_EXIT, REASON_SPIN_OUT = _r[""], _r["band_exit"], _r["spin_out"]
REASON_LIFT_OFF, REASON_NUMERICAL = _r["lift_off"], _r["numerical"]

# --- configuration vector C -----------------------------------------------------------------
C_FIELDS = (
    "model", "dt", "n_sub", "action_mode", "driver", "k1f", "k2f", "n_steer", "wheelbase",
    "preview_time", "driver_omega", "driver_zeta", "driver_lag", "delta_f_max", "delta_r_max",
    "delta_r_rate",
    "k1r_lo", "k1r_hi", "k2r_lo", "k2r_hi",
    *(f"w_{name}" for name in REWARD_NAMES), *(f"{name}_scale" for name in REWARD_NAMES),
    "term_clip", "band_check", "beta_max", "preview_1", "preview_2", "ds",
    "track_max", "road_mu_factor", "observe_mu", "edge_margin", "edge_share",
)  # fmt: skip
#: Index of each field of the configuration ``C`` by name.
C_INDEX = index(C_FIELDS)
_c = C_INDEX
N_C = len(C_FIELDS)
C_MODEL, C_DT, C_NSUB, C_MODE = _c["model"], _c["dt"], _c["n_sub"], _c["action_mode"]
C_DRIVER, C_K1F, C_K2F, C_NSTEER = _c["driver"], _c["k1f"], _c["k2f"], _c["n_steer"]
C_WB, C_TPREV, C_DRV_LAG = _c["wheelbase"], _c["preview_time"], _c["driver_lag"]
C_DRV_OMEGA, C_DRV_ZETA = _c["driver_omega"], _c["driver_zeta"]
C_DFMAX, C_DRMAX, C_DRRATE = _c["delta_f_max"], _c["delta_r_max"], _c["delta_r_rate"]
C_K1R_LO, C_K1R_HI, C_K2R_LO, C_K2R_HI = _c["k1r_lo"], _c["k1r_hi"], _c["k2r_lo"], _c["k2r_hi"]
C_CLIP, C_BANDCHK, C_BMAX = _c["term_clip"], _c["band_check"], _c["beta_max"]
C_PREV1, C_PREV2, C_DS = _c["preview_1"], _c["preview_2"], _c["ds"]
C_TMAX, C_MUROAD = _c["track_max"], _c["road_mu_factor"]
#: 1.0 where the observation's ``mu`` entry is the scenario's mu, 0.0 where it is
#: :data:`MU_NOMINAL` (``ObservationConfig.observe_mu``).
C_OBSMU = _c["observe_mu"]
#: The margin min(edge_margin, edge_share x band) (m) that the episode's binding step
#: (``worst_band``, ``worst_e_y``) is measured with: the step of least room
#: band - margin - |e_y| (0, 0: the step closest to the band's edge; ``rollout(margin=)``).
C_EDGE, C_EDGESHR = _c["edge_margin"], _c["edge_share"]

#: Observation layout and the scale each entry is divided by (``obs = value / scale``).
OBS_FIELDS = (
    "beta", "r", "V", "p", "phi", "e_y", "e_psi", "kappa", "kappa_preview_1",
    "kappa_preview_2", "theta_s", "dtheta_s", "delta_f", "delta_r_prev", "U", "mu",
)  # fmt: skip
OBS_SCALES = np.array(
    [0.05, 0.5, 2.0, 0.5, 0.1, 1.5, 0.2, 0.01, 0.01, 0.01, 1.0, 2.0, 0.1, 0.0873, 25.0, 1.0]
)  # fmt: skip
OBS_INDEX = {name: i for i, name in enumerate(OBS_FIELDS)}
#: The observation's ``mu`` entry where mu is not observed (``observe_mu=False``): the
#: nominal dry road, the same for every scenario and every step, so it tells nothing.
MU_NOMINAL = 1.0
OBS_CLIP = 10.0
N_OBS = len(OBS_FIELDS)

MODE_GAINS, MODE_DELTA_R = 0, 1
DRIVER_KINEMATIC, DRIVER_PREVIEW, DRIVER_TRACKING = 0, 1, 2
DRIVERS = ("kinematic", "preview", "tracking")  # C[C_DRIVER] indexes this


def reward_source() -> str:
    """The compiled step's reward function, generated from :data:`REWARD_TERMS`: each
    term's value, its clipped weighted share written to its row field, their sum, the sum
    of the weights (the termination penalty's) and the task's cost J of the step::

        reward, wsum, cost = _rewards(B, C, beta, F_yx, e_y, ddelta_r, a_y, U, r)
    """
    lines = [f"def _rewards(B, C, {', '.join(STEP_VALUES)}):", f"    clip = C[{C_CLIP}]"]
    for t in REWARD_TERMS:
        value = re.sub(r"\bscale\b", f"C[{C_INDEX[t.name + '_scale']}]", t.value)
        lines.append(f"    t_{t.name} = {value}")
    for t in REWARD_TERMS:
        lines.append(f"    B[{B_INDEX['rw_' + t.name]}] = -C[{C_INDEX['w_' + t.name]}]"
                     f" * min(t_{t.name}, clip)")  # fmt: skip
    lines.append("    reward = " + " + ".join(f"B[{B_INDEX['rw_' + n]}]" for n in REWARD_NAMES))
    lines.append("    wsum = " + " + ".join(f"C[{C_INDEX['w_' + n]}]" for n in REWARD_NAMES))
    cost = [f"C[{C_INDEX['w_' + t.name]}] * t_{t.name}" for t in REWARD_TERMS if t.cost]
    lines.append("    cost = " + (" + ".join(cost) if cost else "0.0"))
    lines.append("    return reward, wsum, cost")
    return "\n".join(lines) + "\n"


def info_source() -> str:
    """The row's info block (:data:`INFO_FIELDS`) as a tuple of constant subscripts: the
    envs' compiled entry returns it (one boxed tuple is cheaper than a slice)."""
    vals = ", ".join(f"B[{i}]" for i in range(B_INFO, B_INFO_END))
    return f"def _info(B):\n    return ({vals},)\n"


def reward_doc() -> str:
    """The table of the reward terms in the envs' docstring."""
    rows = ["    | term | value before the clip | weight (default) | in J |",
            "    |------|-----------------------|------------------|------|"]  # fmt: skip
    for t in REWARD_TERMS:
        j = "yes" if t.cost else ""
        rows.append(f"    | {t.name} | {t.doc} | ``w_{t.name}`` ({t.weight:g}) | {j} |")
    scales = ", ".join(f"``{n}`` = {d:g}" for t in REWARD_TERMS for n, d in t.fields)
    return "\n".join(rows) + f"\n\n    Scales (defaults): {scales}."
