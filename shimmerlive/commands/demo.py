"""``shimmerlive demo``: the embedded default — a simulated Shimmer3 walks a short protocol.

Headless (the default without a display): simulates the ``demo`` scenario into
``DIR/demo.mcap`` with its truth, analyses the recording as ``process`` would, and writes
``DIR/demo.rrd`` and ``DIR/demo-report.json``, then prints the per-walk table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "demo",
        help="simulated Shimmer3 walk through the whole pipeline",
        description="A simulated Shimmer3 walks a short protocol; writes DIR/demo.mcap, "
        "DIR/demo.rrd, DIR/demo-report.json and prints the per-walk table.",
    )
    p.add_argument("--headless", action="store_true", help="no viewer, no panel: files only")
    p.add_argument("--out", default="demo-out", metavar="DIR", help="output folder (demo-out)")
    p.add_argument("--seed", type=int, default=None, help="random seed of the simulated walk")
    p.add_argument("--scenario", default="demo", help="scenario to walk (default: demo)")
    p.add_argument("--preset", choices=("default", "thesis"), default="default")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from shimmerlive.commands._analysis import analyse_source
    from shimmerlive.commands._simulated import write_simulated_recording
    from shimmerlive.commands._summary import walk_table
    from shimmerlive.sources.recording import RecordingSource

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    mcap = out / "demo.mcap"
    session = write_simulated_recording(
        args.scenario, str(mcap), seed=args.seed, truth_path=str(out / "demo-truth.json")
    )
    analysis = analyse_source(
        RecordingSource(mcap),
        preset=args.preset,
        settings=None,
        report_path=str(out / "demo-report.json"),
        csv_path=str(out / "demo-strides.csv"),
        rrd_path=str(out / "demo.rrd"),
        progress_label="analysing demo",
        truth=session.truth,
    )
    print(walk_table(analysis.results))  # noqa: T201
    print(  # noqa: T201
        f"\nwrote {mcap}, {out / 'demo.rrd'}, {out / 'demo-report.json'}, "
        f"{out / 'demo-strides.csv'} and {out / 'demo-truth.json'}"
        f"\nview it with: shimmerlive view {out / 'demo.rrd'}",
        file=sys.stdout,
    )
    return 0
