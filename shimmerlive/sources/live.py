"""A live Shimmer3 (or an emulated one on a pty) as a :class:`~shimmerlive.sources.base.Source`.

``connect()`` opens the port, initialises and configures the unit on the caller's thread (so a
missing port or a silent unit fails before anything starts); ``items()`` then streams, on the
reader thread, until ``request_stop()`` (any thread), ``duration_s`` of sensor time, or the
generator is closed — in every case the unit is told to stop and the port is closed.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Iterator

from shimmerlive.device.session import DeviceSession, SessionSettings
from shimmerlive.records import DeviceInfo, RawChunk, SampleBlock
from shimmerlive.sources.base import SourceItem

logger = logging.getLogger(__name__)


class DeviceSource:
    """One unit on ``port``, labelled ``label`` in every record."""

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
        raw_sink: Callable[[RawChunk], None] | None = None,
        settings: SessionSettings | None = None,
    ) -> None:
        self.path = port
        self.label = label
        self.rate_hz = rate_hz
        self.duration_s = duration_s
        self.warnings: list[str] = []
        self.devices: list[DeviceInfo] = []
        self._stop = threading.Event()
        self.session = DeviceSession(
            port,
            label=label,
            settings=settings,
            raw_sink=raw_sink,
            placement=placement,
            side=side,
        )

    def connect(self) -> DeviceInfo:
        """Open, initialise and configure the unit; its configuration as a DeviceInfo."""
        self.session.open()
        try:
            self.session.initialise()
            if self.rate_hz is not None:
                self.session.configure(rate_hz=self.rate_hz)
        except BaseException:
            self.session.close()
            raise
        info = self.session.device_info()
        self.devices = [info]
        return info

    def close(self) -> None:
        """Release the port of a unit that was connected but will not stream (a run that
        failed to start); any thread."""
        self._stop.set()
        self.session.close()

    def request_stop(self) -> None:
        """Stop streaming at the next read (any thread)."""
        self._stop.set()

    def items(self) -> Iterator[SourceItem]:
        if not self.devices:
            self.connect()
        try:
            self.session.start()
            while not self._stop.is_set():
                for item in self.session.read():
                    yield item
                    if (
                        self.duration_s is not None
                        and isinstance(item, SampleBlock)
                        and len(item)
                        and item.t_s[-1] >= self.duration_s
                    ):
                        self._stop.set()
        finally:
            self.session.close()
            logger.info(
                "%s: closed after %d lost samples, %d reconnections",
                self.path,
                self.session.lost_samples,
                self.session.reconnects,
            )
