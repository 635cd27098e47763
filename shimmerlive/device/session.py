"""A synchronous session with one Shimmer3: initialise, configure, stream, reconnect.

:class:`DeviceSession` runs on one thread (the acquisition thread): every call blocks until
the unit answered or a timeout passed. Data received while waiting for an answer is kept and
returned by the next :meth:`DeviceSession.read`, so nothing received is lost.

On link loss while streaming, :meth:`DeviceSession.read` reconnects with exponential back-off,
restores the configuration (rate, sensors, ranges), resumes streaming and returns a
:class:`~shimmerlive.records.LinkGap` before the first samples after the gap. A stall (the link
stays up but no data arrives) raises :class:`~shimmerlive.errors.DeviceTimeout`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from shimmerlive.device import protocol as P
from shimmerlive.device.calibration import SENSORS, parse_all_calibration
from shimmerlive.device.transport import LinkLost, SerialTransport
from shimmerlive.device.unit import (
    StreamDecoder,
    UnitConfig,
    _infer_chipset,
    _sensors_from_channels,
)
from shimmerlive.errors import DeviceError, DeviceTimeout
from shimmerlive.records import DeviceInfo, LinkGap, RawChunk, SampleBlock

logger = logging.getLogger(__name__)

SessionItem = SampleBlock | LinkGap


class Transport(Protocol):
    """What the session needs from a transport (see :class:`SerialTransport`)."""

    port: str

    def open(self) -> None: ...
    def close(self) -> None: ...
    def write(self, data: bytes) -> None: ...
    def read(self, max_bytes: int = 65536) -> bytes: ...


@dataclass(frozen=True, slots=True)
class SessionSettings:
    """Timeouts and reconnection policy of a :class:`DeviceSession`."""

    command_timeout_s: float = 2.0
    stream_timeout_s: float = 3.0  # no data while streaming for this long → DeviceTimeout
    reconnect: bool = True
    reconnect_attempts: int = 8
    backoff_initial_s: float = 0.25
    backoff_max_s: float = 4.0
    battery_period_s: float = 60.0
    battery_first_s: float = 1.0  # the first battery request after streaming starts
    read_timeout_s: float = 0.05
    settle_s: float = 0.25  # a quiet line while awaiting a reply: decode what is pending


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


class DeviceSession:
    """A Shimmer3 on a serial port (or an emulator's pty).

    Parameters
    ----------
    port
        Serial port name (``/dev/rfcomm0``, ``COM5``, a pty symlink).
    label
        Session-local device label (``"right"``), used in records.
    raw_sink
        Called with every :class:`RawChunk` sent or received (for the recorder); called on the
        session's thread, must not block.
    transport_factory
        Builds the transport for a port (tests may pass fakes).
    """

    def __init__(
        self,
        port: str,
        *,
        label: str = "device",
        settings: SessionSettings | None = None,
        raw_sink: Callable[[RawChunk], None] | None = None,
        transport_factory: Callable[[str], Transport] | None = None,
        placement: str = "",
        side: str = "",
        clock_ns: Callable[[], int] = time.monotonic_ns,
        wall_ns: Callable[[], int] = time.time_ns,
        sleep: Callable[[float], None] = time.sleep,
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
        self._sleep = sleep
        self.transport: Transport | None = None
        self.decoder = P.Decoder(streaming=True)
        self.stream: StreamDecoder | None = None
        self.config: UnitConfig | None = None
        self.streaming = False
        self.reconnects = 0
        self.gaps: list[LinkGap] = []
        self._pending: list[SessionItem] = []
        self._replies: list[P.Ack | P.Nack | P.Response] = []
        self._last_data_ns = 0
        self._last_battery_ns = 0
        self._last_t_s: float | None = None
        self._last_seq = -1
        self._gap_open: tuple[float, int, int] | None = None  # (t_s, seq, host ns at loss)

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
                self.request(P.encode_stop_streaming(), timeout_s=0.5)
                self.streaming = False
            except DeviceError:
                logger.debug("stop on close failed", exc_info=True)
        self.transport.close()
        self.transport = None

    @property
    def battery_mv(self) -> float | None:
        return self.stream.battery_mv if self.stream else None

    @property
    def lost_samples(self) -> int:
        return self.decoder.lost_packets

    def device_info(self) -> DeviceInfo:
        if self.config is None:
            raise DeviceError(f"{self.port}: the unit has not been initialised")
        return self.config.device_info(self.label, self.placement, self.side)

    # -- low level --

    def _t(self) -> Transport:
        if self.transport is None:
            raise LinkLost(f"serial port {self.port} is not open")
        return self.transport

    def _send(self, data: bytes) -> None:
        self.decoder.expect_command(data)
        if self.raw_sink:
            self.raw_sink(RawChunk(self.label, self._wall_ns(), bytes(data), "tx"))
        self._t().write(data)

    def _pump(self) -> bool:
        """Read once (up to the read timeout) and decode; True when bytes arrived."""
        data = self._t().read()
        if not data:
            return False
        if self.raw_sink:
            self.raw_sink(RawChunk(self.label, self._wall_ns(), data, "rx"))
        self._decode(data)
        return True

    def _decode(self, data: bytes) -> None:
        if self.stream is not None:
            items = self.stream.feed_items(data)
        else:
            items = list(self.decoder.feed(data))  # type: ignore[arg-type]
        for item in items:
            if isinstance(item, SampleBlock):
                self._on_block(item)
            elif isinstance(item, P.DataPackets):
                continue  # data before the layout is known cannot be decoded
            elif isinstance(item, P.Response) and item.in_stream and item.code == P.Resp.STATUS:
                self._replies.append(item)
            else:
                self._replies.append(item)

    def _settle(self) -> None:
        """The line went quiet while a reply is awaited: decode the bytes the framing holds
        back for look-ahead (a reply can sit behind a data-packet candidate that waits for
        its successor, e.g. after a corrupted byte), discarding what fits nothing."""
        if self.stream is not None:
            items: list[object] = list(self.stream.flush_items())
        else:
            items = list(self.decoder.flush())
        for item in items:
            if isinstance(item, SampleBlock):
                self._on_block(item)
            elif isinstance(item, (P.Ack, P.Nack, P.Response)):
                self._replies.append(item)

    def _on_block(self, block: SampleBlock) -> None:
        self._last_data_ns = self._clock_ns()
        if self._gap_open is not None:
            t0, seq0, _ = self._gap_open
            gap = LinkGap(
                device=self.label,
                start_s=t0,
                end_s=float(block.t_s[0]),
                lost_samples=int(block.seq[0]) - seq0 - 1,
                reason="link lost; reconnected",
            )
            self._gap_open = None
            self.gaps.append(gap)
            self._pending.append(gap)
        else:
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
                    "packets lost",
                )
                self._pending.append(gap)
        self._pending.append(block)
        self._last_t_s = float(block.t_s[-1])
        self._last_seq = int(block.seq[-1])

    def request(
        self, command: bytes, response: int | None = None, *, timeout_s: float | None = None
    ) -> bytes | None:
        """Send ``command``, wait for its ACK (and the ``response`` code's payload).

        Raises :class:`DeviceTimeout` when nothing comes in time and :class:`DeviceError`
        when the unit refuses (``FE``)."""
        timeout = self.settings.command_timeout_s if timeout_s is None else timeout_s
        self._replies.clear()
        self._send(command)
        deadline = self._clock_ns() + int(timeout * 1e9)
        quiet_since = self._clock_ns()
        acked = False
        while True:
            while self._replies:
                item = self._replies.pop(0)
                if isinstance(item, P.Nack):
                    raise DeviceError(
                        f"{self.port}: the unit refused command 0x{command[0]:02X}; "
                        "stop streaming before changing settings"
                    )
                if isinstance(item, P.Ack):
                    acked = True
                    if response is None:
                        return None
                elif isinstance(item, P.Response) and item.code == response and acked:
                    return item.payload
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

    # -- the protocol --

    def initialise(self) -> UnitConfig:
        """Stop any stream, read versions, chip set, inquiry, name and calibration."""
        self.open()
        self._stop_quietly()
        fw = P.FirmwareVersion.from_payload(
            self._need(self.request(P.encode_get_fw_version(), P.Resp.FW_VERSION))
        )
        hw = 3
        try:
            hw = P.parse_u8(
                self._need(
                    self.request(P.encode_get_hw_version(), P.Resp.HW_VERSION, timeout_s=1.0)
                )
            )
        except DeviceTimeout:
            logger.info("%s: no hardware version answer; assuming Shimmer3", self.port)
        card = b""
        try:
            payload = self._need(
                self.request(
                    P.encode_get_daughter_card_id(3, 0), P.Resp.DAUGHTER_CARD_ID, timeout_s=1.0
                )
            )
            card = payload[1:4]
        except DeviceTimeout:
            logger.info("%s: no daughter-card answer; assuming the LSM303AH board", self.port)
        name = ""
        if fw.ident == 3:
            try:
                name = P.parse_string(
                    self._need(self.request(P.encode_get_name(), P.Resp.NAME, timeout_s=1.0))
                )
            except DeviceError:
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
        return config

    def _need(self, payload: bytes | None) -> bytes:
        if payload is None:
            raise DeviceError(f"{self.port}: the unit sent no response payload")
        return payload

    def _read_layout(self, config: UnitConfig) -> UnitConfig:
        inq = P.parse_inquiry(self._need(self.request(P.encode_inquiry(), P.Resp.INQUIRY)))
        if {0x07, 0x08, 0x09} <= set(inq.channel_ids):
            # the magnetometer's channel order tells the chip set (DLHC: X, Z, Y)
            config = replace(config, chipset=_infer_chipset(inq.channel_ids))
        config = replace(
            config,
            divider=inq.divider,
            channel_ids=inq.channel_ids,
            sensors=_sensors_from_channels(inq.channel_ids),
        ).with_config_bytes(inq.config)
        payload = self._need(self.request(P.encode_get_all_calibration(), P.Resp.ALL_CALIBRATION))
        cals = parse_all_calibration(payload, chipset=config.chipset, ranges=config.ranges)
        return replace(config, calibration={s: cals[s] for s in SENSORS})

    def _set_config(self, config: UnitConfig) -> None:
        self.config = config
        info = config.device_info(self.label, self.placement, self.side)
        if self.stream is None:
            self.stream = StreamDecoder(info, decoder=self.decoder)
        else:
            self.stream.reconfigure(info)

    def _stop_quietly(self) -> None:
        try:
            self.request(
                P.encode_stop_streaming(), timeout_s=min(1.0, self.settings.command_timeout_s)
            )
        except DeviceTimeout:
            logger.debug("%s: no ACK to stop streaming", self.port)
        except LinkLost:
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
        self.decoder.reset_buffer()
        self._replies.clear()

    def configure(
        self,
        *,
        rate_hz: float | None = None,
        sensors: int | None = None,
        ranges: Mapping[str, int] | None = None,
    ) -> UnitConfig:
        """Set the sampling rate (achieved: 32768/divider, see ``config.sample_rate_hz``),
        the sensor bitmap and ranges (``accel_wr``, ``gyro``, ``mag``, ``gsr``), then read the
        resulting layout and calibration back. Streaming is stopped first."""
        if self.config is None:
            self.initialise()
        if self.streaming:
            self.stop()
        if rate_hz is not None:
            try:
                divider = P.sampling_divider(rate_hz)
            except ValueError as exc:
                raise DeviceError(f"{self.port}: {exc}") from None
            self.request(P.encode_set_sampling_rate(divider))
        if sensors is not None:
            self.request(P.encode_set_sensors(sensors))
        for sensor, value in (ranges or {}).items():
            try:
                cmd = P.encode_set_range(sensor, value)
            except KeyError:
                raise DeviceError(
                    f"cannot set a range for {sensor!r}; use accel_wr, gyro, mag or gsr"
                ) from None
            self.request(cmd)
        assert self.config is not None
        config = self._read_layout(self.config)
        self._set_config(config)
        logger.info("%s: %.3f Hz (divider %d)", self.port, config.sample_rate_hz, config.divider)
        return config

    def _restore(self, config: UnitConfig) -> None:
        """Write a whole configuration back (after a reconnection)."""
        self.request(P.encode_set_sampling_rate(config.divider))
        self.request(P.encode_set_sensors(config.sensors))
        self.request(P.encode_set_config_bytes(config.config_bytes()))
        new = self._read_layout(replace(config))
        if new.inquiry_payload() != config.inquiry_payload():
            logger.warning("%s: configuration after reconnection differs", self.port)
        self._set_config(new)

    def start(self) -> None:
        """Start streaming."""
        if self.config is None:
            self.initialise()
        self.request(P.encode_start_streaming())
        self.streaming = True
        now = self._clock_ns()
        self._last_data_ns = now
        # the first reading soon after the start, then one every battery_period_s
        s = self.settings
        self._last_battery_ns = now - int((s.battery_period_s - s.battery_first_s) * 1e9)

    def stop(self) -> None:
        """Stop streaming; samples received until the ACK are kept for :meth:`read`."""
        self.request(P.encode_stop_streaming())
        self.streaming = False

    def request_battery(self) -> None:
        """Ask for the battery voltage; the answer updates :attr:`battery_mv`."""
        if self.config is not None and self.config.firmware.ident == 3:
            self.request(P.encode_get_battery())
            self._last_battery_ns = self._clock_ns()

    def read(self) -> list[SessionItem]:
        """Samples and gaps received since the last call (waits up to the read timeout).

        While streaming: requests the battery periodically, reconnects after link loss and
        raises :class:`DeviceTimeout` when the unit stays silent for ``stream_timeout_s``."""
        try:
            self._pump()
            if self.streaming:
                now = self._clock_ns()
                if now - self._last_data_ns > self.settings.stream_timeout_s * 1e9:
                    if self.stream is not None:  # a last packet waiting for its look-ahead
                        last = self._last_data_ns
                        for block in self.stream.flush():
                            self._on_block(block)
                        self._last_data_ns = last
                    out = self._take()
                    if out:
                        return out  # hand over what was received before raising
                    raise DeviceTimeout(
                        f"{self.port}: no data for {self.settings.stream_timeout_s:g} s while "
                        "streaming; the unit stalled (check its battery and range)"
                    )
                if now - self._last_battery_ns > self.settings.battery_period_s * 1e9:
                    try:
                        self.request_battery()
                    except LinkLost:
                        raise
                    except DeviceError as exc:
                        # unanswered (or an FE among garbage taken for a NACK): asked again
                        # after a period; a unit that went silent is reported by the stream
                        # timeout, which names the real problem
                        self._last_battery_ns = self._clock_ns()
                        logger.info("%s: battery request failed: %s", self.port, exc)
        except LinkLost as exc:
            if not (self.streaming and self.settings.reconnect):
                raise
            logger.warning("%s", exc)
            self._reconnect()
        return self._take()

    def _take(self) -> list[SessionItem]:
        out, self._pending = self._pending, []
        return out

    def _reconnect(self) -> None:
        """Reopen the port with back-off, restore the configuration and resume streaming."""
        assert self.config is not None
        config = self.config
        lost_ns = self._clock_ns()
        self._gap_open = (
            self._last_t_s if self._last_t_s is not None else 0.0,
            self._last_seq,
            lost_ns,
        )
        # what is left in the decoder belongs to the old link
        if self.stream is not None:
            for block in self.stream.flush():
                self._on_block_before_gap(block)
        if self.transport is not None:
            self.transport.close()
            self.transport = None
        delay = self.settings.backoff_initial_s
        last_error: Exception | None = None
        for attempt in range(1, self.settings.reconnect_attempts + 1):
            self._sleep(delay)
            try:
                self.open()
                self._replies.clear()
                self._stop_quietly()
                self._restore(config)
                elapsed_ticks = int((self._clock_ns() - self._last_data_ns) * P.CLOCK_HZ / 1e9)
                self.decoder.new_segment(elapsed_ticks=elapsed_ticks)
                self.start()
                self.reconnects += 1
                logger.info("%s: reconnected (attempt %d)", self.port, attempt)
                return
            except DeviceError as exc:
                last_error = exc
                logger.info("%s: reconnection attempt %d failed: %s", self.port, attempt, exc)
                if self.transport is not None:
                    self.transport.close()
                    self.transport = None
                delay = min(delay * 2, self.settings.backoff_max_s)
        self.streaming = False
        raise DeviceError(
            f"{self.port}: link lost for good after {self.settings.reconnect_attempts} "
            f"reconnection attempts ({last_error})"
        )

    def _on_block_before_gap(self, block: SampleBlock) -> None:
        gap, self._gap_open = self._gap_open, None
        self._on_block(block)
        if gap is not None:
            self._gap_open = (self._last_t_s or 0.0, self._last_seq, gap[2])
