"""Walk simulator with ground truth: scenarios, foot/ankle kinematics, Shimmer3 IMU model.

Public entry points::

    from shimmerlive.sim import load_scenario, simulate
    result = simulate(load_scenario("thesis"), seed=1)
    result.channels["gyro"], result.truth.to_json()

Pure: numpy/scipy only, no clock, no I/O beyond reading scenario TOML. Encoding the physical
signals into Shimmer3 packets is the device layer's job.
"""

from shimmerlive.sim.gait import GaitParameters, KinematicState, WalkModel, stance_fraction
from shimmerlive.sim.imu import ErrorModel, SensorRanges, earth_field_gauss, error_model
from shimmerlive.sim.scenario import (
    BUILTIN_SCENARIOS,
    Scenario,
    SensorSpec,
    StandSegment,
    WalkSegment,
    clock_divider,
    default_stride_length_m,
    load_scenario,
    parse_scenario,
)
from shimmerlive.sim.simulate import CLOCK_HZ, SimResult, simulate
from shimmerlive.sim.truth import TRUTH_SCHEMA, Truth, TruthStance, TruthStride, TruthWalk

__all__ = [
    "BUILTIN_SCENARIOS",
    "CLOCK_HZ",
    "TRUTH_SCHEMA",
    "ErrorModel",
    "GaitParameters",
    "KinematicState",
    "Scenario",
    "SensorRanges",
    "SensorSpec",
    "SimResult",
    "StandSegment",
    "Truth",
    "TruthStance",
    "TruthStride",
    "TruthWalk",
    "WalkModel",
    "WalkSegment",
    "clock_divider",
    "default_stride_length_m",
    "earth_field_gauss",
    "error_model",
    "load_scenario",
    "parse_scenario",
    "simulate",
    "stance_fraction",
]
