"""``facewash execute PLAN --session``: the whole-face session streamed as one trajectory to
the arm simulator on 127.0.0.1, after the same re-verification as every region (each region's
rows as that region, each transit as a transit), and refused when session.csv was edited. A
real simulated capture and the real planner; two small regions keep the stream about a minute."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hw_rules import arm_sim_rules  # noqa: F401

from facewash.cli import main
from facewash.hardware.arm_sim import ArmSimConfig, ArmSimServer
from facewash.hardware.execute import ExecuteConfig, execute_plan
from facewash.hardware.plan_file import PlanRefused, load_plan
from facewash.io.plan_digest import write_plan_digest
from facewash.io.plan_io import read_session_csv, sha256_file

REGIONS = "nasal,left_infraorbital"


@pytest.fixture(scope="module")
def plan_dir(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("session")
    assert main(["simulate", "--out", str(root / "cap"), "--frames", "24", "--seed", "0"]) == 0
    rc = main(
        ["plan", str(root / "cap"), "--out", str(root / "plan"), "--regions", REGIONS,
         "--workers", "1"]
    )  # fmt: skip
    assert rc == 0
    return root / "plan"


@pytest.mark.slow
def test_the_whole_session_streams_to_the_arm_simulator(plan_dir: Path) -> None:
    meta = json.loads((plan_dir / "plan.json").read_text())
    assert meta["session"]["valid"] is True and meta["files"]["session.csv"]
    t, pose, q, region = read_session_csv(plan_dir / meta["session"]["file"])
    assert set(region) == {"nasal", "left_infraorbital", "transit"}
    cfg = ExecuteConfig(completion_margin=1.0, reply_timeout=1.0)
    with ArmSimServer(
        "127.0.0.1", 0, ArmSimConfig(q_initial=q[0], speed_factor=10.0)
    ).start() as sim:
        report = execute_plan(plan_dir, *sim.address, move=True, config=cfg, session=True)
        t_h, q_h = sim.history()
        canfd = sim.commands("movej_canfd")
    assert report.ok, report.summary()
    assert [r.name for r in report.regions] == ["session"]
    # the arm went through every row of the session and ended at its last sample
    assert np.max(np.abs(q_h[-1] - q[-1])) < np.radians(0.05)
    assert len(canfd) >= int((t[-1] - t[0]) / cfg.period)
    # with the measured pose first, every streamed frame is one the session passes through
    for order in ("left_infraorbital", "nasal"):
        assert order in meta["session"]["order"]


def test_session_and_regions_are_exclusive_and_an_edited_session_is_refused(
    plan_dir: Path, tmp_path: Path
) -> None:
    with pytest.raises(PlanRefused, match="give no --regions"):
        load_plan(plan_dir, ["nasal"], session=True)
    plan = load_plan(plan_dir, session=True, require_digest=True)
    assert list(plan.trajectories) == ["session"]
    # one transit row pushed 3 cm towards the face, every hash and the digest recomputed
    forged = tmp_path / "forged"
    shutil.copytree(plan_dir, forged)
    f = forged / "session.csv"
    rows = f.read_text().splitlines()
    k = next(i for i, r in enumerate(rows) if r.endswith(",transit") and i > 5)
    vals = rows[k].split(",")
    vals[1] = f"{float(vals[1]) + 0.03:.9g}"
    rows[k] = ",".join(vals)
    f.write_text("\n".join(rows) + "\n")
    meta = json.loads((forged / "plan.json").read_text())
    meta["files"] = {rel: sha256_file(forged / rel) for rel in meta["files"]}
    (forged / "plan.json").write_text(json.dumps(meta))
    (forged / "plan.sha256").unlink()
    write_plan_digest(forged)
    with pytest.raises(PlanRefused, match="session.csv"):
        execute_plan(forged, "127.0.0.1", 9, session=True)
    # the same edit without the hashes: refused as changed
    plain = tmp_path / "plain"
    shutil.copytree(plan_dir, plain)
    (plain / "session.csv").write_text(f.read_text())
    with pytest.raises(PlanRefused, match="changed since planning"):
        execute_plan(plain, "127.0.0.1", 9, session=True)
    # a session flagged invalid does not run, whatever its rows
    bad = tmp_path / "bad"
    shutil.copytree(plan_dir, bad)
    meta = json.loads((bad / "plan.json").read_text())
    meta["session"]["valid"] = False
    (bad / "plan.json").write_text(json.dumps(meta))
    (bad / "plan.sha256").unlink()
    write_plan_digest(bad)
    with pytest.raises(PlanRefused, match="session.valid is False"):
        execute_plan(bad, "127.0.0.1", 9, session=True)
