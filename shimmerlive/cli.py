"""Command line: the composition root. Parses arguments, configures logging, runs a command and
turns the project's errors into one-line messages and exit codes (docs/interfaces.md).

Each command lives in ``shimmerlive/commands/<name>.py`` and exposes
``register(subparsers) -> None``, which adds its parser and sets ``func=run`` where
``run(args) -> int``. Heavy imports happen inside ``run`` so that ``--help`` stays fast.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import os
import signal
import sys
import threading
from collections.abc import Iterator, Sequence
from typing import Any

from shimmerlive import __version__
from shimmerlive.errors import ShimmerliveError

logger = logging.getLogger("shimmerlive")

COMMANDS = (
    "demo",
    "live",
    "simulate",
    "replay",
    "process",
    "export",
    "emulate",
    "panel",
    "ports",
    "view",
)


class _Parser(argparse.ArgumentParser):
    """argparse with exit code 2 and one line on usage errors (the usage is in ``--help``)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")

    def parse_args(self, args: Any = None, namespace: Any = None) -> Any:
        # an unknown option is the command's (argparse reports it on the top level, which
        # would point to `shimmerlive --help` instead of the command's own help)
        ns, extras = self.parse_known_args(args, namespace)
        if extras:
            command = getattr(ns, "command", None)
            prog = f"{self.prog} {command}" if command else self.prog
            self.exit(
                2,
                f"{prog}: error: unrecognized arguments: {' '.join(extras)} "
                f"(see `{prog} --help`)\n",
            )
        return ns


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="shimmerlive",
        description="Live gait analysis and pedestrian dead reckoning for the Shimmer3 IMU.",
    )
    parser.add_argument("--version", action="version", version=f"shimmerlive {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"shimmerlive.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"shimmerlive.commands.{name}":
                raise
            continue
        module.register(sub)
    for command in sub.choices.values():  # -v after the command too (`process FILE -v`)
        command.add_argument(
            "-v", "--verbose", dest="verbose_after", action="count", default=0,
            help="more log output",
        )  # fmt: skip
    return parser


def _verbosity(args: argparse.Namespace) -> int:
    """-v before and after the command, added up."""
    return int(args.verbose) + int(getattr(args, "verbose_after", 0) or 0)


class _TerminalFormatter(logging.Formatter):
    """``shimmerlive: warning: MESSAGE``, as the command's own warnings and errors are printed
    (an internal failure's traceback only with ``-v``)."""

    def format(self, record: logging.LogRecord) -> str:
        more = " (run with -v for the details)" if record.exc_info else ""
        return f"shimmerlive: {record.levelname.lower()}: {record.getMessage()}{more}"


class _NoPandas:
    """An import finder for which pandas is not installed."""

    def find_spec(self, name: str, path: object = None, target: object = None) -> None:
        if name == "pandas":
            raise ModuleNotFoundError("shimmerlive's commands do not use pandas", name=name)


@contextlib.contextmanager
def _pandas_hidden() -> Iterator[None]:
    """No command uses pandas, but pyarrow (under Rerun) imports it when it is installed (the
    dev tools bring it) to ask whether each Python list it converts is a pandas object: 0.2 s,
    a sixth of ``process --save`` of a 12-minute session (docs/dependencies.md). While a
    command runs, pandas is not importable, unless something imported it before."""
    if "pandas" in sys.modules:
        yield
        return
    finder = _NoPandas()
    sys.meta_path.insert(0, finder)
    try:
        yield
    finally:
        sys.meta_path.remove(finder)


@contextlib.contextmanager
def _interruptible() -> Iterator[None]:
    """While a command runs, Ctrl-C (SIGINT) stops it even when it was started with SIGINT
    ignored, as a script's background job is (bash without job control): a run already takes
    SIGINT as "stop and finish the files" once it has started, and this makes the moments
    before that agree (a SIGINT there was lost and the run went on). The handler the process
    had is put back when the command returns."""
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGINT) is not signal.SIG_IGN
    ):
        yield
        return
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)


class _LenientStream:
    """A terminal stream whose writes never fail: once its reader is gone (``live … | head``,
    a closed terminal window, an SSH connection that dropped) what is written to it is dropped,
    and the run goes on to write its files (a write that raised ended the command with its
    outputs unfinished, and exit 0)."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream
        self.lost = False

    def write(self, text: str) -> int:
        if not self.lost:
            try:
                n = self._stream.write(text)
                return len(text) if n is None else int(n)  # some file-likes return None
            except (OSError, ValueError):  # EPIPE, EIO (a hung-up terminal), a closed file
                self.lost = True
            except RuntimeError:  # a signal handler's line inside a write: that line is lost
                pass
        return len(text)

    def flush(self) -> None:
        if not self.lost:
            try:
                self._stream.flush()
            except (OSError, ValueError):
                self.lost = True

    def isatty(self) -> bool:
        if self.lost:
            return False
        try:
            return bool(self._stream.isatty())
        except (OSError, ValueError):
            return False

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


@contextlib.contextmanager
def _lenient_output() -> Iterator[None]:
    """While a command runs, ``sys.stdout`` and ``sys.stderr`` are :class:`_LenientStream`
    s (put back when it returns)."""
    out, err = sys.stdout, sys.stderr
    if out is not None:
        sys.stdout = _LenientStream(out)
    if err is not None:
        sys.stderr = _LenientStream(err)
    try:
        yield
    finally:
        for stream in (sys.stdout, sys.stderr):
            if isinstance(stream, _LenientStream):
                stream.flush()
                if stream.lost:  # the interpreter's own flush at exit would complain
                    with contextlib.suppress(OSError, ValueError, AttributeError):
                        devnull = os.open(os.devnull, os.O_WRONLY)
                        os.dup2(devnull, stream.fileno())
                        os.close(devnull)
        sys.stdout, sys.stderr = out, err


def main(argv: Sequence[str] | None = None) -> int:
    try:
        with _interruptible(), _lenient_output():
            return _main(argv)
    finally:
        run_module = sys.modules.get("shimmerlive.commands._run")  # loaded by a run's command
        if run_module is not None:
            run_module.remove_empty_created_folders()
        _unquiet_rust()
        _forget_handled_interrupt()


def _unquiet_rust() -> None:
    """The environment as it was before the command set ``RUST_LOG=off`` (if it did)."""
    viewer = sys.modules.get("shimmerlive.sinks.viewer")  # loaded when the command set it
    if viewer is not None and os.environ.pop(viewer.QUIET_RUST_MARK, None) == "1":
        os.environ.pop("RUST_LOG", None)


def _forget_handled_interrupt() -> None:
    """CPython notes a KeyboardInterrupt that leaves code run from a string (``exec(text)``,
    as ``dataclasses`` builds its methods while a module is imported) as unhandled, even when
    a caller handles it, and the interpreter then ends by SIGINT (exit -2) after the command
    returned 130 with its line. Code run from a string clears that note: the command's own
    exit code stands (an uncaught KeyboardInterrupt still ends by the signal)."""
    exec("None")  # a constant: it clears the interpreter's note


def _main(argv: Sequence[str] | None) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
    except KeyboardInterrupt:
        print("shimmerlive: interrupted", file=sys.stderr)  # noqa: T201
        return 130
    args.verbose = _verbosity(args)
    # Rerun's own log lines (ANSI-coloured, e.g. its file writer's "Failed to write: No space
    # left on device") came before the command's one line saying the same; -v, or a RUST_LOG
    # of one's own, keeps them
    if not args.verbose and "RUST_LOG" not in os.environ:
        from shimmerlive.sinks.viewer import QUIET_RUST_MARK

        os.environ["RUST_LOG"] = "off"
        os.environ[QUIET_RUST_MARK] = "1"  # the viewer's process gets its log back
    level = logging.WARNING - 10 * min(args.verbose, 2)
    # the terminal's lines read as the command's own ("shimmerlive: warning: …"); with -v the
    # logger's name says which part spoke
    handler = logging.StreamHandler()
    handler.setFormatter(
        logging.Formatter("%(levelname)s %(name)s: %(message)s")
        if args.verbose
        else _TerminalFormatter()
    )
    logging.basicConfig(level=level, handlers=[handler])
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        from shimmerlive.commands._run import signals_interrupt  # the pipeline: 0.3 s
    except KeyboardInterrupt:  # it printed a traceback
        print("shimmerlive: interrupted", file=sys.stderr)  # noqa: T201
        return 130
    try:
        # a signal before a run takes it over (a unit's handshake, reading an input) ends the
        # command with its own exit code and a line (SIGTERM killed it without a word)
        with _pandas_hidden(), signals_interrupt():
            return int(args.func(args) or 0)
    except ShimmerliveError as exc:
        print(f"shimmerlive: error: {exc}", file=sys.stderr)  # noqa: T201
        return exc.exit_code
    except KeyboardInterrupt:
        print("shimmerlive: interrupted; files closed", file=sys.stderr)  # noqa: T201
        return 130
    except BrokenPipeError:
        return 0
    except Exception as exc:  # a bug: say so in one line; -v shows the traceback
        if args.verbose:
            raise
        print(  # noqa: T201
            f"shimmerlive: internal error: {type(exc).__name__}: {exc} "
            "(a bug; run again with -v for the traceback and report it)",
            file=sys.stderr,
        )
        return 1
    except BaseException as exc:  # after Exception: a signal outside a run (Interrupted)
        from shimmerlive.commands._run import Interrupted

        if not isinstance(exc, Interrupted):
            raise
        print(f"shimmerlive: {exc.how}", file=sys.stderr)  # noqa: T201
        return exc.exit_code
