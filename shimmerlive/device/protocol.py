"""The Shimmer3 Bluetooth command set: one command table, the request encoder and payloads.

Pure codec: no I/O, no threads, no clock.

* :class:`Cmd` / :class:`Resp` — command and response codes by name;
* :data:`COMMANDS` — one :class:`CommandSpec` per command: its arguments and their encoder, the
  response it produces (and that response's payload length), which firmware knows it, whether
  it changes the configuration. Everything else about commands (:func:`encode`,
  :func:`iter_commands`, the emulator's dispatch, the decoder's expectations) derives from it;
* :func:`encode` — the bytes of a request; :func:`sampling_divider` for a rate;
* :class:`FirmwareVersion`, :func:`parse_inquiry` and the other ``parse_*`` functions for
  response payloads, ``encode_*_payload`` for the unit's side (the emulator).

The data packets (sensor bitmap, channel table, :class:`PacketLayout`, CRC) are in
:mod:`shimmerlive.device.layout` and re-exported here; the framing decoder is
:mod:`shimmerlive.device.framing`.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any, Literal

from shimmerlive.device.layout import (
    CHANNEL_IDS,
    CHANNELS,
    IMU_SENSORS,
    ChannelSpec,
    PacketLayout,
    Sensor,
    append_crc,
    channel_spec,
    channels_for_sensors,
    crc16,
)
from shimmerlive.errors import ProtocolError

CLOCK_HZ = 32768
ACK = 0xFF
NACK = 0xFE
DATA_PACKET = 0x00
INSTREAM = 0x8A

BTSTREAM_ID, SDLOG_ID, LOGANDSTREAM_ID = 1, 2, 3
FIRMWARE_NAMES = {BTSTREAM_ID: "BtStream", SDLOG_ID: "SDLog", LOGANDSTREAM_ID: "LogAndStream"}


class Cmd(IntEnum):
    """Host → device command codes (Shimmer3, BtStream/LogAndStream)."""

    INQUIRY = 0x01
    GET_SAMPLING_RATE = 0x03
    SET_SAMPLING_RATE = 0x05
    TOGGLE_LED = 0x06
    START_STREAMING = 0x07
    SET_SENSORS = 0x08
    SET_WR_ACCEL_RANGE = 0x09
    GET_WR_ACCEL_RANGE = 0x0B
    SET_CONFIG_BYTES = 0x0E
    GET_CONFIG_BYTES = 0x10
    SET_LN_ACCEL_CALIBRATION = 0x11
    GET_LN_ACCEL_CALIBRATION = 0x13
    SET_GYRO_CALIBRATION = 0x14
    GET_GYRO_CALIBRATION = 0x16
    SET_MAG_CALIBRATION = 0x17
    GET_MAG_CALIBRATION = 0x19
    SET_WR_ACCEL_CALIBRATION = 0x1A
    GET_WR_ACCEL_CALIBRATION = 0x1C
    STOP_STREAMING = 0x20
    SET_GSR_RANGE = 0x21
    GET_GSR_RANGE = 0x23
    GET_SHIMMER_VERSION_DEPRECATED = 0x24
    GET_ALL_CALIBRATION = 0x2C
    GET_FW_VERSION = 0x2E
    GET_BUFFER_SIZE = 0x36
    SET_MAG_GAIN = 0x37
    GET_MAG_GAIN = 0x39
    SET_MAG_RATE = 0x3A
    GET_MAG_RATE = 0x3C
    GET_HW_VERSION = 0x3F
    SET_WR_ACCEL_RATE = 0x40
    GET_WR_ACCEL_RATE = 0x42
    SET_GYRO_RANGE = 0x49
    GET_GYRO_RANGE = 0x4B
    SET_MPU_RATE = 0x4C
    GET_MPU_RATE = 0x4E
    SET_MPU_ACCEL_RANGE = 0x4F
    GET_MPU_ACCEL_RANGE = 0x51
    RESET_DEFAULT_CONFIG = 0x5A
    RESET_DEFAULT_CALIBRATION = 0x5B
    GET_DAUGHTER_CARD_ID = 0x66
    SET_BT_BAUD = 0x6A
    GET_BT_BAUD = 0x6C
    GET_STATUS = 0x72
    SET_NAME = 0x79
    GET_NAME = 0x7B
    SET_EXP_ID = 0x7C
    GET_EXP_ID = 0x7E
    SET_CRC = 0x8B
    SET_RTC = 0x8F
    GET_RTC = 0x91
    START_LOGGING = 0x92
    STOP_LOGGING = 0x93
    GET_BATTERY = 0x95
    PING = 0x96
    SET_INSTREAM_ACK = 0xA3


class Resp(IntEnum):
    """Device → host response codes (after the ``FF`` ACK)."""

    INQUIRY = 0x02
    SAMPLING_RATE = 0x04
    WR_ACCEL_RANGE = 0x0A
    CONFIG_BYTES = 0x0F
    LN_ACCEL_CALIBRATION = 0x12
    GYRO_CALIBRATION = 0x15
    MAG_CALIBRATION = 0x18
    WR_ACCEL_CALIBRATION = 0x1B
    GSR_RANGE = 0x22
    HW_VERSION = 0x25
    ALL_CALIBRATION = 0x2D
    FW_VERSION = 0x2F
    BUFFER_SIZE = 0x35
    MAG_GAIN = 0x38
    MAG_RATE = 0x3B
    WR_ACCEL_RATE = 0x41
    GYRO_RANGE = 0x4A
    MPU_RATE = 0x4D
    MPU_ACCEL_RANGE = 0x50
    DAUGHTER_CARD_ID = 0x65
    BT_BAUD = 0x6B
    STATUS = 0x71
    NAME = 0x7A
    EXP_ID = 0x7D
    RTC = 0x90
    BATTERY = 0x94


# --- argument encoders -------------------------------------------------------------------------


def _u8(value: Any) -> bytes:
    v = int(value)
    if not 0 <= v <= 0xFF:
        raise ValueError(f"argument {v} does not fit in one byte")
    return bytes([v])


def _u16(value: Any) -> bytes:
    v = int(value)
    if not 0 <= v <= 0xFFFF:
        raise ValueError(f"argument {v} does not fit in 16 bits")
    return struct.pack("<H", v)


def _u24(value: Any) -> bytes:
    v = int(value)
    if not 0 <= v < 1 << 24:
        raise ValueError(f"argument {v} does not fit in 24 bits")
    return v.to_bytes(3, "little")


def _u64(value: Any) -> bytes:
    return struct.pack("<Q", int(value) & (2**64 - 1))


def _raw(value: Any) -> bytes:
    if isinstance(value, int):
        raise TypeError("expected bytes (or a sequence of byte values), got an int")
    return bytes(value)


def _text(value: Any) -> bytes:
    raw = str(value).encode("ascii")
    if len(raw) > 12:
        raise ValueError(f"{value!r} is longer than 12 characters")
    return bytes([len(raw)]) + raw


def _crc_mode(value: Any) -> bytes:
    if int(value) not in (0, 1, 2):
        raise ValueError(f"CRC mode {value} is not 0 (off), 1 or 2 (bytes)")
    return bytes([int(value)])


# --- the command table ---------------------------------------------------------------------------

#: Firmware that knows a command: firmware identifier → first version (major, minor, internal).
Firmwares = Mapping[int, tuple[int, int, int]]
ANY_FIRMWARE: Firmwares = {BTSTREAM_ID: (0, 0, 0), LOGANDSTREAM_ID: (0, 0, 0)}
LOGANDSTREAM_ONLY: Firmwares = {LOGANDSTREAM_ID: (0, 0, 0)}

#: A response payload's length after its code: bytes, ``"prefixed"`` (u8 length, then that
#: many bytes; the length byte is part of the payload) or ``"inquiry"`` (8 + channel count).
ResponseLength = int | Literal["prefixed", "inquiry"]


@dataclass(frozen=True, slots=True)
class CommandSpec:
    """One Shimmer3 command.

    ``args`` is the number of argument bytes after the opcode (``None``: a length-prefixed
    string); ``encoder`` turns the argument value into them. ``response`` is the code of the
    response that follows the ACK (``None``: the ACK alone), ``response_length`` its payload
    length, ``in_stream`` whether it comes as ``8A <code> …`` (LogAndStream). ``firmware`` says
    which firmware knows the command and from which version; ``setting`` marks commands that
    change the configuration (refused while sensing by firmware v1.x).
    """

    opcode: int
    name: str
    args: int | None = 0
    encoder: Callable[[Any], bytes] | None = None
    response: int | None = None
    response_length: ResponseLength = 0
    in_stream: bool = False
    firmware: Firmwares = field(default_factory=lambda: ANY_FIRMWARE)
    setting: bool = False

    def supported_by(self, ident: int, version: tuple[int, int, int]) -> bool:
        """Whether firmware ``ident`` at ``version`` (major, minor, internal) knows it."""
        since = self.firmware.get(ident)
        return since is not None and version >= since


def _get(cmd: Cmd, resp: Resp, length: ResponseLength, **kw: Any) -> CommandSpec:
    return CommandSpec(int(cmd), cmd.name, response=int(resp), response_length=length, **kw)


def _set(cmd: Cmd, args: int | None, encoder: Callable[[Any], bytes], **kw: Any) -> CommandSpec:
    return CommandSpec(int(cmd), cmd.name, args=args, encoder=encoder, **kw)


def _do(cmd: Cmd, **kw: Any) -> CommandSpec:
    return CommandSpec(int(cmd), cmd.name, **kw)


_LS = {"firmware": LOGANDSTREAM_ONLY}
_SETTING = {"setting": True}
C, R = Cmd, Resp

COMMAND_TABLE: tuple[CommandSpec, ...] = (
    _get(C.INQUIRY, R.INQUIRY, "inquiry"),
    _get(C.GET_SAMPLING_RATE, R.SAMPLING_RATE, 2),
    _set(C.SET_SAMPLING_RATE, 2, _u16, **_SETTING),
    _do(C.TOGGLE_LED),
    _do(C.START_STREAMING),
    _set(C.SET_SENSORS, 3, _u24, **_SETTING),
    _set(C.SET_WR_ACCEL_RANGE, 1, _u8, **_SETTING),
    _get(C.GET_WR_ACCEL_RANGE, R.WR_ACCEL_RANGE, 1),
    _set(C.SET_CONFIG_BYTES, 4, _raw, **_SETTING),
    _get(C.GET_CONFIG_BYTES, R.CONFIG_BYTES, 4),
    _set(C.SET_LN_ACCEL_CALIBRATION, 21, _raw, **_SETTING),
    _get(C.GET_LN_ACCEL_CALIBRATION, R.LN_ACCEL_CALIBRATION, 21),
    _set(C.SET_GYRO_CALIBRATION, 21, _raw, **_SETTING),
    _get(C.GET_GYRO_CALIBRATION, R.GYRO_CALIBRATION, 21),
    _set(C.SET_MAG_CALIBRATION, 21, _raw, **_SETTING),
    _get(C.GET_MAG_CALIBRATION, R.MAG_CALIBRATION, 21),
    _set(C.SET_WR_ACCEL_CALIBRATION, 21, _raw, **_SETTING),
    _get(C.GET_WR_ACCEL_CALIBRATION, R.WR_ACCEL_CALIBRATION, 21),
    _do(C.STOP_STREAMING),
    _set(C.SET_GSR_RANGE, 1, _u8, **_SETTING),
    _get(C.GET_GSR_RANGE, R.GSR_RANGE, 1),
    _get(C.GET_SHIMMER_VERSION_DEPRECATED, R.HW_VERSION, 1),
    _get(C.GET_ALL_CALIBRATION, R.ALL_CALIBRATION, 84),
    _get(C.GET_FW_VERSION, R.FW_VERSION, 6),
    _get(C.GET_BUFFER_SIZE, R.BUFFER_SIZE, 1),
    _set(C.SET_MAG_GAIN, 1, _u8, **_SETTING),
    _get(C.GET_MAG_GAIN, R.MAG_GAIN, 1),
    _set(C.SET_MAG_RATE, 1, _u8, **_SETTING),
    _get(C.GET_MAG_RATE, R.MAG_RATE, 1),
    _get(C.GET_HW_VERSION, R.HW_VERSION, 1),
    _set(C.SET_WR_ACCEL_RATE, 1, _u8, **_SETTING),
    _get(C.GET_WR_ACCEL_RATE, R.WR_ACCEL_RATE, 1),
    _set(C.SET_GYRO_RANGE, 1, _u8, **_SETTING),
    _get(C.GET_GYRO_RANGE, R.GYRO_RANGE, 1),
    _set(C.SET_MPU_RATE, 1, _u8, **_SETTING),
    _get(C.GET_MPU_RATE, R.MPU_RATE, 1),
    _set(C.SET_MPU_ACCEL_RANGE, 1, _u8, **_SETTING),
    _get(C.GET_MPU_ACCEL_RANGE, R.MPU_ACCEL_RANGE, 1),
    _do(C.RESET_DEFAULT_CONFIG, **_SETTING),
    _do(C.RESET_DEFAULT_CALIBRATION, **_SETTING),
    _get(C.GET_DAUGHTER_CARD_ID, R.DAUGHTER_CARD_ID, "prefixed", args=2, encoder=_raw),
    _set(C.SET_BT_BAUD, 1, _u8),
    _get(C.GET_BT_BAUD, R.BT_BAUD, 1),
    _get(C.GET_STATUS, R.STATUS, 1, in_stream=True, **_LS),
    _set(C.SET_NAME, None, _text, **_LS),
    _get(C.GET_NAME, R.NAME, "prefixed", **_LS),
    _set(C.SET_EXP_ID, None, _text, **_LS),
    _get(C.GET_EXP_ID, R.EXP_ID, "prefixed", **_LS),
    _set(C.SET_CRC, 1, _crc_mode, firmware={LOGANDSTREAM_ID: (0, 13, 7)}),
    _set(C.SET_RTC, 8, _u64, **_LS),
    _get(C.GET_RTC, R.RTC, 8, **_LS),
    _do(C.START_LOGGING, **_LS),
    _do(C.STOP_LOGGING, **_LS),
    _get(C.GET_BATTERY, R.BATTERY, 3, in_stream=True, **_LS),
    _do(C.PING),
    _set(C.SET_INSTREAM_ACK, 1, _u8, firmware={LOGANDSTREAM_ID: (0, 15, 4)}),
)
"""Every command, in opcode order (the notes' table, ``shimmer3-protocol.md`` §2)."""

del C, R

COMMANDS: dict[int, CommandSpec] = {spec.opcode: spec for spec in COMMAND_TABLE}
"""The command table by opcode."""

COMMAND_RESPONSE: dict[int, int] = {
    s.opcode: s.response for s in COMMAND_TABLE if s.response is not None
}
"""Command → the response code it produces (commands absent here answer with the ACK only)."""

RESPONSE_LENGTH: dict[int, ResponseLength] = {
    s.response: s.response_length for s in COMMAND_TABLE if s.response is not None
}
"""Response code → payload length (see :data:`ResponseLength`)."""

INSTREAM_RESPONSES: dict[int, int] = {
    s.response: int(s.response_length)
    for s in COMMAND_TABLE
    if s.response is not None and s.in_stream
}
"""In-stream (``8A <code>``) response code → payload length (LogAndStream)."""

RANGE_COMMANDS: dict[str, tuple[Cmd, Cmd]] = {
    "accel_wr": (Cmd.SET_WR_ACCEL_RANGE, Cmd.GET_WR_ACCEL_RANGE),
    "gyro": (Cmd.SET_GYRO_RANGE, Cmd.GET_GYRO_RANGE),
    "mag": (Cmd.SET_MAG_GAIN, Cmd.GET_MAG_GAIN),
    "gsr": (Cmd.SET_GSR_RANGE, Cmd.GET_GSR_RANGE),
    "mpu_accel": (Cmd.SET_MPU_ACCEL_RANGE, Cmd.GET_MPU_ACCEL_RANGE),
}
"""Range name → (set, get) command."""

CALIBRATION_COMMANDS: dict[str, tuple[Cmd, Cmd]] = {
    "accel_ln": (Cmd.SET_LN_ACCEL_CALIBRATION, Cmd.GET_LN_ACCEL_CALIBRATION),
    "gyro": (Cmd.SET_GYRO_CALIBRATION, Cmd.GET_GYRO_CALIBRATION),
    "mag": (Cmd.SET_MAG_CALIBRATION, Cmd.GET_MAG_CALIBRATION),
    "accel_wr": (Cmd.SET_WR_ACCEL_CALIBRATION, Cmd.GET_WR_ACCEL_CALIBRATION),
}
"""Sensor → (set, get) command of its 21-byte calibration block."""

CALIBRATION_SET_SENSOR = {int(s): k for k, (s, _) in CALIBRATION_COMMANDS.items()}
CALIBRATION_GET_SENSOR = {int(g): k for k, (_, g) in CALIBRATION_COMMANDS.items()}


def encode(cmd: int, value: Any = None) -> bytes:
    """The bytes of command ``cmd`` with its argument ``value`` (none for most queries):
    ``encode(Cmd.SET_SAMPLING_RATE, 640) == b"\x05\x80\x02"``.

    Raises ``ValueError`` for an unknown command, a missing or superfluous argument, or one
    that does not fit (its encoder checks the range)."""
    spec = COMMANDS.get(int(cmd))
    if spec is None:
        raise ValueError(f"unknown Shimmer3 command 0x{int(cmd):02X}")
    if spec.encoder is None:
        if value is not None:
            raise ValueError(f"command {spec.name} takes no argument")
        return bytes([spec.opcode])
    if value is None:
        raise ValueError(f"command {spec.name} needs an argument")
    args = spec.encoder(value)
    if spec.args is not None and len(args) != spec.args:
        raise ValueError(f"command {spec.name} takes {spec.args} argument bytes, got {len(args)}")
    return bytes([spec.opcode]) + args


def encode_set_range(sensor: str, value: int) -> bytes:
    """Set the range code of ``accel_wr``, ``gyro``, ``mag`` (gain code), ``gsr`` or
    ``mpu_accel``; ``KeyError`` for another name."""
    return encode(RANGE_COMMANDS[sensor][0], value)


def encode_set_calibration(sensor: str, block: bytes) -> bytes:
    """Write the 21-byte calibration block of ``accel_ln``, ``gyro``, ``mag`` or ``accel_wr``."""
    return encode(CALIBRATION_COMMANDS[sensor][0], block)


def iter_commands(data: bytes) -> list[int]:
    """Command codes in a byte string of concatenated commands (arguments skipped)."""
    codes: list[int] = []
    i = 0
    while i < len(data):
        code = data[i]
        spec = COMMANDS.get(code)
        arg = 0 if spec is None else spec.args
        if arg is None:  # length-prefixed string
            arg = 1 + (data[i + 1] if i + 1 < len(data) else 0)
        codes.append(code)
        i += 1 + arg
    return codes


def sampling_divider(rate_hz: float) -> int:
    """Clock divider for a requested rate: round(32768 / rate) (the achieved rate is
    32768 / divider; report that)."""
    if not rate_hz > 0 or rate_hz != rate_hz or rate_hz == float("inf"):
        raise ValueError(f"sampling rate must be a positive number of Hz, got {rate_hz}")
    d = round(CLOCK_HZ / rate_hz)
    if not 1 <= d <= 0xFFFF or rate_hz > CLOCK_HZ:  # (above it would round to the divider 1)
        raise ValueError(
            f"sampling rate {rate_hz:g} Hz is outside what a Shimmer3 can do "
            f"(more than 0.50001 Hz, at most {CLOCK_HZ} Hz)"
        )
    return d


# --- response payloads -------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class FirmwareVersion:
    """Firmware identifier (1 BtStream, 2 SDLog, 3 LogAndStream) and version."""

    ident: int
    major: int
    minor: int
    internal: int

    @property
    def name(self) -> str:
        return FIRMWARE_NAMES.get(self.ident, f"firmware-{self.ident}")

    def __str__(self) -> str:
        return f"{self.name} v{self.major}.{self.minor}.{self.internal}"

    @property
    def version_code(self) -> int:
        """Compatibility code of the vendor APIs (≥ 6 → 3-byte timestamps, ≥ 8 → CRC)."""
        v = (self.major, self.minor, self.internal)
        if self.ident == 1:
            return 6 if v >= (0, 7, 3) else 1
        if self.ident == 3:
            if v >= (0, 13, 7):
                return 8
            return 6 if v >= (0, 5, 4) else 1
        if self.ident == 2:
            return 6 if v >= (0, 11, 5) else 1
        return 1

    @property
    def timestamp_bytes(self) -> int:
        return 3 if self.version_code >= 6 else 2

    def knows(self, cmd: int) -> bool:
        """Whether this firmware implements command ``cmd`` (see :data:`COMMANDS`)."""
        spec = COMMANDS.get(int(cmd))
        return spec is not None and spec.supported_by(
            self.ident, (self.major, self.minor, self.internal)
        )

    def to_payload(self) -> bytes:
        return struct.pack("<HHBB", self.ident, self.major, self.minor, self.internal)

    @classmethod
    def from_payload(cls, payload: bytes) -> FirmwareVersion:
        if len(payload) != 6:
            raise ProtocolError(f"firmware version response has {len(payload)} bytes, expected 6")
        return cls(*struct.unpack("<HHBB", payload))

    @classmethod
    def parse(cls, text: str) -> FirmwareVersion:
        """Parse ``"LogAndStream v0.16.0"`` (the :meth:`__str__` form)."""
        try:
            name, ver = text.split(" v")
            ident = {v: k for k, v in FIRMWARE_NAMES.items()}[name]
            major, minor, internal = (int(x) for x in ver.split("."))
        except (ValueError, KeyError):
            raise ProtocolError(f"cannot parse firmware version {text!r}") from None
        return cls(ident, major, minor, internal)


@dataclass(frozen=True, slots=True)
class Inquiry:
    """Parsed inquiry response: divider, 4 config bytes, buffer size, channel IDs."""

    divider: int
    config: bytes
    buffer_size: int
    channel_ids: tuple[int, ...]

    @property
    def sample_rate_hz(self) -> float:
        return CLOCK_HZ / self.divider


def parse_inquiry(payload: bytes) -> Inquiry:
    """Inquiry payload (after the ``02``): ``SR_lo SR_hi c0..c3 N buf ch[N]``."""
    if len(payload) < 8:
        raise ProtocolError(f"inquiry response too short ({len(payload)} bytes)")
    n = payload[6]
    if len(payload) != 8 + n:
        raise ProtocolError(f"inquiry response lists {n} channels but has {len(payload)} bytes")
    divider = struct.unpack_from("<H", payload, 0)[0]
    if divider == 0:
        raise ProtocolError("inquiry response has sampling divider 0")
    return Inquiry(divider, bytes(payload[2:6]), payload[7], tuple(payload[8:]))


def encode_inquiry_payload(
    divider: int, config: bytes, channel_ids: tuple[int, ...], buffer_size: int = 1
) -> bytes:
    return (
        struct.pack("<H", divider)
        + bytes(config)
        + bytes([len(channel_ids), buffer_size])
        + bytes(channel_ids)
    )


def parse_battery(payload: bytes) -> tuple[int, int]:
    """Battery payload ``lo hi chg`` → (12-bit ADC counts, charger status byte)."""
    if len(payload) != 3:
        raise ProtocolError(f"battery response has {len(payload)} bytes, expected 3")
    return (payload[0] | payload[1] << 8) & 0x0FFF, payload[2]


def parse_string(payload: bytes) -> str:
    """Name / experiment-id payload ``len bytes…`` → text."""
    if not payload or len(payload) != 1 + payload[0]:
        raise ProtocolError(f"malformed string response ({len(payload)} bytes)")
    return payload[1:].decode("ascii", errors="replace")


def encode_string_payload(text: str) -> bytes:
    raw = text.encode("ascii", errors="replace")[:255]
    return bytes([len(raw)]) + raw


def parse_rtc(payload: bytes) -> int:
    """RTC payload (u64 LE, 32768 Hz ticks) → ticks."""
    if len(payload) != 8:
        raise ProtocolError(f"RTC response has {len(payload)} bytes, expected 8")
    return int(struct.unpack("<Q", payload)[0])


def parse_u8(payload: bytes) -> int:
    """A one-byte response (ranges, rates, hardware version, buffer size)."""
    if len(payload) != 1:
        raise ProtocolError(f"expected a 1-byte response payload, got {len(payload)} bytes")
    return payload[0]


def parse_sampling_rate(payload: bytes) -> int:
    """Sampling-rate payload (u16 LE) → clock divider."""
    if len(payload) != 2:
        raise ProtocolError(f"sampling-rate response has {len(payload)} bytes, expected 2")
    return int(struct.unpack("<H", payload)[0])


STATUS_BITS = ("docked", "sensing", "rtc_set", "logging", "streaming", "sd_in", "sd_error", "led")


def parse_status(payload: bytes) -> dict[str, bool]:
    if len(payload) < 1:
        raise ProtocolError("empty status response")
    s = payload[0]
    return {name: bool(s >> i & 1) for i, name in enumerate(STATUS_BITS)}


def encode_status(**flags: bool) -> int:
    return sum(1 << i for i, name in enumerate(STATUS_BITS) if flags.get(name))


__all__ = [
    "ACK",
    "CALIBRATION_COMMANDS",
    "CHANNELS",
    "CHANNEL_IDS",
    "CLOCK_HZ",
    "COMMANDS",
    "COMMAND_TABLE",
    "DATA_PACKET",
    "IMU_SENSORS",
    "INSTREAM",
    "NACK",
    "RANGE_COMMANDS",
    "ChannelSpec",
    "Cmd",
    "CommandSpec",
    "FirmwareVersion",
    "Inquiry",
    "PacketLayout",
    "Resp",
    "Sensor",
    "append_crc",
    "channel_spec",
    "channels_for_sensors",
    "crc16",
    "encode",
    "iter_commands",
    "sampling_divider",
]
