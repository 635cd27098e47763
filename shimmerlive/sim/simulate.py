"""Simulate a scenario: true motion, ideal and erroneous Shimmer3 signals, ground truth."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from shimmerlive.errors import ConfigError
from shimmerlive.sim.gait import GaitParameters, WalkModel
from shimmerlive.sim.imu import (
    ErrorModel,
    SensorRanges,
    apply_errors,
    battery_mv,
    earth_field_gauss,
    error_model,
    ideal_signals,
)
from shimmerlive.sim.rotation import quat_from_matrix
from shimmerlive.sim.scenario import MAX_DIVIDER, MAX_RATE_HZ, Scenario, clock_divider
from shimmerlive.sim.truth import Truth, TruthStance, TruthStride, TruthWalk

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

CLOCK_HZ = 32768


@dataclass(frozen=True, eq=False)
class SimResult:
    """A simulated session.

    ``channels``: sensor readings after errors and clipping, physical units, sensor frame:
    ``accel_ln``, ``accel_wr`` (N,3) m/s², ``gyro`` (N,3) deg/s, ``mag`` (N,3) gauss,
    ``battery`` (N,) mV. ``ideal``: the same without errors or clipping. ``ticks``: the
    Shimmer3 clock (32768 Hz) at each sample, from a non-zero start; ``t_s`` = seconds from the
    first sample. ``model`` evaluates the exact motion at any time.
    """

    scenario: Scenario
    seed: int
    sample_rate_hz: float
    divider: int
    t_s: FloatArray
    ticks: IntArray
    channels: dict[str, FloatArray]
    ideal: dict[str, FloatArray]
    truth: Truth
    ranges: SensorRanges
    field_gauss: FloatArray
    model: WalkModel


#: the most samples one simulation holds in memory (about 0.5 kB each): 4 M is ~22 h at
#: 51.2 Hz, ~5.4 h at 204.8 Hz, ~65 min at 1024 Hz
MAX_SIM_SAMPLES = 4_000_000


def check_size(scenario: Scenario, rate_hz: float) -> None:
    """Refuse (ConfigError) a scenario too long to simulate, before anything is allocated."""
    duration_s = scenario.estimated_duration_s()
    n = duration_s * rate_hz
    if n > MAX_SIM_SAMPLES:
        raise ConfigError(
            f"scenario {scenario.name!r} lasts about {duration_s / 3600:.1f} h: at {rate_hz:g} Hz "
            f"that is {n:,.0f} samples, more than the simulator holds "
            f"({MAX_SIM_SAMPLES:,}, about {MAX_SIM_SAMPLES / rate_hz / 3600:.1f} h at this "
            "rate); shorten it or lower the rate"
        )


def simulate(
    scenario: Scenario,
    *,
    seed: int | None = None,
    rate_hz: float | None = None,
    params: GaitParameters | None = None,
    errors: ErrorModel | None = None,
) -> SimResult:
    """Simulate ``scenario`` (``seed``/``rate_hz`` override the scenario's; ``errors`` the
    sensor error model of its ``noise`` preset, e.g. to take one kind of error out).

    The walk depends only on the seed, not on the rate; the sample period is
    ``divider / 32768`` s with ``divider = round(32768 / rate)``.
    """
    seed = scenario.seed if seed is None else int(seed)
    if seed < 0:
        raise ConfigError(f"seed {seed}: give a non-negative integer, e.g. --seed 1")
    rate = scenario.sample_rate_hz if rate_hz is None else float(rate_hz)
    if not math.isfinite(rate) or rate <= 0:
        raise ConfigError(f"sample rate {rate!r} Hz: give a positive rate, e.g. 51.2")
    divider = clock_divider(rate)
    if not 1 <= divider <= MAX_DIVIDER:  # (scenario files stop at MAX_RATE_HZ; tests go higher)
        raise ConfigError(
            f"sample rate {rate:g} Hz is out of range; use a rate between "
            f"{CLOCK_HZ / MAX_DIVIDER:.2f} and {MAX_RATE_HZ:g} Hz"
        )
    rate = CLOCK_HZ / divider
    check_size(scenario, rate)
    rng_walk = np.random.default_rng([seed, 0])
    rng_sensor = np.random.default_rng([seed, 1])
    model = WalkModel(scenario, rng_walk, params)
    n = math.floor(model.duration_s * CLOCK_HZ / divider) + 1
    tick0 = int(rng_sensor.integers(CLOCK_HZ, 1 << 24))
    ticks = tick0 + divider * np.arange(n, dtype=np.int64)
    t_s = (ticks - tick0).astype(float) / CLOCK_HZ
    state = model.evaluate(t_s)
    field = earth_field_gauss()
    ideal = ideal_signals(state.rotation, state.acceleration_mps2, state.omega_radps, field)
    errs = error_model(scenario.sensor.noise) if errors is None else errors
    ideal["battery"] = battery_mv(t_s, errs)
    ranges = SensorRanges(
        accel_wr_g=float(scenario.sensor.accel_wr_range_g),
        gyro_dps=float(scenario.sensor.gyro_range_dps),
    )
    channels = apply_errors(
        ideal, t_s, sample_rate_hz=rate, model=errs, ranges=ranges, rng=rng_sensor
    )
    truth = _truth(
        model,
        scenario,
        rate,
        t_s,
        state.position_m,
        state.velocity_mps,
        quat_from_matrix(state.rotation),
    )
    logger.debug(
        "simulated %s: %d samples at %.4g Hz, %d strides",
        scenario.name,
        n,
        rate,
        len(truth.strides),
    )
    return SimResult(
        scenario=scenario,
        seed=seed,
        sample_rate_hz=rate,
        divider=divider,
        t_s=t_s,
        ticks=ticks,
        channels=channels,
        ideal=ideal,
        truth=truth,
        ranges=ranges,
        field_gauss=field,
        model=model,
    )


def _truth(
    model: WalkModel,
    scenario: Scenario,
    rate: float,
    t_s: FloatArray,
    pos: FloatArray,
    vel: FloatArray,
    quat: FloatArray,
) -> Truth:
    stances = tuple(
        TruthStance(s.start_s, s.end_s, s.still_start_s, s.still_end_s, s.mid_s)
        for s in model.stances
    )
    strides: list[TruthStride] = []
    walks: list[TruthWalk] = []
    for w_i, w in enumerate(model.walks):
        walks.append(
            TruthWalk(
                w.label, w.target_ppm, w.start_s, w.end_s, tuple(w.path_xy_m), w.stride_length_m
            )
        )
        mids = np.array(w.mids_s)
        xy = model.evaluate(mids).position_m[:, :2]
        for k in range(len(mids) - 1):
            strides.append(
                TruthStride(
                    walk=w_i,
                    start_s=float(mids[k]),
                    end_s=float(mids[k + 1]),
                    length_m=float(np.hypot(*(xy[k + 1] - xy[k]))),
                    start_xy_m=(float(xy[k, 0]), float(xy[k, 1])),
                    end_xy_m=(float(xy[k + 1, 0]), float(xy[k + 1, 1])),
                )
            )
    return Truth(
        sample_rate_hz=rate,
        placement=scenario.sensor.placement,
        side=scenario.sensor.side,
        walks=tuple(walks),
        stance_phases=stances,
        strides=tuple(strides),
        t_s=t_s,
        position_m=pos,
        velocity_mps=vel,
        quat_wxyz=quat,
    )
