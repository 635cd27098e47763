"""The thread shell: clean stop, loud failure, back-pressure, pacing, sink faults, Ctrl-C."""

from __future__ import annotations

import queue
from dataclasses import dataclass, field

import numpy as np
import pytest

from shimmerlive import algorithms
from shimmerlive.algorithms.base import DeviceResult, EngineOutput
from shimmerlive.pipeline.processor import Processor
from shimmerlive.pipeline.threads import SourceReader, Worker, run_pipeline
from shimmerlive.records import DeviceInfo, Label, SampleBlock, Stride
from shimmerlive.sources.base import MemorySource


class CountingEngine:
    """A stand-in preset: one 'stride' per 100 samples, so outputs are predictable."""

    preset = "counting"

    def __init__(self, info, settings=None):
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


@dataclass
class RecordingSink:
    samples: int = 0
    strides: int = 0
    items: list = field(default_factory=list)
    closed: bool = False
    fail_after: int | None = None

    def log_samples(self, block):
        self.samples += len(block)
        if self.fail_after is not None and self.samples > self.fail_after:
            raise OSError("viewer gone")

    def log_output(self, device, out):
        self.strides += len(out.strides)

    def log_item(self, item):
        self.items.append(item)

    def close(self):
        self.closed = True


def test_pipeline_delivers_everything_in_order(counting_preset):
    src = _source()
    sink = RecordingSink()
    proc = Processor(preset=counting_preset, devices=src.devices)
    results = run_pipeline(src, proc, [sink], queue_items=4)  # small queue: back-pressure
    assert [r.samples for r in results] == [1000, 1000]
    assert sink.samples == 2000 and sink.strides == 20
    assert [i.text for i in sink.items] == ["walk 1"]
    assert sink.closed


def test_failing_sink_is_dropped_and_the_rest_go_on(counting_preset):
    src = _source()
    good, bad = RecordingSink(), RecordingSink(fail_after=300)
    proc = Processor(preset=counting_preset, devices=src.devices)
    results = run_pipeline(src, proc, [bad, good])
    assert good.samples == 2000 and bad.closed
    assert sum(r.samples for r in results) == 2000


class _Boom(Worker):
    def work(self):
        raise RuntimeError("worker failed")


def test_worker_errors_are_reraised_by_stop():
    w = _Boom("boom")
    w.start()
    w.join(5)
    with pytest.raises(RuntimeError, match="worker failed"):
        w.stop()


def test_engine_error_surfaces_from_run_pipeline(counting_preset, monkeypatch):
    def broken(self, block):
        raise ValueError("bad block")

    monkeypatch.setattr(CountingEngine, "update", broken)
    src = _source()
    proc = Processor(preset=counting_preset, devices=src.devices)
    with pytest.raises(ValueError, match="bad block"):
        run_pipeline(src, proc, [RecordingSink()])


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


def test_ctrl_c_closes_sinks_and_reraises(counting_preset):
    src = _source(n_blocks=2000)
    sink = RecordingSink()
    proc = Processor(preset=counting_preset, devices=src.devices)

    def tick(status):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_pipeline(src, proc, [sink], speed=1.0, on_tick=tick)
    assert sink.closed
