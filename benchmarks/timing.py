"""Timing loops shared by the benchmarks (no import of the package: a benchmark's child
process imports this beside the checkout it measures)."""

from __future__ import annotations

import time


def run_steps(env, actions) -> float:
    """Seconds for ``env.step`` over ``actions`` (resetting at episode ends)."""
    t0 = time.perf_counter()
    for a in actions:
        _, _, te, tr, _ = env.step(a)
        if te or tr:
            env.reset()
    return time.perf_counter() - t0
