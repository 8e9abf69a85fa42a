"""The study's figures: per family the nominal episodes' beta and F_yx, their lateral error
inside the course's band (read from the course: ``Course.band_at``), the (drag work, RMS
beta) trade-off of every controller and, on the curve, the constant-gain family
(:func:`gain_scan`) and a rendered frame (:func:`write_frame`)."""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import fourws_gym
from experiments import atomic
from experiments.study.family import CURVE, FAMILIES, SETTING_TITLES, SETTINGS, Family
from experiments.study.protocol import Episode, common_ids, groups_of


def save_figure(fig, path):
    """Lay out, write and close a figure; returns its path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, dpi=120, format=Path(path).suffix.lstrip(".") or "png")
    plt.close(fig)
    atomic.write_bytes(path, buf.getvalue())
    return path


def gain_scan(scenarios: list[dict[str, Any] | None], n: int = 13) -> list[dict[str, float]]:
    """Constant k1r (k2r = 0) from -0.03 to eq 9's zero-sideslip ratio k(U) / n_steer,
    point f of ``n`` at k1r = -0.03 + f (k(U) / n_steer + 0.03) on each scenario; per point
    the mean RMS beta, drag work and J over ``scenarios`` and how many complete."""
    from agents.tuning import TuningRollout

    roll = TuningRollout(randomize=any(s is not None for s in scenarios))
    car = roll.env.params
    out = []
    for f in np.linspace(0.0, 1.0, n):
        runs = []
        for sc in scenarios:
            u = roll.cfg.course.speed if sc is None else sc["speed"]
            k9 = fourws_gym.zero_sideslip_ratio(car, u) / car.steering_ratio
            runs.append(roll.run(k1r=-0.03 + f * (k9 + 0.03), k2r=0.0, scenario=sc))
        out.append({
            "fraction": float(f),
            "k1r": float(-0.03 + f * (k9 + 0.03)),
            "rms_beta": float(np.mean([m.rms_beta for m in runs])),
            "drag_work": float(np.mean([m.drag_work for m in runs])),
            "cost": float(np.mean([m.cost for m in runs])),
            "completed": int(sum(m.completed for m in runs)),
            "max_abs_e_y": float(max(m.max_abs_e_y for m in runs)),
        })  # fmt: skip
    return out


def _colors(names):
    import matplotlib

    cmap = matplotlib.colormaps["tab10"]
    return {n: cmap(i % 10) for i, n in enumerate(names)}


def _style(e: Episode) -> tuple[str, float, float]:
    """Line style, width and alpha: RL seeds 0, 1, 2, ... solid, dashed, dotted ..."""
    if e.seed is None:
        return "-", 1.6, 1.0
    return ("-", "--", ":", "-.")[e.seed % 4], 1.1, 0.8


def _mark_end(ax, e: Episode, x, y, color) -> None:
    """An × at the last point of an episode that ended early (band exit, spin-out ...)."""
    if not e.metrics["completed"]:
        ax.plot(x[-1], y[-1], "x", color=color, ms=9, mew=2)


def _end_legend(ax, nominal: list[Episode], **kw) -> None:
    """The legend, with an "× episode ended early" entry when one did."""
    from matplotlib.lines import Line2D

    handles, labels = ax.get_legend_handles_labels()
    if any(not e.metrics["completed"] for e in nominal):
        handles.append(Line2D([], [], ls="", marker="x", color="k", ms=8, mew=2))
        labels.append("episode ended early")
    ax.legend(handles, labels, **kw)


def figure_setting(episodes: list[Episode]) -> str:
    """The information setting whose episodes the figures draw: the one with the most
    controllers (the first of ``family.SETTINGS`` among equals)."""
    count = {s: len({e.controller for e in episodes if e.setting == s}) for s in SETTINGS}
    return max(SETTINGS, key=lambda s: count[s])


def make_figures(episodes: list[Episode], rows: list[dict[str, Any]], out: Path,
                 scans: dict[str, list[dict]] | None = None,
                 fam: Family | None = None) -> list[Path]:  # fmt: skip
    """The figures of one family's episodes (default: the first episode's family): files
    ``nominal_beta_fyx.png``, ``nominal_paths.png`` and ``tradeoff.png``, prefixed with
    ``<family>_`` for every family but the curve."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fam = fam or FAMILIES[episodes[0].family if episodes else "curve"]
    episodes = [e for e in episodes if e.family == fam.name]
    rows = [r for r in rows if r.get("family", "curve") == fam.name]
    pre = "" if fam is CURVE else f"{fam.name}_"
    setting = episodes[0].setting if episodes else "told-mu"
    short = f"{fam.nominal_title}, {SETTING_TITLES[setting]}"
    controllers = list(dict.fromkeys(e.controller for e in episodes))
    col = _colors(controllers)
    nominal = [e for e in episodes if e.set == "nominal" and e.trace]
    paths = []

    def label(e):  # RL seeds: their line style (_style) is in the legend
        end = e.metrics["termination"] or "time limit"
        end = "" if e.metrics["completed"] else f" (ended: {end})"
        return e.controller + ("" if e.seed is None else f" seed {e.seed}") + end

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 7.5), sharex=True)
    for e in nominal:
        ls, lw, alpha = _style(e)
        t = e.trace["t"]
        kw = dict(color=col[e.controller], ls=ls, lw=lw, alpha=alpha)
        ax1.plot(t, np.degrees(e.trace["beta"]), label=label(e), **kw)
        ax2.plot(t, e.trace["F_yx"], **kw)
        _mark_end(ax1, e, t, np.degrees(e.trace["beta"]), col[e.controller])
        _mark_end(ax2, e, t, e.trace["F_yx"], col[e.controller])
    ax1.set_ylabel("β (deg)")
    ax2.set_ylabel("F_yx (N)")
    ax2.axhline(0.0, color="k", lw=0.6)
    ax2.set_xlabel("t (s)")
    _end_legend(ax1, nominal, fontsize=7, ncol=3)
    ax1.set_title(f"{short}; × = episode ended early")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    paths.append(save_figure(fig, out / f"{pre}nominal_beta_fyx.png"))

    fig, ax = plt.subplots(figsize=(9, 4.5))
    for e in nominal:
        ls, lw, alpha = _style(e)
        ax.plot(e.trace["s"], e.trace["lateral_error"], color=col[e.controller], ls=ls, lw=lw,
                alpha=alpha, label=label(e))  # fmt: skip
        _mark_end(ax, e, e.trace["s"], e.trace["lateral_error"], col[e.controller])
    course = fam.course()
    s_band = np.linspace(0.0, course.length, 400)
    band = np.asarray(course.band_at(s_band), dtype=float)
    for sign in (-1.0, 1.0):
        ax.plot(s_band, sign * band, color="k", ls="--", lw=0.9)
    ax.set_xlabel("s along the path (m)")
    ax.set_ylabel("e_y (m)")
    width = (f"±{band[0]:g} m" if np.ptp(band) == 0 else
             f"±{band.min():g} to ±{band.max():g} m")  # fmt: skip
    ax.set_title(f"Lateral error inside the {width} band, {short}; × = episode ended early")
    _end_legend(ax, nominal, fontsize=7, ncol=3)
    ax.grid(alpha=0.3)
    paths.append(save_figure(fig, out / f"{pre}nominal_paths.png"))

    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    for ax, set_ in zip(axes, ("nominal", "test"), strict=True):
        groups = groups_of(episodes, (fam.name, setting, set_))
        common = sorted(common_ids(groups.values()))
        scan = (scans or {}).get(set_)
        if scan:
            ax.plot([p["drag_work"] / 1e3 for p in scan], [np.degrees(p["rms_beta"]) for p in scan],
                    "-", color="0.5", lw=1.2, marker=".", label="constant k1r (k2r = 0), "
                    "−0.03 → eq 9 ratio")  # fmt: skip
        for c, per_agent in groups.items():
            for eps in per_agent.values():
                if len(per_agent) > 1 and common:
                    x = np.mean([eps[i].metrics["drag_work"] for i in common]) / 1e3
                    y = np.degrees(np.mean([eps[i].metrics["rms_beta"] for i in common]))
                    ax.scatter(x, y, color=col[c], s=20, alpha=0.5)
        for r in rows:
            if r["set"] == set_ and math.isfinite(r["rms_beta"]):
                ax.errorbar(r["drag_work"] / 1e3, np.degrees(r["rms_beta"]),
                            xerr=r["drag_work_std"] / 1e3, yerr=np.degrees(r["rms_beta_std"]),
                            fmt="o", ms=7, color=col[r["controller"]], label=r["controller"],
                            capsize=3)  # fmt: skip
        ax.set_xlabel("drag work (kJ)")
        ax.set_ylabel("RMS β (deg)")
        title = f"nominal {fam.name}" if set_ == "nominal" else "test set"
        n = len(common)
        ax.set_title(f"{title} (mean over the {n} scenario{'s' if n != 1 else ''} all complete)")
        ax.grid(alpha=0.3)
    if axes[0].get_legend_handles_labels()[0]:  # nothing to label without a test set
        axes[0].legend(fontsize=7)
    fig.suptitle("Sideslip vs drag work: lower left dominates (small dots: one RL seed)")
    paths.append(save_figure(fig, out / f"{pre}tradeoff.png"))
    return paths


def write_frame(out: Path, controller: str = "box-scheduled", step: int = 120) -> Path:
    """A rendered frame of ``controller`` on the nominal curve after ``step`` control steps
    (the README's env picture): ``frame.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from agents import load_policy

    env = gym.make(CURVE.nominal_env, render_mode="rgb_array")
    policy = load_policy(controller, env)
    obs, _ = env.reset(seed=0)
    for _ in range(step):
        obs, *_ = env.step(policy.predict(obs)[0])
    path = out / "frame.png"
    buf = io.BytesIO()
    plt.imsave(buf, env.render(), format="png")
    atomic.write_bytes(path, buf.getvalue())
    env.close()
    return path

