"""The deterministic actor of a saved SB3 MLP policy, evaluated in float64 in a fixed order.

torch runs a policy's layers through the BLAS library it was built with (MKL on the CPU
wheel), which picks its kernels, and with them the order of each sum, by CPU model and by
batch size. The float32 actions of one model then differ in their last bits between an
Intel and an AMD CPU, and between a batch of 3 observations and one of 4. A closed loop
that amplifies such differences (SAC's chattering rear steer does) gives other episodes.

:class:`MLPActor` holds the actor's weights in float64 and computes every unit as
``bias + w_0 x_0 + w_1 x_1 + ...`` from left to right, one rounding an operation (numba
without fast-math: no reassociation, no fused multiply-add), with no BLAS call. Its
actions are the same bits on every x86-64 CPU, for every batch size and row order
(``tests/test_actor.py``), and agree with torch's to float64 precision.

Supported: the actors of SB3's ``MlpPolicy`` (a flattened vector observation, Linear
layers with Tanh or ReLU between them): PPO's ``policy_net`` + ``action_net`` (actions
clipped to the action space, as SB3's ``predict`` does) and SAC's ``latent_pi`` + ``mu``
(tanh-squashed, then rescaled to the action space). :func:`mlp_actor` returns None for any
other architecture, whose actions then come from SB3's ``predict``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Activation codes of the hidden layers.
IDENTITY, TANH, RELU = 0, 1, 2


@njit(cache=True)
def _forward(x, params, dims, act, squash, low, high, out):  # pragma: no cover - compiled
    """Row by row: ``len(dims) - 1`` affine layers (weights row-major, then biases, packed
    in ``params``), activation ``act`` between them, then tanh + rescale (``squash``) or a
    clip to ``[low, high]``."""
    n_layers = dims.shape[0] - 1
    width = 0
    for k in range(dims.shape[0]):
        width = max(width, dims[k])
    a = np.empty(width)
    b = np.empty(width)
    for r in range(x.shape[0]):
        for j in range(dims[0]):
            a[j] = x[r, j]
        off = 0
        for layer in range(n_layers):
            n_in = dims[layer]
            n_out = dims[layer + 1]
            bias = off + n_in * n_out
            for i in range(n_out):
                s = params[bias + i]
                w = off + i * n_in
                for j in range(n_in):
                    s = s + params[w + j] * a[j]
                if layer < n_layers - 1:
                    if act == TANH:
                        s = math.tanh(s)
                    elif act == RELU:
                        s = max(s, 0.0)
                b[i] = s
            off = bias + n_out
            for i in range(n_out):
                a[i] = b[i]
        for i in range(dims[n_layers]):
            if squash:
                out[r, i] = low[i] + 0.5 * (math.tanh(a[i]) + 1.0) * (high[i] - low[i])
            else:
                out[r, i] = min(max(a[i], low[i]), high[i])


class MLPActor:
    """``actions = actor(obs)``: the deterministic actions of an MLP policy, float64.

    :param layers: ``[(weight (n_out, n_in), bias (n_out,)), ...]`` from input to output.
    :param activation: ``"tanh"`` or ``"relu"`` between the layers.
    :param squash: tanh on the output, rescaled from [-1, 1] to ``[low, high]`` (SAC);
        otherwise the output is clipped to ``[low, high]`` (PPO).
    """

    def __init__(self, layers, activation: str, squash: bool, low, high):
        codes = {"tanh": TANH, "relu": RELU, "identity": IDENTITY}
        if activation not in codes:
            raise ValueError(f"activation must be one of {sorted(codes)}, got {activation!r}")
        dims = [int(np.shape(layers[0][0])[1])]
        parts = []
        for w, bias in layers:
            w = np.asarray(w, dtype=np.float64)
            bias = np.asarray(bias, dtype=np.float64)
            if w.ndim != 2 or w.shape[1] != dims[-1] or bias.shape != (w.shape[0],):
                raise ValueError(f"layer shapes {w.shape}/{bias.shape} do not follow {dims}")
            dims.append(w.shape[0])
            parts += [w.ravel(), bias]
        self.dims = np.asarray(dims, dtype=np.int64)
        self.params = np.ascontiguousarray(np.concatenate(parts))
        self.activation = codes[activation]
        self.squash = bool(squash)
        self.low = np.broadcast_to(np.asarray(low, dtype=np.float64), (dims[-1],)).copy()
        self.high = np.broadcast_to(np.asarray(high, dtype=np.float64), (dims[-1],)).copy()

    @property
    def obs_dim(self) -> int:
        return int(self.dims[0])

    @property
    def act_dim(self) -> int:
        return int(self.dims[-1])

    def __call__(self, obs) -> np.ndarray:
        """float64 actions of shape ``(n, act_dim)`` for ``obs`` of shape ``(n, obs_dim)``
        or ``(act_dim,)`` for one observation ``(obs_dim,)``; any memory layout or dtype."""
        x = np.asarray(obs, dtype=np.float64)
        single = x.ndim == 1
        x = np.ascontiguousarray(x.reshape(1, -1) if single else x)
        if x.ndim != 2 or x.shape[1] != self.obs_dim:
            raise ValueError(f"observation of shape {np.shape(obs)}: expected "
                             f"({self.obs_dim},) or (n, {self.obs_dim})")  # fmt: skip
        out = np.empty((x.shape[0], self.act_dim))
        _forward(x, self.params, self.dims, self.activation, self.squash, self.low, self.high,
                 out)  # fmt: skip
        return out[0] if single else out


def _linear_stack(modules) -> tuple[list, str] | None:
    """``([(W, b), ...], activation)`` of a Sequential of Linear layers with one kind of
    activation between them; None for anything else."""
    import torch

    layers, acts = [], set()
    for m in modules:
        if isinstance(m, torch.nn.Linear):
            if m.bias is None:
                return None
            layers.append((m.weight.detach().double().numpy(), m.bias.detach().double().numpy()))
        elif isinstance(m, torch.nn.Tanh):
            acts.add("tanh")
        elif isinstance(m, torch.nn.ReLU):
            acts.add("relu")
        elif not isinstance(m, torch.nn.Flatten):
            return None
    if len(acts) > 1:
        return None
    return layers, (acts.pop() if acts else "identity")


def mlp_actor(model) -> MLPActor | None:
    """The :class:`MLPActor` of an SB3 PPO or SAC ``model`` with an ``MlpPolicy`` on a Box
    action space; None when the policy is of another form (image features, gSDE,
    a custom network)."""
    from gymnasium import spaces
    from stable_baselines3.common.torch_layers import FlattenExtractor

    policy = model.policy
    space = model.action_space
    if not isinstance(space, spaces.Box) or len(space.shape) != 1:
        return None
    if getattr(policy, "use_sde", False):
        return None
    if hasattr(policy, "actor") and hasattr(policy.actor, "mu"):  # SAC
        actor = policy.actor
        if not isinstance(actor.features_extractor, FlattenExtractor):
            return None
        stack = _linear_stack([*actor.latent_pi, actor.mu])
        squash = True
    elif hasattr(policy, "mlp_extractor") and hasattr(policy, "action_net"):  # PPO / A2C
        if getattr(policy, "squash_output", False) or not isinstance(
            policy.pi_features_extractor, FlattenExtractor
        ):
            return None
        stack = _linear_stack([*policy.mlp_extractor.policy_net, policy.action_net])
        squash = False
    else:
        return None
    if stack is None:
        return None
    layers, act = stack
    if len(layers) < 2 and act != "identity":
        return None
    return MLPActor(layers, act, squash, space.low, space.high)
