"""The default engine on real foot-mounted walking (gaitmap example, motion-capture reference),
decimated to the Shimmer's 51.2 Hz. Regression bounds are looser than the benchmark targets."""

from __future__ import annotations

import csv
import itertools

import numpy as np
import pytest
from scipy.signal import decimate

from shimmerlive.algorithms.engine import DefaultEngine
from shimmerlive.records import DeviceInfo, SampleBlock
from tests.paths import GAITMAP_DIR

DATA = GAITMAP_DIR
FS_RAW = 204.8

pytestmark = pytest.mark.skipif(not (DATA / "imu_sample.csv").exists(), reason="no gaitmap data")


@pytest.fixture(scope="module")
def walk() -> dict:
    raw = np.loadtxt(DATA / "imu_sample.csv", delimiter=",", skiprows=2)
    events: dict[str, list[tuple[int, float, float, float]]] = {"left": [], "right": []}
    with (DATA / "stride_events_sample.csv").open() as f:
        for r in csv.DictReader(f):
            stride_time = (float(r["ic"]) - float(r["pre_ic"])) / FS_RAW  # mocap contacts
            row = (int(r["s_id"]), float(r["start"]), float(r["end"]), stride_time)
            events[r["foot"]].append(row)
    pos: dict[tuple[str, int], list[list[float]]] = {}
    with (DATA / "position_sample.csv").open() as f:
        rows = list(csv.reader(f))[1:]
    for r in rows:
        pos.setdefault((r[0].split("_")[0], int(r[1])), []).append([float(x) for x in r[3:5]])
    out = {}
    for k, side in enumerate(("left", "right")):
        acc = decimate(raw[:, [1 + k, 3 + k, 5 + k]], 4, axis=0, zero_phase=True)
        gyr = decimate(raw[:, [7 + k, 9 + k, 11 + k]], 4, axis=0, zero_phase=True)
        ref = []
        for sid, a, b, stride_time in events[side]:
            p = np.array(pos[(side, sid)])
            ref.append((a / FS_RAW, b / FS_RAW, float(np.hypot(*(p[-1] - p[0]))), stride_time))
        out[side] = (acc, gyr, ref)
    return out


@pytest.mark.parametrize("side", ["left", "right"])
def test_real_walk_strides_and_lengths(walk: dict, side: str) -> None:
    acc, gyr, ref = walk[side]
    fs = FS_RAW / 4
    t = np.arange(len(acc)) / fs
    eng = DefaultEngine(DeviceInfo(device=side, placement="foot", sample_rate_hz=fs), None)
    for a in range(0, len(t), 64):  # live-like blocks
        b = min(len(t), a + 64)
        eng.update(
            SampleBlock(side, t[a:b], np.arange(a, b), {"accel_wr": acc[a:b], "gyro": gyr[a:b]})
        )
    eng.finish()
    res = eng.result()
    errs, verr, missed = [], [], []
    for a, b, length, stride_time in ref:
        if b - a > 2.0:  # the turn: the reference counts it as one long stride
            continue
        match = [s for s in res.strides if abs(s.start_s - a) < 0.25 and abs(s.end_s - b) < 0.25]
        if not match:
            missed.append((a, b))
            continue
        errs.append(match[0].length_m - length)
        verr.append(match[0].velocity_mps - length / stride_time)  # mocap gait velocity
    assert missed == []
    assert np.mean(np.abs(errs)) < 0.04
    assert np.mean(np.abs(verr)) < 0.05
    assert len(res.walks) == 1
    assert res.walks[0].step_frequency_ppm == pytest.approx(109.0, abs=4.0)


@pytest.mark.parametrize("side", ["left", "right"])
def test_thesis_preset_stride_times_survive_the_buffer_trim(walk: dict, side: str) -> None:
    """A stride starts where the one before it ended, even when a long swing let the buffers
    drop the sample of its start (the thesis preset read that time from a row no longer
    buffered: uninitialised memory, 1e-322 s in one run and 5e-312 s in the next)."""
    from shimmerlive.algorithms import create_engine

    acc, gyr, _ = walk[side]
    fs = FS_RAW / 4
    t = np.arange(len(acc)) / fs
    eng = create_engine("thesis", DeviceInfo(device=side, placement="foot", sample_rate_hz=fs))
    for a in range(0, len(t), 64):
        b = min(len(t), a + 64)
        eng.update(
            SampleBlock(side, t[a:b], np.arange(a, b), {"accel_wr": acc[a:b], "gyro": gyr[a:b]})
        )
    eng.finish()
    strides = eng.result().strides
    assert len(strides) > 5
    for before, after in itertools.pairwise(strides):
        assert after.start_s == before.end_s
    assert all(t[0] <= s.start_s < s.end_s <= t[-1] for s in strides)
