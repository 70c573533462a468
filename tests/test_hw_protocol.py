"""RM65 protocol: framing edge cases, wire-unit round trips, the three error shapes."""

import json

import numpy as np
import pytest

from facewash.hardware.protocol import (
    CommandValidationError,
    FrameSplitter,
    ProtocolError,
    encode_message,
    joints_from_wire,
    joints_to_wire,
    parse_arm_state,
    parse_error_codes,
    pose_from_wire,
    pose_quat_from_wire,
    pose_quat_to_wire,
    pose_to_wire,
    validate_canfd_step,
    validate_joints,
)
from facewash.robot import rm65
from facewash.robot.kinematics import fk_flange
from facewash.robot.transforms import rotation_angle


def test_encode_is_one_compact_line_with_crlf() -> None:
    b = encode_message({"command": "movej", "joint": [1, 2, 3, 4, 5, 6], "v": 10})
    assert b.endswith(b"\r\n") and b.count(b"\r\n") == 1 and b"\n" not in b[:-2]
    assert b" " not in b
    assert json.loads(b[:-2]) == {"command": "movej", "joint": [1, 2, 3, 4, 5, 6], "v": 10}
    with pytest.raises(ProtocolError):
        encode_message({"command": "x", "v": float("nan")})
    with pytest.raises(ProtocolError):
        encode_message({"joint": [1]})


def test_splitter_split_merged_and_crlf_across_chunks() -> None:
    msgs = [{"command": "a", "n": i} for i in range(5)]
    stream = b"".join(encode_message(m) for m in msgs)
    # every possible 2-chunk split, including between CR and LF
    for cut in range(len(stream) + 1):
        sp = FrameSplitter()
        got = sp.feed(stream[:cut]) + sp.feed(stream[cut:])
        assert got == msgs, cut
        assert sp.pending == 0
    # byte by byte
    sp = FrameSplitter()
    got = []
    for i in range(len(stream)):
        got += sp.feed(stream[i : i + 1])
    assert got == msgs
    # a chunk ending exactly in CR, LF in the next one
    one = encode_message(msgs[0])
    sp = FrameSplitter()
    assert sp.feed(one[:-1]) == [] and sp.feed(b"\n") == [msgs[0]]


def test_splitter_reports_garbage_but_keeps_good_messages() -> None:
    sp = FrameSplitter()
    data = encode_message({"state": "x"}) + b"not json\r\n" + encode_message({"state": "y"})
    with pytest.raises(ProtocolError) as ei:
        sp.feed(data)
    assert [m["state"] for m in ei.value.messages] == ["x", "y"]
    assert sp.feed(encode_message({"state": "z"})) == [{"state": "z"}]
    # pretty-printed JSON (internal newlines) still parses: only CR LF ends a message
    assert sp.feed(b'{\n "state": "w"\n}\r\n') == [{"state": "w"}]


def test_joint_units_round_trip() -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.uniform(rm65.Q_LOWER, rm65.Q_UPPER)
        w = joints_to_wire(q)
        assert all(isinstance(v, int) for v in w)
        assert np.max(np.abs(joints_from_wire(w) - q)) <= np.deg2rad(0.0005) + 1e-15
    assert joints_to_wire(np.deg2rad([10.1, 0.2, 20.3, 30.4, 0.5, 20.6])) == [
        10100, 200, 20300, 30400, 500, 20600,
    ]  # fmt: skip
    with pytest.raises(CommandValidationError):
        joints_to_wire([0, 0, 0, 0, 0, np.inf])
    with pytest.raises(ProtocolError):
        joints_from_wire([1, 2, 3])
    with pytest.raises(ProtocolError):
        joints_from_wire([1, 2, 3, 4, 5, "6"])


def test_pose_units_round_trip_and_reference_sample() -> None:
    # the real controller sample of the reference (section 1.7): quaternion and position
    q = np.deg2rad(np.array([13434, -69764, 2926, -4742, -45721, -223]) / 1000)
    X = fk_flange(q)
    X_q = pose_quat_from_wire([578568, 127709, 345856, -23405, 824245, 106348, 555663])
    assert np.linalg.norm(X_q[:3, 3] - X[:3, 3]) < 2e-5
    assert rotation_angle(X_q[:3, :3].T @ X[:3, :3]) < 1e-3
    # Euler wire pose round trip: um and mrad resolution
    w = pose_to_wire(X)
    assert w[3] == 2936 or abs(w[3] - 2936) <= 1  # rx ~ 2.9359 rad
    Y = pose_from_wire(w)
    assert np.linalg.norm(Y[:3, 3] - X[:3, 3]) < 1e-6
    assert rotation_angle(Y[:3, :3].T @ X[:3, :3]) < 2e-3
    Z = pose_quat_from_wire(pose_quat_to_wire(X))
    assert rotation_angle(Z[:3, :3].T @ X[:3, :3]) < 1e-5
    assert pose_from_wire([100000, 200000, 30000, 0, 0, 0])[:3, 3].tolist() == [0.1, 0.2, 0.03]


@pytest.mark.parametrize(
    "err_fields, codes",
    [
        ({"arm_err": 0, "sys_err": 0}, ()),
        ({"arm_err": 0x1002, "sys_err": 0}, (0x1002,)),
        ({"arm_err": 0x100D, "sys_err": 0x5003}, (0x100D, 0x5003)),
        ({"err": 0}, ()),
        ({"err": 4099}, (0x1003,)),
        ({"err": [0]}, ()),
        ({"err": [0x1001, 0, 0x1005]}, (0x1001, 0x1005)),
        ({}, ()),
    ],
)
def test_arm_state_error_shapes(err_fields: dict, codes: tuple) -> None:
    msg = {
        "state": "current_arm_state",
        "arm_state": {"joint": [100, 200, 300, 400, 500, 600], "pose": [1, 2, 3, 4, 5, 6]}
        | err_fields,
    }
    st = parse_arm_state(msg)
    assert st.errors == codes and st.ok == (not codes)
    assert np.allclose(st.q, np.deg2rad([0.1, 0.2, 0.3, 0.4, 0.5, 0.6]))


def test_bad_error_field_and_bad_state_are_protocol_errors() -> None:
    with pytest.raises(ProtocolError, match="err"):
        parse_error_codes({"err": "bad"})
    with pytest.raises(ProtocolError, match="arm_state.joint"):
        parse_arm_state({"state": "current_arm_state", "arm_state": {"joint": [1], "pose": []}})


def test_joint_limit_and_canfd_rule_validation() -> None:
    validate_joints(np.zeros(6))
    q = np.zeros(6)
    q[1] = np.deg2rad(131)
    with pytest.raises(CommandValidationError, match="joint 2"):
        validate_joints(q)
    with pytest.raises(CommandValidationError):
        validate_joints([0, 0, 0, 0, 0, float("nan")])
    q0 = np.zeros(6)
    ok = np.full(6, np.deg2rad(1.8))  # 180 deg/s at 10 ms exactly
    validate_canfd_step(q0, ok, 0.01)
    with pytest.raises(CommandValidationError, match="speed"):
        validate_canfd_step(q0, ok * 1.01, 0.01)
    big = np.zeros(6)
    big[3] = np.deg2rad(10.5)
    with pytest.raises(CommandValidationError, match="10.0 deg"):
        validate_canfd_step(q0, big, 1.0)


@pytest.mark.parametrize("orient", ["euler", "quat"])
def test_realtime_push_datagram(orient: str) -> None:
    from facewash.hardware.protocol import parse_realtime_state

    q = np.deg2rad(np.array([13434, -69764, 2926, -4742, -45721, -223]) / 1000)
    X = fk_flange(q)
    wp = {"position": pose_to_wire(X)[:3]}
    if orient == "euler":
        wp["euler"] = pose_to_wire(X)[3:]
    else:
        wp["quat"] = pose_quat_to_wire(X)[3:]
    msg = {
        "state": "realtime_arm_joint_state",
        "joint_status": {"joint_position": joints_to_wire(q)},
        "waypoint": wp,
        "err": [0x1005],
    }
    st = parse_realtime_state(msg)
    assert np.allclose(st.q, q, atol=1e-5) and st.errors == (0x1005,)
    assert np.linalg.norm(st.X_pose[:3, 3] - X[:3, 3]) < 2e-6
    with pytest.raises(ProtocolError, match="joint_status"):
        parse_realtime_state({"state": "realtime_arm_joint_state", "waypoint": wp})


def test_udp_pose_prefers_quat_over_placeholder_euler() -> None:
    """The docs' UDP example (udpConfig.md, a real 6-axis-force arm): ``euler`` reads
    [2935, 2935, 2935] (placeholders), ``quat`` agrees with FK of the joints."""
    from facewash.hardware.protocol import parse_realtime_state
    from facewash.robot.kinematics import fk_flange

    msg = {
        "state": "realtime_arm_joint_state",
        "joint_status": {"joint_position": [13434, -69764, 2926, -4742, -45721, -223]},
        "waypoint": {
            "euler": [2935, 2935, 2935],
            "position": [578568, 127709, 345856],
            "quat": [-23405, 824245, 106348, 555663],
        },
        "err": [0],
    }
    st = parse_realtime_state(msg)
    X = fk_flange(st.q)
    assert np.linalg.norm(st.X_pose[:3, 3] - X[:3, 3]) < 1e-5
    assert np.allclose(st.X_pose[:3, :3], X[:3, :3], atol=2e-3)
    assert st.euler_mismatch > 0.5  # the placeholder euler disagrees and is not used
    del msg["waypoint"]["quat"]
    assert not np.allclose(parse_realtime_state(msg).X_pose[:3, :3], X[:3, :3], atol=0.1)


def test_protocol_rules_find_each_kind_of_violation() -> None:
    """The checker on a hand-written controller-side log: every rule can fail."""
    from facewash.hardware.protocol_rules import RuleLimits, check_session

    def rx(t, **m):
        return {"mono": t, "dir": "rx", "msg": m}

    def tx(t, **m):
        return {"mono": t, "dir": "tx", "msg": m}

    state = {"state": "current_arm_state", "arm_state": {}}
    ok = [
        rx(0.000, command="get_current_arm_state"),
        tx(0.001, **state),
        rx(0.030, command="get_current_arm_state"),
        tx(0.031, **state),
        rx(0.100, command="movej_canfd", joint=[0, 0, 0, 0, 0, 0], follow=True),
        {"mono": 0.1, "dir": "note", "msg": {"event": "canfd_stream_start", "joint": [0] * 6}},
        rx(0.110, command="movej_canfd", joint=[1000, 0, 0, 0, 0, 0], follow=True),  # 100 deg/s
    ]
    assert check_session(ok).violations == []
    bad = [
        rx(0.000, command="get_current_arm_state"),
        tx(0.001, **state),
        rx(0.005, command="get_joint_degree"),  # 5 ms after the previous state query
        tx(0.006, state="joint_degree", joint=[0] * 6),
        rx(0.100, command="movej_canfd", joint=[5000, 0, 0, 0, 0, 0], follow=True),
        {"mono": 0.1, "dir": "note", "msg": {"event": "canfd_stream_start", "joint": [0] * 6}},
        rx(0.110, command="movej_canfd", joint=[16000, 0, 0, 0, 0, 0], follow=True),  # 11 deg
        rx(0.120, command="movej_canfd", joint=[18000, 0, 0, 0, 0, 0], follow=True),  # 200 deg/s
        rx(0.200, command="set_arm_stop"),  # never answered
        rx(0.300, command="get_bogus"),
        tx(0.301, command="get_bogus", error="unknown command"),
    ]
    v = check_session(bad, RuleLimits(tolerance=0.001)).violations
    kinds = [
        "query spacing",
        "canfd step",
        "canfd speed",
        "first canfd frame",
        "no reply to 'set_arm_stop'",
        "unknown to the controller",
    ]
    for kind in kinds:
        assert any(kind in x for x in v), (kind, v)
    assert len(v) == len(kinds)
