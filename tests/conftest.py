import pytest

from fourws_gym import VehicleParams


@pytest.fixture(scope="session")
def ref():
    return VehicleParams.reference()


@pytest.fixture(scope="session")
def ref_linear():
    return VehicleParams.reference(tire="linear")


@pytest.fixture(scope="session", params=VehicleParams.shipped())
def car(request):
    """Each shipped vehicle (MF tyres)."""
    return VehicleParams.from_name(request.param)


@pytest.fixture(scope="session", params=VehicleParams.shipped())
def car_linear(request):
    """Each shipped vehicle with linear tyres (the MF stiffness at the static loads)."""
    return VehicleParams.from_name(request.param, tire="linear")


@pytest.fixture
def numba_only(monkeypatch):
    """The entries as numba's dispatchers, whatever the install built ahead of time
    (fourws_gym.compiled.aot): for tests of numba's compiling and caching."""
    from fourws_gym.compiled import aot

    monkeypatch.setattr(aot, "_STATE", {"modules": [], "why": "off in this test"})
