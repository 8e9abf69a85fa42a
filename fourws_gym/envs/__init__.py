"""Gymnasium environments of fourws-gym, registered on import of :mod:`fourws_gym`.

A scenario is one file here (its course, sampler and env class with its docstring) plus
one entry in :data:`SCENARIO_MODULES` and one per registered id in :data:`ENVS`.
"""

from gymnasium.envs.registration import register, registry

from .base import FourWSEnv
from .config import EnvConfig
from .course import Course, Segment
from .curve import FourWSCurveEnv

#: Long enough for the slowest randomised scenario (15 m/s on the longest path) at 50 ms.
MAX_EPISODE_STEPS = 1000

#: scenario name -> "module:EnvClass" of its single env
SCENARIO_MODULES = {
    "curve": "fourws_gym.envs.curve:FourWSCurveEnv",
    "lane_change": "fourws_gym.envs.lane_change:FourWSLaneChangeEnv",
    "obstacle": "fourws_gym.envs.obstacle:FourWSObstacleEnv",
}

#: registered id -> (scenario, keyword arguments)
ENVS = {
    "FourWS-Curve-v0": ("curve", {}),
    "FourWS-CurveRandom-v0": ("curve", {"randomize": True}),
    "FourWS-CurveSplitMu-v0": ("curve", {"mu_patches": ((20.0, 80.0, 0.5),), "speed": 20.0}),
    "FourWS-CurveSplitMuRandom-v0": (
        "curve",
        {"mu_patches": ((20.0, 80.0, 0.5),), "randomize": True},
    ),
    "FourWS-LaneChange-v0": ("lane_change", {}),
    "FourWS-LaneChangeRandom-v0": ("lane_change", {"randomize": True}),
    "FourWS-ObstacleAvoidance-v0": ("obstacle", {}),
    "FourWS-ObstacleAvoidanceRandom-v0": ("obstacle", {"randomize": True}),
}


def register_envs():
    for env_id, (scenario, kwargs) in ENVS.items():
        if env_id in registry:
            continue
        register(
            id=env_id,
            entry_point=SCENARIO_MODULES[scenario],
            vector_entry_point="fourws_gym.envs.vector:FourWSVectorEnv",
            max_episode_steps=MAX_EPISODE_STEPS,
            kwargs={"scenario": scenario, **kwargs},
        )


__all__ = ["FourWSEnv", "FourWSCurveEnv", "EnvConfig", "Course", "Segment", "register_envs",
           "ENVS", "SCENARIO_MODULES"]  # fmt: skip
