"""The device clock mapped to host time (ClockFit) on synthetic Bluetooth deliveries."""

import numpy as np
import pytest

from shimmerlive.device.clock import ClockFit


def _deliveries(
    drift_ppm: float, seconds: float, seed: int, *, offset_ns: int = 1_700_000_000_000_000_000
):
    """Reads every 50 ms: the sensor time of the last sample delivered and the host receive
    time, with a delivery delay of 8 ms plus exponential jitter (mean 6 ms) and, one read in
    fifty, a Bluetooth retransmission of 150-400 ms."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, 0.05)
    true_host = offset_ns + t / (1 + drift_ppm * 1e-6) * 1e9  # the device clock runs fast
    delay = 8e6 + rng.exponential(6e6, t.shape[0])
    late = rng.random(t.shape[0]) < 0.02
    delay[late] += rng.uniform(150e6, 400e6, int(late.sum()))
    return t, true_host, (true_host + delay).astype(np.int64)


@pytest.mark.parametrize("drift_ppm", [50.0, -50.0, 0.0])
def test_drift_offset_and_jitter_free_host_times(drift_ppm):
    t, true_host, received = _deliveries(drift_ppm, 600.0, seed=int(drift_ppm) + 100)
    fit = ClockFit()
    mapped_err = []
    for ti, hi, th in zip(t, received, true_host, strict=True):
        fit.add(float(ti), int(hi))
        if ti > 60:  # after the first minute: the mapping of this read's sample
            mapped_err.append(float(fit.host_ns(np.array([ti]))[0] - th))
    est = fit.estimate()
    assert est is not None
    assert est.drift_ppm == pytest.approx(drift_ppm, abs=3.0)
    err = np.array(mapped_err) / 1e6  # ms
    # the mapped time sits a steady typical delay after the true one, without the jitter
    assert 5.0 < np.median(err) < 20.0
    assert np.std(err) < 1.0
    assert np.std((received - true_host)[t > 60] / 1e6) > 20.0  # the raw receive times jitter
    assert est.residual_ms < 10.0


def test_before_any_read_and_with_a_single_read():
    fit = ClockFit()
    assert fit.estimate() is None and fit.host_ns([1.0, 2.0]).tolist() == [0, 0]
    fit.add(10.0, 5_000_000_000)
    assert fit.host_ns([10.0, 10.5]).tolist() == [5_000_000_000, 5_500_000_000]
    est = fit.estimate()
    assert est is not None and est.drift_ppm == 0.0 and est.points == 1
    fit.add(float("nan"), 6_000_000_000)  # ignored, as a read without a time is
    assert fit.estimate() == est


def test_the_window_forgets_an_old_clock_step():
    # the host clock was stepped by 2 s (NTP) long ago: outside the window it no longer matters
    fit = ClockFit(window_s=60.0)
    for i in range(0, 20 * 200):
        t = i * 0.05
        step = 0 if t > 30 else -2_000_000_000
        fit.add(t, 10**18 + int(t * 1e9) + step + 10_000_000)
    assert fit.host_ns([199.0])[0] == pytest.approx(10**18 + 199e9 + 10e6, abs=2e5)


def test_a_window_of_more_reads_than_one_fit_uses_gives_the_same_line():
    """Ten minutes at 51.2 Hz (30 720 reads): each fit uses at most MAX_FIT_READS of them,
    evenly spread, and still finds the drift and the offset (1 % of reads 0.3 s late)."""
    import numpy as np

    from shimmerlive.device.clock import MAX_FIT_READS, ClockFit

    rng = np.random.default_rng(3)
    fit = ClockFit()
    host0, drift = 10**12, 1 + 40e-6  # the device clock 40 ppm slow
    n = 51 * 600
    assert n > 10 * MAX_FIT_READS
    for i in range(n):
        t = i / 51.2
        late = 0.3 if rng.random() < 0.01 else 0.0
        fit.add(t, host0 + int((t * drift + 0.02 + abs(rng.normal(0, 0.003)) + late) * 1e9))
    est = fit.estimate()
    assert est is not None and est.points <= MAX_FIT_READS
    assert abs(est.drift_ppm + 40.0) < 1.0
    t = (n - 1) / 51.2
    typical = host0 + (t * drift + 0.02 + 0.0024) * 1e9  # the mean delivery delay of the reads
    assert abs(int(fit.host_ns(t)) - typical) < 1e6


@pytest.mark.parametrize("restart", [False, True])
def test_a_clock_restart_s_host_timed_step_is_no_drift(restart):
    """A unit whose clock restarted in a link gap continues on a sensor time the host timed
    (80 ms late here). One line through the reads before and after read the step as a drift
    (about -1000 ppm 60 s later); the reads after a restart now have their own offset."""
    t, true_host, received = _deliveries(20.0, 120.0, seed=7)
    keep = (t < 40.0) | (t > 45.0)  # the link gap
    sensor = np.where(t > 45.0, t - 0.08, t)
    fit = ClockFit()
    for ti, hi, before in zip(sensor[keep], received[keep], t[keep] < 40.0, strict=True):
        if restart and not before and fit._stretch == 0:
            fit.new_stretch()
        fit.add(float(ti), int(hi))
    est = fit.estimate()
    assert est is not None
    if not restart:
        assert abs(est.drift_ppm - 20.0) > 300.0  # the step read as a drift
        return
    # two stretches of 40 and 75 s of jittered reads (the fit's last refit among them): the
    # rate to about 10 ppm, against the hundreds the step gave
    assert est.drift_ppm == pytest.approx(20.0, abs=10.0)
    mapped = fit.host_ns(sensor[-10:]) - true_host[-10:]
    assert np.all((mapped > 5e6) & (mapped < 20e6))  # a steady typical delay after the truth
