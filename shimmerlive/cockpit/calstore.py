"""A unit's calibration saved and loaded per device ID, as JSON (schema
``shimmerlive.calibration/1``).

One file per unit, ``<folder>/<device id>.json``; the device ID is the unit's own name or its
Bluetooth address (e.g. ``Shimmer_7B2D`` or ``00:06:66:7B:2D:1F``). The folder defaults to
``$SHIMMERLIVE_CALIBRATION_DIR``, else ``calibration/`` under the user's configuration folder
(``$XDG_CONFIG_HOME/shimmerlive`` or ``~/.config/shimmerlive``; ``%APPDATA%\\shimmerlive`` on
Windows)::

    {"schema": "shimmerlive.calibration/1", "device_id": "Shimmer_7B2D",
     "saved": "2026-03-02T14:10:00", "note": "six-position, residual 0.004 m/s²",
     "sensors": {"accel_ln": {"offset": [2253, 2253, 2253], "sensitivity": [92, 92, 92],
                              "alignment": [[0, -1, 0], [-1, 0, 0], [0, 0, -1]]}, …}}

Sensors are the names of :mod:`shimmerlive.device.calibration` (``accel_ln``, ``gyro``, ``mag``,
``accel_wr``), in Shimmer's model c = R⁻¹·K⁻¹·(u − b): offset b in raw counts, sensitivity K
(the gyro's in LSB per deg/s, not ×100), alignment R. Files are untrusted input: only JSON is
read, and every value is checked.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shimmerlive.device.calibration import SENSORS, Calibration
from shimmerlive.errors import InputError, OutputError, ProtocolError

__all__ = ["SCHEMA", "StoredCalibration", "default_folder", "describe", "load", "path_for", "save"]

SCHEMA = "shimmerlive.calibration/1"
_MAX_BYTES = 1 << 20


def default_folder(environ: Mapping[str, str] | None = None) -> Path:
    """Where calibrations are kept (see the module docstring)."""
    env = os.environ if environ is None else environ
    if env.get("SHIMMERLIVE_CALIBRATION_DIR"):
        return Path(env["SHIMMERLIVE_CALIBRATION_DIR"])
    if os.name == "nt" and env.get("APPDATA"):
        base = Path(env["APPDATA"]) / "shimmerlive"
    elif env.get("XDG_CONFIG_HOME"):
        base = Path(env["XDG_CONFIG_HOME"]) / "shimmerlive"
    else:
        base = Path.home() / ".config" / "shimmerlive"
    return base / "calibration"


def path_for(device_id: str, folder: str | Path | None = None) -> Path:
    """The file of one unit (characters other than letters, digits, ``-``, ``_`` and ``.``
    become ``_``, so a Bluetooth address is a valid file name everywhere)."""
    if not device_id.strip():
        raise InputError("a calibration needs the unit's ID (its name or Bluetooth address)")
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", device_id.strip()).strip(".") or "_"
    return Path(folder if folder is not None else default_folder()) / f"{name}.json"


@dataclass(frozen=True)
class StoredCalibration:
    """One unit's calibration as stored: the device ID, a calibration per sensor, when it was
    saved (ISO 8601 text, given by the caller) and a free note (method, residual …)."""

    device_id: str
    sensors: Mapping[str, Calibration]
    saved: str = ""
    note: str = ""
    extra: Mapping[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "schema": SCHEMA,
            "device_id": self.device_id,
            "saved": self.saved,
            "note": self.note,
            "sensors": {
                name: {
                    "offset": cal.offset.tolist(),
                    "sensitivity": cal.sensitivity.tolist(),
                    "alignment": cal.alignment.tolist(),
                }
                for name, cal in self.sensors.items()
            },
            **({"extra": dict(self.extra)} if self.extra else {}),
        }

    @classmethod
    def from_dict(cls, data: Any, *, source: str = "calibration") -> StoredCalibration:
        if not isinstance(data, Mapping) or data.get("schema") != SCHEMA:
            raise InputError(f"{source}: not a shimmerlive calibration file (schema {SCHEMA})")
        device_id = data.get("device_id")
        if not isinstance(device_id, str) or not device_id:
            raise InputError(f"{source}: device_id missing")
        raw = data.get("sensors")
        if not isinstance(raw, Mapping) or not raw:
            raise InputError(f"{source}: no sensors")
        sensors = {}
        for name, block in raw.items():
            if name not in SENSORS:
                raise InputError(
                    f"{source}: unknown sensor {name!r}; expected {', '.join(SENSORS)}"
                )
            sensors[name] = _calibration(block, f"{source}: {name}")
        extra = data.get("extra", {})
        return cls(
            device_id,
            sensors,
            saved=str(data.get("saved", "")),
            note=str(data.get("note", "")),
            extra=dict(extra) if isinstance(extra, Mapping) else {},
        )


def _numbers(value: Any, shape: tuple[int, ...], where: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{where}: not numbers") from exc
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise InputError(f"{where}: expected {'×'.join(map(str, shape))} finite numbers")
    return arr


def _calibration(block: Any, where: str) -> Calibration:
    if not isinstance(block, Mapping):
        raise InputError(f"{where}: expected offset, sensitivity and alignment")
    try:
        return Calibration(
            _numbers(block.get("offset"), (3,), f"{where} offset"),
            _numbers(block.get("sensitivity"), (3,), f"{where} sensitivity"),
            _numbers(block.get("alignment"), (3, 3), f"{where} alignment"),
        )
    except ProtocolError as exc:
        raise InputError(f"{where}: {exc}") from exc


def save(stored: StoredCalibration, folder: str | Path | None = None) -> Path:
    """Write one unit's calibration (through ``NAME.json.part``, renamed when complete)."""
    path = path_for(stored.device_id, folder)
    part = path.with_name(path.name + ".part")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        part.write_text(json.dumps(stored.to_dict(), indent=1) + "\n", encoding="utf-8")
        os.replace(part, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            part.unlink(missing_ok=True)
        raise OutputError(f"{path}: cannot save the calibration ({exc.strerror or exc})") from exc
    return path


def load(device_id_or_path: str | Path, folder: str | Path | None = None) -> StoredCalibration:
    """A unit's stored calibration, by device ID (in ``folder``) or by the file's path."""
    candidate = Path(device_id_or_path)
    if str(device_id_or_path).endswith(".json") and candidate.is_file():
        path = candidate
    else:
        path = path_for(str(device_id_or_path), folder)
    if not path.is_file():
        raise InputError(
            f"{path}: no calibration saved for {device_id_or_path}; calibrate the unit first"
        )
    try:
        if path.stat().st_size > _MAX_BYTES:
            raise InputError(f"{path}: too large for a calibration file")
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: unreadable calibration file ({exc})") from exc
    return StoredCalibration.from_dict(data, source=str(path))


def describe(cal: Calibration, sensor: str) -> str:
    """One line for the panel: offset, sensitivity and the alignment's largest off-axis angle."""
    r = np.asarray(cal.alignment)
    off = max(
        (
            math.degrees(math.asin(min(1.0, abs(float(r[i, j])))))
            for i in range(3)
            for j in range(3)
            if abs(float(r[i, j])) < 0.5
        ),
        default=0.0,
    )
    b = ", ".join(f"{v:.0f}" for v in cal.offset)
    k = ", ".join(f"{v:.1f}" for v in cal.sensitivity)
    return f"{sensor}: offset [{b}] counts, sensitivity [{k}], misalignment ≤ {off:.1f}°"
