"""The RLlib backend of ``fourws train`` (``fourws train --backend rllib --algo ppo|sac``).

Needs the optional extra: ``pip install -e ".[rllib]"`` (Ray RLlib 2.60, which pins
gymnasium 1.2.2). Without it the command ends with one line naming the extra.

::

    fourws train --backend rllib --algo ppo --seed 0 --num-env-runners 2 --out runs/rl_ppo_s0
    fourws train --backend rllib --algo ppo --address HEAD_IP:6379   # an existing cluster

**The environment.** Each env runner steps one native vector env
(:class:`fourws_gym.envs.vector.FourWSVectorEnv`: its cars in one call of the batched
kernel), made by the creator registered with ``ray.tune.registry.register_env``; RLlib's
``SingleAgentEnvRunner`` passes it ``num_envs`` in ``gym_env_vectorize_mode=
"vector_entry_point"``. The cars of all runners together are the SB3 run's ``n_envs``
cars with the same seeds: car ``j`` of runner ``w`` (1-based) is seeded ``seed * 1000 +
(w - 1) * num_envs_per_env_runner + j`` at its first reset. Per-step ``info`` is dropped
on the runners (RLlib stores it in every episode; training does not read it).

**Hyperparameters** come from the same RL-Zoo YAML as the SB3 path
(``experiments/hyperparams/{ppo,sac}.yml``, ``--hyperparams``, ``--env-kwargs``), mapped
onto RLlib's new API stack by :func:`rllib_settings` (the table is :data:`PPO_KEYS` and
:data:`SAC_KEYS`). A key without an RLlib counterpart is a usage error naming it.

**Outputs** (``--out``): ``run.json`` (the SB3 path's provenance fields plus
``backend: "rllib"`` and an ``rllib`` section), ``final_checkpoint/``
(``Algorithm.save_to_path``; ``RLModule.from_checkpoint(final_checkpoint /
"learner_group/learner/rl_module/default_policy")`` rebuilds the module),
``checkpoints/<algo>_<steps>_steps/``, ``evaluations.npz`` (``timesteps``, ``results``,
``ep_lengths`` as SB3's EvalCallback writes them, on the same validation scenarios) and
``final_policy.pt2`` / ``best_policy.pt2``: the deterministic actor as a
``torch.export`` program (:func:`export_actor`), which ``agents.load_policy(run_dir)``
loads with torch alone.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from experiments import atomic
from experiments.checks import usage_error

RLLIB_INSTALL = "pip install -e '.[rllib]'"
#: The Ray version the extra pins (``pyproject.toml``).
RAY_VERSION = "2.60.0"
ENV_NAME = "fourws-native-vector"
#: Files of a run folder that ``agents.load_policy`` reads.
POLICY_FILE = "final_policy.pt2"
BEST_POLICY_FILE = "best_policy.pt2"
#: What an RLlib run writes into ``--out`` (glob patterns; see ``experiments.train.run_folder``).
RUN_OUTPUTS = ("run.json", "final_checkpoint", "*.partial", POLICY_FILE, BEST_POLICY_FILE,
               "*.tmp.pt2", "evaluations.npz", ".evaluations.partial.npz", "checkpoints",
               atomic.TEMP_GLOB)  # fmt: skip


def _save_whole(algo, folder: Path) -> None:
    """``algo.save_to_path(folder)`` into ``<folder>.partial``, renamed to ``folder`` once
    complete: a kill leaves no half-written checkpoint under the final name."""
    import shutil

    tmp = folder.with_name(folder.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.parent.mkdir(parents=True, exist_ok=True)
    algo.save_to_path(str(tmp.resolve()))
    if folder.exists():
        shutil.rmtree(folder)
    os.replace(tmp, folder)
#: ``run.json`` ``backend`` of this path.
BACKEND = "rllib"
#: SB3 VecNormalize's defaults, which the runners' reward normalisation copies.
REWARD_CLIP = 10.0
REWARD_EPSILON = 1e-8

#: RL-Zoo PPO key -> RLlib PPOConfig setting (``training`` unless noted).
PPO_KEYS = {
    "n_steps": "env_runners.rollout_fragment_length (and train_batch_size_per_learner = "
    "n_steps x n_envs)",
    "batch_size": "minibatch_size",
    "n_epochs": "num_epochs",
    "gamma": "gamma",
    "gae_lambda": "lambda_",
    "clip_range": "clip_param",
    "ent_coef": "entropy_coeff",
    "vf_coef": "vf_loss_coeff",
    "max_grad_norm": "grad_clip (grad_clip_by='global_norm')",
    "learning_rate": "lr (lin_<x>: the schedule [[0, x], [n_timesteps, 0]])",
    "policy_kwargs": "rl_module model_config: net_arch -> fcnet_hiddens, activation_fn -> "
    "fcnet_activation, log_std_init -> the initial free log-std",
}
#: RL-Zoo SAC key -> RLlib SACConfig setting.
SAC_KEYS = {
    "learning_rate": "actor_lr, critic_lr and alpha_lr",
    "buffer_size": "replay_buffer_config.capacity (EpisodeReplayBuffer: uniform, as SB3)",
    "learning_starts": "num_steps_sampled_before_learning_starts",
    "batch_size": "train_batch_size_per_learner",
    "tau": "tau",
    "gamma": "gamma",
    "train_freq": "env_runners.rollout_fragment_length (vector steps per training step)",
    "gradient_steps": "training_intensity (that many updates per training step)",
    "ent_coef": "initial_alpha ('auto' -> 1.0, 'auto_<x>' -> x; RLlib always learns alpha)",
    "policy_kwargs": "rl_module model_config: net_arch -> fcnet_hiddens, activation_fn -> "
    "fcnet_activation",
}
#: Keys of the run itself (``experiments.train.RUN_KEYS``) that this path reads.
RUN_KEYS = ("n_timesteps", "policy", "n_envs", "normalize", "env_kwargs", "vec_env")
#: The SB3 defaults that RLlib's defaults differ from, made explicit.
_PPO_DEFAULTS = {"n_steps": 2048, "batch_size": 64, "n_epochs": 10, "gamma": 0.99,
                 "gae_lambda": 0.95, "clip_range": 0.2, "ent_coef": 0.0, "vf_coef": 0.5,
                 "max_grad_norm": 0.5, "learning_rate": 3e-4}  # fmt: skip
_SAC_DEFAULTS = {"learning_rate": 3e-4, "buffer_size": 1_000_000, "learning_starts": 100,
                 "batch_size": 256, "tau": 0.005, "gamma": 0.99, "train_freq": 1,
                 "gradient_steps": 1, "ent_coef": "auto"}  # fmt: skip
#: RLlib's vf_clip_param that never binds (SB3's clip_range_vf=None).
VF_CLIP_OFF = 1e30
_ACTIVATIONS = {"Tanh": "tanh", "ReLU": "relu", "ELU": "elu", "SiLU": "silu"}


def require_ray() -> None:
    """Usage error naming the extra unless Ray RLlib is importable."""
    try:
        import ray  # noqa: F401
        import ray.rllib  # noqa: F401
    except ImportError as e:
        usage_error(
            f"--backend rllib needs Ray RLlib, which is not installed here ({e}); install the "
            f'optional extra: {RLLIB_INSTALL} (ray[rllib]=={RAY_VERSION})'
        )


# --- the hyperparameter mapping (pure Python) ----------------------------------------------
def _lr(value: Any, n_timesteps: int):
    """A learning rate of the Zoo's YAML as RLlib takes it: a float, or ``lin_<x>`` as the
    piecewise-linear schedule ``[[0, x], [n_timesteps, 0.0]]``."""
    if isinstance(value, str) and value.startswith("lin_"):
        return [[0, float(value[4:])], [int(n_timesteps), 0.0]]
    return float(value)


def _net(policy_kwargs: dict[str, Any], algo: str) -> dict[str, Any]:
    """RLlib ``DefaultModelConfig`` fields of SB3's ``policy_kwargs``."""
    pk = dict(policy_kwargs or {})
    arch = pk.pop("net_arch", [64, 64] if algo == "ppo" else [256, 256])
    if isinstance(arch, dict):
        nets = {k: list(v) for k, v in arch.items()}
        if len({tuple(v) for v in nets.values()}) != 1:
            raise ValueError(
                f"hyperparameter policy_kwargs.net_arch={arch!r}: RLlib's default module "
                "uses one fcnet_hiddens for the actor and the critic; give them the same layers"
            )
        arch = next(iter(nets.values()))
    if not (isinstance(arch, list) and arch and all(isinstance(n, int) and n > 0 for n in arch)):
        raise ValueError(f"hyperparameter policy_kwargs.net_arch={arch!r}: a list of layer "
                         "widths (positive integers) is expected")  # fmt: skip
    act = pk.pop("activation_fn", None)
    if act is None:
        activation = "tanh" if algo == "ppo" else "relu"  # SB3's defaults
    else:
        name = getattr(act, "__name__", str(act))
        if name not in _ACTIVATIONS:
            raise ValueError(f"hyperparameter policy_kwargs.activation_fn={name}: RLlib maps "
                             f"only {', '.join(_ACTIVATIONS)}")  # fmt: skip
        activation = _ACTIVATIONS[name]
    log_std_init = float(pk.pop("log_std_init", 0.0)) if algo == "ppo" else None
    if pk:
        raise ValueError(f"hyperparameter policy_kwargs: no RLlib mapping for "
                         f"{', '.join(sorted(pk))}")  # fmt: skip
    model = {"fcnet_hiddens": list(arch), "fcnet_activation": activation,
             "head_fcnet_hiddens": []}  # fmt: skip
    if algo == "ppo":
        # SB3's PPO: separate actor and critic networks, a state-independent log-std
        model.update(vf_share_layers=False, free_log_std=True)
    return {"model_config": model, "log_std_init": log_std_init}


def split_cars(n_envs: int, num_env_runners: int, num_envs_per_env_runner: int | None):
    """(runners, cars per runner): ``n_envs`` cars over the runners unless the cars per
    runner are given; ``num_env_runners = 0`` samples in the driver."""
    if num_envs_per_env_runner is None:
        num_envs_per_env_runner = max(1, math.ceil(n_envs / max(num_env_runners, 1)))
    return num_env_runners, num_envs_per_env_runner


def rllib_settings(
    algo: str,
    hp: dict[str, Any],
    policy_kwargs: dict[str, Any] | None,
    n_timesteps: int,
    num_env_runners: int,
    num_envs_per_env_runner: int,
    normalize: dict[str, Any] | None,
) -> dict[str, Any]:
    """The RLlib settings of the Zoo hyperparameters ``hp`` (the algorithm's keys, values
    as in the YAML; ``policy_kwargs`` already evaluated; ``normalize`` the VecNormalize
    arguments or None). Returns ``{"env_runners": ..., "training": ..., "model_config":
    ..., "log_std_init": ..., "reward_normalization": ...}``, each a dict of plain values
    (what ``run.json`` records as ``algo_kwargs``). ValueError names a key without an
    RLlib counterpart."""
    table = {"ppo": PPO_KEYS, "sac": SAC_KEYS}[algo]
    unmapped = sorted(set(hp) - set(table) - {"policy_kwargs"})
    if unmapped:
        raise ValueError(
            f"hyperparameter {unmapped[0]}: no RLlib mapping for {algo} (mapped: "
            f"{', '.join(table)}; and {', '.join(RUN_KEYS)})"
        )
    v = {**(_PPO_DEFAULTS if algo == "ppo" else _SAC_DEFAULTS), **hp}
    cars = max(num_env_runners, 1) * num_envs_per_env_runner
    runners = {"num_env_runners": num_env_runners,
               "num_envs_per_env_runner": num_envs_per_env_runner}  # fmt: skip
    norm = dict(normalize or {})
    if norm.get("norm_obs", True) and normalize:
        raise ValueError("hyperparameter normalize: RLlib's path normalises rewards only "
                         "(norm_obs=False); no observation normalisation is mapped")  # fmt: skip
    reward_norm = None
    if norm.get("norm_reward", False):
        reward_norm = {"gamma": float(norm.get("gamma", v["gamma"])),
                       "clip": float(norm.get("clip_reward", REWARD_CLIP)),
                       "epsilon": float(norm.get("epsilon", REWARD_EPSILON))}  # fmt: skip
    net = _net(policy_kwargs or {}, algo)
    if algo == "ppo":
        n_steps = int(v["n_steps"])
        runners["rollout_fragment_length"] = n_steps
        training = {
            "train_batch_size_per_learner": n_steps * cars,
            "minibatch_size": int(v["batch_size"]),
            "num_epochs": int(v["n_epochs"]),
            "gamma": float(v["gamma"]),
            "lambda_": float(v["gae_lambda"]),
            "clip_param": float(v["clip_range"]),
            "entropy_coeff": float(v["ent_coef"]),
            "vf_loss_coeff": float(v["vf_coef"]),
            "grad_clip": float(v["max_grad_norm"]),
            "grad_clip_by": "global_norm",
            "lr": _lr(v["learning_rate"], n_timesteps),
            # SB3's PPO has no KL penalty and does not clip the value loss (RLlib clips
            # the squared error at vf_clip_param: 1e30 never binds, and JSON has no inf)
            "use_kl_loss": False,
            "vf_clip_param": VF_CLIP_OFF,
        }
    else:
        tf = v["train_freq"]
        if isinstance(tf, list | tuple):
            if tf[1] != "step":
                raise ValueError(f"hyperparameter train_freq={tf!r}: RLlib's path maps only "
                                 "[n, 'step']")  # fmt: skip
            tf = tf[0]
        rfl, steps, batch = int(tf), int(v["gradient_steps"]), int(v["batch_size"])
        if steps < 1:
            raise ValueError(f"hyperparameter gradient_steps={steps}: RLlib's path needs a "
                             "count >= 1")  # fmt: skip
        ent = v["ent_coef"]
        if not (isinstance(ent, str) and ent.startswith("auto")):
            raise ValueError(f"hyperparameter ent_coef={ent!r}: RLlib's SAC always learns "
                             "the entropy coefficient; use 'auto' or 'auto_<initial>'")  # fmt: skip
        runners["rollout_fragment_length"] = rfl
        lr = _lr(v["learning_rate"], n_timesteps)
        # RLlib 2.60 (dqn.calculate_rr_weights) runs round(training_intensity / native)
        # updates per training step, native = batch / (rfl x cars per runner x (runners+1)).
        native = batch / (rfl * num_envs_per_env_runner * (num_env_runners + 1))
        training = {
            "actor_lr": lr,
            "critic_lr": lr,
            "alpha_lr": lr,
            "replay_buffer_config": {"type": "EpisodeReplayBuffer",
                                     "capacity": int(v["buffer_size"])},  # fmt: skip
            "num_steps_sampled_before_learning_starts": int(v["learning_starts"]),
            "train_batch_size_per_learner": batch,
            "tau": float(v["tau"]),
            "gamma": float(v["gamma"]),
            "training_intensity": steps * native,
            "initial_alpha": float(ent[5:]) if ent.startswith("auto_") else 1.0,
            "target_entropy": "auto",
            "n_step": 1,
            "twin_q": True,
            "target_network_update_freq": 0,
        }
    return {"env_runners": runners, "training": training, "model_config": net["model_config"],
            "log_std_init": net["log_std_init"], "reward_normalization": reward_norm,
            "cars": cars}  # fmt: skip


# --- the env on the runners -------------------------------------------------------------------
def car_seeds(base: int, worker_index: int, num_envs: int) -> list[int]:
    """First-reset seeds of the cars of env runner ``worker_index`` (1-based; 0: the
    driver's runner): all runners together seed ``base + 0 ... base + cars - 1``."""
    first = base + max(worker_index - 1, 0) * num_envs
    return [first + j for j in range(num_envs)]


def make_runner_env(config: dict[str, Any]):
    """The env creator registered with RLlib: a native vector env of ``config["num_envs"]``
    cars (:class:`fourws_gym.envs.vector.FourWSVectorEnv`, next-step autoreset as RLlib
    expects), seeded by :func:`car_seeds`, with the rewards normalised as SB3's VecNormalize
    does when ``config["reward_normalization"]`` is set, and ``info`` left empty.

    ``config``: ``env_id``, ``env_kwargs``, ``car_seed`` (the seed of car 0 of runner 1),
    ``rllib_seed`` (RLlib's ``config.seed``: a runner resets with ``rllib_seed +
    worker_index``, from which the runner's cars are told apart), ``reward_normalization``.
    """
    import gymnasium as gym
    from gymnasium.vector import VectorWrapper

    import fourws_gym  # noqa: F401  (registers the ids in this process)

    class RunnerCars(VectorWrapper):
        """Seeds the cars by runner and leaves ``info`` empty (see :func:`make_runner_env`)."""

        def reset(self, *, seed=None, options=None):
            if seed is not None:
                worker = int(seed) - int(config.get("rllib_seed", 0))
                seed = car_seeds(int(config.get("car_seed", 0)), worker, self.num_envs)
            obs, _ = self.env.reset(seed=seed, options=options)
            return obs, {}

        def step(self, actions):
            obs, rew, term, trunc, _ = self.env.step(actions)
            return obs, rew, term, trunc, {}

    n = int(config.get("num_envs", 1))
    env = gym.make_vec(
        config["env_id"],
        num_envs=n,
        vectorization_mode="vector_entry_point",
        **dict(config.get("env_kwargs") or {}),
    )
    env = RunnerCars(env)
    rn = config.get("reward_normalization")
    if rn:
        from gymnasium.wrappers.vector import ClipReward, NormalizeReward

        env = ClipReward(NormalizeReward(env, gamma=rn["gamma"], epsilon=rn["epsilon"]),
                         -rn["clip"], rn["clip"])  # fmt: skip
    return env


# --- the deterministic actor ------------------------------------------------------------------
def actor_network(module, algo: str):
    """The deterministic actor of an RLlib default module as a plain ``torch.nn.Module``:
    observation -> the action the env gets. The layers are the module's own (its actor
    encoder and policy head), followed by the action's location (the first half of the
    distribution's inputs), ``tanh`` for SAC's squashed Gaussian, and RLlib's unsquashing
    to the action space's bounds with clipping (``normalize_actions=True``, its default).

    RLlib 2.60's ``TorchSquashedGaussian.to_deterministic()`` returns the location before
    the tanh (its env runner then clips it); this actor squashes it, the mode of the
    distribution SAC trained (as SB3's SAC does)."""
    import torch

    if algo == "ppo":
        enc = getattr(module.encoder, "actor_encoder", None) or module.encoder.encoder
        enc_net, pi_net = enc.net, module.pi.net
    else:
        enc_net, pi_net = module.pi_encoder.net, module.pi.net
    space = module.action_space
    low = torch.as_tensor(np.asarray(space.low, dtype=np.float32))
    high = torch.as_tensor(np.asarray(space.high, dtype=np.float32))

    class Actor(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.encoder, self.head = enc_net, pi_net
            self.register_buffer("low", low)
            self.register_buffer("high", high)
            self.squash = algo == "sac"

        def forward(self, obs):
            loc = self.head(self.encoder(obs))[..., : self.low.shape[0]]
            if self.squash:
                loc = torch.tanh(loc)
            a = self.low + (loc + 1.0) * (self.high - self.low) / 2.0
            return torch.clamp(a, self.low, self.high)

    return Actor().eval()


def export_actor(module, algo: str, path: Path, obs_dim: int) -> Path:
    """Save :func:`actor_network` as a ``torch.export`` program (any batch size) at
    ``path``; loading it needs torch only (``torch.export.load(path).module()``)."""
    import copy

    import torch
    from torch.export import Dim

    actor = actor_network(copy.deepcopy(module).cpu(), algo)
    example = torch.zeros(4, obs_dim, dtype=torch.float32)
    with torch.no_grad():
        prog = torch.export.export(actor, (example,), dynamic_shapes={"obs": {0: Dim("batch")}})
    tmp = path.with_name(path.stem + ".tmp.pt2")
    torch.export.save(prog, tmp)
    os.replace(tmp, path)
    return path


# --- the run ----------------------------------------------------------------------------------
def add_arguments(p: argparse.ArgumentParser) -> None:
    """The RLlib options of ``fourws train`` (used with ``--backend rllib``)."""
    from experiments.checks import nonnegative_int, positive_int

    g = p.add_argument_group("RLlib backend (--backend rllib; needs " + RLLIB_INSTALL + ")")
    g.add_argument("--num-env-runners", type=nonnegative_int, default=None,
                   help="RLlib env runners (processes sampling in parallel; 0 samples in the "
                   "driver); default 2")  # fmt: skip
    g.add_argument("--num-envs-per-env-runner", type=positive_int, default=None,
                   help="cars of each runner's native vector env; default n_envs / runners")
    g.add_argument("--address", default=None,
                   help="Ray cluster to join (HEAD_IP:6379 as `ray start --head` prints it, or "
                   "auto); default $RAY_ADDRESS, else a new local Ray on this machine")  # fmt: skip


RLLIB_ONLY = ("num_env_runners", "num_envs_per_env_runner", "address")
DEFAULT_ENV_RUNNERS = 2


def check_backend_args(args: argparse.Namespace) -> None:
    """Usage error for an RLlib option given to the SB3 backend, or an SB3-only option
    given to RLlib's."""
    if args.backend != BACKEND:
        for k in RLLIB_ONLY:
            if getattr(args, k, None) is not None:
                usage_error(f"--{k.replace('_', '-')} needs --backend rllib")
        return
    for flag, given in (("--record-nominal", args.record_nominal), ("--from-run", args.from_run),
                        ("--ship", args.ship), ("--checkpoint", args.checkpoint)):  # fmt: skip
        if given:
            usage_error(f"{flag} is for the SB3 backend; --backend rllib trains only")


def ray_init(address: str | None, num_env_runners: int):
    """``ray.init``: the cluster at ``address`` (the project's packages shipped as
    ``py_modules``), else a private local Ray with ``max(cpu count, runners)`` CPUs and a
    256 MiB object store; no dashboard, warnings only."""
    import ray

    kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": True,
                          "logging_level": "warning"}  # fmt: skip
    repo = str(Path(__file__).resolve().parent.parent)
    # the runners import fourws_gym, agents and experiments from the driver's checkout
    # (on a cluster too: shipped as py_modules; the nodes need the dependencies)
    import agents
    import experiments
    import fourws_gym

    mods = [str(Path(m.__file__).parent) for m in (fourws_gym, agents, experiments)]
    excludes = ["__pycache__", "*.nbi", "*.nbc", "runs", "results"]
    if address:
        kw["address"] = address
        kw["runtime_env"] = {"py_modules": mods, "excludes": excludes}
    else:
        # a private local Ray ("local": a new one even where a cluster already runs on this
        # machine): only the CPUs the runners need, a small object store
        kw["address"] = "local"
        kw["num_cpus"] = max(os.cpu_count() or 1, num_env_runners)
        kw["object_store_memory"] = 256 * 2**20
        kw["runtime_env"] = {"env_vars": {"PYTHONPATH": os.pathsep.join(
            [repo, *filter(None, [os.environ.get("PYTHONPATH")])])}}  # fmt: skip
    return ray.init(**kw)


def _evaluate(actor, env_id: str, ekw: dict, n_episodes: int):
    """Deterministic returns and lengths on the validation scenarios, as the SB3 path's
    EvalCallback and final evaluation run them (``evaluate_policy`` on the native vector
    env of ``min(n_episodes, 10)`` cars seeded ``VALIDATION_SEED + i``)."""
    from stable_baselines3.common.evaluation import evaluate_policy

    from agents.rl import RLlibPolicy
    from experiments.runs import VALIDATION_SEED, make_vec_env

    env = make_vec_env(env_id, min(n_episodes, 10), VALIDATION_SEED, "native", ekw)
    try:
        env.seed(VALIDATION_SEED)
        rets, lens = evaluate_policy(RLlibPolicy(actor), env, n_eval_episodes=n_episodes,
                                     deterministic=True, return_episode_rewards=True)  # fmt: skip
    finally:
        env.close()
    return np.asarray(rets, dtype=np.float64), np.asarray(lens, dtype=np.int64)


def prepare(args: argparse.Namespace) -> tuple[dict, dict, dict]:
    """``(raw, run, rs)``: the Zoo hyperparameters with the command line's overrides, the run
    settings (``experiments.train.process_hyperparams``) and the RLlib settings
    (:func:`rllib_settings`); usage errors for what does not fit. Needs no Ray."""
    from experiments import runs as T

    raw = T.load_hyperparams(args.algo, args.env, args.hyperparams_file)
    raw.update(T.parse_pairs(args.hyperparams, "--hyperparams"))
    if args.timesteps is not None:
        raw["n_timesteps"] = args.timesteps
    if args.n_envs is not None:
        raw["n_envs"] = args.n_envs
    try:
        algo_kwargs, run = T.process_hyperparams(raw, args.algo)
    except ValueError as e:
        usage_error(str(e))
    T.check_env_kwargs(args.env, run["env_kwargs"], "env_kwargs of the hyperparameters")
    run["env_kwargs"].update(T.parse_pairs(args.env_kwargs, "--env-kwargs"))
    T.check_env_kwargs(args.env, run["env_kwargs"], "--env-kwargs")
    n_runners = DEFAULT_ENV_RUNNERS if args.num_env_runners is None else args.num_env_runners
    n_runners, per_runner = split_cars(run["n_envs"], n_runners, args.num_envs_per_env_runner)
    mapped = {k: raw[k] for k in raw if k not in RUN_KEYS}
    try:
        rs = rllib_settings(args.algo, mapped, algo_kwargs.get("policy_kwargs"),
                            run["n_timesteps"], n_runners, per_runner,
                            run["normalize_kwargs"])  # fmt: skip
    except ValueError as e:
        usage_error(str(e))
    return raw, run, rs


def train(args: argparse.Namespace) -> dict[str, Any]:
    """Train with RLlib; returns the ``run.json`` record (see the module docstring)."""
    require_ray()
    raw, run, rs = prepare(args)
    from experiments import runs as T

    out = T.run_folder(args.out or f"runs/rllib_{args.algo}_s{args.seed}",
                       getattr(args, "overwrite", False), RUN_OUTPUTS)  # fmt: skip
    address = args.address or os.environ.get("RAY_ADDRESS") or None
    import ray

    ray_init(address, rs["env_runners"]["num_env_runners"])
    try:
        return _train(args, raw, run, rs, out, address)
    finally:
        ray.shutdown()


def build_algorithm(args: argparse.Namespace, run: dict, rs: dict):
    """The RLlib ``Algorithm`` of the settings ``rs`` (Ray already initialised): the env
    creator registered, the config built (:func:`_config`), and SB3's ``log_std_init`` set
    as the free log-std's start value on the learner and the runners."""
    import torch

    torch.set_num_threads(1)
    from ray.tune.registry import register_env

    register_env(ENV_NAME, make_runner_env)
    algo = _config(args, run, rs).build_algo()
    if rs["log_std_init"] is not None:
        with torch.no_grad():
            _learner_module(algo).pi.log_std.fill_(rs["log_std_init"])
        algo.env_runner_group.sync_weights(from_worker_or_learner_group=algo.learner_group,
                                           inference_only=True)  # fmt: skip
    return algo


def _config(args, run, rs):
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    from experiments.runs import TRAIN_SEED_STRIDE

    if args.algo == "ppo":
        from ray.rllib.algorithms.ppo import PPOConfig as Config
    else:
        from ray.rllib.algorithms.sac import SACConfig as Config
    env_config = {
        "env_id": args.env,
        "env_kwargs": run["env_kwargs"],
        "car_seed": args.seed * TRAIN_SEED_STRIDE,
        "rllib_seed": args.seed,
        "reward_normalization": rs["reward_normalization"],
    }
    return (
        Config()
        .environment(ENV_NAME, env_config=env_config)
        .env_runners(gym_env_vectorize_mode="vector_entry_point", num_cpus_per_env_runner=1,
                     **rs["env_runners"])  # fmt: skip
        .training(**rs["training"])
        .rl_module(model_config=DefaultModelConfig(**rs["model_config"]))
        .learners(num_learners=0, num_gpus_per_learner=0)
        .reporting(min_time_s_per_iteration=0, min_sample_timesteps_per_iteration=0)
        .debugging(seed=args.seed, log_level="WARN")
    )


def _learner_module(algo):
    """The learner's (trained) RLModule of the default policy, in the driver (RLlib 2.60,
    ``num_learners=0``: the local learner)."""
    from ray.rllib.core import DEFAULT_MODULE_ID

    return algo.learner_group._learner.module[DEFAULT_MODULE_ID]


def _train(args, raw, run, rs, out, address):
    import torch

    from experiments import runs as T

    algo = build_algorithm(args, run, rs)
    obs_dim = int(np.prod(_learner_module(algo).observation_space.shape))
    act_shape = list(_learner_module(algo).action_space.shape)
    ekw = T.eval_env_kwargs(run["env_kwargs"])
    target = run["n_timesteps"]
    evals: dict[str, list] = {"timesteps": [], "results": [], "ep_lengths": []}
    best, steps, next_eval, next_ckpt, iters = -math.inf, 0, args.eval_freq, \
        args.checkpoint_freq, 0  # fmt: skip
    t0 = time.perf_counter()
    while steps < target:
        r = algo.train()
        iters += 1
        steps = int(r["env_runners"]["num_env_steps_sampled_lifetime"])
        if steps >= next_eval or steps >= target:
            actor = actor_network(_learner_module(algo), args.algo)
            rets, lens = _evaluate(actor, args.env, ekw, args.eval_episodes)
            evals["timesteps"].append(steps)
            evals["results"].append(rets)
            evals["ep_lengths"].append(lens)
            partial = out / ".evaluations.partial.npz"  # then renamed: written whole
            np.savez(partial, **{k: np.asarray(v) for k, v in evals.items()})
            atomic.move_into(partial, out / "evaluations.npz")
            if rets.mean() > best:
                best = float(rets.mean())
                export_actor(_learner_module(algo), args.algo, out / BEST_POLICY_FILE, obs_dim)
            while next_eval <= steps:
                next_eval += args.eval_freq
        if steps >= next_ckpt and steps < target:
            _save_whole(algo, out / "checkpoints" / f"{args.algo}_{steps}_steps")
            while next_ckpt <= steps:
                next_ckpt += args.checkpoint_freq
        if not args.no_progress:
            ret = r["env_runners"].get("episode_return_mean", float("nan"))
            print(f"\r{steps}/{target} env steps, iteration {iters}, training episode "
                  f"return {ret:.2f}", end="", flush=True)  # fmt: skip
    wall = time.perf_counter() - t0
    if not args.no_progress:
        print()
    _save_whole(algo, out / "final_checkpoint")
    export_actor(_learner_module(algo), args.algo, out / POLICY_FILE, obs_dim)
    algo.stop()
    record = run_record(
        args, raw, run, rs, out=out, address=address, steps=steps, iterations=iters,
        wall_s=wall, returns=evals["results"][-1], lengths=evals["ep_lengths"][-1],
        best_return=best, obs_shape=[obs_dim], action_shape=act_shape, versions=versions(),
        torch_threads=torch.get_num_threads(),
    )  # fmt: skip
    atomic.write_json(out / "run.json", record)
    return record


def run_record(args, raw, run, rs, *, out: Path, address, steps: int, iterations: int,
               wall_s: float, returns, lengths, best_return: float, obs_shape, action_shape,
               versions: dict, torch_threads: int) -> dict[str, Any]:  # fmt: skip
    """The ``run.json`` of an RLlib run: every field of the SB3 path's record (same names,
    same meaning; ``algo_kwargs`` holds the RLlib settings of :func:`rllib_settings`),
    ``backend: "rllib"``, ``action_mode`` and an ``rllib`` section (runners, cars per runner,
    training iterations, the checkpoint folders and the policy file, relative to ``out``)."""
    from experiments import runs as T

    ekw = T.eval_env_kwargs(run["env_kwargs"])
    module_ckpt = Path("final_checkpoint", "learner_group", "learner", "rl_module",
                       "default_policy")  # fmt: skip
    return {
        "command": T.command_line(),
        "cwd_relative_out": str(out),
        "backend": BACKEND,
        "algo": args.algo,
        "env_id": T.base_env_id(args.env),
        "seed": args.seed,
        "train_env_seed": args.seed * T.TRAIN_SEED_STRIDE,
        "n_timesteps": int(steps),
        "n_timesteps_requested": run["n_timesteps"],
        "n_envs": rs["cars"],
        "vec_env": "native",
        "policy": run["policy"],
        "normalize": run["normalize_kwargs"],
        "env_kwargs": run["env_kwargs"],
        "eval_env_kwargs": ekw,
        "hyperparams": T.jsonable(raw),
        "algo_kwargs": T.jsonable({k: rs[k] for k in ("env_runners", "training",
                                                       "model_config", "log_std_init",
                                                       "reward_normalization")}),  # fmt: skip
        "versions": versions,
        "git_commit": T.git_commit(),
        "cpu": {"torch_threads": torch_threads, "os_cpu_count": os.cpu_count()},
        "wall_time_s": round(wall_s, 2),
        "steps_per_s": round(steps / wall_s, 1),
        "final_eval": {
            "validation_seed": T.VALIDATION_SEED,
            "n_episodes": len(returns),
            "mean_return": float(np.mean(returns)),
            "std_return": float(np.std(returns)),
            "mean_length": float(np.mean(lengths)),
        },
        "best_eval_mean_return": float(best_return),
        "obs_normalization": None,
        "residual": None,  # (residual agents train with SB3 or SBX)
        "caps": None,  # (the CAPS terms are SAC on SBX's)
        "action_mode": ekw.get("action_mode", "gains"),
        "rllib": {
            "address": address,
            "num_env_runners": rs["env_runners"]["num_env_runners"],
            "num_envs_per_env_runner": rs["env_runners"]["num_envs_per_env_runner"],
            "iterations": int(iterations),
            "checkpoint": "final_checkpoint",
            "module_checkpoint": str(module_ckpt),
            "policy_file": POLICY_FILE,
            "observation_shape": list(obs_shape),
            "action_shape": list(action_shape),
        },
    }


def versions() -> dict[str, str]:
    """The SB3 path's versions (``experiments.runs.versions``) and Ray's."""
    import ray

    from experiments.runs import versions

    return {**versions(), "ray": ray.__version__}


def run(args: argparse.Namespace) -> int:
    """``fourws train --backend rllib``: train and print one line, as the SB3 path does."""
    if args.algo is None:
        usage_error("--algo is required (ppo or sac)")
    rec = train(args)
    fe = rec["final_eval"]
    print(
        f"rllib {rec['algo']} seed {rec['seed']}: {rec['n_timesteps']} steps in "
        f"{rec['wall_time_s']:.0f} s ({rec['steps_per_s']:.0f} steps/s, "
        f"{rec['rllib']['num_env_runners']} env runners x "
        f"{rec['rllib']['num_envs_per_env_runner']} cars); validation return "
        f"{fe['mean_return']:.2f} +/- {fe['std_return']:.2f}; policy "
        f"{Path(rec['cwd_relative_out']) / POLICY_FILE}"
    )
    return 0
