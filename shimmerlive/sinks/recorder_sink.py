"""The MCAP recorder as a run's sink, on its own queue-fed thread.

Raw bytes arrive from the acquisition threads (:meth:`RecorderSink.log_raw`, never blocking);
calibrated samples, gait events, strides, walk rows, labels and link gaps from the processing
thread. Both only enqueue: compression and file writes run on the recorder's thread, never on a
serial reader.

The recording is written under ``NAME.mcap.part`` (locked: a second run writing the same file is
refused at the start) and renamed to ``NAME.mcap`` when it is complete. A full disk (or any
write error) stops the recording, not the run: the file is cut back to its last complete record
and closed with a valid MCAP footer, so it stays readable by any MCAP reader; the error is raised
to the run once (the sink is dropped, the analysis goes on). The recording is kept whichever way
the run ends — it is the one output a session cannot make again.
"""

from __future__ import annotations

import logging
import os
import queue
import threading
from collections.abc import Mapping, Sequence
from typing import Any

from shimmerlive import recording_schema as rs
from shimmerlive.errors import OutputError, RecordingError
from shimmerlive.files import PendingFile
from shimmerlive.records import (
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
from shimmerlive.sinks.base import RunContext, RunEnd, RunItem, Sink

logger = logging.getLogger(__name__)

_STOP = object()


class SalvageableFile:
    """A binary file whose writes are tracked at record boundaries, so a failed write can be
    undone and the file closed as a valid MCAP (magic, records, DataEnd, Footer, magic).

    Each ``write`` call of the MCAP writer is whole records; the offsets after the last few
    successful writes are kept, and :meth:`salvage` cuts back to the newest one that leaves
    room for the footer.
    """

    def __init__(self, raw: Any, name: str = "") -> None:
        # writes go to the unbuffered file under a buffered one: a write that fails half way
        # (a full disk) would leave its rest in the buffer, and every later seek, truncate and
        # flush would try it again and fail, the salvage's as well
        raw.flush()
        self._raw = getattr(raw, "raw", raw)
        self.name = name
        self._pos = raw.tell()
        self._boundaries: list[int] = [self._pos]
        self.failed = False

    def write(self, data: bytes | bytearray | memoryview) -> int:
        if self.failed:
            raise OSError("the recording stopped after an earlier write error")
        size = memoryview(data).nbytes
        try:
            self._write_all(data)
        except OSError:
            self.failed = True
            raise
        self._pos += size
        self._boundaries.append(self._pos)
        del self._boundaries[:-64]
        return size

    def _write_all(self, data: bytes | bytearray | memoryview) -> None:
        view = memoryview(data).cast("B")
        while view:  # an unbuffered write may take part of it
            n = self._raw.write(view)
            if not n:
                raise OSError("the recording's file took no bytes")
            view = view[n:]

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        if not self.failed:
            self._raw.flush()

    def salvage(self, reason: str = "") -> int:
        """Cut the file back to a record boundary and end it with a footer; the bytes kept.

        Before the footer goes a ``shimmerlive.stopped`` metadata record with ``reason`` (why the
        recording stopped early), so that a reader can tell the file from one closed at the
        run's end; at a boundary with no room for it the footer goes alone."""
        from mcap.data_stream import RecordBuilder
        from mcap.records import DataEnd, Footer, Metadata
        from mcap.writer import MCAP0_MAGIC

        def tail(marked: bool) -> bytes:
            builder = RecordBuilder()
            if marked:
                Metadata(name=rs.STOPPED_METADATA, metadata={"reason": reason}).write(builder)
            DataEnd(data_section_crc=0).write(builder)
            Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(builder)
            return bytes(builder.end()) + MCAP0_MAGIC

        ends = (tail(True), tail(False))
        for offset in reversed(self._boundaries):
            for end in ends:
                try:
                    self._raw.seek(offset)
                    self._raw.truncate(offset)
                    self._write_all(end)
                    os.fsync(self._raw.fileno())
                except OSError:
                    continue
                self._pos = offset + len(end)
                return offset
        raise OSError("no room left even for the recording's footer")


class RecorderSink(Sink):
    """Writes the run's recording to ``path`` (``.mcap``) on its own thread."""

    def __init__(
        self,
        path: str,
        *,
        metadata: dict[str, str] | None = None,
        flush_interval_s: float = 1.0,
        queue_items: int = 4096,
    ) -> None:
        self.path = path
        self.name = f"recording {path}"
        self.metadata = dict(metadata or {})
        self.flush_interval_s = flush_interval_s
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=queue_items)
        self._pending_raw: list[RawChunk] = []
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._file: PendingFile | None = None
        self._tracked: SalvageableFile | None = None
        self._recorder: Any = None
        self._session: Any = None  # the run's session record (notes may change during it)
        self._session_written: dict[str, str] = {}
        self._error: BaseException | None = None
        self._error_raised = False
        self._dropped_raw = 0
        self._closed = False
        self.kept_bytes: int | None = None  # after a salvage: the bytes the file kept

    def outputs(self) -> Sequence[str]:
        return (self.path,)

    # -- the run's side --------------------------------------------------------------------

    def open(self, ctx: RunContext) -> None:
        from shimmerlive.sinks.mcap_recorder import McapRecorder

        self._file = PendingFile(self.path)
        self._tracked = SalvageableFile(self._file.file, self.path)
        self._session = ctx.session  # the run's record, which notes may change during it
        self._session_written = _session_metadata(ctx.session)
        meta = {**self.metadata, **self._session_written}
        try:
            self._recorder = McapRecorder(
                self._tracked,  # type: ignore[arg-type]
                metadata=meta,
                flush_interval_s=self.flush_interval_s,
            )
        except RecordingError:
            self._file.discard()
            raise
        for info in ctx.devices:
            self._recorder.add_device(info)
        self._thread = threading.Thread(target=self._work, name="shimmerlive-recorder", daemon=True)
        self._thread.start()

    def log_raw(self, chunk: RawChunk) -> None:
        """Raw bytes of a unit: called on its acquisition thread; never blocks (bytes that
        do not fit the queue are counted and reported as dropped)."""
        if self._error is not None or self._closed:
            return
        try:
            self._queue.put_nowait(("raw", chunk))
        except queue.Full:
            self._dropped_raw += 1

    def log_samples(self, block: SampleBlock) -> None:
        self._put(("samples", block))

    def log_output(self, device: str, out: Any) -> None:
        for event in out.events:
            self._put(("event", event))
        for stride in out.strides:
            self._put(("event", stride))

    def log_item(self, item: RunItem) -> None:
        if isinstance(item, Label):
            self._put(("label", item))
        elif isinstance(item, LinkGap | CalibrationChange | WalkSummary | MetronomeBeat):
            self._put(("event", item))

    def add_device(self, info: DeviceInfo) -> None:
        """A unit's configuration changed (restored after a reconnection, say)."""
        self._put(("device", info))

    def finish(self, end: RunEnd) -> None:
        self._stop_thread()
        self._session_at_end()
        self._finalise()
        self._raise_once()

    def _session_at_end(self) -> None:
        """The session record again when it changed during the run (notes typed while the
        unit streamed were in the panel, and in neither the report nor the recording)."""
        now = _session_metadata(self._session)
        if self._recorder is None or self._error is not None or now == self._session_written:
            return
        # the record's fields also stand as ``session.<field>`` in the metadata a panel or
        # `live` gave (the session record's own form, which the readers take first)
        prefixed = {f"session.{k}": v for k, v in now.items() if f"session.{k}" in self.metadata}
        try:
            self._recorder.add_session_metadata({**self.metadata, **now, **prefixed})
        except RecordingError as exc:
            self._error = self._error or exc

    def close(self) -> None:
        if self._closed:
            return
        self._stop_thread()
        try:
            self._finalise()
        except Exception as exc:
            logger.error("%s", exc)

    # -- the recorder's thread -------------------------------------------------------------

    def _put(self, item: tuple[str, Any]) -> None:
        self._raise_once()
        if self._error is not None:
            return
        while True:
            try:
                self._queue.put(item, timeout=0.5)
                return
            except queue.Full:
                if self._thread is None or not self._thread.is_alive():
                    return

    def _raise_once(self) -> None:
        if self._error is not None and not self._error_raised:
            self._error_raised = True
            raise OutputError(str(self._error)) from None

    def _work(self) -> None:
        rec = self._recorder
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            if self._error is not None:
                continue  # drain: the recording has stopped
            kind, value = item
            try:
                if kind == "raw":
                    rec.write_raw(value)
                elif kind == "samples":
                    rec.write_samples(value)
                elif kind == "label":
                    rec.write_label(value)
                elif kind == "device":
                    rec.add_device(value)
                elif isinstance(
                    value,
                    GaitEvent | Stride | LinkGap | CalibrationChange | WalkSummary | MetronomeBeat,
                ):
                    rec.write_event(value)
            except RecordingError as exc:
                self._error = exc
                logger.info("%s", exc)  # raised to the run, which reports it once
            except Exception as exc:  # a bug: keep the file readable, say what happened
                logger.error("recorder failed: %s", exc, exc_info=exc)
                self._error = RecordingError(f"recording {self.path} stopped: {exc}")

    def _stop_thread(self) -> None:
        if self._thread is not None and self._thread.is_alive():
            self._queue.put(_STOP)
            self._thread.join(30.0)
            if self._thread.is_alive():
                logger.error("the recorder did not finish writing within 30 s")

    def _finalise(self) -> None:
        """Close the recording and give it its final name (salvaged after a write error)."""
        with self._lock:
            if self._closed or self._file is None:
                self._closed = True
                return
            self._closed = True
        rec, pending, tracked = self._recorder, self._file, self._tracked
        assert pending is not None and tracked is not None
        try:
            rec.close()
        except RecordingError as exc:
            self._error = self._error or exc
        if self._error is not None or tracked.failed:
            error = self._error
            reason = getattr(error, "cause", str(error)) if error is not None else "write error"
            try:
                self.kept_bytes = tracked.salvage(reason)
            except OSError as exc:
                logger.error("%s: could not be closed cleanly (%s); kept as %s", self.path, exc,
                             pending.temp)  # fmt: skip
                return
        if self._dropped_raw:
            logger.warning(
                "%s: %d raw chunks could not be queued and are missing", self.path,
                self._dropped_raw,
            )  # fmt: skip
        pending.commit()


SESSION_KEYS = ("subject", "name", "operator", "notes", "protocol", "placement", "started")
"""The report's ``session`` object's keys (:meth:`SessionRecord.to_dict`), stored in the
recording's ``session`` metadata record by :func:`_session_metadata`."""


def session_from_metadata(metadata: Mapping[str, str]) -> dict[str, Any]:
    """The report's ``session`` object back from a recording's ``session`` metadata (the
    inverse of :func:`_session_metadata`): ``{}`` when the recording holds none. The file is
    untrusted: a ``placement`` that is not a JSON object of texts is left out."""
    import json

    out: dict[str, Any] = {}
    for key in SESSION_KEYS:
        value = metadata.get(key)
        if not isinstance(value, str):
            continue
        if key == "placement":
            try:
                parsed = json.loads(value)
            except ValueError:
                continue
            if isinstance(parsed, dict) and all(
                isinstance(k, str) and isinstance(v, str) for k, v in parsed.items()
            ):
                out[key] = parsed
            continue
        out[key] = value
    return out if set(out) - {"placement"} else {}


def _session_metadata(session: Any) -> dict[str, str]:
    """The session record as MCAP metadata strings (nested values as JSON)."""
    import json

    out: dict[str, str] = {}
    for key, value in dict(session or {}).items():
        if value is None:
            continue
        out[str(key)] = value if isinstance(value, str) else json.dumps(value)
    return out
