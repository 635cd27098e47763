"""Batching rows into chunks: one chunk per entity per batch, never per block.

Every send (``send_arrow_chunk``, as ``rr.send_columns``) becomes one chunk of the recording,
with about 1 kB of schema and index overhead. Rows are therefore held per entity (and per set of
timelines) and sent together:

* to the **file**, when an entity holds ``max_rows`` rows, or its rows span ``max_span_s`` of
  sensor time (``sparse_span_s`` for an entity with fewer than ``sparse_rows`` rows: strides,
  labels) — a rule on the data alone, so a live session and ``process --save`` of its recording
  cut the same chunks and write files of the same size;
* to the **viewer**: the raw signals of the first tab (``urgent``) at the end of the sink call
  that brought them, unless the entity was sent less than ``urgent_interval_s`` ago, so what
  the unit measured is on screen within a frame or two; everything else once its oldest row
  has waited ``max_age_s`` (each call costs about 0.2-0.4 ms of CPU, whatever its rows).

An :class:`Outlet` is one recording stream with its rule; the sink feeds every outlet the same
rows (a file outlet, a viewer outlet, or both).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import rerun as rr
from rerun import bindings

from shimmerlive.sinks.rerun.paths import SAMPLE, SENSOR_TIME, WALL_TIME

Columns = Iterable[Any]  # rr.ComponentColumn-likes
Builder = Callable[[Mapping[str, npt.NDArray[Any]]], Columns]


@dataclass(frozen=True)
class FlushPolicy:
    """When held rows of one entity are sent (see the module docstring)."""

    max_rows: int
    max_span_s: float | None = None
    max_age_s: float | None = None
    urgent_interval_s: float | None = None
    sparse_rows: int = 0
    sparse_span_s: float | None = None

    def span_s(self, rows: int) -> float | None:
        if self.sparse_span_s is not None and rows < self.sparse_rows:
            return self.sparse_span_s
        return self.max_span_s


#: the file: large chunks, cut by the data alone (at 51.2 Hz a chunk is 80 s of one channel;
#: strides and labels are cut every 10 minutes). What a crash can lose of the .rrd is what is
#: held; the MCAP recording keeps everything.
FILE_POLICY = FlushPolicy(max_rows=4096, max_span_s=120.0, sparse_rows=256, sparse_span_s=600.0)
#: the viewer: acceleration and angular rate are sent with the block that brought them, but not
#: more often than every 15 ms per entity (at 51.2 Hz a live block comes every 20-40 ms; at
#: 1024 Hz every few ms); the rest waits up to 250 ms
VIEWER_POLICY = FlushPolicy(max_rows=2048, max_age_s=0.25, urgent_interval_s=0.015)


#: ``Scalars:scalars`` without the Float64 component type: Rerun checks a typed column's
#: datatype (``rerun rrd verify``), an untyped one it plots by its datatype ("plot any scalar",
#: Rerun ≥ 0.30). Every scalar of the recording uses it: the viewer does not draw Float64
#: ``Scalars`` in a recording that has this untyped column too.
_SCALARS = rr.ComponentDescriptor("Scalars:scalars", archetype="rerun.archetypes.Scalars")


@dataclass(frozen=True)
class ArrowColumn:
    """A component column built as Arrow directly (what ``rr.ComponentColumn`` gives, without
    its conversions): ``component_descriptor()`` and ``as_arrow_array()`` as Rerun's."""

    descriptor: Any
    array: pa.Array

    def component_descriptor(self) -> Any:
        return self.descriptor

    def as_arrow_array(self) -> pa.Array:
        return self.array


def float32_scalars(values: npt.ArrayLike) -> list[Any]:
    """A ``Scalars:scalars`` column of (N,) or (N, k) values stored as float32.

    A Shimmer3 channel has 12 to 16 significant bits, far below float32's 24, and the .rrd is
    half the size.
    """
    arr = np.asarray(values, dtype=np.float32)
    if arr.ndim == 1:
        arr = arr[:, None]
    n, k = arr.shape
    flat = _arrow(pa.float32(), np.ascontiguousarray(arr).ravel())
    return [ArrowColumn(_SCALARS, pa.ListArray.from_arrays(_offsets(n, k), flat))]


_OFFSETS: dict[tuple[int, int], pa.Array] = {}


def _offsets(n: int, k: int) -> pa.Array:
    """The list offsets of ``n`` rows of ``k`` values (Arrow arrays are immutable: the few
    shapes a live session sends are built once)."""
    got = _OFFSETS.get((n, k))
    if got is None:
        got = _arrow(pa.int32(), np.arange(0, n * k + 1, k, dtype=np.int32))
        if n <= 64:
            _OFFSETS[(n, k)] = got
    return got


def _arrow(kind: pa.DataType, values: npt.NDArray[Any]) -> pa.Array:
    """A contiguous numpy array as an Arrow array of ``kind`` without copying or checks (a
    tenth of ``pa.array``'s cost for the few rows of a live block)."""
    data = np.ascontiguousarray(values)
    return pa.Array.from_buffers(kind, len(data), [None, pa.py_buffer(data)])


@dataclass
class _Held:
    """Rows of one entity waiting to be sent."""

    entity: str
    build: Builder
    timelines: tuple[str, ...]
    times: dict[str, list[npt.NDArray[Any]]] = field(default_factory=dict)
    fields: dict[str, list[npt.NDArray[Any]]] = field(default_factory=dict)
    rows: int = 0
    t_first: float = 0.0
    since: float = 0.0  # host clock (monotonic) of the oldest held row
    urgent: bool = False
    last_sent: float = -math.inf  # host clock of the last send

    def take(self) -> tuple[dict[str, npt.NDArray[Any]], dict[str, npt.NDArray[Any]]]:
        # (one block's rows, as a viewer's urgent entity mostly holds, need no joining)
        times = {k: v[0] if len(v) == 1 else np.concatenate(v) for k, v in self.times.items()}
        fields = {k: v[0] if len(v) == 1 else np.concatenate(v) for k, v in self.fields.items()}
        self.times.clear()
        self.fields.clear()
        self.rows = 0
        return times, fields


def _index(name: str, values: npt.NDArray[Any]) -> pa.Array:
    """A timeline's column as Arrow, as ``rr.TimeColumn`` makes it (seconds to whole ns)."""
    if name == SAMPLE:
        return _arrow(pa.int64(), np.asarray(values, dtype=np.int64))
    if name == WALL_TIME:
        return _arrow(pa.timestamp("ns"), np.asarray(values, dtype=np.int64))
    return _arrow(pa.duration("ns"), (np.asarray(values, dtype=float) * 1e9).astype(np.int64))


class Outlet:
    """One recording stream and the rows held for it."""

    def __init__(
        self,
        rec: rr.RecordingStream,
        policy: FlushPolicy,
        *,
        name: str,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.rec = rec
        self._native = rec.to_native()
        self.policy = policy
        self.name = name
        self._clock = clock
        self._held: dict[tuple[str, tuple[str, ...]], _Held] = {}
        self.chunks_sent = 0
        self.rows_sent = 0
        self.closed = False

    def add(
        self,
        entity: str,
        build: Builder,
        t_s: npt.NDArray[Any],
        fields: Mapping[str, npt.NDArray[Any]],
        *,
        times: Mapping[str, npt.NDArray[Any]] | None = None,
        urgent: bool = False,
    ) -> None:
        """Hold rows at sensor times ``t_s`` (seconds) with ``fields`` (arrays of len(t_s)) and,
        optionally, more timelines (``sample``: int, ``wall_time``: host ns); ``urgent`` rows
        go to a viewer sooner."""
        n = len(t_s)
        if n == 0:
            return
        extra = dict(times or {})
        key = (entity, tuple(sorted(extra)))
        held = self._held.get(key)
        if held is None:
            held = self._held[key] = _Held(entity, build, (SENSOR_TIME, *key[1]), urgent=urgent)
        p = self.policy
        span = p.span_s(held.rows)
        if held.rows and span is not None and float(t_s[-1]) - held.t_first >= span:
            self._send(held)
        if not held.rows:
            held.t_first = float(t_s[0])
            held.since = self._clock()
        held.times.setdefault(SENSOR_TIME, []).append(np.asarray(t_s, dtype=float))
        for k, v in extra.items():
            held.times.setdefault(k, []).append(np.asarray(v))
        for k, v in fields.items():
            held.fields.setdefault(k, []).append(np.asarray(v))
        held.rows += n
        if held.rows >= p.max_rows:
            self._send(held)

    def service(self) -> None:
        """Send what has waited ``max_age_s`` (viewer outlets; call at every sink call)."""
        p = self.policy
        if p.max_age_s is None:
            return
        now = self._clock()
        due = now - p.max_age_s
        for held in self._held.values():
            if not held.rows:
                continue
            if held.urgent and p.urgent_interval_s is not None:
                if now - held.last_sent >= p.urgent_interval_s:
                    self._send(held)
            elif held.since <= due:
                self._send(held)

    def flush(self) -> None:
        """Send everything held."""
        for held in self._held.values():
            if held.rows:
                self._send(held)

    def _send(self, held: _Held) -> None:
        held.last_sent = self._clock()
        times, fields = held.take()
        n = len(times[SENSOR_TIME])
        step = self.policy.max_rows
        for a in range(0, n, step):
            b = min(a + step, n)
            sl = slice(a, b) if (a, b) != (0, n) else slice(None)
            # what rr.send_columns does, without its per-call conversions (a third of the cost)
            bindings.send_arrow_chunk(
                held.entity,
                timelines={k: _index(k, times[k][sl]) for k in held.timelines},
                components={
                    c.component_descriptor(): c.as_arrow_array()
                    for c in held.build({k: v[sl] for k, v in fields.items()})
                },
                recording=self._native,
            )
            self.chunks_sent += 1
        self.rows_sent += n

    def log_static(self, entity: str, *archetypes: Any) -> None:
        self.rec.log(entity, *archetypes, static=True)
