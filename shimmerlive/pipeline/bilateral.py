"""Per-walk parameters that need more than one engine's view: variability of each walk, and
from a left and a right unit their asymmetry, step and support times.

Two units have two device clocks. :class:`ClockMap` fits, per device, host time against sensor
time (offset and drift, least squares over every sample that carries a host receive time), so
both feet's strides can be put on one time base; without host times (an imported file) the
devices are taken to share sensor time.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shimmerlive.algorithms.base import DeviceResult
from shimmerlive.algorithms.gait_params import (
    asymmetry,
    on_common_time,
    two_unit_parameters,
    variability,
)
from shimmerlive.records import DeviceInfo, SampleBlock, Stride, Walk, analysed_as

#: the shortest span of sensor time over which a clock drift is reported (s)
MIN_DRIFT_SPAN_S = 60.0


_FEW = 16  # up to this many samples a block's sums are taken in Python


@dataclass
class _Sums:
    """One stretch of samples between link gaps: running sums of x and y (see :class:`_Fit`)."""

    start_t: float = -math.inf  # the sensor time of its first sample
    n: int = 0
    st: float = 0.0
    sh: float = 0.0
    stt: float = 0.0
    sth: float = 0.0
    shh: float = 0.0

    def offset(self, slope: float) -> float:
        """The stretch's own offset on a line of ``slope`` (rate − 1), 0 when it is empty."""
        return (self.sh - slope * self.st) / self.n if self.n else 0.0

    def centred(self) -> tuple[float, float, float]:
        """(Sxx, Sxy, Syy) about the stretch's own means."""
        if self.n == 0:
            return 0.0, 0.0, 0.0
        n = self.n
        return (
            self.stt - self.st * self.st / n,
            self.sth - self.st * self.sh / n,
            self.shh - self.sh * self.sh / n,
        )


@dataclass
class _Fit:
    """Running sums of a least-squares fit host_s = offset_k + rate · t_s: one rate (the
    clock's drift) and one offset per stretch between link gaps (:meth:`new_stretch`). A unit
    whose clock restarted in a gap has its sensor time after the gap timed by the host, tens
    of ms off: one line through both stretches read that step as a drift (-837 ppm in a 62 s
    session).

    The sums are of x = t − t0 and y = (h − h0) − x, the host time's departure from a clock
    at exactly the host's rate: y stays within the offset, the drift and the jitter (a fraction
    of a second over hours), so the residual from the sums does not cancel away (the host
    time itself grows to hours, and its square swamped a jitter of milliseconds)."""

    stretches: list[_Sums] = field(default_factory=lambda: [_Sums()])
    t0: float | None = None
    h0: float | None = None
    t_last: float = 0.0

    @property
    def n(self) -> int:
        return sum(s.n for s in self.stretches)

    def _total(self, name: str) -> float:
        return float(sum(getattr(s, name) for s in self.stretches))

    st = property(lambda self: self._total("st"))
    sh = property(lambda self: self._total("sh"))
    stt = property(lambda self: self._total("stt"))
    sth = property(lambda self: self._total("sth"))
    shh = property(lambda self: self._total("shh"))

    def new_stretch(self) -> None:
        """A link gap: the samples after it get an offset of their own."""
        if self.stretches[-1].n:
            self.stretches.append(_Sums())

    def add(self, t: np.ndarray, h: np.ndarray) -> None:
        if self.t0 is None:
            self.t0, self.h0 = float(t[0]), float(h[0])
        assert self.h0 is not None
        cur = self.stretches[-1]
        if cur.n == 0:
            cur.start_t = float(t[0])
        self.t_last = float(t[-1])
        if len(t) <= _FEW:  # a live block: a dozen numpy calls cost more than the loop
            t0, h0 = self.t0, self.h0
            for ti, hi in zip(t.tolist(), h.tolist(), strict=True):
                xi = ti - t0
                yi = (hi - h0) - xi
                cur.st += xi
                cur.sh += yi
                cur.stt += xi * xi
                cur.sth += xi * yi
                cur.shh += yi * yi
            cur.n += len(t)
            return
        x = t - self.t0
        y = (h - self.h0) - x
        cur.n += len(x)
        cur.st += float(x.sum())
        cur.sh += float(y.sum())
        cur.stt += float((x * x).sum())
        cur.sth += float((x * y).sum())
        cur.shh += float((y * y).sum())

    def _slope(self) -> float:
        """rate − 1, pooled over the stretches (each about its own mean)."""
        sxx = sxy = 0.0
        for s in self.stretches:
            a, b, _ = s.centred()
            sxx += a
            sxy += b
        return sxy / sxx if sxx > 0 else 0.0

    def _stretch(self, t_s: float | None) -> _Sums:
        """The stretch that holds sensor time ``t_s`` (the latest for ``None``; the first for
        a time before it)."""
        found = self.stretches[0]
        for s in self.stretches:
            if s.n and (t_s is None or s.start_t <= t_s):
                found = s
        return found

    def _departure(self, t_s: float | None = None) -> tuple[float, float]:
        """(rate − 1, offset of the stretch of ``t_s``): the line of y against x."""
        slope = self._slope() if self.n >= 2 else 0.0
        s = self._stretch(t_s)
        return slope, s.offset(slope)

    def line(self, t_s: float | None = None) -> tuple[float, float]:
        """(rate, offset) in the shifted coordinates: h − h0 = offset + rate · (t − t0), the
        offset of the stretch that holds sensor time ``t_s`` (the latest for ``None``)."""
        slope, offset = self._departure(t_s)
        return 1.0 + slope, offset

    def rss(self) -> float:
        """The residual sum of squares of the fit (s²)."""
        b = self._slope() if self.n >= 2 else 0.0
        rss = 0.0
        for s in self.stretches:
            sxx, sxy, syy = s.centred()
            rss += syy - 2 * b * sxy + b * b * sxx
        return max(rss, 0.0)


@dataclass
class ClockMap:
    """Host time (s) of each device's sensor time, from the samples' host receive times."""

    fits: dict[str, _Fit] = field(default_factory=dict)

    def add(self, block: SampleBlock) -> None:
        """Called on the processing thread with each block."""
        if block.host_time_ns is None or not len(block):
            return
        h = np.asarray(block.host_time_ns, dtype=np.float64) * 1e-9
        ok = h > 0
        if ok.all():
            self.fits.setdefault(block.device, _Fit()).add(block.t_s, h)
        elif ok.any():
            self.fits.setdefault(block.device, _Fit()).add(block.t_s[ok], h[ok])

    def new_stretch(self, device: str) -> None:
        """A link gap of ``device``: its samples after the gap get an offset of their own
        (the rate stays one for the whole session)."""
        fit = self.fits.get(device)
        if fit is not None:
            fit.new_stretch()

    def known(self, device: str) -> bool:
        fit = self.fits.get(device)
        return fit is not None and fit.n >= 2

    def to_host_s(self, device: str, t_s: float) -> float:
        """The host time of a device's sensor time (NaN when unknown)."""
        fit = self.fits.get(device)
        if fit is None or fit.t0 is None or fit.h0 is None or not math.isfinite(t_s):
            return math.nan
        rate, offset = fit.line(t_s)
        return fit.h0 + offset + rate * (t_s - fit.t0)

    def to_sensor_s(self, device: str, host_s: float) -> float:
        """The sensor time of a host time on ``device``'s clock (NaN when unknown)."""
        fit = self.fits.get(device)
        if fit is None or fit.t0 is None or fit.h0 is None or fit.n < 2:
            return math.nan
        rate, offset = fit.line()
        return fit.t0 + (host_s - fit.h0 - offset) / rate if rate else math.nan

    def to_host_array(self, device: str, t_s: np.ndarray) -> np.ndarray:
        """:meth:`to_host_s` of many sensor times, each by the stretch that holds it."""
        fit = self.fits[device]
        assert fit.t0 is not None and fit.h0 is not None
        t = np.asarray(t_s, dtype=np.float64)
        slope = fit._slope() if fit.n >= 2 else 0.0
        stretches = [x for x in fit.stretches if x.n] or fit.stretches[:1]
        offsets = np.array([x.offset(slope) for x in stretches])
        starts = np.array([x.start_t for x in stretches])
        k = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(stretches) - 1)
        return fit.h0 + offsets[k] + (1.0 + slope) * (t - fit.t0)

    def onto(self, ref: str, device: str, t_s: np.ndarray) -> np.ndarray:
        """``device``'s sensor times ``t_s`` on ``ref``'s clock: each time onto the host's by
        ``device``'s fit (the offset of the stretch that holds it), then back through one line,
        ``ref``'s first stretch with its rate, so the result keeps increasing across either
        unit's link gaps (``ref``'s own times before its first gap are its sensor times; a
        clock restarted in a gap is put back on that line). Both must be :meth:`known`."""
        rfit = self.fits[ref]
        assert rfit.t0 is not None and rfit.h0 is not None
        rslope = rfit._slope() if rfit.n >= 2 else 0.0
        first = next((x for x in rfit.stretches if x.n), rfit.stretches[0])
        host = self.to_host_array(device, t_s)
        return rfit.t0 + (host - rfit.h0 - first.offset(rslope)) / (1.0 + rslope)

    def summary(self, device: str) -> dict[str, Any] | None:
        """Drift (ppm) and residual (ms, RMS) of the device clock against the host's, over
        ``span_s`` of sensor time. Under :data:`MIN_DRIFT_SPAN_S` the drift is ``None``: tens
        of ms of Bluetooth jitter over a short span would read as hundreds of ppm."""
        fit = self.fits.get(device)
        if fit is None or fit.n < 3:
            return None
        rate, _ = fit.line()
        n = fit.n
        rss = fit.rss()
        span = fit.t_last - (fit.t0 or 0.0)
        # ``rate`` is host seconds per sensor second: a unit whose clock runs fast (the sign the
        # session's own fit and docs/protocol.md use: positive = fast) has rate < 1
        speed = 1.0 / rate if span >= MIN_DRIFT_SPAN_S and rate else None
        drift = None if speed is None else (speed - 1.0) * 1e6
        if speed is not None and abs(speed - 1.0) > MAX_CLOCK_RATE_ERROR:
            drift = None  # not a drift: an emulator at --speed 20 read "18999995 ppm"
        return {
            "samples": n,
            "span_s": span,
            "drift_ppm": drift,
            "speed": speed,
            "residual_ms": 1e3 * math.sqrt(rss / n),
        }


def _side(info: DeviceInfo) -> str:
    if info.side in ("left", "right"):
        return info.side
    device = info.device.lower()  # a recording made with a unit labelled "Left"
    return device if device in ("left", "right") else ""


def units_by_side(devices: Sequence[DeviceInfo]) -> dict[str, list[str]]:
    """The units on each side (``left``, ``right``): the two-unit figures pair one of each."""
    out: dict[str, list[str]] = {}
    for d in devices:
        side = _side(d)
        if side:
            out.setdefault(side, []).append(d.device)
    return out


def _overlap(a: Walk, b: Walk) -> float:
    return min(a.end_s, b.end_s) - max(a.start_s, b.start_s)


def _common_overlap(clock: ClockMap, a: Walk, b: Walk) -> float:
    """How long two units' walks overlap on the host's clock (s)."""
    ha = clock.to_host_s(a.device, a.start_s), clock.to_host_s(a.device, a.end_s)
    hb = clock.to_host_s(b.device, b.start_s), clock.to_host_s(b.device, b.end_s)
    return min(ha[1], hb[1]) - max(ha[0], hb[0])


#: why a run of two or more units has no both-feet figures
NO_SIDES = (
    "no both-feet figures (asymmetry, step and support times): they need one unit on the left "
    "and one on the right, and no unit here has a side ({units}); name them left and right "
    "(live --port left=PORT --port right=PORT; a file's device or name with left or right)"
)
NOT_TOGETHER = (
    "no both-feet figures: no walk of {left} overlaps one of {right} {base} (not walked together)"
)


def walk_parameters(
    results: Sequence[DeviceResult],
    devices: Sequence[DeviceInfo],
    clock: ClockMap | None = None,
    notes: list[str] | None = None,
) -> tuple[dict[tuple[str, int], dict[str, Any]], list[dict[str, Any]]]:
    """``(per_walk, bilateral)``: per ``(device, walk index)`` its ``variability`` and
    ``asymmetry`` objects; and, for a left and a right unit, one object per pair of walks that
    overlap in time (their asymmetry, step and support times; on the host's clock when both
    units have one). Why two or more units with walks got no pair is added to ``notes``."""
    per_walk: dict[tuple[str, int], dict[str, Any]] = {}
    by_device = {r.device: r for r in results}
    for r in results:
        for w in r.walks:
            strides = [s for s in r.strides if s.walk == w.index]
            per_walk[(r.device, w.index)] = {
                "variability": variability(strides),
                "asymmetry": {"reason": "needs a left and a right unit"},
            }
    sides = units_by_side(devices)
    walked = [r.device for r in results if r.walks]
    if notes is not None and len(walked) > 1 and not sides:
        notes.append(NO_SIDES.format(units=", ".join(walked)))  # the figures went with no word
    if len(sides.get("left", [])) != 1 or len(sides.get("right", [])) != 1:
        return per_walk, []  # no pair, or more than one: which left goes with which right?
    left, right = by_device.get(sides["left"][0]), by_device.get(sides["right"][0])
    if left is None or right is None:
        return per_walk, []
    common = clock is not None and clock.known(left.device) and clock.known(right.device)
    not_real_time = _not_real_time(clock, (left.device, right.device)) if common else ""
    mixed = _mixed_placements(devices, left.device, right.device)
    bilateral = []

    def overlap(wl: Walk, wr: Walk) -> float:
        # on one time base: two files of different sessions, each from 0 on its own clock,
        # were paired by their sensor times and got support times from strides minutes apart
        return _common_overlap(clock, wl, wr) if common and clock else _overlap(wl, wr)

    for wl in left.walks:
        match = max(right.walks, key=lambda wr: overlap(wl, wr), default=None)
        if match is None or overlap(wl, match) <= 0:
            continue
        if not_real_time and clock is not None:
            # a clock not at real time (an emulator at --speed): both feet on the left unit's
            # own clock, through each one's host-time fit (host time would be the sped-up one)
            ls, rs = (
                _on_clock_of(clock, left.device, r.device, [s for s in r.strides if s.walk == i])
                for r, i in ((left, wl.index), (right, match.index))
            )
        else:
            ls = _walk_strides(left, wl.index, clock if common else None)
            rs = _walk_strides(right, match.index, clock if common else None)
        asym = asymmetry(ls, rs)
        if mixed and asym.get("stride_length_si_percent") is not None:
            # lengths of two methods: no asymmetry of the walk (a false 5-7 % with no word)
            asym["stride_length_si_percent"] = None
            asym["stride_length_reason"] = mixed
        steps = two_unit_parameters(ls, rs)
        base = "host time" if common else "sensor time (no host times)"
        if not_real_time:
            base = f"{left.device}'s clock, through host time ({not_real_time})"
        both = {
            "label": wl.label,
            "left_device": left.device,
            "right_device": right.device,
            "left_walk": wl.index,
            "right_walk": match.index,
            "time_base": base,
            "asymmetry": asym,
            "steps": steps,
        }
        bilateral.append(both)
        per_walk[(left.device, wl.index)]["asymmetry"] = asym
        per_walk[(right.device, match.index)]["asymmetry"] = asym
    if notes is not None and not bilateral and left.walks and right.walks:
        base = "on the host's clock" if common else "in time"
        notes.append(NOT_TOGETHER.format(left=left.device, right=right.device, base=base))
    return per_walk, bilateral


#: how far a unit's clock may run from the host's (as a rate) for step and support times on
#: host time: real clocks differ by tens of ppm, an emulator at --speed 2 by 50 %
MAX_CLOCK_RATE_ERROR = 0.01
#: the sensor time the rate is judged over at least (50 ms of delivery jitter is 0.25 % of it)
MIN_RATE_SPAN_S = 20.0


def _mixed_placements(devices: Sequence[DeviceInfo], left: str, right: str) -> str:
    """Why the two units' stride lengths do not compare ("" when they do): analysed as a foot
    and as an ankle, each has its own model's lengths."""
    by = {d.device: analysed_as(d) for d in devices}
    if by.get(left) == by.get(right):
        return ""
    return (
        f"the units are analysed with different placements (left {by.get(left)}, right "
        f"{by.get(right)}): their stride lengths come from two models, not one walk's two feet"
    )


def _not_real_time(clock: ClockMap | None, devices: Sequence[str]) -> str:
    """Why the units' clocks cannot put both feet on one time base ("" when they can)."""
    if clock is None:
        return ""
    off = []
    for dev in devices:
        fit = clock.fits.get(dev)
        if fit is None or fit.t_last - (fit.t0 or 0.0) < MIN_RATE_SPAN_S:
            continue
        rate, _ = fit.line()
        if abs(rate - 1.0) > MAX_CLOCK_RATE_ERROR:
            off.append(
                f"unit {dev}'s clock runs at {rate:.3g} s of host time per second of its own"
            )
    if not off:
        return ""
    return f"{'; '.join(off)}: an emulator at --speed, or a clock that does not run at real time"


def _on_clock_of(clock: ClockMap, ref: str, device: str, strides: list[Stride]) -> list[Stride]:
    """``device``'s strides on ``ref``'s clock (:meth:`ClockMap.onto`)."""

    def onto(t: float) -> float:
        return float(clock.onto(ref, device, np.array([t]))[0])

    return on_common_time(strides, onto)


def _walk_strides(result: DeviceResult, walk: int, clock: ClockMap | None) -> list[Stride]:
    strides = [s for s in result.strides if s.walk == walk]
    if clock is None:
        return strides
    return on_common_time(strides, lambda t: clock.to_host_s(result.device, t))


def clock_summaries(
    clock: ClockMap, devices: Sequence[DeviceInfo]
) -> Mapping[str, dict[str, Any] | None]:
    return {d.device: clock.summary(d.device) for d in devices}
