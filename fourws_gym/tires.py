"""Tyre models of paper §2.5: linear, Magic Formula 5.2 and CALSPAN, pure lateral slip.

Sign convention (MODEL.md §1): the slip angle ``alpha = delta - atan(v_y / v_x)``; a positive
slip angle produces a positive (leftward) lateral force. Magic Formula data (``.tir``
files, ISO-W/TYDEX axes) use the opposite slip sign; the conversion happens once, in
:func:`tire_eval` (``alpha_mf = -alpha``), and nowhere else.

Every tyre packs its coefficients into a fixed-length float64 block (:meth:`kernel_coeffs`)
that the compiled vehicle kernel reads; the numpy-facing methods call the same compiled
:func:`tire_eval`, so there is one definition of each formula.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from importlib import resources
from pathlib import Path

import numba as nb
import numpy as np

from .checks import boolean, num
from .checks import finite_array as _check_finite
from .compiled.cache import before_first_compile, first_compile_notice, njit
from .fastmath import FM as _FM
from .fastmath import NO_NRT, fatan, fsincos, mul
from .fields import index

#: Length of a tyre's coefficient block in the kernel's parameter vector.
TIRE_NCOEF = 16
#: The blocks of each tyre model (entry 0: the model's code), scaling factors folded in.
MF_FIELDS = (
    "code", "inv_fz0", "C", "PDY1", "PDY2", "LMUY", "PEY1", "PEY2", "PEY3", "PKY1_fz0",
    "inv_PKY2_fz0", "PHY1", "PHY2", "PVY1", "PVY2",
)  # fmt: skip
CALSPAN_FIELDS = ("code", "C1", "C2", "C3", "C4", "A0", "A1", "A2", "mu0")
LINEAR_FIELDS = ("code", "C_alpha")
_MF, _CS, _LIN = index(MF_FIELDS), index(CALSPAN_FIELDS), index(LINEAR_FIELDS)
MF_INV_FZ0, MF_C, MF_PDY1, MF_PDY2, MF_LMUY = (
    _MF["inv_fz0"], _MF["C"], _MF["PDY1"], _MF["PDY2"], _MF["LMUY"]
)  # fmt: skip
MF_PEY1, MF_PEY2, MF_PEY3, MF_PKY1 = _MF["PEY1"], _MF["PEY2"], _MF["PEY3"], _MF["PKY1_fz0"]
MF_INV_PKY2, MF_PHY1, MF_PHY2 = _MF["inv_PKY2_fz0"], _MF["PHY1"], _MF["PHY2"]
MF_PVY1, MF_PVY2 = _MF["PVY1"], _MF["PVY2"]
CS_C1, CS_C2, CS_C3, CS_C4 = _CS["C1"], _CS["C2"], _CS["C3"], _CS["C4"]
CS_A0, CS_A1, CS_A2, CS_MU0 = _CS["A0"], _CS["A1"], _CS["A2"], _CS["mu0"]
LIN_C = _LIN["C_alpha"]
#: Kernel codes of the tyre models (first entry of the block).
LINEAR, MAGIC, CALSPAN = 0, 1, 2

LBF = 4.4482216152605  # N per lbf (exact)


#: Explicit signature: callers pass the constant strides 1 and 4, each of which numba would
#: otherwise compile as a specialisation of its own (LLVM, inlining, folds them all the same).
_MF_SIG = nb.types.UniTuple(nb.float64, 2)(nb.float64[::1], nb.int64, nb.int64, nb.float64,
                                           nb.float64, nb.float64)  # fmt: skip


@njit(fastmath=_FM, error_model="numpy", forceinline=True, **NO_NRT)
def mf52(coef, base, stride, alpha, fz, mu):
    """Magic Formula 5.2, pure lateral slip: (F_y, dF_y/dF_z) of one tyre, project sign.

    The one definition of the MF equations (Pacejka 2006, §4.3.2, camber zero), with the
    project's slip sign alpha_mf = -alpha (MODEL.md §1). Coefficient k of the tyre is
    ``coef[base + k * stride]`` (layout: :data:`MF_FIELDS`, the ``MF_*`` indices): stride 1
    reads one tyre's block, stride 4 one column of the kernel's wheel table, so that a loop over
    the four wheels compiles to SIMD lanes. Branch-free. A tyre with F_z <= 0 gives
    F_y = 0 and dF_y/dF_z = 0. The load sensitivity resolves the weight-transfer loop.
    """
    c1 = coef[base + MF_INV_FZ0 * stride]
    C = coef[base + MF_C * stride]
    f = fz if fz > 0.0 else 0.0
    dfz = f * c1 - 1.0  # (F_z - F_z0') / F_z0'
    lmu = coef[base + MF_LMUY * stride] * mu
    pdy2 = coef[base + MF_PDY2 * stride]
    pey2 = coef[base + MF_PEY2 * stride]
    phy2 = coef[base + MF_PHY2 * stride]
    pvy2 = coef[base + MF_PVY2 * stride]
    x = coef[base + MF_PHY1 * stride] + phy2 * dfz - alpha  # alpha_y = alpha_mf + S_Hy
    muy = (coef[base + MF_PDY1 * stride] + pdy2 * dfz) * lmu
    D = muy * f
    dD = pdy2 * c1 * lmu * f + muy
    ea = 1.0 - math.copysign(coef[base + MF_PEY3 * stride], x)  # 1 - PEY3 sgn(alpha_y)
    E = (coef[base + MF_PEY1 * stride] + pey2 * dfz) * ea
    dE = pey2 * c1 * ea if E <= 1.0 else 0.0
    E = E if E <= 1.0 else 1.0
    q = f * coef[base + MF_INV_PKY2 * stride]
    iq = 1.0 / (1.0 + q * q)
    pky1 = coef[base + MF_PKY1 * stride]
    Ky = pky1 * 2.0 * q * iq  # PKY1 F_z0' sin(2 atan(F_z / (PKY2 F_z0')))
    dKy = pky1 * 2.0 * (1.0 - q * q) * iq * iq * coef[base + MF_INV_PKY2 * stride]
    icd = 1.0 / (C * D - 1e-300)
    B = Ky * icd
    dB = (dKy - mul(B * C, dD)) * icd
    u = B * x
    du = dB * x + mul(B * phy2, c1)
    au = fatan(u)
    w = u - E * (u - au)
    dw = du - dE * (u - au) - E * du * u * u / (1.0 + u * u)
    sp, cp = fsincos(C * fatan(w))
    svf = (coef[base + MF_PVY1 * stride] + pvy2 * dfz) * lmu  # S_Vy / F_z
    F = D * sp + mul(f, svf)
    dF = dD * sp + D * cp * C * dw / (1.0 + w * w) + svf + f * pvy2 * c1 * lmu
    on = fz > 0.0
    return (F if on else 0.0), (dF if on else 0.0)


def _compile_mf52() -> None:
    """Compile :func:`mf52` for _MF_SIG alone (what ``njit(_MF_SIG)`` does at import), saying
    so where numba's cache does not hold it (about 2 s): before the package's first compile
    (:func:`fourws_gym.compiled.cache.before_first_compile`), so that its callers find it."""
    first_compile_notice(mf52, "the Magic Formula tyre", 2)
    mf52.compile(_MF_SIG)
    mf52.disable_compile()


before_first_compile(_compile_mf52)


#: Compiled on first use (a vehicle with a tyre other than the Magic Formula, Model II, the
#: tyre classes): the kernel's callers pass the offset as a run-time value.
@njit(error_model="numpy", fastmath=_FM, **NO_NRT)
def tire_eval(coef, off, alpha, fz, mu):
    """Lateral force of one tyre and its load sensitivity, in the project's sign.

    Parameters
    ----------
    coef : float64 array holding the tyre block at ``coef[off:off + TIRE_NCOEF]``.
    alpha : slip angle (rad), project sign.  fz : normal load (N), >= 0.  mu : road friction.

    Returns
    -------
    (F_y, dF_y/dF_z) : lateral force (N) and its derivative with respect to the load
    (used to resolve the weight-transfer loop of MODEL.md §4 by a Newton step).
    """
    code = int(coef[off])
    if code == MAGIC:
        return mf52(coef, off, 1, alpha, fz, mu)
    if code == LINEAR:
        return coef[off + LIN_C] * alpha, 0.0
    if fz <= 0.0:
        return 0.0, 0.0
    # CALSPAN (Szostak, Allen, Rosenthal 1988), pure lateral slip, SI coefficients.
    c1, c2, c3, c4 = coef[off + CS_C1], coef[off + CS_C2], coef[off + CS_C3], coef[off + CS_C4]
    a0, a1, a2 = coef[off + CS_A0], coef[off + CS_A1], coef[off + CS_A2]
    mup = coef[off + CS_MU0] * mu
    cs = a0 + a1 * fz - (a1 / a2) * fz * fz  # lateral stiffness (N/rad)
    dcs = a1 - 2.0 * (a1 / a2) * fz
    if cs <= 0.0:
        cs, dcs = 0.0, 0.0
    sa, ca = fsincos(alpha)
    ta = sa / ca
    g = abs(ta)
    sgn = 1.0 if ta >= 0.0 else -1.0
    sig = math.pi * cs * g / (4.0 * mup * fz)  # composite slip, eq. for S = 0
    dsig = math.pi * g / (4.0 * mup) * (dcs * fz - cs) / (fz * fz)
    num = c1 * sig**3 + c2 * sig**2 + (4.0 / math.pi) * sig
    den = c1 * sig**3 + c3 * sig**2 + c4 * sig + 1.0
    f = num / den
    dnum = 3.0 * c1 * sig**2 + 2.0 * c2 * sig + 4.0 / math.pi
    dden = 3.0 * c1 * sig**2 + 2.0 * c3 * sig + c4
    df = (dnum * den - num * dden) / (den * den)
    return sgn * mup * fz * f, sgn * mup * (f + fz * df * dsig)


@njit(error_model="numpy", fastmath=_FM)
def _tire_force_array(coef, alpha, fz, mu, out):
    for k in range(alpha.size):
        out[k] = tire_eval(coef, 0, alpha[k], fz[k], mu[k])[0]


class Tire:
    """Base class: the numpy-facing API shared by every tyre model.

    ``code`` is the model's code in its kernel block (:func:`tire_eval` branches on it);
    ``fast_paths`` whether a Model III car on this tyre (both axles) runs the fast paths,
    the kernel's ``MODEL_III_MF`` specialisation and the vector env's SIMD blocks
    (:func:`fourws_gym.kernel.magic_formula_only`): only the Magic Formula's code does;
    every other tyre runs the generic kernel, car by car (the same results, slower).
    """

    code: int
    fast_paths: bool = False

    def kernel_coeffs(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def lateral_force(self, alpha, fz, mu=1.0):
        """Lateral force F_y (N) for slip angle ``alpha`` (rad) and load ``fz`` (N).

        Broadcasts numpy arrays; returns a float for scalar input. Project sign: positive
        slip gives a positive force. ``mu`` is the road friction coefficient (1 = the
        surface the data were measured on); the linear tyre ignores it.
        """
        a = _check_finite("alpha", alpha)
        f = _load(fz)
        m = _check_finite("mu", mu)
        if np.any(f < 0):
            raise ValueError(f"fz must be >= 0 (a normal load), got {fz!r}")
        if np.any(m <= 0):
            raise ValueError(f"mu must be > 0, got {mu!r}")
        a, f, m = np.broadcast_arrays(a, f, m)
        out = np.empty(a.shape, dtype=np.float64)
        _tire_force_array(
            self.kernel_coeffs(),
            np.ascontiguousarray(a).ravel(),
            np.ascontiguousarray(f).ravel(),
            np.ascontiguousarray(m).ravel(),
            out.reshape(-1),
        )
        return float(out) if out.ndim == 0 else out

    def cornering_stiffness(self, fz):
        """dF_y/dalpha at zero slip (N/rad, positive) for load ``fz`` (N)."""
        raise NotImplementedError  # pragma: no cover


def _load(fz) -> np.ndarray:
    """Normal loads ``fz`` (N) as an array; ValueError unless finite and >= 0."""
    f = _check_finite("fz", fz)
    if np.any(f < 0):
        raise ValueError(f"fz must be >= 0 (a normal load), got {fz!r}")
    return f


def _positive(obj, names):
    for name in names:
        num(f"{type(obj).__name__}.{name}", getattr(obj, name), 0.0, lo_open=True)


def _finite(obj, names):
    for name in names:
        num(f"{type(obj).__name__}.{name}", getattr(obj, name))


@dataclass(frozen=True)
class LinearTire(Tire):
    """Linear tyre, F_y = C_alpha * alpha (paper eqs 3-4, per wheel).

    Attributes
    ----------
    C_alpha : float
        Cornering stiffness (N/rad) of ONE wheel, load independent. Road friction is ignored.
    """

    C_alpha: float
    code = LINEAR

    def __init__(self, cornering_stiffness: float):
        object.__setattr__(self, "C_alpha", cornering_stiffness)
        _positive(self, ["C_alpha"])

    def kernel_coeffs(self):
        c = np.zeros(TIRE_NCOEF)
        c[_LIN["code"]], c[LIN_C] = LINEAR, self.C_alpha
        return c

    def cornering_stiffness(self, fz):
        f = _load(fz)
        out = np.full(f.shape, self.C_alpha)
        return float(out) if out.ndim == 0 else out


def _block(idx: dict[str, int], values: dict[str, float]) -> np.ndarray:
    """A tyre's kernel block from its named values (every field of ``idx``)."""
    c = np.zeros(TIRE_NCOEF)
    for name, i in idx.items():
        c[i] = values[name]
    return c


_TIR_LINE = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*=\s*(.*?)\s*$")


def parse_tir(text: str, source: str = "<string>") -> dict[str, dict[str, float | str]]:
    """Parse the text of a ``.tir`` tyre property file into {SECTION: {KEY: value}}.

    Lines are ``KEY = VALUE`` with optional ``$`` comments; ``!`` and ``$`` start comment
    lines; ``[SECTION]`` opens a section; quoted values are strings, others must be numbers.
    Raises ValueError naming the file and the line for anything else.
    """
    sections: dict[str, dict[str, float | str]] = {}
    seen: dict[str, int] = {}  # key -> line (keys are unique across sections)
    current = None
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("$", 1)[0].strip()
        if not line or line.startswith("!"):
            continue
        if line.startswith("["):
            if not line.endswith("]") or len(line) < 3:
                raise ValueError(f"{source}:{lineno}: malformed section header {raw.strip()!r}")
            current = line[1:-1].strip().upper()
            sections.setdefault(current, {})
            continue
        m = _TIR_LINE.match(line)
        if m is None:
            raise ValueError(f"{source}:{lineno}: expected 'KEY = VALUE', got {raw.strip()!r}")
        if current is None:
            raise ValueError(f"{source}:{lineno}: key {m.group(1)!r} before any [SECTION]")
        key, value = m.group(1).upper(), m.group(2)
        if key in seen:
            raise ValueError(
                f"{source}:{lineno}: key {key} repeats the one of line {seen[key]}; "
                "each key may appear once"
            )
        seen[key] = lineno
        if value.startswith("'") or value.startswith('"'):
            if len(value) < 2 or value[-1] != value[0]:
                raise ValueError(f"{source}:{lineno}: unterminated string for key {key}")
            sections[current][key] = value[1:-1]
            continue
        try:
            number = float(value)
        except ValueError:
            raise ValueError(
                f"{source}:{lineno}: key {key} has non-numeric value {value!r}"
            ) from None
        if not math.isfinite(number):
            raise ValueError(f"{source}:{lineno}: key {key} has non-finite value {value!r}")
        sections[current][key] = number
    return sections


_MF_SECTIONS = {
    "FNOMIN": "VERTICAL",
    "LFZO": "SCALING_COEFFICIENTS",
    "LCY": "SCALING_COEFFICIENTS",
    "LMUY": "SCALING_COEFFICIENTS",
    "LEY": "SCALING_COEFFICIENTS",
    "LKY": "SCALING_COEFFICIENTS",
    "LHY": "SCALING_COEFFICIENTS",
    "LVY": "SCALING_COEFFICIENTS",
}
_MF_REQUIRED = ("FNOMIN", "PCY1", "PDY1", "PDY2", "PEY1", "PEY2", "PKY1", "PKY2")

#: The ``[UNITS]`` of a ``.tir`` file (the TNO / MF-Tyre convention): each field's accepted
#: names (case-insensitive) and their value in SI units. The Magic Formula coefficients are
#: dimensionless (slip angles in radians); of the keys read here only FNOMIN has a unit
#: (FORCE), converted to newtons on load. ANGLE must be radians: the coefficients' angles
#: (the shifts PHY1, PHY2) are in radians by the formula's definition.
TIR_UNITS: dict[str, dict[str, float]] = {
    "LENGTH": {"meter": 1.0, "metre": 1.0, "m": 1.0, "mm": 1e-3, "millimeter": 1e-3,
               "cm": 1e-2, "centimeter": 1e-2, "km": 1e3, "kilometer": 1e3,
               "inch": 0.0254, "in": 0.0254, "foot": 0.3048, "ft": 0.3048,
               "mile": 1609.344},
    "FORCE": {"newton": 1.0, "n": 1.0, "kn": 1e3, "kilonewton": 1e3, "kilo_newton": 1e3,
              "millinewton": 1e-3, "pound_force": LBF, "lbf": LBF,
              "kpound_force": 1e3 * LBF, "kilogram_force": 9.80665, "kgf": 9.80665,
              "dyne": 1e-5},
    "ANGLE": {"radians": 1.0, "radian": 1.0, "rad": 1.0},
    "MASS": {"kg": 1.0, "kilogram": 1.0, "gram": 1e-3, "g": 1e-3, "tonne": 1e3,
             "pound_mass": 0.45359237, "lbm": 0.45359237, "slug": 14.593902937206364},
    "TIME": {"second": 1.0, "sec": 1.0, "s": 1.0, "millisecond": 1e-3, "ms": 1e-3,
             "minute": 60.0, "min": 60.0, "hour": 3600.0, "h": 3600.0},
}  # fmt: skip
#: The keys read from a ``.tir`` file that have a unit, and its ``[UNITS]`` field.
_TIR_DIMENSIONAL = {"FNOMIN": "FORCE"}


def tir_units(units: dict, source: str) -> dict[str, float]:
    """The SI factor of each ``[UNITS]`` field of a ``.tir`` file (SI where absent); a
    ValueError naming the field and the accepted values for anything else."""
    unknown = sorted(set(units) - set(TIR_UNITS))
    if unknown:
        raise ValueError(f"{source}: [UNITS] has unknown field(s) {', '.join(unknown)}; the "
                         f"fields are {', '.join(TIR_UNITS)}")  # fmt: skip
    out = {}
    for field, names in TIR_UNITS.items():
        value = units.get(field, next(iter(names)))
        factor = names.get(value.strip().lower()) if isinstance(value, str) else None
        if factor is None:
            hint = (" (the Magic Formula's angles are radians)" if field == "ANGLE" else "")
            raise ValueError(
                f"{source}: [UNITS] {field} = {value!r} is not supported{hint}; use one of "
                f"{', '.join(repr(n) for n in names)}"
            )
        out[field] = factor
    return out


@dataclass(frozen=True)
class MagicFormulaTire(Tire):
    """Magic Formula 5.2 tyre, pure lateral slip with load dependence, zero camber.

    Coefficients carry their ``.tir`` names and the ISO-W sign of the data (PDY1 < 0,
    PKY1 < 0); :func:`tire_eval` converts to the project's slip sign. The nominal load
    used is F_z0' = FNOMIN * LFZO; road friction ``mu`` multiplies LMUY.

    Hand check (MODEL.md §5): for the Pacejka 205/60R15 data,
    K_y(4000 N) = 14.95 * 4000 * sin(2 atan(1 / 2.13)) = 46 009 N/rad (project sign).
    """

    FNOMIN: float
    PCY1: float
    PDY1: float
    PDY2: float
    PEY1: float
    PEY2: float
    PKY1: float
    PKY2: float
    PEY3: float = 0.0
    PHY1: float = 0.0
    PHY2: float = 0.0
    PVY1: float = 0.0
    PVY2: float = 0.0
    LFZO: float = 1.0
    LCY: float = 1.0
    LMUY: float = 1.0
    LEY: float = 1.0
    LKY: float = 1.0
    LHY: float = 1.0
    LVY: float = 1.0
    code = MAGIC
    fast_paths = True

    def __post_init__(self):
        _finite(self, [f.name for f in fields(self)])
        _positive(self, ["FNOMIN", "PCY1", "PKY2", "LFZO", "LCY", "LMUY", "LKY"])
        if self.PDY1 == 0 or self.PKY1 == 0:
            raise ValueError("MagicFormulaTire.PDY1 and PKY1 must be non-zero")
        if self.PDY1 * self.PKY1 < 0:
            raise ValueError(
                "MagicFormulaTire: PDY1 and PKY1 must have the same sign (ISO-W data: both < 0)"
            )
        if self.PKY1 > 0:
            raise ValueError(
                f"MagicFormulaTire: PKY1 = {self.PKY1} makes the cornering stiffness negative "
                "(K_y = -PKY1 F_z0 sin(2 atan(F_z / (PKY2 F_z0))) LKY); ISO-W data have PKY1 < 0"
            )
        if self.PDY1 + abs(self.PDY2) >= 0:
            raise ValueError(
                f"MagicFormulaTire: the peak coefficient -(PDY1 + PDY2 dfz) must be > 0 for the "
                f"loads used (0 to 2 F_z0, dfz in [-1, 1]); PDY1 = {self.PDY1}, PDY2 = "
                f"{self.PDY2} gives {-(self.PDY1 + abs(self.PDY2)):.3g} at one end"
            )

    @classmethod
    def from_tir(cls, path, symmetric: bool = False) -> MagicFormulaTire:
        """Read the pure-lateral MF 5.2 coefficients from a ``.tir`` property file.

        Its ``[UNITS]`` (:data:`TIR_UNITS`; SI where absent) convert FNOMIN to newtons; a
        unit not listed there is refused (ValueError naming the field and the accepted
        names). ``symmetric=True`` drops the asymmetric terms (PHY1, PHY2, PVY1, PVY2, PEY3) so that
        the tyre gives zero force at zero slip and mirrors exactly (MODEL.md §5).
        """
        if not isinstance(path, str | os.PathLike):
            raise TypeError(f"path must be a .tir file's path (str or os.PathLike), got {path!r}")
        boolean("symmetric", symmetric)
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8-sig")  # (a byte-order mark is not a key)
        except UnicodeDecodeError as e:
            msg = f"{path}: not a text .tir file ({e.reason} at byte {e.start})"
            raise ValueError(msg) from None
        data = parse_tir(text, source=str(path))
        return cls._from_sections(data, str(path), symmetric)

    @classmethod
    def _from_sections(cls, data, source, symmetric):
        units = tir_units(data.get("UNITS", {}), source)
        flat: dict[str, float | str] = {}
        for name, sec in data.items():
            if name != "UNITS":
                flat.update(sec)
        kwargs = {}
        for f in fields(cls):
            if f.name in flat:
                v = flat[f.name]
                if isinstance(v, str):
                    raise ValueError(f"{source}: key {f.name} must be a number, got {v!r}")
                unit = _TIR_DIMENSIONAL.get(f.name)
                kwargs[f.name] = float(v) * units[unit] if unit else float(v)  # (to SI)
        missing = [k for k in _MF_REQUIRED if k not in kwargs]
        if missing:
            raise ValueError(f"{source}: missing required key(s) {', '.join(missing)}")
        if symmetric:
            for k in ("PEY3", "PHY1", "PHY2", "PVY1", "PVY2"):
                kwargs[k] = 0.0
        return cls(**kwargs)

    @classmethod
    def pacejka_205_60r15(cls, symmetric: bool = True) -> MagicFormulaTire:
        """Pacejka (2006) Table A3.1 205/60R15 91V at 2.2 bar, shipped as a ``.tir``.

        ``symmetric=True`` (default, the reference car): asymmetric shift terms off.
        """
        text = resources.files("fourws_gym").joinpath("data/pacejka_205_60R15.tir").read_text()
        return cls._from_sections(parse_tir(text, "pacejka_205_60R15.tir"), "tir", symmetric)

    def to_tir(self, path) -> None:
        """Write the coefficients as a ``.tir`` file, in SI units (its ``[UNITS]``), that
        :meth:`from_tir` reads back."""
        vals = asdict(self)
        lines = [
            "[MDI_HEADER]",
            "FILE_TYPE = 'tir'",
            "FILE_VERSION = 3.0",
            "[UNITS]",
            *(f"{field} = '{next(iter(names))}'" for field, names in TIR_UNITS.items()),
            "[MODEL]",
            "PROPERTY_FILE_FORMAT = 'MF_05'",
        ]
        by_section: dict[str, list[str]] = {}
        for k, v in vals.items():
            by_section.setdefault(_MF_SECTIONS.get(k, "LATERAL_COEFFICIENTS"), []).append(
                f"{k} = {v!r}"
            )
        for sec, entries in by_section.items():
            lines.append(f"[{sec}]")
            lines.extend(entries)
        Path(path).write_text("\n".join(lines) + "\n")

    def kernel_coeffs(self):
        fz0 = self.FNOMIN * self.LFZO
        values = {
            "code": MAGIC, "inv_fz0": 1.0 / fz0, "C": self.PCY1 * self.LCY, "PDY1": self.PDY1,
            "PDY2": self.PDY2, "LMUY": self.LMUY, "PEY1": self.PEY1 * self.LEY,
            "PEY2": self.PEY2 * self.LEY, "PEY3": self.PEY3, "PKY1_fz0": self.PKY1 * fz0 * self.LKY,
            "inv_PKY2_fz0": 1.0 / (self.PKY2 * fz0), "PHY1": self.PHY1 * self.LHY,
            "PHY2": self.PHY2 * self.LHY, "PVY1": self.PVY1 * self.LVY,
            "PVY2": self.PVY2 * self.LVY,
        }  # fmt: skip
        return _block(_MF, values)

    def cornering_stiffness(self, fz):
        """K_y(F_z) = -PKY1 F_z0' sin(2 atan(F_z / (PKY2 F_z0'))) LKY (N/rad, project sign)."""
        f = _load(fz)
        fz0 = self.FNOMIN * self.LFZO
        out = -self.PKY1 * self.LKY * fz0 * np.sin(2.0 * np.arctan(f / (self.PKY2 * fz0)))
        return float(out) if np.ndim(out) == 0 else out


@dataclass(frozen=True)
class CalspanTire(Tire):
    """CALSPAN tyre model (Szostak, Allen, Rosenthal 1988, SAE 880221), pure lateral slip.

    Stored in the published US units; :meth:`kernel_coeffs` converts once to SI.

    - lateral stiffness K_s(F_z) = A0 + A1 F_z - (A1/A2) F_z^2 (lb/rad, F_z in lb);
    - composite slip (longitudinal slip S = 0): sigma = pi K_s |tan alpha| / (4 mu F_z);
    - saturation f(sigma) = (C1 s^3 + C2 s^2 + (4/pi) s) / (C1 s^3 + C3 s^2 + C4 s + 1);
    - F_y = mu F_z f(sigma) sign(alpha).

    With S = 0 the contact-patch length (from T_w, T_p, F_ZT) cancels out of sigma: the
    tread width T_w (in), inflation pressure T_p (psi) and rated load F_ZT (lb) are kept
    for completeness. The friction decay with slip velocity of the original is not
    modelled (K_mu = 0).
    """

    C1: float
    C2: float
    C3: float
    C4: float
    A0: float
    A1: float
    A2: float
    T_w: float
    T_p: float
    F_ZT: float
    mu0: float
    code = CALSPAN

    def __post_init__(self):
        _finite(self, [f.name for f in fields(self)])
        _positive(self, ["A0", "A1", "A2", "T_w", "T_p", "F_ZT", "mu0", "C4"])
        for name in ("C1", "C2", "C3"):
            if getattr(self, name) < 0:
                raise ValueError(f"CalspanTire.{name} must be >= 0, got {getattr(self, name)}")

    @classmethod
    def szostak_155sr13(cls) -> CalspanTire:
        """Szostak, Allen, Rosenthal (1988) data for a 155SR13 tyre (MODEL.md §5)."""
        return cls(
            C1=1.0, C2=0.34, C3=0.57, C4=0.32, A0=914.02, A1=12.9, A2=2028.24,
            T_w=6.0, T_p=24.0, F_ZT=810.0, mu0=0.85,
        )  # fmt: skip

    def kernel_coeffs(self):
        values = {
            "code": CALSPAN, "C1": self.C1, "C2": self.C2, "C3": self.C3, "C4": self.C4,
            "A0": self.A0 * LBF,  # lb/rad -> N/rad
            "A1": self.A1,  # (lb/rad)/lb = (N/rad)/N
            "A2": self.A2 * LBF,  # lb -> N
            "mu0": self.mu0,
        }  # fmt: skip
        return _block(_CS, values)

    def cornering_stiffness(self, fz):
        f = _load(fz)
        a0, a1, a2 = self.A0 * LBF, self.A1, self.A2 * LBF
        out = np.maximum(a0 + a1 * f - (a1 / a2) * f * f, 0.0)
        return float(out) if np.ndim(out) == 0 else out


# --- the tyres a vehicle is built with by name -----------------------------------------------
@dataclass(frozen=True)
class TireChoice:
    """A tyre by name (``tire=`` of the envs, :meth:`VehicleParams.reference`, a vehicle
    file's ``"tire"``): its class, and ``build(mf, car) -> (front, rear)``, the tyres of
    ``car`` (a :class:`~fourws_gym.params.VehicleParams` on the car's Magic Formula tyre
    ``mf``, its own ``.tir`` or Pacejka 205/60R15). ``fast_paths``: the class's
    (:class:`Tire`)."""

    name: str
    cls: type
    build: Callable
    doc: str

    @property
    def fast_paths(self) -> bool:
        return bool(self.cls.fast_paths)


#: The registered tyres, by name (:func:`register_tire`).
TIRES: dict[str, TireChoice] = {}


def register_tire(name: str, cls: type, build: Callable, doc: str) -> TireChoice:
    """Register a tyre by ``name``: a :class:`Tire` subclass (with its ``code``, its branch
    in :func:`tire_eval`, and ``fast_paths``) and how a car gets it (:class:`TireChoice`).
    The envs' ``tire=`` argument, the vehicle files and the error messages that list the
    tyres read this registry."""
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"a tyre's name must be an identifier, got {name!r}")
    if name in TIRES:
        raise ValueError(f"tyre {name!r} is registered already ({TIRES[name].cls.__name__})")
    if not (isinstance(cls, type) and issubclass(cls, Tire) and isinstance(cls.code, int)):
        raise TypeError(f"a tyre's class must subclass Tire and set its code, got {cls!r}")
    if not callable(build):
        raise TypeError(f"build must be callable (mf, car) -> (front, rear), got {build!r}")
    TIRES[name] = choice = TireChoice(name, cls, build, doc)
    return choice


def tire_names(extra: str = "") -> str:
    """The registered tyres' names for a message: "'magic', 'calspan' or 'linear'", or with
    ``extra`` after them all ("'magic', 'calspan', 'linear' or <extra>")."""
    q = [repr(n) for n in TIRES]
    if extra:
        return f"{', '.join(q)} or {extra}"
    return q[0] if len(q) == 1 else f"{', '.join(q[:-1])} or {q[-1]}"


register_tire("magic", MagicFormulaTire, lambda mf, car: (mf, mf),
              "the car's Magic Formula tyre (its .tir file, or Pacejka 205/60R15)")
register_tire("calspan", CalspanTire, lambda mf, car: (CalspanTire.szostak_155sr13(),) * 2,
              "CALSPAN 155SR13 (Szostak, Allen, Rosenthal 1988)")
register_tire("linear", LinearTire,
              lambda mf, car: (LinearTire(float(mf.cornering_stiffness(car.fz_static_front))),
                               LinearTire(float(mf.cornering_stiffness(car.fz_static_rear)))),
              "linear, the Magic Formula tyre's cornering stiffness at the static loads")
