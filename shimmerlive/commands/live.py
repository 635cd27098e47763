"""``shimmerlive live``: live acquisition from Shimmer3 units (or an emulated one)."""

from __future__ import annotations

import argparse
import logging
import sys
from typing import Any

from shimmerlive.commands._input_options import add_preset_option, add_session_record_options
from shimmerlive.errors import ShimmerliveError, UsageError


class _OneSimulate(argparse.Action):
    """``--simulate`` given twice is refused: one emulated unit streams (the second had been
    dropped without a word by a user after two simulated feet)."""

    def __call__(self, parser: Any, namespace: Any, values: Any, option: Any = None) -> None:
        if getattr(namespace, self.dest, None) is not None:
            parser.error(
                "--simulate is given twice: it streams one emulated unit; for two, run "
                "`shimmerlive emulate --scenario demo --side left --link L` and the same with "
                "`--side right --link R`, then give --port left=L --port right=R"
            )
        setattr(namespace, self.dest, values)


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
        action=_OneSimulate,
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
    p.add_argument(
        "--headless",
        action="store_true",
        help="no panel, no viewer: files and the terminal only (without --headless, live opens "
        "the control panel when there is a display, which runs the session and stays open, "
        "showing its results, until it is closed; with no display it runs headless)",
    )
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
    add_preset_option(p)
    session = p.add_argument_group("protocol and session record")
    session.add_argument(
        "--protocol",
        metavar="thesis|free|FILE.toml",
        help="run a protocol: its steps label the session (baselines end by their countdown, a "
        "walk when the subject stands again, or press n), a metronome beats each walk's target, "
        "and the walks' paths, when it gives them, are drawn on the map and measured against",
    )
    add_session_record_options(session)
    session.add_argument(
        "--out",
        metavar="DIR",
        help="write the recording, Rerun file, report and tables into DIR under the session's "
        "name (an explicit --record/--save/--report/--csv/--walks-csv wins)",
    )
    session.add_argument("--walks-csv", metavar="OUT.csv", help="write the per-walk table")
    session.add_argument(
        "--no-metronome", action="store_true", help="no metronome during the protocol's walks"
    )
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


def session_record(args: argparse.Namespace, placement: dict[str, str]) -> Any:
    """The session record the command line gives (the subject code is checked: no names)."""
    from shimmerlive.cockpit.session_record import SessionRecord
    from shimmerlive.errors import ConfigError

    protocol = _protocol_name(args.protocol)  # a bad protocol file: its own error, exit 3
    try:
        return SessionRecord.started_now(
            subject=args.subject or "",
            name=args.session or "",
            operator=args.operator or "",
            notes=args.notes or "",
            protocol=protocol,
            placement=placement,
        )
    except (ValueError, ConfigError) as exc:
        raise UsageError(f"--subject: {exc}") from None


def _worn(args: argparse.Namespace, placement: dict[str, str]) -> list[str]:
    """Where the units are worn, for the session's default name."""
    worn = [v for k, v in placement.items() if k != "*"]
    if "*" in placement:
        worn.append(placement["*"])
    elif args.simulate and not worn:
        import contextlib

        from shimmerlive.sim import load_scenario

        with contextlib.suppress(ShimmerliveError):  # the run names the scenario's problem
            worn.append(load_scenario(args.simulate).sensor.placement)
    return worn


def _protocol_name(spec: str | None) -> str:
    """The protocol's name: a file's own ``name =`` (as the panel takes it), else its stem."""
    if not spec:
        return ""
    from shimmerlive.cockpit.protocol import Protocol

    return Protocol.load(spec).name


def options_from_args(args: argparse.Namespace, *, headless: bool) -> Any:
    """The run the command line asks for."""

    from shimmerlive.compose import RunOptions, parse_placement, parse_ports, wall_clock_label

    if args.duration is not None and not (0 < args.duration < float("inf")):
        raise UsageError("--duration must be a positive number of seconds")
    ports = () if args.simulate else parse_ports(args.port)
    if args.label and args.protocol:
        # the --label, in force from the start, stood over every step: the protocol's walks
        # lost their names, targets and expected distances, without a word
        raise UsageError(
            "--label and --protocol both label the session (the protocol's steps name each "
            "walk and give its target); drop --label, or type a label with l during the run"
        )
    labels = (wall_clock_label(args.label),) if args.label else ()
    metadata = {"scenario": args.simulate, "emulated": "true"} if args.simulate else {}
    placement = parse_placement(args.placement)
    record = session_record(args, {k: v for k, v in placement.items() if k != "*"})
    if not args.session:
        # the default name says where the units are worn also when one --placement covers
        # them all, or when the simulated scenario does (recordings/README.md)
        record = record.with_name_placement(_worn(args, placement))
    paths = {
        "record": args.record,
        "save": args.save,
        "report": args.report,
        "csv": args.csv,
        "walks_csv": args.walks_csv,
    }
    if args.out:
        from shimmerlive.commands._run import make_out_folder

        out = make_out_folder(args.out, "the session's files")
        names = {
            "record": ".mcap",
            "save": ".rrd",
            "report": "-report.json",
            "csv": "-strides.csv",
            "walks_csv": "-walks.csv",
        }
        for key, suffix in names.items():
            paths[key] = paths[key] or str(out / record.file_name(suffix))
    return RunOptions(
        ports=ports,
        simulate=args.simulate,
        speed=args.speed,
        seed=args.seed,
        faults=args.faults,
        # a protocol without steps (`free`) labels nothing: the scenario's labels stay
        scenario_labels=not args.label and args.protocol in (None, "free"),
        rate_hz=args.rate,
        duration_s=args.duration,
        placement=placement,
        keep_config=args.keep_config,
        reconnect_for_s=args.reconnect_for,
        preset=args.preset,
        labels=labels,
        metadata=metadata,
        session=record.to_dict(),
        record_path=paths["record"],
        rrd_path=paths["save"],
        report_path=paths["report"],
        csv_path=paths["csv"],
        walks_csv_path=paths["walks_csv"],
        viewer=not headless,
        overwrite=args.overwrite,
        table=sys.stdout if headless else None,
        lsl=args.lsl,
        lsl_scope=args.lsl_scope,
    )


def _emulator_options_need_simulate(args: argparse.Namespace) -> None:
    """``--faults``, ``--speed`` and ``--seed`` set up the emulated unit of ``--simulate``: with
    ``--port`` they did nothing, without a word (a fault run that injected none)."""
    if args.simulate is not None:
        return
    given = [
        flag
        for flag, value in (("--faults", args.faults), ("--seed", args.seed))
        if value is not None
    ] + (["--speed"] if args.speed != 1.0 else [])
    if given:
        raise UsageError(
            f"{', '.join(given)} {'sets' if len(given) == 1 else 'set'} up the emulated unit of "
            "--simulate; a unit on --port streams as it is (for faults on a port, run "
            "`shimmerlive emulate --faults SPEC` and read its pseudo-terminal)"
        )


def run(args: argparse.Namespace) -> int:
    from shimmerlive.commands._run import check_output_names, execute
    from shimmerlive.commands._terminal import TerminalStatus
    from shimmerlive.compose import build_live_run
    from shimmerlive.sinks.viewer import has_display

    check_output_names(args)
    _emulator_options_need_simulate(args)

    headless = args.headless or not has_display()
    options = options_from_args(args, headless=headless)
    options.validate()  # an impossible choice is the one message, before any warning
    protocol = _load_protocol(args.protocol)  # a bad file stops here, with or without a panel
    if not headless:
        # the panel runs the protocol (a simulated unit's walks lead it, as here)
        return _run_in_panel(
            options,
            protocol=args.protocol,
            follow_scenario=bool(args.simulate and args.protocol),
        )
    unplaced = [label for label, _ in options.ports if not options.placement_of(label)]
    if unplaced and not options.simulate:
        # the engine takes an unplaced unit for a foot: on the ankle its strides come out
        # about 6 % short, with nothing else to say so
        logging.getLogger("shimmerlive.live").warning(
            "%s: where the unit is worn is not given: analysed as foot-mounted; pass "
            "--placement ankle (or foot), or --placement LABEL=ankle per unit",
            ", ".join(unplaced),
        )
    if protocol is not None:  # its walks' paths, known, go on the map
        from dataclasses import replace

        options = replace(options, known_path=protocol.known_path())
    run = build_live_run(options, application="live")
    terminal = TerminalStatus(sys.stderr)
    if protocol is None:
        end = execute(run, on_started=terminal.started, on_tick=terminal.tick)
        return end.exit_code
    from shimmerlive.commands._protocol import (
        ProtocolDriver,
        handle_keys,
        scenario_boundaries,
        terminal_keys,
    )

    metronome = None
    if args.no_metronome:
        pass
    elif args.simulate and args.speed != 1:
        terminal.note(f"no metronome: the emulated unit runs at ×{args.speed:g} real time")
    else:
        from shimmerlive.cockpit.metronome import Metronome, without_display

        metronome = Metronome()
        terminal.note(f"metronome: {without_display(metronome.status)}")
    driver = ProtocolDriver(
        protocol,
        run,
        sys.stderr,
        boundaries_s=scenario_boundaries(run.truth) if run.truth is not None else None,
        metronome=metronome,
    )

    def started(r: Any) -> None:
        terminal.started(r)
        driver.start()

    def tick(status: Any) -> None:
        if getattr(driver, "typing", None) is None:  # a status line broke a label being typed
            terminal.tick(status)
        handle_keys(driver, sys.stderr)
        driver.tick(status)

    with terminal_keys(driver, sys.stderr):
        end = execute(run, on_started=started, on_tick=tick, on_stopping=driver.finish)
    return end.exit_code


def _load_protocol(spec: str | None) -> Any:
    if not spec:
        return None
    from shimmerlive.cockpit.protocol import Protocol

    return Protocol.load(spec)


def _run_in_panel(options: Any, *, protocol: str | None, follow_scenario: bool) -> int:
    """With a display: the control panel runs the session (it starts at once), and the
    protocol given, if any."""
    from shimmerlive.sinks.report_sinks import session_table
    from shimmerlive.ui import run_panel

    result = run_panel(options, autostart=True, protocol=protocol, follow_scenario=follow_scenario)
    if result.error:
        print(f"shimmerlive: error: {result.error}", file=sys.stderr)  # noqa: T201
    if result.results is not None:
        print(session_table(result.results, result.summaries))  # noqa: T201
    return result.exit_code
