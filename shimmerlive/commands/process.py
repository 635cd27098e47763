"""``shimmerlive process FILE …``: offline analysis, as fast as possible, same results as live."""

from __future__ import annotations

import argparse
from pathlib import Path

from shimmerlive.commands._input_options import add_input_options, input_options_from_args
from shimmerlive.errors import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "process",
        help="analyse recordings or imported files offline",
        description="Offline gait analysis of one or more inputs (recordings, Consensys CSV, "
        "Shimmer3 SD logs, generic CSV). Prints the per-walk table.",
    )
    p.add_argument("files", nargs="+", metavar="FILE", help="input file(s)")
    p.add_argument(
        "--report",
        metavar="OUT.json",
        help="write the report JSON (with several inputs, include {name} in the path)",
    )
    p.add_argument("--csv", metavar="OUT.csv", help="write the per-stride table")
    p.add_argument("--save", metavar="OUT.rrd", help="write a Rerun recording of the analysis")
    p.add_argument("--config", metavar="FILE.toml", help="processing settings (preset, [settings])")
    p.add_argument("--preset", choices=("default", "thesis"), help="algorithm preset")
    p.add_argument("--quiet", action="store_true", help="do not print the per-walk table")
    add_input_options(p)
    p.set_defaults(func=run)


def _out_path(template: str | None, src: str, several: bool) -> str | None:
    if template is None:
        return None
    if several:
        return template.replace("{name}", Path(src).stem)
    return template.replace("{name}", Path(src).stem)


def run(args: argparse.Namespace) -> int:
    from shimmerlive.commands._analysis import analyse_source
    from shimmerlive.commands._summary import walk_table
    from shimmerlive.config import ProcessingConfig, load_processing_config
    from shimmerlive.sources.detect import open_source

    several = len(args.files) > 1
    for flag in ("report", "csv", "save"):
        value = getattr(args, flag)
        if several and value and "{name}" not in value:
            raise UsageError(
                f"--{flag} with several inputs needs '{{name}}' in the path "
                f"(e.g. out/{{name}}.{'json' if flag == 'report' else flag})"
            )
    cfg = load_processing_config(args.config) if args.config else ProcessingConfig()
    preset = args.preset or cfg.preset
    options = input_options_from_args(args)
    for path in args.files:
        source = open_source(path, options)
        analysis = analyse_source(
            source,
            preset=preset,
            settings=cfg.settings,
            report_path=_out_path(args.report, path, several),
            csv_path=_out_path(args.csv, path, several),
            rrd_path=_out_path(args.save, path, several),
            progress_label=f"processing {Path(path).name}",
        )
        if not args.quiet:
            if several:
                print(f"== {path}")  # noqa: T201
            print(walk_table(analysis.results))  # noqa: T201
    return 0
