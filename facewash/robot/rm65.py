"""Realman RM65-6F constants: modified-DH kinematics, joint limits, speed limits.

Source: ``shared/reference/realman_rm65.md`` (vendor MDH table [DOC-PARAM], URDF [URDF-6F],
spec table [WEB-PARAM]). Units: metres, radians, seconds. The joint angle ``q_i`` is the angle
the controller reports (converted to rad); the MDH angle is ``theta_i = q_i + offset_i``.
"""

from __future__ import annotations

import numpy as np

JOINT_NAMES: tuple[str, ...] = tuple(f"joint_{i}" for i in range(1, 7))
LINK_NAMES: tuple[str, ...] = ("base_link",) + tuple(f"link_{i}" for i in range(1, 7))

D1 = 0.2405  # shoulder height: base mounting face to the joint-2 axis (m)
A2 = 0.256  # upper arm (m)
D4 = 0.210  # forearm, elbow to wrist centre (m)
D6 = 0.1725  # wrist centre to flange, RM65-6F (m); 0.144 on RM65-B

# Modified DH (Craig): rows (a_{i-1} [m], alpha_{i-1} [rad], d_i [m], offset_i [rad]).
MDH = np.array(
    [
        [0.0, 0.0, D1, 0.0],
        [0.0, np.pi / 2, 0.0, np.pi / 2],
        [A2, 0.0, 0.0, np.pi / 2],
        [0.0, np.pi / 2, D4, 0.0],
        [0.0, -np.pi / 2, 0.0, 0.0],
        [0.0, np.pi / 2, D6, 0.0],
    ]
)

# Joint position limits (rad): +-178, +-130, +-135, +-178, +-128, +-360 deg [WEB-PARAM].
Q_UPPER = np.deg2rad([178.0, 130.0, 135.0, 178.0, 128.0, 360.0])
Q_LOWER = -Q_UPPER
# Joint speed limits (rad/s): 180, 180, 225, 225, 225, 225 deg/s [WEB-PARAM].
QD_MAX = np.deg2rad([180.0, 180.0, 225.0, 225.0, 225.0, 225.0])
# No joint acceleration spec is published; the JSON API caps it at 500 RPM/s = 3000 deg/s^2.
# Planning uses a conservative default well below that (see planning config).
QDD_MAX = np.deg2rad([3000.0] * 6)
# movej_canfd streaming rule: at most 10 deg per joint between frames and <= 180 deg/s.
CANFD_MAX_STEP = np.deg2rad(10.0)
CANFD_MAX_SPEED = np.deg2rad(180.0)
BASE_DIAMETER = 0.107  # m [WEB-PARAM]
