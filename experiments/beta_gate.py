"""What completing the curve's limit takes (``fourws beta-gate``).

On the curve's held-out test set (``Family.test_set``: the study's, a third above 0.75 mu g)
it drives the curve's ``state-feedback`` law with its sideslip feedback faded out by each
gate of a grid (:mod:`agents.beta_gate`: gates on sensed signals, which a car has, and the
gate on the coming demand U^2 kappa / (mu g), which needs mu) beside ``box-oracle``. Per
gate and stratum it reports how many scenarios the law completes and its J against the
oracle's, paired over the scenarios both complete (the change of the summed J, and the
median of the per-scenario changes).

Writes ``beta_gate.csv`` (a row per gate, setting and stratum) and ``beta_gate.md`` into
``--out`` and prints the table. Deterministic: no randomness.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

from agents.beta_gate import GATES, GatedStateFeedbackPolicy
from experiments import atomic
from experiments.checks import output_dir, positive_int
from experiments.headroom import write_csv
from experiments.study.family import CURVE, STRATA, STRATUM_TITLES, TEST_SEED
from experiments.study.protocol import Agent, run_episodes

#: The grid: (gate, onset, width), the signal's units (``agents.beta_gate``).
GRID = (
    ("none", 0.0, 1.0),
    ("off", 0.0, 1.0),
    *(("lateral_error", a, w) for a, w in ((0.0, 0.1), (0.1, 0.1), (0.1, 0.2), (0.2, 0.3),
                                           (0.4, 0.3), (0.6, 0.3))),  # fmt: skip
    *(("yaw_deficit", a, w) for a, w in ((-0.05, 0.05), (0.0, 0.05), (0.02, 0.05), (0.05, 0.05),
                                         (0.05, 0.1), (0.1, 0.1), (0.1, 0.2))),  # fmt: skip
    *(("steer_ratio", a, w) for a, w in ((1.3, 0.5), (1.5, 0.5), (2.0, 0.5), (1.2, 1.0))),
    *(("demand", a, w) for a, w in ((0.80, 0.03), (0.80, 0.05), (0.83, 0.02), (0.84, 0.01),
                                    (0.85, 0.01))),  # fmt: skip
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="results/beta_gate", help="output folder")
    p.add_argument("--n-test", type=positive_int, default=None,
                   help="curve test scenarios (default: the study's)")  # fmt: skip


def measure(n_test: int | None = None, grid=GRID, log=print) -> list[dict]:
    """The rows of ``beta_gate.csv``: per gate of ``grid`` and stratum, completions and the
    paired change of J against ``box-oracle``."""
    scenarios = [sc for _, sc in CURVE.test_set(n_test)]
    strata = [CURVE.stratum(sc) for sc in scenarios]
    env_id = CURVE.random_env
    oracle = [m for m, _ in run_episodes(Agent("box-oracle", "box-oracle"), scenarios, env_id)]
    rows = []
    for gate, onset, width in grid:
        kw = {"action_mode": "delta_r", "observe_mu": GATES[gate].reads_mu}
        policy = GatedStateFeedbackPolicy(gym.make(env_id, **kw), gate, onset, width)
        agent = Agent(policy.name, policy.name, env_kwargs=kw)
        eps = [m for m, _ in run_episodes(agent, scenarios, env_id, policy=policy)]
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


def table(rows: list[dict]) -> str:
    """``beta_gate.md``."""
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

    for r in rows:
        out.append(f"| {r['gate']} | {r['onset']:g} | {r['width']:g} | {r['setting']} | "
                   f"{STRATUM_TITLES[r['stratum']]} | {r['completed']} of {r['scenarios']} | "
                   f"{r['oracle_completed']} | {pct(r['dJ_vs_oracle'])} | "
                   f"{pct(r['dJ_median'])} |")  # fmt: skip
    return "\n".join(out) + "\n"


def run(args) -> int:
    out = output_dir(args.out)
    rows = measure(args.n_test)
    write_csv(out / "beta_gate.csv", rows)
    text = table(rows)
    atomic.write_text(out / "beta_gate.md", text)
    print(text)
    print(f"Wrote {out / 'beta_gate.md'}, {out / 'beta_gate.csv'} (test seeds from {TEST_SEED})")
    return 0
