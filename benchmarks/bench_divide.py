"""The floor that floating-point division sets under the SIMD kernel's cost per car-step.

Run: ``python benchmarks/bench_divide.py``.

The kernel's equations hold a fixed number of correctly rounded double divisions per
car-step (counted below from ``kernel.py``, ``tires.py`` and ``fastmath.py``), and no
reformulation with fewer of them gives the same bits. This measures the divider's
throughput here, ns per division in a vectorised loop of independent divisions (the form
the SIMD kernel's loops take), at numba's default vector width; and the SIMD kernel itself
(``kernel.step_block``, N = 1024 cars, one thread) in the same run. Their product is the
time the divisions alone take per car-step, whatever the rest of the kernel costs.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from bench_kernel import _blocks, best_of

from fourws_gym import VehicleParams
from fourws_gym import kernel as K

#: Divisions of one wheel at one right-hand side: the slip angle's argument (eqs 26-29) and
#: its arctangent (fastmath.fatan: the reduced argument and the rational polynomial: 2);
#: the Magic Formula (tires.mf52): 1 / (1 + q^2), 1 / (C D), atan(B x) (2), the
#: sensitivity's u^2 / (1 + u^2), atan(w) (2) and its 1 / (1 + w^2).
PER_WHEEL = 1 + 2 + 1 + 1 + 2 + 1 + 2 + 1
#: Per right-hand side: four wheels and the roll solve's 1 / det (kernel._solve_roll).
PER_RHS = 4 * PER_WHEEL + 1
#: Per car-step: 10 RK4 steps of 4 stages, and the outputs' evaluation at the final state
#: (a right-hand side, the four wheels once more at the resolved a_y, and beta's arctangent
#: of V / U: 3).
PER_STEP = 10 * 4 * PER_RHS + PER_RHS + 4 * PER_WHEEL + 3


@nb.njit(cache=True, fastmath=K._FM, error_model="numpy")
def _divisions(a, b, out, reps):
    for _ in range(reps):
        for i in range(a.size):
            out[i] = a[i] / (b[i] + out[i])


def main():
    nb.set_num_threads(1)
    rng = np.random.default_rng(0)
    a, b, out = rng.uniform(1, 2, 1024), rng.uniform(1, 2, 1024), np.ones(1024)
    _divisions(a, b, out, 1)
    reps = 20000
    ns_div = best_of(lambda: _divisions(a, b, out, reps)) / (reps * a.size) * 1e9
    P = K.pack_params(VehicleParams.reference())
    ZZ = np.zeros((1024 // K.BLOCK, K.BLOCK_LEN))
    for name, v in (("delta_f", 0.02), ("U", 25.0), ("mu", 1.0)):
        ZZ[:, K.BLOCK_ROW[name] : K.BLOCK_ROW[name] + K.BLOCK] = v
    _blocks(ZZ, P, 2)  # (cornering states)
    us_step = best_of(lambda: _blocks(ZZ, P, 5), 5) / (5 * 1024) * 1e6
    floor = PER_STEP * ns_div * 1e-3
    print(f"divisions per car-step: {PER_STEP} ({PER_RHS} per right-hand side)")
    print(f"one division (vectorised, numba's default width): {ns_div:.3f} ns")
    print(f"divisions alone, per car-step: {floor:.2f} us")
    print(f"SIMD kernel (step_block, N = 1024, 1 thread), per car-step: {us_step:.2f} us "
          f"({floor / us_step:.0%} of it the divider's floor)")  # fmt: skip


if __name__ == "__main__":
    main()
