"""Native vector env of every scenario: N cars stepped by one call of the batched kernel.

``gym.make_vec(env_id, num_envs=N, vectorization_mode="vector_entry_point")`` for every
registered id. Observations, rewards and flags equal those of N single envs (tested against
``SyncVectorEnv``); sub-env i is seeded with ``seed + i`` like Gymnasium's vector envs.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..checks import boolean, integer
from . import task
from .base import (
    INFO_AT,
    CarBuffers,
    FourWSEnv,
    batch_info,
    make_config,
    observation_space,
)

#: the reward's and the flags' rows of the info block's columns (:func:`base.batch_info`)
_REWARD, _TERM, _TRUNC = INFO_AT["reward"], INFO_AT["terminated"], INFO_AT["truncated"]


class FourWSVectorEnv(VectorEnv):
    """N independent cars of one scenario (see its single env, e.g.
    :class:`~fourws_gym.envs.curve.FourWSCurveEnv`, for the task).

    Autoreset follows Gymnasium's ``AutoresetMode.NEXT_STEP`` (the default): the step after
    an episode ends resets that car and returns its first observation with reward 0.
    ``autoreset_mode="same_step"`` resets within the ending step instead and puts the last
    observation in ``info["final_obs"]`` (what stable-baselines3's VecEnv expects).

    ``info`` has the single env's keys (:func:`fourws_gym.envs.base.step_info`) as arrays
    over the cars (``termination`` as the reason's code, an index into ``task.REASONS``),
    the episode statistics so far included.

    The cars run side by side in SIMD lanes (:func:`fourws_gym.kernel.step_block`, blocks of
    ``kernel.BLOCK`` = 32 cars) for Model III with Magic Formula tyres and one Newton step,
    the default of every registered id, with the same results, bit for bit, as one car at a
    time (``simd=False``, which every other configuration takes). ``simd=None`` (default)
    takes the SIMD path where it applies and the env has at least BLOCK / 2 cars (or
    ``num_threads`` > 1): a block's lanes cost about as much as two cars stepped one by one.
    ``num_threads`` > 1 shares the blocks out over that many threads, the same results
    again (:class:`fourws_gym.compiled.stepper.Stepper` chooses the entries: with the
    install's ahead-of-time compiled step, which releases the GIL, each thread steps a
    contiguous run of blocks; without it, numba's threaded entry, at most
    ``numba.config.NUMBA_NUM_THREADS`` threads, the CPU count by default, which compiles on
    first use).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}
    env_class: type[FourWSEnv] = FourWSEnv

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
        scenario: str | None = None,
        config=None,
        num_threads: int = 1,
        simd: bool | None = None,
        **kwargs,
    ):
        num_envs = integer("num_envs", num_envs, 1)
        num_threads = integer("num_threads", num_threads, 1)
        if simd is not None:
            boolean("simd", simd)
        if max_episode_steps is not None and (
            not isinstance(max_episode_steps, int) or max_episode_steps < 1
        ):
            raise ValueError(
                f"max_episode_steps must be a positive integer, got {max_episode_steps!r}"
            )
        if render_mode is not None:
            raise ValueError("the vector env does not render; render a single env")
        modes = {"next_step": AutoresetMode.NEXT_STEP, "same_step": AutoresetMode.SAME_STEP}
        mode = modes.get(autoreset_mode, autoreset_mode)
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(
                f"autoreset_mode must be 'next_step' or 'same_step', got {autoreset_mode!r}"
            )
        env_class = _env_class(scenario, self.env_class)
        sc = env_class.scenario_class
        self.metadata = dict(self.metadata, autoreset_mode=mode)
        self.num_envs = num_envs
        self.max_episode_steps = max_episode_steps
        self.render_mode = None
        self.config = cfg = make_config(sc, config, kwargs)
        self.params = cfg.vehicle.build()
        self._scn = sc(cfg, self.params)
        p = self.params
        vehicle = (f"model {cfg.vehicle.model!r}, tyres {type(p.tire_front).__name__} / "
                   f"{type(p.tire_rear).__name__} (fast_paths: {p.tire_front.fast_paths} / "
                   f"{p.tire_rear.fast_paths}), n_newton {cfg.vehicle.n_newton}")  # fmt: skip
        self._buf = buf = CarBuffers(self._scn, num_envs, cars=True, simd=simd,
                                     num_threads=num_threads, vehicle=vehicle)  # fmt: skip
        self._stepper = buf.stepper
        self._BB, self._PATHS, self._OBS = buf.BB, buf.PATHS, buf.OBS
        self.num_threads = num_threads
        self._steps = np.zeros(num_envs, dtype=np.int64)
        self._act = np.zeros((num_envs, 2))  # (the actions, as the compiled step reads them)
        self._needs_reset = np.zeros(num_envs, dtype=bool)  # (the cars the next step holds)
        self._was_reset = False
        self._rngs = [seeding.np_random(None)[0] for _ in range(num_envs)]
        self.single_action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.single_observation_space = observation_space()
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)

    @property
    def stepper(self):
        """The :class:`~fourws_gym.compiled.stepper.Stepper` that steps the cars (its
        :meth:`~fourws_gym.compiled.stepper.Stepper.step_cars` is the compiled part of
        :meth:`step`; ``benchmarks/bench_env.py`` times the rest around it)."""
        return self._stepper

    @property
    def simd(self) -> bool:
        """Whether the cars run in the SIMD kernel's blocks (else one by one)."""
        return self._stepper.simd

    def close_extras(self, **kwargs):
        self._stepper.close()

    def _reset_car(self, i, scenario=None):
        self._buf.reset_car(i, self._scn.draw(self._rngs[i]) if scenario is None else scenario)
        self._steps[i] = 0

    def _reset_cars(self, idx: list) -> None:
        for i in idx:
            self._reset_car(i)

    def _scenario_options(self, options) -> list:
        """Each car's reset options from ``options={"scenarios": [...]}`` (None: none)."""
        n = self.num_envs
        if not options:
            return [None] * n
        if not isinstance(options, dict):
            raise TypeError(f"options must be a dict, got {type(options).__name__}")
        if set(options) != {"scenarios"}:
            raise ValueError(
                "the vector env's reset options are {'scenarios': [one dict of single-env "
                f"reset options, or None, per car]}}; got key(s) {', '.join(map(str, options))}"
            )
        per_car = options["scenarios"]
        if not isinstance(per_car, list | tuple) or len(per_car) != n:
            raise ValueError(
                f"options['scenarios'] must be a list of {n} entries (one per car), got "
                f"{per_car!r}"[:200]
            )
        for k, o in enumerate(per_car):
            if o is not None and not isinstance(o, dict):
                raise TypeError(f"options['scenarios'][{k}] must be a dict or None, got {o!r}")
        return list(per_car)

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        """Reset every car (car i seeded with ``seed + i``, or ``seed[i]``). ``options``
        may set each car's scenario as the single env's ``reset(options=...)`` does:
        ``{"scenarios": [dict or None, ...]}``, one entry per car, for this reset only
        (later episodes draw theirs)."""
        per_car = self._scenario_options(options)
        if seed is not None:
            if isinstance(seed, int | np.integer) and not isinstance(seed, bool):
                seeds = [int(seed) + i for i in range(self.num_envs)]
            elif isinstance(seed, list | tuple) and all(
                s is None or (isinstance(s, int | np.integer) and not isinstance(s, bool))
                for s in seed
            ):
                seeds = list(seed)
            else:
                raise TypeError(
                    f"seed must be an integer or a list of integers (or None), got {seed!r}"
                )
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed list must have {self.num_envs} entries, got {len(seeds)}")
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        drawn = [self._scn.draw(rng) for rng in self._rngs]  # (all checked before any reset)
        scenarios = [sc if o is None else self._scn.from_options(sc, o)
                     for sc, o in zip(drawn, per_car, strict=True)]  # fmt: skip
        for i, scenario in enumerate(scenarios):
            self._reset_car(i, scenario)
        self._needs_reset[:] = False
        self._was_reset = True
        return self._OBS.copy(), {}

    def compile(self, reset: bool = True) -> None:
        """Compile the env's step (its SIMD or car-by-car entry) and, with ``reset``, the
        cars' reset (the single env's entry) for this machine now, or load them from numba's
        cache, without driving a car: :meth:`FourWSEnv.compile`'s."""
        stepper = self._stepper
        stepper.compile(*(("reset",) if reset else ()), stepper.batch_part)

    def compiled_entries(self) -> dict:
        """The compiled entries this env runs, by part: ``"reset"`` (the cars' reset, the
        single env's entry) and ``"simd"`` or ``"cars"`` (the batched step, through the SIMD
        kernel or car by car) (:meth:`fourws_gym.compiled.stepper.Stepper.entries`)."""
        return self._stepper.entries()

    def pending_compiles(self) -> dict:
        """The entries of :meth:`compiled_entries` that would compile on their first call:
        the evaluation's compile plan."""
        return self._stepper.pending()

    def step(self, actions):
        if not self._was_reset:
            raise gym.error.ResetNeeded("step() called before reset(); call reset() first")
        raw = np.asarray(actions)
        if raw.dtype.kind not in "fiu":
            raise ValueError(f"actions must be real numbers (float or int), got dtype {raw.dtype}")
        if raw.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {raw.shape}")
        # Any memory layout, byte order and real dtype, as the C-ordered float64 array the
        # compiled step reads (its ahead-of-time form reads the data as that, unchecked).
        a = self._act
        np.copyto(a, raw)
        if not np.all(np.isfinite(a)):
            raise ValueError("actions must be finite (got NaN or inf)")
        BB = self._BB
        same_step = self.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
        # NEXT_STEP: the cars whose episode ended last step are held (not stepped, their
        # action ignored) and restart now, on this thread while the others step the rest
        held = self._needs_reset
        idx = np.flatnonzero(held).tolist() if not same_step else []
        # the info block's columns, written by the compiled step: the info's arrays, the
        # rewards and the flags (a restarted car's: its reset row's info, reward 0, no flag)
        cols = np.empty((task.B_INFO_END - task.B_INFO, self.num_envs))
        self._stepper.step_cars(a, held, cols, (lambda: self._reset_cars(idx)) if idx else None)
        self._steps += 1
        if idx:
            self._steps[idx] = 0
            cols[:, idx] = BB[idx, task.B_INFO : task.B_INFO_END].T
        rewards = cols[_REWARD]
        terminated = cols[_TERM] > 0.5
        truncated = cols[_TRUNC] > 0.5
        if self.max_episode_steps is not None:
            truncated |= self._steps >= self.max_episode_steps  # as gymnasium's TimeLimit
        if idx:
            rewards[idx] = 0.0
            terminated[idx] = truncated[idx] = False
        done = terminated | truncated
        info = batch_info(cols)
        info["termination"] *= done
        obs = self._OBS.copy()
        if same_step:
            if np.any(done):
                info["final_obs"] = obs.copy()
                info["_final_obs"] = done.copy()
                for i in np.flatnonzero(done):
                    self._reset_car(i)
                obs = self._OBS.copy()
        else:
            self._needs_reset = done
        return obs, rewards, terminated, truncated, info

    @property
    def scenarios(self) -> dict[str, np.ndarray]:
        """Current speed U (m/s) and road friction mu of every car."""
        return {"speed": self._BB[:, task.B_U].copy(), "mu": self._BB[:, task.B_MU].copy()}

    @property
    def courses(self) -> list:
        """Each car's current course (:class:`fourws_gym.envs.course.Course`)."""
        return list(self._buf.courses)


def _env_class(scenario, default):
    """The single env class of a registered scenario name (its module under
    ``fourws_gym.envs``), or ``default``."""
    if scenario is None:
        return default
    import importlib

    from . import SCENARIO_MODULES

    if scenario not in SCENARIO_MODULES:
        raise ValueError(f"scenario must be one of {tuple(SCENARIO_MODULES)}, got {scenario!r}")
    module, cls = SCENARIO_MODULES[scenario].split(":")
    return getattr(importlib.import_module(module), cls)
