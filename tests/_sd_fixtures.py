"""Builders of small Shimmer3 SD-log files for the input tests (facts from the protocol notes §6.2).

The two records and calibration blocks are the public pyshimmer test facts of a LogAndStream
v0.11.0 file from "Shimmer_952D"; everything else in the header is filled the way the firmware
fills it (0xFF where nothing is written).
"""

from __future__ import annotations

import struct

HEADER = 256

CAL_WR = bytes.fromhex("0020FFF3FF6601A101B101B10064FF9C00FF02009C")
CAL_GYRO = bytes.fromhex("FF85FFE3FFDD1624169F17210064FE640003E7019F")
CAL_MAG = bytes.fromhex("000000000000029B029B029B009C0064000000009C")
CAL_LN = bytes.fromhex("07FD081707F100530053005300640064000202FF9C")

RECORD_1 = bytes.fromhex("58498FA107850770071E0B800080001F8028FF0C03DCF9A1015F017FFE")
RECORD_2 = bytes.fromhex("184B8F500759075B09170B800080002623E4FE5405EC00960154018DFE")

# Consensys values of the first record (protocol notes §6.2)
FIRST_LN = (-1.7896263181474399, -1.108433734939759, 1.5295086784563283)
FIRST_WR = (-1.8637842870225032, -0.5623487095825224, 3.2375511040978875)
FIRST_GYRO = (-565.3051084816477, -575.9778268659081, -1.2554929072602476)
FIRST_MAG = (0.5262368815592203, -0.6251874062968515, 0.5772113943028485)
FIRST_BATTERY_MV = 4169.96336996337
SECOND_LN = (-2.2014639927161666, -2.0843373493975905, -4.384631689492878)


def sd_header(
    *,
    divider: int = 448,
    sensors: bytes = b"\xe0\x30\x00",
    config: bytes = b"\x4d\x6c\x0d\x08",
    trial_config: int = 0x00,
    firmware: tuple[int, int, int, int] = (3, 0, 11, 0),
    hardware: int = 3,
    mac: bytes = bytes.fromhex("00066680952D"),
    daughter_card: bytes = b"\xff\xff\xff",
    calibration: dict[str, bytes] | None = None,
    rtc_diff_ticks: int = 0,
    initial_ts: int = 0,
) -> bytes:
    h = bytearray(b"\xff" * HEADER)
    h[0:2] = struct.pack("<H", divider)
    h[2] = 1
    h[3:6] = sensors
    h[8:12] = config
    h[16] = trial_config
    h[17] = 0
    h[24:30] = mac
    h[30:32] = struct.pack(">H", hardware)
    h[34:40] = struct.pack(">HHBB", *firmware)
    h[44:52] = struct.pack(">Q", rtc_diff_ticks)
    cals = {"accel_wr": CAL_WR, "gyro": CAL_GYRO, "mag": CAL_MAG, "accel_ln": CAL_LN}
    cals.update(calibration or {})
    for name, off in (("accel_wr", 0x4C), ("gyro", 0x61), ("mag", 0x76), ("accel_ln", 0x8B)):
        h[off : off + 21] = cals[name]
    h[214:217] = daughter_card
    h[251] = (initial_ts >> 32) & 0xFF
    h[252:256] = struct.pack("<I", initial_ts & 0xFFFFFFFF)
    return bytes(h)


def sd_file(records: list[bytes] | None = None, **header: object) -> bytes:
    recs = records if records is not None else [RECORD_1, RECORD_2]
    return sd_header(**header) + b"".join(recs)  # type: ignore[arg-type]
