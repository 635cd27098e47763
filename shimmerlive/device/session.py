"""A synchronous session with one Shimmer3: initialise, configure, stream, reconnect.

:class:`DeviceSession` runs on one thread (the acquisition thread): every call blocks until
the unit answered or a timeout passed. Data received while waiting for an answer is kept and
returned by the next :meth:`DeviceSession.read`, so nothing received is lost.
:meth:`DeviceSession.request_stop` may be called from any thread: a back-off or a command
waiting for its answer then ends at once (within one read timeout).

The link: a hang-up (the port fails) or a stall (no data for ``stream_timeout_s``) is followed by
reopening the port with back-off for ``reconnect_for_s``; the configuration (rate, sensors,
ranges, CRC) is restored, streaming resumes and a :class:`~shimmerlive.records.LinkGap` is
returned before the first samples after the gap. Only after ``reconnect_for_s`` without success
is the unit lost for good (:class:`~shimmerlive.errors.DeviceError` from :meth:`read`).

Time: every sample gets a host time from a running fit of the device clock to the host clock
(:mod:`shimmerlive.device.clock`, :attr:`DeviceSession.clock_fit`). Integrity: the firmware's CRC
is switched on where it has one (LogAndStream ≥ 0.13.7); without it, implausible jumps are
flagged. Every step that changes how the bytes decode goes to the raw sink as a
:class:`~shimmerlive.device.link.LinkEvent`, in order with the raw chunks, so that a recording
replays exactly (:mod:`shimmerlive.device.link`).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Protocol, TypeVar

import numpy as np

from shimmerlive.device import protocol as P
from shimmerlive.device.calibration import SENSORS, Calibration, parse_all_calibration
from shimmerlive.device.clock import ClockEstimate, ClockFit
from shimmerlive.device.framing import Ack, DataPackets, Decoder, Nack, Response
from shimmerlive.device.link import LOST_FOR_GOOD, LinkDecoder, LinkEvent, LinkItem
from shimmerlive.device.transport import LinkLost, SerialTransport
from shimmerlive.device.unit import (
    StreamDecoder,
    UnitConfig,
    _infer_chipset,
    _sensors_from_channels,
)
from shimmerlive.errors import DeviceError, DeviceTimeout, UnitLost
from shimmerlive.records import (
    PACKETS_LOST,
    CalibrationChange,
    DeviceInfo,
    LinkGap,
    RawChunk,
    SampleBlock,
)

#: the end of the reason of the link gap a reconnection leaves (``"hung up; reconnected"``): a
#: recording's reconnections are counted from it when it is replayed
RECONNECTED = "reconnected"

logger = logging.getLogger(__name__)

T = TypeVar("T")

SessionItem = SampleBlock | LinkGap | CalibrationChange
RawSinkItem = RawChunk | LinkEvent
"""What a session hands its raw sink: every chunk of bytes sent or received, and every
:class:`~shimmerlive.device.link.LinkEvent`, in the order they happened."""


class Transport(Protocol):
    """What the session needs from a transport (see :class:`SerialTransport`)."""

    port: str

    def open(self) -> None: ...
    def close(self) -> None: ...
    def write(self, data: bytes) -> None: ...
    def read(self, max_bytes: int = 65536) -> bytes: ...


class StopRequested(DeviceError):
    """A stop was requested (any thread) while the session waited for the unit."""

    exit_code = 130


@dataclass(frozen=True, slots=True)
class SessionSettings:
    """Timeouts, reconnection and integrity policy of a :class:`DeviceSession`."""

    command_timeout_s: float = 2.0
    stream_timeout_s: float = 3.0  # no data while streaming for this long: a stall, reconnect
    reconnect: bool = True
    reconnect_for_s: float = 60.0  # reopen the port with back-off this long, then lost for good
    backoff_initial_s: float = 0.25
    backoff_max_s: float = 4.0
    battery_period_s: float = 60.0
    battery_first_s: float = 1.0  # the first battery request after streaming starts
    read_timeout_s: float = 0.05
    #: at rates from ``gather_from_hz`` on, a read while streaming comes at least ``gather_s``
    #: after the one before (the bytes wait in the port's buffer), so a read hands over about
    #: 10 ms of packets, decoded together, instead of waking for every packet or two
    gather_s: float = 0.01
    gather_from_hz: float = 200.0
    #: with the CRC on, at every rate a read comes at least ``gather_crc_s`` after the one
    #: before: a packet is decided on its CRC as soon as it is read, so this is the most a
    #: packet waits in the port (at 51.2 Hz one or two packets per read instead of one; without
    #: the CRC the newest packet waits for the next one, so the wait would add to that)
    gather_crc_s: float = 0.03
    settle_s: float = 0.25  # a quiet line while awaiting a reply: decode what is pending
    crc_bytes: int = 2  # CRC asked for where the firmware has it (LogAndStream ≥ 0.13.7); 0: off
    clock_window_s: float = 300.0  # sensor time the device-to-host clock fit looks back over


def chipset_from_daughter_card(card: bytes, hardware_id: int = 3) -> str:
    """The Java API's rule: LSM303AH ("new IMU") when SR31 rev ≥ 6, SR47/48/49 rev ≥ 3 or
    special revision 171; otherwise LSM303DLHC."""
    if len(card) < 3 or hardware_id != 3:
        return "lsm303ah"
    ident, rev, special = card[0], card[1], card[2]
    if special == 171:
        return "lsm303ah"
    if ident == 31 and rev >= 6:
        return "lsm303ah"
    if ident in (47, 48, 49) and rev >= 3:
        return "lsm303ah"
    return "lsm303dlhc"


# --- sensor setup for gait -----------------------------------------------------------------------

_AH_WR_ODR_HZ = (12.5, 25.0, 50.0, 100.0, 200.0, 400.0, 800.0, 1600.0, 3200.0, 6400.0)  # 1..10
_DLHC_WR_ODR_HZ = ((1.0, 1), (10.0, 2), (25.0, 3), (50.0, 4), (100.0, 5), (200.0, 6), (400.0, 7))


def wr_accel_rate_code(chipset: str, rate_hz: float) -> int:
    """The wide-range accelerometer's output-rate code for a sampling rate: the lowest rate
    above it (LSM303AH, codes 1..10 = 12.5..6400 Hz) or at least it (LSM303DLHC, 1..7 = 1..400
    Hz, else 9 = 1344 Hz), as the Java API sets it."""
    if chipset == "lsm303dlhc":
        return next((code for hz, code in _DLHC_WR_ODR_HZ if rate_hz <= hz), 9)
    return next((i + 1 for i, hz in enumerate(_AH_WR_ODR_HZ) if rate_hz < hz), 10)


def mpu_rate_divider(rate_hz: float) -> int:
    """The MPU gyroscope's sample-rate divider for a sampling rate: 8 kHz / (1 + d) ≥ the rate
    (its digital low-pass filter off), as the Java API sets it."""
    f = min(max(rate_hz, 4.0), 8000.0)
    return int(min(255, int(8000.0 / f - 1.0)))


GAIT_GYRO_RANGE = 3  # ±2000 deg/s
GAIT_WR_RANGE = {"lsm303ah": 1, "lsm303dlhc": 3}  # ±16 g (the AH codes are not monotonic)


class DeviceSession:
    """A Shimmer3 on a serial port (or an emulator's pty).

    Parameters
    ----------
    port
        Serial port name (``/dev/rfcomm0``, ``COM5``, a pty symlink).
    label
        Session-local device label (``"right"``), used in records.
    raw_sink
        Called with every :class:`RawChunk` sent or received and every
        :class:`~shimmerlive.device.link.LinkEvent` (for the recorder), in order; called on the
        session's thread, must not block.
    transport_factory
        Builds the transport for a port (tests may pass fakes).
    clock_ns, wall_ns
        Monotonic clock (timeouts) and wall clock (receive times); parameters for tests.
    """

    def __init__(
        self,
        port: str,
        *,
        label: str = "device",
        settings: SessionSettings | None = None,
        raw_sink: Callable[[RawSinkItem], None] | None = None,
        transport_factory: Callable[[str], Transport] | None = None,
        placement: str = "",
        side: str = "",
        clock_ns: Callable[[], int] = time.monotonic_ns,
        wall_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.port = port
        self.label = label
        self.placement = placement
        self.side = side
        self.settings = settings or SessionSettings()
        self.raw_sink = raw_sink
        s = self.settings
        self._factory = transport_factory or (
            lambda p: SerialTransport(p, read_timeout_s=s.read_timeout_s)
        )
        self._clock_ns = clock_ns
        self._wall_ns = wall_ns
        self._stop_event = threading.Event()
        self.transport: Transport | None = None
        self.link = LinkDecoder(label, check_jumps=True)
        self.clock = ClockFit(window_s=s.clock_window_s)
        self._clock_restarts = 0  # the unit's clock restarts the clock fit knows of
        self.config: UnitConfig | None = None
        self.crc_bytes = 0  # CRC bytes on every packet and reply now
        self.streaming = False
        self.reconnects = 0
        self.reconnecting = False  # trying to reopen the link now (any thread reads it)
        self.gaps: list[LinkGap] = []
        self._pending: list[SessionItem] = []
        self._replies: list[Ack | Nack | Response] = []
        self._last_data_ns = 0
        self._last_sample_ns = 0  # the last sample's arrival (not reset by a restart)
        self._last_read_ns = 0
        self._last_battery_ns = 0
        self._last_t_s: float | None = None
        self._last_seq = -1
        self._gap_open: tuple[float, int, str] | None = None  # (t_s, seq, reason) at the loss
        self._lost: tuple[str, str] | None = None  # (kind, why): reconnect at the next read
        self._implausible_logged = False

    # -- lifecycle --

    def __enter__(self) -> DeviceSession:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open(self) -> None:
        if self.transport is None:
            t = self._factory(self.port)
            t.open()
            self.transport = t

    def close(self) -> None:
        """Stop streaming (if the link is up) and close the port; never raises."""
        if self.transport is None:
            return
        if self.streaming:
            try:
                self.request(P.encode(P.Cmd.STOP_STREAMING), timeout_s=0.5, interruptible=False)
                self.streaming = False
            except DeviceError:
                logger.debug("stop on close failed", exc_info=True)
        self.transport.close()
        self.transport = None

    def request_stop(self) -> None:
        """Any thread: end a back-off or a wait for the unit now; :meth:`read` returns what it
        has and reconnects no more."""
        self._stop_event.set()

    def finish(self) -> list[SessionItem]:
        """Stop streaming and return everything received up to the stop (the samples a
        recording of the session holds); the port stays open."""
        if self.transport is not None and self.streaming:
            try:
                self.request(P.encode(P.Cmd.STOP_STREAMING), timeout_s=1.0, interruptible=False)
            except DeviceError as exc:
                logger.info("%s: stop streaming: %s", self.port, exc)
            self.streaming = False
        if self.transport is not None:
            self._flush_held_back()
        return self._take()

    # -- state --

    @property
    def decoder(self) -> Decoder:
        """The framing decoder (counters: ``resyncs``, ``discarded_bytes``, ``lost_packets``)."""
        return self.link.decoder

    @property
    def stream(self) -> StreamDecoder | None:
        """The sample decoder, once the layout is known (``battery_mv``, ``responses``)."""
        return self.link.stream

    @property
    def battery_mv(self) -> float | None:
        return self.stream.battery_mv if self.stream else None

    @property
    def lost_samples(self) -> int:
        return int(self.decoder.lost_packets)

    @property
    def implausible_samples(self) -> int:
        """Samples flagged as implausible jumps (streams without CRC only)."""
        return self.stream.implausible_samples if self.stream else 0

    @property
    def clock_fit(self) -> ClockEstimate | None:
        """The device clock mapped to host time: offset, drift (ppm) and residual (ms)."""
        return self.clock.estimate()

    def device_info(self) -> DeviceInfo:
        if self.config is None:
            raise DeviceError(f"{self.port}: the unit has not been initialised")
        return self.config.device_info(self.label, self.placement, self.side)

    # -- low level --

    def _t(self) -> Transport:
        if self.transport is None:
            raise LinkLost(f"serial port {self.port} is not open")
        return self.transport

    def _record(self, item: RawSinkItem) -> None:
        if self.raw_sink:
            self.raw_sink(item)

    def _send(self, data: bytes) -> None:
        self.link.feed_tx(data)
        self._record(RawChunk(self.label, self._wall_ns(), bytes(data), "tx"))
        self._t().write(data)

    def _pump(self) -> bool:
        """Read once (up to the read timeout) and decode; True when bytes arrived."""
        data = self._t().read()
        if not data:
            return False
        host_ns = self._wall_ns()
        self._record(RawChunk(self.label, host_ns, data, "rx"))
        self._take_items(self.link.feed_rx(data), host_ns)
        return True

    def _take_items(
        self, items: list[LinkItem] | list[LinkItem | DataPackets], host_ns: int | None
    ) -> None:
        for item in items:
            if isinstance(item, SampleBlock):
                self._on_block(item, host_ns)
            elif isinstance(item, (Ack, Nack, Response)):
                self._replies.append(item)
            # DataPackets: data before the layout is known cannot be decoded

    def _settle(self) -> None:
        """The line went quiet while a reply is awaited: decode the bytes the framing holds
        back for look-ahead (a reply can sit behind a data-packet candidate that waits for
        its successor, e.g. after a corrupted byte), discarding what fits nothing."""
        if not self.decoder.pending_bytes:
            return  # nothing held back (and nothing to record)
        items, event = self.link.flush(self._wall_ns())
        self._record(event)
        self._take_items(items, None)

    def _flush_held_back(self) -> None:
        """Decode what waits for look-ahead (at a stop or a stall), keeping the data clock."""
        if not self.decoder.pending_bytes:
            return
        last = self._last_data_ns
        items, event = self.link.flush(self._wall_ns())
        self._record(event)
        self._take_items(items, None)
        self._last_data_ns = last

    def _on_block(self, block: SampleBlock, host_ns: int | None) -> None:
        n = len(block)
        if n == 0:
            return
        self._last_data_ns = self._last_sample_ns = self._clock_ns()
        restarts = self.decoder.unwrapper.clock_restarts
        if restarts != self._clock_restarts:  # its time from here is the host's reckoning
            self._clock_restarts = restarts
            self.clock.new_stretch()
        if host_ns is not None:
            self.clock.add(float(block.t_s[-1]), host_ns)
        hosts = self.clock.host_ns(block.t_s)
        if not self.clock.ready:
            hosts = np.full(n, host_ns or 0, dtype=np.int64)
        block = replace(block, host_time_ns=hosts)
        if self._gap_open is not None:
            t0, seq0, reason = self._gap_open
            gap = LinkGap(
                device=self.label,
                start_s=t0,
                end_s=float(block.t_s[0]),
                lost_samples=int(block.seq[0]) - seq0 - 1,
                reason=reason,
            )
            self._gap_open = None
            self.gaps.append(gap)
            self._pending.append(gap)
        else:
            self._packet_gaps(block)
        self._mark_implausible()
        self._pending.append(block)
        self._last_t_s = float(block.t_s[-1])
        self._last_seq = int(block.seq[-1])

    def _packet_gaps(self, block: SampleBlock) -> None:
        first, last = int(block.seq[0]), int(block.seq[-1])
        if last - first == len(block) - 1 and (first == self._last_seq + 1 or self._last_seq < 0):
            return  # consecutive, following the last block: nothing lost (the usual case)
        lost = np.flatnonzero(np.diff(np.concatenate([[self._last_seq], block.seq])) > 1)
        if self._last_seq < 0:
            lost = lost[lost > 0]
        for i in lost:
            prev_t = self._last_t_s if i == 0 else float(block.t_s[i - 1])
            prev_seq = self._last_seq if i == 0 else int(block.seq[i - 1])
            gap = LinkGap(
                self.label,
                float(prev_t or 0.0),
                float(block.t_s[i]),
                int(block.seq[i]) - prev_seq - 1,
                PACKETS_LOST,
            )
            self._pending.append(gap)

    def _mark_implausible(self) -> None:
        """Without CRC: flag the samples whose values jumped implausibly (counted, logged once,
        marked by a zero-length :class:`LinkGap` per block)."""
        stream = self.stream
        if stream is None:
            return
        for mark in stream.take_implausible():
            if not self._implausible_logged:
                self._implausible_logged = True
                logger.warning(
                    "%s: implausible jumps in the samples (%s); the link has no CRC, so "
                    "corrupted bytes can pass: they are marked in the session",
                    self.label,
                    ", ".join(mark.channels),
                )
            self._pending.append(
                LinkGap(
                    self.label,
                    mark.start_s,
                    mark.end_s,
                    0,
                    f"{mark.samples} implausible sample(s), no CRC: {', '.join(mark.channels)}",
                )
            )

    def request(
        self,
        command: bytes,
        response: int | None = None,
        *,
        timeout_s: float | None = None,
        interruptible: bool = True,
    ) -> bytes | None:
        """Send ``command``, wait for its ACK (and the ``response`` code's payload).

        Raises :class:`DeviceTimeout` when nothing comes in time, :class:`DeviceError` when the
        unit refuses (``FE``) and :class:`StopRequested` when a stop is requested meanwhile
        (``interruptible``)."""
        timeout = self.settings.command_timeout_s if timeout_s is None else timeout_s
        self._replies.clear()
        self._send(command)
        deadline = self._clock_ns() + int(timeout * 1e9)
        quiet_since = self._clock_ns()
        acked = False
        while True:
            while self._replies:
                item = self._replies.pop(0)
                if isinstance(item, Nack):
                    raise DeviceError(
                        f"{self.port}: the unit refused command 0x{command[0]:02X}; "
                        "stop streaming before changing settings"
                    )
                if isinstance(item, Ack):
                    acked = True
                    if response is None:
                        return None
                elif isinstance(item, Response) and item.code == response and acked:
                    return item.payload
            if interruptible and self._stop_event.is_set():
                raise StopRequested(f"{self.port}: stopped while waiting for the unit")
            now = self._clock_ns()
            if now > deadline:
                what = "ACK" if not acked else f"response 0x{response:02X}"
                raise DeviceTimeout(
                    f"{self.port}: no {what} to command 0x{command[0]:02X} within {timeout:g} s; "
                    "is the unit switched on, paired and in range?"
                )
            if self._pump():
                quiet_since = self._clock_ns()
            elif now - quiet_since > self.settings.settle_s * 1e9:
                self._settle()
                quiet_since = now

    def _need(self, payload: bytes | None) -> bytes:
        if payload is None:
            raise DeviceError(f"{self.port}: the unit sent no response payload")
        return payload

    def query(self, cmd: P.Cmd, *, timeout_s: float | None = None) -> bytes:
        """Send a query command and return its response payload."""
        spec = P.COMMANDS[int(cmd)]
        return self._need(self.request(P.encode(cmd), spec.response, timeout_s=timeout_s))

    # -- the protocol --

    def initialise(self) -> UnitConfig:
        """Stop any stream, read versions, chip set, inquiry, name and calibration; switch the
        CRC on where the firmware has it."""
        self.open()
        self._stop_quietly()
        fw = P.FirmwareVersion.from_payload(self.query(P.Cmd.GET_FW_VERSION))
        hw = 3
        try:
            hw = P.parse_u8(self.query(P.Cmd.GET_HW_VERSION, timeout_s=1.0))
        except DeviceTimeout:
            logger.info("%s: no hardware version answer; assuming Shimmer3", self.port)
        card = b""
        try:
            payload = self._need(
                self.request(
                    P.encode(P.Cmd.GET_DAUGHTER_CARD_ID, (3, 0)),
                    P.Resp.DAUGHTER_CARD_ID,
                    timeout_s=1.0,
                )
            )
            card = payload[1:4]
        except DeviceTimeout:
            logger.info("%s: no daughter-card answer; assuming the LSM303AH board", self.port)
        name = ""
        if fw.knows(P.Cmd.GET_NAME):
            try:
                name = P.parse_string(self.query(P.Cmd.GET_NAME, timeout_s=1.0))
            except DeviceError as exc:
                if isinstance(exc, StopRequested):
                    raise
                name = ""
        config = UnitConfig(
            name=name or f"Shimmer@{self.port}",
            firmware=fw,
            hardware_id=hw,
            daughter_card=card,
            chipset=chipset_from_daughter_card(card, hw) if card else "lsm303ah",
        )
        config = self._read_layout(config)
        self._set_config(config)
        self._enable_crc()
        assert self.config is not None
        return self.config

    def _read_layout(self, config: UnitConfig) -> UnitConfig:
        inq = P.parse_inquiry(self.query(P.Cmd.INQUIRY))
        if {0x07, 0x08, 0x09} <= set(inq.channel_ids):
            # the magnetometer's channel order tells the chip set (DLHC: X, Z, Y)
            config = replace(config, chipset=_infer_chipset(inq.channel_ids))
        config = replace(
            config,
            divider=inq.divider,
            channel_ids=inq.channel_ids,
            sensors=_sensors_from_channels(inq.channel_ids),
        ).with_config_bytes(inq.config)
        payload = self.query(P.Cmd.GET_ALL_CALIBRATION)
        cals = parse_all_calibration(payload, chipset=config.chipset, ranges=config.ranges)
        return replace(config, calibration={s: cals[s] for s in SENSORS})

    def _set_config(self, config: UnitConfig) -> None:
        self.config = config
        info = config.device_info(self.label, self.placement, self.side)
        self._record(self.link.configure(info, self.crc_bytes, self._wall_ns()))

    def _enable_crc(self) -> None:
        """Switch the firmware's CRC on (LogAndStream ≥ 0.13.7; reset by the unit on every
        disconnect) and check that the unit answers with it; else go on without."""
        want = self.settings.crc_bytes
        assert self.config is not None
        if not want or not self.config.firmware.knows(P.Cmd.SET_CRC):
            return
        # the unit answers this command already with the CRC (its reply goes out after the
        # switch); a lone ACK without one is accepted too
        self.crc_bytes = want
        self._set_config(self.config)
        try:
            self.request(P.encode(P.Cmd.SET_CRC, want), timeout_s=1.0)
            divider = P.parse_sampling_rate(self.query(P.Cmd.GET_SAMPLING_RATE, timeout_s=1.0))
        except DeviceTimeout:
            divider = -1
        if divider == self.config.divider:
            return
        logger.warning(
            "%s: the unit does not answer with the CRC it was asked for; going on without",
            self.label,
        )
        self.crc_bytes = 0
        self._set_config(self.config)
        try:
            self.request(P.encode(P.Cmd.SET_CRC, 0), timeout_s=1.0)
        except DeviceTimeout:
            logger.debug("%s: no ACK to switching the CRC off", self.port)

    def _stop_quietly(self) -> None:
        try:
            self.request(
                P.encode(P.Cmd.STOP_STREAMING),
                timeout_s=min(1.0, self.settings.command_timeout_s),
            )
        except DeviceTimeout:
            logger.debug("%s: no ACK to stop streaming", self.port)
        except (LinkLost, StopRequested):
            raise
        except DeviceError:
            # an FE inside a stream whose layout is not known yet looks like a NACK
            logger.debug("%s: spurious NACK while stopping a running stream", self.port)
        self.streaming = False
        self._drain()

    def _drain(self, *, quiet_s: float = 0.1, max_s: float = 2.0) -> None:
        """Read until the unit has been quiet for ``quiet_s`` (a stream that was running when
        we connected may still be arriving; an ``FF`` inside it is no ACK), then forget any
        half-decoded bytes and replies."""
        start = self._clock_ns()
        quiet_since = start
        while True:
            now = self._clock_ns()
            if now - quiet_since > quiet_s * 1e9 or now - start > max_s * 1e9:
                break
            if self._pump():
                quiet_since = self._clock_ns()
        self._record(self.link.discard(self._wall_ns()))
        self._replies.clear()

    def configure(
        self,
        *,
        rate_hz: float | None = None,
        sensors: int | None = None,
        ranges: Mapping[str, int] | None = None,
        rates: Mapping[str, int] | None = None,
    ) -> UnitConfig:
        """Set the sampling rate (achieved: 32768/divider, see ``config.sample_rate_hz``),
        the sensor bitmap, ranges (``accel_wr``, ``gyro``, ``mag``, ``gsr``, ``mpu_accel``)
        and internal sensor rates (``accel_wr`` ODR code, ``gyro`` MPU divider, ``mag``), then
        read the resulting layout and calibration back. Streaming is stopped first."""
        if self.config is None:
            self.initialise()
        if self.streaming:
            self.stop()
        if rate_hz is not None:
            try:
                divider = P.sampling_divider(rate_hz)
            except ValueError as exc:
                raise DeviceError(f"{self.port}: {exc}") from None
            self.request(P.encode(P.Cmd.SET_SAMPLING_RATE, divider))
        if sensors is not None:
            self.request(P.encode(P.Cmd.SET_SENSORS, sensors))
        for sensor, value in (ranges or {}).items():
            try:
                cmd = P.encode_set_range(sensor, value)
            except KeyError:
                raise DeviceError(
                    f"cannot set a range for {sensor!r}; use accel_wr, gyro, mag, gsr or mpu_accel"
                ) from None
            self.request(cmd)
        rate_cmds = {
            "accel_wr": P.Cmd.SET_WR_ACCEL_RATE,
            "gyro": P.Cmd.SET_MPU_RATE,
            "mag": P.Cmd.SET_MAG_RATE,
        }
        for sensor, value in (rates or {}).items():
            if sensor not in rate_cmds:
                raise DeviceError(f"cannot set a rate for {sensor!r}; use accel_wr, gyro or mag")
            self.request(P.encode(rate_cmds[sensor], value))
        assert self.config is not None
        config = self._read_layout(self.config)
        self._set_config(config)
        logger.info("%s: %.3f Hz (divider %d)", self.port, config.sample_rate_hz, config.divider)
        return config

    def configure_for_gait(self, *, rate_hz: float | None = None) -> UnitConfig:
        """The sensor setup for gait analysis: the wide-range accelerometer at ±16 g and the
        gyroscope at ±2000 deg/s beside the low-noise accelerometer (whose ±2 g clips at every
        heel strike), with their internal output rates at or above the sampling rate; the
        other sensors as they are."""
        config = self.config or self.initialise()
        rate = rate_hz if rate_hz is not None else config.sample_rate_hz
        sensors = config.sensors | P.Sensor.ACCEL_LN | P.Sensor.ACCEL_WR | P.Sensor.GYRO
        return self.configure(
            rate_hz=rate_hz,
            sensors=int(sensors),
            ranges={"accel_wr": GAIT_WR_RANGE[config.chipset], "gyro": GAIT_GYRO_RANGE},
            rates={
                "accel_wr": wr_accel_rate_code(config.chipset, rate),
                "gyro": mpu_rate_divider(rate),
            },
        )

    def read_calibration(self) -> dict[str, Calibration]:
        """The calibration the unit holds now for its configured ranges (``accel_ln``,
        ``gyro``, ``mag``, ``accel_wr``)."""
        config = self.config or self.initialise()
        payload = self.query(P.Cmd.GET_ALL_CALIBRATION)
        return parse_all_calibration(payload, chipset=config.chipset, ranges=config.ranges)

    def write_calibration(self, calibrations: Mapping[str, Calibration]) -> CalibrationChange:
        """Write new calibration blocks to the unit (for its configured ranges), read them
        back and use them from here on; returns the :class:`CalibrationChange` (also handed
        out by the next :meth:`read`). A stream is paused for the writing."""
        config = self.config or self.initialise()
        unknown = set(calibrations) - set(SENSORS)
        if unknown:
            raise DeviceError(
                f"cannot write a calibration for {', '.join(sorted(unknown))}; "
                f"use {', '.join(SENSORS)}"
            )
        was_streaming = self.streaming
        if was_streaming:
            self.stop()
        blocks = {s: c.to_bytes(sensor=s) for s, c in calibrations.items()}
        for sensor, block in blocks.items():
            self.request(P.encode_set_calibration(sensor, block))
        payload = self.query(P.Cmd.GET_ALL_CALIBRATION)
        order = list(SENSORS)
        for sensor, block in blocks.items():
            i = order.index(sensor)
            if payload[21 * i : 21 * (i + 1)] != block:
                raise DeviceError(
                    f"{self.port}: the unit did not keep the {sensor} calibration written to it; "
                    "check that its firmware accepts calibration over Bluetooth"
                )
        cals = parse_all_calibration(payload, chipset=config.chipset, ranges=config.ranges)
        self._set_config(replace(config, calibration={s: cals[s] for s in SENSORS}))
        change = CalibrationChange(
            device=self.label,
            t_s=self._last_t_s if self._last_t_s is not None else 0.0,
            calibration=bytes(payload),
            description="written to the unit: " + ", ".join(blocks),
            host_time_ns=self._wall_ns(),
        )
        self._pending.append(change)
        if was_streaming:
            self._resume("paused to write the calibration")
        return change

    def _resume(self, reason: str) -> None:
        """Start streaming again on the same link after a pause (a new timestamp segment)."""
        self._flush_held_back()
        self._record(self.link.resumed(self._wall_ns(), reason))
        self._open_gap(reason)
        self.start()

    def _open_gap(self, reason: str) -> None:
        """The samples stop here (all held-back ones decoded): the next block closes the gap."""
        t0 = self._last_t_s if self._last_t_s is not None else 0.0
        self._gap_open = (t0, self._last_seq, reason)

    def _restore(self, config: UnitConfig) -> None:
        """Write a whole configuration back (after a reconnection)."""
        self.request(P.encode(P.Cmd.SET_SAMPLING_RATE, config.divider))
        self.request(P.encode(P.Cmd.SET_SENSORS, config.sensors))
        self.request(P.encode(P.Cmd.SET_CONFIG_BYTES, config.config_bytes()))
        new = self._read_layout(replace(config))
        if new.inquiry_payload() != config.inquiry_payload():
            logger.warning("%s: configuration after reconnection differs", self.label)
        self._set_config(new)
        self._enable_crc()

    def start(self) -> None:
        """Start streaming."""
        if self.config is None:
            self.initialise()
        self.request(P.encode(P.Cmd.START_STREAMING))
        self.streaming = True
        now = self._clock_ns()
        self._last_data_ns = now
        if not self._last_sample_ns:
            self._last_sample_ns = now  # a unit that never streams is timed from its start
        # the first reading soon after the start, then one every battery_period_s
        s = self.settings
        self._last_battery_ns = now - int((s.battery_period_s - s.battery_first_s) * 1e9)

    def stop(self) -> None:
        """Stop streaming; samples received until the ACK are kept for :meth:`read`."""
        self.request(P.encode(P.Cmd.STOP_STREAMING), interruptible=False)
        self.streaming = False

    def request_battery(self) -> None:
        """Ask for the battery voltage; the answer updates :attr:`battery_mv`."""
        if self.config is not None and self.config.firmware.knows(P.Cmd.GET_BATTERY):
            self.request(P.encode(P.Cmd.GET_BATTERY))
            self._last_battery_ns = self._clock_ns()

    def read(self) -> list[SessionItem]:
        """Samples, gaps and calibration changes received since the last call (waits up to the
        read timeout).

        While streaming: requests the battery periodically; after a hang-up or a stall hands
        over what was received, then reconnects (blocking, up to ``reconnect_for_s``); raises
        :class:`DeviceError` when the unit is lost for good."""
        if self._lost is not None:
            (kind, why), self._lost = self._lost, None
            self._reconnect(kind, why)
            return self._take()
        if self._stop_event.is_set():
            return self._take()
        try:
            if self.streaming:
                self._gather()
            self._pump()
            if self.streaming:
                now = self._clock_ns()
                if now - self._last_data_ns > self.settings.stream_timeout_s * 1e9:
                    self._link_lost(
                        f"no data for {self.settings.stream_timeout_s:g} s while streaming "
                        "(the unit stalled)",
                        "stalled",
                    )
                elif now - self._last_battery_ns > self.settings.battery_period_s * 1e9:
                    self._battery_in_stream()
        except LinkLost as exc:
            if not self.streaming:
                raise
            self._link_lost(str(exc), "link lost")
        return self._take()

    def _gather(self) -> None:
        """Wait for the next point of a grid of ``gather_crc_s`` (CRC on) or, at high rates,
        ``gather_s``: at most that long after the last read (a stop ends the wait)."""
        s = self.settings
        if self.config is None:
            return
        gather = s.gather_s if self.config.sample_rate_hz >= s.gather_from_hz else 0.0
        if self.crc_bytes:
            gather = max(gather, s.gather_crc_s)
        if gather <= 0:
            return
        # the reads fall on one grid of the clock, the same for every unit of the process: two
        # units' blocks then reach the processing thread together, which handles them in one
        # wake instead of two. The read is at the last grid point up to a period (and a
        # sixteenth, for a wake a little early) after the one before: a period once on the grid
        period = int(gather * 1e9)
        due = (self._last_read_ns + period + period // 16) // period * period
        wait_ns = due - self._clock_ns()
        if wait_ns > 0:
            self._stop_event.wait(wait_ns / 1e9)
        self._last_read_ns = self._clock_ns()

    def _battery_in_stream(self) -> None:
        try:
            self.request_battery()
        except (LinkLost, StopRequested):
            raise
        except DeviceError as exc:
            # unanswered (or an FE among garbage taken for a NACK): asked again after a period;
            # a unit that went silent is reported as a stall, which names the real problem
            self._last_battery_ns = self._clock_ns()
            logger.info("%s: battery request failed: %s", self.port, exc)

    def _link_lost(self, why: str, kind: str) -> None:
        """The link is gone (hang-up) or silent (stall): decode what was held back, mark the
        gap, close the port; the next :meth:`read` reconnects (or raises, without
        reconnection)."""
        again = f"; reconnecting for up to {self.settings.reconnect_for_s:g} s"
        logger.warning("%s: %s%s", self.label, why, again if self.settings.reconnect else "")
        last = self._last_data_ns
        self._forget_link(why)
        self._last_data_ns = last
        self._open_gap(f"{kind}; {RECONNECTED}")
        if not self.settings.reconnect:
            self.streaming = False
            raise self._lost_for_good(
                f"{self.port}: {why}; reconnection is off. Check that the unit is on, charged "
                "and within range"
            )
        st = self.settings
        silent_s = (self._clock_ns() - self._last_sample_ns) / 1e9
        if kind == "stalled" and silent_s > st.stream_timeout_s + st.reconnect_for_s:
            # reconnections that succeed (the unit answers) but bring no data: lost as a unit
            # that does not answer is, after the reconnection time
            self.streaming = False
            raise self._lost_for_good(
                f"{self.port}: lost for good: the unit answers its commands but has sent no data "
                f"for {silent_s:.0f} s, through reconnections (more than {st.reconnect_for_s:g} "
                "s). Check the unit: its battery, or a logging mode that stops the stream"
            )
        self._lost = (kind, why)

    def _take(self) -> list[SessionItem]:
        out, self._pending = self._pending, []
        return out

    def _reconnect(self, kind: str, why: str = "") -> None:
        """Reopen the port with back-off for ``reconnect_for_s``, restore the configuration and
        resume streaming; a stop request ends the attempts at once."""
        assert self.config is not None
        config = self.config

        def resume(attempt: int) -> None:
            self._stop_quietly()
            self._restore(config)
            # the gap in the unit's own ticks: host time over the clock fit's rate (a real
            # unit's is 1 within ppm; an emulator's is its speed)
            rate = self.clock.host_per_sensor_s if self.clock.ready else 1.0
            host_s = (self._clock_ns() - self._last_data_ns) / 1e9
            elapsed_ticks = int(host_s / (rate if rate > 0 else 1.0) * P.CLOCK_HZ)
            self._record(self.link.reconnected(self._wall_ns(), elapsed_ticks, kind))
            self.start()
            self.reconnects += 1
            logger.warning(
                "%s: reconnected to %s after %.1f s (attempt %d); the samples in between are "
                "lost (counted once the unit streams again)",
                self.label,
                self.port,
                host_s,
                attempt,
            )

        try:
            if not self._retry(resume, why):
                self.streaming = False
        except DeviceError:
            self.streaming = False
            raise

    def set_up(self, steps: Callable[[], T], *, again: Callable[[], T] | None = None) -> T:
        """Run the unit's setup ``steps`` (initialise, configure, start); when the link drops
        meanwhile (the unit went out of range or was switched off while being set up), reopen
        the port with back-off for ``reconnect_for_s`` and run them again from the start (or
        ``again``: the steps of a setup from the start, when ``steps`` are its last ones).

        A port that cannot be opened or a unit that does not answer in the first attempt fails
        at once (a wrong port or a unit that is off); a stop request raises
        :class:`StopRequested`."""
        try:
            return steps()
        except LinkLost as exc:
            if not self.settings.reconnect:
                raise
            why = str(exc)
        logger.warning(
            "%s: %s while setting the unit up; reconnecting for up to %g s",
            self.label,
            why,
            self.settings.reconnect_for_s,
        )
        self._forget_link(why)
        result: list[T] = []
        redo = again or steps
        if not self._retry(lambda _attempt: result.append(redo()), why):
            raise StopRequested(f"{self.port}: stopped while reconnecting to set the unit up")
        logger.warning("%s: reconnected to %s; the unit is set up", self.label, self.port)
        return result[0]

    def _forget_link(self, why: str) -> None:
        """The link dropped: decode what was held back, close the port, and expect the unit's
        CRC off."""
        items, event = self.link.lost(self._wall_ns(), why)
        self._record(event)
        self._take_items(items, None)
        self._replies.clear()
        self._close_transport()
        self._crc_off()

    def _crc_off(self) -> None:
        """A unit switches its CRC off when the link drops (replies with one still decode)."""
        if self.crc_bytes:
            self.crc_bytes = 0
            if self.config is not None:
                self._set_config(self.config)

    def _retry(self, attempt: Callable[[int], object], why: str) -> bool:
        """Reopen the port and run ``attempt`` (given its number) with back-off until it
        succeeds (True) or a stop is requested (False), for ``reconnect_for_s``; then the unit
        is lost for good (:class:`DeviceError` naming the cause and the last attempt's
        error). :attr:`reconnecting` is true meanwhile."""
        self.reconnecting = True
        try:
            return self._attempts(attempt, why)
        finally:
            self.reconnecting = False

    def _attempts(self, attempt: Callable[[int], object], why: str) -> bool:
        s = self.settings
        deadline = self._clock_ns() + int(s.reconnect_for_s * 1e9)
        delay = s.backoff_initial_s
        attempts = 0
        last_error: Exception | None = None
        while True:
            if self._stop_event.wait(max(0.0, min(delay, (deadline - self._clock_ns()) / 1e9))):
                return False
            attempts += 1
            try:
                self.open()
                self._replies.clear()
                attempt(attempts)
                return True
            except StopRequested:
                self._close_transport()
                return False
            except DeviceError as exc:
                last_error = exc
                logger.info("%s: reconnection attempt %d failed: %s", self.port, attempts, exc)
                self._close_transport()
                self._crc_off()
            if self._clock_ns() >= deadline:
                break
            delay = min(delay * 2, s.backoff_max_s)
        # the loss was warned about when it happened: here its cause and the last attempt's,
        # each in its first clause (the full texts are in the log with -v)
        cause = why.split(" lost: ", 1)[-1] if why else ""
        last = str(last_error).split("; ", 1)[0] if last_error is not None else "none"
        message = (
            f"{self.port}: link lost for good{f' ({cause})' if cause else ''}: no answer in "
            f"{s.reconnect_for_s:g} s of reconnection attempts ({attempts}; the last: {last}). "
            "Check that the unit is switched on and charged, within range, and still paired "
            "(rfcomm bind)"
        )
        raise self._lost_for_good(message)

    def _lost_for_good(self, message: str) -> UnitLost:
        """The error that ends the session, also put in the recording (a ``lost`` link event
        whose reason begins with :data:`LOST_FOR_GOOD`): its replay says the unit was lost, as
        the run did."""
        self._record(LinkEvent(self.label, self._wall_ns(), "lost", reason=LOST_FOR_GOOD + message))
        return UnitLost(message)

    def _close_transport(self) -> None:
        if self.transport is not None:
            self.transport.close()
            self.transport = None
