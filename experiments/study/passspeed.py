"""The pass speed: the highest entry speed at which a controller gets through the ISO 3888-2
obstacle avoidance (``FourWS-ObstacleAvoidance-v0``) without touching a cone
(``fourws compare --scenario obstacle``).

Per controller and mu (1.0 and 0.5), :func:`search` (:func:`agents.limit.search`) scans a
grid of entry speeds (:data:`GRID_KMH`, 20-140 km/h in 5 km/h steps: all the grid's episodes
of a controller in lockstep, one car per speed,
:func:`experiments.study.protocol.run_episodes`), then bisects between the last passing
speed before the first failure and that failure to :data:`TOL_KMH` (0.25 km/h). Passing need
not be monotone in speed: the pass speed is the bisected bracket's passing end, the lowest
failing speed its failing end, and a grid speed above the first failure at which the
controller passes again is reported as well.
Touching a cone: the env's band (a CG off the path by more than the band puts a corner
of a car aligned with the path past a cone) or, counting the car's own yaw, a corner of
the body at the axles past a cone wherever it lies within a lane
(:meth:`fourws_gym.envs.obstacle.ObstacleScenario.body_room`, from each run's ``s``,
``e_y`` and ``e_psi``): the pass speed is by both; the table also gives the pass speed
by the band alone.
``box-oracle`` is left out: it re-tunes its gains on each scenario, and at the speeds the
search visits no constant gains keep the band. ``box-obstacle``,
``box-scheduled-obstacle`` and ``state-feedback-obstacle`` are tuned for this table's pass
speed at its two mu (:mod:`agents.limit`); ``box``, ``box-scheduled`` and
``state-feedback`` are the curve's. The RL agents are the shipped ones: those of the curve
(transfer) and ``ppo-obstacle`` / ``sac-obstacle``, trained on the randomised obstacle
avoidance with a speed curriculum. The answer (:func:`answer`) states, per mu, the best
rear-steer controller's gain over 2WS and the best learned agent against the best
classical law.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

# the search (with the tuning of agents.limit): the table's grid and tolerance, there
from agents.limit import GRID_KMH, TOL_KMH, PassSpeed, search  # noqa: F401
from agents.rl import is_group

ENV_ID = "FourWS-ObstacleAvoidance-v0"
MUS = (1.0, 0.5)
TITLE = "The ISO 3888-2 obstacle avoidance: pass speed"
CONTROLLERS = ("2ws", "zero-sideslip", "box", "box-scheduled", "state-feedback",
               "box-obstacle", "box-scheduled-obstacle", "state-feedback-obstacle", "ppo",
               "sac", "ppo-curve", "sac-curve", "ppo-obstacle", "sac-obstacle")  # fmt: skip


def _runner(agent, mu: float, env_id: str = ENV_ID):
    """Runs of ``agent`` at entry speeds (km/h) on mu ``mu``, each run once (kept by speed:
    metrics, traces and ``body_room``, the least corner-to-cone room with the car's own
    yaw, m), and the two criteria: ``by_band(speeds)`` (the env completes the course) and
    ``by_body(speeds)`` (and no corner of the body passes a cone)."""
    import gymnasium as gym

    from experiments.study.protocol import run_episodes

    env = gym.make(env_id, **agent.env_kwargs).unwrapped
    scn = env.scenario_class(env.config, env.params)
    kept: dict[float, tuple[dict, dict]] = {}

    def run(speeds):
        new = [v for v in speeds if v not in kept]
        if new:
            scen = [{"speed": v / 3.6, "mu": mu, "direction": 1} for v in new]
            res = run_episodes(agent, scen, env_id=env_id, traces=True, obs_keys=("e_psi",))
            for v, (m, tr) in zip(new, res, strict=True):
                m = dict(m, body_room=scn.body_room(tr["s"], tr["lateral_error"], tr["e_psi"]))
                kept[v] = (m, tr)
        return [kept[v][0] for v in speeds]

    def by_band(speeds):
        return [bool(m["completed"]) for m in run(speeds)]

    def by_body(speeds):
        return [bool(m["completed"]) and m["body_room"] >= 0.0 for m in run(speeds)]

    return by_band, by_body, kept


def pass_speeds(names=CONTROLLERS, mus=MUS, grid=None, tol=TOL_KMH, log=print,
                env_id: str = ENV_ID, seeds=None) -> tuple[list[dict[str, Any]], dict]:  # fmt: skip
    """Every controller's pass speed at each mu: rows (controller, agent, mu, pass_kmh,
    fail_kmh, passes_above by the body criterion; band_pass_kmh, band_fail_kmh by the
    env's band alone; and beta, F_yx and e_y at the pass speed) and the traces of each
    (agent, mu) at its pass speed (``grid`` default :data:`GRID_KMH`; ``seeds`` the
    shipped RL seeds, default all). Names as the study's
    (:func:`~experiments.study.protocol.expand_controllers`; ``box-lane`` is tuned on the
    ISO 3888-1 lane change)."""
    from experiments.study.family import FAMILIES
    from experiments.study.protocol import expand_controllers

    agents = expand_controllers(names, seeds, fam=FAMILIES["lanechange"], log=log)
    rows, traces = [], {}
    for agent in agents:
        for mu in mus:
            by_band, by_body, kept = _runner(agent, mu, env_id)
            r = search(by_body, grid, tol)
            rb = search(by_band, grid, tol)
            row = {"controller": agent.controller, "agent": agent.name, "mu": mu,
                   "pass_kmh": r.pass_kmh, "fail_kmh": r.fail_kmh,
                   "passes_above": " ".join(f"{v:g}" for v in r.passes_above),
                   "band_pass_kmh": rb.pass_kmh, "band_fail_kmh": rb.fail_kmh,
                   "runs": len(kept)}  # fmt: skip
            if r.pass_kmh is not None:
                m, tr = kept[r.pass_kmh]
                row.update(max_abs_beta_deg=np.degrees(m["max_abs_beta"]),
                           rms_beta_deg=np.degrees(m["rms_beta"]),
                           min_F_yx_N=float(np.min(tr["F_yx"])),
                           max_abs_e_y_m=m["max_abs_e_y"],
                           body_room_cm=100.0 * m["body_room"])  # fmt: skip
                traces[(agent.name, mu)] = tr
            rows.append(row)
            if log:
                log(f"  {agent.name:<16} mu {mu:g}: passes up to {_kmh(r.pass_kmh)}, fails at "
                    f"{_kmh(r.fail_kmh)}; by the band alone {_kmh(rb.pass_kmh)} "
                    f"({len(kept)} runs)")  # fmt: skip
    return rows, traces


def _kmh(v) -> str:
    return "-" if v is None else f"{v:.2f} km/h"


def table(rows: list[dict[str, Any]]) -> str:
    """The pass-speed table (markdown): one row per controller, both mu; RL rows per seed
    and their mean over seeds."""
    mus = sorted({r["mu"] for r in rows}, reverse=True)
    head = ["controller"] + [f"{h} (μ {mu:g})" for mu in mus
                             for h in ("pass km/h", "lowest fail km/h", "band alone km/h",
                                       "max \\|β\\| °", "min F_yx N")]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    by = {}
    for r in rows:
        by.setdefault(r["agent"], {})[r["mu"]] = r
    for agent, per_mu in by.items():
        cells = [agent]
        for mu in mus:
            r = per_mu.get(mu, {})
            cells += [_num(r.get("pass_kmh")), _num(r.get("fail_kmh")),
                      _num(r.get("band_pass_kmh")), _num(r.get("max_abs_beta_deg"), "{:.1f}"),
                      _num(r.get("min_F_yx_N"), "{:.0f}")]  # fmt: skip
            if r.get("passes_above"):
                cells[-4] += f" (passes again at {r['passes_above']})"
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def answer(rows: list[dict[str, Any]], reference: str = "2ws") -> str:
    """One plain paragraph from the numbers: per mu, the reference's pass speed and the
    best other controller's, against the issue's target (at least 5 % faster at every
    mu)."""
    out, met = [], []
    for mu in sorted({r["mu"] for r in rows}, reverse=True):
        sel = [r for r in rows if r["mu"] == mu and r["pass_kmh"] is not None]
        ref = next((r for r in sel if r["agent"] == reference), None)
        others = [r for r in sel if r["agent"] != reference]
        if ref is None or not others:
            continue
        best = max(others, key=lambda r: r["pass_kmh"])
        gain = 100.0 * (best["pass_kmh"] / ref["pass_kmh"] - 1.0)
        met.append(gain >= 5.0)
        out.append(f"At μ {mu:g}, {reference} passes up to {ref['pass_kmh']:.2f} km/h and the "
                   f"best rear-steer controller, {best['agent']}, up to "
                   f"{best['pass_kmh']:.2f} km/h ({gain:+.1f} %).")  # fmt: skip
    if met:
        out.append("Target (the best rear-steer controller at least 5 % faster than "
                   f"{reference} at every μ): {'met' if all(met) else 'not met'}.")  # fmt: skip
    out += _learned_clauses(rows)
    return " ".join(out)


def _learned_clauses(rows: list[dict[str, Any]]) -> list[str]:
    """Per mu, the best learned agent (one seed of an RL group) against the best classical
    law, with each group's mean pass speed over its seeds (a seed that fails the grid's first
    speed counts as 0), against the target: within 1 km/h of the best classical law, or
    faster."""
    out, met = [], []
    for mu in sorted({r["mu"] for r in rows}, reverse=True):
        sel = [r for r in rows if r["mu"] == mu]
        learned = [r for r in sel if is_group(r["controller"]) and r["pass_kmh"] is not None]
        classical = [r for r in sel if not is_group(r["controller"]) and r["agent"] != "2ws"
                     and r["pass_kmh"] is not None]  # fmt: skip
        if not learned or not classical:
            continue
        best, law = (max(x, key=lambda r: r["pass_kmh"]) for x in (learned, classical))
        gap = best["pass_kmh"] - law["pass_kmh"]
        met.append(gap >= -1.0)
        groups = {}
        for r in sel:
            if is_group(r["controller"]):
                groups.setdefault(r["controller"], []).append(r["pass_kmh"] or 0.0)
        means = ", ".join(f"{g} {np.mean(v):.2f}" for g, v in groups.items())
        out.append(f"At μ {mu:g} the best learned agent, {best['agent']}, passes up to "
                   f"{best['pass_kmh']:.2f} km/h, {gap:+.2f} km/h against the best classical "
                   f"law, {law['agent']} (mean over seeds: {means}).")  # fmt: skip
    if met:
        out.append("Target (the best learned agent within 1 km/h of the best classical law, "
                   f"or faster, at every μ): {'met' if all(met) else 'not met'}.")  # fmt: skip
    return out


def _num(v, fmt="{:.2f}") -> str:
    return "–" if v is None else fmt.format(v)


def figure(rows: list[dict[str, Any]], traces: dict, path: Path) -> Path:
    """Pass speed per controller (bars, both mu), and each controller's beta(t) and e_y(t)
    at its own pass speed (mu 1)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.study.figures import save_figure

    fig, axes = plt.subplots(1, 3, figsize=(16, 4.2))
    agents = list(dict.fromkeys(r["agent"] for r in rows))
    mus = sorted({r["mu"] for r in rows}, reverse=True)
    x = np.arange(len(agents))
    for k, mu in enumerate(mus):
        v = [next((r["pass_kmh"] or 0.0 for r in rows if r["agent"] == a and r["mu"] == mu),
                  0.0) for a in agents]  # fmt: skip
        axes[0].bar(x + (k - 0.5) * 0.4, v, 0.4, label=f"μ {mu:g}")
    axes[0].set_xticks(x, agents, rotation=45, ha="right", fontsize=8)
    axes[0].set_ylabel("pass speed (km/h)")
    axes[0].legend()
    mu0 = mus[0]
    for a in agents:
        tr = traces.get((a, mu0))
        if tr is None:
            continue
        axes[1].plot(tr["t"], np.degrees(tr["beta"]), label=a, lw=1)
        axes[2].plot(tr["t"], tr["lateral_error"], label=a, lw=1)
    axes[1].set(xlabel="t (s)", ylabel="β (°)", title=f"β at each one's pass speed (μ {mu0:g})")
    axes[2].set(xlabel="t (s)", ylabel="e_y (m)", title=f"e_y at each one's pass speed "
                f"(μ {mu0:g})")  # fmt: skip
    axes[2].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    save_figure(fig, path)
    return path


def write(out: Path, names=CONTROLLERS, figures: bool = True, log=print,
          grid=None, seeds=None) -> dict[str, Any]:  # fmt: skip
    """The pass-speed search of ``names`` (RL ``seeds``: default all) over ``grid``
    (default :data:`GRID_KMH`):
    ``passspeed.csv``, ``passspeed.md`` and (with ``figures``) ``passspeed.png`` in
    ``out``."""
    from experiments import atomic
    from experiments.study.report import write_csv

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    grid = GRID_KMH if grid is None else grid
    rows, traces = pass_speeds(names, grid=grid, log=log, seeds=seeds)
    write_csv(out / "passspeed.csv", rows)
    md = ("The highest entry speed, held constant, at which each controller gets through "
          "without touching a cone: the env's band kept and no corner of the body (at the "
          "axles, with the car's own yaw) past a cone (a grid of "
          f"{len(grid)} speeds, {grid[0]:g}-{grid[-1]:g} km/h, the first failure bisected to "
          f"{TOL_KMH:g} km/h); band alone: the pass speed by the env's band only (a car "
          "aligned with the path); max |β| and the least F_yx (the most drag) at the pass "
          "speed."
          "\n\n" + (answer(rows) + "\n\n" if answer(rows) else "") + table(rows)
          + "\n")  # fmt: skip
    atomic.write_text(out / "passspeed.md", f"## {TITLE}\n\n{md}")
    files = [out / "passspeed.csv", out / "passspeed.md"]
    if figures:
        files.append(figure(rows, traces, out / "passspeed.png"))
    return {"rows": rows, "document": md, "files": files}
