"""A BIDS-motion recording (``*_motion.tsv`` with its ``*_channels.tsv`` and ``*_motion.json``)
as a :class:`~shimmerlive.sources.base.Source`: what ``export --format bids-motion`` writes, and
the IMU recordings others share in that standard (docs/bids.md, "Reading BIDS-motion").

The ``*_channels.tsv`` rows name the ``*_motion.tsv`` columns (no header row there): their
``type`` (``ACCEL``, ``GYRO``, ``MAGN``, ``LATENCY``, ``MISC``), ``component`` (x, y, z),
``units`` and ``tracked_point`` (one recording device may track several points: each is one
unit here). ``*_motion.json`` gives the ``SamplingFrequency``, which times the rows when there
is no ``LATENCY`` column. Each tracked point's columns are read by the generic CSV reader
(:mod:`~shimmerlive.sources.generic_csv`), so its checks hold here too (time going back,
repeated times merged, empty values, units, clipping levels); its messages give the line of
``*_motion.tsv``.
"""

from __future__ import annotations

import heapq
import json
import logging
import math
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass, field, replace

from shimmerlive.cockpit.protocol import free_label
from shimmerlive.errors import InputError, UsageError
from shimmerlive.records import DeviceInfo, Label, cadence_in_text
from shimmerlive.sources.base import InputOptions, SourceItem, item_time
from shimmerlive.sources.generic_csv import (
    DeviceArrays,
    classify,
    interleave_blocks,
    read_generic_text,
    read_text,
    side_from_name,
    total_of,
)

logger = logging.getLogger(__name__)

SUFFIX = "_motion.tsv"
#: a channel type → the generic reader's sensor (ANGVEL: the angular velocity, a gyroscope)
_SENSORS = {"ACCEL": "acc", "GYRO": "gyro", "ANGVEL": "gyro", "MAGN": "mag"}
#: per channel type, the unit spellings (CMIXF-12 and common ones; spaces and case dropped)
#: → the generic reader's
_UNITS: dict[str, dict[str, str]] = {
    "ACCEL": {"m/s^2": "m/s2", "m/s2": "m/s2", "m/s²": "m/s2", "ms^-2": "m/s2",
              "ms^-^2": "m/s2", "g": "g", "mg": "mg"},
    "GYRO": {"deg/s": "deg/s", "°/s": "deg/s", "degs^-1": "deg/s", "dps": "deg/s",
             "rad/s": "rad/s", "rads^-1": "rad/s"},
    "MAGN": {"ut": "uT", "µt": "uT", "μt": "uT", "gauss": "gauss", "g": "gauss"},
    "LATENCY": {"s": "s", "ms": "ms"},
    "MISC": {"mv": "mV", "v": "V"},
}  # fmt: skip
_UNITS["ANGVEL"] = _UNITS["GYRO"]
_TRACKSYS = re.compile(r"_tracksys-([A-Za-z0-9]+)")


def is_bids_motion(path: str) -> bool:
    """A ``*_motion.tsv`` file (its sidecars are checked when it is read)."""
    return os.path.basename(path).lower().endswith(SUFFIX)


#: folders of a BIDS dataset that hold no raw recordings of its own to analyse
_NOT_RAW = ("derivatives", "sourcedata", "code")


def recordings_in(folder: str) -> list[str]:
    """The ``*_motion.tsv`` files under ``folder`` (a BIDS dataset, a subject's or a session's
    folder), sorted; linked folders are followed (once each); hidden files and folders (a
    Mac's ``._`` files on a USB drive) and ``derivatives``, ``sourcedata`` and ``code`` are left
    out (BIDS keeps other things there)."""
    found = []
    seen: set[str] = set()
    for top, dirs, names in os.walk(folder, followlinks=True):
        real = os.path.realpath(top)
        if real in seen:  # a link back up the tree, or two links to one folder
            dirs[:] = []
            continue
        seen.add(real)
        dirs[:] = sorted(d for d in dirs if not d.startswith(".") and d not in _NOT_RAW)
        found += [os.path.join(top, n) for n in sorted(names) if is_bids_motion(n) and n[0] != "."]
    return found


def recordings_of(paths: list[str], device: str) -> list[str]:
    """Of a folder's recordings, those of ``device`` by their ``tracksys-`` name (a unit per
    tracking system, as the export writes them); all when none is (their devices may be the
    tracked points inside, which ``--device`` then picks or names)."""
    mine = [
        p for p in paths if (m := _TRACKSYS.search(os.path.basename(p))) and m.group(1) == device
    ]
    return mine or paths


@dataclass(frozen=True)
class _Channel:
    column: int
    name: str
    type: str
    component: str
    units: str
    tracked_point: str
    placement: str


def _sidecar(path: str, suffix: str, what: str) -> str:
    side = path[: -len(SUFFIX)] + suffix
    if not os.path.exists(side):
        raise InputError(
            f"{path}: a BIDS-motion file needs its {os.path.basename(side)} beside it ({what}); "
            "it is missing"
        )
    return side


def _read_channels(path: str) -> list[_Channel]:
    side = _sidecar(path, "_channels.tsv", "what each column is")
    lines = [ln for ln in read_text(side).splitlines() if ln.strip()]
    if not lines:
        raise InputError(f"{side}: empty file; it must name the columns of {path}")
    head = [c.strip().lower() for c in lines[0].split("\t")]
    for need in ("name", "type", "units"):
        if need not in head:
            raise InputError(
                f"{side}: line 1: no {need!r} column (the header names {', '.join(head)}); "
                "a BIDS channels file has name, component, type, tracked_point and units"
            )

    def cell(row: list[str], key: str) -> str:
        i = head.index(key) if key in head else -1
        value = row[i].strip() if 0 <= i < len(row) else ""
        return "" if value.lower() == "n/a" else value

    out = []
    for k, line in enumerate(lines[1:]):
        row = line.split("\t")
        out.append(
            _Channel(
                column=k,
                name=cell(row, "name"),
                type=cell(row, "type").upper(),
                component=cell(row, "component").lower(),
                units=cell(row, "units"),
                tracked_point=cell(row, "tracked_point"),
                placement=cell(row, "placement"),
            )
        )
    return out


def _rate(path: str, needed: bool) -> float | None:
    """The sidecar's ``SamplingFrequency`` (``None`` when it gives none, or, unless
    ``needed``, when there is no sidecar: a latency column times the rows)."""
    if not needed and not os.path.exists(path[: -len(SUFFIX)] + "_motion.json"):
        return None
    side = _sidecar(path, "_motion.json", "its SamplingFrequency times the rows")
    try:
        meta = json.loads(read_text(side))
    except json.JSONDecodeError as exc:
        raise InputError(f"{side}: line {exc.lineno}: not valid JSON ({exc.msg})") from None
    rate = meta.get("SamplingFrequency") if isinstance(meta, dict) else None
    if isinstance(rate, int | float) and not isinstance(rate, bool) and math.isfinite(rate):
        return float(rate) if rate > 0 else None
    return None  # "n/a" (irregular sampling): the latency column times the rows


def _unit(ch: _Channel) -> str | None:
    """The generic reader's word for the channel's unit (``None``: not one it reads)."""
    return _UNITS.get(ch.type, {}).get(ch.units.replace(" ", "").lower())


def _unit_error(ch: _Channel, path: str) -> InputError:
    return InputError(
        f"{path}: channel {ch.name} ({ch.type}): unit {ch.units!r} is not one the analysis "
        "reads (ACCEL m/s^2 or g; GYRO deg/s or rad/s; LATENCY s or ms)"
    )


#: the event types of the project's own export that are no session label (docs/bids.md)
_NOT_LABELS = {"initial_contact", "terminal_contact", "link_gap"}


#: the units of the export's label columns a file may give in ``*_events.json``, as factors to
#: steps/min and metres (a stride is two steps)
_LABEL_UNITS = {
    "target_cadence": (
        "steps/min",
        {"steps/min": 1.0, "step/min": 1.0, "1/min": 1.0, "min^-1": 1.0, "ppm": 1.0,
         "steps/minute": 1.0, "strides/min": 2.0, "stride/min": 2.0},
    ),
    "expected_distance": ("m", {"m": 1.0, "cm": 0.01, "mm": 0.001, "km": 1000.0}),
}  # fmt: skip
#: the kinds of label the project knows (a protocol's steps)
_LABEL_KINDS = ("walk", "baseline")


def _label_scales(events_tsv: str, warnings: list[str]) -> dict[str, float | None]:
    """Per label column its factor to the project's unit, from the ``Units`` of the
    ``*_events.json`` beside ``events_tsv`` (none: the export's own units); ``None`` for a
    unit it cannot convert (the column is not read, with a warning)."""
    scales: dict[str, float | None] = dict.fromkeys(_LABEL_UNITS, 1.0)
    sidecar = events_tsv[: -len(".tsv")] + ".json"
    try:
        with open(sidecar, encoding="utf-8") as f:
            described = json.load(f)
    except (OSError, ValueError):
        return scales  # none, or unreadable: the columns in the export's own units
    for column, (unit, known) in _LABEL_UNITS.items():
        entry = described.get(column) if isinstance(described, dict) else None
        given = entry.get("Units") if isinstance(entry, dict) else None
        if not isinstance(given, str):
            continue
        factor = known.get(given.strip().lower().replace(" ", ""))
        scales[column] = factor
        if factor is None:
            warnings.append(
                f"{sidecar}: {column} is in {given!r}, which is not read (give it in {unit}): "
                "the walks have no such value from the events"
            )
    return scales


def _number(cell: str) -> float | None:
    """A positive finite number of an events.tsv cell, else None (n/a, empty, anything else)."""
    try:
        value = float(cell)
    except ValueError:
        return None
    return value if math.isfinite(value) and value > 0 else None


def _labels(path: str, warnings: list[str]) -> list[Label]:
    """The session labels of ``*_events.tsv`` (when there is one): the project's own ``label``
    rows (their text in ``value``; their kind, target cadence and expected distance from the
    columns the export writes), and any other event with a duration (``walk``, ``standing``:
    its ``trial_type``, with its ``value`` when it has one). A cell that is no positive number
    is said once per column; a kind other than ``walk`` or ``baseline`` is a free label."""
    stem = path[: -len(SUFFIX)]
    # the recording's own events, else those of the task (the same name without the
    # tracking system, acquisition and run entities: events shared by every tracking system)
    general = os.path.join(
        os.path.dirname(stem),
        re.sub(r"_(tracksys|acq|run)-[A-Za-z0-9]+", "", os.path.basename(stem)),
    )
    side = next(
        (s for s in (stem + "_events.tsv", general + "_events.tsv") if os.path.exists(s)), ""
    )
    if not side:
        return []
    lines = [ln for ln in read_text(side).splitlines() if ln.strip()]
    head = [c.strip().lower() for c in lines[0].split("\t")] if lines else []
    if "onset" not in head or "duration" not in head:
        return []
    scales = _label_scales(side, warnings)
    unusable: dict[str, tuple[int, str]] = {}

    def value_of(row: dict[str, str], column: str, line_no: int) -> float | None:
        cell = row.get(column, "n/a")
        scale = scales[column]
        if cell.lower() in ("n/a", "") or scale is None:
            return None
        value = _number(cell)
        if value is None:
            unusable.setdefault(column, (line_no, cell))
            return None
        return value * scale

    out = []
    for line_no, line in enumerate(lines[1:], start=2):
        row = dict(zip(head, (c.strip() for c in line.split("\t")), strict=False))
        try:
            onset, duration = float(row["onset"]), float(row.get("duration", "n/a"))
        except ValueError:
            continue  # n/a: no place in time
        kind = row.get("trial_type", "")
        kind = "" if kind.lower() == "n/a" else kind
        value = row.get("value", "n/a")
        value = "" if value.lower() == "n/a" else value
        if kind == "label" and value:
            text = value
        elif kind and kind not in _NOT_LABELS and duration > 0:
            text = f"{kind} {value}".strip()
        else:
            continue
        if not (math.isfinite(onset) and math.isfinite(duration)):
            continue
        label_kind = row.get("label_kind", "n/a").lower()
        if label_kind in ("n/a", ""):  # not said: a baseline by its text, as a typed label
            label_kind = free_label(text, onset).kind
        target = value_of(row, "target_cadence", line_no)
        out.append(
            Label(
                text,
                onset,
                onset + max(duration, 0.0),
                kind=label_kind if label_kind in _LABEL_KINDS else "",
                target_ppm=cadence_in_text(text) if target is None else target,
                expected_distance_m=value_of(row, "expected_distance", line_no),
            )
        )
    for column, (line_no, cell) in unusable.items():
        warnings.append(
            f"{side}: line {line_no}: {column} {cell!r} is not a positive number; that label "
            "(and any other such) has no value from this column"
        )
    return sorted(out, key=lambda lab: lab.start_s)


def _placement(words: str) -> str:
    low = words.lower()
    if any(w in low for w in ("ankle", "shank", "shin")):
        return "ankle"
    return "foot" if any(w in low for w in ("foot", "feet", "heel", "toe", "shoe")) else ""


@dataclass
class BidsMotionSource:
    """One BIDS-motion recording, read into memory at construction (errors surface then)."""

    path: str
    options: InputOptions = field(default_factory=InputOptions)
    format: str = "bids-motion"
    devices: list[DeviceInfo] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    labels: list[Label] = field(default_factory=list)
    _data: list[DeviceArrays] = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        channels = _read_channels(self.path)
        self.labels = _labels(self.path, self.warnings)
        latency = [c for c in channels if c.type == "LATENCY"]
        rate = _rate(self.path, needed=not latency)
        rows = [r.rstrip("\t") for r in read_text(self.path).splitlines()]
        width = len(rows[0].split("\t")) if rows else 0
        if rows and width != len(channels):
            raise InputError(
                f"{self.path}: line 1 has {width} columns and "
                f"{os.path.basename(self.path[: -len(SUFFIX)])}_channels.tsv names "
                f"{len(channels)}; the two files must match"
            )
        for c in latency[:1]:
            if _unit(c) is None:
                raise _unit_error(c, self.path)
        points: dict[str, list[_Channel]] = {}
        for c in channels:
            if not (c.type in _SENSORS or (c.type == "MISC" and c.name.lower() == "battery")):
                continue
            if _unit(c) is None:
                if c.type in ("ACCEL", "GYRO", "ANGVEL"):
                    raise _unit_error(c, self.path)
                self.warnings.append(  # a magnetometer or battery the analysis does without
                    f"{self.path}: channel {c.name} ({c.type}) in {c.units!r}, a unit not read; "
                    "left out"
                )
                continue
            points.setdefault(c.tracked_point, []).append(c)
        usable = {
            p: cs
            for p, cs in points.items()
            if {"ACCEL"} & {c.type for c in cs} and {"GYRO", "ANGVEL"} & {c.type for c in cs}
        }
        for p in points.keys() - usable.keys():
            self.warnings.append(
                f"{self.path}: tracked point {p or '(unnamed)'} has no accelerometer and "
                "gyroscope both; left out"
            )
        points = usable
        if not points:
            raise InputError(
                f"{self.path}: no tracked point with both an ACCEL and a GYRO channel in its "
                "channels.tsv; the analysis needs an accelerometer and a gyroscope"
            )
        options = self.options
        if not latency:
            if rate is None:
                raise InputError(
                    f"{self.path}: no LATENCY column and no SamplingFrequency in its "
                    "motion.json: nothing times the rows; give --rate HZ"
                )
            if options.rate_hz is None:
                options = replace(options, rate_hz=rate)
        elif rate is not None:
            options = replace(options, nominal_rate_hz=rate)
        found = _TRACKSYS.search(os.path.basename(self.path))
        tracksys = found.group(1) if found else os.path.basename(self.path)[: -len(SUFFIX)]
        named = {
            (tracksys if len(points) == 1 or not point else point): (point, chans)
            for point, chans in points.items()
        }
        if options.device:  # the one device to read (it had been ignored: every unit read)
            if options.device not in named:
                raise UsageError(
                    f"{self.path}: --device {options.device} is not one of the devices in the "
                    f"recording ({', '.join(named)})"
                )
            named = {options.device: named[options.device]}
        for label, (point, chans) in named.items():
            self._data.append(self._read_point(rows, label, point, latency[:1], chans, options))
        self.devices = [d.info for d in self._data]

    def _read_point(
        self,
        rows: list[str],
        label: str,
        point: str,
        latency: list[_Channel],
        chans: list[_Channel],
        options: InputOptions,
    ) -> DeviceArrays:
        names, units, columns = [], [], []
        for c in [*latency, *chans]:
            if c.type == "LATENCY":
                name = "time"
            elif c.type == "MISC":
                name = "battery"
            else:
                kind = _SENSORS[c.type]
                own, axis, _ = classify(c.name)  # Accel_LN_X / Accel_WR_X keep their sensor
                component = c.component if c.component in ("x", "y", "z") else ""
                if own and own[:3] == kind[:3] and (not component or axis == component):
                    name = c.name
                else:  # the channels file's component gives the axis
                    name = f"{kind}_{component or c.name[-1:].lower()}"
                if name in names:
                    self.warnings.append(
                        f"{self.path}: {label}: channel {c.name} ({c.type}) is a second one of "
                        "its kind; the first is read"
                    )
                    continue
            names.append(name)
            units.append(_unit(c) or "")
            columns.append(c.column)
        text = "\n".join([",".join(names), ",".join(units)] + [_pick(r, columns) for r in rows])
        shift = 2  # the two rows put above the file's own
        warnings: list[str] = []
        try:
            # its messages name the device as the run does ("right", not the file's stem)
            (arrays,) = read_generic_text(self.path, text, replace(options, device=label), warnings)
        except InputError as exc:
            raise InputError(_unshift(str(exc), self.path, shift)) from None
        self.warnings.extend(_unshift(w, self.path, shift) for w in warnings)
        words = " ".join([point, label, *(c.placement for c in chans)])
        info = replace(
            arrays.info,
            device=label,
            name=label,
            side=side_from_name(point or label) or arrays.info.side,
            placement=_placement(words),
            extra={**arrays.info.extra, "source_format": "bids-motion"},
        )
        return replace(arrays, info=info)

    @property
    def repeated_timestamps(self) -> int:
        return sum(d.repeated_timestamps for d in self._data)

    @property
    def total_samples(self) -> int | None:
        """The samples it will yield (for a progress bar)."""
        return total_of(self._data)

    def items(self) -> Iterator[SourceItem]:
        """The samples, with the labels where they begin."""
        labels: list[SourceItem] = list(self.labels)
        blocks: Iterator[SourceItem] = interleave_blocks(self._data)
        yield from heapq.merge(labels, blocks, key=item_time)


def _pick(row: str, columns: list[int]) -> str:
    cells = row.split("\t")
    out = []
    for i in columns:
        v = cells[i].strip() if i < len(cells) else ""
        # n/a (a missing value) as nan: a row of a tracked point with every value n/a stays a
        # row (empty, it was read as a blank line and refused the file)
        out.append("nan" if v.lower() in ("n/a", "") else v)
    return ",".join(out)


_LINE = re.compile(r"\bline (\d+)")


def _unshift(message: str, path: str, shift: int) -> str:
    """The generic reader's line numbers, of the text with the rows put above the file's, as
    the file's own."""
    return _LINE.sub(lambda m: f"line {max(1, int(m.group(1)) - shift)}", message)


__all__ = ["BidsMotionSource", "is_bids_motion"]
