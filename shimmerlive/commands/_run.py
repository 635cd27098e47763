"""Running a :class:`~shimmerlive.pipeline.run.Run` from the command line: Ctrl-C and SIGTERM end
it cleanly (everything analysed so far is written), errors become one line each, and the exit
code says how it ended (docs/interfaces.md)."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from types import FrameType
from typing import TextIO

from shimmerlive.errors import UsageError
from shimmerlive.pipeline.run import Run, Status
from shimmerlive.sinks.base import RunEnd

#: what each output flag writes, and the extension its name must have (a Rerun file named
#: .mcap would be refused by ``process`` later as "not an MCAP recording")
OUTPUT_KINDS = {
    "record": (".mcap", "an MCAP recording"),
    "save": (".rrd", "a Rerun recording"),
    "report": (".json", "the report JSON"),
    "csv": (".csv", "the per-stride table"),
    "walks_csv": (".csv", "the per-walk table"),
    "truth": (".json", "the truth JSON"),
}


def make_out_folder(path: str, what: str) -> Path:
    """The ``--out`` folder, created if missing (UsageError, exit 2, if it is a file or cannot
    be created)."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: is a file; give a folder for {what}")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot create the folder: {exc.strerror}") from None
    return out


def check_output_names(args: object, inputs: Sequence[str] = ()) -> None:
    """Refuse (UsageError, exit 2) an output flag of ``args`` whose file name does not end in the
    extension of what is written there. A name that is a folder, a link, an input or another
    output is left to ``check_outputs``, whose message says what would be destroyed."""
    given = {attr: getattr(args, attr, None) for attr in OUTPUT_KINDS}
    named = [v for v in given.values() if isinstance(v, str) and v]
    protected = {Path(p).resolve() for p in inputs}
    for attr, value in given.items():
        if not isinstance(value, str) or not value:
            continue
        real = Path(value).resolve()
        if os.path.isdir(value) or os.path.islink(value) or real in protected:
            continue
        if sum(Path(v).resolve() == real for v in named) > 1:
            continue
        ext, what = OUTPUT_KINDS[attr]
        if os.path.splitext(value)[1].lower() != ext:
            flag = "--" + attr.replace("_", "-")
            raise UsageError(
                f"{flag} {value}: {flag} writes {what}, so its name must end in {ext} "
                f"(e.g. {os.path.splitext(value)[0] or 'out'}{ext})"
            )


@contextlib.contextmanager
def stop_on_signals(run: Run, stream: TextIO) -> Iterator[None]:
    """While the block runs, SIGINT and SIGTERM ask ``run`` to stop (once; a second signal
    only repeats that the files are being finished)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    seen: list[int] = []

    def handler(signum: int, frame: FrameType | None) -> None:
        reason = "sigterm" if signum == signal.SIGTERM else "interrupt"
        if not seen:
            stream.write("\nshimmerlive: stopping: finishing the analysis and the files…\n")
        else:
            stream.write("shimmerlive: still finishing the files; they will be complete\n")
        stream.flush()
        seen.append(signum)
        run.stop(reason)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def execute(
    run: Run,
    *,
    on_tick: Callable[[Status], None] | None = None,
    on_started: Callable[[Run], None] | None = None,
    on_stopping: Callable[[], None] | None = None,
    stream: TextIO | None = None,
) -> RunEnd:
    """Start ``run``, poll it until it ends, finish it; report what failed on ``stream``.
    ``on_stopping`` is called once the run stops, before its outputs are finished."""
    err = stream if stream is not None else sys.stderr
    with stop_on_signals(run, err):
        run.start()
        try:
            if on_started is not None:
                on_started(run)
            while run.poll(0.2):
                if on_tick is not None:
                    on_tick(run.status())
        finally:
            if on_stopping is not None:
                on_stopping()
        end = run.finish()
    report_end(end, err)
    # a sink that failed was dropped from the run: what is left was written
    written = [path for path in run.outputs() if os.path.exists(path)]
    if written:
        err.write(f"shimmerlive: wrote {', '.join(written)}\n")
    return end


def report_end(end: RunEnd, stream: TextIO) -> None:
    """One line per problem: a unit lost, an output that failed, an interruption."""
    for failure in end.failed_outputs:
        stream.write(f"shimmerlive: error: {failure}\n")
    if end.stopped_by == "unit_lost":
        stream.write(f"shimmerlive: error: {end.message}; everything before is written\n")
    elif end.stopped_by == "error":
        stream.write(f"shimmerlive: error: {end.message}\n")
    elif end.stopped_by in ("interrupt", "sigterm"):
        how = "interrupted" if end.stopped_by == "interrupt" else "terminated"
        stream.write(f"shimmerlive: {how}; everything analysed so far is written\n")
    stream.flush()
