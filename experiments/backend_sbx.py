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

:func:`caps_sac` is SBX's ``SAC`` with CAPS (Mysore et al., "Regularizing action policies
for smooth control with reinforcement learning", ICRA 2021) added to the actor's loss: the
smoothness terms of :func:`caps_penalty` on the deterministic action ``a(s) = tanh(mean)``,
the one ``predict(deterministic=True)`` and the shipped SB3 file act with. The networks are
SBX's own, so :func:`to_sb3` converts the model as it does a plain one.

Install: ``pip install 'fourws-gym[sbx]'`` (``sbx-rl`` and its ``jax``, CPU); it leaves
numpy, torch, gymnasium and stable-baselines3 at their versions.
"""

from __future__ import annotations

import functools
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


def caps_penalty(act, obs, next_obs, noise, spatial: float, temporal: float):
    """The CAPS smoothness terms of a batch: ``spatial * mean_b ||a(s_b) - a(s_b + n_b)||^2
    + temporal * mean_b ||a(s_b) - a(s'_b)||^2`` (squared Euclidean norm over the action's
    entries, mean over the batch's rows ``b``). ``act`` maps a batch of observations
    ``(B, n_obs)`` to actions ``(B, n_act)``; ``noise`` is the perturbation ``n`` (``(B,
    n_obs)``, drawn by the caller); ``next_obs`` the successors ``s'`` of the transitions. A
    zero weight drops its term (its actions are not computed)."""
    import jax.numpy as jnp

    a = act(obs)
    penalty = jnp.zeros((), dtype=a.dtype)
    if spatial:
        penalty = penalty + spatial * jnp.mean(jnp.sum((a - act(obs + noise)) ** 2, axis=-1))
    if temporal:
        penalty = penalty + temporal * jnp.mean(jnp.sum((a - act(next_obs)) ** 2, axis=-1))
    return penalty


@functools.cache
def caps_sac(spatial: float, temporal: float, sigma: float):
    """SBX's ``SAC`` whose actor loss adds :func:`caps_penalty` with the weights ``spatial``
    (lambda_S) and ``temporal`` (lambda_T), the spatial perturbation ``N(0, sigma^2)`` drawn
    per observation entry (in the units of the observation the actor sees). The settings are
    constants of the class (``_train`` is jitted with the class static), one class per
    setting."""
    import flax
    import jax
    import jax.numpy as jnp
    from sbx.sac.sac import SAC

    if not (spatial >= 0 and temporal >= 0 and sigma > 0):
        raise ValueError(f"CAPS needs spatial >= 0, temporal >= 0 and sigma > 0, got "
                         f"{spatial}, {temporal}, {sigma}")  # fmt: skip

    class CapsSAC(SAC):
        caps = {"caps_spatial": spatial, "caps_temporal": temporal, "caps_sigma": sigma}

        @classmethod
        def update_actor_and_temperature(cls, actor_state, qf_state, ent_coef_state,
                                         observations, next_observations, target_entropy,
                                         key):  # fmt: skip
            """SBX's actor step (the loss of ``SAC.update_actor``) plus the CAPS terms,
            then SBX's temperature step."""
            key, dropout_key, noise_key, caps_key = jax.random.split(key, 4)
            noise = sigma * jax.random.normal(caps_key, observations.shape, observations.dtype)

            def actor_loss(params: flax.core.FrozenDict):
                dist = actor_state.apply_fn(params, observations)
                actor_actions = dist.sample(seed=noise_key)
                log_prob = dist.log_prob(actor_actions).reshape(-1, 1)
                qf_pi = qf_state.apply_fn(qf_state.params, observations, actor_actions,
                                          rngs={"dropout": dropout_key})  # fmt: skip
                ent_coef_value = ent_coef_state.apply_fn({"params": ent_coef_state.params})
                loss = (ent_coef_value * log_prob - jnp.min(qf_pi, axis=0)).mean()
                smooth = caps_penalty(lambda o: actor_state.apply_fn(params, o).mode(),
                                      observations, next_observations, noise, spatial,
                                      temporal)  # fmt: skip
                return loss + smooth, -log_prob.mean()

            (loss_value, entropy), grads = jax.value_and_grad(actor_loss, has_aux=True)(
                actor_state.params
            )
            actor_state = actor_state.apply_gradients(grads=grads)
            ent_coef_state, ent_coef_loss_value = cls.update_temperature(
                target_entropy, ent_coef_state, entropy
            )
            return actor_state, qf_state, ent_coef_state, loss_value, ent_coef_loss_value, key

        @classmethod
        @functools.partial(jax.jit, static_argnames=["cls", "gradient_steps", "policy_delay",
                                                     "policy_delay_offset"])  # fmt: skip
        def _train(cls, tau, target_entropy, gradient_steps: int, data, policy_delay: int,
                   policy_delay_offset: int, qf_state, actor_state, ent_coef_state,
                   key):  # fmt: skip
            """SBX's ``SAC._train`` (its ``gradient_steps`` updates on slices of ``data``),
            the actor step given the batch's next observations too."""
            batch_size = data.observations.shape[0] // gradient_steps
            zero = jnp.array(0.0)
            carry = {"actor_state": actor_state, "qf_state": qf_state,
                     "ent_coef_state": ent_coef_state, "key": key,
                     "info": {"actor_loss": zero, "qf_loss": zero, "ent_coef_loss": zero,
                              "ent_coef_value": zero}}  # fmt: skip

            def one_update(i: int, carry: dict[str, Any]) -> dict[str, Any]:
                actor_state, qf_state = carry["actor_state"], carry["qf_state"]
                ent_coef_state, key, info = carry["ent_coef_state"], carry["key"], carry["info"]

                def batch(x):
                    return jax.lax.dynamic_slice_in_dim(x, i * batch_size, batch_size)

                obs, next_obs = batch(data.observations), batch(data.next_observations)
                qf_state, (qf_loss_value, ent_coef_value), key = cls.update_critic(
                    actor_state, qf_state, ent_coef_state, obs, batch(data.actions), next_obs,
                    batch(data.rewards), batch(data.dones), batch(data.discounts), key,
                )  # fmt: skip
                qf_state = cls.soft_update(tau, qf_state)
                (actor_state, qf_state, ent_coef_state, actor_loss_value, ent_coef_loss_value,
                 key) = jax.lax.cond(
                    (policy_delay_offset + i) % policy_delay == 0,
                    cls.update_actor_and_temperature,
                    lambda *_: (actor_state, qf_state, ent_coef_state, info["actor_loss"],
                                info["ent_coef_loss"], key),
                    actor_state, qf_state, ent_coef_state, obs, next_obs, target_entropy, key,
                )  # fmt: skip
                info = {"actor_loss": actor_loss_value, "qf_loss": qf_loss_value,
                        "ent_coef_loss": ent_coef_loss_value, "ent_coef_value": ent_coef_value}
                return {"actor_state": actor_state, "qf_state": qf_state,
                        "ent_coef_state": ent_coef_state, "key": key, "info": info}  # fmt: skip

            out = jax.lax.fori_loop(0, gradient_steps, one_update, carry)
            info = out["info"]
            return (out["qf_state"], out["actor_state"], out["ent_coef_state"], out["key"],
                    (info["actor_loss"], info["qf_loss"], info["ent_coef_loss"],
                     info["ent_coef_value"]))  # fmt: skip

    CapsSAC.__qualname__ = CapsSAC.__name__ = "CapsSAC"
    return CapsSAC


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
