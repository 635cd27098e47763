"""Consensys CSV exports (docs/inputs.md; Shimmer3 protocol notes §8).

Layout (line by line)::

    "sep=,"                                      the delimiter (, ; or tab); optional
    Shimmer_952D_Timestamp_CAL,Shimmer_952D_Accel_LN_X_CAL,…,   <Device>_<Channel>_<CAL|UNCAL>
    ms,m/(s^2),…,                                units (a trailing * = default calibration)
    1234.5,-1.78,…,                              data; lines may end with the delimiter

Device names may contain ``_``: a column is split at the known channel name on its right
(``Accel_LN_X``, ``Gyro_Y``, ``ECG_LA-RA_24BIT``…); other columns belong to the device whose name
prefixes them. Several devices in one file each become their own device. When a channel is
exported both calibrated and uncalibrated, the calibrated column is used; uncalibrated IMU columns
alone are calibrated with the Shimmer3 default calibration (with a warning, since the ranges and
chip set are not in the file).

Time is the device clock (``Timestamp``, ms; raw ticks of 1/32768 s when uncalibrated, unwrapped
over 2²⁴) relative to the first sample; ``Timestamp_Unix`` (ms) is used when there is no device
clock column.

Clipping: the low-noise accelerometer (``Accel_LN``) clips at its fixed ±2 g; the other IMU
channels' ranges are not in the export, so their clip levels come from flat tops in the data
(:mod:`shimmerlive.algorithms.saturation`); both go in ``extra["clip_levels"]``.
"""

from __future__ import annotations

import datetime
import logging
import re
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from shimmerlive.algorithms.saturation import EXTRA_KEY as CLIP_LEVELS_KEY
from shimmerlive.algorithms.saturation import channel_levels, encode_levels
from shimmerlive.errors import InputError, UsageError
from shimmerlive.records import (
    CHANNEL_UNITS,
    PEAKS_KEY,
    DeviceInfo,
    FloatArray,
    counted,
    encode_peaks,
)
from shimmerlive.sources.base import InputOptions, SourceItem
from shimmerlive.sources.generic_csv import (
    DeviceArrays,
    interleave_blocks,
    normalise_unit,
    parse_numeric_rows,
    read_text,
    side_from_name,
    skipped_samples,
    sniff_delimiter,
    split_rows,
    strip_trailing_empty,
    to_float,
    total_of,
)
from shimmerlive.sources.resample import estimate_rate_hz

logger = logging.getLogger(__name__)

TICKS_PER_S = 32768.0

_CHANNEL_PATTERNS = [
    r"Timestamp(?:Sync)?(?:_Unix|_FormattedUnix|_RTC)?",
    r"System_Timestamp(?:_Plot|_Unix|_FormattedUnix)?",
    r"RealTime(?:Clock)?(?:_Sync)?",
    r"Accel_(?:LN|WR|MPU)_[XYZ]",
    r"Accel_[XYZ]",
    r"Gyro_(?:MPU_)?[XYZ]",
    r"Mag_(?:MPU_)?[XYZ]",
    r"Battery",
    r"VSenseBatt",
    r"GSR_(?:Range|Skin_Conductance|Skin_Resistance|Raw)",
    r"PPG_A\d+",
    r"PPG(?:to|_)HR\w*",
    r"PPG_IBI\w*",
    r"Int_Exp_A\d+",
    r"Ext_Exp_A\d+",
    r"(?:Pressure|Temperature)_BMP\d+",
    r"(?:EMG|ECG|EXG\d?|ExG\d?|Test|Respiration|ECG_RESP)[\w\-]*_(?:24|16)BIT",
    r"EXG\d_Status|ExG\d_Status",
    r"Bridge_Amplifier_(?:High|Low)|Strain_Gauge_(?:High|Low)",
    r"(?:Quat|Euler|Axis_Angle)_\w+",
    r"Heart_Rate|Event_Marker",
]
_CHANNEL_RE = re.compile("^(?:" + "|".join(_CHANNEL_PATTERNS) + ")$", re.IGNORECASE)
_FORMAT_RE = re.compile(r"^(?P<rest>.+)_(?P<fmt>CAL|UNCAL)$", re.IGNORECASE)

_IMU = {
    "accel_ln": "Accel_LN_",
    "accel_wr": "Accel_WR_",
    "gyro": "Gyro_",
    "mag": "Mag_",
    "accel_mpu": "Accel_MPU_",
    "mag_mpu": "Mag_MPU_",
}
_EXPECTED_UNITS = {
    "accel_ln": {"m/(s^2)", "m/s^2", "m/s2", "m/s²", "m/(sec^2)"},
    "accel_wr": {"m/(s^2)", "m/s^2", "m/s2", "m/s²", "m/(sec^2)"},
    "accel_mpu": {"m/(s^2)", "m/s^2", "m/s2", "m/s²", "m/(sec^2)"},
    "gyro": {"deg/s", "deg/sec", "°/s"},
}
_MAG_TO_GAUSS = {"local_flux": 1.0, "local": 1.0, "gauss": 1.0, "ga": 1.0, "ut": 0.01, "µt": 0.01}
_DEFAULT_RANGES = {"accel_ln": 0, "accel_wr": 0, "gyro": 1, "mag": 1}  # firmware defaults


@dataclass(frozen=True, slots=True)
class ConsensysColumn:
    """One column of a Consensys export."""

    index: int
    header: str
    device: str
    channel: str
    calibrated: bool
    unit: str = ""
    default_calibration: bool = False  # unit had a trailing '*'


def split_column_name(name: str) -> tuple[str, str, bool] | None:
    """``"Shimmer_952D_Accel_LN_X_CAL"`` → (``"Shimmer_952D"``, ``"Accel_LN_X"``, True).

    None when the name does not end in a known channel and ``_CAL``/``_UNCAL``.
    """
    m = _FORMAT_RE.match(name.strip())
    if not m:
        return None
    rest, calibrated = m.group("rest"), m.group("fmt").upper() == "CAL"
    parts = rest.split("_")
    for i in range(1, len(parts)):  # longest channel first, device keeps ≥ 1 part
        channel = "_".join(parts[i:])
        if _CHANNEL_RE.match(channel):
            return "_".join(parts[:i]), channel, calibrated
    return None


def parse_header(
    names: list[str], units: list[str] | None, path: str, names_line: int
) -> list[ConsensysColumn]:
    """Columns of a Consensys names row (and units row)."""
    split = [split_column_name(n) for n in names]
    devices = sorted({s[0] for s in split if s}, key=len, reverse=True)
    if not devices:
        raise InputError(
            f"{path}: line {names_line}: column names do not follow "
            "<Device>_<Channel>_<CAL|UNCAL> (e.g. Shimmer_952D_Accel_LN_X_CAL); not a Consensys "
            "export — for other CSV files use --input-format csv"
        )
    cols: list[ConsensysColumn] = []
    for i, name in enumerate(names):
        s = split[i]
        if s is None:
            m = _FORMAT_RE.match(name.strip())
            dev = next((d for d in devices if m and m.group("rest").startswith(d + "_")), None)
            if m is None or dev is None:
                if name.strip():
                    logger.debug("%s: column %r is not a Consensys channel; ignored", path, name)
                continue
            s = (dev, m.group("rest")[len(dev) + 1 :], m.group("fmt").upper() == "CAL")
        unit = units[i].strip() if units is not None and i < len(units) else ""
        cols.append(
            ConsensysColumn(
                index=i,
                header=name.strip(),
                device=s[0],
                channel=s[1],
                calibrated=s[2],
                unit=unit,
                default_calibration=unit.endswith("*"),
            )
        )
    return cols


@dataclass
class ConsensysSource:
    """A Consensys CSV export, read into memory at construction."""

    path: str
    options: InputOptions = field(default_factory=InputOptions)
    format: str = "consensys"
    devices: list[DeviceInfo] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    _data: list[DeviceArrays] = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        self._data = _read(self.path, self.options, self.warnings)
        self.devices = [d.info for d in self._data]

    @property
    def total_samples(self) -> int | None:
        """The samples it will yield (for a progress bar)."""
        return total_of(self._data)

    def items(self) -> Iterator[SourceItem]:
        yield from interleave_blocks(self._data)


def looks_like_consensys(text_head: str) -> bool:
    """True for a text whose first lines are a ``sep=`` line or Consensys column names."""
    lines = text_head.splitlines()[:3]
    if not lines:
        return False
    if lines[0].strip().strip('"').lower().startswith("sep="):
        return True
    delim = sniff_delimiter(lines)
    names = split_rows(lines[:1], delim)[0]
    hits = sum(1 for n in names if split_column_name(n))
    return hits >= 2 and hits >= len([n for n in names if n.strip()]) // 2


def _read(path: str, options: InputOptions, warnings: list[str]) -> list[DeviceArrays]:
    text = read_text(path)
    lines = text.splitlines()
    if not any(ln.strip() for ln in lines):
        raise InputError(f"{path}: empty file")
    first = lines[0]
    start = 0
    m = re.match(r'^\s*"?sep=(.?)', first, re.IGNORECASE)
    if m:
        delim = m.group(1)
        if delim in ("", '"') or delim not in ",;\t|":
            raise InputError(f"{path}: line 1: cannot read the delimiter from {first[:20]!r}")
        start = 1
    else:
        delim = sniff_delimiter(lines)
    if len(lines) <= start:
        raise InputError(f"{path}: line {start + 1}: no column names after the sep= line")
    rows = split_rows(lines[start:], delim)
    names_line = start + 1
    names = rows[0]
    # a locale with decimal commas exports `sep=;` and 0,0 (it read "Timestamp is not a
    # number ('0,0')", and --input-format csv was refused as a Consensys export)
    decimal_comma = delim != "," and any(
        "," in cell for row in rows[1:6] for cell in row if _numeric_or_empty([cell], True)
    )
    units: list[str] | None = None
    data_start = 1
    if len(rows) > 1 and not _numeric_or_empty(rows[1], decimal_comma):
        units = rows[1]
        data_start = 2
    if names and names[-1].strip() == "":
        strip_trailing_empty(rows)
        names = rows[0]
        units = rows[1] if units is not None else None
    if units is not None and len(units) != len(names):
        raise InputError(
            f"{path}: line {names_line + 1}: units row has {len(units)} fields but the names "
            f"row has {len(names)}"
        )
    cols = parse_header(names, units, path, names_line)
    if units is None:
        warnings.append(
            f"{path}: line {names_line + 1}: no units row under the column names; read with "
            "the Consensys units (ms, m/(s^2), deg/s, local_flux, mV) — check the export"
        )
    data_rows = rows[data_start:]
    first_data_line = names_line + data_start
    numeric = [c for c in cols if "Formatted" not in c.channel]
    values = parse_numeric_rows(
        data_rows,
        first_line=first_data_line,
        ncols=len(names),
        path=path,
        warnings=warnings,
        columns=[c.index for c in numeric],
        names=[c.header for c in numeric],
        decimal_comma=decimal_comma,
    )
    if len(values) == 0:
        raise InputError(f"{path}: line {first_data_line}: no data rows")
    pos = {c.index: k for k, c in enumerate(numeric)}
    formatted = [c for c in cols if "Formatted" in c.channel]
    if formatted:
        extra_cols = [
            _parse_formatted_times(path, c, data_rows[: len(values)], first_data_line)
            for c in formatted
        ]
        for k, c in enumerate(formatted):
            pos[c.index] = values.shape[1] + k
        values = np.column_stack([values, *extra_cols])
        numeric = numeric + formatted
    device_names = list(dict.fromkeys(c.device for c in numeric))
    if options.device and len(device_names) > 1:
        if options.device not in device_names:
            raise UsageError(
                f"{path}: --device {options.device} is not one of the devices in the file "
                f"({', '.join(device_names)})"
            )
        device_names = [options.device]
    out = []
    for dev in device_names:
        dcols = [c for c in numeric if c.device == dev]
        label = options.device if options.device and len(device_names) == 1 else dev
        out.append(
            _device(
                path,
                dev,
                label,
                dcols,
                values,
                pos,
                warnings,
                names_line,
                first_data_line,
                resampling=bool(options.resample_hz),
            )
        )
    return out


def _numeric_or_empty(row: list[str], decimal_comma: bool = False) -> bool:
    for c in row:
        if not c.strip():
            continue
        try:
            to_float(c, decimal_comma)
        except ValueError:
            return False
    return True


def _pick(cols: list[ConsensysColumn], channel: str) -> ConsensysColumn | None:
    cal = [c for c in cols if c.channel.lower() == channel.lower() and c.calibrated]
    if cal:
        return cal[0]
    raw = [c for c in cols if c.channel.lower() == channel.lower()]
    return raw[0] if raw else None


def _device(
    path: str,
    dev: str,
    label: str,
    cols: list[ConsensysColumn],
    values: FloatArray,
    pos: dict[int, int],
    warnings: list[str],
    names_line: int,
    first_data_line: int,
    resampling: bool = False,
) -> DeviceArrays:
    def col(c: ConsensysColumn) -> FloatArray:
        return values[:, pos[c.index]]

    # --- time
    tcol = None
    for channel in (
        "Timestamp",
        "Timestamp_Unix",
        "TimestampSync_Unix",
        "System_Timestamp",
        "Timestamp_FormattedUnix",
        "TimestampSync_FormattedUnix",
    ):
        tcol = _pick(cols, channel)
        if tcol is not None:
            break
    if tcol is None:
        raise InputError(
            f"{path}: line {names_line}: device {dev} has no Timestamp column; export it "
            "from Consensys with the timestamp"
        )
    rows_ok = np.isfinite(col(tcol))
    if not rows_ok.any():
        raise InputError(f"{path}: {tcol.header} has no values")
    raw_t = col(tcol)[rows_ok]
    unit = "ms" if "Formatted" in tcol.channel else normalise_unit(tcol.unit)
    if tcol.channel.lower() == "timestamp" and (not tcol.calibrated or unit == "no_units"):
        ticks = _unwrap_ticks(raw_t)
        t_s = (ticks - ticks[0]) / TICKS_PER_S
    else:
        scale = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "": 1e-3, "no_units": 1e-3}.get(unit)
        if scale is None:
            raise InputError(
                f"{path}: line {names_line + 1}: {tcol.header} has unit {tcol.unit!r}, expected ms"
            )
        t_s = (raw_t - raw_t[0]) * scale
    host_time = tcol.channel.lower() != "timestamp"
    if host_time:
        t_s = _regularise_host_time(path, tcol.header, t_s, warnings)
    dt = np.diff(t_s)
    if np.any(dt <= 0):
        bad = int(np.argmax(dt <= 0)) + 1
        line = first_data_line + int(np.flatnonzero(rows_ok)[bad])
        hint = (
            "host timestamps with gaps and repeats; export the device Timestamp column too"
            if host_time
            else "rows out of order or the file was edited"
        )
        raise InputError(f"{path}: line {line}: {tcol.header} does not increase; {hint}")
    t_s = t_s - t_s[0]
    extra: dict[str, str] = {"source_format": "consensys", "time_column": tcol.header}
    unix = _pick(cols, "Timestamp_Unix")
    if unix is not None and unix.calibrated:
        extra["start_unix_ms"] = repr(float(col(unix)[rows_ok][0]))

    channels: dict[str, FloatArray] = {}
    units: dict[str, str] = {}
    default_cal: list[str] = []
    uncal_notes: list[str] = []
    for name, prefix in _IMU.items():
        axes = [_pick(cols, prefix + a) for a in "XYZ"]
        if not all(axes):
            continue
        axes_c = [a for a in axes if a is not None]
        arr = np.stack([col(a)[rows_ok] for a in axes_c], axis=1)
        calibrated = all(a.calibrated for a in axes_c)
        if any(a.default_calibration for a in axes_c):
            default_cal.append(name)
        if calibrated:
            arr = _check_units(path, names_line, name, axes_c, arr)
        elif name in ("accel_ln", "accel_wr", "gyro", "mag"):
            arr = _default_calibrate(name, arr)
            uncal_notes.append(name)
        unit_name = CHANNEL_UNITS.get(name, "gauss" if "mag" in name else "m/s²")
        if name in CHANNEL_UNITS:
            channels[name] = arr
            units[name] = unit_name
        else:  # channels beyond the standard four are scalar signals, one per axis
            for k, a in enumerate("xyz"):
                channels[f"{name}_{a}"] = np.ascontiguousarray(arr[:, k])
                units[f"{name}_{a}"] = unit_name
    batt = _pick(cols, "Battery") or _pick(cols, "VSenseBatt")
    if batt is not None:
        b = col(batt)[rows_ok]
        if not batt.calibrated:
            from shimmerlive.device.calibration import battery_mv

            b = battery_mv(b)
        channels["battery"] = b
        units["battery"] = "mV"
    taken = {"timestamp", "battery", "vsensebatt"}
    for c in cols:
        low = c.channel.lower()
        if (
            low in taken
            or low.startswith("timestamp")
            or any(c.channel.startswith(p) for p in _IMU.values())
        ):
            continue
        best = _pick(cols, c.channel)
        if best is not c:
            continue
        taken.add(low)
        channels[low] = col(c)[rows_ok]
        units[low] = c.unit.strip().rstrip("*").strip() or ("no_units" if not c.calibrated else "")
    if uncal_notes:
        warnings.append(
            f"{path}: {dev}: uncalibrated columns ({', '.join(uncal_notes)}) calibrated with the "
            "Shimmer3 default calibration (LSM303AH board, WR ±2 g, gyro ±500 deg/s); export "
            "calibrated data from Consensys for the unit's own calibration"
        )
    gaps = np.zeros(len(t_s), dtype=bool)
    for name in ("accel_ln", "accel_wr", "gyro", "mag"):
        if name in channels:
            gaps |= ~np.isfinite(channels[name]).all(axis=1)
    if gaps.any():
        line = first_data_line + int(np.flatnonzero(rows_ok)[int(np.argmax(gaps))])
        warnings.append(
            f"{path}: {dev}: {counted(int(gaps.sum()), 'row')} with empty or non-finite IMU "
            f"values (first at line {line}); --resample interpolates over them"
        )
    dropped = int((~rows_ok).sum())
    if dropped:
        warnings.append(f"{path}: {dev}: {dropped} rows without a timestamp skipped")
    if len(channels) == 0:
        raise InputError(f"{path}: device {dev} has no sensor columns")
    rate = estimate_rate_hz(t_s)
    # where each axis clips: the low-noise accelerometer at its fixed ±2 g; the wide-range
    # accelerometer, gyroscope and magnetometer (whose ranges the export does not keep) where
    # the data show flat tops (algorithms/saturation.py)
    levels, mixed = channel_levels(channels, rate, known_ln=True)
    if levels:
        extra[CLIP_LEVELS_KEY] = encode_levels(levels, mixed)
    extra[PEAKS_KEY] = encode_peaks(channels)  # the plots' ranges (the export has none)
    info = DeviceInfo(
        device=label,
        name=dev,
        side=side_from_name(dev),
        sample_rate_hz=rate,
        channels=tuple(channels),
        extra={**extra, **({"default_calibration": ",".join(default_cal)} if default_cal else {})},
    )
    # the device clock skips the samples of packets lost on the way (a host clock, regularised
    # above, cannot tell them from its own jitter)
    seq = (
        None
        if host_time
        else skipped_samples(path, dev, t_s, rate, warnings, tcol.header, resampling=resampling)
    )
    return DeviceArrays(info=info, t_s=t_s, channels=channels, units=units, seq=seq)


_DATE_FORMATS = (
    "%Y/%m/%d %H:%M:%S.%f",
    "%Y-%m-%d %H:%M:%S.%f",
    "%Y/%m/%d %H:%M:%S",
    "%Y-%m-%d %H:%M:%S",
    "%d/%m/%Y %H:%M:%S.%f",
)


def _parse_formatted_times(
    path: str, col: ConsensysColumn, rows: list[list[str]], first_line: int
) -> FloatArray:
    """A ``Timestamp_FormattedUnix`` column (``yyyy/mm/dd hh:mm:ss.000``) as ms (UTC)."""
    out = np.full(len(rows), np.nan)
    fmt: str | None = None
    for i, row in enumerate(rows):
        text = row[col.index].strip() if col.index < len(row) else ""
        if not text:
            continue
        for f in (fmt,) if fmt else _DATE_FORMATS:
            try:
                when = datetime.datetime.strptime(text, f).replace(tzinfo=datetime.UTC)
            except ValueError:
                continue
            fmt = f
            out[i] = when.timestamp() * 1000.0
            break
        else:
            raise InputError(
                f"{path}: line {first_line + i}: {col.header} is not a date and time "
                f"({text[:30]!r})"
            )
    return out


def _regularise_host_time(
    path: str, header: str, t_s: FloatArray, warnings: list[str]
) -> FloatArray:
    """Unix timestamps are host times in whole ms: jittery, sometimes repeated. When they fit
    a constant rate (every sample within 0.25 s, or 10 periods, of the straight line through
    the first and last), the samples are put on that line (the unit samples at a constant
    rate); otherwise they are returned unchanged."""
    n = len(t_s)
    if n < 3:
        return t_s
    dt = np.diff(t_s)
    med = float(np.median(dt))
    if med > 0 and np.all(dt > 0) and np.all(np.abs(dt - med) <= 0.05 * med):
        return t_s
    span = float(t_s[-1] - t_s[0])
    if span <= 0:
        return t_s
    period = span / (n - 1)
    line = t_s[0] + period * np.arange(n)
    if float(np.max(np.abs(t_s - line))) <= max(0.25, 10 * period):
        warnings.append(
            f"{path}: {header} holds Unix times in whole ms (jittery or repeated); samples "
            f"placed at the constant rate they fit, {1 / period:.6g} Hz"
        )
        return line - line[0]
    return t_s


def _check_units(
    path: str, names_line: int, name: str, axes: list[ConsensysColumn], arr: FloatArray
) -> FloatArray:
    unit = normalise_unit(axes[0].unit)
    if not unit:
        return arr
    if name in _EXPECTED_UNITS:
        if unit not in _EXPECTED_UNITS[name]:
            raise InputError(
                f"{path}: line {names_line + 1}: {axes[0].header} is marked calibrated but has "
                f"unit {axes[0].unit!r}; expected {sorted(_EXPECTED_UNITS[name])[0]}"
            )
        return arr
    if name.startswith("mag"):
        if unit not in _MAG_TO_GAUSS:
            raise InputError(
                f"{path}: line {names_line + 1}: {axes[0].header} has unit {axes[0].unit!r}; "
                "expected local_flux, gauss or uT"
            )
        return arr * _MAG_TO_GAUSS[unit]
    return arr


def _default_calibrate(name: str, raw: FloatArray) -> FloatArray:
    from shimmerlive.device.calibration import default_calibration

    cal = default_calibration(name, _DEFAULT_RANGES[name], chipset="lsm303ah")
    return cal.calibrate(raw)


def _unwrap_ticks(raw: FloatArray) -> FloatArray:
    """Unwrap a 24-bit (or 16-bit, when every value fits) tick counter."""
    steps = np.diff(raw)
    bits = 16 if float(np.nanmax(raw)) < 65536 and np.any(steps < 0) else 24
    period = float(1 << bits)
    wraps = np.concatenate([[0.0], np.cumsum(steps < 0)])
    return raw + wraps * period
