"""Gait events (contacts.py) and gait parameters (gait_params.py): on the real walk's mocap
events, on simulated feet with known truth, and on constructed strides."""

from __future__ import annotations

import csv
import math
from dataclasses import replace

import numpy as np
import pytest

from shimmerlive.algorithms.contacts import ContactParams, find_contacts
from shimmerlive.algorithms.engine import DefaultEngine, DefaultSettings
from shimmerlive.algorithms.gait_params import (
    MIN_VARIABILITY_STRIDES,
    TURN_DEG,
    TWO_UNIT_FIELDS,
    asymmetry,
    on_common_time,
    pitch_deg,
    stance_time_s,
    steady_state,
    stride_shape,
    symmetry_index,
    two_unit_parameters,
    variability,
)
from shimmerlive.algorithms.ins import quat_to_matrix
from shimmerlive.errors import ConfigError
from shimmerlive.records import DeviceInfo, SampleBlock, Stride
from shimmerlive.sim import parse_scenario, simulate
from tests.paths import GAITMAP_DIR

RATE = 102.4

SCENARIO = """
sample_rate_hz = {rate}
seed = 4
[sensor]
placement = "{placement}"
side = "{side}"
mount_rpy_deg = [5, -10, 30]
noise = "shimmer3"
[[segment]]
kind = "stand"
seconds = 4
[[segment]]
kind = "walk"
cadence_ppm = 100
path = [["straight", 30]]
[[segment]]
kind = "stand"
seconds = 4
"""


def _run(info: DeviceInfo, t: np.ndarray, channels: dict[str, np.ndarray]) -> list[Stride]:
    eng = DefaultEngine(info, None)
    for a in range(0, len(t), 100):
        b = min(len(t), a + 100)
        eng.update(
            SampleBlock(
                info.device, t[a:b], np.arange(a, b), {k: v[a:b] for k, v in channels.items()}
            )
        )
    eng.finish()
    return eng.result().strides


def _simulated(placement: str, side: str = "right", scale: float = 1.0):
    res = simulate(parse_scenario(SCENARIO.format(rate=RATE, placement=placement, side=side)))
    info = DeviceInfo(side, placement=placement, side=side, sample_rate_hz=RATE)
    channels = {k: res.channels[k] for k in ("accel_ln", "accel_wr", "gyro")}
    return res, _run(info, res.t_s * scale, channels)


# --- contacts ------------------------------------------------------------------------------------


@pytest.mark.parametrize("placement", ["foot", "ankle"])
def test_contacts_match_simulated_stance_phases(placement: str) -> None:
    res, strides = _simulated(placement)
    starts = np.array([p.start_s for p in res.truth.stance_phases])
    ends = np.array([p.end_s for p in res.truth.stance_phases])
    ic_err, tc_err = [], []
    for s in strides[1:-1]:
        ic_err.append(s.initial_contact_s - starts[np.argmin(np.abs(starts - s.initial_contact_s))])
        tc_err.append(s.terminal_contact_s - ends[np.argmin(np.abs(ends - s.terminal_contact_s))])
    ic, tc = np.array(ic_err), np.array(tc_err)
    assert len(ic) >= 20
    # regression bounds a little looser than the benchmark's targets (10 ms bias, 15 ms MAE)
    for e in (ic, tc):
        assert abs(e.mean()) < 0.012
        assert np.abs(e).mean() < 0.016


def test_contacts_match_mocap_on_the_real_walk() -> None:
    if not (GAITMAP_DIR / "imu_sample.csv").exists():
        pytest.skip("no gaitmap data")
    raw = np.loadtxt(GAITMAP_DIR / "imu_sample.csv", delimiter=",", skiprows=2)
    fs = 204.8
    t = np.arange(len(raw)) / fs
    info = DeviceInfo("right", placement="foot", sample_rate_hz=fs)
    strides = _run(info, t, {"accel_wr": raw[:, [2, 4, 6]], "gyro": raw[:, [8, 10, 12]]})
    with (GAITMAP_DIR / "stride_events_sample.csv").open() as f:
        ref = [r for r in csv.DictReader(f) if r["foot"] == "right"]
    ic_ref = np.array([float(r["ic"]) for r in ref]) / fs
    tc_ref = np.array([float(r["tc"]) for r in ref]) / fs
    ic = np.array([s.initial_contact_s for s in strides if math.isfinite(s.initial_contact_s)])
    tc = np.array([s.terminal_contact_s for s in strides if math.isfinite(s.terminal_contact_s)])
    ic_err = np.array([x - ic_ref[np.argmin(np.abs(ic_ref - x))] for x in ic])
    tc_err = np.array([x - tc_ref[np.argmin(np.abs(tc_ref - x))] for x in tc])
    ic_err, tc_err = ic_err[np.abs(ic_err) < 0.1], tc_err[np.abs(tc_err) < 0.1]
    assert len(ic_err) >= 26 and len(tc_err) >= 26
    for e in (ic_err, tc_err):
        assert abs(e.mean()) < 0.01
        assert np.abs(e).mean() < 0.012


def test_contacts_need_a_swing_and_enough_samples() -> None:
    t = np.linspace(0.0, 1.0, 100)
    still = np.zeros(100)
    c = find_contacts(t, still + 10.0, None, ContactParams())
    assert math.isnan(c.initial_s) and math.isnan(c.terminal_s)
    c = find_contacts(t[:3], still[:3], None, ContactParams())
    assert math.isnan(c.initial_s)
    # a gyroscope-only stride (no acceleration): the rate's own instants
    w = -300.0 * np.exp(-(((t - 0.3) / 0.03) ** 2)) + 400.0 * np.exp(-(((t - 0.6) / 0.08) ** 2))
    w -= 200.0 * np.exp(-(((t - 0.85) / 0.03) ** 2))
    c = find_contacts(t, w, None, ContactParams())
    assert c.terminal_s == pytest.approx(0.3, abs=0.005)
    assert 0.6 < c.initial_s < 0.85
    assert w[np.searchsorted(t, c.initial_s)] <= 0.0 <= w[np.searchsorted(t, c.initial_s) - 1]


def test_contacts_that_leave_no_real_swing_are_dropped() -> None:
    """Toe-off found just before the heel strike (a late rate peak, as in a turn): a swing of a
    few tens of ms is no walking step, so the stride gets no contacts rather than wrong ones."""
    t = np.linspace(0.0, 1.0, 200)
    # toe-down dip, then the swing peak and the heel-strike dip only 60 ms later
    w = _bump(t, 0.78, 0.01, -300.0) + _bump(t, 0.8, 0.01, 400.0) + _bump(t, 0.84, 0.01, -150.0)
    c = find_contacts(t, w, None, ContactParams())
    assert math.isnan(c.initial_s) and math.isnan(c.terminal_s)
    longer = find_contacts(t, w, None, ContactParams(min_swing_s=0.02))  # the rule, not the data
    assert 0.0 < longer.initial_s - longer.terminal_s < 0.1


def _bump(t: np.ndarray, at: float, width: float, height: float) -> np.ndarray:
    return height * np.exp(-(((t - at) / width) ** 2))


@pytest.mark.parametrize("frac", [0.05, 0.3, 0.5, 0.7, 0.95])
def test_foot_terminal_contact_is_found_inside_the_sampling_interval(frac: float) -> None:
    # a point-sampled foot stride at 51.2 Hz whose jerk jumps (the floor's push vanishes) at a
    # known instant a fraction ``frac`` into a sampling interval; before the jump the acceleration
    # changes slowly, after it fast (jerk 2000 m/s³ falling to zero over 0.3 s)
    fs = 51.2
    t = np.arange(0, round(1.2 * fs)) / fs
    w = _bump(t, 0.3, 0.04, -300.0) + _bump(t, 0.6, 0.09, 400.0) + _bump(t, 0.9, 0.03, -150.0)
    tau = t[16] + frac / fs  # just after the toe-down peak of the rate (t = 0.3)
    s = np.clip(t - tau, 0.0, 0.3)
    acc = np.zeros((len(t), 3))
    acc[:, 0] = 200.0 * (t - 0.3) + 5.0 * np.sin(7.0 * t)
    acc[:, 2] = 9.81 + 2000.0 * (s - s * s / 0.6)
    params = ContactParams()
    c = find_contacts(t, w, acc, params)
    # on a flat jump the crossing of level L lies 2√L − 1.5 … 1.5 − 2√(1 − L) samples after it
    # (0.11 … 0.32 at L = 0.65; the jerk's fall after the jump moves it by a few hundredths);
    # the largest sampled jerk lies about a sample late
    level = params.tc_rise_level
    late = (c.terminal_s - tau) * fs
    assert 2.0 * math.sqrt(level) - 1.5 - 0.05 < late < 1.5 - 2.0 * math.sqrt(1.0 - level) + 0.05


def test_the_rise_level_is_a_share_of_the_rise() -> None:
    assert DefaultSettings.from_mapping({"event_tc_rise_level": 0.5}).event_tc_rise_level == 0.5
    for bad in (0.0, 1.5):
        with pytest.raises(ConfigError, match="event_tc_rise_level"):
            DefaultSettings.from_mapping({"event_tc_rise_level": bad})


def test_ankle_initial_contact_is_the_impact_onset_not_its_end() -> None:
    # a shank stride at 204.8 Hz: the heel-strike impact builds up from a known instant over
    # 25 ms (jerk largest at the onset), then ends more sharply (the larger jerk, but with the
    # acceleration's magnitude falling)
    fs = 204.8
    t = np.arange(0, round(1.2 * fs)) / fs
    w = _bump(t, 0.25, 0.03, -150.0) + _bump(t, 0.5, 0.08, 300.0) + _bump(t, 0.76, 0.03, -150.0)
    ic = 0.7513
    s = t - ic
    rise = np.clip(s / 0.025, 0.0, 1.0)
    fall = np.clip((s - 0.025) / 0.006, 0.0, 1.0)
    acc = np.zeros((len(t), 3))
    acc[:, 2] = 9.81 + 50.0 * (1.0 - (1.0 - rise) ** 2) * (1.0 - fall)
    c = find_contacts(t, w, acc, ContactParams(placement="ankle"))
    assert abs(c.initial_s - ic) < 1.0 / fs


# --- per stride ----------------------------------------------------------------------------------


def _rot_y(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def _quat(rot: np.ndarray) -> np.ndarray:
    from shimmerlive.sim.rotation import quat_from_matrix

    return np.asarray(quat_from_matrix(rot[None]))[0]


def test_pitch_is_toe_up_positive_and_mounting_independent() -> None:
    mount = _rot_y(30.0) @ np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])  # any mounting
    flat = mount
    # walking along +x: a toe-up rotation is about −y (nav frame), i.e. R_y(−θ)
    for theta in (-60.0, 25.0):
        tilted = _rot_y(-theta) @ mount
        assert float(pitch_deg(tilted, flat, 0.0)) == pytest.approx(theta, abs=1e-9)


def test_stride_shape_pitch_at_contacts_and_lateral_deviation() -> None:
    t = np.linspace(0.0, 1.0, 101)
    pitch = np.interp(t, [0.0, 0.3, 0.7, 1.0], [0.0, -60.0, 20.0, 0.0])
    quats = np.array([_quat(_rot_y(-p)) for p in pitch])
    assert np.allclose(quat_to_matrix(quats)[10], _rot_y(-pitch[10]))
    pos = np.column_stack([1.3 * t, 0.04 * np.sin(np.pi * t), 0.1 * np.sin(np.pi * t)])
    shape = stride_shape(t, quats, pos, 0.0, 0.7, 0.3)
    assert shape.tc_angle_deg == pytest.approx(-60.0, abs=1e-6)
    assert shape.ic_angle_deg == pytest.approx(20.0, abs=1e-6)
    assert shape.lateral_deviation_m == pytest.approx(0.04, abs=1e-4)  # to the left: positive
    pos[:, 1] *= -1
    assert stride_shape(t, quats, pos, 0.0, 0.7, 0.3).lateral_deviation_m < 0
    assert math.isnan(stride_shape(t, quats, pos, 0.0, math.nan, 0.3).ic_angle_deg)


def test_engine_fills_pitch_and_lift_on_the_simulated_foot() -> None:
    _, strides = _simulated("foot")
    walking = strides[1:-1]
    ic = np.array([s.ic_angle_deg for s in walking])
    tc = np.array([s.tc_angle_deg for s in walking])
    lift = np.array([s.max_sensor_lift_m for s in walking])
    # the simulated foot lands about 24° toe up and leaves about 60° toe down at 1.3 m strides
    assert np.all((ic > 10) & (ic < 35)) and np.all((tc < -35) & (tc > -75))
    assert np.all((lift > 0.05) & (lift < 0.25))
    assert all(abs(s.lateral_deviation_m) < 0.1 for s in walking)


def test_stance_time_is_terminal_contact_minus_previous_initial_contact() -> None:
    assert stance_time_s(1.0, 1.7, 1.3, 1.2) == pytest.approx(0.7)
    # unknown (after standing) or implausible previous contact: unknown
    assert math.isnan(stance_time_s(math.nan, 1.7, 1.3, 1.2))
    assert math.isnan(stance_time_s(0.0, 1.7, 1.3, 1.2))  # a stance too early
    assert math.isnan(stance_time_s(1.4, 1.7, 1.3, 1.2))  # after the stride's start


# --- per walk ------------------------------------------------------------------------------------


def _stride(i: int, t0: float, dur: float, length: float, turn: float = 0.0, **kw) -> Stride:
    return Stride(
        device="d",
        index=i,
        walk=0,
        start_s=t0,
        end_s=t0 + dur,
        length_m=length,
        velocity_mps=length / dur,
        heading_deg=0.0,
        position_xy_m=(0.0, 0.0),
        turning_angle_deg=turn,
        **kw,
    )


def _walk(durations: list[float], lengths: list[float], turns: list[float] | None = None):
    t, out = 0.0, []
    for i, (d, length) in enumerate(zip(durations, lengths, strict=True)):
        out.append(_stride(i, t, d, length, (turns or [0.0] * len(durations))[i]))
        t += d
    return out


def test_steady_state_leaves_out_the_walk_ends_and_turns() -> None:
    n = 20
    turns = [0.0] * n
    turns[8] = TURN_DEG + 5
    turns[9] = -(TURN_DEG + 5)
    turns[10] = TURN_DEG - 1  # not a turn stride
    strides = _walk([1.0] * n, [1.2] * n, turns)
    keep, left_out = steady_state(strides)
    assert left_out == {
        "walk_ends": 4, "turns": 2, "incomplete": 0, "no_swing": 0, "not_walking": 0
    }  # fmt: skip
    assert [s.index for s in keep] == [i for i in range(2, 18) if i not in (8, 9)]


def test_steady_state_leaves_out_a_stride_without_a_swing() -> None:
    """A pivot inside one stance (a real walk: 0.26 s, 1.5 cm, no contact) is no step; a
    short stride with its contacts is a step, but no walking stride (below)."""
    import dataclasses

    strides = _walk([1.0] * 12, [1.2] * 12, None)
    strides[5] = dataclasses.replace(strides[5], length_m=0.015, initial_contact_s=math.nan,
                                     terminal_contact_s=math.nan)  # fmt: skip
    t6 = strides[6].start_s
    strides[6] = dataclasses.replace(strides[6], length_m=0.03, terminal_contact_s=t6 + 0.4,
                                     initial_contact_s=t6 + 0.8)  # fmt: skip
    keep, left_out = steady_state(strides)
    assert left_out["no_swing"] == 1 and left_out["not_walking"] == 1
    assert 5 not in [s.index for s in keep] and 6 not in [s.index for s in keep]


def test_steady_state_leaves_out_strides_that_are_no_walking_strides() -> None:
    """Real U-turns (IPOL 1-1 and 14-1, left foot) left a 0.57 s, 7 cm "stride" that turned
    0.4° without contacts, a 0.40 s, 9 cm and a 0.74 s, 9 cm one with both: kept, they made
    walk rows of 1.19 ± 0.34 and 1.35 ± 0.42 m. Two strides read as one are no steady-state
    stride either; a slower, quicker or shorter stride within the bounds stays."""
    import dataclasses

    durations = [1.1] * 16
    durations[5], durations[6], durations[9], durations[10] = 0.57, 0.40, 2.0, 0.7
    durations[12] = 0.74
    lengths = [1.3] * 16
    lengths[5], lengths[6], lengths[9], lengths[10] = 0.073, 0.094, 2.6, 0.7
    lengths[12] = 0.091
    strides = _walk(durations, lengths)
    strides[6] = dataclasses.replace(strides[6], initial_contact_s=strides[6].start_s + 0.1,
                                     terminal_contact_s=strides[6].start_s + 0.3)  # fmt: skip
    keep, left_out = steady_state(strides)
    assert left_out["not_walking"] == 4 and left_out["no_swing"] == 0
    assert [s.index for s in keep] == [2, 3, 4, 7, 8, 10, 11, 13]
    assert variability(strides)["reason"].endswith("4 no walking strides)")


def test_variability_values_and_null_with_a_reason() -> None:
    rng = np.random.default_rng(3)
    n = 30
    d = 1.1 + 0.02 * rng.standard_normal(n)
    length = 1.3 + 0.03 * rng.standard_normal(n)
    v = variability(_walk(list(d), list(length)))
    inner = slice(2, n - 2)
    assert v["reason"] is None and v["steady_state_strides"] == n - 4
    assert v["stride_time_sd_s"] == pytest.approx(float(np.std(d[inner], ddof=1)))
    assert v["stride_time_cv_percent"] == pytest.approx(
        100 * np.std(d[inner], ddof=1) / np.mean(d[inner])
    )
    assert v["stride_length_sd_m"] == pytest.approx(float(np.std(length[inner], ddof=1)))
    vel = length[inner] / d[inner]
    assert v["velocity_cv_percent"] == pytest.approx(100 * np.std(vel, ddof=1) / np.mean(vel))
    few = variability(_walk([1.0] * (MIN_VARIABILITY_STRIDES + 3), [1.2] * 13))
    assert few["stride_time_sd_s"] is None and few["velocity_cv_percent"] is None
    assert "9 steady-state strides, 10 needed" in few["reason"]


def test_symmetry_index_and_asymmetry() -> None:
    assert symmetry_index(1.0, 1.0) == 0.0
    assert symmetry_index(1.0, 1.1) == pytest.approx(100 * 0.1 / 1.05)
    left = [replace(s, swing_time_s=0.40) for s in _walk([1.0] * 14, [1.2] * 14)]
    right = [replace(s, swing_time_s=0.44) for s in _walk([1.02] * 14, [1.26] * 14)]
    a = asymmetry(left, right)
    assert a["reason"] is None
    assert a["stride_time_si_percent"] == pytest.approx(100 * 0.02 / 1.01)
    assert a["swing_time_si_percent"] == pytest.approx(100 * 0.04 / 0.42)
    assert a["stride_length_si_percent"] == pytest.approx(100 * 0.06 / 1.23)
    short = asymmetry(left[:8], right)
    assert short["swing_time_si_percent"] is None and "4 left" in short["reason"]


# --- two units -----------------------------------------------------------------------------------


def _truth_two_feet(right_phases, shift: float, lo: float, hi: float) -> dict[str, float]:
    """Double support, single support and step times of the right foot's stance phases and the
    same phases ``shift`` later (the left foot), over the cycles between ``lo`` and ``hi``."""
    r = [(p.start_s, p.end_s) for p in right_phases[1:-1]]
    lft = [(a + shift, b + shift) for a, b in r]
    ds, rl, lr, cycles = [], [], [], []
    for k in range(len(r) - 1):
        a, b = r[k]
        if not (lo <= a <= hi):
            continue
        cycles.append(r[k + 1][0] - a)
        # left stance k overlaps right stance k at its end; left stance k−1 at its start
        ds.append(max(0.0, b - lft[k][0]) + (max(0.0, lft[k - 1][1] - a) if k else 0.0))
        rl.append(lft[k][0] - a)
        lr.append(r[k + 1][0] - lft[k][0])
    ss_left = np.mean([r[k + 1][0] - r[k][1] for k in range(len(r) - 1)])
    return {
        "double_support_s": float(np.mean(ds[1:])),
        "step_time_rl_s": float(np.mean(rl)),
        "step_time_lr_s": float(np.mean(lr)),
        "single_support_left_s": float(ss_left),
        "gait_cycle_s": float(np.mean(cycles)),
    }


def test_two_units_with_drifting_clocks_match_the_truth() -> None:
    """Two feet: the left is the simulated right foot's walk 0.47 stride later (its signals are
    the left foot's mirror image); each unit's device clock drifts (+50 / −50 ppm) and starts
    at its own time. Mapped onto host time by a linear fit of noisy (device, host) pairs, the
    two-unit parameters match the truth within 20 ms / 2 %."""
    res_r, _ = _simulated("foot", "right")
    cycle = 1.2  # 100 steps/min
    shift = 0.47 * cycle
    ppm = {"right": -50e-6, "left": +50e-6}
    start_host = {"right": 10.0, "left": 10.0 + shift}  # host time of each unit's first sample
    rng = np.random.default_rng(7)
    mapped: dict[str, list[Stride]] = {}
    raw: dict[str, list[Stride]] = {}
    for side in ("right", "left"):
        res, _ = _simulated("foot", side)
        device_t = res.t_s * (1.0 + ppm[side])  # the unit's own clock
        info = DeviceInfo(side, placement="foot", side=side, sample_rate_hz=RATE)
        strides = _run(info, device_t, {k: res.channels[k] for k in ("accel_wr", "gyro")})
        raw[side] = strides
        # what the host sees: each sample's receive time (latency 20 ± 5 ms), fitted linearly
        host = start_host[side] + res.t_s + 0.020 + rng.uniform(-0.005, 0.005, len(res.t_s))
        slope, offset = np.polyfit(device_t, host, 1)
        mapped[side] = on_common_time(strides, lambda x, a=slope, b=offset: a * x + b)
    got = two_unit_parameters(mapped["left"], mapped["right"])
    assert got["reason"] is None
    t0 = start_host["right"] + 0.020
    walk = [p for p in res_r.truth.stance_phases if 4.0 < p.start_s < res_r.t_s[-1] - 4.0]
    truth = _truth_two_feet(
        [replace(p, start_s=p.start_s + t0, end_s=p.end_s + t0) for p in res_r.truth.stance_phases],
        shift,
        walk[2].start_s + t0,
        walk[-3].start_s + t0,
    )
    for name in ("double_support_s", "step_time_rl_s", "step_time_lr_s", "single_support_left_s"):
        assert got[name] == pytest.approx(truth[name], abs=0.020), name
    assert got["double_support_percent"] == pytest.approx(
        100 * truth["double_support_s"] / truth["gait_cycle_s"], abs=2.0
    )
    # asymmetric timing by construction: the right foot's step (left → right) is the longer
    assert got["step_time_lr_s"] > got["step_time_rl_s"]
    # step lengths add up to a stride and split as the step times do
    total = got["step_length_lr_m"] + got["step_length_rl_m"]
    mean_length = np.mean([s.length_m for s in raw["right"][2:-2]])
    assert total == pytest.approx(mean_length, rel=0.02)
    assert got["step_length_lr_m"] / total == pytest.approx(
        got["step_time_lr_s"] / (got["step_time_lr_s"] + got["step_time_rl_s"]), abs=0.01
    )
    # the same strides on their raw device clocks are not on one time base: far off
    wrong = two_unit_parameters(raw["left"], raw["right"])["step_time_rl_s"]
    assert wrong is None or abs(wrong - truth["step_time_rl_s"]) > 0.1
    # one unit's clock at twice real time (an emulator sped up): no one gait, so no figures
    fast = on_common_time(raw["left"], lambda x: 0.5 * x + start_host["left"])
    misfit = two_unit_parameters(fast, mapped["right"])
    assert misfit["reason"] and "the two units did not walk" in misfit["reason"]
    assert all(misfit[k] is None for k in TWO_UNIT_FIELDS)


def test_two_feet_whose_strides_take_different_times_are_not_one_walk() -> None:
    """Two subjects' feet paired by mistake (IPOL 1-1 left, 2-1 right: 1.10 and 1.41 s
    strides) got step times, double support and a 28 % stride-time asymmetry with no reason;
    the two feet of one walk take the same strides (IPOL: at most 7 % apart)."""
    left = _walk([1.10] * 16, [1.3] * 16)
    for right_s, apart in ((1.41, True), (1.17, False)):
        right = [
            replace(s, start_s=s.start_s + 0.5, end_s=s.end_s + 0.5)
            for s in _walk([right_s] * 16, [1.3] * 16)
        ]
        asym = asymmetry(left, right)
        steps = two_unit_parameters(left, right)
        if apart:
            assert asym["reason"].startswith("the left foot's strides take 1.10 s and the "
                                             "right's 1.41 s on average, 25 % apart")  # fmt: skip
            assert asym["stride_time_si_percent"] is None and steps["reason"] == asym["reason"]
            assert all(steps[k] is None for k in TWO_UNIT_FIELDS)
        else:
            assert asym["reason"] is None
            assert asym["stride_time_si_percent"] == pytest.approx(6.2, abs=0.1)


def test_two_units_that_step_in_phase_give_no_step_times() -> None:
    """Two units whose contacts come 0.1 s apart (both on one foot, or two subjects in step):
    the step times add up to a gait cycle, but one of them is 8 % of it; no two feet step so."""
    res, _ = _simulated("foot", "right")
    info = DeviceInfo("right", placement="foot", side="right", sample_rate_hz=RATE)
    strides = _run(info, res.t_s, {k: res.channels[k] for k in ("accel_wr", "gyro")})
    left = on_common_time(strides, lambda x: x + 0.1)
    got = two_unit_parameters(left, strides)
    assert got["reason"] and "move in phase" in got["reason"]
    assert all(got[k] is None for k in TWO_UNIT_FIELDS)
