"""``FourWS-Curve-v0``: a four-wheel-steering car negotiates a curve at constant speed."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .. import kernel as K
from . import core
from .config import CurveConfig, check_scenario, direction_sign
from .path import N_BREAK, build_path


def reset_row(B, PATH, cfg: CurveConfig, scenario, built=None):
    """Put one car (row ``B``, path buffer ``PATH``) at the start of a fresh scenario.

    The sampled path depends on the scenario's (radius, direction) only: ``built`` is the
    pair ``PATH`` already holds (the return value of the previous call), and the path is
    resampled only when it differs. Returns the pair ``PATH`` now holds.
    """
    U, R, mu, d = scenario
    n_path = B[core.B_NPATH]
    B[:] = 0.0
    B[core.B_U], B[core.B_MU] = U, mu
    path = cfg.path(radius=R, direction=d)
    SB, KB = path.breakpoints()
    B[core.B_SB : core.B_SB + N_BREAK] = SB
    B[core.B_KB : core.B_KB + N_BREAK] = KB
    if built != (R, d):
        n_path = build_path(PATH, SB, KB, path.ds)
    B[core.B_NPATH] = n_path
    B[core.B_SEND] = SB[-1]
    return (R, d)


def episode_info(B) -> dict:
    """Episode statistics of row ``B``: RMS beta, drag work, max |e_y|."""
    t = max(B[core.B_T], 1e-12)
    return {
        "episode_rms_beta": float(math.sqrt(B[core.B_SB2] / t)),
        "episode_drag_work": float(B[core.B_DRAG]),
        "episode_max_abs_e_y": float(B[core.B_MAXEY]),
        "episode_time": float(B[core.B_T]),
    }


def step_result(values) -> tuple[float, bool, bool, dict]:
    """(reward, terminated, truncated, info) from a row's info block (``core.INFO_FIELDS``:
    ``B[B_INFO:B_INFO_END]`` as floats): ``info`` holds the reward terms and raw physics."""
    (beta, fyx, ey, df, dr, ay, s, lift, rwb, rwf, rwe, rwd, reward, _, trunc, reason) = values
    info = {
        "rewards": {"beta": rwb, "drag": rwf, "error": rwe, "rate": rwd},
        "beta": beta,
        "F_yx": fyx,
        "lateral_error": ey,
        "delta_f": df,
        "delta_r": dr,
        "a_y": ay,
        "s": s,
        "lift_off": lift > 0.5,
        "termination": core.REASONS[int(reason)],
    }
    return reward, reason > 0.5, trunc > 0.5, info


def parse_action(action) -> tuple[float, float]:
    """The two action values as Python floats; ValueError unless 2 finite real numbers (an
    array of real dtype, or a sequence of ints and floats: no strings, dicts, booleans,
    complex or object values)."""
    if type(action) is np.ndarray and action.shape == (2,) and action.dtype.kind == "f":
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


class FourWSCurveEnv(gym.Env):
    """
    ## Description

    A car drives at constant speed U along a reference path, a straight entry, a clothoid
    transition and a circular arc (optionally a transition and a straight out), and must
    stay within +/-1.5 m of it (Spentzas, Alkhazali, Demic 2001, §3). A driver model steers
    the front wheels through eq 43, delta_f = k1f theta_s + k2f dtheta_s/dt. The default
    ``driver="tracking"`` (MODEL.md §9.1) follows the path whatever the rear axle does: an
    outer loop turns the lateral and course errors into a curvature command, an inner loop
    inverts the generalised kinematic relation (eq 45) at the car's actual slip angles and
    rear angle. ``driver="kinematic"`` is the paper's open-loop driver (eq 45 with zero slip
    and delta_r = 0, MODEL.md §7); ``driver="preview"`` adds error feedback to it. The agent
    is the four-wheel-steering controller: it steers the rear wheels. The vehicle is the
    paper's Model III (or Models I, II) integrated by RK4 in a compiled kernel. Small
    sideslip and a non-negative F_yx (no drag from the tyres' lateral forces) conflict in a
    steady curve (MODEL.md §8): the reward weighs the two.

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
    scale (``core.OBS_SCALES``) and clipped to +/-10, in this order: beta (0.05 rad),
    r (0.5 rad/s), V (2 m/s), p (0.5 rad/s), phi (0.1 rad), e_y (1.5 m), e_psi (0.2 rad),
    path curvature at the car, 10 m and 25 m ahead (0.01 1/m), theta_s (1 rad),
    dtheta_s/dt (2 rad/s), delta_f (0.1 rad), previous delta_r (5 deg), U (25 m/s), mu (1).
    The layout is the same in every registered variant.

    ## Rewards

    Per step: ``-w_beta (beta/beta_0)^2 - w_drag max(0, -F_yx)/F_0 - w_error (e_y/1.5)^2
    - w_rate (d delta_r / max step)^2``, each term clipped at ``term_clip`` (4); defaults
    w = (1, 0.5, 0, 0.05), beta_0 = 2 deg, F_0 = 500 N. The first two terms, unclipped and
    averaged over the path, are the task's cost J that controllers are compared on. A
    terminated episode also costs ``(w_beta + w_drag + w_error + w_rate) * term_clip *
    (1 + n)``, n = path length / (0.8 U dt_control): the whole path with every term at its
    clip, so that an episode that ends early returns less than any completed one.
    ``info["rewards"]`` holds the four terms.

    ## Starting State

    On the path's start, aligned with it, V = p = r = phi = 0, delta_r = 0. With
    ``randomize=True`` each reset draws U, R, mu (and the curve's direction) from
    ``self.np_random``: uniform over ``speed_range`` (15-35 m/s), ``radius_range``
    (60-250 m), ``mu_range`` (0.5-1.0), rejecting U^2/R > ``max_lateral_acc`` mu g
    (0.75 mu g). ``reset(options={"speed": .., "radius": .., "mu": .., "direction": ..})``
    sets a scenario explicitly.

    ## Episode End

    Terminated when |e_y| > 1.5 m (``"band_exit"``), |beta| > ``beta_max_deg`` or the yaw
    rate reaches half of U / t (``"spin_out"``), a wheel load reaches zero (``"lift_off"``),
    or the state is not finite (``"numerical"``); ``info["termination"]`` names it.
    Truncated at the end of the path, and by the registered ``max_episode_steps``. At the
    end ``info`` also holds ``episode_rms_beta`` (rad), ``episode_drag_work``
    (J, the integral of max(0, -F_yx) U dt) and ``episode_max_abs_e_y`` (m).

    ## Arguments

    ``gym.make("FourWS-Curve-v0", **kwargs)``, any :class:`CurveConfig` field: ``model``
    ("I", "II", "III"), ``tire`` ("magic", "calspan", "linear"), ``params``
    (a :class:`~fourws_gym.VehicleParams`), ``speed``, ``radius``, ``mu``, ``direction``,
    path lengths, ``dt`` (RK4 step, 5 ms) and ``control_period`` (50 ms), ``driver``
    ("tracking", "kinematic", "preview") with ``preview_time`` (0.3 s), ``driver_omega``
    (1.3 rad/s), ``driver_zeta`` (0.9) and ``driver_lag`` (0.1 s), ``k1f``, ``k2f``,
    ``action_mode``, reward weights and scales, ``road_mu_factor`` (1: the road's mu is this
    factor times the scenario's mu, which the observation reports), ``randomize`` and its
    ranges, ``render_mode`` ("rgb_array" or "human").

    ## Version History

    * v0: initial release; the tracking driver, the cost-only reward (w_error = 0) and the
      whole-path termination penalty are its defaults since the study of the rear-steer
      task (earlier: the open-loop driver, w_error = 0.5, a penalty over the rest of the
      path).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 20}

    def __init__(self, render_mode: str | None = None, **kwargs):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.config = cfg = CurveConfig.from_kwargs(**kwargs)
        self.params = cfg.vehicle()
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / cfg.control_period)))
        self._P = K.pack_params(self.params, n_newton=cfg.n_newton)
        self._C = cfg.pack(self.params)
        self._B = np.zeros(core.N_B)
        self._PATH = np.zeros((4, cfg.path_capacity()))
        self._W = np.zeros((5, K.N_STATE))
        self._out = np.empty(K.N_OUT)
        self._obs = np.zeros(core.N_OBS, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.observation_space = spaces.Box(
            -core.OBS_CLIP, core.OBS_CLIP, (core.N_OBS,), dtype=np.float32
        )
        self._renderer = None
        self._trajectory: list[tuple[float, float]] = []
        self._scenario = None
        self._path_built = None  # (radius, direction) of the path in self._PATH
        self._needs_reset = True

    def __getstate__(self):  # the renderer's matplotlib canvas does not pickle: drop it
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state

    # --- Gymnasium API ---------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        scenario = self.config.draw_scenario(self.np_random)
        if options:
            scenario = self._scenario_from_options(scenario, options)
        self._scenario = scenario
        self._path_built = reset_row(self._B, self._PATH, self.config, scenario, self._path_built)
        core.env_observe(self._B, self._C, self._PATH, self._P, self._W, self._out, self._obs)
        self._trajectory = [(0.0, 0.0)]
        self._needs_reset = False
        if self._renderer is not None:
            self._renderer.reset()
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
        B = self._B
        a0, a1 = parse_action(action)
        reward, terminated, truncated, info = step_result(
            core.env_step_info(
                B, self._C, self._PATH, self._P, self._W, self._out, self._obs, a0, a1
            )
        )
        if terminated or truncated:
            self._needs_reset = True
            info.update(episode_info(B))
        if self.render_mode is not None:
            self._trajectory.append((B[K.S_X], B[K.S_Y]))
            if self.render_mode == "human":
                self.render()
        return self._obs.copy(), reward, terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode=...")
            return None
        if self._renderer is None:
            from .render import CurveRenderer

            n = int(self._B[core.B_NPATH])
            p = self.params
            self._renderer = CurveRenderer(
                self._PATH[:2, :n].T.copy(), self.config.band, p.track_f, p.track_r, p.a, p.b
            )
        B = self._B
        frame = self._renderer.frame(
            B[K.S_X], B[K.S_Y], B[K.S_PSI], B[core.B_DF], B[core.B_DR], B[core.B_BETA],
            B[core.B_FYX], B[core.B_T], B[core.B_EY], np.asarray(self._trajectory),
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
        """The episode's scenario: speed U (m/s), radius R (m), mu, direction (+1 left)."""
        U, R, mu, d = self._scenario
        return {"speed": float(U), "radius": float(R), "mu": float(mu), "direction": int(d)}

    @property
    def state(self) -> dict:
        """Named physical state of the car (kernel layout ``kernel.STATE_FIELDS``)."""
        return {name: float(self._B[i]) for i, name in enumerate(K.STATE_FIELDS)}

    def _scenario_from_options(self, scenario, options):
        U, R, mu, d = scenario
        if not isinstance(options, dict):
            raise TypeError(f"options must be a dict, got {type(options).__name__}")
        unknown = set(options) - {"speed", "radius", "mu", "direction"}
        if unknown:
            raise ValueError(f"unknown reset option(s): {', '.join(sorted(unknown))}")
        U, R, mu = check_scenario(options.get("speed", U), options.get("radius", R),
                                  options.get("mu", mu), where="options: ")  # fmt: skip
        if "direction" in options:
            d = direction_sign("options['direction']", options["direction"])
        cfg = self.config
        if R > max(cfg.radius, cfg.radius_range[1] if cfg.randomize else cfg.radius):
            raise ValueError(
                f"options['radius'] = {R} exceeds this env's path buffer; make the env with "
                "radius (or radius_range) at least that large"
            )
        return U, R, mu, d
