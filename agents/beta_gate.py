"""The curve's ``state-feedback`` law with its sideslip feedback faded out by a gate: what a
law must know to complete the curve's scenarios at the adhesion limit.

The law of :mod:`agents.state_feedback` (``delta_r = k1(U) theta_s + k2 dtheta_s/dt +
K_beta beta + K_r (r - U kappa)``) with the sideslip term weighted by a gate ``g`` in
[0, 1]::

    delta_r = k1(U) theta_s + k2 dtheta_s/dt + g K_beta beta + K_r (r - U kappa)
    g       = clip(1 - (x - onset) / width, 0, 1)

where ``x`` is the gate's signal (:data:`GATES`), read from the observation as every law
reads it (entry times its scale). The shipped gains are the law's; only ``g`` is new. At
the curve's limit the sideslip feedback is what ends the episode: it holds beta near zero,
so the rear angle follows the front's until the front axle saturates and the car runs wide,
while a car that lets beta build in the curve's entry completes.

The gates (one entry each in :data:`GATES`), their signal x:

- ``none``: 0 (g = 1: the law itself); ``off``: inf (g = 0: no sideslip feedback);
- ``lateral_error``: abs(e_y) (m), the car drifting from the path;
- ``yaw_deficit``: 1 - r / (U kappa) where abs(U kappa) > 0.02 rad/s, else 0;
- ``steer_ratio``: abs(delta_f - delta_r) / (L abs(kappa)) where L abs(kappa) > 0.003 rad,
  else 0: the road wheels' steer over the kinematic steer (L the wheelbase a + b);
- ``lateral_acc``: U^2 max(abs(kappa), abs(previews)) / g, the coming lateral acceleration
  in g (the curvature at the car and at its two preview distances);
- ``demand``: ``lateral_acc`` / mu, the coming demand on the road's adhesion; the one gate
  that reads mu.

A gate that reads mu refuses an env that does not observe it (``observe_mu=False``).

``state-feedback-gated`` (``agents.load_policy``) is the law with the gate that
``fourws beta-gate --write-baseline`` selects on a selection set of the curve's randomised
distribution (seeds from ``SELECTION_SEED``, disjoint from the training, validation and test
seeds), among the gates that read no mu: the most scenarios completed, then the least
mean J over the scenarios every such gate completes. Its file,
``agents/pretrained/state_feedback_gated.json``, records the selection.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fourws_gym.envs import layout
from fourws_gym.params import G

from .registry import pretrained_file
from .state_feedback import StateFeedbackPolicy

#: Below this |U kappa| (rad/s) the yaw-rate deficit reads 0 (no curve to fall short of).
MIN_PATH_YAW_RATE = 0.02
#: Below this kinematic steer L |kappa| (rad) the steer ratio reads 0.
MIN_KINEMATIC_STEER = 0.003


def _q(obs: np.ndarray, name: str) -> np.ndarray:
    """The observation's entry ``name`` in physical units."""
    i = layout.OBS_INDEX[name]
    return obs[..., i] * layout.OBS_SCALES[i]


def _none(obs, params):
    return np.zeros(obs.shape[:-1])


def _off(obs, params):
    return np.full(obs.shape[:-1], np.inf)


def _lateral_error(obs, params):
    return np.abs(_q(obs, "e_y"))


def _yaw_deficit(obs, params):
    want = _q(obs, "U") * _q(obs, "kappa")
    big = np.abs(want) > MIN_PATH_YAW_RATE
    return np.where(big, 1.0 - _q(obs, "r") / np.where(big, want, 1.0), 0.0)


def _steer_ratio(obs, params):
    kinematic = (params.a + params.b) * np.abs(_q(obs, "kappa"))
    big = kinematic > MIN_KINEMATIC_STEER
    steer = np.abs(_q(obs, "delta_f") - _q(obs, "delta_r_prev"))
    return np.where(big, steer / np.where(big, kinematic, 1.0), 0.0)


def _lateral_acc(obs, params):
    kappa = np.maximum.reduce([np.abs(_q(obs, k)) for k in
                               ("kappa", "kappa_preview_1", "kappa_preview_2")])  # fmt: skip
    return _q(obs, "U") ** 2 * kappa / G


def _demand(obs, params):
    return _lateral_acc(obs, params) / _q(obs, "mu")


@dataclass(frozen=True)
class Gate:
    """A gate's signal x(obs, params) (one value per observation; params: the car's
    :class:`~fourws_gym.params.VehicleParams`) and whether it reads mu."""

    signal: Callable[[np.ndarray, object], np.ndarray]
    reads_mu: bool = False


#: The gates by name (module doc); a new gate is one entry.
GATES = {
    "none": Gate(_none),
    "off": Gate(_off),
    "lateral_error": Gate(_lateral_error),
    "yaw_deficit": Gate(_yaw_deficit),
    "steer_ratio": Gate(_steer_ratio),
    "lateral_acc": Gate(_lateral_acc),
    "demand": Gate(_demand, reads_mu=True),
}


def gate_value(x, onset: float, width: float) -> np.ndarray:
    """g = clip(1 - (x - onset) / width, 0, 1): 1 up to ``onset``, 0 from onset + width."""
    return np.clip(1.0 - (np.asarray(x, dtype=np.float64) - onset) / width, 0.0, 1.0)


class GatedStateFeedbackPolicy(StateFeedbackPolicy):
    """``state-feedback`` (the curve's shipped gains unless ``gains=``) with its sideslip term
    weighted by the gate ``gate`` (:data:`GATES`) of ``onset`` and ``width`` (in the
    signal's units), in an env of ``action_mode="delta_r"``. Without ``gate``: the gate of
    ``path`` (default the shipped ``agents/pretrained/state_feedback_gated.json``, the
    setting ``fourws beta-gate --write-baseline`` selected)."""

    name = "state-feedback-gated"
    GATE_FILE = "state_feedback_gated.json"

    def __init__(self, env, gate: str | None = None, onset: float = 0.0, width: float = 1.0,
                 gains: dict | None = None, path=None):  # fmt: skip
        if gate is None:
            data = json.loads(Path(path or pretrained_file(self.GATE_FILE)).read_text())
            gate, onset, width = data["gate"], data["onset"], data["width"]
        elif path is not None:
            raise ValueError("give the gate or the path of a gate file, not both")
        if gate not in GATES:
            raise ValueError(f"gate must be one of {', '.join(GATES)}, got {gate!r}")
        for field, v in (("onset", onset), ("width", width)):
            if not (isinstance(v, int | float) and np.isfinite(v)):
                raise ValueError(f"{field} must be a finite number, got {v!r}")
        if not width > 0:
            raise ValueError(f"width must be > 0, got {width!r}")
        super().__init__(env, gains=gains)
        if GATES[gate].reads_mu and not self.config.observation.observe_mu:
            raise ValueError(f"gate {gate!r} reads mu, and this env does not observe it "
                             "(observe_mu=False): make it with observe_mu=True")  # fmt: skip
        self.gate, self.onset, self.width = gate, float(onset), float(width)

    def delta_r(self, obs: np.ndarray) -> np.ndarray:
        """The law's rear angle (rad) with the sideslip term weighted by the gate."""
        g = gate_value(GATES[self.gate].signal(obs, self.params), self.onset, self.width)
        k_beta = self.gains_dict["K_beta"]
        return super().delta_r(obs) - (1.0 - g) * k_beta * _q(obs, "beta")
