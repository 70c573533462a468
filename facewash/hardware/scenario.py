"""``facewash execute --scenario FILE.yaml``: an execution described as data.

The file is loaded with pydrake's ``yaml_load_typed`` into :class:`ExecuteScenario`, strictly:
a key the schema does not know is refused with its name, a value of the wrong type with the
field's name. Flags given on the command line override the file. Example::

    plan: demo_out/plan
    arm: 127.0.0.1:8080
    regions: [forehead]
    move: true
    period: 0.01
    allow_model: B          # the plan (made for an RM65-6F) re-targeted to an RM65-B
    approach_speed: 10

(No ``from __future__ import annotations`` here: pydrake's YAML reads the field types.)
"""

import argparse
import dataclasses
from pathlib import Path

from facewash.config import split_names
from facewash.hardware.execute_config import ExecuteConfig

__all__ = [
    "ScenarioError",
    "ExecuteScenario",
    "load_scenario",
    "save_scenario",
    "scenario_from_cli",
]


class ScenarioError(ValueError):
    """A scenario file or the flags that override it are bad; names the file and field."""


@dataclasses.dataclass
class ExecuteScenario:
    """One execution (units: s, %, rad, m)."""

    # the plan folder (``facewash plan --out``)
    plan: str = ""
    # HOST:PORT of the arm controller (or of ``facewash arm-sim``)
    arm: str = ""
    # cleaning regions to run, in order (None: all of a valid plan)
    regions: list[str] | None = None
    # stream the whole-face session (plan.json session, session.csv) as one trajectory
    session: bool = False
    # really move the arm (False: a dry run, checks only)
    move: bool = False
    # movej_canfd frame period, s (<= 0.01 high-follow, <= 0.02 low-follow)
    period: float = 0.01
    # [HOST:]PORT of the 3rd-gen UDP state push to track with (None: poll over TCP)
    udp_push: str | None = None
    # "B" or "6F": run a plan made for the RM65-6F on that arm, re-targeted and re-verified
    allow_model: str | None = None
    # the user's explicit step: clear a latched arm error before moving
    clear_error: bool = False
    # refuse a plan without plan.sha256
    require_digest: bool = True
    # movej speed ratio (%) of the approach to each region
    approach_speed: float = 10.0
    # bound on every reply, s
    reply_timeout: float = 2.0
    # link/housing/camera-to-head clearance of every movej between regions, m
    transfer_clearance: float = 0.010
    # minimum time between state queries, s (2nd-gen rule: 20 ms)
    state_spacing: float = 0.020

    def execute_config(self) -> ExecuteConfig:
        """The :class:`ExecuteConfig` of this scenario."""
        kw = {
            k: getattr(self, k)
            for k in (
                "period", "allow_model", "clear_error", "require_digest", "approach_speed",
                "reply_timeout", "transfer_clearance", "state_spacing",
            )
        }  # fmt: skip
        kw["follow"] = self.period <= 0.01
        if self.udp_push:
            kw["udp_push_host"], kw["udp_push_port"] = _udp_push(self.udp_push)
        return ExecuteConfig(**kw)


def _udp_push(text: str) -> tuple[str, int]:
    host, _, port_s = str(text).rpartition(":")
    try:
        port = int(port_s)
    except ValueError:
        raise ScenarioError(f"--udp-push (udp_push) {text!r}: PORT must be an integer") from None
    if not 0 <= port < 65536:
        raise ScenarioError(
            f"--udp-push (udp_push) {text!r}: PORT out of range (0 = any free port)"
        )
    return host or "127.0.0.1", port


def load_scenario(path: Path) -> ExecuteScenario:
    """Read a scenario file strictly (unknown keys and wrong types are refused, naming them)."""
    from pydrake.common.yaml import yaml_load_typed

    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: scenario file does not exist")
    try:
        return yaml_load_typed(schema=ExecuteScenario, filename=str(path))
    except (RuntimeError, ValueError, TypeError) as e:
        raise ScenarioError(f"{path}: {e}") from e


def save_scenario(sc: ExecuteScenario, path: Path) -> Path:
    """Write ``sc`` as a scenario file that :func:`load_scenario` reads back equal (execute
    writes the effective scenario of every run beside its session log)."""
    from pydrake.common.yaml import yaml_dump_typed

    path = Path(path)
    yaml_dump_typed(sc, filename=str(path))
    return path


def scenario_from_cli(args: argparse.Namespace) -> ExecuteScenario:
    """The scenario of ``--scenario`` (or the defaults) with every given flag applied."""
    path = getattr(args, "scenario", None)
    sc = load_scenario(path) if path else ExecuteScenario()
    over = {
        "plan": str(args.plan) if getattr(args, "plan", None) else None,
        "arm": getattr(args, "arm", None),
        "regions": split_names(getattr(args, "regions", None), "--regions"),
        "move": True if getattr(args, "move", False) else None,
        "period": getattr(args, "period", None),
        "udp_push": getattr(args, "udp_push", None),
        "allow_model": getattr(args, "allow_model", None),
        "clear_error": True if getattr(args, "clear_error", False) else None,
        "session": True if getattr(args, "session", False) else None,
    }
    sc = dataclasses.replace(sc, **{k: v for k, v in over.items() if v is not None})
    if not sc.plan:
        raise ScenarioError("execute: no plan folder (give PLAN or 'plan:' in --scenario)")
    if not sc.arm:
        raise ScenarioError("execute: no arm (give --arm HOST:PORT or 'arm:' in --scenario)")
    if sc.session and sc.regions is not None:
        raise ScenarioError("--session runs the whole session: give no --regions with it")
    if sc.period is None or not (sc.period > 0):  # 0 is refused, never taken as the default
        raise ScenarioError(f"--period {sc.period!r}: a period > 0 s (0.002..0.02)")
    return sc
