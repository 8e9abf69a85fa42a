"""Timing loops shared by the benchmarks (no import of the package: a benchmark's child
process imports this beside the checkout it measures)."""

from __future__ import annotations

import time

#: The clocks a timing loop reads: wall time, or this thread's CPU time (on a machine shared
#: with other work, the time the loop ran, without the time it waited for a core).
CLOCKS = {"wall": time.perf_counter, "cpu": time.thread_time}


def run_steps(env, actions, clock=time.perf_counter) -> float:
    """Seconds of ``clock`` for ``env.step`` over ``actions`` (resetting at episode ends)."""
    t0 = clock()
    for a in actions:
        _, _, te, tr, _ = env.step(a)
        if te or tr:
            env.reset()
    return clock() - t0
