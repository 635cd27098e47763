"""Run one source through the processor and write the requested outputs (report, stride CSV,
Rerun recording). Shared by ``process``, ``demo`` and ``replay --headless``."""

from __future__ import annotations

import logging
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shimmerlive.algorithms import DeviceResult, EngineOutput
from shimmerlive.commands._progress import Progress
from shimmerlive.errors import InputError
from shimmerlive.pipeline.processor import Processor
from shimmerlive.records import SampleBlock
from shimmerlive.sources.base import Source

logger = logging.getLogger(__name__)


@dataclass
class Analysis:
    results: list[DeviceResult]
    report: dict[str, Any]


def _check_writable(path: str | None) -> None:
    if path is None:
        return
    parent = Path(path).resolve().parent
    if not parent.is_dir():
        raise InputError(
            f"{path}: folder {parent} does not exist; create it or choose another path"
        )


def _total_samples(source: Source) -> int | None:
    """How many samples the source will yield, when it can tell (for the progress bar)."""
    total = getattr(source, "total_samples", None)
    if total is not None:
        return int(total)
    recording = getattr(source, "recording", None)
    if recording is not None:
        return sum(len(b) for blocks in recording.samples.values() for b in blocks) or None
    return None


def analyse_source(
    source: Source,
    *,
    preset: str,
    settings: Mapping[str, Any] | None,
    report_path: str | None = None,
    csv_path: str | None = None,
    rrd_path: str | None = None,
    progress_label: str = "processing",
    show_progress: bool | None = None,
    truth: Mapping[str, Any] | None = None,
    viewer: Any = None,
) -> Analysis:
    """Process every item of ``source`` with ``preset``; write the outputs that have a path
    (``viewer``: a :class:`~shimmerlive.sinks.viewer.Viewer` the Rerun recording streams to)."""
    from shimmerlive.report import build_report, write_report, write_stride_csv

    for p in (report_path, csv_path, rrd_path):
        _check_writable(p)
    for warning in source.warnings:
        print(f"shimmerlive: warning: {warning}", file=sys.stderr)  # noqa: T201

    sink = None
    if viewer is not None:
        from shimmerlive.sinks.rerun_sink import RerunSink

        sink, _ = RerunSink.to_viewer(
            devices=source.devices, save_path=rrd_path, viewer=viewer, live=False
        )
    elif rrd_path is not None:
        from shimmerlive.sinks.rerun_sink import RerunSink

        sink = RerunSink.to_file(rrd_path, devices=source.devices, application="process")
    if sink is not None and truth is not None:
        sink.log_truth_path([w["path_xy_m"] for w in truth.get("walks", [])])

    def on_output(device: str, out: EngineOutput) -> None:
        if sink is not None:
            sink.log_output(device, out)

    processor = Processor(
        preset=preset, devices=list(source.devices), settings=settings, on_output=on_output
    )
    total = _total_samples(source)
    progress = Progress(progress_label, total, enabled=show_progress)
    done = 0
    try:
        for item in source.items():
            processor.feed(item)
            if isinstance(item, SampleBlock):
                done += len(item)
                progress.update(done)
                if sink is not None:
                    sink.log_samples(item)
            elif sink is not None:
                sink.log_item(item)
        results = processor.finish()
        if done == 0:
            raise InputError(
                f"{source.path}: holds no samples to analyse (empty, or cut before the first "
                "data); check the file"
            )
    finally:
        progress.close()
        if sink is not None:
            sink.close()
    for warning in getattr(source, "late_warnings", []):
        print(f"shimmerlive: warning: {warning}", file=sys.stderr)  # noqa: T201
    report = build_report(
        source_path=source.path,
        source_format=source.format,
        preset=preset,
        settings=processor.effective_settings,
        results=results,
    )
    if report_path:
        write_report(report_path, report)
    if csv_path:
        write_stride_csv(csv_path, results, processor.labels)
    return Analysis(results=results, report=report)
