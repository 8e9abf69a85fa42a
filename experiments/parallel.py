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
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any

from experiments.checks import usage_error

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

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            self._pool.shutdown()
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
        if self._pool is None:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            ctx = multiprocessing.get_context("forkserver")
            if self.preload:  # takes effect if the fork server is not running yet
                ctx.set_forkserver_preload(self.preload)
            self._pool = ProcessPoolExecutor(self.workers, mp_context=ctx)
        futures = {i: self._pool.submit(fn, tasks[i]) for i in order}
        return [futures[i].result() for i in range(len(tasks))]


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
