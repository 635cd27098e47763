"""One run: sources → reader threads → processing thread → sinks, for every way shimmerlive runs
(``process``, ``replay``, ``live``, ``demo`` and the panel).

::

    unit / emulator / file ──▶ reader thread ──queue──▶ processing thread ──▶ sinks
    (one per source)           (raw bytes ──▶ the recorder's own thread)    report, CSV, table,
                                                                            Rerun, recorder, LSL…

The order of things is what keeps data safe:

1. :meth:`Run.check` — every output is checked before anything starts (not an input, not another
   output, its folder exists and is writable, no existing file unless ``overwrite``);
2. :meth:`Run.start` — every live unit is connected on the calling thread (a missing port fails
   here, before any file exists; the raw bytes of the handshake are kept for the recorder), then
   the processing thread opens every sink and the readers start;
3. the run goes on until the input ends or :meth:`Run.stop` is called (any thread: Ctrl-C,
   SIGTERM, Stop in the panel) or a unit is lost for good;
4. :meth:`Run.finish` — the readers stop (units told to stop, ports closed), the processing
   thread drains the queue, finishes the engines, builds the report once, hands it to every
   sink's ``finish`` and closes them all; the :class:`~shimmerlive.sinks.base.RunEnd` says how the
   run ended and :attr:`RunEnd.exit_code` what the command line returns.

A sink that fails is logged, closed and dropped; the analysis and the other sinks go on, and the
exit code says an output failed (5). Labels and calibration changes from other threads go
through an unbounded side queue, so a label from the GUI never blocks.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import gc
import logging
import math
import os
import queue
import re
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shimmerlive.algorithms import DeviceResult, EngineOutput
from shimmerlive.algorithms.pathfit import PathFit, fit_to_path, stride_start_xy
from shimmerlive.algorithms.still import StillCheck, check_still
from shimmerlive.algorithms.walks import labels_that_may_name
from shimmerlive.device.session import RECONNECTED
from shimmerlive.device.unit import imu_sensors
from shimmerlive.errors import (
    DeviceTimeout,
    InputError,
    OutputError,
    ShimmerliveError,
    UnitLost,
    UsageError,
)
from shimmerlive.pipeline.bilateral import ClockMap, clock_summaries, walk_parameters
from shimmerlive.pipeline.clipping import ClipCounter
from shimmerlive.pipeline.processor import Processor
from shimmerlive.pipeline.threads import EndOf, SourceReader
from shimmerlive.records import (
    CalibrationChange,
    DeviceInfo,
    FloatArray,
    Label,
    LinkGap,
    MetronomeBeat,
    SampleBlock,
    StancePhase,
    Stride,
    UnitStatus,
    Walk,
    WalkSummary,
    analysed_as,
    merge_label,
    session_with_placement,
    without_redo,
)
from shimmerlive.sinks.base import EXIT_CODES, OUTPUT_FAILED_EXIT, RunContext, RunEnd, RunItem, Sink
from shimmerlive.sources.base import Source

if TYPE_CHECKING:
    from shimmerlive.device.calibration import Calibration
    from shimmerlive.device.session import RawSinkItem

logger = logging.getLogger(__name__)

#: a stance this long reaching the end of the input: the subject stood at the end, the last
#: walk was complete (walking stances last 0.4–1 s)
STANDING_AT_END_S = 1.2
#: a walk is measured against its known path only when its distance is within this share of
#: the path's length (else it walked part of it, or another way)
PATH_LENGTH_TOLERANCE = 0.25
#: standing stance phases (of :data:`STANDING_AT_END_S` or more) kept per unit, to tell a walk's
#: start cut by a link gap (walking stances are never kept: a walk of more strides than this
#: pushed the standing before it out)
KEPT_STANCES = 512

#: the longest baseline whose samples are kept for its still check (the newest part)
MAX_BASELINE_S = 120.0
#: a baseline is judged still up to this long before the walk after it starts (the start of
#: its first stride, the last mid-stance before the first toe off): a Next pressed a moment
#: after the subject set off must not count the first steps as unrest in the baseline
WALK_ONSET_MARGIN_S = 1.0
#: the newest samples always kept for a baseline label that comes in after its start (a
#: label is stamped with the sensor time it was set at, and reaches the processing thread a
#: little later: much later with an emulated unit at many times real time)
BASELINE_PREROLL_S = 10.0
#: baselines whose samples are kept at once (the one a walk started from, and the next one,
#: which may begin before the analysis has seen that walk end)
KEPT_BASELINES = 2


@dataclass
class _KeptBaseline:
    """A baseline label and its samples, per device (the newest :data:`MAX_BASELINE_S`)."""

    label: Label
    blocks: dict[str, list[SampleBlock]] = field(default_factory=dict)

    def keeps(self, block: SampleBlock) -> bool:
        end = self.label.end_s
        return float(block.t_s[-1]) >= self.label.start_s and (
            end is None or float(block.t_s[0]) <= end
        )

    def add(self, block: SampleBlock) -> None:
        kept = self.blocks.setdefault(block.device, [])
        kept.append(block)
        while len(kept) > 1 and kept[-1].t_s[-1] - kept[1].t_s[0] > MAX_BASELINE_S:
            kept.pop(0)

    def check(self, device: str, until_s: float) -> StillCheck | None:
        """The still check of the baseline's samples up to ``until_s`` (``None``: none)."""
        lab = self.label
        end = min(until_s, math.inf if lab.end_s is None else lab.end_s)
        blocks = [
            b.slice(
                int(np.searchsorted(b.t_s, lab.start_s)),
                int(np.searchsorted(b.t_s, end, side="right")),
            )
            for b in self.blocks.get(device, [])
        ]
        block = _join_blocks(device, [b for b in blocks if len(b)], MAX_BASELINE_S)
        if block is None or end <= lab.start_s:
            return None
        return check_still(block, min_duration_s=min(1.0, 0.5 * (end - lab.start_s)))


WalkAssessor = Callable[[Walk, Sequence[Stride], "WalkFacts"], WalkSummary]


@dataclass(frozen=True)
class WalkFacts:
    """What the run knows about one walk besides the engine's walk and strides: the label in
    force (target cadence, expected distance), link health and clipping during the walk, and
    whether the baseline before it was still (``None`` when there was no baseline)."""

    label: Label | None
    lost_samples: int
    gaps: int  # link gaps (LinkGap.kind "link")
    clipped: Mapping[str, int]
    baseline_still: bool | None
    baseline_reason: str
    preset: str
    channels: tuple[str, ...] = ()  # the unit's tri-axial sensors (which clipping matters)
    cut_short: bool = False  # the run ended while the walk went on
    cut_start: bool = False  # the run began while the walk went on (no standing before it)
    link_cut: bool = False  # a link gap cut the walk's start or end off
    sample_rate_hz: float = 0.0  # the unit's sample rate (0: not known)
    lost_packets: int = 0  # stretches of lost packets the filter bridged (kind "packets")
    marks: int = 0  # markers of implausible samples (kind "mark")
    unit_lost: bool = False  # the unit was lost for good (the walk ended with its last sample)


@dataclass
class Status:
    """A snapshot of a run for the panel or a status line (copied, never shared)."""

    samples: dict[str, int] = field(default_factory=dict)
    strides: dict[str, int] = field(default_factory=dict)
    last_t_s: dict[str, float] = field(default_factory=dict)
    finished: bool = False
    gaps: dict[str, int] = field(default_factory=dict)  # link gaps (LinkGap.kind "link")
    gap_samples: dict[str, int] = field(default_factory=dict)  # samples lost, all kinds
    lost_packets: dict[str, int] = field(default_factory=dict)  # kind "packets"
    last_stride: dict[str, Stride] = field(default_factory=dict)
    sink_errors: list[str] = field(default_factory=list)
    lost_samples: dict[str, int] = field(default_factory=dict)
    reconnects: dict[str, int] = field(default_factory=dict)
    battery_mv: dict[str, float | None] = field(default_factory=dict)
    clipped: dict[str, dict[str, int]] = field(default_factory=dict)
    packet_rate_hz: dict[str, float] = field(default_factory=dict)
    walks: list[WalkSummary] = field(default_factory=list)
    label: Label | None = None
    #: units lost for good (reconnection given up) while others went on: device → why
    units_lost: dict[str, str] = field(default_factory=dict)
    #: units whose link is being reopened now
    reconnecting: set[str] = field(default_factory=set)

    def copy(self) -> Status:
        return replace(
            self,
            samples=dict(self.samples),
            strides=dict(self.strides),
            last_t_s=dict(self.last_t_s),
            gaps=dict(self.gaps),
            gap_samples=dict(self.gap_samples),
            lost_packets=dict(self.lost_packets),
            last_stride=dict(self.last_stride),
            sink_errors=list(self.sink_errors),
            lost_samples=dict(self.lost_samples),
            reconnects=dict(self.reconnects),
            battery_mv=dict(self.battery_mv),
            clipped={d: dict(c) for d, c in self.clipped.items()},
            packet_rate_hz=dict(self.packet_rate_hz),
            units_lost=dict(self.units_lost),
            reconnecting=set(self.reconnecting),
            walks=list(self.walks),
        )


# -- output checks -------------------------------------------------------------------------------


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


def check_output_kinds(
    named: Mapping[str, str | None],
    inputs: Sequence[str] = (),
    flags: Mapping[str, str] | None = None,
) -> None:
    """Refuse (UsageError, exit 2) an output (``named``: :data:`OUTPUT_KINDS` key → path) whose
    file name does not end in the extension of what is written there, or that two outputs
    share (named by their flags: ``flags`` maps a key to the command's own, e.g. ``-o``). A
    name that is a folder, a link or an input is left to :func:`check_outputs`, whose message
    says what would be destroyed."""
    given = {k: v for k, v in named.items() if isinstance(v, str) and v}
    protected = {Path(p).resolve() for p in inputs}
    for attr, value in given.items():
        real = Path(value).resolve()
        if os.path.isdir(value) or os.path.islink(value) or real in protected:
            continue
        same = [a for a, v in given.items() if Path(v).resolve() == real]
        if len(same) > 1:
            given_as = " and ".join(_flag(a, flags) for a in same)
            raise UsageError(f"{given_as} both name {value}; each output needs its own file name")
        ext, what = OUTPUT_KINDS[attr]
        if real.exists() and not real.is_file() and not real.is_dir():
            continue  # a device, pipe or socket: check_outputs says so (not "end in .csv")
        if os.path.splitext(value)[1].lower() != ext:
            flag = _flag(attr, flags)
            stem = os.path.splitext(value)[0]
            if value == "-":  # standard output: "(e.g. -.json)" was no advice
                raise UsageError(
                    f"{flag} -: {flag} writes {what} to a file, not to standard output; give "
                    f"a file name (e.g. out{ext})"
                )
            raise UsageError(
                f"{flag} {value}: {flag} writes {what}, so its name must end in {ext} "
                f"(e.g. {stem or 'out'}{ext})"
            )


def _flag(attr: str, flags: Mapping[str, str] | None) -> str:
    """The command-line flag of an output (``record`` is ``--record``, or ``-o`` where the
    command says so)."""
    return (flags or {}).get(attr) or "--" + attr.replace("_", "-")


def check_outputs(
    outputs: Sequence[str],
    inputs: Sequence[str] = (),
    *,
    overwrite: bool = False,
    replace_hint: bool = True,
) -> None:
    """Refuse (UsageError, exit 2) an output that is an input or another output (by real path:
    symlinks and ``..`` resolved), that is a symbolic link or not a regular file (a device such
    as /dev/full, a pipe), whose folder is missing or read-only, or that exists and may not be
    replaced (``overwrite`` False)."""
    seen: dict[Path, str] = {}
    protected = {Path(p).resolve(): p for p in inputs}
    for out in outputs:
        real = Path(out).resolve()
        if real in protected:
            raise UsageError(
                f"{out}: is the input {protected[real]}; writing it would destroy the input — "
                "choose another output name"
            )
        if real in seen:
            raise UsageError(
                f"{out}: is also given as {seen[real]}; each output needs its own file name"
            )
        seen[real] = out
        if os.path.islink(out):
            # the file is written beside it and renamed over it: the link would become a file
            # and what it points to would stay as it was
            raise UsageError(
                f"{out}: is a symbolic link (to {os.readlink(out)}); give the name of the file "
                "itself, or another name"
            )
        if real.exists() and not real.is_file() and not real.is_dir():
            raise UsageError(
                f"{out}: is not a regular file (a device, pipe or socket); outputs are written "
                "as files: give a file name"
            )
        folder = real.parent
        if not folder.is_dir():
            raise UsageError(f"{out}: folder {folder} does not exist; create it or write elsewhere")
        if not os.access(folder, os.W_OK | os.X_OK) or not _can_create_in(folder):
            raise UsageError(f"{out}: folder {folder} is not writable; write elsewhere")
        if real.is_dir():
            raise UsageError(
                f"{out}: is a folder; give the name of a file in it, e.g. {Path(out) / 'out'} "
                "with the output's extension (.json, .csv, .rrd, .mcap)"
            )
        if real.exists() and not overwrite:
            # every output that exists, at once: found one at a time, each try costs a run
            kept = [o for o in outputs if Path(o).resolve().is_file()]
            # (``replace_hint`` False: the caller has no --overwrite, the panel say)
            if len(kept) > 1:
                hint = " (or pass --overwrite to replace them)" if replace_hint else ""
                raise UsageError(f"{', '.join(kept)}: exist and are kept; choose other names{hint}")
            hint = " (or pass --overwrite to replace it)" if replace_hint else ""
            raise UsageError(f"{out}: exists and is kept; choose another name{hint}")


# -- the processing thread -----------------------------------------------------------------------


class _Processing(threading.Thread):
    """Owns the processor and the sinks; every sink method runs here."""

    def __init__(self, run: Run) -> None:
        super().__init__(name="shimmerlive-processing", daemon=True)
        self.run_ = run
        self.opened = threading.Event()
        self.open_error: BaseException | None = None
        self.error: BaseException | None = None
        self.end: RunEnd | None = None

    def run(self) -> None:
        run = self.run_
        try:
            run._open_sinks()
        except BaseException as exc:
            self.open_error = exc
            self.opened.set()
            run._close_sinks()
            return
        self.opened.set()
        # what exists now (modules, the sinks' set-up) lives for the whole run: out of the
        # collector's way, a full collection no longer walks it (about 70 ms of pause each
        # time, which a live run at 1024 Hz falls behind by)
        gc.freeze()
        try:
            run._process_until_end()
        except InputError as exc:  # the input itself is bad: no output is committed
            run._fatal = exc
        except BaseException as exc:  # a bug in the engine or the run: keep what we have
            logger.error("processing failed: %s", exc, exc_info=True)
            self.error = exc
            run._stopped_by = run._stopped_by or "error"
            run._message = run._message or f"processing failed: {type(exc).__name__}: {exc}"
        try:
            if run._fatal is None:
                self.end = run._finish_sinks()
        except BaseException as exc:
            logger.error("finishing the outputs failed: %s", exc, exc_info=True)
            self.error = self.error or exc
        finally:
            run._close_sinks()


class Run:
    """A run of ``sources`` through ``preset`` into ``sinks``.

    Parameters
    ----------
    sources
        File sources (their devices known) or live device sources (``connect()`` gives their
        :class:`~shimmerlive.records.DeviceInfo`; ``request_stop()`` ends their stream).
    sinks
        Every output (:class:`~shimmerlive.sinks.base.Sink`).
    speed
        Replay pacing, × real time by sensor time; ``None`` as fast as possible (live sources
        pace themselves).
    inputs
        Paths no output may overwrite (the input files).
    labels
        Labels in force from the start (e.g. ``--label``, a simulated scenario's walks).
    session
        The session record (subject, name, operator, notes, protocol, placement per unit).
    truth
        Ground truth JSON of a simulated session (for the Rerun map and the benchmarks).
    known_path
        The walks' known paths (a protocol's, ``process --known-path``), for the Rerun map.
    assess_walk
        Turns each walk, as it ends, into its :class:`~shimmerlive.records.WalkSummary` row with
        a verdict; ``None`` for no rows.
    """

    def __init__(
        self,
        sources: Sequence[Source],
        *,
        sinks: Sequence[Sink] = (),
        preset: str = "default",
        settings: Mapping[str, Any] | None = None,
        speed: float | None = None,
        inputs: Sequence[str] = (),
        overwrite: bool = False,
        labels: Sequence[Label] = (),
        session: Mapping[str, Any] | None = None,
        truth: Mapping[str, Any] | None = None,
        known_path: Mapping[str, Any] | None = None,
        assess_walk: WalkAssessor | None = None,
        source_path: str | None = None,
        source_format: str | None = None,
        queue_items: int = 256,
        status_interval_s: float = 1.0,
        keep_recent_s: float = 5.0,
        require_samples: bool = False,
    ) -> None:
        self.sources = list(sources)
        self.sinks: list[Sink] = list(sinks)
        self.preset = preset
        self.settings = dict(settings or {})
        self.speed = speed
        self.inputs = list(inputs)
        self.overwrite = overwrite
        self.initial_labels = list(labels)
        self.session_record = dict(session or {})
        self.truth = truth
        self.known_path = known_path
        self._path_fitted: set[tuple[str, str, float]] = set()  # (unit, label, its start)
        self.assess_walk = assess_walk
        self.source_path = source_path
        self.source_format = source_format
        self.status_interval_s = status_interval_s
        self.keep_recent_s = keep_recent_s
        self.require_samples = require_samples
        self.devices: list[DeviceInfo] = []
        self.processor: Processor | None = None
        self.context: RunContext | None = None
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=queue_items)
        self._control: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._readers: list[SourceReader] = []
        self._processing: _Processing | None = None
        self._stop_requested = threading.Event()
        self._stopped_by: str | None = None
        self._message = ""
        self._status = Status()
        self._status_lock = threading.Lock()
        self._recent: dict[str, deque[SampleBlock]] = {}
        self._failed: list[str] = []  # outputs that failed (exit 5)
        #: units lost for good (device → the one-line why), in the order they were lost
        self._units_lost: dict[str, str] = {}
        self._ending_unit = ""  # the unit whose loss ended the run
        self._lost_lock = threading.Lock()
        self._finished_devices: set[str] = set()  # engines finished before the run's end
        #: units a replayed recording says were lost for good (its run's loss, not this one's)
        self._recorded_lost: dict[str, str] = {
            dev: why for src in self.sources for dev, why in getattr(src, "units_lost", {}).items()
        }
        self._labels: list[Label] = []
        self._open_label: Label | None = None
        self._clips: dict[str, ClipCounter] = {}
        self._next_status: dict[str, float] = {}
        self._rate_mark: dict[str, tuple[float, int]] = {}
        self._clip_log: dict[str, list[tuple[FloatArray, str]]] = {}  # clipped samples' times
        # holes in a file's samples, per device: (start_s, end_s, samples lost); a live unit's
        # and a recording's come as link gaps instead (docs/interfaces.md)
        self._data_gaps: dict[str, list[tuple[float, float, int]]] = {}
        #: per device, samples whose time, accelerometer or gyroscope is not a number
        self._nonfinite: dict[str, int] = {}
        self._last_sample: dict[str, tuple[int, float]] = {}  # (seq, t_s) of the last sample
        self.clock = ClockMap()
        self._baselines: deque[_KeptBaseline] = deque(maxlen=KEPT_BASELINES)
        self._preroll: dict[str, deque[SampleBlock]] = {}
        self._fatal: InputError | None = None
        self._beats: list[MetronomeBeat] = []
        self._finishing = False
        self._engine_held: dict[str, list[SampleBlock]] = {}
        #: units streaming now (not files): blocks are merged and held for the engine
        self._live = any(hasattr(src, "connect") for src in self.sources)
        self._last_stance: dict[str, StancePhase] = {}
        self._first_stance: dict[str, StancePhase] = {}
        self._first_t: dict[str, float] = {}  # each unit's first sample
        #: each unit's recent standing stance phases: whether it stood between a link gap and a
        #: walk
        self._stances: dict[str, deque[StancePhase]] = {}
        self._results: list[DeviceResult] | None = None
        self._raw_pending: list[RawSinkItem] = []
        self._raw_ready = False
        self._raw_lock = threading.Lock()
        self._started = False
        self._finished = False
        self._cleanups: list[Callable[[], Any]] = []

    # -- before the start ------------------------------------------------------------------

    def add_cleanup(self, fn: Callable[[], Any]) -> None:
        """Call ``fn`` once the run has finished (or failed to start), e.g. stop an emulator."""
        self._cleanups.append(fn)

    def _cleanup(self) -> None:
        while self._cleanups:
            fn = self._cleanups.pop()
            try:
                fn()
            except Exception as exc:
                logger.warning("cleaning up after the run: %s", exc)

    def outputs(self) -> list[str]:
        """Every file the sinks will write."""
        return [p for s in self.sinks for p in s.outputs()]

    def check(self) -> None:
        """Check every output before anything starts (UsageError, exit 2)."""
        check_outputs(self.outputs(), self.inputs, overwrite=self.overwrite)

    def on_raw(self, chunk: RawSinkItem) -> None:
        """Raw bytes (and link events) from a unit (its reader thread, or the controlling
        thread while it connects): handed to the sinks that record them; kept until they are
        open."""
        with self._raw_lock:
            if not self._raw_ready:
                self._raw_pending.append(chunk)
                return
        self._raw_to_sinks(chunk)

    def _raw_to_sinks(self, chunk: RawSinkItem) -> None:
        for sink in list(self.sinks):
            log_raw = getattr(sink, "log_raw", None)
            if log_raw is None:
                continue
            try:
                log_raw(chunk)
            except Exception as exc:  # the sink says so again on the processing thread
                logger.debug("%s: raw bytes not recorded: %s", sink.name, exc)

    # -- lifecycle (controlling thread) ----------------------------------------------------

    def start(self) -> None:
        """Check the outputs, connect every unit, open the sinks and start the threads.

        On any failure everything opened so far is closed again and the error raised (a
        DeviceError for a unit): no output file is left behind.
        """
        if self._started:
            raise RuntimeError("a Run starts once")
        self._started = True
        try:
            self._start()
        except BaseException:
            self._cleanup()
            raise

    def _start(self) -> None:
        self.check()
        try:
            self._connect()
        except BaseException:
            self._close_sources()
            for sink in self.sinks:
                with contextlib.suppress(Exception):
                    sink.close()
            raise
        self.processor = Processor(preset=self.preset, devices=self.devices, settings=self.settings)
        self.processor.walk_numbers.to_common = self._on_host_clock
        self.context = RunContext(
            devices=tuple(self.devices),
            preset=self.preset,
            settings=self.processor.effective_settings,
            source_path=self.source_path or ",".join(s.path for s in self.sources),
            source_format=self.source_format or _common_format(self.sources),
            live=any(hasattr(s, "connect") for s in self.sources),
            session=self.session_record,
            truth=self.truth,
            known_path=self.known_path,
        )
        for info in self.devices:
            self._clips[info.device] = ClipCounter(info)
            self._status.clipped[info.device] = dict(self._clips[info.device].counts)
        self._processing = _Processing(self)
        self._processing.start()
        self._processing.opened.wait()
        if self._processing.open_error is not None:
            self._close_sources()
            raise self._processing.open_error
        self._readers = [SourceReader(s, self._queue, speed=self.speed) for s in self.sources]
        for reader in self._readers:
            reader.start()

    def _close_sources(self) -> None:
        """Release every unit connected so far (a start that failed)."""
        for src in self.sources:
            close = getattr(src, "close", None)
            if close is not None:
                with contextlib.suppress(Exception):
                    close()

    def _connect(self) -> None:
        for src in self.sources:
            connect = getattr(src, "connect", None)
            if connect is not None and not src.devices:
                connect()
            self.devices.extend(src.devices)
        names = [d.device for d in self.devices]
        if len(set(names)) != len(names):
            raise UsageError(f"two devices share a label ({', '.join(names)}); label each")

    @property
    def running(self) -> bool:
        return self._processing is not None and self._processing.is_alive() and not self._finished

    def poll(self, timeout_s: float = 0.2) -> bool:
        """Wait up to ``timeout_s``; True while the run goes on. A unit lost for good stops
        the run (``stopped_by`` ``unit_lost``); nothing is raised here."""
        assert self._processing is not None, "start() first"
        self._processing.join(timeout_s)
        self._check_readers()
        return self._processing.is_alive() and not self._stop_requested.is_set()

    def _check_readers(self) -> None:
        """A source that died ends the run: a bad file is the run's own error (nothing is
        committed). A unit lost for good while other units still stream is warned about once
        and the run goes on with the others (its samples so far are analysed; the exit code
        is 4 at the end); the last unit lost ends it as ``unit_lost`` (everything is
        written)."""
        with self._lost_lock:
            for reader in self._readers:
                err = reader.error
                if err is None:
                    continue
                if isinstance(err, UnitLost):
                    # also after a stop: two units lost at once are both lost (the second was
                    # skipped once the first had stopped the run)
                    self._unit_lost(reader, str(err))
                elif self._stop_requested.is_set():
                    continue  # what the stop itself ended (a wait for the unit) is no loss
                elif isinstance(err, ShimmerliveError) and not isinstance(err, InputError):
                    self._unit_lost(reader, str(err))
                elif isinstance(err, InputError):
                    self._fatal = err
                    self.stop("error", message=str(err))
                else:
                    self.stop("error", message=f"{type(err).__name__}: {err}")

    def _unit_lost(self, reader: SourceReader, why: str) -> None:
        device = _reader_device(reader)
        if device in self._units_lost:
            return
        self._units_lost[device] = why
        with self._status_lock:
            self._status.units_lost[device] = why
        others = [
            _reader_device(r)
            for r in self._readers
            if r is not reader and r.error is None and r.is_alive()
        ]
        if not others:
            if not self._stop_requested.is_set():  # the first reason given counts
                self._ending_unit = device
            # named as the first one was ("right: …", not only its port)
            self.stop(
                "unit_lost", message=why if why.startswith(f"{device}:") else f"{device}: {why}"
            )
            return
        reconnecting = {
            getattr(src, "label", None)
            for src in self.sources
            if getattr(getattr(src, "session", None), "reconnecting", False)
        }
        going = ", ".join(f"{d} (reconnecting)" if d in reconnecting else d for d in others)
        logger.warning("%s: lost for good, the run goes on with %s (%s)", device, going, why)

    @property
    def stop_reason(self) -> str | None:
        """Why a stop was asked for (``"interrupt"``, ``"sigterm"``, ``"user"`` …), or
        ``None`` while none was."""
        return self._stopped_by if self._stop_requested.is_set() else None

    def stop(self, stopped_by: str = "user", *, message: str = "") -> None:
        """Ask the run to end (any thread; the first reason given counts)."""
        if not self._stop_requested.is_set():
            self._stopped_by = stopped_by
            self._message = message
            self._stop_requested.set()
        for src in self.sources:  # also a unit still connecting or reconnecting
            request_stop = getattr(src, "request_stop", None)
            if request_stop is not None:
                request_stop()
        for reader in self._readers:
            reader.stopping.set()
            reader._wake()

    def finish(self, timeout_s: float = 60.0) -> RunEnd:
        """Wait for the input to end (or the stop asked for), finish the analysis and every
        sink; how the run ended. Idempotent."""
        assert self._processing is not None, "start() first"
        if self._stop_requested.is_set():
            self.stop(self._stopped_by or "user")
        deadline = time.monotonic() + timeout_s
        while self._processing.is_alive():
            self.poll(0.1)
            if self._stop_requested.is_set() and time.monotonic() > deadline:
                logger.error("the run did not finish within %.0f s", timeout_s)
                break
        for reader in self._readers:
            reader.stopping.set()
            reader._wake()
            reader.join(10.0)
        self._processing.join(timeout_s)
        self._finished = True
        self._cleanup()
        if self._fatal is not None:  # a bad input file: nothing was committed
            raise self._fatal
        end = self._processing.end
        if end is None:
            err = self._processing.error
            end = RunEnd(
                stopped_by=self._stopped_by or "error",
                results=[],
                report={},
                message=self._message or (f"{err}" if err else "the run did not finish"),
                failed_outputs=list(self._failed) or ["the outputs were not finished"],
                units_lost=dict(self._units_lost),
                ending_unit=self._ending_unit,
            )
        return end

    def run_to_end(self, on_tick: Callable[[Status], None] | None = None) -> RunEnd:
        """start(), poll until the end, finish(). Ctrl-C (KeyboardInterrupt) ends the run as
        ``interrupt``: everything is still written."""
        self.start()
        try:
            while self.poll():
                if on_tick is not None:
                    on_tick(self.status())
        except KeyboardInterrupt:
            self.stop("interrupt")
        return self.finish()

    # -- any thread ------------------------------------------------------------------------

    def status(self) -> Status:
        """A snapshot (any thread)."""
        with self._status_lock:
            status = self._status.copy()
        status.sink_errors = list(self._failed)
        status.label = self._open_label or _label_in_force(self._labels, status.last_t_s)
        for src in self.sources:
            session = getattr(src, "session", None)
            label = getattr(src, "label", None)
            if session is None or label is None:
                continue
            status.lost_samples[label] = int(session.lost_samples)
            status.reconnects[label] = int(session.reconnects)
            status.battery_mv[label] = session.battery_mv
            if getattr(session, "reconnecting", False):
                status.reconnecting.add(label)
        return status

    @property
    def current_label(self) -> Label | None:
        return self._open_label

    @property
    def labels(self) -> list[Label]:
        return list(self._labels)

    def now_s(self) -> float:
        """The latest sensor time any device reached."""
        with self._status_lock:
            return max(self._status.last_t_s.values(), default=0.0)

    def set_notes(self, text: str) -> None:
        """The session's notes, changed while it runs (thread-safe: one key of the record,
        read when the report and the recording are finished)."""
        self.session_record["notes"] = text.strip()

    def add_label(
        self,
        text: str,
        *,
        kind: str = "",
        target_ppm: float | None = None,
        expected_distance_m: float | None = None,
        at_s: float | None = None,
    ) -> Label:
        """Start a session label now (closing the one in force); any thread, never blocks."""
        now = self.now_s() if at_s is None else at_s
        if self._open_label is not None:
            closed = replace(self._open_label, end_s=now)
            self._control.put(closed)
        label = Label(
            text,
            now,
            host_time_ns=time.time_ns(),
            kind=kind,
            target_ppm=target_ppm,
            expected_distance_m=expected_distance_m,
        )
        self._open_label = label
        self._control.put(label)
        return label

    def end_label(self, *, at_s: float | None = None) -> Label | None:
        """End the label in force now (the protocol's last step is over): no label is in
        force after it; returns the label closed, or ``None`` when there was none."""
        if self._open_label is None:
            return None
        closed = replace(self._open_label, end_s=self.now_s() if at_s is None else at_s)
        self._open_label = None
        self._control.put(closed)
        return closed

    def inject(self, item: Label | LinkGap | CalibrationChange | MetronomeBeat) -> None:
        """Hand an item to the processing thread, in order with what it is doing (any thread)."""
        self._control.put(item)

    def recent(self, device: str, window_s: float) -> SampleBlock | None:
        """The last ``window_s`` of ``device``'s samples as one block (any thread)."""
        with self._status_lock:
            blocks = [b for b in self._recent.get(device, ()) if len(b)]
        return _join_blocks(device, blocks, window_s)

    def still_check(self, window_s: float = 2.0, **limits: float) -> dict[str, StillCheck]:
        """The standing-baseline check of every unit over its last ``window_s`` (any thread)."""
        out = {}
        for info in self.devices:
            block = self.recent(info.device, window_s)
            if block is None:
                block = SampleBlock(info.device, np.zeros(0), np.zeros(0, dtype=np.int64), {})
            out[info.device] = check_still(block, **limits)
        return out

    def record_calibration(self, check: StillCheck) -> CalibrationChange:
        """Record a measured gyro offset as a calibration change (any thread)."""
        change = CalibrationChange(
            device=check.device,
            t_s=check.end_s,
            description=check.describe() + " (measured; not written to the unit)",
            host_time_ns=time.time_ns(),
        )
        self._control.put(change)
        return change

    def write_calibration(
        self, device: str, calibrations: Mapping[str, Calibration], timeout_s: float = 15.0
    ) -> CalibrationChange:
        """Write ``calibrations`` (per sensor) to a live unit and read them back (any thread;
        waits at most ``timeout_s``). The unit's reader thread does it between two reads; the
        change it hands out is recorded in order with the samples, and the new calibration is
        in force from then on. Raises :class:`UsageError` for a unit that is not a live one
        (a file, a simulation) and the unit's :class:`DeviceError` when it refuses."""
        for source in self.sources:
            call = getattr(source, "call", None)
            if call is None or device not in {d.device for d in source.devices}:
                continue
            future = call(lambda session: session.write_calibration(calibrations))
            return self._wait_for_write(device, future, timeout_s)
        raise UsageError(
            f"{device} is not a connected unit: a calibration can only be written to a unit "
            "streaming over a port (save it for the unit instead)"
        )

    def accepts_calibration(self) -> bool:
        """Whether :meth:`write_calibration` can reach a unit of this run (a live one)."""
        return any(hasattr(source, "call") for source in self.sources)

    @staticmethod
    def _wait_for_write(device: str, future: Any, timeout_s: float) -> CalibrationChange:
        try:
            change: CalibrationChange = future.result(timeout=timeout_s)
        except concurrent.futures.TimeoutError:
            future.cancel()
            raise DeviceTimeout(
                f"{device}: the unit did not take the calibration within {timeout_s:.0f} s; "
                "check the link and write it again"
            ) from None
        except concurrent.futures.CancelledError:
            raise UsageError(
                f"{device}: the unit stopped streaming before the calibration was written"
            ) from None
        return change

    # -- the processing thread -------------------------------------------------------------

    def _open_sinks(self) -> None:
        assert self.context is not None
        opened: list[Sink] = []
        for sink in self.sinks:
            try:
                sink.open(self.context)
            except ShimmerliveError:
                raise
            except Exception as exc:
                raise OutputError(f"{sink.name}: cannot be opened ({exc})") from exc
            opened.append(sink)
        with self._raw_lock:
            pending, self._raw_pending = self._raw_pending, []
            self._raw_ready = True
        for chunk in pending:
            self._raw_to_sinks(chunk)
        for label in self.initial_labels:
            self._handle_item(label)
            if label.end_s is None:
                self._open_label = label

    def _process_until_end(self) -> None:
        ended = 0
        producers = len(self.sources)
        # live, the blocks that waited in the queue (the analysis fell behind) are analysed as
        # one: the engine's cost is per block, so a backlog is worked off instead of growing
        merge = self._live
        held: list[Any] = []
        while True:
            self._drain_control()
            try:
                item = held.pop() if held else self._queue.get(timeout=0.1)
            except queue.Empty:
                continue
            if merge and isinstance(item, SampleBlock):
                item = self._merge_waiting(item, held)
            if isinstance(item, EndOf):
                self._check_readers()  # a reader sets its error before its end marker
                ended += 1
                if ended >= producers:
                    break
                self._source_ended(item.source)
                continue
            if isinstance(item, SampleBlock):
                self._handle_block(item)
            else:
                self._handle_item(item)
        self._drain_control()
        if self._fatal is not None:
            raise self._fatal
        assert self.processor is not None
        self._flush_engine()
        self._finishing = True  # walks closed from here on were open when the input ended
        self._results = self.processor.finish_outputs(self._handle_output)
        stopped = self._stop_requested.is_set()  # Ctrl-C before the first block is no bad file
        if self.require_samples and not stopped and not any(r.samples for r in self._results):
            raise InputError(
                f"{self.source_path or self.sources[0].path}: holds no samples to analyse "
                "(empty, or cut before the first data); check the file"
            )

    def _merge_waiting(self, block: SampleBlock, held: list[Any]) -> SampleBlock:
        """``block`` joined with the blocks of its unit that wait next in the queue (up to
        ``MERGE_MAX_S`` of sensor time, so what the run reports moves on as before); the first
        other item is put in ``held``."""
        blocks = [block]
        start = float(block.t_s[0]) if len(block) else math.inf
        while not (len(blocks[-1]) and float(blocks[-1].t_s[-1]) - start >= MERGE_MAX_S):
            try:
                nxt = self._queue.get_nowait()
            except queue.Empty:
                break
            if not (isinstance(nxt, SampleBlock) and _joinable(blocks[-1], nxt)):
                held.append(nxt)
                break
            blocks.append(nxt)
            if start == math.inf and len(nxt):
                start = float(nxt.t_s[0])
        return blocks[0] if len(blocks) == 1 else _join(blocks)

    def _feed_engine(self, block: SampleBlock) -> EngineOutput | None:
        """The engine's share of a block. Live, a unit's blocks are held until they span
        :data:`ENGINE_HOLD_S` and analysed as one (the engine costs about 1 ms a block, and a
        51.2 Hz unit sends one sample a block); the results are the same for any blocks, only
        up to 0.1 s later. Every other output gets each block at once."""
        assert self.processor is not None
        if not self._live:
            return self.processor.feed_block(block)
        held = self._engine_held.setdefault(block.device, [])
        if held and not _joinable(held[-1], block):
            self._flush_engine(block.device)
            held = self._engine_held.setdefault(block.device, [])
        held.append(block)
        first = next((b for b in held if len(b)), None)
        if first is None or float(block.t_s[-1]) - float(first.t_s[0]) < ENGINE_HOLD_S:
            return None
        self._engine_held[block.device] = []
        return self.processor.feed_block(held[0] if len(held) == 1 else _join(held))

    def _lost_why(self, device: str) -> str | None:
        """Why ``device`` was lost for good, in this run or in the one a replayed recording
        holds (``None``: it was not)."""
        return self._units_lost.get(device, self._recorded_lost.get(device))

    def _source_ended(self, source: object) -> None:
        """A unit lost for good while others stream: its engine finishes now, so its walk in
        progress ends (with its row and verdict) when the unit was lost, not at the run's end."""
        assert self.processor is not None
        for info in getattr(source, "devices", None) or ():
            device = info.device
            if device not in self._units_lost or device in self._finished_devices:
                continue
            self._flush_engine(device)
            self._finished_devices.add(device)  # its walk, closed now, was open at the loss
            out = self.processor.finish_device(device)
            if out is not None:
                self._handle_output(device, out)

    def _flush_engine(self, device: str | None = None) -> None:
        """Hand the held blocks to the engine now (before a label or gap reaches it, and at
        the end, so the engine sees everything in the order it came)."""
        assert self.processor is not None
        for dev in [device] if device is not None else list(self._engine_held):
            held = self._engine_held.pop(dev, [])
            if held:
                out = self.processor.feed_block(held[0] if len(held) == 1 else _join(held))
                if out is not None:
                    self._handle_output(dev, out)

    def _drain_control(self) -> None:
        while True:
            try:
                item = self._control.get_nowait()
            except queue.Empty:
                return
            self._handle_item(item)

    def _handle_block(self, block: SampleBlock) -> None:
        assert self.processor is not None
        dev = block.device
        output = self._feed_engine(block)
        self.clock.add(block)
        self._to_sinks("log_samples", block)
        if not self._live and len(block):
            self._note_data_gaps(block)
        clipped = self._clips[dev].update(block) if dev in self._clips else {}
        if clipped and len(block):
            # each clipped sample at its own time: a file's blocks span many seconds, and a
            # walk counts only the samples within it
            masks = self._clips[dev].last_clipped
            self._clip_log.setdefault(dev, []).extend(
                (np.asarray(block.t_s)[masks[ch]], ch) for ch in clipped
            )
        if len(block):
            self._first_t.setdefault(dev, float(block.t_s[0]))
            for baseline in self._baselines:
                if baseline.keeps(block):
                    baseline.add(block)
            preroll = self._preroll.setdefault(dev, deque())
            preroll.append(block)
            while float(block.t_s[-1]) - float(preroll[0].t_s[-1]) > BASELINE_PREROLL_S:
                preroll.popleft()
        with self._status_lock:
            st = self._status
            st.samples[dev] = st.samples.get(dev, 0) + len(block)
            if len(block):
                st.last_t_s[dev] = float(block.t_s[-1])
            if dev in self._clips:
                st.clipped[dev] = dict(self._clips[dev].counts)
            self._keep_recent(block)
        if output is not None:
            self._handle_output(dev, output)
        if len(block):
            self._maybe_status(dev, float(block.t_s[-1]))

    def _began_walking(self, device: str, walk: Walk, within_s: float) -> bool:
        """Whether the input began during ``walk`` (the mirror of a run that ended before the
        walk did; an input begun mid-walk read valid, its first strides missing): the unit was
        moving at the input's first sample (its first stance begins later, and is no standing)
        and the walk starts from that first stance. An input that begins in a stance is not
        judged: a walking stance and a short standing before setting off (0.3-0.8 s, a whole
        walk) look alike in their lengths, and taking one for the other cost whole walks their
        closure."""
        first = self._first_stance.get(device)
        if first is None or walk.start_s > first.end_s + within_s:
            return False
        if first.end_s - first.start_s >= STANDING_AT_END_S:
            return False
        t0 = self._first_t.get(device, first.start_s)
        info = next((d for d in self.devices if d.device == device), None)
        period = 1.0 / info.sample_rate_hz if info is not None and info.sample_rate_hz else 0.02
        return first.start_s > t0 + 2.0 * period

    def _handle_output(self, device: str, out: EngineOutput) -> None:
        self._to_sinks("log_output", device, out)
        if out.stance_phases:
            self._last_stance[device] = out.stance_phases[-1]
            self._first_stance.setdefault(device, out.stance_phases[0])
            kept = self._stances.setdefault(device, deque(maxlen=KEPT_STANCES))
            kept.extend(
                st for st in out.stance_phases if st.end_s - st.start_s >= STANDING_AT_END_S
            )
        if out.strides:
            with self._status_lock:
                st = self._status
                st.strides[device] = st.strides.get(device, 0) + len(out.strides)
                st.last_stride[device] = out.strides[-1]
        for walk in out.walks:
            self._walk_ended(device, walk)

    def _handle_item(self, item: RunItem) -> None:
        assert self.processor is not None
        if isinstance(item, Label | LinkGap):
            self._flush_engine()
        if isinstance(item, Label):
            merge_label(self._labels, item)
            self.processor.feed(item)
            self._note_label(item)
        elif isinstance(item, MetronomeBeat):
            if not math.isfinite(item.t_s) and self.devices:
                t = self.clock.to_sensor_s(self.devices[0].device, item.host_time_ns * 1e-9)
                item = replace(item, t_s=t)
            self._beats.append(item)
        elif isinstance(item, LinkGap):
            self.processor.feed(item)
            if item.kind == "link":  # the time after a gap may be the host's (a clock restart)
                self.clock.new_stretch(item.device)
            with self._status_lock:
                d = item.device
                st = self._status
                if item.kind == "link":
                    st.gaps[d] = st.gaps.get(d, 0) + 1
                    if not self._live and item.reason.endswith(f"; {RECONNECTED}"):
                        # a recording's reconnection (live, the session counts them)
                        st.reconnects[d] = st.reconnects.get(d, 0) + 1
                elif item.kind == "packets":
                    st.lost_packets[d] = st.lost_packets.get(d, 0) + 1
                st.gap_samples[d] = st.gap_samples.get(d, 0) + item.lost_samples
        self._to_sinks("log_item", item)

    def _note_label(self, label: Label) -> None:
        """A baseline's samples are kept from its start to its end, whether the label comes
        open (live) or already closed (a recording); the walk after it is told whether it was
        still (:meth:`_baseline_before`)."""
        if label.kind != "baseline":
            return
        for baseline in self._baselines:
            if baseline.label.same_label(label):
                baseline.label = label  # it closed
                return
        baseline = _KeptBaseline(label)
        for blocks in self._preroll.values():  # its samples that came before it did
            for block in blocks:
                if baseline.keeps(block):
                    baseline.add(block)
        self._baselines.append(baseline)

    def _baseline_before(self, device: str, walk: Walk) -> StillCheck | None:
        """The still check of the latest baseline begun before ``walk``, over its samples up to
        :data:`WALK_ONSET_MARGIN_S` before the walk's start."""
        before = [b for b in self._baselines if b.label.start_s < walk.start_s]
        if not before:
            return None
        return before[-1].check(device, walk.start_s - WALK_ONSET_MARGIN_S)

    def _report_session(self) -> dict[str, Any]:
        """The session record for the report (:func:`session_with_placement`)."""
        return session_with_placement(self.session_record, self.devices)

    def _stood_between(self, device: str, start_s: float, end_s: float) -> bool:
        """Whether ``device`` was seen standing (a stance of :data:`STANDING_AT_END_S` or more
        within ``[start_s, end_s]``) between a link gap's end and a walk's first stride."""
        for st in self._stances.get(device, ()):
            if min(st.end_s, end_s) - max(st.start_s, start_s) >= STANDING_AT_END_S:
                return True
        return False

    def _walk_ended(self, device: str, walk: Walk) -> None:
        if self.assess_walk is None or self.processor is None:
            return
        strides = [s for s in self.processor.strides(device) if s.walk == walk.index]
        label = _label_at(self._labels, walk.start_s, walk.end_s)
        lost, gaps, packets, marks = 0, 0, 0, 0
        link_cut = False  # a link gap cut the walk's start or end off (one inside it restarts)
        # a gap that began before the unit could have stood still after the walk's last
        # stride cut the walk short (the link went while the subject walked): it counts
        durations = sorted(s.end_s - s.start_s for s in strides)
        stride_s = durations[len(durations) // 2] if durations else 0.0
        cut_within = max(STANDING_AT_END_S, 1.5 * stride_s)
        for gap in self.processor.gaps:
            if gap.device != device or gap.start_s > walk.end_s + cut_within:
                continue
            kind = gap.kind
            if kind != "link" and not (walk.start_s <= gap.end_s and gap.start_s <= walk.end_s):
                continue  # lost packets (bridged) and marks cut no walk: only those inside it
            # a gap that ended before the walk's first stride cut its start off (the link
            # came back with the subject already walking) unless the unit stood in between
            if gap.end_s < walk.start_s and self._stood_between(device, gap.end_s, walk.start_s):
                continue
            lost += gap.lost_samples
            gaps += kind == "link"
            link_cut |= kind == "link" and not (walk.start_s <= gap.end_s <= walk.end_s)
            packets += kind == "packets"
            marks += kind == "mark"
        # a file's holes: samples lost, unless a link gap that lost samples already counted
        # them (the same stretch, to within two sample periods)
        info = next((d for d in self.devices if d.device == device), None)
        rate = info.sample_rate_hz if info is not None else 0.0
        slack = 2.0 / rate if rate > 0 else 0.1
        link = [
            (g.start_s, g.end_s)
            for g in self.processor.gaps
            if g.device == device and g.lost_samples > 0
        ]
        eps = 0.25 / rate if rate > 0 else 1e-6  # times that differ by rounding are one
        for a, b, n in self._data_gaps.get(device, ()):
            # only those inside the walk, as a live run counts them (losses up to 1.5 strides
            # after its end were counted, so `process` gave 261 where `live` gave 259)
            if b < walk.start_s - eps or a > walk.end_s + eps:
                continue
            if not any(a <= lb + slack and la <= b + slack for la, lb in link):
                lost += n
        clipped = self._clipped_between(device, walk.start_s, walk.end_s)
        baseline = self._baseline_before(device, walk)
        # closed by the end of the input while the unit was not standing (its last stance is no
        # longer than a walking stance, or ended before the walk's last stride): cut short. A
        # long stance after the walk's last stride is standing, even when the unit moved again
        # in the input's last moments (a recording stopped as the subject stepped off): that
        # motion made no stride, so it belongs to no walk.
        stance = self._last_stance.get(device)
        standing = (
            stance is not None
            and stance.end_s >= walk.end_s
            and stance.end_s - stance.start_s >= STANDING_AT_END_S
        )
        cut_short = (self._finishing or device in self._finished_devices) and not standing
        cut_start = self._began_walking(device, walk, cut_within)
        facts = WalkFacts(
            label=label,
            lost_samples=lost,
            gaps=gaps,
            clipped=clipped,
            baseline_still=None if baseline is None else baseline.still,
            baseline_reason="" if baseline is None else baseline.reason,
            preset=self.preset,
            channels=imu_sensors(info) if info is not None else (),
            cut_short=cut_short,
            cut_start=cut_start,
            link_cut=link_cut,
            sample_rate_hz=info.sample_rate_hz if info is not None else 0.0,
            lost_packets=packets,
            marks=marks,
            unit_lost=self._lost_why(device) is not None,
        )
        try:
            summary = self.assess_walk(walk, strides, facts)
        except Exception as exc:
            logger.error("walk summary failed: %s", exc, exc_info=True)
            return
        beats = [b for b in self._beats if walk.start_s <= b.t_s <= walk.end_s]
        if len(beats) >= 2:
            # the cadence as given, on the host's clock (a simulated unit sped up runs its
            # sensor time faster than the metronome beats)
            span_s = (beats[-1].host_time_ns - beats[0].host_time_ns) * 1e-9
            given = 60.0 * (len(beats) - 1) / span_s if span_s > 0 else None
            summary = replace(summary, metronome_ppm=given, metronome_beats=len(beats))
        try:
            fit = self._path_fit(walk, strides, label, facts)
        except Exception as exc:  # a figure of the row: never the run's end
            logger.error("path fit failed: %s", exc, exc_info=True)
            fit = None
        if fit is not None:
            summary = replace(summary, path_rms_m=fit.rms_m, path_end_error_m=fit.end_error_m)
        with self._status_lock:
            self._status.walks.append(summary)
        self._to_sinks("log_item", summary)

    def _on_host_clock(self, device: str, t_s: float) -> float:
        """A sensor time of ``device`` on the host's clock (NaN without host receive times:
        a file's units are numbered by their sensor times)."""
        return self.clock.to_host_s(device, t_s) if self.clock.known(device) else math.nan

    def _known_path_unused(self, walks: Sequence[WalkSummary]) -> list[str]:
        """A note when a known path was given (``--known-path``) and no walk is named as one
        of its walks: nothing was measured against it, and nothing said so."""
        if self.truth or not self.known_path or not walks:
            return []
        named = [
            str(w.get("label")) for w in self.known_path.get("walks", ()) if w.get("path_xy_m")
        ]
        if not named or any(without_redo(w.label) in named for w in walks):
            return []
        have = list(dict.fromkeys(w.label for w in walks))  # in time order
        unlabelled = all(re.fullmatch(r"walk \d+", lab) for lab in have)
        return [
            f"the known path's walks are {', '.join(named)}, and no walk here is under one of "
            f"those labels ({', '.join(have)}): none was measured against it (a walk is "
            "measured against the path of the walk its label names"
            + (
                "; this input has no session labels, which an export to CSV does not keep)"
                if unlabelled
                else ")"
            )
        ]

    def _path_fit(
        self, walk: Walk, strides: Sequence[Stride], label: Label | None, facts: WalkFacts
    ) -> PathFit | None:
        """The walk against its known path (the truth's, else the protocol's walk of its
        label), when the walk is whole: a cut walk or one the filter restarted in does not
        follow its path from its start. Only the unit's first walk under the label, and only
        when it is about as long as the path: a label under which the subject stopped halfway
        (two walks) measured each half against the whole path (11 m off at the end)."""
        known = self.truth or self.known_path
        if not known or label is None or not strides:
            return None
        if facts.cut_short or facts.cut_start or facts.link_cut or walk.filter_restarts:
            return None
        key = (walk.device, label.text, label.start_s)
        if key in self._path_fitted:
            return None
        text = without_redo(label.text)  # a redone walk walks its path again
        path = next(
            (w.get("path_xy_m") for w in known.get("walks", ()) if w.get("label") == text), None
        )
        if not path:
            return None
        xy = np.asarray(path, dtype=float).reshape(-1, 2)
        length = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
        if not abs(walk.distance_m - length) <= PATH_LENGTH_TOLERANCE * length:
            return None  # a few steps to the start line do not keep the walk after them out
        self._path_fitted.add(key)
        points = np.vstack([stride_start_xy(strides[0]), [s.position_xy_m for s in strides]])
        return fit_to_path(points, np.asarray(path, dtype=float))

    def _note_data_gaps(self, block: SampleBlock) -> None:
        """The holes in a file's samples: a jump of the sample counter, a time step of more
        than 2.5 sample periods (a file whose counter is its row number), and rows whose time,
        accelerometer or gyroscope is not a number (the engine skips them), each with the
        samples it lost."""
        dev = block.device
        seq = np.asarray(block.seq, dtype=np.int64)
        t = np.asarray(block.t_s, dtype=float)
        finite = np.isfinite(t)
        bad = ~finite
        ch = block.channels
        for name in ("accel_ln" if "accel_ln" in ch else "accel_wr", "gyro"):  # what is analysed
            if name in ch:
                v = np.asarray(ch[name], dtype=float)
                bad |= ~np.isfinite(v).reshape(len(v), -1).all(axis=1)
        gaps = self._data_gaps.setdefault(dev, [])
        if bad.any():  # each run of such rows is a hole of its own, at its own time
            self._nonfinite[dev] = self._nonfinite.get(dev, 0) + int(np.count_nonzero(bad))
            runs = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(np.int8), [0]])))
            for a, b in zip(runs[::2].tolist(), runs[1::2].tolist(), strict=True):
                times = t[a:b][finite[a:b]]
                if len(times):
                    gaps.append((float(times[0]), float(times[-1]), b - a))
        seq, t = seq[finite], t[finite]  # the steps between samples with a time
        if not len(t):
            return
        prev = self._last_sample.get(dev)
        self._last_sample[dev] = (int(seq[-1]), float(t[-1]))
        if prev is not None:
            seq = np.concatenate([[prev[0]], seq])
            t = np.concatenate([[prev[1]], t])
        if len(t) > 1:
            info = next((d for d in self.devices if d.device == dev), None)
            rate = info.sample_rate_hz if info is not None and info.sample_rate_hz > 0 else 0.0
            steps = np.diff(t) * rate  # in periods (0 without a rate)
            by_seq = np.diff(seq) - 1
            by_time = np.rint(steps).astype(np.int64) - 1
            lost = np.where(steps > 2.5, np.maximum(by_seq, by_time), by_seq)
            for i in np.flatnonzero(lost > 0).tolist():
                gaps.append((float(t[i]), float(t[i + 1]), int(lost[i])))

    def _clipped_between(self, device: str, start_s: float, end_s: float) -> dict[str, int]:
        out: dict[str, int] = {}
        for t, ch in self._clip_log.get(device, ()):
            n = int(np.count_nonzero((t >= start_s) & (t <= end_s)))
            if n:
                out[ch] = out.get(ch, 0) + n
        return out

    def _maybe_status(self, device: str, t_s: float) -> None:
        due = self._next_status.get(device)
        if due is None:
            self._next_status[device] = t_s + self.status_interval_s
            self._rate_mark[device] = (t_s, self._status.samples.get(device, 0))
            return
        if t_s < due:
            return
        self._next_status[device] = t_s + self.status_interval_s
        status = self.status()
        t0, n0 = self._rate_mark.get(device, (t_s, 0))
        n = status.samples.get(device, 0)
        rate = (n - n0) / (t_s - t0) if t_s > t0 else 0.0
        self._rate_mark[device] = (t_s, n)
        with self._status_lock:
            self._status.packet_rate_hz[device] = rate
        unit = UnitStatus(
            device=device,
            t_s=t_s,
            host_time_ns=time.time_ns(),
            samples=n,
            packet_rate_hz=rate,
            lost_samples=status.lost_samples.get(device, status.gap_samples.get(device, 0)),
            reconnects=status.reconnects.get(device, 0),
            battery_mv=status.battery_mv.get(device),
            clipped=dict(status.clipped.get(device, {})),
        )
        self._to_sinks("log_item", unit)

    def _keep_recent(self, block: SampleBlock) -> None:
        """Called under the status lock."""
        if self.keep_recent_s <= 0 or not len(block):
            return
        kept = self._recent.setdefault(block.device, deque())
        kept.append(block)
        t_end = float(block.t_s[-1])
        while len(kept) > 1 and float(kept[1].t_s[0]) <= t_end - self.keep_recent_s:
            kept.popleft()

    def _to_sinks(self, method: str, *args: Any) -> None:
        for sink in list(self.sinks):
            try:
                getattr(sink, method)(*args)
            except Exception as exc:
                self._drop(sink, exc)

    def _drop(self, sink: Sink, exc: BaseException) -> None:
        if isinstance(exc, ShimmerliveError):
            msg = f"{sink.name} failed: {exc}"
            logger.info("%s", msg)  # the command line or the panel shows it once
        else:
            msg = f"{sink.name} failed: {type(exc).__name__}: {exc}"
            logger.error("%s", msg, exc_info=exc)
        if sink in self.sinks:
            self.sinks.remove(sink)
        try:
            sink.close()
        except Exception as close_exc:
            logger.debug("closing a failed sink: %s", close_exc)
        kept = getattr(sink, "kept_bytes", None)
        path = getattr(sink, "path", None)
        if kept is not None and isinstance(path, str) and os.path.exists(path):
            # a recording cut by a full disk is kept up to the failure: said (the file looked
            # complete, and the line said it was dropped)
            msg += f"; what it held up to then is kept in {path} ({kept} bytes)"
        self._failed.append(msg)

    def _finish_sinks(self) -> RunEnd:
        from shimmerlive.report import build_report

        assert self.processor is not None and self.context is not None
        results = self._results if self._results is not None else self.processor.results()
        stopped_by = self._stopped_by or "end"
        status = self.status()
        why_not: list[str] = []  # why two units got no both-feet figures
        per_walk, bilateral = walk_parameters(results, self.devices, self.clock, why_not)
        extras = self._device_extras(status)
        # the walks in time order, then by unit: live they end in the order the units close
        # them, offline unit by unit; the report and the table are the same either way (by
        # start time: a unit that found one walk more numbers its later walks differently)
        walks = sorted(status.walks, key=lambda w: (w.start_s, w.device))
        for dev, fit in clock_summaries(self.clock, self.devices).items():
            extras.setdefault(dev, {})["clock"] = fit
        report = build_report(
            source_path=self.context.source_path,
            source_format=self.context.source_format,
            preset=self.preset,
            settings=self.context.settings,
            results=results,
            stopped_by=stopped_by,
            session=self._report_session(),
            clipped=status.clipped,
            walk_summaries=walks,
            extra_devices=extras,
            walk_extras=per_walk,
            bilateral=bilateral,
        )
        report["notes"] += why_not + self._known_path_unused(walks)
        end = RunEnd(
            stopped_by=stopped_by,
            results=results,
            report=report,
            labels=list(self._labels),
            walk_summaries=walks,
            message=self._message,
            units_lost=dict(self._units_lost),
            ending_unit=self._ending_unit,
        )
        report["failed_outputs"] = list(self._failed)  # always there, [] when none failed
        # what the inputs said of themselves (a recording cut by a full disk, samples skipped):
        # the terminal showed it once, and the report had no trace of it
        report["source"]["warnings"] = [
            str(w) for src in self.sources for w in getattr(src, "warnings", ())
        ]
        for sink in list(self.sinks):
            try:
                sink.finish(end)
            except Exception as exc:
                self._drop(sink, exc)
                # the sinks still to finish (the report among them) say so too
                report["failed_outputs"] = list(self._failed)
        end.failed_outputs = list(self._failed)
        return end

    def _device_extras(self, status: Status) -> dict[str, dict[str, Any]]:
        extras: dict[str, dict[str, Any]] = {}
        for src in self.sources:
            for info in src.devices:
                d = extras.setdefault(info.device, {})
                d["placement"] = info.placement
                # what the analysis took it for: a unit whose placement no one gave is
                # analysed as foot-mounted, and the report said only "" (a warning at the run)
                d["analysed_as"] = analysed_as(info)
                d["side"] = info.side
                # the unit lost for good (its reconnection given up): why; null while it was not
                d["lost_for_good"] = self._lost_why(info.device)
                assert self.processor is not None
                kinds = [g.kind for g in self.processor.gaps if g.device == info.device]
                d["link_gaps"] = kinds.count("link")
                d["lost_packets"] = kinds.count("packets")
                # rows the analysis skipped (empty or not a number): the walks count them lost
                d["nonfinite_samples"] = self._nonfinite.get(info.device, 0)
                repeated = getattr(src, "repeated_timestamps", None)
                if repeated is not None:
                    d["repeated_timestamps"] = int(repeated)
        return extras

    def _close_sinks(self) -> None:
        for sink in self.sinks:
            try:
                sink.close()
            except Exception as exc:
                logger.warning("closing %s: %s", sink.name, exc)


def _can_create_in(folder: Path) -> bool:
    """Whether a file can be made in ``folder``, tried with an empty one removed at once: the
    permission bits say yes to root everywhere, and a run into /proc or a read-only mount
    analysed the whole input before it failed (exit 5)."""
    probe = folder / f".shimmerlive-probe-{os.getpid()}-{threading.get_ident()}"
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        return True  # a file can be made there (this one was, and not removed)
    except OSError:
        return False
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(probe)
    return True


def _reader_device(reader: SourceReader) -> str:
    """The device a reader's source streams (its label; the port when it has none)."""
    devices = getattr(reader.source, "devices", None) or ()
    if devices:
        return str(devices[0].device)
    return str(getattr(reader.source, "label", None) or reader.source.path)


def _common_format(sources: Sequence[Source]) -> str:
    formats = {s.format for s in sources}
    return formats.pop() if len(formats) == 1 else "mixed"


#: the most sensor time the processing thread joins into one block when blocks wait in its
#: queue (at 1024 Hz about 100 samples: the engine's cost per block is spread over them)
MERGE_MAX_S = 0.1
#: live, the sensor time a unit's blocks span before the engine analyses them as one (s)
ENGINE_HOLD_S = 0.1


def _joinable(a: SampleBlock, b: SampleBlock) -> bool:
    return (
        a.device == b.device
        and a.channels.keys() == b.channels.keys()
        and a.units == b.units
        and (a.host_time_ns is None) == (b.host_time_ns is None)
    )


def _join(blocks: Sequence[SampleBlock]) -> SampleBlock:
    """Consecutive blocks of one unit as one (see :func:`_joinable`)."""
    first = blocks[0]
    host = None
    if first.host_time_ns is not None:
        host = np.concatenate([b.host_time_ns for b in blocks if b.host_time_ns is not None])
    return SampleBlock(
        first.device,
        np.concatenate([b.t_s for b in blocks]),
        np.concatenate([b.seq for b in blocks]),
        {k: np.concatenate([b.channels[k] for b in blocks]) for k in first.channels},
        first.units,
        host,
    )


def _label_in_force(labels: Sequence[Label], last_t_s: Mapping[str, float]) -> Label | None:
    now = max(last_t_s.values(), default=0.0)
    found = None
    for lab in list(labels):
        if lab.start_s <= now and (lab.end_s is None or now <= lab.end_s):
            found = lab
    return found


def _label_at(labels: Sequence[Label], start_s: float, end_s: float) -> Label | None:
    """The label that overlaps the walk most (of those that may name it:
    :func:`~shimmerlive.algorithms.walks.labels_that_may_name`)."""
    best, best_overlap = None, 0.0
    for lab in labels_that_may_name(labels, start_s, end_s):
        lab_end = end_s if lab.end_s is None else lab.end_s
        overlap = min(end_s, lab_end) - max(start_s, lab.start_s)
        if overlap > best_overlap:
            best, best_overlap = lab, overlap
    return best


def _join_blocks(device: str, blocks: Sequence[SampleBlock], window_s: float) -> SampleBlock | None:
    if not blocks:
        return None
    t_end = float(blocks[-1].t_s[-1])
    names = set(blocks[0].channels)
    for b in blocks[1:]:
        names &= set(b.channels)
    t = np.concatenate([b.t_s for b in blocks])
    keep = t >= t_end - window_s
    return SampleBlock(
        device=device,
        t_s=t[keep],
        seq=np.concatenate([b.seq for b in blocks])[keep],
        channels={k: np.concatenate([b.channels[k] for b in blocks])[keep] for k in names},
        units=blocks[-1].units,
    )


__all__ = [
    "EXIT_CODES",
    "OUTPUT_FAILED_EXIT",
    "Run",
    "Status",
    "WalkAssessor",
    "WalkFacts",
    "check_outputs",
]
