"""A live session: units (real or emulated) → acquisition threads → processing thread → sinks.

The order of things is what keeps data safe: the recorder opens first and receives every raw
byte from the first command on; a unit that cannot be reached fails ``start`` before any thread
runs; on stop — also on Ctrl-C or when a unit is lost for good — the units are told to stop
first and the sinks close last, so every file is complete and readable.

``LiveSession`` is driven by one controlling thread (the CLI's main thread or the panel's);
``add_label`` and ``status`` may be called from any thread.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from shimmerlive.algorithms import DeviceResult
from shimmerlive.pipeline.processor import Processor
from shimmerlive.pipeline.threads import Pipeline, Sink, Status
from shimmerlive.records import DeviceInfo, Label, RawChunk
from shimmerlive.sources.live import DeviceSource

logger = logging.getLogger(__name__)


@dataclass
class LiveOutputs:
    """Where a live session writes: recording, Rerun file, live viewer."""

    record_path: str | None = None
    rrd_path: str | None = None
    viewer: bool = False


class _RawBuffer:
    """Raw chunks of one unit before the recorder knows the unit (the handshake)."""

    def __init__(self, recorder: Any) -> None:
        self.recorder = recorder
        self.pending: list[RawChunk] = []
        self.ready = False

    def __call__(self, chunk: RawChunk) -> None:
        if self.ready:
            self.recorder.write_raw(chunk)
        else:
            self.pending.append(chunk)

    def release(self) -> None:
        for chunk in self.pending:
            self.recorder.write_raw(chunk)
        self.pending.clear()
        self.ready = True


class LiveSession:
    """Acquire from every ``(label, port)`` until ``duration_s`` of sensor time, the end of the
    stream, or :meth:`stop`."""

    def __init__(
        self,
        ports: Sequence[tuple[str, str]],
        *,
        outputs: LiveOutputs,
        preset: str = "default",
        settings: Mapping[str, Any] | None = None,
        rate_hz: float | None = None,
        duration_s: float | None = None,
        labels: Sequence[Label] = (),
        placement: Mapping[str, tuple[str, str]] | None = None,
        truth: Mapping[str, Any] | None = None,
        metadata: Mapping[str, str] | None = None,
    ) -> None:
        self.ports = list(ports)
        self.outputs = outputs
        self.preset = preset
        self.settings = settings
        self.rate_hz = rate_hz
        self.duration_s = duration_s
        self.initial_labels = list(labels)
        self.placement = dict(placement or {})
        self.truth = truth
        self.metadata = dict(metadata or {})
        self.devices: list[DeviceInfo] = []
        self.processor: Processor | None = None
        self.viewer: Any = None
        self._recorder: Any = None
        self._sources: list[DeviceSource] = []
        self._sinks: list[Sink] = []
        self._pipeline: Pipeline | None = None
        self._open_label: Label | None = None

    # -- lifecycle --------------------------------------------------------------------------

    def start(self) -> None:
        """Connect every unit, open the sinks and start the threads; on any failure everything
        opened so far is closed again and the error raised (DeviceError for a unit)."""
        try:
            self._open()
        except BaseException:
            self._close_all()
            raise

    def _open(self) -> None:
        from shimmerlive.sinks.rerun_sink import RerunSink

        if self.outputs.record_path:
            from shimmerlive.sinks.mcap_recorder import McapRecorder
            from shimmerlive.sinks.recorder_sink import RecorderSink

            self._recorder = McapRecorder(self.outputs.record_path, metadata=self.metadata)
        for label, port in self.ports:
            where = self.placement.get(label, ("", ""))
            buffer = _RawBuffer(self._recorder) if self._recorder is not None else None
            src = DeviceSource(
                port,
                label=label,
                rate_hz=self.rate_hz,
                placement=where[0],
                side=where[1],
                duration_s=self.duration_s,
                raw_sink=buffer,
            )
            self._sources.append(src)
            info = src.connect()
            self.devices.append(info)
            if self._recorder is not None and buffer is not None:
                self._recorder.add_device(info)
                buffer.release()
        if self._recorder is not None:
            self._sinks.append(RecorderSink(self._recorder))
        rerun_sink: RerunSink | None = None
        if self.outputs.viewer:
            rerun_sink, self.viewer = RerunSink.to_viewer(
                devices=self.devices, save_path=self.outputs.rrd_path, application="live"
            )
        elif self.outputs.rrd_path:
            rerun_sink = RerunSink.to_file(
                self.outputs.rrd_path, devices=self.devices, application="live"
            )
        if rerun_sink is not None:
            self._sinks.append(rerun_sink)
            if self.truth is not None:
                rerun_sink.log_truth_path([w["path_xy_m"] for w in self.truth.get("walks", [])])
        self.processor = Processor(preset=self.preset, devices=self.devices, settings=self.settings)
        for lab in self.initial_labels:
            self.processor.feed(lab)
            for s in self._sinks:
                s.log_item(lab)
        self._pipeline = Pipeline(list(self._sources), self.processor, self._sinks)
        self._pipeline.start()

    def _close_all(self) -> None:
        for src in self._sources:
            src.request_stop()
            with contextlib.suppress(Exception):
                src.session.close()
        for s in self._sinks:
            with contextlib.suppress(Exception):
                s.close()
        if self._recorder is not None:
            with contextlib.suppress(Exception):
                self._recorder.close()

    @property
    def running(self) -> bool:
        return self._pipeline is not None and self._pipeline.running

    def poll(self, timeout_s: float = 0.2) -> bool:
        """Wait up to ``timeout_s``; True while streaming. Raises a unit's fatal error."""
        assert self._pipeline is not None, "start() first"
        return self._pipeline.poll(timeout_s)

    def status(self) -> Status:
        assert self._pipeline is not None, "start() first"
        return self._pipeline.status()

    def add_label(self, text: str) -> Label:
        """Start a session label now (closing the one in force); any thread."""
        assert self._pipeline is not None, "start() first"
        now = max(self.status().last_t_s.values(), default=0.0)
        if self._open_label is not None:
            self._pipeline.inject(Label(self._open_label.text, self._open_label.start_s, now))
        label = Label(text, now)
        self._open_label = label
        self._pipeline.inject(label)
        return label

    def stop(self) -> list[DeviceResult]:
        """Stop the units, finish the analysis, close every sink; the per-device results."""
        assert self._pipeline is not None, "start() first"
        return self._pipeline.stop()

    def join(self) -> list[DeviceResult]:
        """Wait for the units to end (``duration_s``), then as :meth:`stop`."""
        assert self._pipeline is not None, "start() first"
        return self._pipeline.join()

    def abort(self) -> None:
        """Ctrl-C or a fatal error: stop everything now, files closed."""
        if self._pipeline is not None:
            self._pipeline.abort()
        else:
            self._close_all()

    @property
    def labels(self) -> list[Label]:
        return list(self.processor.labels) if self.processor is not None else []
