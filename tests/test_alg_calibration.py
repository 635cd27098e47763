"""Six-position accelerometer and 360°-turn gyro calibration (algorithms/calibration.py).

The motions are made with the simulator's sensor model (``sim.imu.ideal_signals`` for the true
signals of a unit turned in place, ``sim.imu.apply_errors`` for its noise) and a known linear
error ``c = M·t + d`` on top, so the true parameters are known exactly.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from shimmerlive.algorithms.calibration import (
    FACES,
    GyroTurnCalibration,
    SixPositionCalibration,
    check_still,
    six_position_fit,
)
from shimmerlive.device.calibration import Calibration, default_calibration
from shimmerlive.errors import InputError
from shimmerlive.sim.imu import NO_ERRORS, ErrorModel, SensorRanges, apply_errors, ideal_signals

RATE = 102.4
G = 9.81
NOISE = dataclasses.replace(
    NO_ERRORS,
    gyro_noise_dps_per_rthz=ErrorModel().gyro_noise_dps_per_rthz,
    accel_ln_noise_ug_per_rthz=ErrorModel().accel_ln_noise_ug_per_rthz,
    accel_wr_noise_ug_per_rthz=ErrorModel().accel_wr_noise_ug_per_rthz,
)

# the unit's true errors under the calibration in force: c = M·t + d
M_ACC = np.array([[1.012, 0.006, -0.004], [-0.003, 0.991, 0.008], [0.005, -0.007, 1.004]])
D_ACC = np.array([0.12, -0.25, 0.31])
M_GYR = np.array([[0.985, 0.010, 0.0], [-0.006, 1.018, 0.004], [0.003, -0.008, 1.007]])
D_GYR = np.array([0.6, -1.1, 0.4])

UP = {  # sensor→ENU rotations putting each face up (that axis along ENU +z)
    "+x": Rotation.from_euler("y", -90, degrees=True),
    "-x": Rotation.from_euler("y", 90, degrees=True),
    "+y": Rotation.from_euler("x", 90, degrees=True),
    "-y": Rotation.from_euler("x", -90, degrees=True),
    "+z": Rotation.identity(),
    "-z": Rotation.from_euler("x", 180, degrees=True),
}


def _smooth(n: int) -> tuple[np.ndarray, np.ndarray]:
    """s from 0 to 1 over n samples (cosine ramp) and ds/dt."""
    u = np.arange(n) / (n - 1)
    s = 0.5 - 0.5 * np.cos(np.pi * u)
    ds = 0.5 * np.pi * np.sin(np.pi * u) / ((n - 1) / RATE)
    return s, ds


def _motion(segments: list[tuple[Rotation, np.ndarray | None, float]]) -> tuple[np.ndarray, ...]:
    """Samples of a unit held at rotations or turned between them: each segment is
    (rotation at its end, rotation vector of the turn in ENU or None for still, seconds)."""
    rots, omegas = [], []
    current = segments[0][0]
    for end, rotvec, seconds in segments:
        n = round(seconds * RATE)
        if rotvec is None:
            rots.append(np.repeat(end.as_matrix()[None], n, axis=0))
            omegas.append(np.zeros((n, 3)))
        else:
            s, ds = _smooth(n)
            path = Rotation.from_rotvec(s[:, None] * rotvec[None, :]) * current
            rots.append(path.as_matrix())
            omegas.append(ds[:, None] * rotvec[None, :])
        current = end if rotvec is None else Rotation.from_rotvec(rotvec) * current
    rot = np.concatenate(rots)
    omega = np.concatenate(omegas)
    n = rot.shape[0]
    t = np.arange(n) / RATE
    ideal = ideal_signals(rot, np.zeros((n, 3)), omega, np.array([0.2, 0.0, -0.4]))
    ideal["accel_wr"] = ideal["accel_wr"] @ M_ACC.T + D_ACC
    ideal["gyro"] = ideal["gyro"] @ M_GYR.T + D_GYR
    seen = apply_errors(
        ideal,
        t,
        sample_rate_hz=RATE,
        model=NOISE,
        ranges=SensorRanges(),
        rng=np.random.default_rng(7),
    )
    return t, seen["accel_wr"], seen["gyro"]


def _six_faces(order=FACES, hold_s=4.0, jiggle_face=None):
    segs: list[tuple[Rotation, np.ndarray | None, float]] = []
    prev = UP[order[0]]
    segs.append((prev, None, hold_s))
    for face in order[1:]:
        target = UP[face]
        rel = (target * prev.inv()).as_rotvec()
        segs.append((target, rel, 2.0))
        segs.append((target, None, hold_s))
        prev = target
    t, acc, gyr = _motion(segs)
    if jiggle_face is not None:  # someone keeps touching the unit on that face
        i = order.index(jiggle_face)
        start = int(i * (hold_s + 2.0) * RATE)
        stop = start + int(hold_s * RATE)
        wobble = 8.0 * np.sin(np.arange(stop - start) / RATE * 2 * np.pi * 3.0)
        gyr[start:stop, 0] += wobble
        acc[start:stop, 1] += 0.4 * np.sin(np.arange(stop - start) / RATE * 2 * np.pi * 3.0)
    return t, acc, gyr


def test_six_positions_recover_the_true_error_and_fold_into_the_unit_calibration():
    t, acc, gyr = _six_faces(order=("+z", "-x", "+y", "-z", "+x", "-y"))
    cal = SixPositionCalibration()
    taken = []
    for i in range(0, t.size, 37):  # blocks of an odd size, as a live stream gives them
        cap = cal.add(t[i : i + 37], acc[i : i + 37], gyr[i : i + 37])
        if cap is not None:
            taken.append(cap.face)
    assert taken == ["+z", "-x", "+y", "-z", "+x", "-y"]
    assert cal.complete and cal.prompt == "all six faces taken"
    corr = cal.result()
    np.testing.assert_allclose(corr.matrix, M_ACC, atol=2e-4)
    np.testing.assert_allclose(corr.offset, D_ACC, atol=1e-3)
    assert corr.residual_max < 0.01  # m/s²: the faces are exactly opposite here
    # folded into the unit's calibration, raw counts → true acceleration
    unit = default_calibration("accel_wr", 1)
    raw = unit.uncalibrate(acc)
    b, k, r = corr.apply_to(unit.offset, unit.sensitivity, unit.alignment)
    new = Calibration(b, k, r)
    truth = corr.correct(acc)
    np.testing.assert_allclose(new.calibrate(raw), truth, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), 1.0)
    # the still faces now read |g| within noise
    still = np.abs(gyr - D_GYR).max(axis=1) < 0.5
    assert abs(np.linalg.norm(new.calibrate(raw[still]), axis=1).mean() - G) < 0.005


def test_a_face_is_taken_only_when_still_and_the_prompt_says_what_to_do():
    t, acc, gyr = _six_faces(jiggle_face="+y")
    cal = SixPositionCalibration()
    cal.add(t, acc, gyr)
    assert cal.missing == ["+y"]
    assert "+y pointing up" in cal.prompt
    with pytest.raises(InputError, match=r"missing \+y"):
        cal.result()


def test_a_tilted_unit_is_not_taken_as_a_face():
    tilted = Rotation.from_euler("x", 40, degrees=True)
    t, acc, gyr = _motion([(tilted, None, 4.0)])
    cal = SixPositionCalibration()
    assert cal.add(t, acc, gyr) is None
    assert "tilted" in cal.prompt


def test_still_check_passes_a_still_unit_and_refuses_one_that_moves():
    t, acc, gyr = _motion([(UP["+z"], None, 3.0)])
    ok = check_still(t, acc, gyr)
    assert ok.still and ok.reason == ""
    np.testing.assert_allclose(ok.gyro_mean_dps, D_GYR, atol=0.05)
    moving = gyr.copy()
    moving[:, 2] += 5.0 * np.sin(np.arange(t.size) / RATE * 2 * np.pi)
    bad = check_still(t, acc, moving)
    assert not bad.still
    assert "gyro varies" in bad.reason and "keep it still" in bad.reason
    short = check_still(t[:20], acc[:20], gyr[:20])
    assert not short.still and "only 0.2 s" in short.reason


def test_six_position_fit_needs_independent_faces():
    with pytest.raises(InputError, match="missing"):
        six_position_fit({"+x": (G, 0, 0)})
    same = {f: (0.0, 0.0, G if f[0] == "+" else -G) for f in FACES}
    with pytest.raises(InputError, match="not independent"):
        six_position_fit(same)


def _turns(order="xyz", angles=(360.0, -360.0, 360.0), still_s=3.0, turn_s=3.0):
    segs: list[tuple[Rotation, np.ndarray | None, float]] = [(Rotation.identity(), None, still_s)]
    current = Rotation.identity()
    for ax, ang in zip(order, angles, strict=True):
        body_axis = np.eye(3)["xyz".index(ax)]
        rotvec = current.apply(body_axis) * np.radians(ang)  # about the body axis, in ENU
        current = Rotation.from_rotvec(rotvec) * current
        segs.append((current, rotvec, turn_s))
        segs.append((current, None, still_s))
    return _motion(segs)


def test_gyro_turns_recover_the_sensitivity_and_alignment():
    t, acc, gyr = _turns()
    cal = GyroTurnCalibration()
    axes = []
    for i in range(0, t.size, 50):
        cap = cal.add(t[i : i + 50], acc[i : i + 50], gyr[i : i + 50])
        if cap is not None:
            axes.append(cap.axis)
    assert axes == ["x", "y", "z"]
    assert cal.complete
    corr = cal.result()
    np.testing.assert_allclose(corr.offset, D_GYR, atol=0.01)
    np.testing.assert_allclose(corr.matrix, M_GYR, atol=5e-4)
    unit = default_calibration("gyro", 3)
    b, k, r = corr.apply_to(unit.offset, unit.sensitivity, unit.alignment)
    # the turn about y read with the new calibration is -360° about y
    new = Calibration(b, k, r)
    seen = new.calibrate(unit.uncalibrate(gyr))
    in_y = (t > 9.0) & (t < 12.0)
    np.testing.assert_allclose(
        np.trapezoid(seen[in_y], t[in_y], axis=0), [0.0, -360.0, 0.0], atol=0.8
    )


def test_a_half_turn_or_a_moving_start_is_refused():
    t, acc, gyr = _turns(order="x", angles=(180.0,))
    cal = GyroTurnCalibration()
    assert cal.add(t, acc, gyr) is None
    assert "turned 177° about x" in cal.note  # 180° × the x sensitivity error 0.985
    assert "one full turn" in cal.prompt
    # a unit that never keeps still gives no offset, so no turn is taken
    t, acc, gyr = _turns()
    gyr = gyr + 3.0 * np.sin(t * 2 * np.pi * 2.0)[:, None]
    cal = GyroTurnCalibration()
    cal.add(t, acc, gyr)
    assert cal.offset_dps is None and not cal.turns
    assert "Keep the unit still" in cal.prompt
    with pytest.raises(InputError, match="no still offset"):
        cal.result()
