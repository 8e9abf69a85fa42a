"""Named fields of the packed arrays: every index constant is its name's position in the
array's one tuple of names, and no two constants of an array share an index."""

from __future__ import annotations

import pytest

from fourws_gym import kernel as K
from fourws_gym import tires as T
from fourws_gym.envs import layout
from fourws_gym.envs import path as PTH
from fourws_gym.fields import index

# (module, prefix of its constants, the array's names, constants that are not fields)
LAYOUTS = [
    (layout, "B_", layout.B_FIELDS, {"B_STATE", "B_INFO", "B_INFO_END", "B_RW1", "B_INDEX"}),
    (layout, "C_", layout.C_FIELDS, {"C_INDEX"}),
    (layout, "REASON_", layout.REASONS, set()),
    (K, "P_", K._PARAM_FIELDS, {"P_TIRE_F", "P_TIRE_R", "P_WHEEL"}),
    (K, "O_", K.OUTPUT_FIELDS, set()),
    (K, "S_", K.STATE_FIELDS, set()),
    (K, "W_", K._WHEEL_ROWS, {"W_TIRE"}),
    (T, "MF_", T.MF_FIELDS, {"MF_FIELDS"}),
    (T, "CS_", T.CALSPAN_FIELDS, set()),
    (T, "LIN_", T.LINEAR_FIELDS, {"LIN_FIELDS"}),
    (PTH, "P", PTH.ROW_FIELDS, {"PATH"}),
]


def _constants(module, prefix, skip):
    return {
        k: v for k, v in vars(module).items()
        if k.startswith(prefix) and k.isupper() and isinstance(v, int) and k not in skip
    }  # fmt: skip


@pytest.mark.parametrize("module, prefix, names, skip", LAYOUTS,
                         ids=[f"{m.__name__}:{p}" for m, p, _, _ in LAYOUTS])  # fmt: skip
def test_every_constant_is_the_index_of_one_named_field(module, prefix, names, skip):
    consts = _constants(module, prefix, skip)
    assert consts, f"no {prefix}* constants in {module.__name__}"
    idx = index(names)
    assert all(names[i] == n for n, i in idx.items())
    assert all(0 <= v < len(names) for v in consts.values()), consts
    assert len(set(consts.values())) == len(consts), "two constants share an index"


def test_named_constants_point_at_their_names():
    """Spot checks of the generated constants by name (a reorder of a tuple moves them)."""
    assert layout.C_FIELDS[layout.C_DRV_OMEGA] == "driver_omega"
    assert layout.C_FIELDS[layout.C_DRV_ZETA] == "driver_zeta"
    assert layout.B_FIELDS[layout.B_MUROAD] == "mu_road"
    assert layout.REASONS[layout.REASON_BAND_EXIT] == "band_exit"
    assert K.OUTPUT_FIELDS[K.O_FY + 3] == "Fy_4"
    assert T.MF_FIELDS[T.MF_PHY1] == "PHY1"
    assert PTH.ROW_FIELDS[PTH.PMU] == "mu"


def test_index_refuses_repeated_names():
    with pytest.raises(ValueError, match="repeated field name"):
        index(("a", "b", "a"))


def test_tyre_blocks_are_built_from_their_names():
    mf = T.MagicFormulaTire.pacejka_205_60r15(symmetric=True)
    c = mf.kernel_coeffs()
    assert c[T.MF_PDY1] == mf.PDY1 and c[T.MF_PEY3] == mf.PEY3
    assert c[T.MF_INV_FZ0] == pytest.approx(1.0 / (mf.FNOMIN * mf.LFZO))
    cs = T.CalspanTire.szostak_155sr13().kernel_coeffs()
    assert cs[0] == T.CALSPAN and cs[T.CS_A2] == pytest.approx(
        T.CalspanTire.szostak_155sr13().A2 * T.LBF
    )
