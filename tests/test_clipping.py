"""Clipped samples are counted per channel at each chip's full scale (or its ADC's limit), and
the terminal warns once per channel, naming what to do."""

from __future__ import annotations

import numpy as np

from shimmerlive.commands._terminal import clip_warnings
from shimmerlive.device.unit import default_unit, raw_values
from shimmerlive.pipeline.clipping import ClipCounter
from shimmerlive.pipeline.run import Status
from shimmerlive.records import SampleBlock

G = 9.80665


def _block(unit, channels, n):
    """Physical signals through the unit's encoding (clipped where the ADC clips) and back."""

    info = unit.device_info("right")
    raw = raw_values(unit, channels, n)
    cal = {
        s: unit.calibration[s].calibrate(np.stack([raw[f"{s}_{a}"] for a in "xyz"], axis=1))
        for s in ("accel_ln", "accel_wr", "gyro")
    }
    return info, SampleBlock("right", np.arange(n) / 51.2, np.arange(n), cal)


def test_the_low_noise_accelerometer_clips_at_2_g_and_the_gyro_at_its_range():
    unit = default_unit().with_range("gyro", 3).with_range("accel_wr", 1)  # ±2000 deg/s, ±16 g
    n = 100
    acc = np.zeros((n, 3))
    acc[:, 2] = G
    acc[10:20, 0] = 2.5 * G  # beyond ±2 g: the low-noise chip saturates here
    acc[30:40, 1] = -1.5 * G  # within range
    gyro = np.zeros((n, 3))
    gyro[50:55, 2] = 2500.0  # beyond ±2000 deg/s
    gyro[60:70, 0] = 1500.0
    info, block = _block(unit, {"accel_ln": np.clip(acc, -2 * G, 2 * G), "accel_wr": acc,
                                "gyro": np.clip(gyro, -2000, 2000)}, n)  # fmt: skip
    counter = ClipCounter(info)
    assert counter.update(block) == {"accel_ln": 10, "gyro": 5}
    assert counter.counts == {"accel_ln": 10, "accel_wr": 0, "gyro": 5, "mag": 0}


def test_blocks_inside_the_safe_level_are_skipped_without_changing_any_count():
    # a rotated, cross-axis calibration (as a unit's own may be): the pre-check must hold for
    # any alignment, so the counts of one-sample blocks near every end equal the full test's
    unit = default_unit().with_range("gyro", 3).with_range("accel_wr", 1)
    cal = unit.calibration["gyro"]
    c, s_ = np.cos(0.3), np.sin(0.3)
    tilted = type(cal)(cal.offset + 37.0, cal.sensitivity * 1.07,
                       np.array([[c, -s_, 0.05], [s_, c, 0.0], [-0.05, 0.0, 1.0]]))  # fmt: skip
    unit.calibration["gyro"] = tilted
    info = unit.device_info("right")
    rng = np.random.default_rng(3)
    values = rng.uniform(-1.02, 1.02, (4000, 3)) * rng.choice([0.3, 1.0], (4000, 1))
    fast, full = ClipCounter(info), ClipCounter(info)
    full._safe.clear()  # every block through the full test
    assert 0 < fast._safe["gyro"] < 2000 and fast._safe["accel_ln"] > 0
    scales = {"gyro": 2000.0, "accel_ln": 2 * G, "accel_wr": 16 * G}
    for i in range(len(values)):
        block = SampleBlock("right", np.array([i / 51.2]), np.array([i]),
                            {k: values[i : i + 1] * v for k, v in scales.items()})  # fmt: skip
        assert fast.update(block) == full.update(block)
    assert fast.counts == full.counts and all(fast.counts[k] > 0 for k in scales)


def test_an_imported_file_without_a_configuration_counts_nothing():
    from shimmerlive.records import DeviceInfo

    block = SampleBlock("x", np.arange(3.0), np.arange(3), {"gyro": np.full((3, 3), 1e6)})
    counter = ClipCounter(DeviceInfo("x"))
    assert counter.update(block) == {} and counter.counts == {}


def test_the_terminal_warns_once_per_channel_and_not_for_the_ankle_s_low_noise_clipping():
    warned: set[str] = set()
    streams = {"right": {"accel_ln", "accel_wr", "gyro"}, "left": {"accel_ln", "gyro"}}
    st = Status(clipped={"right": {"accel_ln": 40, "gyro": 0}, "left": {"accel_ln": 3}})
    lines = clip_warnings(st, streams, warned)
    assert len(lines) == 1 and "left: accel_ln clipped on 3" in lines[0]
    assert "wide-range accelerometer" in lines[0]  # what to do
    st = Status(clipped={"right": {"accel_ln": 90, "gyro": 7}, "left": {"accel_ln": 9}})
    lines = clip_warnings(st, streams, warned)
    assert len(lines) == 1 and "right: gyro clipped on 7" in lines[0] and "±2000" in lines[0]
    assert clip_warnings(st, streams, warned) == []
