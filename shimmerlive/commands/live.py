"""``shimmerlive live``: live acquisition from Shimmer3 units (or an emulated one)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from shimmerlive.errors import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "live",
        help="live acquisition and analysis from one or more Shimmer3 units",
        description="Streams from Shimmer3 units (or, with --simulate, from an emulated unit "
        "speaking the real protocol on a pseudo-terminal) through the live pipeline. Ctrl-C "
        "or SIGTERM ends the session; every output is written whichever way it ends.",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--port",
        action="append",
        metavar="[LABEL=]PORT",
        help="serial port of a unit, e.g. right=/dev/rfcomm0 (repeat for several units)",
    )
    src.add_argument(
        "--simulate",
        nargs="?",
        const="demo",
        metavar="SCENARIO",
        help="stream a simulated scenario from an emulated unit (default: demo)",
    )
    p.add_argument("--rate", type=float, metavar="HZ", help="sampling rate to set")
    p.add_argument(
        "--placement",
        action="append",
        metavar="[LABEL=]ankle|foot",
        help="where the units sit: ankle or foot for all, or LABEL=ankle per unit (repeat); "
        "stored in the recording",
    )
    p.add_argument(
        "--keep-config",
        action="store_true",
        help="keep the unit's own sensor setup (default: set it up for gait: wide-range "
        "accelerometer ±16 g and gyroscope ±2000 deg/s beside the low-noise accelerometer)",
    )
    p.add_argument("--record", metavar="FILE.mcap", help="record the session")
    p.add_argument("--save", metavar="FILE.rrd", help="write a Rerun recording")
    p.add_argument("--report", metavar="OUT.json", help="write the report JSON at the end")
    p.add_argument("--csv", metavar="OUT.csv", help="write the per-stride table at the end")
    p.add_argument(
        "--overwrite", action="store_true", help="let the outputs replace existing files"
    )
    p.add_argument("--headless", action="store_true", help="no viewer: files only")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S s of sensor time")
    p.add_argument("--label", metavar="TEXT", help="session label in force from the start")
    p.add_argument("--speed", type=float, default=1.0, help="emulated unit's speed (--simulate)")
    p.add_argument("--seed", type=int, help="seed of the simulated walk (--simulate)")
    p.add_argument("--faults", metavar="SPEC", help="fault injection of the emulated unit")
    p.add_argument(
        "--reconnect-for",
        type=float,
        default=60.0,
        metavar="S",
        help="after a hang-up or a stall, try to reconnect this long before the unit counts as "
        "lost (default 60)",
    )
    p.add_argument("--preset", choices=("default", "thesis"), default="default")
    p.add_argument(
        "--lsl",
        action="store_true",
        help="stream to the Lab Streaming Layer (IMU per unit, Gait, Markers) and take markers "
        "from other LSL streams as session labels (docs/lsl.md)",
    )
    p.add_argument(
        "--lsl-scope",
        choices=("machine", "lab"),
        default="machine",
        help="machine: LSL on this computer only (default); lab: open to the lab network",
    )
    p.set_defaults(func=run)


def options_from_args(args: argparse.Namespace, *, headless: bool) -> Any:
    """The run the command line asks for."""
    from shimmerlive.compose import RunOptions, parse_placement, parse_port, wall_clock_label

    if args.duration is not None and not (0 < args.duration < float("inf")):
        raise UsageError("--duration must be a positive number of seconds")
    ports = () if args.simulate else tuple(parse_port(spec, i) for i, spec in enumerate(args.port))
    if len({lab for lab, _ in ports}) != len(ports):
        raise UsageError("two --port options have the same label; give each LABEL=PORT")
    labels = (wall_clock_label(args.label),) if args.label else ()
    metadata = {"scenario": args.simulate, "emulated": "true"} if args.simulate else {}
    return RunOptions(
        ports=ports,
        simulate=args.simulate,
        speed=args.speed,
        seed=args.seed,
        faults=args.faults,
        scenario_labels=not args.label,
        rate_hz=args.rate,
        duration_s=args.duration,
        placement=parse_placement(args.placement),
        keep_config=args.keep_config,
        reconnect_for_s=args.reconnect_for,
        preset=args.preset,
        labels=labels,
        metadata=metadata,
        record_path=args.record,
        rrd_path=args.save,
        report_path=args.report,
        csv_path=args.csv,
        viewer=not headless,
        overwrite=args.overwrite,
        table=sys.stdout if headless else None,
        lsl=args.lsl,
        lsl_scope=args.lsl_scope,
    )


def run(args: argparse.Namespace) -> int:
    from shimmerlive.commands._run import execute
    from shimmerlive.commands._terminal import TerminalStatus
    from shimmerlive.compose import build_live_run
    from shimmerlive.sinks.viewer import has_display

    headless = args.headless or not has_display()
    options = options_from_args(args, headless=headless)
    if not headless:
        return _run_in_panel(options)
    run = build_live_run(options, application="live")
    terminal = TerminalStatus(sys.stderr)
    end = execute(run, on_started=terminal.started, on_tick=terminal.tick)
    return end.exit_code


def _run_in_panel(options: Any) -> int:
    """With a display: the control panel runs the session (it starts at once)."""
    from shimmerlive.report import walk_table
    from shimmerlive.ui import run_panel

    result = run_panel(options, autostart=True)
    if result.error:
        print(f"shimmerlive: error: {result.error}", file=sys.stderr)  # noqa: T201
    if result.results is not None:
        print(walk_table(result.results))  # noqa: T201
    return result.exit_code
