"""``shimmerlive demo``: the embedded default — an emulated Shimmer3, speaking the real protocol
over a pseudo-terminal, walks a short simulated protocol through the full live pipeline.

Headless (``--headless`` or no display) it writes ``DIR/demo.mcap``, ``DIR/demo.rrd``,
``DIR/demo-report.json`` (plus the stride table and the ground truth) and prints the per-walk
table. With a display it also opens the Rerun viewer.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from shimmerlive.commands._input_options import add_preset_option
from shimmerlive.errors import UsageError

HEADLESS_SPEED = 10.0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="an emulated Shimmer3 walks a short protocol through the live pipeline",
        description="An emulated Shimmer3 walks a short simulated protocol through the full "
        "live pipeline. Writes DIR/demo.mcap (the recording), DIR/demo.rrd (Rerun), "
        "DIR/demo-report.json, DIR/demo-strides.csv and DIR/demo-truth.json (the simulated "
        "truth) and prints the per-walk table.",
    )
    p.add_argument("--headless", action="store_true", help="no viewer: files only")
    p.add_argument("--out", default="demo-out", metavar="DIR", help="output folder (demo-out)")
    p.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="stop after S s of sensor time (the standing before the walk included)",
    )
    p.add_argument(
        "--speed",
        type=float,
        default=None,
        metavar="X",
        help=f"emulated time per real time (default 1 with a viewer, {HEADLESS_SPEED:g} headless)",
    )
    p.add_argument("--seed", type=int, default=None, help="random seed of the simulated walk")
    p.add_argument("--scenario", default="demo", help="scenario to walk (default: demo)")
    add_preset_option(p)
    p.add_argument(
        "--overwrite", action="store_true", help="replace the demo files of an earlier run"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import sys

    from shimmerlive.commands._run import execute, make_out_folder
    from shimmerlive.commands._terminal import TerminalStatus
    from shimmerlive.compose import RunOptions, build_live_run, check_speed
    from shimmerlive.sinks.viewer import has_display

    headless = args.headless or not has_display()
    speed = args.speed if args.speed is not None else (HEADLESS_SPEED if headless else 1.0)
    check_speed(speed)
    if args.duration is not None and not (0 < args.duration < float("inf")):
        raise UsageError("--duration must be a positive number of seconds")
    out = make_out_folder(args.out, "the demo's files")
    options = RunOptions(
        simulate=args.scenario,
        scenario_labels=True,
        speed=speed,
        seed=args.seed,
        duration_s=args.duration,
        preset=args.preset,
        metadata={"scenario": args.scenario, "emulated": "true", "demo": "true"},
        record_path=str(out / "demo.mcap"),
        rrd_path=str(out / "demo.rrd"),
        report_path=str(out / "demo-report.json"),
        csv_path=str(out / "demo-strides.csv"),
        truth_path=str(out / "demo-truth.json"),
        viewer=not headless,
        overwrite=args.overwrite,
        table=sys.stdout if headless else None,
    )
    if not headless:
        return _run_in_panel(options, out)
    try:
        run = build_live_run(options, application="demo")
    except UsageError as exc:
        raise UsageError(f"{exc}; or use another --out folder") from None
    terminal = TerminalStatus(sys.stderr, every_s=5.0)
    end = execute(run, on_started=terminal.started, on_tick=terminal.tick)  # says what it wrote
    if end.exit_code == 0:
        print(  # noqa: T201
            f"\nview it on a computer with a display: shimmerlive view {options.rrd_path}"
        )
    return end.exit_code


def _print_written(options: Any, out: Path) -> None:
    print(  # noqa: T201
        f"\nwrote {options.record_path}, {options.rrd_path}, {options.report_path}, "
        f"{options.csv_path} and {options.truth_path}"
        f"\nview it with: shimmerlive view {options.rrd_path}"
    )


def _run_in_panel(options: Any, out: Path) -> int:
    """With a display: the control panel and the Rerun viewer run the demo."""
    import sys

    from shimmerlive.sinks.report_sinks import session_table
    from shimmerlive.ui import run_panel

    result = run_panel(options, autostart=True)
    if result.error:
        print(f"shimmerlive: error: {result.error}", file=sys.stderr)  # noqa: T201
    if result.results is not None:
        print(session_table(result.results, result.summaries))  # noqa: T201
        _print_written(options, out)
    return result.exit_code
