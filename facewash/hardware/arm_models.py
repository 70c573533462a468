"""The RM65 variants a controller may drive, and what its ``get_DH_data`` / product name say.

The plans assume the RM65-6F (``facewash.robot.rm65``: d6 = 172.5 mm wrist centre to flange).
The RM65-B is the same arm with a d6 of 144 mm, 28.5 mm shorter
(``shared/reference/realman_rm65.md`` section 0/1.1, [DOC-PARAM]). Because the last MDH row is
``Rot_z(theta_6) Trans_z(d6)`` and a rotation and a translation along the same axis commute,
the B's flange is the 6F's flange moved ``d6_6F - d6_B`` back along its own z axis:
``X_BE_B(q) = X_BE_6F(q) Trans_z(-(d6_6F - d6_B))``. So the B with the tool ``X_ET`` reaches
exactly what the 6F reaches with the tool ``Trans_z(-0.0285) X_ET``, and the 6F kinematics of
``facewash.robot.kinematics`` serve both (:meth:`ArmModel.X_E6F_E`).

Wire units of ``get_DH_data`` [JSON-CN armConfig.md]: ``"joint_i": [alpha, a, d, offset]`` with
alpha and offset in 0.001 deg, a and d in 0.001 mm (1 um). Units here: m, rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from facewash.robot import rm65
from facewash.robot.transforms import make_pose

__all__ = [
    "ArmModel",
    "MODELS",
    "RM65_6F",
    "RM65_B",
    "model_by_name",
    "model_from_product",
    "dh_to_wire",
    "dh_from_wire",
    "dh_differences",
]

DH_ANGLE_UNITS_PER_DEG = 1000  # 0.001 deg
DH_LENGTH_UNITS_PER_M = 1_000_000  # 0.001 mm


@dataclass(frozen=True)
class ArmModel:
    """One RM65 variant: ``name`` ("6F", "B"), the controller's ``product`` name
    (``Product_version``), ``d6`` (m) and ``force_sensor`` (a six-axis F/T at the flange)."""

    name: str
    product: str
    d6: float
    force_sensor: bool

    @property
    def mdh(self) -> np.ndarray:
        """MDH rows ``(a_{i-1} m, alpha_{i-1} rad, d_i m, offset_i rad)``, 6 x 4."""
        m = rm65.MDH.copy()
        m[5, 2] = self.d6
        return m

    def X_E6F_E(self) -> np.ndarray:
        """This arm's flange in the flange frame of the 6F kinematics at the same joints (4x4):
        ``Trans_z(d6 - D6)`` (identity for the 6F)."""
        return make_pose(p=[0.0, 0.0, self.d6 - rm65.D6])


RM65_6F = ArmModel("6F", "RM65-6F", rm65.D6, True)
RM65_B = ArmModel("B", "RM65-B", 0.144, False)
MODELS: dict[str, ArmModel] = {m.name: m for m in (RM65_6F, RM65_B)}


def model_by_name(name: str) -> ArmModel:
    """``"6F"`` / ``"B"`` (also ``"RM65-6F"``, case-insensitive); ValueError naming the choices."""
    key = str(name).strip().upper().removeprefix("RM65-")
    if key not in MODELS:
        raise ValueError(f"arm model {name!r}: one of {', '.join(MODELS)}")
    return MODELS[key]


def model_from_product(product: str) -> ArmModel | None:
    """The variant a controller's ``Product_version`` names (``"RM65-6F"``, ``"RM65-BI"``,
    ``"RM65-B"``...), or None for another arm. The trailing ``I`` is the 3rd-generation
    controller's series letter (``RM65-BI``: an RM65-B on an I-series controller)."""
    p = str(product).strip().upper()
    if not p.startswith("RM65-"):
        return None
    rest = p.removeprefix("RM65-")
    for suffix in ("6FI", "6F"):
        if rest == suffix:
            return RM65_6F
    if rest in ("B", "BI"):
        return RM65_B
    return None


def dh_to_wire(mdh: np.ndarray) -> dict[str, list[int]]:
    """MDH rows (m, rad) -> ``{"joint_i": [alpha, a, d, offset]}`` in 0.001 deg / 0.001 mm."""
    out = {}
    for i, (a, alpha, d, off) in enumerate(np.asarray(mdh, dtype=float), start=1):
        out[f"joint_{i}"] = [
            int(round(np.rad2deg(alpha) * DH_ANGLE_UNITS_PER_DEG)),
            int(round(a * DH_LENGTH_UNITS_PER_M)),
            int(round(d * DH_LENGTH_UNITS_PER_M)),
            int(round(np.rad2deg(off) * DH_ANGLE_UNITS_PER_DEG)),
        ]
    return out


def dh_from_wire(msg: dict, what: str = "get_DH_data") -> np.ndarray:
    """``{"joint_i": [alpha, a, d, offset]}`` (wire units) -> MDH rows (a m, alpha rad, d m,
    offset rad), 6 x 4. ValueError naming the field when one is missing or not 4 numbers."""
    rows = []
    for i in range(1, 7):
        v = msg.get(f"joint_{i}")
        if (
            not isinstance(v, list)
            or len(v) != 4
            or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
        ):
            raise ValueError(f"{what}.joint_{i}: expected [alpha, a, d, offset], got {v!r}")
        alpha, a, d, off = (float(x) for x in v)
        rows.append(
            [
                a / DH_LENGTH_UNITS_PER_M,
                np.deg2rad(alpha / DH_ANGLE_UNITS_PER_DEG),
                d / DH_LENGTH_UNITS_PER_M,
                np.deg2rad(off / DH_ANGLE_UNITS_PER_DEG),
            ]
        )
    return np.array(rows)


def dh_differences(
    mdh_arm: np.ndarray, mdh_plan: np.ndarray, tol_m: float = 1e-4, tol_rad: float = 1e-4
) -> list[str]:
    """The MDH figures that differ between the arm and the plan's kinematics, as text
    (``"joint_6 d 144.000 mm (arm) vs 172.500 mm (plan)"``); empty when they agree within
    ``tol_m`` (m) / ``tol_rad`` (rad)."""
    names = ("a", "alpha", "d", "offset")
    out = []
    for i in range(6):
        for j, n in enumerate(names):
            va, vp = float(mdh_arm[i, j]), float(mdh_plan[i, j])
            if n in ("a", "d") and abs(va - vp) > tol_m:
                out.append(f"joint_{i + 1} {n} {va * 1e3:.3f} mm (arm) vs {vp * 1e3:.3f} mm (plan)")
            elif n in ("alpha", "offset") and abs(va - vp) > tol_rad:
                out.append(
                    f"joint_{i + 1} {n} {np.rad2deg(va):.3f} deg (arm) vs "
                    f"{np.rad2deg(vp):.3f} deg (plan)"
                )
    return out
