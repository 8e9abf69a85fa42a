"""Vehicles as data: the shipped JSON files, VehicleParams.from_file / from_name, and the
physics of every shipped car (MODEL.md §6)."""

import copy
import dataclasses
import json
import math
import re
from importlib import resources

import numpy as np
import pytest

import fourws_gym as F
from fourws_gym import CalspanTire, LinearTire, MagicFormulaTire, VehicleParams
from fourws_gym.params import UNITS

# The reference car as it was written in code before it became bmw_320i.json: kept only here.
BMW_320I = dict(
    m=1093.30, m_s=965.71, m_uf=63.79, m_ur=63.79, I_z=1791.60, I_xx_s=207.27,
    a=1.15620, b=1.42272, track_f=1.38684, track_r=1.36398, h_s=0.61373,
    h_f=0.08, h_r=0.12, h_uf=0.3135, h_ur=0.3135,
    K_f=30430.0, K_r=20909.0, D_f=1718.0, D_r=1534.0, steering_ratio=16.0, g=9.81,
    delta_f_max=1.066,  # MODEL.md §6: the steer limit
)  # fmt: skip
ASSUMED = ("h_f", "h_r", "h_uf", "h_ur", "steering_ratio")
#: Assumptions of one shipped car alone (no public figure: the reference car's value).
ASSUMED_BY_CAR = {"vw_vanagon": ("delta_f_max",)}


def _shipped_json(name):
    text = resources.files("fourws_gym").joinpath(f"data/vehicles/{name}.json").read_text()
    return json.loads(text)


def _write(tmp_path, data, name="car.json"):
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


# --- the reference car -----------------------------------------------------------------------
@pytest.mark.parametrize("tire", ["magic", "linear", "calspan"])
def test_reference_equals_the_former_hard_coded_car(tire):
    car = VehicleParams.reference(tire=tire)
    for name, value in BMW_320I.items():
        assert getattr(car, name) == value, name  # exact: same doubles as before
    numeric = {f.name for f in dataclasses.fields(VehicleParams)} - {"tire_front", "tire_rear"}
    assert numeric - {"width", "name"} == set(BMW_320I)
    mf = MagicFormulaTire.pacejka_205_60r15(symmetric=True)
    if tire == "magic":
        assert car.tire_front == mf and car.tire_rear == mf
    elif tire == "calspan":
        assert car.tire_front == car.tire_rear == CalspanTire.szostak_155sr13()
    else:  # the former code: MF stiffness at m g b / (2 L), m g a / (2 L)
        L = BMW_320I["a"] + BMW_320I["b"]
        fzf = BMW_320I["m"] * 9.81 * BMW_320I["b"] / (2 * L)
        fzr = BMW_320I["m"] * 9.81 * BMW_320I["a"] / (2 * L)
        assert car.tire_front == LinearTire(float(mf.cornering_stiffness(fzf)))
        assert car.tire_rear == LinearTire(float(mf.cornering_stiffness(fzr)))
    assert car.width == 1.610 and car.name == "BMW 320i"


def test_reference_alias_and_paths():
    ref = VehicleParams.reference()
    assert VehicleParams.from_name("reference") == ref == VehicleParams.from_name("bmw_320i")
    with resources.as_file(
        resources.files("fourws_gym").joinpath("data/vehicles/bmw_320i.json")
    ) as path:
        assert VehicleParams.from_name(path) == ref  # a Path
        assert VehicleParams.from_name(str(path)) == ref  # a str with a separator
        assert VehicleParams.from_file(path, tire="linear") == VehicleParams.reference("linear")


# --- the shipped files -----------------------------------------------------------------------
def test_shipped_vehicles_listed():
    assert VehicleParams.shipped() == ("bmw_320i", "vw_vanagon")


@pytest.mark.parametrize("name", VehicleParams.shipped())
def test_shipped_file_loads_with_units_and_sources(name):
    data = _shipped_json(name)
    car = VehicleParams.from_name(name)
    assert car.name == data["name"] and data["tire"] == "magic"
    assert car.width > max(car.track_f, car.track_r)
    assert set(data["parameters"]) == set(UNITS)  # the shipped files list every field
    for field, entry in data["parameters"].items():
        assert entry["unit"] == UNITS[field]
        assert getattr(car, field) == entry["value"]
        assumed = (*ASSUMED, *ASSUMED_BY_CAR.get(name, ()))
        assert entry["source"].startswith("assumed:") == (field in assumed), field
    for tire in ("linear", "calspan"):
        assert VehicleParams.from_name(name, tire=tire).C_F > 0


def test_vanagon_is_another_car():
    van, bmw = VehicleParams.from_name("vw_vanagon"), VehicleParams.reference()
    assert van.m > 1.3 * bmw.m and van.h_s > bmw.h_s and van.width > bmw.width
    # the assumed roll centres: the BMW's scaled by the ratio of sprung CG heights
    assert van.h_f == pytest.approx(bmw.h_f * van.h_s / bmw.h_s, abs=5e-4)
    assert van.h_r == pytest.approx(bmw.h_r * van.h_s / bmw.h_s, abs=5e-4)
    # both understeer slightly at the static loads (measured: 2.97e-4, 3.63e-4 s^2/m)
    assert 0 < bmw.understeer_gradient < van.understeer_gradient < 1e-3
    assert 0 < bmw.static_margin < van.static_margin < 0.02


# --- from_file errors ------------------------------------------------------------------------
def _drop(key):
    return lambda d: d["parameters"].pop(key)


def _set(key, item, value):
    return lambda d: d["parameters"][key].__setitem__(item, value)


BAD_FILES = [
    ("missing field", _drop("K_f"), ValueError, r"car\.json: missing field\(s\) K_f$"),
    ("unknown field", lambda d: d["parameters"].__setitem__("K_x", d["parameters"]["K_f"]),
     ValueError, r"car\.json: unknown field\(s\) 'K_x'; known: m, m_s"),
    ("wrong unit", _set("m", "unit", "lb"), ValueError,
     r"car\.json: field 'm': unit 'lb' is wrong, expected 'kg'"),
    ("wrong unit", _set("K_f", "unit", "N/rad"), ValueError,
     r"field 'K_f': unit 'N/rad' is wrong, expected 'N m/rad'"),
    ("not a number", _set("m", "value", "1093.3"), ValueError,
     r"car\.json: field 'm': value must be a number, got '1093.3'"),
    ("not a number", _set("a", "value", True), ValueError, r"field 'a': value must be a number"),
    ("not a number", _set("b", "value", None), ValueError, r"field 'b': value must be a number"),
    ("entry key", lambda d: d["parameters"]["a"].pop("source"), ValueError,
     r"car\.json: field 'a': missing source"),
    ("entry key", _set("a", "note", "x"), ValueError, r"field 'a': unknown key\(s\) 'note'"),
    ("empty source", _set("a", "source", " "), ValueError, r"field 'a': source must be"),
    ("entry type", lambda d: d["parameters"].__setitem__("a", 1.1), ValueError,
     r"field 'a': expected an object with value, unit, source"),
    ("validation", _set("m_s", "value", 900.0), ValueError,
     r"car\.json: VehicleParams\.m must equal m_s \+ m_uf \+ m_ur"),
    ("validation", _set("h_s", "value", 0.05), ValueError, r"car\.json: .*roll axis"),
    ("validation", _set("width", "value", 1.2), ValueError,
     r"car\.json: VehicleParams\.width \(overall width\) must be at least the track"),
    ("validation", _set("K_f", "value", float("nan")), ValueError, r"K_f must be finite"),
    ("no name", lambda d: d.pop("name"), ValueError, r"car\.json: 'name' must be a non-empty"),
    ("top key", lambda d: d.__setitem__("vehicle", 1), ValueError,
     r"car\.json: unknown top-level key\(s\) 'vehicle'"),
    ("tire", lambda d: d.__setitem__("tire", "slick"), ValueError,
     r"car\.json: 'tire' must be 'magic', 'calspan', 'linear' or the path of a \.tir"),
    ("tire file", lambda d: d.__setitem__("tire", "absent.tir"), FileNotFoundError, "absent.tir"),
]  # fmt: skip


@pytest.mark.parametrize("what,edit,exc,match", BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_from_file_errors_name_the_file_and_field(tmp_path, what, edit, exc, match):
    data = copy.deepcopy(_shipped_json("bmw_320i"))
    edit(data)
    with pytest.raises(exc, match=match):
        VehicleParams.from_file(_write(tmp_path, data))


def test_from_file_not_json(tmp_path):
    path = tmp_path / "car.json"
    path.write_text("{'m': 1}")
    with pytest.raises(ValueError, match=r"car\.json: not a JSON vehicle file"):
        VehicleParams.from_file(path)
    path.write_text("[1, 2]")
    with pytest.raises(ValueError, match=r"car\.json: a vehicle file holds a JSON object"):
        VehicleParams.from_file(path)
    with pytest.raises(FileNotFoundError):
        VehicleParams.from_file(tmp_path / "none.json")


def test_unknown_shipped_name_lists_the_shipped_ones():
    msg = "unknown vehicle 'bmw'; shipped: bmw_320i, vw_vanagon, reference (= bmw_320i)"
    with pytest.raises(ValueError, match=re.escape(msg)):
        VehicleParams.from_name("bmw")
    with pytest.raises(TypeError, match="shipped name or the path"):
        VehicleParams.from_name(3)
    with pytest.raises(FileNotFoundError):
        VehicleParams.from_name("no_such_car.json")
    with pytest.raises(ValueError, match="tire must be 'magic', 'calspan' or 'linear'"):
        VehicleParams.from_name("bmw_320i", tire="slick")


def test_from_file_options(tmp_path):
    """g may be left out; units tolerate extra spaces; a .tir next to the file is the MF tyre
    of "magic" and "linear"."""
    data = copy.deepcopy(_shipped_json("bmw_320i"))
    data["parameters"].pop("g")
    data["parameters"]["I_z"]["unit"] = " kg  m^2 "
    mf = MagicFormulaTire.pacejka_205_60r15(symmetric=True)
    tir = dataclasses.replace(mf, PKY1=-12.0)
    tir.to_tir(tmp_path / "soft.tir")
    data["tire"] = "soft.tir"
    car = VehicleParams.from_file(_write(tmp_path, data))
    assert car.g == 9.81 and car.I_z == 1791.6
    assert car.tire_front == car.tire_rear == MagicFormulaTire.from_tir(tmp_path / "soft.tir", True)
    lin = VehicleParams.from_file(tmp_path / "car.json", tire="linear")
    assert lin.C_F == pytest.approx(car.C_F) and lin.C_F < VehicleParams.reference().C_F
    assert VehicleParams.from_file(tmp_path / "car.json", tire="magic") == car


def test_width_is_optional_and_checked(ref):
    fields = {f.name: getattr(ref, f.name) for f in dataclasses.fields(ref)}
    fields.pop("width"), fields.pop("name")
    car = VehicleParams(**fields)  # the former constructor still works
    assert car.width is None and car.name == "" and car == dataclasses.replace(ref, width=None)
    assert dataclasses.replace(ref, name="other") == ref  # the name is not compared
    with pytest.raises(ValueError, match=r"VehicleParams\.width must be > 0"):
        dataclasses.replace(ref, width=-1.7)
    with pytest.raises(TypeError, match=r"VehicleParams\.width must be a real number"):
        dataclasses.replace(ref, width="1.7")
    with pytest.raises(TypeError, match=r"VehicleParams\.name must be a str"):
        dataclasses.replace(ref, name=None)


# --- physics of every shipped car ------------------------------------------------------------
def test_model_III_ramp_steer_at_20_m_s_is_finite_and_settles(car):
    """Steer ramp 0 -> 0.02 rad over 1 s at 20 m/s (a_y ~ 3 m/s^2): finite, all wheels on
    the ground, a well-damped approach to a steady state just below the linear gain."""
    U, delta = 20.0, 0.02
    res = F.simulate(car, "III", speed=U, delta_f=lambda t: delta * np.clip(t, 0, 1), t_end=8.0)
    for name in ("V", "p", "r", "phi", "a_y", "beta", "Fz", "F_yx"):
        assert np.all(np.isfinite(getattr(res, name))), name
    assert not res.lift_off.any() and res.Fz.min() > 0.5 * car.fz_static_rear
    state = {"V": res.V[-1], "p": res.p[-1], "r": res.r[-1], "phi": res.phi[-1]}
    dx, _ = F.derivatives(car, state, delta_f=delta, speed=U, model="III")
    assert max(abs(dx[k]) for k in ("V", "p", "r", "phi")) < 1e-9  # settled
    assert res.r.max() < 1.01 * res.r[-1]  # measured overshoot 0.01 % (BMW), 0.05 % (VW)
    # the MF tyres lose a little stiffness under load transfer (measured 1.0 %, 1.8 %)
    r_linear = delta * U / (car.L + car.understeer_gradient * U**2)
    assert 0.96 * r_linear < res.r[-1] < r_linear
    # steady roll from eq (20, 24) with dp/dt = 0
    hra, ay = car.h_ra, res.a_y[-1]
    phi_ss = car.m_s * hra * ay / (car.K_roll - car.m_s * car.g * hra)
    assert res.phi[-1] == pytest.approx(phi_ss, rel=1e-9) and 0 < res.phi[-1] < math.radians(3)


def test_the_front_steer_limit_is_the_vehicle_s(tmp_path):
    """delta_f_max is a vehicle field (a file may set it; default the reference car's), and
    the env's driver is clipped to the car's own limit."""
    data = _shipped_json("bmw_320i")
    data["parameters"]["delta_f_max"] = {"value": 0.5, "unit": "rad", "source": "test"}
    path = tmp_path / "car.json"
    path.write_text(json.dumps(data))
    car = VehicleParams.from_file(path)
    assert car.delta_f_max == 0.5 and VehicleParams.reference().delta_f_max == 1.066
    with pytest.raises(ValueError, match=r"delta_f_max must be < pi/2 \(rad\)"):
        dataclasses.replace(car, delta_f_max=1.6)
    with pytest.raises(ValueError, match="delta_f_max must be > 0"):
        dataclasses.replace(car, delta_f_max=0.0)
    import gymnasium as gym
    import numpy as np

    # a car that would steer harder than its limit: the kinematic driver on a tight curve
    small = dataclasses.replace(car, delta_f_max=0.01)
    env = gym.make("FourWS-Curve-v0", params=small, driver="kinematic", radius=60.0)
    env.reset(seed=0)
    df, done = [], False
    while not done:
        _, _, te, tr, info = env.step(np.zeros(2))
        df.append(abs(info["delta_f"]))
        done = te or tr
    assert max(df) == 0.01  # the clip, exactly
