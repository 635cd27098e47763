"""The Rerun recording read back: entities and their row counts, the blueprint, the map, the
chunking, the walk table and status, and what a failing or disconnected output leaves."""

from __future__ import annotations

import dataclasses
import math
import socket
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from shimmerlive.algorithms.base import EngineOutput
from shimmerlive.algorithms.gait_params import steady_state
from shimmerlive.errors import OutputError
from shimmerlive.pipeline.processor import Processor
from shimmerlive.records import (
    DeviceInfo,
    GaitEvent,
    Label,
    LinkGap,
    Pose,
    SampleBlock,
    Stride,
    UnitStatus,
    WalkSummary,
)
from shimmerlive.sinks.base import RunContext, RunEnd
from shimmerlive.sinks.rerun import RerunSink
from shimmerlive.sinks.rerun.columns import VIEWER_POLICY, Outlet
from shimmerlive.sinks.rerun.mapframe import first_heading
from shimmerlive.sinks.rerun.sink import (
    CLOCK_INTERVAL_S,
    DETECTOR_RATE_HZ,
    MAG_RATE_HZ,
    POSE_MAX_INTERVAL_S,
    POSE_MIN_INTERVAL_S,
    TARGET_STEP_S,
    TRAIL_PIECE_S,
    WIDE_RANGE_RATE_HZ,
)
from tests.paths import GAITMAP_CSV
from tests.rrd_helpers import (
    blueprint_views,
    column,
    scalars,
    static_entities,
    timed_rows_per_entity,
    times_ns,
)

DEV = "right"


@dataclass
class Session:
    info: DeviceInfo
    block: SampleBlock
    labels: list[Label]
    truth: dict[str, Any]


@pytest.fixture(scope="module")
def demo() -> Session:
    """The simulated demo walk (55 s, one walk there and back) as one calibrated block."""
    from shimmerlive.commands._simulated import unit_for_scenario
    from shimmerlive.sim import load_scenario, simulate

    sc = load_scenario("demo")
    res = simulate(sc, seed=3)
    unit = unit_for_scenario(sc, res.sample_rate_hz)
    info = unit.device_info(DEV, placement="ankle", side="right")
    n = len(res.t_s)
    block = SampleBlock(
        DEV,
        np.asarray(res.t_s, dtype=float),
        np.arange(n, dtype=np.int64),
        {k: np.asarray(v, dtype=float) for k, v in res.channels.items()},
        host_time_ns=(1_767_225_600e9 + np.asarray(res.t_s) * 1e9).astype(np.int64),
    )
    truth = res.truth.to_json()
    labels = [Label(w["label"], w["start_s"], w["end_s"]) for w in truth["walks"]]
    return Session(info, block, labels, truth)


@dataclass
class Written:
    path: Path
    outputs: list[EngineOutput]
    strides: list[Stride]
    sink: RerunSink


def _write(path: Path, s: Session, *, per: int, truth: bool = True) -> Written:
    """The session through the processor and the sink, ``per`` samples per block."""
    sink = RerunSink(str(path), application="test")
    sink.open(RunContext((s.info,), "default", {}, "x", "mcap", truth=s.truth if truth else None))
    outputs: list[EngineOutput] = []

    def on_output(device: str, out: EngineOutput) -> None:
        outputs.append(out)
        sink.log_output(device, out)

    proc = Processor(preset="default", devices=[s.info])
    for lab in s.labels:
        proc.feed(lab)
        sink.log_item(lab)
    for a in range(0, len(s.block), per):
        b = s.block.slice(a, a + per)
        out = proc.feed_block(b)
        if out is not None:
            on_output(DEV, out)
        sink.log_samples(b)
    results = proc.finish_outputs(on_output)
    sink.finish(RunEnd("end", results, {}))
    sink.close()
    return Written(path, outputs, list(results[0].strides), sink)


@pytest.fixture(scope="module")
def offline(demo: Session, tmp_path_factory: pytest.TempPathFactory) -> Written:
    return _write(tmp_path_factory.mktemp("rrd") / "offline.rrd", demo, per=256)


def _all(outputs: list[EngineOutput], field: str) -> list[Any]:
    return [x for o in outputs for x in getattr(o, field)]


def test_every_entity_has_the_rows_its_inputs_give(offline: Written, demo: Session) -> None:
    n = len(demo.block)
    out = offline.outputs
    strides = _all(out, "strides")
    phases = _all(out, "stance_phases")
    walks = _all(out, "walks")
    shoe = np.concatenate([o.diagnostics["steps/shoe"][1] for o in out if o.diagnostics])
    thr = np.concatenate([o.diagnostics["steps/threshold"][1] for o in out if o.diagnostics])
    # a threshold run of equal values keeps its first and last row
    change = np.flatnonzero(np.diff(thr) != 0)
    thr_rows = len(np.unique(np.concatenate([[0, len(thr) - 1], change, change + 1])))
    # the poses drawn: at most every POSE_MIN_INTERVAL_S, every POSE_MAX_INTERVAL_S at least
    drawn = times_ns(offline.path, "/world/right") / 1e9
    gaps = np.diff(drawn)
    step = np.diff([p.t_s for p in _all(out, "poses")]).max()  # the engine's pose interval
    assert gaps.min() >= POSE_MIN_INTERVAL_S - 1e-6
    assert gaps.max() <= POSE_MAX_INTERVAL_S + step + 1e-6
    pieces = len(np.unique(np.floor(drawn / TRAIL_PIECE_S)))
    duration = float(demo.block.t_s[-1] - demo.block.t_s[0])
    assert len(drawn) < 0.8 * duration / POSE_MIN_INTERVAL_S  # a foot standing still: fewer
    rate = demo.info.sample_rate_hz

    def reduced(target_hz: float) -> int:  # one row per window, the last part window at the end
        return math.ceil(n / round(rate / target_hz))

    clock_rows, due = 0, float(demo.block.t_s[0])
    for t in demo.block.t_s:
        if t >= due:
            clock_rows, due = clock_rows + 1, float(t) + CLOCK_INTERVAL_S
    by_walk = [[s for s in strides if s.walk == w.index] for w in walks]
    left_out = sum(len(ws) - len(steady_state(ws)[0]) for ws in by_walk)
    lab = demo.labels[0]
    target_rows = 1 + len(np.arange(lab.start_s + TARGET_STEP_S, lab.end_s, TARGET_STEP_S)) + 2
    expected = {
        "/right/imu/accel": n,
        "/right/imu/gyro": n,
        "/right/imu/mag": reduced(MAG_RATE_HZ),
        "/right/signals/accel_wr": reduced(WIDE_RANGE_RATE_HZ),
        "/right/signals/battery": math.floor(duration),  # one mean per second
        "/right/clock": clock_rows,
        "/right/steps/shoe": reduced(DETECTOR_RATE_HZ),
        "/right/steps/threshold": thr_rows,
        "/right/steps/events": len(_all(out, "events")),
        "/right/stance/accel": 3 * len(phases),  # start, end, break
        "/right/stance/gyro": 3 * len(phases),
        "/right/gait/stride_length": len(strides),
        "/right/gait/stride_velocity": len(strides),
        "/right/gait/step_frequency": len(strides),
        # a cross on each stride a walk's mean leaves out, at the walk's end
        "/right/gait/left_out/stride_length": left_out,
        "/right/gait/left_out/stride_velocity": left_out,
        "/map/right/trajectory": len(strides),
        "/map/right/position": len(strides),
        "/world/right": len(drawn),  # position: the frame the 3D view looks from
        "/world/right/sensor": len(drawn),  # orientation
        "/world/paths/right": pieces,  # the trail in pieces of TRAIL_PIECE_S
        "/session/labels": len(demo.labels),
        "/session/target_cadence": target_rows,
        "/session/walks": 1 + len(walks) + 1,  # empty table, each walk's end, the end
        "/session/status": 1 + math.ceil(duration / 10.0) + 1,  # empty, every 10 s, the end
    }
    assert len(shoe) == n and len(strides) > 20 and left_out >= 4  # the walk's ends at least
    assert timed_rows_per_entity(offline.path) == expected
    assert {"/map/truth", "/map/start", "/world", "/right/info", "/world/right/sensor"} <= (
        static_entities(offline.path)
    )


def test_the_blueprint_has_the_experimenters_views(offline: Written) -> None:
    views = {(v["class"], v["name"]): v for v in blueprint_views(offline.path).values()}
    for key in [
        ("TimeSeries", "right (ankle): acceleration (m/s²)"),
        ("TimeSeries", "right (ankle): angular rate (deg/s)"),
        ("TimeSeries", "stride length (m): × not in the walk's mean"),
        ("TimeSeries", "stride velocity (m/s): × not in the walk's mean"),
        ("TimeSeries", "step frequency (steps/min): the target cadence in white, when known"),
        ("2D", "path, north up (m)"),
        ("3D", "sensor and foot path, last 4 s (m)"),
        ("TextDocument", "walks"),
        ("TextDocument", "units"),
        ("TextLog", "session log: labels, gaps, verdicts"),
        ("TimeSeries", "right (ankle): stance detector (statistic, thresholds)"),
        ("TimeSeries", "right (ankle): wide-range acceleration (m/s²)"),
        ("TimeSeries", "right (ankle): magnetic field (gauss)"),
    ]:
        assert key in views, key
    assert views[
        ("TimeSeries", "step frequency (steps/min): the target cadence in white, when known")
    ]["contents"]
    stance = views[("TimeSeries", "right (ankle): acceleration (m/s²)")]["contents"]
    assert "/right/stance/accel" in str(stance)


def _strips(path: Path, entity: str) -> list[np.ndarray]:
    return [np.asarray(row[0]) for row in column(path, entity, "LineStrips2D:strips")]


def test_map_is_one_segment_per_stride_from_the_start_inside_the_bounds(
    offline: Written, demo: Session
) -> None:
    segs = _strips(offline.path, "/map/right/trajectory")
    assert len(segs) == len(offline.strides)  # one point per stride, not per stride squared
    assert all(s.shape == (2, 2) for s in segs)
    joined = np.array([s[1] for s in segs[:-1]])
    np.testing.assert_allclose(joined, np.array([s[0] for s in segs[1:]]), atol=1e-5)
    path = demo.truth["walks"][0]["path_xy_m"]
    start_view = np.array([path[0][0], -path[0][1]])  # the view's y points down
    np.testing.assert_allclose(segs[0][0], start_view, atol=1e-5)  # starts at the start
    # leaves along the known path's first leg once 2 m from the start
    pts = np.array([s[1] for s in segs])
    far = pts[np.hypot(*(pts - start_view).T) >= 2.0][0] - start_view
    heading = first_heading(path)
    assert heading is not None
    assert math.atan2(-far[1], far[0]) == pytest.approx(heading, abs=1e-5)
    (bp,) = [v for v in blueprint_views(offline.path).values() if v["class"] == "2D"]
    x0, x1 = bp["bounds"]["x_range"]
    y0, y1 = bp["bounds"]["y_range"]
    truth = np.array([[x, -y] for x, y in path])
    everything = np.vstack([pts, segs[0][:1], truth])
    assert np.all((everything[:, 0] > x0) & (everything[:, 0] < x1))
    assert np.all((everything[:, 1] > y0) & (everything[:, 1] < y1))
    # the file has one layout, sent at the end (a layout is about 230 kB)
    assert blueprint_views(offline.path, last=False) == blueprint_views(offline.path)


def test_live_sized_blocks_give_the_same_file_within_ten_percent(
    offline: Written, demo: Session, tmp_path: Path
) -> None:
    live = _write(tmp_path / "live.rrd", demo, per=4)  # a live session's few-packet blocks
    a, b = live.path.stat().st_size, offline.path.stat().st_size
    assert abs(a - b) / b < 0.10, (a, b)
    assert live.sink.outlets[0].chunks_sent < 120  # not one chunk per block (709 blocks)


def test_samples_come_back_with_their_timelines(offline: Written, demo: Session) -> None:
    np.testing.assert_allclose(
        scalars(offline.path, "/right/imu/accel"), demo.block.channels["accel_ln"], rtol=1e-6
    )
    np.testing.assert_allclose(
        scalars(offline.path, "/right/imu/gyro"), demo.block.channels["gyro"], rtol=1e-6, atol=1e-5
    )
    # the sample index and the host clock: on the clock entity, once a second
    picked = np.searchsorted(demo.block.t_s, times_ns(offline.path, "/right/clock") / 1e9 - 1e-9)
    seq = times_ns(offline.path, "/right/clock", "sample")
    assert seq.tolist() == demo.block.seq[picked].tolist()
    wall = times_ns(offline.path, "/right/clock", "wall_time")
    assert wall.tolist() == demo.block.host_time_ns[picked].tolist()
    # the simulated host clock runs with the sensor's: host minus sensor stays 0 ms
    np.testing.assert_allclose(scalars(offline.path, "/right/clock").ravel(), 0.0, atol=1e-3)
    # the magnetometer: means of its windows; the wide-range accelerometer: their peaks
    k = round(demo.info.sample_rate_hz / MAG_RATE_HZ)
    mag = demo.block.channels["mag"]
    m = len(mag) - len(mag) % k
    np.testing.assert_allclose(
        scalars(offline.path, "/right/imu/mag")[: m // k],
        mag[:m].reshape(-1, k, 3).mean(axis=1),
        rtol=1e-5,
        atol=1e-6,
    )
    wr = demo.block.channels["accel_wr"][:m].reshape(-1, k, 3)
    peaks = scalars(offline.path, "/right/signals/accel_wr")[: m // k]
    np.testing.assert_allclose(np.abs(peaks), np.abs(wr).max(axis=1), rtol=1e-6)
    walks = column(offline.path, "/session/walks", "TextDocument:text")
    assert "walk 70 ppm" not in walks[0][0] and demo.labels[0].text in walks[-1][0]
    status = column(offline.path, "/session/status", "TextDocument:text")[-1][0]
    assert f"| {len(demo.block)} | 0 |" in status  # samples, none lost


def _sink(tmp_path: Path, name: str = "s.rrd", **kw: Any) -> RerunSink:
    sink = RerunSink(str(tmp_path / name), application="test", **kw)
    sink.open(RunContext((DeviceInfo(DEV, sample_rate_hz=51.2),), "default", {}, "x", "mcap"))
    return sink


def _end(sink: RerunSink) -> None:
    """As a run ends: finish (the file gets its name), then close."""
    sink.finish(RunEnd("end", [], {}))
    sink.close()


def _stride(k: int, xy: tuple[float, float], heading_deg: float = 0.0) -> Stride:
    return Stride(DEV, k, 0, float(k), k + 1.0, 1.0, 1.0, heading_deg, xy)


def test_map_without_a_known_path_starts_at_the_origin_heading_north(tmp_path: Path) -> None:
    sink = _sink(tmp_path)
    # the navigation frame leaves east from (5, 5): its heading is arbitrary without a compass
    strides = [_stride(k, (6.0 + k, 5.0)) for k in range(4)]
    sink.log_output(DEV, EngineOutput(strides=strides[:1]))  # 1 m from the start: held
    sink.log_output(DEV, EngineOutput(strides=strides[1:]))
    _end(sink)
    segs = _strips(tmp_path / "s.rrd", "/map/right/trajectory")
    pts = np.array([segs[0][0]] + [s[1] for s in segs])
    # north up: the view's y is −north
    np.testing.assert_allclose(pts, [[0, 0], [0, -1], [0, -2], [0, -3], [0, -4]], atol=1e-6)
    t = times_ns(tmp_path / "s.rrd", "/map/right/trajectory")
    assert t.tolist() == [1e9 * (k + 1) for k in range(4)]  # the held stride at its own time


def test_a_unit_s_map_starts_on_the_path_of_the_walk_it_first_walks(tmp_path: Path) -> None:
    """A protocol whose first walk was skipped: the map put the second walk's estimate on the
    first walk's path (its start, its first leg), the thesis loop's turned-round twin."""
    first = [[0.0, 0.0], [0.0, 8.0]]  # north
    second = [[0.0, 8.0], [8.0, 8.0]]  # then east, from where the first ended
    known = {"walks": [{"label": "one", "path_xy_m": first}, {"label": "two", "path_xy_m": second}]}
    sink = RerunSink(str(tmp_path / "s.rrd"), application="test")
    ctx = RunContext((DeviceInfo(DEV, sample_rate_hz=51.2),), "default", {}, "x", "mcap")
    sink.open(dataclasses.replace(ctx, known_path=known))
    sink.log_item(Label("two (redo)", 0.0, None, kind="walk"))  # only the second walk, redone
    strides = [_stride(k, (6.0 + k, 5.0)) for k in range(4)]  # its navigation frame: east
    sink.log_output(DEV, EngineOutput(strides=strides))
    _end(sink)
    segs = _strips(tmp_path / "s.rrd", "/map/right/trajectory")
    pts = np.array([segs[0][0]] + [s[1] for s in segs])
    np.testing.assert_allclose(pts, [[0, -8], [1, -8], [2, -8], [3, -8], [4, -8]], atol=1e-6)


def test_walk_summary_status_and_gaps_reach_the_table_and_the_log(tmp_path: Path) -> None:
    sink = _sink(tmp_path)
    block = SampleBlock(DEV, np.arange(100) / 51.2, np.arange(100), {"gyro": np.zeros((100, 3))})
    sink.log_samples(block)
    sink.log_item(LinkGap(DEV, 1.0, 1.2, 10, "packets lost"))
    sink.log_item(UnitStatus(DEV, 2.0, 0, 100, 50.9, lost_samples=10, battery_mv=3950.0,
                             clipped={"accel_ln": 3}))  # fmt: skip
    summary = WalkSummary(
        DEV, 0, "walk 70 ppm #1", 0.2, 1.9, 33, 69.7, 0.98, 0.04, 0.58, 32.2, 0.3,
        target_ppm=70.0, verdict="attention", reasons=("step frequency 3 % off target",),
    )  # fmt: skip
    sink.log_item(summary)
    sink.finish(RunEnd("end", [], {}, walk_summaries=[summary]))
    _end(sink)
    path = tmp_path / "s.rrd"
    log = column(path, "/session/labels", "TextLog:text")
    levels = column(path, "/session/labels", "TextLog:level")
    assert "10 samples lost" in log[0][0] and levels[0] == ["WARN"]
    assert "attention: step frequency 3 % off target" in log[1][0] and levels[1] == ["WARN"]
    table = column(path, "/session/walks", "TextDocument:text")[-1][0]
    assert "| walk 70 ppm #1 | 33 | 69.7 (70) | 0.98 ± 0.04 |" in table
    assert "attention: step frequency 3 % off target" in table
    status = column(path, "/session/status", "TextDocument:text")[-1][0]
    assert "| 50.9 | 100 | 10 | 0 | 3.95 | low-noise accel 3 |" in status
    assert scalars(path, "/right/status/packet_rate").ravel().tolist() == pytest.approx([50.9])


def test_units_fed_out_of_step_get_tables_as_of_the_cursor(tmp_path: Path) -> None:
    """A run from files feeds one unit's whole file before the other's: each table shows each
    unit as of the table's own time (the left unit's 1536 samples had been shown at 10 s, and
    its walk ending at 25 s beside the right's ending at 8 s)."""
    sink = RerunSink(str(tmp_path / "s.rrd"), application="test")
    units = (DeviceInfo("left", sample_rate_hz=51.2), DeviceInfo("right", sample_rate_hz=51.2))
    sink.open(RunContext(units, "default", {}, "x", "mcap"))
    for dev, end_s in (("left", 25.0), ("right", 8.0)):
        for k in range(3):  # 10 s blocks
            n = np.arange(512 * k, 512 * (k + 1))
            sink.log_samples(SampleBlock(dev, n / 51.2, n, {"gyro": np.zeros((512, 3))}))
        sink.log_item(WalkSummary(dev, 0, f"{dev} walk", 1.0, end_s, 10, 100.0, 1.2, 0.03,
                                  1.0, 12.0, 0.1))  # fmt: skip
    _end(sink)
    path = tmp_path / "s.rrd"
    status = column(path, "/session/status", "TextDocument:text")
    at = times_ns(path, "/session/status") / 1e9
    walks = column(path, "/session/walks", "TextDocument:text")
    walks_at = times_ns(path, "/session/walks") / 1e9
    assert len(status) >= 4 and len(walks) >= 3
    for t, (text,) in zip(at, status, strict=True):
        counts = {line.split("|")[1].strip(): line.split("|")[3].strip()
                  for line in text.splitlines()[2:]}  # fmt: skip
        blocks = math.ceil(t / 10.0)  # each block's end: 9.98, 19.98 and 29.98 s
        expected = str(512 * blocks) if blocks else "–"
        assert counts == {"left": expected, "right": expected}, (t, text)
    for t, (text,) in zip(walks_at, walks, strict=True):
        assert ("left walk" in text) == (t >= 25.0) and ("right walk" in text) == (t >= 8.0)


def test_a_live_run_keeps_no_history_of_its_tables(tmp_path: Path) -> None:
    """The as-of history is for runs from files: live, every unit status was kept for the whole
    session (17 MiB for 8 h of two units) and never read."""
    sink = RerunSink(str(tmp_path / "s.rrd"), application="test")
    units = (DeviceInfo("left", sample_rate_hz=51.2), DeviceInfo("right", sample_rate_hz=51.2))
    sink.open(RunContext(units, "default", {}, "x", "live", live=True))
    for k in range(100):
        for dev in ("left", "right"):
            sink.log_item(UnitStatus(dev, float(k), 0, 51 * k, 51.2))
    sink.log_item(WalkSummary("left", 0, "w", 1.0, 9.0, 10, 100.0, 1.2, 0.03, 1.0, 12.0, 0.1))
    assert not sink._status_as_of._rows and not sink._walks_as_of._rows
    _end(sink)
    status = column(tmp_path / "s.rrd", "/session/status", "TextDocument:text")
    assert len(status) >= 10  # the tables were still made as they came, every 10 s at least
    assert "| left | 51.2 |" in status[-1][0] and "| right | 51.2 |" in status[-1][0]


def test_a_viewer_watching_a_run_from_files_gets_the_tables_as_they_come(tmp_path: Path) -> None:
    """``replay``/``process`` with a viewer: the walk and unit tables reach the viewer while
    the run goes (the file gets its as-of tables at the end); before, the viewer's tables stayed
    empty until the last unit's file had been read."""
    sink = RerunSink(str(tmp_path / "s.rrd"), application="test")
    sink.open(RunContext((DeviceInfo(DEV, sample_rate_hz=51.2),), "default", {}, "x", "mcap"))
    rec = sink._stream()
    watching = rec.memory_recording()
    viewer = Outlet(rec, VIEWER_POLICY, name="viewer")
    sink.outlets.append(viewer)
    sink._viewer_outlets.append(viewer)
    to_file: list[str] = []
    file_add = sink.outlets[0].add

    def add(entity: str, *args: Any, **kw: Any) -> None:
        to_file.append(entity)
        file_add(entity, *args, **kw)

    sink.outlets[0].add = add  # type: ignore[method-assign]
    n = np.arange(512)
    sink.log_samples(SampleBlock(DEV, n / 51.2, n, {"gyro": np.zeros((512, 3))}))
    sink.log_item(WalkSummary(DEV, 0, "walk 70 ppm #1", 1.0, 9.0, 10, 70.0, 1.2, 0.03,
                              1.0, 12.0, 0.1))  # fmt: skip
    viewer.flush()
    during = tmp_path / "during.rrd"
    during.write_bytes(watching.drain_as_bytes())
    assert "walk 70 ppm #1" in column(during, "/session/walks", "TextDocument:text")[-1][0]
    assert "| 512 |" in column(during, "/session/status", "TextDocument:text")[-1][0]
    assert "/session/walks" not in to_file  # the file's tables come at the end, as of their time
    _end(sink)
    walks = column(tmp_path / "s.rrd", "/session/walks", "TextDocument:text")
    assert "walk 70 ppm #1" in walks[-1][0]


def test_lost_samples_break_the_signal_lines_and_the_map_marks_the_gap(tmp_path: Path) -> None:
    """A 4 s link gap was drawn as straight lines across the signals, and the map's path went
    on from the stride before with nothing to say the walk between is not in the data."""
    sink = _sink(tmp_path)
    n = np.arange(100)
    for seq in (n, n + 300, np.r_[n + 400, n + 520]):  # a hole before a block and one inside
        block = SampleBlock(DEV, seq / 51.2, seq, {"gyro": np.ones((len(seq), 3))})
        sink.log_samples(block)
    strides = [_stride(k, (0.0, 1.0 + k), heading_deg=90.0) for k in range(3)]
    # a stand of 30 s, then a walk: no gap (the foot stood where its last stride ended)
    walk = [Stride(DEV, 3 + k, 1, 33.0 + k, 34.0 + k, 1.0, 1.0, 90.0, (0.0, 4.0 + k))
            for k in range(2)]  # fmt: skip
    sink.log_output(DEV, EngineOutput(strides=[*strides, *walk]))
    sink.log_item(LinkGap(DEV, 35.5, 39.5, 205, "link lost"))
    # 4.5 s after stride 4 ended, 3 m further on: the walk between is not in the data
    after = Stride(DEV, 5, 1, 39.5, 40.5, 1.0, 1.0, 90.0, (0.0, 8.0))
    sink.log_output(DEV, EngineOutput(strides=[after]))
    _end(sink)
    path = tmp_path / "s.rrd"
    gyro = scalars(path, "/right/imu/gyro")
    t = times_ns(path, "/right/imu/gyro") / 1e9
    holes = np.isnan(gyro[:, 0])
    assert len(gyro) == 402 and holes.sum() == 2
    np.testing.assert_allclose(t[holes], [(99 + 300) / 2 / 51.2, (499 + 520) / 2 / 51.2])
    marks = column(path, "/map/right/gaps", "Points2D:labels")
    assert [m for m in marks if m] == [["right: no strides for 4.5 s"]]
    segs = column(path, "/map/right/trajectory", "LineStrips2D:strips")
    assert len(segs) == 6  # the stride after the gap is drawn alone, 1 m long (not 3 m)
    np.testing.assert_allclose(np.hypot(*np.subtract(*np.array(segs[-1][0]))), 1.0, atol=1e-9)


def test_the_stride_plots_hold_strides_longer_than_their_range(tmp_path: Path) -> None:
    """The thesis preset's strides of 4 to 8 m were all above the fixed 2 m of the plot."""
    for length, top in ((1.4, 2.0), (5.5, 6.0)):
        sink = _sink(tmp_path, f"s{length}.rrd")
        strides = [Stride(DEV, k, 0, k, k + 1.0, length, length / 1.1, 90.0, (0, length * k))
                   for k in range(1, 4)]  # fmt: skip
        sink.log_output(DEV, EngineOutput(strides=strides))
        _end(sink)
        views = {v["name"]: v for v in blueprint_views(tmp_path / f"s{length}.rrd").values()}
        assert views["stride length (m): × not in the walk's mean"]["range"] == [-0.1, top]
        assert views["stride velocity (m/s): × not in the walk's mean"]["range"] == [-0.1, top]


def test_a_label_with_its_target_fits_the_log_views_body_column(tmp_path: Path) -> None:
    """The session log's body column shows about 38 characters beside the walks table; the
    label's line read "label: walk 70 ppm #1 (target 70 steps/m" there."""
    sink = _sink(tmp_path)
    sink.log_item(Label("walk 100 ppm #3", 0.5, 1.5))
    sink.log_item(Label("standing baseline", 1.6, 1.9))
    block = SampleBlock(DEV, np.arange(100) / 51.2, np.arange(100), {"gyro": np.zeros((100, 3))})
    sink.log_samples(block)
    _end(sink)
    log = [row[0] for row in column(tmp_path / "s.rrd", "/session/labels", "TextLog:text")]
    assert log == ["walk 100 ppm #3: target 100 steps/min", "label: standing baseline"]
    assert max(map(len, log)) <= 38


def test_how_the_run_ended_is_the_session_logs_last_line(tmp_path: Path) -> None:
    """A unit lost for good (exit 4) left no trace in the .rrd: no log line, no gap."""
    sink = _sink(tmp_path)
    block = SampleBlock(DEV, np.arange(100) / 51.2, np.arange(100), {"gyro": np.zeros((100, 3))})
    sink.log_samples(block)
    sink.finish(RunEnd("unit_lost", [], {}, message="right: link lost for good"))
    sink.close()
    log = column(tmp_path / "s.rrd", "/session/labels", "TextLog:text")
    levels = column(tmp_path / "s.rrd", "/session/labels", "TextLog:level")
    assert log[-1] == ["the run ended: a unit was lost for good: right: link lost for good"]
    assert levels[-1] == ["WARN"]
    quiet = _sink(tmp_path, "q.rrd")
    quiet.log_samples(block)
    _end(quiet)  # a plain end adds nothing
    assert not timed_rows_per_entity(tmp_path / "q.rrd").get("/session/labels")


def test_a_status_without_a_battery_reading_takes_the_samples_battery(tmp_path: Path) -> None:
    """A replayed unit status has no battery reading: the status table said "–" for the whole
    replay, and the battery only in its last row."""
    sink = _sink(tmp_path)
    n = 600
    ch = {"gyro": np.zeros((n, 3)), "battery": np.full(n, 4090.0)}
    sink.log_samples(SampleBlock(DEV, np.arange(n) / 51.2, np.arange(n), ch))
    sink.log_item(UnitStatus(DEV, 5.0, 0, n, 51.2))  # no battery_mv
    _end(sink)
    tables = column(tmp_path / "s.rrd", "/session/status", "TextDocument:text")
    times = times_ns(tmp_path / "s.rrd", "/session/status")
    at_status = [t[0] for t, ns in zip(tables, times, strict=True) if ns == 5_000_000_000]
    assert at_status and all("| 4.09 |" in t for t in at_status), tables


def test_labels_dated_ahead_wait_for_the_samples(tmp_path: Path) -> None:
    """A protocol's labels given at the start reach the viewer when the samples do, so the
    viewer's cursor (which follows the newest data) stays with the samples."""
    sink = RerunSink(application="test", memory=True)
    sink.open(RunContext((DeviceInfo(DEV),), "default", {}, "x", "live", live=True))
    sink.log_item(Label("walk 85 ppm #1", 20.0, 40.0))
    block = SampleBlock(DEV, np.arange(512) / 51.2, np.arange(512), {"gyro": np.zeros((512, 3))})
    sink.log_samples(block)  # up to 10 s
    sink.outlets[0].flush()
    sink.outlets[0].rec.flush(timeout_sec=5)
    early = tmp_path / "early.rrd"
    early.write_bytes(sink.memory.drain_as_bytes())
    rows = timed_rows_per_entity(early)
    assert "/session/labels" not in rows and "/session/target_cadence" not in rows
    assert rows["/right/imu/gyro"] == 512
    _end(sink)


def test_events_poses_and_diagnostics_of_one_output(tmp_path: Path) -> None:
    sink = _sink(tmp_path)
    t = np.arange(200) / 51.2
    thr = np.repeat([10.0, 100.0, 100.0, 1000.0], 50)
    out = EngineOutput(
        events=[GaitEvent(DEV, "stance_start", 1.0, 51), GaitEvent(DEV, "stance_end", 1.5, 77)],
        # 1 s walking at 0.5 m/s, then 3 s standing still
        poses=[
            Pose(DEV, 0.02 * k, (1.0, 0.0, 0.0, 0.0), (0.01 * min(k, 49), 0.0, 0.0))
            for k in range(200)
        ],
        diagnostics={"steps/threshold": (t, thr)},
    )
    sink.log_output(DEV, out)
    _end(sink)
    path = tmp_path / "s.rrd"
    assert scalars(path, "/right/steps/events").ravel().tolist() == [1.0, -1.0]
    kept = scalars(path, "/right/steps/threshold").ravel()
    # first and last row of each run, as log10
    np.testing.assert_allclose(kept, [1.0, 1.0, 2.0, 2.0, 3.0, 3.0])
    np.testing.assert_array_equal(
        times_ns(path, "/right/steps/threshold"), np.round(t[[0, 49, 50, 149, 150, 199]] * 1e9)
    )
    # drawn point to point: a zoomed-out pixel's average of a run's end and the next run's
    # start drew each step as a ramp through the whole baseline
    import rerun as rr

    policy = column(path, "/right/steps/threshold", "SeriesLines:aggregation_policy")
    assert policy == [[rr.components.AggregationPolicy.Off.value]]
    q = column(path, "/world/right/sensor", "Transform3D:quaternion")
    assert q[0] == [[0.0, 0.0, 0.0, 1.0]]  # x, y, z, w
    drawn = times_ns(path, "/world/right") / 1e9
    # walking: every fifth pose (0.1 s); standing still: the first, then one after 2 s
    np.testing.assert_allclose(drawn, [*np.arange(11) / 10, 3.0], atol=1e-9)
    assert len(q) == len(drawn)
    last = column(path, "/world/right", "Transform3D:translation")[-1]
    np.testing.assert_allclose(last, [[0.49, 0.0, 0.0]], rtol=1e-6)


def test_unwritable_path_is_an_output_error(tmp_path: Path) -> None:
    with pytest.raises(OutputError, match="no/such/dir"):
        RerunSink.to_file(str(tmp_path / "no" / "such" / "dir" / "x.rrd"), devices=[])


def test_a_failed_sink_keeps_the_previous_file(tmp_path: Path) -> None:
    (tmp_path / "s.rrd").write_bytes(b"the last run's recording")
    sink = _sink(tmp_path)
    bad = EngineOutput(events=[GaitEvent(DEV, "jump", 1.0, 1)])  # type: ignore[arg-type]
    with pytest.raises(KeyError):
        sink.log_output(DEV, bad)
    sink.close()
    assert (tmp_path / "s.rrd").read_bytes() == b"the last run's recording"
    assert not (tmp_path / "s.rrd.part").exists()


def test_a_sink_closed_without_finish_writes_no_file(tmp_path: Path) -> None:
    """A run that failed before its end (an input with no samples) closes its sinks without
    finishing them: no file under the name, no part file."""
    sink = _sink(tmp_path)
    sink.log_samples(SampleBlock(DEV, np.arange(10) / 51.2, np.arange(10), {}))
    sink.close()
    assert not list(tmp_path.iterdir())


class _ClosedViewer:
    """A viewer that went away: its port accepts a connection and closes it at once."""

    def __init__(self) -> None:
        self.server = socket.create_server(("127.0.0.1", 0))
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                conn, _ = self.server.accept()
            except OSError:
                return
            conn.close()

    def ensure_running(self) -> str:
        return f"rerun+http://127.0.0.1:{self.server.getsockname()[1]}/proxy"


def test_viewer_gone_costs_no_data(tmp_path: Path) -> None:
    viewer = _ClosedViewer()
    sink = _sink(tmp_path, viewer=viewer)  # type: ignore[arg-type]
    n = 3000
    block = SampleBlock(DEV, np.arange(n) / 51.2, np.arange(n), {"gyro": np.ones((n, 3))})
    sink.log_samples(block)
    _end(sink)  # returns (the gRPC sink gives up), the file has every row
    viewer.server.close()
    assert len(scalars(tmp_path / "s.rrd", "/right/imu/gyro")) == n


def test_units_of_unknown_placement_log_no_empty_session_record(tmp_path: Path) -> None:
    """Two units on ports given no placement: the session record held only their empty
    placements, which Rerun drops, and the terminal got a RerunWarning and a Rust WARN line."""
    import warnings

    from shimmerlive.sinks.rerun import paths as P
    from tests.rrd_helpers import column

    sink = RerunSink(str(tmp_path / "s.rrd"), application="test")
    units = (DeviceInfo("left", side="left"), DeviceInfo("right", side="right"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RerunWarning fails the test
        sink.open(RunContext(units, "default", {}, "x", "live"))
        _end(sink)
    assert column(tmp_path / "s.rrd", P.SESSION_INFO, "placement.left") == []


def test_two_units_share_the_map_and_the_gait_plots(tmp_path: Path) -> None:
    sink = RerunSink(str(tmp_path / "two.rrd"), application="test")
    # the left unit streams its accelerometer and gyroscope only (a generic CSV), the right
    # one does not say which channels
    left = DeviceInfo("left", side="left", channels=("accel_ln", "gyro"))
    right = DeviceInfo("right", side="right")
    sink.open(RunContext((left, right), "default", {}, "x", "mcap"))
    for dev, x in (("left", -0.2), ("right", 0.2)):
        strides = [Stride(dev, k, 0, k, k + 1.0, 1.2, 1.0, 90.0, (x, 1.2 * (k + 1)))
                   for k in range(3)]  # fmt: skip
        sink.log_output(dev, EngineOutput(strides=strides))
    _end(sink)
    rows = timed_rows_per_entity(tmp_path / "two.rrd")
    assert rows["/map/left/trajectory"] == rows["/map/right/trajectory"] == 3
    views = {v["name"]: v for v in blueprint_views(tmp_path / "two.rrd").values()}
    # which colour is which foot is in the titles: the legends of the short two-unit plots
    # covered the first strides, and the map had no key at all
    lengths = views["stride length (m): left orange, right blue; × not in the walk's mean"]
    assert "left" in str(lengths["contents"]) and "right" in str(lengths["contents"])
    assert "path, north up (m): left orange, right blue" in views
    assert "left: acceleration (m/s²)" in views
    # a 3D view per unit, each following its own unit (one view followed the first only)
    for dev in ("left", "right"):
        view = views[f"{dev}: sensor and foot path, last 4 s (m)"]
        assert view["class"] == "3D" and view["origin"] == f"/world/{dev}"
        # its own unit only: each unit's navigation frame has its own start and heading
        other = "left" if dev == "right" else "right"
        query = str(view["contents"])
        assert f"/world/paths/{dev}" in query and "/world/**" not in query, query
        assert f"/world/{other}" not in query and f"/world/paths/{other}" not in query, query
    # the detector tab has no empty plots of channels a unit does not stream
    assert "right: wide-range acceleration (m/s²)" in views and "right: battery (mV)" in views
    assert "left: wide-range acceleration (m/s²)" not in views
    assert "left: magnetic field (gauss)" not in views and "left: battery (mV)" not in views
    assert "left: packet rate (Hz), lost samples" in views
    # the right foot's path is drawn narrower, over the left's (it was hidden under it)
    radii = {
        d: [r for r in column(tmp_path / "two.rrd", f"/map/{d}/trajectory", "LineStrips2D:radii")
            if r]
        for d in ("left", "right")
    }  # fmt: skip
    assert len(radii["left"]) == len(radii["right"]) == 1
    assert abs(radii["right"][0][0]) < abs(radii["left"][0][0])  # UI points: negative


def test_live_map_layouts_are_sent_off_the_processing_thread_newest_only(monkeypatch):
    import types

    from shimmerlive.sinks.rerun import sink as rerun_sink

    def layout(devices, live, map_range, gait_tops):  # type: ignore[no-untyped-def]
        return live, map_range

    monkeypatch.setattr(rerun_sink, "default_blueprint", layout)
    release, sent = threading.Event(), []
    callers: list[str] = []

    def send_blueprint(layout, **_):  # type: ignore[no-untyped-def]
        callers.append(threading.current_thread().name)
        release.wait(5)
        sent.append(layout)

    outlet = types.SimpleNamespace(rec=types.SimpleNamespace(send_blueprint=send_blueprint))
    sender = rerun_sink._LayoutSender([outlet])  # type: ignore[list-item]
    sender.want([], True, "first", {})
    for _ in range(200):  # the first is being sent (blocked); two more are asked for meanwhile
        if callers:
            break
        threading.Event().wait(0.01)
    sender.want([], True, "second", {})
    sender.want([], True, "third", {})
    release.set()
    for _ in range(200):
        if len(sent) == 2:
            break
        threading.Event().wait(0.01)
    sender.close()
    sender.want([], True, "after close", {})
    assert sent == [(True, "first"), (True, "third")]
    assert callers == ["shimmerlive-rerun-layout"] * 2


def test_a_run_that_found_no_walk_says_so_in_its_walk_table(tmp_path: Path) -> None:
    """A short run with no walk kept "no walk has ended yet" in its walk table after its end,
    while the terminal said "no walk found"."""
    from shimmerlive.cli import main
    from shimmerlive.sinks.rerun import paths as P
    from tests.rrd_helpers import column

    rrd = tmp_path / "short.rrd"
    argv = ["live", "--simulate", "demo", "--headless", "--speed", "10", "--duration", "3"]
    assert main([*argv, "--save", str(rrd)]) == 0
    tables = column(rrd, P.WALK_TABLE, "TextDocument:text")
    assert "no walk has ended yet" in str(tables[0]) and "no walk was found" in str(tables[-1])
    # the session's placement is a field per unit, in words (it was a Python dict's repr)
    assert column(rrd, P.SESSION_INFO, "placement.right") == [["ankle"]]


@pytest.mark.skipif(not GAITMAP_CSV.exists(), reason="the gaitmap example walk is not available")
def test_both_feet_of_a_file_are_plotted_on_one_scale(tmp_path: Path) -> None:
    """gaitmap's two feet, whose files give no range: the left foot's acceleration was drawn
    on ±105 m/s² and the right's on ±84, each from its own peak."""
    from shimmerlive.cli import main
    from tests.rrd_helpers import blueprint_views

    rrd = tmp_path / "gm.rrd"
    argv = ["process", str(GAITMAP_CSV), "--rate", "204.8", "--placement", "foot"]
    assert main([*argv, "--save", str(rrd), "--quiet"]) == 0
    views = blueprint_views(rrd).values()
    for ends in ("/imu/accel", "/imu/gyro"):
        ranges = {str(v["range"]) for v in views if (v["origin"] or "").endswith(ends)}
        assert len(ranges) == 1, (ends, ranges)
    origins = [v["origin"] for v in views if (v["origin"] or "").endswith("/imu/accel")]
    assert len(origins) == 2
