"""What completing the curve's limit takes (``fourws beta-gate``).

On the curve's held-out test set (``Family.test_set``: the study's, a third above 0.75 mu g)
it drives the curve's ``state-feedback`` law with its sideslip feedback faded out by each
gate of a grid (:mod:`agents.beta_gate`: gates on the car's response, on the coming lateral
acceleration U^2 kappa / g, and on the coming demand U^2 kappa / (mu g), the one that needs
mu) beside ``box-oracle``. Per
gate and stratum it reports how many scenarios the law completes and its J against the
oracle's, paired over the scenarios both complete (the change of the summed J, and the
median of the per-scenario changes).

It also selects the gate of ``state-feedback-gated`` (:func:`select`): on a selection set
of the curve's randomised distribution (:data:`N_SELECTION` scenarios from seed
:data:`SELECTION_SEED`, a third above 0.75 mu g as the test set; disjoint from the
training, validation and test seeds), among the settings whose gate reads no mu, the one
that completes the most scenarios, then has the least mean J over the scenarios every such
setting completes. ``--write-baseline`` writes it, with the selection's table, to
``agents/pretrained/state_feedback_gated.json``.

Writes ``beta_gate.csv`` (a row per gate, setting and stratum), ``selection.csv`` (a row per
setting) and ``beta_gate.md`` into ``--out`` and prints the table. Deterministic: no
randomness.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np

from agents.beta_gate import GATES, GatedStateFeedbackPolicy
from agents.registry import pretrained_file
from experiments import atomic
from experiments.checks import output_dir, positive_int
from experiments.headroom import write_csv
from experiments.study.family import (
    CURVE,
    STRATA,
    STRATUM_TITLES,
    TEST_SEED,
    stratified_scenarios,
)
from experiments.study.protocol import Agent, run_episodes

#: The selection set: scenarios of the curve's randomised distribution from this seed on.
SELECTION_SEED = 3_000_000
N_SELECTION = 50
COMMAND = "fourws beta-gate --write-baseline"

#: The grid: (gate, onset, width), the signal's units (``agents.beta_gate``).
GRID = (
    ("none", 0.0, 1.0),
    ("off", 0.0, 1.0),
    *(("lateral_error", a, w) for a, w in ((0.0, 0.1), (0.1, 0.1), (0.1, 0.2), (0.2, 0.3),
                                           (0.4, 0.3), (0.6, 0.3))),  # fmt: skip
    *(("yaw_deficit", a, w) for a, w in ((-0.05, 0.05), (0.0, 0.05), (0.02, 0.05), (0.05, 0.05),
                                         (0.05, 0.1), (0.1, 0.1), (0.1, 0.2))),  # fmt: skip
    *(("steer_ratio", a, w) for a, w in ((1.3, 0.5), (1.5, 0.5), (2.0, 0.5), (1.2, 1.0))),
    *(("lateral_acc", a, w) for a, w in ((0.6, 0.05), (0.65, 0.05), (0.7, 0.05), (0.75, 0.03),
                                         (0.78, 0.02))),  # fmt: skip
    *(("demand", a, w) for a, w in ((0.80, 0.03), (0.80, 0.05), (0.83, 0.02), (0.84, 0.01),
                                    (0.85, 0.01))),  # fmt: skip
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="results/beta_gate", help="output folder")
    p.add_argument("--n-test", type=positive_int, default=None,
                   help="curve test scenarios (default: the study's)")  # fmt: skip
    p.add_argument("--write-baseline", action="store_true",
                   help="write the selected gate to agents/pretrained/"
                   f"{GatedStateFeedbackPolicy.GATE_FILE} (state-feedback-gated)")  # fmt: skip


def _episodes(gate: str, onset: float, width: float, scenarios) -> list[dict]:
    env_id = CURVE.random_env
    kw = {"action_mode": "delta_r", "observe_mu": GATES[gate].reads_mu}
    policy = GatedStateFeedbackPolicy(gym.make(env_id, **kw), gate, onset, width)
    agent = Agent(policy.name, policy.name, env_kwargs=kw)
    return [m for m, _ in run_episodes(agent, scenarios, env_id, policy=policy)]


def select(grid=GRID, n: int = N_SELECTION, seed: int = SELECTION_SEED) -> list[dict]:
    """The selection's rows (one per setting of ``grid`` whose gate reads no mu: scenarios
    completed of ``n``, mean J over the scenarios every setting of the most completions
    completes, ``selected``), on the selection set from ``seed`` (module doc)."""
    scenarios = [sc for _, sc in stratified_scenarios(CURVE.random_env, n, seed)]
    runs = {(g, a, w): _episodes(g, a, w, scenarios) for g, a, w in grid
            if not GATES[g].reads_mu}  # fmt: skip
    done = {k: [bool(m["completed"]) for m in eps] for k, eps in runs.items()}
    most = max(sum(d) for d in done.values())
    best = [k for k, d in done.items() if sum(d) == most]
    common = [i for i in range(n) if all(done[k][i] for k in best)]
    rows = []
    for k, eps in runs.items():
        j = [eps[i]["cost"] for i in common] if k in best else []
        rows.append({"gate": k[0], "onset": k[1], "width": k[2], "scenarios": n,
                     "completed": sum(done[k]),
                     "mean_J": float(np.mean(j)) if j else None})  # fmt: skip
    pick = min((r for r in rows if r["mean_J"] is not None), key=lambda r: r["mean_J"])
    for r in rows:
        r["selected"] = r is pick
    return rows


def measure(n_test: int | None = None, grid=GRID, log=print) -> list[dict]:
    """The rows of ``beta_gate.csv``: per gate of ``grid`` and stratum, completions and the
    paired change of J against ``box-oracle``."""
    scenarios = [sc for _, sc in CURVE.test_set(n_test)]
    strata = [CURVE.stratum(sc) for sc in scenarios]
    oracle = [m for m, _ in run_episodes(Agent("box-oracle", "box-oracle"), scenarios,
                                         CURVE.random_env)]  # fmt: skip
    rows = []
    for gate, onset, width in grid:
        eps = _episodes(gate, onset, width, scenarios)
        for st in STRATA:
            ids = [i for i, s in enumerate(strata) if s == st]
            both = [i for i in ids if eps[i]["completed"] and oracle[i]["completed"]]
            j = np.array([eps[i]["cost"] for i in both])
            jo = np.array([oracle[i]["cost"] for i in both])
            rows.append({
                "gate": gate, "onset": onset, "width": width,
                "setting": "told-mu" if GATES[gate].reads_mu else "hidden-mu",
                "stratum": st, "scenarios": len(ids),
                "completed": sum(bool(eps[i]["completed"]) for i in ids),
                "oracle_completed": sum(bool(oracle[i]["completed"]) for i in ids),
                "dJ_vs_oracle": float(j.sum() / jo.sum() - 1.0) if both else None,
                "dJ_median": float(np.median(j / jo - 1.0)) if both else None,
            })  # fmt: skip
        log(f"{gate} ({onset:g}, {width:g}): "
            + ", ".join(f"{r['completed']} of {r['scenarios']} {r['stratum']}"
                        for r in rows[-len(STRATA):]))  # fmt: skip
    return rows


def table(rows: list[dict], selection: list[dict] | None = None) -> str:
    """``beta_gate.md``: the test set's rows, and the setting ``selection`` selected."""
    out = ["# The curve's limit: state-feedback with its sideslip feedback gated", "",
           "Each row: the curve's `state-feedback` law, its term K_beta beta weighted by "
           "g = clip(1 - (x - onset) / width, 0, 1) of the gate's signal x "
           "(`agents/beta_gate.py`), on the curve's test set. Completed: of the stratum's "
           "scenarios (box-oracle's beside it). ΔJ: against box-oracle over the scenarios "
           "both complete, of the summed J and the median per scenario.", "",
           "| gate | onset | width | setting | stratum | completed | oracle | ΔJ | ΔJ median |",
           "|---|---:|---:|---|---|---:|---:|---:|---:|"]  # fmt: skip

    def pct(v):
        return "–" if v is None else f"{100 * v:+.1f} %"

    if selection:
        (pick,) = [r for r in selection if r["selected"]]
        out[4:4] = [f"`state-feedback-gated`: gate `{pick['gate']}`, onset {pick['onset']:g}, "
                    f"width {pick['width']:g}, selected on {pick['scenarios']} scenarios of "
                    f"the randomised curve from seed {SELECTION_SEED} (it completes "
                    f"{pick['completed']}; `selection.csv`).", ""]  # fmt: skip
    for r in rows:
        out.append(f"| {r['gate']} | {r['onset']:g} | {r['width']:g} | {r['setting']} | "
                   f"{STRATUM_TITLES[r['stratum']]} | {r['completed']} of {r['scenarios']} | "
                   f"{r['oracle_completed']} | {pct(r['dJ_vs_oracle'])} | "
                   f"{pct(r['dJ_median'])} |")  # fmt: skip
    return "\n".join(out) + "\n"


def write_baseline(selection: list[dict]) -> Path:
    """``agents/pretrained/state_feedback_gated.json``: the selected gate and the selection."""
    (pick,) = [r for r in selection if r["selected"]]
    return atomic.write_json(pretrained_file(GatedStateFeedbackPolicy.GATE_FILE), {
        "gate": pick["gate"], "onset": pick["onset"], "width": pick["width"],
        "gains": "state_feedback.json", "family": "curve", "env_id": CURVE.random_env,
        "selection_seed": SELECTION_SEED, "selection_scenarios": N_SELECTION,
        "rule": "gates that read no mu: the most completed, then the least mean J over the "
                "scenarios every such setting completes",
        "selection": selection, "command": COMMAND,
    })  # fmt: skip


def run(args) -> int:
    out = output_dir(args.out)
    rows = measure(args.n_test)
    selection = select()
    write_csv(out / "beta_gate.csv", rows)
    write_csv(out / "selection.csv", selection)
    text = table(rows, selection)
    atomic.write_text(out / "beta_gate.md", text)
    print(text)
    print(f"Wrote {out / 'beta_gate.md'}, {out / 'beta_gate.csv'}, {out / 'selection.csv'} "
          f"(test seeds from {TEST_SEED})")  # fmt: skip
    if args.write_baseline:
        print(f"Wrote {write_baseline(selection)}")
    return 0
