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
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from shimmerlive.algorithms import DeviceResult
from shimmerlive.pipeline.processor import Processor
from shimmerlive.pipeline.threads import Pipeline, Sink, Status
from shimmerlive.records import CalibrationChange, DeviceInfo, Label, RawChunk, SampleBlock
from shimmerlive.sources.live import DeviceSource

logger = logging.getLogger(__name__)


@dataclass
class LiveOutputs:
    """Where a live session writes: recording, Rerun file, live viewer."""

    record_path: str | None = None
    rrd_path: str | None = None
    viewer: Any = False  # True: start a viewer; a sinks.viewer.Viewer: reuse that one


STANDARD_GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True)
class StillCheck:
    """The standing-baseline check of one device over a still period.

    ``gyro_bias_dps`` is the mean angular rate (the gyro offset when the unit is still),
    ``gyro_noise_dps`` the largest per-axis standard deviation, ``accel_norm_mps2`` the mean
    |a| (≈ 9.81 when still) and ``accel_noise_mps2`` its standard deviation. ``still`` says
    whether the thresholds held; ``reason`` says which one failed.
    """

    device: str
    start_s: float
    end_s: float
    samples: int
    gyro_bias_dps: tuple[float, float, float]
    gyro_noise_dps: float
    accel_norm_mps2: float
    accel_noise_mps2: float
    still: bool
    reason: str = ""

    def describe(self) -> str:
        bx, by, bz = self.gyro_bias_dps
        return (
            f"gyro offset from a still period {self.start_s:.2f}-{self.end_s:.2f} s "
            f"({self.samples} samples): bias x {bx:+.3f} y {by:+.3f} z {bz:+.3f} deg/s, "
            f"noise {self.gyro_noise_dps:.3f} deg/s, |a| {self.accel_norm_mps2:.3f} m/s²"
        )


def check_still(
    block: SampleBlock,
    *,
    min_duration_s: float = 1.0,
    max_gyro_noise_dps: float = 1.5,
    max_accel_noise_mps2: float = 0.15,
    max_gravity_error_mps2: float = 0.5,
) -> StillCheck:
    """Gyro offset and |g| of ``block``, and whether the unit was still throughout (pure).

    Still means: at least ``min_duration_s`` of samples, every gyro axis' standard deviation
    below ``max_gyro_noise_dps``, |a| steady (standard deviation below
    ``max_accel_noise_mps2``) and within ``max_gravity_error_mps2`` of standard gravity.
    """
    accel_name = "accel_ln" if "accel_ln" in block.channels else "accel_wr"
    n = len(block)
    if n == 0 or "gyro" not in block.channels or accel_name not in block.channels:
        return StillCheck(
            block.device, 0.0, 0.0, n, (0.0, 0.0, 0.0), 0.0, 0.0, 0.0, False,
            "no gyro and accelerometer samples yet",
        )  # fmt: skip
    gyro = np.asarray(block.channels["gyro"], dtype=float).reshape(n, -1)[:, :3]
    acc = np.asarray(block.channels[accel_name], dtype=float).reshape(n, -1)[:, :3]
    norm = np.linalg.norm(acc, axis=1)
    start_s, end_s = float(block.t_s[0]), float(block.t_s[-1])
    bias = tuple(float(v) for v in gyro.mean(axis=0))
    g_noise = float(gyro.std(axis=0).max())
    a_mean, a_noise = float(norm.mean()), float(norm.std())
    reasons = []
    if end_s - start_s < min_duration_s:
        reasons.append(f"only {end_s - start_s:.1f} s of samples (need {min_duration_s:g} s)")
    if g_noise > max_gyro_noise_dps:
        reasons.append(f"gyro varies by {g_noise:.1f} deg/s (limit {max_gyro_noise_dps:g})")
    if a_noise > max_accel_noise_mps2:
        reasons.append(f"|a| varies by {a_noise:.2f} m/s² (limit {max_accel_noise_mps2:g})")
    if abs(a_mean - STANDARD_GRAVITY_MPS2) > max_gravity_error_mps2:
        reasons.append(f"|a| is {a_mean:.2f} m/s², not ≈ 9.81: check the calibration")
    return StillCheck(
        device=block.device,
        start_s=start_s,
        end_s=end_s,
        samples=n,
        gyro_bias_dps=(bias[0], bias[1], bias[2]),
        gyro_noise_dps=g_noise,
        accel_norm_mps2=a_mean,
        accel_noise_mps2=a_noise,
        still=not reasons,
        reason="; ".join(reasons),
    )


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
        keep_recent_s: float = 5.0,
    ) -> None:
        self.ports = list(ports)
        self.keep_recent_s = keep_recent_s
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
            if self._recorder is not None and not self.devices:
                # no unit answered: the file holds nothing but its header
                with contextlib.suppress(OSError):
                    os.remove(self.outputs.record_path or "")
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
            reuse = self.outputs.viewer if self.outputs.viewer is not True else None
            rerun_sink, self.viewer = RerunSink.to_viewer(
                devices=self.devices,
                save_path=self.outputs.rrd_path,
                application="live",
                viewer=reuse,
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
        self._pipeline = Pipeline(
            list(self._sources), self.processor, self._sinks, keep_recent_s=self.keep_recent_s
        )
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
        """A snapshot (any thread): the pipeline's counters plus each unit's lost samples,
        reconnections and battery voltage."""
        assert self._pipeline is not None, "start() first"
        status = self._pipeline.status()
        for src in self._sources:
            session = src.session
            status.lost_samples[src.label] = int(session.lost_samples)
            status.reconnects[src.label] = int(session.reconnects)
            status.battery_mv[src.label] = session.battery_mv
        return status

    @property
    def current_label(self) -> Label | None:
        """The label set last with :meth:`add_label` (in force until the next one)."""
        return self._open_label

    def still_check(self, window_s: float = 2.0, **limits: float) -> dict[str, StillCheck]:
        """The standing-baseline check of every unit over its last ``window_s`` of samples
        (any thread); ``limits`` are passed to :func:`check_still`."""
        assert self._pipeline is not None, "start() first"
        out = {}
        for info in self.devices:
            block = self._pipeline.worker.recent(info.device, window_s)
            if block is None:
                block = SampleBlock(info.device, np.zeros(0), np.zeros(0, dtype=np.int64), {})
            out[info.device] = check_still(block, **limits)
        return out

    def record_calibration(self, check: StillCheck) -> CalibrationChange:
        """Record a measured gyro offset as a :class:`CalibrationChange` at its end time, in
        order with the samples (any thread). The unit's own calibration is not changed."""
        assert self._pipeline is not None, "start() first"
        change = CalibrationChange(
            device=check.device,
            t_s=check.end_s,
            description=check.describe() + " (measured; not written to the unit)",
            host_time_ns=time.time_ns(),
        )
        self._pipeline.inject(change)
        return change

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
