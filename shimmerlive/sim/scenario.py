"""Scenario model and TOML loader (format: docs/interfaces.md, "Scenario file").

A scenario is a sample rate, a seed, one sensor (placement, side, mounting, noise preset) and a
sequence of segments: ``stand`` (still, for ``seconds``) and ``walk`` (a path of straight legs
and turns at a cadence). Built-in scenarios live as TOML files beside this module.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from shimmerlive.errors import ConfigError, UsageError

Placement = Literal["ankle", "foot"]
Side = Literal["left", "right"]
NoisePreset = Literal["shimmer3", "none"]
PathStep = tuple[Literal["straight", "turn"], float]

BUILTIN_SCENARIOS = ("thesis", "demo")
GYRO_RANGES_DPS = (250, 500, 1000, 2000)
ACCEL_WR_RANGES_G = (2, 4, 8, 16)
MAX_DIVIDER = 65535
MAX_RATE_HZ = 2048.0
"""Fastest simulated rate (the Shimmer3's fastest practical IMU rate)."""


@dataclass(frozen=True, slots=True)
class SensorSpec:
    """The one simulated Shimmer3: where it sits and how good it is.

    ``mount_rpy_deg`` is the sensor's rotation on the limb (roll, pitch, yaw; ZYX) relative to
    the limb frame (x forward, y left, z up along the shank or out of the instep).
    """

    placement: Placement = "ankle"
    side: Side = "right"
    mount_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise: NoisePreset = "shimmer3"
    accel_wr_range_g: int = 16
    gyro_range_dps: int = 2000
    #: the foot steps off this fraction of a gait cycle after the walk's start (0.5: the
    #: other foot of a subject whose first foot has 0); its walks end as much later
    lag_strides: float = 0.0


@dataclass(frozen=True, slots=True)
class StandSegment:
    """Standing still for ``seconds`` (quiet sway only)."""

    seconds: float
    label: str = ""
    kind: Literal["stand"] = "stand"


@dataclass(frozen=True, slots=True)
class WalkSegment:
    """Walking ``path`` at ``cadence_ppm`` steps (both feet) per minute.

    ``path`` is a sequence of ``("straight", metres)`` and ``("turn", degrees, positive left)``.
    ``stride_length_m`` ``None`` means the default for the cadence
    (:func:`default_stride_length_m`).
    """

    label: str
    cadence_ppm: float
    path: tuple[PathStep, ...]
    stride_length_m: float | None = None
    kind: Literal["walk"] = "walk"

    @property
    def effective_stride_length_m(self) -> float:
        if self.stride_length_m is not None:
            return self.stride_length_m
        return default_stride_length_m(self.cadence_ppm)


Segment = StandSegment | WalkSegment


@dataclass(frozen=True, slots=True)
class Scenario:
    """A complete simulated session."""

    name: str
    sample_rate_hz: float
    seed: int
    sensor: SensorSpec
    segments: tuple[Segment, ...]

    @property
    def walks(self) -> tuple[WalkSegment, ...]:
        return tuple(s for s in self.segments if isinstance(s, WalkSegment))

    def estimated_duration_s(self) -> float:
        """About how long the scenario lasts (checked before anything is simulated): the
        standing time, each walk's straight length at its stride length and cadence, and a
        second for every 90° of turning."""
        total = 0.0
        for seg in self.segments:
            if isinstance(seg, StandSegment):
                total += seg.seconds
                continue
            speed_mps = seg.effective_stride_length_m * seg.cadence_ppm / 120.0
            for kind, value in seg.path:
                total += value / speed_mps if kind == "straight" else abs(value) / 90.0
        return total


def with_side(scenario: Scenario, side: str) -> Scenario:
    """The scenario as the unit on ``side`` of the same subject sees it: the scenario's own
    sensor on its side; on the other side the same walks mirrored and half a gait cycle later
    (the feet alternate), so two units simulated with the same seed walk together."""
    if side not in ("left", "right"):
        raise ConfigError(f"side {side!r}: use left or right")
    sensor = scenario.sensor
    if side == sensor.side:
        return scenario
    lag = (sensor.lag_strides + 0.5) % 1.0
    return replace(scenario, sensor=replace(sensor, side=side, lag_strides=lag))  # type: ignore[arg-type]


def default_stride_length_m(cadence_ppm: float) -> float:
    """A plausible stride length for a cadence: 0.6 m + 7 mm per step/min, within 0.4–1.8 m
    (≈ 1.09 m at 70 ppm, 1.30 m at 100 ppm, 1.37 m at 110 ppm)."""
    return min(1.8, max(0.4, 0.6 + 0.007 * cadence_ppm))


def clock_divider(sample_rate_hz: float) -> int:
    """The Shimmer3 clock divider for a rate: ``round(32768 / rate)``."""
    return round(32768.0 / sample_rate_hz)


# ----------------------------------------------------------------------------- loading


def load_scenario(name_or_path: str) -> Scenario:
    """Load a built-in scenario (``"thesis"``, ``"demo"``) or a scenario TOML file.

    Raises
    ------
    UsageError
        The name is none of the built-in scenarios' and no file.
    ConfigError
        The file cannot be read, or its content is invalid; the message names the file, the
        key and the fix.
    """
    if name_or_path in BUILTIN_SCENARIOS:
        text = (
            resources.files(__package__)
            .joinpath(f"scenarios/{name_or_path}.toml")
            .read_text(encoding="utf-8")
        )
        return parse_scenario(text, source=f"built-in scenario '{name_or_path}'", name=name_or_path)
    path = Path(name_or_path)
    if not path.is_file():
        if path.suffix.lower() != ".toml" and not path.exists():
            # a name that is none of the built-in ones: the argument is wrong (exit 2), where
            # a scenario file that is missing or bad is a bad input (exit 3)
            raise UsageError(
                f"unknown scenario '{name_or_path}': use one of "
                f"{', '.join(BUILTIN_SCENARIOS)} or the path of a scenario .toml file"
            )
        if path.is_dir():
            raise ConfigError(
                f"{name_or_path}: is a directory, not a scenario file; "
                "give the path of a .toml file"
            )
        raise ConfigError(f"{name_or_path}: scenario file not found; check the path")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{name_or_path}: cannot read the scenario file ({exc})") from exc
    return parse_scenario(text, source=str(path), name=path.stem)


def parse_scenario(text: str, *, source: str = "<scenario>", name: str = "scenario") -> Scenario:
    """Parse and validate scenario TOML text; ``source`` names it in error messages."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML ({exc}); fix the syntax") from exc
    return scenario_from_dict(data, source=source, name=name)


def _fail(source: str, key: str, problem: str, fix: str) -> ConfigError:
    return ConfigError(f"{source}: {key}: {problem}; {fix}")


def _check_keys(source: str, where: str, table: dict[str, Any], allowed: tuple[str, ...]) -> None:
    for key in table:
        if key not in allowed:
            raise _fail(source, f"{where}{key}", "unknown key", f"use one of {', '.join(allowed)}")


def _number(
    source: str, key: str, value: Any, *, lo: float, hi: float, unit: str, lo_open: bool = False
) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _fail(source, key, f"expected a number, got {value!r}", f"write a number in {unit}")
    try:
        v = float(value)
    except OverflowError:  # an integer of hundreds of digits (TOML allows it)
        v = math.inf
    bad = (v <= lo if lo_open else v < lo) or v > hi or not math.isfinite(v)
    if bad:
        lo_txt = f"> {lo:g}" if lo_open else f">= {lo:g}"
        problem = f"{v:g} is negative" if v < 0 <= lo else f"{v:g} is out of range"
        raise _fail(source, key, problem, f"give a value {lo_txt} and <= {hi:g} {unit}")
    return v


def _string(source: str, key: str, value: Any, choices: tuple[str, ...] | None = None) -> str:
    if not isinstance(value, str):
        raise _fail(source, key, f"expected a string, got {value!r}", "write it in double quotes")
    if choices is not None and value not in choices:
        raise _fail(
            source,
            key,
            f"'{value}' is not allowed",
            f"use one of {', '.join(repr(c) for c in choices)}",
        )
    return value


def _path(source: str, key: str, value: Any) -> tuple[PathStep, ...]:
    example = 'e.g. path = [["straight", 8], ["turn", 90], ["straight", 8]]'
    if not isinstance(value, list) or not value:
        raise _fail(
            source,
            key,
            'expected a non-empty list of ["straight", m] or ["turn", deg] pairs',
            example,
        )
    steps: list[PathStep] = []
    for i, item in enumerate(value):
        k = f"{key}[{i + 1}]"  # numbered from 1, as the segments and the steps are
        if (
            not isinstance(item, list)
            or len(item) != 2
            or not isinstance(item[0], str)
            or isinstance(item[1], bool)
            or not isinstance(item[1], int | float)
        ):
            raise _fail(source, k, f"cannot parse {item!r}", example)
        try:
            kind, amount = item[0], float(item[1])
        except OverflowError:  # an integer of hundreds of digits
            kind, amount = item[0], math.inf
        if kind == "straight":
            _number(source, k, amount, lo=0.0, hi=10000.0, unit="m", lo_open=True)
            steps.append(("straight", amount))
        elif kind == "turn":
            _number(source, k, amount, lo=-360.0, hi=360.0, unit="degrees")
            if amount == 0.0:
                raise _fail(source, k, "a turn of 0 degrees", "remove it or give an angle")
            steps.append(("turn", amount))
        else:
            raise _fail(
                source,
                k,
                f"unknown path element '{kind}'",
                'use "straight" (metres) or "turn" (degrees, positive left)',
            )
    if not any(s[0] == "straight" for s in steps):
        raise _fail(source, key, "the path has no straight leg", 'add ["straight", metres]')
    return tuple(steps)


def parse_path(source: str, key: str, value: Any) -> tuple[PathStep, ...]:
    """A walk's path, ``[["straight", metres], ["turn", degrees], …]`` (turns positive left),
    checked as a scenario's is: an error names ``source`` and ``key`` (a protocol's walks take
    the same paths)."""
    return _path(source, key, value)


def path_vertices(
    path: Sequence[PathStep],
    start_xy: tuple[float, float] = (0.0, 0.0),
    heading_rad: float = math.pi / 2,
) -> tuple[list[tuple[float, float]], tuple[float, float], float]:
    """The corners of ``path`` walked from ``start_xy`` facing ``heading_rad`` (from east,
    positive left; north by default), as the simulator lays a walk out: the vertices (the start
    first, then the end of each straight leg), and where and facing which way the walk ends."""
    x, y = start_xy
    heading = heading_rad
    vertices = [(float(x), float(y))]
    for kind, amount in path:
        if kind == "turn":
            heading += math.radians(amount)
        else:
            x, y = x + amount * math.cos(heading), y + amount * math.sin(heading)
            vertices.append((float(x), float(y)))
    return vertices, (float(x), float(y)), heading


def scenario_from_dict(
    data: dict[str, Any], *, source: str = "<scenario>", name: str = "scenario"
) -> Scenario:
    """Validate a decoded TOML table and build the :class:`Scenario`."""
    _check_keys(source, "", data, ("sample_rate_hz", "seed", "sensor", "segment"))
    rate = _number(
        source,
        "sample_rate_hz",
        data.get("sample_rate_hz", 51.2),
        lo=32768.0 / MAX_DIVIDER,
        hi=MAX_RATE_HZ,
        unit="Hz",
        lo_open=False,
    )
    if clock_divider(rate) < 1:
        raise _fail(source, "sample_rate_hz", f"{rate:g} Hz is too fast", "use <= 2048 Hz")
    seed_raw = data.get("seed", 1)
    if isinstance(seed_raw, bool) or not isinstance(seed_raw, int) or seed_raw < 0:
        raise _fail(
            source,
            "seed",
            f"expected a non-negative integer, got {seed_raw!r}",
            "write e.g. seed = 1",
        )

    sensor_raw = data.get("sensor", {})
    if not isinstance(sensor_raw, dict):
        raise _fail(source, "sensor", "expected a table", "write a [sensor] section")
    sensor_keys = (
        "placement",
        "side",
        "mount_rpy_deg",
        "noise",
        "accel_wr_range_g",
        "gyro_range_dps",
        "lag_strides",
    )
    _check_keys(source, "sensor.", sensor_raw, sensor_keys)
    placement = _string(
        source, "sensor.placement", sensor_raw.get("placement", "ankle"), ("ankle", "foot")
    )
    side = _string(source, "sensor.side", sensor_raw.get("side", "right"), ("left", "right"))
    noise = _string(
        source, "sensor.noise", sensor_raw.get("noise", "shimmer3"), ("shimmer3", "none")
    )
    mount = sensor_raw.get("mount_rpy_deg", [0, 0, 0])
    if (
        not isinstance(mount, list)
        or len(mount) != 3
        or any(isinstance(m, bool) or not isinstance(m, int | float) for m in mount)
    ):
        raise _fail(
            source,
            "sensor.mount_rpy_deg",
            f"expected three numbers, got {mount!r}",
            "write e.g. mount_rpy_deg = [0, 0, 0] (roll, pitch, yaw in degrees)",
        )
    for i, m in enumerate(mount):
        _number(source, f"sensor.mount_rpy_deg[{i}]", m, lo=-360.0, hi=360.0, unit="degrees")
    wr = sensor_raw.get("accel_wr_range_g", 16)
    if wr not in ACCEL_WR_RANGES_G or isinstance(wr, bool):
        raise _fail(
            source,
            "sensor.accel_wr_range_g",
            f"{wr!r} is not a range of the chip",
            f"use one of {', '.join(map(str, ACCEL_WR_RANGES_G))}",
        )
    gr = sensor_raw.get("gyro_range_dps", 2000)
    if gr not in GYRO_RANGES_DPS or isinstance(gr, bool):
        raise _fail(
            source,
            "sensor.gyro_range_dps",
            f"{gr!r} is not a range of the chip",
            f"use one of {', '.join(map(str, GYRO_RANGES_DPS))}",
        )
    lag = sensor_raw.get("lag_strides", 0.0)
    lag = _number(source, "sensor.lag_strides", lag, lo=0.0, hi=0.99, unit="gait cycles")
    sensor = SensorSpec(
        placement=placement,  # type: ignore[arg-type]
        side=side,  # type: ignore[arg-type]
        mount_rpy_deg=(float(mount[0]), float(mount[1]), float(mount[2])),
        noise=noise,  # type: ignore[arg-type]
        accel_wr_range_g=int(wr),
        gyro_range_dps=int(gr),
        lag_strides=lag,
    )

    seg_raw = data.get("segment", [])
    if not isinstance(seg_raw, list):
        raise _fail(
            source,
            "segment",
            f"expected [[segment]] tables, got {seg_raw!r}",
            'write [[segment]] sections with kind = "stand" or "walk"',
        )
    if not seg_raw:
        raise _fail(
            source, "segment", "no segments", 'add [[segment]] tables with kind = "stand" or "walk"'
        )
    segments: list[Segment] = []
    n_walk = 0
    for i, seg in enumerate(seg_raw):
        where = f"segment {i + 1}"  # 1-based, as a protocol's "step 3"
        if not isinstance(seg, dict):
            raise _fail(source, where, "expected a table", "write [[segment]] sections")
        kind = _string(source, f"{where}.kind", seg.get("kind", ""), ("stand", "walk"))
        if kind == "stand":
            _check_keys(source, f"{where}.", seg, ("kind", "seconds", "label"))
            if "seconds" not in seg:
                raise _fail(source, f"{where}.seconds", "missing", "give the standing time")
            secs = _number(
                source,
                f"{where}.seconds",
                seg["seconds"],
                lo=0.0,
                hi=86400.0,
                unit="s",
                lo_open=True,
            )
            label = _string(source, f"{where}.label", seg.get("label", ""))
            segments.append(StandSegment(seconds=secs, label=label))
        else:
            n_walk += 1
            _check_keys(
                source,
                f"{where}.",
                seg,
                ("kind", "label", "cadence_ppm", "stride_length_m", "path"),
            )
            if "cadence_ppm" not in seg:
                raise _fail(
                    source,
                    f"{where}.cadence_ppm",
                    "missing",
                    "give the cadence in steps/min, e.g. cadence_ppm = 100",
                )
            cad = _number(
                source,
                f"{where}.cadence_ppm",
                seg["cadence_ppm"],
                lo=30.0,
                hi=180.0,
                unit="steps/min",
            )
            sl: float | None = None
            if "stride_length_m" in seg:
                sl = _number(
                    source,
                    f"{where}.stride_length_m",
                    seg["stride_length_m"],
                    lo=0.2,
                    hi=2.5,
                    unit="m",
                )
            if "path" not in seg:
                raise _fail(
                    source,
                    f"{where}.path",
                    "missing",
                    'e.g. path = [["straight", 8], ["turn", 90], ["straight", 8]]',
                )
            path = _path(source, f"{where}.path", seg["path"])
            label = _string(source, f"{where}.label", seg.get("label", f"walk {n_walk}"))
            segments.append(
                WalkSegment(label=label, cadence_ppm=cad, path=path, stride_length_m=sl)
            )
    return Scenario(
        name=name, sample_rate_hz=rate, seed=int(seed_raw), sensor=sensor, segments=tuple(segments)
    )
