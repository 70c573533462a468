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
