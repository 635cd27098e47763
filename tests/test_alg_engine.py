"""The default engine on synthetic walks with known truth, and its input handling."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from shimmerlive.algorithms import create_engine
from shimmerlive.algorithms.base import DeviceResult
from shimmerlive.algorithms.engine import DefaultEngine, DefaultSettings
from shimmerlive.errors import ConfigError, InputError
from shimmerlive.records import DeviceInfo, Label, SampleBlock
from shimmerlive.sim import parse_scenario, simulate

G = 9.80665


def _rot(axis: str, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def synth_walk(
    fs: float,
    *,
    strides: int = 12,
    stride_s: float = 1.1,
    swing_frac: float = 0.4,
    length_m: float = 1.3,
    clearance_m: float = 0.12,
    pitch_deg: float = 35.0,
    stand_s: float = 8.0,
    walks: int = 1,
    mount_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0),
    gyro_bias_dps: tuple[float, float, float] = (0.3, -0.2, 0.25),
    noise: bool = True,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """A foot walking along +x: still stances, swings with a smooth forward displacement,
    lift and a sagittal rotation; standing baselines of ``stand_s`` around each walk.

    Returns ``t_s, accel (m/s²), gyro (deg/s)`` in the sensor frame and the truth.
    """
    rng = np.random.default_rng(seed)
    n_stride = round(stride_s * fs)
    n_swing = round(swing_frac * stride_s * fs)
    n_stand = round(stand_s * fs)
    pieces_x, pieces_z, pieces_th = [], [], []
    x0 = 0.0
    for _ in range(walks):
        pieces_x.append(np.full(n_stand, x0))
        pieces_z.append(np.zeros(n_stand))
        pieces_th.append(np.zeros(n_stand))
        for _k in range(strides):
            n_st = n_stride - n_swing
            tau = np.arange(n_swing) / n_swing
            pieces_x.append(np.full(n_st, x0))
            pieces_z.append(np.zeros(n_st))
            pieces_th.append(np.zeros(n_st))
            pieces_x.append(x0 + length_m * (tau - np.sin(2 * np.pi * tau) / (2 * np.pi)))
            pieces_z.append(clearance_m * 0.5 * (1 - np.cos(2 * np.pi * tau)))
            pieces_th.append(-math.radians(pitch_deg) * np.sin(2 * np.pi * tau))  # toe down, up
            x0 += length_m
    pieces_x.append(np.full(n_stand, x0))
    pieces_z.append(np.zeros(n_stand))
    pieces_th.append(np.zeros(n_stand))
    x = np.concatenate(pieces_x)
    z = np.concatenate(pieces_z)
    th = np.concatenate(pieces_th)
    n = len(x)
    dt = 1.0 / fs
    t = np.arange(n) * dt
    # derivatives by central differences of the analytic samples (exact enough at these rates)
    ax = np.gradient(np.gradient(x, dt), dt)
    az = np.gradient(np.gradient(z, dt), dt)
    thd = np.gradient(th, dt)
    M = _rot("z", math.radians(mount_rpy_deg[2])) @ _rot("y", math.radians(mount_rpy_deg[1]))
    M = M @ _rot("x", math.radians(mount_rpy_deg[0]))
    acc = np.empty((n, 3))
    gyr = np.empty((n, 3))
    for i in range(n):
        Rb = _rot("y", -th[i])  # body (foot) to navigation: toe-up pitch is negative about y
        f_n = np.array([ax[i], 0.0, az[i] + G])
        acc[i] = M.T @ (Rb.T @ f_n)
        gyr[i] = M.T @ np.array([0.0, -math.degrees(thd[i]), 0.0])
    gyr += np.asarray(gyro_bias_dps)
    if noise:
        acc += rng.normal(0, 0.02, acc.shape)
        gyr += rng.normal(0, 0.1, gyr.shape)
    truth = {"strides": strides * walks, "length_m": length_m, "stride_s": n_stride / fs}
    return t, acc, gyr, truth


def run_engine(
    t: np.ndarray,
    acc: np.ndarray,
    gyr: np.ndarray,
    fs: float,
    *,
    edges: list[int] | None = None,
    settings: dict | None = None,
    channel: str = "accel_wr",
    extra: dict | None = None,
    placement: str = "foot",
    labels: list[Label] = (),  # type: ignore[assignment]
) -> tuple[DeviceResult, list]:
    eng = DefaultEngine(DeviceInfo(device="r", placement=placement, sample_rate_hz=fs), settings)
    for lab in labels:
        eng.add_label(lab)
    n = len(t)
    edges = [0, n] if edges is None else edges
    outs = []
    for a, b in itertools.pairwise(edges):
        ch = {channel: acc[a:b], "gyro": gyr[a:b]}
        if extra:
            ch.update({k: v[a:b] for k, v in extra.items()})
        outs.append(eng.update(SampleBlock("r", t[a:b], np.arange(a, b), ch)))
    outs.append(eng.finish())
    return eng.result(), outs


@pytest.mark.parametrize("fs", [51.2, 204.8])
def test_synthetic_foot_walk_strides_and_walk(fs: float) -> None:
    t, acc, gyr, truth = synth_walk(fs, mount_rpy_deg=(20.0, -70.0, 40.0))
    res, _ = run_engine(t, acc, gyr, fs)
    walking = [s for s in res.strides if s.length_m > 0.3]
    # the first stride leaves the baseline, the last arrives at it: all strides found
    assert len(walking) == truth["strides"]
    err = np.array([s.length_m for s in walking]) - truth["length_m"]
    assert np.abs(err).mean() < 0.03
    assert len(res.walks) == 1
    w = res.walks[0]
    assert w.label == "walk 1"
    assert w.step_frequency_ppm == pytest.approx(120.0 / truth["stride_s"], abs=0.5)
    assert w.distance_m == pytest.approx(truth["strides"] * truth["length_m"], rel=0.03)
    # straight walking: no turning, heading constant
    assert max(abs(s.turning_angle_deg) for s in walking) < 3.0
    assert np.ptp([s.heading_deg for s in walking]) < 5.0
    clear = np.array([s.foot_clearance_m for s in walking])
    assert np.all((clear > 0.06) & (clear < 0.2))
    for prev, s in itertools.pairwise(walking[:-1]):
        assert s.terminal_contact_s < s.initial_contact_s
        assert 0.2 < s.swing_time_s < 0.8
        # stance: this stride's terminal contact minus the previous one's initial contact
        assert s.stance_time_s == pytest.approx(s.terminal_contact_s - prev.initial_contact_s)
    assert res.trajectory_xy_m[0][1:] == (0.0, 0.0)
    assert len(res.trajectory_xy_m) == len(res.strides) + 1


@pytest.mark.parametrize(
    ("fs", "baseline_s"), [(51.2, 5.0), (60.0147, 5.0), (51.2, 6.0), (199.8, 5.0)]
)
def test_two_walks_split_at_baseline_and_labelled(fs: float, baseline_s: float) -> None:
    """Also at rates where baseline_min_s × rate is not a whole number of samples: rounded to
    the nearest, the baseline was a little shorter than baseline_min_s, the walk splitter
    refused it, and a whole session came out as one walk (60.01 Hz, 199.8 Hz, 6 s)."""
    t, acc, gyr, truth = synth_walk(fs, walks=2, strides=6, stand_s=7.0)
    labels = [Label("first", 0.0, 20.0), Label("second", 20.0, None)]
    settings = {"baseline_min_s": baseline_s}
    res, _ = run_engine(t, acc, gyr, fs, labels=labels, settings=settings)
    assert [w.label for w in res.walks] == ["first", "second"]
    assert [w.index for w in res.walks] == [0, 1]
    for w in res.walks:
        assert w.strides in (6, 7)
        assert w.step_frequency_ppm == pytest.approx(120.0 / truth["stride_s"], abs=1.0)
    assert {s.walk for s in res.strides} == {0, 1}


@pytest.mark.parametrize("scale", [1 / 57.29578, 57.29578])
def test_a_gyro_in_the_wrong_unit_is_an_input_error(scale: float) -> None:
    """rad/s read as deg/s peaks below 20 deg/s; deg/s read as rad/s peaks near 40 000 deg/s
    and gave "valid" walks of 300-500 m strides."""
    fs = 102.4
    t, acc, gyr, _ = synth_walk(fs, strides=8)
    hint = "--gyro-unit rad/s" if scale < 1 else "--gyro-unit deg/s"
    with pytest.raises(InputError, match=hint):
        run_engine(t, acc, gyr * scale, fs)


def test_incremental_equals_batch() -> None:
    fs = 102.4
    t, acc, gyr, _ = synth_walk(fs, strides=6, stand_s=6.0, seed=3)
    rng = np.random.default_rng(7)
    n = len(t)
    edges = [0]
    while edges[-1] < n:
        step = 1 if len(edges) < 40 else int(rng.integers(1, 300))
        edges.append(min(n, edges[-1] + step))
    one, outs1 = run_engine(t, acc, gyr, fs)
    many, outs2 = run_engine(t, acc, gyr, fs, edges=edges)
    assert one.strides and one.strides == many.strides
    assert one.walks == many.walks
    assert one.stance_phases == many.stance_phases
    assert one.trajectory_xy_m == many.trajectory_xy_m
    ev1 = [e for o in outs1 for e in o.events]
    ev2 = [e for o in outs2 for e in o.events]
    assert ev1 == ev2
    p1 = [p for o in outs1 for p in o.poses]
    p2 = [p for o in outs2 for p in o.poses]
    assert p1 == p2
    d1 = np.concatenate([o.diagnostics["steps/shoe"][1] for o in outs1 if o.diagnostics])
    d2 = np.concatenate([o.diagnostics["steps/shoe"][1] for o in outs2 if o.diagnostics])
    assert np.array_equal(d1, d2)
    assert len(d1) == n


def test_blocks_equal_one_block_when_standing_outlasts_the_buffer() -> None:
    """Standing longer than the buffer's trimming step (8192 samples, 40 s at 204.8 Hz): the
    long stance's first samples leave the buffer before it closes, and its start time (the
    stance phase, the baseline, the walk's start) must not depend on the block sizes."""
    fs = 204.8
    t, acc, gyr, _ = synth_walk(fs, strides=4, stand_s=50.0, seed=5)
    n = len(t)
    one, _ = run_engine(t, acc, gyr, fs)
    blocks, _ = run_engine(t, acc, gyr, fs, edges=[*range(0, n, 205), n])
    assert one.stance_phases[0].start_s < 0.5
    assert one.stance_phases == blocks.stance_phases
    assert one.walks == blocks.walks
    assert one.strides == blocks.strides


def test_low_noise_channel_clipping_falls_back_to_wide_range() -> None:
    fs = 51.2
    t, acc, gyr, _ = synth_walk(fs, strides=6, pitch_deg=60.0, length_m=1.5, noise=False)
    assert np.abs(acc).max() > 19.6  # the swing exceeds ±2 g
    ln = np.clip(acc, -19.6, 19.6)
    ref, _ = run_engine(t, acc, gyr, fs, channel="accel_wr")
    both, _ = run_engine(t, ln, gyr, fs, channel="accel_ln", extra={"accel_wr": acc})
    clipped_only, _ = run_engine(t, ln, gyr, fs, channel="accel_ln")
    assert both.strides == ref.strides
    l_ref = np.mean([s.length_m for s in ref.strides if s.length_m > 0.3])
    l_clip = np.mean([s.length_m for s in clipped_only.strides if s.length_m > 0.3])
    assert abs(l_ref - 1.5) < 0.05
    assert abs(l_clip - 1.5) > abs(l_ref - 1.5)  # clipping would have hurt


def test_accel_in_g_is_reported_as_unit_problem() -> None:
    fs = 51.2
    t, acc, gyr, _ = synth_walk(fs, strides=3)
    with pytest.raises(InputError, match="looks like g"):
        run_engine(t, acc / G, gyr, fs)
    # m/s² read with --acc-unit mg: it said "reads zero (channel disabled or uncalibrated?)"
    with pytest.raises(InputError, match=r"m/s² read as mg \(drop --acc-unit mg\)"):
        run_engine(t, acc * G / 1000, gyr, fs)
    # g read with --acc-unit mg, and mg read as m/s²: "reads zero", and no hint at all
    with pytest.raises(InputError, match=r"is 0.00981 m/s².*g read as mg \(use --acc-unit g\)"):
        run_engine(t, acc / G * G / 1000, gyr, fs)
    with pytest.raises(InputError, match=r"looks like mg, not m/s² \(use --acc-unit mg\)"):
        run_engine(t, acc / G * 1000, gyr, fs)


def test_a_first_contact_not_at_rest_waits_for_a_stance_that_is(caplog) -> None:
    """A file that starts while moving: its first contact's mean acceleration (1.6 g) was
    "acceleration at rest", exit 3 with no fix. No unit mix-up explains it, so the filter
    starts at the first stance that is at rest; with none at all the end says so. Standing,
    the same mean is the units' or the calibration's fault: an error still (a walking contact
    taken instead had made 1.6 m strides of 1.25 m ones, valid)."""
    fs = 51.2
    t, acc, gyr, truth = synth_walk(fs, strides=8, stand_s=0.0)  # it starts in a stance
    jolted = acc.copy()
    jolted[t < 0.5] += [0.0, 0.0, 6.0]  # that first contact: 1.6 g
    with caplog.at_level("WARNING"):
        res, _ = run_engine(t, jolted, gyr, fs)
    assert any("is not at rest (its mean acceleration is 15." in r.message for r in caplog.records)
    walking = [s for s in res.strides if s.length_m > 0.3]
    assert len(walking) >= 6 and walking[0].start_s > 0.5  # from the next stance on
    assert np.mean([abs(s.length_m - truth["length_m"]) for s in walking]) < 0.05
    with pytest.raises(InputError, match=r"no stance at rest: the mean acceleration of each"):
        run_engine(t, acc * 1.6, gyr, fs)
    t2, acc2, gyr2, _ = synth_walk(fs, strides=4)  # standing first
    with pytest.raises(InputError, match=r"acceleration while standing is 15.\d m/s².*units"):
        run_engine(t2, acc2 * 1.6, gyr2, fs)


@pytest.mark.parametrize(
    ("source_format", "fix"),
    [("csv", "name its columns with --csv-acc and --csv-gyro"),
     ("shimmer-sd", "the unit recorded without them: enable both on the unit and record again"),
     ("consensys", "the unit recorded without them")],
)  # fmt: skip
def test_a_missing_gyroscope_s_fix_fits_the_input(source_format, fix) -> None:
    """An SD-card log or a Consensys export without a gyroscope was told to name its columns
    with --csv-acc and --csv-gyro, options of the generic CSV reader only."""
    t, acc, _, _ = synth_walk(51.2, strides=3)
    info = DeviceInfo(device="r", sample_rate_hz=51.2, extra={"source_format": source_format})
    eng = DefaultEngine(info)
    with pytest.raises(InputError, match="needs a gyroscope") as err:
        eng.update(SampleBlock("r", t, np.arange(len(t)), {"accel_ln": acc}))
    assert fix in str(err.value)


def test_gyro_in_rad_per_s_is_reported() -> None:
    fs = 51.2
    t, acc, gyr, _ = synth_walk(fs, strides=5, gyro_bias_dps=(0, 0, 0))
    with pytest.raises(InputError, match="rad/s"):
        run_engine(t, acc, np.radians(gyr), fs)


def test_missing_channels_are_an_input_error() -> None:
    eng = DefaultEngine(DeviceInfo(device="r", sample_rate_hz=51.2), None)
    block = SampleBlock("r", np.arange(3) / 51.2, np.arange(3), {"gyro": np.zeros((3, 3))})
    with pytest.raises(InputError, match="accelerometer"):
        eng.update(block)


def test_the_heel_strike_model_is_chosen_by_source_and_placement() -> None:
    """A Shimmer3 (a recording, or a CSV with its column names) has its heel strike modelled
    as a point-sampled impact, on the ankle with half the hidden part and no floor; another
    device's CSV not; an explicit setting applies to any source."""
    csv = {"source_format": "csv", "columns": "acc=acc_x,acc_y,acc_z;gyro=gx,gy,gz"}
    shimmer_csv = {"source_format": "csv", "columns": "accel_ln=Accel_LN_X,Accel_LN_Y,Accel_LN_Z"}

    def model(placement: str, extra: dict, settings: dict | None = None) -> tuple:
        info = DeviceInfo(device="r", placement=placement, sample_rate_hz=51.2, extra=extra)
        s = create_engine("default", info, settings).settings
        return s["impact_hidden"], s["impact_curvature"], s["impact_floor_mps"]

    assert model("foot", {}) == (1.0, 0.3, 1.0)
    assert model("foot", shimmer_csv) == (1.0, 0.3, 1.0)
    assert model("foot", csv) == (0.0, 0.0, 0.0)
    assert model("ankle", {}) == (0.5, 0.15, 0.0)  # a softer impact: no floor
    assert model("ankle", csv) == (0.0, 0.0, 0.0)
    assert model("foot", csv, {"impact_hidden": 1}) == (1.0, 0.3, 1.0)  # a point-sampled device
    assert model("foot", {}, {"impact_hidden": 0}) == (0.0, 0.0, 0.0)
    assert model("foot", csv, {"impact_hidden": 0.5, "impact_curvature": 0}) == (0.5, 0.0, 1.0)
    assert model("ankle", {}, {"impact_curvature": 0.2}) == (0.5, 0.2, 0.0)
    assert model("ankle", csv, {"impact_hidden": 1}) == (1.0, 0.15, 0.0)
    assert model("foot", {}, {"impact_floor_mps": 0}) == (1.0, 0.3, 0.0)
    assert model("ankle", {}, {"impact_floor_mps": 0.5}) == (0.5, 0.15, 0.5)


def test_settings_validation_and_registry() -> None:
    with pytest.raises(ConfigError, match="unknown setting"):
        DefaultSettings.from_mapping({"no_such": 1})
    with pytest.raises(ConfigError, match="did you mean 'impact_hidden'"):  # a typo named
        DefaultSettings.from_mapping({"impact_hiden": 1})
    with pytest.raises(ConfigError, match="number"):
        DefaultSettings.from_mapping({"shoe_window_s": "wide"})
    with pytest.raises(ConfigError, match="> 0"):
        DefaultSettings.from_mapping({"shoe_window_s": 0})
    eng = create_engine("default", DeviceInfo(device="r", placement="ankle", sample_rate_hz=51.2))
    assert eng.preset == "default"
    assert eng.settings["zupt_lever_arm_m"] == pytest.approx(0.08)
    eng2 = create_engine(
        "default", DeviceInfo(device="r", sample_rate_hz=51.2), {"level_walking": False}
    )
    assert eng2.settings["level_walking"] is False


def test_sample_rate_from_timestamps_when_unknown() -> None:
    fs = 51.2
    t, acc, gyr, _truth = synth_walk(fs, strides=6)
    known, _ = run_engine(t, acc, gyr, fs)
    eng = DefaultEngine(DeviceInfo(device="r", placement="foot"), None)
    for a in range(0, len(t), 50):
        b = min(len(t), a + 50)
        eng.update(
            SampleBlock("r", t[a:b], np.arange(a, b), {"accel_wr": acc[a:b], "gyro": gyr[a:b]})
        )
    eng.finish()
    inferred = eng.result()
    assert inferred.sample_rate_hz == pytest.approx(fs, rel=1e-6)
    assert [round(s.length_m, 6) for s in inferred.strides] == [
        round(s.length_m, 6) for s in known.strides
    ]


def test_data_gap_breaks_the_stride_and_the_filter_restarts() -> None:
    fs = 51.2
    t, acc, gyr, truth = synth_walk(fs, strides=10, seed=5)
    # drop two seconds in the middle of the walk (a lost link)
    mid = len(t) // 2
    keep = np.r_[0:mid, mid + round(2 * fs) : len(t)]
    eng = DefaultEngine(DeviceInfo(device="r", placement="foot", sample_rate_hz=fs), None)
    eng.update(
        SampleBlock("r", t[keep], keep.astype(np.int64), {"accel_wr": acc[keep], "gyro": gyr[keep]})
    )
    eng.finish()
    res = eng.result()
    assert res.lost_samples == round(2 * fs)
    walking = [s for s in res.strides if s.length_m > 0.3]
    assert max(s.duration_s for s in walking) < 2.0  # no stride spans the gap
    assert np.mean([abs(s.length_m - truth["length_m"]) for s in walking]) < 0.05


def _demo_strides(keep=None, gyro_offset_dps=(0.0, 0.0, 0.0)):
    """The default engine's strides of the simulated `demo` walk (ankle, 51.2 Hz), of the
    samples ``keep`` (a boolean mask over them; default all), with a constant gyro offset."""
    from shimmerlive.sim import load_scenario, simulate

    res = simulate(load_scenario("demo"))
    t = np.asarray(res.t_s)
    keep = np.ones(len(t), bool) if keep is None else keep(t)
    chans = {k: np.asarray(v, dtype=float)[keep] for k, v in res.channels.items()}
    chans["gyro"] = chans["gyro"] + np.asarray(gyro_offset_dps)
    info = DeviceInfo(device="r", sample_rate_hz=res.sample_rate_hz, placement="ankle")
    eng = DefaultEngine(info)
    eng.update(SampleBlock("r", t[keep], np.flatnonzero(keep).astype(np.int64), chans))
    eng.finish()
    return eng.result().strides


def _same_strides(part, whole, after_s):
    """Each stride of ``part`` starting after ``after_s`` against the stride of ``whole`` that
    starts at about the same time (within 0.25 s): the length differences (m) and the worst
    turn difference (deg)."""
    starts = np.array([s.start_s for s in whole])
    pairs = []
    for s in part:
        k = int(np.argmin(np.abs(starts - s.start_s)))
        if s.start_s > after_s and abs(starts[k] - s.start_s) < 0.25:
            pairs.append((s, whole[k]))
    assert len(pairs) >= 12
    dl = np.array([a.length_m - b.length_m for a, b in pairs])
    return dl, max(abs(a.turning_angle_deg - b.turning_angle_deg) for a, b in pairs)


def test_a_gap_that_ends_in_a_turn_leaves_the_strides_after_it_as_they_were():
    """The filter restarted after a gap at the next stance, mid-turn on the ankle: it took
    the shank's 33 deg/s turn in that stance for a gyro bias, and every later stride of the
    walk was 1.6-3 m long with 20-40 deg false turns (the walk still read valid). It keeps its
    biases and heading across a gap now."""
    whole = _demo_strides()
    part = _demo_strides(lambda t: (t <= 20.0) | (t >= 24.5))
    dl, dturn = _same_strides(part, whole, after_s=24.5)
    # the first stride after the gap starts from a new tilt (5.7 cm); the rest as before
    assert abs(dl[0]) < 0.08 and np.abs(dl[1:]).max() < 0.02 and dturn < 1.0


def test_a_file_that_starts_mid_walk_is_not_taken_as_standing():
    """A file cut in a walking stance on the ankle: the first window is steady but turning
    (the shank about the ankle), which is no gyro bias (it gave 1.87 m strides for 1.24)."""
    whole = _demo_strides()
    part = _demo_strides(lambda t: t > 25.6)
    # no standing to learn the biases from: within 7.3 cm of the whole file's strides (mean
    # 1.8 cm), where the turn taken for a bias put them 0.1-2.1 m off
    dl, dturn = _same_strides(part, whole, after_s=25.0)
    assert np.abs(dl).max() < 0.1 and np.abs(dl).mean() < 0.03 and dturn < 2.0


@pytest.mark.parametrize("offset", [(0.0, 0.0, 11.0), (15.0, -10.0, 5.0)])
def test_a_gyro_offset_beyond_ten_deg_s_is_learnt_while_standing(offset):
    """A Shimmer3 gyro on its default calibration may read up to ±20 deg/s at rest: a
    standing start takes any steady rate for the bias (a start that asked for a mean under
    10 deg/s left the bias at zero, and the strides 0.14-0.48 m off and turning 9-16 deg)."""
    whole = _demo_strides()
    shifted = _demo_strides(gyro_offset_dps=offset)
    dl, dturn = _same_strides(shifted, whole, after_s=0.0)
    assert np.abs(dl).max() < 0.05 and dturn < 1.0


def test_nan_samples_are_skipped_like_lost_ones():
    """A sample that is not a number is dropped (with one log warning), never a numpy warning
    or a NaN in the results."""
    from shimmerlive.sim import load_scenario, simulate

    res = simulate(load_scenario("demo"), seed=2)
    n = len(res.t_s)
    chans = {k: np.array(v, dtype=float) for k, v in res.channels.items()}
    bad = np.arange(1000, n, 97)
    chans["gyro"][bad, 1] = np.nan
    info = DeviceInfo(device="r", sample_rate_hz=res.sample_rate_hz, placement="ankle")
    block = SampleBlock("r", np.asarray(res.t_s), np.arange(n, dtype=np.int64), chans)
    eng = DefaultEngine(info)
    eng.update(block)
    eng.finish()
    result = eng.result()
    assert eng.nonfinite_samples == len(bad)
    assert result.strides and all(np.isfinite(s.length_m) for s in result.strides)


def test_trailing_extremes_of_one_block_equal_the_filters() -> None:
    """The per-block threshold window (prefix/suffix extremes) gives exactly the filters'
    values, also while the history is still being filled (±inf padding)."""
    from shimmerlive.algorithms.engine import _trailing_min_max
    from shimmerlive.algorithms.zupt import trailing_max, trailing_min

    rng = np.random.default_rng(5)
    for w in (2, 3, 7, 128):
        for m in range(1, w + 1):
            lo = rng.normal(size=w - 1 + m)
            lo[: int(rng.integers(0, w))] = np.inf
            hi = np.where(np.isinf(lo), -np.inf, lo + 1.0)
            floor, peak = _trailing_min_max(lo, hi, w)
            assert np.array_equal(floor, trailing_min(lo, w))
            assert np.array_equal(peak, trailing_max(hi, w))


def test_trailing_extremes_equal_scipy_filters() -> None:
    """The O(n) trailing min/max (no scipy import) gives scipy's min/max filters' values, with
    ties, ±inf (the history padding) and windows longer or shorter than the input; NaN input
    goes to scipy itself."""
    from scipy.ndimage import maximum_filter1d, minimum_filter1d

    from shimmerlive.algorithms.zupt import trailing_max, trailing_min

    rng = np.random.default_rng(11)
    for trial in range(400):
        w = int(rng.integers(1, 160))
        n = int(rng.integers(w, 700))
        x = np.round(rng.normal(size=n), 1) + 0.05  # ties, no zeros of either sign
        if trial % 4 == 0:
            x[: int(rng.integers(0, n))] = np.inf
        if trial % 5 == 0:
            x[rng.integers(0, n, 3)] = -np.inf
        if trial % 9 == 0:
            x[rng.integers(0, n)] = np.nan
        cut = slice(w // 2, n - (w - 1 - w // 2))
        assert np.array_equal(
            trailing_min(x, w), minimum_filter1d(x, w, mode="nearest")[cut], equal_nan=True
        )
        assert np.array_equal(
            trailing_max(x, w), maximum_filter1d(x, w, mode="nearest")[cut], equal_nan=True
        )
    assert trailing_min(np.ones(3), 5).shape == (0,)


def test_lost_samples_count_gaps_not_repeats_or_reordering() -> None:
    fs = 51.2
    eng = DefaultEngine(DeviceInfo(device="r", sample_rate_hz=fs, placement="foot"))
    t0 = 0.0

    def block(seq: list[int]) -> SampleBlock:
        nonlocal t0
        n = len(seq)
        t = t0 + np.arange(n) / fs
        t0 += n / fs
        acc = np.tile([0.0, 0.0, G], (n, 1))
        return SampleBlock(
            "r", t, np.asarray(seq, dtype=np.int64), {"accel_ln": acc, "gyro": 0 * acc}
        )

    eng.update(block([0, 1, 2, 5, 6]))  # 3, 4 lost
    assert eng.lost_samples == 2
    eng.update(block([9, 10]))  # 7, 8 lost between blocks
    assert eng.lost_samples == 4
    eng.update(block([10, 12, 11, 14]))  # a repeat, 11 late, 13 lost: gaps 1 + 0 + 2
    assert eng.lost_samples == 7
    assert eng.samples == 11


def test_cubic_attitude_blocks_equal_one_block_on_a_turning_foot() -> None:
    """The cubic attitude takes each interval's neighbours from inside its own segment (between
    two stance updates), so any block partition gives the same result; and it does change
    the result against the mean rate (the turns of a simulated foot at 51.2 Hz)."""
    sim = simulate(
        parse_scenario(
            'sample_rate_hz = 51.2\nseed = 3\n[sensor]\nplacement = "foot"\nside = "right"\n'
            'mount_rpy_deg = [0, 0, 30]\nnoise = "shimmer3"\n'
            '[[segment]]\nkind = "stand"\nseconds = 6\n'
            '[[segment]]\nkind = "walk"\ncadence_ppm = 110\n'
            'path = [["straight", 4], ["turn", 90], ["straight", 3], ["turn", -180], '
            '["straight", 3]]\n'
            '[[segment]]\nkind = "stand"\nseconds = 6\n'
        ),
        rate_hz=51.2,
    )
    t, acc, gyr = sim.t_s, sim.channels["accel_wr"], sim.channels["gyro"]
    n = len(t)
    rng = np.random.default_rng(5)
    edges = [0]
    while edges[-1] < n:
        edges.append(min(n, edges[-1] + int(rng.integers(1, 80))))
    one, outs1 = run_engine(t, acc, gyr, 51.2, settings={"attitude_cubic": True})
    many, outs2 = run_engine(t, acc, gyr, 51.2, edges=edges, settings={"attitude_cubic": True})
    assert len(one.strides) > 10
    assert one.strides == many.strides
    assert one.trajectory_xy_m == many.trajectory_xy_m
    assert [p for o in outs1 for p in o.poses] == [p for o in outs2 for p in o.poses]
    mean_rate, _ = run_engine(t, acc, gyr, 51.2, settings={"attitude_cubic": False})
    assert len(mean_rate.strides) == len(one.strides)
    assert mean_rate.trajectory_xy_m != one.trajectory_xy_m


def test_the_stride_leaving_a_standing_is_kept_wherever_its_last_still_update_falls() -> None:
    """A standing gets a still update every ``still_interval_s``; when one fell on the
    standing's last sample, no departure was left to start the next stride, and the walk's
    first stride was lost (the thesis session, seed 3: 2 of 9 walks one stride and 0.8 m
    short). Every start of the walk within one interval of sample positions keeps it."""
    fs = 51.2
    interval = round(2.5 * fs)
    t, acc, gyr, _ = synth_walk(fs, strides=3, stand_s=4.0 + interval / fs, noise=False)
    end = len(t) - round(4.0 * fs)  # 1.5 s of the standing after the walk
    counts = set()
    for k in range(interval):  # the standing before the walk shortened sample by sample
        res, _ = run_engine(t[k:end] - t[k], acc[k:end], gyr[k:end], fs)
        counts.add(len(res.strides))
    assert counts == {3}
