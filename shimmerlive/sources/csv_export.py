"""Per-sample calibrated CSV of any source (``shimmerlive export FILE -o OUT.csv``).

Layout (docs/interfaces.md)::

    device,time_s,Accel_LN_X,Accel_LN_Y,Accel_LN_Z,…,Gyro_X,…,Mag_X,…,Battery,<other channels>
    ,s,m/s²,m/s²,m/s²,…,deg/s,…,gauss,…,mV,…
    right,0.000000000,-1.78962631814744,…

One row per sample, devices interleaved in the order the source yields them; a channel a device
does not have is an empty cell. The accelerometer of a device read from another make's CSV file
is ``Acc_X``, ``Acc_Y``, ``Acc_Z``, so that the file reads back as that device's. When the
source knows the devices' placement, a last text column ``placement`` (``ankle``/``foot``)
holds it. ``time_s`` is the device time from its first
sample; with two or more units whose samples carry host receive times (a recording), every
unit's time is on the first unit's clock, from the earliest sample of any unit
(:func:`common_time`), as the report's two-unit figures put them. Numbers have 15 significant
digits. The generic CSV reader reads this file back (the
``device`` column splits the rows per device).
"""

from __future__ import annotations

import csv
import errno
import io
import logging
import os
from collections.abc import Callable, Iterator
from typing import IO

import numpy as np

from shimmerlive.errors import OutputError
from shimmerlive.records import CHANNEL_UNITS, LinkGap, SampleBlock, samples_are_points
from shimmerlive.sources.base import Source, SourceItem

logger = logging.getLogger(__name__)

STANDARD_COLUMNS = {
    "accel_ln": ("Accel_LN_X", "Accel_LN_Y", "Accel_LN_Z"),
    "accel_wr": ("Accel_WR_X", "Accel_WR_Y", "Accel_WR_Z"),
    "gyro": ("Gyro_X", "Gyro_Y", "Gyro_Z"),
    "mag": ("Mag_X", "Mag_Y", "Mag_Z"),
    "battery": ("Battery",),
}
#: the accelerometer's columns for a device that is not a Shimmer3 (see write_calibrated_csv)
GENERIC_ACC = ("Acc_X", "Acc_Y", "Acc_Z")
VALUE_FORMAT = "%.15g"
TIME_FORMAT = "%.9f"


def column_names(channel: str, width: int) -> tuple[str, ...]:
    """CSV column names of a channel: Consensys-style for the standard ones, the channel name
    (with ``_X``/``_Y``/``_Z`` for other 3-axis channels) otherwise."""
    if channel in STANDARD_COLUMNS and len(STANDARD_COLUMNS[channel]) == width:
        return STANDARD_COLUMNS[channel]
    if width == 1:
        return (channel,)
    if width == 3:
        return tuple(f"{channel}_{a}" for a in "XYZ")
    return tuple(f"{channel}_{i}" for i in range(width))


def _width(values: np.ndarray) -> int:
    return 1 if values.ndim == 1 else int(values.shape[1])


def write_calibrated_csv(
    source: Source,
    out: str | os.PathLike[str] | IO[str],
    *,
    on_samples: Callable[[int], None] | None = None,
    output_name: str | None = None,
) -> dict[str, int]:
    """Write every sample of ``source`` to ``out``; returns samples written per device.
    ``output_name``: the output's name in errors (``out`` may be the open file of a part file).

    The columns are those of the first block of each device (the source is read ahead until
    every device has delivered one); channels that appear only later are reported in
    ``source.warnings`` and left out. ``on_samples`` gets the running total (progress).
    """
    items: Iterator[SourceItem] = iter(source.items())
    ahead: list[SampleBlock] = []
    expected = {d.device for d in source.devices}
    seen: set[str] = set()
    channels: dict[str, tuple[int, str]] = {}  # name → (width, unit)
    for item in items:
        if not isinstance(item, SampleBlock):
            continue
        ahead.append(item)
        if item.device not in seen:
            seen.add(item.device)
            for name, values in item.channels.items():
                if name not in channels:
                    unit = item.units.get(name, CHANNEL_UNITS.get(name, ""))
                    channels[name] = (_width(np.asarray(values)), unit)
        if expected and expected <= seen:
            break
    order = [c for c in STANDARD_COLUMNS if c in channels] + [
        c for c in channels if c not in STANDARD_COLUMNS
    ]
    names: list[str] = ["device", "time_s"]
    units: list[str] = ["", "s"]
    # another device's accelerometer (a generic CSV's) keeps a generic name, so the file reads
    # back as that device's, not as a Shimmer3's (whose samples the analysis takes as points)
    generic = any(not samples_are_points(d) for d in source.devices)
    for c in order:
        width, unit = channels[c]
        cols = (
            GENERIC_ACC if (generic and c == "accel_ln" and width == 3) else column_names(c, width)
        )
        names += cols
        units += [unit] * len(cols)
    # where each sensor sat (the analysis depends on it), when the source knows
    placements = {d.device: d.placement for d in source.devices if d.placement}
    if placements:
        names.append("placement")
        units.append("")
    when = common_time(source) if len(source.devices) > 1 else None

    close = False
    if isinstance(out, str | os.PathLike):
        try:
            f: IO[str] = open(out, "w", newline="", encoding="utf-8")  # noqa: SIM115
        except OSError as exc:
            raise OutputError(f"cannot write {output_name or out}: {_reason(exc)}") from None
        close = True
    else:
        f = out
    counts: dict[str, int] = {}
    late: set[tuple[str, str]] = set()
    total = 0
    try:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(names)
        w.writerow(units)

        def emit(block: SampleBlock) -> None:
            nonlocal total
            n = len(block)
            if n == 0:
                return
            fields: list[str] = [_literal(block.device), TIME_FORMAT]
            t = np.asarray(block.t_s, dtype=np.float64) if when is None else when(block)
            arrays: list[np.ndarray] = [t.reshape(n, 1)]
            for c in order:
                width, _ = channels[c]
                v = block.channels.get(c)
                if v is None or _width(np.asarray(v)) != width:
                    fields += [""] * width
                    continue
                fields += [VALUE_FORMAT] * width
                arrays.append(np.asarray(v, dtype=np.float64).reshape(n, width))
            if placements:
                fields.append(_literal(placements.get(block.device, "")))
            for c in block.channels:
                if c not in channels and (block.device, c) not in late:
                    late.add((block.device, c))
                    source.warnings.append(
                        f"{source.path}: {block.device}: channel {c} first appears at "
                        f"{block.t_s[0]:.3f} s; not in the CSV columns"
                    )
            fmt = ",".join(fields)
            rows = np.concatenate(arrays, axis=1).tolist()
            buf = io.StringIO()
            for row in rows:
                buf.write(fmt % tuple(row))
                buf.write("\n")
            f.write(buf.getvalue())
            counts[block.device] = counts.get(block.device, 0) + n
            total += n
            if on_samples is not None:
                on_samples(total)

        for block in ahead:
            emit(block)
        for item in items:
            if isinstance(item, SampleBlock):
                emit(item)
    except OSError as exc:
        where = output_name or str(getattr(f, "name", out))
        raise OutputError(f"cannot write {where}: {_reason(exc)}") from None
    finally:
        if close:
            f.close()
    return counts


def common_time(source: Source) -> Callable[[SampleBlock], np.ndarray] | None:
    """For a source of two or more units: each block's times on one time base, the first
    unit's clock from the earliest sample of any unit. Each unit's clock is put on the host's
    by the line fitted through its samples' host receive times (offset per stretch between
    link gaps, and drift: the report's ``clock``), then onto the first unit's. Without host
    times for every unit, ``None``: the units' times are taken to share one base, as the
    analysis takes them (a file's own time column).

    Two units whose exports each started at 0 put the left foot's strides 16 ms to seconds
    away from the right's, and every figure made from both (step times, double support) was
    off by it, with no word. The source is read once more for the fit (its warnings are not
    repeated)."""
    from shimmerlive.pipeline.bilateral import ClockMap

    clock = ClockMap()
    first: dict[str, float] = {}
    kept = len(source.warnings)
    for item in source.items():
        if isinstance(item, SampleBlock) and len(item):
            clock.add(item)
            first.setdefault(item.device, float(item.t_s[0]))
        elif isinstance(item, LinkGap) and item.kind == "link":
            clock.new_stretch(item.device)  # as the analysis fits it (pipeline/run.py)
    del source.warnings[kept:]  # the export's own pass gives them again
    devices = [d.device for d in source.devices if d.device in first]
    if len(devices) < 2:
        return None
    if not all(clock.known(d) for d in devices):
        return None  # the units' times are taken to share one base, as the analysis does
    ref = devices[0]
    origin = min(float(clock.onto(ref, d, np.array([first[d]]))[0]) for d in devices)

    def when(block: SampleBlock) -> np.ndarray:
        return clock.onto(ref, block.device, np.asarray(block.t_s, dtype=np.float64)) - origin

    return when


def _reason(exc: OSError) -> str:
    """The system's words, with the fix for a full disk."""
    full = exc.errno == errno.ENOSPC
    return f"{exc.strerror or exc}" + (" (free some disk space or write elsewhere)" if full else "")


def _literal(text: str) -> str:
    """A CSV field for a fixed text, escaped for %-formatting."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="").writerow([text])
    return buf.getvalue().replace("%", "%%")
