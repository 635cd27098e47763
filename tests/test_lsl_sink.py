"""The LSL sink, in-process: pylsl inlets receive every sample, event, stride and label, with
channel labels and units in the stream description; external markers come back to the run."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

pylsl = pytest.importorskip("pylsl")

from shimmerlive.algorithms.base import EngineOutput  # noqa: E402
from shimmerlive.records import DeviceInfo, GaitEvent, Label, SampleBlock, Stride  # noqa: E402
from shimmerlive.sinks.base import RunContext  # noqa: E402
from shimmerlive.sinks.lsl_sink import ExternalMarker, LslSink, imu_source_id  # noqa: E402

RATE = 102.4


def _resolve(kind: str, name: str) -> pylsl.StreamInlet:
    for _ in range(15):
        for info in pylsl.resolve_byprop("type", kind, timeout=1.0):
            if info.name() == name:
                return pylsl.StreamInlet(info, max_buflen=60)
    raise AssertionError(f"no {kind} stream {name!r}")


def _block(dev: str, start: int, n: int) -> SampleBlock:
    k = np.arange(start, start + n)
    t = k / RATE
    chans = {
        "accel_ln": np.column_stack([k, k + 0.25, k + 0.5]).astype(float),
        "gyro": np.column_stack([-k, -k - 0.25, -k - 0.5]).astype(float),
    }
    return SampleBlock(dev, t, k.astype(np.int64), chans)


def _pull_all(inlet: pylsl.StreamInlet, want: int, timeout: float = 10.0) -> tuple[list, list]:
    data: list = []
    stamps: list = []
    deadline = time.monotonic() + timeout
    while len(data) < want and time.monotonic() < deadline:
        chunk, ts = inlet.pull_chunk(timeout=0.2, max_samples=4096)
        data.extend(chunk)
        stamps.extend(ts)
    return data, stamps


def test_every_sample_event_stride_and_label_reaches_an_inlet() -> None:
    info = DeviceInfo(
        "left",
        name="Shimmer_AB12",
        placement="ankle",
        side="left",
        sample_rate_hz=RATE,
        extra={"bt_address": "00:06:66:ab:cd:12"},
    )
    sink = LslSink(listen_markers=False)
    try:
        sink.open(
            RunContext((info,), "default", {}, "ports", "live", live=True, session={"name": "t1"})
        )
        sink.log_samples(_block("left", 0, 10))  # the outlet opens with the first block
        imu = _resolve("IMU", "shimmerlive left")
        gait = _resolve("Gait", "shimmerlive gait")
        labels = _resolve("Markers", "shimmerlive labels")
        for inlet in (imu, gait, labels):
            inlet.open_stream(timeout=5.0)
        sent = 10
        # 60 s of a 102.4 Hz unit in 1 s blocks, pushed as fast as possible
        for start in range(10, 10 + round(60 * RATE), 102):
            n = min(102, 10 + round(60 * RATE) - start)
            sink.log_samples(_block("left", start, n))
            sent += n
        out = EngineOutput()
        out.events.append(GaitEvent("left", "stance_start", 1.25, 128))
        out.strides.append(
            Stride(
                "left",
                0,
                0,
                0.5,
                1.6,
                1.3,
                1.18,
                90.0,
                (0.0, 1.3),
                initial_contact_s=1.25,
                terminal_contact_s=0.8,
                ic_angle_deg=21.0,
            )
        )
        sink.log_output("left", out)
        sink.log_item(Label("walk 1", 0.4))
        sink.log_item(Label("walk 1", 0.4, 9.0))  # closed by the next label: no second marker
        sink.log_item(Label("baseline", 9.0))
        xs, ts = _pull_all(imu, sent)
        # the first 10 samples went out before the inlet existed; every later one arrives
        got = np.array(xs)
        assert len(got) >= sent - 10
        k = got[:, 0]
        assert np.array_equal(k, np.arange(sent - len(got), sent))  # none lost, in order
        assert np.allclose(got[:, 3], -k)
        assert np.allclose(np.diff(ts), 1 / RATE, atol=1e-6)  # device-clock time stamps
        desc = imu.info().desc()
        ch = desc.child("channels").child("channel")
        labels_units = []
        while not ch.empty():
            labels_units.append((ch.child_value("label"), ch.child_value("unit")))
            ch = ch.next_sibling()
        assert labels_units[0] == ("accel_ln_x", "m/s²") and labels_units[3] == ("gyro_x", "deg/s")
        assert len(labels_units) == 6
        assert imu.info().source_id() == "00:06:66:AB:CD:12"
        assert imu.info().nominal_srate() == pytest.approx(RATE)
        g, _ = _pull_all(gait, 2)
        payloads = [json.loads(x[0]) for x in g]
        assert payloads[0]["kind"] == "stance_start"
        assert payloads[1]["kind"] == "stride" and payloads[1]["ic_angle_deg"] == 21.0
        lab, _ = _pull_all(labels, 2)
        assert [x[0] for x in lab] == ["walk 1", "baseline"]
        assert labels.pull_sample(timeout=0.3)[0] is None  # each label once
        assert sink.samples_pushed["left"] == sent
    finally:
        sink.close()


def test_a_label_of_the_input_goes_out_when_the_samples_reach_it() -> None:
    """A simulated scenario's walks are labels known at the start (no host time): each marker
    goes out as its walk comes into force, stamped on the unit's clock, not all at once."""
    sink = LslSink(listen_markers=False)
    try:
        sink.open(
            RunContext(
                (DeviceInfo("right", sample_rate_hz=RATE),), "default", {}, "p", "live",
                live=True, session={"name": "t-due"},
            )
        )  # fmt: skip
        sink.log_samples(_block("right", 0, 10))
        labels = _resolve("Markers", "shimmerlive labels")
        labels.open_stream(timeout=5.0)
        imu = _resolve("IMU", "shimmerlive right")
        imu.open_stream(timeout=5.0)
        sink.log_item(Label("walk 2", 5.0))
        sink.log_item(Label("walk 1", 2.0))
        sink.log_samples(_block("right", 10, 100))  # up to 1.07 s: neither is in force
        assert labels.pull_sample(timeout=0.5)[0] is None
        sink.log_samples(_block("right", 110, 200))  # up to 3.02 s: walk 1
        sink.log_samples(_block("right", 310, 300))  # up to 5.95 s: walk 2
        got, stamps = _pull_all(labels, 2)
        assert [x[0] for x in got] == ["walk 1", "walk 2"]
        _, imu_stamps = _pull_all(imu, 600)
        # on the samples' clock: 3 s apart, and walk 1 at 2.0 s of it (sample 10 is at 10 / RATE)
        assert stamps[1] - stamps[0] == pytest.approx(3.0, abs=1e-6)
        assert stamps[0] == pytest.approx(imu_stamps[0] + 2.0 - 10 / RATE, abs=1e-6)
    finally:
        sink.close()


def test_source_id_falls_back_to_a_stable_name() -> None:
    assert imu_source_id(DeviceInfo("right", name="Shimmer_1F2C")) == "shimmerlive:Shimmer_1F2C"
    assert imu_source_id(DeviceInfo("right")) == "shimmerlive:right"
    assert imu_source_id(DeviceInfo("r", extra={"mac": "aa:bb"})) == "AA:BB"


def test_external_markers_become_run_markers() -> None:
    received: list[ExternalMarker] = []
    sink = LslSink(on_marker=received.append)
    ext = pylsl.StreamOutlet(
        pylsl.StreamInfo("PsychoPy", "Markers", 1, pylsl.IRREGULAR_RATE, pylsl.cf_string, "pp1")
    )
    try:
        sink.open(
            RunContext(
                (DeviceInfo("left", sample_rate_hz=RATE),), "default", {}, "p", "live", live=True
            )
        )
        deadline = time.monotonic() + 15.0
        while not received and time.monotonic() < deadline:
            ext.push_sample(["trial 1"])
            time.sleep(0.2)
        assert received and received[0].text == "trial 1" and received[0].stream == "PsychoPy"
        assert abs(received[0].host_time_ns / 1e9 - time.time()) < 5.0
        # the same markers wait in the queue for the run
        queued = sink.take_markers()
        assert queued and queued[0].text == "trial 1"
        # its own label stream is not read back
        sink.log_item(Label("own label", 0.0, host_time_ns=time.time_ns()))
        time.sleep(0.5)
        assert all(m.text != "own label" for m in sink.take_markers() + received)
    finally:
        sink.close()


class _InletGate:
    """A sink after the LSL sink: its ``open`` connects an inlet to the unit's IMU stream
    before the run lets any sample flow, then a thread pulls everything."""

    name = "inlet gate"

    def __init__(self) -> None:
        import threading

        self.rows: list = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._pull, daemon=True)
        self.inlet = None

    def outputs(self):
        return ()

    def open(self, ctx) -> None:
        self.inlet = _resolve("IMU", f"shimmerlive {ctx.devices[0].device}")
        self.inlet.open_stream(timeout=10)
        self._thread.start()

    def _pull(self) -> None:
        while not self._stop.is_set():
            chunk, _ = self.inlet.pull_chunk(timeout=0.2, max_samples=4096)
            self.rows.extend(chunk)

    def log_samples(self, block) -> None: ...
    def log_output(self, device, out) -> None: ...
    def log_item(self, item) -> None: ...
    def finish(self, end) -> None: ...

    def close(self) -> None:
        time.sleep(0.5)  # what the outlet sent last
        self._stop.set()
        self._thread.join(5)


def test_a_live_demo_with_lsl_delivers_every_recorded_sample_to_an_inlet(tmp_path) -> None:
    """The whole emulated demo (55 s of walking at 5× real time) through `live --lsl`: an LSL
    inlet receives exactly the samples the recording holds, in order."""
    from shimmerlive.compose import RunOptions, build_live_run
    from shimmerlive.sources.recording import read_recording

    gate = _InletGate()
    rec = tmp_path / "lsl.mcap"
    run = build_live_run(RunOptions(simulate="demo", speed=5.0, record_path=str(rec), lsl=True))
    run.sinks.append(gate)  # after the LSL sink: its outlets exist when the gate opens
    end = run.run_to_end()
    assert end.exit_code == 0
    recorded = read_recording(rec)
    blocks = recorded.samples["right"]
    accel = np.concatenate([b.channels["accel_ln"] for b in blocks])
    assert len(gate.rows) == len(accel) == end.results[0].samples > 2500
    got = np.asarray(gate.rows, dtype=float)[:, :3]
    np.testing.assert_allclose(got, accel, rtol=1e-6, atol=1e-4)  # float32 on the wire


@pytest.mark.parametrize("scope", ["machine", "lab"])
def test_liblsl_writes_no_info_lines_to_the_terminal(scope) -> None:
    """liblsl's start-up printed two INFO lines (its configuration, its git build) before the
    run's own first line; its log is at warnings now."""
    import subprocess
    import sys

    argv = ["live", "--simulate", "demo", "--headless", "--speed", "20", "--duration", "3"]
    done = subprocess.run(
        [sys.executable, "-m", "shimmerlive", *argv, "--lsl", "--lsl-scope", scope],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "INFO|" not in done.stderr and "shimmerlive: connected" in done.stderr, done.stderr
