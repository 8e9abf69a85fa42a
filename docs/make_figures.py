"""Regenerate what docs/ holds that a command writes: ``RESULTS.md`` and every figure.

Run: ``python docs/make_figures.py`` (a few minutes; from any folder). In order:

- ``fourws compare --docs docs``: ``RESULTS.md``'s study section (every family: the curve,
  the split-mu curve, the lane change), ``frame.png``, ``nominal_beta_fyx.png``,
  ``tradeoff.png`` (the other outputs under ``results/``);
- ``fourws compare --scenario obstacle --docs docs``: the pass-speed section and
  ``passspeed.png`` (the search takes a few minutes);
- ``lane_change_frame.png`` (``experiments.lane_change.render_frame``: the 2WS car in lane 3);
- ``fourws reproduce`` into a temporary folder, of which ``fig4_beta.png`` and
  ``fig5_F_yx.png`` are copied here (the paper's Figs 4 and 5).
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from pathlib import Path

DOCS = Path(__file__).resolve().parent
PAPER_FIGURES = ("fig4_beta.png", "fig5_F_yx.png")


def main() -> int:
    os.chdir(DOCS.parent)  # the outputs' paths as the commands name them (docs, results)
    sys.path.insert(0, str(DOCS.parent))  # this checkout's packages, as `python -m` would
    from experiments.cli import main as fourws

    docs = "docs"
    print("fourws compare --docs docs", flush=True)
    if fourws(["compare", "--docs", docs]):
        return 1
    print("fourws compare --scenario obstacle --docs docs", flush=True)
    if fourws(["compare", "--scenario", "obstacle", "--docs", docs, "--out", "results/obstacle"]):
        return 1
    from experiments.lane_change import render_frame

    print(f"wrote {render_frame(Path(docs) / 'lane_change_frame.png')}")
    with tempfile.TemporaryDirectory() as tmp:
        print(f"fourws reproduce --out {tmp}", flush=True)
        if fourws(["reproduce", "--out", tmp]):
            return 1
        for name in PAPER_FIGURES:
            shutil.copyfile(Path(tmp) / name, Path(docs) / name)
            print(f"copied {docs}/{name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
