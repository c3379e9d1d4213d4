"""Controller gains of thesis Table 3.2 as a frozen dataclass, loaded from TOML.

The shipped file ``companion/data/gains_table3_2.toml`` mirrors Table 3.2.
Diagonal gain matrices are stored as their diagonals ``(x, y, z)``.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping

from companion.config import FromToml, Reader

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class ControllerGains(FromToml):
    """Gains of the geometric controller (Table 3.2), diagonals of the gain matrices.

    Attributes
    ----------
    osc_kp_N, osc_kd_N_s : K_p^oscil [N], K_d^oscil [N s] of eq. (3.21)
    k_path, k_oscil : scalars of eq. (3.34)
    pos_kp_N_per_m, pos_kd_N_s_per_m, pos_ki_N_per_m_s : K_p, K_d, K_i^path of eq. (3.35)
    att_kr_Nm, att_komega_Nm_s, att_ki_Nm : K_R, K_Omega, K_I^att of eq. (3.42)
    att_c2_per_s : C_2 of eq. (3.45)
    model_scale : factor on m^q, m^p, J^q inside the control equations (0.9, sec. 3.4.3)
    """
    DATA_FILE = "gains_table3_2.toml"              # from_toml(None): the Table 3.2
    FILE_KIND = "gains file"

    osc_kp_N: Vec3 = (3.0, 3.0, 0.0)
    osc_kd_N_s: Vec3 = (1.0, 1.0, 0.0)
    k_path: float = 1.0
    k_oscil: float = 1.0
    pos_kp_N_per_m: Vec3 = (5.5, 5.5, 16.0)
    pos_kd_N_s_per_m: Vec3 = (4.0, 4.0, 9.0)
    pos_ki_N_per_m_s: Vec3 = (0.0, 0.0, 16.0)
    att_kr_Nm: Vec3 = (20.0, 20.0, 0.4)
    att_komega_Nm_s: Vec3 = (0.5, 0.5, 0.2)
    att_ki_Nm: Vec3 = (1.0, 1.0, 0.0)
    att_c2_per_s: Vec3 = (4.0, 4.0, 0.0)
    model_scale: float = 0.9

    def replace(self, **changes: Any) -> "ControllerGains":
        """Copy with fields changed."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<gains>") -> "ControllerGains":
        """Build from the nested mapping of a gains TOML file (missing keys: Table 3.2)."""
        d = cls()
        r = Reader(data, source)
        for table in {t for t, _ in _FILE_KEYS.values()}:
            r.section(table, [k for t, k in _FILE_KEYS.values() if t == table])
        values = {}
        for name, (table, key) in _FILE_KEYS.items():
            default = getattr(d, name)
            values[name] = (r.vec3(table, key, default, nonnegative=True) if isinstance(default, tuple)
                            else r.nonnegative(table, key, default))
        g = cls(**values)
        if g.model_scale <= 0:
            raise r.error("model", "model_scale", "must be > 0")
        return g


#: dataclass field -> (table, key) of the gains file
_FILE_KEYS = {
    "osc_kp_N": ("oscillation", "kp_N"), "osc_kd_N_s": ("oscillation", "kd_N_s"),
    "k_path": ("position", "k_path"), "k_oscil": ("position", "k_oscil"),
    "pos_kp_N_per_m": ("position", "kp_N_per_m"), "pos_kd_N_s_per_m": ("position", "kd_N_s_per_m"),
    "pos_ki_N_per_m_s": ("position", "ki_N_per_m_s"),
    "att_kr_Nm": ("attitude", "kr_Nm"), "att_komega_Nm_s": ("attitude", "komega_Nm_s"),
    "att_ki_Nm": ("attitude", "ki_Nm"), "att_c2_per_s": ("attitude", "c2_per_s"),
    "model_scale": ("model", "model_scale"),
}
