"""Which arm is on the other end: model, firmware and DH data read at connect, compared with
the plan's kinematics; and the re-targeting of a plan's joint trajectories to another RM65.

``identify`` asks ``get_arm_software_info`` (3rd-generation controllers) or, when that is
unknown, ``get_arm_software_version`` (2nd generation), then ``get_DH_data`` (3rd gen). The
plans are made for the RM65-6F (``facewash.robot.rm65``); :func:`kinematics_differences` says
which figures of the arm differ from it. :func:`retarget_joints` re-solves each sample's IK so
the arm puts its tool where the plan's 6F would have (seeded by the previous sample, in the
plan's configuration). Units: m, rad.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from facewash.hardware.arm_models import (
    RM65_6F,
    ArmModel,
    dh_differences,
    dh_from_wire,
    model_from_product,
)
from facewash.hardware.client import RM65Client
from facewash.hardware.protocol import ArmErrorReply, ProtocolError, ReplyTimeout, RM65Error
from facewash.robot.kinematics import config_flags, fk_flange_batch, ik_closest
from facewash.robot.transforms import invert

__all__ = [
    "ArmIdentity",
    "ArmMismatch",
    "identify",
    "kinematics_differences",
    "retarget_joints",
    "RetargetFailed",
]


class ArmMismatch(RM65Error):
    """The arm is not the one the plan's kinematics are for; nothing moved."""


class RetargetFailed(RM65Error, ValueError):
    """A plan's trajectory cannot be re-targeted to the arm (a sample out of reach, or a
    configuration change on the way); names the sample."""


@dataclass(frozen=True)
class ArmIdentity:
    """What the controller says it is: ``product`` (``Product_version``), ``model`` (None
    when not an RM65-6F/B), ``firmware`` (controller version), ``generation`` (2 or 3),
    ``mdh`` (its DH table, 6 x 4 (a m, alpha rad, d m, offset rad); None on 2nd gen)."""

    product: str
    model: ArmModel | None
    firmware: str
    generation: int
    mdh: np.ndarray | None = None
    raw: dict = field(default_factory=dict, repr=False, compare=False)


def _software_info(client: RM65Client, timeout: float | None) -> tuple[dict, int]:
    """The software-info reply and the controller generation it implies."""
    try:
        msg = client.request(
            {"command": "get_arm_software_info"}, None, timeout, reply_command="arm_software_info"
        )
        return msg, 3
    except (ArmErrorReply, ReplyTimeout):
        msg = client.request(
            {"command": "get_arm_software_version"}, "arm_software_version", timeout
        )
        return msg, 2


def identify(client: RM65Client, timeout: float | None = None) -> ArmIdentity:
    """Read the arm's model, firmware and (3rd gen) DH data; sets ``client.force_sensor``.
    Raises ProtocolError naming the field of a malformed reply."""
    msg, gen = _software_info(client, timeout)
    product = msg.get("Product_version")
    if not isinstance(product, str):
        raise ProtocolError(f"arm software info: field Product_version missing: {msg}")
    ctrl = msg.get("ctrl_info") if gen == 3 else None
    firmware = str((ctrl or {}).get("version") or msg.get("Ctrl_version") or "unknown")
    mdh = None
    if gen == 3:
        dh = client.request({"command": "get_DH_data"}, None, timeout, reply_command="get_DH_data")
        try:
            mdh = dh_from_wire(dh)
        except ValueError as e:
            raise ProtocolError(str(e)) from e
    model = model_from_product(product)
    client.force_sensor = bool(model.force_sensor) if model is not None else None
    client.log.note("arm_identity", product=product, firmware=firmware, generation=gen)
    return ArmIdentity(product, model, firmware, gen, mdh, msg)


def kinematics_differences(arm: ArmIdentity, plan_model: ArmModel = RM65_6F) -> list[str]:
    """What differs between the arm and the plan's kinematics (empty: the same arm)."""
    out = []
    if arm.model is None:
        out.append(f"Product_version {arm.product!r} is not an RM65-6F or RM65-B")
    elif arm.model != plan_model:
        out.append(f"model {arm.product} (arm) vs {plan_model.product} (plan)")
    if arm.mdh is not None:
        out += dh_differences(arm.mdh, plan_model.mdh)
    return out


def retarget_joints(
    q_plan: np.ndarray, X_ET: np.ndarray, arm: ArmModel, what: str = "trajectory"
) -> np.ndarray:
    """Joints (N,6, rad) that put ``arm``'s tool ``X_ET`` where the 6F's tool is at
    ``q_plan`` (N,6): per sample the IK nearest the previous solution, in the plan's
    configuration (first sample: seeded by the plan's own joints). Raises
    :class:`RetargetFailed` naming the first sample with no such solution."""
    q_plan = np.asarray(q_plan, dtype=float)
    X_BT = fk_flange_batch(q_plan) @ X_ET
    to_flange = invert(arm.X_E6F_E() @ X_ET)  # TCP -> the 6F-kinematics flange of `arm`
    config = tuple(int(v) for v in config_flags(q_plan[0]))
    out = np.empty_like(q_plan)
    seed = q_plan[0]
    for k in range(len(q_plan)):
        sol = ik_closest(X_BT[k] @ to_flange, seed, config=config)
        if sol is None:
            raise RetargetFailed(
                f"{what}: sample {k + 1} out of reach of the RM65-{arm.name} in the plan's "
                f"configuration {config}"
            )
        out[k] = seed = np.asarray(sol.q)
    return out
