"""The headroom over the oracle on the study's test sets (``fourws headroom``).

For every scenario of a family's held-out test set (``Family.test_set``: the study's, a third
above 0.75 mu g), :func:`agents.headroom.search` looks, with full knowledge of the scenario,
for rear gains that vary along the path and beat ``box-oracle``'s constant gains on J under
the margin rule that every tuned law keeps. The result says how far below the oracle any
controller could be shown to go on that test set: where it is about nothing, the oracle's J
is what rear steering can reach there, and a learned policy's distance to it is all the
headroom; where it is large, the oracle is no floor.

Writes ``headroom.csv`` (a row per scenario: family, seed, stratum, the scenario, the
oracle's J, the best J found, whether each keeps the margin rule, their ratio) and
``headroom.md`` (per family and stratum: scenarios, how many the oracle and the search keep
the rule on, the paired change of J: mean, median, least) into ``--out``, and prints the
table. Randomness: ``--seed`` alone.
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import time
from pathlib import Path

import numpy as np

from agents import headroom as H
from experiments import atomic
from experiments.checks import nonnegative_int, output_dir, positive_int, usage_error
from experiments.study.family import FAMILIES, STRATUM_TITLES, TEST_SEED, family

TITLE = "Headroom over box-oracle"
#: The families ``--scenario all`` runs, in order.
ORDER = ("curve", "splitmu", "lanechange")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", choices=[*ORDER, "all"], default="all",
                   help="the family whose test set is searched (all: every family)")  # fmt: skip
    p.add_argument("--out", default="results/headroom", help="output folder")
    p.add_argument("--n-test", type=positive_int, default=None,
                   help="test scenarios per family (default: the study's)")  # fmt: skip
    p.add_argument("--knots", type=positive_int, default=H.KNOTS,
                   help="knots per gain along the path (>= 2)")  # fmt: skip
    p.add_argument("--population", type=positive_int, default=H.POPULATION,
                   help="candidates per scenario and generation")  # fmt: skip
    p.add_argument("--generations", type=positive_int, default=H.GENERATIONS)
    p.add_argument("--mode", choices=H.MODES, default="delta_r",
                   help="what the profile adds to: gains (the oracle's gains action) or delta_r "
                   "(the rear angle of its law: any rear angle along the path)")  # fmt: skip
    p.add_argument("--seed", type=nonnegative_int, default=0, help="the search's seed")
    p.add_argument("--docs", default=None, metavar="DIR",
                   help="also write the table as its section of DIR/RESULTS.md")  # fmt: skip


def measure(name: str, args, log=print) -> list[dict]:
    """The rows of ``headroom.csv`` of family ``name``."""
    fam = family(name)
    pairs = fam.test_set(args.n_test)
    scenarios = [sc for _, sc in pairs]
    t0 = time.perf_counter()
    res = H.search(scenarios, fam.nominal_env, seed=args.seed, knots=args.knots,
                   population=args.population, generations=args.generations,
                   mode=args.mode)  # fmt: skip
    log(f"{name}: {len(res)} scenarios searched in {time.perf_counter() - t0:.0f} s")
    rows = []
    for (seed, sc), r in zip(pairs, res, strict=True):
        rows.append({"family": name, "seed": seed, "stratum": fam.stratum(sc),
                     **{k: sc[k] for k in fam.scenario_keys},
                     "J_oracle": None if math.isnan(r.j_oracle) else r.j_oracle,
                     "oracle_keeps_rule": r.oracle_ok,
                     "J_best": r.j_best if r.ok else None, "best_keeps_rule": r.ok,
                     "dJ_vs_oracle": None if math.isnan(r.delta) else r.delta})  # fmt: skip
    return rows


def table(rows: list[dict], args) -> str:
    """``headroom.md``: per family and stratum, the paired change of J against the oracle."""
    out = io.StringIO()
    out.write(f"# {TITLE}\n\n"
              f"Settings: `--scenario {args.scenario} --knots {args.knots} --population "
              f"{args.population} --generations {args.generations} --mode {args.mode} --seed "
              f"{args.seed}`. On each test scenario, with everything "
              "about it known, a correction along the path (piecewise linear, "
              f"{args.knots} knots per action) of box-oracle's "
              + ("gains" if args.mode == "gains" else "rear angle")
              + " is searched under the margin rule every tuned law keeps; ΔJ is the best "
              "found against "
              "the oracle, over the scenarios on which both keep the rule. It is a point "
              "reached, not the optimum.\n\n")  # fmt: skip
    out.write("| family | stratum | scenarios | oracle keeps the rule | search keeps the rule "
              "| ΔJ mean | ΔJ median | ΔJ least |\n|---|---|---:|---:|---:|---:|---:|---:|\n")
    for name in dict.fromkeys(r["family"] for r in rows):
        for st in ("below", "above"):
            sel = [r for r in rows if r["family"] == name and r["stratum"] == st]
            if not sel:
                continue
            d = np.array([r["dJ_vs_oracle"] for r in sel if r["dJ_vs_oracle"] is not None])
            stats = (" | ".join(f"{100 * v:+.1f} %" for v in (d.mean(), np.median(d), d.min()))
                     if d.size else "– | – | –")  # fmt: skip
            out.write(f"| {FAMILIES[name].title} | {STRATUM_TITLES[st]} | {len(sel)} | "
                      f"{sum(r['oracle_keeps_rule'] for r in sel)} | "
                      f"{sum(r['best_keeps_rule'] for r in sel)} | {stats} |\n")  # fmt: skip
    return out.getvalue()


def write_csv(path: Path, rows: list[dict]) -> None:
    keys = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    w = csv.DictWriter(buf, keys, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r[k]) for k in keys})
    atomic.write_text(path, buf.getvalue())


def run(args) -> int:
    if args.knots < 2:
        usage_error(f"--knots must be >= 2, got {args.knots}")
    out = output_dir(args.out)
    docs = output_dir(args.docs, "--docs") if args.docs else None
    names = ORDER if args.scenario == "all" else (args.scenario,)
    rows = []
    for name in names:
        rows += measure(name, args)
    write_csv(out / "headroom.csv", rows)
    text = table(rows, args)
    atomic.write_text(out / "headroom.md", text)
    if docs is not None:
        from experiments.study.report import write_docs

        body = text.split("\n", 2)[2]  # without the title line
        print(f"Wrote {write_docs(docs, 'fourws headroom', TITLE, body)}")
    print(text)
    print(f"Wrote {out / 'headroom.md'}, {out / 'headroom.csv'} (test seeds from {TEST_SEED})")
    return 0
