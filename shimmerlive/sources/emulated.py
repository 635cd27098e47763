"""An emulated Shimmer3 serving a simulated scenario on a pseudo-terminal, for ``live
--simulate``, ``demo`` and the panel: the walk simulator's signals become the bytes a Shimmer3
streams, and any client (shimmerlive's own device source included) reads them with the real
protocol."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from shimmerlive.records import Label


def unit_for_scenario(scenario: Any, sample_rate_hz: float) -> Any:
    """The emulated unit a scenario's sensor stands for: its rate and its gyro and wide-range
    accelerometer ranges (so the encoded counts saturate exactly where the sensor clips)."""
    from shimmerlive.device.calibration import GYRO_RANGES_DPS, WR_RANGES_G_AH
    from shimmerlive.device.protocol import sampling_divider
    from shimmerlive.device.unit import default_unit

    unit = default_unit(divider=sampling_divider(sample_rate_hz))
    sensor = scenario.sensor
    unit = unit.with_range("gyro", GYRO_RANGES_DPS.index(int(sensor.gyro_range_dps)))
    return unit.with_range("accel_wr", WR_RANGES_G_AH.index(int(sensor.accel_wr_range_g)))


@dataclass
class EmulatedUnit:
    """An emulated Shimmer3 serving a simulated scenario on a pty."""

    emulator: Any
    label: str
    placement: str
    side: str
    duration_s: float
    truth: dict[str, Any]
    labels: list[Label] = field(default_factory=list)

    @property
    def port(self) -> str:
        return str(self.emulator.port)


@contextlib.contextmanager
def emulated_unit(
    scenario_name: str,
    *,
    speed: float,
    seed: int | None = None,
    faults: str | None = None,
    label: str | None = None,
) -> Iterator[EmulatedUnit]:
    """Simulate ``scenario_name`` and serve it from an emulated unit for the ``with`` block."""
    from shimmerlive.device.emulator import EmulatedShimmer, Signals
    from shimmerlive.sim import load_scenario, simulate
    from shimmerlive.sim.truth import walk_labels

    scenario = load_scenario(scenario_name)
    res = simulate(scenario, seed=seed)
    truth = res.truth.to_json()
    unit = unit_for_scenario(scenario, res.sample_rate_hz)
    emulator = EmulatedShimmer(
        unit, Signals(res.sample_rate_hz, res.channels), speed=speed, faults=faults
    )
    emulator.start()
    labels = walk_labels(truth)
    try:
        yield EmulatedUnit(
            emulator=emulator,
            label=label or scenario.sensor.side or "device",
            placement=scenario.sensor.placement,
            side=scenario.sensor.side,
            duration_s=(len(res.t_s) - 1) / res.sample_rate_hz,
            truth=truth,
            labels=labels,
        )
    finally:
        emulator.stop()
