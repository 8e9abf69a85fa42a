"""SBX (``sbx-rl``, the JAX version of SB3) as an optional SAC backend of ``fourws train
--algo sac --backend sbx``, and the conversion of its models into SB3's.

SBX's SAC keeps SB3's algorithm, replay buffer, VecEnv and VecNormalize plumbing and SB3's
networks (an MLP actor with a mean and a log-std head, clamped to [-20, 2], tanh-squashed;
``n_critics`` MLP critics of [observation, action]), but compiles an update round (all of
its ``gradient_steps`` on one batch of ``batch_size x gradient_steps`` transitions) into one
XLA call. On the 64x64 nets of ``experiments/hyperparams/sac.yml`` the update round costs
~5x less than SB3's (``benchmarks/bench_train.py --sac``).

:func:`to_sb3` copies an SBX model's weights into an SB3 ``SAC`` of the same architecture
(actor, critics, target critics, entropy coefficient; fresh optimizer states): a run's
``final_model.zip`` and every shipped agent are SB3 files, which ``agents.load_policy`` and
``fourws compare`` read without JAX; the SBX file itself is kept as ``final_model_sbx.zip``.

Install: ``pip install 'fourws-gym[sbx]'`` (``sbx-rl`` and its ``jax``, CPU); it leaves
numpy, torch, gymnasium and stable-baselines3 at their versions.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

#: One XLA thread, as the SB3 runs use one torch thread (set before JAX is imported).
XLA_ONE_THREAD = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"


def sbx_sac():
    """SBX's ``SAC`` class; ImportError naming the extra to install when SBX is missing."""
    os.environ.setdefault("XLA_FLAGS", XLA_ONE_THREAD)
    try:
        from sbx import SAC
    except ImportError as e:
        raise ImportError(
            "--backend sbx needs the optional extra sbx: pip install 'fourws-gym[sbx]' "
            f"(the packages sbx-rl and jax) ({e})"
        ) from None
    return SAC


def versions() -> dict[str, str]:
    """Versions of SBX and JAX (for a run's record)."""
    import jax
    import sbx

    return {"sbx": sbx.__version__, "jax": jax.__version__}


def _dense_layers(tree: dict[str, Any]) -> list[dict[str, Any]]:
    """The ``Dense_<i>`` entries of a flax parameter dict, in order of ``i``."""
    names = sorted((k for k in tree if k.startswith("Dense_")), key=lambda k: int(k[6:]))
    return [tree[k] for k in names]


def _copy_linear(layer, dense: dict[str, Any], index: int | None = None) -> None:
    """Copy a flax Dense (kernel ``(in, out)``, or ``(n, in, out)`` picked by ``index``)
    into a torch Linear (weight ``(out, in)``)."""
    import torch

    kernel, bias = np.asarray(dense["kernel"]), np.asarray(dense["bias"])
    if index is not None:
        kernel, bias = kernel[index], bias[index]
    if layer.weight.shape != kernel.T.shape:
        raise ValueError(f"layer shapes differ: SB3 {tuple(layer.weight.shape)}, "
                         f"SBX {kernel.T.shape}")  # fmt: skip
    with torch.no_grad():
        layer.weight.copy_(torch.as_tensor(kernel.T.copy()))
        layer.bias.copy_(torch.as_tensor(bias.copy()))


def _linears(module) -> list:
    import torch

    return [m for m in module.modules() if isinstance(m, torch.nn.Linear)]


def _copy_critics(critic, params: dict[str, Any]) -> None:
    (vmapped,) = params["params"].values()  # VmapContinuousCritic_0: axis 0 = the critic
    dense = _dense_layers(vmapped)
    for j, q_net in enumerate(critic.q_networks):
        layers = _linears(q_net)
        if len(layers) != len(dense):
            raise ValueError(f"critic depth differs: SB3 {len(layers)}, SBX {len(dense)}")
        for layer, d in zip(layers, dense, strict=True):
            _copy_linear(layer, d, j)


def _log_ent_coef(params: Any) -> float | None:
    if isinstance(params, dict):
        for k, v in params.items():
            found = float(np.asarray(v)) if k == "log_ent_coef" else _log_ent_coef(v)
            if found is not None:
                return found
    return None


def to_sb3(model, env=None):
    """An SB3 ``SAC`` with the weights of the SBX ``SAC`` ``model`` (its env unless ``env``):
    the same deterministic actions (``tanh`` of the mean head) to float32 rounding."""
    import torch
    from stable_baselines3 import SAC

    pk = dict(model.policy_kwargs or {})
    net = pk.get("net_arch", [256, 256])
    sb3 = SAC(
        "MlpPolicy",
        env if env is not None else model.get_env(),
        learning_rate=model.learning_rate,
        buffer_size=1,  # not saved with the model; a resumed run sets its own
        learning_starts=model.learning_starts,
        batch_size=model.batch_size,
        tau=model.tau,
        gamma=model.gamma,
        train_freq=model.train_freq,
        gradient_steps=model.gradient_steps,
        ent_coef="auto" if model.ent_coef_init == "auto" else model.ent_coef_init,
        policy_kwargs={"net_arch": net, "n_critics": pk.get("n_critics", 2)},
        seed=model.seed,
        device="cpu",
    )
    actor = model.policy.actor_state.params["params"]
    dense = _dense_layers(actor)
    hidden = _linears(sb3.actor.latent_pi)
    if len(dense) != len(hidden) + 2:
        raise ValueError(f"actor depth differs: SB3 {len(hidden)} + 2, SBX {len(dense)}")
    for layer, d in zip([*hidden, sb3.actor.mu, sb3.actor.log_std], dense, strict=True):
        _copy_linear(layer, d)
    _copy_critics(sb3.critic, model.policy.qf_state.params)
    _copy_critics(sb3.critic_target, model.policy.qf_state.target_params)
    log_ent = _log_ent_coef(getattr(model.ent_coef_state, "params", None))
    if log_ent is not None and sb3.log_ent_coef is not None:
        with torch.no_grad():
            sb3.log_ent_coef.fill_(log_ent)
    sb3.num_timesteps = model.num_timesteps
    sb3._n_updates = model._n_updates
    return sb3
