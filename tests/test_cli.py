"""The CLI parses every documented sub-command."""

import subprocess
import sys

import pytest

from facewash.cli import build_parser

COMMANDS = ["demo", "simulate", "reconstruct", "regions", "plan", "arm-sim", "execute", "acquire"]


@pytest.mark.parametrize("cmd", COMMANDS)
def test_subcommand_help(cmd: str) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "facewash.cli", cmd, "--help"], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    assert cmd in out.stdout


def test_parser_requires_command() -> None:
    with pytest.raises(SystemExit):
        build_parser().parse_args([])


def test_plan_workers_must_be_a_positive_integer(tmp_path) -> None:
    """--workers 0 / 'two' is refused by the parser (exit 2) before any work or file."""
    for bad in ("0", "two"):
        out = subprocess.run(
            [
                sys.executable,
                "-m",
                "facewash.cli",
                "plan",
                str(tmp_path / "cap"),
                "--out",
                str(tmp_path / "plan"),
                "--workers",
                bad,
            ],
            capture_output=True,
            text=True,
        )
        assert out.returncode == 2
        assert "--workers" in out.stderr
        assert not (tmp_path / "plan").exists()
    args = build_parser().parse_args(["plan", "cap", "--out", "p", "--workers", "1"])
    assert args.workers == 1
