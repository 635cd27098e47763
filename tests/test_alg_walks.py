"""Walk splitting: baselines close walks, summaries, labels, timing excludes baseline strides."""

from __future__ import annotations

import math

import pytest

from shimmerlive.algorithms.walks import WalkSettings, WalkSplitter, summarise_walk
from shimmerlive.records import Label, Stride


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
