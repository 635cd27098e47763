"""Threads that stop cleanly and fail loudly: the thread base class and the source reader.

* :class:`Worker` is the one thread base class: ``stop()`` sets an event, wakes the thread
  (``_wake``: e.g. cancel a blocking read), joins it, and re-raises any exception the thread died
  of, so errors never vanish; an unexpected one is logged with its traceback.
* :class:`SourceReader` pulls items from a :class:`~shimmerlive.sources.base.Source`, paced to
  ``speed`` × real time by sensor time (``None``: as fast as possible), into a bounded queue,
  and always ends with an :class:`EndOf` naming its source.

The processing thread that consumes the queue is the run's (:mod:`shimmerlive.pipeline.run`).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

from shimmerlive.errors import ShimmerliveError
from shimmerlive.records import SampleBlock
from shimmerlive.sources.base import Source, SourceItem

logger = logging.getLogger(__name__)


class EndOf:
    """Queue sentinel: ``source`` is exhausted (or failed: its reader's ``error`` is set
    before this is put)."""

    __slots__ = ("source",)

    def __init__(self, source: object) -> None:
        self.source = source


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
            if isinstance(exc, ShimmerliveError):
                logger.info("%s ended: %s", self.name, exc)
            else:
                logger.error("%s died: %s", self.name, exc, exc_info=exc)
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


def _put_within(q: queue.Queue[Any], item: Any, timeout_s: float) -> bool:
    """Put, waiting at most ``timeout_s`` for room (False: the consumer is gone)."""
    try:
        q.put(item, timeout=timeout_s)
    except queue.Full:
        return False
    return True


#: how far past the newest sample a label or gap is paced (s of sensor time)
PACE_AHEAD_S = 1.0


def _item_time(item: SourceItem) -> float | None:
    """The sensor time an item is paced by (a label or gap at its start)."""
    if isinstance(item, SampleBlock):
        return float(item.t_s[-1]) if len(item) else None
    t = getattr(item, "start_s", None)
    if t is None:
        t = getattr(item, "t_s", None)
    return None if t is None else float(t)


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
        #: a unit hands over what it received up to its stop (``request_stop``), which is in
        #: its recording: that tail is analysed too; a file's reading simply ends at a stop
        self.drain = getattr(source, "request_stop", None) is not None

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
        last_sample_t: float | None = None
        items: Iterator[SourceItem] = iter(self.source.items())
        try:
            for item in items:
                stopping = self.stopping.is_set()
                if stopping and not self.drain:
                    break
                t_item = _item_time(item)
                if not isinstance(item, SampleBlock) and t_item is not None:
                    # a label or gap is paced with the samples around it, never ahead of them:
                    # a recording's protocol labels reach to the end of the planned session,
                    # and one cut after a second waited 10 minutes for them at real speed
                    if last_sample_t is None:
                        t_item = None
                    else:
                        t_item = min(t_item, last_sample_t + PACE_AHEAD_S)
                elif t_item is not None:
                    last_sample_t = t_item
                if self.speed is not None and t_item is not None and not stopping:
                    if t_first is None:
                        t_first, wall_first = t_item, self._clock()
                    self._pace(t_first, wall_first, t_item)
                if not _put(self.out, item, self.stopping) and not (
                    self.drain and _put_within(self.out, item, 5.0)
                ):
                    break
                self.items_read += 1
        except BaseException as exc:
            self.error = exc  # before the end marker: the consumer sees why the source ended
            raise
        finally:
            close = getattr(items, "close", None)
            if close is not None:
                close()  # a generator source releases its device or file now
            # always tell the consumer we are done, and with which source
            _put(self.out, EndOf(self.source), threading.Event())
