"""How a session decodes its link, as steps a recording can replay exactly.

Pure module. A live :class:`~shimmerlive.device.session.DeviceSession` decodes the bytes it
receives with a :class:`LinkDecoder`. Besides the bytes received (``feed_rx``) and sent
(``feed_tx``), the decoding depends on a few control steps the session takes: the packet layout
and CRC mode it learnt (``configure``), the held-back bytes it decoded when the line went quiet
or the link was lost (``flush``, ``lost``), the bytes it forgot after draining a stream found
running (``discard``), the reconnections with the elapsed time it measured (``reconnected``)
and restarts after a pause (``resumed``).
Each step returns a :class:`LinkEvent`; the session hands them to its raw sink in order with
the raw chunks, and the recorder stores them (``/{dev}/raw/link``). Replay feeds the recorded
bytes and :meth:`LinkDecoder.apply` s the recorded events in the same order, so it decodes
exactly the samples the live session decoded — also across reconnections and configuration
changes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from shimmerlive.device.framing import Ack, DataPackets, Decoder, Nack, Response
from shimmerlive.device.unit import StreamDecoder
from shimmerlive.errors import ProtocolError
from shimmerlive.records import DeviceInfo, RawChunk, SampleBlock

LinkEventKind = Literal["configured", "flush", "discard", "lost", "reconnected", "resumed"]
LINK_EVENT_KINDS: tuple[str, ...] = (
    "configured",
    "flush",
    "discard",
    "lost",
    "reconnected",
    "resumed",
)

LinkItem = SampleBlock | Ack | Nack | Response


@dataclass(frozen=True, slots=True)
class LinkEvent:
    """A step of a session's link that changes how its bytes decode, at host time
    ``host_time_ns``.

    ``configured``: the unit's configuration ``info`` is in force from here (after the
    handshake, a reconfiguration, a calibration written, the restore after a reconnection) with
    ``crc_bytes`` of CRC on every packet and reply. ``flush``: the bytes held back for
    look-ahead were decoded (the line went quiet). ``discard``: the undecoded bytes were
    forgotten (a stream found running at connect, drained). ``lost``: the link was lost
    (``reason``); what was held back was decoded. ``reconnected``: streaming resumed after a
    reconnection, ``elapsed_ticks`` (32768 Hz, host-measured since the last sample; ``None``
    when unknown) resolving timestamp roll-overs. ``resumed``: streaming started again on the
    same link after a pause (``reason``, e.g. a calibration written).
    """

    device: str
    host_time_ns: int
    kind: LinkEventKind
    info: DeviceInfo | None = None
    crc_bytes: int = 0
    elapsed_ticks: int | None = None
    reason: str = ""


#: how a ``lost`` event's reason begins when the reconnection was given up: the unit was lost
#: for good (the recording keeps it; a replay says so as live did)
LOST_FOR_GOOD = "lost for good: "


class LinkDecoder:
    """The decoding state of one device's link: a :class:`~shimmerlive.device.framing.Decoder`
    (framing) and, once the layout is known, a :class:`~shimmerlive.device.unit.StreamDecoder`
    (calibrated samples) on top of it."""

    def __init__(self, device: str, *, tolerance_ticks: int = 2, check_jumps: bool = False) -> None:
        self.device = device
        self.check_jumps = check_jumps
        self.decoder = Decoder(streaming=True, tolerance_ticks=tolerance_ticks)
        self.decoder.unwrapper.label = device  # its warnings name the unit
        self.stream: StreamDecoder | None = None
        self.crc_bytes = 0

    # -- bytes --

    def feed_rx(self, data: bytes) -> list[LinkItem | DataPackets]:
        """Bytes received: samples (or, before the layout is known, undecodable data
        packets), ACKs, NACKs and responses in stream order."""
        if self.stream is not None:
            return list(self.stream.feed_items(data))
        return list(self.decoder.feed(data))

    def feed_tx(self, data: bytes) -> None:
        """Bytes sent: the responses they ask for are expected."""
        self.decoder.expect_command(data)

    # -- control steps --

    def configure(self, info: DeviceInfo, crc_bytes: int, host_ns: int) -> LinkEvent:
        """The layout and calibration of ``info`` with ``crc_bytes`` of CRC from here on."""
        if self.stream is None:
            self.stream = StreamDecoder(
                info, decoder=self.decoder, crc_bytes=crc_bytes, check_jumps=self.check_jumps
            )
        else:
            self.stream.reconfigure(info, crc_bytes=crc_bytes)
        self.crc_bytes = crc_bytes
        return LinkEvent(self.device, host_ns, "configured", info=info, crc_bytes=crc_bytes)

    def flush(self, host_ns: int) -> tuple[list[LinkItem], LinkEvent]:
        """Decode the bytes held back for look-ahead (the line is quiet)."""
        return self._flush(), LinkEvent(self.device, host_ns, "flush")

    def lost(self, host_ns: int, reason: str) -> tuple[list[LinkItem], LinkEvent]:
        """The link was lost: decode what was held back."""
        return self._flush(), LinkEvent(self.device, host_ns, "lost", reason=reason)

    def discard(self, host_ns: int) -> LinkEvent:
        """Forget undecoded bytes and expected responses (the time base is kept)."""
        self.decoder.reset_buffer()
        return LinkEvent(self.device, host_ns, "discard")

    def reconnected(self, host_ns: int, elapsed_ticks: int | None, reason: str) -> LinkEvent:
        """Streaming resumes on a new link: the next packet starts a new timestamp segment."""
        self.decoder.new_segment(elapsed_ticks=elapsed_ticks)
        return LinkEvent(
            self.device, host_ns, "reconnected", elapsed_ticks=elapsed_ticks, reason=reason
        )

    def resumed(self, host_ns: int, reason: str) -> LinkEvent:
        """Streaming starts again after a pause on the same link: a new timestamp segment."""
        self.decoder.new_segment()
        return LinkEvent(self.device, host_ns, "resumed", reason=reason)

    def _flush(self) -> list[LinkItem]:
        if self.stream is not None:
            return list(self.stream.flush_items())
        return [i for i in self.decoder.flush() if not isinstance(i, DataPackets)]

    # -- replay --

    def apply(self, event: LinkEvent) -> list[LinkItem]:
        """Take a recorded step again; returns what it decoded (flushes)."""
        if event.kind == "configured":
            if event.info is None:
                raise ProtocolError(f"device {self.device!r}: a configuration event without one")
            self.configure(event.info, event.crc_bytes, event.host_time_ns)
            return []
        if event.kind in ("flush", "lost"):
            return self._flush()
        if event.kind == "discard":
            self.discard(event.host_time_ns)
            return []
        if event.kind == "reconnected":
            self.reconnected(event.host_time_ns, event.elapsed_ticks, event.reason)
            return []
        if event.kind == "resumed":
            self.resumed(event.host_time_ns, event.reason)
            return []
        raise ProtocolError(f"device {self.device!r}: unknown link event {event.kind!r}")


def samples_of(items: Sequence[object]) -> list[SampleBlock]:
    """The sample blocks among decoded items."""
    return [i for i in items if isinstance(i, SampleBlock) and len(i)]


class LinkReplay:
    """Decodes a recorded link again: raw chunks (both directions) and link events in their
    recorded order, with the steps of the live session.

    A recording without link events (written before they existed, or simulated) is decoded
    with ``first_info`` from its first byte, as such recordings always were. Consecutive
    received chunks are decoded in batches of about ``batch_bytes`` (decoding each read on its
    own costs a call per packet; the result is the same); each sample gets the receive time of
    the chunk its last byte arrived in, counting packets back from the end of the batch (exact
    when the batch holds only data packets, within a read or two otherwise).
    """

    def __init__(
        self,
        device: str,
        *,
        first_info: DeviceInfo | None = None,
        batch_bytes: int = 2048,
    ) -> None:
        self.link = LinkDecoder(device)
        if first_info is not None:
            self.link.configure(first_info, 0, 0)
        self.batch_bytes = batch_bytes
        self._batch: list[RawChunk] = []
        self._batch_len = 0
        self._last_ns = 0

    def add(self, item: RawChunk | LinkEvent) -> list[SampleBlock]:
        """One recorded chunk or event; the samples it completes."""
        if isinstance(item, RawChunk) and item.direction == "rx":
            self._batch.append(item)
            self._batch_len += len(item.data)
            return self._decode() if self._batch_len >= self.batch_bytes else []
        out = self._decode()
        if isinstance(item, RawChunk):
            self.link.feed_tx(item.data)
        else:
            out += self._with_time(samples_of(self.link.apply(item)), item.host_time_ns)
        return out

    def finish(self) -> list[SampleBlock]:
        """The end of the recording: decode what is left."""
        out = self._decode()
        return out + self._with_time(samples_of(self.link._flush()), self._last_ns)

    def _decode(self) -> list[SampleBlock]:
        batch, self._batch, self._batch_len = self._batch, [], 0
        if not batch:
            return []
        self._last_ns = batch[-1].host_time_ns
        blocks = samples_of(self.link.feed_rx(b"".join(c.data for c in batch)))
        if not blocks:
            return []
        layout = self.link.stream.layout if self.link.stream is not None else None
        size = layout.size if layout is not None else 1
        ends = np.cumsum([len(c.data) for c in batch])
        hosts = np.array([c.host_time_ns for c in batch], dtype=np.int64)
        m = sum(len(b) for b in blocks)
        # the k-th of the m samples (0-based) ends about (m - 1 - k) packets before the end
        pos = ends[-1] - size * (m - 1 - np.arange(m)) - 1
        host_all = hosts[np.clip(np.searchsorted(ends, pos, side="right"), 0, len(batch) - 1)]
        out, k = [], 0
        for b in blocks:
            n = len(b)
            out.append(replace(b, host_time_ns=host_all[k : k + n]))
            k += n
        return out

    @staticmethod
    def _with_time(blocks: list[SampleBlock], host_ns: int) -> list[SampleBlock]:
        return [replace(b, host_time_ns=np.full(len(b), host_ns, dtype=np.int64)) for b in blocks]


__all__ = [
    "LINK_EVENT_KINDS",
    "LinkDecoder",
    "LinkEvent",
    "LinkEventKind",
    "LinkReplay",
    "samples_of",
]
