"""BIDS-motion export of a run (``shimmerlive export FILE --format bids-motion -o DIR``).

One tracking system per unit (docs/bids.md)::

    DIR/
      dataset_description.json  README  participants.tsv
      sub-01/[ses-X/]
        sub-01[_ses-X]_scans.tsv                      (when the start time is known)
        motion/
          sub-01[_ses-X]_task-walk_tracksys-<unit>_motion.tsv     (no header row)
          sub-01[_ses-X]_task-walk_tracksys-<unit>_motion.json
          sub-01[_ses-X]_task-walk_tracksys-<unit>_channels.tsv
          sub-01[_ses-X]_task-walk_tracksys-<unit>_channels.json
          sub-01[_ses-X]_task-walk_tracksys-<unit>_events.tsv
          sub-01[_ses-X]_task-walk_tracksys-<unit>_events.json

``*_motion.tsv`` holds one row per sample the unit delivered: a ``LATENCY`` column (seconds of
the unit's clock from its first sample, so lost samples and link gaps stay visible), then the
calibrated channels in the unit's sensor frame: accelerometers (``ACCEL``, m/s^2), gyroscope
(``GYRO``, deg/s), magnetometer (``MAGN``, converted from gauss to uT: 1 gauss = 100 uT) and any
other channel (``MISC``, its own unit). ``*_events.tsv`` holds the gait events of the default
preset (initial and terminal contact of each stride), the session labels and the link gaps,
with onsets on the same time base as the ``LATENCY`` column.

The folder is built under ``DIR.part`` (locked while it is written) and renamed to ``DIR`` once
the run reached the end of its input; an interrupted or failed run leaves nothing under ``DIR``
and an existing ``DIR`` as it was.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import math
import os
import re
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any

import numpy as np

from shimmerlive import __version__
from shimmerlive.errors import OutputError, UsageError
from shimmerlive.files import part_path
from shimmerlive.pipeline.bilateral import ClockMap
from shimmerlive.records import (
    CHANNEL_UNITS,
    DeviceInfo,
    Label,
    LinkGap,
    SampleBlock,
    Stride,
    samples_are_points,
)
from shimmerlive.sinks.base import RunContext, RunEnd, RunItem, Sink
from shimmerlive.sources.csv_export import (
    GENERIC_ACC,
    STANDARD_COLUMNS,
    VALUE_FORMAT,
    column_names,
)
from shimmerlive.sources.generic_csv import side_from_name

try:  # POSIX advisory locks (the folder being written is locked while it is written)
    import fcntl
except ImportError:  # pragma: no cover - Windows: no lock
    fcntl = None  # type: ignore[assignment]

logger = logging.getLogger(__name__)

#: the BIDS version the files follow (BIDS-motion is part of BIDS since 1.9.0)
BIDS_VERSION = "1.11.1"
#: the magnetometer's unit in the export, and the factor from the project's gauss
MAGN_UNIT = "uT"
GAUSS_TO_MICROTESLA = 100.0
#: how missing values are written (BIDS tabular files)
MISSING = "n/a"
LATENCY_FORMAT = "%.6f"  # the spec: s[.000000]
EVENT_COLUMNS = (
    "onset",
    "duration",
    "trial_type",
    "sample",
    "stride",
    "walk",
    "lost_samples",
    "value",
    "label_kind",
    "target_cadence",
    "expected_distance",
)
#: the project's formats whose devices are Shimmer units (a generic CSV may come from any IMU)
SHIMMER_FORMATS = ("mcap", "consensys", "shimmer-sd", "live")

_LABEL = re.compile(r"^[0-9A-Za-z]+$")
_TYPES = {"accel_ln": "ACCEL", "accel_wr": "ACCEL", "gyro": "GYRO", "mag": "MAGN"}
_DESCRIPTIONS = {
    "accel_ln": "accelerometer (calibrated; the low-noise one of a Shimmer3)",
    "accel_wr": "wide-range accelerometer (calibrated)",
    "gyro": "gyroscope (calibrated)",
    "mag": "magnetometer (calibrated; converted from gauss, 1 gauss = 100 uT)",
    "battery": "battery voltage",
}
_GAUSS = ("gauss", "ga", "g", "local_flux", "local flux")
_ADDRESS_KEYS = ("bt_address", "bluetooth_address", "mac", "address")
_NONFINITE = re.compile(r"(?<![\w.])-?(?:nan|inf)(?![\w])")


# -- names ---------------------------------------------------------------------------------------


def bids_label(text: str, entity: str) -> str:
    """A BIDS entity label from the command line (``01`` or ``sub-01``): letters and digits
    only, else a UsageError naming the option."""
    label = text.strip()
    prefix = f"{entity}-"
    if label.startswith(prefix):
        label = label[len(prefix) :]
    if not _LABEL.match(label):
        option = {"sub": "--subject", "ses": "--session", "task": "--task"}.get(entity, entity)
        raise UsageError(
            f"{option} {text!r}: a BIDS label holds only letters and digits (e.g. {option} 01)"
        )
    return label


def tracksys_labels(devices: Sequence[DeviceInfo]) -> dict[str, str]:
    """One ``tracksys`` label per device: its label with everything but letters and digits
    removed (``Shimmer_952D`` → ``Shimmer952D``), made unique with a number."""
    out: dict[str, str] = {}
    used: set[str] = set()
    for i, info in enumerate(devices):
        base = re.sub(r"[^0-9A-Za-z]", "", info.device) or f"imu{i + 1}"
        label, k = base, 2
        while label.lower() in used:
            label, k = f"{base}{k}", k + 1
        used.add(label.lower())
        out[info.device] = label
    return out


def side_of(info: DeviceInfo) -> str:
    """``left``/``right`` as recorded, else as the device's label says, else ``""``."""
    return info.side or side_from_name(info.device)


def tracked_point(info: DeviceInfo) -> str:
    """The ``tracked_point`` of a unit: side and placement (``LeftAnkle``, ``RightFoot``) when
    the placement is known, else the device's label."""
    side = side_of(info)
    if info.placement:
        return f"{side.capitalize()}{info.placement.capitalize()}"
    return info.device


def placement_text(info: DeviceInfo) -> str:
    """The ``placement`` column: ``left ankle``, ``foot``, … or ``n/a``."""
    words = [w for w in (side_of(info), info.placement) if w]
    return " ".join(words) if info.placement else MISSING


def bids_unit(unit: str) -> str:
    """A unit as BIDS writes it (CMIXF-12: ``m/s^2``), ``n/a`` when unknown."""
    unit = unit.strip()
    if not unit:
        return MISSING
    return unit.replace("²", "^2").replace("³", "^3")


# -- the folder ----------------------------------------------------------------------------------


def check_folder_output(
    folder: str | os.PathLike[str], inputs: Sequence[str] = (), *, overwrite: bool = False
) -> None:
    """Refuse (UsageError, exit 2), before anything starts, an output folder that is or holds
    an input, whose parent is missing or read-only, that is a file, or that exists with
    content and may not be replaced. ``overwrite`` replaces only a folder that is a BIDS
    dataset (holds ``dataset_description.json``), never any other folder."""
    out = os.fspath(folder)
    real = Path(out).resolve()
    for p in inputs:
        src = Path(p).resolve()
        for target in (real, Path(part_path(real))):
            if src == target or target in src.parents:
                raise UsageError(
                    f"{out}: holds the input {p}; writing there would destroy it — choose "
                    "another output folder"
                )
    parent = real.parent
    if not parent.is_dir():
        raise UsageError(f"{out}: folder {parent} does not exist; create it or write elsewhere")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"{out}: folder {parent} is not writable; write elsewhere")
    if real.exists() and not real.is_dir():
        raise UsageError(f"{out}: is a file; the BIDS export is a folder — give a folder name")
    if real.is_dir() and _has_entries(real):
        if not overwrite:
            raise UsageError(
                f"{out}: exists and is not empty; choose another folder (or pass --overwrite "
                "to replace an earlier export)"
            )
        if not (real / "dataset_description.json").is_file():
            raise UsageError(
                f"{out}: is not a BIDS dataset (no dataset_description.json); --overwrite "
                "replaces only an earlier export — choose another folder"
            )


def _has_entries(folder: str | os.PathLike[str]) -> bool:
    with os.scandir(folder) as entries:
        return any(True for _ in entries)


class PendingFolder:
    """A folder being written under ``NAME.part`` (locked), renamed to ``NAME`` on
    :meth:`commit`; until then an existing ``NAME`` is untouched. A ``NAME.part`` left by a
    killed export is removed; one locked by a running export is refused."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = os.fspath(path)
        self.temp = part_path(self.path)
        self.committed = False
        self._fd: int | None = None
        try:
            if os.path.isdir(self.temp) and not os.path.islink(self.temp):
                self._lock()
                shutil.rmtree(self.temp)  # a leftover of an export that was killed
                self._unlock()
            elif os.path.lexists(self.temp):
                os.remove(self.temp)
            os.mkdir(self.temp)
            self._lock()
        except OSError as exc:
            self._unlock()
            raise OutputError(f"cannot write {self.path}: {exc.strerror or exc}") from None

    def _lock(self) -> None:
        """Lock the folder being written (its directory descriptor; released on close)."""
        if fcntl is None:  # pragma: no cover - Windows: no folder lock
            return
        fd = self._fd = os.open(self.temp, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._unlock()
            raise OutputError(
                f"{self.path}: another shimmerlive export is writing it now ({self.temp} is "
                "locked); wait for it to end or choose another folder"
            ) from None

    def _unlock(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._fd)  # closing the descriptor releases the lock
            self._fd = None

    def commit(self) -> None:
        """Rename the folder to its final name (an existing one, empty or an earlier export
        allowed by the check, is replaced)."""
        if self.committed:
            return
        old = None
        try:
            if os.path.isdir(self.path) and _has_entries(self.path):
                old = f"{self.path}.old-{os.getpid()}"
                os.rename(self.path, old)
            elif os.path.isdir(self.path):
                os.rmdir(self.path)
            os.rename(self.temp, self.path)
        except OSError as exc:
            if old is not None and not os.path.exists(self.path):
                with contextlib.suppress(OSError):
                    os.rename(old, self.path)
            self._unlock()
            raise OutputError(f"cannot finish {self.path}: {exc.strerror or exc}") from None
        self.committed = True
        self._unlock()
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)

    def discard(self) -> None:
        """Remove the partial folder; the final name is left as it was."""
        if not self.committed and os.path.isdir(self.temp):
            shutil.rmtree(self.temp, ignore_errors=True)
        self._unlock()


# -- one tracking system -------------------------------------------------------------------------


@dataclass(frozen=True)
class Channel:
    """One row of ``*_channels.tsv``: where its values come from and how they are scaled."""

    name: str
    component: str
    type: str
    units: str
    description: str
    source: str = ""  # the SampleBlock channel ("" for the latency)
    axis: int = -1  # column of a multi-axis channel, -1 for a 1-D channel
    scale: float = 1.0


def latency_channel() -> Channel:
    return Channel(
        "latency", MISSING, "LATENCY", "s", "seconds of the unit's clock from its first sample"
    )


def channels_of(block: SampleBlock, *, shimmer: bool = True, points: bool = True) -> list[Channel]:
    """The channels of a device from its first block: latency, the IMU channels in the
    project's order, battery, then every other channel. ``shimmer``: the unit is a Shimmer3
    (its low-noise accelerometer is described as such; a generic CSV may come from any IMU).
    ``points``: its samples are points of an unfiltered signal, as a Shimmer3's
    (:func:`~shimmerlive.records.samples_are_points`); else its accelerometer is named
    ``Acc_X`` …, as in the CSV export, so that it does not read back as a Shimmer3's."""
    names = [c for c in STANDARD_COLUMNS if c in block.channels]
    names += [c for c in block.channels if c not in STANDARD_COLUMNS]
    out = [latency_channel()]
    for c in names:
        values = np.asarray(block.channels[c])
        width = 1 if values.ndim == 1 else int(values.shape[1])
        unit = block.units.get(c, CHANNEL_UNITS.get(c, ""))
        kind = _TYPES.get(c, "MISC")
        scale = 1.0
        if kind == "MAGN" and unit.strip().lower() in _GAUSS:
            unit, scale = MAGN_UNIT, GAUSS_TO_MICROTESLA
        description = _DESCRIPTIONS.get(c, f"{c} as the unit reports it")
        if c == "accel_ln" and not shimmer:
            description = "accelerometer (calibrated)"
        cols = GENERIC_ACC if (c == "accel_ln" and width == 3 and not points) else None
        for i, col in enumerate(cols or column_names(c, width)):
            component = "xyz"[i] if width == 3 else MISSING
            axis = -1 if width == 1 else i
            out.append(Channel(col, component, kind, bids_unit(unit), description, c, axis, scale))
    return out


@dataclass
class _Track:
    """The state of one device's tracking system while the run goes on."""

    info: DeviceInfo
    label: str
    stem: str  # the file name up to ``_motion.tsv`` etc.
    file: IO[str] | None = None
    channels: list[Channel] = field(default_factory=list)
    t0: float = math.nan
    times: list[np.ndarray] = field(default_factory=list)
    rows: int = 0
    first_host_ns: int | None = None
    late: set[str] = field(default_factory=set)
    gaps: list[LinkGap] = field(default_factory=list)

    @property
    def last_t(self) -> float:
        return float(self.times[-1][-1]) if self.times else math.nan


# -- the sink ------------------------------------------------------------------------------------


class BidsMotionSink(Sink):
    """Writes a run as a BIDS-motion dataset into ``folder`` (see the module docstring).

    Parameters
    ----------
    folder
        The dataset folder to create.
    subject, session, task
        BIDS labels (letters and digits); ``session`` ``None`` for no session level.
    inputs
        The input files: the folder may neither be nor hold one (:meth:`check`).
    overwrite
        Replace an existing non-empty folder that is an earlier export.
    add
        Add this subject (or this subject's session) to the dataset already in ``folder``:
        the dataset is copied into the folder being written, the new files join it and
        ``participants.tsv`` gains the subject; the rename replaces the dataset at once.

    The folder is not among :meth:`outputs` (the run's check is for files); call
    :meth:`check` before the run starts. Only a run that reached the end of its input is
    committed.
    """

    def __init__(
        self,
        folder: str | os.PathLike[str],
        *,
        subject: str = "01",
        session: str | None = None,
        task: str = "walk",
        inputs: Sequence[str] = (),
        overwrite: bool = False,
        add: bool = False,
    ) -> None:
        self.folder = os.fspath(folder)
        self.add = add
        self.subject = bids_label(subject, "sub")
        self.session = None if session is None else bids_label(session, "ses")
        self.task = bids_label(task, "task")
        self.inputs = list(inputs)
        self.overwrite = overwrite
        self.name = f"BIDS-motion folder {self.folder}"
        self.warnings: list[str] = []
        self.committed = False
        self.samples: dict[str, int] = {}
        self.events: dict[str, int] = {}
        self._pending: PendingFolder | None = None
        self._ctx: RunContext | None = None
        self._tracks: dict[str, _Track] = {}
        self._clock = ClockMap()  # device clock → host time, for acq_time

    # -- names ----------------------------------------------------------------------------

    @property
    def _prefix(self) -> str:
        ses = f"_ses-{self.session}" if self.session else ""
        return f"sub-{self.subject}{ses}"

    @property
    def _subject_dir(self) -> str:
        parts = [f"sub-{self.subject}"] + ([f"ses-{self.session}"] if self.session else [])
        return os.path.join(*parts)

    # -- the sink interface ---------------------------------------------------------------

    def check(self) -> None:
        """Refuse the folder before anything starts (UsageError, exit 2)."""
        if not self.add:
            check_folder_output(self.folder, self.inputs, overwrite=self.overwrite)
            return
        if self.overwrite:
            raise UsageError("--add and --overwrite exclude each other: add to the dataset, or "
                             "replace it")  # fmt: skip
        # the dataset's own checks (inputs, parent folder), then what adding needs
        check_folder_output(self.folder, self.inputs, overwrite=True)
        real = Path(self.folder).resolve()
        if not (real / "dataset_description.json").is_file():
            raise UsageError(
                f"{self.folder}: holds no BIDS dataset to add to (no dataset_description.json); "
                "export the first subject without --add"
            )
        if (real / self._subject_dir).exists():
            raise UsageError(
                f"{self.folder}: {self._subject_dir} is already in the dataset; choose another "
                "--subject or --session"
            )
        if self.session and (real / f"sub-{self.subject}" / "motion").exists():
            # BIDS: a subject's data sit in sessions or not, not both
            raise UsageError(
                f"{self.folder}: sub-{self.subject} was exported without a session, so it "
                "cannot gain one; choose another --subject"
            )

    def open(self, ctx: RunContext) -> None:
        self._ctx = ctx
        self._pending = PendingFolder(os.path.realpath(self.folder))  # through a symlink
        if self.add:  # the dataset so far, into the folder being written
            try:
                shutil.copytree(self._pending.path, self._pending.temp, dirs_exist_ok=True)
            except OSError as exc:
                self._pending.discard()
                raise OutputError(f"cannot copy {self.folder} to add to it: {exc}") from None
        self._add_tracks(ctx.devices)

    def _add_tracks(self, devices: Sequence[DeviceInfo]) -> None:
        labels = tracksys_labels(devices)
        for info in devices:
            if info.device not in self._tracks:
                stem = f"{self._prefix}_task-{self.task}_tracksys-{labels[info.device]}"
                self._tracks[info.device] = _Track(info, labels[info.device], stem)

    def log_samples(self, block: SampleBlock) -> None:
        n = len(block)
        if n == 0:
            return
        track = self._tracks.get(block.device)
        if track is None:  # a device the run did not announce
            self._add_tracks([*(t.info for t in self._tracks.values()), DeviceInfo(block.device)])
            track = self._tracks[block.device]
        if track.file is None:
            self._start_track(track, block)
        t = np.asarray(block.t_s, dtype=np.float64)
        self._note_late_channels(track, block)
        text = _rows(track.channels, block, t - track.t0)
        assert track.file is not None
        try:
            track.file.write(text)
        except OSError as exc:
            raise self._write_error(exc) from None
        self._clock.add(block)
        track.times.append(t)
        track.rows += n
        self.samples[block.device] = track.rows

    def log_item(self, item: RunItem) -> None:
        if isinstance(item, LinkGap) and item.device in self._tracks:
            self._tracks[item.device].gaps.append(item)

    def finish(self, end: RunEnd) -> None:
        if end.stopped_by != "end":
            logger.info(
                "%s: the run ended (%s) before its input did; not written",
                self.name,
                end.stopped_by,
            )
            self._discard()
            return
        assert self._pending is not None and self._ctx is not None
        strides = {r.device: r.strides for r in end.results}
        try:
            tracks = [t for t in self._tracks.values() if t.rows]
            for track in tracks:
                assert track.file is not None
                _close_synced(track.file)
                track.file = None
                self._write_track(track, strides.get(track.info.device, []), end.labels)
            for track in self._tracks.values():
                if not track.rows:
                    self.warnings.append(
                        f"{self.folder}: device {track.info.device} delivered no samples; "
                        "no tracking system written for it"
                    )
            self._write_dataset(tracks)
        except OSError as exc:
            raise self._write_error(exc) from None
        self._pending.commit()
        self.committed = True

    def close(self) -> None:
        if not self.committed:
            self._discard()

    # -- writing --------------------------------------------------------------------------

    def _write_error(self, exc: OSError) -> OutputError:
        return OutputError(f"cannot write {self.folder}: {exc.strerror or exc}")

    def _path(self, *parts: str) -> str:
        assert self._pending is not None
        return os.path.join(self._pending.temp, *parts)

    def _start_track(self, track: _Track, block: SampleBlock) -> None:
        assert self._ctx is not None
        track.channels = channels_of(
            block,
            shimmer=self._ctx.source_format in SHIMMER_FORMATS,
            points=samples_are_points(track.info),
        )
        track.t0 = float(block.t_s[0])
        if block.host_time_ns is not None and len(block.host_time_ns):
            track.first_host_ns = int(block.host_time_ns[0])
        folder = self._path(self._subject_dir, "motion")
        try:
            os.makedirs(folder, exist_ok=True)
            track.file = open(  # noqa: SIM115 - closed in finish or _discard
                os.path.join(folder, f"{track.stem}_motion.tsv"), "w", encoding="utf-8", newline=""
            )
        except OSError as exc:
            raise self._write_error(exc) from None

    def _note_late_channels(self, track: _Track, block: SampleBlock) -> None:
        known = {c.source for c in track.channels}
        for c in block.channels:
            if c not in known and c not in track.late:
                track.late.add(c)
                self.warnings.append(
                    f"{block.device}: channel {c} first appears at {block.t_s[0]:.3f} s; "
                    "not in the BIDS export"
                )

    def _write_track(
        self, track: _Track, strides: Sequence[Stride], labels: Sequence[Label]
    ) -> None:
        motion = self._path(self._subject_dir, "motion")
        times = np.concatenate(track.times)
        _write_text(os.path.join(motion, f"{track.stem}_channels.tsv"), self._channels_tsv(track))
        _write_json(os.path.join(motion, f"{track.stem}_channels.json"), CHANNELS_JSON)
        _write_json(os.path.join(motion, f"{track.stem}_motion.json"), self._sidecar(track, times))
        rows = event_rows(track, times, strides, labels)
        self.events[track.info.device] = len(rows)
        _write_text(os.path.join(motion, f"{track.stem}_events.tsv"), _tsv(EVENT_COLUMNS, rows))
        _write_json(os.path.join(motion, f"{track.stem}_events.json"), EVENTS_JSON)

    def _channels_tsv(self, track: _Track) -> str:
        point = tracked_point(track.info)
        placement = placement_text(track.info)
        header = (
            "name",
            "component",
            "type",
            "tracked_point",
            "units",
            "placement",
            "reference_frame",
            "description",
        )
        rows = []
        for c in track.channels:
            latency = c.type == "LATENCY"
            rows.append(
                (
                    c.name,
                    c.component,
                    c.type,
                    MISSING if latency else point,
                    c.units,
                    MISSING if latency else placement,
                    MISSING if latency else "sensor",
                    c.description,
                )
            )
        return _tsv(header, rows)

    def _sidecar(self, track: _Track, times: np.ndarray) -> dict[str, Any]:
        assert self._ctx is not None
        info = track.info
        span = float(times[-1] - times[0]) if len(times) > 1 else 0.0
        nominal = info.sample_rate_hz if info.sample_rate_hz > 0 else _rate_from(times)
        counts = {
            k: 0
            for k in (
                "ACCEL",
                "ANGACCEL",
                "GYRO",
                "JNTANG",
                "LATENCY",
                "MAGN",
                "MISC",
                "ORNT",
                "POS",
                "VEL",
            )
        }
        for c in track.channels:
            counts[c.type] += 1
        where = placement_text(info)
        unit = info.name or info.device
        shimmer = self._ctx.source_format in SHIMMER_FORMATS
        sidecar: dict[str, Any] = {
            "TaskName": self.task,
            "SamplingFrequency": _number(nominal),
            "SamplingFrequencyEffective": _number((len(times) - 1) / span) if span > 0 else MISSING,
            "TrackingSystemName": f"{'Shimmer3' if shimmer else 'IMU'} {unit}"
            + ("" if where == MISSING else f" ({where})"),
            "Manufacturer": "Shimmer" if shimmer else MISSING,
            "ManufacturersModelName": (info.hardware or "Shimmer3") if shimmer else MISSING,
        }
        serial = _serial(info) or (info.name if shimmer else "")
        if serial:
            sidecar["DeviceSerialNumber"] = serial
        if info.firmware:
            sidecar["SoftwareVersions"] = info.firmware
        sidecar.update(
            {
                "RecordingDuration": _number(span),
                "MotionChannelCount": len(track.channels),
                "TrackedPointsCount": 1,
                # BIDS 1.11.1 (BIDS_VERSION) spells it MISCChannelCount; the specification's
                # next version renames it MiscChannelCount and keeps this one as an alias
                **{f"{k}ChannelCount": v for k, v in counts.items()},
                "MissingValues": MISSING,
            }
        )
        return sidecar

    def _write_dataset(self, tracks: Sequence[_Track]) -> None:
        assert self._ctx is not None
        source = os.path.basename(self._ctx.source_path) or self._ctx.source_path
        if self.add:
            self._add_to_dataset(source, tracks)
            self._write_scans(tracks)
            return
        _write_json(
            self._path("dataset_description.json"),
            {
                "Name": f"{source} (shimmerlive export)",
                "BIDSVersion": BIDS_VERSION,
                "DatasetType": "raw",
                "GeneratedBy": [
                    {
                        "Name": "shimmerlive",
                        "Version": __version__,
                        "Description": "shimmerlive export --format bids-motion; gait events "
                        f"from the {self._ctx.preset} preset",
                    }
                ],
            },
        )
        _write_text(
            self._path("participants.tsv"), _tsv(("participant_id",), [(f"sub-{self.subject}",)])
        )
        _write_text(self._path("README"), _readme(source, self._ctx.source_format, tracks))
        self._write_scans(tracks)

    def _add_to_dataset(self, source: str, tracks: Sequence[_Track]) -> None:
        """The dataset's description stays; the subject joins ``participants.tsv`` (its other
        columns, if someone added some, get ``n/a``) and the README says where it came from."""
        assert self._ctx is not None
        path = self._path("participants.tsv")
        try:
            with open(path, encoding="utf-8") as f:
                lines = [line.rstrip("\n").split("\t") for line in f if line.strip()]
        except FileNotFoundError:
            lines = [["participant_id"]]
        header, rows = lines[0], lines[1:]
        me = f"sub-{self.subject}"
        if me not in (r[0] for r in rows if r):
            rows.append([me] + [MISSING] * (len(header) - 1))
        _write_text(path, _tsv(header, rows))
        readme = self._path("README")
        with open(readme, "a", encoding="utf-8") as f:
            f.write(f"\n\n## {self._prefix}\n\n")
            f.write(_readme(source, self._ctx.source_format, tracks))

    def _write_scans(self, tracks: Sequence[_Track]) -> None:
        scans = []
        for t in tracks:
            fitted = self._clock.to_host_s(t.info.device, t.t0)
            start = _acq_time(t, fitted if self._clock.known(t.info.device) else None)
            scans.append((f"motion/{t.stem}_motion.tsv", start or MISSING))
        if any(s[1] != MISSING for s in scans):
            name = f"{self._prefix}_scans.tsv"
            _write_text(self._path(self._subject_dir, name), _tsv(("filename", "acq_time"), scans))

    def _discard(self) -> None:
        for track in self._tracks.values():
            if track.file is not None:
                with contextlib.suppress(OSError):
                    track.file.close()
                track.file = None
        if self._pending is not None:
            self._pending.discard()


# -- events --------------------------------------------------------------------------------------


def event_rows(
    track: _Track, times: np.ndarray, strides: Sequence[Stride], labels: Sequence[Label]
) -> list[tuple[str, ...]]:
    """The events of one tracking system, sorted by onset: initial and terminal contact of
    each stride, session labels and link gaps. Onsets are seconds from the first sample;
    ``sample`` is the row of ``*_motion.tsv`` (0-based) nearest the event's onset."""
    t0, t_end = track.t0, track.last_t
    rows: list[tuple[float, tuple[str, ...]]] = []

    def add(
        t: float,
        duration: str,
        kind: str,
        stride: str,
        walk: str,
        lost: str,
        value: str,
        label: tuple[str, str, str] = (MISSING, MISSING, MISSING),
    ) -> None:
        sample = str(_nearest(times, t)) if times[0] <= t <= times[-1] else MISSING
        row = (_fmt_time(t - t0), duration, kind, sample, stride, walk, lost, value, *label)
        rows.append((t, row))

    for s in strides:
        for kind, t in (
            ("initial_contact", s.initial_contact_s),
            ("terminal_contact", s.terminal_contact_s),
        ):
            if math.isfinite(t):
                add(t, "0", kind, str(s.index), str(s.walk), MISSING, MISSING)
    for lab in labels:
        end = t_end if lab.end_s is None else lab.end_s
        add(
            lab.start_s,
            _fmt_time(max(0.0, end - lab.start_s)),
            "label",
            MISSING,
            MISSING,
            MISSING,
            _text(lab.text),
            (
                lab.kind or MISSING,
                MISSING if lab.target_ppm is None else f"{lab.target_ppm:g}",
                MISSING if lab.expected_distance_m is None else f"{lab.expected_distance_m:g}",
            ),
        )
    for gap in track.gaps:
        add(
            gap.start_s,
            _fmt_time(max(0.0, gap.end_s - gap.start_s)),
            "link_gap",
            MISSING,
            MISSING,
            str(gap.lost_samples),
            _text(gap.reason) if gap.reason else MISSING,
        )
    rows.sort(key=lambda r: r[0])
    return [r[1] for r in rows]


EVENTS_JSON: dict[str, Any] = {
    "onset": {
        "Description": "seconds from the first sample of the tracking system's motion file "
        "(the same time base as its LATENCY channel)",
        "Units": "s",
    },
    "duration": {"Description": "0 for instantaneous gait events", "Units": "s"},
    "trial_type": {
        "LongName": "event type",
        "Levels": {
            "initial_contact": "initial contact (heel strike) of the stride, from the signals "
            "(shimmerlive default preset)",
            "terminal_contact": "terminal contact (toe off) of the stride, from the signals "
            "(shimmerlive default preset)",
            "label": "a session label in force from onset for duration; its text in value",
            "link_gap": "a stretch without data from the unit (samples lost)",
        },
    },
    "sample": {
        "Description": "row of the motion file (0 = first row) nearest the onset; n/a outside "
        "the recording"
    },
    "stride": {"Description": "index of the stride (mid-stance to mid-stance) of this unit"},
    "walk": {"Description": "index of the walk (between standing baselines) of this unit"},
    "lost_samples": {"Description": "samples lost in a link gap"},
    "value": {"Description": "the label's text; the reason of a link gap"},
    "label_kind": {
        "Description": "what a session label names (n/a for a free label)",
        "Levels": {
            "walk": "a walk of the protocol",
            "baseline": "a standing baseline of the protocol",
        },
    },
    "target_cadence": {
        "Description": "the walk's target cadence (the metronome's), from its label",
        "Units": "steps/min",
    },
    "expected_distance": {
        "Description": "the distance the walk is expected to cover (the known path), from its "
        "label",
        "Units": "m",
    },
}

CHANNELS_JSON: dict[str, Any] = {
    "reference_frame": {
        "Levels": {
            "sensor": {
                "Description": "the unit's own sensor axes (Shimmer3 frame as calibrated, "
                "right-handed); how they lie on the body depends on the mounting",
                "RotationRule": "right-hand",
            }
        }
    }
}


# -- helpers -------------------------------------------------------------------------------------


def _rows(channels: Sequence[Channel], block: SampleBlock, latency: np.ndarray) -> str:
    """The block's samples as TSV rows (no header), non-finite values as ``n/a``."""
    n = len(block)
    fields: list[str] = []
    arrays: list[np.ndarray] = []
    for c in channels:
        if c.type == "LATENCY":
            fields.append(LATENCY_FORMAT)
            arrays.append(latency.reshape(n, 1))
            continue
        v = block.channels.get(c.source)
        values = None if v is None else np.asarray(v, dtype=np.float64)
        if (
            values is None
            or (c.axis >= 0) != (values.ndim == 2)
            or (c.axis >= 0 and values.shape[1] <= c.axis)
        ):
            fields.append(MISSING)
            continue
        col = values if c.axis < 0 else values[:, c.axis]
        fields.append(VALUE_FORMAT)
        arrays.append((col * c.scale).reshape(n, 1))
    fmt = "\t".join(fields) + "\n"
    data = np.concatenate(arrays, axis=1)
    text = "".join(fmt % tuple(row) for row in data.tolist())
    if not np.isfinite(data).all():
        text = _NONFINITE.sub(MISSING, text)
    return text


def _nearest(times: np.ndarray, t: float) -> int:
    i = int(np.searchsorted(times, t))
    if i >= len(times):
        return len(times) - 1
    if i > 0 and t - times[i - 1] <= times[i] - t:
        return i - 1
    return i


def _fmt_time(t: float) -> str:
    return LATENCY_FORMAT % t


def _text(s: str) -> str:
    """A free text as one TSV cell (tabs and line breaks become spaces)."""
    s = re.sub(r"[\t\r\n]+", " ", s).strip()
    return s or MISSING


def _number(x: float) -> float | int:
    r = round(float(x), 6)
    return int(r) if r.is_integer() else r


def _rate_from(times: np.ndarray) -> float:
    d = np.diff(times)
    d = d[d > 0]
    return float(1.0 / np.median(d)) if len(d) else 0.0


def _serial(info: DeviceInfo) -> str:
    for key in _ADDRESS_KEYS:
        value = str(info.extra.get(key, "")).strip()
        if value:
            return value.upper()
    return ""


def _acq_time(track: _Track, fitted_host_s: float | None) -> str | None:
    """When the first sample was taken (UTC): its host time by the fit of the samples' host
    receive times against the device clock, else its own receive time, else the file's own
    start time; ``None`` when the input does not say."""
    seconds: float | None = None
    if fitted_host_s is not None and math.isfinite(fitted_host_s):
        seconds = fitted_host_s
    elif track.first_host_ns is not None and track.first_host_ns > 0:
        seconds = track.first_host_ns / 1e9
    else:
        extra = track.info.extra
        with contextlib.suppress(KeyError, ValueError):
            seconds = float(extra["start_unix_ms"]) / 1e3
        if seconds is None:
            with contextlib.suppress(KeyError, ValueError):
                seconds = float(extra["start_unix_s"])
    if seconds is None or not math.isfinite(seconds) or seconds <= 0:
        return None
    return datetime.fromtimestamp(seconds, tz=UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def _tsv(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    buf = io.StringIO()
    buf.write("\t".join(header) + "\n")
    for row in rows:
        buf.write("\t".join(row) + "\n")
    return buf.getvalue()


def _has_magn(tracks: Sequence[_Track]) -> bool:
    return any(c.type == "MAGN" for t in tracks for c in t.channels)


def _readme(source: str, fmt: str, tracks: Sequence[_Track]) -> str:
    lines = [
        f"# {source}",
        "",
        f"Exported by shimmerlive {__version__} from {source} ({fmt}) as BIDS-motion "
        f"(BIDS {BIDS_VERSION}).",
        "",
        "One tracking system per unit; the motion files hold the calibrated samples in the",
        "unit's sensor frame (accelerometers m/s^2, gyroscope deg/s"
        + (", magnetometer uT converted from gauss" if _has_magn(tracks) else "")
        + "),",
        "after a LATENCY column of the unit's own clock. The events files hold the",
        "initial and terminal contact of every stride (shimmerlive's default preset), the",
        "session labels and the link gaps.",
        "",
    ]
    for t in tracks:
        lines.append(
            f"- tracksys-{t.label}: device {t.info.device} ({tracked_point(t.info)}), "
            f"{t.rows} samples"
        )
    return "\n".join(lines) + "\n"


def _write_text(path: str, text: str) -> None:
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w", encoding="utf-8", newline="") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())


def _write_json(path: str, obj: Mapping[str, Any]) -> None:
    _write_text(path, json.dumps(obj, indent=2, ensure_ascii=False, allow_nan=False) + "\n")


def _close_synced(f: IO[str]) -> None:
    f.flush()
    os.fsync(f.fileno())
    f.close()


__all__ = [
    "BIDS_VERSION",
    "GAUSS_TO_MICROTESLA",
    "MAGN_UNIT",
    "BidsMotionSink",
    "Channel",
    "PendingFolder",
    "bids_label",
    "channels_of",
    "check_folder_output",
    "tracked_point",
    "tracksys_labels",
]
