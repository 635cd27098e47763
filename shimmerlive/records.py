"""Plain data passed between threads and layers.

Records are immutable value objects with no behaviour beyond small conveniences. Pure modules
(device codec, algorithms, simulator) produce and consume them; sources, the pipeline and sinks
move them around. Nothing here imports threading, serial, rerun, mcap or Qt, or reads the clock.

Units are part of the names or documented per field: times in seconds (``*_s``) or host
nanoseconds (``*_ns``), lengths in metres, accelerations in m/s², angular rates in deg/s on the
signal channels (as Shimmer's software reports them) and rad/s inside the algorithms.

Standard channel names of a :class:`SampleBlock` (calibrated, sensor frame):

=============  ========  =====================================================
name           shape     unit / meaning
=============  ========  =====================================================
``accel_ln``   (N, 3)    m/s², low-noise accelerometer (±2 g, may clip)
``accel_wr``   (N, 3)    m/s², wide-range accelerometer
``gyro``       (N, 3)    deg/s
``mag``        (N, 3)    local flux (gauss), as Shimmer calibrates it
``battery``    (N,)      mV
other          (N,)      any other Shimmer3 channel by its protocol name, unit in ``units``
=============  ========  =====================================================
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import MISSING, dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

IMU_CHANNELS = ("accel_ln", "accel_wr", "gyro", "mag")
CHANNEL_UNITS = {
    "accel_ln": "m/s²",
    "accel_wr": "m/s²",
    "gyro": "deg/s",
    "mag": "gauss",
    "battery": "mV",
}


NAN = float("nan")


def wire(number: int | tuple[int, ...], default: Any = MISSING, **meta: Any) -> Any:
    """A record field with its protobuf field number in the recording (``number``; a tuple for
    a pair such as ``position_xy_m``, stored as ``position_x_m`` / ``position_y_m``).

    These numbers are frozen: a recording written today must decode tomorrow
    (``tests/test_records_schema.py`` fails if one changes). A new field takes the next free
    number; the report, the stride CSV, the recording's protobuf schema and its reader all
    follow from the record (:mod:`shimmerlive.recording_schema`, :mod:`shimmerlive.report`).
    ``meta`` may carry ``names`` (the protobuf names of a pair's parts) and ``report=False``
    (kept out of the report and the CSV).
    """
    metadata = {"proto": number, **meta}
    if default is MISSING:
        return field(metadata=metadata)
    return field(default=default, metadata=metadata)


@dataclass(frozen=True, slots=True)
class RawChunk:
    """Bytes exactly as received from (or sent to) one device, with the host receive time.

    ``direction`` is ``"rx"`` for bytes from the device, ``"tx"`` for commands sent to it.
    """

    device: str
    host_time_ns: int
    data: bytes
    direction: Literal["rx", "tx"] = "rx"


#: the IMU sensors' names in the words of a status table (panel and viewer)
SENSOR_WORDS = {
    "accel_ln": "low-noise accel",
    "accel_wr": "wide-range accel",
    "gyro": "gyro",
    "mag": "mag",
}


#: ``DeviceInfo.extra`` key of a file's extent per channel ("accel_ln=48.3;gyro=554"): the
#: plot ranges of a unit whose sensor ranges the file does not say
PEAKS_KEY = "data_peaks"


def encode_peaks(channels: Mapping[str, npt.ArrayLike]) -> str:
    """The 99.9th percentile of each channel's finite |values|, for :data:`PEAKS_KEY` (the
    largest alone is a heel strike's impact: 158 m/s² on gaitmap's foot against 89 for the
    99.9th percentile)."""
    parts = []
    for name, values in sorted(channels.items()):
        v = np.abs(np.asarray(values, dtype=float))
        v = v[np.isfinite(v)]
        if v.size:
            parts.append(f"{name}={float(np.percentile(v, 99.9)):.6g}")
    return ";".join(parts)


def decode_peaks(text: str) -> dict[str, float]:
    """:func:`encode_peaks` read back (malformed parts are skipped: files are untrusted)."""
    out: dict[str, float] = {}
    for part in text.split(";"):
        name, _, value = part.partition("=")
        try:
            x = float(value)
        except ValueError:
            continue
        if name and np.isfinite(x) and x > 0:
            out[name] = x
    return out


@dataclass(frozen=True, slots=True)
class DeviceInfo:
    """Everything known about one device's configuration, as recorded in a session.

    ``device`` is the session-local label (e.g. ``"right"``); ``name`` the unit's own name.
    ``inquiry`` is the raw inquiry response payload (after the 0x02 response byte),
    ``calibration`` the raw all-calibration payload (bytes as the device sent them), so a
    recording can be decoded again from first principles.
    """

    device: str
    name: str = ""
    placement: str = ""  # "ankle" | "foot" | free text
    side: str = ""  # "left" | "right" | ""
    sample_rate_hz: float = 0.0
    firmware: str = ""
    hardware: str = ""
    timestamp_bytes: int = 3  # 3 for LogAndStream, 2 for BtStream
    channels: tuple[str, ...] = ()  # protocol channel names in packet order
    inquiry: bytes = b""
    calibration: bytes = b""
    ranges: Mapping[str, int] = field(default_factory=dict)  # e.g. {"accel_wr": 0, "gyro": 1}
    extra: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class SampleBlock:
    """A block of consecutive calibrated samples of one device.

    ``t_s`` is sensor time in seconds from the device's first sample (device clock, unwrapped);
    ``seq`` the sample index from the first sample, so a jump larger than one marks lost samples;
    ``host_time_ns`` the host receive time of each sample when known (else ``None``).
    ``channels`` maps a channel name (see the module docstring) to its values; ``units`` gives
    each channel's unit.
    """

    device: str
    t_s: FloatArray
    seq: IntArray
    channels: Mapping[str, FloatArray]
    units: Mapping[str, str] = field(default_factory=lambda: dict(CHANNEL_UNITS))
    host_time_ns: IntArray | None = None

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    def slice(self, start: int, stop: int) -> SampleBlock:
        """The samples ``start:stop`` as a new block (views, no copies)."""
        return SampleBlock(
            device=self.device,
            t_s=self.t_s[start:stop],
            seq=self.seq[start:stop],
            channels={k: v[start:stop] for k, v in self.channels.items()},
            units=self.units,
            host_time_ns=None if self.host_time_ns is None else self.host_time_ns[start:stop],
        )


GaitEventKind = Literal["stance_start", "stance_end", "mid_stance"]


@dataclass(frozen=True, slots=True)
class GaitEvent:
    """A stance-phase event of one foot: initial contact (``stance_start``), terminal contact
    (``stance_end``, toe-off) or the mid-stance instant strides are cut at."""

    device: str = wire(1)
    kind: GaitEventKind = wire(2)
    t_s: float = wire(3)
    sample: int = wire(4)


@dataclass(frozen=True, slots=True)
class StancePhase:
    """One detected (or true) stance phase, from initial to terminal contact."""

    start_s: float
    end_s: float


@dataclass(frozen=True, slots=True)
class Stride:
    """One stride of one foot, mid-stance to mid-stance, with its gait parameters.

    ``position_xy_m`` is the navigation-frame (ENU) position at ``end_s``.
    Optional parameters are ``nan`` when the preset does not estimate them.
    """

    device: str = wire(1, report=False)
    index: int = wire(2)
    walk: int = wire(3)
    start_s: float = wire(4)
    end_s: float = wire(5)
    length_m: float = wire(6)
    velocity_mps: float = wire(7)
    heading_deg: float = wire(8)
    position_xy_m: tuple[float, float] = wire((9, 10), names=("position_x_m", "position_y_m"))
    initial_contact_s: float = wire(11, NAN)
    terminal_contact_s: float = wire(12, NAN)
    stance_time_s: float = wire(13, NAN)
    swing_time_s: float = wire(14, NAN)
    turning_angle_deg: float = wire(15, NAN)
    foot_clearance_m: float = wire(16, NAN)  # the sensor's highest lift above its stance level
    ic_angle_deg: float = wire(17, NAN)  # sensor pitch at initial contact (+ = toe up)
    tc_angle_deg: float = wire(18, NAN)  # sensor pitch at terminal contact (+ = toe up)
    lateral_deviation_m: float = wire(19, NAN)  # sideways drift over the stride (+ = left)

    #: derived values the report and the stride CSV carry after the fields, in this order
    DERIVED = ("duration_s", "cadence_ppm", "stride_time_s", "stance_percent", "max_sensor_lift_m")

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s

    @property
    def stride_time_s(self) -> float:
        """The stride's duration, under gaitmap's name."""
        return self.end_s - self.start_s

    @property
    def max_sensor_lift_m(self) -> float:
        """The sensor's highest lift above its stance level, under gaitmap's name."""
        return self.foot_clearance_m

    @property
    def stance_percent(self) -> float:
        """Stance time as % of the stride time (``nan`` when either is unknown)."""
        d = self.end_s - self.start_s
        return 100.0 * self.stance_time_s / d if d > 0 else float("nan")

    @property
    def cadence_ppm(self) -> float:
        """Steps of both feet per minute implied by this stride (two steps per stride)."""
        return 120.0 / self.duration_s if self.duration_s > 0 else float("nan")


@dataclass(slots=True)
class Pose:
    """Orientation (unit quaternion w, x, y, z; sensor to ENU navigation frame) and position
    (m, ENU) of one device at sensor time ``t_s``.

    Not frozen, unlike the other records: the engine makes one for every third sample, and a
    frozen dataclass's ``__init__`` (``object.__setattr__`` per field) costs 4× a plain one
    (1.1 against 0.3 µs; 3 % of the engine's time). Nothing changes a pose once made."""

    device: str
    t_s: float
    quat_wxyz: tuple[float, float, float, float]
    position_m: tuple[float, float, float]
    velocity_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class Walk:
    """A stretch of walking between standing baselines, with its summary parameters."""

    device: str = wire(1, report=False)
    index: int = wire(2)
    label: str = wire(3)
    start_s: float = wire(4)
    end_s: float = wire(5)
    strides: int = wire(6)
    step_frequency_ppm: float = wire(7)
    stride_duration_s: float = wire(8)
    mean_stride_length_m: float = wire(9)
    mean_stride_velocity_mps: float = wire(10)
    distance_m: float = wire(11)
    start_xy_m: tuple[float, float] = wire((12, 13), names=("start_x_m", "start_y_m"))
    end_xy_m: tuple[float, float] = wire((14, 15), names=("end_x_m", "end_y_m"))
    closure_error_m: float = wire(16)
    #: times the filter restarted inside the walk (after a data gap, with strides of the walk
    #: before and after it): its positions either side are not connected, so
    #: ``closure_error_m`` is not known (NaN; null in the report)
    filter_restarts: int = wire(17, 0)


@dataclass(frozen=True, slots=True)
class Label:
    """A session label (e.g. "walk 70 ppm #1") in force from ``start_s`` to ``end_s`` (``None``
    while open). Times are in the session's sensor time; ``host_time_ns`` when it was set."""

    text: str = wire(1)
    start_s: float = wire(2)
    end_s: float | None = wire(3, None)  # NaN in the recording while open
    host_time_ns: int = wire(4, 0)
    kind: str = wire(5, "")  # "walk" | "baseline" | "" (free label); a protocol step sets it
    target_ppm: float | None = wire(6, None)  # the walk's target cadence (metronome)
    expected_distance_m: float | None = wire(7, None)  # the walk's expected distance

    def same_label(self, other: Label) -> bool:
        """The same label, perhaps in another state: a label comes once when it opens and again
        when it closes (with ``end_s``), with the same text and start."""
        return self.text == other.text and self.start_s == other.start_s


#: a redone protocol walk's label ends so (``cockpit.protocol.StepState.text``): "walk 70 ppm
#: #1 (redo)", "… (redo 2)"
_REDO = re.compile(r" \(redo(?: \d+)?\)$")


def without_redo(text: str) -> str:
    """A walk label without its redo mark: the protocol step's own label, which names the
    walk's path ("walk 70 ppm #1 (redo 2)" → "walk 70 ppm #1")."""
    return _REDO.sub("", text)


_PPM = re.compile(r"(\d+(?:\.\d+)?)\s*(?:ppm|steps/min)\b", re.IGNORECASE)


def analysed_as(info: DeviceInfo) -> str:
    """Where the analysis takes ``info``'s unit to be worn: ``ankle`` when it says so, else
    ``foot`` (the default preset's model for any other or no placement)."""
    return "ankle" if info.placement.strip().lower() == "ankle" else "foot"


def session_with_placement(
    record: Mapping[str, Any], devices: Sequence[DeviceInfo]
) -> dict[str, Any]:
    """A session record with where each unit was worn always: as recorded ("Right ankle", as
    the panel's free text says it) unless its device was analysed as worn elsewhere
    (``process --placement`` overrides the recorded placement), and as analysed for a file or
    a recording made without a session record."""
    session = dict(record)
    if devices:
        worn = dict(session.get("placement") or {})
        for d in devices:
            said = worn.get(d.device)
            # the panel matches its text the same way (any case, within the words)
            agrees = isinstance(said, str) and d.placement.lower() in said.lower()
            if said is None or (d.placement and not agrees):
                worn[d.device] = d.placement
        session["placement"] = worn
    return session


def counted(n: int, noun: str) -> str:
    """``n`` and ``noun``, in the plural unless ``n`` is 1 ("1 sample", "10 samples", "1 row")."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def cadence_in_text(text: str) -> float | None:
    """The target cadence a label names ("walk 70 ppm #1" → 70.0), ``None`` when it names none:
    the target of a typed or ``--label`` label that gives none itself, for the verdict, the
    report and the viewer alike."""
    m = _PPM.search(text)
    return float(m.group(1)) if m else None


def samples_are_points(info: DeviceInfo) -> bool:
    """Whether a device's samples are points of an unfiltered signal, as a Shimmer3's are (its
    gyro runs without its low-pass filter and its accelerometers at an output rate at or above
    the sample rate): every source but a generic CSV or a BIDS-motion file, and one of those
    whose accelerometer columns have Shimmer3 names (``Accel_LN_X`` …). Another device's file
    may hold means over
    each interval or filtered samples (the heel-strike model of the default preset depends on
    it; :func:`shimmerlive.sources.csv_export.write_calibrated_csv` keeps it)."""
    extra = info.extra
    if extra.get("source_format") not in ("csv", "bids-motion"):
        return True
    kinds = {part.split("=", 1)[0] for part in extra.get("columns", "").split(";")}
    return bool(kinds & {"accel_ln", "accel_wr"})


def merge_label(labels: list[Label], label: Label) -> None:
    """Add ``label`` to ``labels`` in place; an earlier state of the same label (its open
    version) is replaced where it stood. Keeping both would leave the open one in force for
    ever, and it would name every walk after it."""
    for i, old in enumerate(labels):
        if old.same_label(label):
            labels[i] = label
            return
    labels.append(label)


@dataclass(frozen=True, slots=True)
class LinkGap:
    """A stretch with no data from a device (link lost and restored, or packets dropped).

    :attr:`kind` tells them apart: ``"link"`` (a link gap: the link gone for a while, or a
    reconnection), ``"packets"`` (lost packets: a skip of the sample counter with reason
    :data:`PACKETS_LOST` over no more than :data:`BRIDGED_GAP_S`, which the filter bridges) or
    ``"mark"`` (nothing lost: a marker, e.g. of implausible samples on a link without CRC).
    """

    device: str = wire(1)
    start_s: float = wire(2)
    end_s: float = wire(3)
    lost_samples: int = wire(4)
    reason: str = wire(5, "")

    @property
    def kind(self) -> Literal["link", "packets", "mark"]:
        if self.lost_samples <= 0:
            return "mark"
        if self.reason == PACKETS_LOST and self.end_s - self.start_s <= BRIDGED_GAP_S:
            return "packets"
        return "link"


#: the reason of a :class:`LinkGap` the unit's sample counter shows while the link stayed up
PACKETS_LOST = "packets lost"
#: lost packets over no longer than this (s) are bridged by the filter (the default preset's
#: ``max_gap_s``); a longer stretch is a link gap
BRIDGED_GAP_S = 0.5


@dataclass(frozen=True, slots=True)
class CalibrationChange:
    """New calibration of one device in force from sensor time ``t_s`` on (e.g. written to the
    unit from the control panel). ``calibration`` is the raw all-calibration payload, as in
    :attr:`DeviceInfo.calibration` (empty when only ``description`` says what changed)."""

    device: str = wire(1)
    t_s: float = wire(2)
    calibration: bytes = wire(4, b"")
    description: str = wire(5, "")
    host_time_ns: int = wire(3, 0)


@dataclass(frozen=True, slots=True)
class UnitStatus:
    """A periodic snapshot of one unit's link and signal health, at sensor time ``t_s``.

    ``packet_rate_hz`` is the rate samples arrived at over the last interval; ``lost_samples``
    and ``reconnects`` count since the start; ``clipped`` counts, per channel (``accel_ln``,
    ``accel_wr``, ``gyro``, ``mag``), the samples with any axis at the end of its range.
    """

    device: str
    t_s: float
    host_time_ns: int
    samples: int
    packet_rate_hz: float
    lost_samples: int = 0
    reconnects: int = 0
    battery_mv: float | None = None
    clipped: Mapping[str, int] = field(default_factory=dict)


Verdict = Literal["valid", "attention", "invalid"]


@dataclass(frozen=True, slots=True)
class WalkSummary:
    """The row of one walk of one device as the walk ends, with its verdict and the reasons.

    ``target_ppm`` and ``expected_distance_m`` come from the protocol step (``None`` without
    one); ``step_frequency_error_ppm`` is measured − target. Lengths in metres, speed in m/s.
    """

    device: str = wire(1)
    walk: int = wire(2)
    label: str = wire(3)
    start_s: float = wire(4)
    end_s: float = wire(5)
    strides: int = wire(6)
    step_frequency_ppm: float = wire(7)
    stride_length_mean_m: float = wire(8)
    stride_length_sd_m: float = wire(9)
    velocity_mps: float = wire(10)
    distance_m: float = wire(11)
    closure_error_m: float = wire(12)
    target_ppm: float | None = wire(13, None)
    step_frequency_error_ppm: float | None = wire(14, None)
    expected_distance_m: float | None = wire(15, None)
    verdict: Verdict = wire(16, "valid")
    reasons: tuple[str, ...] = wire(17, ())
    metronome_ppm: float | None = wire(18, None)  # the cadence the metronome gave (its beats)
    metronome_beats: int = wire(19, 0)
    filter_restarts: int = wire(20, 0)  # the walk's (``Walk.filter_restarts``): no closure
    #: against the walk's known path (a protocol's, a simulation's), the walk's positions
    #: turned about their start to fit it best (:func:`shimmerlive.algorithms.pathfit.fit_to_path`):
    #: their RMS distance to the path, and how far the walk ended from the path's end
    path_rms_m: float | None = wire(21, None)
    path_end_error_m: float | None = wire(22, None)


@dataclass(frozen=True, slots=True)
class MetronomeBeat:
    """One metronome beat as it was given: the host wall time (``host_time_ns``), the cadence
    it beat (``ppm``), its index in the walk's beat train, whether it was heard or only shown,
    and its sensor time ``t_s`` (the run maps host time onto the first unit's clock; ``nan``
    until it can)."""

    host_time_ns: int = wire(1)
    ppm: float = wire(2)
    index: int = wire(3)
    audible: bool = wire(4, False)
    t_s: float = wire(5, NAN)
