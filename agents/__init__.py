"""Controllers of the curve task: classical 4WS laws (:mod:`agents.baselines`), Box's Complex
method (:mod:`agents.box`) and learned PPO / SAC agents (:mod:`agents.rl`).

``agents.load_policy(name, env)`` returns any of them by name with stable-baselines3's
``predict`` protocol: "box", "box-scheduled", "box-oracle", "2ws", "zero-sideslip",
"state-feedback", "state-feedback-gated" and the per-family laws of :mod:`agents.registry`
("box-lanechange", "box-scheduled-splitmu", "state-feedback-lanechange", ...), "ppo",
"sac", "ppo:1", ... or a path to a saved SB3 ``.zip`` or to an RLlib run folder.
"""

from .rl import RLlibPolicy, SB3Policy, load_policy, shipped_agents, valid_names

__all__ = ["load_policy", "RLlibPolicy", "SB3Policy", "shipped_agents", "valid_names"]
