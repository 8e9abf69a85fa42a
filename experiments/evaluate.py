"""``fourws evaluate`` and ``fourws compare``: the study (:mod:`experiments.study`, whose
docstring holds the protocol) on the command line.

``fourws compare`` (the README's main job) runs every shipped controller of each family of
``--scenario`` (default ``all``: the curve, the split-mu curve and the ISO 3888-1 lane
change) on its nominal scenario, its test set and the test set on the perturbed plants, and
writes one results document (``summary.md`` in ``--out``; with ``--docs DIR`` a section of
``DIR/RESULTS.md``). ``fourws evaluate`` is the same with every option (``--controllers``,
``--seeds``, ``--test-seed``, ``--robustness``) on one family (default the curve).
``--scenario obstacle`` is the pass-speed search on the ISO 3888-2 obstacle avoidance
(:mod:`experiments.study.passspeed`: ``passspeed.md``, ``passspeed.csv``,
``passspeed.png``; ``evaluate`` takes ``--controllers``), its own table and figure, not
part of ``all`` (2-4 min on 2 cores).

The names below are re-exported from the study's modules for the callers of this module.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from experiments import atomic, parallel
from experiments.checks import nonnegative_int, output_dir, positive_int
from experiments.study.family import (  # noqa: F401
    CURVE,
    FAMILIES,
    PLANT_LABELS,
    SETTINGS,
    STRATUM_LIMIT,
    TEST_SEED,
    Family,
    family,
    plant_kwargs,
)
from experiments.study.figures import (  # noqa: F401
    figure_setting,
    gain_scan,
    make_figures,
    save_figure,
    write_frame,
)
from experiments.study.plan import (  # noqa: F401
    BLOCK,
    RL_MODULES,
    Chunk,
    Study,
    compile_plan,
    compile_task,
    episode_chunks,
    evaluate,
    evaluate_families,
    run_chunk,
)
from experiments.study.protocol import (  # noqa: F401
    CLASSICAL,
    COLUMNS,
    CONTROLLERS,
    MIN_REL_TOLERANCE,
    NOMINAL_ENV,
    RANDOM_ENV,
    RECORDED_EXACT,
    RECORDED_METRICS,
    REFERENCES,
    SCENARIO_KEYS,
    TOLERANCE_FACTOR,
    TRACE_KEYS,
    ULP_SEEDS,
    Agent,
    Episode,
    UlpNoise,
    expand_controllers,
    nominal_record,
    nominal_spread,
    run_episodes,
    summarize,
)
from experiments.study.report import (  # noqa: F401
    DOCS_FIGURES,
    RESULTS_HEAD,
    SET_TITLES,
    cpu_name,
    document,
    markdown_table,
    read_scenarios_csv,
    scenarios_file,
    target_report,
    write_csv,
    write_docs,
)

N_TEST = CURVE.n_test
#: ``obstacle``: the pass-speed search on the ISO 3888-2 course (experiments.study.passspeed),
#: its own table and figure (not in ``all``).
SCENARIO_CHOICES = (*FAMILIES, "obstacle", "all")


def nominal_scenario(fam: Family = CURVE) -> dict:
    """The nominal scenario of ``fam`` (default the curve's)."""
    return fam.nominal_scenario()


def test_scenarios(n: int = N_TEST, seed: int = TEST_SEED, fam: Family = CURVE) -> list[dict]:
    """The held-out scenarios of ``fam`` (default the curve's): scenario i from
    ``<random env>.reset(seed=seed + i)`` (drawn without running the car)."""
    return fam.test_scenarios(n, seed)


def setting_note(agents: list[Agent], setting: str) -> str:
    """The line under a setting's tables naming the agents evaluated in another setting only
    (``Agent.setting``; '' for none)."""
    from experiments.study.family import SETTING_TITLES

    away = {}
    for a in agents:
        if not a.runs_in(setting):
            away.setdefault(a.setting, []).append(a)
    parts = []
    for other, group in away.items():
        names = {}
        for a in group:
            names[a.controller] = names.get(a.controller, 0) + 1
        who = ", ".join(c + (f" ({n} seeds)" if n > 1 else "") for c, n in names.items())
        parts.append(f"{SETTING_TITLES[other]} agents, evaluated in the {SETTING_TITLES[other]} "
                     f"tables only: {who}.")  # fmt: skip
    return " ".join(parts)


def write_results(episodes, scenarios, out: Path, figures: bool = True,
                  scans: dict[str, list[dict]] | None = None,
                  seeds: dict[str, list[int]] | None = None,
                  notes: dict[tuple[str, str], str] | None = None) -> dict:  # fmt: skip
    """Write the results of ``episodes`` (any families) into ``out``: ``summary.md`` (the
    document, :func:`~experiments.study.report.document`), ``summary.csv``,
    ``summary_strata.csv``, ``episodes.csv``, each family's test scenarios (``scenarios``: a
    list, the curve's, or a dict family name -> list; with the seed each was drawn from
    where ``seeds``, family name -> list, gives it: ``Study.seeds``), the curve's gain scans
    and, with ``figures``, the figures. ``notes``: (family, setting) -> a line under that
    setting's tables (:func:`setting_note`)."""
    out.mkdir(parents=True, exist_ok=True)
    if not isinstance(scenarios, dict):
        fam0 = episodes[0].family if episodes else "curve"
        scenarios = {fam0: scenarios}
    text, rows, target = document(episodes, notes)
    atomic.write_text(out / "summary.md", text + ("\n\n" + target + "\n" if target else "\n"))
    write_csv(out / "summary.csv", rows)
    from experiments.study.family import STRATA

    write_csv(out / "summary_strata.csv", [r for k in STRATA for r in summarize(episodes, k)])
    write_csv(out / "episodes.csv", [e.row() for e in episodes])
    for name, scs in scenarios.items():
        fam = FAMILIES[name]
        drawn = (seeds or {}).get(name)
        write_csv(out / scenarios_file(fam),
                  [{"scenario_id": i, **({"seed": drawn[i]} if drawn else {}), **s}
                   for i, s in enumerate(scs)])  # fmt: skip
    for set_, scan in (scans or {}).items():
        write_csv(out / f"scan_{set_}.csv", scan)
    figs = []
    if figures:
        for name in dict.fromkeys(e.family for e in episodes):
            setting = figure_setting([e for e in episodes if e.family == name])
            figs += make_figures([e for e in episodes if e.setting == setting],
                                 [r for r in rows if r["setting"] == setting], out,
                                 scans if name == "curve" else None, FAMILIES[name])  # fmt: skip
        if "curve" in scenarios:
            figs.append(write_frame(out))
    table = markdown_table(rows)
    return {"rows": rows, "table": table, "target": target, "figures": figs, "document": text}


# --- command line ----------------------------------------------------------------------------
def _common_arguments(p: argparse.ArgumentParser, scenario_default: str) -> None:
    p.add_argument("--scenario", choices=SCENARIO_CHOICES, default=scenario_default,
                   help="the scenario family (all: every family, one document; obstacle: "
                   "the pass-speed search on the ISO 3888-2 course, not in all)")  # fmt: skip
    p.add_argument("--out", default="results", help="output folder")
    p.add_argument("--n-test", type=nonnegative_int, default=None,
                   help="held-out test scenarios per family (>= 0; default: the family's, "
                   + ", ".join(f"{f.name} {f.n_test}" for f in FAMILIES.values()) + ")")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="worker processes or Ray tasks for the episodes and the box-oracle's "
                   "tunings (default: the CPU count; 1: this process); the results are "
                   "those of --workers 1")  # fmt: skip
    p.add_argument("--backend", choices=parallel.BACKENDS, default="auto",
                   help="process: worker processes; ray: Ray tasks (the 'ray' extra); auto: "
                   "ray when installed, else process")  # fmt: skip


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--controllers",
        nargs="+",
        default=None,
        help=f"default: the family's ({' '.join(CONTROLLERS)} on the curve); or paths of SB3 "
        ".zip files or RLlib run folders",
    )
    p.add_argument(
        "--seeds",
        type=nonnegative_int,
        nargs="+",
        default=None,
        help="shipped RL seeds to evaluate (default: all)",
    )
    p.add_argument("--test-seed", type=nonnegative_int, default=TEST_SEED,
                   help="first test-set seed (>= 0)")  # fmt: skip
    p.add_argument("--robustness", action="store_true",
                   help="also evaluate on the perturbed plants (" + "; ".join(
                       PLANT_LABELS.values()).replace("%", "%%") + ")")  # fmt: skip
    _common_arguments(p, "curve")


def add_compare_arguments(p: argparse.ArgumentParser) -> None:
    _common_arguments(p, "all")
    p.add_argument("--docs", default=None, metavar="DIR",
                   help="also write the document into DIR/RESULTS.md and copy the curve's "
                   "figures to DIR (the project's docs/: --docs docs)")  # fmt: skip


def families_of(scenario: str) -> list[Family]:
    return list(FAMILIES.values()) if scenario == "all" else [family(scenario)]


def passspeed_title() -> str:
    from experiments.study.passspeed import TITLE

    return TITLE


def run_obstacle(args: argparse.Namespace) -> dict:
    """The pass-speed search (``--scenario obstacle``): its table, CSV and figure in
    ``--out``."""
    from experiments.checks import usage_error
    from experiments.study import passspeed

    given = {"--n-test": args.n_test is not None,
             "--test-seed": getattr(args, "test_seed", TEST_SEED) != TEST_SEED,
             "--robustness": getattr(args, "robustness", False),
             "--workers": args.workers not in (None, 1)}  # fmt: skip
    for flag, on in given.items():
        if on:
            usage_error(f"{flag}: not used by --scenario obstacle (the pass-speed search runs "
                        "its own speeds, on the nominal plant, in one process)")  # fmt: skip
    out = output_dir(args.out)
    t0 = time.perf_counter()
    names = getattr(args, "controllers", None) or passspeed.CONTROLLERS
    print(f"Pass speed of {len(names)} controllers on {passspeed.ENV_ID}, "
          f"mu {', '.join(map(str, passspeed.MUS))}")  # fmt: skip
    res = passspeed.write(out, names, figures=not args.no_figures,
                          seeds=getattr(args, "seeds", None))  # fmt: skip
    print()
    print(res["document"])
    print("Wrote " + ", ".join(map(str, res["files"])) + f" ({time.perf_counter() - t0:.0f} s)")
    return res


def run(args: argparse.Namespace) -> int:
    if getattr(args, "scenario", "curve") == "obstacle":
        run_obstacle(args)
        return 0
    out = output_dir(args.out)
    backend = parallel.resolve_backend(args.backend)
    workers = args.workers or parallel.default_workers()
    test_seed = getattr(args, "test_seed", TEST_SEED)
    plants = tuple(PLANT_LABELS) if getattr(args, "robustness", False) else ()
    t0 = time.perf_counter()
    studies = []
    notes = {}
    for fam in families_of(getattr(args, "scenario", "curve")):
        names = args.controllers or fam.controllers
        agents = expand_controllers(names, getattr(args, "seeds", None), fam, log=print)
        n_test = fam.n_test if args.n_test is None else args.n_test
        drawn = Study(fam, [], n_test, test_seed)
        drawn.draw()  # one test set for every setting
        for setting in SETTINGS:
            mine = [a for a in agents if a.runs_in(setting)]
            notes[(fam.name, setting)] = setting_note(agents, setting)
            if not mine:
                print(f"No agents for the {setting} setting on the {fam.name}")
                continue
            print(
                f"Evaluating {len(mine)} agents ({setting}) on the nominal {fam.name} + "
                f"{n_test} test scenarios (from seed {test_seed}, {round(n_test / 3)} of them "
                f"above {STRATUM_LIMIT:g} mu g)"
                + (f" + the test set on {len(plants)} perturbed plants" if plants else "")
            )  # fmt: skip
            studies.append(Study(fam, mine, n_test, test_seed, plants, setting,
                                 drawn.scenarios, drawn.seeds))  # fmt: skip
    print(f"... over {workers} {'Ray tasks' if backend == 'ray' else 'processes'}"
          if workers > 1 else "... in one process")  # fmt: skip
    parts = evaluate_families(studies, workers=workers, backend=backend)
    episodes = [e for eps, _ in parts for e in eps]
    scenarios = {st.fam.name: scs for st, (_, scs) in zip(studies, parts, strict=True)}
    notes = {k: v for k, v in notes.items() if v}
    scans = None
    if not args.no_figures and "curve" in scenarios:
        scs = scenarios["curve"]
        scans = {"nominal": gain_scan([None]), "test": gain_scan(scs) if scs else []}
    res = write_results(episodes, scenarios, out, figures=not args.no_figures, scans=scans,
                        seeds={st.fam.name: st.seeds for st in studies}, notes=notes)  # fmt: skip
    print()
    print(res["document"])
    if res["target"]:
        print()
        print(res["target"])
    print()
    print(f"Wrote {out / 'summary.md'}, {out / 'episodes.csv'}, "
          + ", ".join(str(out / scenarios_file(FAMILIES[n])) for n in scenarios))  # fmt: skip
    for f in res["figures"]:
        print(f"Figure: {f}")
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


def run_compare(args: argparse.Namespace, command: str | None = None) -> int:
    """The README's main job: every shipped controller of each family of ``--scenario``,
    nominal + held-out test set, and the test set on the perturbed plants; ``--docs`` writes
    the document as the section of ``command`` (default ``fourws compare`` [``--scenario
    <family>``])."""
    docs = output_dir(args.docs, "--docs") if args.docs else None
    if args.scenario == "obstacle":
        res = run_obstacle(args)
        if docs is not None:
            figs = [f for f in res["files"] if f.suffix == ".png"]
            path = write_docs(docs, command or "fourws compare --scenario obstacle",
                              passspeed_title(), res["document"],
                              figs)  # fmt: skip
            print(f"Wrote {path}")
        return 0
    args.controllers = None
    args.seeds = None
    args.test_seed = TEST_SEED
    args.robustness = True
    rc = run(args)
    if docs is not None:
        out = Path(args.out)
        curve = args.scenario in ("all", "curve")
        figs = [] if args.no_figures or not curve else [out / f for f in DOCS_FIGURES]
        if command is None:
            command = "fourws compare" + ("" if args.scenario == "all"
                                          else f" --scenario {args.scenario}")  # fmt: skip
        title = ("The study: learned vs Box-tuned rear steering on every family"
                 if args.scenario == "all" else
                 f"{family(args.scenario).title}: learned vs Box-tuned rear steering")  # fmt: skip
        path = write_docs(docs, command, title, (out / "summary.md").read_text(), figs)
        print(f"Wrote {path}" + (f" and copied {', '.join(DOCS_FIGURES)}" if figs else ""))
    return rc


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m experiments.evaluate", description=__doc__.split("\n")[0]
    )
    add_arguments(p)
    from experiments.checks import guarded

    return guarded(run, p.parse_args(argv))


if __name__ == "__main__":
    import sys

    sys.exit(main())
