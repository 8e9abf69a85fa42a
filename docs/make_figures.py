"""Regenerate what docs/ holds that a command writes: ``RESULTS.md`` and every figure.

Run: ``python docs/make_figures.py`` (a few minutes; from any folder). In order:

- ``fourws compare --docs docs``: ``RESULTS.md``'s curve section, ``frame.png``,
  ``nominal_beta_fyx.png``, ``tradeoff.png`` (the other outputs under ``results/``);
- ``fourws lanechange --docs docs``: ``RESULTS.md``'s lane-change section,
  ``lane_change_frame.png`` (the other outputs under ``results/lane_change``);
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
    for argv in (["compare", "--docs", docs], ["lanechange", "--docs", docs]):
        print("fourws " + " ".join(argv), flush=True)
        if fourws(argv):
            return 1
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
