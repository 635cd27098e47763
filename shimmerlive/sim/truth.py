"""Ground truth of a simulated session and its JSON form (schema ``shimmerlive.truth/1``)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from shimmerlive.records import Label

FloatArray = npt.NDArray[np.float64]

TRUTH_SCHEMA = "shimmerlive.truth/1"


@dataclass(frozen=True, slots=True)
class TruthWalk:
    """One walk: its label, target cadence, time span and the nominal path (ENU, m)."""

    label: str
    target_ppm: float
    start_s: float
    end_s: float
    path_xy_m: tuple[tuple[float, float], ...]
    stride_length_m: float


@dataclass(frozen=True, slots=True)
class TruthStance:
    """One stance phase of the sensor's foot: initial contact (or the start of standing) to
    toe off (or the end of standing); ``still_*`` bound the foot-flat part, where the foot
    does not move at all."""

    start_s: float
    end_s: float
    still_start_s: float
    still_end_s: float
    mid_s: float  # middle of the stance (a standing baseline's: where its last stride ends)


@dataclass(frozen=True, slots=True)
class TruthStride:
    """A stride from the middle of one stance to the middle of the next; positions are the
    sensor's horizontal ENU position at those instants."""

    walk: int
    start_s: float
    end_s: float
    length_m: float
    start_xy_m: tuple[float, float]
    end_xy_m: tuple[float, float]


@dataclass(frozen=True, eq=False)
class Truth:
    """Everything known about a simulated session.

    Per-sample states (for tests): ``position_m`` (N,3) and ``velocity_mps`` (N,3) of the
    sensor in ENU, ``quat_wxyz`` (N,4) sensor→ENU.
    """

    sample_rate_hz: float
    placement: str
    side: str
    walks: tuple[TruthWalk, ...]
    stance_phases: tuple[TruthStance, ...]
    strides: tuple[TruthStride, ...]
    t_s: FloatArray
    position_m: FloatArray
    velocity_mps: FloatArray
    quat_wxyz: FloatArray

    def to_json(self) -> dict[str, Any]:
        """The ``shimmerlive.truth/1`` document (plain dict, ready for ``json.dump``).

        Besides the fields of docs/interfaces.md it carries ``placement``, ``side``, per walk
        ``stride_length_m``, per stance ``still_start_s``/``still_end_s`` (foot flat) and per
        stride ``walk`` and ``start_xy_m``.
        """

        def r(x: float) -> float:
            return round(float(x), 6)

        return {
            "schema": TRUTH_SCHEMA,
            "sample_rate_hz": float(self.sample_rate_hz),
            "placement": self.placement,
            "side": self.side,
            "walks": [
                {
                    "label": w.label,
                    "target_ppm": float(w.target_ppm),
                    "start_s": r(w.start_s),
                    "end_s": r(w.end_s),
                    "path_xy_m": [[r(x), r(y)] for x, y in w.path_xy_m],
                    "stride_length_m": r(w.stride_length_m),
                }
                for w in self.walks
            ],
            "stance_phases": [
                {
                    "start_s": r(s.start_s),
                    "end_s": r(s.end_s),
                    "still_start_s": r(s.still_start_s),
                    "still_end_s": r(s.still_end_s),
                }
                for s in self.stance_phases
            ],
            "strides": [
                {
                    "start_s": r(s.start_s),
                    "end_s": r(s.end_s),
                    "length_m": r(s.length_m),
                    "end_xy_m": [r(s.end_xy_m[0]), r(s.end_xy_m[1])],
                    "walk": s.walk,
                    "start_xy_m": [r(s.start_xy_m[0]), r(s.start_xy_m[1])],
                }
                for s in self.strides
            ],
        }


def positions_xy(arr: FloatArray) -> list[tuple[float, float]]:
    return [(float(a[0]), float(a[1])) for a in np.asarray(arr)]


def walk_labels(truth: dict[str, Any], host_time_ns: int = 0) -> list[Label]:
    """The session labels a scenario's walks give (``shimmerlive.truth/1`` JSON): each walk's
    label with its target cadence and, as the expected distance, the length of its path."""
    out = []
    for w in truth["walks"]:
        path = np.asarray(w.get("path_xy_m") or [], dtype=float).reshape(-1, 2)
        length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()) if len(path) else 0.0
        out.append(
            Label(
                w["label"],
                float(w["start_s"]),
                float(w["end_s"]),
                host_time_ns,
                kind="walk",
                target_ppm=w.get("target_ppm"),
                expected_distance_m=round(length, 3) if length > 0 else None,
            )
        )
    return out


#: a truth JSON larger than this is no truth file (a 12-minute session's is about 0.3 MB)
MAX_TRUTH_BYTES = 64 * 1024 * 1024


def read_known_path(path: str) -> dict[str, Any]:
    """The known path of a ``shimmerlive.truth/1`` file (``simulate --truth``), for the map:
    ``{"walks": [{"label", "target_ppm", "path_xy_m"}]}``. The file is untrusted: JSON only,
    every field checked; a bad one is an :class:`~shimmerlive.errors.InputError` naming it."""
    import json
    import os

    from shimmerlive.errors import InputError

    fix = "give the JSON that `shimmerlive simulate --truth` or `demo` wrote"
    try:
        if os.path.getsize(path) > MAX_TRUTH_BYTES:
            raise InputError(f"{path}: too large for a truth JSON; {fix}")
        with open(path, "rb") as f:
            doc = json.loads(f.read().decode("utf-8"))
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise InputError(f"{path}: not a truth JSON ({exc}); {fix}") from None
    if not isinstance(doc, dict) or doc.get("schema") != TRUTH_SCHEMA:
        got = doc.get("schema") if isinstance(doc, dict) else type(doc).__name__
        raise InputError(f"{path}: not a {TRUTH_SCHEMA} file (schema {got!r}); {fix}")
    return known_path_from_doc(doc, where=path, fix=fix)


def known_path_of(truth: Mapping[str, Any]) -> dict[str, Any]:
    """The walks' known paths of a truth JSON (``{"walks": [{"label", "target_ppm",
    "path_xy_m"}]}``): what a simulated recording keeps for the map and the path figures."""
    return known_path_from_doc(truth, where="the simulation's truth", fix="a bug")


#: a known path's coordinates are within this of its frame's origin (100 km; 1e308 made the
#: map's bounds and the path fit overflow)
MAX_COORDINATE_M = 1e5


def known_path_from_doc(doc: Any, *, where: str, fix: str) -> dict[str, Any]:
    """``{"walks": [{"label", "target_ppm", "path_xy_m"}]}`` checked out of an untrusted JSON
    object (a truth file's, a recording's ``known_path`` metadata); a bad one is an
    :class:`~shimmerlive.errors.InputError` naming ``where`` and the walk, with ``fix``."""
    from shimmerlive.errors import InputError

    source = where
    walks = doc.get("walks") if isinstance(doc, dict) else None
    if not isinstance(walks, list):
        raise InputError(f"{source}: 'walks' is not a list; {fix}")
    out = []
    for k, w in enumerate(walks, start=1):
        where = f"{source}: walks[{k}]"
        if not isinstance(w, dict):
            raise InputError(f"{where} is not an object; {fix}")
        label, target, pts = w.get("label", ""), w.get("target_ppm"), w.get("path_xy_m", [])
        ok_pts = isinstance(pts, list) and all(
            isinstance(p, list)
            and len(p) == 2
            and all(_finite_number(v) and abs(v) <= MAX_COORDINATE_M for v in p)
            for p in pts
        )
        if not ok_pts:
            raise InputError(
                f"{where}.path_xy_m is not a list of [x, y] numbers within "
                f"{MAX_COORDINATE_M:g} m; {fix}"
            )
        if not isinstance(label, str):
            raise InputError(f"{where}.label is not text; {fix}")
        if target is not None and not (_finite_number(target) and target > 0):
            raise InputError(f"{where}.target_ppm is not a cadence (steps/min); {fix}")
        walk: dict[str, Any] = {"label": label, "path_xy_m": [[float(x), float(y)] for x, y in pts]}
        if target is not None:
            walk["target_ppm"] = float(target)
        out.append(walk)
    return {"walks": out}


def _finite_number(v: object) -> bool:
    import math

    if not isinstance(v, (int, float)) or isinstance(v, bool):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:  # an integer too large for a float (JSON allows any length)
        return False
