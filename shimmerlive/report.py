"""The analysis report (JSON, schema ``shimmerlive.report/1``) and the per-stride CSV table.

Layout as docs/interfaces.md defines it. The stride and walk objects come from the record
types in :mod:`shimmerlive.records` (their fields, then a stride's derived values such as
``stride_time_s`` and ``stance_percent``), so a new gait parameter is one edit there. Non-finite
numbers (a parameter a preset does not estimate) become ``null`` in JSON and empty cells in CSV.

Writers go through :func:`shimmerlive.files.write_atomically`: the whole file or nothing
under its name.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
from collections.abc import Iterable, Iterator, Mapping, Sequence
from typing import IO, Any

from shimmerlive import __version__
from shimmerlive.algorithms.base import DeviceResult
from shimmerlive.errors import OutputError
from shimmerlive.files import write_atomically
from shimmerlive.records import Label, StancePhase, Stride, Walk, WalkSummary, counted

__all__ = [
    "SCHEMA",
    "STRIDE_CSV_COLUMNS",
    "STRIDE_FIELDS",
    "build_report",
    "stride_dict",
    "walk_dict",
    "walk_summary_dict",
    "walk_table",
    "write_report",
    "write_stride_csv",
]

SCHEMA = "shimmerlive.report/1"

THESIS_WARNING = (
    "preset 'thesis': the seed's Euler-angle integration gives stride lengths, speeds and "
    "distances off by metres (docs/algorithms.md, docs/results.md); read only its step "
    "frequency and stance phases, not its lengths"
)
#: what a report of a preset must say plainly
PRESET_NOTES = {"thesis": (THESIS_WARNING,)}


def _report_fields(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls) if f.metadata.get("report", True))


#: the keys of a stride object, in order: the record's fields, then its derived values
STRIDE_FIELDS: tuple[str, ...] = _report_fields(Stride) + Stride.DERIVED
WALK_FIELDS: tuple[str, ...] = _report_fields(Walk)
#: WalkSummary fields a report walk object gains from its row (the rest repeat the walk)
SUMMARY_WALK_FIELDS = (
    "target_ppm",
    "step_frequency_error_ppm",
    "expected_distance_m",
    "stride_length_sd_m",
    "verdict",
    "reasons",
    "closure_error_m",  # null for a walk cut at either end (the walk's own said 8 m beside it)
    "metronome_ppm",
    "metronome_beats",
    "path_rms_m",  # null without a known path, or for a walk cut at either end
    "path_end_error_m",
)


def _num(x: float | None) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _value(value: Any) -> Any:
    """A record value as plain JSON (floats finite or null, pairs as lists)."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return _num(value)
    if isinstance(value, Mapping):
        return {str(k): _value(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_value(v) for v in value]
    try:
        return _num(float(value))
    except (TypeError, ValueError):
        return str(value)


def _record_dict(record: Any, names: Sequence[str]) -> dict[str, Any]:
    return {name: _value(getattr(record, name)) for name in names}


def stride_dict(s: Stride) -> dict[str, Any]:
    """One stride as its report object."""
    return _record_dict(s, STRIDE_FIELDS)


def walk_dict(
    w: Walk, summary: WalkSummary | None = None, extra: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """One walk as its report object (with its row's target, verdict and reasons when the run
    made one, and ``extra`` objects such as ``variability`` and ``asymmetry``)."""
    d = _record_dict(w, WALK_FIELDS)
    if summary is not None:
        d.update(_record_dict(summary, SUMMARY_WALK_FIELDS))
    if extra:
        d.update({k: _value(v) for k, v in extra.items()})
    return d


def walk_summary_dict(s: WalkSummary) -> dict[str, Any]:
    """One walk's row (the session summary) as a report object."""
    return _record_dict(s, [f.name for f in dataclasses.fields(s)])


def _stance_dict(p: StancePhase) -> dict[str, Any]:
    return {"start_s": _num(p.start_s), "end_s": _num(p.end_s)}


def _device_dict(
    r: DeviceResult,
    summaries: Mapping[tuple[str, int], WalkSummary],
    clipped: Mapping[str, int] | None,
    extra: Mapping[str, Any],
    walk_extras: Mapping[tuple[str, int], Mapping[str, Any]],
) -> dict[str, Any]:
    d: dict[str, Any] = {
        "id": r.device,
        "name": r.name,
        "sample_rate_hz": _num(r.sample_rate_hz),
        "samples": int(r.samples),
        "lost_samples": int(r.lost_samples),
    }
    d.update({k: _value(v) for k, v in extra.items()})
    if clipped is not None:
        d["clipped_samples"] = {k: int(v) for k, v in clipped.items()}
    d.update(
        {
            "stance_phases": [_stance_dict(p) for p in r.stance_phases],
            "strides": [stride_dict(s) for s in r.strides],
            "walks": [
                walk_dict(
                    w, summaries.get((r.device, w.index)), walk_extras.get((r.device, w.index))
                )
                for w in r.walks
            ],
            "trajectory_xy_m": [[_num(t), _num(x), _num(y)] for t, x, y in r.trajectory_xy_m],
        }
    )
    return d


def build_report(
    *,
    source_path: str,
    source_format: str,
    preset: str,
    settings: Mapping[str, Any],
    results: Sequence[DeviceResult],
    stopped_by: str = "end",
    session: Mapping[str, Any] | None = None,
    clipped: Mapping[str, Mapping[str, int]] | None = None,
    walk_summaries: Sequence[WalkSummary] = (),
    extra_devices: Mapping[str, Mapping[str, Any]] | None = None,
    walk_extras: Mapping[tuple[str, int], Mapping[str, Any]] | None = None,
    bilateral: Sequence[Mapping[str, Any]] = (),
) -> dict[str, Any]:
    """The ``shimmerlive.report/1`` object of one run (plain JSON-able values).

    ``stopped_by`` says how the run ended (docs/interfaces.md); ``session`` is the session
    record; ``clipped`` the clipped samples per device and channel; ``walk_summaries`` the
    rows with verdicts; ``extra_devices`` further per-device values (placement, link gaps,
    clock fit, repeated timestamps merged, …); ``walk_extras`` per ``(device, walk)`` objects
    (``variability``, ``asymmetry``); ``bilateral`` the left/right parameters of each pair of
    walks (docs/gait-parameters.md).
    """
    effective = {"preset": preset, **{str(k): _value(v) for k, v in settings.items()}}
    notes = list(PRESET_NOTES.get(preset, ()))
    summaries = {(s.device, s.walk): s for s in walk_summaries}
    extras = extra_devices or {}
    report: dict[str, Any] = {
        "schema": SCHEMA,
        "software": {"name": "shimmerlive", "version": __version__},
        "source": {"path": str(source_path), "format": str(source_format)},
        "stopped_by": stopped_by,
        "settings": effective,
    }
    report["notes"] = list(notes or [])  # always there: a script reads r["notes"]
    if session:
        report["session"] = _value(dict(session))
    report["devices"] = [
        _device_dict(
            r,
            summaries,
            None if clipped is None else clipped.get(r.device, {}),
            extras.get(r.device, {}),
            walk_extras or {},
        )
        for r in results
    ]
    if bilateral:
        report["bilateral"] = [_value(dict(b)) for b in bilateral]
    if walk_summaries:
        verdicts = {"valid": 0, "attention": 0, "invalid": 0}
        for s in walk_summaries:
            verdicts[s.verdict] = verdicts.get(s.verdict, 0) + 1
        report["summary"] = {
            "walks": [walk_summary_dict(s) for s in walk_summaries],
            "verdicts": verdicts,
        }
    return report


def report_text(report: Mapping[str, Any]) -> str:
    """The report as JSON text (UTF-8, indented, no NaN)."""
    return json.dumps(report, indent=2, allow_nan=False, ensure_ascii=False) + "\n"


def write_report(path: str | os.PathLike[str], report: Mapping[str, Any]) -> None:
    """Write ``report`` as JSON, all or nothing (OutputError naming the file on failure)."""
    text = report_text(report)
    try:
        with write_atomically(path) as f:
            f.write(text)
    except OSError as e:
        raise OutputError(f"cannot write the report {os.fspath(path)!r}: {e.strerror}") from e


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


def _stride_columns() -> tuple[str, ...]:
    cols: list[str] = ["device", "walk", "label"]
    pairs = {
        f.name: f.metadata["names"] for f in dataclasses.fields(Stride) if "names" in f.metadata
    }
    for name in STRIDE_FIELDS:
        if name == "walk":
            continue
        cols.extend(pairs.get(name, (name,)))
    return tuple(cols)


#: the stride CSV's columns: device, walk, label, then the report's stride fields (a pair such
#: as ``position_xy_m`` as ``position_x_m``, ``position_y_m``)
STRIDE_CSV_COLUMNS = _stride_columns()


def stride_rows(
    results: Sequence[DeviceResult], labels: Sequence[Label] = ()
) -> Iterator[list[Any]]:
    """The stride CSV's rows (without the header)."""
    for r in results:
        walk_labels = {wk.index: wk.label for wk in r.walks}
        for s in r.strides:
            label = walk_labels.get(s.walk) or _label_at(labels, s.start_s)
            row: list[Any] = [r.device, s.walk, label or f"walk {s.walk + 1}"]
            for name in STRIDE_FIELDS:
                if name == "walk":
                    continue
                value = getattr(s, name)
                if isinstance(value, tuple):
                    row.extend(_cell(v) for v in value)
                else:
                    row.append(_cell(value))
            yield row


def write_stride_rows(f: IO[str], results: Sequence[DeviceResult], labels: Sequence[Label]) -> None:
    w = csv.writer(f)
    w.writerow(STRIDE_CSV_COLUMNS)
    w.writerows(stride_rows(results, labels))


def write_stride_csv(
    path: str | os.PathLike[str], results: Sequence[DeviceResult], labels: Sequence[Label] = ()
) -> None:
    """One row per stride (see :data:`STRIDE_CSV_COLUMNS`); ``label`` is the walk's label, else
    the session label in force at the stride's start, else ``walk N``. All or nothing."""
    try:
        with write_atomically(path) as f:
            write_stride_rows(f, results, labels)
    except OSError as e:
        raise OutputError(f"cannot write the stride table {os.fspath(path)!r}: {e.strerror}") from e


def _fixed(x: float, width: int, decimals: int) -> str:
    """``x`` right-aligned in ``width`` with ``decimals``, ``—`` when not known."""
    return f"{x:>{width}.{decimals}f}" if math.isfinite(x) else f"{'—':>{width}}"


def walk_table(results: Sequence[DeviceResult], summaries: Sequence[WalkSummary] = ()) -> str:
    """One line per walk of every device: label, strides, step frequency, stride length, speed,
    distance and closure error (and the verdict, when the run gave one)."""
    verdicts = {(s.device, s.walk): s for s in summaries}
    dw = max([len("device"), *(len(r.device) for r in results)])
    lw = max([len("walk"), *(len(w.label) for r in results for w in r.walks)])
    header = (
        f"{'device':<{dw}} {'walk':<{lw}} {'strides':>7} {'ppm':>7} {'stride m':>8} "
        f"{'speed m/s':>9} {'dist m':>7} {'closure m':>9}"
    )
    if verdicts:
        header += "  verdict"
    lines = [header, "-" * len(header)]
    for res in results:
        if not res.walks:
            lines.append(f"{res.device:<{dw}} (no walk found in {counted(res.samples, 'sample')})")
        for w in res.walks:
            line = (
                f"{res.device:<{dw}} {w.label:<{lw}} {w.strides:>7d} {w.step_frequency_ppm:>7.2f} "
                f"{w.mean_stride_length_m:>8.3f} {w.mean_stride_velocity_mps:>9.3f} "
                f"{w.distance_m:>7.2f} {_fixed(w.closure_error_m, 9, 2)}"
            )
            summary = verdicts.get((res.device, w.index))
            if summary is not None:
                line += f"  {summary.verdict}"
                if summary.reasons:
                    line += ": " + "; ".join(summary.reasons)
            lines.append(line)
    return "\n".join(lines)


def two_unit_lines(
    bilateral: Sequence[Mapping[str, Any]], *, prefix: str = "both feet, "
) -> list[str]:
    """A line per walk both feet walked: step and support times (the report's ``bilateral``
    ``steps``), or why they are not given; each starts with ``prefix`` and the walk's label
    (under a "Both feet" heading the prefix is left out)."""
    out = []
    said = ""  # a reason said in full once (it was printed whole for each of 9 walks)
    for b in bilateral:
        steps = b.get("steps") or {}
        head = f"{prefix}{b.get('label') or 'walk'}:"
        if steps.get("reason") and steps.get("step_time_lr_s") is None:
            why = "the same reason" if steps["reason"] == said else steps["reason"]
            said = steps["reason"]
            out.append(f"{head} no step or support times ({why})")
            continue

        def num(key: str, fmt: str, unit: str, steps: Mapping[str, Any] = steps) -> str:
            v = steps.get(key)
            return "—" if v is None else f"{format(v, fmt)}{unit}"

        out.append(
            f"{head} step time left→right {num('step_time_lr_s', '.3f', ' s')}, right→left "
            f"{num('step_time_rl_s', '.3f', ' s')}; double support "
            f"{num('double_support_percent', '.1f', ' %')} of the gait cycle "
            f"{num('gait_cycle_s', '.3f', ' s')}; single support left "
            f"{num('single_support_left_percent', '.1f', ' %')}, right "
            f"{num('single_support_right_percent', '.1f', ' %')}"
            # a figure left out ("—") says why when the report does
            + (f" ({steps['reason']})" if steps.get("reason") else "")
        )
    return out
