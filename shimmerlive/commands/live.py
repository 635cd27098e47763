"""``shimmerlive live``: live acquisition from Shimmer3 units (or an emulated one)."""

from __future__ import annotations

import argparse
import contextlib
import sys
from typing import Any

from shimmerlive.errors import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "live",
        help="live acquisition and analysis from one or more Shimmer3 units",
        description="Streams from Shimmer3 units (or, with --simulate, from an emulated unit "
        "speaking the real protocol on a pseudo-terminal) through the live pipeline.",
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
        "--record", metavar="FILE.mcap", help="record the session (an existing file is kept)"
    )
    p.add_argument(
        "--overwrite", action="store_true", help="let --record replace an existing recording"
    )
    p.add_argument("--save", metavar="FILE.rrd", help="write a Rerun recording")
    p.add_argument("--report", metavar="OUT.json", help="write the report JSON at the end")
    p.add_argument("--csv", metavar="OUT.csv", help="write the per-stride table at the end")
    p.add_argument("--headless", action="store_true", help="no viewer: files only")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S s of sensor time")
    p.add_argument("--label", metavar="TEXT", help="session label in force from the start")
    p.add_argument("--speed", type=float, default=1.0, help="emulated unit's speed (--simulate)")
    p.add_argument("--seed", type=int, help="seed of the simulated walk (--simulate)")
    p.add_argument("--faults", metavar="SPEC", help="fault injection of the emulated unit")
    p.add_argument("--preset", choices=("default", "thesis"), default="default")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from shimmerlive.commands._live import LiveOutputs, emulated_unit, parse_port, run_live
    from shimmerlive.commands._summary import walk_table
    from shimmerlive.records import Label
    from shimmerlive.ui.session import refuse_existing_recording

    if args.duration is not None and not args.duration > 0:
        raise UsageError("--duration must be a positive number of seconds")
    if not args.speed > 0:
        raise UsageError("--speed must be positive (1 = real time)")
    from shimmerlive.sinks.viewer import has_display

    headless = args.headless or not has_display()
    if args.record:
        refuse_existing_recording(args.record, overwrite=args.overwrite)
    outputs = LiveOutputs(
        record_path=args.record,
        rrd_path=args.save,
        report_path=args.report,
        csv_path=args.csv,
        viewer=not headless,
    )
    labels = [Label(args.label, 0.0)] if args.label else []
    ports: list[tuple[str, str]] = (
        [] if args.simulate else [parse_port(spec, i) for i, spec in enumerate(args.port)]
    )
    if len({lab for lab, _ in ports}) != len(ports):
        raise UsageError("two --port options have the same label; give each LABEL=PORT")
    if not headless:
        return _run_in_panel(args, tuple(ports), labels)
    with contextlib.ExitStack() as stack:
        if args.simulate:
            unit = stack.enter_context(
                emulated_unit(args.simulate, speed=args.speed, seed=args.seed, faults=args.faults)
            )
            ports = [(unit.label, unit.port)]
            duration = (
                unit.duration_s if args.duration is None else min(args.duration, unit.duration_s)
            )
            results = run_live(
                ports,
                outputs=outputs,
                preset=args.preset,
                rate_hz=args.rate,
                duration_s=duration,
                labels=labels or unit.labels,
                placement={unit.label: (unit.placement, unit.side)},
                truth=unit.truth,
                metadata={"scenario": args.simulate, "emulated": "true"},
            )
        else:
            results = run_live(
                ports,
                outputs=outputs,
                preset=args.preset,
                rate_hz=args.rate,
                duration_s=args.duration,
                labels=labels,
            )
    print(walk_table(results))  # noqa: T201
    return 0


def _run_in_panel(
    args: argparse.Namespace, ports: tuple[tuple[str, str], ...], labels: list[Any]
) -> int:
    """With a display: the control panel runs the session (it starts at once)."""
    from shimmerlive.commands._summary import walk_table
    from shimmerlive.ui import SessionChoice, run_panel

    run = run_panel(
        SessionChoice(
            ports=ports,
            simulate=args.simulate,
            speed=args.speed,
            seed=args.seed,
            faults=args.faults,
            scenario_labels=not args.label,
            rate_hz=args.rate,
            record_path=args.record,
            overwrite=args.overwrite,
            rrd_path=args.save,
            report_path=args.report,
            csv_path=args.csv,
            viewer=True,
            preset=args.preset,
            duration_s=args.duration,
            labels=tuple(labels),
            metadata={"scenario": args.simulate, "emulated": "true"} if args.simulate else {},
        ),
        autostart=True,
    )
    if run.error:
        print(f"shimmerlive: error: {run.error}", file=sys.stderr)  # noqa: T201
    if run.results is not None:
        print(walk_table(run.results))  # noqa: T201
    return run.exit_code
