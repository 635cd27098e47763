"""The Rerun sink: a run's samples, detector internals, events, strides, poses, labels, walk
verdicts and unit status as one Rerun recording (docs/rerun.md).

It writes to a ``.rrd`` file, to a live viewer, or both; each is an :class:`Outlet` with its own
batching rule (see ``columns.py``), so the file has the same chunks live and offline. Called on
the run's processing thread (one thread); a viewer that goes away never costs data: the file
outlet has everything.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import logging
import math
import os
import threading
import uuid
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, TypeVar, cast

import numpy as np
import numpy.typing as npt
import rerun as rr

from shimmerlive.algorithms.base import EngineOutput
from shimmerlive.algorithms.gait_params import steady_state
from shimmerlive.errors import OutputError
from shimmerlive.files import PendingFile
from shimmerlive.records import (
    CalibrationChange,
    DeviceInfo,
    Label,
    LinkGap,
    SampleBlock,
    Stride,
    UnitStatus,
    WalkSummary,
    cadence_in_text,
    counted,
    session_with_placement,
    without_redo,
)
from shimmerlive.report import two_unit_lines
from shimmerlive.sinks.base import RunContext, RunEnd, RunItem, Sink
from shimmerlive.sinks.rerun import paths as P
from shimmerlive.sinks.rerun.blueprint import GaitTops, default_blueprint, gait_range
from shimmerlive.sinks.rerun.columns import (
    FILE_POLICY,
    VIEWER_POLICY,
    Outlet,
    float32_scalars,
)
from shimmerlive.sinks.rerun.documents import (
    AsOf,
    StatusRow,
    WalkRow,
    status_table,
    walk_table,
)
from shimmerlive.sinks.rerun.mapframe import (
    GAP_TOLERANCE_S,
    Bounds,
    MapFrame,
    to_view,
)
from shimmerlive.sinks.viewer import Viewer

logger = logging.getLogger(__name__)

APPLICATION_ID = "shimmerlive"
#: the battery is drawn at one point per second (mean of the second): it changes over minutes
BATTERY_INTERVAL_S = 1.0
#: poses closer together than this are not drawn (10 per second follow a foot's swing of
#: 0.4 s in 4 steps; every pose costs two rows, position and orientation)
POSE_MIN_INTERVAL_S = 0.1
#: a foot that moved less than this and turned less than ``POSE_MIN_TURN_DEG`` since its last
#: pose drawn stands still: its pose is drawn again only every ``POSE_MAX_INTERVAL_S`` (within
#: the 3D view's last 4 s)
POSE_MIN_MOVE_M = 0.01
POSE_MIN_TURN_DEG = 2.0
POSE_MAX_INTERVAL_S = 2.0
#: the magnetometer is stored as the mean over windows of about this rate: the Earth's field
#: seen by a foot changes with its heading, over a turn, not within a sample
MAG_RATE_HZ = 5.0
#: the wide-range accelerometer measures what the low-noise one does (a second copy of the
#: acceleration): stored at about this rate, per axis the value farthest from zero in each
#: window, so the impacts the low-noise one clips at ±2 g stay visible
WIDE_RANGE_RATE_HZ = 5.0
#: the detector's statistic is stored at about this rate, the smallest value of each window
#: (stance is where it dips below its threshold: the dips stay)
DETECTOR_RATE_HZ = 12.8
#: the ``sample`` and ``wall_time`` timelines are on one row per this much sensor time
CLOCK_INTERVAL_S = 1.0
#: how long a stream whose flush failed may take to close before the run goes on without it
DISCONNECT_WAIT_S = 5.0
#: the target cadence line of a walk is extended this often as the walk goes on
TARGET_STEP_S = 2.0
#: the foot's 3D trail is drawn in pieces of this much sensor time (one row each)
TRAIL_PIECE_S = 0.5
#: the live map is fitted again at most this often (sensor time) when the path leaves it
REFIT_INTERVAL_S = 5.0
#: the unit status table is logged again at most this often, unless a count changed
STATUS_INTERVAL_S = 10.0
#: the Shimmer3 case (51 × 34 × 14 mm), drawn at twice its size so it reads at walking scale
SENSOR_HALF_SIZE_M = (0.051, 0.034, 0.014)
#: each later unit's map path is this much narrower than the one before it
MAP_NARROWING = 0.5
#: the map path's half width in UI points (the known path over it: 1), the same on a 10 m map
#: and a 40 m one (8 cm was a pixel wide on the thesis map, under the known path's line)
MAP_PATH_UI_POINTS = 2.5
#: how each channel other than the first tab's is stored: (rate in Hz, how a window becomes a
#: row); the rest at the sample rate
_REDUCED = {"mag": (MAG_RATE_HZ, "mean"), "accel_wr": (WIDE_RANGE_RATE_HZ, "peak")}


def _scalars(values: Mapping[str, npt.NDArray[Any]]) -> list[Any]:
    return float32_scalars(values["v"])


def _segments2d(values: Mapping[str, npt.NDArray[Any]]) -> Any:
    return rr.LineStrips2D.columns(strips=np.stack([values["a"], values["b"]], axis=1))


def _points2d(values: Mapping[str, npt.NDArray[Any]]) -> Any:
    return rr.Points2D.columns(positions=values["p"])


def _gap_marks(values: Mapping[str, npt.NDArray[Any]]) -> Any:
    return rr.Points2D.columns(positions=values["p"], labels=list(values["label"]))


def _strips3d(values: Mapping[str, npt.NDArray[Any]]) -> Any:
    return rr.LineStrips3D.columns(strips=list(values["strip"]))


def _rotations(values: Mapping[str, npt.NDArray[Any]]) -> Any:
    return rr.Transform3D.columns(quaternion=values["q"])


def _translations(values: Mapping[str, npt.NDArray[Any]]) -> Any:
    return rr.Transform3D.columns(translation=values["p"])


def _text_log(values: Mapping[str, npt.NDArray[Any]]) -> Any:
    return rr.TextLog.columns(text=list(values["text"]), level=list(values["level"]))


def _markdown(values: Mapping[str, npt.NDArray[Any]]) -> Any:
    text = list(values["text"])
    return rr.TextDocument.columns(text=text, media_type=["text/markdown"] * len(text))


RRD_FOOTER = b"RRF2FOOT"


def rrd_is_complete(path: str) -> bool:
    """Whether an .rrd file ends with Rerun's footer (a writer that failed or was killed
    leaves none)."""
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 64))
            return RRD_FOOTER in f.read()
    except OSError:
        return False


_F = TypeVar("_F", bound=Callable[..., Any])


def _marks_failure(method: _F) -> _F:
    """A method that raises marks the sink failed: :meth:`RerunSink.close` then leaves the
    file as ``NAME.part`` instead of committing it."""

    @functools.wraps(method)
    def wrapper(self: RerunSink, *args: Any, **kwargs: Any) -> Any:
        try:
            return method(self, *args, **kwargs)
        except Exception:
            self.failed = True
            raise

    return cast(_F, wrapper)


class _RunCompressor:
    """Drops the inner rows of runs of equal values (a threshold that holds for many samples),
    keeping each run's first and last row: the plotted line is unchanged. The last row of each
    batch is held until the next batch (or :meth:`finish`) tells whether it ends a run."""

    def __init__(self) -> None:
        self._held: tuple[float, float] | None = None
        self._before: float | None = None  # value of the row before the held one

    def feed(self, t: npt.NDArray[Any], v: npt.NDArray[Any]) -> tuple[Any, Any]:
        t = np.asarray(t, dtype=float)
        v = np.asarray(v, dtype=float).reshape(len(t))
        if self._held is not None:
            t = np.concatenate([[self._held[0]], t])
            v = np.concatenate([[self._held[1]], v])
        if len(v) == 0:
            return t, v
        before = np.nan if self._before is None else self._before
        prev = np.concatenate([[before], v[:-1]])
        # (the very first row has a NaN before it, so it is kept)
        keep = (v[:-1] != prev[:-1]) | (v[:-1] != v[1:]) | np.isnan(v[:-1])
        self._before = float(v[-2]) if len(v) > 1 else self._before
        self._held = (float(t[-1]), float(v[-1]))
        return t[:-1][keep], v[:-1][keep]

    def finish(self) -> tuple[Any, Any]:
        if self._held is None:
            return np.zeros(0), np.zeros(0)
        t, v = self._held
        self._held = None
        return np.array([t]), np.array([v])


#: the session log's last line, by how the run ended (a plain end says nothing)
_ENDINGS = {
    "unit_lost": ("WARN", "a unit was lost for good"),
    "interrupt": ("INFO", "stopped by Ctrl-C"),
    "sigterm": ("INFO", "stopped by SIGTERM"),
    "sighup": ("INFO", "stopped by a hang-up (the terminal closed)"),
    "error": ("WARN", "stopped by an error"),
}


class _Decimator:
    """One row per ``k`` samples, at the time of the window's last sample: the window's mean
    (``"mean"``), per column its value farthest from zero (``"peak"``) or its smallest
    (``"min"``). Samples that do not fill a window wait for the next block (or
    :meth:`finish`)."""

    def __init__(self, k: int, how: str) -> None:
        self.k = max(1, k)
        self.how = how
        self._t: npt.NDArray[Any] = np.zeros(0)
        self._v: npt.NDArray[Any] | None = None

    def feed(self, t: npt.NDArray[Any], v: npt.NDArray[Any]) -> tuple[Any, Any]:
        t = np.asarray(t, dtype=float)
        v = np.asarray(v, dtype=float).reshape(len(t), -1)
        if self.k == 1:
            return t, v
        if self._v is not None and len(self._t):
            t = np.concatenate([self._t, t])
            v = np.concatenate([self._v, v])
        m = len(t) - len(t) % self.k
        self._t, self._v = t[m:], v[m:]
        if m == 0:
            return t[:0], v[:0]
        cols = v.shape[1]
        return t[self.k - 1 : m : self.k], self._reduce(v[:m].reshape(m // self.k, self.k, cols))

    def finish(self) -> tuple[Any, Any]:
        t, v = self._t, self._v
        self._t, self._v = np.zeros(0), None
        if v is None or not len(t):
            return np.zeros(0), np.zeros((0, 1))
        return t[-1:], self._reduce(v[None])

    def _reduce(self, w: npt.NDArray[Any]) -> npt.NDArray[Any]:
        if self.how == "mean":
            return w.mean(axis=1)
        if self.how == "min":
            return w.min(axis=1)
        far = np.abs(w).argmax(axis=1)
        return np.take_along_axis(w, far[:, None, :], axis=1)[:, 0, :]


def _window(rate_hz: float, target_hz: float) -> int:
    """Samples per stored row for a channel kept at about ``target_hz``."""
    return max(1, round(rate_hz / target_hz)) if rate_hz > 0 else 1


class _Battery:
    """Mean of the battery samples over each ``BATTERY_INTERVAL_S`` of sensor time."""

    def __init__(self) -> None:
        self._sum = 0.0
        self._n = 0
        self._due: float | None = None
        self.last_mv: float | None = None

    def feed(self, t: npt.NDArray[Any], v: npt.NDArray[Any]) -> tuple[list[float], list[float]]:
        out_t: list[float] = []
        out_v: list[float] = []
        t = np.asarray(t, dtype=float)
        v = np.asarray(v, dtype=float).reshape(len(t))
        if self._due is None and len(t):
            self._due = float(t[0]) + BATTERY_INTERVAL_S
        start = 0
        while len(t) and self._due is not None:
            k = int(np.searchsorted(t, self._due, side="left"))
            if k >= len(t):
                break
            part = v[start : k + 1]
            self._sum += float(part.sum())
            self._n += len(part)
            out_t.append(float(t[k]))
            out_v.append(self._sum / max(self._n, 1))
            self._sum, self._n = 0.0, 0
            start = k + 1
            self._due += BATTERY_INTERVAL_S
        rest = v[start:]
        self._sum += float(rest.sum())
        self._n += len(rest)
        if len(v):
            self.last_mv = float(v[-1])
        return out_t, out_v


def _batcher() -> rr.ChunkBatcherConfig:
    """Rerun's default batching (a 0.2 s tick), also for a stream to the viewer, where Rerun
    would tick every 8 ms (0.6 % of a core for nothing). The rows go around the batcher
    (``send_arrow_chunk``); only what :meth:`rr.RecordingStream.log` logs (static things, the
    tables, the session log) waits for the tick."""
    return rr.ChunkBatcherConfig(flush_tick=0.2)


class _LayoutSender:
    """Builds and sends the viewer's layout off the processing thread.

    Refitting the live map means a new layout: about 60 ms of Python to build and 100 ms to
    send, which the processing thread would fall behind by (at 1024 Hz a backlog of a few
    hundred samples). A daemon thread does it; only the newest layout asked for is sent, and
    :meth:`close` waits for the one being sent, so a later layout (the review layout at the
    end) is never overtaken.
    """

    def __init__(self, outlets: Sequence[Outlet]) -> None:
        self._outlets = list(outlets)
        self._cv = threading.Condition()
        self._want: tuple[list[DeviceInfo], bool, Any, GaitTops] | None = None
        self._closed = False
        self._thread: threading.Thread | None = None

    def want(
        self, devices: list[DeviceInfo], live: bool, map_range: Any, gait_tops: GaitTops
    ) -> None:
        with self._cv:
            if self._closed:
                return
            self._want = (devices, live, map_range, dict(gait_tops))
            if self._thread is None:
                self._thread = threading.Thread(
                    target=self._run, name="shimmerlive-rerun-layout", daemon=True
                )
                self._thread.start()
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while self._want is None and not self._closed:
                    self._cv.wait()
                if self._want is None:
                    return
                (devices, live, map_range, tops), self._want = self._want, None
            try:
                layout = default_blueprint(devices, live=live, map_range=map_range, gait_tops=tops)
                for o in self._outlets:
                    o.rec.send_blueprint(layout, make_active=True, make_default=True)
            except Exception as exc:  # a viewer that went away: the data still flows
                logger.debug("Rerun: the viewer's layout was not sent: %s", exc)

    def close(self, timeout_s: float = 5.0) -> None:
        """Drop what waits, let the layout being sent go out, end the thread."""
        with self._cv:
            self._closed = True
            self._want = None
            self._cv.notify()
            thread = self._thread
        if thread is not None:
            thread.join(timeout_s)


class RerunSink(Sink):
    """One run as one Rerun recording, to a ``.rrd`` file (``path``), a viewer, or both.

    ``viewer`` is a :class:`~shimmerlive.sinks.viewer.Viewer` kept by the caller (one per
    session of work; the sink starts it if it is not running). ``live`` chooses the layout the
    viewer starts with (signals scrolling over the last 10 s); ``None`` takes it from the run
    context. ``memory`` keeps an in-memory recording instead (tests; :attr:`memory`).
    """

    name = "Rerun recording"

    def __init__(
        self,
        path: str | None = None,
        *,
        viewer: Viewer | None = None,
        live: bool | None = None,
        application: str = "session",
        recording_id: str | None = None,
        memory: bool = False,
    ) -> None:
        self.path = path
        self.viewer = viewer
        self.live = live
        self.recording_id = recording_id or f"{application}-{uuid.uuid4()}"
        self._want_memory = memory
        self._finish_on_close = False  # the earlier API: close() without finish() finishes
        self.memory: Any = None
        self.outlets: list[Outlet] = []
        self._viewer_outlets: list[Outlet] = []
        self._pending: PendingFile | None = None
        self._devices: dict[str, DeviceInfo] = {}
        self._colour: dict[str, list[int]] = {}
        self._frames: dict[str, MapFrame] = {}
        self._bounds = Bounds()
        self._truth_paths: list[npt.NDArray[Any]] = []
        self._truth_labels: list[str] = []
        self._truth_targets: dict[str, float] = {}
        self._compress: dict[tuple[str, str], _RunCompressor] = {}
        self._styled: set[str] = set()
        self._battery: dict[str, _Battery] = {}
        self._reduce: dict[tuple[str, str], _Decimator] = {}
        self._clock_due: dict[str, float] = {}
        self._clock_zero: dict[str, float] = {}
        self._last_pose: dict[str, tuple[float, tuple[float, ...], tuple[float, ...]]] = {}
        self._trail: dict[str, tuple[int, list[Any], float]] = {}  # piece, points, last time
        self._walk_rows: dict[tuple[str, int], WalkRow] = {}
        # the strides of each open walk: at its end, those its mean leaves out are marked
        self._open_strides: dict[tuple[str, int], list[Stride]] = {}
        self._summarised: set[tuple[str, int]] = set()
        self._labels: dict[tuple[str, float], Label] = {}
        self._status: dict[str, StatusRow] = {}
        self._status_logged: dict[str, tuple[float, tuple[Any, ...]]] = {}
        # a run from files feeds its units out of step: its walk and unit tables are made at
        # the end, each with every row as of its time (documents.AsOf); live ones as they come
        self._in_step = True
        self._walks_as_of: AsOf[WalkRow] = AsOf()
        self._both_feet: dict[float, Sequence[str]] = {}
        self._status_as_of: AsOf[StatusRow] = AsOf()
        self._live = False
        self._live_range: Any = None
        self._live_refit_t = -math.inf
        # the largest stride length and velocity so far, and those the viewer's plots hold
        self._gait_tops: dict[str, float] = {}
        self._link_gaps: dict[str, list[float]] = {}  # each unit's link gaps' starts
        self._shown_tops: dict[str, float] = {}
        self._layouts: _LayoutSender | None = None
        #: each walk's known path by its label: a unit's map starts on the path of the walk it
        #: first walks (a skipped first walk put the second one's estimate on the first path)
        self._truth_by_label: dict[str, npt.NDArray[Any]] = {}
        self._truth_origin = (0.0, 0.0)
        self._seen: dict[str, list[float]] = {}  # samples, lost, first t, last t, last seq
        # rows dated after the newest sample (a protocol's labels given at the start): sent when
        # the samples reach them, so the viewer's cursor follows the data, not the protocol
        self._future: list[tuple[float, str, Any, dict[str, Any]]] = []
        self._status_due: dict[str, float] = {}
        self._t_last = 0.0
        #: the sensor time the run ended at (its last walk table says so)
        self._ended_at: float | None = None
        self._opened = False
        self._finished = False
        self._closed = False
        self.failed = False

    # ---- the Sink interface ---------------------------------------------------------------
    def outputs(self) -> Sequence[str]:
        return (self.path,) if self.path else ()

    def open(self, ctx: RunContext) -> None:
        """Create the recording streams, log the static things once, take in the truth."""
        live = ctx.live if self.live is None else self.live
        self._in_step = ctx.live
        devices = list(ctx.devices)
        self._devices = {d.device: d for d in devices}
        self._colour = {d: P.device_colour(i) for d, i in P.colour_indices(devices).items()}
        known = ctx.truth if ctx.truth is not None else ctx.known_path
        if known is not None:
            walks = known.get("walks", [])
            self._truth_targets = {
                str(w.get("label", "")): float(w["target_ppm"])
                for w in walks
                if w.get("target_ppm") is not None
            }
            with_path = [w for w in walks if "path_xy_m" in w]
            self._set_truth(
                [w["path_xy_m"] for w in with_path], [str(w.get("label", "")) for w in with_path]
            )
            for w in walks:
                path = np.asarray(w.get("path_xy_m") or [], dtype=float).reshape(-1, 2)
                if len(path) >= 2:
                    self._truth_by_label.setdefault(str(w.get("label", "")), path)
        # the file and the memory recording get their layout once, at the end (a layout is
        # about 230 kB in the file), fitted to what was drawn
        if self.path is not None:
            self._pending = PendingFile(self.path)
            rec = self._stream()
            try:
                rec.save(self._pending.temp)
            except Exception as exc:  # rerun raises plain exceptions for bad paths
                self._pending.discard()
                raise OutputError(f"{self.path}: cannot write Rerun recording ({exc})") from None
            self.outlets.append(Outlet(rec, FILE_POLICY, name=self.path))
        if self._want_memory:
            rec = self._stream()
            self.memory = rec.memory_recording()
            self.outlets.append(Outlet(rec, FILE_POLICY, name="memory"))
        if self.viewer is not None:
            rec = self._stream()
            url = self.viewer.ensure_running()
            self._live = live
            self._live_range = self._bounds.view_range(margin_m=2.0, fraction=0.25)
            layout = default_blueprint(devices, live=live, map_range=self._live_range)
            rec.connect_grpc(url, default_blueprint=layout)
            rec.send_blueprint(layout, make_active=True, make_default=True)  # not the last run's
            outlet = Outlet(rec, VIEWER_POLICY, name="viewer")
            self.outlets.append(outlet)
            self._viewer_outlets.append(outlet)
        self._opened = True
        self._log_static(ctx)
        self._log_truth()

    @_marks_failure
    def log_samples(self, block: SampleBlock) -> None:
        """A block of calibrated samples: IMU channels and any other signal."""
        n = len(block)
        if n == 0:
            return
        dev = block.device
        t = block.t_s
        self._t_last = max(self._t_last, float(t[-1]))
        before = tuple(self._seen.get(dev, _NOT_SEEN))
        holes = self._count(block)
        if self._future and self._future[0][0] <= self._t_last:
            self._release_due(self._t_last)
        if not self._status_logged and float(t[-1]) >= self._status_due.get(dev, 0.0):
            self._status_due[dev] = float(t[-1]) + STATUS_INTERVAL_S
            self._status_from_samples(dev)
        self._log_clock(block)
        if holes:  # a row of NaN in each hole breaks the plotted line there
            k, t_hole = _holes(block, before[3], before[4])
            t_holed = np.insert(t, k, t_hole)
        for name, values in block.channels.items():
            ent = P.channel_entity(dev, name)
            if name == "battery":
                bt, bv = self._battery.setdefault(dev, _Battery()).feed(t, values)
                self._add(ent, _scalars, np.asarray(bt), {"v": np.asarray(bv)})
                continue
            if name in _REDUCED:
                rt, rv = self._reducer(dev, name).feed(t, values)
                self._add(ent, _scalars, rt, {"v": rv})
                continue
            urgent = name in ("accel_ln", "gyro")  # the first tab's signals
            if holes:
                v = np.insert(np.asarray(values, dtype=float), k, np.nan, axis=0)
                self._add(ent, _scalars, t_holed, {"v": v}, urgent=urgent)
                continue
            self._add(ent, _scalars, t, {"v": values}, urgent=urgent)
        self._service()

    def _reducer(self, dev: str, name: str) -> _Decimator:
        red = self._reduce.get((dev, name))
        if red is None:
            info = self._devices.get(dev) or DeviceInfo(dev)
            target, how = _REDUCED.get(name, (DETECTOR_RATE_HZ, "min"))
            red = self._reduce[(dev, name)] = _Decimator(_window(info.sample_rate_hz, target), how)
        return red

    def _log_clock(self, block: SampleBlock) -> None:
        """Once every ``CLOCK_INTERVAL_S``: the host clock minus the sensor clock (ms, from the
        first sample), with the ``sample`` and ``wall_time`` timelines (a row of any entity
        costs 4 to 8 bytes per extra timeline: the signals carry only ``sensor_time``)."""
        dev, t = block.device, block.t_s
        due = self._clock_due.get(dev, float(t[0]))
        picks: list[int] = []
        while True:
            k = int(np.searchsorted(t, due, side="left"))
            if k >= len(t):
                break
            picks.append(k)
            due = float(t[k]) + CLOCK_INTERVAL_S
        self._clock_due[dev] = due
        if not picks:
            return
        k_arr = np.array(picks)
        times: dict[str, npt.NDArray[Any]] = {P.SAMPLE: block.seq[k_arr]}
        if block.host_time_ns is not None:
            host = block.host_time_ns[k_arr]
            times[P.WALL_TIME] = host
            offset = host.astype(float) / 1e6 - t[k_arr] * 1e3
            zero = self._clock_zero.setdefault(dev, float(offset[0]))
            value = offset - zero
        else:
            value = np.full(len(picks), np.nan)
        self._add(P.clock(dev), _scalars, t[k_arr], {"v": value}, times=times)

    @_marks_failure
    def log_output(self, device: str, out: EngineOutput) -> None:
        """What the engine made final: detector internals, events, stance, strides, poses."""
        for name, (t, v) in out.diagnostics.items():
            self._log_diagnostic(device, name, t, v)
        if out.events:
            t = np.array([e.t_s for e in out.events])
            codes = np.array([P.EVENT_CODES[e.kind] for e in out.events])
            self._add(P.entity(device, "steps/events"), _scalars, t, {"v": codes})
        if out.stance_phases:
            self._log_stance(device, out)
        if out.strides:
            self._log_strides(device, out)
        for w in out.walks:
            key = (w.device, w.index)
            if key not in self._summarised:
                self._set_walk_row(w.end_s, WalkRow.from_walk(w, self._target_for(w.label)))
            self._mark_left_out(device, self._open_strides.pop((device, w.index), []))
        if out.walks:
            self._log_walk_table(max(w.end_s for w in out.walks))
        if out.poses:
            self._log_poses(device, out)
        self._service()

    @_marks_failure
    def log_item(self, item: RunItem) -> None:
        """A label, link gap, calibration change, unit status or walk summary."""
        if isinstance(item, Label):
            self._log_label(item)
        elif isinstance(item, LinkGap):
            if item.kind == "link":  # the map marks where the path goes on after it
                self._link_gaps.setdefault(item.device, []).append(item.start_s)
            what = {"link": "link gap", "packets": "packet loss", "mark": "marked"}[item.kind]
            self._log_text(
                item.start_s,
                f"{item.device}: {what}, {counted(item.lost_samples, 'sample')} lost "
                f"({item.end_s - item.start_s:.2f} s){': ' + item.reason if item.reason else ''}",
                "WARN",
            )
        elif isinstance(item, CalibrationChange):
            self._log_text(
                item.t_s,
                f"{item.device}: calibration changed: {item.description or 'new calibration'}",
                "INFO",
            )
        elif isinstance(item, UnitStatus):
            self._log_unit_status(item)
        elif isinstance(item, WalkSummary):
            self._log_walk_summary(item)
        self._service()

    @_marks_failure
    def finish(self, end: RunEnd) -> None:
        """The run ended: the last strides and rows, the final walk table and unit status, the
        review layout (whole session, map fitted to everything drawn); then the streams are
        closed and the file is renamed to its name — or, when Rerun could not write it
        completely (a full disk), kept as ``NAME.part`` with an :class:`OutputError`."""
        if self._finished or not self._opened:
            return
        self._finished = True
        self._release_held()
        for device, why in end.units_left_behind.items():
            self._log_text(self._t_last, f"{device} lost for good: {why}", "WARN")
        ending = _ENDINGS.get(end.stopped_by)
        if ending is not None:  # how the run ended, in the session log (a lost unit left none)
            level, words = ending
            detail = f": {end.message}" if end.message else ""
            self._log_text(self._t_last, f"the run ended: {words}{detail}", level)
        for s in end.walk_summaries:
            if (s.device, s.walk) not in self._summarised:
                self._log_walk_summary(s)
        # the walks both feet walked: their step and support times, known at the end; with
        # none, the table says no walk was found (it kept "no walk has ended yet")
        both = two_unit_lines(end.report.get("bilateral") or (), prefix="")
        self._ended_at = self._t_last
        self._log_walk_table(self._t_last, both)
        self._status_from_samples()  # the end: the samples counted here, the unit's status
        self._log_tables_as_of()
        self._close_layouts()
        blueprint = default_blueprint(
            list(self._devices.values()),
            live=False,
            map_range=self.map_range(),
            gait_tops=self._gait_tops,
        )
        for o in self.outlets:
            o.flush()
            o.rec.send_blueprint(blueprint, make_active=True, make_default=True)
        self._end_streams()
        pending = self._pending
        if pending is None:
            return
        if not rrd_is_complete(pending.temp):
            pending.file.close()
            pending.committed = True  # keep the partial file under its .part name
            raise OutputError(
                f"{self.path}: the Rerun recording could not be written completely (a full "
                f"disk?); what was written is kept in {pending.temp} (repair it with `rerun rrd "
                "merge`), and a recording (.mcap) gives it again with `shimmerlive process "
                "REC.mcap --save OUT.rrd`"
            )
        pending.commit()

    def close(self) -> None:
        """Close the streams (a viewer that is gone is no error). Without :meth:`finish` (a
        run that failed) the partial file is removed and an existing file of that name is
        kept; a sink made by :meth:`to_file`, :meth:`to_viewer` or :meth:`in_memory` (the
        earlier API, which had no finish) is finished here instead."""
        if self._closed:
            return
        self._closed = True
        if self._finish_on_close and self._opened and not self._finished and not self.failed:
            try:
                self.finish(RunEnd(stopped_by="end", results=[], report={}))
            except Exception as exc:
                self.failed = True
                logger.warning("Rerun: could not finish the recording: %s", exc)
        self._end_streams()
        if self._pending is not None and not self._pending.committed:
            self._pending.discard()

    def _close_layouts(self) -> None:
        if self._layouts is not None:
            self._layouts.close()
            self._layouts = None

    def _end_streams(self) -> None:
        self._close_layouts()
        for o in self.outlets:
            if o.closed:
                continue
            o.closed = True
            flushed = True
            try:
                o.flush()
                o.rec.flush(timeout_sec=2.0 if o in self._viewer_outlets else 10.0)
            except Exception as exc:  # viewer gone / timeout: the file has the data
                flushed = False
                # (the run's end says what became of the file; -v shows this)
                logger.info("Rerun %s: flush did not finish: %s", o.name, exc)
            if flushed:
                try:
                    o.rec.disconnect()  # a file gets its footer
                except Exception as exc:
                    logger.warning("Rerun %s: disconnect failed: %s", o.name, exc)
            else:  # a file writer that died can block disconnect() for good (rerun 0.41)
                closer = threading.Thread(target=o.rec.disconnect, daemon=True)
                closer.start()
                closer.join(DISCONNECT_WAIT_S)
                if closer.is_alive():
                    logger.info("Rerun %s: did not close within %g s", o.name, DISCONNECT_WAIT_S)
                    # rerun's exit handler would wait for that writer too: the process could
                    # not end (what was written stays in the part file)
                    rr.unregister_shutdown()

    # ---- the earlier construction API (kept while callers move to open(ctx)) ------------------
    @classmethod
    def to_file(
        cls,
        path: str,
        *,
        devices: Sequence[DeviceInfo],
        application: str = "",
        recording_id: str | None = None,
    ) -> RerunSink:
        """A sink writing ``path`` (.rrd), already open."""
        sink = cls(path, application=application or "session", recording_id=recording_id)
        sink._finish_on_close = True
        sink.open(_context(devices))
        return sink

    @classmethod
    def to_viewer(
        cls,
        *,
        devices: Sequence[DeviceInfo],
        save_path: str | None = None,
        port: int | None = None,
        application: str = "",
        viewer: Viewer | None = None,
        live: bool | None = None,
    ) -> tuple[RerunSink, Viewer]:
        """A sink streaming to ``viewer`` (started here when not given) and to ``save_path``.

        Returns the sink, already open, and the viewer (keep it to reuse it for the next run).
        """
        viewer = viewer or Viewer(port=port)
        sink = cls(
            save_path,
            viewer=viewer,
            live=(application == "live") if live is None else live,
            application=application or "session",
        )
        sink._finish_on_close = True
        sink.open(_context(devices))
        return sink, viewer

    @classmethod
    def in_memory(cls, *, devices: Sequence[DeviceInfo]) -> tuple[RerunSink, Any]:
        """A sink into memory (tests); the sink, open, and the memory recording."""
        sink = cls(memory=True, application="memory")
        sink._finish_on_close = True
        sink.open(_context(devices))
        return sink, sink.memory

    def log_truth_path(self, path_xy_m: Sequence[Sequence[Sequence[float]]]) -> None:
        """The known path(s) of the walk, static, under ``/map/truth``; the map then starts at
        the path's start and leaves along its first leg (see ``mapframe.py``)."""
        if self._set_truth(path_xy_m):
            self._log_truth()

    def _set_truth(
        self, path_xy_m: Sequence[Sequence[Sequence[float]]], labels: Sequence[str] = ()
    ) -> bool:
        named = list(itertools.zip_longest(path_xy_m, labels[: len(path_xy_m)], fillvalue=""))
        kept = [(np.asarray(p, dtype=float).reshape(-1, 2), t) for p, t in named if len(p) >= 2]
        strips = [s for s, _ in kept]
        if not strips:
            return False
        self._truth_paths = strips
        self._truth_labels = [str(t) for _, t in kept]
        self._truth_origin = (float(strips[0][0, 0]), float(strips[0][0, 1]))
        for dev, frame in self._frames.items():
            if frame.aligned:
                logger.warning("Rerun: the known path came after %s's map was drawn", dev)
            else:
                frame.retarget(origin_xy=self._truth_origin, path_xy_m=strips[0])
        for strip in strips:
            self._bounds.add(strip)
        if self._opened:
            self._live_range = None  # the known path came after open: fit the live map to it
            self._refit_live_map(self._t_last)
        return True

    def _log_truth(self) -> None:
        strips = self._truth_paths
        if strips:
            self._static(
                P.MAP_TRUTH,
                rr.LineStrips2D(
                    [to_view(s) for s in strips],
                    colors=[P.TRUTH_COLOUR],
                    # thin, over the estimates (under them, it was hidden), and in pixels: as
                    # 2.5 cm it vanished on a 40 m map
                    radii=rr.Radius.ui_points(1.0),
                    draw_order=25.0,
                    # each walk's label on hover (an out-and-back's walks lie on each other);
                    # shown always, nine on the thesis loop covered it
                    labels=self._truth_labels if any(self._truth_labels) else None,
                    show_labels=False,
                ),
            )
        self._log_start()

    def map_range(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The 2D view's ranges that hold everything drawn on the map, with a margin."""
        return self._bounds.view_range()

    # ---- helpers ----------------------------------------------------------------------------
    def _stream(self) -> rr.RecordingStream:
        return rr.RecordingStream(
            APPLICATION_ID, recording_id=self.recording_id, batcher_config=_batcher()
        )

    def _add(
        self,
        entity: str,
        build: Any,
        t: npt.NDArray[Any],
        fields: Mapping[str, npt.NDArray[Any]],
        *,
        times: Mapping[str, npt.NDArray[Any]] | None = None,
        urgent: bool = False,
        outlets: Sequence[Outlet] | None = None,
    ) -> None:
        for o in self.outlets if outlets is None else outlets:
            o.add(entity, build, t, fields, times=times, urgent=urgent)

    def _service(self) -> None:
        for o in self._viewer_outlets:
            o.service()

    def _static(self, entity: str, *archetypes: Any) -> None:
        for o in self.outlets:
            o.log_static(entity, *archetypes)

    def _frame(self, device: str, t_s: float | None = None) -> MapFrame:
        frame = self._frames.get(device)
        if frame is None:
            path = self._known_path_at(t_s)
            if path is None and self._truth_paths:
                path = self._truth_paths[0]
            origin = self._truth_origin if path is None else (float(path[0, 0]), float(path[0, 1]))
            frame = self._frames[device] = MapFrame(origin_xy=origin, path_xy_m=path)
        return frame

    def _known_path_at(self, t_s: float | None) -> npt.NDArray[Any] | None:
        """The known path of the walk whose label is in force at ``t_s`` (``None`` when none)."""
        if t_s is None or not self._truth_by_label:
            return None
        for lab in self._labels.values():
            if lab.start_s <= t_s and (lab.end_s is None or t_s <= lab.end_s):
                path = self._truth_by_label.get(without_redo(lab.text))
                if path is not None:
                    return path
        return None

    def _target_for(self, text: str) -> float | None:
        for lab in self._labels.values():
            if lab.text == text and lab.target_ppm is not None:
                return lab.target_ppm
        return self._truth_targets.get(text) or cadence_in_text(text)

    # ---- static -------------------------------------------------------------------------------
    def _log_static(self, ctx: RunContext) -> None:
        self._static(P.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP)
        session: dict[str, str] = {}
        # where each unit was worn as the report gives it (the analysed placement)
        for key, value in session_with_placement(ctx.session or {}, ctx.devices).items():
            if value in (None, "") or value == {}:
                continue
            if isinstance(value, dict):  # where each unit was worn: a field per unit, in words
                # (a unit of unknown placement has none: Rerun drops an empty text, and a
                # record of empty texts only was a warning on the terminal)
                session.update({f"{key}.{unit}": str(w) for unit, w in value.items() if w})
            else:
                session[key] = str(value)
        if session:
            self._static(P.SESSION_INFO, rr.AnyValues(**session))  # type: ignore[arg-type]
        self._static(
            P.TARGET_CADENCE,
            rr.SeriesLines(names=["target cadence"], colors=[P.TARGET_COLOUR], widths=[1.5]),
        )
        if not self._status:
            self._status = {d: StatusRow(d) for d in self._devices}
        for k, (dev, info) in enumerate(self._devices.items()):
            colour = self._colour[dev]
            self._static(
                P.entity(dev, "info"),
                rr.AnyValues(
                    name=info.name or dev,
                    placement=info.placement,
                    side=info.side,
                    sample_rate_hz=float(info.sample_rate_hz),
                    firmware=info.firmware,
                    hardware=info.hardware,
                ),
            )
            for channel in ("accel_ln", "gyro", "mag", "accel_wr"):
                words = P.CHANNEL_NAMES[channel]
                self._static(
                    P.channel_entity(dev, channel),
                    rr.SeriesLines(
                        names=[f"{words} {a}" for a in P.AXES],
                        colors=list(P.XYZ_COLOURS),
                        widths=[1.0] * 3,
                    ),
                )
            self._static(
                P.channel_entity(dev, "battery"),
                rr.SeriesLines(names=["battery (mV)"], colors=[[200, 200, 200]], widths=[1.5]),
            )
            for plot in ("accel", "gyro"):
                self._static(
                    P.stance_band(dev, plot),
                    rr.SeriesLines(names=["stance"], colors=[P.STANCE_COLOUR], widths=[6.0]),
                )
            self._static(
                P.entity(dev, "steps/events"),
                rr.SeriesPoints(
                    names=["gait event"],
                    colors=[[230, 230, 230]],
                    markers=["diamond"],
                    marker_sizes=[4.0],
                ),
            )
            for series, (words, unit) in P.GAIT_SERIES.items():
                self._static(
                    P.entity(dev, f"gait/{series}"),
                    rr.SeriesPoints(
                        names=[f"{words}, {dev} ({unit})"],
                        colors=[colour],
                        markers=["circle"],
                        marker_sizes=[3.0],
                    ),
                )
            for series in P.LEFT_OUT_SERIES:
                self._static(
                    P.left_out(dev, series),
                    rr.SeriesPoints(
                        names=[P.LEFT_OUT_WORDS],
                        colors=[[255, 255, 255]],
                        markers=["cross"],
                        marker_sizes=[7.0],
                    ),
                )
            self._static(
                P.entity(dev, "status/packet_rate"),
                rr.SeriesLines(names=["packet rate (Hz)"], colors=[[66, 165, 245]], widths=[1.5]),
            )
            self._static(
                P.entity(dev, "status/lost_samples"),
                rr.SeriesLines(names=["lost samples"], colors=[[255, 82, 82]], widths=[1.5]),
            )
            # styling only: static strips or positions would hide the ones logged over time.
            # Two feet's paths lie almost on each other: each later unit's is narrower and on
            # top, so that every path shows (the second covered the first)
            narrow = MAP_NARROWING**k
            self._static(
                P.map_trajectory(dev),
                rr.LineStrips2D.from_fields(
                    colors=[colour],
                    radii=rr.Radius.ui_points(MAP_PATH_UI_POINTS * narrow),
                    draw_order=20.0 + 0.1 * min(k, 15),
                ),
            )
            self._static(
                P.map_footsteps(dev),
                rr.Points2D.from_fields(
                    colors=[colour],
                    radii=rr.Radius.ui_points(1.2 * MAP_PATH_UI_POINTS * narrow),
                    draw_order=22.0 + 0.1 * min(k, 15),
                ),
            )
            self._static(
                P.world_sensor(dev),
                rr.Boxes3D(
                    half_sizes=[SENSOR_HALF_SIZE_M],
                    colors=[colour],
                    fill_mode="solid",
                    labels=[dev],
                    show_labels=True,
                ),
                rr.Arrows3D(  # x, y, z in red, green, blue (labels overlapped the unit's)
                    vectors=np.eye(3) * 0.12,
                    colors=list(P.XYZ_COLOURS),
                ),
            )
            self._static(
                P.world_trail(dev), rr.LineStrips3D.from_fields(colors=[colour], radii=0.01)
            )
        self._log_status_table(0.0)
        self._log_walk_table(0.0)

    def _log_start(self) -> None:
        self._static(
            P.MAP_START,
            rr.Points2D(
                to_view([self._truth_origin]),
                radii=0.2,
                colors=[[240, 240, 240]],
                labels=["start"],
                show_labels=True,
                draw_order=30.0,
            ),
        )
        self._bounds.add([self._truth_origin])

    # ---- dynamic --------------------------------------------------------------------------------
    def _log_diagnostic(
        self, device: str, name: str, t: npt.NDArray[Any], v: npt.NDArray[Any]
    ) -> None:
        if not len(t):
            return
        ent = P.entity(device, name)
        if ent not in self._styled:
            self._styled.add(ent)
            words = P.DIAGNOSTIC_NAMES.get(name, name.split("/")[-1].replace("_", " "))
            style: dict[str, Any] = {}
            if "threshold" in name:
                k = sum(1 for e in self._styled if e.startswith(P.entity(device, "steps/thr")))
                colour = P.THRESHOLD_COLOURS[(k - 1) % len(P.THRESHOLD_COLOURS)]
                # its rows are the ends of runs of one value: averaged over a zoomed-out pixel,
                # a step drew as a ramp through the whole baseline (no aggregation keeps it)
                style["aggregation_policy"] = "Off"
            else:
                colour = P.STATISTIC_COLOUR
            self._static(ent, rr.SeriesLines(names=[words], colors=[colour], widths=[1.5], **style))
        vals = np.asarray(v, dtype=float)
        if name in P.LOG10_DIAGNOSTICS:
            vals = np.log10(np.maximum(vals, 1e-12))
        if "threshold" not in name:  # the statistic: its dips at about DETECTOR_RATE_HZ
            tt, vv = self._reducer(device, name).feed(t, vals)
            self._add(ent, _scalars, tt, {"v": vv})
            return
        if vals.ndim > 1 and vals.shape[1] > 1:  # several series: sent as they are
            self._add(ent, _scalars, np.asarray(t, dtype=float), {"v": vals})
            return
        tt, vv = self._compress.setdefault((device, name), _RunCompressor()).feed(t, vals)
        self._add(ent, _scalars, tt, {"v": vv})

    def _log_stance(self, device: str, out: EngineOutput) -> None:
        """Stance along the top of the signal plots: a thick line from initial contact to
        toe-off, broken (NaN) in between."""
        info = self._devices.get(device) or DeviceInfo(device)
        ranges = P.sensor_ranges(info, *(d for d in self._devices.values() if d is not info))
        starts = np.array([p.start_s for p in out.stance_phases])
        ends = np.array([p.end_s for p in out.stance_phases])
        t = np.column_stack([starts, ends, ends]).ravel()
        for plot, channel in (("accel", "accel_ln"), ("gyro", "gyro")):
            top = 0.92 * ranges.plot_range(channel)[1]
            v = np.tile([top, top, np.nan], len(starts))
            self._add(P.stance_band(device, plot), _scalars, t, {"v": v})

    def _mark_left_out(self, device: str, strides: list[Stride]) -> None:
        """A cross on each stride of a walk that its steady-state mean leaves out (the walk's
        first and last two, turns, strides without a swing): the walk table's mean ± SD is of
        the others, and unmarked those strides looked like the detector misfiring."""
        kept = {id(s) for s in steady_state(strides)[0]}
        out = [s for s in strides if id(s) not in kept]
        if not out:
            return
        t = np.array([s.end_s for s in out])
        for series, values in (
            ("stride_length", [s.length_m for s in out]),
            ("stride_velocity", [s.velocity_mps for s in out]),
        ):
            self._add(P.left_out(device, series), _scalars, t, {"v": np.array(values)})

    def _log_strides(self, device: str, out: EngineOutput) -> None:
        strides = out.strides
        for s in strides:
            if (device, s.walk) not in self._open_strides:  # a walk never summarised is let go
                for key in [k for k in self._open_strides if k[0] == device and k[1] < s.walk - 1]:
                    del self._open_strides[key]
            self._open_strides.setdefault((device, s.walk), []).append(s)
        t = np.array([s.end_s for s in strides])
        self._add(
            P.entity(device, "gait/stride_length"),
            _scalars,
            t,
            {"v": np.array([s.length_m for s in strides])},
        )
        self._add(
            P.entity(device, "gait/stride_velocity"),
            _scalars,
            t,
            {"v": np.array([s.velocity_mps for s in strides])},
        )
        self._add(
            P.entity(device, "gait/step_frequency"),
            _scalars,
            t,
            {"v": np.array([s.cadence_ppm for s in strides])},
        )
        self._raise_tops(strides)
        frame = self._frame(device, strides[0].start_s)
        segments = []
        for s in strides:
            since = frame.last_end_s
            gap = since is not None and any(
                since - GAP_TOLERANCE_S <= t < s.start_s for t in self._link_gaps.get(device, ())
            )
            segments.extend(frame.add(s, after_gap=gap))
        self._log_segments(device, segments)

    def _raise_tops(self, strides: Sequence[Stride]) -> None:
        """Keep the largest stride length and velocity; a live viewer whose plots do not hold
        them gets its layout again (once for each round range: see ``gait_range``)."""
        for series, values in (
            ("stride_length", [s.length_m for s in strides]),
            ("stride_velocity", [s.velocity_mps for s in strides]),
        ):
            top = max((v for v in values if math.isfinite(v)), default=-math.inf)
            if top > self._gait_tops.get(series, -math.inf):
                self._gait_tops[series] = top
        if self._viewer_outlets and not self._finished:
            tops, shown = self._gait_tops, self._shown_tops
            if any(gait_range(k, v) != gait_range(k, shown.get(k)) for k, v in tops.items()):
                self._shown_tops = dict(self._gait_tops)
                self._send_live_layout()

    def _log_segments(self, device: str, segments: Sequence[Any]) -> None:
        if not segments:
            return
        a = np.array([s.start for s in segments])
        b = np.array([s.end for s in segments])
        t = np.array([s.t_s for s in segments])
        self._bounds.add(a)
        self._bounds.add(b)
        self._add(P.map_trajectory(device), _segments2d, t, {"a": to_view(a), "b": to_view(b)})
        self._add(P.map_footsteps(device), _points2d, t, {"p": to_view(b)})
        gaps = [s for s in segments if s.after_gap_s > 0.0]
        if gaps:
            self._log_map_gaps(device, gaps)
        self._refit_live_map(float(t[-1]))

    def _log_map_gaps(self, device: str, segments: Sequence[Any]) -> None:
        """Where a unit's path goes on after strides went missing (a link gap): marked, as the
        path after it is not where the foot was (the walk between is not in the data)."""
        ent = P.map_gaps(device)
        if ent not in self._styled:
            self._styled.add(ent)
            self._static(
                ent,
                rr.Points2D.from_fields(
                    colors=[P.GAP_COLOUR], radii=rr.Radius.ui_points(5.0), show_labels=True,
                    draw_order=28.0,
                ),
            )  # fmt: skip
        t = np.array([s.t_s for s in segments])
        words = [f"{device}: no strides for {s.after_gap_s:.1f} s" for s in segments]
        points = to_view(np.array([s.start for s in segments]))
        self._add(ent, _gap_marks, t, {"p": points, "label": np.array(words, dtype=object)})

    def _refit_live_map(self, t_s: float) -> None:
        """The viewer's map is fitted again when the path leaves it (at most every
        ``REFIT_INTERVAL_S``): the layout is sent anew with wider bounds."""
        if not self._viewer_outlets or self._finished:
            return
        if self._live_range is not None:
            (x0, x1), (y0, y1) = self._live_range
            (a0, a1), (b0, b1) = self._bounds.view_range(margin_m=0.0, fraction=0.0)
            inside = x0 <= a0 and a1 <= x1 and y0 <= b0 and b1 <= y1
            if inside or t_s - self._live_refit_t < REFIT_INTERVAL_S:
                return
        self._live_refit_t = t_s
        self._live_range = self._bounds.view_range(margin_m=2.0, fraction=0.25)
        self._send_live_layout()

    def _send_live_layout(self) -> None:
        if self._layouts is None:
            self._layouts = _LayoutSender(self._viewer_outlets)
        self._layouts.want(
            list(self._devices.values()), self._live, self._live_range, self._shown_tops
        )

    def _log_poses(self, device: str, out: EngineOutput) -> None:
        """Poses at most every ``POSE_MIN_INTERVAL_S``, and, while the foot stands still (moved
        less than ``POSE_MIN_MOVE_M`` and turned less than ``POSE_MIN_TURN_DEG`` since the last
        one drawn), only every ``POSE_MAX_INTERVAL_S``: the viewer keeps the last one."""
        last = self._last_pose.get(device)
        ts, ps, qs = [], [], []
        cos_turn = math.cos(math.radians(POSE_MIN_TURN_DEG) / 2)
        for pose in out.poses:
            if last is not None:
                dt = pose.t_s - last[0]
                if dt < POSE_MIN_INTERVAL_S - 1e-6:
                    continue
                if dt < POSE_MAX_INTERVAL_S - 1e-6:
                    moved = math.dist(pose.position_m, last[1])
                    dot = abs(sum(a * b for a, b in zip(pose.quat_wxyz, last[2], strict=True)))
                    if moved < POSE_MIN_MOVE_M and dot > cos_turn:
                        continue
            last = (pose.t_s, tuple(pose.position_m), tuple(pose.quat_wxyz))
            ts.append(pose.t_s)
            ps.append(pose.position_m)
            w, x, y, z = pose.quat_wxyz
            qs.append((x, y, z, w))  # Rerun wants x, y, z, w
        if not ts or last is None:
            return
        self._last_pose[device] = last
        t = np.array(ts)
        p = np.array(ps, dtype=float)
        self._add(P.world_pose(device), _translations, t, {"p": p})
        self._add(P.world_sensor(device), _rotations, t, {"q": np.array(qs, dtype=float)})
        self._log_trail(device, t, p)

    def _log_trail(self, device: str, t: npt.NDArray[Any], p: npt.NDArray[Any]) -> None:
        """The path in pieces of ``TRAIL_PIECE_S``, each starting where the last one ended; a
        piece is drawn when the next one begins (or at the end)."""
        piece, points, last = self._trail.get(device, (-1, [], 0.0))
        rows_t: list[float] = []
        rows: list[Any] = []
        for ti, pi in zip(t.tolist(), p, strict=True):
            k = math.floor(ti / TRAIL_PIECE_S)
            if points and k != piece:
                rows_t.append(last)
                rows.append(np.array(points))
                points = points[-1:]
            points.append(pi)
            piece, last = k, ti
        self._trail[device] = (piece, points, last)
        self._send_trail(device, rows_t, rows)

    def _send_trail(self, device: str, t: list[float], strips: list[Any]) -> None:
        if strips:
            column = np.empty(len(strips), dtype=object)
            column[:] = strips
            self._add(P.world_trail(device), _strips3d, np.array(t), {"strip": column})

    def _log_text(self, t_s: float, text: str, level: str) -> None:
        self._add_when_due(
            P.SESSION_LOG,
            _text_log,
            [t_s],
            {"text": np.array([text], dtype=object), "level": np.array([level], dtype=object)},
        )

    def _add_when_due(
        self, entity: str, build: Any, t: Sequence[float], fields: Mapping[str, Any]
    ) -> None:
        """Rows now, or, those dated after the newest sample, once the samples reach them."""
        for i, ti in enumerate(t):
            row = {k: np.asarray(v)[i : i + 1] for k, v in fields.items()}
            if ti <= self._t_last:
                self._add(entity, build, np.array([ti]), row)
            else:
                self._future.append((float(ti), entity, build, row))
        self._future.sort(key=lambda r: r[0])

    def _release_due(self, t_s: float) -> None:
        k = 0
        while k < len(self._future) and self._future[k][0] <= t_s:
            ti, entity, build, row = self._future[k]
            self._add(entity, build, np.array([ti]), row)
            k += 1
        del self._future[:k]

    def _log_label(self, label: Label) -> None:
        key = (label.text, float(label.start_s))
        seen = self._labels.get(key)
        self._labels[key] = label
        target = label.target_ppm
        if target is None:
            target = self._truth_targets.get(label.text) or cadence_in_text(label.text)
        if seen is None:
            # short enough for the log view's body column (it was cut at "steps/m")
            text = (
                f"label: {label.text}"
                if target is None
                else f"{label.text}: target {target:g} steps/min"
            )
            self._log_text(label.start_s, text, "INFO")
            if target is not None:
                self._add_when_due(
                    P.TARGET_CADENCE, _scalars, [label.start_s], {"v": np.array([target])}
                )
        if label.end_s is not None and (seen is None or seen.end_s is None) and target is not None:
            # the line grows with the walk (a point every TARGET_STEP_S), then breaks (NaN)
            # so it is not joined to the next walk's target
            t = np.arange(label.start_s + TARGET_STEP_S, label.end_s, TARGET_STEP_S)
            t = np.concatenate([t, [label.end_s, label.end_s]])
            v = np.full(len(t), target)
            v[-1] = np.nan
            self._add_when_due(P.TARGET_CADENCE, _scalars, list(t), {"v": v})

    def _log_walk_summary(self, s: WalkSummary) -> None:
        key = (s.device, s.walk)
        self._summarised.add(key)
        row = WalkRow.from_summary(s)
        if row.target_ppm is None:  # the protocol did not say: the label or the known truth
            row = dataclasses.replace(row, target_ppm=self._target_for(s.label))
        self._set_walk_row(s.end_s, row)
        level = {"valid": "INFO", "attention": "WARN", "invalid": "ERROR"}.get(s.verdict, "INFO")
        why = f": {'; '.join(s.reasons)}" if s.reasons else ""
        name = f"walk {s.walk + 1}"
        # a walk named by its number only is not named twice ("walk 1 (walk 1) valid")
        label = "" if s.label == name else f" ({s.label or 'no label'})"
        self._log_text(s.end_s, f"{s.device}: {name}{label} {s.verdict}{why}", level)
        self._log_walk_table(s.end_s)

    def _set_walk_row(self, t_s: float, row: WalkRow) -> None:
        key = (row.device, row.walk)
        self._walk_rows[key] = row
        if not self._in_step:  # a live run's tables go as they come: no history to keep
            self._walks_as_of.note(key, t_s, row)

    def _log_walk_table(self, t_s: float, both_feet: Sequence[str] = ()) -> None:
        outlets = None
        if not self._in_step:  # the file's at the end; a viewer watching gets them now too
            self._walks_as_of.times.add(t_s)
            if both_feet:
                self._both_feet[t_s] = both_feet
            outlets = self._viewer_outlets
        self._send_walk_table(t_s, self._walk_rows.values(), both_feet, outlets)

    def _send_walk_table(
        self,
        t_s: float,
        rows: Iterable[WalkRow],
        both_feet: Sequence[str] = (),
        outlets: Sequence[Outlet] | None = None,
    ) -> None:
        if outlets is not None and not outlets:
            return
        ended = self._ended_at is not None and t_s >= self._ended_at
        text = walk_table(sorted(rows, key=lambda r: (r.walk, r.device)), ended=ended)
        if both_feet:
            text += "\n\n**Both feet**\n\n" + "\n".join(f"- {line}" for line in both_feet)
        cells = {"text": np.array([text], dtype=object)}
        self._add(P.WALK_TABLE, _markdown, np.array([t_s]), cells, outlets=outlets)

    def _log_unit_status(self, s: UnitStatus) -> None:
        dev = s.device
        self._add(
            P.entity(dev, "status/packet_rate"),
            _scalars,
            np.array([s.t_s]),
            {"v": np.array([s.packet_rate_hz])},
        )
        self._add(
            P.entity(dev, "status/lost_samples"),
            _scalars,
            np.array([s.t_s]),
            {"v": np.array([float(s.lost_samples)])},
        )
        row = StatusRow.from_status(s)
        battery = self._battery.get(dev)
        if row.battery_mv is None and battery is not None and battery.last_mv is not None:
            # a status without its reading (a replayed one): the samples' battery channel (the
            # row said "–" for a whole replay, and 4.09 V only at the end)
            row = dataclasses.replace(row, battery_mv=battery.last_mv)
        self._set_status(s.t_s, row)
        counts = (s.lost_samples, s.reconnects, tuple(sorted(s.clipped.items())))
        last = self._status_logged.get(dev)
        if last is None or last[1] != counts or s.t_s - last[0] >= STATUS_INTERVAL_S:
            self._status_logged[dev] = (s.t_s, counts)
            self._log_status_table(s.t_s)

    def _set_status(self, t_s: float, row: StatusRow) -> None:
        self._status[row.device] = row
        if not self._in_step:
            self._status_as_of.note(row.device, t_s, row)

    def _log_status_table(self, t_s: float) -> None:
        outlets = None
        if not self._in_step:  # the file's at the end; a viewer watching gets them now too
            self._status_as_of.times.add(t_s)
            outlets = self._viewer_outlets
        self._send_status_table(t_s, self._status.values(), outlets)

    def _send_status_table(
        self, t_s: float, rows: Iterable[StatusRow], outlets: Sequence[Outlet] | None = None
    ) -> None:
        if outlets is not None and not outlets:
            return
        self._add(
            P.STATUS_TABLE,
            _markdown,
            np.array([t_s]),
            {"text": np.array([status_table(rows)], dtype=object)},
            outlets=outlets,
        )

    def _log_tables_as_of(self) -> None:
        """A run from files: its walk and unit tables, each with the rows as of its time (a
        viewer that watched gets them again at the same times: the later row is shown)."""
        if self._in_step:
            return
        for t in sorted(self._walks_as_of.times):
            rows = self._walks_as_of.at(t).values()
            self._send_walk_table(t, rows, self._both_feet.get(t, ()))
        for t in sorted(self._status_as_of.times):
            known = self._status_as_of.at(t)
            self._send_status_table(t, [known.get(d) or StatusRow(d) for d in self._status])

    def _count(self, block: SampleBlock) -> bool:
        """Count the block's samples and those lost before and in it: whether any were."""
        seen = self._seen.setdefault(block.device, [0.0, 0.0, float(block.t_s[0]), 0.0, -1.0])
        seq = block.seq
        first_gap = float(seq[0]) - seen[4] - 1.0 if seen[4] >= 0 else 0.0
        inner = float(seq[-1] - seq[0]) - (len(seq) - 1)  # the block's seq increases
        seen[0] += len(block)
        seen[1] += max(first_gap, 0.0) + max(inner, 0.0)
        seen[3] = float(block.t_s[-1])
        seen[4] = float(seq[-1])
        return first_gap > 0 or inner > 0

    def _status_from_samples(self, *devices: str) -> None:
        """Each unit's row (or ``devices``') from the samples seen here, completed with its last
        UnitStatus (reconnects, clipping, the link's own count of lost samples, its battery
        reading), as of its newest sample."""
        for dev, (n, lost, t0, t1, _) in self._seen.items():
            if devices and dev not in devices:
                continue
            battery = self._battery.get(dev)
            last = self._status.get(dev) or StatusRow(dev)
            rate = (n + lost - 1) / (t1 - t0) if t1 > t0 else None
            row = StatusRow(
                dev,
                packet_rate_hz=rate
                if last.packet_rate_hz is None or self._finished
                else (last.packet_rate_hz),
                samples=int(n),
                lost_samples=max(int(lost), last.lost_samples or 0),
                reconnects=last.reconnects,
                battery_mv=last.battery_mv
                if last.battery_mv is not None
                else (battery.last_mv if battery else None),
                clipped=last.clipped,
            )
            self._set_status(t1, row)
            if not self._in_step:
                self._log_status_table(t1)
        if self._in_step or not devices:
            self._log_status_table(self._t_last)

    def _release_held(self) -> None:
        """Rows held back until the end: map strides before alignment, the last compressed row,
        labels up to the last sample. Label rows dated after the last sample (a protocol that
        was stopped early) are dropped: those walks did not happen."""
        self._release_due(self._t_last)
        if self._future:
            logger.debug("Rerun: %d label rows after the last sample dropped", len(self._future))
            self._future.clear()
        for dev, (_, points, last) in list(self._trail.items()):
            if len(points) > 1:
                self._send_trail(dev, [last], [np.array(points)])
            self._trail[dev] = (-1, [], 0.0)
        for dev, frame in self._frames.items():
            self._log_segments(dev, frame.finish())
        for (dev, name), comp in self._compress.items():
            t, v = comp.finish()
            self._add(P.entity(dev, name), _scalars, t, {"v": v})
        for (dev, name), red in self._reduce.items():
            t, v = red.finish()
            ent = P.channel_entity(dev, name) if name in _REDUCED else P.entity(dev, name)
            self._add(ent, _scalars, t, {"v": v})


#: a unit's counts before its first block (samples, lost, first t, last t, last seq)
_NOT_SEEN = (0.0, 0.0, math.nan, math.nan, -1.0)


def _holes(
    block: SampleBlock, t_before: float, seq_before: float
) -> tuple[npt.NDArray[Any], npt.NDArray[Any]]:
    """Where samples are missing in a block or before it (the unit's last sample: ``t_before``
    and ``seq_before``, −1 for none): the indices to insert at and the times, midway across
    each hole. A 4 s link gap was drawn as a straight line across it."""
    seq, t = block.seq, block.t_s
    k = (np.diff(seq) > 1).nonzero()[0] + 1
    t_hole = 0.5 * (t[k - 1] + t[k])
    if seq_before >= 0 and seq[0] - seq_before > 1 and t_before < t[0]:
        k = np.concatenate([[0], k])
        t_hole = np.concatenate([[0.5 * (t_before + t[0])], t_hole])
    return k, t_hole


def _context(devices: Sequence[DeviceInfo]) -> RunContext:
    return RunContext(
        devices=tuple(devices), preset="", settings={}, source_path="", source_format=""
    )
