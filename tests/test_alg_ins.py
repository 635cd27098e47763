"""The segment-wise ESKF: attitude from gravity, strapdown, zero-velocity updates, smoothing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shimmerlive.algorithms.ins import (
    Ins,
    InsNoise,
    StanceMeasurement,
    quat_from_gravity,
    quat_to_matrix,
    yaw_between,
)

G = 9.80665


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return quat_to_matrix(q)


def test_attitude_from_gravity_maps_the_measured_gravity_up() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        f_body = _random_rotation(rng).T @ np.array([0.0, 0.0, G])
        R = quat_to_matrix(np.asarray(quat_from_gravity(f_body)))
        assert R @ f_body == pytest.approx([0.0, 0.0, G], abs=1e-9)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_yaw_between_is_mounting_independent() -> None:
    rng = np.random.default_rng(1)
    mount = _random_rotation(rng)
    ra = quat_to_matrix(np.asarray(quat_from_gravity(mount.T @ [0, 0, 1.0])))
    c, s = math.cos(0.7), math.sin(0.7)
    rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    assert yaw_between(ra, rz @ ra) == pytest.approx(0.7, abs=1e-12)


def _still(n: int, fs: float, mount: np.ndarray, bias_rps: np.ndarray, rng) -> tuple:
    t = np.arange(n) / fs
    acc = np.tile(mount.T @ np.array([0.0, 0.0, G]), (n, 1)) + rng.normal(0, 0.01, (n, 3))
    gyr = np.tile(bias_rps, (n, 1)) + rng.normal(0, math.radians(0.05), (n, 3))
    return t, acc, gyr


def test_standing_stays_put_and_learns_the_gyro_bias() -> None:
    rng = np.random.default_rng(2)
    fs = 102.4
    mount = _random_rotation(rng)
    bias = np.radians([0.4, -0.3, 0.25])
    ins = Ins(InsNoise())
    t, acc, gyr = _still(21, fs, mount, bias, rng)
    ins.start(acc, gyr, still=False)  # bias unknown at start
    for _ in range(30):
        t, acc, gyr = _still(257, fs, mount, bias, rng)
        meas = StanceMeasurement(
            start=0, stop=257, zupt_sigma_mps=0.02, gravity_sigma_mps2=0.3, zaru_sigma_dps=0.05
        )
        ins.segment(t, acc, gyr, meas)
    assert np.linalg.norm(ins.p) < 0.01
    assert np.linalg.norm(ins.v) < 0.005
    assert np.degrees(ins.bg) == pytest.approx(np.degrees(bias), abs=0.02)
    assert ins.rotation @ (mount.T @ [0, 0, 1.0]) == pytest.approx([0, 0, 1.0], abs=2e-3)


def test_one_stride_between_zero_velocity_updates() -> None:
    """A sensor moved 1.2 m forward in 0.5 s (smooth profile, no rotation) between two still
    phases: the update at the end recovers the displacement and the smoother the path."""
    fs = 204.8
    n_move = round(0.5 * fs)
    tau = np.arange(n_move) / n_move
    x = 1.2 * (tau - np.sin(2 * np.pi * tau) / (2 * np.pi))
    x = np.concatenate([np.zeros(20), x, np.full(30, 1.2)])
    dt = 1.0 / fs
    ax = np.gradient(np.gradient(x, dt), dt)
    n = len(x)
    acc = np.zeros((n, 3))
    acc[:, 0] = ax
    acc[:, 2] = G
    gyr = np.zeros((n, 3))
    t = np.arange(n) * dt
    ins = Ins(InsNoise())
    ins.start(acc[:5], gyr[:5], still=True)
    meas = StanceMeasurement(start=n - 10, stop=n, zupt_sigma_mps=0.01, gravity_sigma_mps2=0.3)
    res = ins.segment(t, acc, gyr, meas)
    assert res.end_position_m[0] == pytest.approx(1.2, abs=0.01)
    assert np.abs(res.position_m[:, 0] - x).max() < 0.02
    assert np.linalg.norm(ins.v) < 0.01


def test_rotation_matrices_match_the_explicit_formula() -> None:
    rng = np.random.default_rng(4)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    R = quat_to_matrix(q)
    for (w, x, y, z), r in zip(q, R, strict=True):
        ref = [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
        np.testing.assert_allclose(r, ref, rtol=0, atol=1e-14)
    assert quat_to_matrix(q[0]).shape == (3, 3)
    np.testing.assert_array_equal(quat_to_matrix(q.reshape(5, 10, 4)), R.reshape(5, 10, 3, 3))
