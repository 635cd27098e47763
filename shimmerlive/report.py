"""The analysis report (JSON, schema ``shimmerlive.report/1``) and the per-stride CSV table.

Layout as docs/interfaces.md defines it; per-stride fields beyond the interface minimum
(``stance_time_s``, ``swing_time_s``, ``cadence_ppm``, ``turning_angle_deg``,
``foot_clearance_m``, ``initial_contact_s``, ``terminal_contact_s``) are added. Non-finite
numbers (a parameter a preset does not estimate) become ``null`` in JSON and empty cells in CSV.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from shimmerlive import __version__
from shimmerlive.algorithms.base import DeviceResult
from shimmerlive.errors import InputError
from shimmerlive.records import Label, StancePhase, Stride, Walk

__all__ = [
    "SCHEMA",
    "STRIDE_FIELDS",
    "build_report",
    "stride_dict",
    "walk_dict",
    "write_report",
    "write_stride_csv",
]

SCHEMA = "shimmerlive.report/1"

STRIDE_FIELDS = (
    "index",
    "walk",
    "start_s",
    "end_s",
    "duration_s",
    "length_m",
    "velocity_mps",
    "heading_deg",
    "position_xy_m",
    "cadence_ppm",
    "stance_time_s",
    "swing_time_s",
    "initial_contact_s",
    "terminal_contact_s",
    "turning_angle_deg",
    "foot_clearance_m",
)


def _num(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _jsonable(value: Any) -> Any:
    """Settings values as plain JSON (non-finite floats → None, tuples → lists)."""
    if isinstance(value, bool) or value is None or isinstance(value, str | int):
        return value
    if isinstance(value, float):
        return _num(value)
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    try:
        return _num(float(value))
    except (TypeError, ValueError):
        return str(value)


def stride_dict(s: Stride) -> dict[str, Any]:
    """One stride as its report object."""
    return {
        "index": s.index,
        "walk": s.walk,
        "start_s": _num(s.start_s),
        "end_s": _num(s.end_s),
        "duration_s": _num(s.duration_s),
        "length_m": _num(s.length_m),
        "velocity_mps": _num(s.velocity_mps),
        "heading_deg": _num(s.heading_deg),
        "position_xy_m": [_num(s.position_xy_m[0]), _num(s.position_xy_m[1])],
        "cadence_ppm": _num(s.cadence_ppm),
        "stance_time_s": _num(s.stance_time_s),
        "swing_time_s": _num(s.swing_time_s),
        "initial_contact_s": _num(s.initial_contact_s),
        "terminal_contact_s": _num(s.terminal_contact_s),
        "turning_angle_deg": _num(s.turning_angle_deg),
        "foot_clearance_m": _num(s.foot_clearance_m),
    }


def walk_dict(w: Walk) -> dict[str, Any]:
    """One walk as its report object."""
    return {
        "index": w.index,
        "label": w.label,
        "start_s": _num(w.start_s),
        "end_s": _num(w.end_s),
        "strides": w.strides,
        "step_frequency_ppm": _num(w.step_frequency_ppm),
        "stride_duration_s": _num(w.stride_duration_s),
        "mean_stride_length_m": _num(w.mean_stride_length_m),
        "mean_stride_velocity_mps": _num(w.mean_stride_velocity_mps),
        "distance_m": _num(w.distance_m),
        "start_xy_m": [_num(w.start_xy_m[0]), _num(w.start_xy_m[1])],
        "end_xy_m": [_num(w.end_xy_m[0]), _num(w.end_xy_m[1])],
        "closure_error_m": _num(w.closure_error_m),
    }


def _stance_dict(p: StancePhase) -> dict[str, Any]:
    return {"start_s": _num(p.start_s), "end_s": _num(p.end_s)}


def _device_dict(r: DeviceResult) -> dict[str, Any]:
    return {
        "id": r.device,
        "name": r.name,
        "sample_rate_hz": _num(r.sample_rate_hz),
        "samples": int(r.samples),
        "lost_samples": int(r.lost_samples),
        "stance_phases": [_stance_dict(p) for p in r.stance_phases],
        "strides": [stride_dict(s) for s in r.strides],
        "walks": [walk_dict(w) for w in r.walks],
        "trajectory_xy_m": [[_num(t), _num(x), _num(y)] for t, x, y in r.trajectory_xy_m],
    }


def build_report(
    *,
    source_path: str,
    source_format: str,
    preset: str,
    settings: Mapping[str, Any],
    results: Sequence[DeviceResult],
) -> dict[str, Any]:
    """The ``shimmerlive.report/1`` object of one analysis (plain JSON-able values)."""
    effective = {"preset": preset, **{str(k): _jsonable(v) for k, v in settings.items()}}
    return {
        "schema": SCHEMA,
        "software": {"name": "shimmerlive", "version": __version__},
        "source": {"path": str(source_path), "format": str(source_format)},
        "settings": effective,
        "devices": [_device_dict(r) for r in results],
    }


def write_report(path: str | os.PathLike[str], report: Mapping[str, Any]) -> None:
    """Write ``report`` as JSON (UTF-8, indented, no NaN: ``allow_nan=False``)."""
    try:
        with open(path, "w", encoding="utf-8") as f:
            json.dump(report, f, indent=2, allow_nan=False, ensure_ascii=False)
            f.write("\n")
    except OSError as e:
        raise InputError(f"cannot write the report {os.fspath(path)!r}: {e.strerror}") from e


def _label_at(labels: Iterable[Label], t_s: float) -> str | None:
    found = None
    for lab in labels:
        end = math.inf if lab.end_s is None else lab.end_s
        if lab.start_s <= t_s <= end:
            found = lab.text
    return found


def _cell(x: Any) -> Any:
    if isinstance(x, float):
        return repr(x) if math.isfinite(x) else ""
    if x is None:
        return ""
    return x


def write_stride_csv(
    path: str | os.PathLike[str], results: Sequence[DeviceResult], labels: Sequence[Label] = ()
) -> None:
    """One row per stride: ``device, walk, label``, then the report's stride fields
    (``position_xy_m`` as ``position_x_m, position_y_m``). ``label`` is the walk's label, else
    the session label in force at the stride's start, else ``walk N``."""
    header = ["device", "walk", "label"]
    for name in STRIDE_FIELDS:
        if name == "walk":
            continue
        if name == "position_xy_m":
            header += ["position_x_m", "position_y_m"]
        else:
            header.append(name)
    try:
        with open(path, "w", encoding="utf-8", newline="") as f:
            w = csv.writer(f)
            w.writerow(header)
            for r in results:
                walk_labels = {wk.index: wk.label for wk in r.walks}
                for s in r.strides:
                    d = stride_dict(s)
                    label = walk_labels.get(s.walk) or _label_at(labels, s.start_s)
                    row: list[Any] = [r.device, s.walk, label or f"walk {s.walk + 1}"]
                    for name in STRIDE_FIELDS:
                        if name == "walk":
                            continue
                        if name == "position_xy_m":
                            row += [_cell(s.position_xy_m[0]), _cell(s.position_xy_m[1])]
                        elif name in ("index",):
                            row.append(d[name])
                        else:
                            row.append(_cell(getattr(s, name)))
                    w.writerow(row)
    except OSError as e:
        raise InputError(f"cannot write the stride table {os.fspath(path)!r}: {e.strerror}") from e
