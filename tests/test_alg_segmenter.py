"""The stance segmenter on statistics given sample by sample (no sensor signals)."""

from __future__ import annotations

import numpy as np

from shimmerlive.algorithms.zupt import Instant, SegmenterParams, StanceClosed, StanceSegmenter

FS = 51.2
#: the SHOE statistic of a simulated ankle at 51.2 Hz over a 180° turn at 130 steps/min (the
#: validation grid, seed 12): a stance, a small turning step (the foot lifted 0.4 s and set down
#: 2 cm on, the statistic 33-56 against a threshold of 38.6 set by the walk's full swings), and
#: the next stance
PIVOT = [55.2, 36.0, 33.9, 28.6, 16.0, 7.4, 6.1, 4.9, 3.8, 2.9, 2.1, 1.6, 1.2, 0.9, 1.1, 2.6,
         5.2, 9.1, 14.2, 20.5, 27.5, 34.8, 40.3, 43.2, 43.3, 42.0, 42.8, 38.5, 35.1, 33.2, 32.9,
         34.1, 37.2, 34.9, 33.8, 32.5, 34.0, 37.5, 41.9, 46.4, 50.4, 53.4, 56.0, 51.8, 45.2, 38.4,
         32.7, 23.8, 16.6, 9.7, 8.4, 6.3, 4.2, 1.5, 1.3, 1.3, 1.0, 0.7, 1.1, 1.6, 2.3, 3.3, 4.6,
         6.3, 8.2, 10.8, 18.3]  # fmt: skip
THRESHOLD = 38.6


def _segment(stance: list[float], *, flat_rate: bool = False) -> list:
    swing = [800.0] * 20  # a full swing before and after
    T = np.array(swing + stance + swing + [1.0] * 20 + swing, dtype=float)
    seg = StanceSegmenter(SegmenterParams(), FS)
    # flat_rate: the angular rate low and flat through the stance, hidden swing and all
    energy = np.where(T >= 800.0, 8.0, 1e-4) if flat_rate else T / 100.0
    events = seg.feed(T, np.full(len(T), THRESHOLD), energy)
    return [e for e in events + seg.flush() if isinstance(e, StanceClosed | Instant)]


def test_a_small_turning_step_inside_a_stance_is_a_swing_of_its_own() -> None:
    """It left and re-entered in blips shorter than a swing, which the merge rule joined into
    one 1.3 s stance: one stance missed in the cell, two strides merged, the walk's step
    frequency 6 steps/min off."""
    events = _segment(PIVOT)
    stances = [(e.start - 20, e.stop - 20) for e in events if isinstance(e, StanceClosed)]
    assert len(stances) == 3  # the two of the turn and the one after the next swing
    (a0, a1), (b0, b1) = stances[:2]
    assert a0 == 1 and b1 == len(PIVOT)  # (the first value is above the threshold)
    # the step's swing: the statistic above 30 × the stances' lowest (0.7-0.9) around it
    assert 19 <= a1 <= 22 and 45 <= b0 <= 48
    mids = [e.mid - 20 for e in events if isinstance(e, Instant) and e.kind == "mid"]
    assert len(mids) == 3 and a0 <= mids[0] < a1 and b0 <= mids[1] < b1


def test_a_stance_that_only_rises_toward_its_end_stays_one() -> None:
    """The ankle's stance: the shank rolls over the foot and the statistic climbs toward the
    heel rise without falling again: no hump, one stance."""
    rising = [20.0, 8.0, 3.0, 1.0, 0.8, *np.linspace(1.0, 35.0, 40)]
    stances = [e for e in _segment(rising) if isinstance(e, StanceClosed)]
    assert len(stances) == 2
    assert (stances[0].start - 20, stances[0].stop - 20) == (0, len(rising))


def test_a_bump_far_below_the_threshold_splits_nothing() -> None:
    """30 × a floor near zero is no swing: the split also needs the threshold reached, as an
    exit does (a bump of 0.5 over a floor of 0.01 split a stance in two)."""
    bump = [0.01] * 12 + [0.5] * 10 + [0.01] * 12
    stances = [e for e in _segment(bump) if isinstance(e, StanceClosed)]
    assert (stances[0].start - 20, stances[0].stop - 20) == (0, len(bump))


def test_each_half_of_a_split_stance_keeps_its_mid_stance_inside_it() -> None:
    """With an angular rate flat through the hidden swing, the mid-stance search (which looks
    beyond a stance's ends) put the first half's update inside the swing, and the second
    half's mid-stance before its start."""
    blips = [40.0, 40.0, 30.0, 30.0, 30.0, 30.0, 40.0, 40.0, 30.0, 30.0, 30.0, 30.0]
    events = _segment([0.5] * 5 + blips + [0.5] * 5, flat_rate=True)
    assert len([e for e in events if isinstance(e, StanceClosed)]) == 3
    halves = [e for e in events if isinstance(e, StanceClosed)][:2]
    mids = [e for e in events if isinstance(e, Instant) and e.kind == "mid"][:2]
    (first, second), (m1, m2) = halves, mids
    assert m1.mid < first.stop and m1.update < first.stop  # not in the hidden swing after it
    assert m2.mid >= second.start and m2.window_start >= second.start  # nor before this one


def test_a_dip_shorter_than_min_stance_s_is_no_stance_at_any_rate() -> None:
    """``min_stance_s`` (0.08 s) rounded to the nearest sample was 4 samples (78 ms) at
    51.2 Hz: a dip of two samples in the first swing after standing, which the hysteresis held
    for four, was a stance, and the walk's first stride two."""
    for fs in (51.2, 102.4, 204.8):
        n = round(0.078 * fs)  # just under min_stance_s
        swing = [800.0] * round(0.4 * fs)
        T = np.array(swing + [1.0] * n + swing + [1.0] * round(0.3 * fs) + swing)
        seg = StanceSegmenter(SegmenterParams(), fs)
        events = seg.feed(T, np.full(len(T), THRESHOLD), T / 100.0) + seg.flush()
        stances = [e for e in events if isinstance(e, StanceClosed)]
        assert len(stances) == 1 and stances[0].stop - stances[0].start == round(0.3 * fs), fs
