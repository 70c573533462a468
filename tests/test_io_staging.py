"""facewash.io.staging: an output folder appears whole or not at all."""

from __future__ import annotations

import errno
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from facewash.io.staging import PARTIAL_TAG, OutputExistsError, StagingError, staged_dir


def _leftovers(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if PARTIAL_TAG in p.name)


def test_complete_block_renames_into_place(tmp_path: Path) -> None:
    out = tmp_path / "a" / "plan"
    with staged_dir(out, "plan") as tmp:
        assert tmp.parent == out.parent and tmp.is_dir() and not out.exists()
        (tmp / "sub").mkdir()
        (tmp / "sub" / "x.txt").write_text("x")
    assert (out / "sub" / "x.txt").read_text() == "x"
    assert _leftovers(out.parent) == []


def test_empty_target_folder_is_replaced(tmp_path: Path) -> None:
    out = tmp_path / "plan"
    out.mkdir()
    with staged_dir(out) as tmp:
        (tmp / "f").write_text("1")
    assert [p.name for p in out.iterdir()] == ["f"]


def test_failure_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "plan"
    with pytest.raises(RuntimeError, match="boom"):
        with staged_dir(out) as tmp:
            for i in range(33):
                (tmp / f"{i}.csv").write_text("t\n")
            raise RuntimeError("boom")
    assert not out.exists() and _leftovers(tmp_path) == []


def test_non_empty_target_refused_and_kept(tmp_path: Path) -> None:
    out = tmp_path / "plan"
    out.mkdir()
    (out / "mine.txt").write_text("user data")
    with pytest.raises(OutputExistsError, match=r"plan.*not empty"):
        with staged_dir(out, "plan"):
            pytest.fail("the block must not run")
    assert (out / "mine.txt").read_text() == "user data"
    (tmp_path / "file").write_text("f")
    with pytest.raises(OutputExistsError, match="not a folder"):
        with staged_dir(tmp_path / "file"):
            pass
    assert _leftovers(tmp_path) == []


def test_target_filled_meanwhile_is_not_overwritten(tmp_path: Path) -> None:
    out = tmp_path / "plan"
    with pytest.raises(StagingError, match=str(out)):
        with staged_dir(out) as tmp:
            (tmp / "ours").write_text("1")
            out.mkdir()
            (out / "theirs").write_text("2")
    assert [p.name for p in out.iterdir()] == ["theirs"]
    assert _leftovers(tmp_path) == []


def test_disk_error_names_the_path(tmp_path: Path) -> None:
    # a parent that is a file: the kernel refuses the folder (ENOTDIR/EEXIST)
    (tmp_path / "blocker").write_text("")
    with pytest.raises(StagingError, match=str(tmp_path / "blocker")):
        with staged_dir(tmp_path / "blocker" / "plan"):
            pass
    # a full disk inside the block (a real ENOSPC from /dev/full): error without a filename
    out = tmp_path / "plan"
    with pytest.raises(StagingError) as info:
        with staged_dir(out, "plan"):
            with open("/dev/full", "wb", buffering=0) as f:
                f.write(b"x" * 4096)
    assert str(out) in str(info.value) and "No space left" in str(info.value)
    assert isinstance(info.value.__cause__, OSError)
    assert info.value.__cause__.errno == errno.ENOSPC
    assert not out.exists() and _leftovers(tmp_path) == []


def test_ctrl_c_leaves_nothing(tmp_path: Path) -> None:
    """A real SIGINT to a child process half-way through writing."""
    out = tmp_path / "plan"
    ready = tmp_path / "ready"
    code = textwrap.dedent(
        f"""
        import time, pathlib
        from facewash.io.staging import staged_dir
        with staged_dir(pathlib.Path({str(out)!r})) as tmp:
            for i in range(5):
                (tmp / f"{{i}}.csv").write_text("t")
            pathlib.Path({str(ready)!r}).write_text("1")
            time.sleep(60)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE)
    try:
        for _ in range(600):
            if ready.exists() or proc.poll() is not None:
                break
            subprocess.run(["sleep", "0.05"], check=True)
        assert ready.exists(), proc.stderr.read() if proc.stderr else ""
        proc.send_signal(signal.SIGINT)
        err = proc.communicate(timeout=30)[1].decode()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "KeyboardInterrupt" in err
    assert not out.exists() and _leftovers(tmp_path) == []
