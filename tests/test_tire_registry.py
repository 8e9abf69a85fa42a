"""The tyre registry (fourws_gym.tires.TIRES): a new tyre is one class plus its registration;
it keeps the fast paths (a Magic Formula code) or says that it doesn't."""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pytest

import fourws_gym  # noqa: F401  (registers the envs)
from fourws_gym import kernel as K
from fourws_gym import tires as T
from fourws_gym.compiled import aot
from fourws_gym.envs import task
from fourws_gym.params import VehicleParams


@dataclass(frozen=True)
class StiffLinearTire(T.LinearTire):
    """A linear tyre at twice the Magic Formula tyre's cornering stiffness (the kernel's
    LINEAR code: no branch of its own in tire_eval)."""

    def __init__(self, cornering_stiffness: float):
        super().__init__(2.0 * cornering_stiffness)


@pytest.fixture
def registered():
    """Register the test's tyres, and leave the registry as it was."""
    before = dict(T.TIRES)
    T.register_tire(
        "stiff", StiffLinearTire,
        lambda mf, car: (StiffLinearTire(float(mf.cornering_stiffness(car.fz_static_front))),
                         StiffLinearTire(float(mf.cornering_stiffness(car.fz_static_rear)))),
        "linear, twice the stiffness",
    )  # fmt: skip
    T.register_tire("pacejka", T.MagicFormulaTire,
                    lambda mf, car: (T.MagicFormulaTire.pacejka_205_60r15(symmetric=True),) * 2,
                    "Pacejka 205/60R15 whatever the car's file says")  # fmt: skip
    yield
    T.TIRES.clear()
    T.TIRES.update(before)


def test_the_shipped_tyres_are_registered():
    assert tuple(T.TIRES) == ("magic", "calspan", "linear")
    assert T.tire_names() == "'magic', 'calspan' or 'linear'"
    assert [c.fast_paths for c in T.TIRES.values()] == [True, False, False]
    for name, choice in T.TIRES.items():
        car = VehicleParams.reference(tire=name)
        assert type(car.tire_front) is choice.cls and type(car.tire_rear) is choice.cls
        P = K.pack_params(car)
        assert K.magic_formula_only(3, P) == choice.fast_paths == (choice.cls.code == T.MAGIC)


def test_a_registered_tyre_is_a_choice_everywhere(registered):
    car = VehicleParams.reference(tire="stiff")
    ref = VehicleParams.reference(tire="linear")
    assert isinstance(car.tire_front, StiffLinearTire)
    assert car.tire_front.C_alpha == 2.0 * ref.tire_front.C_alpha
    assert T.tire_names() == "'magic', 'calspan', 'linear', 'stiff' or 'pacejka'"
    with pytest.raises(ValueError, match="tire must be 'magic', 'calspan', 'linear', 'stiff' "
                                         "or 'pacejka'"):  # fmt: skip
        VehicleParams.reference(tire="slick")
    env = gym.make("FourWS-Curve-v0", tire="stiff").unwrapped
    assert type(env.params.tire_rear) is StiffLinearTire
    env.reset(seed=0)
    obs, reward, *_ = env.step(np.zeros(2))
    assert np.isfinite(obs).all() and np.isfinite(reward)
    # no fast paths: the generic entry, and the SIMD step refused, saying why
    assert env.compiled_entries()["reset"] is aot.entry(task.env_step_info)
    assert not T.TIRES["stiff"].fast_paths
    with pytest.raises(ValueError, match=r"StiffLinearTire \(fast_paths: False / False\)"):
        gym.make_vec("FourWS-Curve-v0", num_envs=2, vectorization_mode="vector_entry_point",
                     tire="stiff", simd=True)  # fmt: skip


def test_a_magic_formula_tyre_keeps_the_fast_paths(registered):
    assert T.TIRES["pacejka"].fast_paths
    vec = gym.make_vec("FourWS-Curve-v0", num_envs=2, vectorization_mode="vector_entry_point",
                       tire="pacejka", simd=True).unwrapped  # fmt: skip
    assert list(vec.compiled_entries()) == ["reset", "simd"]
    vec.close()


def test_register_tire_refuses_bad_registrations(registered):
    with pytest.raises(ValueError, match="tyre 'stiff' is registered already"):
        T.register_tire("stiff", StiffLinearTire, lambda mf, car: (mf, mf), "again")
    with pytest.raises(TypeError, match="must subclass Tire"):
        T.register_tire("plain", dict, lambda mf, car: (mf, mf), "not a tyre")
    with pytest.raises(ValueError, match="must be an identifier"):
        T.register_tire("two words", StiffLinearTire, lambda mf, car: (mf, mf), "")
    with pytest.raises(TypeError, match="build must be callable"):
        T.register_tire("nobuild", StiffLinearTire, None, "")
