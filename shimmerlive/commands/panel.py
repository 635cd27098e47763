"""``shimmerlive panel``: the control panel on its own (units chosen in it)."""

from __future__ import annotations

import argparse
import os
import sys

from shimmerlive.commands._input_options import add_preset_option, add_session_record_options
from shimmerlive.errors import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "panel",
        help="the control panel: connect, stream, record, calibrate, session labels",
        description="Opens the control panel. Choose a serial port (likely Shimmers are marked) "
        "or a simulated unit, a recording file, then start streaming; set session labels and "
        "check the standing baseline while it runs.",
    )
    p.add_argument(
        "--simulate",
        nargs="?",
        const="demo",
        metavar="SCENARIO",
        help="preselect a simulated unit serving SCENARIO (default: demo)",
    )
    p.add_argument(
        "--port",
        action="append",
        default=[],
        metavar="[LABEL=]PORT",
        help="preselect a unit, e.g. right=/dev/rfcomm0 or COM5 (repeat for several units)",
    )
    p.add_argument("--speed", type=float, default=1.0, help="simulated unit's speed (1 = real)")
    p.add_argument(
        "--protocol",
        metavar="NAME|FILE",
        help="the protocol to run: thesis (the default), free (typed labels) or a .toml file; "
        "with --simulate and no --protocol the scenario labels its own walks; with --simulate "
        "and a protocol, the protocol's steps follow the simulated walks",
    )
    add_session_record_options(p)
    p.add_argument(
        "--record",
        metavar="FILE.mcap",
        help="recording file of the first run (default: named after the session, "
        "date_time_protocol-subject-placement.mcap, in the working folder); untick 'Record' "
        "in the panel for none",
    )
    p.add_argument("--save", metavar="FILE.rrd", help="also write a Rerun recording of each run")
    p.add_argument("--report", metavar="FILE.json", help="write each run's report (JSON)")
    p.add_argument("--csv", metavar="FILE.csv", help="write each run's strides (CSV)")
    p.add_argument(
        "--walks-csv", metavar="FILE.csv", help="write each run's walk rows and verdicts (CSV)"
    )
    add_preset_option(p)
    p.add_argument(
        "--lsl",
        action="store_true",
        help="tick 'Stream to LSL': LSL outlets for every run, and markers from other LSL "
        "streams as session labels (docs/lsl.md)",
    )
    p.add_argument("--start", action="store_true", help="start streaming at once")
    p.add_argument(
        "--screenshot",
        metavar="FILE.png",
        help="start streaming, save a picture of the panel after --screenshot-after s, exit",
    )
    p.add_argument(
        "--screenshot-after",
        type=float,
        default=8.0,
        metavar="S",
        help="seconds of streaming before the --screenshot picture (default 8)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from shimmerlive.sinks.viewer import has_display

    if not (has_display() or os.environ.get("QT_QPA_PLATFORM")):
        raise UsageError(
            "the panel needs a display (none found: DISPLAY/WAYLAND_DISPLAY unset); "
            "use `shimmerlive live --headless` instead, or set QT_QPA_PLATFORM=offscreen"
        )
    if not args.speed > 0:
        raise UsageError("--speed must be positive (1 = real time)")
    if args.simulate and args.port:
        raise UsageError("choose --port or --simulate, not both")
    from shimmerlive.cockpit.protocol import Protocol
    from shimmerlive.cockpit.session_record import SessionRecord
    from shimmerlive.compose import parse_ports
    from shimmerlive.ui import SessionChoice, run_panel
    from shimmerlive.ui.session import next_free_path

    _check_outputs(args)
    ports = parse_ports(args.port)
    # a simulated scenario labels its own walks unless a protocol with steps is asked for
    # (`--protocol free` has none: the demo's walk lost its name and target with it)
    default_protocol = "free" if args.simulate and not args.protocol else "thesis"
    protocol = Protocol.load(args.protocol or default_protocol)  # a bad file stops here
    scenario_labels = bool(args.simulate) and not protocol.steps
    record = SessionRecord(
        subject=args.subject, name=args.session, operator=args.operator, notes=args.notes,
        protocol=protocol.name,
    )  # fmt: skip
    base = SessionChoice(
        ports=ports,
        simulate=args.simulate,
        scenario_labels=scenario_labels,
        speed=args.speed,
        record_path=args.record or next_free_path("session.mcap"),
        rrd_path=args.save,
        report_path=args.report,
        csv_path=args.csv,
        walks_csv_path=args.walks_csv,
        preset=args.preset,
        viewer=has_display() and args.screenshot is None,
        lsl=args.lsl,
    )
    run = run_panel(
        base,
        autostart=args.start or args.screenshot is not None,
        screenshot_path=args.screenshot,
        screenshot_after_s=args.screenshot_after,
        session=record,
        protocol=args.protocol or default_protocol,
        auto_name=args.record is None,
        follow_scenario=bool(args.simulate and args.protocol),
    )
    if run.results is not None:
        from shimmerlive.sinks.report_sinks import session_table

        print(session_table(run.results, run.summaries))  # noqa: T201
    if run.written:
        print(f"shimmerlive: wrote {', '.join(run.written)}", file=sys.stderr)  # noqa: T201
    if run.error:
        print(f"shimmerlive: error: {run.error}", file=sys.stderr)  # noqa: T201
    return run.exit_code


def _check_outputs(args: argparse.Namespace) -> None:
    """The files named on the command line, checked before the window opens (exit 2), as
    every command checks its outputs; the panel checks the names typed in it itself."""
    from shimmerlive.commands._run import check_output_names
    from shimmerlive.pipeline.run import check_outputs

    check_output_names(args)
    if not args.screenshot_after >= 0:
        raise UsageError("--screenshot-after must be a number of seconds, 0 or more")
    if args.screenshot is not None and not args.screenshot.lower().endswith(".png"):
        raise UsageError(
            f"--screenshot {args.screenshot}: the picture is a PNG file: end it in .png"
        )
    named = [
        p
        for p in (args.record, args.save, args.report, args.csv, args.walks_csv, args.screenshot)
        if p
    ]
    for path in named:
        if os.path.exists(path) and not os.path.isdir(path):
            raise UsageError(f"{path}: exists and is kept; choose another name")
    check_outputs(named)
