"""Learned (stable-baselines3) controllers with the same ``predict`` protocol as the baselines,
and :func:`load_policy`, which returns any controller of the project by name.

Shipped agents live in ``agents/pretrained/``: ``<algo>_seed<k>.zip`` (the SB3 model) with
``<algo>_seed<k>.json`` (the command and seed that produced it, the hyperparameters, the
action mode it was trained in, VecNormalize observation statistics when it used them, and
its recorded deterministic evaluation on the nominal scenario). Names::

    "box", "box-scheduled", "box-oracle",  classical controllers (agents.registry: the
    "2ws", "zero-sideslip",                curve's, per family "box-lanechange",
    "state-feedback", ...                  "box-scheduled-splitmu", ..., and the
    "box-obstacle", ...                    pass-speed laws of agents.limit)
    "ppo", "sac"                           the shipped agent of seed 0
    "ppo:1", "sac_seed2", ...              another shipped seed
    "ppo-residual-curve", ...              a learned correction of a classical law
                                           (agents.residual)
    "path/to/model.zip"                    any saved SB3 PPO / SAC model
    "path/to/rllib_run", ".../final_policy.pt2"   an RLlib run (``fourws train --backend rllib``)

An RLlib run folder holds ``run.json`` (``"backend": "rllib"``) and ``final_policy.pt2``, its
deterministic actor as a ``torch.export`` program (``experiments.train_rllib.export_actor``:
the RLModule's actor layers, the action's location, RLlib's unsquashing and clipping);
:class:`RLlibPolicy` runs it with torch alone, without Ray.

This module imports torch and stable-baselines3 only when an RL agent is loaded.
"""

from __future__ import annotations

import io
import json
import re
import zipfile
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from . import residual
from .registry import BASELINES, load_baseline

#: The classical controllers' names (:data:`agents.registry.BASELINES`).
CLASSICAL = tuple(BASELINES)
RL_ALGOS = ("ppo", "sac")
DEFAULT_SEED = 0
#: Scenario families an RL agent can be trained on: tag -> the ids of its nominal and
#: randomised envs. A shipped agent is ``<algo>_seed<k>`` (the curve, mu told: the first
#: agents) or ``<algo>-<tag>_seed<k>``; its group ``<algo>[-<tag>]`` (e.g. ``ppo-lanechange``)
#: names every shipped seed.
AGENT_FAMILIES = {
    "curve": ("FourWS-Curve-v0", "FourWS-CurveRandom-v0"),
    "splitmu": ("FourWS-CurveSplitMu-v0", "FourWS-CurveSplitMuRandom-v0"),
    "lanechange": ("FourWS-LaneChange-v0", "FourWS-LaneChangeRandom-v0"),
    "obstacle": ("FourWS-ObstacleAvoidance-v0", "FourWS-ObstacleAvoidanceRandom-v0"),
}
#: ``-residual``: an agent that corrects a classical law (:mod:`agents.residual`);
#: ``-told``: a family's agent trained with mu told (``<algo>-<tag>`` alone: mu hidden; the
#: curve's told-mu agents are ``ppo`` and ``sac``).
_GROUP = rf"(?:ppo|sac)(?:-residual|-told)?(?:-(?:{'|'.join(AGENT_FAMILIES)}))?"
_NAME = re.compile(rf"^({_GROUP})(?:[:_]|_seed)?(\d+)?$")
_STEM = re.compile(rf"({_GROUP})_seed(\d+)")


def is_group(name: str) -> bool:
    """Whether ``name`` is the name of a group of RL agents (``ppo``, ``sac``,
    ``ppo-<family>``, ``ppo-told-<family>``, ``ppo-residual-<family>``, the same for
    ``sac``), as the study's rows name them."""
    return re.fullmatch(_GROUP, str(name)) is not None


def family_tag(group: str) -> str:
    """The family tag of an agent group (``ppo-lanechange`` and ``ppo-residual-lanechange``
    -> ``lanechange``; ``ppo`` and ``sac`` are the curve's)."""
    tag = group.rsplit("-", 1)[-1]
    return tag if tag in AGENT_FAMILIES else "curve"


def nominal_env_of(name: str | Path) -> str:
    """The nominal env id of the family an RL agent (a name of :func:`load_policy` or a
    ``.zip``) was trained on, read from its provenance; the curve's when it has none."""
    env_id = agent_meta(name).get("env_id") if _NAME.fullmatch(str(name)) or str(
        name).endswith(".zip") else None  # fmt: skip
    for ids in AGENT_FAMILIES.values():
        if env_id in ids:
            return ids[0]
    return AGENT_FAMILIES["curve"][0]


def pretrained_dir() -> Path:
    return Path(str(resources.files("agents").joinpath("pretrained")))


def shipped_agents(group: str | None = None) -> list[str]:
    """Names (``ppo_seed0``, ``ppo-lanechange_seed1`` ...) of the shipped RL agents, sorted by
    group and seed; ``group`` (``ppo``, ``ppo-lanechange``, ...) keeps that group's."""
    out = []
    for p in pretrained_dir().glob("*_seed*.zip"):
        m = _STEM.fullmatch(p.stem)
        if m and (group is None or m.group(1) == group) and p.with_suffix(".json").exists():
            out.append((m.group(1), int(m.group(2)), p.stem))
    return [name for _, _, name in sorted(out)]


def shipped_groups() -> list[str]:
    """The groups of the shipped agents beyond ``ppo`` and ``sac`` (``ppo-lanechange``, ...)."""
    groups = {_STEM.fullmatch(n).group(1) for n in shipped_agents()}
    return sorted(groups - set(RL_ALGOS))


def valid_names() -> list[str]:
    return [*CLASSICAL, *RL_ALGOS, *shipped_groups(), *shipped_agents()]


def _resolve_rl(name: str) -> Path | None:
    """The .zip of an RL name ("ppo", "ppo:1", "ppo_seed1", "ppo-lanechange_seed1"), or None
    if it is not one."""
    m = _NAME.fullmatch(name.strip().lower())
    if not m:
        return None
    seed = DEFAULT_SEED if m.group(2) is None else int(m.group(2))
    return pretrained_dir() / f"{m.group(1)}_seed{seed}.zip"


#: Files of an RLlib run folder (``experiments.train_rllib``): the policy, the provenance.
RLLIB_POLICY_FILE = "final_policy.pt2"


def rllib_policy_file(path: str | Path) -> Path | None:
    """The ``.pt2`` policy of an RLlib run folder or the ``.pt2`` path itself; None when
    ``path`` is neither (a folder is an RLlib run when its ``run.json`` says
    ``"backend": "rllib"``)."""
    p = Path(path)
    if p.suffix == ".pt2":
        return p
    run = p / "run.json"
    if p.is_dir() and run.is_file():
        try:
            meta = json.loads(run.read_text())
        except (ValueError, UnicodeDecodeError):
            return None
        if isinstance(meta, dict) and meta.get("backend") == "rllib":
            return p / RLLIB_POLICY_FILE
    return None


def agent_meta(name_or_path: str | Path) -> dict[str, Any]:
    """The provenance JSON of a shipped agent (or of a .zip with a sibling ``.json`` or
    ``run.json``, or of an RLlib run folder / its ``.pt2``); ``{}`` when there is none."""
    p = Path(name_or_path)
    pt2 = rllib_policy_file(p)
    if pt2 is not None:
        p = pt2
    elif p.suffix != ".zip":
        z = _resolve_rl(str(name_or_path))
        if z is None:
            return {}
        p = z
    for cand in (p.with_suffix(".json"), p.parent / "run.json"):
        if cand.exists():
            try:
                meta = json.loads(cand.read_text())
            except (ValueError, UnicodeDecodeError) as e:
                raise ValueError(f"{cand}: not a valid provenance JSON ({e})") from None
            if not isinstance(meta, dict):
                raise ValueError(f"{cand}: provenance JSON must be an object")
            return meta
    return {}


def action_mode_of(meta: dict[str, Any]) -> str | None:
    """The action mode a provenance record says its policy was trained in: a shipped
    agent's ``action_mode``, else a run's ``eval_env_kwargs`` / ``env_kwargs``; None when
    it says none."""
    for where in (meta, meta.get("eval_env_kwargs"), meta.get("env_kwargs")):
        if isinstance(where, dict) and where.get("action_mode"):
            return str(where["action_mode"])
    return None


def policy_env_kwargs(name: str | Path) -> dict[str, Any]:
    """Env arguments the controller needs: a classical law's (its action mode), or the
    action mode an RL agent was trained in and its information setting (``observe_mu``:
    an agent trained with mu hidden is run with mu hidden)."""
    if str(name).lower() in BASELINES:
        return dict(BASELINES[str(name).lower()].env_kwargs)
    meta = agent_meta(name)
    mode = action_mode_of(meta)
    out = {"action_mode": mode} if mode else {}
    ekw = meta.get("eval_env_kwargs") or meta.get("env_kwargs") or {}
    if isinstance(ekw, dict) and "observe_mu" in ekw:
        out["observe_mu"] = bool(ekw["observe_mu"])
    return out


def _algo_of_zip(path: Path) -> str:
    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data").decode())
    except (zipfile.BadZipFile, KeyError, ValueError, OSError) as e:
        raise ValueError(f"{path}: not a readable SB3 model file ({e})") from None
    cls = data.get("policy_class", {})
    text = json.dumps(cls) if isinstance(cls, dict) else str(cls)
    if "ActorCriticPolicy" in text:
        return "ppo"
    if "sac.policies" in text or "SACPolicy" in text:
        return "sac"
    raise ValueError(f"{path}: not a PPO or SAC model (policy_class {text[:80]!r})")


class SB3Policy:
    """A saved SB3 model behind the baselines' ``predict`` protocol.

    ``obs_rms`` (``{"mean", "var", "clip_obs", "epsilon"}``, VecNormalize's observation
    statistics) is applied to the observation before the model sees it.

    Deterministic actions of an ``MlpPolicy`` come from :class:`agents.actor.MLPActor`:
    the model's actor in float64, in a fixed order of operations, so that they are the same
    bits on every CPU and for every batch size (torch's float32 actions are not: its BLAS
    picks kernels by CPU model and batch size). They agree with SB3's ``predict`` to its
    float32 precision. Stochastic actions, and other architectures, come from SB3.
    """

    def __init__(
        self, model, obs_rms: dict | None = None, name: str = "rl", meta: dict | None = None
    ):
        self.model = model
        self.name = name
        self.meta = meta or {}
        from .actor import mlp_actor

        self.actor = mlp_actor(model)
        self._norm = None
        if obs_rms:
            mean = np.asarray(obs_rms["mean"], dtype=np.float64)
            std = np.sqrt(np.asarray(obs_rms["var"], dtype=np.float64) + obs_rms["epsilon"])
            self._norm = (mean, std, float(obs_rms["clip_obs"]))

    def normalize(self, obs):
        obs = np.asarray(obs, dtype=np.float32)
        if self._norm is None:
            return obs
        mean, std, clip = self._norm
        return np.clip((obs - mean) / std, -clip, clip).astype(np.float32)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        if deterministic and self.actor is not None:
            obs = self.normalize(observation)
            d = self.actor.obs_dim
            if obs.shape[-1:] != (d,) or obs.ndim > 2:
                raise ValueError(f"{self.name}: observation of shape {obs.shape}; expected "
                                 f"({d},) or (n, {d})")  # fmt: skip
            return self.actor(obs).astype(np.float32), state
        return self.model.predict(
            self.normalize(observation),
            state=state,
            episode_start=episode_start,
            deterministic=deterministic,
        )


OBS_RMS_KEYS = ("mean", "var", "clip_obs", "epsilon")


def _obs_rms_from(path: Path, meta: dict) -> dict | None:
    rms = meta.get("obs_normalization")
    if rms:
        missing = [k for k in OBS_RMS_KEYS if not isinstance(rms, dict) or k not in rms]
        if missing:
            need = ", ".join(OBS_RMS_KEYS)
            raise ValueError(f"{path}: the record's obs_normalization lacks "
                             f"{', '.join(missing)} (it needs {need})")  # fmt: skip
        return rms
    pkl = path.parent / "vecnormalize.pkl"
    if pkl.exists():
        import pickle

        with open(pkl, "rb") as f:
            vn = pickle.load(f)  # noqa: S301 - our own training output
        if getattr(vn, "norm_obs", False):
            return {
                "mean": vn.obs_rms.mean,
                "var": vn.obs_rms.var,
                "clip_obs": vn.clip_obs,
                "epsilon": vn.epsilon,
            }
    return None


def load_sb3_policy(path: str | Path, env=None, name: str | None = None) -> SB3Policy:
    """An SB3 PPO / SAC ``.zip`` as an :class:`SB3Policy` (checked against ``env``)."""
    import torch

    torch.set_num_threads(1)
    from stable_baselines3 import PPO, SAC

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such model: {path}")
    meta = agent_meta(path)
    algo = meta.get("algo") or _algo_of_zip(path)
    if algo not in ("ppo", "sac"):
        raise ValueError(f"{path}: algo {algo!r} in its provenance JSON is not 'ppo' or 'sac'")
    cls = {"ppo": PPO, "sac": SAC}[algo]
    # load from bytes: SB3 would otherwise also look for a "<path>.zip"
    try:
        model = cls.load(io.BytesIO(path.read_bytes()), device="cpu")
    except Exception as e:  # SB3 raises KeyError, AssertionError, ValueError, RuntimeError...
        raise ValueError(
            f"{path}: not a readable SB3 {algo.upper()} model (truncated or corrupt file?): "
            f"{type(e).__name__}: {str(e)[:200]}"
        ) from None
    if env is not None:
        _check_env(model, env, meta, path)
    policy = SB3Policy(model, _obs_rms_from(path, meta), name or path.stem, meta)
    if meta.get(residual.RECORD_KEY) is None:
        return policy
    return residual_policy(policy, meta, env, path)


def residual_policy(learned: SB3Policy, meta: dict, env, path: Path):
    """The :class:`agents.residual.ResidualPolicy` of a residual agent's record ``meta``:
    its base law for ``env`` (or, without one, for its record's env)."""
    try:
        settings = residual.check_settings(meta[residual.RECORD_KEY])
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    if env is not None:
        base = load_baseline(settings["base"], env)
    else:
        ekw = meta.get("eval_env_kwargs") or {}
        base = residual.make_base(settings["base"], meta.get("env_id", "FourWS-Curve-v0"), ekw)
    return residual.ResidualPolicy(base, learned, settings["scale"], learned.name, meta)


def _check_action_mode(path, env, meta: dict) -> None:
    """ValueError when the policy at ``path`` was trained in another action mode than
    ``env``'s (``meta["action_mode"]``)."""
    cfg = getattr(getattr(env, "unwrapped", env), "config", None)
    mode = action_mode_of(meta)
    if cfg is not None and mode and cfg.actuator.action_mode != mode:
        raise ValueError(
            f"{path}: trained with action_mode={mode!r}, the env uses "
            f"{cfg.actuator.action_mode!r}; make the env with action_mode={mode!r}"
        )


def _check_env(model, env, meta: dict, path: Path) -> None:
    if not hasattr(env, "observation_space") or not hasattr(env, "action_space"):
        raise TypeError(f"env must be a Gymnasium env or vector env, got {type(env).__name__}")
    obs_shape = getattr(env, "single_observation_space", env.observation_space).shape
    act_shape = getattr(env, "single_action_space", env.action_space).shape
    if model.observation_space.shape != obs_shape or model.action_space.shape != act_shape:
        raise ValueError(
            f"{path}: spaces {model.observation_space.shape}/"
            f"{model.action_space.shape} do not match the env's {obs_shape}/"
            f"{act_shape}"
        )
    _check_action_mode(path, env, meta)


class RLlibPolicy:
    """The deterministic actor of an RLlib run behind the baselines' ``predict`` protocol.

    :param actor: a callable torch module, observation batch (float32) -> action batch
        (an exported program's ``.module()`` or ``experiments.train_rllib.actor_network``).
    """

    def __init__(self, actor, name: str = "rllib", meta: dict | None = None):
        self.actor = actor
        self.name = name
        self.meta = meta or {}

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """``(action, state)``; ``observation`` of shape (obs_dim,) or (n, obs_dim)."""
        import torch

        if not deterministic:
            raise ValueError(f"{self.name}: an RLlib policy is exported as its deterministic "
                             "actor only; call predict(..., deterministic=True)")  # fmt: skip
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        with torch.no_grad():
            act = self.actor(torch.as_tensor(obs[None] if single else obs)).numpy()
        return (act[0] if single else act), state


def load_rllib_policy(path: str | Path, env=None, name: str | None = None) -> RLlibPolicy:
    """An RLlib run folder (or its ``.pt2`` actor) as an :class:`RLlibPolicy`, with torch
    only; checked against ``env`` when given."""
    import torch

    torch.set_num_threads(1)
    pt2 = rllib_policy_file(path)
    if pt2 is None:
        raise ValueError(f"{path}: not an RLlib run folder (run.json with backend 'rllib') "
                         "or a .pt2 policy")  # fmt: skip
    if not pt2.is_file():
        raise FileNotFoundError(f"no such RLlib policy: {pt2}")
    meta = agent_meta(pt2)
    try:
        actor = torch.export.load(str(pt2)).module()
    except Exception as e:  # torch raises RuntimeError, KeyError, zipfile errors...
        raise ValueError(f"{pt2}: not a readable torch.export program (truncated or corrupt "
                         f"file?): {type(e).__name__}: {str(e)[:200]}") from None  # fmt: skip
    if env is not None:
        shapes = meta.get("rllib", {})
        obs_shape = getattr(env, "single_observation_space", env.observation_space).shape
        act_shape = getattr(env, "single_action_space", env.action_space).shape
        want = (tuple(shapes.get("observation_shape", obs_shape)),
                tuple(shapes.get("action_shape", act_shape)))  # fmt: skip
        if want != (tuple(obs_shape), tuple(act_shape)):
            raise ValueError(f"{pt2}: spaces {want[0]}/{want[1]} do not match the env's "
                             f"{obs_shape}/{act_shape}")  # fmt: skip
        _check_action_mode(pt2, env, meta)
    label = name or (Path(path).name if pt2 != Path(path) else f"{pt2.parent.name}/{pt2.stem}")
    return RLlibPolicy(actor, label, meta)


def load_policy(name: str | Path, env=None):
    """Any controller by name, with SB3's ``predict(obs, state, episode_start,
    deterministic) -> (action, state)``.

    ``"box"`` (the shipped Box-Complex gains), ``"box-scheduled"`` (gains scheduled on U
    and mu, or on U alone in an env with ``observe_mu=False``), ``"box-oracle"`` (gains
    re-tuned on each scenario; it reads the env's scenario), ``"2ws"``, ``"zero-sideslip"``,
    ``"state-feedback"`` (in an env of ``action_mode="delta_r"``), the per-family laws
    ``"box-<family>"``, ``"box-scheduled-<family>"``, ``"state-feedback-<family>"``
    (``<family>``: ``lanechange``, ``splitmu``; :mod:`agents.registry`), ``"box-obstacle"``
    and ``"box-scheduled-obstacle"`` (tuned for the pass speed, :mod:`agents.limit`),
    ``"ppo"`` /
    ``"sac"`` (shipped seed 0), ``"ppo:<k>"`` / ``"ppo_seed<k>"`` (shipped seed k), the
    path of an SB3 ``.zip``, or an RLlib run folder (or its ``.pt2`` actor). The classical
    controllers need ``env`` (a FourWS-Curve env or
    its vector env); RL agents are checked against it when given. Unknown names raise
    ``ValueError`` listing the valid ones.
    """
    key = str(name)
    if key.lower() in BASELINES:
        return load_baseline(key, env)
    if key.endswith(".zip") or Path(key).suffix == ".zip":
        return load_sb3_policy(key, env)
    if rllib_policy_file(key) is not None:
        return load_rllib_policy(key, env)
    z = _resolve_rl(key)
    if z is not None and z.exists():
        return load_sb3_policy(z, env, name=z.stem)
    raise ValueError(
        f"unknown controller {key!r}; valid: {', '.join(valid_names())}, or the path of an SB3 "
        ".zip or of an RLlib run folder"
    )
