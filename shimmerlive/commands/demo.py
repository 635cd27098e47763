"""``shimmerlive demo``: the embedded default — an emulated Shimmer3, speaking the real protocol
over a pseudo-terminal, walks a short simulated protocol through the full live pipeline.

Headless (``--headless`` or no display) it writes ``DIR/demo.mcap``, ``DIR/demo.rrd``,
``DIR/demo-report.json`` (plus the stride table and the ground truth) and prints the per-walk
table. With a display it also opens the Rerun viewer.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from shimmerlive.errors import UsageError

HEADLESS_SPEED = 10.0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="an emulated Shimmer3 walks a short protocol through the live pipeline",
        description="An emulated Shimmer3 walks a short simulated protocol through the full "
        "live pipeline. Writes DIR/demo.mcap, DIR/demo.rrd, DIR/demo-report.json and prints "
        "the per-walk table.",
    )
    p.add_argument("--headless", action="store_true", help="no viewer: files only")
    p.add_argument("--out", default="demo-out", metavar="DIR", help="output folder (demo-out)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S s of the walk")
    p.add_argument(
        "--speed",
        type=float,
        default=None,
        metavar="X",
        help=f"emulated time per real time (default 1 with a viewer, {HEADLESS_SPEED:g} headless)",
    )
    p.add_argument("--seed", type=int, default=None, help="random seed of the simulated walk")
    p.add_argument("--scenario", default="demo", help="scenario to walk (default: demo)")
    p.add_argument("--preset", choices=("default", "thesis"), default="default")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from shimmerlive.commands._live import LiveOutputs, emulated_unit, run_live
    from shimmerlive.commands._summary import walk_table
    from shimmerlive.sinks.viewer import has_display

    headless = args.headless or not has_display()
    speed = args.speed if args.speed is not None else (HEADLESS_SPEED if headless else 1.0)
    if not speed > 0:
        raise UsageError("--speed must be positive (1 = real time)")
    if args.duration is not None and not args.duration > 0:
        raise UsageError("--duration must be a positive number of seconds")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    outputs = LiveOutputs(
        record_path=str(out / "demo.mcap"),
        rrd_path=str(out / "demo.rrd"),
        report_path=str(out / "demo-report.json"),
        csv_path=str(out / "demo-strides.csv"),
        viewer=not headless,
    )
    if not headless:
        return _run_in_panel(args, speed, out, outputs)
    with emulated_unit(args.scenario, speed=speed, seed=args.seed) as unit:
        (out / "demo-truth.json").write_text(json.dumps(unit.truth, indent=1) + "\n")
        duration = unit.duration_s
        if args.duration is not None:
            duration = min(duration, args.duration)
        results = run_live(
            [(unit.label, unit.port)],
            outputs=outputs,
            preset=args.preset,
            duration_s=duration,
            labels=unit.labels,
            placement={unit.label: (unit.placement, unit.side)},
            truth=unit.truth,
            metadata={"scenario": args.scenario, "emulated": "true", "demo": "true"},
        )
    print(walk_table(results))  # noqa: T201
    _print_written(outputs, out)
    return 0


def _print_written(outputs: Any, out: Path) -> None:
    print(  # noqa: T201
        f"\nwrote {outputs.record_path}, {outputs.rrd_path}, {outputs.report_path}, "
        f"{outputs.csv_path} and {out / 'demo-truth.json'}"
        f"\nview it with: shimmerlive view {outputs.rrd_path}"
    )


def _run_in_panel(args: argparse.Namespace, speed: float, out: Path, outputs: Any) -> int:
    """With a display: the control panel and the Rerun viewer run the demo."""
    import sys

    from shimmerlive.commands._summary import walk_table
    from shimmerlive.ui import SessionChoice, run_panel

    run = run_panel(
        SessionChoice(
            simulate=args.scenario,
            speed=speed,
            seed=args.seed,
            scenario_labels=True,
            record_path=outputs.record_path,
            overwrite=True,  # the demo's own outputs, written afresh on every run
            rrd_path=outputs.rrd_path,
            report_path=outputs.report_path,
            csv_path=outputs.csv_path,
            truth_path=str(out / "demo-truth.json"),
            viewer=True,
            preset=args.preset,
            duration_s=args.duration,
            metadata={"scenario": args.scenario, "emulated": "true", "demo": "true"},
        ),
        autostart=True,
    )
    if run.error:
        print(f"shimmerlive: error: {run.error}", file=sys.stderr)  # noqa: T201
    if run.results is not None:
        print(walk_table(run.results))  # noqa: T201
        _print_written(outputs, out)
    return run.exit_code
