"""The env plumbing every scenario shares: one car (:class:`FourWSEnv`), its row and course
buffers, the info builder, action parsing and the episode statistics.

The compiled step (:mod:`fourws_gym.envs.task`) does the physics, driver, reward and
termination; this module turns its packed row into Gymnasium's API. A scenario file
subclasses :class:`FourWSEnv`, sets ``scenario_class`` and writes the docstring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

from .. import kernel as K
from ..compiled.stepper import Stepper
from . import task
from .config import EnvConfig
from .course import Course
from .layout import REWARD_NAMES, reward_doc
from .path import N_ROWS, PSB
from .scenario import Scenario

# --- the info of a step, one definition for the single env, the vector env and SB3 ----------
#: index of each field in the row's info block (``task.INFO_FIELDS``)
INFO_AT = {name: i for i, name in enumerate(task.INFO_FIELDS)}
_V = INFO_AT
#: info key of each field of the row's info block up to the reward terms (the rest is the
#: reward, its terms and the flags); the physics first, so that one zip builds them
_RENAME = {"e_y": "lateral_error", "band": "band_half_width", "mu_road": "mu"}
_N_PHYS = task.B_RW0 - task.B_INFO
INFO_KEYS = {_RENAME.get(f, f): f for f in task.INFO_FIELDS[:_N_PHYS] if f != "lift_off"}
_PHYS_NAMES = tuple(_RENAME.get(f, f) for f in task.INFO_FIELDS[:_N_PHYS])
#: ``info["rewards"]`` key of each reward term -> its field of the info block
#: (:data:`fourws_gym.envs.layout.REWARD_TERMS`)
REWARD_KEYS = {name: f"rw_{name}" for name in REWARD_NAMES}
_REWARD_NAMES = REWARD_NAMES
_RW0 = task.B_RW0 - task.B_INFO
_RW1 = task.B_RW1 - task.B_INFO
#: The episode's statistics so far, in every step's info: key -> field of the info block
EPISODE_FIELDS = {"episode_rms_beta": "rms_beta", "episode_drag_work": "drag_work",
                  "episode_max_abs_e_y": "max_abs_ey", "episode_time": "t"}  # fmt: skip
_LIFT_AT, _REASON_AT, _REWARD, _TERM, _TRUNC = (
    _V["lift_off"], _V["reason"], _V["reward"], _V["terminated"], _V["truncated"]
)  # fmt: skip


def _public(scenario: dict) -> dict:
    """A scenario as the envs report it: floats, and the direction an int."""
    return {k: (int(v) if k == "direction" else float(v)) for k, v in scenario.items()}


def step_info(values) -> dict:
    """``info`` of a step from the row's info block (``task.INFO_FIELDS`` along the last
    axis): floats for one car (a sequence), arrays over the cars for a batch (an array of
    shape (N, len(INFO_FIELDS))). ``termination`` is the reason's name for one car, its
    code (an index into ``task.REASONS``) for a batch."""
    if isinstance(values, np.ndarray):
        return batch_info(values.T.copy())
    return _single_info(values)


def batch_info(cols: np.ndarray) -> dict:
    """:func:`step_info` of a batch from its columns: ``cols`` (len(INFO_FIELDS), N), an array
    of its own (its rows become the info's arrays, the vector env's step takes the reward
    and the flags from the rows ``INFO_AT["reward"]``, ...)."""
    info = dict(zip(_PHYS_NAMES, cols[:_N_PHYS], strict=True))
    info["rewards"] = dict(zip(_REWARD_NAMES, cols[_RW0:_RW1], strict=True))
    info.update({k: cols[_V[f]] for k, f in EPISODE_FIELDS.items()})
    info["lift_off"] = cols[_LIFT_AT] > 0.5
    info["termination"] = cols[_REASON_AT].astype(np.int64)
    return info


def _make_single_info():
    """The single env's info builder, a dict display generated from the field names (the
    hot path: a display of constant subscripts is ~3x faster than building the dict from
    the names at run time)."""
    phys = ", ".join(f"{k!r}: v[{_V[f]}]" for k, f in {**INFO_KEYS, **EPISODE_FIELDS}.items())
    rw = ", ".join(f"{k!r}: v[{_V[f]}]" for k, f in REWARD_KEYS.items())
    flags = f"'lift_off': v[{_LIFT_AT}] > 0.5, 'termination': REASONS[int(v[{_REASON_AT}])]"
    src = f"def single_info(v):\n    return {{{phys}, 'rewards': {{{rw}}}, {flags}}}"
    ns = {"REASONS": task.REASONS}
    exec(src, ns)  # noqa: S102 - generated from the constant names above
    return ns["single_info"]


_single_info = _make_single_info()


EPISODE_KEYS = tuple(EPISODE_FIELDS)


def car_info(info: dict, i: int) -> dict:
    """Car ``i``'s part of a batched :func:`step_info` (and episode statistics), in the
    single env's form (floats, the reason's name)."""
    out = {"rewards": {k: float(v[i]) for k, v in info["rewards"].items()}}
    for k in (*INFO_KEYS, *EPISODE_KEYS):
        if k in info:
            out[k] = float(info[k][i])
    out["lift_off"] = bool(info["lift_off"][i])
    out["termination"] = task.REASONS[int(info["termination"][i])]
    return out


def episode_stats(B) -> dict:
    """The statistics of row ``B``'s episode so far, as the compiled step keeps them: RMS beta
    (rad), drag work (J, the integral of max(0, -F_yx) U dt), max |e_y| (m), duration (s)."""
    return {k: float(B[task.B_INFO + _V[f]]) for k, f in EPISODE_FIELDS.items()}


@dataclass(frozen=True)
class RunSummary:
    """One episode of :meth:`FourWSEnv.rollout` under a constant action."""

    steps: int  # control steps driven
    min_F_yx: float  # the least F_yx over the steps (N)
    sum_F_yx: float  # F_yx summed over the steps (N)
    max_abs_beta: float  # the largest |beta| over the steps (rad)
    sum_cost: float  # the task's cost J summed over the valid steps, unclipped
    worst_band: float  # the band's half-width at the binding step (``rollout(margin=)``) ...
    worst_e_y: float  # ... and |e_y| there (m)
    truncated: bool  # the end of the path reached
    progress: float  # the share of the path driven, at most 1
    termination: str  # why the episode ended (``task.REASONS``; "" if it did not)
    episode: dict  # :func:`episode_stats`
    series: dict | None  # the recorded row fields, one array per name (``record``)


#: The dtypes of an action array read by ``tolist`` (the others of real kind, and any
#: sequence, through ``np.asarray``: the same floats).
_ACTION_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))


def _margin(margin) -> tuple[float, float]:
    """``rollout``'s ``margin`` (m0 >= 0 in m, 0 <= share < 1) as two floats; ValueError
    naming the rule."""
    ok = isinstance(margin, tuple | list) and len(margin) == 2 and all(
        isinstance(v, int | float | np.floating | np.integer) and not isinstance(v, bool)
        for v in margin)  # fmt: skip
    if not ok:
        raise ValueError(f"margin must be (m0, share), two real numbers, got {margin!r}")
    m0, share = (float(v) for v in margin)
    if not (math.isfinite(m0) and m0 >= 0.0 and math.isfinite(share) and 0.0 <= share < 1.0):
        raise ValueError(f"margin (m0, share) needs m0 >= 0 (m) and 0 <= share < 1, got "
                         f"{margin!r}")  # fmt: skip
    return m0, share


def parse_action(action) -> tuple[float, float]:
    """The two action values as Python floats; ValueError unless 2 finite real numbers (an
    array of real dtype, or a sequence of ints and floats: no strings, dicts, booleans,
    complex or object values)."""
    if type(action) is np.ndarray and action.dtype in _ACTION_DTYPES and action.shape == (2,):
        a0, a1 = action.tolist()
    else:
        try:
            arr = np.asarray(action)
        except (TypeError, ValueError):
            arr = None
        if (isinstance(action, str | bytes | dict) or arr is None or arr.shape != (2,)
                or arr.dtype.kind not in "fiu"):  # fmt: skip
            raise ValueError(
                f"action must be 2 real numbers (shape (2,), float or int), got {action!r}"
            )
        a0, a1 = (float(v) for v in arr)
    if not (math.isfinite(a0) and math.isfinite(a1)):
        raise ValueError(f"action must be finite, got {action!r}")
    return a0, a1


#: The sections of every scenario's docstring that the scenarios share (Gymnasium's
#: classic-control layout); :func:`env_doc` puts them in their place.
SHARED_DOC = """
    ## Action Space

    ``Box(-1, 1, (2,), float32)``, mapped linearly to physical values; out-of-range values
    are clipped to [-1, 1]; NaN raises ``ValueError``.

    - ``action_mode="gains"`` (default): the rear gains of eq 44,
      delta_r = k1r theta_s + k2r dtheta_s/dt, with k1r in ``k1r_range`` (default
      [-1/16, 1/16], rear/front ratio -1..1 at n = 16) and k2r in ``k2r_range``
      (default [-0.1, 0.1] s).
    - ``action_mode="delta_r"``: action[0] * ``delta_r_max_deg`` is the commanded rear
      angle (action[1] is ignored).

    The rear wheel angle is limited to +/-``delta_r_max_deg`` (5 deg) and its rate to
    ``delta_r_rate_deg`` (30 deg/s), as on production rear-steer systems.

    ## Observation Space

    ``Box(-10, 10, (16,), float32)``: each entry is a physical value divided by a fixed
    scale and clipped to +/-10 (the same layout in every registered env):

    | #  | name            | value                              | scale  |
    |----|-----------------|------------------------------------|--------|
    | 0  | beta            | sideslip angle (rad)               | 0.05   |
    | 1  | r               | yaw rate (rad/s)                   | 0.5    |
    | 2  | V               | lateral velocity (m/s)             | 2      |
    | 3  | p               | roll rate (rad/s)                  | 0.5    |
    | 4  | phi             | roll angle (rad)                   | 0.1    |
    | 5  | e_y             | lateral error, + left (m)          | 1.5    |
    | 6  | e_psi           | heading error (rad)                | 0.2    |
    | 7  | kappa           | path curvature at the car (1/m)    | 0.01   |
    | 8  | kappa_preview_1 | curvature 10 m ahead (1/m)         | 0.01   |
    | 9  | kappa_preview_2 | curvature 25 m ahead (1/m)         | 0.01   |
    | 10 | theta_s         | steering-wheel angle (rad)         | 1      |
    | 11 | dtheta_s        | its rate (rad/s)                   | 2      |
    | 12 | delta_f         | front wheel angle (rad)            | 0.1    |
    | 13 | delta_r_prev    | rear wheel angle, last step (rad)  | 0.0873 |
    | 14 | U               | forward speed (m/s)                | 25     |
    | 15 | mu              | the scenario's road friction       | 1      |

    ``observe_mu=False`` (the hidden-mu setting) puts the constant 1.0 (a nominal dry road,
    ``layout.MU_NOMINAL``) in entry 15 whatever the road; the road's mu still varies per
    scenario and along the road, unannounced (``info["mu"]`` reports it).

    ## Rewards

    Per step: the sum of the terms ``-w_<term> min(value, term_clip)`` (``term_clip``
    default 4) of the table (``fourws_gym.envs.layout.REWARD_TERMS``):

{REWARD_TABLE}

    The terms marked "in J", weighted, unclipped and averaged over the path, are the
    task's cost J that controllers are compared on. A terminated episode also costs
    ``(sum of the weights) * term_clip * (1 + n)``,
    n = path length / (0.8 U dt_control): the whole path with every term at its clip, so
    that an episode that ends early returns less than any completed one.
    ``info["rewards"]`` holds the terms by name; ``info`` also holds ``beta``, ``F_yx``,
    ``lateral_error``, ``delta_f``, ``delta_r``, ``a_y``, ``s``, ``band_half_width`` and
    ``mu`` (the road's, at the car), ``lift_off`` and ``termination``.
"""

#: Common to every scenario's ``Episode End`` section.
EPISODE_END_DOC = """
    Terminated when |e_y| exceeds the band's half-width where the car is
    (``"band_exit"``), |beta| > ``beta_max_deg`` or the yaw rate reaches half of U / t
    (``"spin_out"``), a wheel load reaches zero (``"lift_off"``), or the state is not finite
    (``"numerical"``); ``info["termination"]`` names it. Truncated at the end of the path,
    and by the registered ``max_episode_steps``. Every step's ``info`` also holds the
    episode's statistics so far, so that they are there however the episode ends (a
    ``TimeLimit`` wrapper's truncation included): ``episode_rms_beta`` (rad),
    ``episode_drag_work`` (J, the integral of max(0, -F_yx) U dt), ``episode_max_abs_e_y``
    (m) and ``episode_time`` (s)."""
SHARED_DOC = SHARED_DOC.replace("{REWARD_TABLE}", reward_doc())


def env_doc(description, starting_state, episode_end, arguments, version_history) -> str:
    """A scenario env's docstring: its own sections around :data:`SHARED_DOC`."""
    return (
        f"\n    ## Description\n{description}{SHARED_DOC}\n    ## Starting State\n"
        f"{starting_state}\n    ## Episode End\n{episode_end}{EPISODE_END_DOC}\n\n"
        f"    ## Arguments\n{arguments}\n    ## Version History\n{version_history}"
    )


class CarBuffers:
    """The packed arrays of one env (single or batched): configuration ``C``, vehicle ``P``,
    rows ``B`` (N, N_B), course arrays (N, N_ROWS, capacity), work arrays, and the
    :class:`~fourws_gym.compiled.stepper.Stepper` that steps them (``cars``, ``simd``,
    ``num_threads``, ``vehicle``: its arguments for a vector env)."""

    def __init__(self, scenario: Scenario, n: int, **stepper):
        cfg = scenario.config
        self.scenario = scenario
        self.P = K.pack_params(scenario.vehicle, n_newton=cfg.vehicle.n_newton)
        self.C = cfg.pack(scenario.vehicle)
        self.BB = np.zeros((n, task.N_B))
        self.capacity = scenario.max_course().capacity()
        self.PATHS = np.zeros((n, N_ROWS, self.capacity))
        self.W = np.zeros((5, K.N_STATE))
        self.out = np.empty(K.N_OUT)
        self.OBS = np.zeros((n, task.N_OBS), dtype=np.float32)
        self.built: list[tuple | None] = [None] * n  # course key each car's array holds
        self.courses: list[Course | None] = [None] * n
        self.holders: dict[tuple, set[int]] = {}  # course key -> the cars whose array holds it
        self.stepper = Stepper(self.C, self.P, self.BB, self.PATHS, self.W, self.out,
                               self.OBS, **stepper)  # fmt: skip

    def reset_car(self, i: int, scenario: dict) -> None:
        """Put car ``i`` at the start of ``scenario``, observe, run the driver. The course
        array is sampled only for a course key (``Scenario.course_key``) that it does not
        hold; where another car's array holds that key, it is copied from there."""
        B, PATH = self.BB[i], self.PATHS[i]
        key = self.scenario.course_key(scenario)
        n_path, n_break, s_end = B[task.B_NPATH], B[task.B_NBRK], B[task.B_SEND]
        if self.built[i] != key:
            held = self.holders.get(key)
            if held:  # the same course (a course is a function of its key): what its fill
                j = next(iter(held))  # wrote, the samples and the breakpoints' rows
                A, FROM = self.BB[j], self.PATHS[j]
                n_path, n_break, s_end = A[task.B_NPATH], A[task.B_NBRK], A[task.B_SEND]
                n, nb = int(n_path), int(n_break)
                PATH[:PSB, :n], PATH[PSB:, :nb] = FROM[:PSB, :n], FROM[PSB:, :nb]
                course = self.courses[j]
            else:
                course = self.scenario.course(scenario)
                if course.capacity() > self.capacity:
                    raise ValueError(
                        f"this scenario's course ({course.length:.0f} m) exceeds this env's "
                        "path buffer; make the env with the largest course (or range) you will "
                        "reset to"
                    )
                n_path, n_break, s_end = course.fill(PATH), course.n_break, course.length
            old = self.holders.get(self.built[i])
            if old is not None:  # (this car's array holds the old course no more)
                old.discard(i)
                if not old:
                    del self.holders[self.built[i]]
            self.holders.setdefault(key, set()).add(i)
            self.built[i], self.courses[i] = key, course
        B[:] = 0.0
        B[task.B_U], B[task.B_MU] = scenario["speed"], scenario["mu"]
        B[task.B_NPATH], B[task.B_NBRK], B[task.B_SEND] = n_path, n_break, s_end
        B[task.B_WBAND] = math.inf
        self.stepper.car(B, self.C, PATH, self.P, self.W, self.out, self.OBS[i], 0.0, 0.0, True)


def make_config(scenario_class: type[Scenario], config, kwargs: dict) -> EnvConfig:
    """The configuration of an env of ``scenario_class`` from its arguments (the scenario's
    defaults first)."""
    sc = scenario_class
    return EnvConfig.from_kwargs(sc.course_config, sc.random_config, config=config,
                                 **{**sc.defaults, **kwargs})  # fmt: skip


def observation_space():
    return spaces.Box(-task.OBS_CLIP, task.OBS_CLIP, (task.N_OBS,), dtype=np.float32)


class FourWSEnv(gym.Env):
    """A four-wheel-steering car on a course (the base of every scenario's env; see the
    scenario's class, :class:`fourws_gym.envs.curve.FourWSCurveEnv` for instance)."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 20}
    scenario_class: type[Scenario] = Scenario

    def __init__(self, render_mode: str | None = None, scenario: str | None = None,
                 config=None, **kwargs):  # fmt: skip
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        if scenario is not None and scenario != self.scenario_class.name:
            raise ValueError(
                f"{type(self).__name__} runs scenario {self.scenario_class.name!r}, "
                f"got scenario={scenario!r}"
            )
        self.render_mode = render_mode
        sc = self.scenario_class
        self.config = cfg = make_config(sc, config, kwargs)
        self.params = cfg.vehicle.build()
        self._scn = sc(cfg, self.params)
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / cfg.vehicle.control_period)))
        self._buf = buf = CarBuffers(self._scn, 1)
        self._P, self._C, self._W, self._out = buf.P, buf.C, buf.W, buf.out
        self._stepper = buf.stepper
        self._step_info = buf.stepper.car  # (the stepper's choice, bound for the hot path)
        self._step = self._step_info  # (its direct form once the first reset compiled it)
        self._B, self._PATH, self._obs = buf.BB[0], buf.PATHS[0], buf.OBS[0]
        self.action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.observation_space = observation_space()
        self._renderer = None
        self._render_course = None
        self._trace: list[tuple[float, ...]] = []
        self._scenario: dict | None = None
        self._needs_reset = True

    def __getstate__(self):  # the renderer's matplotlib canvas does not pickle: drop it
        state = self.__dict__.copy()
        state["_renderer"] = None
        del state["_step_info"], state["_step"]  # (the stepper pickles without its entries)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._step_info = self._step = self._stepper.car

    def compile(self) -> None:
        """Compile the env's step for this machine now, or load it from numba's cache (what
        the first reset would do; a no-op once done), without driving the car: to pay the
        first run's compile ahead, e.g. in another process (``fourws compare`` shares its
        envs' compiles out over its workers)."""
        self._stepper.compile("reset")

    def compiled_entries(self, rollout: bool = False) -> dict:
        """The compiled entries this env runs, by part: ``"reset"`` (its reset and step) and,
        with ``rollout``, ``"rollout"`` (:meth:`rollout`'s compiled loop)
        (:meth:`fourws_gym.compiled.stepper.Stepper.entries`)."""
        return self._stepper.entries(rollout)

    def pending_compiles(self, rollout: bool = False) -> dict:
        """The entries of :meth:`compiled_entries` that would compile on their first call
        (:meth:`fourws_gym.compiled.stepper.Stepper.pending`): the evaluation's compile
        plan."""
        return self._stepper.pending(rollout)

    def compile_rollout(self) -> None:
        """Compile :meth:`rollout`'s loop for this machine, or load it from numba's cache,
        without running it (as :meth:`compile`)."""
        self._stepper.compile("rollout")

    def rollout(self, action, *, scenario: dict | None = None, seed: int = 0,
                front_gains: tuple[float, float] | None = None, band_check: bool = True,
                max_steps: int | None = None, record: tuple[str, ...] = (),
                margin: tuple[float, float] = (0.0, 0.0)) -> RunSummary:  # fmt: skip
        """One episode under the constant ``action``, in the env's compiled loop (no Python
        per step): ``reset(seed=seed, options=scenario)`` (``scenario=None``: the
        configuration's nominal scenario), then steps until the episode ends or
        ``max_steps`` (default: ten times the steps that the path takes at the speed U).

        ``front_gains`` (k1f, k2f) replace the configuration's front steer law
        (delta_f = k1f theta_s + k2f dtheta_s, eq 43) for this episode; ``band_check=False``
        drives the whole path even outside the band (no ``"band_exit"``), so that the worst
        |e_y| measures by how much a run leaves the band. ``margin`` (m0, share): the
        summary's ``worst_band`` and ``worst_e_y`` are the band and |e_y| at the step of least
        room band - min(m0, share band) - |e_y| over the whole path (default (0, 0): the step
        closest to the band's edge), computed in the compiled step. The configuration is
        restored afterwards. ``record`` names row fields (``task.B_INDEX``: ``"t"``, ``"s"``,
        ``"beta"``, ``"X"``, ...) recorded after every step (a Python loop over the same
        compiled step) into :attr:`RunSummary.series`.
        """
        a0, a1 = parse_action(action)
        unknown = [f for f in record if f not in task.B_INDEX]
        if unknown:
            raise ValueError(
                f"record: unknown row field(s) {unknown}; known: {tuple(task.B_INDEX)}"
            )
        if max_steps is not None and (isinstance(max_steps, bool) or max_steps is None
                                      or not isinstance(max_steps, int | np.integer)
                                      or max_steps < 1):  # fmt: skip
            raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
        m0, share = _margin(margin)
        C = self._C
        keep = (task.C_K1F, task.C_K2F, task.C_BANDCHK, task.C_EDGE, task.C_EDGESHR)
        saved = [C[i] for i in keep]
        try:
            if front_gains is not None:
                C[task.C_K1F], C[task.C_K2F] = (float(g) for g in front_gains)
            C[task.C_BANDCHK] = 1.0 if band_check else 0.0
            C[task.C_EDGE], C[task.C_EDGESHR] = m0, share
            self.reset(seed=seed, options=self._scn.nominal if scenario is None else scenario)
            return self._run(a0, a1, max_steps, record)
        finally:
            for i, v in zip(keep, saved, strict=True):
                C[i] = v
            self._needs_reset = True

    def _run(self, a0, a1, max_steps, record) -> RunSummary:
        B = self._B
        if max_steps is None:
            U = B[task.B_U]
            max_steps = 10 * int(B[task.B_SEND] / (U * self.config.vehicle.control_period) + 10)
        max_steps = int(max_steps)
        args = (B, self._C, self._PATH, self._P, self._W, self._out, self._obs, a0, a1)
        series = None
        if record:
            idx = [task.B_INDEX[f] for f in record]
            fyx_min, fyx_sum, beta_max, n = math.inf, 0.0, 0.0, 0
            rows = []
            while True:
                self._step_info(*args, False)
                f = B[task.B_FYX]
                fyx_min = min(fyx_min, f)
                fyx_sum += f
                beta_max = max(beta_max, abs(B[task.B_BETA]))
                n += 1
                rows.append([B[i] for i in idx])
                if B[task.B_TERM] > 0.5 or B[task.B_TRUNC] > 0.5 or n >= max_steps:
                    break
            series = dict(zip(record, np.array(rows).T, strict=True))
        else:
            n, fyx_min, fyx_sum, beta_max = self._stepper.rollout(*args, max_steps)
        return RunSummary(
            steps=int(n), min_F_yx=float(fyx_min), sum_F_yx=float(fyx_sum),
            max_abs_beta=float(beta_max), sum_cost=float(B[task.B_COST]),
            worst_band=float(B[task.B_WBAND]), worst_e_y=float(B[task.B_WEY]),
            truncated=bool(B[task.B_TRUNC] > 0.5),
            progress=min(1.0, float(B[task.B_S] / B[task.B_SEND])),
            termination=task.REASONS[int(B[task.B_REASON])], episode=episode_stats(B),
            series=series,
        )  # fmt: skip

    # --- Gymnasium API ---------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        scenario = self._draw(self.np_random, options)
        self._buf.reset_car(0, scenario)
        if self._step is self._step_info:  # (compiled now, by the reset's call)
            self._step = self._stepper.direct_car(self._B, self._PATH, self._obs)
        self._scenario = scenario
        self._trace = [self._trace_point()]
        self._needs_reset = False
        if self._renderer is not None:
            if self._render_course is self.course:
                self._renderer.reset()
            else:  # a new course: a new renderer
                self._renderer.close()
                self._renderer = None
        if self.render_mode == "human":
            self.render()
        return self._obs.copy(), {"scenario": self.scenario}

    def step(self, action):
        if self._needs_reset:
            raise gym.error.ResetNeeded(
                "step() called before reset() or after the episode ended "
                f"({'no reset yet' if self._scenario is None else 'terminated or truncated'}); "
                "call reset() first"
            )
        a0, a1 = parse_action(action)
        values = self._step(self._B, self._C, self._PATH, self._P, self._W, self._out,
                            self._obs, a0, a1, False)  # fmt: skip
        info = _single_info(values)
        reward, terminated, truncated = values[_REWARD], values[_TERM] > 0.5, values[_TRUNC] > 0.5
        if terminated or truncated:
            self._needs_reset = True
        if self.render_mode is not None:
            self._trace.append(self._trace_point())
            if self.render_mode == "human":
                self.render()
        return self._obs.copy(), reward, terminated, truncated, info

    def _trace_point(self):
        B = self._B
        return (B[K.S_X], B[K.S_Y], B[task.B_T], B[task.B_BETA], B[task.B_FYX])

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode=...")
            return None
        if self._scenario is None:
            raise gym.error.ResetNeeded("render() called before reset(); call reset() first")
        if self._renderer is None:
            from .render import CourseRenderer

            course = self._render_course = self.course
            n = int(self._B[task.B_NPATH])
            s = np.arange(n) * course.ds
            p = self.params
            self._renderer = CourseRenderer(
                self._PATH[:2, :n].T.copy(),
                course.band_at(s),
                p.track_f,
                p.track_r,
                p.a,
                p.b,
                cones=_cone_xy(self._PATH, n, course),
            )
            if self.render_mode == "human" and not self._renderer.can_show():
                gym.logger.warn("render_mode='human' needs a display (none found); frames "
                                "are drawn but not shown: use render_mode='rgb_array'")  # fmt: skip
        B = self._B
        tr = np.asarray(self._trace)
        frame = self._renderer.frame(
            B[K.S_X], B[K.S_Y], B[K.S_PSI], B[task.B_DF], B[task.B_DR], B[task.B_BETA],
            B[task.B_FYX], B[task.B_T], B[task.B_EY], tr[:, :2], history=tr[:, 2:],
        )  # fmt: skip
        if self.render_mode == "human":
            self._renderer.show(frame)
            return None
        return frame

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # --- helpers ---------------------------------------------------------------------------
    @property
    def scenario(self) -> dict:
        """The episode's scenario: speed U (m/s), mu, direction (+1 left) and the scenario's
        own keys."""
        return _public(self._scenario)

    def scenario_of(self, seed: int, options: dict | None = None) -> dict:
        """The :attr:`scenario` that ``reset(seed=seed, options=options)`` drives, without
        resetting (nothing runs on the car, nothing compiles; the env's random generator is
        left as it is)."""
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise TypeError(f"seed must be an integer, got {seed!r}")
        clock = getattr(self._scn, "draws", None)  # a speed curriculum's (obstacle.py)
        try:
            return _public(self._draw(seeding.np_random(int(seed))[0], options))
        finally:
            if clock is not None:
                self._scn.draws = clock

    def _draw(self, rng, options):
        """The episode's scenario: drawn from ``rng``, with the values of ``options``."""
        scenario = self._scn.draw(rng)
        return self._scn.from_options(scenario, options) if options else scenario

    @property
    def course(self) -> Course:
        """The episode's course (segments, band, friction, cones)."""
        return self._buf.courses[0]

    @property
    def arc_length(self) -> float:
        """The car's arc length s along the path (m): its projection on the path."""
        return float(self._B[task.B_S])

    @property
    def state(self) -> dict:
        """Named physical state of the car (kernel layout ``kernel.STATE_FIELDS``)."""
        return {name: float(self._B[i]) for i, name in enumerate(K.STATE_FIELDS)}


def _cone_xy(PATH, n, course: Course) -> np.ndarray:
    """Ground positions of the course's cones (path coordinates -> x, y)."""
    from .path import PPSI, PX, PY

    if not course.cones:
        return np.zeros((0, 2))
    s, off = np.array(course.cones).T
    idx = np.clip(np.round(s / course.ds).astype(int), 0, n - 1)
    psi = PATH[PPSI, idx]
    return np.column_stack((PATH[PX, idx] - off * np.sin(psi), PATH[PY, idx] + off * np.cos(psi)))
