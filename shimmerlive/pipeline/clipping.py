"""Counting clipped samples per channel: a sample clips when any axis of a chip sits at the end
of its range — its full scale (the low-noise accelerometer's ±2 g on every stride at the ankle,
say) or its ADC's last count.

The calibrated values are mapped back through the unit's own calibration to raw counts, where
each chip's axis is ``(raw − offset) / sensitivity``; an axis within 1 % of the full scale, or
at the ADC's limit, clips. A device without a configuration record (an imported file) is
counted at the clip levels its source found (:mod:`shimmerlive.algorithms.saturation`: the
sensor's known range, else flat tops in the data), kept in its ``extra["clip_levels"]``: a
sample clips when any axis is within 1 % of its level; a file whose source found none (or an
older recording of one) counts nothing.
"""

from __future__ import annotations

import logging

import numpy as np

from shimmerlive.algorithms.saturation import EXTRA_KEY, decode_axes, decode_levels
from shimmerlive.device.calibration import (
    GYRO_RANGES_DPS,
    LN_RANGE_G,
    WR_RANGES_G_AH,
    WR_RANGES_G_DLHC,
    Calibration,
)
from shimmerlive.device.unit import UnitConfig, adc_limits
from shimmerlive.records import DeviceInfo, SampleBlock

logger = logging.getLogger(__name__)

CLIP_CHANNELS = ("accel_ln", "accel_wr", "gyro", "mag")
G_MPS2 = 9.80665
#: an axis within this fraction of its full scale counts as clipped
FULL_SCALE_MARGIN = 0.99


def full_scale(config: UnitConfig, sensor: str) -> float | None:
    """The chip's full-scale range of ``sensor`` in calibrated units (m/s², deg/s)."""
    ranges = config.ranges
    if sensor == "accel_ln":
        return LN_RANGE_G * G_MPS2
    if sensor == "accel_wr":
        table = WR_RANGES_G_DLHC if config.chipset == "lsm303dlhc" else WR_RANGES_G_AH
        return table[int(ranges.get("accel_wr", 0))] * G_MPS2
    if sensor == "gyro":
        return float(GYRO_RANGES_DPS[int(ranges.get("gyro", 0))])
    return None  # the magnetometer: its ADC's limits only


class ClipCounter:
    """Clipped samples of one device, per channel, since the start (processing thread)."""

    def __init__(self, info: DeviceInfo) -> None:
        self.device = info.device
        self.counts: dict[str, int] = {}
        #: the last block's clipped samples per channel that had any (True where one clipped)
        self.last_clipped: dict[str, np.ndarray] = {}
        self._limits: dict[str, tuple[Calibration, float, float, np.ndarray]] = {}
        #: per channel, a |value| under which no sample can clip (a block inside is not counted)
        self._safe: dict[str, float] = {}
        self._levels: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        #: an imported channel's axes whose rails its calibration mixed (levels of v @ axes.T)
        self._axes: dict[str, np.ndarray] = {}
        if not info.channels:
            return
        if not info.inquiry:  # an imported file: the levels its source found
            self._imported(info)
            return
        try:
            config = UnitConfig.from_device_info(info)
        except Exception as exc:  # an odd configuration: count nothing rather than guess
            logger.debug("%s: no clipping count (%s)", info.device, exc)
            return
        for sensor in CLIP_CHANNELS:
            calibration = config.calibration.get(sensor)
            if calibration is None:
                continue
            lo, hi = adc_limits(config, sensor)
            fs = full_scale(config, sensor)
            span = (
                np.full(3, np.inf)
                if fs is None
                else FULL_SCALE_MARGIN * fs * np.abs(np.asarray(calibration.sensitivity))
            )
            lo_at, hi_at = lo + 0.5, hi - 0.5
            self._limits[sensor] = (calibration, lo_at, hi_at, span)
            self.counts[sensor] = 0
            # |raw − offset| on an axis is at most the row's |inverse| sum times the largest
            # |value|: under this, no axis can be at an end (the test most blocks stop at)
            offset = np.asarray(calibration.offset, dtype=np.float64)
            room = np.minimum(np.minimum(hi_at - offset, offset - lo_at), span)
            gain = np.abs(calibration.uncalibrate(np.eye(3)) - offset).sum(axis=0)
            self._safe[sensor] = _safe_level(room, gain)

    def _imported(self, info: DeviceInfo) -> None:
        margin = 1.0 - FULL_SCALE_MARGIN
        text = info.extra.get(EXTRA_KEY, "")
        axes = decode_axes(text)
        for sensor, (lo, hi) in decode_levels(text).items():
            if sensor not in CLIP_CHANNELS or sensor not in info.channels:
                continue
            with np.errstate(invalid="ignore"):
                lo_at = np.where(np.isfinite(lo), lo + margin * np.abs(lo), -np.inf)
                hi_at = np.where(np.isfinite(hi), hi - margin * np.abs(hi), np.inf)
            self._levels[sensor] = (lo_at, hi_at)
            self.counts[sensor] = 0
            gain = np.ones_like(lo_at)
            w = axes.get(sensor)
            if w is not None and w.shape == (len(lo_at), len(lo_at)):
                self._axes[sensor] = w
                gain = np.abs(w).sum(axis=1)  # |v @ w_a| is at most gain_a · max |v|
            self._safe[sensor] = _safe_level(np.minimum(-lo_at, hi_at), gain)

    def update(self, block: SampleBlock) -> dict[str, int]:
        """Count the block's clipped samples; returns this block's counts (channels with any)."""
        new: dict[str, int] = {}
        self.last_clipped = {}
        for sensor, (lo_at, hi_at) in self._levels.items():
            values = block.channels.get(sensor)
            if values is None or not len(block):
                continue
            v = np.asarray(values, dtype=np.float64).reshape(len(block), -1)
            if v.shape[1] != len(lo_at) or self._inside(sensor, v):
                continue
            w = self._axes.get(sensor)
            if w is not None:
                v = v @ w.T
            self._count(sensor, np.asarray(((v <= lo_at) | (v >= hi_at)).any(axis=1)), new)
        for sensor, (calibration, lo, hi, span) in self._limits.items():
            values = block.channels.get(sensor)
            if values is None or not len(block):
                continue
            v = np.asarray(values, dtype=np.float64).reshape(-1, 3)
            if self._inside(sensor, v):
                continue
            raw = calibration.uncalibrate(v)
            at_end = (raw <= lo) | (raw >= hi) | (np.abs(raw - calibration.offset) >= span)
            self._count(sensor, np.asarray(at_end.any(axis=1)), new)
        return new

    def _inside(self, sensor: str, v: np.ndarray) -> bool:
        """Whether every value of ``v`` is within the channel's safe level (none clips)."""
        return bool(np.abs(v).max() < self._safe.get(sensor, 0.0))

    def _count(self, sensor: str, clipped: np.ndarray, new: dict[str, int]) -> None:
        """Add a block's clipped samples of ``sensor`` (``clipped``: True where one clipped)."""
        n = int(np.count_nonzero(clipped))
        if n:
            self.counts[sensor] += n
            new[sensor] = n
            self.last_clipped[sensor] = clipped


def _safe_level(room: np.ndarray, gain: np.ndarray) -> float:
    """The largest |value| on every axis that keeps each axis ``room`` from its end, where an
    axis moves by at most ``gain`` per unit of |value| (0 when there is no such level)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        level = float(np.min(np.where(gain > 0, room / gain, np.inf)))
    if np.isnan(level) or level <= 0:
        return 0.0
    return level * (1.0 - 1e-9)  # below the bound, with room for rounding (inf: none clips)
