"""The paper's Figs 1-5: V, A_y, r, beta and F_yx against time for Models I, II and III.

The car negotiates the curve of ``FourWS-Curve-v0`` (25 m/s, R = 100 m) with the gains
(k1f, k2f, k1r, k2r) that Box's method finds for the paper's problem (minimum RMS beta
subject to F_yx >= 0 and the 1.5 m band, see :mod:`experiments.optimize`), and the same
steering law drives Models I, II and III (paper §3). Writes ``fig1_V.png`` ...
``fig5_F_yx.png``, ``series.csv`` and ``comparison.json`` under ``--out``.

Run: ``fourws reproduce --out results/paper``.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
from pathlib import Path

import numpy as np

from experiments import atomic
from experiments.checks import nonnegative_int, output_dir
from experiments.optimize import PAPER_DRIVER, TuningRollout, paper_optimisation

FIGURES = (
    ("fig1_V", "V", "lateral velocity V (m/s)", 1.0),
    ("fig2_A_y", "a_y", "lateral acceleration A_y (m/s²)", 1.0),
    ("fig3_r", "r", "yaw velocity r (rad/s)", 1.0),
    ("fig4_beta", "beta", "sideslip angle β (deg)", 180.0 / math.pi),
    ("fig5_F_yx", "F_yx", "F_yx (N)", 1.0),
)
STYLES = {"I": ("-.", "Model I (bicycle)"), "II": ("--", "Model II"), "III": ("-", "Model III")}


def simulate_models(gains: dict, **env_kwargs) -> dict[str, dict[str, np.ndarray]]:
    """Series of each model under the same steering gains (the paper's driver by default)."""
    env_kwargs = {**PAPER_DRIVER, **env_kwargs}
    out = {}
    for model in ("I", "II", "III"):
        roll = TuningRollout(k1r_bounds=(-0.2, 0.2), k2r_bounds=(-0.2, 0.2), model=model,
                            **env_kwargs)  # fmt: skip
        _, series = roll.run(**gains, record=True)
        out[model] = series
    return out


def compare(series: dict[str, dict[str, np.ndarray]]) -> dict:
    """Where Models I and II depart from Model III: max |difference| and at which time,
    and the values on the arc (mean over the last quarter of the run)."""
    ref = series["III"]
    n = min(len(s["t"]) for s in series.values())
    tail = slice(3 * n // 4, n)
    res = {}
    for key in ("V", "a_y", "r", "beta", "F_yx", "phi"):
        entry = {"arc_mean": {m: float(np.mean(s[key][tail])) for m, s in series.items()}}
        for m in ("I", "II"):
            d = series[m][key][:n] - ref[key][:n]
            i = int(np.argmax(np.abs(d)))
            entry[f"max_abs_diff_{m}_vs_III"] = float(abs(d[i]))
            entry[f"at_t_{m}"] = float(ref["t"][i])
        res[key] = entry
    res["max_abs_e_y"] = {m: float(np.max(np.abs(s["e_y"]))) for m, s in series.items()}
    return res


def plot(series, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for i, (name, key, label, scale) in enumerate(FIGURES, start=1):
        fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=120)
        for model, s in series.items():
            ls, lab = STYLES[model]
            ax.plot(s["t"], s[key] * scale, ls, color="k", lw=1.3, label=lab)
        ax.axhline(0.0, color="0.7", lw=0.8)
        ax.set_xlabel("time (s)")
        ax.set_ylabel(label)
        ax.set_title(f"Fig. {i}: {label.split(' (')[0]}, Models I, II, III")
        ax.grid(alpha=0.3)
        ax.legend(frameon=False)
        fig.tight_layout()
        p = out / f"{name}.png"
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        plt.close(fig)
        atomic.write_bytes(p, buf.getvalue())
        paths.append(p)
    return paths


def write_csv(series, path: Path) -> None:
    n = min(len(s["t"]) for s in series.values())
    keys = [k for k in next(iter(series.values())) if k != "t"]
    f = io.StringIO(newline="")
    w = csv.writer(f)
    w.writerow(["t"] + [f"{k}_{m}" for m in series for k in keys])
    for i in range(n):
        w.writerow([f"{series['III']['t'][i]:.4f}"]
                   + [f"{series[m][k][i]:.9g}" for m in series for k in keys])  # fmt: skip
    atomic.write_text(path, f.getvalue())


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="results/paper", help="output directory")
    p.add_argument("--seed", type=nonnegative_int, default=0,
                   help="seed of the Box optimiser (>= 0)")  # fmt: skip


def run(args) -> int:
    out = output_dir(args.out)
    print("Box optimisation of (k1f, k2f, k1r, k2r) on Model III ...")
    strict, mean = paper_optimisation(seed=args.seed)
    best = strict if strict["success"] else mean
    if best is None or not best["success"]:
        print("no feasible gains found:", strict["message"], mean and mean["message"])
        return 1
    print(f"  strict reading (F_yx >= 0 at every instant): "
          f"{'feasible' if strict['success'] else 'infeasible'}; using the "
          f"{best['reading']} reading; gains {best['gains']}")  # fmt: skip
    series = simulate_models(best["gains"])
    write_csv(series, out / "series.csv")
    comparison = compare(series)
    atomic.write_text(out / "comparison.json", json.dumps(
        {"optimisation": {"strict": strict, "used": best}, "comparison": comparison}, indent=2
    ))  # fmt: skip
    for p in plot(series, out):
        print(f"  wrote {p}")
    c = comparison
    print(f"{'on the arc':<12}{'Model I':>12}{'Model II':>12}{'Model III':>12}")
    for key, scale, unit in (
        ("beta", 180 / math.pi, "deg"),
        ("a_y", 1, "m/s2"),
        ("r", 1, "rad/s"),
        ("F_yx", 1, "N"),
        ("phi", 180 / math.pi, "deg"),
    ):
        v = c[key]["arc_mean"]
        print(f"{key + ' (' + unit + ')':<12}" + "".join(f"{v[m] * scale:>12.4f}" for m in v))
    print(
        f"{'max|e_y| m':<12}" + "".join(f"{c['max_abs_e_y'][m]:>12.3f}" for m in c["max_abs_e_y"])
    )
    return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(parser)
    raise SystemExit(run(parser.parse_args()))
