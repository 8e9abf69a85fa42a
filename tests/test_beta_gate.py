"""The gated state-feedback law (agents.beta_gate) and ``fourws beta-gate``."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import fourws_gym  # noqa: F401
from agents.beta_gate import GATES, GatedStateFeedbackPolicy, gate_value
from agents.state_feedback import StateFeedbackPolicy
from fourws_gym.envs import layout

S, I = layout.OBS_SCALES, layout.OBS_INDEX
HIDDEN = {"action_mode": "delta_r", "observe_mu": False}
TOLD = {"action_mode": "delta_r", "observe_mu": True}
#: The curve's test scenario 35: U^2/R = 0.87 mu g, where the law leaves the band.
LIMIT = {"speed": 30.79, "radius": 120.6, "mu": 0.905, "direction": 1}


def _obs(n=64, seed=0, **phys):
    """Random observations (each entry within +-1.5 of its scale), some set in physical
    units."""
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1.5, 1.5, (n, layout.N_OBS))
    obs[:, I["U"]] = rng.uniform(0.6, 1.4, n)
    obs[:, I["mu"]] = rng.uniform(0.5, 1.0, n)
    for k, v in phys.items():
        obs[:, I[k]] = np.asarray(v) / S[I[k]]
    return obs


def test_the_gate_is_1_up_to_its_onset_and_0_from_onset_plus_width():
    x = np.array([-1.0, 0.25, 0.375, 0.5, 0.75, math.inf])
    np.testing.assert_array_equal(gate_value(x, 0.25, 0.25), [1.0, 1.0, 0.5, 0.0, 0.0, 0.0])


def test_the_gates_signals_are_their_formulas():
    U, kappa, mu = 30.0, 1 / 120.0, 0.9
    car = gym.make("FourWS-Curve-v0").unwrapped.params
    L = car.a + car.b
    obs = _obs(1, U=U, kappa=kappa, kappa_preview_1=-1 / 100.0, kappa_preview_2=0.0, mu=mu,
               r=0.9 * U * kappa, e_y=-0.7, delta_f=0.05, delta_r_prev=0.02)  # fmt: skip
    x = {name: g.signal(obs, car)[0] for name, g in GATES.items()}
    assert x["demand"] == pytest.approx(U**2 / 100.0 / (mu * 9.81))
    assert x["yaw_deficit"] == pytest.approx(0.1)
    assert x["lateral_error"] == pytest.approx(0.7)
    assert x["steer_ratio"] == pytest.approx(0.03 / (L * kappa))
    assert (x["none"], x["off"]) == (0.0, math.inf)
    # no curve to fall short of: no deficit, no ratio
    straight = _obs(1, U=U, kappa=0.0, r=0.1, delta_f=0.01)
    assert GATES["yaw_deficit"].signal(straight, car)[0] == 0.0
    assert GATES["steer_ratio"].signal(straight, car)[0] == 0.0
    assert [n for n, g in GATES.items() if g.reads_mu] == ["demand"]


def test_gate_none_is_the_law_and_gate_off_drops_the_sideslip_term():
    env = gym.make("FourWS-CurveRandom-v0", **HIDDEN)
    law = StateFeedbackPolicy(env)
    obs = _obs(seed=1)
    np.testing.assert_array_equal(GatedStateFeedbackPolicy(env, "none").predict(obs)[0],
                                  law.predict(obs)[0])  # fmt: skip
    no_beta = StateFeedbackPolicy(env, gains={**law.gains_dict, "K_beta": 0.0})
    np.testing.assert_allclose(GatedStateFeedbackPolicy(env, "off").delta_r(obs),
                               no_beta.delta_r(obs), rtol=1e-12, atol=1e-15)  # fmt: skip
    assert np.any(law.delta_r(obs) != no_beta.delta_r(obs))
    # halfway through the gate: half the sideslip term
    half = GatedStateFeedbackPolicy(env, "lateral_error", onset=0.2, width=0.2)
    o = _obs(seed=2, e_y=0.3)
    np.testing.assert_allclose(half.delta_r(o), (law.delta_r(o) + no_beta.delta_r(o)) / 2,
                               rtol=1e-12, atol=1e-15)  # fmt: skip


def test_bad_gates_are_refused_with_the_field_and_the_rule():
    hidden = gym.make("FourWS-CurveRandom-v0", **HIDDEN)
    with pytest.raises(ValueError, match="gate 'demand' reads mu, and this env does not "
                                         "observe it \\(observe_mu=False\\)"):  # fmt: skip
        GatedStateFeedbackPolicy(hidden, "demand", 0.8, 0.05)
    with pytest.raises(ValueError, match="gate must be one of none, off, .*got 'mu'"):
        GatedStateFeedbackPolicy(hidden, "mu")
    with pytest.raises(ValueError, match="width must be > 0, got 0"):
        GatedStateFeedbackPolicy(hidden, "lateral_error", 0.2, 0)
    with pytest.raises(ValueError, match="onset must be a finite number, got nan"):
        GatedStateFeedbackPolicy(hidden, "lateral_error", math.nan, 0.1)
    with pytest.raises(ValueError, match="action_mode='delta_r'"):
        GatedStateFeedbackPolicy(gym.make("FourWS-CurveRandom-v0"), "none")


def _drive(policy, env, scenario):
    obs, _ = env.reset(seed=0, options=scenario)
    while True:
        obs, _, term, trunc, info = env.step(policy.predict(obs)[0])
        if term or trunc:
            return info["termination"]


def test_at_the_limit_the_sideslip_feedback_ends_the_episode_and_its_gate_completes_it():
    """The curve's scenario 35 (0.87 mu g): the law runs wide with its sideslip feedback (the
    episode ends 4 s in, about 1 s after the front axle saturates), completes without it
    (it then lets beta build in the curve's entry), and with the demand gate, which drops
    the term where U^2 kappa / (mu g) passes 0.8."""
    hidden = gym.make("FourWS-CurveRandom-v0", **HIDDEN)
    told = gym.make("FourWS-CurveRandom-v0", **TOLD)
    assert _drive(GatedStateFeedbackPolicy(hidden, "none"), hidden, LIMIT) == "band_exit"
    assert _drive(GatedStateFeedbackPolicy(hidden, "off"), hidden, LIMIT) == ""
    assert _drive(GatedStateFeedbackPolicy(told, "demand", 0.8, 0.03), told, LIMIT) == ""


def test_the_command_s_rows_and_table(tmp_path):
    from experiments.beta_gate import measure, table

    rows = measure(grid=(("none", 0.0, 1.0), ("off", 0.0, 1.0)), log=lambda *_: None)
    by = {(r["gate"], r["stratum"]): r for r in rows}
    assert [k for k in by] == [("none", "below"), ("none", "above"), ("off", "below"),
                               ("off", "above")]  # fmt: skip
    assert {r["scenarios"] for r in rows if r["stratum"] == "above"} == {17}
    assert all(r["oracle_completed"] == r["scenarios"] for r in rows)
    # without the sideslip feedback the law completes more at the limit, and pays in J
    assert by["off", "above"]["completed"] > by["none", "above"]["completed"]
    assert by["off", "below"]["dJ_vs_oracle"] > by["none", "below"]["dJ_vs_oracle"] > 0
    text = table(rows)
    assert text.count("\n| none |") == 2 and "nan" not in text


def test_the_shipped_gate_is_the_selection_s_and_the_selection_reproduces_it():
    """state-feedback-gated loads the gate its file records; that file is what
    ``fourws beta-gate --write-baseline`` selects: among the gates that read no mu, the most
    completed on the selection set, then the least mean J."""
    import json

    from agents import load_policy
    from agents.registry import pretrained_file
    from experiments.beta_gate import COMMAND, N_SELECTION, SELECTION_SEED, select, table
    from experiments.runs import VALIDATION_SEED
    from experiments.study.family import TEST_SEED

    data = json.loads(pretrained_file("state_feedback_gated.json").read_text())
    env = gym.make("FourWS-CurveRandom-v0", **HIDDEN)
    pol = load_policy("state-feedback-gated", env)
    assert (pol.name, pol.gate, pol.onset, pol.width) == (
        "state-feedback-gated", data["gate"], data["onset"], data["width"])
    assert not GATES[pol.gate].reads_mu and data["command"] == COMMAND
    assert (data["selection_seed"], data["selection_scenarios"]) == (SELECTION_SEED,
                                                                      N_SELECTION)  # fmt: skip
    # the selection set is disjoint from the validation and test seeds
    assert not {VALIDATION_SEED, TEST_SEED} & set(range(SELECTION_SEED, SELECTION_SEED + 10**5))
    rows = select()
    (pick,) = [r for r in rows if r["selected"]]
    assert (pick["gate"], pick["onset"], pick["width"]) == (data["gate"], data["onset"],
                                                            data["width"])  # fmt: skip
    assert pick["completed"] == max(r["completed"] for r in rows)
    assert all(r["mean_J"] >= pick["mean_J"] for r in rows if r["mean_J"] is not None)
    assert all(not GATES[r["gate"]].reads_mu for r in rows)
    assert "`state-feedback-gated`: gate `" in table([], rows)
    with pytest.raises(ValueError, match="give the gate or the path of a gate file, not both"):
        GatedStateFeedbackPolicy(env, "none", path=pretrained_file("state_feedback_gated.json"))
