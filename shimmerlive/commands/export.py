"""``shimmerlive export FILE -o OUT.csv|OUT.mcap [input options]``: convert any input.

``.csv``: one row per calibrated sample (columns ``device``, ``time_s``, then Consensys-style
channel names, units in the second header row). ``.mcap``: the project's recording with each
device's configuration and calibrated samples (and labels / link gaps); an imported file has no
raw channel, so the recording replays its calibrated samples.

``--format bids-motion -o DIR``: a BIDS-motion dataset folder, one tracking system per unit, with
the gait events of the default preset (docs/bids.md; :mod:`shimmerlive.sinks.bids`).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from shimmerlive.commands._input_options import add_input_options, input_options_from_args
from shimmerlive.errors import InputError, OutputError, RecordingWriteError, UsageError
from shimmerlive.records import counted

if TYPE_CHECKING:
    from shimmerlive.files import PendingFile
    from shimmerlive.sources.base import Source


FORMATS = ("csv", "mcap", "bids-motion")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="convert any input to per-sample calibrated CSV, a .mcap recording or BIDS-motion",
        description="Convert a recording, Consensys CSV export, Shimmer3 SD log or generic CSV "
        "file to per-sample calibrated CSV (OUT.csv), to the project's recording (OUT.mcap) or "
        "to a BIDS-motion dataset folder with the gait events (--format bids-motion -o DIR).",
    )
    p.add_argument(
        "file",
        metavar="FILE",
        help="input file, SD-card session folder or BIDS-motion folder of one recording",
    )
    p.add_argument(
        "-o", "--out", required=True, metavar="OUT.csv|OUT.mcap|DIR", help="output file (folder)"
    )
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.add_argument(
        "--format",
        choices=FORMATS,
        help="csv, mcap (default: from the output's extension) or bids-motion (-o is a folder)",
    )
    bids = p.add_argument_group("BIDS-motion", "a BIDS-motion dataset folder (docs/bids.md)")
    bids.add_argument(
        "--subject",
        metavar="LABEL",
        help="bids-motion: subject label, a code such as S03 (default: the recording's "
        "subject code, else 01)",
    )
    bids.add_argument(
        "--session", metavar="LABEL", help="bids-motion: session label (default none)"
    )
    bids.add_argument("--task", metavar="LABEL", help="bids-motion: task label (default walk)")
    bids.add_argument(
        "--add",
        action="store_true",
        help="bids-motion: add this subject (or session) to the dataset already in the folder",
    )
    add_input_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from shimmerlive.commands._progress import Progress
    from shimmerlive.commands._run import Interrupted, signals_interrupt
    from shimmerlive.files import PendingFile
    from shimmerlive.pipeline.run import check_outputs
    from shimmerlive.sources.detect import open_source

    out = str(args.out)
    if args.format == "bids-motion":
        return _run_bids(args)
    for flag in ("subject", "session", "task"):
        if getattr(args, flag) is not None:
            raise UsageError(f"--{flag} is for --format bids-motion only")
    if args.add:
        raise UsageError("--add is for --format bids-motion only")
    ext = os.path.splitext(out)[1].lower()
    if ext not in (".csv", ".mcap"):
        raise UsageError(
            f"-o {out}: the output must end in .csv or .mcap (or use --format bids-motion for a "
            "BIDS folder)"
        )
    if args.format is not None and f".{args.format}" != ext:
        raise UsageError(f"-o {out} does not end in .{args.format} as --format {args.format} asks")
    check_outputs([out], [args.file], overwrite=args.overwrite)
    options = input_options_from_args(args)
    source = open_source(args.file, options)
    progress = Progress(f"export {os.path.basename(out)}", None)
    pending = PendingFile(out, binary=ext == ".mcap")
    try:
        with signals_interrupt():
            counts = _export(source, pending, ext, progress)
        if not any(counts.values()):
            raise InputError(
                f"{args.file}: holds no samples to export (empty, or cut before the first "
                "data); nothing was written"
            )
    except Interrupted as exc:
        pending.discard()
        print(f"shimmerlive: {exc.how}; nothing was written to {out}", file=sys.stderr)  # noqa: T201
        return exc.exit_code
    except RecordingWriteError as exc:  # a full disk: the part file goes, nothing is kept
        pending.discard()
        raise OutputError(f"cannot write {out}: {exc.reason}; nothing was written to it") from None
    except OutputError as exc:
        pending.discard()
        raise OutputError(f"{exc}; nothing was written to it") from None
    except BaseException:
        pending.discard()
        raise
    finally:
        progress.close()
    try:  # a full disk often shows only here, at the flush
        pending.commit()
    except OutputError as exc:
        pending.discard()
        raise OutputError(f"{exc}; nothing was written to it") from None
    for w in source.warnings:
        print(f"shimmerlive: warning: {w}", file=sys.stderr)  # noqa: T201
    if ext == ".mcap" and "raw" in getattr(source, "plan", {}).values():
        print(  # noqa: T201
            f"shimmerlive: note: {out} holds the calibrated samples: the raw bytes the units "
            f"sent are not copied into it, so its replay is not the live decoding bit for bit; "
            f"keep {args.file} for that",
            file=sys.stderr,
        )
    labels = getattr(getattr(source, "recording", None), "labels", None) or []
    if ext == ".csv" and labels:
        print(  # noqa: T201
            f"shimmerlive: note: {out} holds the samples only: the recording's {len(labels)} "
            "session labels (walk names, target cadences, expected distances) are not in it; "
            f"process {args.file} itself to keep them",
            file=sys.stderr,
        )
    if not args.quiet:
        summary = ", ".join(f"{dev}: {counted(n, 'sample')}" for dev, n in counts.items())
        summary = summary or "no samples"
        print(f"{out}: {source.format} → {ext[1:]}; {summary}")  # noqa: T201
    return 0


def _export(source: Any, pending: Any, ext: str, progress: Any) -> dict[str, int]:
    if ext == ".csv":
        from shimmerlive.sources.csv_export import write_calibrated_csv

        counts = write_calibrated_csv(
            source, pending.file, on_samples=progress.update, output_name=pending.path
        )
        return dict(counts)
    return dict(export_mcap(source, pending, on_samples=progress.update))


def _run_bids(args: argparse.Namespace) -> int:
    """``--format bids-motion``: the input through the default preset into a BIDS-motion
    folder, built beside it under ``DIR.part`` and renamed when complete."""
    from shimmerlive.commands._progress import Progress
    from shimmerlive.commands._run import STOPPED_BY_SIGNAL, stop_on_signals
    from shimmerlive.compose import RunOptions, build_file_run
    from shimmerlive.sinks.bids import BidsMotionSink
    from shimmerlive.sources.detect import open_source

    out = str(args.out)
    ext = os.path.splitext(os.path.normpath(out))[1].lower()
    if ext in (".csv", ".tsv", ".mcap", ".json", ".rrd", ".txt") and not os.path.exists(out):
        raise UsageError(
            f"-o {out}: a BIDS-motion dataset is a folder, and this names a {ext[1:]} file; "
            f"give the dataset's folder (e.g. -o {os.path.splitext(out)[0] or 'bids'})"
        )
    source = open_source(args.file, input_options_from_args(args))
    subject = _bids_subject(args.subject, source)
    sink = BidsMotionSink(
        out,
        subject=subject,
        session=args.session,
        task=args.task or "walk",
        inputs=[args.file],
        overwrite=args.overwrite,
        add=args.add,
    )
    sink.check()
    run = build_file_run(
        source, RunOptions(extra_sinks=(sink,)), application="export", inputs=[args.file]
    )
    progress = Progress(f"export {os.path.basename(os.path.normpath(out))}", None)
    try:
        with stop_on_signals(run, sys.stderr):
            run.start()
            while run.poll(0.2):
                progress.update(sum(run.status().samples.values()))
            end = run.finish()
    finally:
        progress.close()
        for w in [*source.warnings, *getattr(source, "late_warnings", []), *sink.warnings]:
            print(f"shimmerlive: warning: {w}", file=sys.stderr)  # noqa: T201
    for failure in end.failed_outputs:
        print(f"shimmerlive: error: {failure}", file=sys.stderr)  # noqa: T201
    if not sink.committed:
        if not end.failed_outputs:
            how = STOPPED_BY_SIGNAL.get(end.stopped_by, "")
            reason = how or end.message or end.stopped_by
            print(f"shimmerlive: {reason}; nothing was written to {out}", file=sys.stderr)  # noqa: T201
        return end.exit_code or OutputError.exit_code
    from shimmerlive.compose import recorded_known_path

    if recorded_known_path(source):  # as the CSV says its labels stay behind
        print(  # noqa: T201
            f"shimmerlive: note: {out} holds no known path: the walks' paths {args.file} keeps "
            "(for the map and the off-path figures) are not part of BIDS-motion; process "
            f"{args.file} itself, or give --known-path when processing the dataset",
            file=sys.stderr,
        )
    if not args.quiet:
        summary = ", ".join(
            f"{dev}: {counted(n, 'sample')}, {counted(sink.events.get(dev, 0), 'event')}"
            for dev, n in sink.samples.items()
        )
        print(f"{out}: {source.format} → bids-motion; {summary}")  # noqa: T201
    return end.exit_code


def _bids_subject(given: str | None, source: Any) -> str:
    """The BIDS subject label: ``--subject`` (a subject code, as the panel and ``live`` take
    it: never a name), else the recording's subject code with its ``-`` and ``_`` dropped
    (``S-08`` → ``S08``), else ``01``."""
    from shimmerlive.cockpit.session_record import validate_subject

    if given is not None:
        code = given.strip()
        validate_subject(code.removeprefix("sub-"))  # a name is refused, as everywhere
        return code
    metadata = getattr(getattr(source, "recording", None), "metadata", None) or {}
    recorded = re.sub(r"[^0-9A-Za-z]", "", str(metadata.get("subject", "")))
    return recorded or "01"


def export_mcap(
    source: Source, out: PendingFile, *, on_samples: Callable[[int], None] | None = None
) -> dict[str, int]:
    """Write ``source`` as a recording into ``out``: configuration records, calibrated
    samples, labels and link gaps. Returns samples written per device."""
    from shimmerlive.records import Label, LinkGap, SampleBlock
    from shimmerlive.sinks.mcap_recorder import McapRecorder
    from shimmerlive.sinks.recorder_sink import SalvageableFile
    from shimmerlive.sources.recording import EXPORTED_KEY

    counts: dict[str, int] = {}
    total = 0
    metadata = {"source_path": os.path.abspath(source.path), "source_format": source.format}
    target = SalvageableFile(out.file, out.path)
    with McapRecorder(
        target,  # type: ignore[arg-type]
        metadata=metadata,
        background_flush=False,
    ) as rec:
        for info in source.devices:
            # the reader then replays its calibrated samples without asking for raw bytes
            rec.add_device(replace(info, extra={**info.extra, EXPORTED_KEY: source.format}))
        for item in source.items():
            if isinstance(item, SampleBlock):
                rec.write_samples(item)
                counts[item.device] = counts.get(item.device, 0) + len(item)
                total += len(item)
                if on_samples is not None:
                    on_samples(total)
            elif isinstance(item, Label):
                rec.write_label(item)
            elif isinstance(item, LinkGap):
                rec.write_event(item)
        # a recording a full disk stopped early: its export says so as well (it read as whole)
        inner = getattr(source, "inner", source)  # under --resample
        stopped = getattr(getattr(inner, "recording", None), "stopped_reason", None)
        if stopped is not None:
            rec.mark_stopped(stopped)
    err = rec.error
    if err is not None:
        raise err
    return counts
