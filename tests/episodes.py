"""Helpers shared by the test files (not a test module)."""

from __future__ import annotations

import numpy as np


def drive(env, action=(0.0, 0.0), options=None) -> list[dict]:
    """One episode from ``reset(seed=0, options=options)`` under a constant action: the
    list of its steps' infos."""
    env.reset(seed=0, options=options)
    infos = []
    while True:
        *_, te, tr, info = env.step(np.asarray(action, dtype=np.float32))
        infos.append(info)
        if te or tr:
            return infos
