"""Shimmer3 firmware behaviour, free of I/O: the unit the emulator serves.

Pure module. :class:`Firmware` takes host bytes and a device time (32768 Hz ticks) and returns
the bytes the unit sends; :meth:`Firmware.due` returns the data packets due by a device time.
:class:`Signals` holds the physical signals it streams (simulated, built in, or decoded from a
recording). :func:`session_handshake` gives the exact bytes of a session's initialisation.

Behaviour follows LogAndStream (v0.16 by default) or BtStream (v0.7), see docs/protocol.md:
ACK ``FF`` before every response; in-stream responses ``8A 71``/``8A 94``; the stop ACK is
appended to one last data packet on BtStream and sent between packets on LogAndStream;
setting commands while streaming are refused with ``FE`` on firmware v1.x, stop-apply-restart on
BtStream and applied at once on LogAndStream 0.x.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from shimmerlive.device import calibration as cal
from shimmerlive.device import protocol as P
from shimmerlive.device.calibration import Calibration
from shimmerlive.device.unit import StreamDecoder, UnitConfig, default_unit, raw_values
from shimmerlive.errors import DeviceError
from shimmerlive.records import DeviceInfo, SampleBlock

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Signals:
    """Physical sensor-frame signals at a constant rate: ``accel_ln``/``accel_wr`` (N, 3)
    m/s², ``gyro`` (N, 3) deg/s, ``mag`` (N, 3) gauss, ``battery`` (N,) mV (any may be absent)."""

    sample_rate_hz: float
    channels: Mapping[str, FloatArray]

    def __len__(self) -> int:
        for v in self.channels.values():
            return int(np.asarray(v).shape[0])
        return 0

    @classmethod
    def from_blocks(cls, sample_rate_hz: float, blocks: Sequence[SampleBlock]) -> Signals:
        """Calibrated signals from decoded sample blocks (of one device, same channels)."""
        blocks = [b for b in blocks if len(b)]
        if not blocks:
            raise DeviceError("the recording holds no samples of that device to stream")
        names = blocks[0].channels.keys()
        chans = {k: np.concatenate([b.channels[k] for b in blocks]) for k in names}
        return cls(sample_rate_hz, chans)

    @classmethod
    def from_recording(cls, info: DeviceInfo, data: bytes) -> Signals:
        """Calibrated signals decoded from raw rx bytes without CRC (re-encoding them with
        the recorded unit's configuration gives back the recorded raw values)."""
        dec = StreamDecoder(info)
        rate = info.sample_rate_hz or UnitConfig.from_device_info(info).sample_rate_hz
        return cls.from_blocks(rate, dec.feed(data) + dec.flush())


def builtin_signals(sample_rate_hz: float = 51.2, seconds: float = 120.0) -> Signals:
    """A simple built-in signal: gravity on the sensor's x axis with a 1 Hz "walking" swing,
    a steady field on the magnetometer and a slowly discharging battery."""
    n = round(seconds * sample_rate_hz)
    t = np.arange(n) / sample_rate_hz
    swing = np.sin(2 * np.pi * 1.0 * t)
    acc = np.stack([9.81 + 3.0 * swing, 1.5 * np.cos(2 * np.pi * t), 0.5 * swing], axis=1)
    gyro = np.stack([20 * swing, 150 * np.sin(2 * np.pi * t + 0.5), 10 * swing], axis=1)
    mag = np.tile([0.2, -0.1, 0.4], (n, 1))
    battery = 3900.0 - 0.1 * t
    return Signals(
        sample_rate_hz,
        {"accel_ln": acc, "accel_wr": acc.copy(), "gyro": gyro, "mag": mag, "battery": battery},
    )


def real_unit_952d() -> UnitConfig:
    """The configuration and calibration of a real unit ("Shimmer_952D", LogAndStream v0.11.0,
    LSM303AH board, 73.14 Hz, WR ±8 g) as published with pyshimmer's test data (the numbers only;
    docs/protocol.md)."""
    h = bytes.fromhex
    blocks = {
        "accel_ln": h("07FD081707F100530053005300640064000202FF9C"),
        "accel_wr": h("0020FFF3FF6601A101B101B10064FF9C00FF02009C"),
        "gyro": h("FF85FFE3FFDD1624169F17210064FE640003E7019F"),
        "mag": h("000000000000029B029B029B009C0064000000009C"),
    }
    cals = {s: Calibration.from_bytes(b, sensor=s) for s, b in blocks.items()}
    base = UnitConfig(
        name="Shimmer_952D",
        divider=448,
        firmware=P.FirmwareVersion(3, 0, 11, 0),
        chipset="lsm303ah",
    ).with_config_bytes(h("4D6C0D08"))
    return replace(base, calibration=cals)


UNIT_PRESETS: dict[str, Callable[[], UnitConfig]] = {
    "default": default_unit,
    "952d": real_unit_952d,
}


# --- firmware behaviour ------------------------------------------------------------------------


class Firmware:
    """Shimmer3 firmware behaviour without I/O.

    ``receive(data, now_ticks)`` takes host bytes and returns the bytes to send now;
    ``due(now_ticks)`` returns the data packets due by that device time. Device time is the
    32768 Hz clock (ticks); the RTC reads ``now_ticks + rtc_offset``.
    """

    def __init__(
        self,
        config: UnitConfig | None = None,
        signals: Signals | None = None,
        *,
        loop: bool = False,
        battery_mv: float = 3900.0,
    ) -> None:
        self.config = config or default_unit()
        self.boot_config = self.config
        self.signals = signals
        self.loop = loop
        self.battery_mv = battery_mv
        self.streaming = False
        self.commands = 0  # commands received (the emulator's hangup#N fault counts them)
        self.hang_up_at_command: int | None = None  # the command whose arrival drops the link
        self.hang_up_due = False
        self.logging = False
        self.docked = False
        self.led = False
        self.instream_ack = True
        self.crc_bytes = 0
        self.rtc_offset = 0
        self.rtc_set = False
        self.exp_id = ""
        self.bt_baud = 0
        self.finished = False  # the signal has ended (``loop`` off)
        self.samples_sent = 0
        self._buf = bytearray()
        self._next_tick: int | None = None
        self._origin_tick: int | None = None  # device time of the first sample ever streamed
        self._cal_store: dict[tuple[str, int], Calibration] = {}
        self._store_current()
        self._stop_after_packet = False

    # -- identity --

    @property
    def is_btstream(self) -> bool:
        return self.config.firmware.ident == 1

    @property
    def refuses_while_sensing(self) -> bool:
        """Firmware v1.x (log-and-stream-common) NACKs settings while sensing."""
        return self.config.firmware.ident == 3 and self.config.firmware.major >= 1

    def _store_current(self) -> None:
        rng = self.config.ranges
        for sensor in cal.SENSORS:
            self._cal_store[(sensor, rng.get(sensor, 0))] = self.config.calibration[sensor]

    def _with_ranges(self, new: UnitConfig) -> UnitConfig:
        """Load the stored (or default) calibration block of each sensor's current range."""
        cals = {}
        for sensor in cal.SENSORS:
            r = new.ranges.get(sensor, 0)
            stored = self._cal_store.get((sensor, r))
            cals[sensor] = stored or cal.default_calibration(sensor, r, chipset=new.chipset)
        return replace(new, calibration=cals)

    def status_byte(self) -> int:
        return P.encode_status(
            docked=self.docked,
            sensing=self.streaming or self.logging,
            rtc_set=self.rtc_set,
            logging=self.logging,
            streaming=self.streaming,
            sd_in=True,
            led=self.led,
        )

    def layout(self) -> P.PacketLayout:
        return self.config.layout(crc_bytes=self.crc_bytes)

    # -- host bytes --

    def receive(self, data: bytes, now_ticks: int) -> bytes:
        """Process host bytes; returns the bytes to send at once (ACKs, responses)."""
        self._buf += data
        out = bytearray()
        while self._buf:
            spec = P.COMMANDS.get(self._buf[0])
            if spec is None:
                logger.debug("emulator: ignoring unknown command byte 0x%02X", self._buf[0])
                del self._buf[0]
                continue
            n_args = spec.args
            if n_args is None:
                if len(self._buf) < 2:
                    break
                n_args = 1 + self._buf[1]
            if len(self._buf) < 1 + n_args:
                break
            args = bytes(self._buf[1 : 1 + n_args])
            del self._buf[: 1 + n_args]
            self.commands += 1
            if self.hang_up_at_command is not None and self.commands >= self.hang_up_at_command:
                # the link drops as this command arrives: it and what follows are never read
                self.hang_up_at_command = None
                self.hang_up_due = True
                self._buf.clear()
                break
            out += self._command(spec, args, now_ticks)
        return bytes(out)

    def _reply(self, response: bytes = b"", *, ack: int = P.ACK) -> bytes:
        """An ACK (or NACK) and the response after it, as one reply: with the CRC on, one CRC
        over all its bytes (the firmware's ``SendResponse``)."""
        return P.append_crc(bytes([ack]) + response, self.crc_bytes)

    def _command(self, spec: P.CommandSpec, args: bytes, now: int) -> bytes:
        C = P.Cmd
        code = spec.opcode
        fw = self.config.firmware
        if not fw.knows(code):
            return b""  # this firmware does not know the command
        if self.streaming and spec.setting:
            if self.refuses_while_sensing:
                return self._reply(ack=P.NACK)
            if self.is_btstream:
                # BtStream: stop streaming, apply, restart
                self._apply(code, args, now)
                self._next_tick = now + self.config.divider
                return self._reply()
        if code == C.START_STREAMING:
            if not self.streaming:
                self.streaming = True
                self._stop_after_packet = False
                self._next_tick = now + self.config.divider
            return self._reply()
        if code == C.STOP_STREAMING:
            if not self.streaming:
                return self._reply()
            if self.is_btstream:
                self._stop_after_packet = True  # the ACK goes out with the next data packet
                return b""
            self.streaming = False
            return self._reply()
        if spec.setting:
            self._apply(code, args, now)
            return self._reply()
        return self._query(code, args, now)

    def _apply(self, code: int, args: bytes, now: int) -> None:
        C = P.Cmd
        cfg = self.config
        if code == C.SET_SAMPLING_RATE:
            divider = struct.unpack("<H", args)[0]
            if divider:
                cfg = replace(cfg, divider=divider)
        elif code == C.SET_SENSORS:
            sensors = int.from_bytes(args, "little")
            cfg = replace(
                cfg, sensors=sensors, channel_ids=P.channels_for_sensors(sensors, cfg.chipset)
            )
        elif code == C.SET_CONFIG_BYTES:
            cfg = self._with_ranges(cfg.with_config_bytes(args))
        elif code == C.SET_WR_ACCEL_RANGE:
            cfg = self._with_ranges(replace(cfg, accel_wr_range=args[0] & 3))
        elif code == C.SET_GYRO_RANGE:
            cfg = self._with_ranges(replace(cfg, gyro_range=args[0] & 3))
        elif code == C.SET_MAG_GAIN:
            cfg = self._with_ranges(replace(cfg, mag_range=args[0] & 7))
        elif code == C.SET_GSR_RANGE:
            cfg = replace(cfg, gsr_range=args[0] & 7)
        elif code == C.SET_MAG_RATE:
            cfg = replace(cfg, mag_rate=args[0] & 7)
        elif code == C.SET_WR_ACCEL_RATE:
            cfg = replace(cfg, accel_wr_rate=args[0] & 0xF)
        elif code == C.SET_MPU_RATE:
            cfg = replace(cfg, mpu_rate_divider=args[0])
        elif code == C.SET_MPU_ACCEL_RANGE:
            cfg = replace(cfg, mpu_accel_range=args[0] & 3)
        elif code in P.CALIBRATION_SET_SENSOR:
            sensor = P.CALIBRATION_SET_SENSOR[code]
            try:
                c = Calibration.from_bytes(args, sensor=sensor)
            except DeviceError:
                c = cal.default_calibration(sensor, cfg.ranges.get(sensor, 0), chipset=cfg.chipset)
            self._cal_store[(sensor, cfg.ranges.get(sensor, 0))] = c
            cfg = replace(cfg, calibration={**cfg.calibration, sensor: c})
        elif code == C.RESET_DEFAULT_CONFIG:
            cfg = replace(
                UnitConfig(
                    chipset=cfg.chipset,
                    firmware=cfg.firmware,
                    hardware_id=cfg.hardware_id,
                    daughter_card=cfg.daughter_card,
                    name=cfg.name,
                )
            )
            cfg = self._with_ranges(cfg)
        elif code == C.RESET_DEFAULT_CALIBRATION:
            self._cal_store.clear()
            cfg = self._with_ranges(cfg)
        self.config = cfg

    def _query(self, code: int, args: bytes, now: int) -> bytes:
        C = P.Cmd
        R = P.Resp
        cfg = self.config
        simple: dict[int, tuple[int, bytes]] = {
            C.INQUIRY: (R.INQUIRY, cfg.inquiry_payload()),
            C.GET_SAMPLING_RATE: (R.SAMPLING_RATE, struct.pack("<H", cfg.divider)),
            C.GET_WR_ACCEL_RANGE: (R.WR_ACCEL_RANGE, bytes([cfg.accel_wr_range])),
            C.GET_CONFIG_BYTES: (R.CONFIG_BYTES, cfg.config_bytes()),
            C.GET_GSR_RANGE: (R.GSR_RANGE, bytes([cfg.gsr_range])),
            C.GET_SHIMMER_VERSION_DEPRECATED: (R.HW_VERSION, bytes([cfg.hardware_id])),
            C.GET_HW_VERSION: (R.HW_VERSION, bytes([cfg.hardware_id])),
            C.GET_ALL_CALIBRATION: (R.ALL_CALIBRATION, cfg.calibration_payload()),
            C.GET_FW_VERSION: (R.FW_VERSION, cfg.firmware.to_payload()),
            C.GET_BUFFER_SIZE: (R.BUFFER_SIZE, b"\x01"),
            C.GET_MAG_GAIN: (R.MAG_GAIN, bytes([cfg.mag_range])),
            C.GET_MAG_RATE: (R.MAG_RATE, bytes([cfg.mag_rate])),
            C.GET_WR_ACCEL_RATE: (R.WR_ACCEL_RATE, bytes([cfg.accel_wr_rate])),
            C.GET_GYRO_RANGE: (R.GYRO_RANGE, bytes([cfg.gyro_range])),
            C.GET_MPU_RATE: (R.MPU_RATE, bytes([cfg.mpu_rate_divider])),
            C.GET_MPU_ACCEL_RANGE: (R.MPU_ACCEL_RANGE, bytes([cfg.mpu_accel_range])),
            C.GET_BT_BAUD: (R.BT_BAUD, bytes([self.bt_baud])),
            C.GET_NAME: (R.NAME, P.encode_string_payload(cfg.name)),
            C.GET_EXP_ID: (R.EXP_ID, P.encode_string_payload(self.exp_id)),
            C.GET_RTC: (R.RTC, struct.pack("<Q", (now + self.rtc_offset) & (2**64 - 1))),
        }
        if code in simple:
            rcode, payload = simple[code]
            return self._reply(bytes([rcode]) + payload)
        if code in P.CALIBRATION_GET_SENSOR:
            sensor = P.CALIBRATION_GET_SENSOR[code]
            rcode = P.COMMAND_RESPONSE[code]
            return self._reply(bytes([rcode]) + cfg.calibration[sensor].to_bytes(sensor=sensor))
        if code == C.GET_DAUGHTER_CARD_ID:
            length, offset = args[0], args[1]
            mem = (cfg.daughter_card + bytes(256))[offset : offset + length]
            return self._reply(bytes([R.DAUGHTER_CARD_ID, len(mem)]) + mem)
        if code == C.GET_STATUS:
            return self._reply(bytes([P.INSTREAM, R.STATUS, self.status_byte()]))
        if code == C.GET_BATTERY:
            raw = int(np.clip(np.rint(cal.battery_raw(self.battery_mv)), 0, 4095))
            charger = 0x80 if self.docked else 0x40
            return self._reply(bytes([P.INSTREAM, R.BATTERY, raw & 0xFF, raw >> 8, charger]))
        if code == C.SET_NAME:
            self.config = replace(cfg, name=args[1:].decode("ascii", errors="replace"))
        elif code == C.SET_EXP_ID:
            self.exp_id = args[1:].decode("ascii", errors="replace")
        elif code == C.SET_RTC:
            self.rtc_offset = (struct.unpack("<Q", args)[0] - now) % (1 << 64)
            self.rtc_set = True
        elif code == C.START_LOGGING:
            self.logging = True
        elif code == C.STOP_LOGGING:
            self.logging = False
        elif code == C.TOGGLE_LED:
            self.led = not self.led
        elif code == C.SET_INSTREAM_ACK:
            self.instream_ack = bool(args[0])
        elif code == C.SET_BT_BAUD:
            self.bt_baud = args[0]
        elif code == C.SET_CRC:
            # set before the reply is sent: the ACK already carries the CRC (LogAndStream
            # ``ProcessCommand`` sets the mode, ``SendResponse`` answers later)
            self.crc_bytes = args[0] if args[0] in (0, 1, 2) else 0
        elif code not in (C.PING,):
            return b""
        return self._reply()

    def unsolicited_status(self) -> bytes:
        """The bytes of a pushed status update (dock/undock): ``[FF] 8A 71 s``."""
        msg = (bytes([P.ACK]) if self.instream_ack else b"") + bytes(
            [P.INSTREAM, P.Resp.STATUS, self.status_byte()]
        )
        return P.append_crc(msg, self.crc_bytes)

    def link_lost(self) -> None:
        """The Bluetooth link dropped: streaming stops, CRC and the ACK prefix are reset."""
        self.streaming = False
        self._stop_after_packet = False
        self.crc_bytes = 0
        self.instream_ack = True
        self._buf.clear()

    # -- data --

    def next_due_tick(self) -> int | None:
        return self._next_tick if self.streaming else None

    def due(
        self, now_ticks: int, *, limit: int = 4096
    ) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.int64], bytes]:
        """Packets due by ``now_ticks``: (rows, sample ticks, trailer bytes after them)."""
        empty = np.zeros((0, self.layout().size), dtype=np.uint8)
        if not self.streaming or self._next_tick is None:
            return empty, np.zeros(0, dtype=np.int64), b""
        div = self.config.divider
        if self._stop_after_packet:
            n = 1
        else:
            n = 0 if now_ticks < self._next_tick else 1 + (now_ticks - self._next_tick) // div
            n = min(n, limit)
        if n == 0:
            return empty, np.zeros(0, dtype=np.int64), b""
        ticks = self._next_tick + div * np.arange(n, dtype=np.int64)
        if self._origin_tick is None:
            self._origin_tick = int(ticks[0])
        chans, n_ok = self._signal_at(ticks)
        ticks = ticks[:n_ok]
        trailer = b""
        if n_ok < n:
            self.finished = True
            self.streaming = False
        rows = self._encode(ticks, chans)
        self.samples_sent += int(ticks.shape[0])
        self._next_tick = int(ticks[-1]) + div if n_ok else self._next_tick
        if self._stop_after_packet:
            self._stop_after_packet = False
            self.streaming = False
            trailer = bytes([P.ACK])
        return rows, ticks, trailer

    def _signal_at(self, ticks: npt.NDArray[np.int64]) -> tuple[dict[str, FloatArray], int]:
        n = ticks.shape[0]
        if self.signals is None or len(self.signals) == 0:
            return {}, n
        assert self._origin_tick is not None
        t = (ticks - self._origin_tick) / P.CLOCK_HZ
        idx = np.rint(t * self.signals.sample_rate_hz).astype(np.int64)
        total = len(self.signals)
        if self.loop:
            idx %= total
            n_ok = n
        else:
            n_ok = int(np.searchsorted(idx, total))
            idx = idx[:n_ok]
        out = {k: np.asarray(v)[idx] for k, v in self.signals.channels.items()}
        if "battery" in self.signals.channels and n_ok:
            self.battery_mv = float(out["battery"][-1])
        return out, n_ok

    def _encode(
        self, ticks: npt.NDArray[np.int64], chans: Mapping[str, FloatArray]
    ) -> npt.NDArray[np.uint8]:
        layout = self.layout()
        # the packets carry the clock's low 2 or 3 bytes: the offset's low 32 bits give them
        # exactly (a set-RTC of 2⁶⁴ − 1 overflowed the int64 ticks and stopped the emulator)
        rtc = ticks + (self.rtc_offset % (1 << 32))
        raw = raw_values(
            self.config,
            {
                **chans,
                **(
                    {}
                    if "battery" in chans
                    else {"battery": np.full(ticks.shape[0], self.battery_mv)}
                ),
            },
            ticks.shape[0],
        )
        data = layout.encode(rtc, raw)
        return np.frombuffer(data, dtype=np.uint8).reshape(ticks.shape[0], layout.size)


def session_handshake(
    config: UnitConfig, *, start: bool = True, crc_bytes: int = 0
) -> list[tuple[str, bytes]]:
    """The exchange of ``DeviceSession.initialise()`` (and ``start()``) with a unit of this
    configuration, as ``("tx" | "rx", bytes)`` pairs in order.

    ``crc_bytes`` is the session's ``SessionSettings.crc_bytes``; the default 0 is a session
    that keeps the CRC off (whose data packets carry none). A recording made from simulated
    data can begin with these bytes, so that its raw channel is what a live session with the
    unit would have recorded (the data packets follow).
    """
    fw = Firmware(config)
    C = P.Cmd
    commands = [
        P.encode(C.STOP_STREAMING),
        P.encode(C.GET_FW_VERSION),
        P.encode(C.GET_HW_VERSION),
        P.encode(C.GET_DAUGHTER_CARD_ID, (3, 0)),
    ]
    if config.firmware.knows(C.GET_NAME):
        commands.append(P.encode(C.GET_NAME))
    commands += [P.encode(C.INQUIRY), P.encode(C.GET_ALL_CALIBRATION)]
    if crc_bytes and config.firmware.knows(C.SET_CRC):
        commands += [P.encode(C.SET_CRC, crc_bytes), P.encode(C.GET_SAMPLING_RATE)]
    if start:
        commands.append(P.encode(C.START_STREAMING))
    out: list[tuple[str, bytes]] = []
    for cmd in commands:
        out.append(("tx", cmd))
        out.append(("rx", fw.receive(cmd, 0)))
    return out
