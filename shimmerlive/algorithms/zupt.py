"""Zero-velocity detection: the SHOE/GLRT statistic, an adaptive threshold and a stance
segmenter with hysteresis, long-stance handling and a forced update per stride.

SHOE (Skog et al. 2010), over a centred window of ``W = 2h + 1`` samples::

    T_k = 1/W Σ_j ( ‖a_j − g ā_k/‖ā_k‖‖² / σ_a² + ‖ω_j‖² / σ_ω² )

with ``σ_a`` and ``σ_ω`` tolerances in physical units (m/s², deg/s), so ``T ≈ 1`` means "moving
about as much as the tolerances". The threshold adapts to the gait: in log space it sits a
fraction ``κ`` of the way from the lowest statistic of the last ``adapt_window_s`` (the stance
floor) to the highest (the swing peak), clamped to ``[γ_min, γ_max]``. On the foot the floor is
near zero; on the ankle, where the shank rotates over the planted foot and stance is never still,
the floor rises and the threshold follows it.

Every window is in seconds and converted with the nominal sample rate, so the same settings work
from 51.2 to 1024 Hz. All computations are per-sample functions of a fixed neighbourhood (sliding
dot products, min/max filters), so results do not depend on how samples arrive in blocks.
"""

from __future__ import annotations

import functools
import math
from bisect import bisect_left
from dataclasses import dataclass
from typing import Literal

import numpy as np

from shimmerlive.algorithms.common import STANDARD_GRAVITY_MPS2, GrowableArrays, correlate, einsum
from shimmerlive.records import FloatArray

__all__ = ["Instant", "SegmenterEvent", "ShoeParams", "StanceClosed", "StanceSegmenter", "shoe"]

InstantKind = Literal["mid", "arrive", "still", "depart"]


@dataclass(frozen=True, slots=True)
class ShoeParams:
    """SHOE statistic and threshold, physical units (see module docstring)."""

    window_s: float = 0.1
    accel_sigma_mps2: float = 1.0
    gyro_sigma_dps: float = 20.0
    gamma_min: float = 1.0
    gamma_max: float = 300.0
    adapt_fraction: float = 0.5
    adapt_window_s: float = 2.5
    hysteresis: float = 2.0
    gravity_mps2: float = STANDARD_GRAVITY_MPS2


@functools.lru_cache(maxsize=8)
def _box(w: int) -> FloatArray:
    """The moving-average kernel of ``w`` samples (read-only, shared)."""
    k = np.full(w, 1.0 / w)
    k.flags.writeable = False
    return k


def shoe(
    acc: FloatArray, gyro_rps: FloatArray, h: int, p: ShoeParams
) -> tuple[FloatArray, FloatArray]:
    """SHOE statistic for samples ``h … n−h−1`` of ``acc``/``gyro_rps`` (``n − 2h`` values),
    and the windowed mean squared angular rate (rad²/s²) of the same samples.

    Also usable on whole recordings; each value depends only on its ``2h + 1`` neighbours.
    """
    w = 2 * h + 1
    k = _box(w)  # symmetric: correlating with it is convolving with it
    # the five window sums in one correlation over the rows laid end to end (each output is
    # one window's dot product, the same wherever the row sits; the windows across two rows
    # are dropped)
    n = len(acc)
    rows = np.empty((5, n))
    einsum("ij,ij->i", acc, acc, out=rows[0])
    rows[1:4] = acc.T
    einsum("ij,ij->i", gyro_rps, gyro_rps, out=rows[4])
    sums = correlate(rows.ravel(), k, "valid")  # 5 n − w + 1 values; row i at i n
    m_out = n - w + 1
    s2, ww = sums[:m_out], sums[4 * n :]
    m = sums[n : 4 * n].reshape(3, n)[:, :m_out].T.copy()  # window means of a, (n − 2h, 3)
    g = p.gravity_mps2
    acc_term = np.maximum(s2 - 2.0 * g * np.sqrt(einsum("ij,ij->i", m, m)) + g * g, 0.0)
    out: FloatArray = acc_term / p.accel_sigma_mps2**2 + ww / math.radians(p.gyro_sigma_dps) ** 2
    return out, ww


def _trailing_extreme(x: FloatArray, w: int, fold: np.ufunc, pad: float) -> FloatArray:
    """``fold`` (``np.minimum`` or ``np.maximum``) of ``x[j−w+1 … j]`` for ``j = w−1 …
    len(x)−1``, in O(n) (van Herk / Gil–Werman): over consecutive pieces of ``w`` values a
    running extreme from each piece's start and one from its end; each window spans the end of
    one piece and the start of the next. Exact: it only compares, and gives scipy's
    ``minimum_filter1d``/``maximum_filter1d`` values (zeros of either sign compare equal, so
    their sign may differ; the log statistic is never −0). Input with NaN goes to scipy's
    filter, whose result for it this does not copy (scipy is imported only then)."""
    n = len(x)
    if n < w:
        return np.empty(0)
    if np.isnan(x).any():
        from scipy.ndimage import maximum_filter1d, minimum_filter1d

        ext = minimum_filter1d if fold is np.minimum else maximum_filter1d
        nan_out: FloatArray = ext(x, w, mode="nearest")[w // 2 : n - (w - 1 - w // 2)]
        return nan_out
    pieces = -(-n // w)
    padded = np.full(pieces * w, pad)
    padded[:n] = x
    rows = padded.reshape(pieces, w)
    ahead = fold.accumulate(rows, axis=1).ravel()  # from each piece's start
    behind = fold.accumulate(rows[:, ::-1], axis=1)[:, ::-1].ravel()  # to each piece's end
    out: FloatArray = fold(behind[: n - w + 1], ahead[w - 1 : n])
    return out


def trailing_min(x: FloatArray, w: int) -> FloatArray:
    """Min of ``x[j−w+1 … j]`` for ``j = w−1 … len(x)−1``."""
    return _trailing_extreme(x, w, np.minimum, math.inf)


def trailing_max(x: FloatArray, w: int) -> FloatArray:
    """Max of ``x[j−w+1 … j]`` for ``j = w−1 … len(x)−1``."""
    return _trailing_extreme(x, w, np.maximum, -math.inf)


@dataclass(frozen=True, slots=True)
class Instant:
    """An update instant of the filter within a stance phase.

    ``mid`` is the mid-stance sample (lowest angular rate, the stride boundary), ``update`` the
    sample where the measurements apply (the end of the window ``[window_start, update]``).
    ``kind``: ``mid`` (an ordinary stance), ``arrive``/``still``/``depart`` (a long stance: its
    first mid-stance, updates while standing, its last mid-stance). ``forced`` marks an update
    forced into a stride with no detected stance.
    """

    kind: InstantKind
    mid: int
    update: int
    window_start: int
    stance_start: int
    forced: bool = False


@dataclass(frozen=True, slots=True)
class StanceClosed:
    """A detected zero-velocity phase, samples ``[start, stop)``."""

    start: int
    stop: int
    forced: bool = False


@dataclass(frozen=True, slots=True)
class Baseline:
    """A still phase that started at sample ``start`` has lasted until sample ``now``;
    ``missing`` samples were missing inside it (gaps the foot was still across, see
    :meth:`StanceSegmenter.gap`): it lasted ``now - start + missing`` sample periods."""

    start: int
    now: int
    missing: int = 0


SegmenterEvent = Instant | StanceClosed | Baseline


@dataclass(frozen=True, slots=True)
class SegmenterParams:
    """Timing rules of the stance segmenter, in seconds."""

    min_stance_s: float = 0.08
    min_swing_s: float = 0.15
    max_swing_s: float = 1.5
    force_factor: float = 20.0
    long_stance_s: float = 1.5
    standing_edge_s: float = 0.75
    still_interval_s: float = 2.5
    update_window_s: float = 0.1
    baseline_min_s: float = 5.0
    midstance_tolerance_dps: float = 5.0
    exit_ratio: float = 30.0  # also exit when T > threshold and T > ratio × the stance minimum


class StanceSegmenter:
    """Turns the SHOE statistic into stance phases and update instants, sample by sample.

    ``feed(T, thr, energy)`` takes the next values of the statistic, threshold and windowed
    angular-rate energy (the mid-stance criterion) and returns the events that became final, in
    time order. ``flush()`` closes what the end of input leaves open.
    """

    def __init__(
        self, params: SegmenterParams, sample_rate_hz: float, *, hysteresis: float = 2.0
    ) -> None:
        self.p = params
        self.hysteresis = hysteresis
        fs = sample_rate_hz
        self.fs = fs
        # up, not to the nearest: 0.08 s at 51.2 Hz rounded to 4 samples (78 ms) kept a dip of
        # two samples that the hysteresis held for four, in the first swing after standing
        self.n_min_stance = max(1, math.ceil(params.min_stance_s * fs - 1e-9))
        self.n_min_swing = max(1, round(params.min_swing_s * fs))
        self.n_max_swing = max(2, round(params.max_swing_s * fs))
        self.n_long = max(2, round(params.long_stance_s * fs))
        self.n_edge = max(1, min(self.n_long // 2, round(params.standing_edge_s * fs)))
        self.n_still = max(1, round(params.still_interval_s * fs))
        self.hw = max(1, round(0.5 * params.update_window_s * fs))
        # up, not to the nearest: the walk splitter checks n / fs ≥ baseline_min_s (rounded to
        # the nearest, 60.01 Hz gave 300 samples, 4.9992 s, and no walk was ever split)
        self.n_baseline = max(1, math.ceil(params.baseline_min_s * fs - 1e-9))
        self.tol_rps = math.radians(params.midstance_tolerance_dps)
        self.k = 0  # next sample index
        # statistic, angular-rate energy and threshold history (sample k at row k − base)
        self._hist = GrowableArrays({"T": (), "E": (), "thr": ()})
        self._lim = 0  # history visible to the helpers: up to the sample being decided
        self.in_stance = False
        self.s = 0  # current/pending stance start
        self.e = 0  # pending stance exit
        self.pending = False  # a stance has exited but may still merge
        self.last_exit = -(10**9)  # exit of the last real stance
        self.long_mode = False  # arrival emitted for the current stance
        self.last_update = -(10**9)
        self.baseline_sent = False
        #: gaps in the samples: (index of the first sample after the gap, samples missing)
        self._gaps: list[tuple[int, int]] = []
        self._breaks: set[int] = set()  # the gaps the filter does not bridge

    # -- gaps -----------------------------------------------------------------------------

    def gap(self, k: int, missing: int, *, bridged: bool = True) -> None:
        """``missing`` samples are missing just before sample ``k`` (a link gap, lost packets;
        announced before sample ``k`` is fed). A stance in progress on both sides of the gap
        (still before it and after it) that is standing (``long_stance_s`` of its own samples)
        counts them for its length as a standing baseline: the time the link was gone is time
        the foot stood, as its clock says (counted in samples only, 1 s of standing, a 5 s gap
        and 2.5 s of standing were no baseline, and two walks were one). A gap that is not
        ``bridged`` (the filter restarts after it) also ends the search for the mid-stance
        that ends the stride arriving into a standing."""
        if missing > 0 and k >= self.k:
            self._gaps.append((k, missing))
            if not bridged:
                self._breaks.add(k)

    def _missing(self, a: int, b: int) -> int:
        """Samples missing between samples ``a`` and ``b`` (gaps just before ``a+1 … b``)."""
        return sum(m for k, m in self._gaps if a < k <= b)

    def _baseline_due(self) -> int:
        """The sample at which the stance in progress becomes a baseline: ``n_baseline``
        sample periods after its start, counting the samples missing inside it, but not before
        it is standing in its own samples (``long_stance_s``: walking stances on both sides of
        a gap are no standing) nor before the first sample after such a gap (the foot seen
        still after it)."""
        due = self.s + self.n_baseline - 1
        for k, m in self._gaps:
            if self.s < k <= due:
                due = max(k, due - m)
        return max(due, self.s + self.n_long - 1)

    # -- helpers --------------------------------------------------------------------------

    def _argmin(self, seq: FloatArray, a: int, b: int) -> int:
        a = max(a, self.base)
        b = min(max(b, a + 1), self._lim)
        return a + int(seq[a - self.base : b - self.base].argmin())

    def _midstance(
        self, a: int, b: int, *, before: int | None = None, after: int | None = None
    ) -> int:
        """Mid-stance of the stance ``[a, b)``: the middle of the contiguous stretch around the
        lowest windowed RMS angular rate where the rate stays within ``midstance_tolerance_dps``
        of that lowest value (searched up to ``min_swing_s`` beyond the stance's ends, or
        ``before`` and ``after`` samples when given: a stance split at a hidden swing keeps its
        mid-stance out of that swing)."""
        lo = max(a - (self.n_min_swing if before is None else before), self.base)
        hi = min(b + (self.n_min_swing if after is None else after), self._lim)
        a = max(a, lo)
        b = min(max(b, a + 1), hi)
        rms = np.sqrt(self._E[lo - self.base : hi - self.base])
        j = (a - lo) + int(rms[a - lo : b - lo].argmin())
        ok = (rms <= rms[j] + self.tol_rps).tolist()
        i0 = j
        while i0 > 0 and ok[i0 - 1]:
            i0 -= 1
        i1 = j
        while i1 < len(ok) - 1 and ok[i1 + 1]:
            i1 += 1
        return lo + (i0 + i1) // 2

    def _stance_min(self, k: int) -> float:
        """Lowest statistic of the current stance up to sample ``k``."""
        a = max(self.s, self.base) - self.base
        return float(np.minimum.reduce(self._T[a : k - self.base + 1]))

    def _instant(self, kind: InstantKind, m: int, start: int, stop: int, *, forced: bool = False):
        u = min(m + self.hw, stop - 1) if not forced else m + self.hw
        u = max(u, m)
        w0 = max(start, m - self.hw) if not forced else m - self.hw
        w0 = min(w0, u)
        self.last_update = u
        return Instant(kind, m, u, w0, start, forced)

    def trim_before(self) -> int:
        """The earliest sample index the segmenter may still look at."""
        lo = self.k - self.n_max_swing - self.n_long - 2 * self.hw - 2
        if (self.in_stance or self.pending) and not self.long_mode:
            lo = min(lo, self.s)
        return max(0, lo)

    def _trim(self) -> None:
        self._hist.trim(self.trim_before(), 4096)

    @property
    def base(self) -> int:
        return self._hist.base

    @property
    def _T(self) -> FloatArray:
        arr: FloatArray = self._hist.__dict__["T"]
        return arr

    @property
    def _E(self) -> FloatArray:
        arr: FloatArray = self._hist.__dict__["E"]
        return arr

    @property
    def _thr(self) -> FloatArray:
        arr: FloatArray = self._hist.__dict__["thr"]
        return arr

    # -- stance life cycle ------------------------------------------------------------------

    def _hump(self, s: int, e: int) -> tuple[int, int] | None:
        """A swing hidden inside the stance ``[s, e)``: the longest run of at least
        ``min_swing_s`` whose statistic stays above ``exit_ratio`` × the lowest statistic on
        each side of it and reaches the threshold, each side holding ``min_stance_s``. A small
        turning step lifts the foot with a statistic near the threshold that the walk's full
        swings set: it leaves and re-enters in short blips that the merge rule joins into one
        long stance."""
        p = self.p
        if p.exit_ratio <= 0 or s < self.base or e - s < 2 * self.n_min_stance + self.n_min_swing:
            return None
        stat = self._T[s - self.base : e - self.base]
        thr = self._thr[s - self.base : e - self.base]
        n = len(stat)
        lo_pre = np.minimum.accumulate(stat)
        lo_post = np.minimum.accumulate(stat[::-1])[::-1]
        best: tuple[int, int] | None = None
        i = self.n_min_stance
        above = (stat > p.exit_ratio * np.maximum(lo_pre, lo_post)).tolist()
        while i < n - self.n_min_stance:
            if not above[i]:
                i += 1
                continue
            j = i
            while j < n - self.n_min_stance and above[j]:
                j += 1
            # the run [i, j): above both sides' lowest values before it and after it, and
            # reaching the threshold (as an exit must: a bump of 0.5 over a floor of 0.01 is
            # no swing)
            if (
                j - i >= self.n_min_swing
                and float(stat[i:j].min()) > p.exit_ratio * float(lo_pre[i - 1])
                and float(stat[i:j].min()) > p.exit_ratio * float(lo_post[j])
                and bool(np.any(stat[i:j] > thr[i:j]))
                and (best is None or j - i > best[1] - best[0])
            ):
                best = (i, j)
            i = j
        return None if best is None else (s + best[0], s + best[1])

    def _close(self, out: list[SegmenterEvent]) -> None:
        s, e = self.s, self.e
        self.pending = False
        if e - s < self.n_min_stance and not self.long_mode:
            return
        hump = None if self.long_mode else self._hump(s, e)
        if hump is not None:
            a, b = hump
            out.append(StanceClosed(s, a))
            out.append(self._instant("mid", self._midstance(s, a, after=0), s, a))
            s = b
        out.append(StanceClosed(s, e))
        if self.long_mode:
            lo = max(e - self.n_edge, self.last_update + 1)
            if lo < e:
                m = self._argmin(self._E, lo, e)
                out.append(self._instant("depart", m, s, e))
            else:
                # the last still update came at the stance's last sample: it is the departure
                # (without one, the stride leaving the standing was lost, once in 2.5 s of
                # sample positions)
                u = self.last_update
                out.append(Instant("depart", u - self.hw, u, max(s, u - self.hw), s))
        else:
            m = self._midstance(s, e, before=0 if hump is not None else None)
            out.append(self._instant("mid", m, s, e))
        self.last_exit = e
        self.long_mode = False
        self.baseline_sent = False

    def _start(self, k: int, out: list[SegmenterEvent]) -> None:
        # forced update when a "swing" lasted too long for one and holds a valley of the
        # statistic between two swings (each above the exit threshold for ``min_swing_s``)
        gap_a, gap_b = self.last_exit + self.n_min_swing, k - self.n_min_swing
        if self.last_exit >= 0 and k - self.last_exit > self.n_max_swing and gap_b > gap_a:
            m = self._argmin(self._T, gap_a, gap_b)
            i = m - self.base
            lo = max(self.last_exit, self.base) - self.base
            th = float(self._thr[i])
            exit_thr = self.hysteresis * th
            left = int(np.count_nonzero(self._T[lo:i] > exit_thr))
            right = int(np.count_nonzero(self._T[i : k - self.base] > exit_thr))
            valley = left >= self.n_min_swing and right >= self.n_min_swing
            if valley and float(self._T[i]) < self.p.force_factor * th:
                out.append(StanceClosed(m - self.hw, m + self.hw + 1, forced=True))
                out.append(self._instant("mid", m, m - self.hw, m + self.hw + 1, forced=True))
        self.in_stance = True
        self.s = k
        self.long_mode = False
        self.baseline_sent = False

    def feed(self, T: FloatArray, thr: FloatArray, energy: FloatArray) -> list[SegmenterEvent]:
        n = len(T)
        if len(thr) != n or len(energy) != n:
            raise ValueError("feed: T, thr and energy must have the same length")
        out: list[SegmenterEvent] = []
        k0 = self.k
        end = k0 + n
        self._hist.append(T=T, thr=thr, E=energy)
        # Only samples where the state can change are visited: an exit (statistic above the
        # exit threshold) in stance, an entry (below the threshold) out of stance, or a timing
        # rule coming due. Every skipped sample would have left the state as it was.
        stat = T
        exit_level = thr if self.p.exit_ratio > 0 else self.hysteresis * thr
        # candidate samples as offsets from k0, found by bisection from the last one taken
        exits = (stat > exit_level).nonzero()[0].tolist()
        entries = (stat < thr).nonzero()[0].tolist()
        n_exits, n_entries = len(exits), len(entries)
        ix = ie = 0
        k = k0
        while k < end:
            r = k - k0
            if self.in_stance:
                ix = bisect_left(exits, r, ix)
                nxt = exits[ix] + k0 if ix < n_exits else end
                if not self.long_mode:
                    nxt = min(nxt, self.s + self.n_long - 1)
                else:
                    nxt = min(nxt, self.last_update + self.n_still)
                if not self.baseline_sent:
                    nxt = min(nxt, self._baseline_due())
            else:
                ie = bisect_left(entries, r, ie)
                nxt = entries[ie] + k0 if ie < n_entries else end
                if self.pending:
                    nxt = min(nxt, self.e + self.n_min_swing)
            k = max(nxt, k)
            if k >= end:
                break
            self._step(k, float(stat[k - k0]), float(thr[k - k0]), out)
            k += 1
        self.k = end
        self._lim = end
        self._trim()
        if self._gaps:
            # a gap matters while a stance that began before it may still be in progress
            keep = self.s if (self.in_stance or self.pending) else end
            self._gaps = [g for g in self._gaps if g[0] > keep or g[0] >= end]
            self._breaks.intersection_update(g for g, _ in self._gaps)
        return out

    def _step(self, k: int, t: float, th: float, out: list[SegmenterEvent]) -> None:
        """The rules at sample ``k`` (statistic ``t``, threshold ``th``)."""
        self._lim = k + 1
        if self.in_stance:
            if t > self.hysteresis * th or (
                self.p.exit_ratio > 0 and t > th and t > self.p.exit_ratio * self._stance_min(k)
            ):
                self.in_stance = False
                self.pending = True
                self.e = k
        else:
            if t < th:
                if self.pending and k - self.e < self.n_min_swing:
                    self.in_stance = True  # merge: a short blip inside one stance
                    self.pending = False
                else:
                    if self.pending:
                        self._close(out)
                    self._start(k, out)
            elif self.pending and k - self.e >= self.n_min_swing:
                self._close(out)
        if self.in_stance:
            dur = k + 1 - self.s
            baseline_due = not self.baseline_sent and (
                dur >= self.n_baseline or (bool(self._gaps) and k >= self._baseline_due())
            )
            if not self.long_mode and (dur >= self.n_long or baseline_due):
                # (a gap inside the stance can make it a baseline before it is long in
                # samples: the arriving stride still ends first, in the walk it belongs to)
                edge = self.s + self.n_edge
                stop = k + 1
                cut = next((g for g, _ in self._gaps if self.s < g < edge and g in self._breaks), 0)
                if cut:
                    # the arrival's mid-stance from the samples before a gap the filter does
                    # not bridge (a segment across it restarts the filter, with no stride)
                    edge = stop = cut
                m = self._argmin(self._E, self.s, edge)
                out.append(self._instant("arrive", m, self.s, stop))
                self.long_mode = True
            elif self.long_mode and k >= self.last_update + self.n_still:
                u = self.last_update + self.n_still
                w0 = max(self.s, u - self.n_still + 1)
                out.append(Instant("still", u - self.hw, u, w0, self.s))
                self.last_update = u
            if baseline_due:
                out.append(Baseline(self.s, k + 1, self._missing(self.s, k)))
                self.baseline_sent = True

    def flush(self) -> list[SegmenterEvent]:
        out: list[SegmenterEvent] = []
        if self.in_stance:
            self.in_stance = False
            self.pending = True
            self.e = self.k
        if self.pending:
            self._close(out)
        return out
