"""``shimmerlive replay FILE``: play a recording (or any input) through the live pipeline."""

from __future__ import annotations

import argparse
import sys

from shimmerlive.commands._input_options import add_input_options, input_options_from_args
from shimmerlive.errors import UsageError


def _speed(text: str) -> float | None:
    if text == "max":
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"speed must be a number or 'max', not {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError("speed must be positive (1 = real time) or 'max'")
    return value


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="play a recording through the live pipeline",
        description="Plays a recording (or any input) through the live pipeline — reader thread, "
        "processing thread, sinks — at real time or faster.",
    )
    p.add_argument("file", metavar="FILE")
    p.add_argument("--speed", type=_speed, default=1.0, metavar="X|max", help="1 = real time")
    p.add_argument("--save", metavar="OUT.rrd", help="write a Rerun recording")
    p.add_argument("--report", metavar="OUT.json", help="write the report JSON at the end")
    p.add_argument("--headless", action="store_true", help="no viewer")
    p.add_argument("--preset", choices=("default", "thesis"), default="default")
    add_input_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from shimmerlive.commands._summary import walk_table
    from shimmerlive.pipeline.processor import Processor
    from shimmerlive.pipeline.threads import Sink, run_pipeline
    from shimmerlive.report import build_report, write_report
    from shimmerlive.sinks.viewer import has_display
    from shimmerlive.sources.detect import open_source

    headless = args.headless or not has_display()
    if headless and not args.save and not args.report and not args.headless:
        print("shimmerlive: no display; replaying headless", file=sys.stderr)  # noqa: T201
    source = open_source(args.file, input_options_from_args(args))
    for warning in source.warnings:
        print(f"shimmerlive: warning: {warning}", file=sys.stderr)  # noqa: T201
    sinks: list[Sink] = []
    viewer = None
    from shimmerlive.sinks.rerun_sink import RerunSink

    if not headless:
        sink, viewer = RerunSink.to_viewer(
            devices=source.devices, save_path=args.save, application="replay"
        )
        sinks.append(sink)
    elif args.save:
        sinks.append(RerunSink.to_file(args.save, devices=source.devices, application="replay"))
    if args.speed is not None and args.speed > 1000:
        raise UsageError("--speed above 1000: use --speed max")
    processor = Processor(preset=args.preset, devices=list(source.devices))
    results = run_pipeline(source, processor, sinks, speed=args.speed)
    if args.report:
        write_report(
            args.report,
            build_report(
                source_path=source.path,
                source_format=source.format,
                preset=args.preset,
                settings=processor.effective_settings,
                results=results,
            ),
        )
    print(walk_table(results))  # noqa: T201
    if viewer is not None:
        print("the viewer stays open; close it when done", file=sys.stderr)  # noqa: T201
    return 0
