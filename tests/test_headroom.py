"""The headroom search (agents.headroom, fourws headroom): rear gains along the path from
box-oracle's, under the margin rule; it starts at the oracle and never ends above it."""

import csv
import math

import numpy as np
import pytest

import fourws_gym  # noqa: F401
from agents import headroom as H
from experiments.study.family import family

LANE = family("lanechange")


def test_profile_is_piecewise_linear_between_the_knots():
    d = np.array([[[0.0, 1.0, -1.0], [2.0, 2.0, 4.0]]])  # one car, 3 knots per gain
    d = np.repeat(d, 5, axis=0)
    frac = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(H.profile(d, frac),
                               [[0.0, 2.0], [0.5, 2.0], [1.0, 2.0], [0.0, 3.0], [-1.0, 4.0]],
                               atol=1e-15)  # fmt: skip
    # beyond the path's ends it holds the end knots
    np.testing.assert_allclose(H.profile(d[:2], np.array([-0.5, 1.5])), [[0.0, 2.0], [-1.0, 4.0]])


@pytest.fixture(scope="module")
def two():
    """Two lane-change test scenarios and box-oracle's gains on them."""
    scenarios = [sc for _, sc in LANE.test_set(2)]
    return scenarios, H.oracle_gains(scenarios, LANE.nominal_env)


@pytest.mark.parametrize("mode", H.MODES)
def test_the_search_starts_at_the_oracle_and_never_ends_above_it(two, mode):
    scenarios, gains = two
    zero = H.search(scenarios, LANE.nominal_env, generations=1, population=1, elites=1,
                    gains=gains, mode=mode)  # fmt: skip
    more = H.search(scenarios, LANE.nominal_env, generations=3, population=6, elites=2,
                    gains=gains, mode=mode, seed=1)  # fmt: skip
    for z, m in zip(zero, more, strict=True):
        assert z.oracle_ok and m.oracle_ok  # the oracle keeps the margin rule
        assert math.isfinite(z.j_oracle) and z.j_oracle > 0
        np.testing.assert_array_equal(z.d, 0.0)
        if mode == "gains":  # D = 0 is the oracle's very run
            assert z.j_best == pytest.approx(z.j_oracle, rel=1e-9)
        assert m.ok and m.j_best <= z.j_best * (1 + 1e-9)  # the best so far is kept


def test_where_the_oracle_finds_no_gains_the_search_starts_from_2ws_and_reports_no_ratio(two):
    scenarios, gains = two
    failed = gains.copy()
    failed[1] = np.nan  # as oracle_gains gives for an oracle failure
    r = H.search(scenarios, LANE.nominal_env, generations=2, population=3, gains=failed)
    assert r[0].oracle_ok and math.isfinite(r[0].delta)
    assert not r[1].oracle_ok and math.isnan(r[1].j_oracle) and math.isnan(r[1].delta)
    np.testing.assert_array_equal(r[1].gains, 0.0)
    assert r[1].ok and math.isfinite(r[1].j_best)  # 2WS keeps this lane change's rule


def test_the_search_is_reproducible_from_its_seed(two):
    scenarios, gains = two
    a, b = (H.search(scenarios, LANE.nominal_env, generations=2, population=4, elites=2,
                     gains=gains, seed=7) for _ in range(2))  # fmt: skip
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.d, y.d)
        assert x.j_best == y.j_best


@pytest.mark.parametrize("kw, msg", [
    ({"mode": "angles"}, "mode must be one of gains, delta_r"),
    ({"elites": 5, "population": 4}, "need 1 <= elites <= population"),
    ({"knots": 1}, "knots >= 2"),
    ({"generations": 0}, "generations >= 1"),
])  # fmt: skip
def test_bad_settings_are_refused_naming_them(kw, msg, two):
    with pytest.raises(ValueError, match=msg):
        H.search(two[0], LANE.nominal_env, gains=two[1], **kw)


def test_the_command_writes_the_table_and_one_finite_row_per_scenario(tmp_path, capsys):
    from experiments.cli import main

    out = tmp_path / "h"
    assert main(["headroom", "--scenario", "lanechange", "--n-test", "3", "--generations", "2",
                 "--population", "3", "--out", str(out), "--docs", str(tmp_path / "docs")]) == 0
    rows = list(csv.DictReader(open(out / "headroom.csv")))
    assert [r["family"] for r in rows] == ["lanechange"] * 3
    for r in rows:
        assert r["stratum"] in ("below", "above")
        j0, j1 = float(r["J_oracle"]), float(r["J_best"])
        assert math.isfinite(j0) and 0 < j1 <= j0 * (1 + 1e-9)
        assert float(r["dJ_vs_oracle"]) == pytest.approx(j1 / j0 - 1, abs=1e-12)
    md = (out / "headroom.md").read_text()
    assert "The ISO 3888-1 lane change" in md and "ΔJ median" in md
    assert md in capsys.readouterr().out
    results = (tmp_path / "docs" / "RESULTS.md").read_text()
    section = results.split("<!-- written by fourws headroom: begin -->", 1)[1]
    assert "## Headroom over box-oracle" in section and md.split("\n", 2)[2].strip() in section
