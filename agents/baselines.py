"""Classical 4WS controllers with stable-baselines3's ``predict`` protocol.

Each policy is built for one env configuration (``policy = TwoWSPolicy(env)``) and maps
observations of ``FourWS-Curve-v0`` (single ``(16,)`` or batched ``(N, 16)``) to actions in
[-1, 1], in either action mode, so that one evaluation loop serves every controller:

``action, state = policy.predict(obs, state=None, episode_start=None, deterministic=True)``
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from fourws_gym import zero_sideslip_ratio
from fourws_gym.envs import task
from fourws_gym.envs.config import EnvConfig

_I = task.OBS_INDEX
_S = task.OBS_SCALES


def _config_of(env) -> tuple[EnvConfig, object]:
    base = getattr(env, "unwrapped", env)
    cfg = getattr(base, "config", None)
    if not isinstance(cfg, EnvConfig):
        raise TypeError(f"expected a fourws-gym env (or its vector env), got {type(env).__name__}")
    return cfg, base.params


class RearSteerPolicy:
    """Base: a rear-steer law delta_r(obs) or rear gains (k1r, k2r)(obs), turned into actions."""

    name = "rear-steer"

    def __init__(self, env):
        self.config, self.params = _config_of(env)
        self._act = self.config.actuator
        self._dr_max = math.radians(self._act.delta_r_max_deg)

    # physical quantities from (batched) observations
    @staticmethod
    def _obs(obs, name):
        return obs[..., _I[name]] * _S[_I[name]]

    def gains(self, obs) -> tuple[np.ndarray, np.ndarray]:
        """Rear gains (k1r, k2r) of eq 44 for each observation."""
        raise NotImplementedError

    def _to_gain_action(self, k1r, k2r):
        a0, a1 = self._act.gains_to_action(k1r, k2r)
        return np.stack(np.broadcast_arrays(a0, a1), axis=-1)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation, dtype=np.float64)
        if obs.shape[-1] != task.N_OBS:
            raise ValueError(f"observation must have {task.N_OBS} entries, got shape {obs.shape}")
        return self.actions(obs, *self.gains(obs)), state

    def actions(self, obs, k1r, k2r) -> np.ndarray:
        """The actions of the rear gains (k1r, k2r) (each one per observation of ``obs``, or
        one for all), clipped to the action space: :meth:`predict` after :meth:`gains`."""
        return np.clip(self.raw_actions(obs, k1r, k2r), -1.0, 1.0).astype(np.float32)

    def raw_actions(self, obs, k1r, k2r) -> np.ndarray:
        """:meth:`actions` before the clip, in float64: in ``action_mode="gains"`` the gains
        action of (k1r, k2r), in ``"delta_r"`` the rear angle of eq 44, k1r theta_s + k2r
        dtheta_s, over delta_r_max."""
        k1r = np.broadcast_to(np.asarray(k1r, dtype=np.float64), obs.shape[:-1])
        k2r = np.broadcast_to(np.asarray(k2r, dtype=np.float64), obs.shape[:-1])
        if self._act.action_mode == "gains":
            return self._to_gain_action(k1r, k2r)
        theta = self._obs(obs, "theta_s")
        dtheta = self._obs(obs, "dtheta_s")
        dr = k1r * theta + k2r * dtheta
        return np.stack([dr / self._dr_max, np.zeros_like(dr)], axis=-1)


class TwoWSPolicy(RearSteerPolicy):
    """Conventional front steering: delta_r = 0."""

    name = "2ws"

    def gains(self, obs):
        z = np.zeros(obs.shape[:-1])
        return z, z


class ZeroSideslipPolicy(RearSteerPolicy):
    """delta_r = k(U) delta_f with eq 9's zero-steady-sideslip ratio, at the observed U.

    With delta_f = k1f theta_s + k2f dtheta_s (eq 43) this is k1r = k k1f, k2r = k k2f.
    """

    name = "zero-sideslip"

    def __init__(self, env):
        super().__init__(env)
        self._ratios: dict[float, float] = {}

    def _ratio(self, u) -> float:
        """k(U) at the observed speed ``u``, computed once per speed (a car's speed is
        constant over its episode; the axle stiffnesses behind it evaluate the tyres)."""
        u = float(u)
        k = self._ratios.get(u)
        if k is None:
            k = self._ratios[u] = zero_sideslip_ratio(self.params, u)
        return k

    def gains(self, obs):
        U = self._obs(obs, "U")
        k = np.vectorize(self._ratio, otypes=[np.float64])(U)
        d = self.config.driver
        k1f = 1.0 / self.params.steering_ratio if d.k1f is None else d.k1f
        return k * k1f, k * d.k2f


def _shipped(name: str, hidden: bool = False) -> Path:
    """The shipped file of the classical law ``name`` (``hidden``: of its hidden-mu
    setting), as :mod:`agents.registry` lists it."""
    from .registry import baseline, pretrained_file

    b = baseline(name)
    return pretrained_file(b.hidden_file if hidden else b.file)


def _default_box_file() -> Path:
    return _shipped("box")


class BoxTunedPolicy(RearSteerPolicy):
    """Constant rear gains (k1r, k2r) tuned by Box's Complex method on the nominal curve.

    ``BoxTunedPolicy(env)`` loads the shipped gains (``agents/pretrained/box_gains.json``,
    written by ``fourws optimize --problem rear --write-baseline``: the task's cost J
    minimised with band-keeping as the constraint, :mod:`agents.tuning`);
    ``BoxTunedPolicy(env, gains=(k1r, k2r))`` uses others.
    """

    name = "box"

    def __init__(self, env, gains=None, path=None):
        super().__init__(env)
        if gains is None:
            data = json.loads(Path(path or _default_box_file()).read_text())
            gains = (data["rear"]["k1r"], data["rear"]["k2r"])
        k1r, k2r = (float(g) for g in gains)
        if not (math.isfinite(k1r) and math.isfinite(k2r)):
            raise ValueError(f"gains must be finite, got {gains!r}")
        self.k1r, self.k2r = k1r, k2r

    def gains(self, obs):
        shape = obs.shape[:-1]
        return np.full(shape, self.k1r), np.full(shape, self.k2r)


class BoxScheduledPolicy(RearSteerPolicy):
    """Rear gains scheduled on what the car observes: low-order polynomials whose
    coefficients Box's Complex method tuned on the task's cost J over training scenarios
    disjoint from the test set. It sees what the agents see:

    - told mu (``observe_mu=True``, the default): (k1r, k2r) in the observed U and mu
      (``agents.tuning.SCHEDULE_TERMS``; ``agents/pretrained/box_scheduled.json``, ``fourws
      optimize --problem scheduled --write-baseline``);
    - hidden mu (``observe_mu=False``): (k1r, k2r) in the observed U alone
      (``agents.tuning.SCHEDULE_TERMS_U``; ``agents/pretrained/box_scheduled_hidden.json``,
      ``fourws optimize --problem baseline --controller box-scheduled --hidden-mu
      --write-baseline``); the observation's mu entry is never read.

    ``path`` / ``hidden_path`` name other coefficient files of the two settings (a family's,
    :mod:`agents.registry`); ``coef`` gives the coefficients of the env's setting directly.
    """

    name = "box-scheduled"
    def __init__(self, env, coef=None, path=None, hidden_path=None):
        super().__init__(env)
        from .tuning import SCHEDULE_TERMS, SCHEDULE_TERMS_U, scheduled_gains

        self._scheduled_gains = scheduled_gains
        #: whether the law reads mu: the env's observation setting
        self.observes_mu = bool(self.config.observation.observe_mu)
        self.terms = SCHEDULE_TERMS if self.observes_mu else SCHEDULE_TERMS_U
        if coef is None:
            file = Path(path or _shipped(self.name)) if self.observes_mu else \
                Path(hidden_path or _shipped(self.name, hidden=True))  # fmt: skip
            data = json.loads(file.read_text())
            want = {g: list(t) for g, t in self.terms.items()}
            if data.get("terms", want) != want:
                setting = "told" if self.observes_mu else "hidden"
                raise ValueError(f"{file}: schedule terms {data['terms']}; the {setting}-mu "
                                 f"setting's law has {want}")  # fmt: skip
            coef = data["coef"]
        if set(coef) != {"k1r", "k2r"}:
            raise ValueError(f"coef must have the keys k1r and k2r, got {sorted(coef)}")
        self.coef = {k: [float(c) for c in coef[k]] for k in ("k1r", "k2r")}
        if not all(math.isfinite(c) for v in self.coef.values() for c in v):
            raise ValueError(f"coef must be finite, got {self.coef}")
        self._scheduled_gains(self.coef, 25.0, 1.0 if self.observes_mu else None, self.terms)

    def gains(self, obs):
        mu = self._obs(obs, "mu") if self.observes_mu else None
        return self._scheduled_gains(self.coef, self._obs(obs, "U"), mu, self.terms)


#: Fields of the env configuration that make up the plant (see ``BoxOraclePolicy(plant=)``).
PLANT_FIELDS = ("tire", "params", "road_mu_factor")
#: Oracle gains already tuned: (tuning configuration, scenario, seed) -> (k1r, k2r).
_ORACLE_CACHE: dict[tuple, tuple[float, float]] = {}
#: Constant gains tuned on an oracle configuration's nominal scenario (a candidate of
#: :meth:`BoxOraclePolicy.candidates_for`): config key -> (k1r, k2r) or None.
_NOMINAL_GAINS: dict[str, tuple[float, float] | None] = {}


class BoxOraclePolicy(RearSteerPolicy):
    """Constant rear gains re-tuned by Box's Complex method on each scenario itself (the
    paper's method, once per manoeuvre): the bound on every constant-gain law.

    It is given privileged information: the scenario of its env's current episode
    (``env.unwrapped.scenario``: U, R, mu, direction), read at each call of ``predict``.
    The gains are tuned on the first call for a scenario (:func:`agents.tuning.tune_constant`,
    the same optimiser settings and margin rule as ``box``, on the env's own configuration,
    or with the plant fields ``tire``, ``params``, ``road_mu_factor`` replaced by ``plant``,
    e.g. ``plant={}`` for the reference plant), then, where one of the other constant-gain
    laws' gains on that scenario (:meth:`candidates_for`) keeps the rule with a lower J,
    again from the best of them, so that it is at most the J of each that keeps it; cached;
    the gains of held-out test scenarios under the default configuration ship in
    ``agents/pretrained/box_oracle.json`` (``fourws optimize --problem oracle
    --write-baseline``). One policy drives one env
    (``per_env``): :meth:`for_env` gives the policy of another env, sharing the cache.
    """

    name = "box-oracle"
    per_env = True

    def __init__(self, env, seed: int = 0, plant: dict | None = None):
        super().__init__(env)
        self._env = getattr(env, "unwrapped", env)
        from fourws_gym.envs.base import FourWSEnv

        if not isinstance(self._env, FourWSEnv):
            raise TypeError("box-oracle needs a single fourws-gym env (it reads its scenario)")
        self.seed = seed
        self.plant = plant
        self.tuning_kwargs = kw = _oracle_tuning_kwargs(self.config, plant)
        self.env_id = _env_id(self._env)
        #: the cache key of the tuning configuration (env id and tuning arguments)
        self.config_key = repr((self.env_id, sorted(kw.items())))
        self._rollout = None
        load_shipped_oracle()

    def cache_key(self, scenario: dict) -> tuple:
        """The oracle cache's key of ``scenario``'s gains (:func:`oracle_cache_get`)."""
        return (self.config_key, scenario_key(scenario), self.seed)

    def for_env(self, env) -> BoxOraclePolicy:
        """The same oracle (tuning configuration, seed, cache) for another env."""
        return type(self)(env, seed=self.seed, plant=self.plant)

    def tuning_rollout(self):
        """The compiled rollout its tunings run (:class:`agents.tuning.TuningRollout`, built
        once)."""
        from .tuning import TuningRollout

        if self._rollout is None:
            self._rollout = TuningRollout(env_id=self.env_id, **self.tuning_kwargs)
        return self._rollout

    def candidates_for(self, scenario: dict) -> list[tuple[float, float]]:
        """The constant gains that the other constant-gain laws drive ``scenario`` with, on
        the tuning's configuration: 2WS (0, 0), ``zero-sideslip`` (eq 9's ratio at U times
        the front gains), ``box``'s shipped gains, ``box-scheduled``'s at the scenario's U
        and mu, and the constant gains tuned by the same method on this env's nominal
        scenario (``box-lane`` on the lane change; none where no gains keep its band)."""
        from .tuning import scheduled_gains, tune_constant

        roll = self.tuning_rollout()
        U, mu = float(scenario["speed"]), float(scenario["mu"])
        k = zero_sideslip_ratio(roll.env.params, U)
        box = BoxTunedPolicy(roll.env)
        sched = scheduled_gains(BoxScheduledPolicy(roll.env).coef, U, mu)
        out = [(0.0, 0.0), (k / roll.env.params.steering_ratio, 0.0), (box.k1r, box.k2r),
               (float(sched[0]), float(sched[1]))]  # fmt: skip
        if self.config_key not in _NOMINAL_GAINS:
            r = tune_constant(None, seed=self.seed, rollout=roll)
            g = (r["gains"]["k1r"], r["gains"]["k2r"]) if r["success"] else None
            _NOMINAL_GAINS[self.config_key] = g
        if _NOMINAL_GAINS[self.config_key] is not None:
            out.append(_NOMINAL_GAINS[self.config_key])
        return out

    def gains_for(self, scenario: dict, retune: bool = False) -> tuple[float, float]:
        """The tuned constant gains of ``scenario`` (tuned once, then cached; ``retune``
        tunes again whatever the cache holds)."""
        from .tuning import tune_constant

        key = self.cache_key(scenario)
        if retune or key not in _ORACLE_CACHE:
            r = tune_constant(scenario, seed=self.seed, rollout=self.tuning_rollout(),
                              candidates=self.candidates_for(scenario))  # fmt: skip
            if not r["success"]:
                raise RuntimeError(f"box-oracle: no in-band gains for scenario {scenario}")
            _ORACLE_CACHE[key] = (r["gains"]["k1r"], r["gains"]["k2r"])
        return _ORACLE_CACHE[key]

    def tune_many(self, scenarios: list[dict], workers: int | None = None,
                  mapper=None, strict: bool = True) -> list[tuple | None]:  # fmt: skip
        """:meth:`gains_for` (re-tuned) of every scenario, over ``workers`` processes
        (default: the CPU count; 1: this process). The results equal the serial ones: each
        tuning is deterministic given its scenario, seed and configuration. ``mapper(fn,
        jobs)``, if given, maps the module-level ``fn`` over the jobs instead of this
        method's process pool (``fourws evaluate`` passes its Ray or process backend).
        ``strict=False``: a scenario without in-band gains gives None (nothing cached)
        instead of the RuntimeError."""
        workers = os.cpu_count() or 1 if workers is None else workers
        jobs = [(self.env_id, self.tuning_kwargs, sc, self.seed, strict, self.candidates_for(sc))
                for sc in scenarios]  # fmt: skip
        if (workers <= 1 or len(scenarios) <= 1) and mapper is None:
            out = [_tune_one(job) for job in jobs]
        elif mapper is not None:
            out = list(mapper(_tune_one, jobs))
        else:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            ctx = multiprocessing.get_context("forkserver")
            with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=ctx) as pool:
                out = list(pool.map(_tune_one, jobs))
        for sc, g in zip(scenarios, out, strict=True):
            if g is not None:
                _ORACLE_CACHE[self.cache_key(sc)] = g
        return out

    def episode_gains(self) -> tuple[float, float]:
        """The constant gains of this env's episode (its scenario's, :meth:`gains_for`)."""
        return self.gains_for(self._env.scenario)

    def gains(self, obs):
        k1r, k2r = self.episode_gains()
        shape = obs.shape[:-1]
        return np.full(shape, k1r), np.full(shape, k2r)


_ROLLOUTS: dict[str, object] = {}  # a worker process's tuning rollouts, by configuration


def _tune_one(job) -> tuple[float, float] | None:
    """One oracle tuning in a worker process (:meth:`BoxOraclePolicy.tune_many`): the gains,
    or (not ``strict``) None where no gains keep the band."""
    from .tuning import TuningRollout, tune_constant

    env_id, kwargs, scenario, seed, *rest = job
    strict = rest[0] if rest else True
    candidates = rest[1] if len(rest) > 1 else ()
    key = repr((env_id, sorted(kwargs.items())))
    if key not in _ROLLOUTS:
        _ROLLOUTS[key] = TuningRollout(env_id=env_id, **kwargs)
    r = tune_constant(scenario, seed=seed, rollout=_ROLLOUTS[key], candidates=candidates)
    if not r["success"] and not strict:
        return None
    if not r["success"]:
        raise RuntimeError(f"box-oracle: no in-band gains for scenario {scenario}")
    return (r["gains"]["k1r"], r["gains"]["k2r"])


def scenario_key(scenario: dict) -> tuple:
    """A scenario as the oracle cache keys it (sorted (name, float value) pairs)."""
    return tuple((k, float(v)) for k, v in sorted(scenario.items()))



def oracle_cache_get(key: tuple) -> tuple[float, float] | None:
    """The oracle gains cached under ``key`` (:meth:`BoxOraclePolicy.cache_key`), or None."""
    return _ORACLE_CACHE.get(key)


def oracle_cache_put(items) -> None:
    """Cache the oracle gains of ``items``: (key, (k1r, k2r)) pairs (gains tuned elsewhere,
    e.g. in the worker processes of an evaluation)."""
    for key, gains in items:
        _ORACLE_CACHE[key] = (float(gains[0]), float(gains[1]))


def _env_id(env) -> str:
    """The registered id of ``env``'s scenario (its curve id for the curve)."""
    from fourws_gym.envs import ENVS

    name = type(env).scenario_class.name
    return next(i for i, (sc, kw) in ENVS.items() if sc == name and not kw)


def _tuning_kwargs(cfg: EnvConfig) -> dict:
    """The env arguments a tuning rollout needs to reproduce ``cfg``'s plant and task (its
    path buffer sized for any scenario of the randomised ranges)."""
    # (observe_mu: constant gains act without reading the observation)
    skip = {"action_mode", "k1r_range", "k2r_range", "randomize", "speed", "radius", "mu",
            "direction", "radius_range", "observe_mu"}  # fmt: skip
    flat = cfg.flat()
    kw = {k: v for k, v in flat.items() if k not in skip}
    if "radius_range" in flat:
        r_max = max(flat["radius_range"][1], flat["radius"])
        kw["radius_range"] = (flat["radius_range"][0], r_max)
    return dict(kw, randomize=True)


def _oracle_tuning_kwargs(cfg: EnvConfig, plant: dict | None = None) -> dict:
    """The oracle's tuning rollout arguments for an env of configuration ``cfg``
    (:func:`_tuning_kwargs`), with the plant fields replaced by ``plant`` if given."""
    kw = _tuning_kwargs(cfg)
    if plant is not None:
        reference = EnvConfig().flat()
        kw = kw | {k: reference[k] for k in PLANT_FIELDS} | dict(plant)
    # params carries its own tyres: pass one of the two (the env refuses both)
    kw.pop("params") if kw.get("params") is None else kw.pop("tire")
    return kw


def default_oracle_key() -> str:
    """The cache key of the oracle's tuning configuration for a default curve env (that of
    ``BoxOraclePolicy(gym.make("FourWS-CurveRandom-v0"))``)."""
    from fourws_gym.envs.curve import CurveScenario

    cfg = EnvConfig.from_kwargs(CurveScenario.course_config, CurveScenario.random_config)
    return repr(("FourWS-Curve-v0", sorted(_oracle_tuning_kwargs(cfg).items())))


def load_shipped_oracle() -> None:
    """Seed the cache with the shipped oracle gains (tuned for the default configuration);
    once per process."""
    path = _shipped("box-oracle")
    if getattr(load_shipped_oracle, "done", False) or not path.exists():
        return
    data = json.loads(path.read_text())
    key = default_oracle_key()
    for entry in data["scenarios"]:
        sk = scenario_key(entry["scenario"])
        _ORACLE_CACHE.setdefault((key, sk, int(data["seed"])), (entry["k1r"], entry["k2r"]))
    load_shipped_oracle.done = True

