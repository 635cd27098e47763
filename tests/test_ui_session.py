"""Qt-free parts of the panel: the still-period check, the status texts, the session choice."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from shimmerlive.algorithms.still import check_still
from shimmerlive.errors import UsageError
from shimmerlive.pipeline.run import Status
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
    # the calibration is blamed only when the unit was still (walking: "check the calibration")
    assert ("check the calibration" in c.reason) == (why == "not ≈ 9.81")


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
        packet_rate_hz={"right": 51.04},
        clipped={"right": {"accel_ln": 1232, "gyro": 0}},
    )
    snap = PanelStatus("streaming", status, devices=(DeviceInfo("right"),))
    assert device_figures(snap, "right") == [
        "12,345", "51.0 Hz", "7", "2 / 1", "3.91 V", "low-noise accel 1,232", "4", "1.31 m",
        "1.09 m/s", "100 steps/min", "1:15.2",
    ]  # fmt: skip
    empty = PanelStatus("streaming", Status(), devices=(DeviceInfo("left"),))
    assert device_figures(empty, "left") == [
        "0", "—", "0", "0 / 0", "—", "none", "0", "—", "—", "—", "—",
    ]  # fmt: skip
    lost = PanelStatus(
        "streaming", replace(status, units_lost={"right": "link lost for good"}), devices=()
    )
    assert device_figures(lost, "right")[1] == "lost for good"  # not its last packet rate
    again = PanelStatus("streaming", replace(status, reconnecting={"right"}), devices=())
    assert device_figures(again, "right")[1] == "reconnecting"


def test_choice_validation_names_the_problem(tmp_path):
    with pytest.raises(UsageError, match="choose a port"):
        SessionChoice().validate()
    with pytest.raises(UsageError, match="does not exist"):
        SessionChoice(simulate="demo", record_path=str(tmp_path / "no" / "x.mcap")).check_outputs()
    with pytest.raises(UsageError, match="choose ankle or foot"):
        SessionChoice(simulate="demo", placement={"*": "knee"}).validate()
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
