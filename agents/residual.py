"""Residual agents: a learned correction on top of a classical law.

A residual agent's action is its base law's action plus a bounded learned term, in the
base law's own action space (residual policy learning: Silver et al. 2018, Johannink et al.
2019)::

    action = clip(base(obs) + scale * clip(a, -1, 1), -1, 1)

with ``base`` a classical controller of :data:`agents.registry.BASELINES` (its
``predict`` on the same observation), ``a`` the policy's action and ``scale`` in (0, 1]
(the share of the action range the policy may move the base law's action by). The env's
actuator then applies its angle and rate limits, as for every controller.

Information stays fair: the base law reads only the observation the agents get (a
scheduled law on U alone where mu is hidden), so a residual agent knows exactly what a
plain agent knows; ``box-oracle``, which reads the scenario, cannot be a base
(:func:`check_base`). The env of a residual agent acts in its base law's action mode
(``state-feedback``: ``action_mode="delta_r"``; a law of rear gains: ``"gains"``).

``fourws train --residual BASE --residual-scale S`` trains one (the policy's env is
:class:`ResidualVecEnv` around the training env); the run's record keeps
``{"residual": {"base": BASE, "scale": S}}``, and :func:`agents.load_policy` returns a
shipped or saved residual agent as a :class:`ResidualPolicy`. A shipped residual agent is
named ``<algo>-residual-<family>_seed<k>`` (:mod:`agents.rl`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .registry import BASELINES

#: The record's key of a residual agent's settings.
RECORD_KEY = "residual"


def check_base(name: Any) -> str:
    """The name of a valid base law (lower case); ValueError naming the rule."""
    key = str(name).lower()
    if key not in BASELINES:
        valid = ", ".join(n for n, b in BASELINES.items() if b.kind != "oracle")
        raise ValueError(f"residual base {name!r} is not a classical controller; valid: {valid}")
    if BASELINES[key].kind == "oracle":
        raise ValueError(f"residual base {name!r}: the oracle reads the scenario, which no "
                         "agent may; choose a law of the observation")  # fmt: skip
    return key


def check_scale(scale: Any) -> float:
    """``scale`` as a float in (0, 1]; ValueError naming the rule."""
    try:
        s = float(scale)
    except (TypeError, ValueError):
        raise ValueError(f"residual scale must be a number in (0, 1], got {scale!r}") from None
    if not (math.isfinite(s) and 0.0 < s <= 1.0):
        raise ValueError(f"residual scale must be in (0, 1], got {scale!r}")
    return s


def check_settings(settings: Any) -> dict[str, Any]:
    """A record's ``{"base", "scale"}``, checked; ValueError naming the field."""
    if not isinstance(settings, dict) or set(settings) != {"base", "scale"}:
        raise ValueError(f"the record's {RECORD_KEY!r} must be {{'base': <law>, 'scale': "
                         f"<number>}}, got {settings!r}")  # fmt: skip
    return {"base": check_base(settings["base"]), "scale": check_scale(settings["scale"])}


def base_action_mode(base: str) -> str:
    """The action mode the env of a residual agent on ``base`` acts in."""
    return BASELINES[check_base(base)].env_kwargs.get("action_mode", "gains")


def combine(base_action: np.ndarray, residual: np.ndarray, scale: float) -> np.ndarray:
    """``clip(base_action + scale * clip(residual, -1, 1), -1, 1)`` in float64."""
    r = np.clip(np.asarray(residual, dtype=np.float64), -1.0, 1.0)
    return np.clip(np.asarray(base_action, dtype=np.float64) + scale * r, -1.0, 1.0)


def make_base(base: str, env_id: str, env_kwargs: dict[str, Any] | None = None):
    """The base law ``base`` for an env of ``env_id`` with ``env_kwargs`` (it reads only the
    env's configuration: its actuator and the information setting)."""
    import gymnasium as gym

    from .registry import load_baseline

    module_id = env_id if ":" in env_id else f"fourws_gym:{env_id}"
    env = gym.make(module_id, **dict(env_kwargs or {}))
    try:
        return load_baseline(check_base(base), env)
    finally:
        env.close()


class ResidualPolicy:
    """A learned policy's correction on top of a base law, behind the ``predict`` protocol
    (module doc): ``action = clip(base + scale * clip(a, -1, 1), -1, 1)``."""

    def __init__(self, base, learned, scale: float, name: str = "residual",
                 meta: dict | None = None):  # fmt: skip
        self.base = base
        self.learned = learned
        self.scale = check_scale(scale)
        self.name = name
        self.meta = meta or {}

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation, dtype=np.float64)
        base, _ = self.base.predict(obs)
        a, state = self.learned.predict(observation, state, episode_start, deterministic)
        return combine(base, a, self.scale).astype(np.float32), state


def residual_vec_env(venv, base, scale: float):
    """:class:`stable_baselines3.common.vec_env.VecEnvWrapper` around ``venv`` (raw
    observations: inside any VecNormalize) whose actions are the residual ``a`` of the
    module doc: each step drives ``venv`` with ``combine(base(obs), a, scale)``, ``obs``
    the observation the policy acted on (after an episode's end, the next one's first)."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    scale = check_scale(scale)

    class ResidualVecEnv(VecEnvWrapper):
        def __init__(self):
            super().__init__(venv)
            self.base = base
            self.scale = scale
            self._obs = None

        def reset(self):
            self._obs = self.venv.reset()
            return self._obs

        def step_async(self, actions):
            if self._obs is None:
                raise RuntimeError("step_async() before reset()")
            base_act, _ = self.base.predict(self._obs)
            self.venv.step_async(combine(base_act, actions, self.scale).astype(np.float32))

        def step_wait(self):
            obs, rew, done, info = self.venv.step_wait()
            self._obs = obs
            return obs, rew, done, info

    return ResidualVecEnv()
