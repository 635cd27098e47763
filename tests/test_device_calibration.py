"""Calibration: the 21-byte blocks, defaults, and the real recorded sample of the notes (§6.2)."""

import numpy as np
import pytest

from shimmerlive.device import calibration as cal
from shimmerlive.device.calibration import Calibration, default_calibration
from shimmerlive.device.unit import StreamDecoder, UnitConfig
from shimmerlive.errors import ProtocolError
from shimmerlive.records import DeviceInfo

H = bytes.fromhex
# Calibration blocks of the Shimmer_952D SD header (pyshimmer test resources, facts only).
LN = H("07FD 0817 07F1 0053 0053 0053 00 64 00 64 00 02 02 FF 9C")
WR = H("0020 FFF3 FF66 01A1 01B1 01B1 00 64 FF 9C 00 FF 02 00 9C")
GYRO = H("FF85 FFE3 FFDD 1624 169F 1721 00 64 FE 64 00 03 E7 01 9F")
MAG = H("0000 0000 0000 029B 029B 029B 00 9C 00 64 00 00 00 00 9C")
RECORD1 = H(
    "58 49 8F A1 07 85 07 70 07 1E 0B 80 00 80 00 1F 80 28 FF 0C 03 DC F9 A1 01 5F 01 7F FE"
)
RECORD2 = H(
    "18 4B 8F 50 07 59 07 5B 09 17 0B 80 00 80 00 26 23 E4 FE 54 05 EC 00 96 01 54 01 8D FE"
)


def _info() -> DeviceInfo:
    # divider 448, config 4D 6C 0D 08, channels of sensors E0 30 00 on an LSM303AH board
    inquiry = H("C001 4D6C0D08 0D 01 00 01 02 03 0A 0B 0C 04 05 06 07 08 09")
    return DeviceInfo(
        device="test",
        firmware="LogAndStream v0.11.0",
        timestamp_bytes=3,
        inquiry=inquiry,
        calibration=LN + GYRO + MAG + WR,
    )


def test_blocks_parse_as_documented():
    ln = Calibration.from_bytes(LN, sensor="accel_ln")
    assert ln.offset.tolist() == [2045, 2071, 2033]
    assert ln.sensitivity.tolist() == [83, 83, 83]
    np.testing.assert_allclose(ln.alignment, [[0, 1, 0], [1, 0, 0.02], [0.02, -0.01, -1]])
    gyro = Calibration.from_bytes(GYRO, sensor="gyro")
    np.testing.assert_allclose(gyro.sensitivity, [56.68, 57.91, 59.21])
    np.testing.assert_allclose(gyro.alignment, [[0, 1, -0.02], [1, 0, 0.03], [-0.25, 0.01, -0.97]])
    for block, sensor in ((LN, "accel_ln"), (WR, "accel_wr"), (GYRO, "gyro"), (MAG, "mag")):
        assert Calibration.from_bytes(block, sensor=sensor).to_bytes(sensor=sensor) == block


def test_real_sample_reproduces_consensys_to_1e9():
    decoder = StreamDecoder(_info())
    blocks = decoder.feed(b"\x00" + RECORD1 + b"\x00" + RECORD2) + decoder.flush()
    assert sum(len(b) for b in blocks) == 2
    b = blocks[0]
    np.testing.assert_allclose(
        b.channels["accel_ln"][0],
        [-1.7896263181474399, -1.108433734939759, 1.5295086784563283],
        rtol=0,
        atol=1e-9,
    )
    np.testing.assert_allclose(
        b.channels["accel_wr"][0],
        [-1.8637842870225032, -0.5623487095825224, 3.2375511040978875],
        rtol=0,
        atol=1e-9,
    )
    np.testing.assert_allclose(
        b.channels["gyro"][0],
        [-565.3051084816477, -575.9778268659081, -1.2554929072602476],
        rtol=0,
        atol=1e-9,
    )
    np.testing.assert_allclose(
        b.channels["mag"][0],
        [0.5262368815592203, -0.6251874062968515, 0.5772113943028485],
        rtol=0,
        atol=1e-9,
    )
    assert b.channels["battery"][0] == pytest.approx(4169.96336996337, abs=1e-9)
    np.testing.assert_allclose(
        b.channels["accel_ln"][1],
        [-2.2014639927161666, -2.0843373493975905, -4.384631689492878],
        rtol=0,
        atol=1e-9,
    )
    assert b.t_s[1] == pytest.approx(448 / 32768)
    assert b.seq.tolist() == [0, 1]


def test_calibrate_uncalibrate_round_trip():
    gyro = Calibration.from_bytes(GYRO, sensor="gyro")
    raw = np.random.default_rng(1).integers(-30000, 30000, size=(50, 3))
    np.testing.assert_allclose(gyro.uncalibrate(gyro.calibrate(raw)), raw, atol=1e-9)


def test_defaults_per_chipset_and_range():
    assert default_calibration("accel_ln", chipset="lsm303ah").offset.tolist() == [2253] * 3
    assert default_calibration("accel_ln", chipset="lsm303dlhc").sensitivity.tolist() == [83] * 3
    # LSM303AH range codes are not monotonic: 1 = ±16 g, 3 = ±8 g
    assert default_calibration("accel_wr", 1, chipset="lsm303ah").sensitivity[0] == 209
    assert default_calibration("accel_wr", 3, chipset="lsm303ah").sensitivity[0] == 418
    assert default_calibration("accel_wr", 1, chipset="lsm303dlhc").sensitivity[0] == 815
    assert default_calibration("gyro", 3).sensitivity[0] == 16.4
    assert default_calibration("gyro", 1).to_bytes(sensor="gyro")[6:8] == (6550).to_bytes(2, "big")
    mag = default_calibration("mag", 1, chipset="lsm303dlhc")
    assert mag.sensitivity.tolist() == [1100, 1100, 980]
    # one g along the z axis of the sensor maps to the expected raw counts and back
    wr = default_calibration("accel_wr", 0, chipset="lsm303ah")
    assert wr.uncalibrate([[0, 0, 9.81]])[0, 2] == pytest.approx(-1671 * 9.81)


def test_invalid_blocks_fall_back_to_defaults():
    payload = b"\xff" * 21 + b"\x00" * 21 + MAG + WR
    cals = cal.parse_all_calibration(payload, chipset="lsm303ah", ranges={"gyro": 2})
    assert cals["accel_ln"] == default_calibration("accel_ln")
    assert cals["gyro"] == default_calibration("gyro", 2)
    assert cals["accel_wr"] == Calibration.from_bytes(WR, sensor="accel_wr")


def test_bad_blocks_raise_project_errors():
    with pytest.raises(ProtocolError):
        Calibration.from_bytes(b"\x01" * 20, sensor="gyro")
    with pytest.raises(ProtocolError, match="singular"):
        Calibration(np.zeros(3), np.zeros(3), np.eye(3))


def test_unit_config_round_trips_through_device_info():
    cfg = UnitConfig(gyro_range=3, accel_wr_range=2, chipset="lsm303dlhc", mag_range=3)
    back = UnitConfig.from_device_info(cfg.device_info("left", "ankle", "left"))
    assert back.inquiry_payload() == cfg.inquiry_payload()
    assert back.calibration_payload() == cfg.calibration_payload()
    assert back.chipset == "lsm303dlhc"
    assert back.gyro_range == 3 and back.accel_wr_range == 2 and back.mag_range == 3
