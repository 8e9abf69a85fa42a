"""Run independent tasks over worker processes or Ray tasks, results in the tasks' order.

:class:`Workers` (and :func:`ordered_map`, one call's worth of it) is the one place where the
``fourws`` commands fan work out (``fourws evaluate`` / ``compare`` episodes, the
box-oracle's tunings inside them):

- ``workers <= 1`` (or a single task): in this process, one task after the other;
- backend ``process``: a :class:`concurrent.futures.ProcessPoolExecutor` of ``workers``
  processes started by ``forkserver``; the modules named in ``preload`` are imported once
  by the fork server (when this process starts it) and inherited by every worker, instead
  of being imported by each (torch with stable-baselines3 takes 10-60 s here); the numba
  caches on disk are shared;
- backend ``ray``: the same function as Ray tasks on a local Ray instance of ``workers``
  CPUs (started here and shut down after, unless one is already running);
- ``auto``: ``ray`` when Ray can be imported, else ``process``.

The task function must be a module-level function (both backends pickle it by name) whose
result depends on its task only (and that sets torch's thread count if it uses torch); the
results are then those of the serial run. Tasks are
submitted in the order of ``costs`` (largest first, for the load balance) and returned in
the tasks' order.

Worker processes die with this process: each ignores SIGINT (Ctrl-C interrupts this
process, which stops them) and runs a thread that waits on this process's pid file
descriptor (``os.pidfd_open``; where there is none, it polls the pid) and ends the worker
the moment this process is gone, even after a SIGKILL; on Linux the worker also asks
for SIGKILL when its own parent, the fork server, dies (``prctl(PR_SET_PDEATHSIG)``).
When :class:`Workers` is left by an exception (KeyboardInterrupt included), its workers
are killed at once instead of finishing their tasks. Ctrl-C and SIGTERM are held while
workers start (:func:`~experiments.checks.signals_held`), so that each worker is known,
and stopped, whenever the signal comes. A worker that dies (killed, out of
memory) ends the map in :class:`~experiments.checks.CommandFailed`, one line naming how.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from experiments.checks import CommandFailed, signals_held, usage_error

BACKENDS = ("auto", "process", "ray")



def _ray():
    """The ray module, or None where Ray is not installed. A folder named ``ray`` on the path
    (Ray's own temporary folder /tmp/ray, for a script run from /tmp) imports as an empty
    namespace package: that is not Ray."""
    try:
        import ray
    except ImportError:
        return None
    return ray if hasattr(ray, "init") and hasattr(ray, "remote") else None


def resolve_backend(backend: str) -> str:
    """``process`` or ``ray`` for ``backend`` (:data:`BACKENDS`); usage error if ``ray`` is
    asked for and Ray cannot be imported."""
    if backend not in BACKENDS:
        usage_error(f"--backend {backend!r}: must be one of {', '.join(BACKENDS)}")
    if backend == "auto":
        return "ray" if _ray() is not None else "process"
    if backend == "ray" and _ray() is None:
        usage_error("--backend ray: Ray is not installed (pip install 'fourws-gym[ray]'); "
                    "--backend process runs the same tasks over worker processes")  # fmt: skip
    return backend


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, dead but not yet reaped, does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def _watch_parent(pid: int) -> None:
    """End this process as soon as the process ``pid`` is gone."""
    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:
        os._exit(1)
    except (AttributeError, OSError):  # no pidfd (not Linux >= 5.3): poll
        fd = None
    if fd is not None:
        import select

        select.select([fd], [], [])  # readable once the process has ended
    else:
        while _alive(pid):
            time.sleep(0.5)
    os._exit(1)


def _worker_init(parent: int) -> None:
    """Initializer of every worker process (see the module docstring)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):  # not Linux
        pass
    if not _alive(parent):
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), name="fourws-parent-watch",
                     daemon=True).start()  # fmt: skip


def _start_forkserver() -> None:
    """Start the fork server (if it does not run yet) with SIGINT ignored, a disposition it
    and every worker it forks inherit from birth: Ctrl-C, sent to the whole process group,
    interrupts this process alone (which stops the workers), not a worker in its first
    instants, before :func:`_worker_init` runs."""
    from multiprocessing import forkserver

    if threading.current_thread() is not threading.main_thread():
        forkserver.ensure_running()
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        forkserver.ensure_running()
    finally:
        signal.signal(signal.SIGINT, old)


def _describe(code: int | None) -> str:
    if code is None:
        return "still running"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit status {code}"


def default_workers() -> int:
    """The default worker count: the CPU count."""
    return os.cpu_count() or 1


class Workers:
    """``workers`` worker processes or Ray tasks (``backend``: :data:`BACKENDS`), started on
    the first :meth:`map` of more than one task and stopped when the ``with`` block ends, so
    that one evaluation's stages share them (each worker process imports the project once)."""

    def __init__(self, workers: int, backend: str = "process", preload: Sequence[str] = ()):
        self.workers = workers
        self.preload = list(preload)
        self.backend = resolve_backend(backend) if workers > 1 else "serial"
        self._pool = None
        self._ray = None
        self._procs: list = []  # the pool's worker processes

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if self._pool is not None:
            if exc_type is None:
                self._pool.shutdown()
            else:
                self._kill()
            self._pool = None
        if self._ray is not None:
            self._ray.shutdown()
            self._ray = None

    def map(self, fn: Callable[[Any], Any], tasks: Sequence[Any],
            costs: Sequence[float] | None = None) -> list:  # fmt: skip
        """``[fn(t) for t in tasks]``, the tasks submitted largest ``costs`` first."""
        tasks = list(tasks)
        if self.workers <= 1 or len(tasks) <= 1:
            return [fn(t) for t in tasks]
        order = sorted(range(len(tasks)), key=lambda i: -(costs[i] if costs else 0.0))
        if self.backend == "ray":
            ray = _ray()
            if self._ray is None and not ray.is_initialized():
                try:
                    ray.init(num_cpus=self.workers, include_dashboard=False,
                             log_to_driver=False, logging_level="ERROR")  # fmt: skip
                except ValueError:  # a running cluster (RAY_ADDRESS, or one on this machine),
                    ray.init(log_to_driver=False, logging_level="ERROR")  # which has its CPUs
                self._ray = ray  # started or joined here: left here
            remote = ray.remote(num_cpus=1)(fn)
            refs = {i: remote.remote(tasks[i]) for i in order}
            return [ray.get(refs[i]) for i in range(len(tasks))]
        with signals_held():  # (the workers start in the first submits)
            if self._pool is None:
                import multiprocessing
                from concurrent.futures import ProcessPoolExecutor

                ctx = multiprocessing.get_context("forkserver")
                if self.preload:  # takes effect if the fork server is not running yet
                    ctx.set_forkserver_preload(self.preload)
                self._before = set(multiprocessing.active_children())
                _start_forkserver()
                self._pool = ProcessPoolExecutor(self.workers, mp_context=ctx,
                                                 initializer=_worker_init,
                                                 initargs=(os.getpid(),))  # fmt: skip
            futures = {i: self._pool.submit(fn, tasks[i]) for i in order}
            self._note_workers()
        try:
            return [futures[i].result() for i in range(len(tasks))]
        except BrokenProcessPool:
            codes = {p: p.exitcode for p in self._procs}  # before the pool's own SIGTERMs
            self._kill()
            self._pool = None
            dead = [p for p, c in codes.items() if c is not None and c != -signal.SIGTERM]
            dead = dead or [p for p in self._procs if p.exitcode is not None]
            how = ", ".join(f"pid {p.pid}: {_describe(p.exitcode)}" for p in dead)
            raise CommandFailed(
                f"a worker process died ({how or 'no exit status'}) before its task ended; "
                "the results are incomplete and nothing was written (run again; --workers 1 "
                "runs every task in this process)"
            ) from None

    def _note_workers(self) -> None:
        """Remember the pool's worker processes (started as tasks are submitted)."""
        import multiprocessing

        for p in multiprocessing.active_children():
            if p not in self._before and p not in self._procs:
                self._procs.append(p)

    def _kill(self) -> None:
        """Stop the pool now: its queued tasks cancelled, its workers killed."""
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._note_workers()
        for p in self._procs:
            if p.exitcode is None:
                p.kill()
        for p in self._procs:
            p.join(5)


def ordered_map(
    fn: Callable[[Any], Any],
    tasks: Sequence[Any],
    workers: int,
    backend: str = "process",
    costs: Sequence[float] | None = None,
) -> list:
    """``[fn(t) for t in tasks]`` over ``workers`` processes or Ray tasks started for this
    call (:class:`Workers`)."""
    with Workers(workers, backend) as w:
        return w.map(fn, tasks, costs)
