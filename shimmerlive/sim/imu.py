"""The Shimmer3's inertial sensors: ideal signals from the true motion, then sensor errors.

Ideal signals (sensor frame): specific force ``f = Rᵀ (a + [0, 0, g])`` in m/s², angular rate
``Rᵀ ω`` in deg/s, and the Earth's field ``Rᵀ m`` in gauss. Errors (preset ``"shimmer3"``):
white noise at datasheet densities over the Nyquist band, constant bias, bias random walk,
scale and misalignment (one matrix per sensor), a hard-iron offset on the magnetometer, and
clipping at each chip's range. Preset ``"none"`` keeps only the clipping.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

GRAVITY_MPS2 = 9.81
G_TO_MPS2 = 9.81


def earth_field_gauss(
    *, total_gauss: float = 0.48, inclination_deg: float = 60.0, declination_deg: float = 3.0
) -> FloatArray:
    """The local magnetic field in ENU (gauss): northern-hemisphere field pointing down at
    ``inclination_deg``, its horizontal part ``declination_deg`` east of north."""
    inc, dec = math.radians(inclination_deg), math.radians(declination_deg)
    h = total_gauss * math.cos(inc)
    return np.array([h * math.sin(dec), h * math.cos(dec), -total_gauss * math.sin(inc)])


@dataclass(frozen=True, slots=True)
class SensorRanges:
    """Full-scale ranges (±) at which the simulated chips clip."""

    accel_ln_g: float = 2.0  # Kionix KXTC9-2050, fixed
    accel_wr_g: float = 16.0  # LSM303AHTR: 2, 4, 8 or 16 g
    gyro_dps: float = 2000.0  # MPU-9250: 250, 500, 1000 or 2000 deg/s
    mag_gauss: float = 49.152  # LSM303AHTR magnetometer (single range)


@dataclass(frozen=True, slots=True)
class ErrorModel:
    """Sensor error parameters (per axis unless noted). Defaults are the ``"shimmer3"`` preset.

    Noise densities: MPU-9250 gyro 0.01 deg/s/√Hz; KXTC9-2050 (analog, low noise) and
    LSM303AHTR (wide range) accelerometers, LSM303AHTR magnetometer as in docs/simulator.md.
    """

    gyro_noise_dps_per_rthz: float = 0.01
    accel_ln_noise_ug_per_rthz: float = 175.0
    accel_wr_noise_ug_per_rthz: float = 90.0
    mag_noise_gauss_rms: float = 0.003
    gyro_bias_dps: tuple[float, float, float] = (-0.0404, -0.0870, 0.2416)
    gyro_bias_walk_dps_per_rts: float = 5e-4
    accel_bias_sigma_mps2: float = 0.03
    accel_bias_walk_mps2_per_rts: float = 1e-4
    scale_sigma: float = 0.003
    mag_scale_sigma: float = 0.01
    misalignment_sigma_deg: float = 0.2
    mag_hard_iron_sigma_gauss: float = 0.02
    battery_start_mv: float = 4100.0
    battery_drop_mv_per_s: float = 0.012
    battery_noise_mv: float = 2.0


NO_ERRORS = ErrorModel(
    gyro_noise_dps_per_rthz=0.0,
    accel_ln_noise_ug_per_rthz=0.0,
    accel_wr_noise_ug_per_rthz=0.0,
    mag_noise_gauss_rms=0.0,
    gyro_bias_dps=(0.0, 0.0, 0.0),
    gyro_bias_walk_dps_per_rts=0.0,
    accel_bias_sigma_mps2=0.0,
    accel_bias_walk_mps2_per_rts=0.0,
    scale_sigma=0.0,
    mag_scale_sigma=0.0,
    misalignment_sigma_deg=0.0,
    mag_hard_iron_sigma_gauss=0.0,
    battery_noise_mv=0.0,
)


def error_model(preset: str) -> ErrorModel:
    """The error model of a scenario's ``noise`` preset (``"shimmer3"`` or ``"none"``)."""
    return NO_ERRORS if preset == "none" else ErrorModel()


def ideal_signals(
    rotation: FloatArray,
    acceleration_mps2: FloatArray,
    omega_radps: FloatArray,
    field_gauss: FloatArray,
) -> dict[str, FloatArray]:
    """Error-free sensor-frame signals from the true motion (rotation sensor→ENU)."""
    rt = np.swapaxes(rotation, 1, 2)
    f = acceleration_mps2 + np.array([0.0, 0.0, GRAVITY_MPS2])
    acc = np.einsum("nij,nj->ni", rt, f)
    gyro = np.degrees(np.einsum("nij,nj->ni", rt, omega_radps))
    mag = np.einsum("nij,j->ni", rt, field_gauss)
    return {"accel_ln": acc, "accel_wr": acc.copy(), "gyro": gyro, "mag": mag}


def _matrix(rng: np.random.Generator, scale_sigma: float, mis_sigma_deg: float) -> FloatArray:
    m = np.diag(1.0 + scale_sigma * rng.standard_normal(3))
    off = math.radians(mis_sigma_deg) * rng.standard_normal((3, 3))
    np.fill_diagonal(off, 0.0)
    return m + off


def _walk(rng: np.random.Generator, n: int, dt: float, sigma_per_rts: float) -> FloatArray:
    if sigma_per_rts == 0.0:
        return np.zeros((n, 3))
    steps = rng.standard_normal((n, 3)) * sigma_per_rts * math.sqrt(dt)
    steps[0] = 0.0
    return np.cumsum(steps, axis=0)


def apply_errors(
    ideal: dict[str, FloatArray],
    t_s: FloatArray,
    *,
    sample_rate_hz: float,
    model: ErrorModel,
    ranges: SensorRanges,
    rng: np.random.Generator,
) -> dict[str, FloatArray]:
    """Sensor readings (physical units, sensor frame) from ideal signals: scale/misalignment,
    bias + random walk, white noise, clipping; plus the battery voltage."""
    n = t_s.shape[0]
    dt = 1.0 / sample_rate_hz
    root_band = math.sqrt(sample_rate_hz / 2.0)
    out: dict[str, FloatArray] = {}

    def accel(name: str, noise_ug: float, range_g: float) -> FloatArray:
        m = _matrix(rng, model.scale_sigma, model.misalignment_sigma_deg)
        bias = model.accel_bias_sigma_mps2 * rng.standard_normal(3)
        drift = _walk(rng, n, dt, model.accel_bias_walk_mps2_per_rts)
        noise = noise_ug * 1e-6 * G_TO_MPS2 * root_band * rng.standard_normal((n, 3))
        y = ideal[name] @ m.T + bias + drift + noise
        lim = range_g * G_TO_MPS2
        return np.clip(y, -lim, lim)

    out["accel_ln"] = accel("accel_ln", model.accel_ln_noise_ug_per_rthz, ranges.accel_ln_g)
    out["accel_wr"] = accel("accel_wr", model.accel_wr_noise_ug_per_rthz, ranges.accel_wr_g)
    m = _matrix(rng, model.scale_sigma, model.misalignment_sigma_deg)
    drift = _walk(rng, n, dt, model.gyro_bias_walk_dps_per_rts)
    noise = model.gyro_noise_dps_per_rthz * root_band * rng.standard_normal((n, 3))
    gyro = ideal["gyro"] @ m.T + np.array(model.gyro_bias_dps) + drift + noise
    out["gyro"] = np.clip(gyro, -ranges.gyro_dps, ranges.gyro_dps)
    m = _matrix(rng, model.mag_scale_sigma, model.misalignment_sigma_deg)
    hard = model.mag_hard_iron_sigma_gauss * rng.standard_normal(3)
    noise = model.mag_noise_gauss_rms * rng.standard_normal((n, 3))
    mag = ideal["mag"] @ m.T + hard + noise
    out["mag"] = np.clip(mag, -ranges.mag_gauss, ranges.mag_gauss)
    out["battery"] = battery_mv(t_s, model) + model.battery_noise_mv * rng.standard_normal(n)
    return out


def battery_mv(t_s: FloatArray, model: ErrorModel) -> FloatArray:
    """True battery voltage: a slow linear discharge (mV)."""
    return model.battery_start_mv - model.battery_drop_mv_per_s * np.asarray(t_s, float)
