"""Incremental walk splitting: strides grouped into walks between standing baselines.

A *standing baseline* is a still (stance) phase of at least ``baseline_min_s``; the session's
walks are the stretches of strides between baselines (docs/interfaces.md). Every preset feeds the
same :class:`WalkSplitter`, so walks and their summaries mean the same in every preset.

Call order, on the processing thread, in time order:

- :meth:`WalkSplitter.add_stride` for each finished stride (``stride.walk`` is ignored and set to
  :attr:`WalkSplitter.current_index`; the returned stride carries the walk index);
- :meth:`WalkSplitter.still` whenever a still phase is known to have lasted from ``start_s`` to
  at least ``now_s`` (it may be called repeatedly for one growing phase); once it reaches
  ``baseline_min_s`` the walk in progress is closed and returned;
- :meth:`WalkSplitter.add_label` whenever a session label comes into force;
- :meth:`WalkSplitter.restart` whenever the position is anchored anew (the filter restarted
  after a data gap): a walk with strides on both sides of it has no closure; a label that
  began or ended inside the gap closes the walk in progress (the walk it named ended unseen);
  :meth:`WalkSplitter.gap` does the latter alone (a preset whose strides go across gaps);
- :meth:`WalkSplitter.finish` at the end of input (closes the walk in progress).

Strides that start or end inside a baseline are counted in the walk's distance but not in its
timing (their duration includes standing); ``timing_strides`` of the summary excludes them.
With ``contact_timing`` the timed strides are timed by their initial contacts
(:func:`contact_times`).
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

from shimmerlive.records import Label, Stride, Walk, merge_label

__all__ = [
    "SessionWalks",
    "WalkSettings",
    "WalkSplitter",
    "contact_times",
    "label_for",
    "summarise_walk",
]


@dataclass(frozen=True, slots=True)
class WalkSettings:
    """Settings of the walk splitter.

    Attributes
    ----------
    baseline_min_s
        A still phase at least this long is a standing baseline and closes the walk in progress.
    min_strides
        Walks with fewer strides are dropped (their strides keep the index of the dropped walk,
        which the next walk then reuses).
    steady_state_trim
        Strides next to those that touch a baseline also left out of the timing, at each end
        (gait initiation and termination), when at least three timed strides remain.
    contact_timing
        Time the timed strides from initial contact to initial contact (:func:`contact_times`)
        instead of mid-stance to mid-stance.
    """

    baseline_min_s: float = 5.0
    min_strides: int = 1
    steady_state_trim: int = 0
    contact_timing: bool = False


@dataclass
class _OpenWalk:
    strides: list[Stride] = field(default_factory=list)
    start_xy_m: tuple[float, float] | None = None
    edge: list[bool] = field(default_factory=list)  # stride touches a baseline
    linked: list[bool] = field(default_factory=list)  # no filter restart since the previous
    restarts: int = 0  # filter restarts between two of its strides


class SessionWalks:
    """The session's walk numbers, shared by the units of one run: the name ``walk N`` of a
    walk without a label. A unit's walk that overlaps in time a numbered walk of another unit
    (and none of its own walks already has that number) takes its number; any other walk the
    next number. One unit's walks are numbered 0, 1, … as before; two units that missed no
    walk number theirs alike. A unit that missed a walk (its link down for the whole walk)
    had its later walks numbered one short of the other unit's: "left, walk 2" beside "right,
    walk 3", the same walk."""

    def __init__(self) -> None:
        self._walks: list[tuple[float, float, set[str]]] = []
        #: a device's sensor time on one time base for all units (the host's clock; NaN where
        #: not known): the units' sensor times each start at their own first sample, a unit
        #: that connected 30 s after the other 30 s apart. Set by the run; without it, or when
        #: it does not know a device, sensor time.
        self.to_common: Callable[[str, float], float] | None = None

    def number(self, device: str, start_s: float, end_s: float) -> int:
        """The session number (from 0) of ``device``'s walk from ``start_s`` to ``end_s``."""
        if self.to_common is not None:
            a, b = self.to_common(device, start_s), self.to_common(device, end_s)
            if math.isfinite(a) and math.isfinite(b):
                start_s, end_s = a, b
        best, best_overlap = -1, 0.0
        for k, (a, b, devices) in enumerate(self._walks):
            overlap = min(b, end_s) - max(a, start_s)
            if device not in devices and overlap > best_overlap:
                best, best_overlap = k, overlap
        if best < 0:
            self._walks.append((start_s, end_s, {device}))
            return len(self._walks) - 1
        a, b, devices = self._walks[best]
        devices.add(device)
        self._walks[best] = (min(a, start_s), max(b, end_s), devices)
        return best


def labels_that_may_name(labels: Sequence[Label], start_s: float, end_s: float) -> list[Label]:
    """``labels`` without the protocol's baseline steps that ended in the first half of the
    walk ``[start_s, end_s]`` (see :func:`label_for`)."""
    half = 0.5 * (end_s - start_s)
    return [
        lab
        for lab in labels
        if not (lab.kind == "baseline" and lab.end_s is not None and lab.end_s < start_s + half)
    ]


def label_for(labels: list[Label], start_s: float, end_s: float, index: int) -> str:
    """The label overlapping [start_s, end_s] most (ties go to the latest), else the label in
    force when the walk started, else ``walk N`` (N = index + 1: the session's walk number,
    :class:`SessionWalks`).

    A protocol's baseline step that ended in the first half of the walk does not name it:
    the walk took the first stride out of that standing before the step ended (its first
    stride starts in the stance the subject set off from). With no step after it (the
    protocol was complete) every later walk was named "baseline"; a baseline in force for
    most of the walk still names it (the subject set off and no one pressed Next)."""
    best = None
    best_overlap = 0.0
    labels = labels_that_may_name(labels, start_s, end_s)
    for lab in labels:
        lab_end = math.inf if lab.end_s is None else lab.end_s
        overlap = min(end_s, lab_end) - max(start_s, lab.start_s)
        if lab.start_s <= start_s and lab_end >= end_s:
            overlap = end_s - start_s + 1e-9  # in force for the whole walk
        if overlap > 0 and overlap >= best_overlap:
            best, best_overlap = lab, overlap
    if best is None:
        # a label set during the baseline before the walk names it
        before = [lab for lab in labels if lab.start_s <= start_s]
        if before and (before[-1].end_s is None or before[-1].end_s >= start_s):
            return before[-1].text
        return f"walk {index + 1}"
    return best.text


def contact_times(
    strides: list[Stride], timing: list[bool], linked: list[bool] | None = None
) -> list[float]:
    """Per stride, the time it counts for in the walk's timing by the initial contacts (NaN:
    its duration counts).

    A timed stride counts from the previous initial contact to its own
    (``initial_contact_s``); over consecutive strides these add up to the span between the
    outer two contacts, so only those two instants count. A heel strike is a sharp instant,
    while the mid-stance (the middle of the stance's flattest angular rate, where the stride's
    duration is cut) moves with what the limb does in the stance: on the simulated ankle at
    204.8 Hz it lies 50-80 ms before the true middle of a straight stance, 120-140 ms before it
    in the corner of a rectangle and 15-25 ms before it in the stance before the corner, while
    the contacts are within a few ms. Strides without a contact are bridged: the interval from
    the last contact to the next one is shared among the strides it covers in proportion to
    their durations. It is not used (those strides keep their durations) when it is not
    between half and twice their summed duration (a contact from the wrong feature, a pause)
    nor across a stride not timed or one that does not follow its predecessor
    (``linked[i]`` false: the walk's first stride, the first after a filter restart).
    """
    n = len(strides)
    linked = [i > 0 for i in range(n)] if linked is None else linked
    out = [math.nan] * n
    anchor = math.nan  # the last initial contact the next timed strides can count from
    run: list[int] = []  # timed strides since it
    for i, s in enumerate(strides):
        if not linked[i]:
            anchor, run = math.nan, []
        ic = s.initial_contact_s
        if not timing[i]:
            anchor, run = ic, []
            continue
        run.append(i)
        if not math.isfinite(ic):
            continue
        span = ic - anchor
        total = sum(strides[j].duration_s for j in run)
        if math.isfinite(span) and 0.5 * total < span < 2.0 * total:
            for j in run:
                out[j] = span * strides[j].duration_s / total
        anchor, run = ic, []
    return out


#: a timed stride shorter than this share of the walk's median stride is a piece of a split
#: stride (a U-turn's shuffle steps), not a gait cycle of its own
FRAGMENT_SHARE = 0.6
#: a timed stride this many times the median or longer holds more than one gait cycle
MERGED_SHARE = 1.75


def gait_cycles(durations: Sequence[float]) -> float:
    """How many gait cycles strides of these durations span: one per stride, but strides
    shorter than :data:`FRAGMENT_SHARE` of the median count together as the cycles their
    summed time makes up, and one of :data:`MERGED_SHARE` of the median or more as the cycles
    it holds (two strides read as one, or a contact missed and bridged); at least one cycle in
    all."""
    if not durations:
        return 1.0
    median = statistics.median(durations)
    if median <= 0:
        return float(len(durations))
    cycles, short = 0.0, 0.0
    for d in durations:
        if d < FRAGMENT_SHARE * median:
            short += d
        elif d >= MERGED_SHARE * median:
            cycles += round(d / median)
        else:
            cycles += 1.0
    return max(1.0, cycles + round(short / median))


#: an end stride slower than this share of the walk's median is no walking stride (a stop's
#: shuffles, a step aside after the walk), nor one shorter than ``END_LENGTH_SHARE`` of the median
#: length or quicker than :data:`FRAGMENT_SHARE` of its duration
END_SLOW_SHARE = 1.3
END_LENGTH_SHARE = 0.5


def untime_ends_not_walked(strides: Sequence[Stride], timing: list[bool]) -> None:
    """Take off the timed strides at each end of a walk that are no walking strides (in
    place; at most half of them, and at least three stay). The shuffles after a real
    out-and-back walk, in the same walk because the subject never stood long enough, timed the
    walk 104.5 steps/min on one foot and 118.5 on the other against about 124."""
    timed = [i for i, ok in enumerate(timing) if ok]
    if len(timed) < 5:
        return
    dur = statistics.median_high(strides[i].duration_s for i in timed)
    length = statistics.median_high(strides[i].length_m for i in timed)

    def walked(i: int) -> bool:
        d, m = strides[i].duration_s, strides[i].length_m
        return (
            FRAGMENT_SHARE * dur <= d <= END_SLOW_SHARE * dur and not m < END_LENGTH_SHARE * length
        )

    # from each end to the first two walking strides in a row (one alone among shuffles is no
    # walk yet), taking off at most half of the timed strides
    lo, hi = 0, len(timed) - 1
    keep = max(3, (len(timed) + 1) // 2)
    while hi - lo >= keep and not (walked(timed[lo]) and walked(timed[lo + 1])):
        lo += 1
    while hi - lo >= keep and not (walked(timed[hi]) and walked(timed[hi - 1])):
        hi -= 1
    for i in timed[:lo] + timed[hi + 1 :]:
        timing[i] = False


def summarise_walk(
    device: str,
    index: int,
    label: str,
    strides: list[Stride],
    *,
    start_xy_m: tuple[float, float],
    timing: list[bool] | None = None,
    filter_restarts: int = 0,
    timed_s: list[float] | None = None,
) -> Walk:
    """The :class:`Walk` summary of ``strides`` (in time order).

    ``timing[i]`` says whether stride ``i`` counts for the step frequency and mean duration (by
    default all do); ``timed_s[i]``, when given and finite, is the time it counts for instead of
    its duration (:func:`contact_times`). Step frequency counts both feet:
    ``120 / mean stride duration`` in steps per minute. ``closure_error_m`` is the distance
    from the walk's start to its end point, NaN when the filter restarted inside the walk
    (``filter_restarts``: the positions before and after a restart are not connected).
    """
    if not strides:
        raise ValueError("a walk needs at least one stride")
    timing = [True] * len(strides) if timing is None or not any(timing) else timing
    times = [math.nan] * len(strides) if timed_s is None else timed_s
    timed = [s for s, t in zip(strides, timing, strict=True) if t]
    # mean duration of consecutive timed strides = span / count (exact, order-independent);
    # the count in gait cycles: strides split into pieces (in a U-turn) count as the cycles
    # their time makes up, not one each (a real walk read 119 steps/min on one foot, 104.5 on
    # the other)
    spans = [
        c if math.isfinite(c) else s.duration_s
        for s, t, c in zip(strides, timing, times, strict=True)
        if t
    ]
    duration = sum(spans) / gait_cycles(spans)
    lengths = [s.length_m for s in strides]
    velocities = [s.velocity_mps for s in timed]
    end_xy = strides[-1].position_xy_m
    closure = (
        math.nan
        if filter_restarts
        else math.hypot(end_xy[0] - start_xy_m[0], end_xy[1] - start_xy_m[1])
    )
    return Walk(
        device=device,
        index=index,
        label=label,
        start_s=strides[0].start_s,
        end_s=strides[-1].end_s,
        strides=len(strides),
        step_frequency_ppm=120.0 / duration if duration > 0 else math.nan,
        stride_duration_s=duration,
        mean_stride_length_m=sum(lengths) / len(lengths),
        mean_stride_velocity_mps=sum(velocities) / len(velocities),
        distance_m=sum(lengths),
        start_xy_m=(float(start_xy_m[0]), float(start_xy_m[1])),
        end_xy_m=(float(end_xy[0]), float(end_xy[1])),
        closure_error_m=closure,
        filter_restarts=filter_restarts,
    )


class WalkSplitter:
    """Groups strides into walks at standing baselines, incrementally.

    Parameters
    ----------
    device
        The device label stamped on the walks.
    settings
        :class:`WalkSettings`.
    """

    def __init__(
        self,
        device: str,
        settings: WalkSettings | None = None,
        session: SessionWalks | None = None,
    ) -> None:
        self.device = device
        self.settings = settings or WalkSettings()
        #: the run's walk numbers (one per splitter when the unit is analysed alone)
        self.session = session or SessionWalks()
        self._numbers: list[int] = []  # per walk index, its session number
        self.labels: list[Label] = []
        self.walks: list[Walk] = []
        self._open = _OpenWalk()
        self._in_baseline = False  # a baseline is in progress (strides after it are edge strides)
        self._after_baseline = True  # the next stride starts at a baseline (or input start)
        self._baseline_start_s = -math.inf
        self._restarted = False  # the filter restarted since the last stride

    @property
    def current_index(self) -> int:
        """Index of the walk the next stride belongs to."""
        return len(self.walks)

    def add_label(self, label: Label) -> None:
        """A session label came into force, or closed (its open version is replaced)."""
        merge_label(self.labels, label)

    def add_stride(
        self, stride: Stride, *, start_xy_m: tuple[float, float] | None = None
    ) -> Stride:
        """Add a finished stride to the walk in progress; returns it with ``walk`` set.

        ``start_xy_m`` is the position at the stride's start (defaults to the previous stride's
        end, or for the first stride, its end point minus its displacement along
        ``heading_deg``).
        """
        walk = self._open
        index = self.current_index
        stamped = stride if stride.walk == index else replace(stride, walk=index)
        if start_xy_m is None:
            if walk.strides:
                start_xy_m = walk.strides[-1].position_xy_m
            else:
                h = math.radians(stride.heading_deg)
                start_xy_m = (
                    stride.position_xy_m[0] - stride.length_m * math.cos(h),
                    stride.position_xy_m[1] - stride.length_m * math.sin(h),
                )
        if not walk.strides:
            walk.start_xy_m = (float(start_xy_m[0]), float(start_xy_m[1]))
        edge = self._after_baseline
        walk.linked.append(bool(walk.strides) and not self._restarted)
        if self._restarted and walk.strides:
            walk.restarts += 1
        self._restarted = False
        walk.strides.append(stamped)
        walk.edge.append(edge)
        self._after_baseline = False
        return stamped

    def still(self, start_s: float, now_s: float) -> Walk | None:
        """A still phase has lasted from ``start_s`` to ``now_s`` (so far).

        Returns the walk it closes, if it just became a baseline and a walk was in progress.
        """
        if now_s - start_s < self.settings.baseline_min_s - 1e-9:
            return None
        if self._in_baseline and start_s == self._baseline_start_s:
            return None
        self._in_baseline = True
        self._baseline_start_s = start_s
        self._after_baseline = True
        return self._close()

    def restart(self, gap_start_s: float = math.nan, gap_end_s: float = math.nan) -> Walk | None:
        """The position was anchored anew (the filter restarted after a data gap from
        ``gap_start_s`` to ``gap_end_s``, keeping its last position and heading, the motion over
        the gap unseen). If the walk in progress goes on after it, its start and end are not
        connected: its closure is not known. A label change in the gap closes the walk in
        progress first (:meth:`gap`), which is returned."""
        walk = self.gap(gap_start_s, gap_end_s)
        if walk is None:
            self._restarted = True
        return walk

    def gap(self, gap_start_s: float, gap_end_s: float) -> Walk | None:
        """A data gap from ``gap_start_s`` (its last sample before) to ``gap_end_s``. A session
        label that began or ended inside it says the walk before it ended there (the subject
        stood and walked the next, unseen): the walk in progress is closed and returned (a
        link down for a minute had joined two protocol walks into one row under the second's
        label). Without a label change the gap splits nothing: a walk goes on through it."""
        # from the gap's last sample on: a label set while the link is down is stamped with
        # the newest sample's time, the gap's start (the panel's Next, an LSL marker)
        if self._open.strides and any(
            gap_start_s <= t < gap_end_s
            for lab in self.labels
            for t in (lab.start_s, lab.end_s)
            if t is not None
        ):
            return self._close()
        return None

    def end_still(self) -> None:
        """The still phase in progress ended (walking resumes)."""
        self._in_baseline = False

    def finish(self) -> Walk | None:
        """End of input: close the walk in progress (if it has enough strides)."""
        return self._close()

    def _close(self) -> Walk | None:
        walk = self._open
        self._open = _OpenWalk()
        self._restarted = False  # a restart before the next walk's first stride breaks nothing
        if len(walk.strides) < max(1, self.settings.min_strides):
            return None
        # the last stride ends in the baseline (or input end): it is an edge stride too
        timing = [not e for e in walk.edge]
        if self._in_baseline and timing:
            timing[-1] = False
        trim = self.settings.steady_state_trim
        timed = [i for i, ok in enumerate(timing) if ok]
        if trim > 0 and len(timed) >= 2 * trim + 3:
            for i in timed[:trim] + timed[-trim:]:
                timing[i] = False
        untime_ends_not_walked(walk.strides, timing)
        if not any(timing):
            timing = [True] * len(walk.strides)
        index = self.current_index
        start_s, end_s = walk.strides[0].start_s, walk.strides[-1].end_s
        self._numbers.append(self.session.number(self.device, start_s, end_s))
        label = label_for(self.labels, start_s, end_s, self.number(index))
        assert walk.start_xy_m is not None
        timed_s = (
            contact_times(walk.strides, timing, walk.linked)
            if self.settings.contact_timing
            else None
        )
        summary = summarise_walk(
            self.device,
            index,
            label,
            walk.strides,
            start_xy_m=walk.start_xy_m,
            timing=timing,
            filter_restarts=walk.restarts,
            timed_s=timed_s,
        )
        self.walks.append(summary)
        return summary

    def number(self, index: int) -> int:
        """The session number of the unit's walk ``index`` (of the walk in progress: the next
        number the unit would take, as without other units)."""
        if index < len(self._numbers):
            return self._numbers[index]
        return max(self._numbers, default=-1) + 1 + (index - len(self._numbers))

    @property
    def pending_strides(self) -> list[Stride]:
        """Strides of the walk in progress (not yet summarised)."""
        return list(self._open.strides)
