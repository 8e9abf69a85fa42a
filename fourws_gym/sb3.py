"""stable-baselines3 adapter for the native vector env: :class:`NativeVecEnv`.

SB3 algorithms take a :class:`~stable_baselines3.common.vec_env.VecEnv`. Wrapping N single
envs in ``DummyVecEnv`` steps them one by one in Python; ``NativeVecEnv`` steps all N cars
with one call of the batched kernel (:class:`fourws_gym.envs.vector.FourWSVectorEnv`,
``autoreset_mode="same_step"``: the cars side by side in SIMD lanes from 16 cars on, with
the single env's bits; ``num_threads=2`` among the env arguments shares them out over two
threads) and presents the result exactly as ``DummyVecEnv`` of ``Monitor``-wrapped
``gym.make`` envs would (tested in ``tests/test_rl.py``)::

    from stable_baselines3 import PPO
    from fourws_gym.sb3 import NativeVecEnv

    venv = NativeVecEnv("FourWS-CurveRandom-v0", n_envs=16, seed=0)
    PPO("MlpPolicy", venv).learn(100_000)

Semantics (those of SB3's ``DummyVecEnv``):

- ``reset() -> obs``; car i is seeded with ``seed + i`` (``seed()`` or the constructor),
  once, at the next ``reset()``; later episodes continue each car's generator, as a single
  env's ``reset()`` without a seed does.
- ``step_wait() -> (obs, rewards float32, dones bool, infos)``. A car whose episode ended is
  reset within the step: ``obs[i]`` is the first observation of its next episode and
  ``infos[i]["terminal_observation"]`` the last one of the ended episode.
  ``infos[i]["TimeLimit.truncated"] = truncated and not terminated`` (a ``max_episode_steps``
  time limit or the end of the path is a truncation; SB3 bootstraps from it).
- With ``monitor=True`` (default) ``infos[i]["episode"] = {"r", "l", "t"}`` at the end of an
  episode, as SB3's ``Monitor`` writes it (return rounded to 6 digits, length, seconds since
  construction), so ``model.ep_info_buffer`` and ``evaluate_policy`` work without
  ``VecMonitor``; ``env_is_wrapped(Monitor)`` then answers True.
- ``infos[i]`` also holds the car's ``beta``, ``F_yx``, ``lateral_error``, ``delta_f``,
  ``delta_r``, ``a_y``, ``termination`` (the single env's reason string) and the rest of the
  single env's info, the episode's statistics so far (``episode_rms_beta``, ...) included.
  ``step_info=False`` leaves them out (episode bookkeeping only, a little faster).

Every car shares one configuration: ``get_attr(name)`` returns the batched env's attribute
for each requested index; ``set_attr`` and ``env_method`` act on the batched env (all cars
at once) and refuse a strict subset of the indices.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from .envs.base import car_info
from .envs.vector import FourWSVectorEnv

VECTOR_ENTRY_POINT = "fourws_gym.envs.vector:FourWSVectorEnv"


def _check_env_id(env_id: str) -> None:
    """TypeError unless ``env_id`` (``"id"`` or ``"module:id"``) is registered with the
    native vector env's entry point; an unregistered id is left to ``gym.make_vec``."""
    try:
        spec = gym.spec(env_id.split(":", 1)[-1])
    except gym.error.Error:
        return  # gym.make_vec imports "module:id" forms and names unknown ids
    entry = spec.vector_entry_point
    if not (entry == VECTOR_ENTRY_POINT or entry is FourWSVectorEnv):
        raise TypeError(
            f"env must be a fourws-gym id (vector entry point {VECTOR_ENTRY_POINT}), got "
            f"{env_id!r} (vector entry point {entry!r})"
        )


class NativeVecEnv(VecEnv):
    """SB3 ``VecEnv`` over the native batched curve env (see the module docstring).

    :param env: a registered id (``"FourWS-CurveRandom-v0"``, ``"FourWS-Curve-v0"`` or a
        ``"module:id"`` form) made with ``gym.make_vec(..., vectorization_mode=
        "vector_entry_point", autoreset_mode="same_step")``, or an existing
        :class:`FourWSVectorEnv` in ``same_step`` autoreset mode.
    :param n_envs: number of cars (ignored when ``env`` is an instance).
    :param seed: seed of car 0 at the first ``reset()`` (car i gets ``seed + i``).
    :param monitor: record ``infos[i]["episode"]`` like SB3's ``Monitor``.
    :param step_info: put the per-step physics in ``infos``.
    :param env_kwargs: passed to ``gym.make_vec`` (any env argument, ``max_episode_steps``).
    """

    def __init__(
        self,
        env: str | FourWSVectorEnv = "FourWS-CurveRandom-v0",
        n_envs: int = 1,
        seed: int | None = None,
        monitor: bool = True,
        step_info: bool = True,
        **env_kwargs,
    ):
        if isinstance(env, str):
            _check_env_id(env)
            venv = gym.make_vec(
                env,
                num_envs=n_envs,
                vectorization_mode="vector_entry_point",
                autoreset_mode="same_step",
                **env_kwargs,
            )
        else:
            if env_kwargs:
                raise TypeError("env_kwargs only apply when env is an id, not an instance")
            venv = env
        if not isinstance(getattr(venv, "unwrapped", None), FourWSVectorEnv):
            raise TypeError(f"env must be a fourws-gym id or a FourWSVectorEnv, got {env!r}")
        if venv.metadata.get("autoreset_mode") != AutoresetMode.SAME_STEP:
            raise ValueError("the vector env must use autoreset_mode='same_step'")
        self.venv = venv
        self.monitor = bool(monitor)
        self.step_info = bool(step_info)
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self.spec = getattr(venv, "spec", None)
        self.t_start = time.time()
        self._ep_return = np.zeros(self.num_envs, dtype=np.float64)
        self._ep_length = np.zeros(self.num_envs, dtype=np.int64)
        self._actions: np.ndarray | None = None
        if seed is not None:
            self.seed(seed)

    # --- VecEnv API -------------------------------------------------------------------------
    def seed(self, seed: int | None = None):
        """Seed car i with ``seed + i`` at the next ``reset()`` (``seed``: an int >= 0)."""
        if seed is not None and (
            isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0
        ):
            raise ValueError(f"seed must be an integer >= 0 or None, got {seed!r}")
        return super().seed(None if seed is None else int(seed))

    def reset(self):
        if any(self._options):
            raise ValueError("the native vector env takes no reset options")
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        obs, _ = self.venv.reset(seed=seeds)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._ep_return[:] = 0.0
        self._ep_length[:] = 0
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """``actions`` of shape (n_envs, 2) (or any shape of n_envs x 2 real numbers)."""
        arr = np.asarray(actions)
        shape = (self.num_envs, *self.action_space.shape)
        if arr.dtype.kind not in "fiu":
            raise ValueError(f"actions must be real numbers (float or int), got {actions!r}")
        if arr.size != np.prod(shape):
            raise ValueError(f"actions must have shape {shape}, got shape {arr.shape}")
        self._actions = arr.reshape(shape)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        obs, rew, terminated, truncated, info = self.venv.step(self._actions)
        self._actions = None
        dones = terminated | truncated
        time_limit = truncated & ~terminated
        self._ep_return += rew
        self._ep_length += 1
        n = self.num_envs
        if self.step_info:  # the single env's info, car by car
            infos = [car_info(info, i) for i in range(n)]
        else:
            infos = [{} for _ in range(n)]
        tl = time_limit.tolist()
        for i in range(n):
            infos[i]["TimeLimit.truncated"] = tl[i]
        if np.any(dones):
            final_obs = info["final_obs"]
            t = round(time.time() - self.t_start, 6)
            for i in np.flatnonzero(dones):
                d = infos[i]
                d["terminal_observation"] = final_obs[i].copy()
                if self.monitor:
                    d["episode"] = {
                        "r": round(float(self._ep_return[i]), 6),
                        "l": int(self._ep_length[i]),
                        "t": t,
                    }
                self._ep_return[i] = 0.0
                self._ep_length[i] = 0
        return obs, rew.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The batched env's attribute (shared by every car), once per requested index."""
        value = getattr(self.venv.unwrapped, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the batched env; it applies to every car."""
        self._require_all(indices, "set_attr")
        setattr(self.venv.unwrapped, attr_name, value)

    def env_method(
        self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        """Call a method of the batched env once (it acts on every car); its result is
        returned once per car."""
        self._require_all(indices, "env_method")
        result = getattr(self.venv.unwrapped, method_name)(*method_args, **method_kwargs)
        return [result for _ in range(self.num_envs)]

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        """True for SB3's ``Monitor`` when ``monitor=True`` and for Gymnasium's ``TimeLimit``
        when a ``max_episode_steps`` applies: the adapter does their work; else False."""
        from gymnasium.wrappers import TimeLimit
        from stable_baselines3.common.monitor import Monitor

        wrapped = (wrapper_class is Monitor and self.monitor) or (
            wrapper_class is TimeLimit and self.venv.unwrapped.max_episode_steps is not None
        )
        return [bool(wrapped) for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]

    # --- helpers ----------------------------------------------------------------------------
    def _require_all(self, indices: VecEnvIndices, what: str) -> None:
        idx = sorted(set(self._get_indices(indices)))
        if idx != list(range(self.num_envs)):
            raise ValueError(f"{what}: the cars share one configuration; use indices=None")

    @property
    def unwrapped_vector_env(self) -> FourWSVectorEnv:
        return self.venv.unwrapped

    def __repr__(self) -> str:
        spec_id = self.spec.id if self.spec is not None else "FourWSVectorEnv"
        return f"NativeVecEnv({spec_id!r}, n_envs={self.num_envs})"
