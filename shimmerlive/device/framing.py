"""Framing of a Shimmer3 byte stream: data packets, ACKs and responses out of raw bytes.

Pure codec: bytes in, items out; no I/O, no threads, no clock. :class:`Decoder` is made of three
named parts:

* :class:`Finder` — scans the bytes for items: data-packet runs (a candidate starts with ``00``
  and, without the CRC, the byte one packet on is ``00``, ``FF`` or ``8A``, the Java
  look-ahead; with the CRC a packet is decided as soon as it is complete), ACK ``FF``,
  NACK ``FE``, in-stream ``8A`` answers and the responses the session announced; skips what fits
  nothing (each skipped run counts as one resync), with work bounded per step;
* :class:`ValidationPolicy` — decides how many candidates of a run to believe: the CRC when it
  is on, else the timestamp grid (one sampling period to a neighbour), plus the plausibility
  rules that keep two corrupted timestamps from vouching for each other (docs/protocol.md);
* :class:`Unwrapper` — raw 2- or 3-byte timestamps → unwrapped 32768 Hz ticks, and the number
  of packets lost before each packet.
"""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from shimmerlive.device.layout import PacketLayout, crc16, crc16_rows
from shimmerlive.device.protocol import (
    ACK,
    CLOCK_HZ,
    COMMAND_RESPONSE,
    DATA_PACKET,
    INSTREAM,
    INSTREAM_RESPONSES,
    NACK,
    RESPONSE_LENGTH,
    iter_commands,
)

logger = logging.getLogger(__name__)

#: how far (2 s of ticks) the first packet after a reconnection may be from where the host's
#: clock puts it before the unit's clock counts as restarted (a unit that rebooted)
RESTART_TOLERANCE_TICKS = 2 * CLOCK_HZ

# --- items ---------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Ack:
    """``FF``: command processed (possibly unsolicited before an in-stream status)."""


@dataclass(frozen=True, slots=True)
class Nack:
    """``FE``: command refused (firmware v1.x, e.g. a setting while sensing)."""


@dataclass(frozen=True, slots=True)
class Response:
    """A response packet ``<code> <payload>``; ``in_stream`` for the ``8A`` form."""

    code: int
    payload: bytes
    in_stream: bool = False


@dataclass(frozen=True, slots=True)
class DataPackets:
    """A run of consecutive accepted data packets.

    ``packets`` (n, size) raw bytes; ``timestamps`` the raw device timestamps; ``ticks`` the
    unwrapped timestamps (32768 Hz, from the stream's first packet's raw value); ``lost`` the
    number of packets missing before each one (from the timestamp deltas).
    """

    packets: npt.NDArray[np.uint8]
    timestamps: npt.NDArray[np.int64]
    ticks: npt.NDArray[np.int64]
    lost: npt.NDArray[np.int64]

    def __len__(self) -> int:
        return int(self.packets.shape[0])


DecoderItem = Ack | Nack | Response | DataPackets

_FEW_ROWS = 8  # up to this many packets a run is checked row by row
_LOOKAHEAD_OK = frozenset((DATA_PACKET, ACK, INSTREAM))
_CANDIDATES = frozenset((DATA_PACKET, ACK, NACK, INSTREAM))


def _next_candidate(arr: npt.NDArray[np.uint8], p: int) -> int:
    """Index of the next byte at or after ``p`` that can start an item while streaming."""
    rest = arr[p : p + 1024]
    hits = np.flatnonzero((rest == DATA_PACKET) | (rest >= NACK) | (rest == INSTREAM))
    return p + int(hits[0]) if hits.size else p + rest.shape[0]


def _crc_matches(data: bytes, crc_bytes: int) -> bool:
    """Whether the last ``crc_bytes`` of ``data`` are the CRC of the bytes before them."""
    crc = crc16(data[:-crc_bytes])
    return data[-crc_bytes:] == bytes([crc & 0xFF, crc >> 8][:crc_bytes])


# --- the unwrapper -------------------------------------------------------------------------------


class Unwrapper:
    """Raw device timestamps → unwrapped ticks and the packets lost before each.

    ``ticks += (raw − raw_prev) mod 2^(8·len)``; lost before a packet = round(Δticks / divider)
    − 1. After :meth:`new_segment` (a reconnection) a host-measured elapsed time adds the
    roll-overs the timestamp cannot show, and the next packet needs no link to the last one.
    """

    def __init__(self) -> None:
        self.last_ts: int | None = None  # raw timestamp of the last accepted packet
        self.last_ticks = 0
        self.segment_start = False
        self.segment_hint: int | None = None
        self.packets = 0
        self.lost_packets = 0
        self.clock_restarts = 0  # reconnections after which the unit's clock started again
        self.label = ""  # the unit's, for its warnings (set by its link's decoder)

    @property
    def fresh(self) -> bool:
        """No packet to link to: the stream's first, or the first after a reconnection."""
        return self.last_ts is None or self.segment_start

    def new_segment(self, elapsed_ticks: int | None) -> None:
        self.segment_hint = elapsed_ticks
        self.segment_start = True

    def unwrap(
        self, ts: npt.NDArray[np.int64], modulus: int, divider: int
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        """Unwrapped ticks and lost-packet counts of accepted packets with raw timestamps
        ``ts`` (consecutive, following the last accepted packet)."""
        if self.last_ts is None:
            d0 = int(ts[0])
            base = 0
        else:
            d0 = int((ts[0] - self.last_ts) % modulus)
            base = self.last_ticks
            if self.segment_start and self.segment_hint is not None:
                # add the roll-overs the timestamp cannot show
                hint = self.segment_hint
                wraps = max(0, round((hint - d0) / modulus))
                d0 += wraps * modulus
                if abs(d0 - hint) > max(RESTART_TOLERANCE_TICKS, hint // 10):
                    # the unit's clock did not run on through the gap (it restarted: a reboot,
                    # a flat battery): the gap is what the host measured
                    logger.warning(
                        "%sthe unit's clock restarted during the link gap (its timestamp is "
                        "%.1f s from where the host's clock puts it): the gap is timed by the "
                        "host",
                        f"{self.label}: " if self.label else "",
                        abs(d0 - hint) / CLOCK_HZ,
                    )
                    self.clock_restarts += 1
                    d0 = hint
        if ts.shape[0] <= _FEW_ROWS:
            ticks, lost = self._few(ts.tolist(), d0, base, modulus, divider)
        else:
            deltas = np.empty(ts.shape[0], dtype=np.int64)
            deltas[0] = d0
            if ts.shape[0] > 1:
                deltas[1:] = np.diff(ts) % modulus
            ticks = base + np.cumsum(deltas)
            lost = np.maximum(np.rint(deltas / divider).astype(np.int64) - 1, 0)
            if self.last_ts is None:
                lost[0] = 0
        self.last_ts = int(ts[-1])
        self.last_ticks = int(ticks[-1])
        self.segment_start = False
        self.segment_hint = None
        self.packets += int(ts.shape[0])
        self.lost_packets += int(lost.sum())
        return ticks, lost

    def _few(
        self, ts: list[int], d0: int, base: int, modulus: int, divider: int
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        """:meth:`unwrap`'s arithmetic on Python integers, for the few packets of a live read
        (the same values: ``d / divider`` is exact to the float64 rounding numpy gives, and
        ``round`` rounds half to even as ``np.rint`` does)."""
        deltas = [d0]
        deltas += [(b - a) % modulus for a, b in itertools.pairwise(ts)]
        ticks, acc = [], base
        for d in deltas:
            acc += d
            ticks.append(acc)
        lost = [max(round(d / divider) - 1, 0) for d in deltas]
        if self.last_ts is None:
            lost[0] = 0
        return np.array(ticks, dtype=np.int64), np.array(lost, dtype=np.int64)


# --- the validation policy -----------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class RunContext:
    """Where a run of candidates stands: ``open_end`` — more bytes may follow its last
    candidate; ``tail_ack`` — the stream ended with its last packet and one ACK (a stop);
    ``skipped`` — bytes between the last accepted packet and the run (``None``: no packet
    yet)."""

    open_end: bool
    tail_ack: bool
    skipped: int | None


class ValidationPolicy:
    """How many data-packet candidates of a run to believe.

    Without CRC a candidate passes when its timestamp is exactly one sampling period (the
    divider, ± ``tolerance_ticks``) after the previous accepted packet or before the next
    candidate; between contiguous packets a step that does not link must be a whole number of
    periods forward and at most ``max_contiguous_jump_ticks``. With CRC the CRC decides, and a
    CRC-valid candidate must also be on the grid (a CRC can collide). See docs/protocol.md.
    """

    def __init__(
        self,
        unwrapper: Unwrapper,
        tolerance_ticks: int = 2,
        max_contiguous_jump_ticks: int = 32768,
    ) -> None:
        self.unwrapper = unwrapper
        self.tolerance_ticks = tolerance_ticks
        # a run that follows the last packet without a byte between must not jump further
        self.max_contiguous_jump_ticks = max_contiguous_jump_ticks
        self.waiting = False  # the last decision needs a successor that has not arrived
        #: the raw timestamps of the rows :meth:`accept` read (at least the accepted ones)
        self.timestamps: npt.NDArray[np.int64] = np.zeros(0, dtype=np.int64)

    def quick_reject(self, buf: bytes, p: int, layout: PacketLayout, divider: int) -> bool:
        """True when the candidate at ``p`` is sure to fail: with CRC, its CRC does not match;
        without, its timestamp is not one period after the last accepted packet and not one
        period before the timestamp one packet on. (A scalar pre-check that spares the
        vectorised path most false candidates.)"""
        if layout.crc_bytes:
            end = p + layout.size
            return end <= len(buf) and not _crc_matches(buf[p:end], layout.crc_bytes)
        tsb = layout.timestamp_bytes
        size = layout.size
        if p + size + 1 + tsb > len(buf):
            return False
        mod = layout.timestamp_modulus
        tol = self.tolerance_ticks
        ts0 = int.from_bytes(buf[p + 1 : p + 1 + tsb], "little")
        unwrapper = self.unwrapper
        last = None if unwrapper.segment_start else unwrapper.last_ts
        if last is not None and abs((ts0 - last) % mod - divider) <= tol:
            return False
        ts1 = int.from_bytes(buf[p + size + 1 : p + size + 1 + tsb], "little")
        return abs((ts1 - ts0) % mod - divider) > tol

    def accept(
        self, rows: npt.NDArray[np.uint8], layout: PacketLayout, divider: int, run: RunContext
    ) -> int:
        """How many leading candidates (rows of a run) to accept; sets :attr:`waiting` when
        the answer depends on bytes still to come."""
        self.waiting = False
        if layout.crc_bytes and rows.shape[0] <= _FEW_ROWS:
            return self._accept_few_crc(rows, layout, divider, run)
        if layout.crc_bytes:
            accept = self._crc_valid(rows, layout)
            if accept:
                ts = self.timestamps = layout.timestamps(rows[:accept])
                accept = self._crc_run_plausible(ts, layout, divider, run)
            return accept
        ts = self.timestamps = layout.timestamps(rows)
        return self._grid_check(ts, layout, divider, run)

    @staticmethod
    def _crc_valid(rows: npt.NDArray[np.uint8], layout: PacketLayout) -> int:
        """How many leading rows have a matching CRC (a few rows, as live at low rates: one C
        call per row on their bytes, a tenth of the vectorised path's fixed cost)."""
        k = rows.shape[0]
        if k <= _FEW_ROWS:
            data = rows.tobytes()
            size = layout.size
            for i in range(k):
                if not _crc_matches(data[i * size : (i + 1) * size], layout.crc_bytes):
                    return i
            return k
        body = layout.body_size
        crc = crc16_rows(rows[:, :body])
        got = rows[:, body].astype(np.int64)
        want = crc & 0xFF
        if layout.crc_bytes == 2:
            got = got | rows[:, body + 1].astype(np.int64) << 8
            want = crc
        first_bad = np.flatnonzero(got != want)
        return int(first_bad[0]) if first_bad.size else k

    def _accept_few_crc(
        self, rows: npt.NDArray[np.uint8], layout: PacketLayout, divider: int, run: RunContext
    ) -> int:
        """:meth:`accept` with the CRC on for a few rows (as live at low rates), on Python
        integers: the CRC of each row, then :meth:`_crc_run_plausible`'s checks, one row at a
        time (the same decisions; the numpy path's fixed cost is most of a read's time)."""
        data = rows.tobytes()
        size = layout.size
        crc = layout.crc_bytes
        k = rows.shape[0]
        accept = k
        for i in range(k):
            if not _crc_matches(data[i * size : (i + 1) * size], crc):
                accept = i
                break
        if not accept:
            return 0
        tsb = layout.timestamp_bytes
        ts = [
            int.from_bytes(data[i * size + 1 : i * size + 1 + tsb], "little") for i in range(accept)
        ]
        self.timestamps = np.array(ts, dtype=np.int64)
        mod = layout.timestamp_modulus
        unwrapper = self.unwrapper
        skipped = run.skipped
        if not unwrapper.fresh and skipped is not None:
            assert unwrapper.last_ts is not None
            room = (skipped // size + 1) * divider
            step = ts[0] - unwrapper.last_ts
            first_ok = self._on_grid_one(step, mod, divider, room)
            far = mod // 2 - self.max_contiguous_jump_ticks
            if not first_ok and far > 0 and self._on_grid_one(step, mod, divider, far):
                if accept > 1:
                    first_ok = abs((ts[1] - ts[0]) % mod - divider) <= self.tolerance_ticks
                elif run.open_end:
                    self.waiting = True
            if not first_ok:
                return 0
        for i in range(1, accept):
            if not self._on_grid_one(ts[i] - ts[i - 1], mod, divider, 0):
                return i
        return accept

    def _on_grid_one(self, d: int, modulus: int, divider: int, room_ticks: int) -> bool:
        """:meth:`on_grid` of one step (Python integers)."""
        tol = self.tolerance_ticks
        f = d % modulus
        r = f % divider
        return (
            f > tol
            and min(r, divider - r) <= tol
            and f <= self.max_contiguous_jump_ticks + room_ticks
        )

    def on_grid(
        self, d: npt.NDArray[np.int64], modulus: int, divider: int, room_ticks: int
    ) -> npt.NDArray[np.bool_]:
        """Timestamp steps ``d`` that are a whole number of periods forward (± tolerance), at
        most ``max_contiguous_jump_ticks + room_ticks``: packets the unit dropped."""
        tol = self.tolerance_ticks
        f = d % modulus
        r = f % divider
        near = np.minimum(r, divider - r) <= tol
        return (f > tol) & near & (f <= self.max_contiguous_jump_ticks + room_ticks)

    def _crc_run_plausible(
        self, ts: npt.NDArray[np.int64], layout: PacketLayout, divider: int, run: RunContext
    ) -> int:
        """How many leading CRC-valid candidates also have plausible timestamps: each a whole
        number of periods after the one before (a CRC can collide, on a corrupted packet or a
        misaligned one, 1 in 65 536 for CRC-16), no further than the bytes in between allow.

        A unit that drops packets sends no bytes for them: after a jump further than that (a
        whole number of periods forward) the first packet is believed when the next one, CRC-
        valid too, follows it by one period (two packets vouch for each other, as without the
        CRC); alone at the end of the bytes it waits for that one (:attr:`waiting`)."""
        k = ts.shape[0]
        mod = layout.timestamp_modulus
        unwrapper = self.unwrapper
        ok = np.ones(k, dtype=bool)
        skipped = run.skipped
        if not unwrapper.fresh and skipped is not None:
            assert unwrapper.last_ts is not None
            room = (skipped // layout.size + 1) * divider
            step = np.array([ts[0] - unwrapper.last_ts])
            ok[0] = bool(self.on_grid(step, mod, divider, room)[0])
            # forward by less than half the timestamp's range (a step back would read as a
            # jump of nearly the whole range)
            far = mod // 2 - self.max_contiguous_jump_ticks
            if not ok[0] and far > 0 and bool(self.on_grid(step, mod, divider, far)[0]):
                if k > 1:
                    ok[0] = abs(int(ts[1] - ts[0]) % mod - divider) <= self.tolerance_ticks
                elif run.open_end:
                    self.waiting = True
        if k > 1:
            ok[1:] = self.on_grid(np.diff(ts), mod, divider, 0)
        bad = np.flatnonzero(~ok)
        return int(bad[0]) if bad.size else k

    def _grid_check(
        self, ts: npt.NDArray[np.int64], layout: PacketLayout, divider: int, run: RunContext
    ) -> int:
        """How many leading candidates (raw timestamps ``ts``) pass the timestamp check.

        A candidate passes when its timestamp is exactly one sampling period (± tolerance)
        after the previous accepted packet or before the next candidate. The period link rules
        out false alignments inside packets: a timestamp read one byte off is a multiple of the
        divider but not one period from its neighbours. With ``run.open_end`` a last candidate
        without a link to its predecessor is undecided (:attr:`waiting` is set). With
        ``run.tail_ack`` (flushing a stream that ends with a packet and a single ACK, as after a
        stop) the last candidate needs no link: the look-ahead is all there will be.

        When ``run.skipped`` is a whole number of packets, those were most likely corrupted
        packets, so a first candidate claiming to be one period after the last accepted one
        is not believed on that link alone (its timestamp is likely corrupted too). When no
        byte lies between them, the first candidate may not jump further than
        ``max_contiguous_jump_ticks`` (nor backwards): only its successor could vouch for
        such a jump, and two corrupted timestamps can vouch for each other; nor may it leave
        the sampling grid (a whole number of periods): the unit samples on a timer."""
        mod = layout.timestamp_modulus
        tol = self.tolerance_ticks
        k = ts.shape[0]
        unwrapper = self.unwrapper
        skipped = run.skipped

        def one_period(d: npt.NDArray[np.int64]) -> npt.NDArray[np.bool_]:
            return np.abs(d % mod - divider) <= tol

        prev = np.zeros(k, dtype=bool)
        if not unwrapper.fresh:
            assert unwrapper.last_ts is not None
            step = np.array([ts[0] - unwrapper.last_ts])
            prev[0] = bool(one_period(step)[0])
            if skipped is not None and skipped > 0 and skipped % layout.size == 0:
                prev[0] = False
            if skipped == 0 and not prev[0] and not self.on_grid(step, mod, divider, 0)[0]:
                return 0  # a jump between contiguous packets off the grid
        nxt = np.zeros(k, dtype=bool)
        if k > 1:
            steps = np.diff(ts)
            g = one_period(steps)
            prev[1:] = g
            nxt[:-1] = g
        ok = prev | nxt
        if k > 1:  # inside a run the candidates are contiguous too
            ok[1:] &= prev[1:] | self.on_grid(steps, mod, divider, 0)
        if run.tail_ack:
            ok[-1] = True
        known = np.ones(k, dtype=bool)
        if not ok[-1] and run.open_end:
            known[-1] = False
        stop = np.flatnonzero(~ok | ~known)
        m = int(stop[0]) if stop.size else k
        if m == 0:
            self.waiting = not bool(known[0])
        return m


# --- the finder ----------------------------------------------------------------------------------


class Finder:
    """Scans the buffered bytes for items, in stream order.

    Data packets need a layout and a divider; without them only ACKs and responses are found.
    While ``streaming`` only data packets, ``FF``/``FE``, ``8A`` in-stream answers and announced
    responses are looked for; otherwise every known response code is parsed (command mode).
    With the CRC on (the layout's ``crc_bytes``), each reply — an ACK with the response after
    it, an in-stream ``[FF] 8A …`` answer — carries one CRC over all its bytes, as the firmware
    sends it; a response whose CRC fails is skipped as garbage.
    """

    def __init__(self, policy: ValidationPolicy, unwrapper: Unwrapper, *, streaming: bool) -> None:
        self.policy = policy
        self.unwrapper = unwrapper
        self.layout: PacketLayout | None = None
        self.divider: int | None = None
        self.streaming = streaming
        self.buf = bytearray()
        self.offset = 0  # stream offset of the buffer's first byte
        self.end_offset: int | None = None  # stream offset after the last accepted packet
        self.expected: list[list[int]] = []  # [response code, packets seen since]
        self.expect_window_packets = 256
        self.after_ack = False
        self.skipping = False
        self.max_run_packets = 4096  # candidates examined per step (bounds work after a resync)
        self.window = 16
        self.resyncs = 0
        self.discarded_bytes = 0

    @property
    def crc_bytes(self) -> int:
        return self.layout.crc_bytes if self.layout is not None else 0

    def discard(self) -> None:
        """Forget the buffered bytes (counted as discarded)."""
        self.discarded_bytes += len(self.buf)
        self.offset += len(self.buf)
        self.buf.clear()

    def scan(self, *, final: bool) -> list[DecoderItem]:
        """Items completed in the buffer (all of them with ``final``: nothing more comes)."""
        items: list[DecoderItem] = []
        buf = bytes(self.buf)
        arr = np.frombuffer(buf, dtype=np.uint8)
        p = 0
        n = len(buf)
        crc = self.crc_bytes
        while p < n:
            b = buf[p]
            if b == DATA_PACKET and self.layout is not None and self.divider:
                la = p + self.layout.size
                # with the CRC on, the CRC decides and the byte after the packet does not
                no_lookahead = not crc and la < n and buf[la] not in _LOOKAHEAD_OK
                if no_lookahead or self.policy.quick_reject(buf, p, self.layout, self.divider):
                    if self.streaming:
                        p += self._skip()
                        continue
                    taken, status = 0, "bad"
                else:
                    taken, status = self._data_run(arr, p, final, items)
                if taken:
                    p += taken
                    self.skipping = False
                    self.after_ack = False
                    continue
                if status == "wait":
                    break
                self.after_ack = False
                # status == "bad": fall through to the other interpretations
                if self.streaming:
                    p += self._skip()
                    continue
            if b == ACK:
                if crc:
                    taken = self._crc_reply(buf, p, final, items)
                    if taken < 0:
                        break  # need more bytes
                    p += taken
                    continue
                items.append(Ack())
                self.skipping = False
                self.after_ack = True
                p += 1
                continue
            after_ack, self.after_ack = self.after_ack, False
            if b == NACK:
                items.append(Nack())
                self.skipping = False
                p += 1
                continue
            if b == INSTREAM:
                length = self._instream_length(buf, p)
                if length is None:
                    if final:
                        p += self._skip()
                        continue
                    break
                end = p + 2 + length + crc
                if length < 0 or (crc and not _crc_matches(buf[p:end], crc)):
                    p += self._skip()
                    continue
                items.append(Response(buf[p + 1], buf[p + 2 : p + 2 + length], in_stream=True))
                self.skipping = False
                p = end
                continue
            expected = bool(self.expected) and after_ack and self.expected[0][0] == b
            if (not self.streaming or expected) and b in RESPONSE_LENGTH and not crc:
                length = self._response_length(buf, p)
                if length is None:
                    if final:
                        p += self._skip()
                        continue
                    self.after_ack = after_ack
                    break
                if expected:
                    self.expected.pop(0)
                if length < 0:
                    p += self._skip()
                    continue
                items.append(Response(b, buf[p + 1 : p + 1 + length]))
                self.skipping = False
                p += 1 + length
                continue
            p += self._skip()
            if self.streaming and p < n and buf[p] not in _CANDIDATES:
                nxt = _next_candidate(arr, p)
                self.discarded_bytes += nxt - p
                p = nxt
        del self.buf[:p]
        self.offset += p
        return items

    def _skip(self) -> int:
        if not self.skipping:
            self.resyncs += 1
            self.skipping = True
        self.discarded_bytes += 1
        return 1

    def _instream_length(self, buf: bytes, p: int) -> int | None:
        """Payload length of the ``8A <code>`` answer at ``p``; None = need more bytes;
        -1 = not an in-stream answer."""
        if p + 2 > len(buf):
            return None
        length = INSTREAM_RESPONSES.get(buf[p + 1])
        if length is None:
            return -1
        return length if p + 2 + length + self.crc_bytes <= len(buf) else None

    def _response_length(self, buf: bytes, p: int) -> int | None:
        """Payload length of the response at ``p``; None = need more bytes."""
        kind = RESPONSE_LENGTH[buf[p]]
        if isinstance(kind, int):
            return kind if p + 1 + kind <= len(buf) else None
        if p + 2 > len(buf):
            return None
        if kind == "prefixed":
            length = 1 + buf[p + 1]
        else:  # inquiry
            if p + 8 > len(buf):
                return None
            length = 8 + buf[p + 7]
        return length if p + 1 + length <= len(buf) else None

    def _crc_reply(self, buf: bytes, p: int, final: bool, items: list[DecoderItem]) -> int:
        """The reply starting with the ``FF`` at ``p`` while the CRC is on: the bytes it takes,
        or -1 when more bytes are needed. ``FF`` + a response (announced, or ``8A``) + CRC
        gives the ACK and the response; ``FF`` + CRC a bare ACK; a lone ``FF`` (a unit that sent
        the ACK before switching its CRC on) an ACK too."""
        crc = self.crc_bytes
        n = len(buf)
        if p + 1 + crc > n and not final:
            return -1
        code = buf[p + 1] if p + 1 < n else -1
        expected = bool(self.expected) and self.expected[0][0] == code
        if code == INSTREAM or ((expected or not self.streaming) and code in RESPONSE_LENGTH):
            if code == INSTREAM:
                length = self._instream_length(buf, p + 1)
                head = 2
            else:
                length = self._response_length(buf, p + 1)
                head = 1
            if length is None:
                if not final:
                    return -1
            elif length >= 0:
                end = p + 1 + head + length + crc
                if end <= n and _crc_matches(buf[p:end], crc):
                    if expected:
                        self.expected.pop(0)
                    payload = buf[p + 1 + head : p + 1 + head + length]
                    rcode = buf[p + 2] if code == INSTREAM else code
                    items.append(Ack())
                    items.append(Response(rcode, payload, code == INSTREAM))
                    self.skipping = False
                    return end - p
                if end > n and not final:
                    return -1
        items.append(Ack())
        self.skipping = False
        if buf[p + 1 : p + 1 + crc] == _ACK_CRC[crc]:
            return 1 + crc
        return 1

    def _data_run(
        self, arr: npt.NDArray[np.uint8], p: int, final: bool, items: list[DecoderItem]
    ) -> tuple[int, str]:
        """Accept the longest valid run of data packets at ``p``.

        Returns (bytes consumed, status) with status "ok", "wait" (need more bytes) or "bad"
        (the packet at ``p`` is not valid)."""
        layout = self.layout
        assert layout is not None and self.divider
        size = layout.size
        total = arr.shape[0]
        window = self.window
        n_full = min((total - p) // size, window)
        if n_full == 0:
            return 0, ("bad" if final else "wait")
        heads = arr[p : p + n_full * size + 1 : size]  # heads of candidates + look-ahead byte
        is_head = heads[:n_full] == DATA_PACKET
        skipped = None if self.end_offset is None else self.offset + p - self.end_offset
        if self.crc_bytes:
            # the CRC decides: the run is the complete candidates that follow each other, and
            # the newest is decided now, without waiting for the first byte of the next item
            # (so a packet is handed over as soon as it has come, whatever follows it)
            gaps = np.flatnonzero(~is_head)
            k = int(gaps[0]) if gaps.size else n_full
            # more may come for the run's last packet when nothing, or the start of a packet,
            # follows it (a packet after a long jump waits for its successor to vouch for it)
            after = p + k * size
            open_end = not final and (
                after >= total or (total - after < size and arr[after] == DATA_PACKET)
            )
            run = RunContext(open_end, False, skipped)
            return self._accept_run(arr, p, k, items, run, False)
        nxt = heads[1:]
        la_ok = (nxt == DATA_PACKET) | (nxt == ACK) | (nxt == INSTREAM)
        has_la = nxt.shape[0]  # candidates with a look-ahead byte
        valid = is_head[:has_la] & la_ok
        bad = np.flatnonzero(~valid)
        k = int(bad[0]) if bad.size else has_la
        stops = np.flatnonzero(nxt[:k] != DATA_PACKET)  # run ends after a packet + FF/8A
        closed = bool(bad.size) or k < has_la
        tail_ack = False
        if stops.size:
            k = int(stops[0]) + 1
            closed = True
            # the bytes end with this packet and one ACK, as after a stop: the packet may have
            # no neighbour to link to; it waits, and a flush (end of stream) accepts it
            tail_ack = bool(nxt[k - 1] == ACK and p + k * size + 1 + self.crc_bytes == total)
        if k == has_la and has_la < n_full and is_head[has_la]:
            # the last complete candidate has no look-ahead byte yet
            if final:
                k += 1
                closed = True
            elif k == 0:
                return 0, "wait"
        if k == 0:
            return 0, "bad"
        open_end = (not closed or tail_ack) and not final
        run = RunContext(open_end, tail_ack and final, skipped)
        return self._accept_run(arr, p, k, items, run, bool(bad.size))

    def _accept_run(
        self,
        arr: npt.NDArray[np.uint8],
        p: int,
        k: int,
        items: list[DecoderItem],
        run: RunContext,
        broken: bool,
    ) -> tuple[int, str]:
        """Let the policy decide on the ``k`` candidates at ``p`` (``broken``: the run ended
        on a byte that starts no packet) and emit what it accepts."""
        layout = self.layout
        assert layout is not None and self.divider
        size = layout.size
        window = self.window
        rows = arr[p : p + k * size].reshape(k, size).copy()
        accept = self.policy.accept(rows, layout, self.divider, run)
        # examine few candidates after a problem, more while the stream is clean
        if accept == window:
            self.window = min(window * 4, self.max_run_packets)
        elif accept < k or broken:
            self.window = 16
        if accept == 0:
            return 0, ("wait" if self.policy.waiting else "bad")
        self._emit(rows[:accept], items, self.policy.timestamps[:accept])
        self.end_offset = self.offset + p + accept * size
        return accept * size, "ok"

    def _emit(
        self,
        rows: npt.NDArray[np.uint8],
        items: list[DecoderItem],
        ts: npt.NDArray[np.int64],
    ) -> None:
        assert self.layout is not None and self.divider
        ticks, lost = self.unwrapper.unwrap(ts, self.layout.timestamp_modulus, self.divider)
        if self.expected:
            for e in self.expected:
                e[1] += int(ts.shape[0])
            self.expected = [e for e in self.expected if e[1] <= self.expect_window_packets]
        if items and isinstance(items[-1], DataPackets):
            prev = items.pop()
            assert isinstance(prev, DataPackets)
            items.append(
                DataPackets(
                    np.concatenate([prev.packets, rows]),
                    np.concatenate([prev.timestamps, ts]),
                    np.concatenate([prev.ticks, ticks]),
                    np.concatenate([prev.lost, lost]),
                )
            )
        else:
            items.append(DataPackets(rows, ts, ticks, lost))


_ACK_CRC = {
    mode: bytes([crc16(bytes([ACK])) & 0xFF, crc16(bytes([ACK])) >> 8][:mode]) for mode in (1, 2)
}
"""The CRC bytes of a bare ACK (CRC over the one byte ``FF``), per CRC mode."""


# --- the decoder ---------------------------------------------------------------------------------


class Decoder:
    """Incremental framing of a Shimmer3 byte stream: a :class:`Finder`, a
    :class:`ValidationPolicy` and an :class:`Unwrapper`.

    ``feed(data)`` returns the items completed so far, in stream order. Data packets need the
    layout (from the inquiry) and the sampling divider; without them only ACKs and responses are
    recognised. ``streaming`` selects what other bytes can mean: while streaming only data
    packets, ``FF``/``FE`` and ``8A`` in-stream responses (and responses announced with
    :meth:`expect`); otherwise responses to commands.
    """

    def __init__(
        self,
        layout: PacketLayout | None = None,
        divider: int | None = None,
        *,
        streaming: bool = False,
        tolerance_ticks: int = 2,
    ) -> None:
        self.unwrapper = Unwrapper()
        self.policy = ValidationPolicy(self.unwrapper, tolerance_ticks)
        self.finder = Finder(self.policy, self.unwrapper, streaming=streaming)
        self.finder.layout = layout
        self.finder.divider = divider

    # -- configuration --

    @property
    def layout(self) -> PacketLayout | None:
        return self.finder.layout

    @property
    def divider(self) -> int | None:
        return self.finder.divider

    def set_layout(self, layout: PacketLayout, divider: int) -> None:
        """Set (or change) the packet layout and divider; the unwrap state is kept."""
        self.finder.layout = layout
        self.finder.divider = divider

    def new_segment(self, *, elapsed_ticks: int | None = None) -> None:
        """Start a new stream segment (after a reconnection): the next packet is accepted on
        its own timestamp grid. ``elapsed_ticks`` (host-measured) resolves roll-overs longer
        than the timestamp range."""
        self.unwrapper.new_segment(elapsed_ticks)

    def expect(self, code: int) -> None:
        """Announce that a response ``code`` follows the ACK of a command just sent, so it is
        recognised even while streaming (LogAndStream answers between data packets).
        Expectations lapse after ``expect_window_packets`` data packets."""
        self.finder.expected.append([int(code), 0])

    def expect_command(self, command: bytes) -> None:
        """:meth:`expect` the response of every command in ``command`` (bytes sent)."""
        for code in iter_commands(command):
            resp = COMMAND_RESPONSE.get(code)
            if resp is not None and resp not in INSTREAM_RESPONSES:
                self.expect(resp)

    def reset_buffer(self) -> None:
        """Forget undecoded bytes and expected responses (the timestamp state is kept)."""
        self.finder.discard()
        self.finder.expected.clear()
        self.finder.after_ack = False

    # -- counters --

    @property
    def pending_bytes(self) -> int:
        return len(self.finder.buf)

    @property
    def packets(self) -> int:
        return self.unwrapper.packets

    @property
    def lost_packets(self) -> int:
        return self.unwrapper.lost_packets

    @property
    def resyncs(self) -> int:
        return self.finder.resyncs

    @property
    def discarded_bytes(self) -> int:
        return self.finder.discarded_bytes

    # -- decoding --

    def feed(self, data: bytes) -> list[DecoderItem]:
        if data:
            self.finder.buf += data
        return self.finder.scan(final=False)

    def flush(self) -> list[DecoderItem]:
        """Decode what is left at the end of a stream (a final packet is accepted on the
        previous one's grid without waiting for a successor); the rest is discarded."""
        items = self.finder.scan(final=True)
        if self.finder.buf:
            self.finder.discard()
        return items


__all__ = [
    "Ack",
    "DataPackets",
    "Decoder",
    "DecoderItem",
    "Finder",
    "Nack",
    "Response",
    "Unwrapper",
    "ValidationPolicy",
]
