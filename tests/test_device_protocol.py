"""Byte-exact request/response tests from the public vectors of the protocol notes (§2, §6)."""

import numpy as np
import pytest

from shimmerlive.device import calibration as cal
from shimmerlive.device import framing as F
from shimmerlive.device import protocol as P
from shimmerlive.device.layout import crc16_rows
from shimmerlive.device.unit import UnitConfig, default_unit

H = bytes.fromhex


def _decode(data: bytes, **kw) -> list:
    d = F.Decoder(**kw)
    return d.feed(data) + d.flush()


def test_request_encoders_match_the_vectors():
    C, enc = P.Cmd, P.encode
    assert enc(C.GET_SAMPLING_RATE) == H("03")
    assert enc(C.SET_SAMPLING_RATE, P.sampling_divider(512)) == H("05 40 00")
    assert enc(C.SET_SAMPLING_RATE, P.sampling_divider(51.2)) == H("05 80 02")
    assert enc(C.SET_SAMPLING_RATE, P.sampling_divider(5.12)) == H("05 00 19")
    assert enc(C.SET_SENSORS, P.Sensor.GYRO | P.Sensor.INT_A13 | P.Sensor.PRESSURE) == H(
        "08 40 01 04"
    )
    assert enc(C.SET_SENSORS, P.IMU_SENSORS) == H("08 E0 30 00")
    assert enc(C.SET_SENSORS, P.Sensor.ACCEL_LN) == H("08 80 00 00")
    assert enc(C.SET_RTC, 10 * 32768) == H("8F 00 00 05 00 00 00 00 00")
    assert enc(C.SET_INSTREAM_ACK, 0) == H("A3 00")
    assert enc(C.GET_DAUGHTER_CARD_ID, (3, 0)) == H("66 03 00")
    assert enc(C.INQUIRY) == H("01")
    assert enc(C.START_STREAMING) == H("07")
    assert enc(C.STOP_STREAMING) == H("20")
    assert enc(C.GET_ALL_CALIBRATION) == H("2C")
    assert enc(C.GET_FW_VERSION) == H("2E")
    assert enc(C.GET_HW_VERSION) == H("3F")
    assert enc(C.GET_BATTERY) == H("95")
    assert enc(C.GET_STATUS) == H("72")
    assert enc(C.GET_RTC) == H("91")
    assert enc(C.GET_NAME) == H("7B")
    assert enc(C.SET_NAME, "S_PPG") == H("79 05 53 5F 50 50 47")
    assert P.encode_set_range("gyro", 3) == H("49 03")
    assert enc(P.RANGE_COMMANDS["accel_wr"][1]) == H("0B")
    assert P.encode_set_range("mag", 1) == H("37 01")
    assert P.encode_set_range("gsr", 4) == H("21 04")
    assert enc(C.SET_MPU_RATE, 0x9B) == H("4C 9B")
    assert enc(C.SET_CONFIG_BYTES, H("4D 6C 0D 08")) == H("0E 4D 6C 0D 08")
    assert P.encode_set_calibration("gyro", b"\x01" * 21) == b"\x14" + b"\x01" * 21
    assert enc(P.CALIBRATION_COMMANDS["accel_wr"][1]) == H("1C")
    assert enc(C.START_LOGGING) == H("92") and enc(C.STOP_LOGGING) == H("93")
    assert enc(C.SET_CRC, 2) == H("8B 02")
    for bad_call in (
        lambda: enc(C.SET_SAMPLING_RATE),  # an argument is missing
        lambda: enc(C.INQUIRY, 1),  # a query takes none
        lambda: enc(C.SET_CONFIG_BYTES, b"\x01"),  # 4 bytes, not 1
        lambda: enc(C.SET_SAMPLING_RATE, 70000),  # does not fit in 16 bits
        lambda: enc(C.SET_CRC, 3),  # modes 0, 1, 2
        lambda: enc(C.SET_NAME, "a name longer than 12"),
        lambda: enc(0xEE),  # no such command
    ):
        with pytest.raises(ValueError):
            bad_call()


def test_the_command_table_is_consistent():
    # every opcode once, every response code with one payload length, names as in Cmd
    assert len(P.COMMANDS) == len(P.COMMAND_TABLE) == len(P.Cmd)
    for spec in P.COMMAND_TABLE:
        assert P.Cmd(spec.opcode).name == spec.name
        assert (spec.encoder is None) == (spec.args == 0)
        if spec.response is not None:
            assert P.RESPONSE_LENGTH[spec.response] == spec.response_length
    # the CRC command exists from LogAndStream 0.13.7 on, nowhere on BtStream
    assert P.FirmwareVersion(3, 0, 13, 7).knows(P.Cmd.SET_CRC)
    assert not P.FirmwareVersion(3, 0, 13, 6).knows(P.Cmd.SET_CRC)
    assert not P.FirmwareVersion(1, 0, 7, 0).knows(P.Cmd.SET_CRC)
    assert not P.FirmwareVersion(1, 0, 7, 0).knows(P.Cmd.GET_BATTERY)
    assert P.FirmwareVersion(1, 0, 7, 0).knows(P.Cmd.INQUIRY)
    assert P.iter_commands(H("05 80 02 79 02 41 42 2C 8B 02")) == [0x05, 0x79, 0x2C, 0x8B]


def test_responses_decode_to_the_documented_values():
    items = _decode(H("FF 04 40 00"))
    assert items == [F.Ack(), F.Response(0x04, H("40 00"))]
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
    assert items[1] == F.Response(0x94, H("2E 0B 80"), in_stream=True)
    raw, charger = P.parse_battery(items[1].payload)
    assert (raw, charger) == (2862, 0x80)
    assert float(cal.adc_to_mv(raw) * 1.988) == pytest.approx(4168.246153846154)

    items = _decode(H("FF 8A 71 25"), streaming=True)
    status = P.parse_status(items[1].payload)
    assert [k for k, v in status.items() if v] == ["docked", "rtc_set", "sd_in"]

    items = _decode(H("FF 65 03 1F 06 00"))
    assert items[1] == F.Response(0x65, H("03 1F 06 00"))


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
    assert crc16_rows(rows).tolist() == [P.crc16(r.tobytes()) for r in rows]


def test_unsolicited_ack_and_instream_between_packets():
    cfg = default_unit()
    layout = cfg.layout()
    ticks = np.arange(6) * cfg.divider
    rows = np.frombuffer(layout.encode(ticks, {}), np.uint8).reshape(6, layout.size)
    stream = (
        rows[:2].tobytes() + H("FF") + rows[2:4].tobytes() + H("FF 8A 71 12") + rows[4:].tobytes()
    )
    d = F.Decoder(layout, cfg.divider, streaming=True)
    items = d.feed(stream) + d.flush()
    kinds = [type(i).__name__ for i in items]
    kinds = [k for j, k in enumerate(kinds) if j == 0 or k != kinds[j - 1]]
    assert kinds == ["DataPackets", "Ack", "DataPackets", "Ack", "Response", "DataPackets"]
    assert sum(len(i) for i in items if isinstance(i, F.DataPackets)) == 6
    assert d.resyncs == 0 and d.lost_packets == 0


def test_expected_responses_are_recognised_while_streaming():
    cfg = default_unit()
    layout = cfg.layout()
    rows = np.frombuffer(layout.encode(np.arange(6) * cfg.divider, {}), np.uint8).reshape(6, -1)
    inquiry = cfg.inquiry_payload()
    stream = rows[:3].tobytes() + b"\xff\x02" + inquiry + rows[3:].tobytes()
    d = F.Decoder(layout, cfg.divider, streaming=True)
    d.expect_command(P.encode(P.Cmd.INQUIRY) + P.encode(P.Cmd.GET_BATTERY))  # battery is in-stream
    items = d.feed(stream) + d.flush()
    responses = [i for i in items if isinstance(i, F.Response)]
    assert responses == [F.Response(0x02, inquiry)]
    assert sum(len(i) for i in items if isinstance(i, F.DataPackets)) == 6
    # without the expectation the same bytes are skipped as garbage, costing no packet
    d = F.Decoder(layout, cfg.divider, streaming=True)
    items = d.feed(stream) + d.flush()
    assert not [i for i in items if isinstance(i, F.Response)]
    assert sum(len(i) for i in items if isinstance(i, F.DataPackets)) == 6
    assert d.resyncs >= 1


def test_every_query_is_answered_and_framed_exactly():
    from shimmerlive.device.emulator import Firmware

    fw = Firmware(default_unit(), None)
    args = {P.Cmd.GET_DAUGHTER_CARD_ID: b"\x03\x00"}
    for cmd, resp in P.COMMAND_RESPONSE.items():
        request = bytes([cmd]) + args.get(cmd, b"")
        out = fw.receive(request, 1000)
        assert out[:1] == b"\xff", hex(cmd)
        d = F.Decoder(streaming=True)
        d.expect_command(request)
        items = d.feed(out) + d.flush()
        assert items[0] == F.Ack() and len(items) == 2, hex(cmd)
        assert items[1].code == resp, hex(cmd)
        assert items[1].in_stream == (resp in P.INSTREAM_RESPONSES), hex(cmd)
        assert d.discarded_bytes == 0 and d.resyncs == 0, hex(cmd)
    # the setting commands answer with the ACK alone
    for request in (
        P.encode(P.Cmd.SET_SAMPLING_RATE, 320),
        P.encode(P.Cmd.SET_SENSORS, P.IMU_SENSORS),
        P.encode(P.Cmd.SET_CONFIG_BYTES, default_unit().config_bytes()),
        P.encode_set_range("gyro", 2),
        P.encode(P.Cmd.SET_NAME, "LEFT"),
        P.encode(P.Cmd.SET_RTC, 5),
        P.encode(P.Cmd.SET_INSTREAM_ACK, 0),
        P.encode(P.Cmd.PING),
    ):
        assert fw.receive(request, 2000) == b"\xff", request.hex()
    assert fw.config.divider == 320 and fw.config.gyro_range == 2 and fw.config.name == "LEFT"
    assert fw.config.calibration["gyro"].sensitivity[0] == 32.8
