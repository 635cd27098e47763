"""Initial and terminal contact of one stride from the sagittal angular rate and the acceleration.

Both contacts are found inside a finished stride (mid-stance to mid-stance), so they cost no
latency beyond the stride's own. The signals are mounting-independent: the sagittal rate is the
angular rate about the horizontal axis left of the walking direction (toe up positive), and the
acceleration enters only as the magnitude of its rate of change (jerk), which does not depend on
how the sensor's axes sit on the limb.

Foot (instep) sensor, after Rampp et al. 2015 and the heel-rocker / toe-off mechanics:

- **Initial contact**: the foot swings toe-up until the heel strikes, then rolls toe-down onto
  the floor (the heel rocker). IC is where the sagittal rate crosses zero from positive to
  negative after the swing peak, interpolated between samples.
- **Terminal contact**: the foot rolls toe-down over the ball of the foot ever faster until the
  toe leaves the floor, then the swing turns it toe-up. When the floor's push vanishes the jerk
  (the rate of change of the acceleration) jumps up. TC is on the rise of the largest jerk
  between ``foot_tc_before_s`` before the toe-down peak of the rate (its last deep minimum
  before the swing peak) and the rate's turn to toe-up (see *jerk rise* below).

Ankle (shank) sensor, after Aminian et al. 2002 and Salarian et al. 2004: the shank's swing peak
is flanked by a minimum of the sagittal rate just after toe-off and one around heel strike. Each
minimum is a coarse instant, refined within a window around it (``ankle_tc_window_s`` /
``ankle_ic_window_s``, before and after). The toe-off minimum lags toe-off, so its window
reaches back. TC is the jerk rise (the loss of the push-off force), as for the foot. IC is the
largest jerk while the acceleration's magnitude grows: the heel-strike impact building up. The
impact's end (the heel pad compressed, the acceleration falling back) is as sharp, lies one
compression time (tens of ms) later and can be the larger jerk (in the simulator's heel-pad
model it often is at slow cadences); the magnitude's fall tells it apart.

A "deep" minimum is a local minimum reaching ``minimum_depth`` of the lowest value searched: the
last one before the swing peak (not the stance's slow roll) and the first one after it.
The jerk is |Δa/Δt| between consecutive samples (the magnitude of the interval's mean jerk,
exactly), placed at the middle of each interval; a peak is refined by a parabola through its
neighbours.

*Jerk rise*: from the largest jerk in the window, back down its rise to the local minimum
before it; TC is where the jerk, linearly interpolated between the interval middles, crosses
``tc_rise_level`` (L) of the way from that minimum to the peak. A jump of the jerk at an
instant inside a sampling interval makes that interval's value a mix of the two levels in
proportion to where the jump lies, so the crossing recovers the instant to a fraction of a
sample: 2√L − 1.5 … 1.5 − 2√(1 − L) samples after it (±0.09 at L = 0.5, 0.11 … 0.32 at 0.65),
where the largest sampled value lies half a sample to one and a half samples after it (a delay
that grows as the rate falls: +5 ms at 204.8 Hz, +10 ms at 51.2 Hz on the simulated toe-off).
On a gradual rise (the real walk's toe-off, where the jerk climbs over about 10 ms and the
motion-capture toe-off lies near its top) the crossing sits before the peak; L = 0.65 is the
compromise between the two (see ``ContactParams``).

Pure module: numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shimmerlive.algorithms.common import einsum
from shimmerlive.records import FloatArray

__all__ = ["ContactParams", "Contacts", "find_contacts", "jerk_magnitude"]


@dataclass(frozen=True, slots=True)
class ContactParams:
    """Settings of the contact detection (seconds and deg/s; see the module docstring).

    ``placement`` is ``"ankle"`` for a shank sensor, anything else is a foot sensor.
    ``min_swing_rate_dps``: a stride whose swing peak is lower has no contacts; nor has one
    whose contacts would leave a swing shorter than ``min_swing_s`` (no walking step swings
    that briefly: the contacts were taken from the wrong features, e.g. a late rate peak in a
    turn put the toe-off just before the heel strike). The windows
    were set on the real walk's right foot at 204.8 Hz (foot) and on the simulator's tuning seed
    (ankle), and are used unchanged at every rate. ``tc_rise_level`` was chosen on the same
    tuning cells (the real right foot at 204.8 Hz and the simulator's seed 1 at every rate,
    cadence and placement) as the level whose worst mean TC bias is the smallest.
    """

    placement: str = "foot"
    min_swing_rate_dps: float = 50.0
    foot_tc_before_s: float = 0.02
    ankle_tc_window_s: tuple[float, float] = (0.06, 0.01)
    ankle_ic_window_s: tuple[float, float] = (0.04, 0.06)
    minimum_depth: float = 0.5
    tc_rise_level: float = 0.65
    min_swing_s: float = 0.1


@dataclass(frozen=True, slots=True)
class Contacts:
    """The contacts of one stride (``nan`` when not found) and the swing peak's time."""

    initial_s: float
    terminal_s: float
    swing_peak_s: float


NO_CONTACTS = Contacts(math.nan, math.nan, math.nan)


def jerk_magnitude(t_s: FloatArray, acc: FloatArray) -> tuple[FloatArray, FloatArray]:
    """|Δa / Δt| between consecutive samples (m/s³) and the middle of each interval."""
    if len(t_s) < 2:
        return np.empty(0), np.empty(0)
    dt = np.maximum(t_s[1:] - t_s[:-1], 1e-9)
    d = (acc[1:] - acc[:-1]) / dt[:, None]
    return 0.5 * (t_s[1:] + t_s[:-1]), np.sqrt(einsum("ij,ij->i", d, d))


def _peak_time(t: FloatArray, y: FloatArray, j: int) -> float:
    """Time of the extremum at sample ``j``, refined by a parabola through its neighbours.

    The same for ``y`` and ``−y``: the parabola's vertex does not depend on the sign."""
    if 0 < j < len(y) - 1:
        ym, y0, yp = y[j - 1 : j + 2].tolist()
        d = ym - 2.0 * y0 + yp
        if d != 0.0:
            off = 0.5 * (ym - yp) / d
            if -1.0 <= off <= 1.0:
                tm, t0, tp = t[j - 1 : j + 2].tolist()
                return t0 + off * (tp - t0 if off > 0 else t0 - tm)
    return float(t[j])


def _window(t: FloatArray, around: float, window: tuple[float, float]) -> tuple[int, int]:
    lo = max(int(t.searchsorted(around - window[0])), 0)
    hi = min(int(t.searchsorted(around + window[1], side="right")), len(t))
    return lo, hi


def _rising_jerk_peak(
    jerk: tuple[FloatArray, FloatArray],
    rising: FloatArray,
    around: float,
    window: tuple[float, float],
) -> float:
    """Time of the largest jerk within ``window`` (before, after) of ``around`` among the
    intervals where ``rising`` (one bool per interval) is true; refined by a parabola only when
    both neighbours rise too (the falling side belongs to another phase of the signal)."""
    t, mag = jerk
    lo, hi = _window(t, around, window)
    masked = np.where(rising[lo:hi], mag[lo:hi], 0.0)
    if not len(masked) or np.maximum.reduce(masked) <= 0.0:
        return around
    j = lo + int(masked.argmax())
    if 0 < j < len(mag) - 1 and rising[j - 1] and rising[j + 1]:
        return _peak_time(t, mag, j)
    return float(t[j])


def _jerk_rise(
    jerk: tuple[FloatArray, FloatArray], around: float, window: tuple[float, float], level: float
) -> float:
    """Where the largest jerk within ``window`` of ``around`` crosses ``level`` of its rise
    (from the local minimum before it to the peak), interpolated; the peak's time when the
    window holds no rise."""
    t, mag = jerk
    lo, hi = _window(t, around, window)
    if hi - lo < 1:
        return around
    seg = mag[lo:hi]
    j = int(seg.argmax())
    b = j
    while b > 0 and seg[b - 1] < seg[b]:
        b -= 1
    if b == j:
        return _peak_time(t, mag, lo + j)
    target = min(float(seg[b] + min(max(level, 0.0), 1.0) * (seg[j] - seg[b])), float(seg[j]))
    k = b + 1 + int((seg[b + 1 : j + 1] >= target).argmax())  # the first at or above it
    y0, y1 = float(seg[k - 1]), float(seg[k])
    frac = (target - y0) / (y1 - y0)
    return float(t[lo + k - 1] + frac * (t[lo + k] - t[lo + k - 1]))


def _zero_down(t: FloatArray, w: FloatArray, start: int) -> float:
    """First positive-to-negative crossing of ``w`` from ``start`` on (interpolated)."""
    idx = ((w[start + 1 :] <= 0.0) & (w[start:-1] > 0.0)).nonzero()[0]
    if not len(idx):
        return math.nan
    j = start + int(idx[0])
    frac = w[j] / (w[j] - w[j + 1])
    return float(t[j] + frac * (t[j + 1] - t[j]))


def _deep_minimum(w: FloatArray, lo: int, hi: int, *, last: bool, depth: float) -> int:
    """The last (or first) local minimum of ``w[lo:hi]`` that reaches ``depth`` × the lowest
    value there; the lowest sample when there is no such local minimum."""
    seg = w[lo:hi]
    j_min = int(seg.argmin())
    low = float(seg[j_min])
    if len(seg) < 3 or low >= 0.0:
        return lo + j_min
    inner = seg[1:-1]
    idx = ((inner <= seg[:-2]) & (inner <= seg[2:]) & (inner <= depth * low)).nonzero()[0]
    if not len(idx):
        return lo + j_min
    return lo + 1 + int(idx[-1] if last else idx[0])


def find_contacts(
    t_s: FloatArray,
    w_up_dps: FloatArray,
    acc: FloatArray | None,
    params: ContactParams,
) -> Contacts:
    """Terminal contact (toe-off at the stride's start) and initial contact (heel strike at its
    end) of one stride.

    Parameters
    ----------
    t_s
        Sample times of the stride, from the mid-stance it starts at to the one it ends at.
    w_up_dps
        Sagittal angular rate (toe up positive), deg/s, same length.
    acc
        Acceleration (any fixed frame, m/s²), shape (n, 3), or ``None``: then the gyroscope
        instants are not refined.
    params
        :class:`ContactParams`.
    """
    n = len(t_s)
    if n < 4:
        return NO_CONTACTS
    w = np.asarray(w_up_dps, dtype=float)
    pk = int(w.argmax())
    if w[pk] < params.min_swing_rate_dps or pk == 0:
        return NO_CONTACTS
    t = np.asarray(t_s, dtype=float)
    a = np.asarray(acc, dtype=float) if acc is not None else None
    jerk = jerk_magnitude(t, a) if a is not None else None
    ankle = params.placement.strip().lower() == "ankle"
    # toe-off: the rate's minimum before the swing peak
    j_tc = _deep_minimum(w, 0, pk + 1, last=True, depth=params.minimum_depth)
    tc = _peak_time(t, w, j_tc)  # the minimum of w
    if jerk is not None:
        if ankle:
            window = params.ankle_tc_window_s
        else:
            # between the toe-down peak and the swing's turn to toe-up
            up = ((w[j_tc:pk] < 0.0) & (w[j_tc + 1 : pk + 1] >= 0.0)).nonzero()[0]
            t_up = float(t[j_tc + int(up[0]) + 1]) if len(up) else float(t[pk])
            window = (params.foot_tc_before_s, t_up - tc)
        tc = _jerk_rise(jerk, tc, window, params.tc_rise_level)
    if ankle:
        j_ic = _deep_minimum(w, pk, n, last=False, depth=params.minimum_depth)
        ic = _peak_time(t, w, j_ic)
        if jerk is not None and a is not None:
            norm = np.sqrt(einsum("ij,ij->i", a, a))
            ic = _rising_jerk_peak(jerk, norm[1:] > norm[:-1], ic, params.ankle_ic_window_s)
    else:
        ic = _zero_down(t, w, pk)
    if ic - tc < params.min_swing_s:  # also False when either is NaN
        return NO_CONTACTS
    return Contacts(ic, tc, float(t[pk]))
