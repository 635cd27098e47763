"""A live Shimmer3 (or an emulated one on a pty) as a :class:`~shimmerlive.sources.base.Source`.

``connect()`` opens the port, initialises and configures the unit on the caller's thread (so a
missing port or a silent unit fails before anything starts); ``items()`` then streams, on the
reader thread, until ``request_stop()`` (any thread), ``duration_s`` of sensor time, or the
generator is closed — in every case the unit is told to stop and the port is closed. On a stop
or the end of ``duration_s`` the samples received up to the unit's stop are yielded too, so the
source yields exactly what a recording of the session holds.

A hang-up or a stall is survived (the session reopens the port for ``reconnect_for_s``, see
:class:`~shimmerlive.device.session.SessionSettings`); a unit lost for good ends ``items()``
with a :class:`~shimmerlive.errors.DeviceError` after everything received was yielded.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import Future
from typing import Any, TypeVar, cast

from shimmerlive.device.session import DeviceSession, RawSinkItem, SessionSettings
from shimmerlive.records import DeviceInfo, SampleBlock
from shimmerlive.sources.base import SourceItem

logger = logging.getLogger(__name__)

T = TypeVar("T")


class DeviceSource:
    """One unit on ``port``, labelled ``label`` in every record.

    ``gait_setup`` sets the unit up for gait analysis at connect
    (:meth:`DeviceSession.configure_for_gait`: wide-range accelerometer ±16 g, gyroscope
    ±2000 deg/s); without it (the default) the unit keeps its own configuration
    (``--keep-config``). Items are sample blocks, link gaps and, after a calibration was
    written to the unit, :class:`~shimmerlive.records.CalibrationChange` records.
    ``raw_sink`` receives every raw chunk and link event of the session (for the recorder).
    """

    format = "live"

    def __init__(
        self,
        port: str,
        *,
        label: str,
        rate_hz: float | None = None,
        placement: str = "",
        side: str = "",
        duration_s: float | None = None,
        raw_sink: Callable[[RawSinkItem], None] | None = None,
        settings: SessionSettings | None = None,
        gait_setup: bool = False,
    ) -> None:
        self.path = port
        self.label = label
        self.rate_hz = rate_hz
        self.duration_s = duration_s
        self.gait_setup = gait_setup
        self.warnings: list[str] = []
        self.devices: list[DeviceInfo] = []
        self._stop = threading.Event()
        self._calls: list[tuple[Callable[[DeviceSession], Any], Future[Any]]] = []
        self._calls_lock = threading.Lock()
        self.session = DeviceSession(
            port,
            label=label,
            settings=settings,
            raw_sink=raw_sink,
            placement=placement,
            side=side,
        )

    def connect(self) -> DeviceInfo:
        """Open, initialise and configure the unit; its configuration as a DeviceInfo. A link
        lost meanwhile is reconnected and the setup run again
        (:meth:`DeviceSession.set_up`)."""
        self.session.open()
        try:
            self.session.set_up(self._set_up)
        except BaseException:
            self.session.close()
            raise
        info = self.session.device_info()
        self.devices = [info]
        return info

    def _set_up(self) -> None:
        self.session.initialise()
        if self.gait_setup:
            self.session.configure_for_gait(rate_hz=self.rate_hz)
        elif self.rate_hz is not None:
            self.session.configure(rate_hz=self.rate_hz)

    def _set_up_and_start(self) -> None:
        self._set_up()
        self.session.start()

    def close(self) -> None:
        """Release the port of a unit that was connected but will not stream (a run that
        failed to start); any thread."""
        self._stop.set()
        self.session.close()

    def request_stop(self) -> None:
        """Stop streaming at once (any thread): a reconnection back-off or a wait for the
        unit ends within one read timeout."""
        self._stop.set()
        self.session.request_stop()

    def call(self, fn: Callable[[DeviceSession], T]) -> Future[T]:
        """Run ``fn(session)`` on the reader thread between two reads (any thread), e.g.
        ``source.call(lambda s: s.write_calibration(cals))``; its result (or error) arrives in
        the returned future. What it hands out (a calibration change) is yielded in order."""
        future: Future[T] = Future()
        with self._calls_lock:
            self._calls.append((fn, future))
        return future

    def _run_calls(self) -> None:
        with self._calls_lock:
            calls, self._calls = self._calls, []
        for fn, future in calls:
            if not future.set_running_or_notify_cancel():
                continue
            try:
                future.set_result(fn(self.session))
            except Exception as exc:  # handed to the caller through the future
                future.set_exception(exc)

    def items(self) -> Iterator[SourceItem]:
        if not self.devices:
            self.connect()
        # without the CRC the framing holds the newest packet back until the next one confirms
        # its end (the stop hands it over), so the last sample of a timed stream never arrives
        # by itself: the stream ends when the sample before it has come
        stop_at_s = None
        if self.duration_s is not None:
            rate = self.devices[0].sample_rate_hz or 0.0
            stop_at_s = self.duration_s - (1.5 / rate if rate > 0 else 0.0)
        try:
            # a link lost while starting: the unit is set up again as at connect
            self.session.set_up(self.session.start, again=self._set_up_and_start)
            while not self._stop.is_set():
                if self._calls:
                    self._run_calls()
                for item in self.session.read():
                    yield cast(SourceItem, item)
                    if (
                        stop_at_s is not None
                        and isinstance(item, SampleBlock)
                        and len(item)
                        and item.t_s[-1] >= stop_at_s
                    ):
                        self._stop.set()
            # what arrived until the unit stopped is in the recording: hand it over as well
            for item in self.session.finish():
                yield cast(SourceItem, item)
        finally:
            with self._calls_lock:
                calls, self._calls = self._calls, []
            for _, future in calls:
                future.cancel()
            self.session.close()
            logger.info(
                "%s: closed after %d lost samples, %d reconnections",
                self.path,
                self.session.lost_samples,
                self.session.reconnects,
            )
