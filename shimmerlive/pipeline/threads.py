"""Threads that stop cleanly and fail loudly, and the replay/processing pipeline built on them.

::

    source (recording, importer, device) ──▶ reader thread ──queue──▶ processing thread ──▶ sinks

* :class:`Worker` is the one thread base class: ``stop()`` sets an event, wakes the thread
  (``_wake``: e.g. cancel a blocking read), joins it, and re-raises any exception the thread died
  of, so errors never vanish.
* :class:`SourceReader` pulls items from a :class:`~shimmerlive.sources.base.Source`, paced to
  ``speed`` × real time by sensor time (``None``: as fast as possible), into a bounded queue.
* :class:`ProcessingWorker` feeds a :class:`~shimmerlive.pipeline.processor.Processor` and the
  sinks; it owns them (each algorithm instance belongs to one thread).
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from shimmerlive.algorithms import DeviceResult, EngineOutput
from shimmerlive.pipeline.processor import Processor
from shimmerlive.records import CalibrationChange, Label, LinkGap, SampleBlock, Stride
from shimmerlive.sources.base import Source, SourceItem

logger = logging.getLogger(__name__)

_END = object()  # queue sentinel: the source is exhausted


class Worker(threading.Thread):
    """A daemon thread with an Event-based stop; an exception in ``work`` is kept and re-raised
    by :meth:`stop` (or :meth:`join_and_raise`)."""

    def __init__(self, name: str) -> None:
        super().__init__(name=name, daemon=True)
        self.stopping = threading.Event()
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            self.work()
        except BaseException as exc:  # kept and re-raised on the controlling thread
            logger.error("%s died: %s", self.name, exc)
            self.error = exc

    def work(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _wake(self) -> None:
        """Unblock ``work`` after ``stopping`` is set (override: cancel a read, put a sentinel)."""

    def stop(self, timeout_s: float = 10.0) -> None:
        """Ask the thread to stop, wait for it, and re-raise what it died of."""
        self.stopping.set()
        self._wake()
        self.join_and_raise(timeout_s)

    def join_and_raise(self, timeout_s: float | None = None) -> None:
        if self.is_alive():
            self.join(timeout_s)
        if self.is_alive():
            logger.warning("%s did not stop within %.1f s", self.name, timeout_s or 0.0)
        if self.error is not None:
            err, self.error = self.error, None
            raise err


def _put(q: queue.Queue[Any], item: Any, stopping: threading.Event) -> bool:
    """Put with back-pressure; give up (False) once ``stopping`` is set."""
    while not stopping.is_set():
        try:
            q.put(item, timeout=0.1)
            return True
        except queue.Full:
            continue
    return False


def _item_time(item: SourceItem) -> float | None:
    if isinstance(item, SampleBlock):
        return float(item.t_s[-1]) if len(item) else None
    if isinstance(item, Label):
        return item.start_s
    return item.start_s


class SourceReader(Worker):
    """Reads a source into ``out``, paced to ``speed`` × real time (``None``: no pacing).

    ``clock`` and ``sleep`` are parameters for tests.
    """

    def __init__(
        self,
        source: Source,
        out: queue.Queue[Any],
        *,
        speed: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] | None = None,
    ) -> None:
        super().__init__("shimmerlive-reader")
        self.source = source
        self.out = out
        self.speed = speed
        self._clock = clock
        self._sleep = sleep
        self.items_read = 0

    def _pace(self, t_first: float, wall_first: float, t_item: float) -> None:
        assert self.speed is not None
        due = wall_first + (t_item - t_first) / self.speed
        while not self.stopping.is_set():
            delay = due - self._clock()
            if delay <= 0:
                return
            if self._sleep is not None:
                self._sleep(min(delay, 0.05))
            else:
                self.stopping.wait(min(delay, 0.05))

    def _wake(self) -> None:
        request_stop = getattr(self.source, "request_stop", None)
        if request_stop is not None:
            request_stop()

    def work(self) -> None:
        t_first: float | None = None
        wall_first = 0.0
        items: Iterator[SourceItem] = iter(self.source.items())
        try:
            for item in items:
                if self.stopping.is_set():
                    break
                t_item = _item_time(item)
                if self.speed is not None and t_item is not None:
                    if t_first is None:
                        t_first, wall_first = t_item, self._clock()
                    self._pace(t_first, wall_first, t_item)
                if not _put(self.out, item, self.stopping):
                    break
                self.items_read += 1
        finally:
            close = getattr(items, "close", None)
            if close is not None:
                close()  # a generator source releases its device or file now
            _put(self.out, _END, threading.Event())  # always tell the consumer we are done


class Sink(Protocol):
    """What the processing thread calls; every method runs on the processing thread."""

    def log_samples(self, block: SampleBlock) -> None: ...

    def log_output(self, device: str, out: EngineOutput) -> None: ...

    def log_item(self, item: Label | LinkGap) -> None: ...

    def close(self) -> None: ...


@dataclass
class Status:
    """A snapshot of the pipeline for the panel or a status line (copied, never shared)."""

    samples: dict[str, int] = field(default_factory=dict)
    strides: dict[str, int] = field(default_factory=dict)
    last_t_s: dict[str, float] = field(default_factory=dict)
    finished: bool = False
    gaps: dict[str, int] = field(default_factory=dict)  # link gaps seen (lost packets, reconnects)
    gap_samples: dict[str, int] = field(default_factory=dict)  # samples missing in those gaps
    last_stride: dict[str, Stride] = field(default_factory=dict)
    sink_errors: list[str] = field(default_factory=list)
    # filled by LiveSession from the device sessions (empty for replays)
    lost_samples: dict[str, int] = field(default_factory=dict)
    reconnects: dict[str, int] = field(default_factory=dict)
    battery_mv: dict[str, float | None] = field(default_factory=dict)


class ProcessingWorker(Worker):
    """Feeds queued items to the processor and the sinks; finishes when the source ends.

    A sink that fails (viewer gone, disk full) is logged, closed and dropped: the others, and the
    analysis, go on.
    """

    def __init__(
        self,
        processor: Processor,
        inbox: queue.Queue[Any],
        sinks: list[Sink],
        *,
        producers: int = 1,
        keep_recent_s: float = 0.0,
    ) -> None:
        super().__init__("shimmerlive-processing")
        self.producers = producers
        self.keep_recent_s = keep_recent_s
        self._recent: dict[str, deque[SampleBlock]] = {}
        self.processor = processor
        self.inbox = inbox
        self.sinks = list(sinks)
        self.results: list[DeviceResult] | None = None
        self._status = Status()
        self._status_lock = threading.Lock()
        self.sink_errors: list[str] = []
        previous = processor.on_output

        def on_output(device: str, out: EngineOutput) -> None:
            if previous is not None:
                previous(device, out)
            self._to_sinks("log_output", device, out)
            if out.strides:
                with self._status_lock:
                    self._status.strides[device] = self._status.strides.get(device, 0) + len(
                        out.strides
                    )
                    self._status.last_stride[device] = out.strides[-1]

        processor.on_output = on_output

    def status(self) -> Status:
        """A copy of the current status (any thread)."""
        with self._status_lock:
            s = self._status
            return Status(
                dict(s.samples),
                dict(s.strides),
                dict(s.last_t_s),
                s.finished,
                gaps=dict(s.gaps),
                gap_samples=dict(s.gap_samples),
                last_stride=dict(s.last_stride),
                sink_errors=list(self.sink_errors),
            )

    def recent(self, device: str, window_s: float) -> SampleBlock | None:
        """The last ``window_s`` of sensor time of ``device``'s samples as one block (any
        thread), or ``None`` when none are kept (``keep_recent_s`` is 0) or none arrived."""
        with self._status_lock:
            blocks = list(self._recent.get(device, ()))
        blocks = [b for b in blocks if len(b)]
        if not blocks:
            return None
        t_end = float(blocks[-1].t_s[-1])
        names = set(blocks[0].channels)
        for b in blocks[1:]:
            names &= set(b.channels)
        t = np.concatenate([b.t_s for b in blocks])
        keep = t >= t_end - window_s
        return SampleBlock(
            device=device,
            t_s=t[keep],
            seq=np.concatenate([b.seq for b in blocks])[keep],
            channels={k: np.concatenate([b.channels[k] for b in blocks])[keep] for k in names},
            units=blocks[-1].units,
        )

    def _keep_recent(self, block: SampleBlock) -> None:
        """Called under the status lock."""
        if self.keep_recent_s <= 0 or not len(block):
            return
        kept = self._recent.setdefault(block.device, deque())
        kept.append(block)
        t_end = float(block.t_s[-1])
        while len(kept) > 1 and float(kept[1].t_s[0]) <= t_end - self.keep_recent_s:
            kept.popleft()

    def _to_sinks(self, method: str, *args: Any) -> None:
        for sink in list(self.sinks):
            try:
                getattr(sink, method)(*args)
            except Exception as exc:
                msg = f"{type(sink).__name__} failed and was dropped: {exc}"
                logger.warning(msg)
                self.sink_errors.append(msg)
                self.sinks.remove(sink)
                try:
                    sink.close()
                except Exception as close_exc:
                    logger.debug("closing a failed sink: %s", close_exc)

    def _wake(self) -> None:
        with contextlib.suppress(queue.Full):
            self.inbox.put_nowait(_END)

    def work(self) -> None:
        ended = 0
        try:
            while True:
                item = self.inbox.get()
                if item is _END:
                    ended += 1
                    if ended >= self.producers or self.stopping.is_set():
                        break
                    continue
                self.processor.feed(item)
                if isinstance(item, SampleBlock):
                    self._to_sinks("log_samples", item)
                    with self._status_lock:
                        d = item.device
                        self._status.samples[d] = self._status.samples.get(d, 0) + len(item)
                        if len(item):
                            self._status.last_t_s[d] = float(item.t_s[-1])
                        self._keep_recent(item)
                else:
                    self._to_sinks("log_item", item)
                    if isinstance(item, LinkGap):
                        with self._status_lock:
                            d = item.device
                            self._status.gaps[d] = self._status.gaps.get(d, 0) + 1
                            self._status.gap_samples[d] = (
                                self._status.gap_samples.get(d, 0) + item.lost_samples
                            )
            self.results = self.processor.finish()
        finally:
            for sink in self.sinks:
                try:
                    sink.close()
                except Exception as exc:
                    logger.warning("closing %s: %s", type(sink).__name__, exc)
            with self._status_lock:
                self._status.finished = True


class Pipeline:
    """Reader threads (one per source) feeding one processing thread, with a start/stop order
    that keeps data safe: readers stop first (devices stop streaming), then the processing
    thread drains the queue, finishes the engines and closes the sinks.

    Any thread may call :meth:`inject` (e.g. a session label from the panel) and
    :meth:`status`; :meth:`start`, :meth:`poll` and :meth:`stop` belong to the controlling thread.
    """

    def __init__(
        self,
        sources: list[Source],
        processor: Processor,
        sinks: list[Sink],
        *,
        speed: float | None = None,
        queue_items: int = 256,
        keep_recent_s: float = 0.0,
    ) -> None:
        self.queue: queue.Queue[Any] = queue.Queue(maxsize=queue_items)
        self.readers = [SourceReader(s, self.queue, speed=speed) for s in sources]
        self.worker = ProcessingWorker(
            processor,
            self.queue,
            sinks,
            producers=len(self.readers),
            keep_recent_s=keep_recent_s,
        )
        self._started = False

    def start(self) -> None:
        self.worker.start()
        for r in self.readers:
            r.start()
        self._started = True

    @property
    def running(self) -> bool:
        return self.worker.is_alive()

    def inject(self, item: Label | LinkGap | CalibrationChange) -> None:
        """Hand a label (or gap, or calibration change) to the processing thread, in order with
        the samples; it reaches every sink's ``log_item``."""
        self.queue.put(item)

    def status(self) -> Status:
        return self.worker.status()

    def poll(self, timeout_s: float = 0.2) -> bool:
        """Wait up to ``timeout_s``; True while running. Re-raises a reader's fatal error (a
        device lost for good) after stopping everything cleanly."""
        self.worker.join(timeout_s)
        for r in self.readers:
            if r.error is not None and self.worker.is_alive():
                err = r.error
                self.abort()
                raise err
        return self.worker.is_alive()

    def abort(self) -> None:
        """Stop now (Ctrl-C, fatal error): errors met while stopping are logged, not raised."""
        _stop_all(self.readers, self.worker)

    def stop(self) -> list[DeviceResult]:
        """Stop the sources (if still going), wait for the processing thread, return results."""
        for r in self.readers:
            r.stopping.set()
            r._wake()
        return self.join()

    def join(self) -> list[DeviceResult]:
        """Wait until every source ended and the processing thread finished; results."""
        errors = []
        while self.worker.is_alive():
            self.worker.join(0.2)
            if any(r.error is not None for r in self.readers):
                break
        for r in self.readers:
            try:
                r.stop()
            except Exception as exc:
                errors.append(exc)
        self.worker.join_and_raise()
        if errors:
            raise errors[0]
        assert self.worker.results is not None
        return self.worker.results


def run_pipeline(
    source: Source | list[Source],
    processor: Processor,
    sinks: list[Sink],
    *,
    speed: float | None = None,
    queue_items: int = 256,
    on_tick: Callable[[Status], None] | None = None,
) -> list[DeviceResult]:
    """Run ``source`` (or several, one reader thread each) through a processing thread until
    every source ends.

    Ctrl-C (KeyboardInterrupt on the calling thread) stops both threads cleanly — sinks are
    closed, so files stay readable — and is then re-raised.
    """
    sources = source if isinstance(source, list) else [source]
    pipeline = Pipeline(sources, processor, sinks, speed=speed, queue_items=queue_items)
    pipeline.start()
    try:
        while pipeline.poll():
            if on_tick is not None:
                on_tick(pipeline.status())
    except BaseException:
        pipeline.abort()
        raise
    return pipeline.join()


def _stop_all(readers: list[SourceReader], worker: ProcessingWorker) -> None:
    """Stop readers first (devices stop streaming), then the processing thread (sinks close);
    errors met while stopping are logged, not raised over the one being handled."""
    for r in readers:
        r.stopping.set()
        r._wake()
    for r in readers:
        try:
            r.stop()
        except Exception as exc:
            logger.warning("%s: %s", r.name, exc)
    try:
        worker.stop()
    except Exception as exc:
        logger.warning("%s: %s", worker.name, exc)
