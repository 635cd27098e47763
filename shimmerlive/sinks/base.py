"""The one interface every output of a run implements: report, stride CSV, walk table, Rerun,
the MCAP recorder, LSL, the panel's view of a run.

A :class:`~shimmerlive.pipeline.run.Run` calls a sink's methods on its processing thread, in this
order and never concurrently:

1. :meth:`Sink.outputs` before anything starts (the files it will write, checked by the run: not
   an input, not another output, folder writable, no existing file unless ``--overwrite``);
2. :meth:`Sink.open` once the devices are known (for a live run: after every unit answered);
3. :meth:`Sink.log_samples`, :meth:`Sink.log_output` and :meth:`Sink.log_item` any number of
   times, in sensor-time order per device;
4. :meth:`Sink.finish` exactly once, whichever way the run ended (normal end, Ctrl-C, SIGTERM, a
   unit lost for good, a full disk elsewhere), with everything analysed so far;
5. :meth:`Sink.close` always, also after a failure (idempotent; releases files and threads).

A sink that raises is logged with its traceback, closed and dropped; the analysis and the other
sinks go on, and the run's exit code says that an output failed. A sink that writes a file writes
it under a temporary name and renames it when complete (:func:`shimmerlive.files.atomic`),
so a failed run never leaves a half-written file under the final name and never destroys the
previous one.
"""

from __future__ import annotations

import signal
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from shimmerlive.records import (
    CalibrationChange,
    DeviceInfo,
    Label,
    LinkGap,
    MetronomeBeat,
    SampleBlock,
    UnitStatus,
    WalkSummary,
)

if TYPE_CHECKING:
    from shimmerlive.algorithms.base import DeviceResult, EngineOutput

RunItem = Label | LinkGap | CalibrationChange | UnitStatus | WalkSummary | MetronomeBeat
"""What reaches :meth:`Sink.log_item`: session labels, link gaps, calibration changes, periodic
unit status, metronome beats and, as each walk ends, its summary row with the verdict."""

#: how a run ended (the report's ``stopped_by``) → the command line's exit code
EXIT_CODES = {
    "end": 0,  # the input ended (a file, a simulated session, --duration reached)
    "user": 0,  # Stop in the panel, or the operator's key
    "interrupt": 130,  # Ctrl-C (SIGINT)
    "sigterm": 143,  # SIGTERM (systemd, docker, timeout)
    "sighup": 129,  # SIGHUP (the terminal closed, an SSH connection dropped)
    "unit_lost": 4,  # a unit lost for good (reconnection given up)
    "error": 1,  # an unexpected failure of the run itself
}
STOPPED_BY = tuple(EXIT_CODES)
#: the signals that stop a run, and the run's ``stopped_by`` for each (SIGHUP: the terminal
#: closed or an SSH connection dropped; not on Windows)
STOP_SIGNALS: dict[int, str] = {signal.SIGINT: "interrupt", signal.SIGTERM: "sigterm"}
if hasattr(signal, "SIGHUP"):
    STOP_SIGNALS[signal.SIGHUP] = "sighup"


def stop_signals() -> list[int]:
    """The :data:`STOP_SIGNALS` a run takes now: SIGHUP not when it is ignored (``nohup``)."""
    hup = getattr(signal, "SIGHUP", None)
    return [s for s in STOP_SIGNALS if s != hup or signal.getsignal(s) is not signal.SIG_IGN]


#: the exit code of a run in which an output failed (disk full, .rrd not written, …)
OUTPUT_FAILED_EXIT = 5


@dataclass(frozen=True)
class RunContext:
    """What every sink learns when the run opens it.

    ``source_path`` / ``source_format`` describe the input (ports joined by ``,`` for a live
    run, format ``"live"``); ``live`` is True for acquisition from units (real or emulated);
    ``session`` holds the session record (subject, name, operator, notes, protocol, placement
    per unit) as plain strings; ``truth`` is the ground truth JSON (``shimmerlive.truth/1``)
    when it is known (simulated sessions); ``known_path`` the walks' known paths when a protocol
    or ``process --known-path`` gives them (``{"walks": [{"label", "target_ppm",
    "path_xy_m"}]}``), for the map where there is no truth.
    """

    devices: tuple[DeviceInfo, ...]
    preset: str
    settings: Mapping[str, Any]
    source_path: str
    source_format: str
    live: bool = False
    session: Mapping[str, Any] = field(default_factory=dict)
    truth: Mapping[str, Any] | None = None
    known_path: Mapping[str, Any] | None = None


@dataclass
class RunEnd:
    """How a run ended and everything it analysed (handed to :meth:`Sink.finish`).

    ``report`` is the report object (``shimmerlive.report/1``) built once for every sink;
    ``walk_summaries`` the per-walk rows with their verdicts, in the order the walks ended.
    """

    stopped_by: str
    results: list[DeviceResult]
    report: dict[str, Any]
    labels: list[Label] = field(default_factory=list)
    walk_summaries: list[WalkSummary] = field(default_factory=list)
    message: str = ""
    failed_outputs: list[str] = field(default_factory=list)
    #: the units lost for good (device → why), also those the run went on without
    units_lost: dict[str, str] = field(default_factory=dict)
    #: the unit whose loss ended the run (``stopped_by`` ``"unit_lost"``)
    ending_unit: str = ""

    @property
    def units_left_behind(self) -> dict[str, str]:
        """The units lost for good that the run went on without (device → why): all of
        :attr:`units_lost` but the one whose loss ended the run."""
        ended = self.ending_unit if self.stopped_by == "unit_lost" else None
        return {device: why for device, why in self.units_lost.items() if device != ended}

    @property
    def exit_code(self) -> int:
        """Why the run ended, as the command line's exit code: a unit lost for good (4, also
        when the run went on with the other units) comes first, then an output that failed
        (5), then how it was stopped (130 Ctrl-C, 143 SIGTERM, 129 SIGHUP, 1 an internal
        error), else 0."""
        code = EXIT_CODES.get(self.stopped_by, 1)
        if code == 4 or self.units_lost:
            return 4
        if self.failed_outputs:
            return OUTPUT_FAILED_EXIT
        return code


class Sink:
    """Base class of every output of a run; each hook does nothing unless overridden."""

    #: a short name for messages, e.g. "report r.json"
    name: str = "output"

    def outputs(self) -> Sequence[str]:
        """The files this sink will create (checked before the run starts)."""
        return ()

    def open(self, ctx: RunContext) -> None:
        """The devices are known; prepare to receive data."""

    def log_samples(self, block: SampleBlock) -> None:
        """A block of calibrated samples of one device."""

    def log_output(self, device: str, out: EngineOutput) -> None:
        """What one engine call made final (events, stance phases, strides, walks, poses,
        diagnostics)."""

    def log_item(self, item: RunItem) -> None:
        """A label, link gap, calibration change, unit status or walk summary."""

    def finish(self, end: RunEnd) -> None:
        """The run ended (any way): write what depends on the whole run."""

    def close(self) -> None:
        """Release files and threads; called always, more than once is harmless."""


__all__ = [
    "EXIT_CODES",
    "OUTPUT_FAILED_EXIT",
    "STOPPED_BY",
    "STOP_SIGNALS",
    "RunContext",
    "RunEnd",
    "RunItem",
    "Sink",
    "stop_signals",
]
