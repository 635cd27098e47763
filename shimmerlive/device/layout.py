"""Shimmer3 data packets: the sensor bitmap, the channel table, the packet layout and the CRC.

Pure codec, no I/O:

* :class:`Sensor` — bits of the 3-byte sensor bitmap (``SET_SENSORS``);
* :data:`CHANNELS` / :func:`channel_spec` — every Shimmer3 channel ID with size, type and byte
  order (the magnetometer's depends on the chip set), :func:`channels_for_sensors` — the order
  the firmware puts them in a packet;
* :class:`PacketLayout` — ``00 | timestamp | channels… | [CRC]`` from the inquiry's channel list,
  with vectorised :meth:`PacketLayout.decode` / :meth:`PacketLayout.encode` of many packets;
* :func:`crc16` — the optional CRC of LogAndStream ≥ 0.13.7.
"""

from __future__ import annotations

import binascii
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
import numpy.typing as npt

from shimmerlive.errors import ProtocolError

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
ADC_CHANNELS = frozenset(
    (
        "ext_adc_a7",
        "ext_adc_a6",
        "ext_adc_a15",
        "int_adc_a1",
        "int_adc_a12",
        "int_adc_a13",
        "int_adc_a14",
        "strain_high",
        "strain_low",
    )
)
"""Channels of the MCU's 12-bit ADC that carry a voltage (calibrated to mV)."""
U12_CHANNELS = ADC_CHANNELS | {"accel_ln_x", "accel_ln_y", "accel_ln_z", "battery"}
"""Every channel of the MCU's 12-bit ADC: its counts never exceed 4095."""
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

CRC_INIT = 0xB0CA


def crc16(data: bytes) -> int:
    """Shimmer CRC-16 (init 0xB0CA; an odd length is padded with one 0x00 byte).

    The firmware's byte-wise rule is CRC-16/CCITT (polynomial 0x1021, MSB first), which the
    standard library computes in C (:func:`binascii.crc_hqx`)."""
    if len(data) % 2:
        data = bytes(data) + b"\x00"
    return binascii.crc_hqx(data, CRC_INIT)


def crc16_rows(rows: npt.NDArray[np.uint8]) -> npt.NDArray[np.int64]:
    """:func:`crc16` of each row of an (n, m) byte array: one C call per row, or the per-byte
    rule vectorised across rows for thousands of them (faster from about 2 000 rows)."""
    n, m = rows.shape
    if m % 2:
        rows = np.concatenate([rows, np.zeros((n, 1), dtype=np.uint8)], axis=1)
        m += 1
    if n >= 2048:
        crc = np.full(n, CRC_INIT, dtype=np.int64)
        for j in range(m):
            crc = ((crc >> 8) | (crc << 8)) & 0xFFFF
            crc ^= rows[:, j]
            crc ^= (crc & 0xFF) >> 4
            crc ^= (crc << 12) & 0xFFFF
            crc ^= (crc & 0xFF) << 5
        return crc
    buf = memoryview(np.ascontiguousarray(rows, dtype=np.uint8).tobytes())
    step = binascii.crc_hqx
    return np.fromiter(
        (step(buf[i * m : (i + 1) * m], CRC_INIT) for i in range(n)), dtype=np.int64, count=n
    )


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
        return self.decode_fields(packets)

    def decode_fields(
        self, packets: npt.NDArray[np.uint8], names: Sequence[str] | None = None
    ) -> dict[str, npt.NDArray[np.int64]]:
        """Raw integer values of the channels ``names`` (all: ``None``), by channel name."""
        rows = np.ascontiguousarray(packets, dtype=np.uint8)
        view = rows.view(self._struct_dtype()).reshape(rows.shape[0])
        out: dict[str, npt.NDArray[np.int64]] = {}
        for spec in self.specs:
            if names is not None and spec.name not in names:
                continue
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
            crc = crc16_rows(out)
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
