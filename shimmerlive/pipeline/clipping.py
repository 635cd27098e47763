"""Counting clipped samples per channel: a sample clips when any axis of a chip sits at the end
of its range — its full scale (the low-noise accelerometer's ±2 g on every stride at the ankle,
say) or its ADC's last count.

The calibrated values are mapped back through the unit's own calibration to raw counts, where
each chip's axis is ``(raw − offset) / sensitivity``; an axis within 1 % of the full scale, or
at the ADC's limit, clips. A device without a configuration record (an imported file) has no
range to know and counts nothing.
"""

from __future__ import annotations

import logging

import numpy as np

from shimmerlive.device.calibration import (
    GYRO_RANGES_DPS,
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
        return 2.0 * G_MPS2  # the Kionix KXTC9-2050's fixed ±2 g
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
        self._limits: dict[str, tuple[Calibration, float, float, np.ndarray]] = {}
        if not info.channels:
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
            self._limits[sensor] = (calibration, lo + 0.5, hi - 0.5, span)
            self.counts[sensor] = 0

    def update(self, block: SampleBlock) -> dict[str, int]:
        """Count the block's clipped samples; returns this block's counts (channels with any)."""
        new: dict[str, int] = {}
        for sensor, (calibration, lo, hi, span) in self._limits.items():
            values = block.channels.get(sensor)
            if values is None or not len(block):
                continue
            raw = calibration.uncalibrate(np.asarray(values, dtype=np.float64).reshape(-1, 3))
            at_end = (raw <= lo) | (raw >= hi) | (np.abs(raw - calibration.offset) >= span)
            n = int(np.count_nonzero(at_end.any(axis=1)))
            if n:
                self.counts[sensor] += n
                new[sensor] = n
        return new
