"""Outputs are written whole or not at all: a `simulate`, `reconstruct`, `plan` or `regions`
that is interrupted (a real SIGINT to the console script) or fails leaves no partial folder and
no staging debris, and the next run with the same --out works without a hand clean-up."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

FACEWASH = Path(sys.executable).with_name("facewash")
ENV = dict(os.environ, PYTHONUNBUFFERED="1", TQDM_DISABLE="1")


def _sigint_default() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _interrupt(args: list[str], marker: Path, timeout: float = 300.0) -> int:
    """Start ``facewash ARGS``; once ``marker``'s parent holds its staging folder (the work has
    begun writing), send SIGINT; return the exit code."""
    proc = subprocess.Popen(
        [str(FACEWASH), *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=ENV,
        preexec_fn=_sigint_default,
    )
    t0 = time.monotonic()
    while proc.poll() is None and time.monotonic() - t0 < timeout:
        if any(".partial-" in p.name for p in marker.parent.iterdir()):
            time.sleep(0.3)  # well inside the staging folder's life
            proc.send_signal(signal.SIGINT)
            break
        time.sleep(0.05)
    proc.wait(timeout=120)
    return proc.returncode


def _debris(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if ".partial-" in p.name)


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("whole") / "cap"
    r = subprocess.run(
        [str(FACEWASH), "simulate", "--out", str(out), "--frames", "12", "--seed", "2"],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    return out


@pytest.mark.slow
def test_an_interrupted_simulate_leaves_nothing(tmp_path):
    out = tmp_path / "cap"
    rc = _interrupt(["simulate", "--out", str(out), "--frames", "40"], out)
    assert rc == 130
    assert not out.exists() and _debris(tmp_path) == []


@pytest.mark.slow
def test_an_interrupted_plan_leaves_nothing_and_the_next_run_works(capture, tmp_path):
    out = tmp_path / "plan"
    args = ["plan", str(capture), "--out", str(out), "--regions", "forehead", "--workers", "1"]
    # the staging folder appears only when the plan is written, so interrupt while planning:
    # the folder must never appear, and nothing else may be left
    proc = subprocess.Popen(
        [str(FACEWASH), *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=ENV,
        preexec_fn=_sigint_default,
    )
    time.sleep(4.0)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=120) == 130
    assert not out.exists() and _debris(tmp_path) == []
    r = subprocess.run([str(FACEWASH), *args], capture_output=True, text=True, env=ENV)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (out / "plan.json").is_file() and (out / "plan.sha256").is_file()
    assert _debris(tmp_path) == []


@pytest.mark.slow
def test_a_failed_reconstruct_and_regions_leave_nothing(capture, tmp_path):
    # reconstruct into a folder that cannot be renamed into place: the parent is read-only
    # for the rename only after the work, so use a target whose parent is a file instead
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    r = subprocess.run(
        [str(FACEWASH), "reconstruct", str(capture), "--out", str(blocker / "recon")],
        capture_output=True,
        text=True,
        env=ENV,
    )
    assert r.returncode == 2 and str(blocker) in r.stderr
    assert blocker.read_text() == "not a folder" and _debris(tmp_path) == []
    recon = tmp_path / "recon"
    r = subprocess.run(
        [str(FACEWASH), "reconstruct", str(capture), "--out", str(recon)],
        capture_output=True,
        text=True,
        env=ENV,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    before = sorted(p.name for p in recon.iterdir())
    r = subprocess.run([str(FACEWASH), "regions", str(recon)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (recon / "regions.json").is_file()
    # a second run would replace regions.json: refused, and the folder is as it was
    after = sorted(p.name for p in recon.iterdir())
    doc = (recon / "regions.json").read_bytes()
    r = subprocess.run([str(FACEWASH), "regions", str(recon)], capture_output=True, text=True)
    assert r.returncode == 2 and "exists); choose an empty --out folder" in r.stderr
    assert sorted(p.name for p in recon.iterdir()) == after and set(before) < set(after)
    assert (recon / "regions.json").read_bytes() == doc
    assert _debris(tmp_path) == []
