"""An executor that trusts nothing (issue #16): forged and edited plans are refused from the
plan's own files, an arm of another model is refused (and a re-targeted plan runs on it), a
latched arm error needs the user's explicit step. Real planner output (the published method's
plan, whose regions collide with the head, and ours) on a simulated 20-frame capture; the
arm simulator on 127.0.0.1."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hw_rules import arm_sim_rules, far_head_cloud  # noqa: F401

from facewash.cli import main
from facewash.hardware.arm_models import RM65_B
from facewash.hardware.arm_sim import ArmSimConfig, ArmSimServer
from facewash.hardware.execute import ExecuteConfig, execute_plan, reverify_plan
from facewash.hardware.plan_file import PlanRefused, load_plan, write_joint_plan
from facewash.hardware.plan_verify import build_context, verify_joint_trajectory
from facewash.hardware.protocol import joints_to_wire
from facewash.io.plan_digest import write_plan_digest
from facewash.io.plan_io import sha256_file
from facewash.robot.kinematics import fk_flange
from facewash.robot.tool import ToolConfig

FAST = ExecuteConfig(completion_margin=1.0, reply_timeout=1.0)
Q_A = np.deg2rad([0.0, -20.0, 100.0, 0.0, 70.0, 0.0])
X_ET = ToolConfig().X_ET()


@pytest.fixture(scope="module")
def plans(tmp_path_factory) -> dict[str, Path]:
    """A simulated capture, the published method's plan of the forehead and ours."""
    root = tmp_path_factory.mktemp("trust")
    assert main(["simulate", "--out", str(root / "cap"), "--frames", "20", "--seed", "1"]) == 0
    out = {}
    for method, regions in (("paper", "forehead"), ("ours", "right_infraorbital")):
        out[method] = root / f"plan_{method}"
        rc = main(
            ["plan", str(root / "cap"), "--out", str(out[method]), "--method", method,
             "--regions", regions, "--workers", "1"]
        )  # fmt: skip
        assert rc in (0, 1)
    return out


def forge(src: Path, dst: Path, edit) -> Path:
    """A copy of plan ``src`` with plan.json edited by ``edit(meta)``, every hash recomputed."""
    shutil.copytree(src, dst)
    meta = json.loads((dst / "plan.json").read_text())
    edit(meta)
    meta["files"] = {rel: sha256_file(dst / rel) for rel in meta["files"]}
    (dst / "plan.json").write_text(json.dumps(meta))
    (dst / "plan.sha256").unlink(missing_ok=True)
    write_plan_digest(dst)
    return dst


def _all_valid(meta: dict) -> None:
    meta["valid"] = True
    for r in meta["regions"].values():
        r["valid"], r["failures"] = True, []
        r["min_clearance"], r["keepout_violations"] = 0.02, 0


def test_forged_published_plan_is_refused(plans, tmp_path: Path) -> None:
    meta = json.loads((plans["paper"] / "plan.json").read_text())
    assert meta["regions"]["forehead"]["valid"] is False  # it collides with the head
    flipped = forge(
        plans["paper"], tmp_path / "flip", lambda m: m["regions"]["forehead"].update(valid=True)
    )
    forged = forge(plans["paper"], tmp_path / "forged", _all_valid)
    relaxed = forge(
        plans["paper"],
        tmp_path / "relaxed",
        lambda m: (_all_valid(m), m["parameters"].update(clearance=-1.0, keepout_margin=-1.0)),
    )
    for p in (flipped, forged, relaxed):
        assert load_plan(p, ["forehead"]).digest_ok  # hashes and digest are consistent
        with pytest.raises(PlanRefused, match=r"link-to-head clearance < 10 mm \(min -"):
            execute_plan(p, "127.0.0.1", 9, regions=["forehead"])  # refused before connecting
    # the keep-outs fail too, on the touching samples
    with pytest.raises(PlanRefused, match="brush edge within 8 mm of a keep-out"):
        execute_plan(forged, "127.0.0.1", 9, regions=["forehead"])
    assert not list(tmp_path.glob("*/session_*.jsonl"))


def test_edited_csv_is_refused_and_a_real_plan_passes(plans, tmp_path: Path) -> None:
    p = plans["ours"]
    plan = load_plan(p)
    metrics = reverify_plan(plan, FAST)  # the planner's valid plan passes its own checks
    m = metrics["right_infraorbital"]
    assert m["min_clearance"] >= 0.010 and m["touching_samples"] > 100
    # an edited CSV with its hash recomputed: one sample pushed 2 cm into the face
    edited = forge(p, tmp_path / "edited", lambda meta: None)
    f = edited / "trajectories/right_infraorbital.csv"
    rows = f.read_text().splitlines()
    tr = plan.trajectories["right_infraorbital"]
    k = int(np.argmin(np.abs(tr.t - tr.t[-1] / 2)))
    vals = [float(v) for v in rows[k + 1].split(",")]
    vals[3] -= 0.02  # z of the TCP...
    q = np.array(vals[8:])
    q[1] += 0.04  # ...and the joints with it: a jump of the shoulder
    vals[8:] = q.tolist()
    rows[k + 1] = ",".join(f"{v:.9g}" for v in vals)
    f.write_text("\n".join(rows) + "\n")
    edited = forge(edited, tmp_path / "edited2", lambda meta: None)
    with pytest.raises(PlanRefused, match="right_infraorbital.csv"):
        execute_plan(edited, "127.0.0.1", 9)
    # the same edit without recomputing the hashes: refused as changed
    shutil.copytree(p, tmp_path / "plain")
    (tmp_path / "plain/trajectories/right_infraorbital.csv").write_text(f.read_text())
    with pytest.raises(PlanRefused, match="changed since planning"):
        execute_plan(tmp_path / "plain", "127.0.0.1", 9)


def _short_plan(tmp_path: Path) -> Path:
    """A short bring-up plan near Q_A, within the planner's limits, head far away."""
    t = np.linspace(0.0, 1.0, 101)
    s = 0.5 - 0.5 * np.cos(np.pi * t)
    q = Q_A + 0.03 * s[:, None] * np.array([1.0, -0.5, 0.5, 1.0, -0.5, 1.0])
    return write_joint_plan(tmp_path / "plan", {"forehead": (t, q)}, X_ET, face_B=far_head_cloud())


def test_a_6f_plan_is_refused_on_an_rm65_b_and_runs_retargeted(tmp_path: Path) -> None:
    p = _short_plan(tmp_path)
    tr = load_plan(p).trajectories["forehead"]
    with ArmSimServer(config=ArmSimConfig(model="B", q_initial=Q_A, speed_factor=10.0)) as sim:
        r = execute_plan(p, *sim.address, config=FAST)
        assert not r.ok and "ArmMismatch" in r.message
        assert (
            "RM65-BI" in r.message
            and "joint_6 d 144.000 mm (arm) vs 172.500 mm (plan)" in r.message
        )
        assert "--allow-model B" in r.message
        assert not sim.commands("movej") and not sim.commands("movej_canfd")
        cfg = ExecuteConfig(completion_margin=1.0, reply_timeout=1.0, allow_model="B")
        r = execute_plan(p, *sim.address, move=True, config=cfg)
        assert r.ok, r.summary()
        assert any("re-targeted to the RM65-B" in w for w in r.warnings)
        q_end = sim.q
    # the B's tool ends where the plan's 6F tool ends (its joints differ: the wrist reaches
    # 28.5 mm further)
    X_end = fk_flange(q_end) @ RM65_B.X_E6F_E() @ X_ET
    X_plan = fk_flange(tr.q[-1]) @ X_ET
    assert np.linalg.norm(X_end[:3, 3] - X_plan[:3, 3]) < 1e-3
    assert np.max(np.abs(q_end - tr.q[-1])) > np.deg2rad(1.0)
    # allowing another model than the arm's is refused
    with ArmSimServer(config=ArmSimConfig(model="6F", q_initial=Q_A)) as sim:
        r = execute_plan(p, *sim.address, config=cfg)
        assert r.ok  # a 6F arm runs a 6F plan, whatever --allow-model says


def test_real_plan_retargeted_to_b_is_reverified(plans) -> None:
    """Ours, re-targeted to the B and re-verified with the B's device pose: execute with
    --allow-model B runs it exactly when the planner's checks pass on the re-targeted joints,
    and otherwise refuses with their reasons (on this capture: the wrist's extra 28.5 mm
    makes the joint acceleration exceed the planner's bound)."""
    from facewash.hardware.arm_check import retarget_joints

    plan = load_plan(plans["ours"])
    tr = plan.trajectories["right_infraorbital"]
    q_b = retarget_joints(tr.q, plan.X_ET, RM65_B)
    ctx = build_context(plan.root, plan.meta, plan.X_ET, RM65_B)
    failures, m = verify_joint_trajectory(ctx, "right_infraorbital", tr.t, q_b)
    X_b = fk_flange(q_b[len(q_b) // 2]) @ RM65_B.X_E6F_E() @ plan.X_ET
    X_6f = fk_flange(tr.q[len(q_b) // 2]) @ plan.X_ET
    assert np.linalg.norm(X_b[:3, 3] - X_6f[:3, 3]) < 1e-6  # same TCP path
    assert m["touching_samples"] > 100
    cfg = ExecuteConfig(completion_margin=1.0, reply_timeout=1.0, allow_model="B")
    sim_cfg = ArmSimConfig(model="B", q_initial=q_b[0], speed_factor=10.0)
    with ArmSimServer(config=sim_cfg) as sim:
        r = execute_plan(plans["ours"], *sim.address, config=cfg)  # a dry run
    assert r.ok == (not failures), r.message
    if failures:
        assert "re-targeting the plan to the RM65-BI refused" in r.message
        assert failures[0] in r.message


def test_latched_error_needs_the_users_explicit_step(tmp_path: Path) -> None:
    p = _short_plan(tmp_path)
    with ArmSimServer(config=ArmSimConfig(q_initial=Q_A, speed_factor=10.0)) as sim:
        from facewash.hardware.client import RM65Client

        with RM65Client(*sim.address) as cl:  # a move beyond the limit latches 0x1002
            q = Q_A.copy()
            q[2] = np.deg2rad(140.0)
            msg = {"command": "movej", "joint": joints_to_wire(q), "v": 10, "r": 0}
            cl.send(msg)
            cl.wait_for([("command", "movej")])
        assert sim.errors == 0x1002
        r = execute_plan(p, *sim.address, move=True, config=FAST)
        assert not r.ok and "0x1002" in r.message and "--clear-error" in r.message
        assert not sim.commands("movej_canfd") and sim.errors == 0x1002
        cfg = ExecuteConfig(completion_margin=1.0, reply_timeout=1.0, clear_error=True)
        r = execute_plan(p, *sim.address, move=True, config=cfg)
        assert r.ok, r.summary()
        assert sim.commands("clear_system_err") and sim.errors == 0
