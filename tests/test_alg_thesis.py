"""The ``thesis`` preset: step detection, dead reckoning, walks, settings, incremental = batch."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from shimmerlive.algorithms import create_engine
from shimmerlive.algorithms.base import EngineOutput
from shimmerlive.algorithms.thesis import (
    ThesisEngine,
    euler_zyx_to_quat,
    moving_variance,
    step_frequency_ppm,
)
from shimmerlive.errors import ConfigError, InputError
from shimmerlive.records import DeviceInfo, Label, SampleBlock
from tests._thesis_synth import synth_walk

INFO = DeviceInfo(device="right", sample_rate_hz=51.2)


def run(block: SampleBlock, sizes: list[int] | None = None, settings=None, labels=()):
    engine = ThesisEngine(INFO, settings)
    for lab in labels:
        engine.add_label(lab)
    out = EngineOutput()
    n = len(block)
    i = k = 0
    while i < n:
        step = n if sizes is None else int(sizes[k % len(sizes)])
        out.extend(engine.update(block.slice(i, min(n, i + step))))
        i += step
        k += 1
    out.extend(engine.finish())
    return out, engine.result()


def test_moving_variance_matches_numpy_per_window():
    rng = np.random.default_rng(3)
    a = rng.normal(9.8, 2.0, 200)
    got = moving_variance(a, 10)
    want = np.var(np.lib.stride_tricks.sliding_window_view(a, 21), axis=1)
    assert got.shape == (180,)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_step_frequency_formula_skips_first_interval():
    # intervals 100 (skipped), 60, 60 samples at 51.2 Hz: stride 1.171875 s, step half of it
    assert step_frequency_ppm([0, 100, 160, 220], 51.2) == pytest.approx(102.4)
    assert step_frequency_ppm([0, 60], 51.2) == pytest.approx(102.4)
    assert math.isnan(step_frequency_ppm([5], 51.2))


def test_euler_quaternion_matches_rotation_matrix():
    from shimmerlive.algorithms.thesis import _rotations

    ang = np.array([[0.3, -0.2, 1.1], [0.0, 0.0, math.pi / 2]])
    q = euler_zyx_to_quat(ang)
    for row, r in zip(q, _rotations(ang), strict=True):
        w, x, y, z = row
        rq = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
        np.testing.assert_allclose(rq, r, atol=1e-12)


@pytest.mark.parametrize("cadence", [70.0, 100.0])
def test_clean_walk_events_alternate_and_step_frequency_is_right(cadence):
    w = synth_walk(cadence_ppm=cadence, strides=16)
    out, res = run(w.block())
    kinds = [e.kind for e in out.events if e.kind != "mid_stance"]
    assert kinds[0] == "stance_start"
    assert all(a != b for a, b in itertools.pairwise(kinds))
    # one stance start per true stance phase (the initial rest counts as one)
    assert kinds.count("stance_start") == len(w.stance)
    assert len(res.walks) == 1
    walk = res.walks[0]
    assert walk.strides == 16
    stride_samples = round(120.0 / cadence * 51.2)
    true_ppm = 120.0 / (stride_samples / 51.2)
    # (a switch of the threshold pair after the first peaks moves events by a sample)
    assert walk.step_frequency_ppm == pytest.approx(true_ppm, abs=0.15)
    lengths = np.array([s.length_m for s in res.strides])
    assert np.all(np.abs(lengths - 1.3) < 0.03)
    # mid-stance to mid-stance strides chain without gaps
    for a, b in zip(res.strides, res.strides[1:], strict=False):
        assert a.end_s <= b.start_s + 1e-9
    assert len(res.trajectory_xy_m) == len(res.strides) + 1


def test_threshold_pair_follows_cadence():
    slow_out, _ = run(synth_walk(cadence_ppm=70, strides=12).block())
    fast_out, _ = run(synth_walk(cadence_ppm=100, strides=12).block())
    _, t1_slow = slow_out.diagnostics["steps/threshold_t1"]
    _, t1_fast = fast_out.diagnostics["steps/threshold_t1"]
    _, t2_slow = slow_out.diagnostics["steps/threshold_t2"]
    assert t1_slow[-1] == 5.0 and t2_slow[-1] == 0.35
    assert set(np.unique(t1_fast)) == {2.0}
    # the fast stance threshold T2 = 4 lies above T1 = 2; by default it is capped at T1
    assert set(np.unique(fast_out.diagnostics["steps/threshold_t2"][1])) == {2.0}
    literal, _ = run(
        synth_walk(cadence_ppm=100, strides=12).block(), settings={"cap_t2_at_t1": False}
    )
    assert set(np.unique(literal.diagnostics["steps/threshold_t2"][1])) == {4.0}


def test_heading_follows_turns_and_baseline_bias_is_removed():
    turns = {4: 90.0, 9: 180.0, 14: -90.0}
    kw = dict(cadence_ppm=85, strides=20, turns_deg=turns, gyro_bias_dps=(0.3, -0.2, 0.8))
    _, res = run(synth_walk(**kw).block())
    want = np.cumsum([turns.get(k, 0.0) for k in range(20)])

    def errors(strides):
        d = np.array([s.heading_deg for s in strides]) - want
        return (d + 180.0) % 360.0 - 180.0

    assert np.max(np.abs(errors(res.strides))) < 3.0
    # without the baseline bias, the heading drifts over the walk (0.8 deg/s of yaw bias)
    _, raw = run(synth_walk(**kw).block(), settings={"gyro_bias_from_baseline": False})
    assert np.ptp(errors(raw.strides)) > 8.0
    assert np.ptp(errors(res.strides)) < 1.0


def test_incremental_equals_batch_random_blocks():
    w = synth_walk(
        cadence_ppm=85,
        strides=10,
        walks=3,
        noise_accel=0.05,
        noise_gyro=0.3,
        gyro_bias_dps=(0.2, -0.1, 0.3),
        turns_deg={3: 90.0, 8: 180.0, 20: -90.0},
    )
    block = w.block()
    labels = [Label("walk A", 0.0, 30.0), Label("walk B", 30.0, None)]
    a, ra = run(block, labels=labels)
    rng = np.random.default_rng(7)
    for sizes in (rng.integers(1, 90, 400).tolist(), [1], [37, 1, 200]):
        b, rb = run(block, sizes=sizes, labels=labels)
        assert b.events == a.events
        assert b.stance_phases == a.stance_phases
        assert b.strides == a.strides
        assert b.walks == a.walks
        assert b.poses == a.poses
        for name, (t, v) in a.diagnostics.items():
            np.testing.assert_array_equal(b.diagnostics[name][0], t)
            np.testing.assert_array_equal(b.diagnostics[name][1], v)
        assert rb == ra
    assert [x.label for x in ra.walks] == ["walk A", "walk B", "walk B"]
    assert len(ra.walks) == 3


def test_events_are_final_within_a_bounded_latency():
    w = synth_walk(cadence_ppm=100, strides=8)
    block = w.block()
    engine = ThesisEngine(INFO, None)
    latest = 0
    for i in range(len(block)):
        out = engine.update(block.slice(i, i + 1))
        for e in out.events:
            if e.kind != "mid_stance" and e.sample > 0:  # not the implicit initial stance
                latest = max(latest, i - e.sample)
    # ω + MPD/7 samples of look-ahead (10 + 8), the event's own sample included
    assert 0 < latest <= 19


def test_walks_split_at_baselines_with_positions_continuous():
    w = synth_walk(cadence_ppm=100, strides=6, walks=2)
    _, res = run(w.block())
    assert [x.strides for x in res.walks] == [6, 6]
    assert res.walks[1].start_xy_m == res.walks[0].end_xy_m
    assert res.walks[0].distance_m == pytest.approx(6 * 1.3, abs=0.15)


def test_settings_are_validated_and_reported():
    engine = create_engine("thesis", INFO, {"t1_fast_m2_s4": 2.5, "min_peak_distance_samples": 45})
    s = engine.settings
    assert s["t1_fast_m2_s4"] == 2.5
    assert s["below_t1_lookahead_samples"] == 1 and s["below_t2_lookahead_samples"] == 6
    assert ThesisEngine(INFO).settings["below_t2_lookahead_samples"] == 8
    with pytest.raises(ConfigError, match="unknown thesis setting 'zupt'"):
        ThesisEngine(INFO, {"zupt": 1})
    with pytest.raises(ConfigError, match="must be a number"):
        ThesisEngine(INFO, {"t1_fast_m2_s4": "high"})
    with pytest.raises(ConfigError, match="one of"):
        ThesisEngine(INFO, {"velocity_definition": "fast"})
    with pytest.raises(ConfigError, match="sample rate"):
        ThesisEngine(DeviceInfo(device="x"))
    # the setting gives a rate the input does not have; against the input's own it is refused
    # (it read a 51.2 Hz file at 100 Hz: 187.7 steps/min, without a word)
    assert ThesisEngine(DeviceInfo(device="x"), {"sample_rate_hz": 100}).fs == 100.0
    assert ThesisEngine(INFO, {"sample_rate_hz": INFO.sample_rate_hz}).fs == INFO.sample_rate_hz
    with pytest.raises(ConfigError, match=r"'sample_rate_hz' \(100 Hz\) disagrees with the inp"):
        ThesisEngine(INFO, {"sample_rate_hz": 100})
    with pytest.raises(ConfigError, match=r"must be within 1\.\.5120"):
        ThesisEngine(INFO, {"variance_half_window_samples": 10**8})


def test_missing_gyro_is_a_clear_input_error():
    block = SampleBlock(
        device="right",
        t_s=np.arange(10) / 51.2,
        seq=np.arange(10),
        channels={"accel_wr": np.zeros((10, 3))},
    )
    with pytest.raises(InputError, match="no gyro channel"):
        ThesisEngine(INFO).update(block)


def test_velocity_definitions():
    w = synth_walk(cadence_ppm=100, strides=8)
    _, swing = run(w.block())
    _, stride = run(w.block(), settings={"velocity_definition": "stride"})
    s = stride.strides[3]
    assert s.velocity_mps == pytest.approx(s.length_m / s.duration_s)
    # the foot moves only in swing, so its mean swing speed is well above the gait speed
    assert swing.strides[3].velocity_mps > 1.2 * s.velocity_mps


SIM_SCENARIO = """
sample_rate_hz = 51.2
seed = 3
[sensor]
placement = "ankle"
side = "right"
noise = "shimmer3"
[[segment]]
kind = "stand"
seconds = 10
[[segment]]
kind = "walk"
label = "straight"
cadence_ppm = 85
path = [["straight", 16]]
[[segment]]
kind = "stand"
seconds = 10
"""


def test_simulated_ankle_walk_step_frequency_and_alternation():
    sim = pytest.importorskip("shimmerlive.sim")
    res = sim.simulate(sim.parse_scenario(SIM_SCENARIO))
    truth = res.truth.to_json()
    n = len(res.t_s)
    block = SampleBlock(
        device="right",
        t_s=res.t_s,
        seq=np.arange(n, dtype=np.int64),
        channels={k: res.channels[k] for k in ("accel_ln", "accel_wr", "gyro")},
    )
    out, result = run(block, sizes=[51])
    kinds = [e.kind for e in out.events if e.kind != "mid_stance"]
    assert all(a != b for a, b in itertools.pairwise(kinds))
    assert len(result.walks) == 1
    strides = truth["strides"][1:-1]  # not the strides leaving or entering standing
    true_ppm = 120.0 / np.mean([s["end_s"] - s["start_s"] for s in strides])
    assert result.walks[0].step_frequency_ppm == pytest.approx(true_ppm, abs=1.0)
    # every detected stance phase lies in a true one (the seed's detector misses some,
    # it does not invent them)
    true_st = [(s["start_s"], s["end_s"]) for s in truth["stance_phases"]]
    for ph in result.stance_phases:
        mid = 0.5 * (ph.start_s + ph.end_s)
        assert any(a <= mid <= b for a, b in true_st)
    assert len(result.stance_phases) >= 0.75 * len(true_st)


def test_lost_samples_nonfinite_readings_and_end_of_input():
    w = synth_walk(cadence_ppm=100, strides=6)
    block = w.block()
    n = len(block)
    acc = block.channels["accel_wr"].copy()
    acc[500:503] = np.nan
    seq = np.arange(n, dtype=np.int64)
    seq[1000:] += 5  # five samples lost on the link
    gappy = SampleBlock(
        device="right",
        t_s=block.t_s,
        seq=seq,
        channels={"accel_wr": acc, "gyro": block.channels["gyro"]},
    )
    engine = ThesisEngine(INFO)
    assert engine.update(gappy.slice(0, 0)).events == []
    out = engine.update(gappy)
    out.extend(engine.finish())
    res = engine.result()
    assert res.lost_samples == 5
    assert all(math.isfinite(s.length_m) for s in res.strides)
    assert len(res.strides) == 6
    assert engine.finish().strides == []  # a second finish adds nothing
    with pytest.raises(InputError, match="after the end of input"):
        engine.update(gappy.slice(0, 10))


def test_quaternion_orientation_variant_removes_the_euler_drift():
    sim = pytest.importorskip("shimmerlive.sim")
    res = sim.simulate(sim.parse_scenario(SIM_SCENARIO))
    truth = res.truth.to_json()
    n = len(res.t_s)
    block = SampleBlock(
        device="right",
        t_s=res.t_s,
        seq=np.arange(n, dtype=np.int64),
        channels={k: res.channels[k] for k in ("accel_wr", "gyro")},
    )
    true_len = np.median([s["length_m"] for s in truth["strides"][1:-1]])

    def median_error(settings):
        out, result = run(block, sizes=[51], settings=settings)
        lengths = np.array([s.length_m for s in result.strides[1:-1]])
        return float(np.median(np.abs(lengths - true_len))), out, result

    euler, _, _ = median_error(None)
    quat, out, result = median_error({"orientation": "quaternion"})
    # body rates integrated as Euler angles drift on a shank rotating about three axes
    assert quat < 0.25 < euler
    again, again_res = run(block, sizes=[7, 100, 1], settings={"orientation": "quaternion"})
    assert again.poses == out.poses and again_res == result


def test_reported_settings_round_trip():
    engine = ThesisEngine(INFO, {"t1_fast_m2_s4": 2.5})
    again = ThesisEngine(INFO, dict(engine.settings))
    assert again.settings == engine.settings


def test_simulated_thesis_protocol_nine_walks_at_their_cadences():
    sim = pytest.importorskip("shimmerlive.sim")
    res = sim.simulate(sim.load_scenario("thesis"), seed=1)
    truth = res.truth.to_json()
    n = len(res.t_s)
    block = SampleBlock(
        device="right",
        t_s=res.t_s,
        seq=np.arange(n, dtype=np.int64),
        channels={k: res.channels[k] for k in ("accel_ln", "accel_wr", "gyro")},
    )
    labels = [Label(w["label"], w["start_s"], w["end_s"]) for w in truth["walks"]]
    out, result = run(block, sizes=[256], labels=labels)
    kinds = [e.kind for e in out.events if e.kind != "mid_stance"]
    assert all(a != b for a, b in itertools.pairwise(kinds))
    assert [w.label for w in result.walks] == [w["label"] for w in truth["walks"]]
    for est, tw in zip(result.walks, truth["walks"], strict=True):
        # regression bound: a missed stance in a walk lowers the estimate by 2-4 ppm
        assert abs(est.step_frequency_ppm - tw["target_ppm"]) < 8.0


@pytest.mark.parametrize("rate", [102.4, 204.8])
def test_a_standing_baseline_longer_than_the_buffer_keeps_its_start_time(rate):
    """Above 51.2 Hz a 5 s baseline holds more samples than the preset keeps buffered: the
    walk's close read the baseline's first sample after the trim had dropped it (RuntimeError
    "no longer buffered"; before that, an IndexError or another row's time)."""
    from shimmerlive import sim

    res = sim.simulate(sim.load_scenario("demo"), seed=1, rate_hz=rate)
    info = DeviceInfo(device="right", placement="ankle", sample_rate_hz=res.sample_rate_hz)
    eng = create_engine("thesis", info)
    n = len(res.t_s)
    for a in range(0, n, 64):
        b = min(n, a + 64)
        eng.update(
            SampleBlock(
                "right",
                res.t_s[a:b],
                np.arange(a, b),
                {"accel_ln": res.channels["accel_ln"][a:b], "gyro": res.channels["gyro"][a:b]},
            )
        )
    eng.finish()
    result = eng.result()
    assert result.walks and all(0.0 <= w.start_s < w.end_s <= res.t_s[-1] for w in result.walks)
