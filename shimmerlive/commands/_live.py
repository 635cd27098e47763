"""A live session: devices (real or emulated) → acquisition threads → processing thread → sinks.

Shared by ``live`` and ``demo``. The order of things is what keeps data safe: the recorder opens
first and receives every raw byte from the first command on; sinks close last, after the devices
have been told to stop, also on Ctrl-C or when a device is lost for good.
"""

from __future__ import annotations

import contextlib
import logging
import sys
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shimmerlive.algorithms import DeviceResult
from shimmerlive.errors import InputError, UsageError
from shimmerlive.records import Label

logger = logging.getLogger(__name__)


@dataclass
class LiveOutputs:
    record_path: str | None = None
    rrd_path: str | None = None
    report_path: str | None = None
    csv_path: str | None = None
    viewer: bool = False


@dataclass
class EmulatedUnit:
    """An emulated Shimmer3 serving a simulated scenario on a pty, for ``--simulate``."""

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
    scenario_name: str, *, speed: float, seed: int | None = None, faults: str | None = None
) -> Iterator[EmulatedUnit]:
    """Simulate ``scenario_name`` and serve it from an emulated unit for the ``with`` block."""
    from shimmerlive.commands._simulated import unit_for_scenario
    from shimmerlive.device.emulator import EmulatedShimmer, Signals
    from shimmerlive.sim import load_scenario, simulate

    scenario = load_scenario(scenario_name)
    res = simulate(scenario, seed=seed)
    truth = res.truth.to_json()
    unit = unit_for_scenario(scenario, res.sample_rate_hz)
    emulator = EmulatedShimmer(
        unit, Signals(res.sample_rate_hz, res.channels), speed=speed, faults=faults
    )
    emulator.start()
    labels = [Label(w["label"], float(w["start_s"]), float(w["end_s"])) for w in truth["walks"]]
    try:
        yield EmulatedUnit(
            emulator=emulator,
            label=scenario.sensor.side or "device",
            placement=scenario.sensor.placement,
            side=scenario.sensor.side,
            duration_s=(len(res.t_s) - 1) / res.sample_rate_hz,
            truth=truth,
            labels=labels,
        )
    finally:
        emulator.stop()


def parse_port(spec: str, index: int) -> tuple[str, str]:
    """``LABEL=PORT`` or ``PORT`` (labelled ``dev1``, ``dev2`` …)."""
    if "=" in spec:
        label, _, port = spec.partition("=")
        if not label or not port:
            raise UsageError(f"--port {spec!r}: write LABEL=PORT (e.g. right=/dev/rfcomm0) or PORT")
        return label, port
    return f"dev{index + 1}", spec


def _check_parent(path: str | None) -> None:
    if path is not None and not Path(path).resolve().parent.is_dir():
        raise InputError(f"{path}: folder does not exist; create it or choose another path")


def run_live(
    ports: Sequence[tuple[str, str]],
    *,
    outputs: LiveOutputs,
    preset: str = "default",
    rate_hz: float | None = None,
    duration_s: float | None = None,
    labels: Sequence[Label] = (),
    placement: Mapping[str, tuple[str, str]] | None = None,
    truth: Mapping[str, Any] | None = None,
    metadata: Mapping[str, str] | None = None,
) -> list[DeviceResult]:
    """Acquire from every ``(label, port)`` until ``duration_s`` of sensor time, the end of the
    stream, or Ctrl-C; write the outputs; return the per-device results."""
    from shimmerlive.pipeline.live import LiveOutputs as SessionOutputs
    from shimmerlive.pipeline.live import LiveSession
    from shimmerlive.report import build_report, write_report, write_stride_csv

    for p in (outputs.record_path, outputs.rrd_path, outputs.report_path, outputs.csv_path):
        _check_parent(p)
    session = LiveSession(
        ports,
        outputs=SessionOutputs(outputs.record_path, outputs.rrd_path, outputs.viewer),
        preset=preset,
        rate_hz=rate_hz,
        duration_s=duration_s,
        labels=labels,
        placement=placement,
        truth=truth,
        metadata=metadata,
    )
    session.start()
    try:
        while session.poll():
            pass
    except BaseException:
        session.abort()
        raise
    results = session.join()
    if outputs.report_path or outputs.csv_path:
        assert session.processor is not None
        report = build_report(
            source_path=",".join(p for _, p in ports),
            source_format="live",
            preset=preset,
            settings=session.processor.effective_settings,
            results=results,
        )
        if outputs.report_path:
            write_report(outputs.report_path, report)
        if outputs.csv_path:
            write_stride_csv(outputs.csv_path, results, session.labels)
    if session.viewer is not None:
        print("the viewer stays open; close it when done", file=sys.stderr)  # noqa: T201
    return results
