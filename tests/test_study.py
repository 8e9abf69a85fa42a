"""The study's machinery over every scenario family: training on every registered id, the
family registry, ``fourws compare --scenario``, the rear-steer rate column and the strata."""

import json
import math

import pytest

from experiments import train as T


def test_train_accepts_every_registered_id_with_hyperparameters_for_each():
    from fourws_gym.envs import ENVS

    assert set(T.ENV_IDS) == set(ENVS)
    for algo in T.ALGOS:
        curve = T.load_hyperparams(algo, "FourWS-CurveRandom-v0")
        for env_id in ENVS:
            hp = T.load_hyperparams(algo, env_id)
            assert hp["n_timesteps"] > 0 and hp["policy"] == "MlpPolicy"
            if env_id.endswith("Random-v0"):  # the curve's entry, reused (see the file)
                assert hp == curve


@pytest.mark.parametrize("env_id", ["FourWS-LaneChangeRandom-v0", "FourWS-CurveSplitMuRandom-v0"])
def test_tiny_train_on_another_family(env_id, tmp_path):
    from experiments.cli import main

    out = tmp_path / "run"
    main(["train", "--algo", "ppo", "--env", env_id, "--timesteps", "64", "--n-envs", "2",
          "--eval-episodes", "1", "--eval-freq", "64", "--no-progress", "--no-tensorboard",
          "--out", str(out)])  # fmt: skip
    rec = json.loads((out / "run.json").read_text())
    assert rec["env_id"] == env_id
    assert rec["n_timesteps"] >= 64
    assert (out / "final_model.zip").is_file()


def test_train_refuses_an_unregistered_id(capsys):
    from experiments.cli import main

    with pytest.raises(SystemExit) as e:
        main(["train", "--algo", "ppo", "--env", "FourWS-Nope-v0"])
    assert e.value.code == 2
    assert "invalid choice: 'FourWS-Nope-v0'" in capsys.readouterr().err


# --- the family registry ---------------------------------------------------------------------
def test_every_family_names_registered_ids_and_its_scenarios_keys():
    import gymnasium as gym

    from experiments.study.family import FAMILIES

    assert set(FAMILIES) == {"curve", "splitmu", "lanechange"}
    for name, fam in FAMILIES.items():
        assert fam.name == name
        for env_id in (fam.nominal_env, fam.random_env):
            assert env_id in T.ENV_IDS
        nominal = fam.nominal_scenario()
        assert set(nominal) == set(fam.scenario_keys) == set(fam.test_scenarios(1)[0])
        assert gym.make(fam.random_env).unwrapped.scenario_of(2_000_003) == fam.test_scenarios(
            4)[3]  # fmt: skip
        assert fam.nominal_title and fam.controllers


def test_family_lookup_names_the_valid_ones():
    from experiments.study.family import family

    assert family("lanechange").random_env == "FourWS-LaneChangeRandom-v0"
    with pytest.raises(ValueError, match="unknown scenario family 'slalom'; valid: curve, "
                                         "splitmu, lanechange"):  # fmt: skip
        family("slalom")


def test_the_band_of_the_figures_comes_from_the_course():
    import numpy as np

    from experiments.study.family import FAMILIES

    curve = FAMILIES["curve"].course()
    assert np.all(np.asarray(curve.band_at(np.linspace(0, curve.length, 50))) == 1.5)
    fam = FAMILIES["lanechange"]
    lane = fam.course()
    s = np.linspace(0, lane.length, 400)
    widths = set(np.round(np.asarray(fam.band_at(s)), 6))
    assert len(widths) > 1  # the lanes' own half-widths, not one constant
    assert fam.stratum(fam.nominal_scenario()) == "below"


# --- strata ----------------------------------------------------------------------------------
def test_demand_is_u2_kappa_over_mu_g():
    from experiments.study.family import STRATUM_LIMIT, demand, stratum
    from fourws_gym.envs.config import G

    sc = {"speed": 20.0, "radius": 100.0, "mu": 0.8, "direction": 1}
    assert demand("FourWS-CurveRandom-v0", sc) == pytest.approx(400.0 / 100.0 / (0.8 * G))
    assert stratum("FourWS-CurveRandom-v0", sc) == "below"
    fast = {**sc, "speed": math.sqrt(1.01 * STRATUM_LIMIT * 0.8 * G * 100.0)}
    assert stratum("FourWS-CurveRandom-v0", fast) == "above"


def test_every_distribution_reaches_the_adhesion_limit():
    """RandomConfig.max_lateral_acc is 0.9 by default: every family's randomised env draws
    demands above the stratum limit, up to 0.9 mu g and never beyond."""
    from experiments.study.family import FAMILIES, demand
    from fourws_gym.envs.config import RandomConfig

    assert RandomConfig().max_lateral_acc == 0.9
    for fam in FAMILIES.values():
        d = [demand(fam.random_env, sc) for sc in fam.test_scenarios(60)]
        assert max(d) <= 0.9 + 1e-12, fam.name
        assert max(d) > 0.85 and sum(x > 0.75 for x in d) >= 5, (fam.name, max(d))


def test_stratified_draw_puts_a_third_above_the_limit():
    import gymnasium as gym

    from experiments.study.family import demand, stratified_scenarios

    kw = {"max_lateral_acc": 0.9}
    for env_id in ("FourWS-CurveRandom-v0", "FourWS-LaneChangeRandom-v0"):
        drawn = stratified_scenarios(env_id, 9, seed=2_000_000, env_kwargs=kw)
        seeds = [s for s, _ in drawn]
        assert seeds == sorted(set(seeds)) and seeds[0] >= 2_000_000
        d = [demand(env_id, sc) for _, sc in drawn]
        assert sum(x > 0.75 for x in d) == 3 and sum(x <= 0.75 for x in d) == 6
        assert max(d) <= 0.9 + 1e-12
        env = gym.make(env_id, **kw).unwrapped
        assert all(env.scenario_of(s) == sc for s, sc in drawn)  # what reset(seed=s) drives
    with pytest.raises(ValueError, match=r"0 of the 3 scenarios demand > 0.75 μg in 500 draws"):
        stratified_scenarios("FourWS-CurveRandom-v0", 9, max_draws=500,
                             env_kwargs={"max_lateral_acc": 0.75})  # stops at 0.75 μg


def test_the_study_draws_its_test_set_stratified():
    from experiments.study.family import FAMILIES, demand, stratified_scenarios
    from experiments.study.plan import Study

    fam = FAMILIES["curve"]
    st = Study(fam, [], n_test=9)
    scs = st.draw()
    assert list(zip(st.seeds, scs, strict=True)) == stratified_scenarios(fam.random_env, 9)
    assert sum(demand(fam.random_env, sc) > 0.75 for sc in scs) == 3
    assert st.draw() is scs  # drawn once


def test_an_empty_stratum_reads_no_scenarios():
    from experiments.study.protocol import Episode
    from experiments.study.report import strata_table

    m = {"cost": 0.1, "rms_beta": 0.01, "drag_work": 1.0, "max_abs_beta": 0.01,
         "max_abs_e_y": 0.1, "completed": True, "termination": ""}  # fmt: skip
    eps = [Episode(c, c, None, "test", i, {}, m, stratum="below")
           for c in ("box", "box-oracle") for i in range(2)]  # fmt: skip
    text = strata_table(eps)
    assert "**Held-out test set, demand > 0.75 μg**: no scenarios." in text
    assert "**Held-out test set, demand ≤ 0.75 μg** (2 scenarios;" in text


# --- the rear-steer rate ---------------------------------------------------------------------
def test_rear_rate_rms_is_the_rms_of_the_per_step_change():
    import numpy as np

    from experiments import metrics as M

    assert M.step_rate_rms([0.0, 0.1, 0.3]) == pytest.approx(math.sqrt((0.1**2 + 0.2**2) / 2))
    assert M.step_rate_rms([0.2]) == 0.0 and M.step_rate_rms(np.full(9, 0.3)) == 0.0
    z = np.zeros(3)
    m = M.episode_metrics(z, z, z, z, 20.0, 0.05, delta_r=[0.0, 0.01, -0.01])
    assert m[M.RATE_METRIC] == pytest.approx(math.sqrt((0.01**2 + 0.02**2) / 2))
    assert M.RATE_METRIC not in M.episode_metrics(z, z, z, z, 20.0, 0.05)
    with pytest.raises(ValueError, match="delta_r must have one value per step"):
        M.episode_metrics(z, z, z, z, 20.0, 0.05, delta_r=[0.0])


def test_every_episode_reports_its_rear_rate_from_its_own_trace():
    from experiments import metrics as M
    from experiments.study import protocol as P

    agents = P.expand_controllers(["2ws", "zero-sideslip"])
    scs = [None, {"speed": 22.0, "radius": 90.0, "mu": 0.9, "direction": -1}]
    for agent in agents:
        for m, tr in P.run_episodes(agent, scs, "FourWS-CurveRandom-v0", traces=True):
            assert m[M.RATE_METRIC] == pytest.approx(M.step_rate_rms(tr["delta_r"]), rel=1e-12)
            if agent.name == "2ws":
                assert m[M.RATE_METRIC] == 0.0  # the rear wheels never steer
            else:
                assert m[M.RATE_METRIC] > 0.0


# --- compare --scenario ----------------------------------------------------------------------
def test_compare_one_family_writes_one_document_without_tables_of_dashes(tmp_path):
    import csv

    import gymnasium as gym

    from experiments.cli import main

    out = tmp_path / "lc"
    assert main(["compare", "--scenario", "lanechange", "--n-test", "2", "--no-figures",
                 "--workers", "1", "--out", str(out)]) == 0  # fmt: skip
    text = (out / "summary.md").read_text()
    assert text.startswith("**The ISO 3888-1 lane change.** μ hidden: At ≤ 0.75 μg (1 "
                           "scenario) the controllers complete 2ws ")  # the answer first
    assert ("\n### The ISO 3888-1 lane change, μ hidden\n\n**The ISO 3888-1 lane change, μ "
            "hidden.** On the 2 held-out test scenarios the controllers complete: ") in text
    hidden, told = text.split("### The ISO 3888-1 lane change, μ hidden\n")[1].split(
        "### The ISO 3888-1 lane change, μ told\n")  # fmt: skip
    # mu-told agents are evaluated with mu told only, and the hidden tables name them
    assert "| ppo |" in told and "| ppo |" not in hidden
    assert "| ppo-told-lanechange |" in told and "| ppo-told-lanechange |" not in hidden
    note = ("μ told agents, evaluated in the μ told tables only: ppo (3 seeds), "
            "ppo-told-lanechange (3 seeds).")  # fmt: skip
    assert note in hidden
    # the classical laws run in both (box-scheduled on U alone where mu is hidden)
    for c in ("box", "box-scheduled", "box-lane", "box-oracle", "2ws", "zero-sideslip"):
        assert f"| {c} |" in hidden and f"| {c} |" in told
    for title in ("Nominal ISO 3888-1 lane change (80 km/h, μ 1)", "Held-out test set",
                  "Test set on a plant nobody was tuned or trained on: mass and yaw inertia"):
        assert f"**{title}" in text
    assert "δr rate RMS (deg/step)" in text and "| box-lane |" in text
    for line in text.splitlines():  # every row of a controller that completes has numbers
        cells = [c.strip() for c in line.strip("|").split("|")]
        if line.startswith("| ") and cells[0] != "controller" and not cells[2].startswith("0 "):
            assert cells[3] != "–", line
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert {r["family"] for r in rows} == {"lanechange"}
    assert {r["setting"] for r in rows} == {"hidden-mu", "told-mu"}
    assert {r["set"] for r in rows} == {"nominal", "test", "plant:calspan", "plant:heavy",
                                        "plant:low-mu"}  # fmt: skip
    drawn = list(csv.DictReader((out / "test_scenarios_lanechange.csv").open()))
    env = gym.make("FourWS-LaneChangeRandom-v0").unwrapped
    assert [env.scenario_of(int(r["seed"]))["speed"] for r in drawn] == [
        float(r["speed"]) for r in drawn]  # each scenario with the seed it was drawn from
    eps = list(csv.DictReader((out / "episodes.csv").open()))
    test = {e["scenario_id"]: e["stratum"] for e in eps if e["set"] == "test"}
    assert sorted(test.values()) == ["above", "below"] and "radius_m" not in eps[0]
    for set_ in ("Held-out test set", "Test set on a plant nobody was tuned or trained on: "
                 "CALSPAN tyre instead of the Magic Formula"):  # every set per stratum
        assert f"**{set_}, demand ≤ 0.75 μg** (1 scenario;" in text
        assert f"**{set_}, demand > 0.75 μg** (1 scenario;" in text
    assert all(float(e["rear_rate_rms_rad"]) >= 0.0 for e in eps)


def test_each_agent_declares_its_information_setting():
    from experiments.study.family import SETTINGS, setting_of
    from experiments.study.protocol import Agent, expand_controllers

    assert list(SETTINGS) == ["hidden-mu", "told-mu"]  # the primary setting first
    assert SETTINGS["hidden-mu"] == {"observe_mu": False}
    assert setting_of({"observe_mu": False}) == "hidden-mu"
    assert setting_of({}) == setting_of({"observe_mu": True}) == "told-mu"
    got = {a.name: a.setting for a in expand_controllers(["box", "box-scheduled", "box-oracle",
                                                          "2ws", "ppo_seed0", "ppo-curve"])}
    # (box-scheduled: U and mu where mu is told, U alone where hidden: every setting)
    assert got == {"box": None, "box-scheduled": None, "box-oracle": None, "2ws": None,
                   "ppo_seed0": "told-mu", "ppo-curve_seed0": "hidden-mu",
                   "ppo-curve_seed1": "hidden-mu", "ppo-curve_seed2": "hidden-mu"}  # fmt: skip
    hidden = Agent("ppo", "x.zip", 0, {"observe_mu": False}, setting="hidden-mu")
    assert hidden.runs_in("hidden-mu") and not hidden.runs_in("told-mu")
    assert Agent("box", "box").runs_in("hidden-mu") and Agent("box", "box").runs_in("told-mu")


def test_compare_refuses_an_unknown_family(capsys):
    from experiments.cli import main

    with pytest.raises(SystemExit) as e:
        main(["compare", "--scenario", "slalom"])
    assert e.value.code == 2
    assert "invalid choice: 'slalom'" in capsys.readouterr().err


# --- the oracle-cache API ----------------------------------------------------------------------
def test_oracle_cache_api_and_a_scenario_without_in_band_gains(monkeypatch):
    import gymnasium as gym

    from agents import baselines

    monkeypatch.setattr(baselines, "_ORACLE_CACHE", {})
    env = gym.make("FourWS-CurveSplitMuRandom-v0")
    oracle = baselines.BoxOraclePolicy(env)
    # U^2/R on the mu x 0.5 patch: 25^2 / 100 / (0.5 g) = 1.27 of its adhesion (a scenario
    # set explicitly: the randomised draws stop at 0.9)
    bad = {"speed": 25.0, "radius": 100.0, "mu": 1.0, "direction": 1}
    key = oracle.cache_key(bad)
    assert key == (oracle.config_key, baselines.scenario_key(bad), 0)
    assert baselines.oracle_cache_get(key) is None
    assert oracle.tune_many([bad], workers=1, strict=False) == [None]
    assert baselines.oracle_cache_get(key) is None  # nothing cached for it
    with pytest.raises(RuntimeError, match="box-oracle: no in-band gains for scenario"):
        oracle.tune_many([bad], workers=1)
    baselines.oracle_cache_put([(key, (0.01, -0.02))])
    assert baselines.oracle_cache_get(key) == (0.01, -0.02) == oracle.gains_for(bad)


# --- one owner per helper, no circles ----------------------------------------------------------
def _project_imports(path):
    """The experiments.* modules that ``path`` imports (anywhere in the file)."""
    import ast

    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            if node.module == "experiments":
                out |= {f"experiments.{a.name}" for a in node.names}
            elif node.module.startswith("experiments."):
                out.add(node.module)
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("experiments.")}
    return out


def test_no_import_circle_among_the_experiments_modules():
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent / "experiments"
    graph = {}
    for f in [*root.glob("*.py"), *root.glob("study/*.py")]:
        rel = f.relative_to(root.parent).with_suffix("")
        name = ".".join(rel.parts).removesuffix(".__init__")
        graph[name] = _project_imports(f) - {name}
    assert "experiments.train" not in graph["experiments.train_rllib"]
    assert "experiments.train" not in graph["experiments.runs"]

    def cycle_from(node, stack):
        for nxt in graph.get(node, ()):
            if nxt in stack:
                return [*stack[stack.index(nxt):], nxt]
            found = cycle_from(nxt, [*stack, nxt])
            if found:
                return found
        return None

    for name in graph:
        assert cycle_from(name, [name]) is None, name


def test_two_families_over_two_workers_give_the_serial_files(tmp_path):
    from experiments import evaluate as E
    from experiments.study.family import FAMILIES

    def files(workers):
        studies = [E.Study(FAMILIES[n], E.expand_controllers(["box", "box-oracle", "2ws"],
                                                             fam=FAMILIES[n]), 3)
                   for n in ("splitmu", "lanechange")]  # fmt: skip
        parts = E.evaluate_families(studies, log=None, workers=workers)
        out = tmp_path / f"w{workers}"
        E.write_results([e for eps, _ in parts for e in eps],
                        {st.fam.name: scs for st, (_, scs) in zip(studies, parts, strict=True)},
                        out, figures=False)  # fmt: skip
        return {p.name: p.read_bytes() for p in sorted(out.iterdir())}

    one, two = files(1), files(2)
    assert one == two
    assert {"test_scenarios_splitmu.csv", "test_scenarios_lanechange.csv"} <= set(one)
    text = one["summary.md"].decode()
    assert "### The split-μ curve" in text and "### The ISO 3888-1 lane change" in text
    assert "– %" not in text


# --- the oracle: a bound under the same margin rule ---------------------------------------------
def test_the_oracle_bounds_every_constant_gain_law_that_keeps_the_rule():
    """On the lane change at 21.1 m/s, mu 0.92 the oracle starts from the best of the other
    constant-gain laws' gains (2WS, zero-sideslip, box, box-scheduled, box-lane) that keeps
    the band and its margin over the whole path: its J is at most each of theirs."""
    import gymnasium as gym

    from agents.baselines import BoxOraclePolicy
    from agents.tuning import band_constraints, tune_constant

    oracle = BoxOraclePolicy(gym.make("FourWS-LaneChangeRandom-v0"))
    sc = {"speed": 21.1, "mu": 0.92, "direction": 1}
    cands = oracle.candidates_for(sc)
    assert len(cands) == 5 and cands[0] == (0.0, 0.0)
    lane = tune_constant(None, rollout=oracle.tuning_rollout())  # box-lane, the nominal's
    assert cands[4] == (lane["gains"]["k1r"], lane["gains"]["k2r"])
    roll = oracle.tuning_rollout()
    runs = [roll.run(k1r=a, k2r=b, scenario=sc) for a, b in cands]
    keep = [m.cost for m in runs if m.completed and band_constraints([m])[0] >= 0.0]
    assert keep  # some law keeps the rule here
    k1r, k2r = oracle.gains_for(sc, retune=True)
    m = roll.run(k1r=k1r, k2r=k2r, scenario=sc)
    assert m.completed and m.room >= 0.0
    assert m.cost <= min(keep)
    plain = tune_constant(sc, rollout=roll)  # here the tuning alone beats every candidate
    assert (k1r, k2r) == (plain["gains"]["k1r"], plain["gains"]["k2r"])
    # a short budget leaves the tuning above a candidate: it runs again from it, never above
    short = tune_constant(sc, rollout=roll, maxfev=50)
    assert short["success"] and short["cost"] > plain["cost"]
    again = tune_constant(sc, rollout=roll, maxfev=50, candidates=[(k1r, k2r), (0.0, 0.0)])
    assert again["cost"] <= plain["cost"] and "(from the best candidate)" in again["message"]
    assert again["nfev"] > short["nfev"]


def test_a_scenario_without_in_band_gains_is_an_oracle_failure(tmp_path):
    """A split-mu scenario at 1.27 of the patch's adhesion (25 m/s on R 100 m, set
    explicitly: the randomised draws stop at 0.9) has no constant gains that keep the band:
    box-oracle's episode there is an oracle failure (not driven, not completed, no metrics),
    not box's gains in disguise."""
    import csv

    from experiments import evaluate as E
    from experiments.study.family import FAMILIES
    from experiments.study.protocol import ORACLE_FAILURE

    fam = FAMILIES["splitmu"]
    bad = {"speed": 25.0, "radius": 100.0, "mu": 1.0, "direction": 1}
    ok = {"speed": 20.0, "radius": 120.0, "mu": 0.9, "direction": 1}
    logs = []
    st = E.Study(fam, E.expand_controllers(["box-oracle", "box"], fam=fam), scenarios=[ok, bad])
    ((eps, _),) = E.evaluate_families([st], log=logs.append, traces=False)
    by = {(e.agent, e.set, e.scenario_id): e for e in eps}
    fail = by[("box-oracle", "test", 1)].metrics
    assert fail["termination"] == ORACLE_FAILURE and not fail["completed"]
    assert fail["length"] == 0 and fail["cost"] is None
    assert by[("box-oracle", "test", 0)].metrics["completed"]
    assert by[("box", "test", 1)].metrics["length"] > 0  # box drives it (and leaves the band)
    assert any("reported as oracle failures" in line for line in logs)
    E.write_results(eps, [ok, bad], tmp_path, figures=False)
    rows = [r for r in csv.DictReader((tmp_path / "episodes.csv").open())
            if r["agent"] == "box-oracle" and r["scenario_id"] == "1"]  # fmt: skip
    assert rows[0]["termination"] == ORACLE_FAILURE and rows[0]["cost"] == ""
    assert "nan" not in (tmp_path / "episodes.csv").read_text().lower()


def test_the_answer_per_family_is_one_paragraph_per_setting_and_stratum():
    from experiments.study.family import FAMILIES
    from experiments.study.protocol import Episode, oracle_failure_metrics
    from experiments.study.report import document, family_answer

    def m(cost, done=True):
        return {"cost": cost, "rms_beta": 0.01, "drag_work": 1.0, "max_abs_beta": 0.01,
                "max_abs_e_y": 0.1, "completed": done, "termination": ""}  # fmt: skip

    eps = []
    for setting in ("hidden-mu", "told-mu"):
        for i, strat in enumerate(("below", "below", "above")):
            o = oracle_failure_metrics() if i == 2 else m(0.1)
            eps.append(Episode("box-oracle", "box-oracle", None, "test", i, {}, o,
                               setting=setting, stratum=strat))  # fmt: skip
            eps.append(Episode("box", "box", None, "test", i, {}, m((0.08, 0.1, 0.11)[i]),
                               setting=setting, stratum=strat))  # fmt: skip
    text = family_answer(eps, FAMILIES["curve"])
    assert "\n" not in text and text.startswith("**The curve.** μ hidden: At ≤ 0.75 μg (2 "
                                                "scenarios) the controllers complete box-oracle "
                                                "2, box 2; ")  # fmt: skip
    assert "box has the lowest J against box-oracle (-10.0 %)" in text  # 0.09 vs 0.10, paired
    assert "At > 0.75 μg (1 scenario) the controllers complete box-oracle 0, box 1" in text
    assert text.count("(oracle failures)") == 2 and text.index(" μ told: ") > 0
    doc, _, _ = document(eps)
    assert doc.startswith(text + "\n")  # the answer opens the document


def test_every_rl_group_counts_as_a_learned_agent_in_the_criteria():
    from agents.rl import is_group
    from experiments.study.report import target_report

    assert all(is_group(n) for n in ("ppo", "sac", "ppo-curve", "sac-curve", "ppo-lanechange",
                                     "ppo-told-lanechange", "sac-told-splitmu"))  # fmt: skip
    assert not any(is_group(n) for n in ("box-scheduled", "ppo_seed0", "ppo-road", "2ws", "",
                                         "ppo-told-residual-curve", "told"))  # fmt: skip

    def row(controller, setting, d_sched, d_oracle, completed=17):
        return {"family": "curve", "setting": setting, "controller": controller, "set": "test",
                "completed": completed, "n_episodes": 17,
                "dJ_vs_box-scheduled": d_sched, "dJ_vs_box-scheduled_std": 0.01,
                "dJ_vs_box-oracle": d_oracle, "dJ_vs_box-oracle_std": 0.02}  # fmt: skip

    rows = [row("box-oracle", "hidden-mu", -0.2, 0.0), row("ppo-curve", "hidden-mu", -0.15, 0.03),
            row("sac-curve", "hidden-mu", 0.2, 0.3, completed=14)]  # fmt: skip
    text = target_report(rows).splitlines()
    assert text == [
        "ppo-curve: completes 17 of 17 test scenarios (criterion: all); J -15.0 ± 1.0 % vs "
        "box-scheduled (criterion: at least 10 % below: met); J +3.0 ± 2.0 % vs box-oracle "
        "(criterion: within 2 %: not met)",
        "sac-curve: completes 14 of 17 test scenarios (criterion: all); J +20.0 ± 1.0 % vs "
        "box-scheduled (criterion: at least 10 % below: not met); J +30.0 ± 2.0 % vs "
        "box-oracle (criterion: within 2 %: not met)",
    ]
