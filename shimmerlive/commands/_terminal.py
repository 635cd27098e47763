"""What headless ``live`` prints while it runs: the units as they connect, how to stop, a status
line every few seconds and each walk's row as it ends."""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import TextIO

from shimmerlive.cockpit.verdict import lost_text
from shimmerlive.device.unit import imu_sensors, streamed_sensors
from shimmerlive.pipeline.run import Run, Status
from shimmerlive.records import SENSOR_WORDS, WalkSummary, counted


def format_status(status: Status, channels: dict[str, set[str]] | None = None) -> str:
    """One line: per unit samples, lost samples (in how many link gaps and packet losses),
    battery, strides, clipping; the label.
    ``channels`` (the units' streamed sensors) marks low-noise clipping the analysis does not
    see (the wide-range accelerometer stands in)."""
    parts = []
    for dev, n in sorted(status.samples.items()):
        lost = status.lost_samples.get(dev, status.gap_samples.get(dev, 0))
        text = f"{dev}: {n} samples, {lost} lost"
        gaps, packets = status.gaps.get(dev, 0), status.lost_packets.get(dev, 0)
        if gaps or packets:
            text += f" ({lost_text(0, gaps, packets)})"
        if dev in status.units_lost:
            text += ", the unit lost for good"
        elif dev in status.reconnecting:
            text += ", reconnecting"
        text += f", {status.strides.get(dev, 0)} strides"
        battery = status.battery_mv.get(dev)
        if battery is not None:
            text += f", battery {battery / 1000:.2f} V"
        clipped = {ch: k for ch, k in status.clipped.get(dev, {}).items() if k}
        if clipped:
            wide = "accel_wr" in (channels or {}).get(dev, set())
            text += ", clipped " + ", ".join(
                f"{SENSOR_WORDS.get(ch, ch)} {k}"
                + (" (wide-range used)" if ch == "accel_ln" and wide else "")
                for ch, k in clipped.items()
            )
        parts.append(text)
    t = max(status.last_t_s.values(), default=0.0)
    label = status.label.text if status.label is not None else "none"
    return f"[{t:7.1f} s] " + "; ".join(parts or ["waiting for samples"]) + f" | label: {label}"


def format_walk_row(s: WalkSummary) -> str:
    """A walk's row as it ends."""
    target = f" (target {s.target_ppm:g})" if s.target_ppm is not None else ""
    reasons = f": {'; '.join(s.reasons)}" if s.reasons else ""
    sd = s.stride_length_sd_m
    spread = f"{sd:.2f}" if math.isfinite(sd) else "—"  # one stride has no spread ("nan")
    return (
        f"walk {s.label!r} on {s.device}: {s.strides} strides, {s.step_frequency_ppm:.1f} ppm"
        f"{target}, stride {s.stride_length_mean_m:.2f} ± {spread} m, "
        f"{s.velocity_mps:.2f} m/s, {s.distance_m:.1f} m — {s.verdict}{reasons}"
    )


CLIP_ADVICE = {
    "accel_ln": "the low-noise accelerometer's ±2 g range; stream the wide-range accelerometer "
    "beside it (the gait setup, i.e. without --keep-config)",
    "accel_wr": "the wide-range accelerometer's range; set it to ±16 g (the gait setup, i.e. "
    "without --keep-config)",
    "gyro": "the gyroscope's range; set it to ±2000 deg/s (the gait setup, i.e. without "
    "--keep-config)",
    "mag": "the magnetometer's range (a magnet near the unit?)",
}


#: what to do when a file's channel clipped (the unit's setup is past; the next recording's)
FILE_CLIP_ADVICE = {
    "accel_ln": "the accelerometer sat at the end of its range, so velocity and stride length "
    "may come out short; record the next walks with a wider range (on a Shimmer3, the "
    "wide-range accelerometer Accel_WR at ±16 g beside the ±2 g low-noise one)",
    "accel_wr": "the wide-range accelerometer sat at the end of its range, so velocity and "
    "stride length may come out short; record with its widest range (±16 g on a Shimmer3)",
    "gyro": "the gyroscope sat at the end of its range, so orientation and stride length may be "
    "off; record with its widest range (±2000 deg/s on a Shimmer3)",
    "mag": "the magnetometer sat at the end of its range (a magnet near the unit?)",
}


def clip_warnings(
    status: Status,
    channels: dict[str, set[str]],
    warned: set[str],
    *,
    advice: Mapping[str, Mapping[str, str]] | None = None,
    final: bool = False,
) -> list[str]:
    """One warning per device and channel the first time it clips, naming what to do
    (``advice`` per device, else :data:`CLIP_ADVICE`; ``final``: the counts are the run's).

    The low-noise accelerometer clipping is expected at the ankle and harmless when the
    wide-range one streams beside it (the engine switches to it there): no warning then."""
    out = []
    for dev, counts in status.clipped.items():
        for ch, n in counts.items():
            key = f"{dev}:{ch}"
            if not n or key in warned:
                continue
            if ch == "accel_ln" and "accel_wr" in channels.get(dev, set()):
                continue
            warned.add(key)
            what = (advice or {}).get(dev, CLIP_ADVICE).get(ch, CLIP_ADVICE.get(ch, ""))
            when = "" if final else " so far"
            out.append(f"warning: {dev}: {ch} clipped on {counted(n, 'sample')}{when}: {what}")
    return out


def final_clip_warnings(run: Run) -> list[str]:
    """The clip warnings of a finished run (``process``): the one per device and channel that
    clipped, a file's with what to do at the next recording."""
    channels = {info.device: set(imu_sensors(info)) for info in run.devices}
    advice = {info.device: FILE_CLIP_ADVICE for info in run.devices if not info.inquiry}
    return clip_warnings(run.status(), channels, set(), advice=advice, final=True)


class TerminalStatus:
    """Prints to ``stream`` (stderr): call :meth:`started` once and :meth:`tick` often."""

    def __init__(self, stream: TextIO, *, every_s: float = 5.0) -> None:
        self.stream = stream
        self.every_s = every_s
        self._next = 0.0
        self._walks = 0
        self._failed = 0  # outputs that failed, said so far
        self._warned: set[str] = set()
        self._channels: dict[str, set[str]] = {}
        self._last_status = ""

    def started(self, run: Run) -> None:
        for info in run.devices:
            where = f", {info.placement}" if info.placement else ""
            self._line(
                f"connected {info.device}: {info.name or 'Shimmer3'} on "
                f"{_port_of(run, info.device)} ({info.sample_rate_hz:g} Hz{where})"
            )
        self._channels = {info.device: set(streamed_sensors(info)) for info in run.devices}
        # two units on one side get no both-feet figures: said now, not by their absence at
        # the end ("Left" and "left" are both the left foot)
        from shimmerlive.pipeline.bilateral import units_by_side

        for side, units in units_by_side(run.devices).items():
            if len(units) > 1:
                self._line(
                    f"warning: {', '.join(units)} are all on the {side}: the both-feet figures "
                    "(asymmetry, step and support times) need one left and one right unit"
                )
        self._line("streaming; press Ctrl-C to stop (everything is written when it stops)")
        self._next = time.monotonic() + self.every_s

    def tick(self, status: Status) -> None:
        for warning in clip_warnings(status, self._channels, self._warned):
            self._line(warning)
        # an output that failed (a full disk) is said when it happens, not only at the end:
        # the status lines went on as if the session were being recorded
        for failed in status.sink_errors[self._failed :]:
            self._line(f"warning: {failed}; the run goes on without it")
        self._failed = len(status.sink_errors)
        for summary in status.walks[self._walks :]:
            self._line(format_walk_row(summary))
        self._walks = len(status.walks)
        now = time.monotonic()
        if now >= self._next:
            self._next = now + self.every_s
            line = format_status(status, self._channels)
            if line != self._last_status:  # the same line again says nothing (no data came)
                self._last_status = line
                self._line(line)

    def note(self, text: str) -> None:
        """A line of its own (e.g. whether the metronome is heard)."""
        self._line(text)

    def _line(self, text: str) -> None:
        self.stream.write(f"shimmerlive: {text}\n")
        self.stream.flush()


def _port_of(run: Run, device: str) -> str:
    for src in run.sources:
        if getattr(src, "label", None) == device:
            return str(src.path)
    return "?"
