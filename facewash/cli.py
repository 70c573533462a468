"""``facewash`` command line: a thin layer over the library.

Each sub-command parses its arguments and calls one library function; imports are lazy so
``facewash --help`` is fast. Each ``_cmd_*`` function belongs to the stage it calls.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


class CliError(Exception):
    """An error to report to the user as one clear line (exit code 2)."""


def _positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be at least 1")
    return value


def _add_config_options(p: argparse.ArgumentParser) -> None:
    """``--config FILE`` and ``--set KEY=VALUE`` (repeatable) of the stage commands."""
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        help="YAML file of settings (sections reconstruction, regions, planning), or a "
        "plan.json to plan with the configuration it was planned with",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one setting, e.g. planning.timing.qd_scale=0.4 (repeatable)",
    )


# --------------------------------------------------------------------------- demo (viz)
def _add_demo(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="simulate -> plan -> report on the built-in head")
    p.add_argument("--out", type=Path, default=Path("demo_out"), help="output folder")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frames", type=int, default=None, help="frames in the surround capture")
    p.set_defaults(func=_cmd_demo)


def _cmd_demo(args: argparse.Namespace) -> int:
    from facewash.viz.demo import run_demo

    return run_demo(out_dir=args.out, seed=args.seed, n_frames=args.frames)


# --------------------------------------------------------------------------- simulate (sim)
def _add_simulate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="simulate a surround capture of the built-in head")
    p.add_argument("--out", type=Path, required=True, help="capture folder to write")
    p.add_argument(
        "--head-pose",
        type=str,
        default=None,
        help="x,y,z[,yaw_deg[,pitch_deg]] of the head centre in the base frame (m, deg)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frames", type=int, default=None, help="number of frames (default ~60)")
    p.add_argument(
        "--noise",
        type=str,
        default="d435",
        help="depth noise: 'd435' (default), 'none', or a scale factor such as 2.0",
    )
    p.add_argument(
        "--bag", action="store_true", help="also write a RealSense recording (recording.db3)"
    )
    p.add_argument(
        "--deform", type=float, default=0.0, help="head shape deformation (0 = none, ~1 = 4 mm)"
    )
    p.add_argument("--photo", type=Path, default=None, help="face photo for the head texture")
    p.set_defaults(func=_cmd_simulate)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from facewash.sim.simulate import simulate_from_cli

    return simulate_from_cli(args)


# --------------------------------------------------------------------------- reconstruct
def _add_reconstruct(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("reconstruct", help="fused face cloud and 3D landmarks from a capture")
    p.add_argument("capture", type=Path)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument(
        "--registration",
        choices=["model", "chain", "arm"],
        default=None,
        help="frame-to-model ICP (default), the method's frame-to-frame chain, or arm poses "
        "only (overrides the config's reconstruction.registration.method)",
    )
    _add_config_options(p)
    p.set_defaults(func=_cmd_reconstruct)


def _cmd_reconstruct(args: argparse.Namespace) -> int:
    from facewash.perception.pipeline import reconstruct_from_cli

    return reconstruct_from_cli(args)


# --------------------------------------------------------------------------- regions
def _add_regions(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("regions", help="anatomical and cleaning regions from a reconstruction")
    p.add_argument("recon", type=Path, help="folder written by 'facewash reconstruct'")
    p.add_argument("--out", type=Path, default=None, help="default: the recon folder")
    _add_config_options(p)
    p.set_defaults(func=_cmd_regions)


def _cmd_regions(args: argparse.Namespace) -> int:
    from facewash.regions.pipeline import regions_from_cli

    return regions_from_cli(args)


# --------------------------------------------------------------------------- plan
def _add_plan(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan", help="all three layers: capture -> plan directory")
    p.add_argument("capture", type=Path)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--method", choices=["ours", "paper"], default="ours")
    p.add_argument("--regions", type=str, default=None, help="comma-separated cleaning regions")
    p.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        help="region planning processes (default: one per CPU; 1 = in this process)",
    )
    _add_config_options(p)
    p.set_defaults(func=_cmd_plan)


def _cmd_plan(args: argparse.Namespace) -> int:
    """Plan with the effective config (defaults <- --config <- --set); print the summary;
    0 when every planned region is valid, 1 when the plan was written but is invalid."""
    from facewash.config import load_config, split_names
    from facewash.planning.pipeline import plan
    from facewash.viz.tables import summary_table

    cfg = load_config(args.config, args.set)
    result = plan(
        args.capture,
        args.out,
        cfg.planning,
        method=args.method,
        regions=split_names(args.regions, "--regions"),
        workers=args.workers,
        recon_config=cfg.reconstruction,
        region_config=cfg.regions,
    )
    print(summary_table(result))
    print(f"plan written to {result.out_dir}")
    return 0 if result.valid else 1


# --------------------------------------------------------------------------- hardware
def _add_arm_sim(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("arm-sim", help="RM65 JSON protocol simulator on 127.0.0.1")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8080)
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        help="fault injection (repeatable): drop=N, delay=T[@command], latency=T[@command], "
        "error=command:CODE, estop=T[:CODE], hang[=command], offset=RAD[@T], garbage[=command]",
    )
    p.add_argument(
        "--model",
        choices=["6F", "B"],
        default="6F",
        help="the simulated arm: RM65-6F (d6 172.5 mm) or RM65-B (d6 144 mm); sets the "
        "kinematics, Product_version and get_DH_data",
    )
    p.add_argument(
        "--generation",
        type=int,
        choices=[2, 3],
        default=3,
        help="controller generation to emulate (default 3: get_arm_software_info, get_DH_data, "
        "UDP push, err arrays, no canfd reply; 2: get_arm_software_version, arm_err/sys_err, "
        "a joint_state reply per canfd frame, no UDP push)",
    )
    p.add_argument(
        "--command-keyed",
        action="store_true",
        help="answer get_arm_power_state with a 'command' key (4th-generation controllers)",
    )
    p.add_argument(
        "--log", type=Path, default=None, help="write every message in and out (JSON lines)"
    )
    p.add_argument(
        "--speed-factor", type=float, default=1.0, help="planned moves run this much faster"
    )
    p.add_argument(
        "--error-shape",
        choices=["arm_err", "err", "err_array"],
        default=None,
        help="error fields of current_arm_state and the UDP push (old arm_err+sys_err, scalar "
        "err, array err; default: err_array on generation 3, arm_err on 2)",
    )
    p.add_argument(
        "--q0",
        type=str,
        default=None,
        help="initial joint angles, 6 comma-separated degrees (default 0,-20,100,0,70,0)",
    )
    p.add_argument(
        "--allow-remote",
        action="store_true",
        help="allow a --host other than a loopback address (off: 127.0.0.1 only)",
    )
    p.set_defaults(func=_cmd_arm_sim)


def _cmd_arm_sim(args: argparse.Namespace) -> int:
    from facewash.hardware.arm_sim import arm_sim_from_cli

    return arm_sim_from_cli(args)


def _add_execute(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("execute", help="execute a plan on the arm (dry run by default)")
    p.add_argument("plan", type=Path, nargs="?", default=None, help="the plan folder")
    p.add_argument("--arm", default=None, help="HOST:PORT of the arm controller")
    p.add_argument(
        "--scenario",
        type=Path,
        default=None,
        help="an execution described in YAML (plan, arm, regions, move, period, ...; "
        "facewash.hardware.scenario); the flags given here override it",
    )
    p.add_argument("--regions", type=str, default=None, help="comma-separated cleaning regions")
    p.add_argument("--move", action="store_true", help="really move the arm (default: dry run)")
    p.add_argument(
        "--session",
        action="store_true",
        help="stream the whole-face session (session.csv) as one trajectory",
    )
    p.add_argument(
        "--period",
        type=float,
        default=None,
        help="movej_canfd period in s (<= 0.01 high-follow, <= 0.02 low-follow; default 0.01)",
    )
    p.add_argument(
        "--udp-push",
        type=str,
        default=None,
        metavar="[HOST:]PORT",
        help="track with the controller's UDP state push to this host address and port "
        "(3rd-gen controllers; default: poll over TCP)",
    )
    p.add_argument(
        "--allow-model",
        choices=["6F", "B"],
        default=None,
        help="run a plan made for the RM65-6F on this arm model: its trajectories are "
        "re-targeted to the arm's kinematics and re-verified, or refused",
    )
    p.add_argument(
        "--clear-error",
        action="store_true",
        help="with --move: clear a latched arm error (clear_system_err) before moving "
        "(default: an arm reporting an error is refused)",
    )
    p.set_defaults(func=_cmd_execute)


def _cmd_execute(args: argparse.Namespace) -> int:
    from facewash.hardware.execute import execute_from_cli

    return execute_from_cli(args)


def _add_acquire(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("acquire", help="real surround acquisition into a capture folder")
    p.add_argument("--arm", required=True, help="HOST:PORT of the arm controller")
    p.add_argument(
        "--camera",
        default="realsense",
        help="'realsense' (live D435) or a recording (.bag, or .db3 from librealsense >= 2.57)",
    )
    p.add_argument("--out", type=Path, required=True)
    p.add_argument(
        "--head-pose",
        type=str,
        default=None,
        help="x,y,z[,yaw_deg[,pitch_deg]] of the head centre in the base frame (m, deg)",
    )
    p.add_argument("--frames", type=int, default=None, help="frames to record (default ~60)")
    p.add_argument("--move", action="store_true", help="really move the arm (default: dry run)")
    p.set_defaults(func=_cmd_acquire)


def _cmd_acquire(args: argparse.Namespace) -> int:
    from facewash.hardware.acquire import acquire_from_cli

    return acquire_from_cli(args)


# --------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``facewash`` command."""
    from facewash import __version__

    parser = argparse.ArgumentParser(prog="facewash", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"facewash {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in (
        _add_demo,
        _add_simulate,
        _add_reconstruct,
        _add_regions,
        _add_plan,
        _add_arm_sim,
        _add_execute,
        _add_acquire,
    ):
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``facewash`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CliError as e:
        print(f"facewash {args.command}: error: {e}", file=sys.stderr)
        return 2
    except (OSError, ValueError) as e:
        # Bad input (missing/invalid files, a non-empty output folder, an unreachable arm):
        # one clear line naming the file or field, no traceback, nothing overwritten.
        print(f"facewash {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"facewash {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
