"""``shimmerlive replay FILE``: play a recording (or any input) through the live pipeline."""

from __future__ import annotations

import argparse
import sys

from shimmerlive.commands._input_options import (
    add_input_options,
    add_preset_option,
    analysis_warnings,
    input_options_from_args,
)
from shimmerlive.errors import UsageError


def _speed(text: str) -> float | None:
    from shimmerlive.compose import check_speed

    if text == "max":
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"speed must be a number or 'max', not {text!r}") from None
    try:
        check_speed(value)
    except UsageError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return value


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="play a recording through the live pipeline",
        description="Plays a recording (or any input) through the live pipeline — reader thread, "
        "processing thread, sinks — at real time or faster.",
    )
    p.add_argument(
        "file",
        metavar="FILE",
        help="input file, SD-card session folder or BIDS-motion folder of one recording",
    )
    p.add_argument("--speed", type=_speed, default=1.0, metavar="X|max", help="1 = real time")
    p.add_argument("--save", metavar="OUT.rrd", help="write a Rerun recording")
    p.add_argument("--report", metavar="OUT.json", help="write the report JSON at the end")
    p.add_argument("--csv", metavar="OUT.csv", help="write the per-stride table at the end")
    p.add_argument(
        "--walks-csv", metavar="OUT.csv", help="write the walk rows and verdicts (CSV) at the end"
    )
    p.add_argument("--overwrite", action="store_true", help="replace existing output files")
    p.add_argument("--headless", action="store_true", help="no viewer")
    p.add_argument("--quiet", action="store_true", help="do not print the per-walk table")
    add_preset_option(p)
    add_input_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from shimmerlive.commands._run import check_output_names, execute
    from shimmerlive.compose import RunOptions, build_file_run
    from shimmerlive.pipeline.run import check_outputs
    from shimmerlive.sinks.viewer import has_display
    from shimmerlive.sources.detect import open_source

    check_output_names(args, [args.file])

    headless = args.headless or not has_display()
    if headless and not args.save and not args.report and not args.headless:
        print("shimmerlive: no display; replaying headless", file=sys.stderr)  # noqa: T201
    outputs = [p for p in (args.save, args.report, args.csv, args.walks_csv) if p]
    check_outputs(outputs, [args.file], overwrite=args.overwrite)
    source = open_source(args.file, input_options_from_args(args))
    for warning in analysis_warnings(source):
        print(f"shimmerlive: warning: {warning}", file=sys.stderr)  # noqa: T201
    options = RunOptions(
        preset=args.preset,
        rrd_path=args.save,
        report_path=args.report,
        csv_path=args.csv,
        walks_csv_path=args.walks_csv,
        viewer=not headless,
        overwrite=args.overwrite,
        table=None if args.quiet else sys.stdout,
    )
    run = build_file_run(source, options, application="replay", speed=args.speed)
    end = execute(run)
    if not headless:
        print("the viewer stays open; close it when done", file=sys.stderr)  # noqa: T201
    return end.exit_code
