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
  toe leaves the floor, then the swing turns it toe-up. TC is the sharpest change of the
  acceleration (the largest jerk) between ``foot_tc_before_s`` before the toe-down peak of the
  rate (its last deep minimum before the swing peak) and the rate's turn to toe-up: the instant
  the floor's push vanishes.

Ankle (shank) sensor, after Aminian et al. 2002 and Salarian et al. 2004: the shank's swing peak
is flanked by a minimum of the sagittal rate just after toe-off and one around heel strike. Each
minimum is a coarse instant, refined by the largest jerk within a window around it
(``ankle_tc_window_s`` / ``ankle_ic_window_s``, before and after): the loss of the push-off
force and the heel-strike impact. The toe-off minimum lags toe-off, so its window reaches back.

A "deep" minimum is a local minimum reaching ``minimum_depth`` of the lowest value searched: the
last one before the swing peak (not the stance's slow roll) and the first one after it.
The jerk is |Δa/Δt| between consecutive samples, placed at the middle of each interval, its
peak refined by a parabola through the neighbouring values.

Pure module: numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shimmerlive.records import FloatArray

__all__ = ["ContactParams", "Contacts", "find_contacts", "jerk_magnitude"]


@dataclass(frozen=True, slots=True)
class ContactParams:
    """Settings of the contact detection (seconds and deg/s; see the module docstring).

    ``placement`` is ``"ankle"`` for a shank sensor, anything else is a foot sensor.
    ``min_swing_rate_dps``: a stride whose swing peak is lower has no contacts. The windows
    were set on the real walk's right foot at 204.8 Hz (foot) and on the simulator's tuning seed
    (ankle), and are used unchanged at every rate.
    """

    placement: str = "foot"
    min_swing_rate_dps: float = 50.0
    foot_tc_before_s: float = 0.02
    ankle_tc_window_s: tuple[float, float] = (0.06, 0.01)
    ankle_ic_window_s: tuple[float, float] = (0.04, 0.06)
    minimum_depth: float = 0.5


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
    return 0.5 * (t_s[1:] + t_s[:-1]), np.sqrt(np.einsum("ij,ij->i", d, d))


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


def _jerk_peak(
    jerk: tuple[FloatArray, FloatArray], around: float, window: tuple[float, float]
) -> float:
    t, mag = jerk
    lo = max(int(t.searchsorted(around - window[0])), 0)
    hi = min(int(t.searchsorted(around + window[1], side="right")), len(t))
    if hi - lo < 1:
        return around
    j = lo + int(mag[lo:hi].argmax())
    return _peak_time(t, mag, j)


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
    jerk = jerk_magnitude(t, np.asarray(acc, dtype=float)) if acc is not None else None
    ankle = params.placement.strip().lower() == "ankle"
    # toe-off: the rate's minimum before the swing peak
    j_tc = _deep_minimum(w, 0, pk + 1, last=True, depth=params.minimum_depth)
    tc = _peak_time(t, w, j_tc)  # the minimum of w
    if jerk is not None:
        if ankle:
            tc = _jerk_peak(jerk, tc, params.ankle_tc_window_s)
        else:
            # between the toe-down peak and the swing's turn to toe-up
            up = ((w[j_tc:pk] < 0.0) & (w[j_tc + 1 : pk + 1] >= 0.0)).nonzero()[0]
            t_up = float(t[j_tc + int(up[0]) + 1]) if len(up) else float(t[pk])
            tc = _jerk_peak(jerk, tc, (params.foot_tc_before_s, t_up - tc))
    if ankle:
        j_ic = _deep_minimum(w, pk, n, last=False, depth=params.minimum_depth)
        ic = _peak_time(t, w, j_ic)
        if jerk is not None:
            ic = _jerk_peak(jerk, ic, params.ankle_ic_window_s)
    else:
        ic = _zero_down(t, w, pk)
    return Contacts(ic, tc, float(t[pk]))
