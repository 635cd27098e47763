"""``shimmerlive view FILE``: open the Rerun viewer on a ``.rrd`` recording, or on a project
``.mcap`` recording (analysed on the fly and streamed to the viewer)."""

from __future__ import annotations

import argparse
import contextlib
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from shimmerlive.commands._input_options import add_preset_option
from shimmerlive.errors import InputError, UsageError
from shimmerlive.sinks.viewer import (
    DEFAULT_MEMORY_LIMIT,
    check_memory_limit,
    require_display,
    viewer_command,
    viewer_env,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "view",
        help="open the Rerun viewer on a .rrd or .mcap file",
        description="Opens the Rerun viewer on a Rerun recording (.rrd), or on a shimmerlive "
        "recording (.mcap): its signals and the analysis of the default preset, as "
        "`process --save` would write them, streamed to the viewer.",
    )
    p.add_argument("file", metavar="FILE.rrd|FILE.mcap")
    p.add_argument(
        "--memory-limit",
        default=DEFAULT_MEMORY_LIMIT,
        metavar="SIZE",
        help="the viewer drops its oldest data beyond this, e.g. 2GB or 25%% of the RAM "
        "(default %(default)s)",
    )
    add_preset_option(p)
    p.set_defaults(func=run)


#: how long `view FILE.mcap` watches a new viewer before it analyses the recording for it (s)
STARTUP_CHECK_S = 1.5


def _kind(path: Path) -> str:
    if path.is_dir():
        raise InputError(f"{path}: is a folder; give a .rrd or .mcap file in it")
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    with path.open("rb") as fh:
        magic = fh.read(8)
    if magic.startswith(b"RRF"):
        return "rrd"
    if magic.startswith(b"\x89MCAP"):
        return "mcap"
    raise InputError(f"{path}: not a Rerun (.rrd) or MCAP (.mcap) file")


def run(args: argparse.Namespace) -> int:
    path = Path(args.file)
    kind = _kind(path)
    memory_limit = check_memory_limit(args.memory_limit)
    require_display()
    if kind == "rrd" and args.preset != "default":
        print(  # noqa: T201
            f"shimmerlive: warning: --preset {args.preset} applies to a .mcap recording, which "
            f"is analysed for the viewer; {path.name} holds its analysis already",
            file=sys.stderr,
        )
    if kind == "rrd":
        return _open_rrd(path, memory_limit)
    return _open_mcap(path, memory_limit, args.preset)


def _open_rrd(path: Path, memory_limit: str) -> int:
    """The viewer in the foreground; its own messages go to a log that is shown only when it
    could not start (a one-line error, not the windowing library's output). The viewer opens
    files by their extension: the ``NAME.rrd.part`` a killed session leaves is shown through a
    link named ``NAME.rrd`` (it refused the file: "no importer support")."""
    with tempfile.TemporaryDirectory() as tmp, tempfile.TemporaryFile() as log:
        shown = path
        if path.suffix != ".rrd":
            shown = Path(tmp) / (path.name.removesuffix(".part").removesuffix(".rrd") + ".rrd")
            shown.symlink_to(path.resolve())
        started = time.monotonic()
        proc = subprocess.Popen(
            viewer_command(memory_limit=memory_limit, files=(str(shown),)),
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=log,
            env=viewer_env(),
        )
        code = _wait_closing_on_sigterm(proc)
        if code in (130, 143):  # closed on a signal to this command
            return code
        if code != 0:
            log.seek(0)
            ran_s = time.monotonic() - started
            raise UsageError(_why(log.read().decode("utf-8", "replace"), code, ran_s))
    return 0


def _wait_closing_on_sigterm(proc: Any) -> int:
    """``proc.wait()``; a SIGTERM to this command (or Ctrl-C) closes the viewer too, instead of
    leaving it running without its parent, and ends with 143 (130)."""
    import signal

    def on_term(signum: int, frame: object) -> None:
        raise _Terminated

    previous = signal.signal(signal.SIGTERM, on_term)
    previous_int = signal.getsignal(signal.SIGINT)
    try:
        return int(proc.wait())
    except (_Terminated, KeyboardInterrupt) as exc:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second one (timeout's) waits too
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        proc.terminate()
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(5.0)
        if proc.poll() is None and hasattr(proc, "kill"):
            proc.kill()
        print(  # noqa: T201
            "shimmerlive: "
            + ("terminated" if isinstance(exc, _Terminated) else "interrupted")
            + "; the viewer is closed",
            file=sys.stderr,
        )
        return 143 if isinstance(exc, _Terminated) else 130
    finally:
        signal.signal(signal.SIGTERM, previous)
        signal.signal(signal.SIGINT, previous_int)


class _Terminated(Exception):
    """SIGTERM while waiting for the viewer."""


def _why(output: str, code: int, ran_s: float = 0.0) -> str:
    """One line from the viewer's own messages: the last error, without its source location
    or terminal colours. A viewer that ran past its start (STARTUP_CHECK_S) and then failed did
    open its window: it is said to have stopped, not to have failed to open (a killed viewer
    was blamed on the display, with a harmless XSETTINGS warning and colour codes as reason)."""
    import os
    import re

    plain = re.sub(r"\x1b\[[0-9;]*[A-Za-z]", "", output)
    # (a warning every desktop-less session prints, not what stopped the viewer)
    lines = [
        ln.strip()
        for ln in plain.splitlines()
        if ln.strip() and not any(h in ln for h in _HARMLESS)
    ]
    errors = [ln for ln in lines if " error" in f" {ln.lower()}" or "panic" in ln.lower()]
    if ran_s > STARTUP_CHECK_S:
        reason = errors[-1].rsplit(": ", 1)[-1][-160:] if errors else ""
        how = "was killed" if code < 0 else f"exited with code {code}"
        return f"the Rerun viewer {how} after {ran_s:.0f} s" + (f" ({reason})" if reason else "")
    reason = (errors or lines or [f"it exited at once, code {code}"])[-1].rsplit(": ", 1)[-1][-160:]
    where = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or "?"
    return f"the Rerun viewer could not open a window on display {where} ({reason})"


#: lines of the viewer's output that say nothing about why it stopped (warnings every
#: desktop-less or minimal X session prints)
_HARMLESS = ("XDG_RUNTIME_DIR", "XSETTINGS")


def _open_mcap(path: Path, memory_limit: str, preset: str) -> int:
    from shimmerlive.commands._input_options import analysis_warnings
    from shimmerlive.sinks.viewer import Viewer
    from shimmerlive.sources.detect import open_source

    source = open_source(str(path))
    if source.format != "mcap":
        raise InputError(f"{path}: not a shimmerlive recording; open it with `rerun {path}`")
    # a cut recording says how much it holds; `view` has no --placement, `process` has
    advice = f"`shimmerlive process {path} --placement ankle (or foot) --save OUT.rrd` says it"
    for warning in analysis_warnings(source, advice):
        print(f"shimmerlive: warning: {warning}", file=sys.stderr)  # noqa: T201
    with tempfile.TemporaryFile() as log:
        viewer = Viewer(memory_limit=memory_limit, log=log)
        started = time.monotonic()
        viewer.ensure_running()
        try:
            code = _analyse_for(viewer, source, preset, log, started)
        except BaseException:
            viewer.terminate()  # an error or a signal during the analysis: no viewer left
            raise
        if code:
            viewer.terminate()
            return code
        print("the viewer shows the recording; close it when done", file=sys.stderr)  # noqa: T201
        code = _wait_closing_on_sigterm(viewer)
        if code not in (0, 130, 143):
            raise UsageError(_why(_read(log), code, time.monotonic() - started))
        return code


def _analyse_for(viewer: Any, source: Any, preset: str, log: Any, started: float) -> int:
    """The recording analysed and streamed to ``viewer``; the run's exit code."""
    from shimmerlive.commands._run import execute
    from shimmerlive.compose import RunOptions, build_file_run
    from shimmerlive.sinks.rerun import RerunSink

    # a viewer that cannot open a window exits within a moment: say so before analysing the
    # whole recording for it (then Rerun's own connection errors followed, after 10 s)
    deadline = time.monotonic() + STARTUP_CHECK_S
    while time.monotonic() < deadline and viewer.poll() is None:
        time.sleep(0.05)
    if viewer.poll() is not None:
        raise UsageError(_why(_read(log), int(viewer.poll() or 0)))
    sink = RerunSink(viewer=viewer, live=False, application="view")
    run = build_file_run(source, RunOptions(preset=preset, extra_sinks=(sink,)), application="view")
    end = execute(run)
    if viewer.poll() not in (None, 0):
        raise UsageError(_why(_read(log), int(viewer.poll() or 0), time.monotonic() - started))
    return int(end.exit_code)


def _read(log: Any) -> str:
    log.flush()
    log.seek(0)
    return str(log.read().decode("utf-8", "replace"))
