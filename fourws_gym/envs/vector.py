"""Native vector env of ``FourWS-Curve-v0``: N cars stepped by one call of the batched kernel.

``gym.make_vec("FourWS-Curve-v0", num_envs=N, vectorization_mode="vector_entry_point")``.
Observations, rewards and flags equal those of N single envs (tested against
``SyncVectorEnv``); sub-env i is seeded with ``seed + i`` like Gymnasium's vector envs.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .. import kernel as K
from . import core
from .config import CurveConfig
from .curve import reset_row


class FourWSCurveVectorEnv(VectorEnv):
    """N independent curve-negotiation cars (see :class:`FourWSCurveEnv` for the task).

    Autoreset follows Gymnasium's ``AutoresetMode.NEXT_STEP`` (the default): the step after
    an episode ends resets that car and returns its first observation with reward 0.
    ``autoreset_mode="same_step"`` resets within the ending step instead and puts the last
    observation in ``info["final_obs"]`` (what stable-baselines3's VecEnv expects).

    ``info`` holds arrays over the cars: ``beta``, ``F_yx``, ``lateral_error``,
    ``delta_f``, ``delta_r``, ``a_y``, ``termination`` (reason code, index into
    ``core.REASONS``), and, masked by ``_episode_rms_beta`` etc., the episode statistics of
    the cars whose episode ended.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
        **kwargs,
    ):
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if max_episode_steps is not None and (
            not isinstance(max_episode_steps, int) or max_episode_steps < 1
        ):
            raise ValueError(
                f"max_episode_steps must be a positive integer, got {max_episode_steps!r}"
            )
        if render_mode is not None:
            raise ValueError("the vector env does not render; render a single FourWSCurveEnv")
        modes = {"next_step": AutoresetMode.NEXT_STEP, "same_step": AutoresetMode.SAME_STEP}
        mode = modes.get(autoreset_mode, autoreset_mode)
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(
                f"autoreset_mode must be 'next_step' or 'same_step', got {autoreset_mode!r}"
            )
        self.metadata = dict(self.metadata, autoreset_mode=mode)
        self.num_envs = num_envs
        self.max_episode_steps = max_episode_steps
        self.render_mode = None
        self.config = cfg = CurveConfig.from_kwargs(**kwargs)
        self.params = cfg.vehicle()
        self._P = K.pack_params(self.params, n_newton=cfg.n_newton)
        self._C = cfg.pack(self.params)
        self._BB = np.zeros((num_envs, core.N_B))
        self._PATHS = np.zeros((num_envs, 4, cfg.path_capacity()))
        self._W = np.zeros((5, K.N_STATE))
        self._out = np.empty(K.N_OUT)
        self._OBS = np.zeros((num_envs, core.N_OBS), dtype=np.float32)
        self._steps = np.zeros(num_envs, dtype=np.int64)
        self._needs_reset = np.zeros(num_envs, dtype=bool)
        self._built = [None] * num_envs  # (radius, direction) of each car's sampled path
        self._was_reset = False
        self._rngs = [seeding.np_random(None)[0] for _ in range(num_envs)]
        self.single_action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.single_observation_space = spaces.Box(
            -core.OBS_CLIP, core.OBS_CLIP, (core.N_OBS,), dtype=np.float32
        )
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)

    def _reset_car(self, i):
        scenario = self.config.draw_scenario(self._rngs[i])
        self._built[i] = reset_row(self._BB[i], self._PATHS[i], self.config, scenario,
                                   self._built[i])  # fmt: skip
        core.env_observe(self._BB[i], self._C, self._PATHS[i], self._P, self._W, self._out,
                         self._OBS[i])  # fmt: skip
        self._steps[i] = 0

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        if options:
            raise ValueError("the vector env takes no reset options; configure it at make_vec")
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else seed
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed list must have {self.num_envs} entries, got {len(seeds)}")
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        for i in range(self.num_envs):
            self._reset_car(i)
        self._needs_reset[:] = False
        self._was_reset = True
        return self._OBS.copy(), {}

    def step(self, actions):
        if not self._was_reset:
            raise gym.error.ResetNeeded("step() called before reset(); call reset() first")
        raw = np.asarray(actions)
        if raw.dtype.kind not in "fiu":
            raise ValueError(f"actions must be real numbers (float or int), got dtype {raw.dtype}")
        a = raw.astype(np.float64)
        if a.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("actions must be finite (got NaN or inf)")
        BB = self._BB
        same_step = self.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
        resetting = self._needs_reset.copy()
        core.env_step_batch(BB, self._C, self._PATHS, self._P, self._W, self._out, self._OBS, a)
        self._steps += 1
        rewards = BB[:, core.B_REWARD].copy()
        terminated = BB[:, core.B_TERM] > 0.5
        truncated = BB[:, core.B_TRUNC] > 0.5
        if self.max_episode_steps is not None:
            truncated |= self._steps >= self.max_episode_steps  # as gymnasium's TimeLimit
        if not same_step and np.any(resetting):
            # NEXT_STEP: cars whose episode ended last step restart now, their action ignored.
            for i in np.flatnonzero(resetting):
                self._reset_car(i)
            rewards[resetting] = 0.0
            terminated[resetting] = False
            truncated[resetting] = False
        done = terminated | truncated
        info = {
            "beta": BB[:, core.B_BETA].copy(),
            "F_yx": BB[:, core.B_FYX].copy(),
            "lateral_error": BB[:, core.B_EY].copy(),
            "delta_f": BB[:, core.B_DF].copy(),
            "delta_r": BB[:, core.B_DR].copy(),
            "a_y": BB[:, core.B_AY].copy(),
            "termination": BB[:, core.B_REASON].astype(np.int64) * done,
        }
        if np.any(done):
            t = np.maximum(BB[:, core.B_T], 1e-12)
            stats = {
                "episode_rms_beta": np.sqrt(BB[:, core.B_SB2] / t),
                "episode_drag_work": BB[:, core.B_DRAG],
                "episode_max_abs_e_y": BB[:, core.B_MAXEY],
            }
            for k, v in stats.items():
                info[k] = np.where(done, v, 0.0)
                info["_" + k] = done.copy()
        obs = self._OBS.copy()
        if same_step:
            if np.any(done):
                info["final_obs"] = obs.copy()
                info["_final_obs"] = done.copy()
                for i in np.flatnonzero(done):
                    self._reset_car(i)
                obs = self._OBS.copy()
        else:
            self._needs_reset = done
        return obs, rewards, terminated, truncated, info

    @property
    def scenarios(self) -> dict[str, np.ndarray]:
        """Current speed U (m/s) and road friction mu of every car."""
        return {"speed": self._BB[:, core.B_U].copy(), "mu": self._BB[:, core.B_MU].copy()}
