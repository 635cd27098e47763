"""The session recorder: writes a recording (format ``shimmerlive.recording/1``) to an MCAP file.

This is the project's one importer of the ``mcap`` writer. The layout (topics, schemas, times) is
described in ``docs/recording-format.md``; :mod:`shimmerlive.sources.recording` reads it back.

Crash behaviour: the open MCAP chunk is closed and handed to the operating system at least every
``flush_interval_s`` of wall time (checked on every write and by a small background thread, so
data also reaches the file when writes pause). A killed process therefore loses at most the last
``flush_interval_s`` of data; :func:`shimmerlive.sources.recording.read_recording` reads everything
before the cut.

Threads: the ``write_*`` methods may be called from any one thread at a time (typically a
dedicated recorder thread fed by a queue); an internal lock serialises them with the flusher.
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import math
import os
import threading
import time
from collections.abc import Callable, Mapping
from types import TracebackType
from typing import IO, Any

import numpy as np
from mcap.writer import CompressionType, Writer

from shimmerlive import __version__
from shimmerlive import recording_schema as rs
from shimmerlive.device.link import LinkEvent
from shimmerlive.errors import RecordingError, RecordingWriteError
from shimmerlive.records import (
    CHANNEL_UNITS,
    IMU_CHANNELS,
    CalibrationChange,
    DeviceInfo,
    GaitEvent,
    Label,
    LinkGap,
    MetronomeBeat,
    RawChunk,
    SampleBlock,
    Stride,
    WalkSummary,
)

logger = logging.getLogger(__name__)

RAW_ENCODING = "shimmer3"
"""Message encoding of the raw channels: the message data is the bytes exactly as sent/received."""

RecordedEvent = GaitEvent | Stride | LinkGap | CalibrationChange | WalkSummary | MetronomeBeat

# Channel kinds, stored in every channel's metadata under "kind".
KIND_RAW = "raw"
KIND_CONFIG = "config"
KIND_IMU = "imu"
KIND_LABEL = "label"
KIND_GAIT_EVENT = "gait_event"
KIND_STRIDE = "stride"
KIND_LINK_GAP = "link_gap"
KIND_CALIBRATION = "calibration"
KIND_LINK_EVENT = "link_event"
KIND_WALK_SUMMARY = "walk_summary"
KIND_BEAT = "metronome_beat"

_EVENT_CHANNELS: dict[type, tuple[str, str, str]] = {
    # record type → (kind, topic suffix, protobuf message)
    GaitEvent: (KIND_GAIT_EVENT, "events/gait", "GaitEvent"),
    Stride: (KIND_STRIDE, "events/stride", "Stride"),
    LinkGap: (KIND_LINK_GAP, "events/link_gap", "LinkGap"),
    CalibrationChange: (KIND_CALIBRATION, "events/calibration", "CalibrationChange"),
    WalkSummary: (KIND_WALK_SUMMARY, "events/walk_summary", "WalkSummary"),
    MetronomeBeat: (KIND_BEAT, "session/metronome", "MetronomeBeat"),
}


def _event_time(event: RecordedEvent) -> float:
    """The sensor time an event is logged at: a stride or walk at its end, a gap at its start."""
    if isinstance(event, Stride | WalkSummary):
        return float(event.end_s)
    if isinstance(event, LinkGap):
        return float(event.start_s)
    return float(event.t_s)


_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


def _ns(seconds: float) -> int:
    return round(seconds * 1e9)


def _config_msg(info: DeviceInfo) -> Any:
    """The ``DeviceConfig`` message of a device's configuration."""
    msg = rs.DeviceConfig(
        device=info.device,
        name=info.name,
        placement=info.placement,
        side=info.side,
        sample_rate_hz=float(info.sample_rate_hz),
        firmware=info.firmware,
        hardware=info.hardware,
        timestamp_bytes=int(info.timestamp_bytes),
        channels=list(info.channels),
        inquiry=bytes(info.inquiry),
        calibration=bytes(info.calibration),
    )
    for range_name, code in info.ranges.items():
        msg.ranges[str(range_name)] = int(code)
    for key, text in info.extra.items():
        msg.extra[str(key)] = str(text)
    return msg


class McapRecorder:
    """Writes one session to ``path`` as an MCAP recording (``shimmerlive.recording/1``).

    Parameters
    ----------
    path
        File to create (overwritten if it exists), or an open binary file object (left open).
    flush_interval_s
        Longest wall time data stays in memory before it is written to the file.
    metadata
        Free session metadata (e.g. ``{"scenario": "thesis", "operator": "…"}``), stored in the
        MCAP metadata record ``session``.
    chunk_size_bytes, compression
        MCAP chunking: a chunk is also closed when it exceeds this size; ``"zstd"``, ``"lz4"``
        or ``"none"``.
    background_flush
        Run a daemon thread that flushes when writes pause; without it, flushing only happens
        inside the ``write_*`` calls.
    clock
        Wall clock for the flush schedule (seconds, monotonic); a parameter for tests.

    Raises
    ------
    RecordingError
        The file cannot be created or written (e.g. disk full). Data flushed before the error
        stays readable.
    """

    def __init__(
        self,
        path: str | os.PathLike[str] | IO[bytes],
        *,
        flush_interval_s: float = 1.0,
        metadata: Mapping[str, str] | None = None,
        chunk_size_bytes: int = 1 << 20,
        compression: str = "zstd",
        background_flush: bool = True,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not flush_interval_s > 0 or not math.isfinite(flush_interval_s):
            raise ValueError(f"flush_interval_s must be a positive number, got {flush_interval_s}")
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {', '.join(_COMPRESSION)}")
        self.flush_interval_s = float(flush_interval_s)
        self._clock = clock
        self._lock = threading.RLock()
        self._error: RecordingError | None = None
        self._error_reported = False  # raised to a caller yet
        self._closed = False
        if isinstance(path, str | os.PathLike):
            self.path = str(path)
            try:
                self._file: IO[bytes] = open(path, "wb")  # noqa: SIM115 - closed in close()
            except OSError as exc:
                raise RecordingWriteError(
                    f"cannot create recording {self.path}: {exc.strerror or exc}",
                    str(exc.strerror or exc),
                ) from exc
            self._owns_file = True
        else:
            self.path = str(getattr(path, "name", "<stream>"))
            self._file = path
            self._owns_file = False
        self._writer = Writer(
            self._file, chunk_size=chunk_size_bytes, compression=_COMPRESSION[compression]
        )
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._raw_seq: dict[str, int] = {}
        self._msg_seq: dict[int, int] = {}
        self._origin_ns: dict[str, int] = {}  # host time (ns) of each device's sensor time 0
        self._origin_from_samples: set[str] = set()
        self._session_device: str | None = None  # whose origin labels use
        self._last_log_ns = 0
        # configurations recorded before any timed message: written with the next message's
        # log time (not at 1970, which would stretch every viewer's timeline over decades)
        self._pending_configs: list[tuple[int, bytes]] = []
        self._dirty = False
        self._last_flush = self._clock()
        self.messages_written = 0
        try:
            self._guard(self._start, dict(metadata or {}))
        except RecordingError:
            self._closed = True
            if self._owns_file:
                with contextlib.suppress(OSError):
                    self._file.close()
            raise
        self._stop = threading.Event()
        self._flusher: threading.Thread | None = None
        if background_flush:
            self._flusher = threading.Thread(
                target=self._flush_loop, name="shimmerlive-mcap-flush", daemon=True
            )
            self._flusher.start()

    # -- context manager -------------------------------------------------------------------

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc is None:
            self.close()
            return
        try:  # do not hide the exception that ended the block
            self.close()
        except RecordingError as close_error:
            logger.error("%s", close_error)

    # -- public API ------------------------------------------------------------------------

    def add_device(self, info: DeviceInfo) -> None:
        """Record the configuration of a device (call again after a reconfiguration: the later
        record supersedes the earlier one)."""
        data = _config_msg(info).SerializeToString()

        def write() -> None:
            channel = self._channel(info.device, KIND_CONFIG, "config", "DeviceConfig")
            if self._last_log_ns == 0:
                self._pending_configs.append((channel, data))
                return
            t = self._last_log_ns
            self._add(channel, t, t, data)

        self._guard(write)

    def write_raw(self, chunk: RawChunk | LinkEvent) -> None:
        """Record bytes exactly as received from (``rx``) or sent to (``tx``) a device, with the
        host receive time as the message log time; a :class:`LinkEvent` (what a device session
        hands its raw sink beside the bytes) goes to :meth:`write_link_event`."""
        if isinstance(chunk, LinkEvent):
            self.write_link_event(chunk)
            return
        if chunk.direction not in ("rx", "tx"):
            raise ValueError(f"RawChunk.direction must be 'rx' or 'tx', got {chunk.direction!r}")

        def write() -> None:
            dev = chunk.device
            if dev not in self._origin_ns and chunk.direction == "rx":
                self._set_origin(dev, chunk.host_time_ns)
            channel = self._channel(
                dev, KIND_RAW, f"raw/{chunk.direction}", None, {"direction": chunk.direction}
            )
            t = int(chunk.host_time_ns)
            self._add(channel, t, t, bytes(chunk.data), sequence=self._next_raw_seq(dev))

        self._guard(write)

    def write_link_event(self, event: LinkEvent) -> None:
        """Record a step of a device's link (``/{dev}/raw/link``), in order with its raw
        chunks: it shares their MCAP ``sequence`` counter."""
        msg = rs.LinkEventMsg(
            device=event.device,
            kind=event.kind,
            host_time_ns=int(event.host_time_ns),
            crc_bytes=int(event.crc_bytes),
            elapsed_ticks=-1 if event.elapsed_ticks is None else int(event.elapsed_ticks),
            reason=event.reason,
        )
        if event.info is not None:
            msg.config.CopyFrom(_config_msg(event.info))
        data = msg.SerializeToString()

        def write() -> None:
            channel = self._channel(event.device, KIND_LINK_EVENT, "raw/link", "LinkEvent")
            t = int(event.host_time_ns)
            self._add(channel, t, t, data, sequence=self._next_raw_seq(event.device))

        self._guard(write)

    def _next_raw_seq(self, device: str) -> int:
        seq = self._raw_seq.get(device, 0)
        self._raw_seq[device] = seq + 1
        return seq

    def write_samples(self, block: SampleBlock) -> None:
        """Record calibrated samples, one protobuf ``ImuSample`` message per sample."""
        n = len(block)
        if n == 0:
            return
        dev = block.device
        t_s = np.asarray(block.t_s, dtype=np.float64)
        seq = np.asarray(block.seq, dtype=np.int64)
        host = None if block.host_time_ns is None else np.asarray(block.host_time_ns, np.int64)
        vectors = {
            name: np.asarray(block.channels[name], dtype=np.float64).reshape(n, 3)
            for name in IMU_CHANNELS
            if name in block.channels
        }
        scalars = {
            name: np.asarray(values, dtype=np.float64).reshape(n)
            for name, values in block.channels.items()
            if name not in IMU_CHANNELS
        }
        # Python floats/ints once per block: protobuf setters are faster on them than on numpy.
        t_list = t_s.tolist()
        seq_list = seq.tolist()
        host_list = host.tolist() if host is not None else None
        vec_lists = {name: v.tolist() for name, v in vectors.items()}
        scalar_lists = {name: v.tolist() for name, v in scalars.items()}
        units = {
            name: block.units.get(name, CHANNEL_UNITS.get(name, "")) for name in block.channels
        }

        def write() -> None:
            if dev not in self._origin_from_samples and host_list is not None:
                # Better than the first raw bytes' time (those may be a command response).
                self._set_origin(dev, host_list[0] - _ns(t_list[0]))
                self._origin_from_samples.add(dev)
            origin = self._origin(dev)
            channel = self._channel(
                dev, KIND_IMU, "imu", "ImuSample", {"units": json.dumps(units, sort_keys=True)}
            )
            for i in range(n):
                msg = rs.ImuSample(t_s=t_list[i], seq=seq_list[i])
                if host_list is not None:
                    msg.host_time_ns = host_list[i]
                for name, rows in vec_lists.items():
                    v = getattr(msg, name)
                    v.x, v.y, v.z = rows[i]
                for name, values in scalar_lists.items():
                    msg.signals[name] = values[i]
                publish = origin + _ns(t_list[i])
                log = host_list[i] if host_list is not None else publish
                self._add(channel, log, publish, msg.SerializeToString(), sequence=seq_list[i])

        self._guard(write)

    def write_label(self, label: Label) -> None:
        """Record a session label (write it again with ``end_s`` set when it closes)."""
        data = rs.to_message(label).SerializeToString()

        def write() -> None:
            channel = self._channel("", KIND_LABEL, "session/labels", "Label")
            t = self._session_origin() + _ns(label.start_s)
            self._add(channel, t, t, data)

        self._guard(write)

    def write_event(self, event: RecordedEvent) -> None:
        """Record a detected gait event, a stride, a link gap or a calibration change."""
        try:
            kind, suffix, message = _EVENT_CHANNELS[type(event)]
        except KeyError:
            raise TypeError(
                f"cannot record {type(event).__name__}; expected GaitEvent, Stride, LinkGap, "
                "CalibrationChange or WalkSummary"
            ) from None
        msg = rs.to_message(event)
        t_s = _event_time(event)
        data = msg.SerializeToString()

        def write() -> None:
            if isinstance(event, MetronomeBeat):  # a session event, on the host's clock
                channel = self._channel("", kind, suffix, message)
                self._add(channel, event.host_time_ns, event.host_time_ns, data)
                return
            channel = self._channel(event.device, kind, suffix, message)
            t = self._origin(event.device) + _ns(float(t_s))
            self._add(channel, t, t, data)

        self._guard(write)

    def mark_stopped(self, reason: str) -> None:
        """A ``shimmerlive.stopped`` metadata record: what this file holds stopped early, for
        ``reason`` (an export of a recording a full disk cut keeps saying so)."""

        def write() -> None:
            self._writer.add_metadata(rs.STOPPED_METADATA, {"reason": reason})

        self._guard(write)

    def add_session_metadata(self, metadata: Mapping[str, str]) -> None:
        """Another ``session`` metadata record (a reader takes the later one's values): the
        session record as it stands at the end, when it changed during the run (notes)."""

        def write() -> None:
            self._writer.add_metadata("session", {str(k): str(v) for k, v in metadata.items()})

        self._guard(write)

    def flush(self) -> None:
        """Write everything recorded so far to the file now."""
        self._guard(self._flush)

    def close(self) -> None:
        """Finish the file (summary and footer) and close it. Safe to call more than once.

        After a write error the file is closed as it is (readable up to the error); an error
        the background flush met and no write call reported yet is raised here.
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._stop.set()
        if self._flusher is not None:
            self._flusher.join()
        with self._lock:
            failed = self._error is not None
            try:
                if not failed:
                    if self._pending_configs:
                        self._write_pending_configs(self._last_log_ns)
                    self._writer.finish()
                    self._file.flush()
            except OSError as exc:
                self._error = self._write_error(exc)
                self._error_reported = True
                raise self._error from exc
            finally:
                if self._owns_file:
                    try:
                        self._file.close()
                    except OSError:
                        # The buffered tail could not be written; what was flushed remains.
                        logger.warning("closing %s lost its unflushed tail", self.path)
            if self._error is not None and not self._error_reported:
                self._error_reported = True
                raise self._error

    @property
    def error(self) -> RecordingError | None:
        """The write error that stopped the recording, if any."""
        return self._error

    # -- internals -------------------------------------------------------------------------

    def _start(self, metadata: dict[str, str]) -> None:
        self._writer.start(profile=rs.SCHEMA_VERSION, library=f"shimmerlive {__version__}")
        self._writer.add_metadata(
            "shimmerlive.recording",
            {
                "schema": rs.SCHEMA_VERSION,
                "software": f"shimmerlive {__version__}",
                "flush_interval_s": repr(self.flush_interval_s),
            },
        )
        if metadata:
            self._writer.add_metadata("session", {str(k): str(v) for k, v in metadata.items()})
        self._writer.flush()

    def _guard(self, action: Callable[..., Any], *args: Any) -> None:
        """Run a write action under the lock, turning OSError into RecordingError."""
        with self._lock:
            if self._error is not None:
                self._error_reported = True
                raise self._error
            if self._closed:
                raise RecordingError(f"recording {self.path} is already closed")
            try:
                action(*args)
                self._maybe_flush()
            except OSError as exc:
                self._error = self._write_error(exc)
                self._error_reported = True
                raise self._error from exc

    def _write_error(self, exc: OSError) -> RecordingWriteError:
        reason = exc.strerror or str(exc)
        hint = " (free some disk space or record elsewhere)" if exc.errno == errno.ENOSPC else ""
        logger.info("recording %s stopped: %s", self.path, reason)
        return RecordingWriteError(
            f"cannot write recording {self.path}: {reason}{hint}; recording stopped, "
            "the data written before this point stays readable",
            reason + hint,
            reason,
        )

    def _channel(
        self,
        device: str,
        kind: str,
        suffix: str,
        message: str | None,
        extra: Mapping[str, str] | None = None,
    ) -> int:
        key = (device, suffix)
        channel = self._channels.get(key)
        if channel is not None:
            return channel
        meta = {"kind": kind, "device": device, "format": rs.SCHEMA_VERSION, **(extra or {})}
        topic = f"/{suffix}" if kind in (KIND_LABEL, KIND_BEAT) else f"/{device}/{suffix}"
        if message is None:
            channel = self._writer.register_channel(topic, RAW_ENCODING, 0, meta)
        else:
            schema = self._schemas.get(message)
            if schema is None:
                schema = self._writer.register_schema(
                    rs.full_name(message), "protobuf", rs.FILE_DESCRIPTOR_SET
                )
                self._schemas[message] = schema
            channel = self._writer.register_channel(topic, "protobuf", schema, meta)
        self._channels[key] = channel
        return channel

    def _add(
        self, channel: int, log_ns: int, publish_ns: int, data: bytes, sequence: int = -1
    ) -> None:
        log_ns = max(0, int(log_ns))
        if self._pending_configs and log_ns > 0:
            self._write_pending_configs(log_ns)
        if sequence < 0:
            sequence = self._msg_seq.get(channel, 0)
            self._msg_seq[channel] = sequence + 1
        self._writer.add_message(
            channel,
            log_time=log_ns,
            publish_time=max(0, int(publish_ns)),
            data=data,
            sequence=sequence & 0xFFFFFFFF,
        )
        self._last_log_ns = max(self._last_log_ns, log_ns)
        self._dirty = True
        self.messages_written += 1

    def _write_pending_configs(self, log_ns: int) -> None:
        pending, self._pending_configs = self._pending_configs, []
        for channel, data in pending:
            self._add(channel, log_ns, log_ns, data)

    def _set_origin(self, device: str, origin_ns: int) -> None:
        self._origin_ns[device] = int(origin_ns)
        if self._session_device is None:
            self._session_device = device

    def _origin(self, device: str) -> int:
        """Host time (ns) of sensor time 0 of ``device``, as well as it is known."""
        origin = self._origin_ns.get(device)
        return origin if origin is not None else self._session_origin()

    def _session_origin(self) -> int:
        if self._session_device is None:
            return 0
        return self._origin_ns[self._session_device]

    def _maybe_flush(self) -> None:
        if self._dirty and self._clock() - self._last_flush >= self.flush_interval_s:
            self._flush()

    def _flush(self) -> None:
        if self._pending_configs:
            self._write_pending_configs(self._last_log_ns)
        self._writer.flush()
        self._dirty = False
        self._last_flush = self._clock()

    def _flush_loop(self) -> None:
        period = self.flush_interval_s / 2
        while not self._stop.wait(period):
            with self._lock:
                if self._closed or self._error is not None:
                    return
                try:
                    self._maybe_flush()
                except OSError as exc:
                    self._error = self._write_error(exc)
                    return
