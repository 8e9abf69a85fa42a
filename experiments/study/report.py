"""The study's report: tables, the answer per family, ``summary.md`` / ``.csv`` and the
sections of ``RESULTS.md``.

The document opens with the answer per family, one plain paragraph generated from the
numbers of its test set per setting and stratum (:func:`family_answer`). Then per family and
information setting (:mod:`experiments.study.family`) a paragraph on its sets
(:func:`answer`), the nominal table and, per set (test, each plant's), one table per
stratum of the peak lateral demand (an empty stratum says so): each controller's
completion, its own metrics over the scenarios it completes and its J paired against the
references within the stratum.
"""

from __future__ import annotations

import csv
import io
import math
import platform
from pathlib import Path
from typing import Any

from agents.rl import is_group
from experiments import atomic
from experiments.study.family import (
    CURVE,
    FAMILIES,
    PLANT_LABELS,
    SETTING_TITLES,
    STRATA,
    STRATUM_LIMIT,
    STRATUM_TITLES,
    Family,
)
from experiments.study.protocol import COLUMNS, REFERENCES, Episode, summarize


def _cell(row, key, scale, fmt) -> str:
    v, s = row.get(key), row.get(key + "_std")
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    text = fmt.format(v * scale)
    if row["n_seeds"] > 1:
        text += " ± " + fmt.replace("+", "").format(s * scale)
    return text



SET_TITLES = {
    "nominal": CURVE.nominal_title,
    "test": "Held-out test set",
    **{f"plant:{k}": f"Test set on a plant nobody was tuned or trained on: {v}"
       for k, v in PLANT_LABELS.items()},
}  # fmt: skip


def set_title(set_: str, family: str = "curve") -> str:
    if set_ == "nominal":
        return FAMILIES[family].nominal_title
    return SET_TITLES.get(set_, set_)


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """One table per (family, setting, set) of ``rows`` (:func:`summarize`): completion, each
    controller's own metrics over the scenarios it completes, ΔJ paired."""
    lines = []
    for where in dict.fromkeys((r.get("family", "curve"), r.get("setting", "told-mu"), r["set"])
                               for r in rows):  # fmt: skip
        sel = [r for r in rows
               if (r.get("family", "curve"), r.get("setting", "told-mu"), r["set"]) == where]
        lines += _table(sel, set_title(where[2], where[0]))
    lines.append(LEGEND)
    return "\n".join(lines)


LEGEND = (
    "completed: episodes that drive the whole path. J, RMS β, drag work, max |β|, max |e_y| "
    "and the δr rate: each controller's own, over the scenarios it completes. J = mean over "
    "the path of w_β (β/2°)² + w_drag max(0, −F_yx)/500 N (w_β = 1, w_drag = 0.5); δr rate "
    "RMS: RMS of the per-step change of the rear steer angle. RL rows: mean ± std (ddof 1) "
    "over training seeds. ΔJ: relative to the reference over the scenarios both complete."
)


def _table(sel: list[dict[str, Any]], title: str) -> list[str]:
    n, n_pair = sel[0]["n_episodes"], sel[0]["n_paired"]
    lines = [f"**{title}** ({n} scenario{'s' if n > 1 else ''}; metrics over the scenarios "
             f"each controller completes, ΔJ paired; {n_pair} that every controller "
             "completes)", ""]  # fmt: skip
    refs = [r for r in REFERENCES if any(x["controller"] == r for x in sel)]
    cols = COLUMNS
    head = ["controller", "seeds", "completed", *[c[1] for c in cols]]
    head += [f"ΔJ vs {r} (paired)" for r in refs]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|")
    for r in sel:
        cells = [r["controller"], str(r["n_seeds"]),
                 _cell(r, "completed", 1.0, "{:.3g}") + f" / {r['n_episodes']}"]  # fmt: skip
        cells += [_cell(r, "own_" + k, sc, f) for k, _, sc, f in cols]
        for ref in refs:
            key = f"dJ_vs_{ref}"
            text = "–" if key not in r else _cell(r, key, 100.0, "{:+.1f}")
            cells.append(text if text == "–" else text + " %")
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    return lines


def strata_table(episodes: list[Episode], set_: str = "test") -> str:
    """The set ``set_`` per stratum of the peak lateral demand (:data:`STRATUM_LIMIT`): a
    table per stratum (completion first, paired within the stratum), or a line saying it
    holds no scenarios."""
    lines = []
    family = next((e.family for e in episodes if e.set == set_), "curve")
    for k in STRATA:
        rows = [r for r in summarize(episodes, stratum=k) if r["set"] == set_]
        title = f"{set_title(set_, family)}, {STRATUM_TITLES[k]}"
        if not rows:
            lines += [f"**{title}**: no scenarios.", ""]
        else:
            lines += _table(rows, title)
    return "\n".join(lines)


def _pct(row, key) -> str:
    return f"{100 * row[key]:+.1f} %" + (f" ± {100 * row[key + '_std']:.1f}"
                                          if row["n_seeds"] > 1 else "")  # fmt: skip


def _best(sel: list[dict[str, Any]], ref: str = "box-oracle"):
    """(controllers completing at least as many as ``ref``, the one of them with the lowest
    J paired against ``ref``, ``ref``'s completion); the most completing stand in for
    ``ref`` where it was not evaluated."""
    by = {r["controller"]: r for r in sel}
    bar = by[ref]["completed"] if ref in by else max(r["completed"] for r in sel)
    top = [r for r in sel if r["completed"] >= bar]
    ranked = [r for r in top if r["controller"] == ref
              or math.isfinite(r.get(f"dJ_vs_{ref}", math.nan))]  # fmt: skip
    best = min(ranked, key=lambda r: 0.0 if r["controller"] == ref else r[f"dJ_vs_{ref}"],
               default=None)  # fmt: skip
    return top, best, bar


def answer(rows: list[dict[str, Any]], fam: Family, setting: str = "told-mu") -> str:
    """One plain paragraph from the numbers of ``rows`` (one family and setting): each
    controller's completion on the test set; among those completing at least as many as
    box-oracle, the lowest J paired against box-oracle, and the learned agents' ΔJ; then the
    same per plant."""
    ref = "box-oracle"
    by_set: dict[str, list] = {}
    for r in rows:
        by_set.setdefault(r["set"], []).append(r)
    head = f"**{fam.title}, {SETTING_TITLES[setting]}.** "
    test = by_set.get("test")
    if not test:
        return head + "No test set was evaluated."
    n = test[0]["n_episodes"]
    comp = ", ".join(f"{r['controller']} {r['completed']:.3g}" for r in test)
    text = head + f"On the {n} held-out test scenarios the controllers complete: {comp} (of {n}). "
    top, best, bar = _best(test, ref)
    names = ", ".join(r["controller"] for r in top)
    if best is None:
        text += f"No controller pairs with {ref}. "
    elif best["controller"] == ref:
        text += (f"Of those completing at least {bar:.3g} ({names}), none has a J below "
                 f"{ref}'s, paired")  # fmt: skip
    else:
        text += (f"Of those completing at least {bar:.3g} ({names}), {best['controller']} has "
                 f"the lowest J paired against {ref} ({_pct(best, f'dJ_vs_{ref}')})")  # fmt: skip
    learned = [r for r in test if is_group(r["controller"])
               and math.isfinite(r.get(f"dJ_vs_{ref}", math.nan))]  # fmt: skip
    if best is not None:
        if learned:
            text += "; the learned agents' J against it: " + ", ".join(
                f"{r['controller']} {_pct(r, f'dJ_vs_{ref}')}" for r in learned)  # fmt: skip
        text += ". "
    plants = []
    for set_, sel in by_set.items():
        if set_.startswith("plant:"):
            _, b, bar = _best(sel, ref)
            if b is not None:
                d = "" if b["controller"] == ref else f", {_pct(b, f'dJ_vs_{ref}')}"
                plants.append(f"{set_[6:]}: {b['controller']}{d} (at least {bar:.3g} of "
                              f"{sel[0]['n_episodes']} completed)")  # fmt: skip
    if plants:
        text += (f"On the plants, the lowest J paired against {ref} among those completing at "
                 "least as many: " + "; ".join(plants) + ".")  # fmt: skip
    return text.strip()


def _stratum_clause(sel: list[dict[str, Any]], title: str, ref: str = "box-oracle") -> str:
    """One stratum's clause of :func:`family_answer`: who completes how many, then the lowest
    J paired against ``ref`` among those completing at least as many as ``ref``, and the
    learned agents' J against it."""
    n = sel[0]["n_episodes"]
    text = f"{title} ({n} scenario{'s' if n != 1 else ''})"
    if not any(r["completed"] > 0 for r in sel):
        return text + " no controller completes any"
    comp = ", ".join(f"{r['controller']} {r['completed']:.3g}" for r in sel)
    text += f" the controllers complete {comp}"
    top, best, bar = _best(sel, ref)
    if best is None:
        return text + f"; none pairs with {ref}"
    if best["controller"] == ref:
        text += f"; of those completing at least {bar:.3g}, none has a J below {ref}'s"
    else:
        text += (f"; of those completing at least {bar:.3g}, {best['controller']} has the "
                 f"lowest J against {ref} ({_pct(best, f'dJ_vs_{ref}')})")  # fmt: skip
    learned = [r for r in sel if is_group(r["controller"]) and r is not best
               and math.isfinite(r.get(f"dJ_vs_{ref}", math.nan))]  # fmt: skip
    if learned:
        text += "; the learned agents' J against it, paired: " + ", ".join(
            f"{r['controller']} {_pct(r, f'dJ_vs_{ref}')}" for r in learned)  # fmt: skip
    return text


def family_answer(episodes: list[Episode], fam: Family) -> str:
    """The answer for family ``fam`` as one plain paragraph from the numbers of its test
    set, per information setting (the primary first) and per stratum of the peak lateral
    demand: each controller's completion, then, among those completing at least as many
    as box-oracle, the lowest J paired against it (within the stratum), and the learned
    agents' J against it; where box-oracle has oracle failures, how many."""
    from experiments.study.protocol import ORACLE_FAILURE

    eps = [e for e in episodes if e.family == fam.name and e.set == "test"]
    head = f"**{fam.title}.** "
    if not eps:
        return head + "No test set was evaluated."
    parts = []
    for setting in dict.fromkeys(e.setting for e in eps):
        mine = [e for e in eps if e.setting == setting]
        clauses = []
        for k in STRATA:
            sel = summarize(mine, stratum=k)
            if sel:
                clauses.append(_stratum_clause(sel, STRATUM_TITLES[k].replace("demand", "At")))
        failed = len({e.scenario_id for e in mine
                      if e.metrics.get("termination") == ORACLE_FAILURE})  # fmt: skip
        text = f"{SETTING_TITLES[setting]}: " + ". ".join(clauses) + "."
        if failed:
            text += (f" box-oracle finds no constant gains that keep the band and its margin on "
                     f"{failed} scenario{'s' if failed != 1 else ''} (oracle failures).")
        parts.append(text)
    return head + " ".join(parts)


def target_report(rows: list[dict[str, Any]]) -> str:
    """The study's criteria for a learned controller on the curve's test set, each stated
    with its result: it completes every scenario; its J is at least 10 % below
    box-scheduled's; its J is within 2 % of box-oracle's (both paired over the scenarios both
    complete)."""
    by = {(r.get("setting", "told-mu"), r["controller"], r["set"]): r for r in rows
          if r.get("family", "curve") == "curve"}  # fmt: skip
    out = []
    settings = list(dict.fromkeys(r.get("setting", "told-mu") for r in rows))
    groups = list(dict.fromkeys(r["controller"] for r in rows if is_group(r["controller"])))
    for setting, algo in ((s, a) for s in settings for a in groups):
        a = by.get((setting, algo, "test"))
        if a is None:
            continue
        where = f" ({SETTING_TITLES[setting]})" if len(settings) > 1 else ""
        parts = [f"{algo}{where}: completes {a['completed']:.3g} of {a['n_episodes']} test "
                 f"scenarios (criterion: all)"]  # fmt: skip
        for ref, crit, ok in (
            ("box-scheduled", "at least 10 % below", lambda d: d <= -0.10),
            ("box-oracle", "within 2 %", lambda d: abs(d) <= 0.02 or d < 0),
        ):
            d = a.get(f"dJ_vs_{ref}")
            if d is not None and math.isfinite(d):
                parts.append(f"J {100 * d:+.1f} ± {100 * a[f'dJ_vs_{ref}_std']:.1f} % vs {ref} "
                             f"(criterion: {crit}: {'met' if ok(d) else 'not met'})")  # fmt: skip
        out.append("; ".join(parts))
    return "\n".join(out)



# --- files -----------------------------------------------------------------------------------
def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    if not rows:
        return
    keys = list(rows[0])
    for r in rows[1:]:
        keys += [k for k in r if k not in keys]
    text = io.StringIO(newline="")
    w = csv.DictWriter(text, fieldnames=keys)
    w.writeheader()
    w.writerows(rows)
    atomic.write_text(path, text.getvalue())




def read_scenarios_csv(path: str | Path, fam: Family = CURVE) -> list[dict[str, Any]]:
    """The scenarios of a ``test_scenarios*.csv`` of family ``fam``."""
    with open(path, newline="") as f:
        return [{k: int(r[k]) if k == "direction" else float(r[k]) for k in fam.scenario_keys}
                for r in csv.DictReader(f)]  # fmt: skip


def scenarios_file(fam: Family) -> str:
    """The name of ``fam``'s test-scenario file (the curve's: ``test_scenarios.csv``)."""
    return "test_scenarios.csv" if fam is CURVE else f"test_scenarios_{fam.name}.csv"


def document(episodes: list[Episode],
             notes: dict[tuple[str, str], str] | None = None,
             ) -> tuple[str, list[dict[str, Any]], str]:  # fmt: skip
    """(the results document, the summary rows, the curve's target report) of
    ``episodes`` (any families and settings, in their order); ``notes``: (family, setting)
    -> a line under that setting's tables (e.g. the agents evaluated in another setting)."""
    rows = summarize(episodes)
    parts = []
    wheres = list(dict.fromkeys((r["family"], r["setting"]) for r in rows))
    for fam_name in dict.fromkeys(f for f, _ in wheres):  # the answers first, one per family
        parts.append(family_answer(episodes, FAMILIES[fam_name]) + "\n")
    for fam_name, setting in wheres:
        fam = FAMILIES[fam_name]
        sel = [r for r in rows if (r["family"], r["setting"]) == (fam_name, setting)]
        eps = [e for e in episodes if (e.family, e.setting) == (fam_name, setting)]
        if len(wheres) > 1:
            parts.append(f"### {fam.title}, {SETTING_TITLES[setting]}\n")
        parts.append(answer(sel, fam, setting) + "\n")
        for set_ in dict.fromkeys(r["set"] for r in sel):  # the nominal table, then per stratum
            if set_ == "nominal":
                parts.append("\n".join(_table([r for r in sel if r["set"] == set_],
                                              set_title(set_, fam_name))).rstrip("\n") + "\n")
            else:
                parts.append(strata_table(eps, set_).rstrip("\n") + "\n")
        if (notes or {}).get((fam_name, setting)):
            parts.append(notes[(fam_name, setting)] + "\n")
    parts.append(LEGEND + f" Strata: the peak steady lateral demand U²κ_max/(μg) of the scenario "
                 f"at or below / above {STRATUM_LIMIT:g}.")  # fmt: skip
    return "\n".join(parts), rows, target_report(rows)


RESULTS_HEAD = """# Results

The study's tables as the commands write them: each section below is written by the command
it names (its `--docs DIR` writes `DIR/RESULTS.md`), never by hand. The protocol is in the
docstring of `experiments/study/__init__.py`.
"""
DOCS_FIGURES = ("nominal_beta_fyx.png", "tradeoff.png", "frame.png")  # compare --docs copies


def cpu_name() -> str:
    """The CPU's model name (``/proc/cpuinfo``; else what :mod:`platform` knows)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def write_docs(docs: Path, command: str, title: str, summary: str, figures=()) -> Path:
    """Write ``summary`` (a command's ``summary.md``) as the section ``title`` of
    ``docs/RESULTS.md``, between two markers naming ``command`` (that section replaced, the
    others kept), with the CPU it ran on, and copy ``figures`` into ``docs``."""
    path = docs / "RESULTS.md"
    begin, end = (f"<!-- written by {command}: {m} -->" for m in ("begin", "end"))
    block = (f"{begin}\n## {title}\n\nWritten by `{command} --docs {docs}` on {cpu_name()} "
             "(a chattering closed loop, SAC's, carries the physics' last bits, which can differ "
             "from CPU to CPU: docs/STUDY.md).\n\n"
             f"{summary.strip()}\n{end}")  # fmt: skip
    text = path.read_text() if path.exists() else RESULTS_HEAD
    if begin in text and end in text:
        text = text[: text.index(begin)] + block + text[text.index(end) + len(end) :]
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    atomic.write_text(path, text)
    for f in figures:
        atomic.copy(f, docs / Path(f).name)
    return path

