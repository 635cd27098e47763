"""Shimmer3 Bluetooth protocol: channel table, command codes, encoders and a framing decoder.

Pure codec: bytes in, packets and responses out. No I/O, no threads, no clock.

* :data:`CHANNELS` / :func:`channel_spec` — every Shimmer3 channel ID with size, type and
  byte order (the magnetometer's depends on the chip set).
* :class:`PacketLayout` — the data packet layout from the inquiry's channel list, with a
  vectorised :meth:`PacketLayout.decode` of many packets at once.
* :class:`Cmd`, :class:`Resp` and the ``encode_*`` request functions, ``encode_*_response``
  for the device side (the emulator) and :func:`parse_inquiry` etc. for payloads.
* :class:`Decoder` — ``feed(bytes) -> list[item]``: Java-style look-ahead framing (a packet is
  accepted when it starts with ``00`` and the byte after it is ``00``, ``FF`` or ``8A``), checked
  against the timestamp grid (or the CRC when enabled), resynchronisation byte by byte,
  timestamp unwrap across the 2-byte/3-byte roll-over and lost-packet counting.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
import numpy.typing as npt

from shimmerlive.errors import ProtocolError

CLOCK_HZ = 32768
ACK = 0xFF
NACK = 0xFE
DATA_PACKET = 0x00
INSTREAM = 0x8A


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


# Fixed argument lengths of each command (bytes after the command byte); None = length-prefixed.
COMMAND_ARG_BYTES: dict[int, int | None] = {int(c): 0 for c in Cmd}
COMMAND_ARG_BYTES.update(
    {
        Cmd.SET_SAMPLING_RATE: 2,
        Cmd.SET_SENSORS: 3,
        Cmd.SET_WR_ACCEL_RANGE: 1,
        Cmd.SET_CONFIG_BYTES: 4,
        Cmd.SET_LN_ACCEL_CALIBRATION: 21,
        Cmd.SET_GYRO_CALIBRATION: 21,
        Cmd.SET_MAG_CALIBRATION: 21,
        Cmd.SET_WR_ACCEL_CALIBRATION: 21,
        Cmd.SET_GSR_RANGE: 1,
        Cmd.SET_MAG_GAIN: 1,
        Cmd.SET_MAG_RATE: 1,
        Cmd.SET_WR_ACCEL_RATE: 1,
        Cmd.SET_GYRO_RANGE: 1,
        Cmd.SET_MPU_RATE: 1,
        Cmd.SET_MPU_ACCEL_RANGE: 1,
        Cmd.GET_DAUGHTER_CARD_ID: 2,
        Cmd.SET_BT_BAUD: 1,
        Cmd.SET_NAME: None,
        Cmd.SET_EXP_ID: None,
        Cmd.SET_CRC: 1,
        Cmd.SET_RTC: 8,
        Cmd.SET_INSTREAM_ACK: 1,
    }
)

# Command → response code it produces (commands absent here answer with the ACK only).
COMMAND_RESPONSE: dict[int, int] = {
    Cmd.INQUIRY: Resp.INQUIRY,
    Cmd.GET_SAMPLING_RATE: Resp.SAMPLING_RATE,
    Cmd.GET_WR_ACCEL_RANGE: Resp.WR_ACCEL_RANGE,
    Cmd.GET_CONFIG_BYTES: Resp.CONFIG_BYTES,
    Cmd.GET_LN_ACCEL_CALIBRATION: Resp.LN_ACCEL_CALIBRATION,
    Cmd.GET_GYRO_CALIBRATION: Resp.GYRO_CALIBRATION,
    Cmd.GET_MAG_CALIBRATION: Resp.MAG_CALIBRATION,
    Cmd.GET_WR_ACCEL_CALIBRATION: Resp.WR_ACCEL_CALIBRATION,
    Cmd.GET_GSR_RANGE: Resp.GSR_RANGE,
    Cmd.GET_SHIMMER_VERSION_DEPRECATED: Resp.HW_VERSION,
    Cmd.GET_ALL_CALIBRATION: Resp.ALL_CALIBRATION,
    Cmd.GET_FW_VERSION: Resp.FW_VERSION,
    Cmd.GET_BUFFER_SIZE: Resp.BUFFER_SIZE,
    Cmd.GET_MAG_GAIN: Resp.MAG_GAIN,
    Cmd.GET_MAG_RATE: Resp.MAG_RATE,
    Cmd.GET_HW_VERSION: Resp.HW_VERSION,
    Cmd.GET_WR_ACCEL_RATE: Resp.WR_ACCEL_RATE,
    Cmd.GET_GYRO_RANGE: Resp.GYRO_RANGE,
    Cmd.GET_MPU_RATE: Resp.MPU_RATE,
    Cmd.GET_MPU_ACCEL_RANGE: Resp.MPU_ACCEL_RANGE,
    Cmd.GET_DAUGHTER_CARD_ID: Resp.DAUGHTER_CARD_ID,
    Cmd.GET_BT_BAUD: Resp.BT_BAUD,
    Cmd.GET_STATUS: Resp.STATUS,
    Cmd.GET_NAME: Resp.NAME,
    Cmd.GET_EXP_ID: Resp.EXP_ID,
    Cmd.GET_RTC: Resp.RTC,
    Cmd.GET_BATTERY: Resp.BATTERY,
}

# Commands whose response is an in-stream one (``8A <id> …``) on LogAndStream.
INSTREAM_RESPONSES = {int(Resp.STATUS): 1, int(Resp.BATTERY): 3}

# Response payload length after the response byte: int = fixed; "inquiry"; "len" = u8 length
# prefix; "len2" = daughter-card (u8 length, u8 offset... answered as len + bytes).
_RESPONSE_LENGTH: dict[int, int | str] = {
    Resp.INQUIRY: "inquiry",
    Resp.SAMPLING_RATE: 2,
    Resp.WR_ACCEL_RANGE: 1,
    Resp.CONFIG_BYTES: 4,
    Resp.LN_ACCEL_CALIBRATION: 21,
    Resp.GYRO_CALIBRATION: 21,
    Resp.MAG_CALIBRATION: 21,
    Resp.WR_ACCEL_CALIBRATION: 21,
    Resp.GSR_RANGE: 1,
    Resp.HW_VERSION: 1,
    Resp.ALL_CALIBRATION: 84,
    Resp.FW_VERSION: 6,
    Resp.BUFFER_SIZE: 1,
    Resp.MAG_GAIN: 1,
    Resp.MAG_RATE: 1,
    Resp.WR_ACCEL_RATE: 1,
    Resp.GYRO_RANGE: 1,
    Resp.MPU_RATE: 1,
    Resp.MPU_ACCEL_RANGE: 1,
    Resp.DAUGHTER_CARD_ID: "len",
    Resp.BT_BAUD: 1,
    Resp.NAME: "len",
    Resp.EXP_ID: "len",
    Resp.RTC: 8,
}


# --- sensor bitmap (SET_SENSORS, u24 LE) -------------------------------------------------------


class Sensor(IntEnum):
    """Bits of the 3-byte sensor bitmap, as a u24 little-endian integer."""

    ACCEL_LN = 0x80
    GYRO = 0x40
    MAG = 0x20
    EXG1_24BIT = 0x10
    EXG2_24BIT = 0x08
    GSR = 0x04
    EXT_A7 = 0x02
    EXT_A6 = 0x01
    BRIDGE_AMP = 0x8000
    BATTERY = 0x2000
    ACCEL_WR = 0x1000
    EXT_A15 = 0x0800
    INT_A1 = 0x0400
    INT_A12 = 0x0200
    INT_A13 = 0x0100
    INT_A14 = 0x800000
    MPU_ACCEL = 0x400000
    MPU_MAG = 0x200000
    EXG1_16BIT = 0x100000
    EXG2_16BIT = 0x080000
    PRESSURE = 0x040000


IMU_SENSORS = Sensor.ACCEL_LN | Sensor.GYRO | Sensor.MAG | Sensor.ACCEL_WR | Sensor.BATTERY


# --- channel table -----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ChannelSpec:
    """One data-packet channel: protocol ID, name, byte size and numpy type string.

    ``dtype`` is a numpy type string (``<u2``, ``>i2``) or ``>u3``/``>i3`` for 24-bit values.
    """

    id: int
    name: str
    size: int
    dtype: str


def _spec(cid: int, name: str, dtype: str) -> ChannelSpec:
    return ChannelSpec(cid, name, int(dtype[2:]), dtype)


_BASE_CHANNELS = [
    _spec(0x00, "accel_ln_x", "<u2"),
    _spec(0x01, "accel_ln_y", "<u2"),
    _spec(0x02, "accel_ln_z", "<u2"),
    _spec(0x03, "battery", "<u2"),
    _spec(0x04, "accel_wr_x", "<i2"),
    _spec(0x05, "accel_wr_y", "<i2"),
    _spec(0x06, "accel_wr_z", "<i2"),
    _spec(0x07, "mag_x", "<i2"),  # byte order per chip set, see channel_spec
    _spec(0x08, "mag_y", "<i2"),
    _spec(0x09, "mag_z", "<i2"),
    _spec(0x0A, "gyro_x", ">i2"),
    _spec(0x0B, "gyro_y", ">i2"),
    _spec(0x0C, "gyro_z", ">i2"),
    _spec(0x0D, "ext_adc_a7", "<u2"),
    _spec(0x0E, "ext_adc_a6", "<u2"),
    _spec(0x0F, "ext_adc_a15", "<u2"),
    _spec(0x10, "int_adc_a1", "<u2"),
    _spec(0x11, "int_adc_a12", "<u2"),
    _spec(0x12, "int_adc_a13", "<u2"),
    _spec(0x13, "int_adc_a14", "<u2"),
    _spec(0x14, "mpu_accel_x", ">i2"),
    _spec(0x15, "mpu_accel_y", ">i2"),
    _spec(0x16, "mpu_accel_z", ">i2"),
    _spec(0x17, "mpu_mag_x", "<i2"),
    _spec(0x18, "mpu_mag_y", "<i2"),
    _spec(0x19, "mpu_mag_z", "<i2"),
    _spec(0x1A, "temperature", ">u2"),
    _spec(0x1B, "pressure", ">u3"),
    _spec(0x1C, "gsr", "<u2"),
    _spec(0x1D, "exg1_status", "<u1"),
    _spec(0x1E, "exg1_ch1_24bit", ">i3"),
    _spec(0x1F, "exg1_ch2_24bit", ">i3"),
    _spec(0x20, "exg2_status", "<u1"),
    _spec(0x21, "exg2_ch1_24bit", ">i3"),
    _spec(0x22, "exg2_ch2_24bit", ">i3"),
    _spec(0x23, "exg1_ch1_16bit", ">i2"),
    _spec(0x24, "exg1_ch2_16bit", ">i2"),
    _spec(0x25, "exg2_ch1_16bit", ">i2"),
    _spec(0x26, "exg2_ch2_16bit", ">i2"),
    _spec(0x27, "strain_high", "<u2"),
    _spec(0x28, "strain_low", "<u2"),
]
CHANNELS: dict[int, ChannelSpec] = {c.id: c for c in _BASE_CHANNELS}
"""Every Shimmer3 channel ID (magnetometer entries as on LSM303AH boards: little-endian)."""
CHANNEL_IDS: dict[str, int] = {c.name: c.id for c in _BASE_CHANNELS}


def channel_spec(cid: int, chipset: str = "lsm303ah") -> ChannelSpec:
    """The spec of channel ``cid``; LSM303DLHC boards send the magnetometer big-endian."""
    try:
        spec = CHANNELS[cid]
    except KeyError:
        raise ProtocolError(
            f"unknown Shimmer3 channel ID 0x{cid:02X} in the inquiry response; "
            "the unit's firmware is not supported"
        ) from None
    if chipset == "lsm303dlhc" and 0x07 <= cid <= 0x09:
        return ChannelSpec(cid, spec.name, 2, ">i2")
    return spec


def channels_for_sensors(sensors: int, chipset: str = "lsm303ah") -> tuple[int, ...]:
    """Channel IDs in the order the firmware puts them in a packet for a sensor bitmap
    (LogAndStream ``ConfigureChannels``: analog first, then digital; DLHC mag order X, Z, Y)."""
    out: list[int] = []
    s = int(sensors)
    analog = [
        (Sensor.ACCEL_LN, (0x00, 0x01, 0x02)),
        (Sensor.BATTERY, (0x03,)),
        (Sensor.EXT_A7, (0x0D,)),
        (Sensor.EXT_A6, (0x0E,)),
        (Sensor.EXT_A15, (0x0F,)),
        (Sensor.INT_A12, (0x11,)),
        (Sensor.BRIDGE_AMP, (0x27, 0x28)),
        (Sensor.INT_A13, (0x12,)),
        (Sensor.INT_A14, (0x13,)),
        (Sensor.GSR, (0x1C,)),
        (Sensor.INT_A1, (0x10,)),
    ]
    mag = (0x07, 0x09, 0x08) if chipset == "lsm303dlhc" else (0x07, 0x08, 0x09)
    digital = [
        (Sensor.GYRO, (0x0A, 0x0B, 0x0C)),
        (Sensor.ACCEL_WR, (0x04, 0x05, 0x06)),
        (Sensor.MAG, mag),
        (Sensor.MPU_ACCEL, (0x14, 0x15, 0x16)),
        (Sensor.MPU_MAG, (0x17, 0x18, 0x19)),
        (Sensor.PRESSURE, (0x1A, 0x1B)),
        (Sensor.EXG1_24BIT, (0x1D, 0x1E, 0x1F)),
        (Sensor.EXG1_16BIT, (0x1D, 0x23, 0x24)),
        (Sensor.EXG2_24BIT, (0x20, 0x21, 0x22)),
        (Sensor.EXG2_16BIT, (0x20, 0x25, 0x26)),
    ]
    for bit, ids in analog + digital:
        if s & bit:
            out.extend(i for i in ids if i not in out)
    return tuple(out)


# --- CRC (LogAndStream >= 0.13.7, optional) ----------------------------------------------------


def crc16(data: bytes) -> int:
    """Shimmer CRC-16 (init 0xB0CA; an odd length is padded with one 0x00 byte)."""
    crc = 0xB0CA
    if len(data) % 2:
        data = bytes(data) + b"\x00"
    for b in data:
        crc = ((crc >> 8) | (crc << 8)) & 0xFFFF
        crc ^= b
        crc ^= (crc & 0xFF) >> 4
        crc ^= (crc << 12) & 0xFFFF
        crc ^= (crc & 0xFF) << 5
    return crc & 0xFFFF


def _crc16_rows(rows: npt.NDArray[np.uint8]) -> npt.NDArray[np.int64]:
    """:func:`crc16` of each row of an (n, m) byte array, vectorised across rows."""
    n, m = rows.shape
    if n <= 8:  # scalar is faster for a few rows (false candidates during a resync)
        return np.array([crc16(r.tobytes()) for r in rows], dtype=np.int64)
    crc = np.full(n, 0xB0CA, dtype=np.int64)
    cols = m + (m % 2)
    for j in range(cols):
        b = rows[:, j].astype(np.int64) if j < m else 0
        crc = ((crc >> 8) | (crc << 8)) & 0xFFFF
        crc ^= b
        crc ^= (crc & 0xFF) >> 4
        crc ^= (crc << 12) & 0xFFFF
        crc ^= (crc & 0xFF) << 5
    return crc & 0xFFFF


def append_crc(packet: bytes, crc_bytes: int) -> bytes:
    """``packet`` with its CRC appended (LSB first; 1-byte mode sends only the LSB)."""
    if crc_bytes == 0:
        return packet
    crc = crc16(packet)
    return packet + bytes([crc & 0xFF, crc >> 8][:crc_bytes])


# --- packet layout -----------------------------------------------------------------------------


@dataclass(frozen=True)
class PacketLayout:
    """Data packet layout: ``00 | timestamp | channels… | [CRC]``.

    ``size`` counts the whole packet including the ``00`` byte and CRC.
    """

    channel_ids: tuple[int, ...]
    timestamp_bytes: int = 3
    chipset: str = "lsm303ah"
    crc_bytes: int = 0
    specs: tuple[ChannelSpec, ...] = field(init=False)
    size: int = field(init=False)
    offsets: tuple[int, ...] = field(init=False)

    def __post_init__(self) -> None:
        if self.timestamp_bytes not in (2, 3):
            raise ProtocolError(f"timestamp length {self.timestamp_bytes} not supported (2 or 3)")
        if self.crc_bytes not in (0, 1, 2):
            raise ProtocolError(f"CRC mode {self.crc_bytes} not supported (0, 1 or 2)")
        if len(set(self.channel_ids)) != len(self.channel_ids):
            raise ProtocolError("the inquiry response lists a channel twice; cannot frame packets")
        specs = tuple(channel_spec(c, self.chipset) for c in self.channel_ids)
        offsets = []
        pos = 1 + self.timestamp_bytes
        for s in specs:
            offsets.append(pos)
            pos += s.size
        object.__setattr__(self, "specs", specs)
        object.__setattr__(self, "offsets", tuple(offsets))
        object.__setattr__(self, "size", pos + self.crc_bytes)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.specs)

    @property
    def body_size(self) -> int:
        """Bytes covered by the CRC (the packet without its CRC)."""
        return self.size - self.crc_bytes

    @property
    def timestamp_modulus(self) -> int:
        return 1 << (8 * self.timestamp_bytes)

    def decode(self, packets: npt.NDArray[np.uint8]) -> dict[str, npt.NDArray[np.int64]]:
        """Raw integer values of every channel of (n, size) packets, by channel name."""
        rows = np.ascontiguousarray(packets, dtype=np.uint8)
        view = rows.view(self._struct_dtype()).reshape(rows.shape[0])
        out: dict[str, npt.NDArray[np.int64]] = {}
        for spec in self.specs:
            field_ = view[spec.name]
            if spec.size == 3:
                b = field_.astype(np.int64)
                if spec.dtype[0] == ">":
                    v = b[:, 0] << 16 | b[:, 1] << 8 | b[:, 2]
                else:
                    v = b[:, 2] << 16 | b[:, 1] << 8 | b[:, 0]
                if spec.dtype[1] == "i":
                    v = np.where(v >= 1 << 23, v - (1 << 24), v)
                out[spec.name] = v
            else:
                out[spec.name] = field_.astype(np.int64)
        return out

    def _struct_dtype(self) -> np.dtype:
        cached = self.__dict__.get("_dtype_cache")
        if cached is not None:
            return cached
        names, formats, offsets = [], [], []
        for spec, off in zip(self.specs, self.offsets, strict=True):
            names.append(spec.name)
            formats.append((np.uint8, 3) if spec.size == 3 else spec.dtype)
            offsets.append(off)
        dt = np.dtype(
            {"names": names, "formats": formats, "offsets": offsets, "itemsize": self.size}
        )
        object.__setattr__(self, "_dtype_cache", dt)
        return dt

    def timestamps(self, packets: npt.NDArray[np.uint8]) -> npt.NDArray[np.int64]:
        p = packets.astype(np.int64)
        return _decode_field(p, 1, f"<u{self.timestamp_bytes}")

    def encode(self, timestamps: npt.ArrayLike, values: Mapping[str, npt.ArrayLike]) -> bytes:
        """Pack packets from raw timestamps and raw integer channel values (missing = 0)."""
        ts = np.asarray(timestamps, dtype=np.int64) % self.timestamp_modulus
        n = ts.shape[0]
        out = np.zeros((n, self.body_size), dtype=np.uint8)
        _encode_field(out, 1, f"<u{self.timestamp_bytes}", ts)
        for spec, off in zip(self.specs, self.offsets, strict=True):
            v = values.get(spec.name)
            if v is not None:
                _encode_field(out, off, spec.dtype, np.asarray(v, dtype=np.int64))
        if self.crc_bytes:
            crc = _crc16_rows(out)
            extra = np.stack([crc & 0xFF, crc >> 8], axis=1)[:, : self.crc_bytes]
            out = np.concatenate([out, extra.astype(np.uint8)], axis=1)
        return out.tobytes()


def _decode_field(p: npt.NDArray[np.int64], off: int, dtype: str) -> npt.NDArray[np.int64]:
    size = int(dtype[2:])
    big = dtype[0] == ">"
    signed = dtype[1] == "i"
    v = np.zeros(p.shape[0], dtype=np.int64)
    for j in range(size):
        shift = 8 * (size - 1 - j) if big else 8 * j
        v |= p[:, off + j] << shift
    if signed:
        half = 1 << (8 * size - 1)
        v = np.where(v >= half, v - (half << 1), v)
    return v


def _encode_field(
    out: npt.NDArray[np.uint8], off: int, dtype: str, v: npt.NDArray[np.int64]
) -> None:
    size = int(dtype[2:])
    big = dtype[0] == ">"
    u = v & ((1 << (8 * size)) - 1)
    for j in range(size):
        shift = 8 * (size - 1 - j) if big else 8 * j
        out[:, off + j] = (u >> shift) & 0xFF


# --- request encoders (host side) --------------------------------------------------------------


def sampling_divider(rate_hz: float) -> int:
    """Clock divider for a requested rate: round(32768 / rate) (the achieved rate is
    32768 / divider; report that)."""
    if not rate_hz > 0:
        raise ValueError(f"sampling rate must be positive, got {rate_hz}")
    d = round(CLOCK_HZ / rate_hz)
    if not 1 <= d <= 0xFFFF:
        raise ValueError(
            f"sampling rate {rate_hz} Hz is outside what a Shimmer3 can do "
            f"({CLOCK_HZ / 0xFFFF:.3f}..{CLOCK_HZ} Hz)"
        )
    return d


def encode_command(cmd: int, args: bytes = b"") -> bytes:
    """Command byte followed by its arguments, with the argument length checked."""
    want = COMMAND_ARG_BYTES.get(int(cmd))
    if want is not None and len(args) != want:
        raise ValueError(f"command 0x{int(cmd):02X} takes {want} argument bytes, got {len(args)}")
    return bytes([int(cmd)]) + bytes(args)


def encode_inquiry() -> bytes:
    return encode_command(Cmd.INQUIRY)


def encode_get_sampling_rate() -> bytes:
    return encode_command(Cmd.GET_SAMPLING_RATE)


def encode_set_sampling_rate(divider: int) -> bytes:
    return encode_command(Cmd.SET_SAMPLING_RATE, struct.pack("<H", divider))


def encode_start_streaming() -> bytes:
    return encode_command(Cmd.START_STREAMING)


def encode_stop_streaming() -> bytes:
    return encode_command(Cmd.STOP_STREAMING)


def encode_set_sensors(sensors: int) -> bytes:
    return encode_command(Cmd.SET_SENSORS, int(sensors).to_bytes(3, "little"))


def encode_set_config_bytes(config: bytes) -> bytes:
    return encode_command(Cmd.SET_CONFIG_BYTES, bytes(config))


def encode_get_config_bytes() -> bytes:
    return encode_command(Cmd.GET_CONFIG_BYTES)


def encode_set_range(sensor: str, value: int) -> bytes:
    """Set the range of ``accel_wr`` (0..3), ``gyro`` (0..3), ``mag`` (gain code) or ``gsr``."""
    cmd = {
        "accel_wr": Cmd.SET_WR_ACCEL_RANGE,
        "gyro": Cmd.SET_GYRO_RANGE,
        "mag": Cmd.SET_MAG_GAIN,
        "gsr": Cmd.SET_GSR_RANGE,
        "mpu_accel": Cmd.SET_MPU_ACCEL_RANGE,
    }[sensor]
    return encode_command(cmd, bytes([value]))


def encode_get_range(sensor: str) -> bytes:
    cmd = {
        "accel_wr": Cmd.GET_WR_ACCEL_RANGE,
        "gyro": Cmd.GET_GYRO_RANGE,
        "mag": Cmd.GET_MAG_GAIN,
        "gsr": Cmd.GET_GSR_RANGE,
        "mpu_accel": Cmd.GET_MPU_ACCEL_RANGE,
    }[sensor]
    return encode_command(cmd)


def encode_set_rate(sensor: str, value: int) -> bytes:
    """Set the internal rate code of ``accel_wr``, ``mag`` or ``gyro`` (MPU divider)."""
    cmd = {"accel_wr": Cmd.SET_WR_ACCEL_RATE, "mag": Cmd.SET_MAG_RATE, "gyro": Cmd.SET_MPU_RATE}
    return encode_command(cmd[sensor], bytes([value]))


def encode_get_rate(sensor: str) -> bytes:
    cmd = {"accel_wr": Cmd.GET_WR_ACCEL_RATE, "mag": Cmd.GET_MAG_RATE, "gyro": Cmd.GET_MPU_RATE}
    return encode_command(cmd[sensor])


_CAL_SET = {
    "accel_ln": Cmd.SET_LN_ACCEL_CALIBRATION,
    "gyro": Cmd.SET_GYRO_CALIBRATION,
    "mag": Cmd.SET_MAG_CALIBRATION,
    "accel_wr": Cmd.SET_WR_ACCEL_CALIBRATION,
}
_CAL_GET = {
    "accel_ln": Cmd.GET_LN_ACCEL_CALIBRATION,
    "gyro": Cmd.GET_GYRO_CALIBRATION,
    "mag": Cmd.GET_MAG_CALIBRATION,
    "accel_wr": Cmd.GET_WR_ACCEL_CALIBRATION,
}
CALIBRATION_RESPONSE_SENSOR = {
    int(Resp.LN_ACCEL_CALIBRATION): "accel_ln",
    int(Resp.GYRO_CALIBRATION): "gyro",
    int(Resp.MAG_CALIBRATION): "mag",
    int(Resp.WR_ACCEL_CALIBRATION): "accel_wr",
}
CALIBRATION_SET_SENSOR = {int(v): k for k, v in _CAL_SET.items()}
CALIBRATION_GET_SENSOR = {int(v): k for k, v in _CAL_GET.items()}


def encode_set_calibration(sensor: str, block: bytes) -> bytes:
    return encode_command(_CAL_SET[sensor], block)


def encode_get_calibration(sensor: str) -> bytes:
    return encode_command(_CAL_GET[sensor])


def encode_get_all_calibration() -> bytes:
    return encode_command(Cmd.GET_ALL_CALIBRATION)


def encode_get_fw_version() -> bytes:
    return encode_command(Cmd.GET_FW_VERSION)


def encode_get_hw_version() -> bytes:
    return encode_command(Cmd.GET_HW_VERSION)


def encode_get_daughter_card_id(length: int = 3, offset: int = 0) -> bytes:
    return encode_command(Cmd.GET_DAUGHTER_CARD_ID, bytes([length, offset]))


def encode_get_battery() -> bytes:
    return encode_command(Cmd.GET_BATTERY)


def encode_get_status() -> bytes:
    return encode_command(Cmd.GET_STATUS)


def encode_set_rtc(ticks: int) -> bytes:
    return encode_command(Cmd.SET_RTC, struct.pack("<Q", ticks))


def encode_get_rtc() -> bytes:
    return encode_command(Cmd.GET_RTC)


def encode_set_name(name: str) -> bytes:
    raw = name.encode("ascii")
    if len(raw) > 12:
        raise ValueError(f"device name {name!r} is longer than 12 characters")
    return bytes([Cmd.SET_NAME, len(raw)]) + raw


def encode_get_name() -> bytes:
    return encode_command(Cmd.GET_NAME)


def encode_set_exp_id(exp_id: str) -> bytes:
    raw = exp_id.encode("ascii")
    if len(raw) > 12:
        raise ValueError(f"experiment id {exp_id!r} is longer than 12 characters")
    return bytes([Cmd.SET_EXP_ID, len(raw)]) + raw


def encode_get_exp_id() -> bytes:
    return encode_command(Cmd.GET_EXP_ID)


def encode_start_logging() -> bytes:
    return encode_command(Cmd.START_LOGGING)


def encode_stop_logging() -> bytes:
    return encode_command(Cmd.STOP_LOGGING)


def encode_set_instream_ack(enabled: bool) -> bytes:
    return encode_command(Cmd.SET_INSTREAM_ACK, bytes([1 if enabled else 0]))


def encode_set_crc(mode: int) -> bytes:
    return encode_command(Cmd.SET_CRC, bytes([mode]))


def iter_commands(data: bytes) -> list[int]:
    """Command codes in a byte string of concatenated commands (arguments skipped)."""
    codes: list[int] = []
    i = 0
    while i < len(data):
        code = data[i]
        arg = COMMAND_ARG_BYTES.get(code, 0)
        if arg is None:  # length-prefixed string
            arg = 1 + (data[i + 1] if i + 1 < len(data) else 0)
        codes.append(code)
        i += 1 + arg
    return codes


# --- response payloads -------------------------------------------------------------------------


FIRMWARE_NAMES = {1: "BtStream", 2: "SDLog", 3: "LogAndStream"}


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


_LOOKAHEAD_OK = frozenset((DATA_PACKET, ACK, INSTREAM))
_CANDIDATES = frozenset((DATA_PACKET, ACK, NACK, INSTREAM))


def _next_candidate(arr: npt.NDArray[np.uint8], p: int) -> int:
    """Index of the next byte at or after ``p`` that can start an item while streaming."""
    rest = arr[p : p + 1024]
    hits = np.flatnonzero((rest == DATA_PACKET) | (rest >= NACK) | (rest == INSTREAM))
    return p + int(hits[0]) if hits.size else p + rest.shape[0]


# --- decoder items -----------------------------------------------------------------------------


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


class Decoder:
    """Incremental framing of a Shimmer3 byte stream.

    ``feed(data)`` returns the items completed so far, in stream order. Data packets need the
    layout (from the inquiry) and the sampling divider; without them only ACKs and responses are
    recognised. ``streaming`` selects what other bytes can mean: while streaming only data
    packets, ``FF``/``FE`` and ``8A`` in-stream responses; otherwise responses to commands.

    Validation of a data packet candidate: it starts with ``00`` and the byte after it is
    ``00``, ``FF``, ``8A`` (Java look-ahead). With CRC on, the CRC decides. Without, its timestamp
    must be one sampling period (the divider, ± ``tolerance_ticks``) after the previous accepted
    packet or before the next candidate (so after a gap or a reconnection a packet may wait for
    its successor). A packet alone between two losses is dropped.
    Bytes that fit nothing are skipped one at a time; each skipped run counts as a resync.
    """

    def __init__(
        self,
        layout: PacketLayout | None = None,
        divider: int | None = None,
        *,
        streaming: bool = False,
        tolerance_ticks: int = 2,
    ) -> None:
        self.layout = layout
        self.divider = divider
        self.streaming = streaming
        self.tolerance_ticks = tolerance_ticks
        self._buf = bytearray()
        self._last_ts: int | None = None  # raw timestamp of the last accepted packet
        self._last_ticks = 0
        self._skipping = False
        self._expected: list[list[int]] = []  # [response code, packets seen since]
        self._after_ack = False
        self.expect_window_packets = 256
        # a run that follows the last packet without a byte between must not jump further
        self.max_contiguous_jump_ticks = 32768
        self._offset = 0  # stream offset of the buffer's first byte
        self._end_offset: int | None = None  # stream offset after the last accepted packet
        self.max_run_packets = 4096  # candidates examined per step (bounds work after a resync)
        self._window = 16
        self.packets = 0
        self.lost_packets = 0
        self.resyncs = 0
        self.discarded_bytes = 0

    # -- configuration --

    def set_layout(self, layout: PacketLayout, divider: int) -> None:
        """Set (or change) the packet layout and divider; the unwrap state is kept."""
        self.layout = layout
        self.divider = divider

    def new_segment(self, *, elapsed_ticks: int | None = None) -> None:
        """Start a new stream segment (after a reconnection): the next packet is accepted on
        its own timestamp grid. ``elapsed_ticks`` (host-measured) resolves roll-overs longer
        than the timestamp range."""
        self._segment_hint = elapsed_ticks
        self._new_segment = True

    _segment_hint: int | None = None
    _new_segment = False

    def expect(self, code: int) -> None:
        """Announce that a response ``code`` follows the ACK of a command just sent, so it is
        recognised even while streaming (LogAndStream answers between data packets).
        Expectations lapse after ``expect_window_packets`` data packets."""
        self._expected.append([int(code), 0])

    def expect_command(self, command: bytes) -> None:
        """:meth:`expect` the response of every command in ``command`` (bytes sent)."""
        for code in iter_commands(command):
            resp = COMMAND_RESPONSE.get(code)
            if resp is not None and resp not in INSTREAM_RESPONSES:
                self.expect(resp)

    def reset_buffer(self) -> None:
        """Forget undecoded bytes and expected responses (the timestamp state is kept)."""
        self.discarded_bytes += len(self._buf)
        self._offset += len(self._buf)
        self._buf.clear()
        self._expected.clear()
        self._after_ack = False

    @property
    def pending_bytes(self) -> int:
        return len(self._buf)

    # -- decoding --

    def feed(self, data: bytes) -> list[DecoderItem]:
        if data:
            self._buf += data
        return self._run(final=False)

    def flush(self) -> list[DecoderItem]:
        """Decode what is left at the end of a stream (a final packet is accepted on the
        previous one's grid without waiting for a successor); the rest is discarded."""
        items = self._run(final=True)
        if self._buf:
            self.discarded_bytes += len(self._buf)
            self._offset += len(self._buf)
            self._buf.clear()
        return items

    def _run(self, *, final: bool) -> list[DecoderItem]:
        items: list[DecoderItem] = []
        buf = bytes(self._buf)
        arr = np.frombuffer(buf, dtype=np.uint8)
        p = 0
        n = len(buf)
        while p < n:
            b = buf[p]
            if b == DATA_PACKET and self.layout is not None and self.divider:
                la = p + self.layout.size
                if (la < n and buf[la] not in _LOOKAHEAD_OK) or self._quick_reject(buf, p):
                    if self.streaming:
                        p += self._skip()
                        continue
                    taken, status = 0, "bad"
                else:
                    taken, status = self._data_run(arr, p, final, items)
                if taken:
                    p += taken
                    self._skipping = False
                    self._after_ack = False
                    continue
                if status == "wait":
                    break
                self._after_ack = False
                # status == "bad": fall through to the other interpretations
                if self.streaming:
                    p += self._skip()
                    continue
            if b == ACK:
                items.append(Ack())
                self._skipping = False
                self._after_ack = True
                p += 1
                continue
            after_ack, self._after_ack = self._after_ack, False
            if b == NACK:
                items.append(Nack())
                self._skipping = False
                p += 1
                continue
            if b == INSTREAM:
                if p + 2 > n:
                    if final:
                        p += self._skip()
                        continue
                    break
                code = buf[p + 1]
                length = INSTREAM_RESPONSES.get(code)
                if length is None:
                    p += self._skip()
                    continue
                if p + 2 + length > n:
                    if final:
                        p += self._skip()
                        continue
                    break
                items.append(Response(code, buf[p + 2 : p + 2 + length], in_stream=True))
                self._skipping = False
                p += 2 + length
                continue
            expected = bool(self._expected) and after_ack and self._expected[0][0] == b
            if (not self.streaming or expected) and b in _RESPONSE_LENGTH:
                length = self._response_length(buf, p)
                if length is None:
                    if final:
                        p += self._skip()
                        continue
                    self._after_ack = after_ack
                    break
                if expected:
                    self._expected.pop(0)
                if length < 0:
                    p += self._skip()
                    continue
                items.append(Response(b, buf[p + 1 : p + 1 + length]))
                self._skipping = False
                p += 1 + length
                continue
            p += self._skip()
            if self.streaming and p < n and buf[p] not in _CANDIDATES:
                nxt = _next_candidate(arr, p)
                self.discarded_bytes += nxt - p
                p = nxt
        del self._buf[:p]
        self._offset += p
        return items

    def _quick_reject(self, buf: bytes, p: int) -> bool:
        """True when the candidate at ``p`` is sure to fail the timestamp check: not one period
        after the last accepted packet and not one period before the timestamp one packet on.
        (A scalar pre-check that spares the vectorised path most false candidates.)"""
        layout = self.layout
        if layout is None or layout.crc_bytes or not self.divider:
            return False
        tsb = layout.timestamp_bytes
        size = layout.size
        if p + size + 1 + tsb > len(buf):
            return False
        mod = layout.timestamp_modulus
        ts0 = int.from_bytes(buf[p + 1 : p + 1 + tsb], "little")
        last = None if self._new_segment else self._last_ts
        if last is not None and abs((ts0 - last) % mod - self.divider) <= self.tolerance_ticks:
            return False
        ts1 = int.from_bytes(buf[p + size + 1 : p + size + 1 + tsb], "little")
        return abs((ts1 - ts0) % mod - self.divider) > self.tolerance_ticks

    def _skip(self) -> int:
        if not self._skipping:
            self.resyncs += 1
            self._skipping = True
        self.discarded_bytes += 1
        return 1

    def _response_length(self, buf: bytes, p: int) -> int | None:
        """Payload length of the response at ``p``; None = need more bytes; -1 = invalid."""
        kind = _RESPONSE_LENGTH[buf[p]]
        if isinstance(kind, int):
            return kind if p + 1 + kind <= len(buf) else None
        if p + 2 > len(buf):
            return None
        if kind == "len":
            length = 1 + buf[p + 1]
        else:  # inquiry
            if p + 8 > len(buf):
                return None
            length = 8 + buf[p + 7]
        return length if p + 1 + length <= len(buf) else None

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
        window = self._window
        n_full = min((total - p) // size, window)
        if n_full == 0:
            return 0, ("bad" if final else "wait")
        heads = arr[p : p + n_full * size + 1 : size]  # heads of candidates + look-ahead byte
        is_head = heads[:n_full] == DATA_PACKET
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
            tail_ack = bool(nxt[k - 1] == ACK and p + k * size + 1 == total)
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
        rows = np.lib.stride_tricks.as_strided(
            arr[p:], shape=(k, size), strides=(size, 1), writeable=False
        ).copy()
        self._waiting = False
        skipped = None if self._end_offset is None else self._offset + p - self._end_offset
        if layout.crc_bytes:
            crc = _crc16_rows(rows[:, : layout.body_size])
            got = rows[:, layout.body_size].astype(np.int64)
            want = crc & 0xFF
            if layout.crc_bytes == 2:
                got = got | rows[:, layout.body_size + 1].astype(np.int64) << 8
                want = crc
            first_bad = np.flatnonzero(got != want)
            accept = int(first_bad[0]) if first_bad.size else k
            if accept:
                accept = self._crc_run_plausible(layout.timestamps(rows[:accept]), skipped)
        else:
            accept = self._grid_check(
                layout.timestamps(rows),
                open_end=open_end,
                tail_ack=tail_ack and final,
                skipped=skipped,
            )
        # examine few candidates after a problem, more while the stream is clean
        if accept == window:
            self._window = min(window * 4, self.max_run_packets)
        elif accept < k or bad.size:
            self._window = 16
        if accept == 0:
            return 0, ("wait" if self._waiting else "bad")
        self._emit(rows[:accept], items)
        self._end_offset = self._offset + p + accept * size
        return accept * size, "ok"

    _waiting = False

    def _crc_run_plausible(self, ts: npt.NDArray[np.int64], skipped: int | None) -> int:
        """How many leading CRC-valid candidates also have plausible timestamps: each a whole
        number of periods after the one before (a CRC can collide, on a corrupted packet or a
        misaligned one, 1 in 65 536 for CRC-16), no further than the bytes in between allow."""
        assert self.layout is not None and self.divider
        k = ts.shape[0]
        ok = np.ones(k, dtype=bool)
        if not (self._last_ts is None or self._new_segment) and skipped is not None:
            assert self._last_ts is not None
            room = (skipped // self.layout.size + 1) * self.divider
            ok[0] = bool(self._on_grid(np.array([ts[0] - self._last_ts]), room)[0])
        if k > 1:
            ok[1:] = self._on_grid(np.diff(ts), 0)
        bad = np.flatnonzero(~ok)
        return int(bad[0]) if bad.size else k

    def _on_grid(self, d: npt.NDArray[np.int64], room_ticks: int) -> npt.NDArray[np.bool_]:
        """Timestamp steps ``d`` that are a whole number of periods forward (± tolerance), at
        most ``max_contiguous_jump_ticks + room_ticks``: packets the unit dropped."""
        assert self.layout is not None and self.divider
        div, tol = self.divider, self.tolerance_ticks
        f = d % self.layout.timestamp_modulus
        r = f % div
        near = np.minimum(r, div - r) <= tol
        return (f > tol) & near & (f <= self.max_contiguous_jump_ticks + room_ticks)

    def _grid_check(
        self,
        ts: npt.NDArray[np.int64],
        *,
        open_end: bool,
        tail_ack: bool = False,
        skipped: int | None = None,
    ) -> int:
        """How many leading candidates (raw timestamps ``ts``) pass the timestamp check.

        A candidate passes when its timestamp is exactly one sampling period (± tolerance)
        after the previous accepted packet or before the next candidate. The period link rules
        out false alignments inside packets: a timestamp read one byte off is a multiple of the
        divider but not one period from its neighbours. With ``open_end`` a last candidate
        without a link to its predecessor is undecided (``_waiting`` is set). With
        ``tail_ack`` (flushing a stream that ends with a packet and a single ACK, as after a
        stop) the last candidate needs no link: the look-ahead is all there will be.

        ``skipped`` is the number of bytes between the last accepted packet and the first
        candidate. When it is a whole number of packets, those were most likely corrupted
        packets, so a first candidate claiming to be one period after the last accepted one
        is not believed on that link alone (its timestamp is likely corrupted too). When no
        byte lies between them, the first candidate may not jump further than
        ``max_contiguous_jump_ticks`` (nor backwards): only its successor could vouch for
        such a jump, and two corrupted timestamps can vouch for each other; nor may it leave
        the sampling grid (a whole number of periods): the unit samples on a timer."""
        assert self.layout is not None and self.divider
        mod = self.layout.timestamp_modulus
        div = self.divider
        tol = self.tolerance_ticks
        k = ts.shape[0]

        def one_period(d: npt.NDArray[np.int64]) -> npt.NDArray[np.bool_]:
            return np.abs(d % mod - div) <= tol

        fresh = self._last_ts is None or self._new_segment
        prev = np.zeros(k, dtype=bool)
        if not fresh:
            assert self._last_ts is not None
            size = self.layout.size
            prev[0] = bool(one_period(np.array([ts[0] - self._last_ts]))[0])
            if skipped is not None and skipped > 0 and skipped % size == 0:
                prev[0] = False
            step = np.array([ts[0] - self._last_ts])
            if skipped == 0 and not prev[0] and not self._on_grid(step, 0)[0]:
                return 0  # a jump between contiguous packets off the grid
        nxt = np.zeros(k, dtype=bool)
        if k > 1:
            g = one_period(np.diff(ts))
            prev[1:] = g
            nxt[:-1] = g
        ok = prev | nxt
        if k > 1:  # inside a run the candidates are contiguous too
            ok[1:] &= prev[1:] | self._on_grid(np.diff(ts), 0)
        if tail_ack:
            ok[-1] = True
        known = np.ones(k, dtype=bool)
        if not ok[-1] and open_end:
            known[-1] = False
        stop = np.flatnonzero(~ok | ~known)
        m = int(stop[0]) if stop.size else k
        if m == 0:
            self._waiting = not bool(known[0])
        return m

    def _emit(self, rows: npt.NDArray[np.uint8], items: list[DecoderItem]) -> None:
        assert self.layout is not None and self.divider
        ts = self.layout.timestamps(rows)
        mod = self.layout.timestamp_modulus
        if self._last_ts is None:
            d0 = int(ts[0])
            base = 0
        else:
            d0 = int((ts[0] - self._last_ts) % mod)
            base = self._last_ticks
            if self._new_segment and self._segment_hint is not None:
                # add the roll-overs the timestamp cannot show
                wraps = max(0, round((self._segment_hint - d0) / mod))
                d0 += wraps * mod
        deltas = np.empty(ts.shape[0], dtype=np.int64)
        deltas[0] = d0
        if ts.shape[0] > 1:
            deltas[1:] = np.diff(ts) % mod
        ticks = base + np.cumsum(deltas)
        lost = np.maximum(np.rint(deltas / self.divider).astype(np.int64) - 1, 0)
        if self._last_ts is None:
            lost[0] = 0
        self._last_ts = int(ts[-1])
        self._last_ticks = int(ticks[-1])
        self._new_segment = False
        self._segment_hint = None
        self.packets += int(ts.shape[0])
        if self._expected:
            for e in self._expected:
                e[1] += int(ts.shape[0])
            self._expected = [e for e in self._expected if e[1] <= self.expect_window_packets]
        self.lost_packets += int(lost.sum())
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
