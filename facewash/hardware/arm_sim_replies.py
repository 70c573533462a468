"""The reply shapes of the simulated controller, one small function each (wire units).

Every shape names its source (tags of ``shared/reference/realman_rm65_sdk.md``):
[LOG] the RM_API2 session log of a real RM65-BI on controller V1.5.6; [LOG2] the RM_API2
ModbusRTU demo log (V1.6.1); [DOC] ``RealManRobot/rm_docs`` ``docs/robot/json/*.md``
(protocol V3.7.4); [ROS1] the vendor's ROS1 driver (2025). Units on the wire: 0.001 deg,
1 um, 0.001 rad, 1e-6, 0.001 RPM.
"""

from __future__ import annotations

import numpy as np

from facewash.hardware.arm_models import ArmModel, dh_to_wire
from facewash.hardware.protocol import joints_to_wire, pose_to_wire, quat_wxyz_to_wire
from facewash.robot import rm65

__all__ = [
    "software_info",
    "software_version_2nd_gen",
    "realtime_push_config",
    "work_frame",
    "tool_frame",
    "install_pose",
    "joint_limits",
    "joint_max_speed",
    "joint_max_acc",
    "dh_data",
    "error_fields",
    "arm_state",
    "udp_state",
    "trajectory_state",
    "current_trajectory",
    "FIRMWARE",
]

# What the simulated controller says it runs (the V1.6.1 of [LOG2]; build data invented).
FIRMWARE = {"version": "V1.6.1", "build_time": "2024/09/20 10:00:00", "commit_id": "facewash"}
ALGORITHM_VERSION = "1.4.3"


def product_version(model: ArmModel, generation: int) -> str:
    """``Product_version``: the 3rd-generation (I-series) controllers add ``I`` [LOG: RM65-BI]."""
    return model.product + ("I" if generation >= 3 else "")


def software_info(model: ArmModel, generation: int) -> dict:
    """Reply to ``get_arm_software_info`` (3rd gen) [LOG]."""
    return {
        "command": "arm_software_info",
        "Product_version": product_version(model, generation),
        "algorithm_info": {"version": ALGORITHM_VERSION},
        "ctrl_info": dict(FIRMWARE),
        "dynamic_info": {"model_version": "2"},
        "plan_info": dict(FIRMWARE),
    }


def software_version_2nd_gen(model: ArmModel) -> dict:
    """Reply to ``get_arm_software_version`` (2nd gen). The keys follow the vendor's ROS
    message ``Armsoftversion`` (plan, ctrl, kernel 1/2, product); the exact JSON keys of a
    2nd-generation controller were not found in the public documents."""
    return {
        "state": "arm_software_version",
        "Product_version": product_version(model, 2),
        "Plan_version": FIRMWARE["version"],
        "Ctrl_version": FIRMWARE["version"],
        "Kernal1": FIRMWARE["version"],
        "Kernal2": FIRMWARE["version"],
    }


def realtime_push_config(
    cycle: int, enable: bool, port: int, ip: str, model: ArmModel, force_coordinate: int
) -> dict:
    """Reply to ``get_realtime_push`` [LOG2, DOC udpConfig]; ``force_coordinate`` only on an
    arm with a force sensor [DOC udpConfig]; ``custom`` (the optional items) as SDK 1.1.6
    requires it."""
    msg: dict = {"command": "get_realtime_push", "cycle": cycle, "enable": enable, "port": port}
    if model.force_sensor:
        msg["force_coordinate"] = int(force_coordinate)
    msg["ip"] = ip
    msg["custom"] = {k: k == "arm_current_status" for k in _CUSTOM_ITEMS}
    return msg


# the optional items of the UDP push (``custom`` of set/get_realtime_push, SDK 1.1.6
# ``rm_udp_custom_config_t``): the simulator pushes ``arm_current_status`` only
_CUSTOM_ITEMS = (
    "joint_speed",
    "lift_state",
    "expand_state",
    "hand_state",
    "arm_current_status",
    "aloha_state",
    "plus_base",
    "plus_state",
)


def work_frame(name: str, X: np.ndarray) -> dict:
    """Reply to ``get_current_work_frame`` [LOG]."""
    return {"state": "current_work_frame", "frame_name": name, "pose": pose_to_wire(X)}


def tool_frame(
    name: str, X_ET: np.ndarray, payload_g: int = 0, com_um: tuple[int, int, int] = (0, 0, 0)
) -> dict:
    """Reply to ``get_current_tool_frame`` [LOG]."""
    return {
        "state": "current_tool_frame",
        "tool_name": name,
        "pose": pose_to_wire(X_ET),
        "payload": int(payload_g),
        "position": [int(v) for v in com_um],
    }


def install_pose() -> dict:
    """Reply to ``get_install_pose``: a floor-mounted arm [LOG]."""
    return {"state": "install_pose", "pose": [0, 0, 0]}


def joint_limits(upper: bool) -> dict:
    """Reply to ``get_joint_min_pos`` / ``get_joint_max_pos`` (0.001 deg) [LOG2]."""
    lim = joints_to_wire(rm65.Q_UPPER if upper else rm65.Q_LOWER)
    return (
        {"state": "joint_max_pos", "max_pos": lim}
        if upper
        else {
            "state": "joint_min_pos",
            "min_pos": lim,
        }
    )


def joint_max_speed() -> dict:
    """Reply to ``get_joint_max_speed``: the limits of ``rm65.QD_MAX`` in 0.001 RPM [LOG2]."""
    rpm = np.rad2deg(rm65.QD_MAX) / 6.0  # deg/s -> RPM
    return {"state": "joint_max_speed", "joint_speed": [int(round(v * 1000)) for v in rpm]}


def joint_max_acc() -> dict:
    """Reply to ``get_joint_max_acc`` (0.001 RPM/s; the values of the real arm of [LOG])."""
    return {"state": "joint_max_acc", "joint_acc": [50000, 100000, 100000, 100000, 100000, 100000]}


def dh_data(model: ArmModel) -> dict:
    """Reply to ``get_DH_data`` (3rd gen) [DOC armConfig]: the model's MDH table."""
    return {"command": "get_DH_data", **dh_to_wire(model.mdh)}


def error_fields(code: int, shape: str) -> dict:
    """The error fields of a state in one of the three documented shapes: ``"arm_err"``
    (``arm_err`` + ``sys_err``, protocol 3.7.4 [DOC], [LOG]), ``"err"`` (scalar, the newer
    English docs) or ``"err_array"`` (``err: [..]``, [ROS1], what SDK 1.1.6 requires)."""
    if shape == "arm_err":
        return {"arm_err": int(code), "sys_err": 0}
    if shape == "err":
        return {"err": int(code)}
    return {"err": [int(code)]}


def arm_state(q: np.ndarray, X_pose: np.ndarray, code: int, shape: str) -> dict:
    """Reply to ``get_current_arm_state`` [LOG], errors in ``shape``."""
    st = {"joint": joints_to_wire(q), "pose": pose_to_wire(X_pose), **error_fields(code, shape)}
    return {"state": "current_arm_state", "arm_state": st}


def udp_state(
    q: np.ndarray, X_pose: np.ndarray, code: int, shape: str, powered: bool, moving: bool
) -> dict:
    """One ``realtime_arm_joint_state`` datagram [DOC udpConfig]: ``joint_status``,
    ``waypoint`` with ``position``, ``euler`` AND ``quat`` (what SDK 1.1.6 reads), the errors
    in ``shape`` and ``arm_current_status``."""
    wire = pose_to_wire(X_pose)
    return {
        "arm_current_status": "move" if moving else "idle",
        **error_fields(code, shape),
        "joint_status": {
            "joint_current": [0] * 6,
            "joint_en_flag": [1 if powered else 0] * 6,
            "joint_err_code": [0] * 6,
            "joint_position": joints_to_wire(q),
            "joint_temperature": [35000] * 6,
            "joint_voltage": [24000] * 6,
        },
        "state": "realtime_arm_joint_state",
        "waypoint": {
            "euler": wire[3:],
            "position": wire[:3],
            "quat": quat_wxyz_to_wire(X_pose[:3, :3]),
        },
    }


def trajectory_state(ok: bool) -> dict:
    """The completion message of a planned move [LOG]."""
    return {
        "device": 0,
        "state": "current_trajectory_state",
        "trajectory_connect": 0,
        "trajectory_state": bool(ok),
    }


def current_trajectory(kind: str, q: np.ndarray) -> dict:
    """Reply to ``get_arm_current_trajectory`` [LOG]: ``type`` none/movej/movel..., ``data``
    the joints (0.001 deg)."""
    return {"state": "arm_current_trajectory", "type": kind, "data": joints_to_wire(q)}
