"""How high above the ankle joint an ankle sensor sits, estimated from the walk itself.

A sensor on the shank is not still in stance: the shank pivots about the ankle joint over the
planted foot, so the filter's zero-velocity update takes the sensor's velocity to be the pivot
velocity ``ω × r`` (docs/algorithms.md). A wrong ``r`` gives every stride the same wrong
velocity at both its ends, which no update can see, and the strides come out short or long
(3–8 cm at 120 steps/min for a sensor 15 cm above the joint taken to be 8 cm; validation (b)).

Around mid-stance the foot is flat and the joint still, so the sensor moves as a point of a
rigid body turning about a fixed point: in the sensor's axes its acceleration is
``α × r + ω × (ω × r)`` (``ω`` the angular rate, ``α`` its derivative), and the accelerometer
measures that plus gravity, which the filter's attitude removes. With ``r = L·u``, ``u`` the
vertical at mid-stance in the sensor's axes (the current model's lever arm is vertical), each
walking stance gives a least-squares line through the samples of its update window (where the
pivot velocity is applied, around mid-stance, after the heel strike's ringing) for ``L``, with the
window's mean squared ``|α × u + ω × (ω × u)|`` as its weight. The estimate pools the last
``stances`` stances with the prior (the placement's 8 cm) as ``prior_weight`` of the same
weight, so a slow walk, where the shank hardly turns and the samples say little, keeps close to
the prior. A stance whose line puts the sensor below the joint or more than 30 cm above it was
not a pivot about a still joint (a step on the spot, a shuffle) and is left out.
"""

from __future__ import annotations

from bisect import bisect_left
from collections import deque
from itertools import accumulate
from operator import itemgetter

import numpy as np

from shimmerlive.algorithms.common import einsum
from shimmerlive.algorithms.ins import SegmentResult
from shimmerlive.records import FloatArray

#: half the span over which the angular rate is differenced (s)
DIFF_S = 0.02
#: the most a stance weighs, in medians of the stances' weights
WEIGHT_CAP = 3.0
#: a stance this far from the weighted median of the stances is left out of the mean (m)
OUTLIER_M = 0.04
#: a stance's own estimate outside [0, MAX_LEVER_M] is left out (m)
MAX_LEVER_M = 0.3

_first = itemgetter(0)


class LeverArmEstimate:
    """The running estimate of ``L`` (m) for one ankle unit (see the module docstring)."""

    def __init__(
        self, prior_m: float, *, prior_weight: float, stances: int, gravity_mps2: float
    ) -> None:
        self.prior_m = prior_m
        self.prior_weight = prior_weight
        self.g = gravity_mps2
        self.value = prior_m
        self._lines: deque[tuple[float, float]] = deque(maxlen=max(1, stances))  # (L, weight)

    def add(
        self,
        seg: SegmentResult,
        acc: FloatArray,
        ba: FloatArray,
        window: tuple[int, int],
        mid: int,
    ) -> float:
        """Take in the stance whose update window is the samples ``[start, stop)`` of ``seg``
        (``acc``: the segment's accelerometer samples, ``ba`` the bias the filter propagated
        them with, ``mid`` the mid-stance sample); returns the estimate now."""
        t = seg.t_s
        # α from rates DIFF_S apart on either side: differences of neighbouring samples at
        # 204.8 Hz are mostly the gyro's noise and counts, which would pull the line to 0
        k = max(1, round(DIFF_S / float(t[-1] - t[-2]))) if len(t) > 1 else 1
        lo, hi = max(k, window[0]), window[1] - k
        if hi - lo < 2:
            return self.value
        w, R = seg.rate_body_rps, seg.rotation
        wk = w[lo:hi]
        alpha = (w[lo + k : hi + k] - w[lo - k : hi - k]) / (
            t[lo + k : hi + k] - t[lo - k : hi - k]
        )[:, None]
        # the attitude corrected by this stance's update (its tilt error is what the samples'
        # gravity would otherwise leave in them): the same correction over the short window
        fix = seg.end_rotation @ R[-1].T
        up = fix[2] @ R[lo:hi]  # the vertical in the sensor's axes, sample by sample
        u = fix[2] @ R[mid]
        ux, uy, uz = u.tolist()
        # α × u + ω × (ω × u) = α [u]× + ω (ω·u) − u |ω|²
        au = alpha @ np.array([[0.0, -uz, uy], [uz, 0.0, -ux], [-uy, ux, 0.0]])
        au += wk * (wk @ u)[:, None]
        au -= u * einsum("ij,ij->i", wk, wk)[:, None]
        b = acc[lo:hi] - ba - self.g * up  # acceleration, sensor axes
        n = len(au)
        s = float(einsum("ij,ij->", au, b)) / n
        q = float(einsum("ij,ij->", au, au)) / n
        if q > 0 and 0.0 <= s / q <= MAX_LEVER_M:
            self._lines.append((s / q, q))
            self.value = self._pooled()
        return self.value

    def _pooled(self) -> float:
        """The weighted mean of the stances' estimates and the prior, each stance's weight capped
        at :data:`WEIGHT_CAP` medians (a window that caught a jolt, such as the last step into
        standing, has a strong but wrong line), leaving out the stances more than
        :data:`OUTLIER_M` from the weighted median."""
        # in plain Python: at most a few tens of numbers, for which numpy's calls cost more
        # than the arithmetic
        # (list comprehensions rather than generators, an itemgetter rather than a lambda: the
        # same numbers in the same order, a third less time)
        ws = sorted([q for _, q in self._lines])
        m = len(ws)
        cap = WEIGHT_CAP * (ws[m // 2] if m % 2 else 0.5 * (ws[m // 2 - 1] + ws[m // 2]))
        pairs = [(v, cap if cap < q else q) for v, q in self._lines]  # min(q, cap)
        pairs.append((self.prior_m, self.prior_weight))
        ordered = sorted(pairs, key=_first)
        cum = list(accumulate([q for _, q in ordered]))
        median = ordered[bisect_left(cum, 0.5 * cum[-1])][0]
        kept = [p for p in pairs[:-1] if abs(p[0] - median) <= OUTLIER_M]
        kept.append(pairs[-1])  # the prior always counts
        return sum([v * q for v, q in kept]) / sum([q for _, q in kept])
