"""env.step of FourWS-Curve-v0 beside CartPole-v1, and the native vector env per car-step.

Run: ``python benchmarks/bench_env.py``. Both envs come from ``gym.make`` (with its
wrappers) and are timed in the same process, in alternating rounds, with pre-generated
actions (``Box.sample`` alone costs ~19 us). The vector env is timed at N = 1, 64, 1024
on one thread.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numba as nb
import numpy as np

import fourws_gym  # noqa: F401


def run_steps(env, actions):
    """Seconds for ``env.step`` over ``actions`` (resetting at episode ends)."""
    t0 = time.perf_counter()
    for a in actions:
        _, _, te, tr, _ = env.step(a)
        if te or tr:
            env.reset()
    return time.perf_counter() - t0


def time_pair(cart, cart_actions, four, four_actions, rounds):
    """Best us per step of each env over ``rounds`` alternating rounds (CartPole, FourWS,
    CartPole, ...): the two see the same machine state, which on a shared machine drifts by
    tens of percent over seconds. Returns (cart, four, median of the per-round ratios)."""
    cart.reset(seed=0)
    four.reset(seed=0)
    best_c = best_f = float("inf")
    ratios = []
    for _ in range(rounds):
        tc = run_steps(cart, cart_actions) / len(cart_actions)
        tf = run_steps(four, four_actions) / len(four_actions)
        best_c, best_f = min(best_c, tc), min(best_f, tf)
        ratios.append(tf / tc)
    return best_c * 1e6, best_f * 1e6, float(np.median(ratios))


def time_vec(n, steps, repeats=3):
    env = gym.make_vec("FourWS-CurveRandom-v0", num_envs=n, vectorization_mode="vector_entry_point")
    env.reset(seed=0)
    acts = np.random.default_rng(0).uniform(-1, 1, (steps, n, 2)).astype(np.float32)
    env.step(acts[0])
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for a in acts:
            env.step(a)
        best = min(best, (time.perf_counter() - t0) / (steps * n))
    return best * 1e6


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000, help="steps per round and env")
    ap.add_argument("--rounds", type=int, default=20)
    args = ap.parse_args()
    nb.set_num_threads(1)
    rng = np.random.default_rng(0)
    cart = gym.make("CartPole-v1")
    cart_actions = [int(a) for a in rng.integers(0, 2, args.steps)]
    four = gym.make("FourWS-Curve-v0")
    four_actions = list(rng.uniform(-1, 1, (args.steps, 2)).astype(np.float32))
    four.reset(seed=0)
    run_steps(four, four_actions[:100])  # compile / load the cache
    t_cart, t_four, ratio = time_pair(cart, cart_actions, four, four_actions, args.rounds)
    print(f"{'env.step (best of ' + str(args.rounds) + ' alternating rounds)':<40}{'us':>10}")
    print(f"{'CartPole-v1':<40}{t_cart:>10.2f}")
    print(f"{'FourWS-Curve-v0 (Model III, MF, 10 RK4)':<40}{t_four:>10.2f}")
    print(f"{'ratio of the bests':<40}{t_four / t_cart:>10.2f}")
    print(f"{'median of the per-round ratios':<40}{ratio:>10.2f}")
    print()
    print(f"{'vector env (vector_entry_point)':<40}{'us / car-step':>14}")
    for n in (1, 64, 1024):
        steps = max(20, 20000 // n)
        print(f"{'N = ' + str(n):<40}{time_vec(n, steps):>14.2f}")


if __name__ == "__main__":
    main()
