"""The Markdown documents of the recording: the per-walk table and the unit status (pure)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from shimmerlive.records import SENSOR_WORDS, UnitStatus, Walk, WalkSummary


@dataclass(frozen=True)
class WalkRow:
    """One row of the walk table: a WalkSummary, or an engine Walk before its verdict is known
    (``verdict`` empty)."""

    device: str
    walk: int
    label: str
    strides: int
    step_frequency_ppm: float
    stride_length_mean_m: float
    stride_length_sd_m: float | None
    velocity_mps: float
    distance_m: float
    target_ppm: float | None = None
    expected_distance_m: float | None = None
    verdict: str = ""
    reasons: tuple[str, ...] = ()

    @classmethod
    def from_summary(cls, s: WalkSummary) -> WalkRow:
        return cls(
            s.device, s.walk, s.label, s.strides, s.step_frequency_ppm, s.stride_length_mean_m,
            s.stride_length_sd_m, s.velocity_mps, s.distance_m, s.target_ppm,
            s.expected_distance_m, s.verdict, tuple(s.reasons),
        )  # fmt: skip

    @classmethod
    def from_walk(cls, w: Walk, target_ppm: float | None = None) -> WalkRow:
        return cls(
            w.device, w.index, w.label, w.strides, w.step_frequency_ppm, w.mean_stride_length_m,
            None, w.mean_stride_velocity_mps, w.distance_m, target_ppm,
        )  # fmt: skip


def _num(v: float | None, digits: int) -> str:
    if v is None or not math.isfinite(v):
        return "–"
    return f"{v:.{digits}f}"


def _cell(text: str) -> str:
    return text.replace("|", "/").replace("\n", " ")


def walk_table(rows: Iterable[WalkRow]) -> str:
    """Markdown: one row per walk and unit, in the order the walks ended."""
    lines = [
        "| unit | walk | label | strides | steps/min (target) | stride, m | m/s | distance, m | "
        "verdict |",
        "|---|---:|---|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        target = f" ({_num(r.target_ppm, 0)})" if r.target_ppm is not None else ""
        sd = f" ± {_num(r.stride_length_sd_m, 2)}" if r.stride_length_sd_m is not None else ""
        expected = (
            f" ({_num(r.expected_distance_m, 1)})" if r.expected_distance_m is not None else ""
        )
        verdict = r.verdict or "–"
        if r.reasons:
            verdict += ": " + "; ".join(r.reasons)
        lines.append(
            f"| {_cell(r.device)} | {r.walk + 1} | {_cell(r.label) or '–'} | {r.strides} | "
            f"{_num(r.step_frequency_ppm, 1)}{target} | "
            f"{_num(r.stride_length_mean_m, 2)}{sd} | {_num(r.velocity_mps, 2)} | "
            f"{_num(r.distance_m, 1)}{expected} | {_cell(verdict)} |"
        )
    if len(lines) == 2:
        lines.append("| | | no walk has ended yet | | | | | | |")
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class StatusRow:
    """What the status table shows of one unit."""

    device: str
    packet_rate_hz: float | None = None
    samples: int | None = None
    lost_samples: int | None = None
    reconnects: int | None = None
    battery_mv: float | None = None
    clipped: Mapping[str, int] | None = None

    @classmethod
    def from_status(cls, s: UnitStatus) -> StatusRow:
        return cls(
            s.device, s.packet_rate_hz, s.samples, s.lost_samples, s.reconnects, s.battery_mv,
            dict(s.clipped),
        )  # fmt: skip


def _clipping(clipped: Mapping[str, int] | None) -> str:
    if clipped is None:
        return "–"
    hit = {k: v for k, v in clipped.items() if v}
    if not hit:
        return "none"
    return ", ".join(f"{SENSOR_WORDS.get(k, k)} {v:,}" for k, v in sorted(hit.items()))


def status_table(rows: Iterable[StatusRow]) -> str:
    """Markdown: one row per unit."""
    lines = [
        "| unit | packet rate, Hz | samples | lost | reconnects | battery, V | clipped samples |",
        "|---|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        battery = None if r.battery_mv is None else r.battery_mv / 1000.0
        lines.append(
            f"| {_cell(r.device)} | {_num(r.packet_rate_hz, 1)} | "
            f"{'–' if r.samples is None else r.samples} | "
            f"{'–' if r.lost_samples is None else r.lost_samples} | "
            f"{'–' if r.reconnects is None else r.reconnects} | {_num(battery, 2)} | "
            f"{_clipping(r.clipped)} |"
        )
    return "\n".join(lines) + "\n"
