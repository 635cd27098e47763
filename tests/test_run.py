"""The run and its threads: clean stop, loud failure, back-pressure, pacing, sink faults, Ctrl-C,
labels that never block, outputs that never destroy data."""

from __future__ import annotations

import math
import queue
import threading
import time
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from shimmerlive import algorithms
from shimmerlive.algorithms.base import DeviceResult, EngineOutput
from shimmerlive.pipeline.run import KEPT_STANCES, Run
from shimmerlive.pipeline.threads import SourceReader, Worker
from shimmerlive.records import DeviceInfo, Label, SampleBlock, Stride
from shimmerlive.sinks.base import Sink
from shimmerlive.sources.base import MemorySource


class CountingEngine:
    """A stand-in preset: one 'stride' per 100 samples, so outputs are predictable."""

    preset = "counting"

    def __init__(self, info, settings=None, *, session_walks=None):
        self.info = info
        self.n = 0
        self.labels: list[str] = []

    @property
    def settings(self):
        return {}

    def update(self, block):
        out = EngineOutput()
        for _ in range(len(block)):
            self.n += 1
            if self.n % 100 == 0:
                k = self.n // 100
                out.strides.append(
                    Stride(self.info.device, k, 0, k - 1.0, float(k), 1.0, 1.0, 0.0, (0.0, 0.0))
                )
        return out

    def add_label(self, label):
        self.labels.append(label.text)

    def finish(self):
        return EngineOutput()

    def result(self):
        return DeviceResult(self.info.device, "", 100.0, self.n, 0, [], [], [], [])


@pytest.fixture
def counting_preset(monkeypatch):
    monkeypatch.setitem(algorithms.PRESETS, "counting", f"{__name__}:CountingEngine")
    return "counting"


def _source(n_blocks=20, size=50, devices=("a", "b")):
    recs = []
    for d in devices:
        for k in range(n_blocks):
            t = (k * size + np.arange(size)) / 100.0
            recs.append(
                SampleBlock(
                    d, t, np.arange(k * size, (k + 1) * size), {"gyro": np.zeros((size, 3))}
                )
            )
    recs.insert(3, Label("walk 1", 0.1))
    return MemorySource("mem", "csv", [DeviceInfo(device=d) for d in devices], recs)


class RecordingSink(Sink):
    """Counts what it sees; ``fail_after`` samples it raises like a viewer that went away."""

    def __init__(self, fail_after=None):
        self.name = "recording sink"
        self.samples = 0
        self.strides = 0
        self.items = []
        self.opened = None
        self.ended = None
        self.closed = False
        self.fail_after = fail_after

    def open(self, ctx):
        self.opened = ctx

    def log_samples(self, block):
        self.samples += len(block)
        if self.fail_after is not None and self.samples > self.fail_after:
            raise OSError("viewer gone")

    def log_output(self, device, out):
        self.strides += len(out.strides)

    def log_item(self, item):
        self.items.append(item)

    def finish(self, end):
        self.ended = end

    def close(self):
        self.closed = True


def test_run_delivers_everything_in_order_and_finishes_every_sink(counting_preset):
    src = _source()
    sink = RecordingSink()
    run = Run([src], sinks=[sink], preset=counting_preset, queue_items=4)  # back-pressure
    end = run.run_to_end()
    assert [r.samples for r in end.results] == [1000, 1000]
    assert sink.samples == 2000 and sink.strides == 20
    assert [i.text for i in sink.items if isinstance(i, Label)] == ["walk 1"]
    assert [d.device for d in sink.opened.devices] == ["a", "b"]
    assert sink.ended is end and end.stopped_by == "end" and end.exit_code == 0
    assert end.report["stopped_by"] == "end" and len(end.report["devices"]) == 2
    assert sink.closed


def test_failing_sink_is_dropped_the_rest_go_on_and_the_exit_code_says_so(counting_preset):
    src = _source()
    good, bad = RecordingSink(), RecordingSink(fail_after=300)
    end = Run([src], sinks=[bad, good], preset=counting_preset).run_to_end()
    assert good.samples == 2000 and good.ended is end
    assert bad.closed and bad.ended is None
    assert sum(r.samples for r in end.results) == 2000
    assert end.failed_outputs and "viewer gone" in end.failed_outputs[0]
    assert end.exit_code == 5


class _Boom(Worker):
    def work(self):
        raise RuntimeError("worker failed")


def test_worker_errors_are_reraised_by_stop():
    w = _Boom("boom")
    w.start()
    w.join(5)
    with pytest.raises(RuntimeError, match="worker failed"):
        w.stop()


def test_an_engine_error_ends_the_run_but_every_output_is_still_finished(
    counting_preset, monkeypatch
):
    calls = []

    def broken(self, block):
        calls.append(len(block))
        if len(calls) > 5:
            raise ValueError("bad block")
        return CountingEngine._update(self, block)

    monkeypatch.setattr(CountingEngine, "_update", CountingEngine.update, raising=False)
    monkeypatch.setattr(CountingEngine, "update", broken)
    sink = RecordingSink()
    end = Run([_source()], sinks=[sink], preset=counting_preset).run_to_end()
    assert end.stopped_by == "error" and "bad block" in end.message
    assert end.exit_code == 1
    assert sink.ended is end and end.report["stopped_by"] == "error"


def test_reader_paces_by_sensor_time():
    clock = [0.0]
    slept: list[float] = []

    def sleep(dt):
        slept.append(dt)
        clock[0] += dt

    src = _source(n_blocks=10, size=100, devices=("a",))  # 10 s of data
    q: queue.Queue = queue.Queue()
    r = SourceReader(src, q, speed=4.0, clock=lambda: clock[0], sleep=sleep)
    r.run()  # on this thread: deterministic
    # 9.99 s of sensor time after the first block at 4x: about 2.25 s of waiting
    assert sum(slept) == pytest.approx((9.99 - 0.99) / 4.0, abs=0.06)
    assert r.items_read == 11


def test_reader_does_not_wait_for_labels_dated_past_the_samples():
    """A recording cut after one sample holds the protocol's labels up to its planned end:
    replayed at real speed it waited ten minutes for them. A label or gap is paced with the
    samples around it, at most PACE_AHEAD_S past the newest one."""
    from shimmerlive.pipeline.threads import PACE_AHEAD_S

    clock = [0.0]
    slept: list[float] = []

    def sleep(dt):
        slept.append(dt)
        clock[0] += dt

    block = SampleBlock("a", np.array([0.0]), np.array([0]), {"gyro": np.zeros((1, 3))})
    items = [Label("baseline", 0.0), block, Label("walk 70 ppm #1", 30.0), Label("end", 600.0)]
    src = MemorySource("mem", "mcap", [DeviceInfo(device="a")], items)
    q: queue.Queue = queue.Queue()
    SourceReader(src, q, speed=1.0, clock=lambda: clock[0], sleep=sleep).run()
    assert sum(slept) == pytest.approx(PACE_AHEAD_S, abs=0.06)
    assert [type(q.get()).__name__ for _ in range(4)] == ["Label", "SampleBlock", "Label", "Label"]


def test_ctrl_c_stops_the_run_and_everything_is_written(counting_preset):
    src = _source(n_blocks=2000)
    sink = RecordingSink()
    run = Run([src], sinks=[sink], preset=counting_preset, speed=1.0)

    def tick(status):
        raise KeyboardInterrupt

    end = run.run_to_end(on_tick=tick)
    assert end.stopped_by == "interrupt" and end.exit_code == 130
    assert sink.ended is end and sink.closed
    assert 0 < sink.samples < 2 * 2000 * 50


@pytest.mark.parametrize("how", ["interrupt", "sigterm"])
def test_a_file_run_stopped_before_its_first_block_is_stopped_not_an_empty_file(
    counting_preset, how
):
    """A Ctrl-C or SIGTERM in the first second of `process` of a long file said the file "holds
    no samples to analyse" (exit 3) and wrote nothing: it is an interrupted run (130 / 143)."""
    gate = threading.Event()
    base = _source(n_blocks=2000)

    class SlowToOpen(MemorySource):  # a long recording still being read when the signal comes
        def items(self):
            gate.wait(5.0)
            yield from super().items()

    src = SlowToOpen(base.path, base.format, base.devices, base.records)
    sink = RecordingSink()
    run = Run([src], sinks=[sink], preset=counting_preset, require_samples=True)
    run.start()
    run.stop(how)
    gate.set()
    end = run.finish()
    assert end.stopped_by == how and end.exit_code == {"interrupt": 130, "sigterm": 143}[how]
    assert sink.ended is end and end.report["stopped_by"] == how


def test_a_label_from_another_thread_never_blocks_on_a_full_queue(counting_preset):
    """The data queue holds one item and nothing drains it: labels still go through at once."""
    src = _source(n_blocks=2000)
    sink = RecordingSink()
    run = Run([src], sinks=[sink], preset=counting_preset, speed=1.0, queue_items=1)
    run.start()
    t0 = time.monotonic()
    for k in range(200):
        run.add_label(f"label {k}")
    assert time.monotonic() - t0 < 0.5
    run.stop("user")
    end = run.finish()
    texts = [i.text for i in sink.items if isinstance(i, Label) and i.end_s is None]
    assert texts[-1] == "label 199" and end.stopped_by == "user"
    closed = [i for i in sink.items if isinstance(i, Label) and i.end_s is not None]
    assert len(closed) >= 199  # each new label closed the one before


def test_an_input_that_holds_no_samples_commits_nothing(counting_preset, tmp_path):
    from shimmerlive.errors import InputError
    from shimmerlive.sinks.report_sinks import ReportSink

    report = tmp_path / "r.json"
    report.write_text("previous")
    empty = MemorySource("empty.csv", "csv", [DeviceInfo(device="a")], [])
    run = Run(
        [empty],
        sinks=[ReportSink(str(report))],
        preset=counting_preset,
        overwrite=True,
        require_samples=True,
    )
    with pytest.raises(InputError, match="no samples"):
        run.run_to_end()
    assert report.read_text() == "previous"
    assert not (tmp_path / "r.json.part").exists()


@pytest.mark.parametrize(
    ("outputs", "inputs", "why"),
    [
        (["{d}/in.mcap"], ["{d}/in.mcap"], "is the input"),
        (["{d}/link.json"], ["{d}/in.mcap"], "is the input"),  # a symlink to the input
        (["{d}/a.json", "{d}/sub/../a.json"], [], "is also given as"),
        (["{d}/missing/a.json"], [], "does not exist"),
        (["{d}/old.json"], [], "exists and is kept"),
        (["{d}/sub"], [], "is a folder"),
    ],
    ids=["input", "symlink-to-input", "twice", "no-folder", "existing", "folder"],
)
def test_outputs_that_would_destroy_data_are_refused(tmp_path, outputs, inputs, why):
    from shimmerlive.errors import UsageError
    from shimmerlive.pipeline.run import check_outputs

    (tmp_path / "in.mcap").write_bytes(b"input")
    (tmp_path / "link.json").symlink_to(tmp_path / "in.mcap")
    (tmp_path / "old.json").write_text("old")
    (tmp_path / "sub").mkdir()
    fill = [p.format(d=tmp_path) for p in outputs]
    with pytest.raises(UsageError, match=why):
        check_outputs(fill, [p.format(d=tmp_path) for p in inputs])
    assert (tmp_path / "in.mcap").read_bytes() == b"input"
    assert (tmp_path / "old.json").read_text() == "old"


def test_a_read_only_folder_is_refused_before_anything_runs(tmp_path, monkeypatch):
    import os

    from shimmerlive.errors import UsageError
    from shimmerlive.pipeline import run as run_module

    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    if os.access(ro, os.W_OK):  # root writes anywhere: let the folder say it is read-only
        real_access = os.access
        monkeypatch.setattr(
            run_module.os, "access", lambda p, m: False if p == ro else real_access(p, m)
        )
    try:
        with pytest.raises(UsageError, match="not writable"):
            run_module.check_outputs([str(ro / "r.json")])
    finally:
        ro.chmod(0o700)


def test_the_run_keeps_the_last_seconds_and_counts_gaps_and_changes(counting_preset):
    from shimmerlive.records import CalibrationChange, LinkGap

    recs = []
    for k in range(10):  # 10 blocks of 0.5 s at 100 Hz
        t = (k * 50 + np.arange(50)) / 100.0
        gyro = np.tile(t[:, None], (1, 3))  # the gyro carries the time: easy to check
        recs.append(SampleBlock("a", t, np.arange(k * 50, k * 50 + 50), {"gyro": gyro}))
    change = CalibrationChange("a", 4.9, description="gyro offset")
    recs += [LinkGap("a", 4.99, 5.2, 21, "packets lost"), change]
    recs += [LinkGap("a", 4.99, 4.99, 0, "2 implausible sample(s), no CRC: gyro")]  # a mark
    recs.insert(5, LinkGap("a", 2.49, 3.5, 100, "link lost: the unit stalled"))
    src = MemorySource("mem", "csv", [DeviceInfo(device="a")], recs)
    sink = RecordingSink()
    run = Run([src], sinks=[sink], preset=counting_preset, keep_recent_s=3.0)
    end = run.run_to_end()
    recent = run.recent("a", 2.0)
    assert recent is not None and len(recent) == 201  # 2.99 … 4.99 s, across five blocks
    np.testing.assert_allclose(recent.t_s[[0, -1]], [2.99, 4.99])
    np.testing.assert_array_equal(np.diff(recent.seq), 1)
    np.testing.assert_allclose(recent.channels["gyro"][:, 0], recent.t_s)
    assert 1.0 < run.recent("a", 10.0).t_s[0] <= 2.0  # keep_recent_s kept, not more
    assert run.recent("b", 2.0) is None
    status = run.status()
    # a few packets lost (0.21 s, bridged by the filter) are no link gap; a mark is neither
    assert (status.gaps, status.lost_packets) == ({"a": 1}, {"a": 1})
    assert (status.gap_samples, status.samples) == ({"a": 121}, {"a": 500})
    assert change in sink.items  # a calibration change reaches the sinks like a label
    device = end.report["devices"][0]
    assert (device["link_gaps"], device["lost_packets"]) == (1, 1)


def test_a_calibration_written_to_a_live_unit_is_read_back_and_recorded_in_order():
    """The panel's "Write to the unit": the unit's reader writes it between two reads, the
    unit keeps it, and the change reaches the outputs even when the run is stopped right after
    (what a unit hands over at its stop is analysed and recorded, not dropped)."""
    from shimmerlive.compose import RunOptions, build_live_run
    from shimmerlive.device.calibration import Calibration, parse_all_calibration
    from shimmerlive.errors import UsageError
    from shimmerlive.records import CalibrationChange

    sink = RecordingSink()
    run = build_live_run(
        RunOptions(simulate="demo", speed=10.0, duration_s=20.0, extra_sinks=(sink,))
    )
    run.start()
    try:
        deadline = time.monotonic() + 30
        while run.recent(run.devices[0].device, 1.0) is None:
            assert time.monotonic() < deadline
            run.poll(0.05)
        device = run.devices[0].device
        with pytest.raises(UsageError, match="is not a connected unit"):
            run.write_calibration("nobody", {})
        info = run.devices[0]
        old = parse_all_calibration(info.calibration, ranges=dict(info.ranges))["gyro"]
        new = Calibration(np.array([3.0, -2.0, 1.0]), old.sensitivity, old.alignment)
        change = run.write_calibration(device, {"gyro": new})
    finally:
        run.stop()
        run.finish()

    assert isinstance(change, CalibrationChange) and change.device == device
    assert change.calibration  # the unit's whole calibration as read back from it
    assert change in sink.items
    assert parse_all_calibration(change.calibration, ranges=dict(info.ranges))["gyro"] == new


def test_a_walk_the_link_cut_short_gets_attention_even_when_the_unit_comes_back_standing():
    """The link goes mid-walk and comes back with the subject standing (a unit restarted,
    an emulator started again): the walk closes at the gap, after its last stride, so the gap
    lay outside the walk and the walk was 'valid' with half its strides. It is counted."""
    from shimmerlive.compose import default_assessor
    from shimmerlive.records import LinkGap
    from shimmerlive.sim import load_scenario, simulate

    res = simulate(load_scenario("demo"), seed=2)
    t = np.asarray(res.t_s)
    chans = {k: np.asarray(v, dtype=float) for k, v in res.channels.items()}
    rate = res.sample_rate_hz
    cut = int(np.searchsorted(t, 25.0))  # well inside the walk (it starts after 10 s standing)
    still = int(np.searchsorted(t, 8.0))  # the baseline's first seconds: standing
    gap_s = 3.0
    after_t = t[cut - 1] + gap_s + np.arange(still) / rate
    records: list = []

    def blocks(tt, chan_slice, seq0):
        for a in range(0, len(tt), 51):
            b = min(a + 51, len(tt))
            part = {k: v[chan_slice][a:b] for k, v in chans.items()}
            records.append(SampleBlock("r", tt[a:b], np.arange(seq0 + a, seq0 + b), part))

    blocks(t[:cut], slice(0, cut), 0)
    lost = round(gap_s * rate)
    records.append(LinkGap("r", float(t[cut - 1]), float(after_t[0]), lost, "the device hung up"))
    blocks(after_t, slice(0, still), cut + lost)
    info = DeviceInfo(device="r", sample_rate_hz=rate, placement="ankle")
    run = Run([MemorySource("mem", "live", [info], records)], assess_walk=default_assessor())
    end = run.run_to_end()
    assert end.walk_summaries, "the walk before the gap was summarised"
    first = end.walk_summaries[0]
    assert first.strides > 5 and first.verdict == "attention"
    assert any("link gap" in r for r in first.reasons), first.reasons
    # its end is missing: no closure (it gave the distance to where the link went)
    assert any("no closure" in r for r in first.reasons) and math.isnan(first.closure_error_m)


@pytest.mark.parametrize("start", ["whole", "short standing", "in a swing"])
def test_a_run_begun_during_the_walk_says_so_and_has_no_closure(start: str) -> None:
    """The mirror of a run that ended before the walk did: an input begun mid-walk (a file
    cut, a unit joined late) read 'valid' with its first strides missing and a closure of
    8 m. The whole walk (10 s standing first) and one begun 0.6 s before the subject set off
    (a short standing: every stride is there) stay valid, with their closure."""
    from shimmerlive.compose import default_assessor
    from shimmerlive.sim import load_scenario, simulate

    res = simulate(load_scenario("demo"), seed=2)
    truth = res.truth.to_json()
    stances = truth["stance_phases"]
    start_s = {
        "whole": 0.0,
        "short standing": stances[0]["end_s"] - 0.6,
        # the middle of a swing well inside the walk
        "in a swing": 0.5 * (stances[10]["end_s"] + stances[11]["start_s"]),
    }[start]
    records = _sim_records(res, start_s=start_s)
    info = DeviceInfo(device="r", sample_rate_hz=res.sample_rate_hz, placement="ankle")
    run = Run([MemorySource("mem", "live", [info], records)], assess_walk=default_assessor())
    end = run.run_to_end()
    (walk,) = end.walk_summaries
    cut = [r for r in walk.reasons if "the run began during the walk" in r]
    if start == "in a swing":
        assert walk.verdict == "attention" and cut, walk.reasons
        assert math.isnan(walk.closure_error_m)
        # the report's walk object agrees with its row (it kept the walk's own 8 m)
        from shimmerlive.report import walk_dict

        (engine_walk,) = end.results[0].walks
        assert math.isfinite(engine_walk.closure_error_m)
        assert walk_dict(engine_walk, walk)["closure_error_m"] is None
    else:
        assert walk.verdict == "valid" and not cut, walk.reasons
        assert math.isfinite(walk.closure_error_m)
        assert walk.strides == len(truth["strides"])


def test_an_input_begun_anywhere_in_a_swing_starts_with_no_stance() -> None:
    """Begun in a swing, an input's first stance is the next foot contact, wherever in the swing
    it began: with one sample of history the adaptive threshold was that sample's own value,
    and half the swing starts tried (those where exp(log T) came out above T) opened a stance
    at the first sample, so the walk read as whole (valid, with a closure)."""
    from shimmerlive.sim import load_scenario, simulate

    res = simulate(load_scenario("demo"), seed=2)
    stances = res.truth.to_json()["stance_phases"]
    info = DeviceInfo(device="r", sample_rate_hz=res.sample_rate_hz, placement="ankle")
    firsts = []
    for k in range(10, 14):
        for frac in (0.3, 0.5, 0.7):
            a, b = stances[k]["end_s"], stances[k + 1]["start_s"]
            start_s = a + frac * (b - a)
            run = Run([MemorySource("mem", "live", [info], _sim_records(res, start_s=start_s))])
            out = run.run_to_end().results[0]
            first = out.stance_phases[0]
            # the contact is b - start_s into the input; the detector's stance starts about then
            firsts.append((first.start_s, b - start_s))
    assert all(abs(got - contact) < 0.15 for got, contact in firsts), firsts


def test_a_walk_with_a_known_path_gets_how_far_off_it_it_went() -> None:
    """The demo walk against its path: the truth's, a protocol's under the same label (also
    redone), none for a walk cut short or of another label."""
    from shimmerlive.cockpit.protocol import Protocol
    from shimmerlive.compose import default_assessor
    from shimmerlive.sim import load_scenario, simulate

    res = simulate(load_scenario("demo"), seed=2)
    info = DeviceInfo(device="r", sample_rate_hz=res.sample_rate_hz, placement="ankle")
    loop = '[["straight", 8], ["turn", 90], ["straight", 8], ["turn", 180], ["straight", 8], '
    loop += '["turn", -90], ["straight", 8]]'
    protocol = Protocol.from_toml(
        f'[[step]]\nkind = "walk"\nlabel = "demo walk 100 ppm"\npath = {loop}\n'
    )

    def summary(label: str, known: Any = None, truth: Any = None, end_s: float | None = None):
        records = [Label(label, 0.0), *_sim_records(res)]
        if end_s is not None:
            records = [r for r in records if not isinstance(r, SampleBlock) or r.t_s[0] < end_s]
        run = Run([MemorySource("mem", "live", [info], records)], known_path=known, truth=truth,
                  assess_walk=default_assessor())  # fmt: skip
        (walk,) = run.run_to_end().walk_summaries
        return walk

    by_truth = summary("demo walk 100 ppm", truth=res.truth.to_json())
    assert by_truth.path_rms_m is not None and by_truth.path_end_error_m is not None
    assert by_truth.path_rms_m < 0.15  # the estimate follows the 32 m loop to within decimetres
    # the loop ends where it began: its end error is the walk's closure, measured on the path
    assert by_truth.path_end_error_m == pytest.approx(by_truth.closure_error_m, abs=1e-6)
    known = protocol.known_path()
    by_protocol = summary("demo walk 100 ppm", known=known)
    assert by_protocol.path_rms_m == pytest.approx(by_truth.path_rms_m, abs=1e-9)
    redone = summary("demo walk 100 ppm (redo 2)", known=known)
    assert redone.path_rms_m == pytest.approx(by_truth.path_rms_m, abs=1e-9)
    assert summary("another walk", known=known).path_rms_m is None
    cut = summary("demo walk 100 ppm", known=known, end_s=25.0)
    assert cut.verdict == "attention" and cut.path_rms_m is None and cut.path_end_error_m is None


def test_a_label_under_which_the_subject_stopped_halfway_gets_no_path_figures() -> None:
    """Two walks under one label whose path is the whole loop: each half was measured against
    the whole path from its start (the second 11 m off at its end)."""
    from shimmerlive.compose import default_assessor
    from shimmerlive.sim import parse_scenario, simulate

    scenario = parse_scenario(
        'sample_rate_hz = 51.2\nseed = 4\n[sensor]\nplacement = "ankle"\nside = "right"\n'
        '[[segment]]\nkind = "stand"\nseconds = 10\n'
        '[[segment]]\nkind = "walk"\nlabel = "L"\ncadence_ppm = 100\n'
        'path = [["straight", 8], ["turn", 90], ["straight", 8]]\n'
        '[[segment]]\nkind = "stand"\nseconds = 15\n'
        '[[segment]]\nkind = "walk"\nlabel = "L"\ncadence_ppm = 100\n'
        'path = [["turn", 180], ["straight", 8], ["turn", -90], ["straight", 8]]\n'
        '[[segment]]\nkind = "stand"\nseconds = 10\n'
    )
    res = simulate(scenario)
    info = DeviceInfo(device="r", sample_rate_hz=51.2, placement="ankle")
    loop = [[0, 0], [0, 8], [-8, 8], [0, 8], [0, 0]]
    known = {"walks": [{"label": "L", "path_xy_m": loop}]}
    run = Run([MemorySource("mem", "live", [info], [Label("L", 0.0), *_sim_records(res)])],
              known_path=known, assess_walk=default_assessor())  # fmt: skip
    walks = run.run_to_end().walk_summaries
    assert len(walks) == 2 and all(w.label == "L" for w in walks)
    assert [(w.path_rms_m, w.path_end_error_m) for w in walks] == [(None, None)] * 2
    # a few steps to the start line first: the whole walk after them is still measured
    stray = parse_scenario(
        'sample_rate_hz = 51.2\nseed = 4\n[sensor]\nplacement = "ankle"\nside = "right"\n'
        '[[segment]]\nkind = "stand"\nseconds = 10\n'
        '[[segment]]\nkind = "walk"\nlabel = "L"\ncadence_ppm = 100\n'
        'path = [["straight", 3]]\n'
        '[[segment]]\nkind = "stand"\nseconds = 15\n'
        '[[segment]]\nkind = "walk"\nlabel = "L"\ncadence_ppm = 100\n'
        'path = [["straight", 8], ["turn", 90], ["straight", 8], ["turn", 180], ["straight", 8], '
        '["turn", -90], ["straight", 8]]\n'
        '[[segment]]\nkind = "stand"\nseconds = 10\n'
    )
    records = [Label("L", 0.0), *_sim_records(simulate(stray))]
    run = Run([MemorySource("mem", "live", [info], records)], known_path=known,
              assess_walk=default_assessor())  # fmt: skip
    short, whole = run.run_to_end().walk_summaries
    assert short.path_rms_m is None and whole.path_rms_m is not None
    assert whole.path_end_error_m is not None and whole.path_end_error_m < 1.0


def _sim_records(res: Any, gap: tuple[float, float] | None = None, *, start_s: float = 0.0) -> list:
    """A simulation's samples as one unit's blocks of 51, from ``start_s`` on (its time then
    starts at 0), with no samples from ``gap[0]`` to ``gap[1]`` and a link gap for them (none
    when the gap is empty)."""
    from shimmerlive.records import LinkGap

    t = np.asarray(res.t_s)
    k = int(np.searchsorted(t, start_s))
    t = t[k:] - t[k]
    chans = {name: np.asarray(v, dtype=float)[k:] for name, v in res.channels.items()}
    a, b = (int(np.searchsorted(t, x)) for x in gap) if gap else (len(t), len(t))
    records: list = []
    for lo, hi in ((0, a), (b, len(t))):
        for x in range(lo, hi, 51):
            y = min(x + 51, hi)
            part = {name: v[x:y] for name, v in chans.items()}
            records.append(SampleBlock("r", t[x:y], np.arange(x, y), part))
        if lo == 0 and b > a:
            records.append(LinkGap("r", float(t[a - 1]), float(t[b]), b - a, "the device hung up"))
    return records


def _demo_with_a_gap(gap_start_s: float, gap_end_s: float, scenario: Any = None) -> list:
    """The demo walk (10 s standing, then walking) of one unit with a link gap (none when the
    gap is empty)."""
    from shimmerlive.sim import load_scenario, simulate

    res = simulate(scenario or load_scenario("demo"), seed=2)
    return _sim_records(res, (gap_start_s, gap_end_s))


@pytest.mark.parametrize(("gap", "counted"), [((8.0, 14.0), True), ((3.0, 7.0), False)])
def test_a_link_gap_that_cut_off_a_walk_s_start_gets_the_walk_attention(gap, counted):
    """The link goes while the subject stands and comes back with the subject walking: the walk
    starts at the first stance after the gap, so the gap ended before it, and the walk was
    'valid' with its first strides missing (a gap that cut a walk's end was counted, one that
    cut its start was not). A gap in the standing, with the unit standing after it, is not."""
    from shimmerlive.compose import default_assessor

    info = DeviceInfo(device="r", sample_rate_hz=51.2, placement="ankle")
    records = _demo_with_a_gap(*gap)
    run = Run([MemorySource("mem", "live", [info], records)], assess_walk=default_assessor())
    (walk,) = run.run_to_end().walk_summaries
    assert walk.start_s > gap[1] if counted else walk.start_s > gap[1] + 1.2
    assert (walk.verdict == "attention") is counted, walk.reasons
    assert any("link gap" in r for r in walk.reasons) is counted, walk.reasons
    # a walk whose start the gap cut off has no closure (it gave one from the gap's end)
    assert math.isnan(walk.closure_error_m) is counted


def test_a_link_gap_in_the_standing_before_a_long_walk_is_not_the_walk_s():
    """A gap in the standing, the unit standing after it, then a walk of more strides than the
    run keeps stance phases: the standing between the gap and the walk was forgotten by the
    walk's end, and an 11-minute walk read 'attention, 205 samples lost in 1 link gap during
    the walk'."""
    from shimmerlive.compose import default_assessor
    from shimmerlive.sim import parse_scenario

    legs = ', ["turn", 180], '.join(['["straight", 100]'] * 8)
    long_walk = parse_scenario(
        '[sensor]\nplacement = "ankle"\n'
        '[[segment]]\nkind = "stand"\nseconds = 10\n'
        f'[[segment]]\nkind = "walk"\ncadence_ppm = 110\npath = [{legs}]\n'
        '[[segment]]\nkind = "stand"\nseconds = 10\n'
    )
    info = DeviceInfo(device="r", sample_rate_hz=51.2, placement="ankle")
    records = _demo_with_a_gap(3.0, 7.0, long_walk)
    run = Run([MemorySource("mem", "live", [info], records)], assess_walk=default_assessor())
    (walk,) = run.run_to_end().walk_summaries
    assert walk.strides > KEPT_STANCES
    assert walk.verdict == "valid", walk.reasons


def test_walks_are_reported_in_walk_order_then_by_unit_whichever_unit_closed_first():
    """Live, walks end in the order the units close them; offline, unit by unit: the table and
    the report listed the same walks in different orders."""
    from shimmerlive.compose import default_assessor
    from shimmerlive.sim import load_scenario, simulate

    res = simulate(load_scenario("demo"), seed=2)
    t = np.asarray(res.t_s)
    chans = {k: np.asarray(v, dtype=float) for k, v in res.channels.items()}
    records = []
    for a in range(0, len(t), 51):  # unit "b" first in every pair: its walk closes first
        for dev in ("b", "a"):
            part = {k: v[a : a + 51] for k, v in chans.items()}
            records.append(SampleBlock(dev, t[a : a + 51], np.arange(a, a + len(t[a : a + 51])),
                                       part))  # fmt: skip
    infos = [DeviceInfo(device=d, sample_rate_hz=res.sample_rate_hz, placement="ankle")
             for d in ("a", "b")]  # fmt: skip
    run = Run([MemorySource("mem", "live", infos, records)], assess_walk=default_assessor())
    end = run.run_to_end()
    assert [(w.device, w.walk) for w in end.walk_summaries] == [("a", 0), ("b", 0)]
    assert [w["device"] for w in end.report["summary"]["walks"]] == ["a", "b"]


def test_a_file_s_holes_are_noted_each_at_its_own_time_without_numpy_warnings(counting_preset):
    """Rows that are not numbers at 1, 10 and 19 s were one hole from 1 to 19 s (charged to
    every walk over that span), and a time that is not a number raised a numpy warning."""
    import warnings

    t = np.arange(2000) / 100.0
    gyro = np.zeros((2000, 3))
    gyro[[100, 1000, 1900], 0] = np.nan
    t[1500] = np.nan
    block = SampleBlock("a", t, np.arange(2000), {"gyro": gyro})
    run = Run([MemorySource("mem", "csv", [DeviceInfo(device="a", sample_rate_hz=100.0)], [])],
              sinks=[], preset=counting_preset)  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        run._note_data_gaps(block)
    holes = run._data_gaps["a"]
    assert [(a, b, n) for a, b, n in holes if n == 1 and a == b] == [
        (1.0, 1.0, 1),
        (10.0, 10.0, 1),
        (19.0, 19.0, 1),
    ]
    assert not [h for h in holes if h[2] > 1]  # the row without a time is no hole of the rest


def test_a_scenario_s_two_feet_give_the_two_unit_figures():
    """The scenario's foot and its other foot (``with_side``), as two units of one run: the
    feet alternate and the step and support times come out as the simulator made them (with
    the side changed only, the two units moved in phase and every two-unit figure was null)."""
    from shimmerlive.compose import default_assessor
    from shimmerlive.sim.gait import stance_fraction

    records = _two_feet_records(None, {"left": "left", "right": "right"})
    infos = [
        DeviceInfo(device=s, sample_rate_hz=51.2, placement="ankle", side=s)
        for s in ("left", "right")
    ]
    run = Run([MemorySource("mem", "live", infos, records)], assess_walk=default_assessor())
    (pair,) = run.run_to_end().report["bilateral"]
    steps = pair["steps"]
    assert steps["reason"] is None, steps["reason"]
    cycle = 120.0 / 100.0  # the demo's 100 ppm
    assert steps["step_time_lr_s"] == pytest.approx(cycle / 2, abs=0.03)
    assert steps["step_time_rl_s"] == pytest.approx(cycle / 2, abs=0.03)
    double = 200.0 * (stance_fraction(100.0) - 0.5)  # the model's double support, %
    assert steps["double_support_percent"] == pytest.approx(double, abs=2.0)


TWO_WALKS = """
sample_rate_hz = 51.2
seed = 3
[sensor]
placement = "ankle"
side = "right"
noise = "shimmer3"
[[segment]]
kind = "stand"
seconds = 5
[[segment]]
kind = "walk"
label = "walk A"
cadence_ppm = 100
path = [["straight", 12]]
[[segment]]
kind = "stand"
seconds = 8
[[segment]]
kind = "walk"
label = "walk B"
cadence_ppm = 100
path = [["straight", 12]]
[[segment]]
kind = "stand"
seconds = 5
"""


#: TWO_WALKS (5 s standing, walk A, 8 s, walk B) with 8 s standing and a walk C after
THREE_WALKS = TWO_WALKS.rstrip().removesuffix("seconds = 5") + (
    'seconds = 8\n[[segment]]\nkind = "walk"\nlabel = "walk C"\ncadence_ppm = 100\n'
    'path = [["straight", 12]]\n[[segment]]\nkind = "stand"\nseconds = 5\n'
)


def _two_walks_with_a_gap(gap_start_s: float, gap_end_s: float) -> tuple[list, float]:
    """Two walks (5 - 17.4 s and 25.4 - 37.9 s, 8 s standing between) of one unit, with no
    samples from ``gap_start_s`` to ``gap_end_s`` (a link gap)."""
    from shimmerlive.sim import parse_scenario, simulate

    res = simulate(parse_scenario(TWO_WALKS), seed=3)
    return _sim_records(res, (gap_start_s, gap_end_s)), res.sample_rate_hz


@pytest.mark.parametrize("gap", [(18.0, 23.0), (17.5, 20.0), (20.0, 23.0), None])
def test_a_link_gap_in_the_standing_between_two_walks_keeps_them_two(gap):
    """The link gone while the subject stands between two walks, 3 s of the standing seen
    around a 5 s gap: counted in samples the standing was too short for a baseline
    (``baseline_min_s``), and one walk of 20 strides spanned both walks (the other unit had
    two, and the both-feet table paired the wrong walks). The foot still on both sides of the
    gap, the gap's time counts for the standing; and the stride into the standing, whose
    end the link cut off, still ends the first walk."""
    from shimmerlive.compose import default_assessor

    records, rate = _two_walks_with_a_gap(*(gap or (0.0, 0.0)))
    info = DeviceInfo(device="r", sample_rate_hz=rate, placement="ankle")
    run = Run([MemorySource("mem", "live", [info], records)], assess_walk=default_assessor())
    walks = run.run_to_end().walk_summaries
    assert [w.walk for w in walks] == [0, 1]
    assert [w.strides for w in walks] == [10, 10]
    assert walks[0].end_s < 17.6 and walks[1].start_s > 25.0


def test_a_link_gap_while_walking_splits_no_walk():
    """A gap with the foot moving on one side (mid-walk) counts for no standing: one walk."""
    records, rate = _two_walks_with_a_gap(9.0, 15.0)
    info = DeviceInfo(device="r", sample_rate_hz=rate, placement="ankle")
    (result,) = Run([MemorySource("mem", "live", [info], records)]).run_to_end().results
    assert len(result.walks) == 2
    assert result.walks[0].start_s < 9.0 and result.walks[0].end_s > 15.0


@pytest.mark.parametrize("preset", ["default", "thesis"])
def test_a_link_gap_over_a_label_change_ends_the_walk_before_it(preset):
    """The link down from mid walk A to mid walk B (the standing between them unseen), with
    the walks labelled: the strides on both sides had been one walk under walk B's label (the
    thesis preset's: walk A's). The labels' changes inside the gap end walk A at it, in every
    preset (the thesis's own stride across the gap begins walk B)."""
    records, rate = _two_walks_with_a_gap(12.0, 28.0)
    labels = [Label("walk A", 5.0, 17.4), Label("walk B", 25.4, 37.9)]
    info = DeviceInfo(device="r", sample_rate_hz=rate, placement="ankle")
    source = MemorySource("mem", "live", [info], labels + records)
    (result,) = Run([source], preset=preset).run_to_end().results
    assert [(w.label, w.end_s < 12.0 + 1e-6) for w in result.walks] == [
        ("walk A", True),
        ("walk B", False),
    ]
    assert result.walks[1].end_s > 28.0


def test_a_walk_the_filter_restarted_in_shows_no_closure_and_says_why(tmp_path):
    """A mid-walk link gap (the filter restarts at the next stance): the walk's closure
    compared positions that are not connected, and was shown as a plain number. It is
    missing (null, empty, —) in the report, the walks CSV and the table, with the reason."""
    import json

    from shimmerlive.cockpit.verdict import format_walk_table, walks_csv_text
    from shimmerlive.compose import default_assessor
    from shimmerlive.report import report_text

    info = DeviceInfo(device="r", sample_rate_hz=51.2, placement="ankle")
    records = _demo_with_a_gap(20.0, 22.5)
    run = Run([MemorySource("mem", "live", [info], records)], assess_walk=default_assessor())
    end = run.run_to_end()
    (row,) = end.walk_summaries
    assert row.filter_restarts == 1 and math.isnan(row.closure_error_m)
    assert any("no closure: the filter restarted" in r for r in row.reasons), row.reasons
    report = json.loads(report_text(end.report))
    (walk,) = report["devices"][0]["walks"]
    assert walk["closure_error_m"] is None and walk["filter_restarts"] == 1
    assert report["summary"]["walks"][0]["closure_error_m"] is None
    csv_row = walks_csv_text(end.walk_summaries).splitlines()[1]
    assert csv_row.endswith(",") and "no closure" in csv_row
    table = format_walk_table(end.walk_summaries)
    assert "no closure" in table and " nan " not in table
    # the same walk without the gap has its closure
    whole = _demo_with_a_gap(0.0, 0.0)
    run = Run([MemorySource("mem", "live", [info], whole)], assess_walk=default_assessor())
    (row,) = run.run_to_end().walk_summaries
    assert row.filter_restarts == 0 and row.closure_error_m < 1.0


def test_messages_about_a_unit_name_it_the_same_way(caplog):
    """ "left: no data for 3 s …" from the link, then "device left: data gap …" from the
    analysis: every message about a unit starts with its label."""
    from shimmerlive.errors import InputError

    records, rate = _two_walks_with_a_gap(20.0, 23.0)
    info = DeviceInfo(device="left", sample_rate_hz=rate, placement="ankle")
    records = [replace(r, device="left") for r in records]
    with caplog.at_level("WARNING"):
        Run([MemorySource("mem", "live", [info], records)]).run_to_end()
    gap = [r.getMessage() for r in caplog.records if "data gap" in r.getMessage()]
    assert gap and all(m.startswith("left: data gap before ") for m in gap), gap
    block = records[0]
    bad = replace(block, channels={"gyro": block.channels["gyro"]})  # no accelerometer
    run = Run([MemorySource("mem", "live", [info], [bad])])
    with pytest.raises(InputError, match=r"^left: the default preset needs"):
        run.run_to_end()


def test_two_units_lost_at_once_are_both_lost():
    """Both units out of range together: their readers' errors were set before one check, the
    first stopped the run as unit_lost, and the second was skipped (its lost_for_good null, its
    walk's reason the run's end, while its recording said it was lost)."""
    from shimmerlive.errors import UnitLost

    class Lost:
        def __init__(self, device: str) -> None:
            self.source = MemorySource("port", "live", [DeviceInfo(device=device)], [])
            self.error = UnitLost(f"{device} gone")
            self.stopping = threading.Event()

        def is_alive(self) -> bool:
            return False

        def _wake(self) -> None:
            pass

    run = Run([MemorySource("a", "live", [DeviceInfo("left")], []),
               MemorySource("b", "live", [DeviceInfo("right")], [])], sinks=[])  # fmt: skip
    run._readers = [Lost("left"), Lost("right")]  # type: ignore[list-item]
    run._check_readers()
    assert run._units_lost == {"left": "left gone", "right": "right gone"}
    assert run._stopped_by == "unit_lost"

    # what a stop itself ended (a wait for the unit) is no loss: a SIGHUP gave exit 4
    from shimmerlive.errors import DeviceError

    run = Run([MemorySource("a", "live", [DeviceInfo("left")], [])], sinks=[])
    stopped = Lost("left")
    stopped.error = DeviceError("left: stopped while waiting for the unit")
    run._readers = [stopped]  # type: ignore[list-item]
    run.stop("sighup")
    run._check_readers()
    assert run._units_lost == {} and run._stopped_by == "sighup"


@pytest.mark.parametrize("preset", ["default", "thesis"])
def test_a_unit_that_missed_a_walk_names_its_later_walks_as_the_other_unit_does(preset):
    """Three unlabelled walks; the left unit's link down from the standing before the second
    to the standing after it. The left's third walk was its second, "walk 2", beside the
    right's "walk 3" of the same time (a table or a join by name paired the wrong walks). The
    unlabelled walks are named by the session's count of walks, shared by the units."""
    from dataclasses import replace as with_device

    from shimmerlive.sim import parse_scenario, simulate
    from shimmerlive.sim.scenario import with_side

    scenario = parse_scenario(THREE_WALKS)
    right = _sim_records(simulate(with_side(scenario, "right"), seed=3))
    left = [
        with_device(r, device="l")
        for r in _sim_records(simulate(with_side(scenario, "left"), seed=3), (21.0, 41.0))
    ]
    infos = [DeviceInfo(device=d, sample_rate_hz=51.2, placement="ankle") for d in ("r", "l")]
    source = MemorySource("mem", "live", infos, sorted(right + left, key=_item_start))
    results = {r.device: r for r in Run([source], preset=preset).run_to_end().results}
    names = {d: [w.label for w in r.walks] for d, r in results.items()}
    assert names["r"] == ["walk 1", "walk 2", "walk 3"]
    assert names["l"] == ["walk 1", "walk 3"]
    assert [w.index for w in results["l"].walks] == [0, 1]  # a unit's own count stays


def _item_start(item: Any) -> float:
    return float(item.t_s[0]) if isinstance(item, SampleBlock) else float(item.start_s)


def _two_feet_records(
    host_shift_s: dict[str, float] | None, names: dict[str, str], speed: float = 1.0
) -> list:
    """The demo walk's two feet (``with_side``), each unit's samples with host receive times
    ``host_shift_s[side]`` after a common start (none when ``None``; at ``speed`` × real time,
    as emulators at --speed), its device time from its own first sample."""
    from shimmerlive.sim import load_scenario, simulate
    from shimmerlive.sim.scenario import with_side

    demo = load_scenario("demo")
    res = {side: simulate(with_side(demo, side)) for side in ("left", "right")}
    records = []
    for a in range(0, len(res["left"].t_s), 51):
        for side, r in res.items():
            t = np.asarray(r.t_s)[a : a + 51]
            host = (
                None
                if host_shift_s is None
                else (1.7e9 + host_shift_s[side] + t / speed + 0.02) * 1e9
            )
            part = {k: np.asarray(v, dtype=float)[a : a + 51] for k, v in r.channels.items()}
            seq = np.arange(a, a + len(t))
            records.append(SampleBlock(names[side], t, seq, part, host_time_ns=host))
    return records


def test_two_units_of_different_sessions_are_not_paired_and_a_note_says_why():
    """A left and a right unit's files from two sessions 5 minutes apart, analysed together:
    their walks overlapped in sensor time (each from 0), so they were paired, and the figures
    read "not measured: step_time_lr_s, … (no contact of the other foot between the steps)"
    beside support times of strides minutes apart. On the host's clock no walk overlaps: no
    pair, and a note says so."""
    from shimmerlive.compose import default_assessor

    records = _two_feet_records({"left": 300.0, "right": 0.0}, {"left": "L", "right": "R"})
    infos = [
        DeviceInfo(device=n, sample_rate_hz=51.2, placement="ankle", side=s)
        for n, s in (("L", "left"), ("R", "right"))
    ]
    report = (
        Run([MemorySource("mem", "live", infos, records)], assess_walk=default_assessor())
        .run_to_end()
        .report
    )
    assert "bilateral" not in report
    assert any("no walk of L overlaps one of R on the host's clock" in n for n in report["notes"])
    # the same two feet walked together are paired as before
    together = _two_feet_records({"left": 0.0, "right": 0.0}, {"left": "L", "right": "R"})
    end = Run([MemorySource("mem", "live", infos, together)]).run_to_end()
    assert len(end.report["bilateral"]) == 1 and not end.report["notes"]


def test_two_units_without_a_side_get_a_note_for_the_both_feet_figures():
    """Two units labelled dev1 and dev2 (bare ports): no both-feet figures, and no word why."""
    records = _two_feet_records({"left": 0.0, "right": 0.0}, {"left": "dev1", "right": "dev2"})
    infos = [DeviceInfo(device=n, sample_rate_hz=51.2, placement="ankle") for n in ("dev1", "dev2")]
    report = Run([MemorySource("mem", "live", infos, records)]).run_to_end().report
    assert "bilateral" not in report
    (note,) = [n for n in report["notes"] if "both-feet" in n]
    assert "no unit here has a side (dev1, dev2)" in note and "--port left=PORT" in note


def test_two_emulators_at_speed_get_the_step_times_of_real_time():
    """Two units at 4 × real time (emulators at --speed 4): on host time their step times
    would be a quarter of the walk's, so they were withheld, while the CSV export of the same
    session (one unit's clock) gave them. Both feet now go on the left unit's own clock through
    the host-time fits: the figures of the same walk at real time."""
    infos = [
        DeviceInfo(device=s, sample_rate_hz=51.2, placement="ankle", side=s)
        for s in ("left", "right")
    ]
    names = {"left": "left", "right": "right"}
    steps = {}
    for speed in (1.0, 4.0):
        records = _two_feet_records({"left": 0.0, "right": 0.0}, names, speed=speed)
        (pair,) = (
            Run([MemorySource("mem", "live", infos, records)]).run_to_end().report["bilateral"]
        )
        steps[speed] = pair["steps"]
        assert pair["steps"]["reason"] is None, pair["steps"]["reason"]
    assert "left's clock, through host time" in pair["time_base"]
    for name in ("step_time_lr_s", "step_time_rl_s", "double_support_percent", "gait_cycle_s"):
        assert steps[4.0][name] == pytest.approx(steps[1.0][name], rel=1e-6), name


def test_a_unit_that_connected_later_names_its_walks_by_the_host_s_clock():
    """The right unit connected 20 s after the left (its sensor time starts 20 s later): by
    their sensor times its first walk overlapped the left's second and took its number
    ("walk 2" for the first walk walked). The walks are matched on the host's clock."""
    from dataclasses import replace as moved

    from shimmerlive.sim import parse_scenario, simulate
    from shimmerlive.sim.scenario import with_side

    scenario = parse_scenario(THREE_WALKS)
    records = []
    for side, late in (("left", 0.0), ("right", 20.0)):
        res = simulate(with_side(scenario, side), seed=3)
        for r in _sim_records(res, start_s=late):  # its samples from 20 s on, time from 0
            if isinstance(r, SampleBlock):
                host = (1.7e9 + late + np.asarray(r.t_s) + 0.02) * 1e9
                records.append(moved(r, device=side, host_time_ns=host))
    infos = [
        DeviceInfo(device=d, sample_rate_hz=51.2, placement="ankle") for d in ("left", "right")
    ]
    source = MemorySource("mem", "live", infos, sorted(records, key=_item_start))
    results = {r.device: r for r in Run([source]).run_to_end().results}
    assert [w.label for w in results["left"].walks] == ["walk 1", "walk 2", "walk 3"]
    assert [w.label for w in results["right"].walks] == ["walk 2", "walk 3"]
