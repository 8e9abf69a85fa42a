"""The classical controllers on the ISO 3888-1 lane change (``fourws lanechange``).

Every classical controller drives, deterministically, the nominal lane change
(``FourWS-LaneChange-v0``: 80 km/h, mu = 1, to the left) and ``--n-test`` (30) held-out
scenarios of ``FourWS-LaneChangeRandom-v0`` (scenario i from seed ``TEST_SEED + i``):

- ``2ws``, ``zero-sideslip`` (eq 9 at the observed U), ``box`` and ``box-scheduled`` as
  shipped: tuned on the curve, never on a lane change;
- ``box-lane``: constant gains tuned here by the same Box-Complex method and budget as
  ``box`` (600 runs, J with band-keeping as the constraint), on the nominal lane change;
- ``box-oracle``: constant gains re-tuned on each scenario itself (privileged).

The protocol is the curve's (:mod:`experiments.evaluate`): completion first, then J, RMS
beta and drag work over the scenarios every controller completes, and J paired against
``box-oracle``. Writes ``summary.md`` and, with ``--frame``, a rendered frame of the
2WS car in lane 3; ``--docs docs`` also writes the table into ``docs/RESULTS.md`` and the
frame to ``docs/lane_change_frame.png``.
"""

from __future__ import annotations

import argparse
import io
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from experiments import atomic
from experiments import evaluate as E
from experiments.checks import nonnegative_int, output_dir

NOMINAL = "FourWS-LaneChange-v0"
RANDOM = "FourWS-LaneChangeRandom-v0"
N_TEST = 30
CONTROLLERS = ("2ws", "zero-sideslip", "box", "box-scheduled", "box-lane", "box-oracle")


def test_scenarios(n: int = N_TEST, seed: int = E.TEST_SEED) -> list[dict]:
    """Scenario i from ``FourWS-LaneChangeRandom-v0.reset(seed=seed + i)``."""
    env = gym.make(RANDOM).unwrapped
    out = []
    for i in range(n):
        env.reset(seed=seed + i)
        out.append(env.scenario)
    return out


def tune_lane(seed: int = 0) -> dict:
    """``box-lane``: constant (k1r, k2r) tuned on the nominal lane change (the same method
    and budget as ``box`` on the curve)."""
    from agents.tuning import CurveRollout, tune_constant

    roll = CurveRollout(env_id=NOMINAL)
    r = tune_constant(None, seed=seed, rollout=roll)
    if not r["success"]:
        raise RuntimeError(f"box-lane: no in-band constant gains: {r['message']}")
    return r


def evaluate_lane(n_test: int = N_TEST, test_seed: int = E.TEST_SEED, log=print):
    from agents.baselines import BoxTunedPolicy

    scenarios = test_scenarios(n_test, test_seed)
    lane = tune_lane()
    log(f"  box-lane gains k1r {lane['gains']['k1r']:+.4f}, k2r {lane['gains']['k2r']:+.4f} "
        f"(J {lane['cost']:.4f} on the nominal lane change, {lane['nfev']} runs)")  # fmt: skip
    episodes = []
    for name in CONTROLLERS:
        t0 = time.perf_counter()
        agent = E.Agent(name, "box" if name == "box-lane" else name)
        for set_, env_id, scs in (
            ("lane:nominal", NOMINAL, [None]),
            ("lane:test", RANDOM, scenarios),
        ):
            policy = None
            if name == "box-lane":
                policy = BoxTunedPolicy(gym.make(env_id), gains=tuple(lane["gains"].values()))
            runs = E.run_episodes(agent, scs, env_id, policy)
            for i, (m, _) in enumerate(runs):
                episodes.append(E.Episode(name, name, None, set_, i, scs[i] or {}, m, {}))
        log(f"  {name:<14} {time.perf_counter() - t0:6.1f} s")
    return E.summarize(episodes), lane


def render_frame(path: Path, at_s: float = 75.0) -> Path:
    """A frame of the 2WS car on the nominal lane change, in lane 3 (``at_s`` m along)."""
    import matplotlib.image as mpimg

    env = gym.make(NOMINAL, render_mode="rgb_array")
    env.reset(seed=0)
    while env.unwrapped.arc_length < at_s:
        *_, te, tr, _ = env.step(np.zeros(2, np.float32))
        if te or tr:
            break
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    mpimg.imsave(buf, env.render(), format="png")
    atomic.write_bytes(path, buf.getvalue())
    env.close()
    return path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--n-test", type=nonnegative_int, default=N_TEST,
                   help="held-out randomised lane changes (seeds 2,000,000 + i)")  # fmt: skip
    p.add_argument("--out", default="results/lane_change", help="output folder")
    p.add_argument("--frame", default=None, help="also write a rendered frame (PNG) here")
    p.add_argument("--docs", default=None, metavar="DIR",
                   help="also write the table into DIR/RESULTS.md and the frame to "
                   "DIR/lane_change_frame.png (the project's docs/: --docs docs)")  # fmt: skip


def run(args) -> int:
    out = output_dir(args.out)
    docs = output_dir(args.docs, "--docs") if args.docs else None
    rows, _ = evaluate_lane(args.n_test)
    table = E.markdown_table(rows)
    print(table)
    atomic.write_text(out / "summary.md", table)
    print(f"wrote {out / 'summary.md'}")
    if args.frame:
        print(f"wrote {render_frame(Path(args.frame))}")
    if docs is not None:
        title = "The ISO 3888-1 lane change: the classical controllers"
        print(f"wrote {E.write_docs(docs, 'fourws lanechange', title, table)}, "
              f"{render_frame(docs / 'lane_change_frame.png')}")  # fmt: skip
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)  # fmt: skip
    add_arguments(p)
    from experiments.checks import guarded

    return guarded(run, p.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
