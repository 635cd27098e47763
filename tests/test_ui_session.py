"""Qt-free parts of the panel: the still-period check, the status texts, the session choice."""

from __future__ import annotations

import numpy as np
import pytest

from shimmerlive.errors import InputError, UsageError
from shimmerlive.pipeline.live import check_still
from shimmerlive.pipeline.threads import Status
from shimmerlive.records import DeviceInfo, SampleBlock, Stride
from shimmerlive.ui.session import SessionChoice


def _block(seconds, *, rate_hz=51.2, bias=(0.5, -0.3, 0.2), move=False, g=9.81, seed=1):
    rng = np.random.default_rng(seed)
    n = int(seconds * rate_hz)
    t = np.arange(n) / rate_hz
    gyro = np.asarray(bias) + rng.normal(0, 0.3, (n, 3))
    acc = np.tile([0.0, 0.0, g], (n, 1)) + rng.normal(0, 0.02, (n, 3))
    if move:
        gyro[:, 1] += 200 * np.sin(2 * np.pi * 0.9 * t)
        acc[:, 0] += 4 * np.sin(2 * np.pi * 1.8 * t)
    return SampleBlock(
        "right", t, np.arange(n), {"gyro": gyro, "accel_ln": acc, "accel_wr": acc * 1.01}
    )


def test_still_block_gives_its_gyro_bias_and_gravity():
    c = check_still(_block(2.0))
    assert c.still and c.reason == ""
    np.testing.assert_allclose(c.gyro_bias_dps, (0.5, -0.3, 0.2), atol=0.1)
    assert c.accel_norm_mps2 == pytest.approx(9.81, abs=0.02)
    assert c.samples == 102
    assert "bias x +0.5" in c.describe()


@pytest.mark.parametrize(
    ("block", "why"),
    [
        (_block(2.0, move=True), "gyro varies"),
        (_block(0.5), "only 0.5 s"),
        (_block(2.0, g=7.0), "not ≈ 9.81"),
    ],
    ids=["walking", "too-short", "bad-gravity"],
)
def test_not_still_says_why(block, why):
    c = check_still(block)
    assert not c.still
    assert why in c.reason


def test_no_samples_is_not_still():
    empty = SampleBlock("right", np.zeros(0), np.zeros(0, dtype=np.int64), {})
    c = check_still(empty)
    assert not c.still and "no gyro" in c.reason


def test_device_figures_show_units_and_dashes_for_unknowns():
    from shimmerlive.ui.bridge import PanelStatus
    from shimmerlive.ui.widgets import device_figures

    stride = Stride("right", 3, 0, 10.0, 11.2, 1.31, 1.09, 0.0, (1.0, 2.0))
    status = Status(
        samples={"right": 12345},
        strides={"right": 4},
        last_t_s={"right": 75.25},
        gaps={"right": 2},
        last_stride={"right": stride},
        lost_samples={"right": 7},
        reconnects={"right": 1},
        battery_mv={"right": 3912.0},
    )
    snap = PanelStatus("streaming", status, devices=(DeviceInfo("right"),))
    assert device_figures(snap, "right") == [
        "12,345", "7", "2 / 1", "3.91 V", "4", "1.31 m", "1.09 m/s", "100 steps/min", "1:15.2",
    ]  # fmt: skip
    empty = PanelStatus("streaming", Status(), devices=(DeviceInfo("left"),))
    assert device_figures(empty, "left") == ["0", "0", "0 / 0", "—", "0", "—", "—", "—", "—"]


def test_choice_validation_names_the_problem(tmp_path):
    with pytest.raises(UsageError, match="choose a port"):
        SessionChoice().validate()
    with pytest.raises(InputError, match="folder does not exist"):
        SessionChoice(simulate="demo", record_path=str(tmp_path / "no" / "x.mcap")).validate()
    SessionChoice(
        ports=(("right", "/dev/rfcomm0"),), record_path=str(tmp_path / "x.mcap")
    ).validate()
    assert "demo" in SessionChoice(simulate="demo").describe()


def test_next_free_path_never_names_an_existing_file(tmp_path):
    from shimmerlive.ui.session import next_free_path

    a = tmp_path / "walk.mcap"
    assert next_free_path(str(a)) == str(a)
    a.write_bytes(b"x")
    assert next_free_path(str(a)) == str(tmp_path / "walk-2.mcap")
    (tmp_path / "walk-2.mcap").write_bytes(b"x")
    (tmp_path / "walk-3.mcap").write_bytes(b"x")
    assert next_free_path(str(a)) == str(tmp_path / "walk-4.mcap")
    assert next_free_path(str(tmp_path / "walk-2.mcap")) == str(tmp_path / "walk-4.mcap")


class _NullProcessor:
    on_output = None

    def feed(self, item):
        pass

    def finish(self):
        return []


class _ItemSink:
    def __init__(self):
        self.items = []

    def log_samples(self, block):
        pass

    def log_output(self, device, out):
        pass

    def log_item(self, item):
        self.items.append(item)

    def close(self):
        pass


def test_processing_thread_keeps_the_last_seconds_and_counts_gaps():
    import queue

    from shimmerlive.pipeline import threads
    from shimmerlive.records import CalibrationChange, LinkGap

    inbox = queue.Queue()
    for k in range(10):  # 10 blocks of 0.5 s at 100 Hz
        t = (k * 50 + np.arange(50)) / 100.0
        gyro = np.tile(t[:, None], (1, 3))  # the gyro carries the time: easy to check
        inbox.put(SampleBlock("a", t, np.arange(k * 50, k * 50 + 50), {"gyro": gyro}))
    inbox.put(LinkGap("a", 4.99, 5.2, 21, "packets lost"))
    change = CalibrationChange("a", 4.9, description="gyro offset")
    inbox.put(change)
    inbox.put(threads._END)
    sink = _ItemSink()
    worker = threads.ProcessingWorker(_NullProcessor(), inbox, [sink], keep_recent_s=3.0)
    worker.start()
    worker.join(10)
    recent = worker.recent("a", 2.0)
    assert recent is not None and len(recent) == 201  # 2.99 … 4.99 s, across five blocks
    np.testing.assert_allclose(recent.t_s[[0, -1]], [2.99, 4.99])
    np.testing.assert_array_equal(np.diff(recent.seq), 1)
    np.testing.assert_allclose(recent.channels["gyro"][:, 0], recent.t_s)
    assert 1.0 < worker.recent("a", 10.0).t_s[0] <= 2.0  # keep_recent_s kept, not more
    assert worker.recent("b", 2.0) is None
    status = worker.status()
    assert (status.gaps, status.gap_samples, status.samples) == ({"a": 1}, {"a": 21}, {"a": 500})
    assert change in sink.items  # a calibration change reaches the sinks like a label
