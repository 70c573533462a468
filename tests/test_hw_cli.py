"""The hardware CLI end to end: ``facewash arm-sim`` in a subprocess on 127.0.0.1 (port 0),
``facewash execute`` dry run and --move against it, then Ctrl-C (SIGINT) ends the simulator."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
from hw_rules import arm_sim_rules, far_head_cloud  # noqa: F401

from facewash.cli import main
from facewash.hardware.plan_file import write_joint_plan
from facewash.hardware.session_log import read_log
from facewash.robot.tool import ToolConfig

Q_A = np.deg2rad([0.0, -20.0, 100.0, 0.0, 70.0, 0.0])  # the simulator's default start


def test_arm_sim_and_execute_from_the_command_line(tmp_path: Path, capsys) -> None:
    t = np.linspace(0.0, 1.0, 101)  # within the planner's limits (execute re-verifies them)
    s = 0.5 - 0.5 * np.cos(np.pi * t)
    q = Q_A + 0.02 * s[:, None] * np.array([1, -1, 1, -1, 1, -1])
    plan = write_joint_plan(
        tmp_path / "plan", {"nasal": (t, q)}, ToolConfig().X_ET(), face_B=far_head_cloud()
    )
    proc = subprocess.Popen(
        [sys.executable, "-m", "facewash.cli", "arm-sim", "--port", "0", "--speed-factor", "10"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # SIGINT at its default in the child even if this run inherited it ignored
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        line = proc.stdout.readline()
        assert "127.0.0.1:" in line, line + proc.stderr.read()
        port = int(line.split("127.0.0.1:")[1].split()[0])
        arm = f"127.0.0.1:{port}"
        assert main(["execute", str(plan), "--arm", arm]) == 0
        out = capsys.readouterr().out
        assert "dry run" in out and "OK" in out and "nasal" in out
        assert main(["execute", str(plan), "--arm", arm, "--move", "--udp-push", "0"]) == 0
        out = capsys.readouterr().out
        assert "execution" in out and "OK" in out and "max tracking error" in out
        assert main(["execute", str(plan), "--arm", arm, "--udp-push", "x"]) == 2
        assert "--udp-push" in capsys.readouterr().err
        assert main(["execute", str(plan), "--arm", arm, "--regions", "forehead"]) == 2
        assert "no trajectory for region" in capsys.readouterr().err
        # 0 is refused, never taken as the default; an empty region list is refused
        assert main(["execute", str(plan), "--arm", arm, "--period", "0"]) == 2
        assert "--period 0.0" in capsys.readouterr().err
        assert main(["execute", str(plan), "--arm", arm, "--regions", ","]) == 2
        assert "--regions ','" in capsys.readouterr().err
        # a typed scenario file: the flags override it; an unknown key is refused by name
        sc = tmp_path / "scenario.yaml"
        sc.write_text(f"plan: {plan}\narm: {arm}\nregions: [forehead]\nperiod: 0.01\n")
        assert main(["execute", "--scenario", str(sc), "--regions", "nasal"]) == 0
        assert "dry run" in capsys.readouterr().out
        sc.write_text(f"plan: {plan}\narm: {arm}\nperiode: 0.01\n")
        assert main(["execute", "--scenario", str(sc)]) == 2
        assert "periode" in capsys.readouterr().err
        logs = sorted(plan.glob("session_*.jsonl"))
        assert len(logs) == 3
        # every run's effective scenario beside its log; fed back, it is the same scenario
        from facewash.hardware.scenario import load_scenario

        saved = sorted(plan.glob("session_*.scenario.yaml"))
        assert len(saved) == 3
        last = load_scenario(saved[-1])
        assert last.regions == ["nasal"] and last.arm == arm and last.period == 0.01
        assert main(["execute", "--scenario", str(saved[-1])]) == 0
        again = sorted(plan.glob("session_*.scenario.yaml"))[-1]
        assert load_scenario(again) == last
        logs = logs[:3]
        sent = [e["msg"]["command"] for e in read_log(logs[1]) if e["dir"] == "tx"]
        # the measured start pose, then the plan's 101 frames
        assert sent.count("movej_canfd") == 102 and "set_manual_tool_frame" in sent
        assert sent.count("set_realtime_push") == 2  # on, then off
    finally:
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=10)
    assert rc == 0


def test_arm_sim_refuses_a_non_loopback_address(capsys) -> None:
    assert main(["arm-sim", "--host", "0.0.0.0", "--port", "0"]) == 2
    assert "only loopback" in capsys.readouterr().err
    assert main(["arm-sim", "--port", "0", "--q0", "1,2,3"]) == 2
    assert "--q0" in capsys.readouterr().err
    assert main(["arm-sim", "--port", "0", "--q0", "0,0,0,0,200,0"]) == 2  # beyond J5 limit
    assert "q_initial" in capsys.readouterr().err
