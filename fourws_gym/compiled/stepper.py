"""The stepper: which compiled entry steps an env's cars, chosen once per env.

A :class:`Stepper` holds one env's entries, each in the form that fits its vehicle and this
machine:

- the Magic Formula form of an entry where :func:`fourws_gym.kernel.magic_formula_only`
  holds (compiled without the other models' and tyres' code), else the generic one; on such
  a vehicle the two give the same bits (``tests/test_env.py``);
- the ahead-of-time compiled form where the install built one for this process
  (:func:`fourws_gym.compiled.aot.entry`: the same bits), else numba's dispatcher, which
  compiles on its first call;
- for a vector env, the SIMD blocks (:func:`fourws_gym.kernel.step_block`) on one thread or
  several, or the cars one by one.

It also compiles ahead (:meth:`Stepper.compile`), answers which entries would still compile
(:meth:`Stepper.pending`), prints the first-compile notices, sets numba's thread count for
its threaded entry, and pickles without its entries (an ahead-of-time compiled function does
not pickle: they are chosen anew). :func:`build_path` and :func:`integrate` are the course
builder's and :func:`fourws_gym.simulate`'s entries.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np
from numba.core.dispatcher import Dispatcher

from .. import kernel as K
from ..envs import path, task
from . import aot, cache

#: The entries with a Magic Formula form, by part: (generic, Magic Formula form).
_FORMS = {
    "reset": (task.env_step_info, task.env_step_info_mf),
    "rollout": (task.env_run, task.env_run_mf),
    "cars": (task.env_step_batch, task.env_step_batch_mf),
}
#: What each part's first compile is called in its notice, and about how long it takes (s).
_NOTICE = {"reset": ("the env's step", 20), "simd": ("the vector env's SIMD step", 10),
           "cars": ("the vector env's step", 20)}  # fmt: skip

is_compiled = cache.is_compiled
quiet = cache.quiet
status = aot.status


def build_path(PATH, SB, KB, ds) -> int:
    """:func:`fourws_gym.envs.path.build_path` (ahead-of-time compiled where built): sample
    the course of breakpoints ``SB``, ``KB`` into ``PATH``; returns the number of samples."""
    return aot.entry(path.build_path)(PATH, SB, KB, ds)


def integrate(*args) -> None:
    """:func:`fourws_gym.kernel.integrate` (ahead-of-time compiled where built)."""
    aot.entry(K.integrate)(*args)


def _compile(entry, *args) -> None:
    """Compile ``entry`` for the types of ``args`` (or load it from numba's cache), as a
    call with them would, without running it; an ahead-of-time compiled entry has nothing
    left to compile."""
    if isinstance(entry, Dispatcher):
        entry.compile(tuple(numba.typeof(a) for a in args))


class Stepper:
    """The compiled entries of one env's cars: configuration ``C``, vehicle ``P``, rows ``BB``
    (N, N_B), course arrays ``PATHS`` (N, N_ROWS, capacity), work arrays ``W``, ``out`` and
    observations ``OBS`` (N, N_OBS) (the env's buffers, stepped in place).

    :attr:`car` steps (or with ``reset`` observes) one car and returns its info block;
    :attr:`rollout` runs one car under a constant action. With ``cars`` (a vector env),
    :meth:`step_cars` steps every car: ``simd`` True runs the SIMD blocks (Model III, Magic
    Formula tyres, n_newton=1: :func:`fourws_gym.kernel.batch_supported`), False one car at
    a time, None (default) the SIMD blocks where they apply and there are at least BLOCK / 2
    cars (a block's lanes cost about as much as two cars stepped one by one) or
    ``num_threads`` > 1. ``num_threads`` > 1 shares the blocks out over that many threads:
    with the ahead-of-time compiled step, which releases the GIL, each thread steps a
    contiguous run of blocks (this thread and ``num_threads - 1`` of a thread pool);
    without it, numba's threaded entry (at most ``numba.config.NUMBA_NUM_THREADS`` threads),
    with numba's thread count set for each call. ``vehicle`` describes the vehicle in the
    errors (simd=True where the blocks do not apply)."""

    def __init__(self, C, P, BB, PATHS, W, out, OBS, *, cars: bool = False,
                 simd: bool | None = None, num_threads: int = 1, vehicle: str = ""):  # fmt: skip
        self.C, self.P, self.BB, self.PATHS, self.W, self.out, self.OBS = (
            C, P, BB, PATHS, W, out, OBS
        )  # fmt: skip
        self.cars = cars
        self.num_threads = num_threads
        self.simd = self._simd_for(simd, num_threads, vehicle) if cars else False
        self._select()
        cache.first_compile_notice(self.car, *_NOTICE["reset"])
        if cars:
            cache.first_compile_notice(self._batch, *_NOTICE[self.batch_part])

    @property
    def batch_part(self) -> str:
        """The part that steps the cars: ``"simd"`` (the SIMD blocks) or ``"cars"``."""
        return "simd" if self.simd else "cars"

    def _simd_for(self, simd, num_threads, vehicle) -> bool:
        """Whether the cars run in the SIMD kernel's blocks (allocated here), or one by one."""
        supported = K.batch_supported(int(self.C[task.C_MODEL]), self.P)
        if simd and not supported:
            raise ValueError("simd=True runs Model III with Magic Formula tyres on both axles "
                             f"and n_newton=1; this env has {vehicle}")  # fmt: skip
        if simd is None:
            simd = supported and (self.BB.shape[0] >= K.BLOCK // 2 or num_threads > 1)
        if num_threads > 1 and not simd:
            raise ValueError(
                f"num_threads={num_threads} needs the SIMD path (simd=True: Model III, Magic "
                "Formula tyres, n_newton=1); this env runs its cars one by one"
            )
        if simd:
            n_blocks = -(-self.BB.shape[0] // K.BLOCK)
            self.ZZ = np.zeros((n_blocks, K.BLOCK_LEN))
            for name, value in (("U", K.IDLE_U), ("mu", K.IDLE_MU)):  # the unused lanes
                self.ZZ[:, K.BLOCK_ROW[name] : K.BLOCK_ROW[name] + K.BLOCK] = value
            self.OUTS = np.zeros((n_blocks, K.N_OUT))
        return bool(simd)

    def _form(self, part: str):
        generic, mf = _FORMS[part]
        return aot.entry(mf if K.magic_formula_only(int(self.C[task.C_MODEL]), self.P)
                         else generic)  # fmt: skip

    def _select(self) -> None:
        """Choose the entries (at construction and after unpickling)."""
        self.car = self._form("reset")
        self.rollout = self._form("rollout")
        self._batch = self._pool = self._parts = None
        self._splits: dict[int, list] = {}
        self._threads = False
        if not self.cars:
            return
        if not self.simd:
            self._batch = self._form("cars")
            return
        self._batch = aot.entry(task.env_step_blocks)
        if self.num_threads == 1:
            return
        if self._batch is task.env_step_blocks:  # (no ahead-of-time build: numba's threads)
            self._batch, self._threads = task.env_step_blocks_threads, True
            return
        n_threads = min(self.num_threads, self.ZZ.shape[0])
        if n_threads == 1:
            return
        self._even = -(-self.ZZ.shape[0] // n_threads)  # (this thread's blocks, no held car)
        self._parts = self._runs(self._even, n_threads)
        self._pool = ThreadPoolExecutor(n_threads - 1)
        self._cost = {"block": None, "held": None}  # s per block of the step, per held car

    def _runs(self, first: int, n_threads: int) -> list:
        """Each thread's run of blocks, ``(arguments, lo, hi)`` with its cars lo .. hi - 1:
        this thread's the first ``first`` blocks, the others' the rest, shared out evenly
        (built once per ``first``)."""
        runs = self._splits.get(first)
        if runs is None:
            n_blocks, n = self.ZZ.shape[0], self.BB.shape[0]
            rest = np.array_split(np.arange(first, n_blocks), n_threads - 1)
            runs = []
            for b0, b1 in [(0, first), *((int(r[0]), int(r[-1]) + 1) for r in rest if len(r))]:
                lo, hi = b0 * K.BLOCK, min(b1 * K.BLOCK, n)
                args = (self.BB[lo:hi], self.C, self.PATHS[lo:hi], self.P, self.ZZ[b0:b1],
                        self.OUTS[b0:b1], self.OBS[lo:hi])  # fmt: skip
                runs.append((args, lo, hi))
            self._splits[first] = runs
        return runs

    def _first(self, held: int) -> int:
        """This thread's share of the blocks when it also has ``held`` cars' work to do
        meanwhile: all threads then end together, by the running costs of a block and of a
        held car's work (each taken as one block's until measured)."""
        n_blocks, n_threads = self.ZZ.shape[0], len(self._parts)
        block, car = self._cost["block"], self._cost["held"]
        work = held * (car / block if block and car else 1.0)  # (in blocks)
        return min(max(math.ceil((n_blocks - (n_threads - 1) * work) / n_threads), 0),
                   n_blocks)  # fmt: skip

    def direct_car(self, B, PATH, obs):
        """The single car's step (:attr:`car`) as a plain callable for the row ``B``, course
        ``PATH`` and observation ``obs`` of car 0 with this stepper's buffers: the
        ahead-of-time function itself; for numba's dispatcher, the entry point of the machine
        code it compiled for these argument types (the wrapper the dispatcher calls, without
        its typing of every argument on every call), or the dispatcher itself where it has
        not compiled them yet. The caller passes arguments of these types alone."""
        entry = self.car
        if not isinstance(entry, Dispatcher):
            return entry
        args = (B, self.C, PATH, self.P, self.W, self.out, obs, 0.0, 0.0, False)
        compiled = entry.overloads.get(tuple(numba.typeof(a) for a in args))
        return entry if compiled is None else compiled.entry_point

    def step_cars(self, ACT, HOLD, INFO, meanwhile=None) -> None:
        """One control period of every car under the actions ``ACT`` (N, 2), but the held
        cars (``HOLD`` (N,), bool): their rows, course arrays and observations are neither
        read nor written. Each stepped car's info block goes to its column of ``INFO``
        (len(INFO_FIELDS), N) too (a held car's is left as it is). C-ordered arrays of
        float64 (ACT, INFO) and bool (the ahead-of-time form reads them as that, unchecked).

        ``meanwhile()``, if given, may write the held cars' rows, course arrays and
        observations (the vector env restarts them in it): with several threads it runs on
        this thread after this thread's blocks, while the other threads step theirs, this
        thread taking fewer blocks to make up for it (the blocks' split does not change a
        bit: a car's arithmetic is that of its lane); with one thread, before the step.
        (After, not before, this thread's blocks: ``meanwhile`` holds the GIL, which the
        pool's threads need to start their compiled step; this thread's compiled step
        releases it at once.)"""
        if self._parts is None:
            if meanwhile is not None:
                meanwhile()
            if not self.simd:
                self._batch(self.BB, self.C, self.PATHS, self.P, self.W, self.out, self.OBS,
                            ACT, HOLD, INFO, 0)  # fmt: skip
            elif not self._threads:
                self._batch(self.BB, self.C, self.PATHS, self.P, self.ZZ, self.OUTS, self.OBS,
                            ACT, HOLD, INFO, 0)  # fmt: skip
            else:  # (numba's thread count is per calling thread: set for this call)
                before = numba.get_num_threads()
                numba.set_num_threads(min(self.num_threads, numba.config.NUMBA_NUM_THREADS))
                try:
                    self._batch(self.BB, self.C, self.PATHS, self.P, self.ZZ, self.OUTS,
                                self.OBS, ACT, HOLD, INFO, 0, self.num_threads)  # fmt: skip
                finally:
                    numba.set_num_threads(before)
            return
        # each thread its blocks (the ahead-of-time entry releases the GIL)
        held = int(np.count_nonzero(HOLD)) if meanwhile is not None else 0
        first = self._first(held) if held else self._even
        (own, lo, hi), *rest = self._runs(first, len(self._parts))
        runs = [self._pool.submit(self._batch, *r, ACT[a:b], HOLD[a:b], INFO, a)
                for r, a, b in rest]  # fmt: skip
        try:
            t0 = time.perf_counter()
            if hi > lo:
                self._batch(*own, ACT[lo:hi], HOLD[lo:hi], INFO, lo)
            t1 = time.perf_counter()
            if meanwhile is not None:
                meanwhile()
            t2 = time.perf_counter()
        finally:
            for run in runs:
                run.result()
        cost = self._cost
        for key, spent, count in (("block", t1 - t0, first), ("held", t2 - t1, held)):
            if count:
                c = spent / count
                cost[key] = c if cost[key] is None else 0.8 * cost[key] + 0.2 * c

    def entries(self, rollout: bool = False) -> dict:
        """The compiled entries this stepper runs, by part: ``"reset"`` (a car's reset and
        step, :attr:`car`), for a vector env ``"simd"`` or ``"cars"`` (:meth:`step_cars`)
        and, with ``rollout``, ``"rollout"`` (:attr:`rollout`)."""
        out = {"reset": self.car}
        if self.cars:
            out[self.batch_part] = self._batch
        if rollout:
            out["rollout"] = self.rollout
        return out

    def pending(self, rollout: bool = False) -> dict:
        """The entries of :meth:`entries` that would compile on their first call (no machine
        code in this process, nor in numba's cache, nor ahead of time)."""
        return {k: e for k, e in self.entries(rollout).items() if not is_compiled(e)}

    def compile(self, *parts: str) -> None:
        """Compile the entries of ``parts`` (of :meth:`entries`' keys, with ``"rollout"``;
        none: ``"reset"``) for this machine now, or load them from numba's cache, without
        driving a car (a no-op once done)."""
        car = (self.BB[0], self.C, self.PATHS[0], self.P, self.W, self.out, self.OBS[0], 0.0,
               0.0)  # fmt: skip
        known = set(self.entries(rollout=True))
        for part in parts or ("reset",):
            if part not in known:
                raise ValueError(f"part must be one of {sorted(known)}, got {part!r}")
            if part == "reset":
                _compile(self.car, *car, True)
            elif part == "rollout":
                _compile(self.rollout, *car, 1)
            else:
                a = np.zeros((self.BB.shape[0], 2))
                h = np.zeros(self.BB.shape[0], dtype=bool)
                info = np.zeros((task.B_INFO_END - task.B_INFO, self.BB.shape[0]))
                args = (self.BB, self.C, self.PATHS, self.P)
                if not self.simd:
                    _compile(self._batch, *args, self.W, self.out, self.OBS, a, h, info, 0)
                else:
                    extra = (self.num_threads,) if self._threads else ()
                    _compile(self._batch, *args, self.ZZ, self.OUTS, self.OBS, a, h, info, 0,
                             *extra)  # fmt: skip

    def close(self) -> None:
        """Shut the thread pool down (where there is one)."""
        if self._pool is not None:
            self._pool.shutdown()

    def __getstate__(self):
        state = self.__dict__.copy()
        for name in ("car", "rollout", "_batch", "_pool", "_parts", "_splits"):
            del state[name]
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._select()
