"""Walk splitting: baselines close walks, summaries, labels, timing excludes baseline strides."""

from __future__ import annotations

import dataclasses
import itertools
import math

import pytest

from shimmerlive.algorithms.walks import (
    WalkSettings,
    WalkSplitter,
    contact_times,
    summarise_walk,
)
from shimmerlive.records import Label, Stride, Walk


def _stride(i: int, t0: float, dur: float, x0: float, length: float = 1.2) -> Stride:
    return Stride(
        device="r",
        index=i,
        walk=-1,
        start_s=t0,
        end_s=t0 + dur,
        length_m=length,
        velocity_mps=length / dur,
        heading_deg=0.0,
        position_xy_m=(x0 + length, 0.0),
    )


def test_baseline_closes_walk_and_edge_strides_are_not_timed() -> None:
    sp = WalkSplitter("r", WalkSettings(baseline_min_s=5.0))
    sp.add_label(Label("first", start_s=0.0, end_s=20.0))
    # walk 1: first stride starts in the initial baseline (duration includes standing)
    out = [sp.add_stride(_stride(0, 9.0, 2.5, 0.0))]
    t, x = 11.5, 1.2
    for i in range(1, 9):
        out.append(sp.add_stride(_stride(i, t, 1.0, x)))
        t += 1.0
        x += 1.2
    assert all(s.walk == 0 for s in out)
    assert sp.still(t, t + 4.9) is None
    walk = sp.still(t, t + 5.0)
    assert walk is not None
    assert sp.still(t, t + 8.0) is None  # same baseline: closes once
    sp.end_still()
    # first and last strides touch baselines: timing from the 7 inner 1.0 s strides only
    assert walk.step_frequency_ppm == pytest.approx(120.0)
    assert walk.strides == 9
    assert walk.distance_m == pytest.approx(9 * 1.2)
    assert walk.closure_error_m == pytest.approx(9 * 1.2)
    assert walk.label == "first"
    nxt = sp.add_stride(_stride(9, t + 20.0, 1.2, 0.0))
    assert nxt.walk == 1
    sp.add_stride(_stride(10, t + 21.2, 1.2, 1.2))
    last = sp.finish()
    assert last is not None and last.index == 1 and last.label == "walk 2"
    assert last.step_frequency_ppm == pytest.approx(100.0)  # last stride counts at input end
    assert [w.index for w in sp.walks] == [0, 1]


def test_summary_closed_path_has_zero_closure() -> None:
    strides = []
    pts = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)]
    for i in range(4):
        (x0, y0), (x1, y1) = pts[i], pts[i + 1]
        h = math.degrees(math.atan2(y1 - y0, x1 - x0))
        strides.append(
            Stride("r", i, 0, i * 1.0, i + 1.0, 1.0, 1.0, h, (x1, y1)),
        )
    w = summarise_walk("r", 0, "loop", strides, start_xy_m=(0.0, 0.0))
    assert w.closure_error_m == pytest.approx(0.0, abs=1e-12)
    assert w.distance_m == pytest.approx(4.0)
    assert w.mean_stride_velocity_mps == pytest.approx(1.0)


def test_no_strides_no_walk() -> None:
    sp = WalkSplitter("r")
    assert sp.still(0.0, 100.0) is None
    assert sp.finish() is None
    assert sp.walks == []


def test_steady_state_trim_leaves_initiation_and_termination_out_of_timing() -> None:
    sp = WalkSplitter("r", WalkSettings(baseline_min_s=5.0, steady_state_trim=1))
    durations = [2.0, 1.5, 1.0, 1.0, 1.0, 1.0, 1.0, 1.5, 2.0]
    t, x = 0.0, 0.0
    for i, d in enumerate(durations):
        sp.add_stride(_stride(i, t, d, x))
        t += d
        x += 1.2
    walk = sp.still(t, t + 6.0)
    assert walk is not None
    assert walk.step_frequency_ppm == pytest.approx(120.0)  # only the five 1.0 s strides
    assert walk.strides == 9


def test_a_filter_restart_between_two_strides_of_a_walk_leaves_it_without_closure() -> None:
    """A filter restart after a data gap (position kept, the motion over the gap unseen)
    between two strides of one walk: its start and end are not connected, and a closure of
    20.49 m on one unit against 0.29 m on the other was shown as a number. A restart before
    a walk's first stride (in the standing before it) breaks nothing."""
    sp = WalkSplitter("r", WalkSettings(baseline_min_s=5.0))
    sp.restart()  # before the first walk: nothing to break
    for i in range(3):
        sp.add_stride(_stride(i, 10.0 + i, 1.0, 1.2 * i))
    sp.restart()
    for i in range(3, 6):
        sp.add_stride(_stride(i, 10.0 + i, 1.0, 1.2 * i))
    first = sp.still(16.0, 21.0)
    assert first is not None
    assert first.filter_restarts == 1 and math.isnan(first.closure_error_m)
    assert first.distance_m == pytest.approx(6 * 1.2)  # stride lengths still count
    sp.end_still()
    sp.restart()  # in the standing between the walks
    for i in range(6, 9):
        sp.add_stride(_stride(i, 20.0 + i, 1.0, 1.2 * i))
    second = sp.finish()
    assert second is not None
    assert second.filter_restarts == 0 and second.closure_error_m == pytest.approx(3 * 1.2)


def test_a_data_gap_over_a_label_change_closes_the_walk_before_it() -> None:
    """A link down from one labelled walk into the next (the subject ended the first, stood
    and began the second, unseen): the strides on both sides had been one walk of 38 strides
    under the second walk's label. A gap with no label change in it splits nothing."""
    sp = WalkSplitter("r", WalkSettings(baseline_min_s=5.0))
    sp.add_label(Label("walk 1", start_s=9.0, end_s=30.0))
    for i in range(3):
        sp.add_stride(_stride(i, 10.0 + i, 1.0, 1.2 * i))
    assert sp.restart(13.0, 19.0) is None  # walk 1 goes on
    for i in range(3, 6):
        sp.add_stride(_stride(i, 16.0 + i, 1.0, 1.2 * i))
    sp.add_label(Label("walk 2", start_s=60.0))
    first = sp.restart(22.0, 80.0)
    assert first is not None and (first.label, first.strides) == ("walk 1", 6)
    assert first.filter_restarts == 1  # the short gap inside it
    for i in range(6, 9):
        sp.add_stride(_stride(i, 74.0 + i, 1.0, 1.2 * i))
    second = sp.finish()
    assert second is not None and (second.label, second.strides) == ("walk 2", 3)
    assert second.filter_restarts == 0 and second.closure_error_m == pytest.approx(3 * 1.2)
    # a label set while the link is down is stamped with the newest sample's time: the gap's
    # start (the panel's Next, an LSL marker)
    sp = WalkSplitter("r", WalkSettings(baseline_min_s=5.0))
    for i in range(3):
        sp.add_stride(_stride(i, 10.0 + i, 1.0, 1.2 * i))
    sp.add_label(Label("walk 2", start_s=13.0))
    assert sp.restart(13.0, 40.0) is not None


def _timed_walk(
    contact_timing: bool, spans: list[tuple[float, float]], contacts: list[float]
) -> Walk | None:
    """A walk of strides (start, end) with the given initial contacts, closed by a baseline:
    its first and last strides touch the baselines, so the others are timed."""
    sp = WalkSplitter("r", WalkSettings(baseline_min_s=5.0, contact_timing=contact_timing))
    for i, ((t0, t1), ic) in enumerate(zip(spans, contacts, strict=True)):
        s = _stride(i, t0, t1 - t0, 1.2 * i)
        sp.add_stride(dataclasses.replace(s, initial_contact_s=ic))
    return sp.still(spans[-1][1], spans[-1][1] + 6.0)


def test_contact_timing_counts_from_the_outer_initial_contacts() -> None:
    """Strides of 1.0 s from heel strike to heel strike whose mid-stances (the stride ends)
    sit at a varying time in their stances (on the simulated ankle at 204.8 Hz: 50-80 ms
    before the true middle of a straight stance, 120-140 ms before it in a rectangle's
    corner): the step frequency is the contacts' 120 ppm, where the mid-stances gave
    120 * 7 / 6.95. The timed strides are the 2nd to the 8th."""
    mids = [0.0, 1.0, 2.05, 3.0, 3.9, 5.0, 6.0, 7.0, 7.95, 8.95]
    spans = list(itertools.pairwise(mids))
    contacts = [0.7 + i for i in range(9)]
    on = _timed_walk(True, spans, contacts)
    off = _timed_walk(False, spans, contacts)
    assert on is not None and off is not None
    assert off.step_frequency_ppm == pytest.approx(120.0 * 7 / 6.95)
    assert on.step_frequency_ppm == pytest.approx(120.0)
    assert on.stride_duration_s == pytest.approx(1.0)


def test_contact_timing_bridges_a_missing_contact_and_a_lengthened_stance() -> None:
    """A stance lengthened into standing (the stride into it ends at its first mid-stance,
    5.0 s, the next starts at its last, 5.3 s) and then a turning step without a contact (its
    swing too small): the contacts either side (4.7 and 7.0 s) span both strides and the
    standing, as the true strides do; the mid-stance durations leave the 0.3 s out."""
    spans = [(float(i), i + 1.0) for i in range(5)] + [(i + 0.3, i + 1.3) for i in range(5, 9)]
    contacts = [0.7, 1.7, 2.7, 3.7, 4.7, math.nan, 7.0, 8.0, 9.0]
    on = _timed_walk(True, spans, contacts)
    off = _timed_walk(False, spans, contacts)
    assert on is not None and off is not None
    assert on.step_frequency_ppm == pytest.approx(120.0 * 7 / 7.3)  # contacts 0.7 ... 8.0
    assert off.step_frequency_ppm == pytest.approx(120.0)


def test_contact_times_fall_back_to_the_durations() -> None:
    """No interval counts from a wrong contact (not between half and twice the strides'
    durations: a contact from the wrong feature, a pause), nor across a filter restart: those
    strides keep their durations. A stride outside the timing anchors the next."""
    strides = [
        dataclasses.replace(_stride(i, float(i), 1.0, 1.2 * i), initial_contact_s=i + 0.7)
        for i in range(6)
    ]
    strides[3] = dataclasses.replace(strides[3], initial_contact_s=5.0)  # 2.3 s after
    timing = [False, True, True, True, True, True]
    linked = [False, True, True, True, True, False]
    times = contact_times(strides, timing, linked)
    assert math.isnan(times[0])  # not timed
    assert times[1] == pytest.approx(1.0) and times[2] == pytest.approx(1.0)
    assert math.isnan(times[3])  # 2.3 s against its 1.0 s
    assert math.isnan(times[4])  # from the wrong contact: -0.3 s
    assert math.isnan(times[5])  # after the restart


def test_a_stride_split_in_a_turn_counts_as_the_cycle_it_is() -> None:
    """Ten 1.1 s strides and, in the U-turn, one of them split into pieces of 0.35, 0.65 and
    0.57 s (a real walk): counted as three strides the step frequency read 119 steps/min on
    that foot against about 110 on the other; the pieces now count as the cycles they span."""
    from shimmerlive.algorithms.walks import gait_cycles

    durations = [1.1] * 5 + [0.35, 0.65, 0.57] + [1.1] * 5
    strides, t = [], 0.0
    for i, d in enumerate(durations):
        strides.append(_stride(i, t, d, 1.2 * i))
        t += d
    w = summarise_walk("r", 0, "out and back", strides, start_xy_m=(0.0, 0.0))
    expected = 120.0 / (t / 11.0)  # 10 strides and the 1.57 s of pieces as one cycle
    assert w.step_frequency_ppm == pytest.approx(expected)
    assert abs(w.step_frequency_ppm - 120 / 1.1) < abs(120.0 / (t / 13) - 120 / 1.1) / 3
    assert gait_cycles([1.0] * 8) == 8.0  # an even walk: one cycle a stride
    assert gait_cycles([1.0] * 4 + [0.5, 0.5] + [1.0] * 4) == 9.0  # one stride split in two
    assert gait_cycles([0.3]) == 1.0
    assert gait_cycles([1.0] * 6 + [2.1] + [1.0] * 6) == 14.0  # two strides read as one
    assert gait_cycles([1.0] * 6 + [1.6] + [1.0] * 6) == 13.0  # a slow stride is one


def test_shuffles_at_a_walk_s_end_are_not_timed() -> None:
    """A real walk whose subject stood too briefly for a baseline after it: 1.7–2.3 s
    "strides" of 0.01–0.9 m joined the walk and were timed with it (104.5 steps/min on one
    foot, 118.5 on the other). The timed strides now end at the last two walking strides."""
    from shimmerlive.algorithms.walks import untime_ends_not_walked

    walk = [(1.0, 1.5)] * 12 + [(2.26, 0.01), (2.44, 1.08), (1.32, 0.14), (1.31, 0.89)]
    strides, t = [], 0.0
    for i, (d, length) in enumerate(walk):
        strides.append(_stride(i, t, d, 1.5 * i, length))
        t += d
    timing = [True] * len(strides)
    untime_ends_not_walked(strides, timing)
    assert timing == [True] * 12 + [False] * 4
    w = summarise_walk("r", 0, "out and back", strides, start_xy_m=(0.0, 0.0), timing=timing)
    assert w.step_frequency_ppm == pytest.approx(120.0 / 1.0)
    even = [_stride(i, 1.0 * i, 1.0, 1.5 * i, 1.5) for i in range(8)]
    timing = [True] * 8
    untime_ends_not_walked(even, timing)
    assert all(timing)  # a walk of walking strides keeps them all


def test_a_baseline_step_that_ended_as_the_walk_began_does_not_name_it() -> None:
    """Once the protocol was complete, its last baseline ended where the next walk began and
    named it (the walk's first stride starts in the stance it set off from): every later walk
    was "baseline", with "the walk began during a standing baseline step"."""
    from shimmerlive.algorithms.walks import label_for
    from shimmerlive.records import Label

    ended = Label("baseline", 100.0, 121.0, kind="baseline")
    assert label_for([ended], 120.0, 140.0, 3) == "walk 4"
    # a baseline in force for most of the walk names it (no one pressed Next): the verdict says so
    assert label_for([Label("baseline", 100.0, 135.0, kind="baseline")], 120.0, 140.0, 3) == (
        "baseline"
    )
    assert label_for([Label("baseline", 100.0, None, kind="baseline")], 120.0, 140.0, 3) == (
        "baseline"
    )
    # a free label is not a protocol step: it names the walk as before
    assert label_for([Label("rest", 100.0, 121.0)], 120.0, 140.0, 3) == "rest"
