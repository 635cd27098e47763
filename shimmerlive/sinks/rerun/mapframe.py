"""Where a unit's strides are drawn on the 2D map (pure: numpy only).

The navigation frame of a unit has an arbitrary heading (no compass) and starts wherever the
first stance was. The map shows every unit's path starting at one point — the origin, or the
known path's start — with its first metres leaving north (up), or along the known path when it
is known. The rotation is fixed once the unit is ``align_after_m`` from its start, turning the
chord from its start to where it is then onto the known path's chord of the same length;
strides before that are held back and then released with their own times, so every stride is
drawn exactly once. The report keeps the navigation-frame positions.

The 2D view's image coordinates have y pointing down, so :func:`to_view` turns (east, north)
into (east, −north).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from shimmerlive.algorithms.pathfit import first_heading, stride_start_xy
from shimmerlive.records import FloatArray, Stride

#: distance from the start after which the map's rotation of a unit is fixed
ALIGN_AFTER_M = 2.0
NORTH = math.pi / 2
#: the map shows at least 10 m × 10 m
MIN_HALF_SPAN_M = 5.0
#: a stride starting this long after the one before ended follows a gap (consecutive strides
#: share their mid-stance instant exactly)
GAP_TOLERANCE_S = 1e-3


@dataclass(frozen=True)
class Segment:
    """One stride on the map: from ``start`` to ``end`` (east, north; metres), at ``t_s``."""

    t_s: float
    start: tuple[float, float]
    end: tuple[float, float]
    #: seconds without a stride before this one, when a link gap lies there (the filter
    #: restarted: where the foot went meanwhile is unknown); 0 otherwise
    after_gap_s: float = 0.0


def to_view(xy: FloatArray | Sequence[Sequence[float]]) -> FloatArray:
    """(east, north) → the 2D view's (east, −north): drawn north up."""
    a = np.array(xy, dtype=float).reshape(-1, 2)
    a[:, 1] = -a[:, 1]
    return a


@dataclass
class Bounds:
    """The smallest box around everything drawn (east, north)."""

    lo: FloatArray = field(default_factory=lambda: np.full(2, np.inf))
    hi: FloatArray = field(default_factory=lambda: np.full(2, -np.inf))

    def add(self, xy: FloatArray | Sequence[Sequence[float]]) -> None:
        a = np.asarray(xy, dtype=float).reshape(-1, 2)
        if len(a):
            self.lo = np.minimum(self.lo, a.min(axis=0))
            self.hi = np.maximum(self.hi, a.max(axis=0))

    @property
    def empty(self) -> bool:
        return not bool(np.all(np.isfinite(self.lo)))

    def view_range(
        self, margin_m: float = 1.0, fraction: float = 0.08, max_aspect: float = 2.0
    ) -> tuple[tuple[float, float], tuple[float, float]]:
        """``(x_range, y_range)`` of the 2D view (y down) with a margin on every side.

        The viewer scales the map to the x range; the x range is widened to ``max_aspect``
        times the y range so that the whole height shows in any view up to that wide.
        """
        if self.empty:
            return ((-10.0, 10.0), (-5.0, 5.0))
        span = float(np.max(self.hi - self.lo))
        m = max(margin_m, fraction * span)
        lo, hi = self.lo - m, self.hi + m
        centre, half = (lo + hi) / 2, np.maximum((hi - lo) / 2, MIN_HALF_SPAN_M)
        (x0, y0), (x1, y1) = centre - half, centre + half
        width = max(x1 - x0, max_aspect * (y1 - y0))
        xc = 0.5 * (x0 + x1)
        return ((float(xc - width / 2), float(xc + width / 2)), (float(-y1), float(-y0)))


class MapFrame:
    """Turns one unit's strides into map segments (see the module docstring)."""

    def __init__(
        self,
        *,
        heading_rad: float | None = None,
        origin_xy: tuple[float, float] = (0.0, 0.0),
        align_after_m: float = ALIGN_AFTER_M,
        path_xy_m: FloatArray | None = None,
    ) -> None:
        self.target_heading = NORTH if heading_rad is None else heading_rad
        self.origin = np.asarray(origin_xy, dtype=float)
        #: the known path: the unit's chord from its start is turned onto the path's chord of
        #: the same length (:func:`first_heading`), not onto a heading fixed beforehand
        self.path = path_xy_m
        self.align_after_m = align_after_m
        self._start: FloatArray | None = None  # navigation frame
        self._last_end: FloatArray | None = None
        self._last_end_s: float | None = None
        self._rot: FloatArray | None = None
        self._held: list[tuple[float, FloatArray, FloatArray, float]] = []

    def retarget(
        self,
        *,
        origin_xy: tuple[float, float],
        heading_rad: float | None = None,
        path_xy_m: FloatArray | None = None,
    ) -> None:
        """A known path came in before the rotation was fixed: start there, along its leg."""
        if self._rot is None:
            self.target_heading = NORTH if heading_rad is None else heading_rad
            self.origin = np.asarray(origin_xy, dtype=float)
            self.path = path_xy_m

    @property
    def aligned(self) -> bool:
        return self._rot is not None

    @property
    def last_end_s(self) -> float | None:
        """When the last stride added ended."""
        return self._last_end_s

    def add(self, stride: Stride, *, after_gap: bool = False) -> list[Segment]:
        """The segments that can be drawn now (none while the rotation is not yet known).
        ``after_gap``: a link gap lies between this stride and the one before."""
        end = np.asarray(stride.position_xy_m, dtype=float)
        # a stride starts where the one before ended, unless a gap lies between them (a stand
        # between two walks is no gap: the foot stood where the last stride ended)
        gap = 0.0 if self._last_end_s is None else max(stride.start_s - self._last_end_s, 0.0)
        if self._last_end is not None and (gap <= GAP_TOLERANCE_S or not after_gap):
            start = self._last_end
            gap = 0.0
        else:  # the first stride starts where the foot stood
            start = stride_start_xy(stride)
            if self._start is None:
                self._start = start
        self._last_end = end
        self._last_end_s = stride.end_s
        self._held.append((stride.end_s, start, end, gap))
        if self._rot is None:
            assert self._start is not None
            d = end - self._start
            if math.hypot(d[0], d[1]) < self.align_after_m:
                return []
            self._fix_rotation(d)
        return self._release()

    def finish(self) -> list[Segment]:
        """Whatever is still held (a unit that never got ``align_after_m`` from its start)."""
        if self._rot is None and self._held:
            start = self._start
            assert start is not None
            far = max(self._held, key=lambda h: float(np.hypot(*(h[2] - start))))
            self._fix_rotation(far[2] - start)
        return self._release()

    def _fix_rotation(self, d: FloatArray) -> None:
        a = 0.0
        reach = math.hypot(d[0], d[1])
        if reach > 1e-9:
            target = None if self.path is None else first_heading(self.path, within_m=reach)
            target = self.target_heading if target is None else target
            a = target - math.atan2(float(d[1]), float(d[0]))
        self._rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])

    def _map(self, p: FloatArray) -> tuple[float, float]:
        assert self._rot is not None and self._start is not None
        q = self._rot @ (p - self._start) + self.origin
        return (float(q[0]), float(q[1]))

    def _release(self) -> list[Segment]:
        out = [Segment(t, self._map(a), self._map(b), gap) for t, a, b, gap in self._held]
        self._held.clear()
        return out
