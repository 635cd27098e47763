"""The run's per-device fit of host time against sensor time: drift and offset recovered from
jittery receive times, the inverse mapping, and left/right parameters on that common base."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shimmerlive.pipeline.bilateral import ClockMap
from shimmerlive.records import SampleBlock


def _blocks(device, *, drift_ppm, start_host_s, seconds=600.0, rate=51.2, seed=0):
    rng = np.random.default_rng(seed)
    n = int(seconds * rate)
    t = np.arange(n) / rate
    # a unit whose clock runs drift_ppm fast: its second is shorter than the host's
    host = start_host_s + t / (1 + drift_ppm * 1e-6) + 0.02 + rng.uniform(-0.01, 0.01, n)
    for k in range(0, n, 256):
        sl = slice(k, min(n, k + 256))
        yield SampleBlock(
            device, t[sl], np.arange(n)[sl], {}, host_time_ns=(host[sl] * 1e9).astype(np.int64)
        )


@pytest.mark.parametrize("drift_ppm", [-50.0, 0.0, 50.0])
def test_drift_offset_and_the_inverse_are_recovered(drift_ppm):
    clock = ClockMap()
    for block in _blocks("left", drift_ppm=drift_ppm, start_host_s=1.8e9):
        clock.add(block)
    fit = clock.summary("left")
    assert fit["drift_ppm"] == pytest.approx(drift_ppm, abs=3.0)
    assert fit["residual_ms"] == pytest.approx(10 / math.sqrt(3), rel=0.1)  # uniform ±10 ms
    expected = 1.8e9 + 300.0 / (1 + drift_ppm * 1e-6) + 0.02
    assert clock.to_host_s("left", 300.0) == pytest.approx(expected, abs=0.002)
    assert clock.to_sensor_s("left", expected) == pytest.approx(300.0, abs=0.002)
    assert math.isnan(clock.to_host_s("right", 1.0)) and not clock.known("right")


def test_without_host_times_nothing_is_known():
    clock = ClockMap()
    clock.add(SampleBlock("x", np.arange(5.0), np.arange(5), {}))
    assert not clock.known("x") and clock.summary("x") is None


def test_no_drift_is_reported_over_a_short_span():
    clock = ClockMap()
    for block in _blocks("left", drift_ppm=50.0, start_host_s=1.8e9, seconds=20.0):
        clock.add(block)
    summary = clock.summary("left")
    assert summary is not None and summary["drift_ppm"] is None
    assert summary["span_s"] == pytest.approx(20.0, abs=0.1) and summary["residual_ms"] < 20


def test_an_emulator_at_speed_reports_its_speed_not_a_drift():
    """`live --simulate … --speed 20` reported `drift_ppm: 18999995`, which reads as a broken
    clock: a rate more than 1 % off the host's is a speed, not a drift."""
    clock = ClockMap()
    for block in _blocks("left", drift_ppm=19e6, start_host_s=1.8e9, seconds=1200.0):
        clock.add(block)
    summary = clock.summary("left")
    assert summary["drift_ppm"] is None and summary["speed"] == pytest.approx(20.0, rel=1e-4)
    real = ClockMap()
    for block in _blocks("left", drift_ppm=50.0, start_host_s=1.8e9):
        real.add(block)
    assert real.summary("left")["speed"] == pytest.approx(1.00005, abs=3e-6)


def test_a_unit_clock_that_does_not_run_at_real_time_is_named():
    """An emulator at --speed 4 sends 4 s of its clock per second of the host's: step and
    support times on host time would be a quarter of the walk's (0.3 s gait cycles), so the
    units' clocks are named (both feet then go on the left unit's own clock)."""
    from shimmerlive.pipeline.bilateral import _not_real_time

    clock = ClockMap()
    t = np.arange(0, 120, 0.02)
    for dev, host_per_s in (("left", 1.0), ("right", 0.25)):
        clock.add(
            SampleBlock(
                dev,
                t,
                np.arange(len(t)),
                {},
                host_time_ns=(1e9 * (5 + host_per_s * t)).astype(np.int64),
            )
        )
    reason = _not_real_time(clock, ("left", "right"))
    assert "unit right's clock runs at 0.25 s of host time" in reason and "left" not in reason
    assert _not_real_time(clock, ("left",)) == ""
    # a clock 4x fast is a speed of 4 (the drift's sign, positive = fast, is the ±50 ppm test's)
    assert clock.summary("right")["speed"] == pytest.approx(4.0, rel=1e-9)
    assert clock.summary("right")["drift_ppm"] is None
    assert clock.summary("left")["drift_ppm"] == pytest.approx(0.0, abs=1e-3)
    both = ClockMap()
    for dev in ("left", "right"):  # two emulators at --speed 10: both are named
        both.add(SampleBlock(dev, t, np.arange(len(t)), {},
                             host_time_ns=(1e9 * (5 + 0.1 * t)).astype(np.int64)))  # fmt: skip
    reason = _not_real_time(both, ("left", "right"))
    assert "unit left's clock" in reason and "unit right's clock" in reason


def test_the_fit_of_one_sample_blocks_equals_that_of_one_block():
    # live blocks (a sample or two) take the sums in Python, a file's block in numpy
    rng = np.random.default_rng(5)
    t = np.arange(3000) / 51.2
    h = 1.7e9 + 3.0 + t * (1 + 40e-6) + rng.normal(0, 0.004, t.size)
    whole, pieces = ClockMap(), ClockMap()
    whole.add(SampleBlock("u", t, np.arange(t.size), {}, host_time_ns=(h * 1e9).astype(np.int64)))
    for a in range(0, t.size, 2):
        pieces.add(SampleBlock("u", t[a : a + 2], np.arange(a, a + 2), {},
                               host_time_ns=(h[a : a + 2] * 1e9).astype(np.int64)))  # fmt: skip
    fw, fp = whole.fits["u"], pieces.fits["u"]
    assert fw.n == fp.n == t.size
    assert np.allclose([fw.st, fw.sh, fw.stt, fw.sth, fw.shh],
                       [fp.st, fp.sh, fp.stt, fp.sth, fp.shh], rtol=1e-9)  # fmt: skip
    for q in (0.0, 30.0, 58.0):
        assert abs(whole.to_host_s("u", q) - pieces.to_host_s("u", q)) < 1e-7
    # at real time the residual does not depend on the blocks (the test of a 20x emulator in
    # test_recording allows more: its departure from the host's rate cancels)
    rw, rp = (m.summary("u")["residual_ms"] for m in (whole, pieces))
    assert rw == pytest.approx(rp, rel=1e-12) and rw == pytest.approx(4.0, rel=0.05)


def test_the_residual_holds_over_hours_in_blocks_of_any_size():
    """The residual came from running sums of the host time squared (hours, squared), which
    cancelled a jitter of milliseconds: 5.9 or 6.3 ms against an exact 6.0, by block size."""
    rng = np.random.default_rng(9)
    t = np.arange(int(3600 * 51.2)) / 51.2
    h = 1.8e9 + 0.008 + t / (1 + 30e-6) + rng.exponential(0.006, t.size)
    exact = np.sqrt(np.mean((h - np.polyval(np.polyfit(t, h - 1.8e9, 1), t) - 1.8e9) ** 2))
    from shimmerlive.pipeline.bilateral import _Fit

    for size in (2, t.size):
        fit = _Fit()  # what ClockMap.add feeds, without a SampleBlock per two samples
        for a in range(0, t.size, size):
            fit.add(t[a : a + size], h[a : a + size])
        summary = ClockMap(fits={"u": fit}).summary("u")
        assert summary["residual_ms"] == pytest.approx(1e3 * exact, rel=0.005), size
        assert summary["drift_ppm"] == pytest.approx(30.0, abs=1.0)


def test_a_unit_labelled_with_a_capital_is_on_its_side():
    """Units labelled "Left"/"Right" had no two-unit figures ("needs a left and a right unit"):
    only the exact lowercase labels gave a side."""
    from shimmerlive.pipeline.bilateral import _side
    from shimmerlive.records import DeviceInfo
    from shimmerlive.sources.generic_csv import side_from_name

    assert _side(DeviceInfo(device="Left")) == "left"
    assert _side(DeviceInfo(device="x", side="right")) == "right"
    assert [side_from_name(x) for x in ("Left", "Right", "L", "left_ankle", "dev1")] == [
        "left", "right", "left", "left", "",
    ]  # fmt: skip


def test_a_link_gap_s_host_timed_step_is_no_drift():
    """A unit whose clock restarted in a link gap has its time after the gap timed by the host:
    50 ms off here. One line through both stretches read that step as a drift (about -800 ppm
    in a 62 s session); each stretch now has its own offset and the drift is the clock's."""
    rng = np.random.default_rng(3)
    t = np.arange(int(62 * 51.2)) / 51.2
    h = 1.7e9 + 2.0 + t / (1 + 25e-6) + rng.exponential(0.008, t.size)
    sensor = np.where(t < 30.0, t, t - 0.05)  # the host-timed gap: 50 ms short

    def fed(gap: bool) -> ClockMap:
        m = ClockMap()
        for a in range(0, t.size, 3):
            if gap and t[a] >= 30.0 > t[a - 1]:
                m.new_stretch("u")
            m.add(SampleBlock("u", sensor[a : a + 3], np.arange(a, a + 3)[: len(t[a : a + 3])],
                              {}, host_time_ns=(h[a : a + 3] * 1e9).astype(np.int64)))  # fmt: skip
        return m

    one_line, stretches = fed(False), fed(True)
    assert abs(one_line.summary("u")["drift_ppm"] - 25.0) > 300  # the step read as a drift
    s = stretches.summary("u")
    assert s["drift_ppm"] == pytest.approx(25.0, abs=15.0) and s["residual_ms"] < 10.0
    for q in (10.0, 50.0):  # each stretch mapped by its own offset
        true_h = np.interp(q + (0.05 if q > 30 else 0.0), t, 1.7e9 + 2.0 + t / (1 + 25e-6))
        assert abs(stretches.to_host_s("u", q) - true_h - 0.008) < 0.003


def test_one_unit_s_times_onto_another_s_clock_across_its_clock_restart():
    """``onto``: the right unit's sensor times on the left unit's clock, through each one's fit
    (drift and offset). The left's clock restarted in a link gap (its times after it 40 s on,
    the host's 1 s): one line, the left's first stretch, so the times keep increasing (the
    left's stretch in force had put the right's times 40 ms back at its gap, and the CSV of
    them did not read back); the left's own times after the restart go onto that line too."""
    clock = ClockMap()
    for block in _blocks("right", drift_ppm=-30.0, start_host_s=1000.0, seed=1):
        clock.add(block)
    rate = 51.2
    for part, (t_first, host_first) in enumerate(((0.0, 1000.5), (340.0, 1301.5))):
        if part:
            clock.new_stretch("left")
        n = int(299 * rate)
        t = t_first + np.arange(n) / rate
        host = host_first + (t - t_first) / (1 + 30e-6) + 0.02
        clock.add(SampleBlock("left", t, np.arange(n), {}, host_time_ns=(host * 1e9)))
    right_t = np.arange(0.0, 600.0, 1 / rate)
    host = np.array([clock.to_host_s("right", float(x)) for x in right_t[::500]])
    want = (host - 1000.52) * (1 + 30e-6)  # on the left's first-stretch line
    mapped = clock.onto("left", "right", right_t)
    np.testing.assert_allclose(mapped[::500], want, atol=0.002)
    assert np.all(np.diff(mapped) > 0)
    # the left's own times: its sensor time before the gap, its host time's after it
    after = (1301.52 + 50.0 / (1 + 30e-6) - 1000.52) * (1 + 30e-6)
    np.testing.assert_allclose(
        clock.onto("left", "left", np.array([100.0, 390.0])), [100.0, after], atol=0.002
    )
