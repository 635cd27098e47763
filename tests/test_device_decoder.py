"""Decoder framing: unwrap, loss counting, resync and fuzzing (hypothesis)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shimmerlive.device import framing as F
from shimmerlive.device import protocol as P
from shimmerlive.device.layout import crc16
from shimmerlive.device.unit import StreamDecoder, default_unit, encode_packets, sample_ticks
from shimmerlive.errors import ShimmerliveError


def _signals(n: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    return {
        "accel_ln": rng.normal(0, 4, (n, 3)),
        "accel_wr": rng.normal(0, 20, (n, 3)),
        "gyro": rng.normal(0, 100, (n, 3)),
        "mag": rng.normal(0, 0.5, (n, 3)),
        "battery": np.full(n, 3800.0),
    }


def _counter_unit():
    # IMU channels plus an ADC channel carrying a sample counter (mod 4096)
    return default_unit(sensors=int(P.IMU_SENSORS | P.Sensor.EXT_A7))


def _feed_all(dec, data: bytes, chunk: int):
    out = []
    for i in range(0, len(data), chunk):
        out += dec.feed(data[i : i + chunk])
    return out + dec.flush()


@pytest.mark.parametrize("ts_bytes,fw", [(3, "LogAndStream v0.16.0"), (2, "BtStream v0.7.0")])
def test_round_trip_across_rollover_with_losses(ts_bytes, fw):
    cfg = default_unit()
    info = cfg.device_info("x")
    info = type(info)(
        **{
            **{f: getattr(info, f) for f in info.__dataclass_fields__},
            "timestamp_bytes": ts_bytes,
            "firmware": fw,
        }
    )
    n = 3000  # 58 s: several 2 s roll-overs of the 16-bit timestamp; start near the 24-bit one
    ticks = sample_ticks(n, cfg.divider, start_ticks=(1 << 24) - 7 * cfg.divider)
    keep = np.ones(n, dtype=bool)
    keep[[100, 101, 102, 2000]] = False  # 3 + 1 lost packets
    from shimmerlive.device.unit import UnitConfig

    ucfg = UnitConfig.from_device_info(info)
    sig = _signals(n)
    rows = encode_packets(ucfg, ticks, sig)
    data = rows[keep].tobytes()
    dec = StreamDecoder(info)
    blocks = _feed_all(dec, data, 41)
    seq = np.concatenate([b.seq for b in blocks])
    t = np.concatenate([b.t_s for b in blocks])
    assert seq.tolist() == np.flatnonzero(keep).tolist()
    np.testing.assert_allclose(t, (ticks[keep] - ticks[0]) / 32768)
    assert dec.lost_samples == 4 and dec.resyncs == 0
    gyro = np.concatenate([b.channels["gyro"] for b in blocks])
    np.testing.assert_allclose(gyro, sig["gyro"][keep], atol=0.01)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=3000), st.booleans(), st.integers(1, 64))
def test_random_bytes_never_raise_foreign_errors(data, streaming, chunk):
    cfg = default_unit()
    dec = F.Decoder(cfg.layout(), cfg.divider, streaming=streaming)
    try:
        items = []
        for i in range(0, len(data), chunk):
            items += dec.feed(data[i : i + chunk])
        items += dec.flush()
    except ShimmerliveError:
        return
    assert dec.pending_bytes == 0
    consumed = sum(len(i) for i in items if isinstance(i, F.DataPackets))
    assert consumed * cfg.layout().size <= len(data)


@settings(max_examples=15, deadline=None)
@given(st.binary(min_size=1, max_size=400), st.integers(0, 1000), st.sampled_from([0, 2]))
def test_garbage_inserted_costs_only_the_packets_it_touches(garbage, at, crc):
    cfg = default_unit()
    n = 60
    rows = encode_packets(cfg, sample_ticks(n, cfg.divider), _signals(n), crc_bytes=crc)
    cut = (at % (n - 10) + 5) * rows.shape[1]  # insert between packets
    data = rows.tobytes()
    data = data[:cut] + garbage + data[cut:]
    dec = F.Decoder(cfg.layout(crc_bytes=crc), cfg.divider, streaming=True)
    items = _feed_all(dec, data, 97)
    got = [i for i in items if isinstance(i, F.DataPackets)]
    ts = np.concatenate([g.timestamps for g in got]) if got else np.array([])
    # every packet passed on is an original one, each at most once
    assert set(ts.tolist()) <= set(sample_ticks(n, cfg.divider).tolist())
    assert len(set(ts.tolist())) == len(ts)
    # without the CRC at most the two packets next to the garbage (look-ahead) are lost; with
    # it, the packet before the garbage is decided on its CRC and kept
    assert len(ts) >= n - (1 if crc else 2)


@pytest.mark.parametrize("crc", [0, 1, 2])
def test_with_the_crc_a_packet_is_handed_over_as_soon_as_it_has_come(crc):
    cfg = default_unit()
    n = 5
    rows = encode_packets(cfg, sample_ticks(n, cfg.divider), _signals(n), crc_bytes=crc)
    dec = F.Decoder(cfg.layout(crc_bytes=crc), cfg.divider, streaming=True)
    got = []
    for row in rows:  # one packet per read, as a unit at a low rate sends them
        items = dec.feed(row.tobytes())
        got.append(sum(len(i) for i in items if isinstance(i, F.DataPackets)))
    if crc:
        assert got == [1] * n and dec.pending_bytes == 0
    else:  # without the CRC the newest packet waits, at least for the next one's first byte
        assert all(c <= i for i, c in enumerate(np.cumsum(got)))
        assert sum(got) < n and dec.pending_bytes >= rows.shape[1]
    # a packet followed by garbage: the CRC decides, whether the garbage comes with it or not
    garbage = b"\x17\x00\x42"
    for data in ([rows[0].tobytes() + garbage], [rows[0].tobytes(), garbage]):
        d = F.Decoder(cfg.layout(crc_bytes=crc), cfg.divider, streaming=True)
        items = [i for c in data for i in d.feed(c)] + d.flush()
        assert sum(len(i) for i in items if isinstance(i, F.DataPackets)) == (1 if crc else 0)


def _corrupt(data: bytes, rate: float, rng):
    arr = np.frombuffer(data, np.uint8).copy()
    hit = rng.random(arr.shape[0]) < rate
    arr[hit] ^= rng.integers(1, 256, size=int(hit.sum())).astype(np.uint8)
    return arr.tobytes(), hit


# seeds 4, 6 and 26 once let corrupted packets through: two corrupted timestamps one period
# apart vouching for each other, a timestamp pulled just under one period, a CRC-valid
# misaligned candidate
@pytest.mark.parametrize("seed", [11, 4, 6, 26])
@pytest.mark.parametrize("crc,tolerance", [(0, 0), (0, 2), (2, 2)])
def test_one_percent_corruption(crc, tolerance, seed):
    cfg = _counter_unit()
    layout = cfg.layout(crc_bytes=crc)
    n = 5000 if crc else 10000
    start = 12345
    ticks = sample_ticks(n, cfg.divider, start_ticks=start)
    sig = _signals(n, 7)
    sig["ext_adc_a7"] = np.arange(n) % 4096
    rows = encode_packets(cfg, ticks, sig, crc_bytes=crc)
    data, hit = _corrupt(rows.tobytes(), 0.01, np.random.default_rng(seed))
    hit_rows = hit.reshape(n, layout.size)
    touched = hit_rows.any(axis=1)
    dec = F.Decoder(layout, cfg.divider, streaming=True, tolerance_ticks=tolerance)
    items = _feed_all(dec, data, 4096)
    got = [i for i in items if isinstance(i, F.DataPackets)]
    packets = np.concatenate([g.packets for g in got])
    ts = np.concatenate([g.timestamps for g in got])
    idx = np.rint((ts - start) / cfg.divider).astype(np.int64)
    assert np.all((idx >= 0) & (idx < n)) and len(set(idx.tolist())) == len(idx)
    untouched_recovered = np.isin(np.flatnonzero(~touched), idx).mean()
    assert untouched_recovered >= 0.98
    # every accepted packet is the original packet of its sample index, except for bytes hit
    # inside it: the counter channel agrees wherever its own bytes were not hit
    counter = layout.decode(packets)["ext_adc_a7"]
    off = layout.offsets[layout.names.index("ext_adc_a7")]
    counter_hit = hit_rows[:, off : off + 2].any(axis=1)
    assert not np.any((counter != idx % 4096) & ~counter_hit[idx])
    # a corrupted header or timestamp never passes with a timestamp error beyond the tolerance
    # (with tolerance 0: never at all); the sequence numbers stay right
    assert np.all(np.abs(ts - ticks[idx]) <= tolerance)
    if tolerance == 0:
        assert not np.any(hit_rows[idx, :4].any(axis=1))
    assert np.array_equal(np.cumsum(1 + np.concatenate([g.lost for g in got])) - 1 + idx[0], idx)
    if crc:
        # with the CRC on, a corrupted packet passes only on a CRC-16 collision (2⁻¹⁶ each;
        # about 1 350 packets are touched here, so one in some 50 runs has one)
        assert np.count_nonzero(touched[idx]) <= 1
        assert np.count_nonzero(np.any(packets != rows[idx], axis=1)) <= 1
    assert dec.resyncs > 0


@settings(max_examples=25, deadline=None)
@given(
    st.lists(st.integers(1, 200), min_size=1, max_size=60),
    st.integers(0, 2**31 - 1),
    st.sampled_from([0, 2]),
)
def test_chunking_does_not_change_the_result(cuts, seed, crc):
    cfg = default_unit()
    n = 150
    rng = np.random.default_rng(seed)
    rows = encode_packets(cfg, sample_ticks(n, cfg.divider), _signals(n, seed % 7), crc_bytes=crc)
    answer = b"\xff\x8a\x94\x2e\x0b\x80"  # an in-stream battery answer, with its CRC if on
    if crc:
        answer += crc16(answer).to_bytes(2, "little")
    parts = []
    for i, row in enumerate(rows):  # garbage, ACKs and in-stream responses between packets
        r = rng.random()
        if r < 0.05:
            parts.append(rng.integers(0, 256, int(rng.integers(1, 40))).astype(np.uint8).tobytes())
        elif r < 0.08:
            parts.append(answer)
        if rng.random() > 0.03 or i == 0:
            parts.append(row.tobytes())
    data = b"".join(parts)

    def run(chunks):
        d = F.Decoder(cfg.layout(crc_bytes=crc), cfg.divider, streaming=True)
        items = []
        for c in chunks:
            items += d.feed(c)
        items += d.flush()
        ts = [t for i in items if isinstance(i, F.DataPackets) for t in i.timestamps.tolist()]
        other = [i for i in items if not isinstance(i, F.DataPackets)]
        return ts, other, d.lost_packets

    chunks, pos = [], 0
    for c in cuts:
        chunks.append(data[pos : pos + c])
        pos += c
    chunks.append(data[pos:])
    assert run(chunks) == run([data])


_inquiries = st.one_of(
    st.binary(max_size=60),
    st.builds(
        lambda d, c, ids: d.to_bytes(2, "little") + c + bytes([len(ids), 1]) + bytes(ids),
        st.integers(0, 0xFFFF),
        st.binary(min_size=4, max_size=4),
        st.lists(st.integers(0, 0x2F), max_size=20),
    ),
)


@settings(max_examples=200, deadline=None)
@given(
    _inquiries,
    st.one_of(st.binary(max_size=90), st.binary(min_size=84, max_size=84)),
    st.sampled_from([2, 3]),
)
def test_untrusted_device_info_only_raises_project_errors(inquiry, calibration, ts_bytes):
    from shimmerlive.records import DeviceInfo

    info = DeviceInfo(
        device="x", inquiry=inquiry, calibration=calibration, timestamp_bytes=ts_bytes
    )
    try:
        dec = StreamDecoder(info)
    except ShimmerliveError:
        return
    dec.feed(inquiry + calibration)
    dec.flush()


@pytest.mark.parametrize("crc", [0, 1, 2])
@pytest.mark.parametrize("chipset", ["lsm303ah", "lsm303dlhc"])
def test_calibrating_from_the_packet_bytes_equals_the_channel_by_channel_path(crc, chipset):
    from shimmerlive.device.unit import _Calibrator, calibrate_packets

    cfg = default_unit(sensors=int(P.IMU_SENSORS | P.Sensor.EXT_A7), chipset=chipset)
    layout = cfg.layout(crc_bytes=crc)
    rows = np.random.default_rng(3).integers(0, 256, (40, layout.size), dtype=np.uint8)
    fast = _Calibrator(cfg, layout)
    assert fast.usable
    got, got_units = fast.calibrate(rows)
    want, want_units = calibrate_packets(cfg, layout.decode(rows))
    assert list(got) == list(want) and got_units == want_units
    for name in want:
        assert got[name].dtype == want[name].dtype
        np.testing.assert_array_equal(got[name], want[name])


@pytest.mark.parametrize("crc", [1, 2])
def test_crc_checked_row_by_row_and_vectorised_agree(crc):
    layout = default_unit().layout(crc_bytes=crc)
    good = encode_packets(default_unit(), sample_ticks(40, 640), _signals(40), crc_bytes=crc)
    for bad in (None, 0, 3, 7, 8, 20):
        rows = good.copy()
        if bad is not None:
            rows[bad, 5] ^= 0x5A
        want = len(rows) if bad is None else bad
        assert F.ValidationPolicy._crc_valid(rows, layout) == want  # vectorised (40 rows)
        for k in (1, 2, 5, 8):
            assert F.ValidationPolicy._crc_valid(rows[:k], layout) == min(want, k)  # row by row


@pytest.mark.parametrize("chunk", [None, 1, 7, 32])
def test_with_the_crc_a_jump_of_dropped_packets_without_bytes_is_followed(chunk):
    # a unit that dropped more than a second of packets sends no bytes for them: the packet
    # after the jump could not be linked, nor could any after it, until a stall reconnected
    cfg = default_unit()
    ticks = sample_ticks(200, cfg.divider).copy()
    ticks[100:] += 60 * cfg.divider
    rows = encode_packets(cfg, ticks, _signals(200), crc_bytes=2)
    data = rows.tobytes()
    dec = F.Decoder(cfg.layout(crc_bytes=2), cfg.divider, streaming=True)
    cuts = [data] if chunk is None else [data[i : i + chunk] for i in range(0, len(data), chunk)]
    items = [i for c in cuts for i in dec.feed(c)] + dec.flush()
    got = np.concatenate([i.timestamps for i in items if isinstance(i, F.DataPackets)])
    assert np.array_equal(got, ticks % (1 << 24)) and dec.lost_packets == 60
    assert dec.discarded_bytes == 0
    # alone, the packet after such a jump is not believed: its successor must vouch for it
    dec = F.Decoder(cfg.layout(crc_bytes=2), cfg.divider, streaming=True)
    alone = rows[:100].tobytes() + rows[100].tobytes() + b"\x17\x42"
    items = dec.feed(alone) + dec.flush()
    assert sum(len(i) for i in items if isinstance(i, F.DataPackets)) == 100


def test_with_the_crc_a_step_back_is_not_taken_for_a_long_jump():
    # at 512 Hz the divider (64) divides the 3-byte range: a timestamp stepping back by whole
    # periods reads as a jump forward by nearly the whole range, which no successor may vouch for
    from dataclasses import replace

    cfg = replace(default_unit(), divider=64)
    ticks = sample_ticks(200, cfg.divider, start_ticks=1 << 20).copy()
    ticks[100:] -= 500 * cfg.divider
    rows = encode_packets(cfg, ticks, _signals(200), crc_bytes=2)
    dec = F.Decoder(cfg.layout(crc_bytes=2), cfg.divider, streaming=True)
    dec.feed(rows.tobytes())
    dec.flush()
    assert dec.lost_packets < 1000  # not the ~260 000 a wrap-around jump would count


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.integers(1, 120), min_size=1, max_size=80),
    st.integers(0, 2**31 - 1),
    st.sampled_from([0, 2]),
)
def test_the_few_rows_path_decides_as_the_vectorised_one(cuts, seed, crc):
    # a live read at a low rate brings one or two packets, checked on Python integers; the same
    # bytes through the numpy path (forced for every run) give the same items and counters,
    # with garbage, flipped bytes, dropped packets and long jumps in the stream
    cfg = default_unit()
    n = 200
    rng = np.random.default_rng(seed)
    ticks = sample_ticks(n, cfg.divider).copy()
    ticks[120:] += int(rng.integers(0, 3)) * 40 * cfg.divider  # a jump of dropped packets
    rows = encode_packets(cfg, ticks, _signals(n, seed % 7), crc_bytes=crc)
    parts = []
    for i, row in enumerate(rows):
        r = rng.random()
        b = bytearray(row.tobytes())
        if r < 0.05:
            parts.append(rng.integers(0, 256, int(rng.integers(1, 40))).astype(np.uint8).tobytes())
        elif r < 0.08:
            b[int(rng.integers(0, len(b)))] ^= 1 << int(rng.integers(0, 8))
        elif r < 0.11 and crc:  # a timestamp off the grid (or far ahead) that passes the CRC
            step = int(rng.choice([1, 3, 7, 60, 1000, 20000])) * cfg.divider
            step += int(rng.integers(-3, 4)) * int(rng.random() < 0.5)
            b[1:4] = ((int.from_bytes(b[1:4], "little") + step) % (1 << 24)).to_bytes(3, "little")
            b[-2:] = crc16(bytes(b[:-2])).to_bytes(2, "little")
        if rng.random() > 0.03 or i == 0:
            parts.append(bytes(b))
    data = b"".join(parts)
    chunks, at = [], 0
    for c in cuts * (len(data) // max(sum(cuts), 1) + 1):
        if at >= len(data):
            break
        chunks.append(data[at : at + c])
        at += c

    def run():
        d = F.Decoder(cfg.layout(crc_bytes=crc), cfg.divider, streaming=True)
        items = []
        for c in chunks:
            items += d.feed(c)
        items += d.flush()
        got = [
            (i.packets.tolist(), i.timestamps.tolist(), i.ticks.tolist(), i.lost.tolist())
            if isinstance(i, F.DataPackets)
            else i
            for i in items
        ]
        return got, (d.packets, d.lost_packets, d.resyncs, d.discarded_bytes)

    few = run()
    saved = F._FEW_ROWS
    F._FEW_ROWS = 0
    try:
        vectorised = run()
    finally:
        F._FEW_ROWS = saved
    assert few == vectorised
