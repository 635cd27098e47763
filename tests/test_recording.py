"""Recording format v1: round trip, truncation and corruption recovery, bad files, disk full."""

from __future__ import annotations

import errno
import math
import os
import re
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from shimmerlive.errors import RecordingError
from shimmerlive.recording_schema import SCHEMA_VERSION, proto_text
from shimmerlive.records import (
    CalibrationChange,
    DeviceInfo,
    GaitEvent,
    Label,
    LinkGap,
    RawChunk,
    SampleBlock,
    Stride,
)
from shimmerlive.sinks.mcap_recorder import McapRecorder
from shimmerlive.sources.recording import RecordingSource, read_recording

RATE_HZ = 51.2


def _info(device: str = "right", **kw: object) -> DeviceInfo:
    base: dict[str, object] = dict(
        device=device,
        name="Shimmer_E2A0",
        placement="ankle",
        side=device,
        sample_rate_hz=RATE_HZ,
        firmware="LogAndStream v0.16.0",
        hardware="Shimmer3",
        timestamp_bytes=3,
        channels=("accel_ln_x", "accel_ln_y", "accel_ln_z", "gyro_x", "gyro_y", "gyro_z"),
        inquiry=bytes(range(20)),
        calibration=bytes(range(84)),
        ranges={"accel_wr": 0, "gyro": 1, "mag": 0},
        extra={"chipset": "lsm303ah", "divider": "640"},
    )
    base.update(kw)
    return DeviceInfo(**base)  # type: ignore[arg-type]


def _block(device: str, start: int, n: int, *, host: bool = True, mag: bool = True) -> SampleBlock:
    rng = np.random.default_rng(start)
    seq = np.arange(start, start + n, dtype=np.int64)
    channels = {
        "accel_ln": rng.normal(0, 3, (n, 3)) + np.array([0, 0, 9.81]),
        "accel_wr": rng.normal(0, 20, (n, 3)),
        "gyro": rng.normal(0, 100, (n, 3)),
        "battery": rng.uniform(3500, 4200, n),
    }
    if mag:
        channels["mag"] = rng.normal(0, 0.4, (n, 3))
    host_ns = (5_000_000_000 + seq * 19_531_250) if host else None
    return SampleBlock(
        device=device, t_s=seq / RATE_HZ, seq=seq, channels=channels, host_time_ns=host_ns
    )


def _concat(blocks: list[SampleBlock]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    t = np.concatenate([b.t_s for b in blocks]) if blocks else np.zeros(0)
    names = blocks[0].channels if blocks else {}
    return t, {k: np.concatenate([b.channels[k] for b in blocks]) for k in names}


def _write_session(path: Path, *, blocks: int = 20, n: int = 32, flush_every: int = 0) -> dict:
    """A two-device session; returns what was written. ``flush_every`` > 0 flushes that often
    and records the file size after each flush (exact chunk boundaries)."""
    written: dict = {"raw": [], "blocks": {"right": [], "left": []}, "boundaries": []}
    with McapRecorder(
        path, metadata={"scenario": "unit test"}, background_flush=False, chunk_size_bytes=1 << 22
    ) as rec:
        rec.write_raw(RawChunk("right", 4_000_000_000, b"\x01", "tx"))
        rec.write_raw(RawChunk("right", 4_000_100_000, b"\xff\x02" + bytes(range(20)), "rx"))
        rec.add_device(_info("right"))
        rec.add_device(_info("left", extra={}))
        written["raw"] += [
            RawChunk("right", 4_000_000_000, b"\x01", "tx"),
            RawChunk("right", 4_000_100_000, b"\xff\x02" + bytes(range(20)), "rx"),
        ]
        rec.write_label(Label("walk 70 ppm #1", 1.0, None, 123))
        for i in range(blocks):
            for dev in ("right", "left"):
                b = _block(dev, i * n, n)
                rec.write_samples(b)
                written["blocks"][dev].append(b)
            chunk = RawChunk("right", 5_000_000_000 + i * 10**8, bytes([i % 256]) * 40 + b"\x00")
            rec.write_raw(chunk)
            written["raw"].append(chunk)
            if flush_every and (i + 1) % flush_every == 0:
                rec.flush()
                written["boundaries"].append(os.path.getsize(path))
        rec.write_label(Label("walk 70 ppm #1", 1.0, 9.5, 123))
        rec.write_event(GaitEvent("right", "stance_start", 1.25, 64))
        rec.write_event(
            Stride("right", 0, 0, 1.0, 2.1, 1.31, 1.19, 12.5, (1.2, -0.3), stance_time_s=0.6)
        )
        rec.write_event(LinkGap("left", 3.0, 3.5, 25, "link lost"))
        rec.write_event(CalibrationChange("right", 4.0, bytes(84), "gyro bias", 77))
    return written


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("rec") / "session.mcap"
    written = _write_session(path, flush_every=4)
    return path, written


def test_round_trip_every_record_type(session: tuple[Path, dict]) -> None:
    path, written = session
    rec = read_recording(path)
    assert rec.warnings == []
    assert rec.complete
    assert rec.schema_version == SCHEMA_VERSION
    assert rec.metadata == {"scenario": "unit test"}
    assert rec.flush_interval_s == 1.0
    assert rec.devices == [_info("right"), _info("left", extra={})]
    assert rec.raw["right"] == written["raw"]  # exact bytes, times and directions, in order
    for dev in ("right", "left"):
        got_t, got = _concat(rec.samples[dev])
        want_t, want = _concat(written["blocks"][dev])
        np.testing.assert_array_equal(got_t, want_t)
        assert set(got) == set(want)
        for name in want:
            np.testing.assert_array_equal(got[name], want[name])  # doubles: bit exact
        assert rec.samples[dev][0].units["accel_ln"] == "m/s²"
        np.testing.assert_array_equal(
            np.concatenate([b.host_time_ns for b in rec.samples[dev]]),
            np.concatenate([b.host_time_ns for b in written["blocks"][dev]]),
        )
    assert rec.labels == [Label("walk 70 ppm #1", 1.0, 9.5, 123)]
    assert rec.events[0] == GaitEvent("right", "stance_start", 1.25, 64)
    stride = rec.events[1]
    assert isinstance(stride, Stride)
    assert (stride.length_m, stride.position_xy_m, stride.stance_time_s) == (1.31, (1.2, -0.3), 0.6)
    assert math.isnan(stride.foot_clearance_m)
    assert rec.events[2:] == [
        LinkGap("left", 3.0, 3.5, 25, "link lost"),
        CalibrationChange("right", 4.0, bytes(84), "gyro bias", 77),
    ]


def test_open_label_and_missing_channels_survive(tmp_path: Path) -> None:
    path = tmp_path / "open.mcap"
    with McapRecorder(path, background_flush=False) as rec:
        rec.add_device(_info())
        rec.write_samples(_block("right", 0, 10, host=False, mag=False))
        rec.write_samples(_block("right", 10, 5, host=False))
        rec.write_label(Label("standing", 0.0))
    got = read_recording(path)
    assert got.labels == [Label("standing", 0.0, None, 0)]
    first, second = got.samples["right"]  # a new block where the channel set changes
    assert "mag" not in first.channels and "mag" in second.channels
    assert first.host_time_ns is None
    assert len(first) == 10 and len(second) == 5


def test_topics_schemas_and_profile_are_as_documented(session: tuple[Path, dict]) -> None:
    path, _ = session
    with open(path, "rb") as f:
        records = list(StreamReader(f).records)
    header = records[0]
    assert header.profile == SCHEMA_VERSION
    topics = {r.topic: r for r in records if type(r).__name__ == "Channel"}
    assert set(topics) == {
        "/right/raw/tx",
        "/right/raw/rx",
        "/right/config",
        "/left/config",
        "/session/labels",
        "/right/imu",
        "/left/imu",
        "/right/events/gait",
        "/right/events/stride",
        "/left/events/link_gap",
        "/right/events/calibration",
    }
    assert topics["/right/imu"].message_encoding == "protobuf"
    assert topics["/right/raw/rx"].metadata["direction"] == "rx"
    schemas = {r.name for r in records if type(r).__name__ == "Schema"}
    assert "shimmerlive.recording.v1.ImuSample" in schemas
    docs = Path(__file__).parents[1] / "docs" / "recording-format.md"
    if docs.exists():  # the documented .proto text is the one the code builds
        assert proto_text().strip() in docs.read_text()


def _prefix_ok(got: list[SampleBlock], want: list[SampleBlock]) -> int:
    """Assert the read samples are a prefix of the written ones; return their number."""
    got_t, got_ch = _concat(got)
    want_t, want_ch = _concat(want)
    k = got_t.shape[0]
    np.testing.assert_array_equal(got_t, want_t[:k])
    for name, values in got_ch.items():
        np.testing.assert_array_equal(values, want_ch[name][:k])
    return k


def test_truncated_file_yields_everything_before_the_cut(
    session: tuple[Path, dict], tmp_path: Path
) -> None:
    path, written = session
    data = path.read_bytes()
    boundaries = written["boundaries"]
    cuts = sorted(
        {int(boundaries[-1] * f) for f in (0.2, 0.45, 0.7, 0.9)}
        | {boundaries[1], boundaries[-1], boundaries[2] + 7}
    )
    counts = []
    for cut in cuts:
        cut_path = tmp_path / f"cut{cut}.mcap"
        cut_path.write_bytes(data[:cut])
        rec = read_recording(cut_path)
        assert not rec.complete
        assert len(rec.warnings) == 1, rec.warnings
        warning = rec.warnings[0]
        assert str(cut_path) in warning
        assert "read up to sensor time" in warning
        # a killed writer and a file cut afterwards look the same: both losses are said
        assert "if the file itself was cut or copied short, everything after that" in warning
        if cut in boundaries:
            assert "was not closed" in warning
        elif cut == boundaries[2] + 7:
            assert f"ends mid-chunk at byte {cut}" in warning
        else:
            assert "ends mid-" in warning and f"at byte {cut}" in warning
        n_right = _prefix_ok(rec.samples.get("right", []), written["blocks"]["right"])
        _prefix_ok(rec.samples.get("left", []), written["blocks"]["left"])
        assert rec.raw["right"] == written["raw"][: len(rec.raw["right"])]
        assert rec.devices[0] == _info("right")
        counts.append(n_right)
    assert counts == sorted(counts)  # a later cut never reads less
    # Everything flushed before a cut is read: at a boundary after k flushes, 4k blocks.
    assert counts[cuts.index(boundaries[1])] == 2 * 4 * 32
    assert counts[cuts.index(boundaries[2] + 7)] == 3 * 4 * 32


def test_cut_in_the_summary_keeps_all_data(session: tuple[Path, dict], tmp_path: Path) -> None:
    path, written = session
    data = path.read_bytes()
    cut_path = tmp_path / "summary.mcap"
    cut_path.write_bytes(data[:-40])  # footer and magic gone
    rec = read_recording(cut_path)
    assert rec.warnings and "summary" in rec.warnings[0]
    assert _prefix_ok(rec.samples["right"], written["blocks"]["right"]) == 20 * 32
    assert len(rec.events) == 4


def test_corrupt_chunk_is_skipped_and_reading_goes_on(
    session: tuple[Path, dict], tmp_path: Path
) -> None:
    path, written = session
    data = bytearray(path.read_bytes())
    b = written["boundaries"]
    data[(b[1] + b[2]) // 2] ^= 0xFF  # inside the third chunk
    bad = tmp_path / "corrupt.mcap"
    bad.write_bytes(bytes(data))
    rec = read_recording(bad)
    assert any("is corrupt" in w for w in rec.warnings), rec.warnings
    t, _ = _concat(rec.samples["right"])
    want_t, _ = _concat(written["blocks"]["right"])
    # The damaged chunk's samples are missing, the ones after it are there.
    assert 0 < t.shape[0] < want_t.shape[0]
    assert t[-1] == want_t[-1]


def test_a_corrupt_first_chunk_loses_its_own_messages_only(
    session: tuple[Path, dict], tmp_path: Path
) -> None:
    """The first chunk defines the channels: one flipped bit in it made every later message
    "on an unknown channel", and the recording "held no samples". The summary at the end
    defines them again."""
    path, written = session
    data = bytearray(path.read_bytes())
    b = written["boundaries"]
    data[b[0] // 2] ^= 0xFF  # inside the first chunk
    bad = tmp_path / "corrupt-first.mcap"
    bad.write_bytes(bytes(data))
    rec = read_recording(bad)
    assert any("is corrupt" in w for w in rec.warnings), rec.warnings
    assert any("were read with the channels of the file's summary" in w for w in rec.warnings)
    assert not any("unknown channel" in w for w in rec.warnings), rec.warnings
    t, _ = _concat(rec.samples["right"])
    want_t, _ = _concat(written["blocks"]["right"])
    assert 0 < t.shape[0] < want_t.shape[0] and t[-1] == want_t[-1]
    np.testing.assert_array_equal(t, want_t[want_t.shape[0] - t.shape[0] :])
    assert rec.labels and rec.raw["right"]  # written after the first chunk: all there


def test_not_an_mcap_file(tmp_path: Path) -> None:
    text = tmp_path / "notes.mcap"
    text.write_text("time,acc_x\n0,1\n")
    with pytest.raises(RecordingError, match=r"notes\.mcap is not an MCAP recording"):
        read_recording(text)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(RecordingError, match=r"empty\.mcap is empty"):
        read_recording(empty)
    with pytest.raises(RecordingError, match=r"cannot read recording .*missing\.mcap"):
        read_recording(tmp_path / "missing.mcap")


@pytest.mark.parametrize("profile", ["ros2", "", "shimmerlive.recording/2"])
def test_mcap_of_another_profile_is_refused(tmp_path: Path, profile: str) -> None:
    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile=profile, library="other")
        w.finish()
    with pytest.raises(RecordingError) as err:
        read_recording(path)
    message = str(err.value)
    assert "other.mcap" in message and "\n" not in message
    assert ("cannot read" if profile.startswith("shimmerlive") else "not a shimmerlive") in message


def test_disk_full_at_start_is_a_recording_error() -> None:
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full on this system")
    with pytest.raises(RecordingError, match=r"/dev/full: No space left on device"):
        McapRecorder("/dev/full", background_flush=False)


class _SmallDisk:
    """A file object that stores up to ``capacity`` bytes in a real file, then fails ENOSPC."""

    def __init__(self, path: Path, capacity: int) -> None:
        self.name = str(path)
        self._f = open(path, "wb")  # noqa: SIM115
        self.capacity = capacity

    def write(self, data: bytes) -> int:
        room = self.capacity - self._f.tell()
        if len(data) > room:
            self._f.write(bytes(data[: max(room, 0)]))
            self._f.flush()
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return self._f.write(data)

    def flush(self) -> None:
        self._f.flush()

    def tell(self) -> int:
        return self._f.tell()

    def close(self) -> None:
        self._f.close()


def test_disk_full_mid_session_keeps_what_was_flushed(tmp_path: Path) -> None:
    path = tmp_path / "full.mcap"
    disk = _SmallDisk(path, capacity=60_000)
    rec = McapRecorder(disk, background_flush=False, compression="none")
    rec.add_device(_info())
    flushed = 0
    with pytest.raises(RecordingError) as err:
        for i in range(1000):
            rec.write_samples(_block("right", i * 32, 32))
            rec.flush()
            flushed = (i + 1) * 32
    assert "No space left on device" in str(err.value)
    assert "full.mcap" in str(err.value) and "stays readable" in str(err.value)
    assert err.value.exit_code == 5  # an output's error, not a bad input's (3)
    assert rec.error is err.value
    with pytest.raises(RecordingError):  # the recorder stays stopped
        rec.write_label(Label("late", 1.0))
    rec.close()
    disk.close()
    assert 0 < flushed < 32_000
    got = read_recording(path)
    assert got.warnings
    n = _prefix_ok(got.samples["right"], [_block("right", i * 32, 32) for i in range(1000)])
    assert n == flushed  # every flushed sample, none of the failed chunk


def test_recorder_refuses_unwritable_path(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match=r"cannot create recording .*no-such-dir"):
        McapRecorder(tmp_path / "no-such-dir" / "x.mcap")


def test_flush_interval_bounds_data_in_memory(tmp_path: Path) -> None:
    path = tmp_path / "clock.mcap"
    now = [0.0]
    rec = McapRecorder(path, flush_interval_s=1.0, background_flush=False, clock=lambda: now[0])
    rec.add_device(_info())
    sizes = []
    for i in range(30):  # 0.1 s of (fake) wall time per block
        rec.write_samples(_block("right", i * 5, 5))
        sizes.append(os.path.getsize(path))
        now[0] += 0.1
    # The file grows once per second of wall time: at writes 10, 20 and 30 (±1 for rounding).
    growth = [i for i in range(1, 30) if sizes[i] > sizes[i - 1]]
    assert len(growth) in (2, 3) and all(g % 10 in (0, 9, 1) for g in growth), growth
    rec.close()


def test_recording_source_falls_back_to_calibrated_channel(session: tuple[Path, dict]) -> None:
    path, written = session
    src = RecordingSource(path, max_block_samples=20)
    # "right" has raw bytes, but its recorded inquiry is not a real one: it cannot be decoded.
    assert src.format == "mcap"
    assert src.plan == {"right": "calibrated", "left": "calibrated"}
    assert any("'left'" in w and "no raw channel" in w for w in src.warnings)
    assert any("'right'" in w and "cannot be decoded" in w for w in src.warnings)
    items = list(src.items())
    times = [
        it.t_s[0] if isinstance(it, SampleBlock) else it.start_s
        for it in items
        if not isinstance(it, SampleBlock) or len(it)
    ]
    assert times == sorted(times)
    assert max(len(it) for it in items if isinstance(it, SampleBlock)) <= 20
    assert [it for it in items if isinstance(it, Label)] == [Label("walk 70 ppm #1", 1.0, 9.5, 123)]
    assert [it for it in items if isinstance(it, LinkGap)] == [
        LinkGap("left", 3.0, 3.5, 25, "link lost")
    ]
    left = [it for it in items if isinstance(it, SampleBlock) and it.device == "left"]
    _, got = _concat(left)
    _, want = _concat(written["blocks"]["left"])
    np.testing.assert_array_equal(got["gyro"], want["gyro"])


def test_recording_source_decodes_the_raw_channel_bit_for_bit(tmp_path: Path) -> None:
    from shimmerlive.device.unit import StreamDecoder, default_unit, encode_samples, sample_ticks

    unit = default_unit()
    info = unit.device_info("right", placement="ankle", side="right")
    n = 300
    rng = np.random.default_rng(7)
    signals = {
        "accel_ln": rng.normal(0, 2, (n, 3)) + np.array([0, 0, 9.81]),
        "accel_wr": rng.normal(0, 5, (n, 3)),
        "gyro": rng.normal(0, 50, (n, 3)),
        "mag": rng.normal(0, 0.3, (n, 3)),
        "battery": np.full(n, 3900.0),
    }
    stream = encode_samples(unit, sample_ticks(n, unit.divider), signals)
    pieces = [stream[i : i + 97] for i in range(0, len(stream), 97)]  # arbitrary BT chunking
    live = StreamDecoder(info)
    live_blocks: list[SampleBlock] = []
    path = tmp_path / "raw.mcap"
    with McapRecorder(path, background_flush=False) as rec:
        rec.add_device(info)
        for i, piece in enumerate(pieces):
            rec.write_raw(RawChunk("right", 10**9 + i * 10**7, piece))
            for block in live.feed(piece):
                rec.write_samples(block)
                live_blocks.append(block)
        for block in live.flush():
            rec.write_samples(block)
            live_blocks.append(block)
    src = RecordingSource(path)
    assert src.plan == {"right": "raw"} and src.warnings == []
    replayed = [it for it in src.items() if isinstance(it, SampleBlock)]
    t_live, ch_live = _concat(live_blocks)
    t_rep, ch_rep = _concat(replayed)
    assert t_rep.shape[0] == n
    np.testing.assert_array_equal(t_rep, t_live)
    for name in ch_live:
        np.testing.assert_array_equal(ch_rep[name], ch_live[name])
    assert all(b.host_time_ns is not None for b in replayed)
    # without the raw channel, the calibrated one gives the same values (float64 stored exactly)
    calibrated = RecordingSource(path, use_raw=False)
    _, ch_cal = _concat([it for it in calibrated.items() if isinstance(it, SampleBlock)])
    np.testing.assert_array_equal(ch_cal["gyro"], ch_live["gyro"])


def test_disk_full_in_the_background_flush_is_raised_by_close(tmp_path: Path) -> None:
    path = tmp_path / "bg.mcap"
    disk = _SmallDisk(path, capacity=10**9)
    now = [0.0]
    rec = McapRecorder(disk, flush_interval_s=0.05, compression="none", clock=lambda: now[0])
    disk.capacity = disk.tell() + 100  # the disk fills up after the header
    rec.add_device(_info())
    rec.write_samples(_block("right", 0, 32))  # stays in memory: no time has passed
    assert rec.error is None
    now[0] = 1.0  # a second later the background thread flushes, and fails
    deadline = time.monotonic() + 10
    while rec.error is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert rec.error is not None
    with pytest.raises(RecordingError, match="No space left on device"):
        rec.close()
    disk.close()
    got = read_recording(path)  # the header is there; no samples
    assert got.samples == {} and got.warnings


def _simulate_like_session(path: Path, *, config_flushed_first: bool) -> list[int]:
    """Configuration first, then 20 s of raw chunks and samples without host times (as
    ``simulate`` writes them), flushed every second; returns the file size after each flush."""
    host0 = 1_767_225_600_000_000_000
    sizes = []
    with McapRecorder(path, background_flush=False) as rec:
        rec.add_device(_info("right"))
        if config_flushed_first:
            rec.flush()  # the configuration reaches the file before any timed message
        for second in range(20):
            block = _block("right", second * 51, 51, host=False)
            rec.write_raw(RawChunk("right", host0 + second * 10**9, bytes(30 * 51)))
            rec.write_samples(block)
            rec.flush()
            sizes.append(os.path.getsize(path))
    return sizes


@pytest.mark.parametrize("config_flushed_first", [False, True])
def test_cut_recording_estimates_the_lost_seconds(
    tmp_path: Path, config_flushed_first: bool
) -> None:
    path = tmp_path / "sim.mcap"
    sizes = _simulate_like_session(path, config_flushed_first=config_flushed_first)
    cut = (sizes[14] + sizes[15]) // 2  # half-way through the chunk of second 15
    cut_path = tmp_path / "cut.mcap"
    cut_path.write_bytes(path.read_bytes()[:cut])
    rec = read_recording(cut_path)
    (warning,) = rec.warnings
    lost = re.search(r"the last ~([0-9.]+) s", warning)
    assert lost is not None, warning
    assert 0.3 < float(lost.group(1)) < 0.7, warning  # the readable half of that chunk
    assert "read up to sensor time 14.92 s" in warning


def test_configuration_recorded_first_takes_the_next_message_time(tmp_path: Path) -> None:
    path = tmp_path / "sim.mcap"
    _simulate_like_session(path, config_flushed_first=False)
    with path.open("rb") as f:
        times = {
            channel.topic: message.log_time
            for _, channel, message in reversed(list(make_reader(f).iter_messages()))
        }
    assert times["/right/config"] == times["/right/raw/rx"] == 1_767_225_600_000_000_000
    assert read_recording(path).devices[0] == _info("right")


def test_a_hang_up_session_replays_and_processes_as_it_ran_live(tmp_path: Path) -> None:
    """Live, replay of the recording and process of it agree sample for sample across a
    reconnection: the recording marks the reconnection and the configuration restored."""
    import json

    from shimmerlive.cli import main
    from shimmerlive.records import SampleBlock

    rec, live = tmp_path / "h.mcap", tmp_path / "live.json"
    code = main(
        [
            "live", "--simulate", "demo", "--speed", "20", "--headless", "--duration", "25",
            "--faults", "hangup@8+1", "--record", str(rec), "--report", str(live),
        ]
    )  # fmt: skip
    assert code == 0
    r = read_recording(rec)
    (dev,) = r.devices
    kinds = [e.kind for _, e in r.link_events[dev.device]]
    assert kinds.count("reconnected") == 1 and "lost" in kinds
    restored = [e for _, e in r.link_events[dev.device] if e.kind == "configured"][-1]
    assert restored.info is not None and restored.info.inquiry == dev.inquiry
    assert restored.crc_bytes == 2  # the CRC switched on again on the new link
    # the samples the live session analysed (its calibrated channel) = the raw bytes decoded
    recorded = r.samples[dev.device]
    replayed = [i for i in RecordingSource(rec).items() if isinstance(i, SampleBlock)]
    for name in ("seq", "t_s", "host_time_ns"):
        a = np.concatenate([getattr(b, name) for b in recorded])
        b = np.concatenate([getattr(b, name) for b in replayed])
        assert np.array_equal(a, b), name
    for ch in recorded[0].channels:
        a = np.concatenate([b.channels[ch] for b in recorded])
        b = np.concatenate([b.channels[ch] for b in replayed])
        assert np.array_equal(a, b), ch
    seq = np.concatenate([b.seq for b in recorded])
    assert np.diff(seq).max() > 40  # the gap of the hang-up is in there
    # no replayed block spans the gap: the recorded gap comes between them, as it did live (a
    # block joined over it came first, and a walk the gap cut was read as one with a hole)
    (gap,) = [e for e in r.events if isinstance(e, LinkGap)]
    assert not [b for b in replayed if b.t_s[0] <= gap.start_s and b.t_s[-1] >= gap.end_s]
    # ... and the reports of process and replay are the live one (but for the source)
    off, rep = tmp_path / "off.json", tmp_path / "rep.json"
    assert main(["process", str(rec), "--report", str(off)]) == 0
    assert main(["replay", str(rec), "--speed", "max", "--headless", "--report", str(rep)]) == 0
    reports = [json.loads(p.read_text()) for p in (live, off, rep)]
    skip = ("name", "clock")  # the run's clock fit sums the same host times in other blocks
    devices = [
        [{k: v for k, v in d.items() if k not in skip} for d in x["devices"]] for x in reports
    ]
    assert devices[0] == devices[1] == devices[2]
    assert devices[0][0]["samples"] == len(seq) and devices[0][0]["strides"]
    clocks = [x["devices"][0]["clock"] for x in reports]
    for c in clocks[1:]:
        assert c["samples"] == clocks[0]["samples"]
        for key in ("span_s", "drift_ppm", "residual_ms"):
            if clocks[0][key] is None:  # a drift over less than a minute is not reported
                assert c[key] is None
            else:
                # the fit's sums are of the host time's departure from a clock at the host's
                # rate; at --speed 20 the departure grows to hundreds of seconds against a
                # residual of about 1.5 ms, and the residual cancels out of them by a factor of
                # about 1e11, so the grouping of the sums (blocks live and from the file) moves
                # it by up to about 1e-7 (it failed at 2.3e-8 against 1e-9); at real time the
                # same grouping moves it by under 1e-13 (test_clock_map)
                assert c[key] == pytest.approx(clocks[0][key], rel=1e-6)


def _first_chunk_flipped(path: Path, out: Path) -> None:
    import struct

    data = bytearray(path.read_bytes())
    pos = 8
    while True:  # the records after the magic: the first chunk (opcode 6)
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if opcode == 0x06:
            data[pos + 9 + length // 2] ^= 0xFF
            break
        pos += 9 + length
    out.write_bytes(bytes(data))


def test_a_live_recording_whose_first_chunk_is_corrupt_replays_its_calibrated_samples(
    tmp_path: Path,
) -> None:
    """With the first chunk (the channels, the first configuration) corrupt, the raw stream of
    a session with a reconnection decoded nothing, or from the reconnection on only: the
    recovered calibrated samples are replayed, every one after the corrupt chunk."""
    from shimmerlive.cli import main
    from shimmerlive.records import SampleBlock

    rec, bad = tmp_path / "h.mcap", tmp_path / "bad.mcap"
    code = main(
        [
            "live",
            "--simulate",
            "demo",
            "--speed",
            "5",
            "--headless",
            "--duration",
            "30",
            "--faults",
            "hangup@10+1",
            "--record",
            str(rec),
        ]
    )  # fmt: skip  (a chunk a second: the reconnection is after the first)
    assert code == 0
    _first_chunk_flipped(rec, bad)
    r = read_recording(bad)
    (dev,) = [d.device for d in r.devices]
    assert r.head_lost == {dev}
    assert "reconnected" in [e.kind for _, e in r.link_events[dev]]
    # the raw chunks in their recorded order: requests and answers alternate
    dirs = "".join(c.direction[0] for c in r.raw[dev])
    assert dirs.count("rt") + dirs.count("tr") > 5
    source = RecordingSource(bad)
    assert source.plan == {dev: "calibrated"}
    assert any("lost its start in a corrupt record" in w for w in source.warnings)
    replayed = sum(len(b) for b in source.items() if isinstance(b, SampleBlock))
    whole = sum(len(b) for b in read_recording(rec).samples[dev])
    assert replayed == sum(len(b) for b in r.samples[dev]) and 0.8 * whole < replayed < whole


def test_sample_index_from_the_bytes_equals_the_decoded_samples(tmp_path: Path) -> None:
    """Replaying the raw channel reads each sample's index and host time straight from the
    ImuSample bytes; they equal what protobuf decodes, for zero fields (left out of the
    message), long varints, negative values and a message whose fields are out of order (read
    by protobuf instead)."""
    from shimmerlive import recording_schema as rs
    from shimmerlive.sources.recording import _SampleCollector, _tag_prefix

    path = tmp_path / "index.mcap"
    rec = McapRecorder(path, background_flush=False)
    rec.add_device(_info())
    rec.write_samples(_block("right", 0, 40, host=False))
    rec.write_samples(_block("right", 40, 40))
    rec.write_samples(_block("right", 2**33, 5))  # long varints
    rec.close()
    got = read_recording(path)
    blocks = got.samples["right"]
    seq, host, t_s = got.samples.index("right")  # type: ignore[attr-defined]
    assert np.array_equal(seq, np.concatenate([b.seq for b in blocks]))
    assert np.array_equal(t_s, np.concatenate([b.t_s for b in blocks]))
    want_host = [np.zeros(len(b), np.int64) if b.host_time_ns is None else b.host_time_ns
                 for b in blocks]  # fmt: skip
    assert np.array_equal(host, np.concatenate(want_host))
    assert host[0] == 0 and seq[-1] == 2**33 + 4 and host[-1] > 2**56

    # fields written out of order: 3, 2, 1 (valid protobuf, not what a writer does)
    odd = rs.ImuSample(host_time_ns=7).SerializeToString() + rs.ImuSample(seq=9).SerializeToString()
    odd += rs.ImuSample(t_s=1.5).SerializeToString()
    plain = rs.ImuSample(t_s=2.5, seq=10, host_time_ns=8).SerializeToString()
    negative = rs.ImuSample(t_s=-1.0, seq=-3, host_time_ns=-(2**62)).SerializeToString()
    collector = _SampleCollector("right", {})
    for message in (odd, plain, negative):
        collector.extend([_tag_prefix(len(message)), message])
    seq, host, t_s = collector.index()
    assert seq.tolist() == [9, 10, -3] and t_s.tolist() == [1.5, 2.5, -1.0]
    assert host.tolist() == [7, 8, -(2**62)]


def test_replayed_samples_carry_the_recorded_host_times(tmp_path: Path) -> None:
    """Raw replay: each decoded sample gets the host time the live session recorded for it,
    also when only some blocks of the calibrated channel have host times."""
    from shimmerlive.sources import recording as module

    live = tmp_path / "live.mcap"
    rec = McapRecorder(live, background_flush=False)
    rec.add_device(_info())
    rec.write_samples(_block("right", 0, 30, host=False))
    rec.write_samples(_block("right", 30, 30))
    rec.close()
    got = read_recording(live)
    apply = module._live_host_times(got, "right")
    probe = SampleBlock("right", np.arange(60) / RATE_HZ, np.arange(60, dtype=np.int64), {})
    hosts = apply([probe])[0].host_time_ns
    assert hosts is not None
    assert np.array_equal(hosts[:30], np.zeros(30, np.int64))
    assert np.array_equal(hosts[30:], 5_000_000_000 + np.arange(30, 60) * 19_531_250)


def test_a_damaged_record_s_hole_is_a_link_gap_as_in_its_csv(tmp_path: Path) -> None:
    """A record in the middle of the demo recording damaged: its second of samples missing
    was counted as lost samples but no link gap (``link_gaps`` 0), while the CSV export of the
    same samples counted one. Both now count one link gap and the same samples lost."""
    import json

    from shimmerlive.cli import main
    from tests.paths import SAMPLE_RECORDING

    data = bytearray(SAMPLE_RECORDING.read_bytes())
    data[len(data) // 2 : len(data) // 2 + 8] = b"\xff" * 8
    bad = tmp_path / "damaged.mcap"
    bad.write_bytes(bytes(data))
    csv_file = tmp_path / "damaged.csv"
    assert main(["export", str(bad), "-o", str(csv_file), "--quiet"]) == 0
    devices = {}
    for name in (bad, csv_file):
        out = tmp_path / f"{name.suffix[1:]}.json"
        assert main(["process", str(name), "--quiet", "--report", str(out)]) == 0
        report = json.loads(out.read_text())
        (dev,) = report["devices"]
        devices[name.suffix] = (dev["lost_samples"], dev["link_gaps"])
        (walk,) = report["summary"]["walks"]
        assert any("in 1 link gap" in r for r in walk["reasons"]), walk["reasons"]
    assert devices[".mcap"] == devices[".csv"] and devices[".mcap"][0] > 25


def test_a_hole_a_recorded_gap_touches_is_not_counted_twice() -> None:
    """``_with_holes``: a hole of 2 s in the samples is a link gap unless a recorded one
    covers it; a recorded gap stamped at the first sample after the hole (start = end) covers
    it too (it had made two link gaps of one hole)."""
    from shimmerlive.records import LinkGap
    from shimmerlive.sources.recording import _with_holes

    t = np.concatenate([np.arange(100), np.arange(200, 300)]) / 50.0
    seq = np.concatenate([np.arange(100), np.arange(200, 300)])
    block = SampleBlock("right", t, seq, {})
    for recorded, added in (([], 1), ([(4.0, 4.0)], 0), ([(1.98, 4.0)], 0), ([(9.0, 9.5)], 1)):
        items = list(_with_holes("right", [block], recorded))
        gaps = [i for i in items if isinstance(i, LinkGap)]
        assert len(gaps) == added, recorded
        blocks = [i for i in items if isinstance(i, SampleBlock)]
        assert sum(len(b) for b in blocks) == 200
        if added:
            assert (gaps[0].start_s, gaps[0].end_s, gaps[0].lost_samples) == (1.98, 4.0, 100)
