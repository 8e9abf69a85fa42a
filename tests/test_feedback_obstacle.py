"""``state-feedback-obstacle``: the state-feedback law tuned for the pass speed on the ISO
3888-2 obstacle avoidance (:func:`agents.limit.tune_feedback`), its batched runs
(:class:`agents.limit.FeedbackPassRollout`) and the lockstep search they run."""

from __future__ import annotations

import functools
import json
import math

import gymnasium as gym
import numpy as np
import pytest

import fourws_gym  # noqa: F401
from agents import limit as L
from agents import load_policy
from agents.registry import baseline
from agents.rl import valid_names
from agents.state_feedback import BOUNDS, PARAMS, StateFeedbackPolicy
from agents.tuning import MAXFEV_PER_PARAM, UNCLIPPED
from experiments.study import passspeed as PS
from fourws_gym.envs.layout import OBS_INDEX, OBS_SCALES

ID = "FourWS-ObstacleAvoidance-v0"
NAME = "state-feedback-obstacle"
SMALL_GRID = (25.0, 30.0, 35.0)
#: Gains of the law with every term at work (the curve's tuning, rounded): it passes at
#: 40 km/h and fails at 70 km/h on mu 1, passes at 25 and fails at 45 on mu 0.5.
GAINS = {"k1_0": 0.0187, "k1_u": 0.009, "k2": -0.0158, "K_beta": -3.37, "K_r": 0.0596}


@pytest.fixture(scope="module")
def feedback():
    roll = L.FeedbackPassRollout()
    yield roll
    roll.close()


def _single_car(gains: dict, kmh: float, mu: float) -> tuple[bool, float]:
    """One run in a single env, the law's predict each step: (passed, J), passed as the
    pass-speed table judges it (the course completed, no corner past a cone)."""
    env = gym.make(ID, action_mode="delta_r", term_clip=UNCLIPPED)
    pol = StateFeedbackPolicy(env, gains=gains)
    obs, _ = env.reset(seed=0, options={"speed": kmh / 3.6, "mu": mu, "direction": 1})
    s, ey, epsi, cost = [], [], [], []
    c = OBS_INDEX["e_psi"]
    while True:
        obs, _, term, trunc, info = env.step(pol.predict(obs)[0])
        s.append(info["s"])
        ey.append(info["lateral_error"])
        epsi.append(float(obs[c]) * OBS_SCALES[c])
        cost.append(-(info["rewards"]["beta"] + info["rewards"]["drag"]))
        if term or trunc:
            break
    u = env.unwrapped
    completed = trunc and not term and s[-1] >= u.course.length
    scn = u.scenario_class(u.config, u.params)
    passed = completed and scn.body_room(s, ey, epsi) >= 0.0
    return passed, float(np.mean(cost))


def test_batched_runs_agree_with_single_car_runs(feedback):
    """One vector-env episode of four (speed, mu) against four single envs: the same pass
    or fail, J within a relative 1e-9."""
    cars = [(40.0, 1.0), (70.0, 1.0), (25.0, 0.5), (45.0, 0.5)]
    x = [GAINS[p] for p in PARAMS]
    got = feedback.run(x, cars)
    assert [r["passed"] for r in got] == [True, False, True, False]
    for (kmh, mu), r in zip(cars, got, strict=True):
        passed, J = _single_car(GAINS, kmh, mu)
        assert r["passed"] == passed, (kmh, mu)
        assert r["J"] == pytest.approx(J, rel=1e-9), (kmh, mu)
        assert math.isfinite(r["J"]) and r["J"] > 0.0
    assert got[0]["body_room"] > 0.0 and got[1]["body_room"] == math.inf  # (not completed)
    assert feedback.run(x, []) == []
    with pytest.raises(ValueError, match=r"x must hold the 5 gains k1_0, k1_u, k2, K_beta, "
                       r"K_r, got shape \(4,\)"):  # fmt: skip
        feedback.run(x[:4], cars)


def test_2ws_passes_at_the_same_speeds_by_either_runner(feedback):
    """x = 0 is 2WS in both action spaces: the batched state-feedback runner and the
    constant-gains runner give the same pass speeds and J at both mu."""
    at = {1.0: 30.0, 0.5: 30.0}
    pf, Jf = L.law_pass_speeds(feedback, np.zeros(5), grid=SMALL_GRID, tol=1.0, at=at)
    pg, Jg = L.law_pass_speeds(L.GainsRunner(lambda x, U: (x[0], x[1])), np.zeros(2),
                               grid=SMALL_GRID, tol=1.0, at=at)  # fmt: skip
    for mu in L.TUNING_MUS:
        assert (pf[mu].pass_kmh, pf[mu].fail_kmh) == (pg[mu].pass_kmh, pg[mu].fail_kmh)
        assert Jf[mu] == pytest.approx(Jg[mu], rel=1e-9)
    assert pf[0.5].fail_kmh is not None  # (the small grid brackets mu 0.5's limit)


def test_the_tuning_s_pass_speed_is_the_tables(feedback):
    """The batched runner's lockstep search of the shipped law equals the pass-speed table's
    (one car per speed and mu in its own vector env) on the same grid and tolerance."""
    gains = json.loads(L.shipped_file(NAME).read_text())["gains"]
    ours, _ = L.law_pass_speeds(feedback, [gains[p] for p in PARAMS], grid=SMALL_GRID, tol=1.0)
    rows, _ = PS.pass_speeds((NAME,), grid=SMALL_GRID, tol=1.0, log=None)
    assert [r["mu"] for r in rows] == list(L.TUNING_MUS)
    for row in rows:
        got = ours[row["mu"]]
        assert (got.pass_kmh, got.fail_kmh) == (row["pass_kmh"], row["fail_kmh"])
    assert ours[0.5].fail_kmh is not None  # (the grid brackets mu 0.5's limit)


def test_the_lockstep_search_is_one_search_per_key():
    """search_many runs every key's grid in one batch, then one bisection step of every key
    still bisecting per batch, with the result of one search per key (non-monotone
    outcomes included)."""
    limits = {"a": 41.3, "b": 27.9, "c": 10.0, "d": 500.0}  # c fails at once, d never

    def ok(key, v):
        return v <= limits[key] or 70.0 <= v <= 75.0  # passes again at 70-75 km/h

    batches = []

    def passes(want):
        batches.append({k: list(v) for k, v in want.items()})
        return {k: [ok(k, v) for v in speeds] for k, speeds in want.items()}

    found = L.search_many(passes, tuple(limits), L.TUNING_GRID_KMH, 0.25)
    for k in limits:
        one = L.search(lambda speeds, k=k: [ok(k, v) for v in speeds], L.TUNING_GRID_KMH, 0.25)
        assert found[k] == one, k
    assert (found["a"].pass_kmh, found["a"].passes_above) == (41.25, (70.0, 75.0))
    assert found["c"].pass_kmh is None and found["d"].fail_kmh is None
    assert set(batches[0]) == set(limits)  # the grids together
    assert all(set(b) == {"a", "b"} and all(len(v) == 1 for v in b.values())
               for b in batches[1:])  # fmt: skip
    assert len(batches) == 1 + 5  # 5 km/h to 0.25 km/h: five bisection steps
    with pytest.raises(ValueError, match=r"passes gave 1 outcomes for 17 speeds \('a'\)"):
        L.search_many(lambda want: {k: [True] for k in want}, ("a",), L.TUNING_GRID_KMH)
    with pytest.raises(ValueError, match="grid must be increasing speeds"):
        L.search_many(passes, ("a",), (30.0, 20.0))


def test_the_registry_entry_loads_the_shipped_gains():
    b = baseline(NAME)
    assert (b.family, b.kind, b.file, b.tuned_on) == (
        "obstacle", "state-feedback", "state_feedback_obstacle.json", "pass speed")
    assert b.env_kwargs == {"action_mode": "delta_r"}
    assert NAME in valid_names() and NAME in PS.CONTROLLERS and NAME in L.FILES
    gains = json.loads(L.shipped_file(NAME).read_text())["gains"]
    env = gym.make(ID, **b.env_kwargs)
    p = load_policy(NAME, env)
    assert isinstance(p, StateFeedbackPolicy) and p.name == NAME
    assert p.gains_dict == gains
    obs, _ = env.reset(seed=0, options={"speed": 50 / 3.6, "mu": 1.0, "direction": 1})
    act, _ = p.predict(obs)
    assert act.shape == (2,) and act.dtype == np.float32 and np.all(np.abs(act) <= 1.0)
    with pytest.raises(ValueError, match="acts through action_mode='delta_r'"):
        load_policy(NAME, gym.make(ID))
    with pytest.raises(ValueError, match=rf"load_policy\('{NAME}'\) needs the env"):
        load_policy(NAME)


def test_the_shipped_file_is_its_command_s_tuning():
    data = json.loads(L.shipped_file(NAME).read_text())
    assert data["command"] == "fourws optimize --problem feedback-obstacle --seed 0 " \
        "--write-baseline"  # fmt: skip
    assert list(data["gains"]) == list(PARAMS)
    for p in PARAMS:
        lo, hi = BOUNDS[p]
        assert lo <= data["gains"][p] <= hi, p
    assert data["tuning_mus"] == list(L.TUNING_MUS)
    assert data["grid_kmh"] == list(L.TUNING_GRID_KMH) and data["tol_kmh"] == L.TUNING_TOL_KMH
    assert 0 < data["nfev"] <= MAXFEV_PER_PARAM * len(PARAMS)
    for mu in ("1", "0.5"):  # phase 1 starts at 2WS: never slower than 2WS
        assert data["pass_kmh"][mu] >= data["ref_2ws_kmh"][mu]
    assert data["ref_2ws_kmh"] == {"1": 57.8125, "0.5": 32.34375}
    assert math.isfinite(data["J"]) and data["J"] > 0.0


def test_optimize_feedback_obstacle_runs_the_tuning(tmp_path, monkeypatch, capsys):
    """``fourws optimize --problem feedback-obstacle`` runs tune_feedback (here on a tiny
    budget and grid) and reports the law's gains and pass speeds; nothing is written to
    agents/pretrained/ without --write-baseline."""
    from experiments import cli, optimize

    assert optimize.LIMIT_PROBLEMS["feedback-obstacle"] == NAME
    assert L.TUNINGS[NAME] is L.tune_feedback
    tiny = functools.partial(L.tune_feedback, maxfev=12, grid=SMALL_GRID, tol=1.0)
    monkeypatch.setitem(L.TUNINGS, NAME, tiny)
    before = L.shipped_file(NAME).read_text()
    assert cli.main(["optimize", "--problem", "feedback-obstacle", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "feedback-obstacle  nfev=" in out and "mu 0.5" in out
    r = json.loads((tmp_path / "optimize.json").read_text())["feedback-obstacle"]
    assert list(r["gains"]) == list(PARAMS)
    for mu in ("1", "0.5"):  # lexicographic: phase 2 keeps phase 1's, phase 1 2WS's
        assert r["pass_kmh"][mu] >= r["phase1_kmh"][mu] >= r["ref_2ws_kmh"][mu]
    assert L.shipped_file(NAME).read_text() == before
    with pytest.raises(SystemExit) as e:
        cli.main(["optimize", "--problem", "feedback_obstacle", "--out", str(tmp_path)])
    assert e.value.code == 2
    assert "invalid choice: 'feedback_obstacle'" in capsys.readouterr().err
