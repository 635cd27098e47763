"""Reading recordings (``shimmerlive.recording/1`` MCAP files) and replaying them as a Source.

:func:`read_recording` scans the file front to back, so it reads complete files and files cut
short by a crash alike (everything before the cut) and says in ``warnings`` what it could not
read. :class:`RecordingSource` replays a recording through the device decoder, so the samples
are exactly those of the live session.

Files are untrusted: only the MCAP framing and the project's protobuf messages are parsed
(never pickle or eval); anything else is a :class:`~shimmerlive.errors.RecordingError`.
"""

from __future__ import annotations

import array
import contextlib
import functools
import heapq
import io
import itertools
import json
import logging
import os
import struct
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, RecordLengthLimitExceeded
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import get_chunk_data_stream

from shimmerlive import recording_schema as rs
from shimmerlive.device.link import LINK_EVENT_KINDS, LOST_FOR_GOOD, LinkEvent, LinkReplay
from shimmerlive.device.unit import StreamDecoder
from shimmerlive.errors import ProtocolError, RecordingError, UsageError
from shimmerlive.files import being_written
from shimmerlive.records import (
    BRIDGED_GAP_S,
    CHANNEL_UNITS,
    IMU_CHANNELS,
    CalibrationChange,
    DeviceInfo,
    GaitEvent,
    Label,
    LinkGap,
    MetronomeBeat,
    RawChunk,
    SampleBlock,
    Stride,
    WalkSummary,
)
from shimmerlive.sources.base import SourceItem, item_time

logger = logging.getLogger(__name__)

MCAP_MAGIC = b"\x89MCAP0\r\n"

RecordedEvent = GaitEvent | Stride | LinkGap | CalibrationChange | WalkSummary | MetronomeBeat


@dataclass
class Recording:
    """Everything read from a recording.

    ``devices`` holds the latest configuration of each device (in order of first appearance),
    ``configs`` every configuration record in file order. ``raw`` holds each device's raw
    chunks (both directions) in the order they were recorded; ``samples`` its calibrated
    samples as blocks (a new block starts where the set of channels changes). ``labels`` are
    merged (a label written again when it closed appears once, with its end), sorted by start.
    ``events`` are gait events, strides, link gaps and calibration changes in file order.
    ``link_events`` holds each device's link events (reconnections, configurations restored,
    flushes: the steps of the live decoding), each with the number of that device's raw chunks
    recorded before it. ``complete`` is False when the file has no footer (the writer did not
    close it).
    """

    path: str
    schema_version: str
    metadata: dict[str, str] = field(default_factory=dict)
    devices: list[DeviceInfo] = field(default_factory=list)
    configs: list[DeviceInfo] = field(default_factory=list)
    raw: dict[str, list[RawChunk]] = field(default_factory=dict)
    samples: Mapping[str, list[SampleBlock]] = field(default_factory=dict)
    labels: list[Label] = field(default_factory=list)
    events: list[RecordedEvent] = field(default_factory=list)
    link_events: dict[str, list[tuple[int, LinkEvent]]] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    complete: bool = False
    #: why a recording stopped early (its ``shimmerlive.stopped`` record: a full disk); None
    #: for one closed at its run's end
    stopped_reason: str | None = None
    flush_interval_s: float | None = None
    #: devices whose messages were read with the summary's channel records (their channels
    #: were defined in a corrupt record: the raw stream's start, with its first configuration,
    #: is gone)
    head_lost: set[str] = field(default_factory=set)

    def device(self, label: str) -> DeviceInfo:
        """The configuration of the device labelled ``label``."""
        for info in self.devices:
            if info.device == label:
                return info
        raise KeyError(label)


# -- sample assembly ---------------------------------------------------------------------------


def _batch_class() -> Any:
    """A message of the ImuSample messages of a recording laid end to end (``repeated
    ImuSample samples = 1``): joined with their field tags, the messages of a whole chunk or
    recording parse in one call. Reader-side only: no recording holds it."""
    base = descriptor_pb2.FileDescriptorProto()
    rs.ImuSample.DESCRIPTOR.file.CopyToProto(base)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(base)
    batch = descriptor_pb2.FileDescriptorProto(
        name="shimmerlive/recording/v1/reader_batch.proto",
        package=rs.PROTO_PACKAGE,
        syntax="proto3",
        dependency=[base.name],
    )
    batch.message_type.add(name="ImuSampleBatch").field.add(
        name="samples",
        number=1,
        type=descriptor_pb2.FieldDescriptorProto.TYPE_MESSAGE,
        label=descriptor_pb2.FieldDescriptorProto.LABEL_REPEATED,
        type_name=f".{rs.full_name('ImuSample')}",
    )
    pool.Add(batch)
    return message_factory.GetMessageClass(
        pool.FindMessageTypeByName(rs.full_name("ImuSampleBatch"))
    )


_ImuBatch = _batch_class()
_VARINT_BYTES = 10
#: the tags of ImuSample's fields after t_s, seq and host_time_ns (4–8, length-delimited)
_LATER_TAGS = np.array([0x22, 0x2A, 0x32, 0x3A, 0x42], dtype=np.uint8)


@functools.lru_cache(maxsize=4096)
def _tag_prefix(n: int) -> bytes:
    """Field 1 (length-delimited) tag and length of an ``n``-byte message in a batch."""
    out = bytearray(b"\x0a")
    while n >= 0x80:
        out.append((n & 0x7F) | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


def _joined_if_parses(parts: list[bytes]) -> bytes | None:
    """The ImuSample messages in ``parts`` (``[prefix, message, …]``, see
    :class:`_SampleCollector`) joined, if they all decode."""
    joined = b"".join(parts)
    try:
        _ImuBatch.FromString(joined)
    except Exception:  # untrusted bytes: protobuf DecodeError and others
        return None
    return joined


def _read_record(opcode: int, body: bytes) -> Channel | Schema:
    """A channel or schema record inside a chunk, read by mcap."""
    stream = ReadDataStream(io.BytesIO(body))
    return Channel.read(stream) if opcode == Opcode.CHANNEL else Schema.read(stream)


class _SampleCollector:
    """The ImuSample messages of one device, in file order, kept as bytes (each after its
    batch tag, see :func:`_batch_class`) until they are asked for: replaying the raw channel
    needs only each sample's index and host time (:meth:`index`), the calibrated samples
    (:meth:`blocks`) are decoded only when used."""

    def __init__(self, device: str, units: Mapping[str, str]) -> None:
        self.device = device
        self.units = dict(units)
        self.pieces: list[bytes] = []  # the messages of a chunk, each after its prefix, joined
        self.lengths = array.array("q")  # each message's length
        self.n = 0
        self._blocks: list[SampleBlock] | None = None
        self._index: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def extend(self, parts: list[bytes], joined: bytes | None = None) -> None:
        """Messages already known to parse, as ``[prefix, message, …]`` (and ``joined``, the
        same bytes joined, when at hand)."""
        self.pieces.append(b"".join(parts) if joined is None else joined)
        self.lengths.extend(len(m) for m in parts[1::2])
        self.n += len(parts) // 2
        self._blocks = self._index = None

    def _messages(self) -> Any:
        return _ImuBatch.FromString(b"".join(self.pieces)).samples

    def blocks(self) -> list[SampleBlock]:
        """The calibrated samples as blocks (a new block where the set of channels changes)."""
        if self._blocks is None:
            self._blocks = _assemble(self.device, self.units, self._messages())
        return self._blocks

    def index(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(seq, host_time_ns, t_s)`` of every sample, read straight from the message bytes
        (the fields a protobuf writer puts first: t_s, seq, host_time_ns, each left out when
        zero); a message laid out otherwise is decoded by protobuf."""
        if self._index is None:
            self._index = self._read_index()
        return self._index

    def _read_index(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = self.n
        buf = b"".join(self.pieces)
        lens = np.frombuffer(self.lengths, dtype=np.int64)
        prefix = 2 + sum((lens >= 1 << (7 * k)).astype(np.int64) for k in range(1, 6))
        ends = np.cumsum(prefix + lens)
        pos = ends - lens  # each message's first byte
        u8 = np.frombuffer(buf + bytes(16 + _VARINT_BYTES), dtype=np.uint8)
        t_s = np.zeros(n)
        ok = np.ones(n, dtype=bool)
        has = (u8[pos] == 0x09) & (pos + 9 <= ends)
        at = pos[has]
        t_s[has] = u8[at[:, None] + np.arange(1, 9)].copy().view("<f8").ravel()
        pos[has] += 9
        fields = []
        for tag in (0x10, 0x18):  # seq, host_time_ns: varints
            has = (u8[pos] == tag) & (pos < ends)
            at = pos[has] + 1
            raw = u8[at[:, None] + np.arange(_VARINT_BYTES)]
            more = raw >= 0x80
            length = np.argmin(more, axis=1) + 1  # the first byte without the continuation bit
            ended = ~more.all(axis=1)
            keep = np.arange(_VARINT_BYTES) < length[:, None]
            shifts = (7 * np.arange(_VARINT_BYTES)).astype(np.uint64)
            values = np.where(keep, (raw & 0x7F).astype(np.uint64) << shifts, 0).sum(
                axis=1, dtype=np.uint64
            )
            value = np.zeros(n, dtype=np.int64)
            value[has] = values.view(np.int64)
            ok[has] &= ended
            pos[has] = at + length
            fields.append(value)
        seq, host = fields
        later = np.isin(u8[np.minimum(pos, len(buf))], _LATER_TAGS)
        ok &= (pos == ends) | ((pos < ends) & later)
        odd = (~ok).nonzero()[0]
        if len(odd):
            messages = self._messages()
            for i in odd.tolist():
                m = messages[i]
                t_s[i], seq[i], host[i] = m.t_s, m.seq, m.host_time_ns
        return seq, host, t_s


def _assemble(device: str, units: Mapping[str, str], messages: Iterable[Any]) -> list[SampleBlock]:
    """ImuSample messages as SampleBlocks, a new block where the set of channels changes."""
    blocks: list[SampleBlock] = []
    key: tuple[str, ...] | None = None
    rows: list[Any] = []
    for msg in messages:
        names = tuple(n for n in IMU_CHANNELS if msg.HasField(n)) + tuple(sorted(msg.signals))
        if names != key:
            _close(device, units, rows, key, blocks)
            rows = []
            key = names
        rows.append(msg)
    _close(device, units, rows, key, blocks)
    return blocks


def _close(
    device: str,
    units: Mapping[str, str],
    rows: list[Any],
    names: tuple[str, ...] | None,
    blocks: list[SampleBlock],
) -> None:
    if not rows or names is None:
        return
    t_s = np.array([m.t_s for m in rows], dtype=np.float64)
    seq = np.array([m.seq for m in rows], dtype=np.int64)
    host = np.array([m.host_time_ns for m in rows], dtype=np.int64)
    channels: dict[str, np.ndarray] = {}
    for name in names:
        if name in IMU_CHANNELS:
            channels[name] = np.array(
                [(v.x, v.y, v.z) for v in (getattr(m, name) for m in rows)], dtype=np.float64
            ).reshape(len(rows), 3)
        else:
            channels[name] = np.array([m.signals[name] for m in rows], dtype=np.float64)
    blocks.append(
        SampleBlock(
            device=device,
            t_s=t_s,
            seq=seq,
            channels=channels,
            units={n: units.get(n, CHANNEL_UNITS.get(n, "")) for n in names},
            host_time_ns=host if bool(np.any(host != 0)) else None,
        )
    )


class _Samples(Mapping[str, list[SampleBlock]]):
    """``Recording.samples``: each device's calibrated samples, decoded when first asked for."""

    def __init__(self, collectors: Mapping[str, _SampleCollector]) -> None:
        self._collectors = dict(collectors)

    def __getitem__(self, device: str) -> list[SampleBlock]:
        return self._collectors[device].blocks()

    def __iter__(self) -> Iterator[str]:
        return iter(self._collectors)

    def __len__(self) -> int:
        return len(self._collectors)

    def count(self, device: str) -> int:
        """Samples of ``device`` (without decoding them)."""
        collector = self._collectors.get(device)
        return collector.n if collector is not None else 0

    def index(self, device: str) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``(seq, host_time_ns, t_s)`` of ``device``'s samples (see
        :meth:`_SampleCollector.index`)."""
        collector = self._collectors.get(device)
        return collector.index() if collector is not None else None


def _sample_count(rec: Recording, device: str) -> int:
    samples = rec.samples
    if isinstance(samples, _Samples):
        return samples.count(device)
    return sum(len(b) for b in samples.get(device, ()))


# -- message decoding --------------------------------------------------------------------------


def _config_to_info(msg: Any) -> DeviceInfo:
    return DeviceInfo(
        device=msg.device,
        name=msg.name,
        placement=msg.placement,
        side=msg.side,
        sample_rate_hz=msg.sample_rate_hz,
        firmware=msg.firmware,
        hardware=msg.hardware,
        timestamp_bytes=int(msg.timestamp_bytes),
        channels=tuple(msg.channels),
        inquiry=bytes(msg.inquiry),
        calibration=bytes(msg.calibration),
        ranges={k: int(msg.ranges[k]) for k in sorted(msg.ranges)},
        extra={k: str(msg.extra[k]) for k in sorted(msg.extra)},
    )


#: channel kind → the record type its messages hold
_EVENT_RECORDS: dict[str, type] = {
    "label": Label,
    "gait_event": GaitEvent,
    "stride": Stride,
    "link_gap": LinkGap,
    "calibration": CalibrationChange,
    "walk_summary": WalkSummary,
    "metronome_beat": MetronomeBeat,
}


def _decode_event(kind: str, data: bytes) -> RecordedEvent | Label:
    cls = _EVENT_RECORDS.get(kind)
    if cls is None:
        raise ValueError(f"unknown channel kind {kind!r}")
    record = rs.from_message(cls, rs.message_class(cls.__name__).FromString(data))
    if isinstance(record, GaitEvent) and record.kind not in (
        "stance_start",
        "stance_end",
        "mid_stance",
    ):
        raise ValueError(f"unknown gait event kind {record.kind!r}")
    return record


def _decode_link_event(data: bytes) -> LinkEvent:
    m = rs.LinkEventMsg.FromString(data)
    if m.kind not in LINK_EVENT_KINDS:
        raise ValueError(f"unknown link event kind {m.kind!r}")
    return LinkEvent(
        device=m.device,
        host_time_ns=int(m.host_time_ns),
        kind=m.kind,
        info=_config_to_info(m.config) if m.HasField("config") else None,
        crc_bytes=int(m.crc_bytes),
        elapsed_ticks=None if m.elapsed_ticks < 0 else int(m.elapsed_ticks),
        reason=m.reason,
    )


_EXPECTED_SCHEMA = {
    "link_event": "LinkEvent",
    "config": "DeviceConfig",
    "imu": "ImuSample",
    "label": "Label",
    "gait_event": "GaitEvent",
    "stride": "Stride",
    "link_gap": "LinkGap",
    "calibration": "CalibrationChange",
    "walk_summary": "WalkSummary",
    "metronome_beat": "MetronomeBeat",
}


# -- the reader --------------------------------------------------------------------------------


class _Reader:
    def __init__(self, path: str) -> None:
        self.path = path
        self.rec = Recording(path=path, schema_version="")
        self.channels: dict[int, Channel] = {}
        self.schemas: dict[int, Schema] = {}
        self.collectors: dict[str, _SampleCollector] = {}
        self.label_index: dict[tuple[str, float], int] = {}
        self.labels: list[Label] = []
        self.undecodable: dict[str, int] = {}
        # messages of channels not (yet) defined, in file order: (channel id, log time, data)
        self._orphans: list[tuple[int, int, bytes]] = []
        self._orphan_bytes = 0
        self._orphans_dropped: dict[int, int] = {}  # beyond ORPHAN_BYTES: counted only
        self.ignored_topics: set[str] = set()
        self.header_seen = False
        self.first_log_ns: int | None = None
        self.last_log_ns: int | None = None
        self.data_end = False
        self._routes: dict[int, tuple[Any, ...]] = {}

    # records -----------------------------------------------------------------------------

    def header(self, rec: Header) -> None:
        profile = rec.profile
        if not profile.startswith(rs.PROFILE_PREFIX):
            shown = profile or "none"
            raise RecordingError(
                f"{self.path} is an MCAP file but not a shimmerlive recording (profile {shown!r}, "
                f"expected {rs.SCHEMA_VERSION!r})"
            )
        version = profile[len(rs.PROFILE_PREFIX) :]
        if version != rs.SCHEMA_VERSION[len(rs.PROFILE_PREFIX) :]:
            raise RecordingError(
                f"{self.path} is a recording of format {profile!r}, which this version of "
                f"shimmerlive cannot read (it reads {rs.SCHEMA_VERSION!r}); update shimmerlive"
            )
        self.rec.schema_version = profile
        self.header_seen = True

    def metadata(self, rec: Metadata) -> None:
        if rec.name == "shimmerlive.recording":
            with contextlib.suppress(KeyError, ValueError):
                self.rec.flush_interval_s = float(rec.metadata["flush_interval_s"])
        elif rec.name == "session":
            self.rec.metadata.update(rec.metadata)
        elif rec.name == rs.STOPPED_METADATA:
            self.rec.stopped_reason = rec.metadata.get("reason", "") or "a write error"

    def message(self, channel_id: int, log_time: int, data: bytes) -> None:
        """One message (outside a chunk, or inside one whose samples did not all decode)."""
        route = self._routes.get(channel_id) or self._route(channel_id)
        what = route[0]
        if what != "unknown":
            self._log_time(log_time)
        if what == "raw":
            self._raw(route, log_time, data)
        elif what == "imu":
            collector = route[1]
            try:
                rs.ImuSample.FromString(data)
            except Exception:  # untrusted bytes: protobuf DecodeError and others
                self.undecodable[route[2]] = self.undecodable.get(route[2], 0) + 1
                return
            collector.extend([_tag_prefix(len(data)), data])
        elif what == "other":
            self._other(route, data)
        elif what == "unknown":
            self._hold(channel_id, log_time, data)

    def _hold(self, channel_id: int, log_time: int, data: bytes) -> None:
        """A message of a channel not (yet) defined: kept for the channel's record in the
        summary at the end of the file (the first chunk, which defines the channels, may be
        the corrupt one: one flipped bit in it lost the whole recording). Held in file order
        (a device's raw chunks and link events replay as recorded), up to
        :data:`ORPHAN_BYTES`; beyond that they are counted."""
        cost = len(data) + 100  # with the tuple's and the bytes object's own
        if self._orphan_bytes + cost > ORPHAN_BYTES:
            self._orphans_dropped[channel_id] = self._orphans_dropped.get(channel_id, 0) + 1
            return
        self._orphan_bytes += cost
        self._orphans.append((channel_id, log_time, data))

    def chunk(self, chunk: Chunk) -> None:
        """The records of a chunk: decompressed and CRC-checked by mcap, split here (all or
        nothing: a chunk that does not split is corrupt as a whole, as with mcap's reader).
        Samples and raw bytes, nearly every message, take a short path: the samples of the
        chunk are checked in one protobuf parse and kept as bytes (:class:`_SampleCollector`)."""
        stream, size = get_chunk_data_stream(chunk, validate_crc=True)
        data = stream.read(size)
        # (channel id, log time, start, end) of each message; a channel or schema record as
        # (-1, 0, 0, its index in ``records``)
        items: list[tuple[int, int, int, int]] = []
        records: list[Channel | Schema] = []
        unpack = struct.unpack_from
        pos = 0
        while pos < size:
            if pos + 9 > size:
                raise EndOfFile()
            opcode, length = unpack("<BQ", data, pos)
            start, pos = pos + 9, pos + 9 + length
            if pos > size:
                raise EndOfFile()
            if opcode == Opcode.MESSAGE:
                if length < 22:
                    raise ValueError(f"message record of {length} bytes in a chunk")
                channel_id, _, log_time = unpack("<HIQ", data, start)
                items.append((channel_id, log_time, start + 22, pos))
            elif opcode in (Opcode.CHANNEL, Opcode.SCHEMA):
                items.append((-1, 0, 0, len(records)))
                records.append(_read_record(opcode, data[start:pos]))
        self._dispatch(data, items, records)

    def _dispatch(
        self, data: bytes, items: list[tuple[int, int, int, int]], records: list[Channel | Schema]
    ) -> None:
        routes = self._routes
        samples: dict[int, list[bytes]] = {}  # id(collector) → its parts from this chunk
        collectors: dict[int, _SampleCollector] = {}
        rest: list[tuple[int, int, int, int]] = []
        rerouted = False  # after a channel or schema record, in order through message()
        lo, hi = self.first_log_ns, self.last_log_ns
        for item in items:
            channel_id, log_time, a, b = item
            if channel_id < 0:
                rerouted = True
                rest.append(item)
                continue
            if rerouted:
                rest.append(item)
                continue
            route = routes.get(channel_id) or self._route(channel_id)
            if log_time > 0 and route[0] != "unknown":
                lo = log_time if lo is None or log_time < lo else lo
                hi = log_time if hi is None or log_time > hi else hi
            if route[0] == "imu":
                collector = route[1]
                parts = samples.get(id(collector))
                if parts is None:
                    parts = samples[id(collector)] = []
                    collectors[id(collector)] = collector
                payload = data[a:b]
                parts.append(_tag_prefix(len(payload)))
                parts.append(payload)
            else:
                rest.append(item)
        joined = {key: _joined_if_parses(parts) for key, parts in samples.items()}
        if any(j is None for j in joined.values()):
            # a sample that does not decode: message by message, each counted where it fails
            self._in_order(data, items, records)
            return
        self.first_log_ns, self.last_log_ns = lo, hi
        for key, parts in samples.items():
            collectors[key].extend(parts, joined[key])
        first_record = next((k for k, item in enumerate(rest) if item[0] < 0), len(rest))
        for channel_id, log_time, a, b in rest[:first_record]:
            route = routes.get(channel_id) or self._route(channel_id)
            if route[0] == "raw":
                self._raw(route, log_time, data[a:b])
            elif route[0] == "other":
                self._other(route, data[a:b])
            elif route[0] == "unknown":
                self._hold(channel_id, log_time, data[a:b])
        self._in_order(data, rest[first_record:], records)

    def _in_order(
        self, data: bytes, items: list[tuple[int, int, int, int]], records: list[Channel | Schema]
    ) -> None:
        """``items`` of a chunk one by one through :meth:`message` and the channel and schema
        records, in file order."""
        for channel_id, log_time, a, b in items:
            if channel_id >= 0:
                self.message(channel_id, log_time, data[a:b])
                continue
            record = records[b]
            if isinstance(record, Channel):
                self.add_channel(record)
            else:
                self.add_schema(record)

    def add_channel(self, channel: Channel) -> None:
        self.channels[channel.id] = channel
        self._routes.clear()

    def add_schema(self, schema: Schema) -> None:
        self.schemas[schema.id] = schema
        self._routes.clear()

    def _log_time(self, log_time: int) -> None:
        if log_time > 0:  # 0: a configuration written before any timed message
            if self.first_log_ns is None or log_time < self.first_log_ns:
                self.first_log_ns = log_time
            if self.last_log_ns is None or log_time > self.last_log_ns:
                self.last_log_ns = log_time

    def _route(self, channel_id: int) -> tuple[Any, ...]:
        """What the messages of a channel are and where they go (kept until the next channel
        or schema record)."""
        route = self._routes[channel_id] = self._new_route(channel_id)
        return route

    def _new_route(self, channel_id: int) -> tuple[Any, ...]:
        channel = self.channels.get(channel_id)
        if channel is None:
            return ("unknown",)
        kind = channel.metadata.get("kind", "")
        device = channel.metadata.get("device", "")
        if kind == "raw":
            direction = channel.metadata.get("direction", "rx")
            if direction not in ("rx", "tx") or channel.message_encoding != "shimmer3":
                self._ignore(channel)
                return ("ignore",)
            return ("raw", device, "rx" if direction == "rx" else "tx")
        expected = _EXPECTED_SCHEMA.get(kind)
        schema = self.schemas.get(channel.schema_id)
        if (
            expected is None
            or channel.message_encoding != "protobuf"
            or schema is None
            or schema.name != rs.full_name(expected)
        ):
            self._ignore(channel)
            return ("ignore",)
        if kind == "imu":
            return ("imu", self._collector(device, channel), channel.topic)
        return ("other", kind, channel.topic)

    def _raw(self, route: tuple[Any, ...], log_time: int, data: bytes) -> None:
        _, device, direction = route
        chunks = self.rec.raw.get(device)
        if chunks is None:
            chunks = self.rec.raw[device] = []
        chunks.append(RawChunk(device, log_time, data, direction))

    def _other(self, route: tuple[Any, ...], data: bytes) -> None:
        _, kind, topic = route
        try:
            if kind == "link_event":
                event = _decode_link_event(data)
                position = len(self.rec.raw.get(event.device, ()))
                self.rec.link_events.setdefault(event.device, []).append((position, event))
            elif kind == "config":
                info = _config_to_info(rs.DeviceConfig.FromString(data))
                self._add_config(info)
            else:
                item = _decode_event(kind, data)
                if isinstance(item, Label):
                    self._add_label(item)
                else:
                    self.rec.events.append(item)
        except Exception:  # untrusted bytes: protobuf DecodeError and others
            self.undecodable[topic] = self.undecodable.get(topic, 0) + 1

    # helpers -----------------------------------------------------------------------------

    def _ignore(self, channel: Channel) -> None:
        if channel.topic not in self.ignored_topics:
            self.ignored_topics.add(channel.topic)
            logger.debug(
                "%s: ignoring channel %s (not part of the format)", self.path, channel.topic
            )

    def _collector(self, device: str, channel: Channel) -> _SampleCollector:
        collector = self.collectors.get(device)
        if collector is None:
            units: dict[str, str] = {}
            with contextlib.suppress(ValueError, TypeError):
                parsed = json.loads(channel.metadata.get("units", "{}"))
                if isinstance(parsed, dict):
                    units = {str(k): str(v) for k, v in parsed.items()}
            collector = self.collectors[device] = _SampleCollector(device, units)
        return collector

    def _add_config(self, info: DeviceInfo) -> None:
        self.rec.configs.append(info)
        for i, known in enumerate(self.rec.devices):
            if known.device == info.device:
                self.rec.devices[i] = info
                return
        self.rec.devices.append(info)

    def _add_label(self, label: Label) -> None:
        key = (label.text, label.start_s)
        index = self.label_index.get(key)
        if index is None:
            self.label_index[key] = len(self.labels)
            self.labels.append(label)
        else:
            self.labels[index] = label

    def finish(self) -> Recording:
        rec = self.rec
        orphans, self._orphans = self._orphans, []
        recovered = 0
        unknown = sum(n for c, n in self._orphans_dropped.items() if c not in self.channels)
        for channel_id, log_time, data in orphans:
            if channel_id in self.channels:
                self.message(channel_id, log_time, data)
                recovered += 1
                rec.head_lost.add(self.channels[channel_id].metadata.get("device", ""))
            else:
                unknown += 1
        if unknown:
            self.undecodable["<unknown channel>"] = unknown
        lost = sum(n for c, n in self._orphans_dropped.items() if c in self.channels)
        if lost:
            rec.warnings.append(
                f"{self.path}: {lost} message(s) of channels defined in a corrupt record were "
                f"beyond the {ORPHAN_BYTES >> 20} MB kept for the summary's channel records "
                "and were skipped"
            )
        if recovered:
            rec.warnings.append(
                f"{self.path}: {recovered} message(s) whose channels were defined in a corrupt "
                "record were read with the channels of the file's summary"
            )
        rec.samples = _Samples(self.collectors)
        rec.labels = sorted(self.labels, key=lambda lab: lab.start_s)
        if rec.stopped_reason is not None:
            # a salvaged file reads as whole: only this record says the session went on
            rec.warnings.append(
                f"{self.path}: the recording stopped early ({rec.stopped_reason}) and holds "
                f"the session up to {self.readable_until()} only"
            )
        known = {info.device for info in rec.devices}
        for device in [*rec.raw, *rec.samples]:
            if device not in known:
                known.add(device)
                rec.devices.append(DeviceInfo(device=device))
                rec.warnings.append(
                    f"{self.path}: device {device!r} has data but no configuration record; "
                    "its configuration is unknown"
                )
        for topic, count in self.undecodable.items():
            rec.warnings.append(
                f"{self.path}: {count} message(s) on {topic} could not be decoded and were skipped"
            )
        return rec

    def readable_until(self) -> str:
        """Where the readable data ends, in words (for warnings)."""
        ends = [float(c.index()[2].max()) for c in self.collectors.values() if c.n]
        if ends:
            return f"sensor time {max(ends):.2f} s"
        if self.first_log_ns is not None and self.last_log_ns is not None:
            return f"{(self.last_log_ns - self.first_log_ns) / 1e9:.2f} s after its first message"
        return "its start (no messages could be read)"

    def lost_estimate(self, good_end: int, size: int) -> str:
        """About how much was lost: the seconds the bytes after ``good_end`` held (from the
        readable part's data rate) plus what was still in memory (at most one flush interval)."""
        parts = []
        span_s = (
            (self.last_log_ns - self.first_log_ns) / 1e9
            if self.first_log_ns is not None and self.last_log_ns is not None
            else 0.0
        )
        if size > good_end and span_s > 0 and good_end > 0:
            cut_s = (size - good_end) / (good_end / span_s)
            if cut_s >= 0.05:
                parts.append(f"the last ~{cut_s:.1f} s (in the cut-off part)")
        # a killed writer loses what it had not flushed; a file cut or copied short afterwards
        # loses everything after the cut, and the bytes cannot tell the two apart
        within = f"at most {self.rec.flush_interval_s:g} s, " if self.rec.flush_interval_s else ""
        parts.append(
            f"what was not yet flushed ({within}if the writer was killed; if the file itself was "
            "cut or copied short, everything after that)"
        )
        return " plus ".join(parts)


def read_recording(path: str | os.PathLike[str]) -> Recording:
    """Read a recording made by :class:`~shimmerlive.sinks.mcap_recorder.McapRecorder`.

    A file cut short (killed writer, full disk) yields everything before the cut, with a
    warning in ``Recording.warnings`` saying where the file ends and what is lost.

    Raises
    ------
    RecordingError
        The file cannot be opened, is empty, is not an MCAP file, or is an MCAP file of
        another profile or format version.
    """
    name = str(path)
    try:
        f = open(path, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise RecordingError(f"cannot read recording {name}: {exc.strerror or exc}") from exc
    with f:
        size = os.fstat(f.fileno()).st_size
        magic = f.read(len(MCAP_MAGIC))
        if not magic:
            raise RecordingError(
                f"{name} is empty (the recording was stopped before anything was written)"
            )
        if magic != MCAP_MAGIC[: len(magic)] or (len(magic) < len(MCAP_MAGIC) and size > 8):
            raise RecordingError(f"{name} is not an MCAP recording (it lacks the MCAP magic bytes)")
        if len(magic) < len(MCAP_MAGIC):
            raise RecordingError(f"{name} is cut short inside its MCAP header; nothing to read")
        reader = _Reader(name)
        _scan(f, reader, size)
        return reader.finish()


_IMPORTED_FORMATS = ("consensys", "shimmer-sd", "csv", "bids-motion")
"""``DeviceInfo.extra["source_format"]`` of samples ``export`` brought from another format."""

#: ``DeviceInfo.extra`` key of a device ``export`` wrote from a recording (its calibrated
#: samples only; the export said so)
EXPORTED_KEY = "exported_from"

MAX_CORRUPT_RECORDS = 20

ORPHAN_BYTES = 256 << 20
"""Bytes of messages on not (yet) defined channels kept for the summary's channel records
(beyond them such messages are counted, not kept: a file of 2 million messages on a channel
never defined took 693 MB)."""
"""Corrupt records skipped before the reader gives up on the rest of a file."""


def _scan(f: Any, reader: _Reader, size: int) -> None:
    """Read every record of ``f`` (positioned after the magic) into ``reader``.

    A complete record that cannot be decoded (bad CRC, bad compression) is skipped with a
    warning and reading resumes after it; a record cut by the end of the file ends the scan.
    """
    rec = reader.rec
    skipped = 0
    while True:
        good_end = f.tell()
        try:
            for record in _records(f, size):
                if isinstance(record, Chunk):
                    if not reader.header_seen:
                        raise RecordingError(
                            f"{reader.path} is not a valid MCAP file (no header record)"
                        )
                    reader.chunk(record)  # if it fails, the chunk is the record skipped
                    good_end = f.tell()
                    continue
                good_end = f.tell()
                if record is None:
                    continue
                if isinstance(record, Message):
                    if reader.header_seen:
                        reader.message(record.channel_id, record.log_time, record.data)
                elif isinstance(record, Header):
                    reader.header(record)
                elif not reader.header_seen:
                    raise RecordingError(
                        f"{reader.path} is not a valid MCAP file (no header record)"
                    )
                elif isinstance(record, Channel):
                    reader.add_channel(record)
                elif isinstance(record, Schema):
                    reader.add_schema(record)
                elif isinstance(record, Metadata):
                    reader.metadata(record)
                elif isinstance(record, DataEnd):
                    reader.data_end = True
                elif isinstance(record, Footer):
                    rec.complete = True
                    return
            return  # pragma: no cover - _records stops at the footer or raises
        except RecordingError:
            raise
        except Exception as exc:  # untrusted input: mcap, struct, zstd, lz4 errors
            next_record, cut_short = _record_end(f, good_end, size)
            at_end = isinstance(exc, EndOfFile) or cut_short
            if reader.header_seen and next_record is not None and skipped < MAX_CORRUPT_RECORDS:
                skipped += 1
                rec.warnings.append(
                    f"{reader.path}: the record at bytes {good_end}–{next_record} is corrupt "
                    f"({exc or type(exc).__name__}); its messages were skipped"
                )
                f.seek(next_record)
                continue
            f.seek(good_end)
            cut = _record_name(f.read(1))
            _stop_warning(reader, size, good_end, exc, at_end=at_end, cut=cut)
            return


_RECORD_TYPES: dict[int, Any] = {
    Opcode.HEADER: Header,
    Opcode.FOOTER: Footer,
    Opcode.SCHEMA: Schema,
    Opcode.CHANNEL: Channel,
    Opcode.CHUNK: Chunk,
    Opcode.METADATA: Metadata,
    Opcode.DATA_END: DataEnd,
}
"""The top-level records the reader uses, read by mcap's record classes; the others
(message indexes, the summary's indexes and statistics: what a seeking reader needs) are
skipped by their length, as mcap's stream reader skips unknown ones."""


def _records(f: Any, size: int) -> Iterator[Any]:
    """The records of ``f`` from its position (after the magic) to the footer, ``None`` for one
    skipped. A record cut by the end of the file raises :class:`EndOfFile`; one longer than the
    file :class:`RecordLengthLimitExceeded` (both as mcap's stream reader does)."""
    read = f.read
    while True:
        head = read(9)
        if len(head) < 9:
            raise EndOfFile()
        opcode, length = struct.unpack("<BQ", head)
        if length > size:
            raise RecordLengthLimitExceeded(opcode, length, size)
        body = read(length)
        if len(body) < length:
            raise EndOfFile()
        if opcode == Opcode.MESSAGE:
            yield Message.read(ReadDataStream(io.BytesIO(body)), length)
            continue
        cls = _RECORD_TYPES.get(opcode)
        if cls is None:
            yield None  # skipped, but the scan knows it is read
            continue
        record = cls.read(ReadDataStream(io.BytesIO(body)))
        yield record
        if cls is Footer:
            return


def _record_name(opcode: bytes) -> str:
    """``chunk``, ``message-index record`` … for a record's opcode byte."""
    try:
        name = Opcode(opcode[0]).name.lower().replace("_", "-") if opcode else "record"
    except ValueError:
        return "record"
    return name if name == "chunk" else f"{name} record"


def _record_end(f: Any, start: int, size: int) -> tuple[int | None, bool]:
    """The end offset of the record at ``start`` if its framing fits in the file, and whether
    it is cut by the end of the file (a known record type longer than what is left)."""
    f.seek(start)
    head = f.read(9)
    if len(head) < 9:
        return None, True
    opcode, length = struct.unpack("<BQ", head)
    end = start + 9 + length
    if start < end <= size:
        return end, False
    try:
        Opcode(opcode)
    except ValueError:
        return None, False  # not a record: garbage
    return None, True


def _stop_warning(
    reader: _Reader, size: int, good_end: int, exc: Exception, *, at_end: bool, cut: str
) -> None:
    rec = reader.rec
    if not reader.header_seen:
        if at_end:
            raise RecordingError(
                f"{reader.path} is cut short inside its MCAP header; nothing to read"
            )
        raise RecordingError(
            f"{reader.path} is not a readable MCAP recording ({exc or type(exc).__name__})"
        )
    if reader.data_end:
        # All data was read; only the summary at the end is missing or damaged.
        rec.warnings.append(
            f"{reader.path}: the summary at the end of the file is incomplete or damaged; "
            "all data was read"
        )
        return
    if at_end and good_end >= size and being_written(reader.path):
        rec.warnings.append(
            f"{reader.path}: a shimmerlive run is still writing this recording: read what it "
            f"holds so far, up to {reader.readable_until()}"
        )
    elif at_end and good_end >= size:
        rec.warnings.append(
            f"{reader.path}: recording was not closed (the writer was killed or ran out of disk): "
            f"read up to {reader.readable_until()}; lost: {reader.lost_estimate(good_end, size)}"
        )
    elif at_end:
        rec.warnings.append(
            f"{reader.path}: recording ends mid-{cut} at byte {size} (last complete record ends "
            f"at byte {good_end}): read up to {reader.readable_until()}; lost: "
            f"{reader.lost_estimate(good_end, size)}"
        )
    else:
        rec.warnings.append(
            f"{reader.path}: data after byte {good_end} is corrupt ({exc or type(exc).__name__}); "
            f"read up to {reader.readable_until()}, {size - good_end} bytes skipped"
        )


# -- replay as a Source --------------------------------------------------------------------------


def _split(blocks: Iterable[SampleBlock], max_samples: int) -> Iterator[SampleBlock]:
    for block in blocks:
        for start in range(0, len(block), max_samples):
            yield block.slice(start, start + max_samples)


_item_time = item_time


def _with_holes(
    device: str, blocks: Iterable[SampleBlock], recorded: list[tuple[float, float]]
) -> Iterator[SampleBlock | LinkGap]:
    """``blocks``, with a link gap where samples are missing over more than
    :data:`~shimmerlive.records.BRIDGED_GAP_S` and no recorded link gap covers the hole (a
    damaged record's samples skipped; a block that spans it is cut there): a CSV of the same
    samples counted it as a link gap, the recording as lost samples only."""
    last: tuple[int, float] | None = None
    for block in blocks:
        n = len(block)
        if not n:
            yield block
            continue
        seq = np.asarray(block.seq, dtype=np.int64)
        t = np.asarray(block.t_s, dtype=np.float64)
        if last is not None:
            seq = np.concatenate([[last[0]], seq])
            t = np.concatenate([[last[1]], t])
        holes = [
            int(k)
            for k in np.flatnonzero((np.diff(seq) > 1) & (np.diff(t) > BRIDGED_GAP_S))
            # a recorded gap that touches the hole covers it (one stamped at the first sample
            # after it, start = end, made it two)
            if not any(a <= t[k + 1] and t[k] <= b for a, b in recorded)
        ]
        shift = 0 if last is None else 1  # index k + 1 in (seq, t) is block sample k + 1 - shift
        start = 0
        for k in holes:
            cut = k + 1 - shift
            if cut > start:
                yield block.slice(start, cut)
            yield LinkGap(
                device, float(t[k]), float(t[k + 1]), int(seq[k + 1] - seq[k] - 1),
                f"no samples in the recording for {t[k + 1] - t[k]:.3g} s (a damaged "
                "record's skipped)",
            )  # fmt: skip
            start = cut
        yield block if start == 0 else block.slice(start, n)
        last = (int(block.seq[-1]), float(block.t_s[-1]))


class RecordingSource:
    """A :class:`~shimmerlive.sources.base.Source` over a recording (format ``"mcap"``).

    By default each device's raw channel is decoded again by the device decoder, so the samples
    are exactly those the live session computed; a device without a raw channel (or
    ``use_raw=False``) is replayed from its calibrated channel instead, with a warning.
    Labels (merged, at their start) and link gaps are interleaved in time order.

    Parameters
    ----------
    path
        The recording.
    use_raw
        Decode the raw channel (default); ``False`` replays the calibrated channel.
    max_block_samples
        Longest sample block yielded (decoded from the raw channel or replayed from the
        calibrated one).
    """

    format = "mcap"

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        use_raw: bool = True,
        max_block_samples: int = 256,
    ) -> None:
        self.path = str(path)
        self.recording = read_recording(path)
        self.devices: list[DeviceInfo] = list(self.recording.devices)
        self.warnings: list[str] = list(self.recording.warnings)
        #: the units the session lost for good (device → why), as its recording says
        self.units_lost: dict[str, str] = {
            dev: event.reason.removeprefix(LOST_FOR_GOOD)
            for dev, events in self.recording.link_events.items()
            for _, event in events
            if event.kind == "lost" and event.reason.startswith(LOST_FOR_GOOD)
        }
        self.max_block_samples = int(max_block_samples)
        self._plan: dict[str, str] = {}
        self._decode_info: dict[str, DeviceInfo] = {}
        for info in self.devices:
            dev = info.device
            has_raw = any(c.direction == "rx" for c in self.recording.raw.get(dev, ()))
            has_samples = _sample_count(self.recording, dev) > 0
            problem = ""
            if use_raw and has_raw and dev in self.recording.head_lost and has_samples:
                # the raw stream's start (its first configuration) was in a corrupt record:
                # it decodes only from the next configuration on; the calibrated samples are all
                problem = "its raw channel lost its start in a corrupt record"
            elif use_raw and has_raw:
                # With link events, the raw stream decodes with the configurations the session
                # learnt, where it learnt them; without (older and simulated recordings), with
                # the configuration recorded first, from its start.
                events = self.recording.link_events.get(dev, [])
                configured = [e.info for _, e in events if e.kind == "configured" and e.info]
                first = next(
                    c for c in [*configured, *self.recording.configs, info] if c.device == dev
                )
                try:
                    _new_decoder(first)
                except (ProtocolError, ValueError) as exc:
                    problem = f"its raw channel cannot be decoded ({exc})"
                else:
                    self._plan[dev] = "raw"
                    self._decode_info[dev] = first
                    continue
            elif use_raw:
                problem = "it has no raw channel"
            if has_samples:
                self._plan[dev] = "calibrated"
                imported = (
                    info.extra.get("source_format", "") in _IMPORTED_FORMATS
                    or EXPORTED_KEY in info.extra  # a recording's export: said when written
                )
                if imported and not has_raw:
                    # `shimmerlive export` of a file: the calibrated channel is all there is.
                    logger.info("%s: device %r: imported samples (no raw channel)", self.path, dev)
                elif use_raw:
                    self.warnings.append(
                        f"{self.path}: device {dev!r}: {problem}; replaying its calibrated "
                        "channel instead (not bit for bit the live decoding)"
                    )
            elif problem:
                raise RecordingError(
                    f"{self.path}: device {dev!r}: {problem} and no calibrated channel"
                )
            else:
                self.warnings.append(f"{self.path}: device {dev!r} has no samples")

    @property
    def total_samples(self) -> int | None:
        """The samples of the calibrated channels (for a progress bar; None when there are
        none), counted without decoding them."""
        return sum(_sample_count(self.recording, d.device) for d in self.devices) or None

    def select(self, device: str) -> None:
        """Replay only ``device`` (``--device``): its samples and link gaps, and every label
        (labels belong to the session, not to a unit)."""
        names = [d.device for d in self.devices]
        if device not in names:
            raise UsageError(
                f"--device {device!r} is not in the recording {self.path} "
                f"({', '.join(names) or 'no devices'})"
            )
        self.devices = [d for d in self.devices if d.device == device]

    @property
    def plan(self) -> Mapping[str, str]:
        """Per device, what is replayed: ``"raw"`` or ``"calibrated"``."""
        return dict(self._plan)

    def items(self) -> Iterator[SourceItem]:
        """Sample blocks of all devices, labels and link gaps, in time order."""
        streams: list[Iterable[SourceItem]] = []
        replayed = {d.device for d in self.devices}
        recorded = [e for e in self.recording.events if isinstance(e, LinkGap)]
        for info in self.devices:
            mode = self._plan.get(info.device)
            blocks: Iterable[SampleBlock] | None = None
            if mode == "raw":
                blocks = self._decode_raw(info)
            elif mode == "calibrated":
                blocks = _split(self.recording.samples[info.device], self.max_block_samples)
            if blocks is not None:
                gaps = [(g.start_s, g.end_s) for g in recorded if g.device == info.device]
                streams.append(_with_holes(info.device, blocks, gaps))
        others: list[SourceItem] = [*self.recording.labels]
        others += [
            e
            for e in self.recording.events
            if isinstance(e, MetronomeBeat) or (isinstance(e, LinkGap) and e.device in replayed)
        ]
        others.sort(key=_item_time)
        streams.append(others)
        counter = itertools.count()
        keyed = (((_item_time(it), next(counter), it) for it in s) for s in streams)
        for _, _, item in heapq.merge(*keyed, key=lambda k: (k[0], k[1])):
            yield item

    def _decode_raw(self, info: DeviceInfo) -> Iterator[SampleBlock]:
        """The raw chunks decoded again with the live session's steps (its link events), in
        blocks of at most ``max_block_samples``. Each sample carries the host time the live
        session gave it (from the calibrated channel) where the recording holds it, else the
        receive time of its chunk."""
        dev = info.device
        events = self.recording.link_events.get(dev, [])
        replay = LinkReplay(
            dev,
            first_info=None if events else self._decode_info.get(dev, info),
            batch_bytes=_DECODE_BATCH_BYTES,
        )
        live_hosts = _live_host_times(self.recording, dev)
        out = _Coalescer(self.max_block_samples)
        next_event = 0
        try:
            add = replay.add
            upcoming = events[0][0] if events else -1
            for i, chunk in enumerate(self.recording.raw.get(dev, ())):
                if i == upcoming:
                    while next_event < len(events) and events[next_event][0] <= i:
                        event = events[next_event][1]
                        if event.kind in _NEW_STREAM:
                            # no block across a reconnection: the recorded link gap comes
                            # between them, as it did live (a block joined over it came before
                            # the gap, and the walk it cut was read as one with a file's hole)
                            yield from out.flush()
                        yield from out.add(live_hosts(add(event)))
                        if event.kind == "lost":
                            yield from out.flush()
                        next_event += 1
                    upcoming = events[next_event][0] if next_event < len(events) else -1
                blocks = add(chunk)
                if blocks:  # most chunks only join the decoder's batch
                    yield from out.add(live_hosts(blocks))
            for _, event in events[next_event:]:
                yield from out.add(live_hosts(replay.add(event)))
            yield from out.add(live_hosts(replay.finish()))
            yield from out.flush()
        except ProtocolError as exc:  # a file problem here, not a device one
            raise RecordingError(
                f"{self.path}: the raw bytes of device {dev!r} do not decode ({exc})"
            ) from exc


#: link events after which the samples are a new stream (a new timestamp segment)
_NEW_STREAM = ("reconnected", "resumed")

#: raw bytes decoded per call when replaying (about 1 s of a 9-DoF unit at 51.2 Hz)
_DECODE_BATCH_BYTES = 2048


def _live_host_times(
    recording: Recording, device: str
) -> Callable[[list[SampleBlock]], list[SampleBlock]]:
    """Gives decoded blocks the host times the live session recorded for the same samples
    (by sample index), keeping their own where the calibrated channel has none (a block of it
    whose host times are all 0)."""
    samples = recording.samples
    index = samples.index(device) if isinstance(samples, _Samples) else None
    if index is not None and (bool((index[1] != 0).all()) or not bool(index[1].any())):
        # every sample has its host time, or none has: the blocks need not be built
        seqs, hosts = (index[0], index[1]) if bool(index[1].any()) else (index[0][:0],) * 2
    else:
        with_host = [b for b in samples.get(device, []) if b.host_time_ns is not None and len(b)]
        seqs = np.concatenate([b.seq for b in with_host]) if with_host else np.empty(0, np.int64)
        hosts = (
            np.concatenate([np.asarray(b.host_time_ns) for b in with_host])
            if with_host
            else np.empty(0, np.int64)
        )
    if not len(seqs):
        return lambda blocks: blocks
    order = np.argsort(seqs, kind="stable")
    seqs, hosts = seqs[order], hosts[order]

    def apply(blocks: list[SampleBlock]) -> list[SampleBlock]:
        out = []
        for b in blocks:
            idx = np.clip(np.searchsorted(seqs, b.seq), 0, seqs.shape[0] - 1)
            found = seqs[idx] == b.seq
            if found.any():
                own = np.zeros(len(b), np.int64) if b.host_time_ns is None else b.host_time_ns
                b = replace(b, host_time_ns=np.where(found, hosts[idx], own))
            out.append(b)
        return out

    return apply


class _Coalescer:
    """Joins consecutive blocks of one device (same channels) into blocks of up to ``limit``."""

    def __init__(self, limit: int) -> None:
        self.limit = max(1, limit)
        self.parts: list[SampleBlock] = []
        self.n = 0

    def add(self, blocks: Iterable[SampleBlock]) -> Iterator[SampleBlock]:
        for b in blocks:
            if not len(b):
                continue
            if self.parts and b.channels.keys() != self.parts[0].channels.keys():
                yield from self.flush()
            self.parts.append(b)
            self.n += len(b)
            if self.n >= self.limit:
                yield from self.flush()

    def flush(self) -> Iterator[SampleBlock]:
        if not self.parts:
            return
        parts, self.parts, self.n = self.parts, [], 0
        if len(parts) == 1:
            yield parts[0]
            return
        first = parts[0]
        hosts = [p.host_time_ns for p in parts]
        yield SampleBlock(
            device=first.device,
            t_s=np.concatenate([p.t_s for p in parts]),
            seq=np.concatenate([p.seq for p in parts]),
            channels={k: np.concatenate([p.channels[k] for p in parts]) for k in first.channels},
            units=first.units,
            host_time_ns=None
            if any(h is None for h in hosts)
            else np.concatenate([h for h in hosts if h is not None]),
        )


def _new_decoder(info: DeviceInfo) -> StreamDecoder:
    return StreamDecoder(info)
