"""Byte-exact request/response tests from the public vectors of the protocol notes (§2, §6)."""

import numpy as np
import pytest

from shimmerlive.device import calibration as cal
from shimmerlive.device import protocol as P
from shimmerlive.device.unit import UnitConfig, default_unit

H = bytes.fromhex


def _decode(data: bytes, **kw) -> list:
    d = P.Decoder(**kw)
    return d.feed(data) + d.flush()


def test_request_encoders_match_the_vectors():
    assert P.encode_get_sampling_rate() == H("03")
    assert P.encode_set_sampling_rate(P.sampling_divider(512)) == H("05 40 00")
    assert P.encode_set_sampling_rate(P.sampling_divider(51.2)) == H("05 80 02")
    assert P.encode_set_sampling_rate(P.sampling_divider(5.12)) == H("05 00 19")
    assert P.encode_set_sensors(P.Sensor.GYRO | P.Sensor.INT_A13 | P.Sensor.PRESSURE) == H(
        "08 40 01 04"
    )
    assert P.encode_set_sensors(P.IMU_SENSORS) == H("08 E0 30 00")
    assert P.encode_set_sensors(P.Sensor.ACCEL_LN) == H("08 80 00 00")
    assert P.encode_set_rtc(10 * 32768) == H("8F 00 00 05 00 00 00 00 00")
    assert P.encode_set_instream_ack(False) == H("A3 00")
    assert P.encode_get_daughter_card_id(3, 0) == H("66 03 00")
    assert P.encode_inquiry() == H("01")
    assert P.encode_start_streaming() == H("07")
    assert P.encode_stop_streaming() == H("20")
    assert P.encode_get_all_calibration() == H("2C")
    assert P.encode_get_fw_version() == H("2E")
    assert P.encode_get_hw_version() == H("3F")
    assert P.encode_get_battery() == H("95")
    assert P.encode_get_status() == H("72")
    assert P.encode_get_rtc() == H("91")
    assert P.encode_get_name() == H("7B")
    assert P.encode_set_name("S_PPG") == H("79 05 53 5F 50 50 47")
    assert P.encode_set_range("gyro", 3) == H("49 03")
    assert P.encode_get_range("accel_wr") == H("0B")
    assert P.encode_set_range("mag", 1) == H("37 01")
    assert P.encode_set_range("gsr", 4) == H("21 04")
    assert P.encode_set_rate("gyro", 0x9B) == H("4C 9B")
    assert P.encode_set_config_bytes(H("4D 6C 0D 08")) == H("0E 4D 6C 0D 08")
    assert P.encode_set_calibration("gyro", b"\x01" * 21) == b"\x14" + b"\x01" * 21
    assert P.encode_get_calibration("accel_wr") == H("1C")
    assert P.encode_start_logging() == H("92") and P.encode_stop_logging() == H("93")
    assert P.encode_set_crc(2) == H("8B 02")
    with pytest.raises(ValueError):
        P.encode_command(P.Cmd.SET_SAMPLING_RATE, b"\x01")


def test_responses_decode_to_the_documented_values():
    items = _decode(H("FF 04 40 00"))
    assert items == [P.Ack(), P.Response(0x04, H("40 00"))]
    assert P.CLOCK_HZ / P.parse_sampling_rate(items[1].payload) == 512

    items = _decode(H("FF 02 40 00 01 FF 01 09 01 01 12"))
    inq = P.parse_inquiry(items[1].payload)
    assert (inq.divider, inq.config, inq.buffer_size, inq.channel_ids) == (
        64,
        H("01FF0109"),
        1,
        (0x12,),
    )
    cfg = UnitConfig(channel_ids=inq.channel_ids).with_config_bytes(inq.config)
    assert cfg.gyro_range == 1 and cfg.gsr_range == 4 and cfg.exp_power

    items = _decode(H("FF 2F 03 00 00 00 0B 00 FF 25 03"))
    fw = P.FirmwareVersion.from_payload(items[1].payload)
    assert str(fw) == "LogAndStream v0.11.0" and fw.timestamp_bytes == 3
    assert P.parse_u8(items[3].payload) == 3

    items = _decode(H("FF 90 1F B1 93 09 00 00 00 00"))
    assert P.parse_rtc(items[1].payload) == 160674079

    items = _decode(H("FF 7A 05 53 5F 50 50 47"))
    assert P.parse_string(items[1].payload) == "S_PPG"

    items = _decode(H("FF 8A 94 2E 0B 80"), streaming=True)
    assert items[1] == P.Response(0x94, H("2E 0B 80"), in_stream=True)
    raw, charger = P.parse_battery(items[1].payload)
    assert (raw, charger) == (2862, 0x80)
    assert float(cal.adc_to_mv(raw) * 1.988) == pytest.approx(4168.246153846154)

    items = _decode(H("FF 8A 71 25"), streaming=True)
    status = P.parse_status(items[1].payload)
    assert [k for k, v in status.items() if v] == ["docked", "rtc_set", "sd_in"]

    items = _decode(H("FF 65 03 1F 06 00"))
    assert items[1] == P.Response(0x65, H("03 1F 06 00"))


def test_all_calibration_vector_gives_new_imu_defaults():
    ln = H("08CD 08CD 08CD 005C 005C 005C 00 9C 00 9C 00 00 00 00 9C")
    gyro = H("0000 0000 0000 1996 1996 1996 00 9C 00 9C 00 00 00 00 9C")
    wr = H("0000 0000 0000 0687 0687 0687 00 9C 00 64 00 00 00 00 9C")
    items = _decode(b"\xff\x2d" + ln + gyro + b"\x00" * 21 + wr)
    assert items[1].code == 0x2D and len(items[1].payload) == 84
    cals = cal.parse_all_calibration(items[1].payload, chipset="lsm303ah", ranges={"gyro": 1})
    for sensor in cal.SENSORS:
        want = cal.default_calibration(sensor, 1 if sensor == "gyro" else 0, chipset="lsm303ah")
        assert cals[sensor] == want, sensor
    # and the default unit answers with exactly these bytes (the mag block as the AH default)
    assert default_unit().calibration_payload()[:42] == ln + gyro
    assert default_unit().calibration_payload()[63:] == wr


def test_data_packets_of_the_vectors():
    layout = P.PacketLayout((0x12,), timestamp_bytes=3)
    rows = np.frombuffer(H("00 DE D0 B2 26 07 00 1E D1 B2 FC 06 00 25 13 F4 4A 07"), np.uint8)
    rows = rows.reshape(3, 6)
    assert layout.timestamps(rows).tolist() == [11718878, 11718942, 15995685]
    assert layout.decode(rows)["int_adc_a13"].tolist() == [1830, 1788, 1866]
    items = _decode(
        H("00 DE D0 B2 26 07 00 1E D1 B2 FC 06"), layout=layout, divider=64, streaming=True
    )
    assert len(items) == 1 and items[0].timestamps.tolist() == [11718878, 11718942]
    assert items[0].lost.tolist() == [0, 0]


def test_channel_order_and_packet_size():
    ah = P.channels_for_sensors(P.IMU_SENSORS, "lsm303ah")
    assert bytes(ah) == H("00 01 02 03 0A 0B 0C 04 05 06 07 08 09")
    assert P.PacketLayout(ah, 3).size == 30
    dl = P.channels_for_sensors(P.IMU_SENSORS, "lsm303dlhc")
    assert bytes(dl)[-3:] == H("07 09 08")
    assert P.channel_spec(0x07, "lsm303dlhc").dtype == ">i2"
    assert P.channel_spec(0x07, "lsm303ah").dtype == "<i2"
    assert P.PacketLayout(ah, 2).size == 29


def test_every_channel_decodes_with_its_type_and_byte_order():
    ids = tuple(P.CHANNELS)
    layout = P.PacketLayout(ids, 3)
    rng = np.random.default_rng(3)
    values = {}
    for spec in layout.specs:
        bits = 8 * spec.size
        lo, hi = (
            (-(1 << (bits - 1)), (1 << (bits - 1)) - 1)
            if spec.dtype[1] == "i"
            else (0, (1 << bits) - 1)
        )
        values[spec.name] = rng.integers(lo, hi, size=20, endpoint=True)
    data = layout.encode(np.arange(20) * 64, values)
    rows = np.frombuffer(data, np.uint8).reshape(20, layout.size)
    back = layout.decode(rows)
    for name, v in values.items():
        assert back[name].tolist() == v.tolist(), name
    # spot-check byte order against numpy's own interpretation
    gyro_off = layout.offsets[ids.index(0x0A)]
    assert back["gyro_x"][0] == np.frombuffer(rows[0, gyro_off : gyro_off + 2].tobytes(), ">i2")[0]
    p_off = layout.offsets[ids.index(0x1B)]
    b = rows[0, p_off : p_off + 3]
    assert back["pressure"][0] == (int(b[0]) << 16) | (int(b[1]) << 8) | int(b[2])


def test_crc_matches_reference_implementation():
    # a direct transcription of the notes' per-byte rule, checked against the implementation
    def ref(data: bytes) -> int:
        crc = 0xB0CA
        if len(data) % 2:
            data += b"\x00"
        for b in data:
            crc = ((crc << 8) | (crc >> 8)) & 0xFFFF
            crc ^= b
            crc ^= (crc & 0xFF) >> 4
            crc ^= (crc << 12) & 0xFFFF
            crc ^= (crc & 0xFF) << 5
        return crc

    for data in (b"", b"\x00", H("00 DE D0 B2 26 07"), bytes(range(31))):
        assert P.crc16(data) == ref(data)
    rows = np.frombuffer(bytes(range(60)), np.uint8).reshape(4, 15)
    assert P._crc16_rows(rows).tolist() == [P.crc16(r.tobytes()) for r in rows]


def test_unsolicited_ack_and_instream_between_packets():
    cfg = default_unit()
    layout = cfg.layout()
    ticks = np.arange(6) * cfg.divider
    rows = np.frombuffer(layout.encode(ticks, {}), np.uint8).reshape(6, layout.size)
    stream = (
        rows[:2].tobytes() + H("FF") + rows[2:4].tobytes() + H("FF 8A 71 12") + rows[4:].tobytes()
    )
    d = P.Decoder(layout, cfg.divider, streaming=True)
    items = d.feed(stream) + d.flush()
    kinds = [type(i).__name__ for i in items]
    kinds = [k for j, k in enumerate(kinds) if j == 0 or k != kinds[j - 1]]
    assert kinds == ["DataPackets", "Ack", "DataPackets", "Ack", "Response", "DataPackets"]
    assert sum(len(i) for i in items if isinstance(i, P.DataPackets)) == 6
    assert d.resyncs == 0 and d.lost_packets == 0


def test_expected_responses_are_recognised_while_streaming():
    cfg = default_unit()
    layout = cfg.layout()
    rows = np.frombuffer(layout.encode(np.arange(6) * cfg.divider, {}), np.uint8).reshape(6, -1)
    inquiry = cfg.inquiry_payload()
    stream = rows[:3].tobytes() + b"\xff\x02" + inquiry + rows[3:].tobytes()
    d = P.Decoder(layout, cfg.divider, streaming=True)
    d.expect_command(P.encode_inquiry() + P.encode_get_battery())  # battery is in-stream
    items = d.feed(stream) + d.flush()
    responses = [i for i in items if isinstance(i, P.Response)]
    assert responses == [P.Response(0x02, inquiry)]
    assert sum(len(i) for i in items if isinstance(i, P.DataPackets)) == 6
    # without the expectation the same bytes are skipped as garbage, costing no packet
    d = P.Decoder(layout, cfg.divider, streaming=True)
    items = d.feed(stream) + d.flush()
    assert not [i for i in items if isinstance(i, P.Response)]
    assert sum(len(i) for i in items if isinstance(i, P.DataPackets)) == 6
    assert d.resyncs >= 1


def test_every_query_is_answered_and_framed_exactly():
    from shimmerlive.device.emulator import Firmware

    fw = Firmware(default_unit(), None)
    args = {P.Cmd.GET_DAUGHTER_CARD_ID: b"\x03\x00"}
    for cmd, resp in P.COMMAND_RESPONSE.items():
        request = P.encode_command(cmd, args.get(cmd, b""))
        out = fw.receive(request, 1000)
        assert out[:1] == b"\xff", hex(cmd)
        d = P.Decoder(streaming=True)
        d.expect_command(request)
        items = d.feed(out) + d.flush()
        assert items[0] == P.Ack() and len(items) == 2, hex(cmd)
        assert items[1].code == resp, hex(cmd)
        assert items[1].in_stream == (resp in P.INSTREAM_RESPONSES), hex(cmd)
        assert d.discarded_bytes == 0 and d.resyncs == 0, hex(cmd)
    # the setting commands answer with the ACK alone
    for request in (
        P.encode_set_sampling_rate(320),
        P.encode_set_sensors(P.IMU_SENSORS),
        P.encode_set_config_bytes(default_unit().config_bytes()),
        P.encode_set_range("gyro", 2),
        P.encode_set_name("LEFT"),
        P.encode_set_rtc(5),
        P.encode_set_instream_ack(False),
        P.encode_command(P.Cmd.PING),
    ):
        assert fw.receive(request, 2000) == b"\xff", request.hex()
    assert fw.config.divider == 320 and fw.config.gyro_range == 2 and fw.config.name == "LEFT"
    assert fw.config.calibration["gyro"].sensitivity[0] == 32.8
