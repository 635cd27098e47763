"""Generic CSV input: any lab's table of accelerometer / gyroscope / magnetometer columns.

Columns are chosen by the input options (``--csv-time``, ``--csv-acc X,Y,Z``, ``--csv-gyro``,
``--csv-mag``) or, when those are absent, by common names: ``acc_x``/``accel_x``/``ax``/
``Accel_LN_X``…, ``gyr_x``/``gyro_x``/``gx``…, ``mag_x``/``mx``…, time as ``time``/``t``/
``time_s``/``timestamp`` (seconds) or ``time_ms``/``timestamp_ms`` (milliseconds).
A unit in the name (``acc_x [g]``, ``gyro_x_rad/s``) or in a units row under the names
overrides ``--acc-unit`` / ``--gyro-unit``. Values are converted to m/s² and deg/s.

Layouts understood: one header row; a names row followed by a units row (e.g. the project's
own ``export`` CSV); two header rows with a group row above the names (e.g. gaitmap's
``sensor`` / ``axis`` header: each group becomes its own device); a ``device`` column (rows
split per device). Delimiters ``,`` ``;`` tab; a trailing delimiter on every line is ignored.
Time is the time column minus its first value, or ``i / --rate``; irregular (jittered)
timestamps are kept as they are (``--resample`` puts them on a grid), and a time that skips
samples numbers them as lost (:func:`skipped_samples`); a row with the same time
as the row before is merged with it (their mean; counted in ``repeated_timestamps`` and one
warning); a time that goes back is an error naming its line. Readings no IMU gives (beyond
:data:`MAX_ABS`, e.g. 1e308 m/s²) and rates outside 5 Hz – 100 kHz are refused (a time
column in milliseconds read as seconds is named as such).
Each IMU channel's clip levels go in ``extra["clip_levels"]`` (``Accel_LN`` columns at the
Shimmer3's ±2 g; any other channel where its data show flat tops; see
:mod:`shimmerlive.algorithms.saturation`), so its clipping is counted like a unit's.

The text helpers here (:func:`read_text`, :func:`split_rows`, :func:`parse_numeric_rows`,
:func:`blocks_from_arrays`) are shared with the Consensys reader.
"""

from __future__ import annotations

import contextlib
import csv
import gc
import itertools
import logging
import math
import os
import re
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from shimmerlive.algorithms.saturation import EXTRA_KEY as CLIP_LEVELS_KEY
from shimmerlive.algorithms.saturation import channel_levels, encode_levels
from shimmerlive.errors import InputError, UsageError
from shimmerlive.records import (
    BRIDGED_GAP_S,
    CHANNEL_UNITS,
    PEAKS_KEY,
    DeviceInfo,
    FloatArray,
    IntArray,
    LinkGap,
    SampleBlock,
    counted,
    encode_peaks,
)
from shimmerlive.sources.base import InputOptions, SourceItem
from shimmerlive.sources.resample import BLOCK_SAMPLES, estimate_rate_hz

logger = logging.getLogger(__name__)

G_MPS2 = 9.80665
RAD_TO_DEG = 180.0 / math.pi
MAX_HEADER_ROWS = 4
#: lines before the header (comments, a logger's notes) looked through for the first data row
MAX_PREAMBLE_ROWS = 64
#: the largest readings any IMU gives (larger ones are corrupt or in the wrong unit)
MAX_ABS = {"accel_ln": 2000.0, "accel_wr": 2000.0, "gyro": 50000.0, "mag": 1000.0}
MAX_ABS_UNIT = {"accel_ln": "m/s²", "accel_wr": "m/s²", "gyro": "deg/s", "mag": "gauss"}
#: sample rates a file can have (a rate outside is a wrong --rate or a wrong time unit)
MIN_RATE_HZ, MAX_RATE_HZ = 5.0, 100_000.0  # below 5 Hz no gait; ms read as s

# ---------------------------------------------------------------------------------------------
# shared text helpers


def read_text(path: str) -> str:
    """The file's text (UTF-8, BOM stripped; Latin-1 fallback). Binary files raise InputError."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if b"\x00" in data[:4096]:
        raise InputError(f"{path}: binary data at the start, not a CSV text file")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def sniff_delimiter(lines: Sequence[str]) -> str:
    """The most consistent of ``,`` ``;`` tab over the first lines (``,`` when unclear).

    A delimiter found the same number of times on every line wins first (the one with the
    most fields): in ``t;acc_x`` over ``0,01;9,81`` the decimal commas outnumber the
    semicolons on the data rows, but only the semicolons are on the header too."""
    best, best_score = ",", -1.0
    sample = [ln for ln in lines[:20] if ln.strip()]
    steady = [
        (counts[0], delim)
        for delim in (",", ";", "\t")
        for counts in [[ln.count(delim) for ln in sample]]
        if counts and counts[0] > 0 and len(set(counts)) == 1
    ]
    if steady:
        return max(steady)[1]
    for delim in (",", ";", "\t"):
        counts = [ln.count(delim) for ln in sample]
        if not counts or max(counts) == 0:
            continue
        # many fields, consistent counts
        common = max(set(counts), key=counts.count)
        score = common * counts.count(common) / len(counts)
        if score > best_score:
            best, best_score = delim, score
    return best


@contextlib.contextmanager
def _gc_paused() -> Iterator[None]:
    """Pause the cyclic garbage collector while millions of small strings are made (it would
    rescan them again and again; nothing here creates cycles)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def split_rows(lines: Sequence[str], delimiter: str) -> list[list[str]]:
    """Rows of cells (quotes handled by :mod:`csv`), one per input line."""
    with _gc_paused():
        return _split_rows(lines, delimiter)


def _split_rows(lines: Sequence[str], delimiter: str) -> list[list[str]]:
    if not any('"' in ln for ln in lines):  # no quoting: a plain split is much faster
        return [ln.split(delimiter) for ln in lines]
    rows = list(csv.reader(lines, delimiter=delimiter))
    if len(rows) != len(lines):  # a quoted field spanning lines: keep one row per line
        rows = [next(csv.reader([ln], delimiter=delimiter), []) for ln in lines]
    return rows


def strip_trailing_empty(rows: list[list[str]]) -> None:
    """Drop the empty last cell left by a trailing delimiter (in place), on every row that has
    one."""
    for row in rows:
        if row and row[-1].strip() == "":
            row.pop()


def to_float(cell: str, decimal_comma: bool) -> float:
    """A cell as a number (empty: NaN); with ``decimal_comma`` ``0,01`` is 0.01."""
    s = cell.strip()
    if not s:
        return math.nan
    try:
        return float(s)
    except ValueError:
        if decimal_comma and "," in s:
            return float(s.replace(",", "."))
        raise


def is_numeric_row(row: Sequence[str], decimal_comma: bool = False) -> bool:
    """True when every non-empty cell is a number (and at least one is)."""
    seen = False
    for cell in row:
        if not cell.strip():
            continue
        try:
            to_float(cell, decimal_comma)
        except ValueError:
            return False
        seen = True
    return seen


def parse_numeric_rows(
    rows: Sequence[Sequence[str]],
    *,
    first_line: int,
    ncols: int,
    path: str,
    warnings: list[str],
    columns: Sequence[int] | None = None,
    names: Sequence[str] | None = None,
    decimal_comma: bool = False,
) -> FloatArray:
    """Parse data rows into an (N, len(columns)) float array (empty cells → NaN).

    ``first_line`` is the 1-based line number of ``rows[0]``. A short or unparsable **last**
    row is taken as a truncated file: it is dropped with a warning. Anywhere else it is an
    :class:`InputError` naming the line.
    """
    cols = list(columns) if columns is not None else list(range(ncols))
    with _gc_paused():
        fast = _parse_fast(rows, ncols, cols)
    if fast is not None:
        return fast
    out = np.empty((len(rows), len(cols)), dtype=np.float64)
    n = 0
    last = len(rows) - 1
    while last >= 0 and not any(c.strip() for c in rows[last]):
        last -= 1
    for i in range(last + 1):
        row = rows[i]
        line = first_line + i
        if not any(c.strip() for c in row):
            raise InputError(f"{path}: line {line}: empty line inside the data")
        problem = ""
        if len(row) < ncols:
            problem = f"{len(row)} fields, expected {ncols}"
        elif len(row) > ncols:
            problem = f"{len(row)} fields, expected {ncols} (mislabelled columns?)"
        else:
            try:
                out[n] = [to_float(row[j], decimal_comma) for j in cols]
            except ValueError:
                bad = next(j for j in cols if not _cell_ok(row[j], decimal_comma))
                col_name = names[cols.index(bad)] if names else f"column {bad + 1}"
                problem = f"{col_name} is not a number ({row[bad].strip()[:30]!r})"
        if problem:
            if i == last:
                warnings.append(
                    f"{path}: line {line}: {problem}; file looks truncated, read the "
                    f"{n} rows before it"
                )
                break
            raise InputError(f"{path}: line {line}: {problem}")
        n += 1
    return out[:n]


def _parse_fast(rows: Sequence[Sequence[str]], ncols: int, cols: list[int]) -> FloatArray | None:
    """All rows complete and every cell a plain number: numpy parses them at once."""
    if not rows or any(len(r) != ncols for r in rows):
        return None
    try:
        if cols == list(range(ncols)):
            return np.array(rows, dtype=np.float64).reshape(len(rows), ncols)
        return np.array([[r[j] for j in cols] for r in rows], dtype=np.float64).reshape(
            len(rows), len(cols)
        )
    except ValueError:  # empty cells, text, decimal commas: the careful path
        return None


def _cell_ok(cell: str, decimal_comma: bool) -> bool:
    try:
        to_float(cell, decimal_comma)
    except ValueError:
        return False
    return True


def blocks_from_arrays(
    device: str,
    t_s: FloatArray,
    channels: Mapping[str, FloatArray],
    units: Mapping[str, str],
    *,
    block_samples: int = BLOCK_SAMPLES,
    seq: IntArray | None = None,
) -> Iterator[SampleBlock | LinkGap]:
    """Cut whole-file arrays into :class:`SampleBlock` s of at most ``block_samples``
    (``seq`` defaults to 0, 1, …).

    Where ``seq`` skips samples over more than :data:`~shimmerlive.records.BRIDGED_GAP_S` (the
    file has no rows there: a logger that lost its link), the blocks end at the hole and a
    :class:`~shimmerlive.records.LinkGap` follows, as a live unit's link gap: the walk it cuts
    gets no closure. (The samples were counted as lost, but a walk whose end a 10 s hole cut
    off was given a closure of 6.8 m.)"""
    n = len(t_s)
    if seq is None:
        seq = np.arange(n, dtype=np.int64)
    holes = _long_holes(t_s, seq)
    for a, b in itertools.pairwise([0, *holes, n]):
        if a > 0:
            lost = int(seq[a] - seq[a - 1] - 1)
            span = float(t_s[a] - t_s[a - 1])
            yield LinkGap(device, float(t_s[a - 1]), float(t_s[a]), lost,
                          f"no samples in the file for {span:.3g} s")  # fmt: skip
        for start in range(a, b, block_samples):
            stop = min(start + block_samples, b)
            yield SampleBlock(
                device=device,
                t_s=t_s[start:stop],
                seq=seq[start:stop],
                channels={k: v[start:stop] for k, v in channels.items()},
                units=dict(units),
            )


def _long_holes(t_s: FloatArray, seq: IntArray) -> list[int]:
    """The indices of the samples after each hole of lost samples over ``BRIDGED_GAP_S``."""
    if len(seq) < 2:
        return []
    jump = np.diff(seq) > 1
    if not jump.any():
        return []
    long = jump & (np.diff(t_s) > BRIDGED_GAP_S)
    return [int(k) + 1 for k in np.flatnonzero(long)]


#: the words of a name (split at anything not a letter or digit, at letters/digits and at
#: camel case: ``1-1_lf`` → 1, 1, lf; ``RFoot`` → R, Foot; ``leftAnkle`` → left, Ankle)
_NAME_WORDS = re.compile(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|[0-9]+")
#: a word that is a side: ``left``/``right``, ``l``/``r``, ``lf``/``rf`` (left/right foot, as
#: the IPOL gait data set's ``1-1_lf.txt``; its ``lb`` is the lower back, no side)
_SIDE_WORDS = {"left": "left", "l": "left", "lf": "left", "right": "right", "r": "right",
               "rf": "right"}  # fmt: skip
#: what a side may be joined to in one word (``leftfoot``, ``ankleright``)
_LIMB_WORDS = ("foot", "feet", "ankle", "shank", "shin", "leg", "heel", "toe", "shoe", "knee",
               "thigh", "hip", "wrist", "arm", "hand", "side", "sensor", "imu", "unit")  # fmt: skip


def side_from_name(name: str) -> str:
    """``"left"`` / ``"right"`` when the name says so, else ``""`` (also when it names both).

    A side is a word of the name (:data:`_SIDE_WORDS`: ``Left``, ``left_ankle``, ``L``,
    ``1-1_lf``, ``RFoot``, ``IMU-R``) or ``left``/``right`` joined to a limb (``leftfoot``,
    ``footright``); inside an ordinary word it is none (``bright``, ``upright``,
    ``copyright``, ``leftover``, ``cleft``, ``self``, ``drift``)."""
    sides = set()
    for word in _NAME_WORDS.findall(name):
        low = word.lower()
        side = _SIDE_WORDS.get(low)
        if side is None:
            for s in ("left", "right"):
                rest = low.removeprefix(s) if low.startswith(s) else low.removesuffix(s)
                if rest != low and rest in _LIMB_WORDS:
                    side = s
        if side:
            sides.add(side)
    return sides.pop() if len(sides) == 1 else ""


# ---------------------------------------------------------------------------------------------
# column recognition

_ACC_UNITS = {
    "g": "g",
    "mg": "mg",
    "m/s2": "m/s2",
    "m/s^2": "m/s2",
    "m/s²": "m/s2",
    "m/(s^2)": "m/s2",
    "m/(sec^2)": "m/s2",
    "m/sec^2": "m/s2",
    "ms2": "m/s2",
    "ms^-2": "m/s2",
    "m_s2": "m/s2",
    "mps2": "m/s2",
    "m/s/s": "m/s2",
}
_GYRO_UNITS = {
    "deg/s": "deg/s",
    "dps": "deg/s",
    "degs": "deg/s",
    "deg_s": "deg/s",
    "°/s": "deg/s",
    "deg/sec": "deg/s",
    "rad/s": "rad/s",
    "rads": "rad/s",
    "rad_s": "rad/s",
    "rps": "rad/s",
    "rad/sec": "rad/s",
}
_TIME_UNITS = {
    "s": 1.0,
    "sec": 1.0,
    "secs": 1.0,
    "seconds": 1.0,
    "second": 1.0,
    "ms": 1e-3,
    "msec": 1e-3,
    "msecs": 1e-3,
    "millis": 1e-3,
    "millisecond": 1e-3,
    "milliseconds": 1e-3,
    "us": 1e-6,
    "usec": 1e-6,
    "µs": 1e-6,  # micro sign
    "μs": 1e-6,  # Greek mu
    "microseconds": 1e-6,
    "ns": 1e-9,
}
_OTHER_UNITS = {
    "gauss",
    "ga",
    "ut",
    "µt",
    "mv",
    "v",
    "local_flux",
    "no_units",
    "nounits",
    "mvolts",
    "mt",
    "local",
    "kpa",
    "degrees celsius",
    "us",
    "kohms",
    "%",
    "m",
    "mm",
}
_MAG_UNITS = {"gauss": 1.0, "ga": 1.0, "local_flux": 1.0, "ut": 0.01, "µt": 0.01}
_BATTERY_NAMES = {"battery", "battery_mv", "vbatt", "vsensebatt", "battery_voltage"}
KNOWN_UNITS = set(_ACC_UNITS) | set(_GYRO_UNITS) | set(_TIME_UNITS) | _OTHER_UNITS

_ACC_BASES = {"acc", "accel", "accelerometer", "acceleration", "a", "accl", "la"}
_ACC_LN_BASES = {"accel_ln", "acc_ln", "ln_accel", "low_noise_accelerometer"}
_ACC_WR_BASES = {"accel_wr", "acc_wr", "wr_accel", "wide_range_accelerometer"}
_GYRO_BASES = {
    "gyr",
    "gyro",
    "gyroscope",
    "g",
    "w",
    "omega",
    "angular_rate",
    "angular_velocity",
    "angvel",
    "rot",
    "rate",
}
_MAG_BASES = {"mag", "magn", "magnetometer", "magnetic_field", "m", "b"}
_TIME_NAMES = {
    "time": 1.0,
    "t": 1.0,
    "time_s": 1.0,
    "times": 1.0,
    "timestamp": 1.0,
    "timestamp_s": 1.0,
    "seconds": 1.0,
    "sec": 1.0,
    "time_sec": 1.0,
    "elapsed": 1.0,
    "elapsed_s": 1.0,
    "t_s": 1.0,
    "time_ms": 1e-3,
    "timestamp_ms": 1e-3,
    "ms": 1e-3,
    "t_ms": 1e-3,
    "millis": 1e-3,
    "time_us": 1e-6,
    "timestamp_us": 1e-6,
}


def normalise_unit(unit: str) -> str:
    """Lower case, spaces removed, a trailing ``*`` (default calibration) dropped."""
    return unit.strip().rstrip("*").strip().lower().replace(" ", "")


#: a ShimmerCapture export's formats row: calibrated or raw values in each column
_FORMATS = {"cal", "raw", "uncal"}


def _is_formats_row(row: Sequence[str]) -> bool:
    cells = [c.strip().lower() for c in row if c.strip()]
    return bool(cells) and all(c in _FORMATS for c in cells)


def _is_units_row(row: Sequence[str]) -> bool:
    cells = [normalise_unit(c) for c in row if c.strip()]
    if not cells:
        return False
    return all(c in KNOWN_UNITS or c.replace(" ", "") in KNOWN_UNITS for c in cells)


@dataclass(frozen=True, slots=True)
class _Col:
    index: int
    name: str
    group: str = ""
    unit: str = ""  # from a units row, or "" when there is none


def _split_name(name: str) -> tuple[str, str]:
    """``"acc_x [g]"`` → (``"acc_x"``, ``"g"``): the name without a bracketed unit, and the
    unit."""
    m = re.match(r"^(.*?)\s*[\[(]([^\])]*)[\])]\s*$", name.strip())
    if m and m.group(1):
        return m.group(1), m.group(2)
    return name.strip(), ""


def _norm(name: str) -> str:
    s = name.strip().lower()
    s = re.sub(r"[\s\-.]+", "_", s)
    return s.strip("_")


def classify(name: str) -> tuple[str, str, str]:
    """``(kind, axis, unit)`` for a column name: kind is ``"acc"``, ``"accel_ln"``,
    ``"accel_wr"``, ``"gyro"``, ``"mag"`` or ``""``; axis ``x|y|z``; unit from the name."""
    base_name, unit = _split_name(name)
    s = _norm(base_name)
    s = re.sub(r"_(cal|calibrated)$", "", s)
    # "node:channel" names (MicroStrain SensorConnect: "inertial-6253.76535:scaledAccelX"):
    # the channel, without its "scaled" (calibrated) prefix
    s = s.rsplit(":", 1)[-1]
    s = re.sub(r"^(scaled|calibrated)_?(?=[a-z])", "", s)
    m = re.match(r"^(?P<base>.*?)_?(?P<axis>[xyz])(?:_(?P<unit>[a-z0-9/^²°_()]+))?$", s)
    if not m:
        return "", "", unit
    base = m.group("base").strip("_")
    if m.group("unit") and m.group("unit") not in _SIDE_WORDS:  # acc_x_L: a side, no unit
        unit = unit or m.group("unit")
    axis = m.group("axis")
    if base in _ACC_LN_BASES:
        return "accel_ln", axis, unit
    if base in _ACC_WR_BASES:
        return "accel_wr", axis, unit
    if base in _ACC_BASES:
        return "acc", axis, unit
    if base in _GYRO_BASES:
        return "gyro", axis, unit
    if base in _MAG_BASES:
        return "mag", axis, unit
    return "", "", unit


def side_suffix(name: str) -> str:
    """``left`` / ``right`` for an IMU column whose name ends in a side (``acc_x_L``,
    ``gyr_z_right``), else ``""``."""
    base = _norm(_split_name(name)[0])
    if not classify(name)[0] or "_" not in base:
        return ""
    return _SIDE_WORDS.get(base.rsplit("_", 1)[-1], "")


#: the bases of IMU columns, for a name with a number after its base (``acc2_x``: a second
#: sensor, not read)
_NUMBERED_IMU = re.compile(r"^(?P<base>[a-z]+?)_?\d+_?[xyz]$")


def looks_like_another_imu(name: str) -> bool:
    """A column named as an IMU axis with a number after its base (``acc2_x``, ``gyro_1_z``):
    another sensor's, which the file gives no device for."""
    m = _NUMBERED_IMU.match(_norm(_split_name(name)[0]))
    return m is not None and classify(f"{m.group('base')}_x")[0] != ""


#: names of a column that numbers the samples (an IMU logger's packet counter)
_COUNTER_NAMES = frozenset(
    {"packetcounter", "packet_counter", "sample_counter", "samplecounter", "sample_number",
     "samplenumber", "sample_index", "counter"}
)  # fmt: skip
#: a counter that falls by more than this is a wrap of an unsigned counter, not a reset
_COUNTER_WRAPS = (256, 65536, 2**32)


def is_counter(name: str) -> bool:
    """Whether a column numbers the samples (with ``--rate``, it gives their time)."""
    return _norm(_split_name(name)[0]) in _COUNTER_NAMES


def _counter_samples(
    path: str, name: str, values: FloatArray, first_line: int, idx: IntArray
) -> IntArray:
    """Sample numbers from a counter column: from 0, unsigned wrap-arounds unwrapped (the
    smallest of 2⁸, 2¹⁶, 2³² above the largest value), which must then not decrease (a
    repeated number is merged by the caller, like a repeated timestamp)."""
    if not np.all(np.isfinite(values)) or np.any(values != np.round(values)):
        bad = int(np.argmax(~np.isfinite(values) | (values != np.round(values))))
        raise InputError(
            f"{path}: line {first_line + int(idx[bad])}: {name} is not a whole sample number; "
            "give --csv-time COL instead of --rate for a time column"
        )
    c = values.astype(np.int64)
    d = np.diff(c)
    if np.any(d < 0):
        span = next((w for w in _COUNTER_WRAPS if w > int(c.max())), None)
        if span is not None:
            # a wrap lands a small step on: within a tenth of the range (else it went back)
            wrapped = d + span
            d = np.where((d < 0) & (wrapped <= span // 10), wrapped, d)
    if np.any(d < 0):
        bad = int(np.argmax(d < 0)) + 1
        raise InputError(
            f"{path}: line {first_line + int(idx[bad])}: {name} {c[bad]} does not follow "
            f"{c[bad - 1]}; the sample counter must not go back (other than wrapping around)"
        )
    return np.concatenate([[0], np.cumsum(d)]).astype(np.int64)


def time_scale(name: str, unit: str = "") -> float | None:
    """Seconds per unit of a time column by its name (and units-row entry), else None."""
    base_name, name_unit = _split_name(name)
    u = normalise_unit(unit or name_unit)
    s = _norm(base_name)
    if s in _TIME_NAMES:
        if u in _TIME_UNITS:
            return _TIME_UNITS[u]
        return _TIME_NAMES[s]
    return None


# ---------------------------------------------------------------------------------------------
# the source


@dataclass
class DeviceArrays:
    """One device's samples read into memory by a file importer."""

    info: DeviceInfo
    t_s: FloatArray
    channels: dict[str, FloatArray]
    units: dict[str, str]
    repeated_timestamps: int = 0  # rows merged into the row before (same time)
    seq: IntArray | None = None  # sample numbers on the rate's grid (None: 0, 1, …)
    first_s: float = math.nan  # the file's time of its first sample (s), when it has a time
    time_column: int = -1  # the column that timed it (-1: none)


def total_of(data: list[DeviceArrays]) -> int | None:
    """The samples ``data`` holds (for a progress bar; None when there are none)."""
    return sum(len(d.t_s) for d in data) or None


def interleave_blocks(data: list[DeviceArrays]) -> Iterator[SampleBlock | LinkGap]:
    """Blocks of every device, interleaved block by block so all devices advance in time
    together."""
    iters = [blocks_from_arrays(d.info.device, d.t_s, d.channels, d.units, seq=d.seq) for d in data]
    while iters:
        alive = []
        for it in iters:
            block = next(it, None)
            if block is not None:
                yield block
                alive.append(it)
        iters = alive


@dataclass
class GenericCsvSource:
    """A generic CSV file read into memory at construction (errors surface immediately)."""

    path: str
    options: InputOptions = field(default_factory=InputOptions)
    format: str = "csv"
    devices: list[DeviceInfo] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    _data: list[DeviceArrays] = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        self._data = _read_generic(self.path, self.options, self.warnings)
        self.devices = [d.info for d in self._data]

    @property
    def repeated_timestamps(self) -> int:
        """Rows whose time equalled the row before, merged into it (all devices)."""
        return sum(d.repeated_timestamps for d in self._data)

    @property
    def total_samples(self) -> int | None:
        """The samples it will yield (for a progress bar)."""
        return total_of(self._data)

    def items(self) -> Iterator[SourceItem]:
        yield from interleave_blocks(self._data)


def _read_generic(path: str, options: InputOptions, warnings: list[str]) -> list[DeviceArrays]:
    return read_generic_text(path, read_text(path), options, warnings)


def read_generic_text(
    path: str, text: str, options: InputOptions, warnings: list[str]
) -> list[DeviceArrays]:
    """The devices of a generic CSV's ``text`` (``path`` names it in messages)."""
    lines = text.splitlines()
    if not any(ln.strip() for ln in lines):
        raise InputError(f"{path}: empty file")
    # blank lines are no rows (a file written with a blank line after every row read as "no
    # numeric data rows"); messages still name the lines of the file
    kept = [i for i, ln in enumerate(lines) if ln.strip()]
    if len(kept) < len(lines):
        lines = [lines[i] for i in kept]
    if lines and lines[0].strip().strip('"').lower().startswith("sep="):
        raise InputError(
            f"{path}: line 1: a Consensys export (sep= line); use --input-format consensys"
        )
    delim = sniff_delimiter(lines)
    decimal_comma = delim != ","
    rows = split_rows(lines, delim)
    device_k = _device_column_index(rows)
    header_n = _data_start(rows, device_k, decimal_comma)
    if header_n > 0 and (header_n > MAX_PREAMBLE_ROWS or header_n >= len(rows)):
        _no_separator(path, lines)
        raise InputError(
            f"{path}: line {min(header_n, len(rows))}: no numeric data rows found after the "
            "header; is this a CSV file of sensor samples?"
        )
    # the header: the rows right above the first data row with about its number of cells
    # (group, names, units); any above them are a preamble (comments, a logger's notes)
    first = header_n
    width = len(rows[header_n]) if header_n < len(rows) else 0
    while (
        first > 0
        and header_n - first < MAX_HEADER_ROWS
        and len(rows[first - 1]) >= 2
        and abs(len(rows[first - 1]) - width) <= 1
        and (
            2 * sum(1 for c in rows[first - 1] if c.strip()) >= len(rows[first - 1])
            or _merged_group_row(rows[first - 1], rows[header_n - 1], decimal_comma)
        )
    ):
        first -= 1
    if header_n and first == header_n and len(rows[header_n - 1]) >= 2:
        raise InputError(
            f"{path}: line {header_n}: the header names {len(rows[header_n - 1])} columns and "
            f"the rows below it have {width}; give every column one name"
        )
    if header_n == 0 or first == header_n:
        raise InputError(
            f"{path}: line {header_n + 1 if header_n else 1}: no header row with column names "
            "above the first numbers; add one (e.g. time,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z)"
        )
    header = rows[first:header_n]
    if options.rate_hz is None and not options.csv_time:
        # a logger's note above the header may say the rate (a named time column wins)
        noted = _rate_in_preamble(lines[:first])
        if noted is not None:
            line_no, rate_noted = noted
            options = replace(options, rate_hz=rate_noted)
            warnings.append(
                f"{path}: line {line_no}: the rate {rate_noted:g} Hz is taken from the file's "
                "note above the header (--rate HZ overrides it)"
            )
    for r in header:  # numpy's savetxt writes its header as a comment: "# time,acc_x,…"
        if r and r[0].lstrip().startswith("#"):
            r[0] = r[0].lstrip()[1:].lstrip()
    ends_with_delim = all(r and r[-1].strip() == "" for r in header) and len(header[-1]) > 1
    if ends_with_delim:
        strip_trailing_empty(rows)
    units_row: list[str] | None = None
    if len(header) >= 2 and _is_units_row(header[-1]):
        units_row = header[-1]
        header = header[:-1]
    # ShimmerCapture: device id, names, formats (CAL / RAW), units; raw counts are not read
    raw_cols: set[int] = set()
    if len(header) >= 2 and _is_formats_row(header[-1]):
        raw_cols = {j for j, c in enumerate(header[-1]) if c.strip().lower() in ("raw", "uncal")}
        header = header[:-1]
    names = [c.strip() for c in header[-1]]
    groups = [c.strip() for c in header[0]] if len(header) >= 2 else [""] * len(names)
    if len({g for g in groups if g}) > 1:
        # a group row written once per group, over its first column (a spreadsheet's merged
        # cells): the name holds for the empty cells after it ("two columns are named AccX")
        groups = list(itertools.accumulate(groups, _carried))
    by_node = False
    if len(header) < 2:
        # "node:channel" names of two or more nodes (a SensorConnect log of several units):
        # each node is a device (the second node's columns were dropped without a word),
        # unless a device column says which rows are whose, or the options name one node's
        # columns by their whole names (then those are the device's)
        prefixes = [n.rsplit(":", 1)[0].strip() if ":" in n else "" for n in names]
        nodes = list(
            dict.fromkeys(g for g, n in zip(prefixes, names, strict=True) if g and classify(n)[0])
        )
        named = [
            x for spec in (options.csv_acc, options.csv_gyro, options.csv_mag) for x in spec or ()
        ]
        whole = any(":" in x and x in names for x in named)
        if len(nodes) > 1 and any(_norm(n) == "device" for n in names):
            warnings.append(
                f"{path}: columns of {len(nodes)} nodes ({', '.join(nodes)}) beside a device "
                f"column: each row is read from the first columns found ({nodes[0]}'s); remove "
                "the device column to read each node as a device"
            )
        elif len(nodes) > 1 and not whole:
            groups = prefixes
            by_node = True
        else:
            # acc_x_L … acc_x_R: each side's columns a device (the right side's were dropped
            # without a word, and its "L" read as an unknown unit)
            sides = [side_suffix(n) for n in names]
            if {"left", "right"} <= set(sides):
                groups = sides
    ncols = len(names)
    cols = [
        _Col(
            index=i,
            name=names[i],
            group=groups[i] if i < len(groups) else "",
            unit=(units_row[i].strip() if units_row and i < len(units_row) else ""),
        )
        for i in range(ncols)
        if i not in raw_cols  # a raw twin before its calibrated column is not looked up by name
    ]
    seen: dict[tuple[str, str], int] = {}
    for c in cols:
        if not classify(c.name)[0]:  # a sensor axis: which of two is read matters
            continue
        other = seen.setdefault((c.group, c.name), c.index)
        if other != c.index:
            raise InputError(
                f"{path}: line {header_n}: two columns are named {c.name!r} (columns "
                f"{other + 1} and {c.index + 1}); rename one so that each sensor axis has its "
                "own name"
            )
    data_rows = rows[header_n:]
    first_line = _LineNumbers([i + 1 for i in kept[header_n:]] or [header_n + 1])
    device_col = next((c for c in cols if _norm(c.name) == "device"), None)
    first_row = data_rows[0]
    text_cols = {
        c.index
        for c in cols
        if c is device_col
        or (
            c.index < len(first_row)
            and first_row[c.index].strip()
            and not _cell_ok(first_row[c.index], decimal_comma)
        )
    }
    numeric_cols = [c.index for c in cols if c.index not in text_cols]
    by_index = {c.index: c for c in cols}
    values = parse_numeric_rows(
        data_rows,
        first_line=first_line,
        ncols=ncols,
        path=path,
        warnings=warnings,
        columns=numeric_cols,
        names=[by_index[i].name for i in numeric_cols],
        decimal_comma=decimal_comma,
    )
    if len(values) == 0:
        shown = ", ".join(n for n in names[:8] if n) + (" …" if ncols > 8 else "")
        raise InputError(
            f"{path}: line {first_line}: no data rows after the header (read as the column "
            f"names: {shown}); a generic CSV is one row of names (time, acc_x … gyr_z) over "
            "rows of numbers, one per sample"
        )
    colpos = {ci: k for k, ci in enumerate(numeric_cols)}

    def column(ci: int, rows_sel: np.ndarray) -> FloatArray:
        if ci not in colpos:
            raise InputError(
                f"{path}: line {first_line}: column {by_index[ci].name!r} holds text, not numbers"
            )
        return values[rows_sel, colpos[ci]]

    # which device does each row / column belong to
    units_note_given = bool(units_row)
    out: list[DeviceArrays] = []
    if device_col is not None:
        labels = [
            r[device_col.index].strip() if len(r) > device_col.index else ""
            for r in data_rows[: len(values)]
        ]
        order: dict[str, list[int]] = {}
        for i, lab in enumerate(labels):
            order.setdefault(lab, []).append(i)
        selections = [(lab or "imu", np.array(idx), cols) for lab, idx in order.items()]
    else:
        group_names = [g for g in dict.fromkeys(c.group for c in cols) if g]
        grouped = len(group_names) > 1  # a group row over the names, or nodes in them
        if grouped:
            selections = []
            for g in group_names:
                gcols = [c for c in cols if c.group == g]
                kinds = {classify(c.name)[0] for c in gcols} - {""}
                if by_node and not (kinds & {"acc", "accel_ln", "accel_wr"} and "gyro" in kinds):
                    if kinds:  # a node without both is no unit the analysis can use
                        warnings.append(
                            f"{path}: node {g} has no accelerometer and gyroscope columns "
                            f"together ({', '.join(sorted(kinds))} only): left out"
                        )
                    continue
                if kinds or _explicit_present(options, gcols):
                    shared = [c for c in cols if c.group != g and time_scale(c.name) is not None]
                    selections.append((g, np.arange(len(values)), gcols + shared))
        else:
            default = options.device or os.path.splitext(os.path.basename(path))[0] or "imu"
            selections = [(default, np.arange(len(values)), cols)]
    # a file that names its devices (a device column, or several): --device picks one; only
    # a file of one unnamed device takes it as its label
    if options.device and (len(selections) > 1 or device_col is not None):
        chosen = [s for s in selections if s[0] == options.device]
        if not chosen:
            raise UsageError(
                f"{path}: --device {options.device} is not one of the devices in the file "
                f"({', '.join(s[0] for s in selections)})"
            )
        selections = chosen
    if not selections:
        raise InputError(f"{path}: {_no_imu_message(cols)}")
    placement_col = next((c for c in cols if _norm(c.name) == "placement"), None)
    for label, idx, dcols in selections:
        data = _device_from_columns(
            path, label, idx, dcols, column, options, warnings, units_note_given, first_line
        )
        if placement_col is not None and len(idx):  # the project's export names it
            row = data_rows[int(idx[0])]
            where = (
                row[placement_col.index].strip().lower() if placement_col.index < len(row) else ""
            )
            if where in ("ankle", "foot"):
                data.info = replace(data.info, placement=where)
        out.append(data)
    on_one_time_base(out, path, warnings)
    return out


#: devices of one file whose first samples are this far apart on its time column are said to be
#: (s): kept apart, as the file times them, but a file of units each on its own clock would
#: need one file per unit
APART_S = 10.0


def on_one_time_base(
    data: list[DeviceArrays], path: str = "", warnings: list[str] | None = None
) -> None:
    """Devices of one file timed by one time column (a device column's rows) keep the file's
    time base: each device's times from the earliest first sample of any (in place). Each from
    its own first sample put two units a start offset apart (a two-unit export of a recording:
    their step times off by it). Devices timed by columns of their own (a group each, its
    own clock: two feet 6.3 s apart on theirs) keep their own starts. Starts more than
    :data:`APART_S` apart are warned about."""
    shared: dict[int, list[DeviceArrays]] = {}
    for d in data:
        if d.time_column >= 0 and math.isfinite(d.first_s):
            shared.setdefault(d.time_column, []).append(d)
    for group in shared.values():
        if len(group) < 2:
            continue
        origin = min(d.first_s for d in group)
        first = next(d.info.device for d in group if d.first_s == origin)
        for d in group:
            if d.first_s > origin:
                d.t_s = d.t_s + (d.first_s - origin)
                if warnings is not None and d.first_s - origin > APART_S:
                    warnings.append(
                        f"{path}: {d.info.device} starts {d.first_s - origin:.1f} s after "
                        f"{first} on the file's time column: kept apart on that one time base "
                        "(units each timed by its own clock need a file each)"
                    )


#: a note of the sampling rate; only words that name sampling (a filter's "cutoff frequency:
#: 20 Hz" is no rate)
_RATE_NOTE = re.compile(
    r"(?:acquisition|sampling|sample|output data)[ _-]?(?:frequency|rate)\s*[:=]?\s*"
    r"([0-9]+(?:[.,][0-9]+)?)\s*hz\b",
    re.IGNORECASE,
)


class _LineNumbers(int):
    """The 1-based line number in the file of the first data row; plus a data row's index, the
    line of that row (blank lines were left out before the rows were split)."""

    _lines: Sequence[int]

    def __new__(cls, lines: Sequence[int]) -> _LineNumbers:
        obj = int.__new__(cls, lines[0])
        obj._lines = lines
        return obj

    def __add__(self, other: object) -> int:
        if not isinstance(other, int):
            return NotImplemented
        k = int(other)
        return self._lines[k] if 0 <= k < len(self._lines) else int(self) + k

    __radd__ = __add__


def _carried(prev: str, cell: str) -> str:
    return cell or prev


def _merged_group_row(row: Sequence[str], names: Sequence[str], decimal_comma: bool) -> bool:
    """A group row written once per group (a spreadsheet's merged cells: "Right Foot" over the
    first of its columns, the rest empty) above names that repeat (each group's AccX): two or
    more names and no number in it. Without it the repeated names were an error."""
    filled = [c.strip() for c in row if c.strip()]
    named = [n.strip() for n in names if n.strip()]
    return (
        len(filled) >= 2
        and bool(row[0].strip())
        and len(set(named)) < len(named)
        and not any(_cell_ok(c, decimal_comma) for c in filled)
    )


def _no_separator(path: str, lines: Sequence[str]) -> None:
    """An error naming the separator when no line holds a comma, semicolon or tab (the columns
    of a ``|``- or space-separated file read as one; the error was "no numeric data rows")."""
    sample = [ln for ln in lines[:50] if ln.strip()]
    if any(d in ln for ln in sample for d in (",", ";", "\t")):
        return
    other = next(
        (name for d, name in (("|", "'|'"), (" ", "spaces")) if all(d in ln for ln in sample)),
        None,
    )
    found = f" (its columns look separated by {other})" if other else ""
    raise InputError(
        f"{path}: no line holds a comma, semicolon or tab{found}; a CSV file separates its "
        "columns with ',', ';' or a tab: convert it (e.g. replace the separator with ',')"
    )


def _rate_in_preamble(lines: Sequence[str]) -> tuple[int, float] | None:
    """``(line number, rate)`` of a note such as ``Acquisition frequency: 100 Hz`` (the IPOL
    data set's first line) above the header, the first one found."""
    for k, line in enumerate(lines):
        m = _RATE_NOTE.search(line)
        if m:
            return k + 1, float(m.group(1).replace(",", "."))
    return None


def _data_start(rows: Sequence[Sequence[str]], device_k: int, decimal_comma: bool) -> int:
    """The index of the first data row: mostly numbers, and the next two rows (where there
    are any) too. A preamble's key and value (``rate,100``) is a numeric row with a header
    below it. ``len(rows)`` or more when there is none."""

    def numeric(k: int) -> bool:
        row = [c for j, c in enumerate(rows[k]) if j != device_k]
        return _mostly_numeric(row, decimal_comma)

    k = 0
    while k < len(rows) and k <= MAX_PREAMBLE_ROWS:
        if numeric(k):
            follow = range(k + 1, min(k + 3, len(rows)))
            if all(numeric(j) for j in follow):
                return k
        k += 1
    return k


def _mostly_numeric(row: Sequence[str], decimal_comma: bool) -> bool:
    """At least one number, and numbers in at least half of the non-empty cells."""
    cells = [c for c in row if c.strip()]
    numbers = sum(_cell_ok(c, decimal_comma) for c in cells)
    return numbers > 0 and 2 * numbers >= len(cells)


def _device_column_index(rows: list[list[str]]) -> int:
    """Index of a ``device`` column in one of the first rows, else -1."""
    for row in rows[:MAX_PREAMBLE_ROWS]:
        for j, cell in enumerate(row):
            if _norm(cell) == "device":
                return j
    return -1


def _explicit_present(options: InputOptions, cols: Sequence[_Col]) -> bool:
    names = {c.name for c in cols}
    for spec in (options.csv_acc, options.csv_gyro, options.csv_mag):
        if spec and all(s in names for s in spec):
            return True
    return False


def _no_imu_message(cols: Sequence[_Col]) -> str:
    listed = ", ".join(c.name for c in cols[:12]) + (" …" if len(cols) > 12 else "")
    return (
        f"no accelerometer or gyroscope columns recognised among ({listed}); name them with "
        "--csv-acc X,Y,Z and --csv-gyro X,Y,Z"
    )


def _find_named(path: str, cols: Sequence[_Col], names: Sequence[str], what: str) -> list[_Col]:
    """The columns an option names: by the whole name (any case), or by the name after a
    logger's ``source:`` prefix (``inertial-6253.76535:scaledAccelX`` is ``scaledAccelX``)
    when one column alone has it."""
    by_name = {c.name: c for c in cols}
    by_lower = {c.name.lower(): c for c in cols}
    by_tail: dict[str, list[_Col]] = {}
    for c in cols:
        if ":" in c.name:
            by_tail.setdefault(c.name.rsplit(":", 1)[1].strip().lower(), []).append(c)
    found = []
    for n in names:
        tail = by_tail.get(n.strip().lower(), [])
        hit = by_name.get(n) or by_lower.get(n.lower()) or (tail[0] if len(tail) == 1 else None)
        if hit is None and len(tail) > 1:
            raise UsageError(
                f"{path}: {what} column {n!r} is more than one column "
                f"({', '.join(c.name for c in tail)}): give the whole name"
            )
        if hit is None:
            listed = ", ".join(c.name for c in cols[:12]) + (" …" if len(cols) > 12 else "")
            raise UsageError(f"{path}: {what} column {n!r} not in the header ({listed})")
        found.append(hit)
    return found


def _device_from_columns(
    path: str,
    label: str,
    idx: np.ndarray,
    cols: Sequence[_Col],
    column: Callable[[int, np.ndarray], FloatArray],
    options: InputOptions,
    warnings: list[str],
    has_units_row: bool,
    first_line: int,
) -> DeviceArrays:
    # --- IMU columns
    chosen: dict[str, list[_Col]] = {}
    explicit = {"acc": options.csv_acc, "gyro": options.csv_gyro, "mag": options.csv_mag}
    for kind, spec in explicit.items():
        if spec:
            chosen[kind] = _find_named(path, cols, spec, f"--csv-{kind}")
    auto: dict[str, dict[str, _Col]] = {}
    for c in cols:
        kind, axis, _ = classify(c.name)
        if kind:
            auto.setdefault(kind, {}).setdefault(axis, c)
    partial: dict[str, str] = {}  # sensors with some axes only: what was found
    for kind, axes in auto.items():
        if kind in chosen or (kind == "accel_ln" and "acc" in chosen):
            continue
        if all(a in axes for a in "xyz"):
            chosen[kind] = [axes["x"], axes["y"], axes["z"]]
        else:
            partial[kind] = ", ".join(c.name for c in axes.values())
            warnings.append(
                f"{path}: {label}: {kind} columns without all three axes ({partial[kind]}); ignored"
            )
    has_acc = any(k in chosen for k in ("acc", "accel_ln", "accel_wr"))
    for kind, found in partial.items():
        lost_acc = kind in ("acc", "accel_ln", "accel_wr") and not has_acc
        if lost_acc or (kind == "gyro" and "gyro" not in chosen):
            # the analysis needs both sensors: the missing axis is the file's problem, and
            # the one line says so (not the engine's advice for a live unit)
            flag = "--csv-gyro" if kind == "gyro" else "--csv-acc"
            raise InputError(
                f"{path}: {label}: the {kind} has columns for some axes only ({found}); the "
                f"analysis needs x, y and z: add the missing column, or name three with "
                f"{flag} X,Y,Z"
            )
    if "acc" in chosen and "accel_ln" in chosen:
        if options.csv_acc:
            del chosen["accel_ln"]
        else:
            del chosen["acc"]
    if not any(k in chosen for k in ("acc", "accel_ln", "accel_wr", "gyro")):
        raise InputError(f"{path}: {label}: {_no_imu_message(cols)}")
    # --- time
    n = len(idx)
    t_s: FloatArray
    tcol: _Col | None = None
    ccol: _Col | None = None  # a sample counter timed by --rate
    orig: FloatArray | None = None
    scale = 1.0
    repeated = 0
    if options.rate_hz is not None:
        _check_rate("--rate", options.rate_hz)
        _check_rate_against_time_column(path, cols, column, idx, float(options.rate_hz))
        ccol = next((c for c in cols if is_counter(c.name)), None)
        if ccol is not None and n > 1:
            # a packet counter numbers the samples: a skipped number is a lost sample
            values = column(ccol.index, idx)
            orig = _counter_samples(path, ccol.name, values, first_line, idx).astype(np.float64)
            scale = 1.0 / float(options.rate_hz)
        else:
            ccol = None
            t_s = np.arange(n, dtype=np.float64) / float(options.rate_hz)
    else:
        if options.csv_time:
            tcol = _find_named(path, cols, [options.csv_time], "--csv-time")[0]
            scale = _named_time_scale(tcol)
        else:
            tcol, scale = _time_column(cols)
        if tcol is None:
            counter_col = next((c for c in cols if is_counter(c.name)), None)
            hint = (
                f"; {counter_col.name} looks like a sample counter: --rate HZ times the "
                "samples by it"
                if counter_col is not None
                else ""
            )
            raise InputError(
                f"{path}: no time column found (looked for time, t, time_s, timestamp, "
                f"time_ms); pass --csv-time COL (seconds) or --rate HZ{hint}"
            )
        try:
            orig = column(tcol.index, idx)
        except InputError as exc:  # dates, say: the rows can be timed by their rate instead
            raise InputError(f"{exc}; time the rows with --rate HZ instead") from None
        if not np.all(np.isfinite(orig)):
            bad = int(np.argmax(~np.isfinite(orig)))
            what = "empty or not a number" if np.isnan(orig[bad]) else f"{orig[bad]:g}"
            raise InputError(
                f"{path}: line {first_line + int(idx[bad])}: {tcol.name} is {what}; every row "
                "needs its time: mend or remove that row"
            )
        dt = np.diff(orig)
        if np.any(dt < 0):
            bad = int(np.argmax(dt < 0)) + 1
            raise InputError(
                f"{path}: line {first_line + int(idx[bad])}: {tcol.name} {orig[bad]:.12g} goes "
                f"back in time (previous {orig[bad - 1]:.12g}); the time column must increase"
            )
    if orig is not None:
        dt = np.diff(orig)
        if np.any(dt == 0):
            # a row with the time (or the sample number) of the row before: the two are one
            # sample (a logger that wrote it twice, or a clock coarser than the rate) and are
            # merged into their mean
            starts = np.flatnonzero(np.concatenate([[True], dt != 0]))
            repeated = n - len(starts)
            span_s = float(orig[-1] - orig[0]) * scale
            coarse = ""
            if tcol is not None and repeated >= 0.1 * n and span_s > 0:
                # many: rather a clock coarser than the rate than a sample written twice
                coarse = (
                    f"; if the clock is coarser than the sampling, --rate "
                    f"{(n - 1) / span_s:.4g} (the rows over the time span) keeps every row"
                )
            first_repeat = first_line + int(idx[int(np.argmax(dt == 0)) + 1])
            if len(starts) < 2:
                name = tcol.name if tcol is not None else (ccol.name if ccol else "time")
                raise InputError(
                    f"{path}: {label}: every row has the same {name} ({orig[0]:.12g}); the time "
                    "column must increase: choose another with --csv-time COL, or give --rate HZ"
                )
            column = _merged_rows(column, idx, starts)
            idx = idx[starts]
            orig = orig[starts]
            n = len(idx)
            if tcol is not None:
                what, kind = "timestamps", "time"
            else:
                what, kind = f"sample numbers ({ccol.name if ccol else ''})", "number"
            warnings.append(
                f"{path}: {label}: {repeated} repeated {what} (a row with the {kind} of the "
                f"row before, first at line {first_repeat}); each is merged with the row it "
                f"repeats{coarse}"
            )
        t_s = (orig - orig[0]) * scale
        if n > 1 and tcol is not None:
            rate = estimate_rate_hz(t_s)
            hint = "check the time unit (seconds; or name it time_ms) or give --rate"
            if is_counter(tcol.name) and np.all(np.diff(orig) == np.round(np.diff(orig))):
                hint = (
                    f"{tcol.name} looks like a sample counter, not a time: time the rows with "
                    "--rate HZ (the counter then says which samples were lost)"
                )
            elif rate < MIN_RATE_HZ and 10.0 <= 1000 * rate <= 1100.0:  # an IMU's rates in ms
                hint = (
                    f"the times step by {1 / rate:.4g} per sample, which looks like "
                    f"milliseconds ({1000 * rate:.4g} Hz): name the column time_ms or give its "
                    f"unit in the header (time (ms)), or time the rows with --rate "
                    f"{1000 * rate:.4g}"
                )
            _check_rate(f"{path}: {tcol.name}: the rate from the timestamps", rate, hint=hint)
    # --- values and units
    channels: dict[str, FloatArray] = {}
    units: dict[str, str] = {}
    for kind, ccols in chosen.items():
        arr = np.stack([column(c.index, idx) for c in ccols], axis=1)
        name = {"acc": "accel_ln"}.get(kind, kind)
        hints = {normalise_unit(c.unit or classify(c.name)[2]) for c in ccols} - {""}
        if kind in ("acc", "accel_ln", "accel_wr"):
            unit = _unit_from(
                hints, _ACC_UNITS, options.acc_unit, "acc", path, warnings, options.units_given
            )
            if unit == "g":
                arr = arr * G_MPS2
            elif unit == "mg":
                arr = arr * (G_MPS2 / 1000.0)
            elif not hints and options.acc_unit == "m/s2" and "acc" not in options.units_given:
                with np.errstate(over="ignore", invalid="ignore"):  # absurd values: inf
                    med = float(np.nanmedian(np.linalg.norm(arr, axis=1)))
                if 0.5 < med < 1.5:
                    warnings.append(
                        f"{path}: {label}: median |acc| is {med:.3g}, which looks like g; "
                        "pass --acc-unit g if so"
                    )
        elif kind == "gyro":
            unit = _unit_from(
                hints, _GYRO_UNITS, options.gyro_unit, "gyro", path, warnings, options.units_given
            )
            if unit == "rad/s":
                arr = arr * RAD_TO_DEG
        elif kind == "mag":
            mag_units = {table_u for h in hints if (table_u := _MAG_UNITS.get(h)) is not None}
            if len(mag_units) == 1:
                arr = arr * mag_units.pop()
        if kind == "gyro" and _raw_counts(arr):
            with np.errstate(invalid="ignore"):
                peak = float(np.nanmax(np.abs(arr)))
            if peak > RAW_RATE_DPS:  # the engine's "deg/s read as rad/s" repeated --gyro-unit
                raise InputError(
                    f"{path}: {', '.join(c.name for c in ccols)}: the angular rate reaches "
                    f"{peak:.6g} deg/s; {RAW_COUNTS_HINT}"
                )
        try:
            _check_values(path, name, arr, ccols, idx, first_line)
        except InputError as exc:
            flag = "--gyro-unit" if kind == "gyro" else "--acc-unit"
            given = "gyro" if kind == "gyro" else "acc"
            if kind != "mag" and given in options.units_given and hints:
                # the option overrode the file's units row, and the readings say it was wrong
                # (the warning that said so was never printed: this error came first)
                raise InputError(
                    f"{exc}; the file says {', '.join(sorted(hints))}, which {flag} "
                    f"overrode: drop {flag}"
                ) from None
            raise
        channels[name] = arr
        units[name] = CHANNEL_UNITS[name]
    # --- battery and (with a units row) any other numeric column, by name
    used = {c.index for v in chosen.values() for c in v}
    others = [c.name for c in cols if c.index not in used and looks_like_another_imu(c.name)]
    if others:
        warnings.append(
            f"{path}: {label}: columns {', '.join(others[:6])}{', …' if len(others) > 6 else ''} "
            "look like another sensor's and are not read: give each sensor its own file, or "
            "a device column (or a group row over each sensor's columns)"
        )
    if tcol is not None:
        used.add(tcol.index)
    for c in cols:
        key = _norm(_split_name(c.name)[0])
        if (
            c.index in used
            or key in ("device", "placement", "")
            or time_scale(c.name, c.unit) is not None
        ):
            continue
        unit = normalise_unit(c.unit or _split_name(c.name)[1])
        if key in _BATTERY_NAMES and "battery" not in channels:
            channels["battery"] = column(c.index, idx) * (1000.0 if unit == "v" else 1.0)
            units["battery"] = "mV"
        elif has_units_row and key not in channels and not classify(c.name)[0]:
            channels[key] = column(c.index, idx)
            units[key] = c.unit.strip()
    gaps = np.zeros(n, dtype=bool)
    for name in ("accel_ln", "accel_wr", "gyro", "mag"):
        if name in channels:
            gaps |= ~np.isfinite(channels[name]).all(axis=1)
    if gaps.any():
        warnings.append(
            f"{path}: {label}: {counted(int(gaps.sum()), 'row')} with empty or non-finite IMU "
            f"values (first at line {first_line + int(idx[int(np.argmax(gaps))])}); --resample "
            "interpolates over them"
        )
    rate = float(options.rate_hz) if options.rate_hz else estimate_rate_hz(t_s)
    nominal = options.nominal_rate_hz
    if not options.rate_hz and nominal and abs(rate / nominal - 1.0) < NOMINAL_RATE_TOLERANCE:
        rate = float(nominal)  # the rate the file declares, over its timestamps' 51.2007 Hz
    seq = None
    resampling = bool(options.resample_hz)
    if ccol is not None:
        seq = skipped_samples(
            path, label, t_s, rate, warnings, f"the sample counter {ccol.name}",
            resampling=resampling,
        )  # fmt: skip
    elif not options.rate_hz:
        seq = skipped_samples(path, label, t_s, rate, warnings, resampling=resampling)
    # where each axis clips: a Shimmer3 low-noise accelerometer (Accel_LN columns) at its ±2 g,
    # any other channel where the data show flat tops (algorithms/saturation.py)
    levels, mixed = channel_levels(channels, rate, known_ln="accel_ln" in chosen)
    info = DeviceInfo(
        device=label,
        name=label,
        side=side_from_name(label),
        sample_rate_hz=rate,
        channels=tuple(channels),
        extra={
            "source_format": "csv",
            "columns": ";".join(
                f"{_named_kind(k, v)}=" + ",".join(c.name for c in v) for k, v in chosen.items()
            ),
            **({"repeated_timestamps": str(repeated)} if repeated else {}),
            **({CLIP_LEVELS_KEY: encode_levels(levels, mixed)} if levels else {}),
            PEAKS_KEY: encode_peaks(channels),
        },
    )
    logger.info(
        "%s: %s: %d samples at %.6g Hz, channels %s", path, label, n, rate, ", ".join(channels)
    )
    return DeviceArrays(
        info=info,
        t_s=t_s,
        channels=channels,
        units=units,
        repeated_timestamps=repeated,
        seq=seq,
        first_s=float(orig[0]) * scale if tcol is not None and orig is not None else math.nan,
        time_column=tcol.index if tcol is not None else -1,
    )


#: a rate estimated from the timestamps within this of the one a file declares is that one
NOMINAL_RATE_TOLERANCE = 0.02

#: an interval this many times the median one skips samples (jitter stays below it)
SKIP_FACTOR = 1.5


def skipped_samples(
    path: str,
    label: str,
    t_s: FloatArray,
    rate_hz: float,
    warnings: list[str],
    what: str = "the time column",
    *,
    resampling: bool = False,
) -> IntArray | None:
    """Sample numbers when the time column (or a sample counter) skips samples (a logger that
    lost packets): an interval over :data:`SKIP_FACTOR` × the nominal one, or over what the
    timestamps' own jitter reaches (1 + twice the 99th percentile of the departures of the
    ordinary intervals, at most 2.5), counts as the samples it spans, so the engine counts them
    in the report's ``lost_samples``. (Timestamps jittering by a quarter period counted their
    longer intervals as lost samples, and made the walks ``attention``.) None when nothing is
    skipped."""
    if len(t_s) < 2 or rate_hz <= 0:
        return None
    dt = np.diff(t_s) * rate_hz  # in median intervals
    ordinary = dt[dt < 1.75]
    jitter = float(np.percentile(np.abs(ordinary - 1.0), 99)) if len(ordinary) >= 10 else 0.0
    skips = dt > min(max(SKIP_FACTOR, 1.0 + 2.0 * jitter), 2.5)
    if not skips.any():
        return None
    steps = np.where(skips, np.rint(dt), 1.0).astype(np.int64)
    seq = np.concatenate([[0], np.cumsum(steps)]).astype(np.int64)
    missing = int(seq[-1]) - (len(t_s) - 1)
    longest = float(dt.max()) / rate_hz
    links = f"gaps over {BRIDGED_GAP_S:g} s are link gaps (no stride or closure across them)"
    short = bool(np.any(dt[skips] <= BRIDGED_GAP_S * rate_hz))
    # resampling fills the short holes and keeps a link gap a hole
    if resampling and longest <= BRIDGED_GAP_S:
        fate = "--resample interpolates over them"
    elif resampling and short:
        fate = (
            f"--resample interpolates over those up to {BRIDGED_GAP_S:g} s; {links}, their "
            "samples counted as lost"
        )
    elif resampling:
        fate = f"{links}, their samples counted as lost"
    elif longest <= BRIDGED_GAP_S:
        fate = "they are counted as lost; --resample HZ interpolates over them"
    elif short:
        fate = (
            f"they are counted as lost; --resample HZ interpolates over those up to "
            f"{BRIDGED_GAP_S:g} s; the longer ones are link gaps (no stride or closure across them)"
        )
    else:  # resampling keeps a link gap a hole (it made up strides over one)
        fate = f"they are counted as lost; {links}"
    warnings.append(
        f"{path}: {label}: {what} skips samples {_times(int(skips.sum()))} "
        f"({missing} sample{'' if missing == 1 else 's'} missing at {rate_hz:.6g} Hz, "
        f"{100 * missing / (seq[-1] + 1):.1f} % of the span; the longest gap {longest:.3g} s): "
        f"{fate}"
    )
    return seq


def _times(n: int) -> str:
    return "once" if n == 1 else f"{n} times"


def _merged_rows(
    column: Callable[[int, np.ndarray], FloatArray], rows: np.ndarray, starts: np.ndarray
) -> Callable[[int, np.ndarray], FloatArray]:
    """``column`` over ``rows`` with each run of rows beginning at ``starts`` averaged into one
    (the rows sharing a timestamp); the row selection passed to the result is ignored."""
    counts = np.diff(np.append(starts, len(rows))).astype(float)

    def merged(ci: int, _sel: np.ndarray) -> FloatArray:
        v = column(ci, rows)
        out: FloatArray = np.add.reduceat(v, starts, axis=0) / counts
        return out

    return merged


def _check_rate_against_time_column(
    path: str,
    cols: Sequence[_Col],
    column: Callable[[int, np.ndarray], FloatArray],
    idx: np.ndarray,
    rate_hz: float,
) -> None:
    """``--rate`` times the rows; a time column the file also has must agree with it (within
    2 %), or the analysis would run on a clock the file contradicts, without a word.

    The column agrees when its median step or its rows over its span give the rate: a clock
    coarser than the rate (rows of 400 Hz in 5 ms steps, or host times written in bunches)
    steps by more than a period but still holds the rows of the rate over its span, and a
    file with a hole has fewer rows than its span but the rate's steps. A time column of text
    (dates) cannot contradict it and is not read."""
    c, scale = _time_column(cols)
    if c is None or len(idx) < 3:
        return
    try:
        values = np.asarray(column(c.index, idx), dtype=np.float64) * scale
    except InputError:  # a column of text (dates, not numbers): nothing to compare
        return
    finite = values[np.isfinite(values)]
    steps = np.diff(finite)
    steps = steps[steps > 0]
    if steps.size == 0:
        return
    rate = 1.0 / float(np.median(steps))
    span = float(finite[-1] - finite[0])
    over_span = (finite.size - 1) / span if span > 0 else math.nan

    def near(r: float) -> bool:
        return math.isfinite(r) and abs(r / rate_hz - 1.0) <= 0.02

    # the rows over the span stand for the rate only where the steps are longer than its
    # period (a clock coarser than the rate): steps of the rate's own period or shorter with
    # fewer rows than the span holds are a file with holes, which --rate would squeeze together
    coarse = near(over_span) and rate < rate_hz
    # a column of milliseconds that the name does not say (time: a rate no sensor has, read
    # as seconds) agrees with a --rate 1000 times its rate: the rows are timed by the rate, as
    # asked (the error said to give --rate, and then refused it)
    in_ms = rate < MIN_RATE_HZ and near(1000 * rate)
    if not (near(rate) or coarse or in_ms):
        spans = (
            f", {over_span:.4g} Hz from its rows over its span" if math.isfinite(over_span) else ""
        )
        raise InputError(
            f"{path}: --rate {rate_hz:g} Hz disagrees with the file's time column {c.name} "
            f"({rate:.4g} Hz from its steps{spans}); drop --rate to time the rows by the "
            "column, or check the rate"
        )


def _named_time_scale(col: _Col) -> float:
    """Seconds per unit of the time column named with ``--csv-time``: by its name as found
    (``time_ms``), its unit (``Time (ms)``, a units row) or a unit suffix (``Timestamp_ms``),
    else seconds. (Only the units row counted: ``--csv-time time_ms`` read milliseconds as
    seconds, and the error then said to name the column time_ms.)"""
    scale = time_scale(col.name, col.unit)
    if scale is not None:
        return scale
    base, in_name = _split_name(col.name)
    unit = normalise_unit(col.unit or in_name)
    if unit in _TIME_UNITS:
        return _TIME_UNITS[unit]
    head, _, suffix = _norm(base).rpartition("_")
    return _TIME_UNITS.get(suffix, 1.0) if head else 1.0


def _time_column(cols: Sequence[_Col]) -> tuple[_Col | None, float]:
    """The first column named as a time, and its scale to seconds (``None, 1.0``: none)."""
    for c in cols:
        scale = time_scale(c.name, c.unit)
        if scale is not None:
            return c, scale
    return None, 1.0


def _named_kind(kind: str, cols: Sequence[_Col]) -> str:
    """The kind a column group is recorded under: ``acc`` named with ``--csv-acc`` is the
    Shimmer3 accelerometer its names say (``Accel_LN_X`` …) when they all say one (the
    heel-strike model and the export look at it: records.samples_are_points)."""
    if kind != "acc":
        return kind
    named = {classify(c.name)[0] for c in cols}
    return named.pop() if len(named) == 1 and named <= {"accel_ln", "accel_wr"} else kind


def _check_rate(what: str, rate_hz: float, hint: str = "") -> None:
    """A rate outside [MIN_RATE_HZ, MAX_RATE_HZ] is refused: a command-line ``--rate`` with a
    usage error, a rate read from a file with an input error."""
    if MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ:
        return
    problem = (
        f"{what} {rate_hz:.6g} Hz is not a sensor rate (give {MIN_RATE_HZ:g} to {MAX_RATE_HZ:g} Hz)"
        if what == "--rate"
        else f"{what} is {rate_hz:.6g} Hz, not a sensor rate"
    )
    if what.startswith("--"):
        raise UsageError(problem)
    raise InputError(f"{problem}; {hint}" if hint else problem)


#: what a column of a chip's raw counts needs (no unit option scales them)
RAW_COUNTS_HINT = (
    "the values are whole numbers, as a chip's raw counts (up to ±32768 for 16 bits): convert "
    "them to a unit (divide by the counts per g, or per deg/s, of the range it was set to)"
)
#: an angular rate beyond this (deg/s) in whole numbers is raw counts, not a rate
RAW_RATE_DPS = 4000.0


def _raw_counts(arr: FloatArray) -> bool:
    """Whether a channel's values are all whole numbers, some of them over 1000 (a chip's
    counts: no calibrated unit is that coarse that large)."""
    with np.errstate(invalid="ignore"):
        finite = arr[np.isfinite(arr)]
    return (
        bool(len(finite))
        and float(np.abs(finite).max()) > 1000.0
        and bool(np.all(finite == np.round(finite)))
    )


def _check_values(
    path: str, name: str, arr: FloatArray, ccols: Sequence[_Col], idx: np.ndarray, first_line: int
) -> None:
    """Refuse readings no sensor gives (e.g. 1e308 m/s²), naming the first such line."""
    limit = MAX_ABS.get(name)
    if limit is None:
        return
    with np.errstate(invalid="ignore"):
        big = np.abs(arr) > limit  # NaN compares False: empty cells are gaps, handled later
    if not big.any():
        return
    row, axis = (int(v) for v in np.argwhere(big)[0])
    unit = MAX_ABS_UNIT[name]
    hint = "check the column and its unit (--acc-unit, --gyro-unit)"
    with np.errstate(invalid="ignore"):
        typical = float(np.nanmedian(np.sqrt(np.einsum("ij,ij->i", arr, arr))))
    if unit == "m/s²" and 700.0 < typical < 1400.0:  # |a| about 1000 at rest: milli-g
        hint = f"|a| is typically {typical:.0f}: it looks like mg (use --acc-unit mg)"
    elif _raw_counts(arr):
        hint = RAW_COUNTS_HINT
    raise InputError(
        f"{path}: line {first_line + int(idx[row])}: {ccols[axis].name} = {arr[row, axis]:.6g} "
        f"{unit} is not a possible reading (at most ±{limit:g} {unit}); {hint}"
    )


def _unit_from(
    hints: set[str],
    table: Mapping[str, str],
    option: str,
    what: str,
    path: str,
    warnings: list[str],
    given: Collection[str] = (),
) -> str:
    """The unit of ``what``'s columns: the file's own (a units row, a name), else ``option``;
    an ``option`` the command line named (``what`` in ``given``) wins over the file's, with a
    warning (it repeated "use --gyro-unit deg/s" to a user who had, under a units row saying
    rad/s)."""
    flag = "--acc-unit" if what == "acc" else "--gyro-unit"
    if option not in set(table.values()):
        raise InputError(
            f"{flag} {option!r} is not a unit; use {' or '.join(sorted(set(table.values())))}"
        )
    known = {table[h] for h in hints if h in table}
    if what in given:
        if known and known != {option}:
            warnings.append(
                f"{path}: {what} columns say {', '.join(sorted(hints))}; read as {option}, as "
                f"{flag} says"
            )
        return option
    unknown = sorted(h for h in hints if h not in table and h not in KNOWN_UNITS)
    if unknown and not known:
        warnings.append(
            f"{path}: {what} columns: unit {', '.join(unknown)} not known, read as {option} "
            f"({flag}); the units read are {', '.join(sorted(set(table)))}"
        )
    if len(known) == 1:
        return known.pop()
    if len(known) > 1:
        raise InputError(f"{path}: {what} columns have mixed units ({', '.join(sorted(hints))})")
    return option
