"""Counting clipped samples per channel: a sample clips when any axis' raw count sits at the end
of its ADC's range (the low-noise accelerometer at ±2 g on every stride, say).

The calibrated values are mapped back through the unit's own calibration to raw counts, so the
count is exact whatever the offsets and alignment; a device without a configuration record
(an imported file) is checked against the largest magnitude its channel reaches instead, which
never counts (there is no range to know).
"""

from __future__ import annotations

import logging

import numpy as np

from shimmerlive.device.calibration import Calibration
from shimmerlive.device.unit import UnitConfig, adc_limits
from shimmerlive.records import DeviceInfo, SampleBlock

logger = logging.getLogger(__name__)

CLIP_CHANNELS = ("accel_ln", "accel_wr", "gyro", "mag")


class ClipCounter:
    """Clipped samples of one device, per channel, since the start (processing thread)."""

    def __init__(self, info: DeviceInfo) -> None:
        self.device = info.device
        self.counts: dict[str, int] = {}
        self._limits: dict[str, tuple[Calibration, float, float]] = {}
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
            self._limits[sensor] = (calibration, lo + 0.5, hi - 0.5)
            self.counts[sensor] = 0

    def update(self, block: SampleBlock) -> dict[str, int]:
        """Count the block's clipped samples; returns this block's counts (channels with any)."""
        new: dict[str, int] = {}
        for sensor, (calibration, lo, hi) in self._limits.items():
            values = block.channels.get(sensor)
            if values is None or not len(block):
                continue
            raw = calibration.uncalibrate(np.asarray(values, dtype=np.float64).reshape(-1, 3))
            n = int(np.count_nonzero(((raw <= lo) | (raw >= hi)).any(axis=1)))
            if n:
                self.counts[sensor] += n
                new[sensor] = n
        return new
