"""The pty firmware emulator against the project's session and against pyshimmer."""

import logging
import struct
import threading
import time

import numpy as np
import pytest
import serial

from shimmerlive.device import framing as F
from shimmerlive.device import protocol as P
from shimmerlive.device.emulator import EmulatedShimmer, Firmware, Signals, builtin_signals
from shimmerlive.device.link import LinkReplay
from shimmerlive.device.session import DeviceSession, SessionSettings
from shimmerlive.device.unit import BTSTREAM, StreamDecoder, UnitConfig, default_unit, raw_values
from shimmerlive.errors import DeviceError, DeviceTimeout, UsageError
from shimmerlive.records import LinkGap, RawChunk, SampleBlock

SPEED = 10.0


def _collect(session, *, samples, timeout_s=10.0):
    """Read until ``samples`` samples arrived (or fail after ``timeout_s``)."""
    items = []
    deadline = time.monotonic() + timeout_s
    while sum(len(i) for i in items if isinstance(i, SampleBlock)) < samples:
        assert time.monotonic() < deadline, "timed out waiting for samples"
        items += session.read()
    return items


def _blocks(items):
    return [i for i in items if isinstance(i, SampleBlock)]


def _cat(blocks, name):
    return np.concatenate([b.channels[name] for b in blocks])


def _expected(sig, config, seq, name):
    """The values the unit holds for signal samples ``seq`` after quantisation."""
    from shimmerlive.device.unit import TRIAXIAL

    chans = {k: np.asarray(v)[seq] for k, v in sig.channels.items()}
    raw = raw_values(config, chans, len(seq))
    u = np.stack([raw[a] for a in TRIAXIAL[name]], axis=1)
    return config.calibration[name].calibrate(u)


def test_session_initialises_configures_and_streams_exact_values():
    sig = builtin_signals(51.2, 30)
    with EmulatedShimmer(signals=sig, speed=SPEED) as emu:  # noqa: SIM117
        with DeviceSession(emu.port, label="right") as s:
            cfg = s.initialise()
            assert str(cfg.firmware) == "LogAndStream v0.16.0"
            assert cfg.chipset == "lsm303ah" and cfg.name == "Shimmer_E2A0"
            assert cfg.sample_rate_hz == 51.2 and cfg.timestamp_bytes == 3
            cfg = s.configure(rate_hz=100.0, ranges={"gyro": 2})
            assert cfg.divider == 328 and cfg.sample_rate_hz == pytest.approx(32768 / 328)
            assert cfg.gyro_range == 2 and cfg.calibration["gyro"].sensitivity[0] == 32.8
            cfg = s.configure(rate_hz=51.2, ranges={"gyro": 1})
            s.start()
            items = _collect(s, samples=100)
            s.stop()
            items += s.read()
            info = s.device_info()
    blocks = _blocks(items)
    seq = np.concatenate([b.seq for b in blocks])
    assert seq.tolist() == list(range(len(seq)))
    np.testing.assert_allclose(_cat(blocks, "gyro"), _expected(sig, cfg, seq, "gyro"), atol=1e-9)
    np.testing.assert_allclose(
        _cat(blocks, "accel_ln"), _expected(sig, cfg, seq, "accel_ln"), atol=1e-9
    )
    assert info.device == "right" and info.inquiry == cfg.inquiry_payload()


def test_recorded_bytes_replay_to_the_same_samples():
    chunks = []
    with EmulatedShimmer(signals=builtin_signals(), speed=SPEED) as emu:  # noqa: SIM117
        with DeviceSession(emu.port, label="r", raw_sink=chunks.append) as s:
            s.initialise()
            s.start()
            live = _blocks(_collect(s, samples=60))
            s.request_battery()
            live += _blocks(_collect(s, samples=90))
            s.stop()
            live += _blocks(s.read())
            info = s.device_info()
            battery = s.battery_mv
    assert battery == pytest.approx(3900, abs=2)
    replay = LinkReplay("r")
    blocks = [b for c in chunks for b in replay.add(c)] + replay.finish()
    assert np.array_equal(
        np.concatenate([b.seq for b in blocks]), np.concatenate([b.seq for b in live])
    )
    np.testing.assert_array_equal(_cat(blocks, "gyro"), _cat(live, "gyro"))
    assert replay.link.decoder.resyncs == 0 and info.device == "r"
    assert replay.link.crc_bytes == 2  # the session switched the CRC on, and replay knows


def test_btstream_two_byte_timestamps_and_stop_ack_after_last_packet():
    fw = Firmware(default_unit(firmware=BTSTREAM), builtin_signals())
    assert fw.receive(P.encode(P.Cmd.START_STREAMING), 0) == b"\xff"
    rows, _ticks, trailer = fw.due(3 * 640)
    assert rows.shape == (3, 29) and trailer == b""  # 2-byte timestamp: 1 + 2 + 26
    assert fw.receive(P.encode(P.Cmd.STOP_STREAMING), 3 * 640) == b""  # no ACK yet
    rows, _ticks, trailer = fw.due(3 * 640 + 1)
    assert rows.shape[0] == 1 and trailer == b"\xff" and not fw.streaming
    assert fw.receive(P.encode(P.Cmd.GET_BATTERY), 0) == b""  # a LogAndStream-only command


def test_logandstream_ack_between_packets_and_nack_on_v1():
    fw = Firmware(default_unit(), builtin_signals())
    fw.receive(P.encode(P.Cmd.START_STREAMING), 0)
    assert fw.receive(P.encode(P.Cmd.GET_BATTERY), 700)[:3] == b"\xff\x8a\x94"
    assert fw.receive(P.encode(P.Cmd.STOP_STREAMING), 800) == b"\xff" and not fw.streaming
    fw1 = Firmware(default_unit(firmware=P.FirmwareVersion(3, 1, 0, 0)), None)
    fw1.receive(P.encode(P.Cmd.START_STREAMING), 0)
    assert fw1.receive(P.encode(P.Cmd.SET_SAMPLING_RATE, 64), 10) == b"\xfe"
    assert fw1.config.divider == 640


def test_a_clock_set_to_its_largest_value_streams_on():
    """A set-RTC of 2⁶⁴ − 1 among garbage bytes overflowed the emulator's int64 ticks: its
    thread died, the link stayed open and silent."""
    fw = Firmware(default_unit(), builtin_signals())
    fw.receive(b"\x8f" + b"\xff" * 8, 0)
    fw.receive(P.encode(P.Cmd.START_STREAMING), 10)
    rows, ticks, _ = fw.due(3 * 640 + 10)
    assert rows.shape[0] == 3
    # the packets' 3-byte timestamps are the clock's low bytes: 2⁶⁴ − 1 + ticks − 0
    stamps = (
        rows[:, 1].astype(np.int64)
        | rows[:, 2].astype(np.int64) << 8
        | (rows[:, 3].astype(np.int64) << 16)
    )
    assert stamps.tolist() == [(int(t) - 1) % (1 << 24) for t in ticks]
    assert fw.receive(P.encode(P.Cmd.GET_RTC), 3 * 640)[-8:] == struct.pack(
        "<Q", (3 * 640 - 1) % (1 << 64)
    )


def test_unit_refusing_a_setting_raises_a_device_error():
    with EmulatedShimmer(default_unit(firmware=P.FirmwareVersion(3, 1, 0, 0)), speed=SPEED) as emu:  # noqa: SIM117
        with DeviceSession(emu.port) as s:
            s.initialise()
            s.start()
            with pytest.raises(DeviceError, match="refused"):
                s.request(P.encode(P.Cmd.SET_SAMPLING_RATE, 64))


def test_two_emulators_at_once(tmp_path):
    a = EmulatedShimmer(
        default_unit(name="LEFT"), builtin_signals(), speed=SPEED, link=str(tmp_path / "a")
    )
    b = EmulatedShimmer(
        default_unit(name="RIGHT", divider=320),
        builtin_signals(102.4),
        speed=SPEED,
        link=str(tmp_path / "b"),
    )
    with a, b:  # noqa: SIM117
        with DeviceSession(a.port, label="left") as sa, DeviceSession(b.port, label="right") as sb:
            assert sa.initialise().name == "LEFT"
            assert sb.initialise().name == "RIGHT"
            sa.start()
            sb.start()
            ia = _collect(sa, samples=40)
            ib = _collect(sb, samples=80)
    assert {blk.device for blk in _blocks(ia)} == {"left"}
    assert {blk.device for blk in _blocks(ib)} == {"right"}


def test_hangup_is_survived_with_a_correctly_counted_gap(tmp_path, caplog):
    caplog.set_level(logging.WARNING, logger="shimmerlive.device.session")
    sig = builtin_signals(51.2, 60)
    settings = SessionSettings(backoff_initial_s=0.05, command_timeout_s=2.0)
    with (
        EmulatedShimmer(
            signals=sig, speed=SPEED, faults="hangup@2+1", link=str(tmp_path / "s")
        ) as emu,
        DeviceSession(emu.port, label="r", settings=settings) as s,
    ):
        cfg = s.configure(ranges={"gyro": 2})  # must be restored after the reconnection
        s.start()
        items = []
        deadline = time.monotonic() + 15
        while not (s.reconnects and sum(len(b) for b in _blocks(items)) > 200):
            assert time.monotonic() < deadline
            items += s.read()
        assert s.config.gyro_range == 2
    assert emu.hangups == 1
    # the loss and the reconnection: a warning each, naming the unit by its label
    warned = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert any(m.startswith("r: link to ") and "reconnecting for up to" in m for m in warned)
    assert any(m.startswith("r: reconnected to ") for m in warned), warned
    gaps = [i for i in items if isinstance(i, LinkGap)]
    assert len(gaps) == 1 and gaps[0].reason.startswith("link lost")
    blocks = _blocks(items)
    seq = np.concatenate([b.seq for b in blocks])
    assert np.all(np.diff(seq) > 0)
    jump = np.flatnonzero(np.diff(seq) > 1)
    assert len(jump) == 1
    # the gap spans the 1 s (device time) the link was down, plus reconnection time
    assert gaps[0].lost_samples == seq[jump[0] + 1] - seq[jump[0]] - 1 >= 51
    # (streaming restarts on a new phase of the sample clock: within half a period)
    period = 1 / cfg.sample_rate_hz
    assert abs(gaps[0].end_s - gaps[0].start_s - (gaps[0].lost_samples + 1) * period) <= period / 2
    # the samples after the gap are the signal's samples at those indices: the count is right
    np.testing.assert_allclose(_cat(blocks, "gyro"), _expected(sig, cfg, seq, "gyro"), atol=1e-9)


def test_a_stall_for_good_is_a_unit_lost_after_the_reconnection_time():
    settings = SessionSettings(
        stream_timeout_s=0.5, reconnect_for_s=1.0, command_timeout_s=0.3, backoff_initial_s=0.1
    )
    with EmulatedShimmer(signals=builtin_signals(), speed=SPEED, faults="stall@1") as emu:  # noqa: SIM117
        with DeviceSession(emu.port, settings=settings) as s:
            s.initialise()
            s.start()
            items = []
            deadline = time.monotonic() + 15
            t0 = None
            with pytest.raises(DeviceError, match=r"link lost for good.*1 s of reconnection"):
                while True:
                    assert time.monotonic() < deadline
                    got = s.read()
                    if got == [] and t0 is None and items:
                        t0 = time.monotonic()
                    items += got
            gave_up = time.monotonic()
            sent = emu.firmware.samples_sent
    got = sum(len(b) for b in _blocks(items))
    assert got == sent >= 51  # nothing already received was lost
    # handed over, then 0.5 s to notice the stall and 1 s of attempts (each up to 0.3 s more)
    assert t0 is not None and gave_up - t0 < 3.0


def test_a_unit_that_answers_but_sends_no_data_is_lost_after_the_reconnection_time():
    """The signal ends (the unit stops streaming) but every command is answered: each
    reconnection succeeds and brings nothing; after the reconnection time it is lost for good
    (it used to reconnect for ever)."""
    settings = SessionSettings(
        stream_timeout_s=0.3, reconnect_for_s=1.0, command_timeout_s=0.3, backoff_initial_s=0.05
    )
    sig = builtin_signals(51.2, 2)
    with (
        EmulatedShimmer(signals=sig, speed=SPEED) as emu,
        DeviceSession(emu.port, settings=settings) as s,
    ):
        s.initialise()
        s.start()
        items: list = []
        deadline = time.monotonic() + 20
        with pytest.raises(DeviceError, match=r"answers its commands but has sent no data"):
            while True:
                assert time.monotonic() < deadline, "never declared lost"
                items += s.read()
        sent = emu.firmware.samples_sent
    assert s.reconnects >= 1  # it did reconnect, and those reconnections brought no data
    assert sum(len(b) for b in _blocks(items)) == sent  # nothing received was lost


def test_a_stall_is_followed_by_reconnection_and_streaming_goes_on():
    sig = builtin_signals(51.2, 60)
    settings = SessionSettings(stream_timeout_s=0.3, command_timeout_s=0.5, backoff_initial_s=0.05)
    with (
        EmulatedShimmer(signals=sig, speed=SPEED, faults="stall@2+8") as emu,
        DeviceSession(emu.port, label="r", settings=settings) as s,
    ):
        cfg = s.initialise()
        s.start()
        items = []
        deadline = time.monotonic() + 20
        while not (s.reconnects and sum(len(b) for b in _blocks(items)) > 300):
            assert time.monotonic() < deadline
            items += s.read()
    gaps = [i for i in items if isinstance(i, LinkGap)]
    assert [g.reason for g in gaps] == ["stalled; reconnected"]
    blocks = _blocks(items)
    seq = np.concatenate([b.seq for b in blocks])
    assert np.all(np.diff(seq) > 0) and gaps[0].lost_samples >= 8 * 51
    np.testing.assert_allclose(_cat(blocks, "gyro"), _expected(sig, cfg, seq, "gyro"), atol=1e-9)


def test_byte_faults_are_counted_and_survived():
    sig = builtin_signals(51.2, 60)
    with EmulatedShimmer(signals=sig, speed=20.0, faults="drop=0.05,garbage=0.05:8,seed=3") as emu:  # noqa: SIM117
        with DeviceSession(emu.port) as s:
            cfg = s.initialise()
            s.start()
            items = _collect(s, samples=400)
            lost, resyncs = s.lost_samples, s.decoder.resyncs  # before close() reads more
    blocks = _blocks(items)
    seq = np.concatenate([b.seq for b in blocks])
    assert lost > 0 and resyncs > 0
    assert seq[-1] + 1 - len(seq) == lost  # every missing index was counted
    gaps = [i for i in items if isinstance(i, LinkGap)]
    assert sum(g.lost_samples for g in gaps) == lost
    np.testing.assert_allclose(_cat(blocks, "gyro"), _expected(sig, cfg, seq, "gyro"), atol=1e-9)


def test_emulator_streams_a_recording_with_the_same_raw_values():
    cfg = default_unit(chipset="lsm303dlhc", mag_range=1)
    info = cfg.device_info("x")
    n = 200
    from shimmerlive.device.unit import encode_samples, sample_ticks

    rng = np.random.default_rng(5)
    chans = {
        k: rng.normal(0, s, (n, 3))
        for k, s in (("gyro", 80), ("accel_ln", 3), ("accel_wr", 3), ("mag", 0.4))
    }
    data = encode_samples(cfg, sample_ticks(n, cfg.divider), chans)
    sig = Signals.from_recording(info, data)
    fw = Firmware(UnitConfig.from_device_info(info), sig)
    fw.receive(P.encode(P.Cmd.START_STREAMING), 0)
    rows, _, _ = fw.due(10**9)
    orig = np.frombuffer(data, np.uint8).reshape(n, -1)
    assert rows.shape[0] == n
    np.testing.assert_array_equal(rows[:, 4:], orig[: rows.shape[0], 4:])  # same raw channel bytes


def test_pyshimmer_reads_the_emulator_like_a_unit():
    pytest.importorskip("pyshimmer")
    from pyshimmer import ShimmerBluetooth
    from pyshimmer.dev.channels import EChannelType

    with EmulatedShimmer(signals=builtin_signals(), speed=SPEED) as emu:
        emu.record_tx = True
        ser = serial.Serial(emu.port, 115200, timeout=None)
        shim = ShimmerBluetooth(ser)
        shim.initialize()
        try:
            _fw_type, fw_ver = shim.get_firmware_version()
            assert (fw_ver.major, fw_ver.minor) == (0, 16)
            rate, _, channels = shim.get_inquiry()
            assert rate == pytest.approx(51.2)
            assert EChannelType.GYRO_MPU9150_X in channels and len(channels) == 13
            packets = []
            enough = threading.Event()

            def on_packet(p):
                packets.append(p)
                if len(packets) >= 50:
                    enough.set()

            shim.add_stream_callback(on_packet)
            shim.start_streaming()
            assert enough.wait(10)
            shim.stop_streaming()
        finally:
            shim.shutdown()
        sent = b"".join(emu.tx_log)
    info = default_unit().device_info("x")
    dec = StreamDecoder(info)
    d = F.Decoder(dec.layout, 640, streaming=True)
    batches = [i for i in d.feed(sent) + d.flush() if isinstance(i, F.DataPackets)]
    ours_raw = dec.layout.decode(np.concatenate([b.packets for b in batches]))
    ts = np.concatenate([b.timestamps for b in batches]).tolist()
    pairs = [
        ("gyro_x", EChannelType.GYRO_MPU9150_X),
        ("gyro_z", EChannelType.GYRO_MPU9150_Z),
        ("accel_ln_x", EChannelType.ACCEL_LN_X),
        ("accel_wr_y", EChannelType.ACCEL_LSM303DLHC_Y),
        ("mag_z", EChannelType.MAG_LSM303DLHC_Z),
        ("battery", EChannelType.VBATT),
    ]
    assert len(packets) >= 50
    for p in packets:
        i = ts.index(p[EChannelType.TIMESTAMP])
        for ours, theirs in pairs:
            assert ours_raw[ours][i] == p[theirs], ours


def test_real_unit_preset_answers_with_its_calibration():
    from shimmerlive.device.emulator import real_unit_952d

    fw = Firmware(real_unit_952d(), None)
    out = fw.receive(
        P.encode(P.Cmd.GET_ALL_CALIBRATION) + P.encode(P.CALIBRATION_COMMANDS["gyro"][1]), 0
    )
    assert out[:2] == b"\xff\x2d" and len(out) == 2 + 84 + 2 + 21
    assert out[2 + 42 : 2 + 63] == bytes.fromhex("000000000000029B029B029B009C0064000000009C")
    assert out[-21:] == bytes.fromhex("FF85FFE3FFDD1624169F17210064FE640003E7019F")
    inq = P.parse_inquiry(fw.receive(P.encode(P.Cmd.INQUIRY), 0)[2:])
    assert inq.divider == 448 and inq.config == bytes.fromhex("4D6C0D08")


def test_unsolicited_status_mid_stream_costs_no_data():
    with (
        EmulatedShimmer(signals=builtin_signals(), speed=SPEED) as emu,
        DeviceSession(emu.port) as s,
    ):
        s.initialise()
        s.start()
        items = _collect(s, samples=30)
        emu.dock(True)
        deadline = time.monotonic() + 10
        while not any(r.code == P.Resp.STATUS for r in s.stream.responses):
            assert time.monotonic() < deadline
            items += s.read()
        items += _collect(s, samples=30)
        status = [r for r in s.stream.responses if r.code == P.Resp.STATUS][-1]
    assert P.parse_status(status.payload)["docked"]
    seq = np.concatenate([b.seq for b in _blocks(items)])
    assert seq.tolist() == list(range(len(seq))) and s.decoder.resyncs == 0


def test_silent_port_and_missing_port_give_clear_errors(tmp_path):
    import os
    import tty

    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        settings = SessionSettings(command_timeout_s=0.3)
        with (
            DeviceSession(os.ttyname(slave), settings=settings) as s,
            pytest.raises(DeviceTimeout, match=r"no ACK to command 0x2E within 0\.3 s"),
        ):
            s.initialise()
    finally:
        os.close(master)
        os.close(slave)
    with pytest.raises(DeviceError, match=r"cannot open serial port .*shimmerlive ports"):
        DeviceSession(str(tmp_path / "nothing")).open()
    # a file, a folder or a device that is no terminal, given as the port, is named as such
    (tmp_path / "notes.txt").write_text("x")
    for path, what in ((tmp_path / "notes.txt", "a file, not"), (tmp_path, "a folder, not"),
                       ("/dev/null", "a device but not a serial port")):  # fmt: skip
        with pytest.raises(DeviceError, match=f"{path}: it is {what}"):
            DeviceSession(str(path)).open()


@pytest.mark.skipif(not hasattr(__import__("os"), "openpty"), reason="POSIX pseudo-terminals")
def test_a_port_another_session_has_open_is_refused_and_the_first_goes_on():
    import os
    import tty

    from shimmerlive.device.transport import SerialTransport

    master, slave = os.openpty()
    tty.setraw(slave)
    first = SerialTransport(os.ttyname(slave))
    try:
        first.open()
        second = SerialTransport(os.ttyname(slave))
        with pytest.raises(DeviceError, match=r"another program .* has it open; close that one"):
            second.open()
        assert not second.is_open
        os.write(master, b"\xff\x01")  # the first still gets every byte
        assert first.read() == b"\xff\x01"
    finally:
        first.close()
        os.close(master)
        os.close(slave)


def test_session_handshake_matches_a_real_session_byte_for_byte():
    from shimmerlive.device.firmware import session_handshake

    cases = [
        (default_unit(), 2),  # LogAndStream 0.16: the session switches the CRC on
        (default_unit(), 0),  # ... unless told not to
        (default_unit(firmware=BTSTREAM, chipset="lsm303dlhc"), 2),  # BtStream has no CRC
    ]
    for cfg, crc in cases:
        chunks = []
        with (
            EmulatedShimmer(cfg, speed=SPEED) as emu,
            DeviceSession(
                emu.port, raw_sink=chunks.append, settings=SessionSettings(crc_bytes=crc)
            ) as s,
        ):
            s.initialise()
            s.start()
            s.stop()
        want = session_handshake(cfg, crc_bytes=crc)
        raw = [c for c in chunks if isinstance(c, RawChunk)]
        tx = b"".join(c.data for c in raw if c.direction == "tx")
        rx = b"".join(c.data for c in raw if c.direction == "rx")
        assert tx.startswith(b"".join(d for k, d in want if k == "tx"))
        assert rx.startswith(b"".join(d for k, d in want if k == "rx"))
        assert (b"\x8b\x02" in tx) == (crc == 2 and cfg.firmware.ident == 3)


def test_initialise_while_the_unit_is_already_streaming():
    # a unit left streaming (e.g. by a crashed client): its data must not be taken for answers
    sig = builtin_signals(512.0, 30)
    with EmulatedShimmer(default_unit(divider=64), sig, speed=1.0) as emu:
        emu.inject_command(P.encode(P.Cmd.START_STREAMING))
        assert emu.streamed.wait(5)
        with DeviceSession(emu.port) as s:
            cfg = s.initialise()
            assert str(cfg.firmware) == "LogAndStream v0.16.0" and cfg.divider == 64
            assert not emu.firmware.streaming


def test_btstream_session_across_two_second_rollovers():
    sig = builtin_signals(51.2, 60)
    cfg = default_unit(firmware=BTSTREAM)
    with EmulatedShimmer(cfg, sig, speed=20.0) as emu, DeviceSession(emu.port) as s:
        got = s.initialise()
        assert got.timestamp_bytes == 2
        s.start()
        items = _collect(s, samples=400)  # ≈ 7.8 s: three roll-overs of the 16-bit timestamp
        s.stop()
    blocks = _blocks(items)
    seq = np.concatenate([b.seq for b in blocks])
    t = np.concatenate([b.t_s for b in blocks])
    assert seq.tolist() == list(range(len(seq)))
    np.testing.assert_allclose(np.diff(t), 640 / 32768)
    np.testing.assert_allclose(_cat(blocks, "gyro"), _expected(sig, got, seq, "gyro"), atol=1e-9)


class _ScriptedLink:
    """A transport on a pure :class:`Firmware`, with bytes to slip in before a reply."""

    def __init__(self, fw, port="scripted"):
        self.fw, self.port = fw, port
        self.ticks = 0
        self.before_reply: dict[int, bytes] = {}
        self.sent: list[bytes] = []
        self._rx = bytearray()

    def open(self):
        pass

    def close(self):
        pass

    def write(self, data):
        self.sent.append(bytes(data))
        self._rx += self.before_reply.pop(data[0], b"") + self.fw.receive(data, self.ticks)

    def read(self, max_bytes=65536):
        self.ticks += 64
        rows, _, trailer = self.fw.due(self.ticks)
        self._rx += rows.tobytes() + trailer
        out, self._rx = bytes(self._rx[:max_bytes]), self._rx[max_bytes:]
        if not out:
            time.sleep(0.005)
        return out


def test_a_reply_held_back_by_a_stray_packet_head_arrives_once_the_line_is_quiet():
    # a 00 byte just before the stop's ACK looks like the head of a packet still arriving;
    # the framing waits for its end, which never comes: the session decodes it on quiet
    fw = Firmware(default_unit(divider=64), builtin_signals(512.0, 30))
    link = _ScriptedLink(fw)
    settings = SessionSettings(command_timeout_s=1.5, settle_s=0.1)
    with DeviceSession("scripted", settings=settings, transport_factory=lambda p: link) as s:
        s.initialise()
        s.start()
        got = _collect(s, samples=50)
        link.before_reply[P.Cmd.STOP_STREAMING] = b"\x00\x41"
        s.stop()
        assert not fw.streaming and not s.streaming
        got += _blocks(s.read())
    seq = np.concatenate([b.seq for b in got])
    assert seq.size >= 50 and np.all(np.diff(seq) == 1)
    assert s.stream is not None and s.stream.discarded_bytes == 2


def test_the_one_packet_between_start_and_stop_is_kept_when_the_line_goes_quiet():
    # start's ACK, one packet, stop's ACK: the packet has no neighbour to check its timestamp
    # against, so feeding holds it back; flushing (a quiet line) accepts it on the look-ahead
    cfg = default_unit()
    fw = Firmware(cfg)
    start = fw.receive(P.encode(P.Cmd.START_STREAMING), 0)
    rows, ticks, _ = fw.due(cfg.divider)
    stop = fw.receive(P.encode(P.Cmd.STOP_STREAMING), cfg.divider)
    assert rows.shape[0] == 1 and start == stop == bytes([P.ACK])
    for tail, kept in ((b"", True), (b"\x07", False)):  # anything after the ACK: not a stop
        d = F.Decoder(cfg.layout(), cfg.divider, streaming=True)
        fed = d.feed(start + rows.tobytes() + stop + tail)
        assert [type(i).__name__ for i in fed] == ["Ack"]
        flushed = d.flush()
        packets = [i for i in flushed if isinstance(i, F.DataPackets)]
        assert (len(packets) == 1) is kept
        if kept:
            assert packets[0].timestamps.tolist() == [int(ticks[0]) % (1 << 24)]
            assert isinstance(flushed[-1], F.Ack)


def test_the_battery_is_read_a_second_after_the_start_then_every_period():
    fw = Firmware(default_unit(divider=64), builtin_signals(512.0, 30))
    link = _ScriptedLink(fw)
    clock = [0]

    def read(max_bytes=65536):  # each read takes 10 ms of host time
        clock[0] += 10_000_000
        return _ScriptedLink.read(link, max_bytes)

    link.read = read
    # the first answer comes after a stray FE, which the session takes for a refusal: the
    # stream goes on, and the battery is asked again a period later
    link.before_reply[P.encode(P.Cmd.GET_BATTERY)[0]] = b"\xfe"
    settings = SessionSettings(battery_first_s=1.0, battery_period_s=5.0)
    with DeviceSession(
        "scripted", settings=settings, transport_factory=lambda p: link, clock_ns=lambda: clock[0]
    ) as s:
        s.initialise()
        s.start()
        t0 = clock[0]
        asked = []  # (seconds since the start, battery requests so far)
        while clock[0] - t0 < 12e9:
            s.read()
            asked.append(((clock[0] - t0) / 1e9, link.sent.count(P.encode(P.Cmd.GET_BATTERY))))
        battery = s.battery_mv
        streaming = s.streaming
    assert streaming and asked[-1][0] >= 12.0
    assert max(t for t, k in asked if k == 0) == pytest.approx(1.0, abs=0.05)
    assert [k for t, k in asked if t > 11.5] == [3] * len([t for t, k in asked if t > 11.5])
    assert battery is not None and battery == pytest.approx(fw.battery_mv, abs=2)


def test_the_reads_of_every_unit_fall_on_one_grid():
    # with the CRC on, two units' reads (each on its own thread, here each on its own copy of
    # the clock, its waits ending up to 0.5 ms late) come at the same points of one grid of the
    # clock, so their blocks reach the processing thread together; never more than a period and
    # a sixteenth after the read before
    period = int(SessionSettings().gather_crc_s * 1e9)
    rng = np.random.default_rng(1)
    reads = []
    for start in (37_654_321, 51_000_000):
        clock = [start]

        class _Wait:  # the stop event's wait, on this unit's clock
            def wait(self, timeout_s, clock=clock):
                clock[0] += round(timeout_s * 1e9) + int(rng.integers(0, 500_000))
                return False

        s = DeviceSession("unused", clock_ns=lambda clock=clock: clock[0])
        s.config = default_unit()  # 51.2 Hz
        s.crc_bytes = 2
        s._stop_event = _Wait()
        times = []
        for _ in range(100):
            s._gather()
            times.append(clock[0])
            clock[0] += int(rng.integers(0, 5_000_000))  # the read's own work
        reads.append(np.array(times))
    for times in reads:
        assert np.all(times[1:] % period < 500_000)  # on the grid's points
        assert np.diff(times).max() <= period + period // 16 + 500_000
    assert np.array_equal(reads[0][1:] // period, reads[1][1:] // period)


def _stream_in_thread(source):
    """Run ``source.items()`` on a thread (as the run's reader does); (items, thread, error)."""
    items, error = [], []

    def read():
        try:
            items.extend(source.items())
        except Exception as exc:  # handed to the test
            error.append(exc)

    thread = threading.Thread(target=read, daemon=True)
    thread.start()
    return items, thread, error


@pytest.mark.parametrize(
    "faults, settings",
    [
        # the link drops for long: the session waits in a 10 s back-off
        ("hangup@2+1000", SessionSettings(backoff_initial_s=10.0)),
        # the unit stalls for good: reconnection attempts wait 10 s for each answer
        ("stall@2", SessionSettings(stream_timeout_s=0.3, command_timeout_s=10.0)),
    ],
)
def test_a_stop_request_ends_the_reconnection_within_a_second(faults, settings):
    from shimmerlive.sources.live import DeviceSource

    with EmulatedShimmer(signals=builtin_signals(), speed=SPEED, faults=faults) as emu:
        source = DeviceSource(emu.port, label="r", settings=settings)
        source.connect()
        items, thread, error = _stream_in_thread(source)
        deadline = time.monotonic() + 10
        while not (emu.hangups or emu._stalled_until):
            assert time.monotonic() < deadline
            time.sleep(0.02)
        time.sleep(0.8)  # the loss is noticed, the session is waiting
        t0 = time.monotonic()
        source.request_stop()
        thread.join(5)
        took = time.monotonic() - t0
    assert not thread.is_alive() and not error
    assert took < 1.0
    assert sum(len(b) for b in _blocks(items)) >= 51  # what came before the loss was handed over


# the setup for gait is 16 commands, then the start: the link drops at the first query, in
# reading the layout, at the CRC, and at the start
@pytest.mark.parametrize("command", [2, 6, 12, 17])
def test_a_link_lost_while_the_unit_is_set_up_is_reconnected_and_the_setup_run_again(
    command, caplog
):
    from shimmerlive.sources.live import DeviceSource

    caplog.set_level(logging.WARNING, logger="shimmerlive.device.session")
    settings = SessionSettings(backoff_initial_s=0.05, command_timeout_s=2.0)
    sig = builtin_signals(51.2, 60)
    unit = default_unit(divider=640, sensors=int(P.Sensor.ACCEL_LN))  # not set up for gait
    with EmulatedShimmer(unit, sig, speed=SPEED, faults=f"hangup#{command}+0.5") as emu:
        source = DeviceSource(emu.port, label="r", settings=settings, gait_setup=True)
        source.connect()
        items, thread, error = _stream_in_thread(source)
        deadline = time.monotonic() + 10
        while sum(len(b) for b in _blocks(list(items))) < 100:
            assert time.monotonic() < deadline and not error, error
            time.sleep(0.02)
        source.request_stop()
        thread.join(5)
        assert emu.hangups == 1
        cfg = source.session.config
        assert emu.firmware.config.config_bytes() == cfg.config_bytes()
    assert not error
    # the unit is set up for gait as without the drop, and streams from its first sample
    assert (cfg.accel_wr_range, cfg.gyro_range) == (1, 3)  # LSM303AH ±16 g, ±2000 deg/s
    assert {"accel_ln", "accel_wr", "gyro"} <= {n[: n.rfind("_")] for n in cfg.channel_names}
    assert source.session.crc_bytes == 2
    assert not [i for i in items if isinstance(i, LinkGap)]
    seq = np.concatenate([b.seq for b in _blocks(items)])
    assert seq[0] == 0 and np.all(np.diff(seq) == 1)
    warned = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert any("while setting the unit up; reconnecting for up to 60 s" in m for m in warned)
    assert any(m.startswith("r: reconnected to ") for m in warned), warned


def test_a_link_lost_while_setting_up_without_reconnection_is_a_device_error():
    from shimmerlive.device.transport import LinkLost
    from shimmerlive.sources.live import DeviceSource

    with EmulatedShimmer(signals=builtin_signals(), speed=SPEED, faults="hangup#4+0.5") as emu:
        source = DeviceSource(emu.port, label="r", settings=SessionSettings(reconnect=False))
        with pytest.raises(LinkLost, match="lost"):
            source.connect()
        assert source.session.transport is None  # the port was released


def test_a_stop_request_ends_the_reconnection_of_a_setup():
    from shimmerlive.device.session import StopRequested
    from shimmerlive.sources.live import DeviceSource

    settings = SessionSettings(backoff_initial_s=10.0)
    with EmulatedShimmer(signals=builtin_signals(), speed=SPEED, faults="hangup#4+1000") as emu:
        source = DeviceSource(emu.port, label="r", settings=settings)
        threading.Timer(0.5, source.request_stop).start()
        t0 = time.monotonic()
        with pytest.raises(StopRequested, match="stopped while reconnecting"):
            source.connect()
        assert time.monotonic() - t0 < 2.0


def test_live_samples_carry_host_times_from_the_clock_fit():
    chunks = []
    with (
        EmulatedShimmer(signals=builtin_signals(), speed=SPEED) as emu,
        DeviceSession(emu.port, label="r", raw_sink=chunks.append) as s,
    ):
        s.initialise()
        s.start()
        blocks = _blocks(_collect(s, samples=400))
        fit = s.clock_fit
    host = np.concatenate([b.host_time_ns for b in blocks])
    t = np.concatenate([b.t_s for b in blocks])
    assert all(np.all(np.diff(b.host_time_ns) >= 0) for b in blocks) and host[0] > 0
    # the emulated device clock runs SPEED times faster than the host's (within 2 %: a loaded
    # machine delivers later and later over the two seconds the test runs)
    assert fit is not None and fit.drift_ppm == pytest.approx((SPEED - 1) * 1e6, rel=0.02)
    assert fit.residual_ms < 20.0
    # a sample is mapped close to the moment its bytes arrived, without their jitter
    rx = [c for c in chunks if isinstance(c, RawChunk) and c.direction == "rx"]
    first_rx = min(c.host_time_ns for c in rx)
    assert host[0] >= first_rx - 50_000_000
    late = slice(len(host) // 2, None)  # once the fit has settled
    expected = host[late][0] + (t[late] - t[late][0]) / SPEED * 1e9
    assert np.abs(host[late] - expected).max() < 20e6


def test_the_emulated_clock_drifts_and_starts_where_it_is_told():
    clock = [100.0]
    emu = EmulatedShimmer(drift_ppm=50.0, clock_offset_s=7.0, clock=lambda: clock[0])
    other = EmulatedShimmer(drift_ppm=-50.0, clock=lambda: clock[0])
    emu._t0 = other._t0 = clock[0]
    assert emu.device_ticks() == 7 * 32768
    clock[0] += 1000.0  # host seconds
    assert emu.device_ticks() == int((7 + 1000 * 1.00005) * 32768)
    assert other.device_ticks() - 1000 * 32768 == pytest.approx(-0.05 * 32768, abs=1)
    with pytest.raises(UsageError, match="clock drift"):
        EmulatedShimmer(drift_ppm=float("nan"))


def test_configure_for_gait_sets_the_wide_ranges_and_the_unit_scales_its_counts():
    sig = builtin_signals(102.4, 30)
    with (
        EmulatedShimmer(
            default_unit(divider=320, sensors=int(P.Sensor.ACCEL_LN)), sig, speed=SPEED
        ) as emu,
        DeviceSession(emu.port, label="r") as s,
    ):
        s.initialise()
        cfg = s.configure_for_gait()
        assert (cfg.accel_wr_range, cfg.gyro_range) == (1, 3)  # LSM303AH ±16 g, ±2000 deg/s
        assert {"accel_ln", "accel_wr", "gyro"} <= {n[: n.rfind("_")] for n in cfg.channel_names}
        assert cfg.accel_wr_rate == 5 and cfg.mpu_rate_divider == 77  # 200 Hz, 8000/78 Hz
        assert cfg.calibration["gyro"].sensitivity[0] == 16.4
        assert emu.firmware.config.config_bytes() == cfg.config_bytes()
        s.start()
        blocks = _blocks(_collect(s, samples=200))
    seq = np.concatenate([b.seq for b in blocks])
    np.testing.assert_allclose(_cat(blocks, "gyro"), _expected(sig, cfg, seq, "gyro"), atol=1e-9)
    # ±2000 deg/s in 16 bits: a count is 1/16.4 deg/s, the signal is kept to that
    want = np.asarray(sig.channels["gyro"])[seq]
    assert np.abs(_cat(blocks, "gyro") - want).max() <= 0.5 / 16.4 + 1e-9


def test_a_calibration_written_to_the_unit_is_what_it_reports_and_uses():
    from shimmerlive.device.calibration import Calibration

    chunks = []
    with (
        EmulatedShimmer(signals=builtin_signals(51.2, 60), speed=SPEED) as emu,
        DeviceSession(emu.port, label="r", raw_sink=chunks.append) as s,
    ):
        s.initialise()
        old = s.read_calibration()
        assert old == dict(emu.firmware.config.calibration)
        s.start()
        items = _collect(s, samples=100)
        g = old["gyro"]
        new = Calibration(
            offset=np.array([40.0, -25.0, 12.0]),
            sensitivity=g.sensitivity,
            alignment=g.alignment,
        )
        change = s.write_calibration({"gyro": new})
        items += _collect(s, samples=100)
        s.stop()
        items += s.read()
        reported = s.read_calibration()
    assert reported["gyro"] == emu.firmware.config.calibration["gyro"]
    np.testing.assert_array_equal(reported["gyro"].offset, [40, -25, 12])
    assert change in items and change.calibration[21:42] == new.to_bytes(sensor="gyro")
    gaps = [i for i in items if isinstance(i, LinkGap)]
    assert [g.reason for g in gaps] == ["paused to write the calibration"]
    # the unit encodes with the new offset and the session decodes with it: the same signal
    blocks = _blocks(items)
    seq = np.concatenate([b.seq for b in blocks])
    want = np.asarray(builtin_signals(51.2, 60).channels["gyro"])[seq]
    assert np.abs(_cat(blocks, "gyro") - want).max() < 0.05
    # and replay of the bytes knows when the calibration changed
    replay = LinkReplay("r")
    again = [b for c in chunks for b in replay.add(c)] + replay.finish()
    np.testing.assert_array_equal(_cat(again, "gyro"), _cat(blocks, "gyro"))


def _demo_walk():
    """The demo scenario's signals, unit and the strides of its clean decoding."""
    from shimmerlive.device.unit import encode_packets
    from shimmerlive.sim import load_scenario, simulate
    from shimmerlive.sources.emulated import unit_for_scenario

    scenario = load_scenario("demo")
    res = simulate(scenario, seed=None)
    unit = unit_for_scenario(scenario, res.sample_rate_hz)
    sig = Signals(res.sample_rate_hz, res.channels)
    info = unit.device_info("right")
    dec = StreamDecoder(info)
    clean = dec.feed(encode_packets(unit, res.ticks, res.channels).tobytes()) + dec.flush()
    return unit, sig, _strides(info, clean)


def _strides(info, items):
    from shimmerlive.pipeline.processor import Processor

    proc = Processor(preset="default", devices=[info])
    for item in items:
        if isinstance(item, SampleBlock):
            proc.feed_block(item)
    return proc.finish_outputs()[0].strides


def _stream_corrupted(unit, sig, crc_bytes):
    settings = SessionSettings(crc_bytes=crc_bytes, stream_timeout_s=5.0)
    items = []
    with (
        EmulatedShimmer(unit, sig, speed=40.0, faults="flip=0.01,seed=1") as emu,
        DeviceSession(emu.port, label="right", settings=settings) as s,
    ):
        cfg = s.initialise()
        s.start()
        deadline = time.monotonic() + 30
        quiet_since = None
        while quiet_since is None or time.monotonic() - quiet_since < 0.3:
            assert time.monotonic() < deadline
            got = s.read()
            items += got
            if emu.firmware.finished and not got and not emu._out:
                quiet_since = quiet_since or time.monotonic()
            elif got:
                quiet_since = None
        items += s.finish()
        info, crc, flagged = s.device_info(), s.crc_bytes, s.implausible_samples
    return cfg, info, items, crc, flagged


def _wrong_samples(cfg, sig, blocks):
    """(signal index, wrong?) per decoded sample. Samples are numbered from the first one
    accepted, which is not the signal's first when that packet was corrupted: the offset that
    explains the most samples is taken."""
    seq = np.concatenate([b.seq for b in blocks])
    best = None
    for k0 in range(9):
        idx = seq + k0
        if idx[-1] >= len(sig):
            break
        wrong = np.zeros(idx.shape[0], dtype=bool)
        for name in ("gyro", "accel_ln", "accel_wr", "mag"):
            got = _cat(blocks, name)
            wrong |= np.any(np.abs(got - _expected(sig, cfg, idx, name)) > 1e-9, 1)
        if best is None or wrong.sum() < best[1].sum():
            best = (idx, wrong)
    return best


def test_at_one_percent_byte_corruption_with_crc_no_corrupted_sample_passes():
    unit, sig, clean_strides = _demo_walk()
    cfg, info, items, crc, _ = _stream_corrupted(unit, sig, crc_bytes=2)
    assert crc == 2
    blocks = _blocks(items)
    seq, wrong = _wrong_samples(cfg, sig, blocks)
    assert not wrong.any()
    assert seq.shape[0] > 0.6 * len(sig)  # 1 - 0.99^32 = 28 % of the packets are hit
    strides = _strides(info, items)
    ends = np.array([s.end_s for s in clean_strides])
    assert len(clean_strides) >= 20 and len(strides) >= len(clean_strides) - 2
    # every stride is one of the walk's strides (within half a stride time: lost samples around
    # a mid-stance move its end a little), each at most once: none is a phantom
    half = 0.5 * float(np.median(np.diff(ends)))
    matched = [int(np.argmin(np.abs(ends - stride.end_s))) for stride in strides]
    for stride, i in zip(strides, matched, strict=True):
        assert abs(ends[i] - stride.end_s) < half, stride
    assert len(set(matched)) == len(matched)


def test_without_crc_implausible_jumps_are_flagged_counted_and_marked(caplog):
    unit, sig, clean_strides = _demo_walk()
    with caplog.at_level("WARNING", logger="shimmerlive.device.session"):
        cfg, info, items, crc, flagged = _stream_corrupted(unit, sig, crc_bytes=0)
    assert crc == 0
    _, wrong = _wrong_samples(cfg, sig, _blocks(items))
    assert wrong.mean() > 0.1  # without the CRC, corrupted bytes pass
    # ... and make strides that are not there (the check the CRC passes above fails here)
    ends = np.array([s.end_s for s in clean_strides])
    half = 0.5 * float(np.median(np.diff(ends)))
    phantoms = [s for s in _strides(info, items) if np.abs(ends - s.end_s).min() >= half]
    assert phantoms
    marks = [g for g in items if isinstance(g, LinkGap) and "implausible" in g.reason]
    assert flagged > 0 and sum(int(m.reason.split()[0]) for m in marks) == flagged
    assert all(m.lost_samples == 0 for m in marks)
    logged = [r for r in caplog.records if "implausible jumps" in r.getMessage()]
    assert len(logged) == 1  # logged once
    # named by the unit's label, as every message about a unit (its port is no name of it)
    assert logged[0].getMessage().startswith("right: implausible jumps")


def test_a_call_runs_on_the_reader_thread_and_its_change_is_yielded_in_order():
    from shimmerlive.device.calibration import Calibration
    from shimmerlive.records import CalibrationChange
    from shimmerlive.sources.live import DeviceSource

    with EmulatedShimmer(signals=builtin_signals(51.2, 60), speed=SPEED) as emu:
        source = DeviceSource(emu.port, label="r", duration_s=20.0)
        source.connect()
        items, thread, error = _stream_in_thread(source)
        deadline = time.monotonic() + 10
        while sum(len(b) for b in _blocks(list(items))) < 100:
            assert time.monotonic() < deadline
            time.sleep(0.02)
        old = source.session.config.calibration["gyro"]
        new = Calibration(np.array([5.0, 5.0, 5.0]), old.sensitivity, old.alignment)
        future = source.call(
            lambda s: (threading.current_thread(), s.write_calibration({"gyro": new}))
        )
        ran_on, change = future.result(timeout=10)
        thread.join(10)
    assert ran_on is thread and not error
    assert change in items
    i = items.index(change)
    before = [b for b in items[:i] if isinstance(b, SampleBlock)]
    after = [b for b in items[i:] if isinstance(b, SampleBlock)]
    assert before and after and before[-1].t_s[-1] <= change.t_s < after[0].t_s[0]
    assert isinstance(change, CalibrationChange) and emu.firmware.config.calibration["gyro"] == new


@pytest.mark.parametrize("crc", [2, 0])
@pytest.mark.parametrize("rate_hz", [51.2, 1024.0])
def test_reads_gather_packets_for_a_bounded_time(rate_hz, crc):
    settings = SessionSettings(crc_bytes=crc)
    with EmulatedShimmer(signals=builtin_signals(rate_hz, 30)) as emu:  # noqa: SIM117
        with DeviceSession(emu.port, label="r", settings=settings) as s:
            s.initialise()
            s.configure(rate_hz=rate_hz)
            s.start()
            assert s.crc_bytes == crc
            _collect(s, samples=int(rate_hz * 0.2))  # streaming has settled
            reads, t0 = 0, time.monotonic()
            blocks = []
            while time.monotonic() - t0 < 1.0:
                blocks += _blocks(s.read())
                reads += 1
            s.stop()
    samples = sum(len(b) for b in blocks)
    seq = np.concatenate([b.seq for b in blocks])
    assert np.all(np.diff(seq) == 1)  # nothing lost or repeated by waiting
    assert samples >= 0.8 * rate_hz
    sizes = [len(b) for b in blocks]
    if crc:  # each packet is decided on its CRC: a read every 30 ms hands over what came
        gather = max(settings.gather_crc_s, settings.gather_s * (rate_hz >= 200))
        assert reads <= 1.0 / gather + 2
        assert samples / len(blocks) >= 0.8 * gather * rate_hz
        if rate_hz < 100:
            assert max(sizes) <= 2 and len(blocks) >= 0.8 * samples / 2
    elif rate_hz >= settings.gather_from_hz:
        assert reads <= 1.0 / settings.gather_s + 2  # at most one read per 10 ms
        assert samples / len(blocks) >= 5  # about ten packets a block, not one or two
    else:
        assert len(blocks) >= 0.8 * samples  # a packet is handed over as it comes
