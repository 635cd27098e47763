"""The standing-baseline check: is a unit still, and what are its gyro offset and |g| (pure).

Used by the panel's still check, by the protocol's baselines (a walk after a baseline that was
not still gets a reason in its verdict) and by calibration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shimmerlive.records import SampleBlock

STANDARD_GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True)
class StillCheck:
    """The standing-baseline check of one device over a still period.

    ``gyro_bias_dps`` is the mean angular rate (the gyro offset when the unit is still),
    ``gyro_noise_dps`` the largest per-axis standard deviation, ``accel_norm_mps2`` the mean
    |a| (≈ 9.81 when still) and ``accel_noise_mps2`` its standard deviation. ``still`` says
    whether the thresholds held; ``reason`` says which one failed.
    """

    device: str
    start_s: float
    end_s: float
    samples: int
    gyro_bias_dps: tuple[float, float, float]
    gyro_noise_dps: float
    accel_norm_mps2: float
    accel_noise_mps2: float
    still: bool
    reason: str = ""

    def describe(self) -> str:
        bx, by, bz = self.gyro_bias_dps
        return (
            f"gyro offset from a still period {self.start_s:.2f}-{self.end_s:.2f} s "
            f"({self.samples} samples): bias x {bx:+.3f} y {by:+.3f} z {bz:+.3f} deg/s, "
            f"noise {self.gyro_noise_dps:.3f} deg/s, |a| {self.accel_norm_mps2:.3f} m/s²"
        )


def check_still(
    block: SampleBlock,
    *,
    min_duration_s: float = 1.0,
    max_gyro_noise_dps: float = 1.5,
    max_accel_noise_mps2: float = 0.15,
    max_gravity_error_mps2: float = 0.5,
) -> StillCheck:
    """Gyro offset and |g| of ``block``, and whether the unit was still throughout (pure).

    Still means: at least ``min_duration_s`` of samples, every gyro axis' standard deviation
    below ``max_gyro_noise_dps``, |a| steady (standard deviation below
    ``max_accel_noise_mps2``) and within ``max_gravity_error_mps2`` of standard gravity.
    """
    accel_name = "accel_ln" if "accel_ln" in block.channels else "accel_wr"
    n = len(block)
    if n == 0 or "gyro" not in block.channels or accel_name not in block.channels:
        return StillCheck(
            block.device, 0.0, 0.0, n, (0.0, 0.0, 0.0), 0.0, 0.0, 0.0, False,
            "no gyro and accelerometer samples yet",
        )  # fmt: skip
    gyro = np.asarray(block.channels["gyro"], dtype=float).reshape(n, -1)[:, :3]
    acc = np.asarray(block.channels[accel_name], dtype=float).reshape(n, -1)[:, :3]
    norm = np.linalg.norm(acc, axis=1)
    start_s, end_s = float(block.t_s[0]), float(block.t_s[-1])
    bias = tuple(float(v) for v in gyro.mean(axis=0))
    g_noise = float(gyro.std(axis=0).max())
    a_mean, a_noise = float(norm.mean()), float(norm.std())
    reasons = []
    if end_s - start_s < min_duration_s:
        reasons.append(f"only {end_s - start_s:.1f} s of samples (need {min_duration_s:g} s)")
    if g_noise > max_gyro_noise_dps:
        reasons.append(f"gyro varies by {g_noise:.1f} deg/s (limit {max_gyro_noise_dps:g})")
    if a_noise > max_accel_noise_mps2:
        reasons.append(f"|a| varies by {a_noise:.2f} m/s² (limit {max_accel_noise_mps2:g})")
    if abs(a_mean - STANDARD_GRAVITY_MPS2) > max_gravity_error_mps2:
        if reasons:  # moving: standing still is the advice, not the calibration
            reasons.append(f"|a| is {a_mean:.2f} m/s², not ≈ 9.81")
        else:
            reasons.append(f"|a| is {a_mean:.2f} m/s², not ≈ 9.81: check the calibration")
    return StillCheck(
        device=block.device,
        start_s=start_s,
        end_s=end_s,
        samples=n,
        gyro_bias_dps=(bias[0], bias[1], bias[2]),
        gyro_noise_dps=g_noise,
        accel_norm_mps2=a_mean,
        accel_noise_mps2=a_noise,
        still=not reasons,
        reason="; ".join(reasons),
    )
