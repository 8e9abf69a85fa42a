"""Cold start: seconds from an empty numba cache to the first ``env.step``, and warm.

Run: ``python benchmarks/bench_cold_start.py``. Each measurement is a fresh Python process
with ``NUMBA_CACHE_DIR`` set to a new temporary folder (cold) or to the folder the cold run
filled (warm), timing ``import fourws_gym`` and the first ``gym.make``, ``reset`` and
``step`` of ``FourWS-Curve-v0`` (wall and CPU seconds: on a shared machine the CPU time is
the steadier figure), then the first step of the vector env and of the lane change, then
that of the vector env's SIMD blocks (32 cars) and of their 2-thread form.

Two cold starts: with the entries the install compiled ahead of time
(:mod:`fourws_gym.compiled.aot`; what a user gets), and with numba alone (``FOURWS_AOT=0``:
every entry compiles on its first call, as where the ahead-of-time build is absent or
stale).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

#: This checkout: the children import its package (``python -c`` puts the cwd first).
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

CHILD = r"""
import json, time
t0, c0 = time.perf_counter(), time.process_time()
import gymnasium as gym, numpy as np
import fourws_gym
t1 = time.perf_counter()
env = gym.make("FourWS-Curve-v0"); env.reset(seed=0); env.step(np.zeros(2, np.float32))
t2, c2 = time.perf_counter(), time.process_time()
vec = gym.make_vec("FourWS-CurveRandom-v0", num_envs=4, vectorization_mode="vector_entry_point")
vec.reset(seed=0); vec.step(np.zeros((4, 2), np.float32))
lane = gym.make("FourWS-LaneChange-v0"); lane.reset(seed=0); lane.step(np.zeros(2, np.float32))
t3, c3 = time.perf_counter(), time.process_time()
simd = gym.make_vec("FourWS-CurveRandom-v0", num_envs=32, vectorization_mode="vector_entry_point")
simd.reset(seed=0); simd.step(np.zeros((32, 2), np.float32))
t4, c4 = time.perf_counter(), time.process_time()
two = gym.make_vec("FourWS-CurveRandom-v0", num_envs=32, vectorization_mode="vector_entry_point",
                   num_threads=2)
two.reset(seed=0); two.step(np.zeros((32, 2), np.float32))
t5, c5 = time.perf_counter(), time.process_time()
print(json.dumps({"import": t1 - t0, "first_step": t2 - t0, "first_step_cpu": c2 - c0,
                  "vector_and_lane": t3 - t2, "simd": t4 - t3, "simd_cpu": c4 - c3,
                  "threads": t5 - t4, "threads_cpu": c5 - c4}))
"""


def measure(cache_dir: str, aot: bool = True) -> dict:
    """One fresh process's times (s) with numba's cache in ``cache_dir``; ``aot=False``:
    numba alone (``FOURWS_AOT=0``)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir, FOURWS_AOT="1" if aot else "0")
    out = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True,
                         text=True, check=True, cwd=ROOT)  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    from fourws_gym.compiled import aot

    print(aot.status())
    with tempfile.TemporaryDirectory() as d, tempfile.TemporaryDirectory() as e:
        cold, warm = measure(d), measure(d)
        jit, jit_warm = measure(e, aot=False), measure(e, aot=False)
    print(f"{'':26}{'cold':>8}{'warm':>8}{'numba':>8}{'warm':>8}   (s, from process start; "
          "numba: numba alone, FOURWS_AOT=0)")  # fmt: skip
    for key, label in (("import", "import fourws_gym"), ("first_step", "first env.step"),
                       ("first_step_cpu", "  (its CPU time)"),
                       ("vector_and_lane", "+ vector env, lane change"),
                       ("simd", "+ SIMD vector env (N=32)"), ("simd_cpu", "  (its CPU time)"),
                       ("threads", "+ its 2-thread form"),
                       ("threads_cpu", "  (its CPU time)")):  # fmt: skip
        row = (cold[key], warm[key], jit[key], jit_warm[key])
        print(f"{label:<26}" + "".join(f"{v:>8.2f}" for v in row))


if __name__ == "__main__":
    main()
