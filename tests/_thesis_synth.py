"""A simple synthetic foot walk for the gait-engine tests: exact kinematics, no noise.

The sensor frame is ENU at rest (z up). Each stride is a still stance followed by a swing in
which the foot moves ``stride_length_m`` horizontally along the current heading with a smooth
(zero velocity at both ends) profile and lifts by ``lift_m``; turns happen in stance at a
constant yaw rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shimmerlive.records import SampleBlock

G = 9.80665


@dataclass
class SynthWalk:
    t_s: np.ndarray
    accel: np.ndarray  # m/s², sensor frame
    gyro: np.ndarray  # deg/s
    stance: list[tuple[int, int]]  # true stance phases, sample [start, end)
    stride_end_xy: list[tuple[float, float]]  # foot position after each swing
    sample_rate_hz: float

    def block(self, device: str = "right") -> SampleBlock:
        n = self.t_s.shape[0]
        return SampleBlock(
            device=device,
            t_s=self.t_s,
            seq=np.arange(n, dtype=np.int64),
            channels={"accel_wr": self.accel, "accel_ln": self.accel.copy(), "gyro": self.gyro},
        )


def synth_walk(
    *,
    cadence_ppm: float = 100.0,
    strides: int = 20,
    stride_length_m: float = 1.3,
    lift_m: float = 0.12,
    stand_s: float = 8.0,
    sample_rate_hz: float = 51.2,
    swing_fraction: float = 0.4,
    turns_deg: dict[int, float] | None = None,
    walks: int = 1,
    noise_accel: float = 0.0,
    noise_gyro: float = 0.0,
    gyro_bias_dps: tuple[float, float, float] = (0.0, 0.0, 0.0),
    seed: int = 0,
) -> SynthWalk:
    fs = sample_rate_hz
    stride_s = 120.0 / cadence_ppm
    swing_n = round(stride_s * swing_fraction * fs)
    stance_n = round(stride_s * fs) - swing_n
    stand_n = round(stand_s * fs)
    turns_deg = turns_deg or {}
    acc_rows: list[np.ndarray] = []
    gyr_rows: list[np.ndarray] = []
    stance: list[tuple[int, int]] = []
    ends: list[tuple[float, float]] = []
    yaw = 0.0
    x = y = 0.0
    i = 0

    def still(n: int, yaw_rate: float = 0.0) -> None:
        nonlocal i, yaw
        a = np.zeros((n, 3))
        g = np.zeros((n, 3))
        # at rest the specific force is +g along z whatever the yaw (rotation about z)
        a[:, 2] = G
        g[:, 2] = yaw_rate
        yaw += math.radians(yaw_rate) * n / fs
        acc_rows.append(a)
        gyr_rows.append(g)
        i += n

    def swing(n: int) -> None:
        nonlocal i, x, y
        tau = (np.arange(n) + 0.5) / n
        tw = n / fs
        ah = stride_length_m / tw**2 * 2 * math.pi * np.sin(2 * math.pi * tau)
        az = lift_m / 2 * (2 * math.pi / tw) ** 2 * np.cos(2 * math.pi * tau)
        # world acceleration along the heading; body frame = world rotated by yaw about z
        ax_w, ay_w = ah * math.cos(yaw), ah * math.sin(yaw)
        c, s = math.cos(yaw), math.sin(yaw)
        a = np.zeros((n, 3))
        a[:, 0] = c * ax_w + s * ay_w
        a[:, 1] = -s * ax_w + c * ay_w
        a[:, 2] = G + az
        acc_rows.append(a)
        gyr_rows.append(np.zeros((n, 3)))
        x += stride_length_m * math.cos(yaw)
        y += stride_length_m * math.sin(yaw)
        ends.append((x, y))
        i += n

    k = 0
    for _w in range(walks):
        s0 = i
        still(stand_n)
        for j in range(strides):
            if j > 0:
                s0 = i
                turn = turns_deg.get(k, 0.0)
                still(stance_n, yaw_rate=turn / (stance_n / fs))
            stance.append((s0, i))
            swing(swing_n)
            k += 1
    s0 = i
    still(stand_n)
    stance.append((s0, i))
    accel = np.vstack(acc_rows)
    gyro = np.vstack(gyr_rows)
    rng = np.random.default_rng(seed)
    if noise_accel:
        accel = accel + rng.normal(0, noise_accel, accel.shape)
    if noise_gyro:
        gyro = gyro + rng.normal(0, noise_gyro, gyro.shape)
    gyro = gyro + np.asarray(gyro_bias_dps)[None, :]
    t = np.arange(accel.shape[0]) / fs
    return SynthWalk(t, accel, gyro, stance, ends, fs)
