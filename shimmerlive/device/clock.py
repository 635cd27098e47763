"""The device clock mapped to host time: a running linear fit of receive times.

Pure module (no clock is read here; the session passes the receive times in).

A Shimmer3 stamps every sample with its own 32768 Hz clock (*sensor time* ``t_s`` once
unwrapped, from the first sample). The host sees a sample only when Bluetooth delivers it, some
milliseconds to (rarely) a second later, in bursts. :class:`ClockFit` fits

    host_ns ≈ host_ref + a + b · (t_s − t_ref),    b = 1 / (1 + drift)

to the pairs (sensor time of the last sample completed by a read, host time of that read) over a
sliding window, dropping late reads (a delivery delay is never negative, so outliers are late),
and maps every sample's sensor time to a host time that does not jitter with delivery. The
offset includes the typical delivery latency; ``residual_ms`` is the RMS scatter of the reads
about the fit, a measure of that jitter.

A unit whose clock restarted during a link gap has its sensor time after the gap timed by the
host (tens of ms off): :meth:`ClockFit.new_stretch` gives the reads after it an offset ``a`` of
their own, the rate ``b`` staying one over the window (one line through both read the step as a
drift of hundreds of ppm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt


@dataclass(frozen=True, slots=True)
class ClockEstimate:
    """The fit at one moment: host time (ns) at sensor time 0, the device clock's rate
    against the host's (ppm; positive = the device clock runs fast), the RMS residual of the
    reads about the fit (ms) and the number of reads it rests on."""

    offset_ns: int
    drift_ppm: float
    residual_ms: float
    points: int


#: the most reads one fit uses (evenly spread over the window when it holds more)
MAX_FIT_READS = 2048


class ClockFit:
    """Running least-squares fit of host receive time against sensor time.

    Parameters
    ----------
    window_s
        Sensor time the fit looks back over (older reads are forgotten).
    refit_every
        Refit after this many new reads (always over a stretch's first 50). A fit of a full
        window costs about 0.8 ms: one every 20 reads was 46 µs of every live read (a fifth
        of the reader's own work); every 100, at 33 reads a second, is a fit every 3 s.
    min_span_s
        Below this span of sensor time the slope is not estimated (taken as 1).
    """

    def __init__(
        self, *, window_s: float = 300.0, refit_every: int = 100, min_span_s: float = 0.5
    ) -> None:
        self.window_s = float(window_s)
        self.refit_every = max(1, int(refit_every))
        self.min_span_s = float(min_span_s)
        self._t = np.zeros(256)
        self._h = np.zeros(256)
        self._k = np.zeros(256, dtype=np.int64)  # each read's stretch (new_stretch)
        self._stretch = 0
        self._stretch_reads = 0  # reads of the newest stretch
        self._n = 0
        self._start = 0
        self._ref_t: float | None = None
        self._ref_h = 0
        self._since_fit = 0
        self._a = 0.0  # host seconds (relative to the reference) at the reference sensor time
        self._b = 1.0  # slope
        self._residual_s = math.nan
        self._used = 0

    def add(self, t_s: float, host_ns: int) -> None:
        """One read: the sensor time of the last sample it completed and when it arrived."""
        if not (math.isfinite(t_s) and host_ns > 0):
            return
        if self._ref_t is None:
            self._ref_t = float(t_s)
            self._ref_h = int(host_ns)
        if self._n == self._t.shape[0]:
            keep = self._n - self._start
            if keep * 2 > self._t.shape[0]:
                self._t = np.concatenate([self._t[self._start : self._n], np.zeros(keep)])
                self._h = np.concatenate([self._h[self._start : self._n], np.zeros(keep)])
                self._k = np.concatenate(
                    [self._k[self._start : self._n], np.zeros(keep, dtype=np.int64)]
                )
            else:
                self._t[:keep] = self._t[self._start : self._n]
                self._h[:keep] = self._h[self._start : self._n]
                self._k[:keep] = self._k[self._start : self._n]
            self._n, self._start = keep, 0
        self._t[self._n] = t_s - self._ref_t
        self._h[self._n] = (host_ns - self._ref_h) / 1e9
        self._k[self._n] = self._stretch
        self._n += 1
        self._stretch_reads += 1
        newest = self._t[self._n - 1]
        while self._start < self._n - 1 and self._t[self._start] < newest - self.window_s:
            self._start += 1
        self._since_fit += 1
        if (
            self._used == 0
            or self._since_fit >= self.refit_every
            or self._n - self._start < 50
            or self._stretch_reads < 50  # a new stretch's offset rests on its first reads
        ):
            self._fit()

    def new_stretch(self) -> None:
        """The unit's clock restarted (its time from here is the host's reckoning of the gap):
        the reads from here get an offset of their own, and the fit is made again at the next
        read."""
        if self._n > self._start:
            self._stretch += 1
            self._stretch_reads = 0
            self._since_fit = self.refit_every

    def _line(
        self, t: npt.NDArray[np.float64], h: npt.NDArray[np.float64], k: npt.NDArray[np.int64]
    ) -> tuple[float, npt.NDArray[np.float64]]:
        """The slope and each read's offset: one line, or, over reads of several stretches,
        one slope about each stretch's own means (the offsets the stretches' own)."""
        if t.shape[0] == 0:
            return 1.0, np.zeros(0)
        if k[0] == k[-1]:  # one stretch (the usual case): the line as it always was
            span = float(t.max() - t.min())
            if span >= self.min_span_s and t.shape[0] >= 3:
                b, a = np.polyfit(t, h, 1)
            else:
                b, a = 1.0, float(np.median(h - t))
            return float(b), np.full(t.shape[0], float(a))
        stretches, which = np.unique(k, return_inverse=True)
        count = np.bincount(which).astype(np.float64)
        t_mean = np.bincount(which, t) / count
        h_mean = np.bincount(which, h) / count
        tc, hc = t - t_mean[which], h - h_mean[which]
        spans = np.array([np.ptp(t[which == i]) for i in range(stretches.shape[0])])
        sxx = float(tc @ tc)
        if spans.max() >= self.min_span_s and t.shape[0] >= 3 and sxx > 0:
            b = float(tc @ hc) / sxx
            a_k = h_mean - b * t_mean
        else:
            b = 1.0
            a_k = np.array([np.median((h - t)[which == i]) for i in range(stretches.shape[0])])
        return b, a_k[which]

    def _fit(self) -> None:
        self._since_fit = 0
        t = self._t[self._start : self._n]
        h = self._h[self._start : self._n]
        k = self._k[self._start : self._n]
        if t.shape[0] == 0:
            return
        if t.shape[0] > MAX_FIT_READS:
            # a full window at 51.2 Hz holds 15 000 reads (5.5 ms a fit, 1.4 % of a core per
            # unit at one fit every 20 reads); reads evenly spread over it, the newest among
            # them, estimate the same line
            pick = np.linspace(0, t.shape[0] - 1, MAX_FIT_READS).round().astype(np.intp)
            t, h, k = t[pick], h[pick], k[pick]
        mask = np.ones(t.shape[0], dtype=bool)
        last = k == k[-1]  # the newest stretch: its offset maps the samples from here
        for _ in range(2):  # fit, drop the late reads, fit again
            b, a_m = self._line(t[mask], h[mask], k[mask])
            a_all = np.empty(t.shape[0])
            a_all[mask] = a_m
            for i in np.unique(k[~mask]):  # a dropped read: its stretch's offset
                own = mask & (k == i)
                a_all[k == i] = a_all[own][0] if own.any() else float(np.median(h - b * t))
            a = float(a_all[last][-1])
            res = h - (a_all + b * t)
            scale = 1.4826 * float(np.median(np.abs(res[mask] - np.median(res[mask]))))
            limit = max(3.0 * scale, 1e-3)
            new_mask = res - float(np.median(res[mask])) <= limit
            if new_mask.sum() < 3 or np.array_equal(new_mask, mask):
                mask = new_mask if new_mask.sum() >= 3 else mask
                break
            mask = new_mask
        self._a, self._b = float(a), float(b)
        res = h[mask] - (a_all[mask] + self._b * t[mask])
        self._residual_s = float(np.sqrt(np.mean(res**2))) if res.shape[0] else math.nan
        self._used = int(mask.sum())

    @property
    def ready(self) -> bool:
        return self._used > 0

    @property
    def host_per_sensor_s(self) -> float:
        """The fit's slope: host seconds per second of sensor time (1 before a fit; 1/10 for
        an emulator at 10× real time)."""
        return self._b

    def host_ns(self, t_s: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """Host times (ns) of samples at sensor times ``t_s`` (zeros before the first read)."""
        t = np.asarray(t_s, dtype=np.float64)
        if not self.ready or self._ref_t is None:
            return np.zeros(t.shape, dtype=np.int64)
        rel = self._a + self._b * (t - self._ref_t)
        return self._ref_h + np.rint(rel * 1e9).astype(np.int64)

    def estimate(self) -> ClockEstimate | None:
        """The fit of every read so far (``None`` before the first read); refitted first if
        reads came since the last fit (which may be up to ``refit_every`` reads old)."""
        if not self.ready or self._ref_t is None:
            return None
        if self._since_fit:
            self._fit()
        offset = self._ref_h + round((self._a - self._b * self._ref_t) * 1e9)
        return ClockEstimate(
            offset_ns=int(offset),
            drift_ppm=(1.0 / self._b - 1.0) * 1e6,
            residual_ms=self._residual_s * 1e3,
            points=self._used,
        )


__all__ = ["ClockEstimate", "ClockFit"]
