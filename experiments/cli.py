"""``fourws``: the project's command line.

Sub-commands (each lives in its own module with ``add_arguments(parser)`` and ``run(args)``):

- ``fourws optimize``  Box-Complex tuning of the steering gains (experiments.optimize)
- ``fourws reproduce`` the paper's Figs 1-5 for Models I, II, III (experiments.reproduce_paper)
- ``fourws train``     PPO / SAC training (experiments.train)
- ``fourws tune``      Optuna sweeps of the PPO / SAC hyperparameters (experiments.tune)
- ``fourws evaluate``  every controller on the nominal and held-out scenarios (experiments.evaluate)
- ``fourws lanechange`` the classical controllers on the ISO 3888-1 lane change
- ``fourws compare``   the README's main job: evaluate the shipped agents, print the table
- ``fourws headroom``  how far below box-oracle's J full knowledge gets (experiments.headroom)
- ``fourws beta-gate`` what completing the curve's limit takes (experiments.beta_gate)
"""

from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS = {
    "optimize": ("experiments.optimize", "Tune steering gains with Box's Complex method"),
    "reproduce": ("experiments.reproduce_paper", "Reproduce the paper's Figs 1-5"),
    "train": ("experiments.train", "Train a PPO or SAC agent"),
    "tune": ("experiments.tune", "Sweep PPO / SAC hyperparameters with Optuna"),
    "evaluate": ("experiments.evaluate", "Evaluate controllers (full options)"),
    "compare": ("experiments.evaluate", "Main job: compare the shipped controllers"),
    "headroom": ("experiments.headroom", "Search how far below box-oracle's J rear steering gets"),
    "beta-gate": ("experiments.beta_gate", "The curve's limit: state-feedback with its sideslip "
                  "feedback gated"),
    "lanechange": (
        "experiments.lane_change",
        "Classical controllers on the ISO 3888-1 lane change",
    ),
}


def build_parser() -> argparse.ArgumentParser:
    from fourws_gym import __version__

    parser = argparse.ArgumentParser(
        prog="fourws", description="fourws-gym: four-wheel-steering dynamics and control"
    )
    parser.add_argument("--version", action="version", version=f"fourws-gym {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text,
                           formatter_class=argparse.ArgumentDefaultsHelpFormatter)  # fmt: skip
        try:
            mod = importlib.import_module(module)
        except ImportError as e:  # pragma: no cover - a broken install
            msg = f"fourws: {name} unavailable: {e}"
            p.set_defaults(_run=lambda _a, msg=msg: sys.exit(msg))
            continue
        adder = getattr(mod, "add_compare_arguments" if name == "compare" else "add_arguments")
        adder(p)
        p.set_defaults(_run=getattr(mod, "run_compare" if name == "compare" else "run"))
    return parser


def main(argv=None) -> int:
    from experiments.checks import guarded

    args = build_parser().parse_args(argv)
    return guarded(args._run, args)


if __name__ == "__main__":
    sys.exit(main())
