"""fourws-gym: four-wheel-steering vehicle dynamics (Spentzas, Alkhazali, Demic 2001) for
control and reinforcement learning.

The physics (Models I, II, III, tyres, RK4) lives in :mod:`fourws_gym.kernel` and is driven
by :func:`simulate`; the Gymnasium environments are registered on import
(``fourws_gym.envs.ENVS``): ``FourWS-Curve-v0``, ``FourWS-CurveSplitMu-v0``,
``FourWS-LaneChange-v0``, ``FourWS-ObstacleAvoidance-v0`` and their randomised variants
(``...Random-v0``).

Importing the package compiles nothing and deletes nothing: numba compiles each entry on
its first call (or loads it from its cache, or the install's ahead-of-time build serves),
and the guard against stale cached code runs just before the first compile: the package
:mod:`fourws_gym.compiled` chooses which machine code runs.
"""

from .envs import register_envs
from .params import VehicleParams
from .simulate import SimResult, derivatives, simulate
from .steering import gain_steering, kinematic_front_steer, steering_law, zero_sideslip_ratio
from .tires import CalspanTire, LinearTire, MagicFormulaTire, Tire

register_envs()

__all__ = [
    "VehicleParams",
    "simulate",
    "derivatives",
    "SimResult",
    "Tire",
    "LinearTire",
    "MagicFormulaTire",
    "CalspanTire",
    "zero_sideslip_ratio",
    "steering_law",
    "gain_steering",
    "kinematic_front_steer",
]
__version__ = "0.1.0"
