"""The per-family classical baselines (agents.registry): the scheduled law of the hidden-mu
setting reads U alone, the state-feedback law acts as its formula on the observation, every
registered name loads and drives its family's nominal scenario, the shipped files are the
tunings their commands record, and names and arguments are checked."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest

import fourws_gym  # noqa: F401
from agents import load_policy, valid_names
from agents.baselines import BoxScheduledPolicy
from agents.registry import BASELINES, FAMILIES, baseline, pretrained_file
from agents.rl import policy_env_kwargs
from agents.state_feedback import (
    BOUNDS,
    PARAMS,
    FeedbackRollout,
    StateFeedbackPolicy,
    tune_state_feedback,
)
from agents.tuning import (
    MAXFEV_PER_PARAM,
    SCHEDULE_TERMS,
    SCHEDULE_TERMS_U,
    TuningRollout,
    band_constraints,
    in_band_scenarios,
    schedule_bounds,
    scheduled_gains,
    training_scenarios,
)
from experiments.study.family import FAMILIES as STUDY_FAMILIES
from fourws_gym.envs import layout

U_COEF = {"k1r": [0.03, 0.015, -0.01], "k2r": [-0.005, 0.0006]}
SF_GAINS = {"k1_0": 0.03, "k1_u": 0.01, "k2": -0.004, "K_beta": 0.7, "K_r": -0.3}


def _steps(env, policy, options, n=60):
    """The observations and the policy's actions over ``n`` steps from ``options``."""
    obs, _ = env.reset(seed=0, options=options)
    out = []
    for _ in range(n):
        act, _ = policy.predict(obs)
        out.append((obs, act))
        obs, _, te, tr, _ = env.step(act)
        assert not (te or tr)
    return out


# --- the hidden-mu scheduled law ----------------------------------------------------------------
def test_the_hidden_mu_schedule_never_reads_mu():
    """Two envs of the hidden-mu setting that differ only in the road's mu: the same actions
    at every step, whatever the observation's mu entry says; told mu, the actions differ."""
    sc = {"speed": 24.0, "radius": 120.0, "direction": 1}
    hidden = [gym.make("FourWS-CurveRandom-v0", observe_mu=False) for _ in range(2)]
    pols = [BoxScheduledPolicy(env, coef=U_COEF) for env in hidden]
    assert all(p.terms == SCHEDULE_TERMS_U and not p.observes_mu for p in pols)
    runs = [_steps(env, p, dict(sc, mu=mu))
            for env, p, mu in zip(hidden, pols, (0.55, 0.95), strict=True)]  # fmt: skip
    k1r, k2r = scheduled_gains(U_COEF, 24.0, None, SCHEDULE_TERMS_U)
    for (obs_a, act_a), (_, act_b) in zip(*runs, strict=True):
        np.testing.assert_array_equal(act_a, act_b)
        forged = obs_a.copy()
        forged[layout.OBS_INDEX["mu"]] = 0.3  # a mu entry the env would never write here
        np.testing.assert_array_equal(pols[0].predict(forged)[0], act_a)
        np.testing.assert_allclose(pols[0].gains(obs_a), (k1r, k2r), rtol=1e-6)
    told = [gym.make("FourWS-CurveRandom-v0") for _ in range(2)]
    coef = {"k1r": [0.03, 0.015, -0.01, 0.01, 0.0], "k2r": [-0.005, 0.0006, 0.002]}
    acts = [_steps(env, BoxScheduledPolicy(env, coef=coef), dict(sc, mu=mu), 1)[0][1]
            for env, mu in zip(told, (0.55, 0.95), strict=True)]  # fmt: skip
    assert not np.array_equal(*acts)


def test_box_scheduled_picks_the_coefficients_of_the_env_s_setting():
    told = load_policy("box-scheduled", gym.make("FourWS-Curve-v0"))
    hidden = load_policy("box-scheduled", gym.make("FourWS-Curve-v0", observe_mu=False))
    shipped = json.loads(pretrained_file("box_scheduled.json").read_text())["coef"]
    assert told.coef == shipped and told.terms == SCHEDULE_TERMS
    data = json.loads(pretrained_file("box_scheduled_hidden.json").read_text())
    assert hidden.coef == data["coef"] and hidden.terms == SCHEDULE_TERMS_U
    assert data["terms"] == {g: list(t) for g, t in SCHEDULE_TERMS_U.items()}
    assert data["setting"] == "hidden-mu"


def test_scheduled_law_errors_name_the_terms_and_mu():
    with pytest.raises(ValueError, match=r"k1r: the term\(s\) m, u m need mu"):
        scheduled_gains({"k1r": [0.0] * 5, "k2r": [0.0] * 3}, 25.0, None)
    with pytest.raises(ValueError, match=r"k2r needs 2 coefficients \(1, u\), got 3"):
        scheduled_gains({"k1r": [0.0] * 3, "k2r": [0.0] * 3}, 25.0, None, SCHEDULE_TERMS_U)
    env = gym.make("FourWS-Curve-v0", observe_mu=False)
    with pytest.raises(ValueError, match="k1r needs 3 coefficients"):
        BoxScheduledPolicy(env, coef={"k1r": [0.0] * 5, "k2r": [0.0] * 2})
    with pytest.raises(ValueError, match="coef must have the keys k1r and k2r"):
        BoxScheduledPolicy(env, coef={"k1r": [0.0] * 3})
    with pytest.raises(ValueError, match="coef must be finite"):
        BoxScheduledPolicy(env, coef={"k1r": [0.0, math.nan, 0.0], "k2r": [0.0] * 2})
    # the U-only bounds are the U-mu law's bounds of the same terms
    assert schedule_bounds(SCHEDULE_TERMS_U) == [*schedule_bounds()[:3], *schedule_bounds()[5:7]]


# --- the state-feedback law ---------------------------------------------------------------------
def test_the_state_feedback_action_is_its_formula_on_the_observation():
    env = gym.make("FourWS-Curve-v0", action_mode="delta_r")
    pol = StateFeedbackPolicy(env, gains=SF_GAINS)
    steps = _steps(env, pol, None, 120)
    S, I = layout.OBS_SCALES, layout.OBS_INDEX
    dr_max = math.radians(env.unwrapped.config.actuator.delta_r_max_deg)
    g = SF_GAINS
    for obs, act in steps:
        x = {k: float(obs[I[k]]) * S[I[k]] for k in ("theta_s", "dtheta_s", "beta", "r", "U",
                                                     "kappa")}  # fmt: skip
        k1 = g["k1_0"] + g["k1_u"] * (x["U"] - 25.0) / 10.0
        dr = (k1 * x["theta_s"] + g["k2"] * x["dtheta_s"] + g["K_beta"] * x["beta"]
              + g["K_r"] * (x["r"] - x["U"] * x["kappa"]))  # fmt: skip
        assert act.dtype == np.float32 and act[1] == 0.0
        assert act[0] == pytest.approx(np.clip(dr / dr_max, -1, 1), rel=1e-6, abs=1e-7)
    batch = np.stack([o for o, _ in steps])
    np.testing.assert_array_equal(pol.predict(batch)[0], np.stack([a for _, a in steps]))
    # the law reads theta_s, dtheta_s, beta, r, U and kappa, and nothing else
    forged = batch.copy()
    others = [i for k, i in I.items() if k not in ("theta_s", "dtheta_s", "beta", "r", "U",
                                                   "kappa")]  # fmt: skip
    forged[:, others] = 7.0
    np.testing.assert_array_equal(pol.predict(forged)[0], pol.predict(batch)[0])
    assert np.any(np.abs(batch[:, I["kappa"]]) > 0) and np.any(np.abs(batch[:, I["beta"]]) > 0)


def test_state_feedback_refuses_the_gains_mode_and_bad_gains():
    with pytest.raises(ValueError, match="acts through action_mode='delta_r'.*'gains'"):
        StateFeedbackPolicy(gym.make("FourWS-Curve-v0"), gains=SF_GAINS)
    env = gym.make("FourWS-Curve-v0", action_mode="delta_r")
    with pytest.raises(ValueError, match=r"missing \['K_r'\], unknown \['K_x'\]"):
        StateFeedbackPolicy(env, gains={**{k: 0.0 for k in PARAMS[:-1]}, "K_x": 1.0})
    with pytest.raises(ValueError, match="gains must be finite: K_beta = inf"):
        StateFeedbackPolicy(env, gains=dict(SF_GAINS, K_beta=math.inf))
    with pytest.raises(ValueError, match=r"observation must have 16 entries, got shape \(15,\)"):
        StateFeedbackPolicy(env, gains=SF_GAINS).predict(np.zeros(15))
    assert policy_env_kwargs("state-feedback-lanechange") == {"action_mode": "delta_r"}
    assert policy_env_kwargs("box-lanechange") == {}


def test_the_feedback_rollout_of_zero_gains_is_the_env_s_own_rollout():
    """Every car of the vector rollout measures what the single env's compiled rollout
    measures for the same rear angle (zero): J, the step nearest the band's edge, the
    episode's statistics."""
    scenarios = training_scenarios(3, env_id="FourWS-LaneChange-v0")
    runs = FeedbackRollout(scenarios, "FourWS-LaneChange-v0").run(dict.fromkeys(PARAMS, 0.0))
    roll = TuningRollout(env_id="FourWS-LaneChange-v0", randomize=True)
    for sc, m in zip(scenarios, runs, strict=True):
        ref = roll.run(k1r=0.0, k2r=0.0, scenario=sc)
        for key in ("cost", "rms_beta", "drag_work", "max_abs_e_y", "min_F_yx", "mean_F_yx"):
            assert getattr(m, key) == pytest.approx(getattr(ref, key), rel=1e-9), key
        assert (m.completed, m.progress, m.termination) == (ref.completed, 1.0, "")


def test_a_short_state_feedback_tuning_keeps_the_band_within_its_bounds():
    scenarios = training_scenarios(2, env_id="FourWS-LaneChange-v0")
    r = tune_state_feedback(scenarios, maxfev=80, env_id="FourWS-LaneChange-v0")
    assert r["success"] and r["nfev"] <= 80 and set(r["gains"]) == set(PARAMS)
    for p in PARAMS:
        assert BOUNDS[p][0] <= r["gains"][p] <= BOUNDS[p][1], p
    assert band_constraints(r["runs"]).min() >= 0.0
    assert r["cost"] == pytest.approx(np.mean([m.cost for m in r["runs"]]), rel=1e-12)


def test_in_band_scenarios_drop_only_those_no_constant_gains_drive_in_the_band():
    """The split-mu curve's nominal scenario (25 m/s on R 100 m over a mu 0.5 patch: 0.64 g
    against 0.5 g of friction) is beyond every law; a gentle one is kept."""
    roll = TuningRollout(env_id="FourWS-CurveSplitMu-v0", randomize=True)
    hard = {"speed": 25.0, "radius": 100.0, "mu": 1.0, "direction": 1}
    easy = {"speed": 16.0, "radius": 200.0, "mu": 0.9, "direction": -1}
    kept, dropped = in_band_scenarios([hard, easy], rollout=roll)
    assert (kept, dropped) == ([easy], [hard])
    for k1r in (-0.06, 0.0, 0.06):  # (a spot check of the claim on the hard one)
        m = roll.run(k1r=k1r, k2r=0.0, scenario=hard)
        assert m.worst_e_y > m.worst_band  # (the rollout drives on outside the band)


# --- the registry -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def drives():
    """Per family, the scenarios a law must complete: its nominal one where some constant
    gains drive it in the band (else its first training draw that some constant gains
    drive, and the nominal one is beyond every law: each ends it at the band)."""
    out = {}
    for fam in FAMILIES:
        f = STUDY_FAMILIES[fam]
        roll = TuningRollout(env_id=f.nominal_env, randomize=True)
        nominal = f.nominal_scenario()
        kept, _ = in_band_scenarios([nominal], rollout=roll)
        if kept:
            out[fam] = (nominal, None)
        else:
            first, _ = in_band_scenarios(training_scenarios(4, env_id=f.nominal_env), rollout=roll)
            out[fam] = (first[0], nominal)
    assert out["curve"][1] is None and out["lanechange"][1] is None
    return out


def _episode(env, pol, scenario):
    obs, _ = env.reset(seed=0, options=scenario)
    for _ in range(2000):
        obs, reward, te, tr, info = env.step(pol.predict(obs)[0])
        assert np.isfinite(reward) and np.all(np.isfinite(obs))
        if te or tr:
            return tr and not te, info["termination"]
    raise AssertionError("no end within 2000 steps")


@pytest.mark.parametrize("name", [n for n, b in BASELINES.items() if b.family != "obstacle"])
def test_each_classical_name_loads_and_completes_its_family_s_nominal_scenario(name, drives):
    b = baseline(name)
    fam = "curve" if b.family == "any" else b.family
    settings = [{}, {"observe_mu": False}] if b.kind == "scheduled" else [{}]
    scenario, beyond = drives[fam]
    for kw in settings:
        env = gym.make(STUDY_FAMILIES[fam].nominal_env, randomize=True, **b.env_kwargs, **kw)
        pol = load_policy(name, env)
        assert pol.name == name
        assert _episode(env, pol, scenario) == (True, ""), (name, kw)
        if beyond is not None:
            assert _episode(env, pol, beyond) == (False, "band_exit"), (name, kw)


def test_the_registry_s_files_are_the_tunings_their_commands_record():
    """Each per-family law's file: the family's training scenarios (of its family's env),
    the setting's terms, a budget of MAXFEV_PER_PARAM per parameter, the regenerating
    command."""
    n_params = {"constant": 2, "state-feedback": len(PARAMS)}
    for b in BASELINES.values():
        for f in b.files():
            assert pretrained_file(f).is_file(), f
        if b.tuned_on != "training" or b.file == "box_scheduled.json":
            continue
        env_id = STUDY_FAMILIES[b.family].nominal_env
        scenarios = training_scenarios(env_id=env_id)
        files = [(b.file, False)] + ([(b.hidden_file, True)] if b.hidden_file else [])
        for f, hidden in files:
            if b.file == "box_scheduled.json" and not hidden:
                continue  # (the lead's shipped file, of the same command's problem)
            data = json.loads(pretrained_file(f).read_text())
            kept, excluded = data["training_scenarios"], data.get("excluded_scenarios", [])
            assert sorted(map(str, kept + excluded)) == sorted(map(str, scenarios)), f
            assert kept == [sc for sc in scenarios if sc in kept], f  # (in draw order)
            assert len(kept) >= 0.8 * len(scenarios), f
            assert (data["family"], data["env_id"]) == (b.family, env_id), f
            assert data["setting"] == ("hidden-mu" if hidden else "told-mu"), f
            flag = " --hidden-mu" if hidden else ""
            assert data["command"] == (f"fourws optimize --problem baseline --controller "
                                       f"{b.name}{flag} --seed 0 --write-baseline"), f  # fmt: skip
            if b.kind == "scheduled":
                terms = SCHEDULE_TERMS_U if hidden else SCHEDULE_TERMS
                n = sum(map(len, terms.values()))
                assert data["terms"] == {g: list(t) for g, t in terms.items()}, f
            else:
                n = n_params[b.kind]
            assert 0 < data["nfev"] <= MAXFEV_PER_PARAM * n, f
            assert math.isfinite(data["cost"]) and data["cost"] > 0, f


def test_registry_errors_list_the_valid_names():
    env = gym.make("FourWS-LaneChange-v0")
    with pytest.raises(ValueError, match="unknown controller 'box-lane-change'; valid: .*"
                       "box-lanechange.*state-feedback-lanechange.*box-scheduled-splitmu"):
        load_policy("box-lane-change", env)
    with pytest.raises(ValueError, match=r"load_policy\('box-splitmu'\) needs the env"):
        load_policy("box-splitmu")
    with pytest.raises(ValueError, match="unknown classical controller 'nope'; valid: box, "):
        baseline("nope")
    assert set(BASELINES) <= set(valid_names())
    for fam in FAMILIES[1:]:
        for stem in ("box", "box-scheduled", "state-feedback"):
            b = baseline(f"{stem}-{fam}")
            assert b.family == fam and b.tuned_on == "training"
    assert {b.family for b in BASELINES.values()} <= {*FAMILIES, "obstacle", "any"}
    assert set(FAMILIES) <= set(STUDY_FAMILIES)


def test_optimize_refuses_a_baseline_without_controller_and_hidden_mu_of_a_law_without_mu(
        tmp_path, capsys):  # fmt: skip
    from experiments import cli

    with pytest.raises(SystemExit) as e:
        cli.main(["optimize", "--problem", "baseline", "--out", str(tmp_path)])
    assert e.value.code == 2
    assert "--problem baseline needs --controller (one of box-scheduled, state-feedback, " \
        in capsys.readouterr().err  # fmt: skip
    with pytest.raises(SystemExit) as e:
        cli.main(["optimize", "--problem", "baseline", "--controller", "box-splitmu",
                  "--hidden-mu", "--out", str(tmp_path)])  # fmt: skip
    assert e.value.code == 2
    assert "--hidden-mu: box-splitmu's law does not read mu" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        cli.main(["optimize", "--problem", "rear", "--hidden-mu", "--out", str(tmp_path)])
    assert "--controller and --hidden-mu go with --problem baseline" in capsys.readouterr().err
