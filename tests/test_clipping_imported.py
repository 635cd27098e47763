"""Clipping in imported files (Consensys CSV, generic CSV) is counted like a unit's: the known
±2 g of a Shimmer3's low-noise accelerometer, else flat tops in the data; the walk gets
``attention`` and ``process`` warns once, naming the channel and what to do. No false positive
on a real walk, on quantised or periodic data, or on a column constant while standing."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from shimmerlive.algorithms.saturation import (
    ACCEL_LN_FULL_SCALE,
    EXTRA_KEY,
    decode_axes,
    decode_levels,
    encode_levels,
    flat_top_levels,
    known_levels,
    unmixed_levels,
)
from shimmerlive.cli import main
from shimmerlive.pipeline.clipping import ClipCounter
from shimmerlive.records import DeviceInfo, SampleBlock
from shimmerlive.sources.base import InputOptions
from shimmerlive.sources.detect import open_source
from tests.paths import GAITMAP_CSV, SAMPLE_RECORDING
from tests.test_inputs_consensys import _consensys

DEMO = SAMPLE_RECORDING
GAITMAP = GAITMAP_CSV
G = 9.80665
#: the demo recording's low-noise accelerometer clips on this many samples (its own count)
DEMO_LN_CLIPPED = 241


@pytest.fixture(scope="module")
def demo_walk() -> dict[str, np.ndarray]:
    """The demo ankle walk (51.2 Hz): its time, low-noise accelerometer (flat at 2 g during
    every stride) and gyroscope."""
    src = open_source(str(DEMO), InputOptions())
    blocks = list(b for b in src.items() if isinstance(b, SampleBlock) and len(b))
    return {
        "t": np.concatenate([b.t_s for b in blocks]),
        **{k: np.concatenate([b.channels[k] for b in blocks]) for k in ("accel_ln", "gyro")},
    }


def _consensys_walk(path: Path, t: np.ndarray, acc: np.ndarray, gyro: np.ndarray) -> Path:
    """A Consensys export (comma-separated) of a walk's low-noise accelerometer and gyroscope."""
    names = ["Timestamp"] + [f"{s}_{a}" for s in ("Accel_LN", "Gyro") for a in "XYZ"]
    rows = np.column_stack([t * 1000.0, acc, gyro]).tolist()
    units = ["ms"] + ["m/(s^2)"] * 3 + ["deg/s"] * 3
    path.write_text(
        _consensys("Shimmer_952D", rows, channels=names, units=units, sep=",", newline="\n")
    )
    return path


def _process(path: Path, tmp_path: Path, *extra: str) -> dict:
    out = tmp_path / "r.json"
    assert main(["process", str(path), *extra, "--report", str(out), "--quiet"]) == 0
    return json.loads(out.read_text())


def _clip_warnings(err: str) -> list[str]:
    return [line for line in err.splitlines() if "clipped on" in line]


def test_a_consensys_export_s_low_noise_accelerometer_is_counted_at_its_2_g(
    demo_walk, tmp_path, capsys
):
    """A Consensys export without the wide-range accelerometer (as many are): Accel_LN is flat
    at 2 g in every stride. Counted as the recording counts it; the walk needs attention."""
    path = _consensys_walk(
        tmp_path / "Session1_Shimmer_952D_Calibrated_SD.csv",
        demo_walk["t"],
        demo_walk["accel_ln"],
        demo_walk["gyro"],
    )
    report = _process(path, tmp_path, "--placement", "ankle")
    (dev,) = report["devices"]
    assert dev["clipped_samples"] == {"accel_ln": DEMO_LN_CLIPPED, "gyro": 0}
    (walk,) = report["summary"]["walks"]
    assert walk["verdict"] == "attention"
    assert any("accelerometer clipped" in r for r in walk["reasons"])
    (warning,) = _clip_warnings(capsys.readouterr().err)
    assert f"accel_ln clipped on {DEMO_LN_CLIPPED} samples" in warning
    assert "Accel_WR" in warning  # what to do


def test_a_generic_csv_s_flat_topped_axis_is_found_in_the_data(demo_walk, tmp_path, capsys):
    """Plain t,ax,…,gz columns in g: the range is unknown, so the clipping is found in the data
    (the axes sit at exactly their extreme value for a few samples in every stride)."""
    rows = np.column_stack([demo_walk["t"], demo_walk["accel_ln"] / G, demo_walk["gyro"]])
    path = tmp_path / "walk.csv"
    np.savetxt(path, rows, delimiter=",", fmt="%.6g", header="t,ax,ay,az,gx,gy,gz", comments="")
    report = _process(path, tmp_path, "--acc-unit", "g", "--placement", "ankle")
    (dev,) = report["devices"]
    assert dev["clipped_samples"] == {"accel_ln": DEMO_LN_CLIPPED, "gyro": 0}
    (walk,) = report["summary"]["walks"]
    assert walk["verdict"] == "attention"
    assert len(_clip_warnings(capsys.readouterr().err)) == 1


@pytest.mark.skipif(not os.path.exists(GAITMAP), reason="gaitmap example data not present")
def test_gaitmap_s_real_walk_does_not_clip(tmp_path, capsys):
    """A real foot walk at 204.8 Hz that never reaches its sensor's range: no clip level on
    any axis, every count 0, no warning, no verdict for clipping."""
    src = open_source(str(GAITMAP), InputOptions(rate_hz=204.8))
    for info in src.devices:
        for lo, hi in decode_levels(info.extra[EXTRA_KEY]).values():
            assert np.all(lo == -np.inf) and np.all(hi == np.inf), info.device
    report = _process(GAITMAP, tmp_path, "--rate", "204.8")
    for dev in report["devices"]:
        assert dev["clipped_samples"] == {"accel_ln": 0, "gyro": 0}
    for walk in report["summary"]["walks"]:
        assert not any("clipped" in r for r in walk["reasons"])
    assert _clip_warnings(capsys.readouterr().err) == []


def _gait_like(n: int = 6000, rate: float = 100.0, amplitude: float = 400.0) -> np.ndarray:
    """A smooth periodic signal of varying peaks (a stride a second), three axes."""
    t = np.arange(n) / rate
    peaks = 1.0 + 0.1 * np.sin(0.37 * t)
    x = amplitude * peaks * np.sin(2 * np.pi * t) ** 3
    return np.column_stack([x, 0.5 * x + 30.0 * np.cos(2 * np.pi * t), -0.3 * x])


def test_flat_tops_are_found_on_float_and_quantised_data_and_shared_by_the_axes():
    x = np.clip(_gait_like(), -300.0, 300.0)  # the first axis clips at ±300
    for data in (x, np.round(x)):  # floats, and integer counts
        lo, hi = flat_top_levels(data, 100.0)
        np.testing.assert_array_equal(lo, [-300.0] * 3)  # the other axes get the level too
        np.testing.assert_array_equal(hi, [300.0] * 3)
    levels = {"gyro": flat_top_levels(x, 100.0)}
    info = DeviceInfo("d", channels=("gyro",), extra={EXTRA_KEY: encode_levels(levels)})
    counter = ClipCounter(info)
    block = SampleBlock("d", np.arange(len(x)) / 100.0, np.arange(len(x)), {"gyro": x})
    expected = int(np.count_nonzero((np.abs(x) >= 0.99 * 300.0).any(axis=1)))
    assert counter.update(block) == {"gyro": expected} and expected > 0


#: a unit's own gyroscope calibration (Consensys's): the Shimmer3's axis swap with a few % of
#: cross talk (the alignment matrix), per-axis sensitivity at ±250 deg/s and offsets, in counts
_ALIGNMENT = np.array([[0.02, -0.99, -0.03], [-1.0, 0.015, 0.02], [-0.01, 0.03, -0.99]])
_SENSITIVITY = np.diag([131.0, 130.2, 131.9])
_OFFSET = np.array([12.0, -30.0, 5.0])


def _through_a_mixing_calibration(gyro: np.ndarray) -> tuple[np.ndarray, int]:
    """Angular rates (deg/s) as the unit's 16-bit chip counts them, clipped at its rails and
    calibrated back as Consensys does (``R⁻¹ K⁻¹ (raw − b)``); and how many samples clipped."""
    gain = _SENSITIVITY @ _ALIGNMENT
    raw = np.rint(gyro @ gain.T + _OFFSET)
    held = np.clip(raw, -32768, 32767)
    back = np.linalg.solve(gain, (held - _OFFSET).T).T
    return back, int(np.count_nonzero((held != raw).any(axis=1)))


def test_a_gyroscope_rail_the_calibration_mixed_is_found(demo_walk, tmp_path, capsys):
    """The demo ankle walk's gyroscope through a unit's own calibration at ±250 deg/s: the chip
    clips on 123 samples, but each calibrated axis mixes in a few % of the others, so no
    calibrated axis sits at one value. It read "valid" with no clipping counted (34.6 m for
    a 32 m walk). The rail is found on the plane its samples share: the clipped samples are
    counted (those within 1 % of the rail, as for a unit), the walk needs attention."""
    gyro, clipped = _through_a_mixing_calibration(demo_walk["gyro"])
    assert clipped == 123
    (lo, hi), axes = unmixed_levels(gyro, 51.2)
    assert axes is not None and np.allclose(np.diag(axes), 1.0)
    assert np.all(np.abs(axes - np.diag(np.diag(axes))) <= 0.05)  # a few % mixed in
    path = _consensys_walk(tmp_path / "S_Calibrated_SD.csv", demo_walk["t"],
                           demo_walk["accel_ln"], gyro)  # fmt: skip
    report = _process(path, tmp_path, "--placement", "ankle")
    (dev,) = report["devices"]
    assert dev["clipped_samples"]["accel_ln"] == DEMO_LN_CLIPPED
    assert clipped <= dev["clipped_samples"]["gyro"] <= 1.1 * clipped
    (walk,) = report["summary"]["walks"]
    assert walk["verdict"] == "attention"
    assert any("gyroscope clipped" in r for r in walk["reasons"])
    assert sum("gyro clipped on" in w for w in _clip_warnings(capsys.readouterr().err)) == 1
    # the same calibration on a range the walk stays within: no rail, nothing counted
    wide, none = _through_a_mixing_calibration(demo_walk["gyro"] / 4.0)
    assert none == 0
    (lo, hi), axes = unmixed_levels(wide, 51.2)
    assert axes is None and np.all(lo == -np.inf) and np.all(hi == np.inf)


def test_the_axes_of_a_mixed_rail_travel_with_the_levels():
    x = np.clip(_gait_like(), -300.0, 300.0) @ np.linalg.inv(np.eye(3) + 0.03).T
    levels, axes = unmixed_levels(x, 100.0)
    assert axes is not None
    text = encode_levels({"gyro": levels}, {"gyro": axes})
    np.testing.assert_array_equal(decode_axes(text)["gyro"], axes)
    assert list(decode_levels(text)) == ["gyro"]  # the axes are no levels of their own
    info = DeviceInfo("d", channels=("gyro",), extra={EXTRA_KEY: text})
    block = SampleBlock("d", np.arange(len(x)) / 100.0, np.arange(len(x)), {"gyro": x})
    expected = int(np.count_nonzero((np.abs(x @ axes.T) >= 0.99 * levels[1]).any(axis=1)))
    assert ClipCounter(info).update(block) == {"gyro": expected} and expected > 0
    assert not decode_axes("gyro@axes=1,2,3")  # not a square: left out


def _three_signals() -> np.ndarray:
    """One second of three axes that are no linear mix of one another."""
    one = _gait_like(100)[:, 0]
    return np.column_stack([one, np.roll(one, 17), 40.0 * np.sin(np.arange(100) / 7.0)])


def test_no_false_positive_on_quantised_periodic_constant_or_standing_data():
    rng = np.random.default_rng(3)
    t = np.arange(6000) / 100.0
    cases = {
        "quantised peaks": np.round(_gait_like()),
        "coarse quantised peaks": np.round(_gait_like() / 25.0) * 25.0,
        "exactly periodic": np.tile(_gait_like(100), (60, 1)),
        "exactly periodic, integer": np.round(np.tile(_gait_like(100), (60, 1))),
        # a walk played again and again (an emulator's loop), its three axes not in one line
        "exactly periodic, three signals": np.tile(_three_signals(), (60, 1)),
        "constant column": np.full((6000, 3), 9.81),
        # a logger that writes a constant while the unit stands, which is its axis's extreme
        "constant while standing": np.where(
            ((t % 20.0) < 10.0)[:, None], 9.81, 8.5 + 0.3 * rng.standard_normal((6000, 3))
        ),
        "standing, 0.01 steps": np.round(9.81 + 0.01 * rng.standard_normal((6000, 3)), 2),
        "held samples": np.repeat(np.round(50.0 * rng.standard_normal((1500, 3))), 4, axis=0),
    }
    for name, data in cases.items():
        lo, hi = flat_top_levels(data, 100.0)
        assert np.all(lo == -np.inf) and np.all(hi == np.inf), name
        (lo, hi), axes = unmixed_levels(data, 100.0)  # nor a plane the calibration mixed
        assert axes is None and np.all(lo == -np.inf) and np.all(hi == np.inf), name


def test_a_known_range_holds_unless_the_data_go_far_beyond_it():
    x = np.clip(_gait_like(amplitude=30.0), -ACCEL_LN_FULL_SCALE, ACCEL_LN_FULL_SCALE)
    lo, hi = known_levels(x, ACCEL_LN_FULL_SCALE)
    np.testing.assert_array_equal(hi, [ACCEL_LN_FULL_SCALE] * 3)
    np.testing.assert_array_equal(lo, [-ACCEL_LN_FULL_SCALE] * 3)
    # 8 g readings in columns named Accel_LN: not a ±2 g chip, so the data decide (no flat tops)
    lo, hi = known_levels(_gait_like(amplitude=80.0), ACCEL_LN_FULL_SCALE)
    assert np.all(lo == -np.inf) and np.all(hi == np.inf)
    assert decode_levels(encode_levels({"accel_ln": (lo, hi)}))["accel_ln"][1][0] == np.inf
    # 2.5 g peaks without flat tops (a Shimmer3R's low-noise accelerometer at ±4 g): short of
    # nothing, beyond the ±2 g a Shimmer3's would clip at, so the data decide: no clipping
    one = _gait_like()[:, 0] / 440.0 * 2.5 * 9.80665  # peaks up to 2.5 g
    peaky = np.column_stack([one, 0.6 * one, -0.4 * one])
    assert 1.1 < np.abs(peaky).max() / ACCEL_LN_FULL_SCALE < 1.5
    lo, hi = known_levels(peaky, ACCEL_LN_FULL_SCALE)
    assert np.all(lo == -np.inf) and np.all(hi == np.inf)


def test_a_level_shared_by_the_axes_is_the_farthest_one_found():
    """One axis with a spurious low flat top, another at the real rail: the third axis takes
    the rail, not the low level (which would count its samples near it as clipped)."""
    rng = np.random.default_rng(5)
    x = rng.standard_normal((6000, 3)) * [5.0, 6.0, 2.0]
    x[:, 0] = np.clip(x[:, 0], -12.0, 12.0)  # rails at ±12 on axis 0
    x[:, 1] = np.clip(x[:, 1], -15.0, 15.0)  # and at ±15 on axis 1
    lo, hi = flat_top_levels(x, 100.0)
    assert hi[0] == pytest.approx(12.0) and hi[1] == pytest.approx(15.0)
    assert hi[2] == pytest.approx(15.0)
    assert lo[2] == pytest.approx(-15.0)  # and the same below


def test_a_file_s_clipping_counts_in_the_walk_it_happened_in(demo_walk, tmp_path):
    """Two walks in one Consensys file (its blocks span 40 s, across both): only the first
    clips (the second's low-noise accelerometer stays below 1.9 g), and only the first walk
    needs attention for it; each clipped sample counts at its own time, not its block's end."""
    t, acc, gyro = demo_walk["t"], demo_walk["accel_ln"], demo_walk["gyro"]
    period = t[1] - t[0]
    t2 = np.concatenate([t, t + t[-1] + period])
    acc2 = np.concatenate([acc, np.clip(acc, -1.9 * G, 1.9 * G)])
    path = _consensys_walk(tmp_path / "two_walks.csv", t2, acc2, np.concatenate([gyro, gyro]))
    report = _process(path, tmp_path, "--placement", "ankle")
    (dev,) = report["devices"]
    assert dev["clipped_samples"]["accel_ln"] == DEMO_LN_CLIPPED
    first, second = report["summary"]["walks"]
    assert any("accelerometer clipped" in r for r in first["reasons"])
    assert not any("clipped" in r for r in second["reasons"]), second["reasons"]
