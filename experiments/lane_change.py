"""The ISO 3888-1 lane change (``fourws lanechange``): the study's lane-change family, a
preset of ``fourws compare --scenario lanechange`` (:mod:`experiments.study`).

Every controller of the family (:data:`experiments.study.family.FAMILIES` ``["lanechange"]``)
drives, deterministically, the nominal lane change (``FourWS-LaneChange-v0``: 80 km/h,
mu = 1, to the left), ``--n-test`` (30) held-out scenarios of
``FourWS-LaneChangeRandom-v0`` (the family's stratified test set, ``Family.test_set``: a
third above 0.75 mu g) and that test set on the perturbed plants:

- ``2ws``, ``zero-sideslip`` (eq 9 at the observed U), ``box``, ``box-scheduled`` and the
  shipped ``ppo`` / ``sac`` agents as shipped: tuned or trained on the curve, never on a lane
  change;
- ``box-lane``: constant gains tuned here by the same Box-Complex method and budget as
  ``box`` (600 runs, J with band-keeping as the constraint), on the nominal lane change;
- ``box-oracle``: constant gains re-tuned on each scenario itself (privileged).

The protocol is the study's: completion first, each controller's own metrics over the
scenarios it completes, J paired against ``box-scheduled`` and ``box-oracle``. Writes
``summary.md`` (and the study's other files) into ``--out`` and, with ``--frame``, a
rendered frame of the 2WS car in lane 3; ``--docs docs`` also writes the document into
``docs/RESULTS.md`` and the frame to ``docs/lane_change_frame.png``.
"""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import gymnasium as gym
import numpy as np

from experiments import atomic
from experiments import evaluate as E
from experiments.checks import nonnegative_int, positive_int
from experiments.study.family import FAMILIES, TEST_SEED
from experiments.study.protocol import tune_on_nominal

LANE = FAMILIES["lanechange"]
NOMINAL = LANE.nominal_env
RANDOM = LANE.random_env
N_TEST = LANE.n_test
CONTROLLERS = LANE.controllers


def test_scenarios(n: int = N_TEST, seed: int = TEST_SEED) -> list[dict]:
    """Scenario i from ``FourWS-LaneChangeRandom-v0.reset(seed=seed + i)``."""
    return LANE.test_scenarios(n, seed)


def tune_lane(seed: int = 0) -> dict:
    """``box-lane``: constant (k1r, k2r) tuned on the nominal lane change (the same method
    and budget as ``box`` on the curve)."""
    return tune_on_nominal(LANE, seed)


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
                   help="held-out randomised lane changes (from seed 2,000,000, a third "
                   "above 0.75 mu g)")  # fmt: skip
    p.add_argument("--out", default="results/lane_change", help="output folder")
    p.add_argument("--frame", default=None, help="also write a rendered frame (PNG) here")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="worker processes (default: the CPU count)")  # fmt: skip
    p.add_argument("--docs", default=None, metavar="DIR",
                   help="also write the document into DIR/RESULTS.md and the frame to "
                   "DIR/lane_change_frame.png (the project's docs/: --docs docs)")  # fmt: skip


def run(args) -> int:
    """``fourws compare --scenario lanechange`` with this command's ``--docs`` section."""
    args.scenario = "lanechange"
    args.backend = getattr(args, "backend", "auto")
    rc = E.run_compare(args, command="fourws lanechange")
    if args.frame:
        print(f"wrote {render_frame(Path(args.frame))}")
    if args.docs:
        print(f"wrote {render_frame(Path(args.docs) / 'lane_change_frame.png')}")
    return rc


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)  # fmt: skip
    add_arguments(p)
    from experiments.checks import guarded

    return guarded(run, p.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
