"""Tyre models: known values, load dependence, signs, the .tir reader, CALSPAN by hand."""

import math
import re
from pathlib import Path

import numpy as np
import pytest

import fourws_gym
from fourws_gym import CalspanTire, LinearTire, MagicFormulaTire
from fourws_gym.tires import LBF, parse_tir, tire_eval

MF = MagicFormulaTire.pacejka_205_60r15()


def test_mf_cornering_stiffness_hand_value():
    # MODEL.md §5: 14.95 * 4000 * sin(2 atan(1/2.13)) = 46 009 N/rad
    assert MF.cornering_stiffness(4000.0) == pytest.approx(46009.0, abs=1.0)
    assert MF.lateral_force(1e-7, 4000.0) / 1e-7 == pytest.approx(46009.14, rel=1e-6)


def test_mf_load_dependence():
    fz = np.array([1000.0, 2000.0, 4000.0, 8520.0, 12000.0])
    ky = MF.cornering_stiffness(fz)
    expected = 14.95 * 4000 * np.sin(2 * np.arctan(fz / (2.13 * 4000)))
    np.testing.assert_allclose(ky, expected, rtol=1e-12)
    assert np.argmax(ky) == 3  # maximum at F_z = PKY2 F_z0 = 8520 N
    # peak force mu_y F_z with mu_y = -(PDY1 + PDY2 dfz): degressive in load
    for f in (2000.0, 4000.0, 6000.0):
        dfz = (f - 4000) / 4000
        peak = np.max(np.abs(MF.lateral_force(np.linspace(0, 0.5, 2001), f)))
        assert peak == pytest.approx(-(-0.990 + 0.145 * dfz) * f, rel=1e-4)


def test_mf_sign_symmetry_and_friction_scaling():
    a = np.linspace(-0.4, 0.4, 41)
    fy = MF.lateral_force(a, 3000.0)
    assert np.all(fy[a > 0] > 0) and np.all(fy[a < 0] < 0)  # project sign
    np.testing.assert_allclose(fy, -fy[::-1], atol=1e-9)
    low = MF.lateral_force(0.3, 3000.0, mu=0.5)
    mu_y = 0.990 - 0.145 * (3000 - 4000) / 4000
    assert 0.9 * 0.5 * mu_y * 3000 < low <= 0.5 * mu_y * 3000  # D = mu mu_y F_z
    # mu scales D but not the cornering stiffness (B = K / (C D))
    assert MF.lateral_force(1e-7, 3000.0, mu=0.5) / 1e-7 == pytest.approx(
        MF.cornering_stiffness(3000.0), rel=1e-5
    )


def test_mf_asymmetric_terms_from_file():
    full = MagicFormulaTire.pacejka_205_60r15(symmetric=False)
    assert full.PHY1 == 0.003 and full.PVY1 == 0.045
    # vertical shift: S_Vy = F_z (PVY1 + PVY2 dfz) at zero slip minus the S_Hy effect
    f0 = full.lateral_force(full.PHY1, 4000.0)  # x = S_Hy - alpha = 0 at F_z0
    assert f0 == pytest.approx(4000.0 * full.PVY1, rel=1e-9)


def test_load_sensitivity_matches_finite_difference():
    for tire in (MF, MagicFormulaTire.pacejka_205_60r15(False), CalspanTire.szostak_155sr13()):
        c = tire.kernel_coeffs()
        for a in (-0.2, 0.01, 0.08):
            for fz in (800.0, 3000.0, 6000.0):
                _, d = tire_eval(c, 0, a, fz, 0.9)
                fp = tire_eval(c, 0, a, fz + 0.01, 0.9)[0]
                fm = tire_eval(c, 0, a, fz - 0.01, 0.9)[0]
                assert d == pytest.approx((fp - fm) / 0.02, rel=1e-6, abs=1e-9)


def test_tir_round_trip(tmp_path):
    tire = MagicFormulaTire.pacejka_205_60r15(symmetric=False)
    path = tmp_path / "copy.tir"
    tire.to_tir(path)
    assert MagicFormulaTire.from_tir(path) == tire
    assert MagicFormulaTire.from_tir(path, symmetric=True) == MF


@pytest.mark.parametrize(
    "body,match",
    [
        ("[VERTICAL]\nFNOMIN 4000\n", r"bad.tir:2: expected 'KEY = VALUE'"),
        ("[VERTICAL]\nFNOMIN = four\n", r"bad.tir:2: key FNOMIN has non-numeric value"),
        ("FNOMIN = 4000\n", r"bad.tir:1: key 'FNOMIN' before any \[SECTION\]"),
        ("[VERTICAL\nFNOMIN = 4000\n", r"bad.tir:1: malformed section header"),
        ("[VERTICAL]\nFNOMIN = 4000\n", r"missing required key\(s\) PCY1"),
        ("[MODEL]\nTYPE = 'MF\n", r"bad.tir:2: unterminated string"),
    ],
)
def test_malformed_tir_files(tmp_path, body, match):
    path = tmp_path / "bad.tir"
    path.write_text(body)
    with pytest.raises(ValueError, match=match):
        MagicFormulaTire.from_tir(path)


def _tir_with_units(tmp_path, name, fnomin, **units):
    """The shipped 205/60R15 file with FNOMIN = ``fnomin`` and the [UNITS] ``units``."""
    src = Path(fourws_gym.__file__).parent / "data" / "pacejka_205_60R15.tir"
    text = re.sub(r"(?m)^FNOMIN\s*=\s*4000\b", f"FNOMIN = {fnomin}", src.read_text())
    for field, unit in units.items():
        text, n = re.subn(rf"(?m)^{field}\s*=\s*'[^']*'", f"{field} = '{unit}'", text)
        assert n == 1, field
    path = tmp_path / name
    path.write_text(text)
    return path


def test_tir_units_are_converted_to_si(tmp_path):
    """FORCE in kN: FNOMIN 4 (kN) is the N file's 4000, the same forces to the bit (the
    coefficients are dimensionless); a length, mass or time unit changes nothing read."""
    si = MagicFormulaTire.from_tir(_tir_with_units(tmp_path, "n.tir", 4000))
    assert si == MagicFormulaTire.pacejka_205_60r15(symmetric=False) and si.FNOMIN == 4000.0
    alpha, fz = np.linspace(-0.3, 0.3, 61), np.array([500.0, 4000.0, 9000.0])[:, None]
    for units in ({"FORCE": "kN"}, {"FORCE": "kilo_newton", "LENGTH": "mm", "MASS": "gram",
                                    "TIME": "millisecond"}):  # fmt: skip
        kn = MagicFormulaTire.from_tir(_tir_with_units(tmp_path, "kn.tir", 4, **units))
        assert kn == si
        np.testing.assert_array_equal(kn.lateral_force(alpha, fz), si.lateral_force(alpha, fz))
    assert abs(si.lateral_force(0.1, 4000.0)) < 4000.0  # (not the -95 724 N of 4 N nominal)
    lbf = MagicFormulaTire.from_tir(_tir_with_units(tmp_path, "lbf.tir", 1000, FORCE="lbf"))
    assert lbf.FNOMIN == pytest.approx(4448.2216152605, rel=1e-15)
    no_units = tmp_path / "none.tir"  # (no [UNITS] section: SI)
    text = (tmp_path / "n.tir").read_text()
    no_units.write_text(re.sub(r"(?s)\[UNITS\].*?(?=\$)", "", text))
    assert "[UNITS]" not in no_units.read_text() and "FNOMIN = 4000" in no_units.read_text()
    assert MagicFormulaTire.from_tir(no_units) == si


@pytest.mark.parametrize("units, match", [
    ({"FORCE": "furlong"}, r"\[UNITS\] FORCE = 'furlong' is not supported; use one of "
                           r"'newton', 'n', 'kn', "),
    ({"ANGLE": "degrees"}, r"\[UNITS\] ANGLE = 'degrees' is not supported \(the Magic "
                           r"Formula's angles are radians\); use one of 'radians', "),
    ({"LENGTH": "parsec"}, r"\[UNITS\] LENGTH = 'parsec' is not supported; use one of "),
])  # fmt: skip
def test_unsupported_tir_units_are_refused(tmp_path, units, match):
    path = _tir_with_units(tmp_path, "bad.tir", 4, **units)
    with pytest.raises(ValueError, match=rf"bad.tir: {match}"):
        MagicFormulaTire.from_tir(path)


def test_tir_units_must_be_names_of_known_fields(tmp_path):
    path = tmp_path / "bad.tir"
    text = (Path(fourws_gym.__file__).parent / "data" / "pacejka_205_60R15.tir").read_text()
    path.write_text(text.replace("[UNITS]\n", "[UNITS]\nPRESSURE = 'pascal'\n"))
    with pytest.raises(ValueError, match=r"bad.tir: \[UNITS\] has unknown field\(s\) PRESSURE; "
                                         r"the fields are LENGTH, FORCE, ANGLE, MASS, TIME"):
        MagicFormulaTire.from_tir(path)
    path.write_text(text.replace("FORCE                    ='newton'", "FORCE = 1000"))
    with pytest.raises(ValueError, match=r"\[UNITS\] FORCE = 1000.0 is not supported"):
        MagicFormulaTire.from_tir(path)


def test_to_tir_writes_si_units(tmp_path):
    path = tmp_path / "out.tir"
    MF.to_tir(path)
    units = parse_tir(path.read_text())["UNITS"]
    assert units == {"LENGTH": "meter", "FORCE": "newton", "ANGLE": "radians", "MASS": "kg",
                     "TIME": "second"}  # fmt: skip


def test_calspan_against_hand_computation():
    """The published US-unit formula evaluated by hand, converted to SI at the end."""
    t = CalspanTire.szostak_155sr13()
    fz_n, alpha, mu = 3000.0, 0.08, 0.85
    fz_lb = fz_n / 4.4482216152605
    ks = 914.02 + 12.9 * fz_lb - (12.9 / 2028.24) * fz_lb**2  # lb/rad
    sig = math.pi * ks * math.tan(alpha) / (4 * mu * fz_lb)
    f = (sig**3 + 0.34 * sig**2 + 4 / math.pi * sig) / (sig**3 + 0.57 * sig**2 + 0.32 * sig + 1)
    fy_lb = mu * fz_lb * f
    assert t.lateral_force(alpha, fz_n) == pytest.approx(fy_lb * LBF, rel=1e-12)
    assert t.cornering_stiffness(fz_n) == pytest.approx(ks * LBF, rel=1e-12)
    # saturates at mu F_z, odd in alpha
    assert t.lateral_force(1.2, fz_n) == pytest.approx(mu * fz_n, rel=0.05)
    assert t.lateral_force(-alpha, fz_n) == pytest.approx(-fy_lb * LBF, rel=1e-12)


def test_linear_tire():
    t = LinearTire(50000.0)
    np.testing.assert_allclose(t.lateral_force([0.01, -0.02], 3000.0), [500.0, -1000.0])
    assert t.cornering_stiffness(1234.0) == 50000.0


@pytest.mark.parametrize(
    "call,exc,match",
    [
        (lambda: MF.lateral_force(float("nan"), 3000.0), ValueError, "alpha must be finite"),
        (lambda: MF.lateral_force(0.1, -1.0), ValueError, "fz must be >= 0"),
        (lambda: MF.lateral_force(0.1, 3000.0, mu=0.0), ValueError, "mu must be > 0"),
        (lambda: LinearTire(-5.0), ValueError, "C_alpha must be > 0"),
        (lambda: LinearTire("5"), TypeError, "C_alpha must be a real number"),
        (
            lambda: MagicFormulaTire(4000, 1.2, -1.0, 0.1, -1, -0.5, 14.9, 2.1),
            ValueError,
            "same sign",
        ),
        (lambda: MagicFormulaTire(-4000, 1.2, -1, 0.1, -1, -0.5, -14, 2), ValueError, "FNOMIN"),
    ],
)
def test_tire_bad_input(call, exc, match):
    with pytest.raises(exc, match=match):
        call()


def test_zero_load_gives_zero_force():
    assert MF.lateral_force(0.1, 0.0) == 0.0
    assert CalspanTire.szostak_155sr13().lateral_force(0.1, 0.0) == 0.0


def test_kernel_wheel_table_equals_one_tyre_at_a_time():
    """The kernel's 4-wheel SIMD loop (MF read from the wheel table) equals tire_eval per
    tyre (each tyre's own block), with different front / rear tyres and a lifted wheel."""
    import dataclasses

    from fourws_gym import VehicleParams
    from fourws_gym import kernel as K

    p = dataclasses.replace(
        VehicleParams.reference(), tire_rear=MagicFormulaTire.pacejka_205_60r15(False)
    )
    P = K.pack_params(p)
    V, r, U, df, dr, wf, wr, mu = 0.4, 0.3, 20.0, 0.05, -0.02, 700.0, 650.0, 0.8
    for ay in (0.0, 4.0, -9.0, 14.0):  # 14 m/s^2 lifts the inner wheels
        simd = K._wheel_sums(P, False, V, r, U, df, dr, ay, wf, wr, mu)
        generic = K._wheel_sums(P, True, V, r, U, df, dr, ay, wf, wr, mu)
        F, g = [], []
        for j, (off, x, t, side) in enumerate([
            (K.P_TIRE_F, p.a, -p.t_f, -1), (K.P_TIRE_F, p.a, p.t_f, 1),
            (K.P_TIRE_R, -p.b, -p.t_r, -1), (K.P_TIRE_R, -p.b, p.t_r, 1),
        ]):  # fmt: skip
            alpha = (df if j < 2 else dr) - math.atan((V + x * r) / (U + t * r))
            w = wf if j < 2 else wr
            fz = (p.fz_static_front if j < 2 else p.fz_static_rear) + side * w * ay
            f, d = tire_eval(P, off, alpha, max(fz, 0.0), mu)
            F.append(f)
            g.append(side * w * d if fz > 0 else 0.0)
        ref = [F[0] + F[1], F[2] + F[3], F[1] - F[0], F[3] - F[2],
               g[0] + g[1], g[2] + g[3], g[1] - g[0], g[3] - g[2]]  # fmt: skip
        np.testing.assert_allclose(simd, ref, rtol=1e-13, atol=1e-9)
        np.testing.assert_allclose(generic, ref, rtol=1e-13, atol=1e-9)
        if ay == 14.0:
            assert F[0] == 0.0 and g[0] == 0.0  # the lifted front left wheel
