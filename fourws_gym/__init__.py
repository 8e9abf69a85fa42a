"""fourws-gym: four-wheel-steering vehicle dynamics (Spentzas, Alkhazali, Demic 2001) for
control and reinforcement learning.

The physics (Models I, II, III, tyres, RK4) lives in :mod:`fourws_gym.kernel` and is driven
by :func:`simulate`; the Gymnasium environments are registered on import
(``fourws_gym.envs.ENVS``): ``FourWS-Curve-v0``, ``FourWS-CurveSplitMu-v0``,
``FourWS-LaneChange-v0`` and their randomised variants (``...Random-v0``).
"""

import os as _os
import sys as _sys

from ._cache import cache_missing, guard_numba_cache

guard_numba_cache()  # before any compiled module is imported
if cache_missing() and not _os.environ.get("NUMBA_CACHE_DIR"):
    print("fourws-gym: compiling the physics kernels for this machine (first run only; "
          "about 20 s on 2 cores)...", file=_sys.stderr, flush=True)  # fmt: skip

# ruff: noqa: E402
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
