"""Vehicle parameters (SI units) and the quantities derived from them (MODEL.md §3, §4, §6).

Vehicles are data: ``fourws_gym/data/vehicles/<name>.json`` (schema in
:meth:`VehicleParams.from_file`), loaded by :meth:`VehicleParams.from_name`.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path

from .tires import TIRES, MagicFormulaTire, Tire, tire_names

G = 9.81  # m/s^2

_POSITIVE = (
    "m", "m_s", "m_uf", "m_ur", "I_z", "I_xx_s", "a", "b", "track_f", "track_r", "h_s",
    "h_uf", "h_ur", "K_f", "K_r", "D_f", "D_r", "steering_ratio", "g", "width", "delta_f_max",
)  # fmt: skip
_NON_NEGATIVE = ("h_f", "h_r")

#: The unit each numeric field must carry in a vehicle file (exact string, spaces collapsed).
UNITS: dict[str, str] = {
    "m": "kg", "m_s": "kg", "m_uf": "kg", "m_ur": "kg",
    "I_z": "kg m^2", "I_xx_s": "kg m^2",
    "a": "m", "b": "m", "track_f": "m", "track_r": "m",
    "h_s": "m", "h_f": "m", "h_r": "m", "h_uf": "m", "h_ur": "m",
    "K_f": "N m/rad", "K_r": "N m/rad", "D_f": "N m s/rad", "D_r": "N m s/rad",
    "steering_ratio": "1", "g": "m/s^2", "width": "m", "delta_f_max": "rad",
}  # fmt: skip
#: Fields a vehicle file may leave out (their dataclass default).
_FILE_OPTIONAL = ("g", "delta_f_max")
_ENTRY_KEYS = ("value", "unit", "source")
_TOP_KEYS = ("name", "description", "tire", "parameters")
_ALIASES = {"reference": "bmw_320i"}


@dataclass(frozen=True)
class VehicleParams:
    """A 4WS vehicle for Models I, II and III (paper symbol list; MODEL.md §6).

    All values SI. Lengths from the CG unless stated; heights above the ground.

    Attributes
    ----------
    m, m_s, m_uf, m_ur : total, sprung, front and rear unsprung mass (kg); m = m_s + m_uf + m_ur.
    I_z : yaw inertia of the vehicle (kg m^2).
    I_xx_s : roll inertia of the sprung mass about its own CG (kg m^2).
    a, b : CG to front / rear axle (m).
    track_f, track_r : FULL front / rear track widths (m) (the paper's 2 t_f, 2 t_r).
    h_s : sprung-mass CG height (m).
    h_f, h_r : front / rear roll-centre heights (m).
    h_uf, h_ur : front / rear unsprung-mass CG heights (m).
    K_f, K_r : front / rear roll stiffness (N m/rad).
    D_f, D_r : front / rear roll damping (N m s/rad).
    steering_ratio : steering-box ratio n (theta_s = n delta_f).
    tire_front, tire_rear : tyre models of the front and rear wheels.
    g : gravitational acceleration (m/s^2).
    delta_f_max : the front wheels' steer limit (rad, < pi/2); default the reference car's,
        1.066 (MODEL.md §6). The driver's front angle is clipped to it.
    width : overall vehicle width (m), body included (ISO 3888 lane widths); ``None`` if
        unknown. Not used by the dynamics.
    name : the car's name (not compared by ``==``).
    """

    m: float
    m_s: float
    m_uf: float
    m_ur: float
    I_z: float
    I_xx_s: float
    a: float
    b: float
    track_f: float
    track_r: float
    h_s: float
    h_f: float
    h_r: float
    h_uf: float
    h_ur: float
    K_f: float
    K_r: float
    D_f: float
    D_r: float
    steering_ratio: float
    tire_front: Tire = field(repr=False)
    tire_rear: Tire = field(repr=False)
    g: float = G
    delta_f_max: float = 1.066
    width: float | None = None
    name: str = field(default="", compare=False)

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "name":
                if not isinstance(v, str):
                    raise TypeError(f"VehicleParams.name must be a str, got {type(v).__name__}")
                continue
            if f.name == "width" and v is None:
                continue
            if f.name in ("tire_front", "tire_rear"):
                if not isinstance(v, Tire):
                    raise TypeError(
                        f"VehicleParams.{f.name} must be a Tire, got {type(v).__name__}"
                    )
                continue
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise TypeError(f"VehicleParams.{f.name} must be a real number, got {v!r}")
            if not math.isfinite(v):
                raise ValueError(f"VehicleParams.{f.name} must be finite, got {v!r}")
            if f.name in _POSITIVE and v <= 0:
                raise ValueError(f"VehicleParams.{f.name} must be > 0, got {v!r}")
            if f.name in _NON_NEGATIVE and v < 0:
                raise ValueError(f"VehicleParams.{f.name} must be >= 0, got {v!r}")
        if self.delta_f_max >= 0.5 * math.pi:
            raise ValueError(
                f"VehicleParams.delta_f_max must be < pi/2 (rad), got {self.delta_f_max!r}"
            )
        if self.width is not None and self.width < max(self.track_f, self.track_r):
            raise ValueError(
                f"VehicleParams.width (overall width) must be at least the track, got "
                f"width = {self.width}, track_f = {self.track_f}, track_r = {self.track_r}"
            )
        total = self.m_s + self.m_uf + self.m_ur
        if abs(total - self.m) > 1e-4 * self.m:
            raise ValueError(
                f"VehicleParams.m must equal m_s + m_uf + m_ur (within 0.01 %): "
                f"m = {self.m}, m_s + m_uf + m_ur = {total}"
            )
        if self.h_ra <= 0:
            raise ValueError(
                f"VehicleParams.h_s must lie above the roll axis (h_ra > 0), got h_ra = {self.h_ra}"
            )
        if self.roll_mass_det <= 0:
            raise ValueError(
                "VehicleParams: the roll mass matrix [[m, -m_s h_ra], [-m_s h_ra, I_xs]] must be "
                f"positive definite (m I_xs - (m_s h_ra)^2 > 0), got {self.roll_mass_det:.6g}"
            )
        if self.K_roll <= self.m_s * self.g * self.h_ra:
            raise ValueError(
                "VehicleParams: K_f + K_r must exceed m_s g h_ra, or the body rolls over "
                f"statically ({self.K_roll} <= {self.m_s * self.g * self.h_ra:.6g})"
            )

    # --- derived quantities (never stored) -------------------------------------------------
    @property
    def L(self) -> float:
        """Wheelbase a + b (m), the paper's l."""
        return self.a + self.b

    @property
    def t_f(self) -> float:
        """Half front track (m)."""
        return 0.5 * self.track_f

    @property
    def t_r(self) -> float:
        """Half rear track (m)."""
        return 0.5 * self.track_r

    @property
    def h_ra(self) -> float:
        """Height of the sprung CG above the roll axis (m), at the CG's x position."""
        return self.h_s - (self.h_f + (self.h_r - self.h_f) * self.a / self.L)

    @property
    def I_xs(self) -> float:
        """Sprung-mass roll inertia about the roll axis, I_xx,s + m_s h_ra^2 (MODEL.md §3)."""
        return self.I_xx_s + self.m_s * self.h_ra**2

    @property
    def K_roll(self) -> float:
        """Total roll stiffness (N m/rad)."""
        return self.K_f + self.K_r

    @property
    def D_roll(self) -> float:
        """Total roll damping (N m s/rad)."""
        return self.D_f + self.D_r

    @property
    def roll_mass_det(self) -> float:
        """Determinant m I_xs - (m_s h_ra)^2 of the mass matrix of eqs (10, 12)."""
        return self.m * self.I_xs - (self.m_s * self.h_ra) ** 2

    @property
    def fz_static_front(self) -> float:
        """Static load of ONE front wheel, m g b / (2 L) (N), eqs (39, 40)."""
        return self.m * self.g * self.b / (2.0 * self.L)

    @property
    def fz_static_rear(self) -> float:
        """Static load of ONE rear wheel, m g a / (2 L) (N), eqs (41, 42)."""
        return self.m * self.g * self.a / (2.0 * self.L)

    @property
    def C_F(self) -> float:
        """Front AXLE cornering stiffness at static load (N/rad), Model I."""
        return 2.0 * float(self.tire_front.cornering_stiffness(self.fz_static_front))

    @property
    def C_R(self) -> float:
        """Rear AXLE cornering stiffness at static load (N/rad), Model I."""
        return 2.0 * float(self.tire_rear.cornering_stiffness(self.fz_static_rear))

    @property
    def understeer_gradient(self) -> float:
        """K_us = m (b C_R - a C_F) / (L C_F C_R) (s^2/m): r/delta_f = U / (L + K_us U^2)."""
        return self.m * (self.b * self.C_R - self.a * self.C_F) / (self.L * self.C_F * self.C_R)

    @property
    def static_margin(self) -> float:
        """(b C_R - a C_F) / ((C_F + C_R) L): neutral point behind the CG, as a fraction of L
        (> 0 understeer), Model I at the static loads."""
        return (self.b * self.C_R - self.a * self.C_F) / ((self.C_F + self.C_R) * self.L)

    # --- vehicles as data ------------------------------------------------------------------
    @classmethod
    def reference(cls, tire: str = "magic") -> VehicleParams:
        """The reference car of MODEL.md §6: ``bmw_320i.json`` (CommonRoad "vehicle 2").

        Masses, inertias, geometry, h_s, roll stiffness and damping are the public data; the
        roll-centre heights, unsprung CG heights and steering ratio are assumptions (each
        entry of the file says which). ``tire``: "magic" (Pacejka 205/60R15 Magic Formula
        tyre without its asymmetric terms), "calspan" (CALSPAN 155SR13) or "linear" (the MF
        cornering stiffness at the static wheel loads); see :meth:`from_file`.
        """
        return cls.from_name("bmw_320i", tire=tire)

    @staticmethod
    def shipped() -> tuple[str, ...]:
        """Names of the vehicles shipped in ``fourws_gym/data/vehicles`` (plus the alias
        ``"reference"`` of ``"bmw_320i"``, not listed)."""
        names = (e.name[:-5] for e in _vehicles_dir().iterdir() if e.name.endswith(".json"))
        return tuple(sorted(names))

    @classmethod
    def from_name(cls, name_or_path: str | os.PathLike, tire: str | None = None) -> VehicleParams:
        """A shipped vehicle by name (:meth:`shipped`, or ``"reference"``), or a vehicle file.

        A ``str`` without a path separator that does not end in ``.json`` is a name; anything
        else is a path for :meth:`from_file`. ``tire`` as in :meth:`from_file`.
        """
        if not isinstance(name_or_path, str | os.PathLike):
            raise TypeError(
                "vehicle must be a shipped name or the path of a .json vehicle file, got "
                f"{name_or_path!r}"
            )
        s = os.fspath(name_or_path)
        if isinstance(name_or_path, str) and not (s.endswith(".json") or "/" in s or os.sep in s):
            shipped = cls.shipped()
            key = _ALIASES.get(s, s)
            if key not in shipped:
                names = ", ".join(shipped + tuple(f"{a} (= {k})" for a, k in _ALIASES.items()))
                raise ValueError(
                    f"unknown vehicle {s!r}; shipped: {names}; or pass the path of a .json "
                    "vehicle file"
                )
            with resources.as_file(_vehicles_dir().joinpath(f"{key}.json")) as path:
                return cls.from_file(path, tire=tire)
        return cls.from_file(s, tire=tire)

    @classmethod
    def from_file(cls, path: str | os.PathLike, tire: str | None = None) -> VehicleParams:
        """Load a vehicle from a JSON file (``fourws_gym/data/vehicles/*.json`` are examples).

        Schema::

            {"name": "BMW 320i",                 # required, non-empty
             "description": "...",               # optional
             "tire": "magic",                    # optional, default "magic"; see below
             "parameters": {                     # one entry per numeric field of VehicleParams
                "m": {"value": 1093.3, "unit": "kg", "source": "CommonRoad ..."},
                ...}}

        Every field of :data:`UNITS` is required except ``g`` and ``delta_f_max`` (their
        defaults); ``unit`` must be the string of :data:`UNITS` (spaces collapsed), ``value``
        a JSON number, ``source`` a non-empty string (the data set, or "assumed: ..." with
        the reason). Unknown keys are errors.

        ``tire`` (file): "magic" (Pacejka 205/60R15, ``data/pacejka_205_60R15.tir``),
        "calspan", "linear", or the path of a ``.tir`` file relative to the JSON file's
        folder; a ``.tir`` is read with its asymmetric terms off (MODEL.md §5).
        ``tire`` (argument): ``None`` keeps the file's tyre; "magic" is the car's Magic Formula
        tyre (the file's ``.tir`` if it names one, else Pacejka 205/60R15), "linear" a
        linear tyre with that MF tyre's cornering stiffness at the static wheel loads,
        "calspan" the CALSPAN 155SR13 tyre.

        Errors (``ValueError`` naming the file and the field): not JSON, a missing or unknown
        field, a value that is not a number, a wrong unit, and every check of the constructor.
        """
        path = Path(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ValueError(f"{path}: not a JSON vehicle file ({e})") from None
        return cls._from_dict(data, str(path), path.parent, tire)

    @classmethod
    def _from_dict(cls, data, src: str, folder: Path, tire: str | None) -> VehicleParams:
        if tire is not None and tire not in TIRES:
            raise ValueError(
                f"tire must be {tire_names()} (or None: the file's tyre), got {tire!r}"
            )
        if not isinstance(data, dict):
            got = type(data).__name__
            raise ValueError(f"{src}: a vehicle file holds a JSON object, got {got}")
        _no_unknown(src, "top-level key", data, _TOP_KEYS)
        name = data.get("name")
        if not isinstance(name, str) or not name.strip():
            raise ValueError(f"{src}: 'name' must be a non-empty string, got {name!r}")
        entries = data.get("parameters")
        if not isinstance(entries, dict):
            raise ValueError(f"{src}: 'parameters' must be an object of fields, got {entries!r}")
        _no_unknown(src, "field", entries, UNITS)
        missing = [k for k in UNITS if k not in entries and k not in _FILE_OPTIONAL]
        if missing:
            raise ValueError(f"{src}: missing field(s) {', '.join(missing)}")
        values = {k: _entry_value(src, k, e) for k, e in entries.items()}
        spec = data.get("tire", "magic")
        if not isinstance(spec, str) or not (spec in TIRES or spec.endswith(".tir")):
            raise ValueError(
                f"{src}: 'tire' must be {tire_names('the path of a .tir')} file, got {spec!r}"
            )
        if spec.endswith(".tir"):
            mf = MagicFormulaTire.from_tir(folder / spec, symmetric=True)
            spec = "magic"
        else:
            mf = MagicFormulaTire.pacejka_205_60r15(symmetric=True)
        try:
            car = cls(**values, tire_front=mf, tire_rear=mf, name=name.strip())
        except (TypeError, ValueError) as e:
            raise type(e)(f"{src}: {e}") from None
        front, rear = TIRES[spec if tire is None else tire].build(mf, car)
        if front is not mf or rear is not mf:  # (the tyres.TIRES registry builds them)
            car = replace(car, tire_front=front, tire_rear=rear)
        return car


def _vehicles_dir():
    return resources.files("fourws_gym").joinpath("data/vehicles")


def _no_unknown(src: str, what: str, given: dict, known) -> None:
    unknown = sorted(k for k in given if k not in known)
    if unknown:
        raise ValueError(
            f"{src}: unknown {what}(s) {', '.join(map(repr, unknown))}; known: {', '.join(known)}"
        )


def _entry_value(src: str, key: str, entry) -> float:
    """The checked ``value`` of one ``parameters`` entry of a vehicle file."""
    where = f"{src}: field {key!r}"
    if not isinstance(entry, dict):
        keys = ", ".join(_ENTRY_KEYS)
        raise ValueError(f"{where}: expected an object with {keys}, got {entry!r}")
    _no_unknown(where, "key", entry, _ENTRY_KEYS)
    absent = [k for k in _ENTRY_KEYS if k not in entry]
    if absent:
        raise ValueError(f"{where}: missing {', '.join(absent)}")
    value, unit, source = entry["value"], entry["unit"], entry["source"]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{where}: value must be a number, got {value!r}")
    expected = UNITS[key]
    if not isinstance(unit, str) or " ".join(unit.split()) != expected:
        raise ValueError(f"{where}: unit {unit!r} is wrong, expected {expected!r}")
    if not isinstance(source, str) or not source.strip():
        raise ValueError(f"{where}: source must be a non-empty string, got {source!r}")
    return float(value)
