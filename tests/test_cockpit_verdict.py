"""The per-walk verdict, the session table and the per-walk CSV (cockpit/verdict.py)."""

from __future__ import annotations

import csv
import math
from dataclasses import replace

import pytest

from shimmerlive.cockpit.verdict import (
    CSV_COLUMNS,
    THESIS_WARNING,
    analysis_clipped,
    format_walk_row,
    format_walk_table,
    summarise_walk,
    walk_csv_row,
    write_walks_csv,
)
from shimmerlive.errors import OutputError
from shimmerlive.records import Label, Stride, Walk


def _walk(strides=14, ppm=70.4, distance=32.6, index=0):
    return Walk(
        device="right",
        index=index,
        label="walk 70 ppm #1",
        start_s=30.0,
        end_s=55.0,
        strides=strides,
        step_frequency_ppm=ppm,
        stride_duration_s=120.0 / ppm,
        mean_stride_length_m=1.2,
        mean_stride_velocity_mps=1.1,
        distance_m=distance,
        start_xy_m=(0.0, 0.0),
        end_xy_m=(0.3, 0.1),
        closure_error_m=0.32,
    )


def _strides(n=14, walk=0, lengths=None):
    lengths = lengths or [1.2 + 0.02 * ((-1) ** i) for i in range(n)]
    return [
        Stride("right", i, walk, 30.0 + i, 31.0 + i, length, 1.1, 0.0, (0.0, 0.0))
        for i, length in enumerate(lengths)
    ]


LABEL = Label("walk 70 ppm #1", 30.0, None, kind="walk", target_ppm=70.0, expected_distance_m=32)


def test_a_good_walk_is_valid_with_its_row():
    s = summarise_walk(_walk(), _strides() + _strides(5, walk=1), label=LABEL)
    assert (s.verdict, s.reasons) == ("valid", ())
    assert s.target_ppm == 70.0 and s.expected_distance_m == 32.0
    assert s.step_frequency_error_ppm == pytest.approx(0.4)
    assert s.stride_length_mean_m == pytest.approx(1.2)
    # over the 10 steady-state strides (2 left out at each end); the other walk's are ignored
    assert s.stride_length_sd_m == pytest.approx(0.02 * math.sqrt(10 / 9))
    assert (s.strides, s.distance_m, s.closure_error_m) == (14, 32.6, 0.32)
    assert s.velocity_mps == pytest.approx(1.1)


def test_the_row_s_length_and_speed_are_over_the_same_strides():
    """The walk's row gave the steady-state stride length beside the speed of every stride;
    both are now the steady state's (the slow first and last strides left out)."""
    strides = [
        replace(s, velocity_mps=v)
        for s, v in zip(_strides(), [0.5, 0.8] + [1.2] * 10 + [0.8, 0.5], strict=True)
    ]
    s = summarise_walk(replace(_walk(), mean_stride_velocity_mps=1.0), strides, label=LABEL)
    assert s.velocity_mps == pytest.approx(1.2)


# (arguments, walk changes, verdict, words of the reason); each row also runs just inside the
# limit, where the reason must not fire
RULES = [
    ({}, {"strides": 9}, {"strides": 10}, "invalid", "only 9 strides (at least 10 needed)"),
    ({}, {"ppm": 73.6}, {"ppm": 73.4}, "invalid", "+5.1 % off the target 70 ppm"),
    ({}, {"ppm": 66.4}, {"ppm": 66.6}, "invalid", "-5.1 % off the target 70 ppm"),
    ({}, {"distance": 35.3}, {"distance": 35.1}, "attention", "+10.3 % off the expected 32 m"),
    ({}, {"distance": 28.7}, {"distance": 28.9}, "attention", "-10.3 % off the expected 32 m"),
]


@pytest.mark.parametrize(("kw", "bad", "ok", "verdict", "words"), RULES)
def test_each_walk_rule_fires_outside_its_limit_only(kw, bad, ok, verdict, words):
    s = summarise_walk(_walk(**bad), _strides(), label=LABEL, **kw)
    assert s.verdict == verdict
    assert len(s.reasons) == 1 and words in s.reasons[0]
    good = summarise_walk(_walk(**ok), _strides(), label=LABEL, **kw)
    assert (good.verdict, good.reasons) == ("valid", ())


CONTEXT = [
    ({"lost_samples": 12}, {"lost_samples": 0}, "12 samples lost during the walk"),
    ({"link_gaps": 1}, {"link_gaps": 0}, "1 link gap during the walk"),
    ({"lost_samples": 3, "link_gaps": 2}, {}, "3 samples lost in 2 link gaps during the walk"),
    # a few packets the filter bridged are no link gap (106 samples lost read "and 103 link gaps")
    ({"lost_samples": 106, "lost_packets": 103}, {}, "106 samples lost in 103 packet losses du"),
    (
        {"lost_samples": 300, "link_gaps": 1, "lost_packets": 20},
        {},
        "300 samples lost in 1 link gap and 20 packet losses during the walk",
    ),
    ({"marks": 2}, {"marks": 0}, "implausible jumps in the samples marked 2 times"),
    ({"clipped_samples": 40}, {"clipped_samples": 0}, "accelerometer clipped on 40 samples"),
    ({"gyro_clipped": 150}, {"gyro_clipped": 0}, "gyroscope clipped on 150 samples (the orient"),
    (
        {"baseline_still": False, "baseline_reason": "gyro varies by 4.0 deg/s"},
        {"baseline_still": True},
        "the baseline before the walk was not still: gyro varies by 4.0 deg/s",
    ),
    ({"preset": "thesis"}, {"preset": "default"}, THESIS_WARNING),
    ({"sample_rate_hz": 25.6}, {"sample_rate_hz": 51.2}, "sampled at 25.6 Hz, below the 40 Hz"),
    ({"sample_rate_hz": 39.9}, {"sample_rate_hz": 0.0}, "sampled at 39.9 Hz"),  # 0: not known
]


@pytest.mark.parametrize(("bad", "ok", "words"), CONTEXT)
def test_what_the_run_knows_makes_attention(bad, ok, words):
    s = summarise_walk(_walk(), _strides(), label=LABEL, **bad)
    assert s.verdict == "attention" and len(s.reasons) == 1 and s.reasons[0].startswith(words)
    good = summarise_walk(_walk(), _strides(), label=LABEL, **ok)
    assert (good.verdict, good.reasons) == ("valid", ())


def test_the_worst_reason_decides_and_all_are_listed():
    s = summarise_walk(_walk(strides=6, distance=20.0), _strides(6), label=LABEL, link_gaps=1)
    assert s.verdict == "invalid"
    assert [r.split(" ")[0] for r in s.reasons] == ["only", "1", "distance"]
    # no target, no expected distance: those rules cannot fire
    free = summarise_walk(_walk(ppm=90.0, distance=5.0), _strides())
    assert (free.verdict, free.target_ppm, free.step_frequency_error_ppm) == ("valid", None, None)
    # explicit arguments win over the label's
    s = summarise_walk(_walk(ppm=90.0), _strides(), label=LABEL, target_ppm=90.0)
    assert s.verdict == "valid" and s.target_ppm == 90.0


def test_numbers_are_never_a_negative_zero():
    from shimmerlive.cockpit.verdict import format_number

    assert format_number(-0.04, "+.1f") == "+0.0" and format_number(-0.04, ".1f") == "0.0"
    assert format_number(-0.06, "+.1f") == "-0.1" and format_number(float("nan"), ".1f") == "—"


def test_the_thesis_warning_says_lengths_are_off_by_metres():
    assert "Euler-angle integration" in THESIS_WARNING and "off by metres" in THESIS_WARNING


def test_analysis_clipped_takes_the_wide_range_accelerometer_when_there_is_one():
    assert analysis_clipped({"accel_ln": 500, "accel_wr": 3}) == 3
    assert analysis_clipped({"accel_ln": 500}) == 500  # channels unknown: no wide-range named
    assert analysis_clipped({"accel_ln": 500}, ("accel_ln", "accel_wr", "gyro")) == 0
    assert analysis_clipped({"accel_ln": 500}, ("accel_ln", "gyro")) == 500
    assert analysis_clipped({}) == 0


def _session():
    a = summarise_walk(_walk(), _strides(), label=LABEL)
    b = summarise_walk(
        replace(_walk(index=1, strides=8), label="walk 85 ppm #1"),
        _strides(8, walk=1),
        target_ppm=85.0,
        expected_distance_m=32.0,
        link_gaps=1,
    )
    return [a, b]


def test_the_session_table_and_the_live_row():
    a, b = _session()
    table = format_walk_table([a, b])
    lines = table.splitlines()
    assert lines[0].split() == [
        "#", "device", "walk", "target", "ppm", "error", "strides", "stride", "m", "m/s",
        "dist", "m", "expected", "closure", "m", "verdict",
    ]  # fmt: skip
    assert lines[2].split()[-1] == "valid" and "70.4" in lines[2] and "1.20 ± 0.02" in lines[2]
    assert lines[3].split()[-1] == "invalid"
    assert "  #2 walk 85 ppm #1: only 8 strides" in table
    assert "  #2 walk 85 ppm #1: 1 link gap during the walk" in table
    assert lines[-1] == "2 walks: 1 valid, 0 attention, 1 invalid"
    # the thesis preset's warning is said once, above the table
    t = [replace(s, reasons=(*s.reasons, THESIS_WARNING), verdict="attention") for s in (a, b)]
    shown = format_walk_table(t)
    assert shown.startswith(f"note: {THESIS_WARNING}\n") and shown.count(THESIS_WARNING) == 1
    row = format_walk_row(b)
    assert row.startswith("right  walk 85 ppm #1: 70.4 ppm (target 85, -14.6) · 8 strides")
    assert row.splitlines()[1:] == [
        "    only 8 strides (at least 10 needed)",
        "    cadence 70.4 ppm is -17.2 % off the target 85 ppm (limit ±5 %)",
        "    1 link gap during the walk",
    ]
    assert format_walk_table([]) == "no walk"
    # walks with a known path: how far off it each ended, before the verdict (none: "—")
    on = format_walk_table([replace(a, path_rms_m=0.05, path_end_error_m=0.31), b]).splitlines()
    assert on[0].split()[-4:] == ["off", "path", "m", "verdict"]
    assert on[2].split()[-4:] == ["0.05", "/", "0.31", "valid"]
    assert on[3].split()[-2:] == ["—", "invalid"]


def test_the_per_walk_csv(tmp_path):
    a, b = _session()
    path = tmp_path / "walks.csv"
    write_walks_csv(path, [a, b])
    with path.open() as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert rows[0]["verdict"] == "valid" and rows[0]["reasons"] == ""
    assert rows[1]["reasons"] == "; ".join(b.reasons)
    assert float(rows[0]["step_frequency_error_percent"]) == pytest.approx(100 * 0.4 / 70)
    assert float(rows[0]["distance_error_percent"]) == pytest.approx(100 * 0.6 / 32)
    assert not (tmp_path / "walks.csv.part").exists()
    d = walk_csv_row(summarise_walk(_walk(), _strides(1)))  # one stride: no SD
    assert d["stride_length_sd_m"] is None and d["target_ppm"] is None
    with pytest.raises(OutputError, match="cannot write the per-walk CSV"):
        write_walks_csv(tmp_path / "no" / "walks.csv", [a])


def test_assess_walk_is_the_runs_walk_assessor():
    from shimmerlive.cockpit.verdict import assess_walk
    from shimmerlive.pipeline.run import WalkFacts

    facts = WalkFacts(
        label=LABEL,
        lost_samples=4,
        gaps=1,
        clipped={"accel_ln": 300, "accel_wr": 2},
        baseline_still=False,
        baseline_reason="gyro varies by 3.0 deg/s",
        preset="default",
    )
    s = assess_walk(_walk(), _strides(), facts)
    assert s.verdict == "attention" and s.target_ppm == 70.0
    assert [r.split(" ")[0] for r in s.reasons] == ["4", "accelerometer", "the"]
    assert "clipped on 2 samples" in s.reasons[1]  # the wide-range accelerometer's count
    facts = replace(facts, clipped={"accel_ln": 300})  # the wide-range one never clipped
    s = assess_walk(_walk(), _strides(), facts, channels=("accel_ln", "accel_wr", "gyro"))
    assert not any("clipped" in r for r in s.reasons)
    # a gyroscope that clipped (±250 deg/s: every swing) is said, whichever accelerometer
    facts = replace(facts, clipped={"accel_ln": 300, "gyro": 150})
    s = assess_walk(_walk(), _strides(), facts, channels=("accel_ln", "accel_wr", "gyro"))
    assert [r for r in s.reasons if "clipped" in r] == [
        "gyroscope clipped on 150 samples (the orientation, stride length and path are off; "
        "record with its widest range: ±2000 deg/s on a Shimmer3, as `live` sets it by default)"
    ]


def test_stride_length_is_over_the_steady_strides_and_impossible_figures_are_invalid():
    lengths = [0.5, 0.9] + [1.3] * 10 + [0.8, 0.4]
    strides = _strides(lengths=lengths)
    strides[6] = replace(strides[6], length_m=0.05, turning_angle_deg=170.0)  # a turn: left out
    s = summarise_walk(_walk(), strides, label=LABEL)
    assert s.stride_length_mean_m == pytest.approx(1.3) and s.stride_length_sd_m == pytest.approx(0)
    # a wrong sampling rate doubles every length: no walk has 2.6 m strides
    doubled = summarise_walk(_walk(), _strides(lengths=[2.6] * 14), label=LABEL)
    assert doubled.verdict == "invalid"
    assert any("beyond any walk" in r and "sampling rate" in r for r in doubled.reasons)
    running = [replace(s, velocity_mps=4.0) for s in _strides()]
    fast = summarise_walk(replace(_walk(), mean_stride_velocity_mps=4.0), running, label=LABEL)
    assert fast.verdict == "invalid" and "speed 4.00 m/s" in fast.reasons[0]
    # the thesis preset's lengths are known to be off: its own warning says so, once
    thesis = summarise_walk(_walk(), _strides(lengths=[3.6] * 14), label=LABEL, preset="thesis")
    assert thesis.verdict == "attention" and not any("beyond" in r for r in thesis.reasons)


def test_a_walk_the_run_cut_short_needs_attention():
    s = summarise_walk(_walk(), _strides(), label=LABEL, cut_short=True)
    assert s.verdict == "attention" and "ended before the walk did" in s.reasons[0]
    one = summarise_walk(_walk(strides=1), _strides(1), label=LABEL)
    assert "only 1 stride (at least 10 needed)" in one.reasons


def test_steps_far_too_short_for_their_cadence_need_attention():
    """A file read at twice its sampling rate: 140-199 steps/min with 0.22-0.27 m strides,
    all "valid" (the rules had only upper limits)."""
    no_label = dict(label=None)
    short = _strides(lengths=[0.27] * 14)
    s = summarise_walk(_walk(ppm=140.0), short, **no_label)
    assert s.verdict == "attention" and len(s.reasons) == 1
    assert "steps of 0.14 m at 140 steps/min" in s.reasons[0]
    assert "walk ratio 0.0010" in s.reasons[0] and "sampling rate" in s.reasons[0]
    slow = _strides(lengths=[0.5] * 14)  # a slow, short-stepped walk: walk ratio 0.005
    assert summarise_walk(_walk(ppm=50.0), slow, **no_label).verdict == "valid"
    race = _strides(lengths=[1.6] * 14)  # race walking: fast and long, no short steps
    s = summarise_walk(_walk(ppm=198.7), race, **no_label)
    assert s.verdict == "attention" and len(s.reasons) == 1  # beyond the validated cadences
    assert s.reasons[0].startswith("cadence 198.7 steps/min is outside the 50-130")


def test_a_walk_too_short_to_time_gets_no_cadence_reason():
    """A 3-stride walk's cadence is timed over strides that touch the standing: a walk at 100
    steps/min read 91.7, "-8.3 % off the target"; it is invalid for its strides alone."""
    label = replace(LABEL, target_ppm=100.0)
    s = summarise_walk(_walk(strides=3, ppm=91.7), _strides(3), label=label)
    assert s.verdict == "invalid" and s.reasons == ("only 3 strides (at least 10 needed)",)
    assert s.step_frequency_error_ppm == pytest.approx(-8.3)  # the row keeps its figure


def test_a_label_that_names_its_cadence_sets_the_target():
    """`--label "walk 70 ppm #1"` drew a 70 ppm target line in the viewer, but the verdict had
    no target: a 100 ppm walk read valid."""
    typed = Label("walk 70 ppm #1", 30.0, None)  # no target_ppm of its own
    s = summarise_walk(_walk(ppm=99.7), _strides(), label=typed)
    assert s.target_ppm == 70.0 and s.verdict == "invalid"
    assert any("+42.4 % off the target 70 ppm" in r for r in s.reasons)
    plain = summarise_walk(_walk(ppm=99.7), _strides(), label=Label("walk 1", 30.0, None))
    assert plain.target_ppm is None and plain.verdict == "valid"


def test_the_table_counts_rows_per_unit_with_two_units():
    """Two units' 9 walks printed "18 walks: 18 valid"; one walk on two feet, "2 walks", with
    the right foot's row first where the viewer's table has the left first."""
    a = summarise_walk(_walk(), _strides(), label=LABEL)
    b = replace(a, device="left")
    table = format_walk_table([a, b]).splitlines()
    assert table[-1] == "1 walk on 2 units, a row per unit: 2 valid, 0 attention, 0 invalid"
    assert [r.split()[:2] for r in table[2:4]] == [["1", "left"], ["2", a.device]]
    later = replace(a, walk=1)
    assert format_walk_table([a, b, later]).splitlines()[-1].startswith("2 walks on 2 units")
    assert format_walk_table([a]).splitlines()[-1] == "1 walk: 1 valid, 0 attention, 0 invalid"


def test_a_walk_begun_during_a_baseline_step_needs_attention():
    """A subject who set off before a protocol's baseline was over had a walk named
    "baseline", without a word."""
    base = Label("baseline", 10.0, None, kind="baseline")
    s = summarise_walk(_walk(), _strides(), label=base)
    assert s.verdict == "attention" and "began during a standing baseline step" in s.reasons[0]


def test_strides_merged_or_split_make_attention_where_real_walks_do_not():
    """A 30 steps/min walk (split strides, read as 44.5) and a 180 steps/min one (merged,
    158.6) were "valid"; the cadence outside the validated range, and durations that vary as
    no real walk's do, are said."""
    no_target = Label("walk", 30.0, None, kind="walk")

    def timed(durations):
        out, t = [], 30.0
        for i, d in enumerate(durations):
            out.append(Stride("right", i, 0, t, t + d, 1.2, 1.1, 0.0, (0.0, 0.0)))
            t += d
        return out

    split = timed([1.8, 0.7] * 8)  # a stance found inside every other swing
    s = summarise_walk(_walk(16, 44.5), split, label=no_target)
    assert s.verdict == "attention"
    assert s.reasons[0].startswith("cadence 44.5 steps/min is outside the 50-130 steps/min")
    assert s.reasons[1].startswith("stride duration varies by 46 % (SD over mean")
    s = summarise_walk(_walk(16, 158.6), timed([0.76] * 16), label=no_target)
    assert s.reasons == (
        "cadence 158.6 steps/min is outside the 50-130 steps/min the stance detector is "
        "validated at: check the stance phases for missed or extra ones",
    )
    # a real walk's spread (the IPOL subjects' largest, 27 %, U-turn included) is no reason
    real = timed([1.0, 1.3, 0.8, 1.2, 0.75, 1.25, 1.0, 0.9] * 2)
    assert summarise_walk(_walk(16, 110.0), real, label=no_target).verdict == "valid"
    # nor a walk round a small room: no steady strides, and the first and last hold standing
    room = [
        replace(s, turning_angle_deg=30.0 if 2 <= i < 10 else 0.0)
        for i, s in enumerate(timed([3.0, 1.1] + [1.0] * 8 + [1.1, 3.0]))
    ]
    assert summarise_walk(_walk(12, 100.0), room, label=no_target).verdict == "valid"


@pytest.mark.parametrize(
    "cut",
    [
        {"cut_short": True},
        {"cut_start": True},
        {"link_cut": True, "link_gaps": 1, "lost_samples": 90},
    ],
)
def test_a_cut_walk_is_not_blamed_for_its_distance(cut):
    """A walk the run's end cut at 9.9 m of 32 also read "distance -68.9 % off the expected":
    the cut is the reason (said once), not the path walked or the estimate."""
    s = summarise_walk(_walk(distance=9.9), _strides(), label=LABEL, **cut)
    assert s.verdict == "attention"
    assert not any("off the expected" in r for r in s.reasons) and len(s.reasons) == 1
    whole = summarise_walk(_walk(distance=9.9), _strides(), label=LABEL)
    assert any("off the expected 32 m" in r for r in whole.reasons)
