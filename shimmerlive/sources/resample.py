"""Resampling of any source to a constant rate, with an anti-alias filter (``--resample HZ``).

The filter is the polyphase FIR of :func:`scipy.signal.resample_poly`: a Kaiser-windowed sinc
(β = 5.0) with ``20·max(up, down) + 1`` taps and its cut-off at the lower of the input and output
Nyquist frequencies, applied with its group delay removed, so it is linear-phase and introduces
no time shift (zero phase). The ends are padded with a straight-line fit of the signal
(``padtype="line"``) so a sensor at rest keeps |a| ≈ g up to the first and last sample.

The rate ratio is written as a fraction ``up/down`` (denominator ≤ 1000; e.g. 204.8 → 51.2 Hz is
1/4, 73.14 → 51.2 Hz is 7/10). When no such fraction is exact, the filtered signal is
interpolated linearly onto the exact output grid. Irregular or gappy input is first interpolated
linearly onto a uniform grid at its median rate; a warning says so.

Pure module: numpy and scipy only.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import math
from collections.abc import Iterator, Mapping
from fractions import Fraction

import numpy as np
from scipy import signal

from shimmerlive.errors import InputError
from shimmerlive.records import FloatArray, LinkGap, SampleBlock
from shimmerlive.sources.base import Source, SourceItem, item_time

logger = logging.getLogger(__name__)

BLOCK_SAMPLES = 2048
"""Samples per block yielded by the file sources and the resampler."""

MAX_DENOMINATOR = 1000
IRREGULAR_TOLERANCE = 0.05  # relative deviation of a sample interval from the median
MAX_SAMPLES = 50_000_000
"""Most samples per device the resampler makes (a week at 51.2 Hz is 31 million); more means
the times are not what they claim (e.g. milliseconds read as seconds)."""


def _check_size(label: str, n: float, span_s: float, rate_hz: float, what: str) -> None:
    if n > MAX_SAMPLES:
        raise InputError(
            f"{label}: {what} would make {n:.3g} samples ({span_s:.6g} s at {rate_hz:.6g} Hz), "
            f"more than {MAX_SAMPLES:,}; check that the times are in seconds (--csv-time) or "
            "give the rate (--rate)"
        )


def estimate_rate_hz(t_s: FloatArray) -> float:
    """Sample rate from timestamps: 1 / median interval (0.0 for fewer than two samples)."""
    if len(t_s) < 2:
        return 0.0
    dt = float(np.median(np.diff(t_s)))
    return 1.0 / dt if dt > 0 else 0.0


def rate_fraction(source_rate_hz: float, target_rate_hz: float) -> tuple[int, int, bool]:
    """``(up, down, exact)``: the ratio target/source as a small fraction and whether it is
    exact to 1e-9 relative."""
    ratio = target_rate_hz / source_rate_hz
    frac = Fraction(ratio).limit_denominator(MAX_DENOMINATOR)
    up, down = frac.numerator, frac.denominator
    if up == 0:
        up = 1
    exact = abs(up / down - ratio) <= 1e-9 * ratio
    return up, down, exact


def _fill_nan(values: FloatArray, t_s: FloatArray) -> tuple[FloatArray, int]:
    """Linear interpolation over NaN entries (per column); returns the count filled."""
    bad = ~np.isfinite(values)
    if not bad.any():
        return values, 0
    out = values.copy()
    flat = out.reshape(len(out), -1)
    flat_bad = bad.reshape(len(out), -1)
    for j in range(flat.shape[1]):
        col_bad = flat_bad[:, j]
        if col_bad.all():
            flat[:, j] = 0.0
        elif col_bad.any():
            good = ~col_bad
            flat[col_bad, j] = np.interp(t_s[col_bad], t_s[good], flat[good, j])
    rows_bad = bad.reshape(len(out), -1).any(axis=1)
    return out, int(rows_bad.sum())


def resample_arrays(
    t_s: FloatArray,
    channels: Mapping[str, FloatArray],
    *,
    target_rate_hz: float,
    warnings: list[str] | None = None,
    label: str = "",
) -> tuple[FloatArray, dict[str, FloatArray]]:
    """Resample samples at times ``t_s`` (s, increasing) to ``target_rate_hz``.

    Parameters
    ----------
    t_s
        Sample times in seconds, shape (N,), strictly increasing.
    channels
        Channel name → values, shape (N,) or (N, k).
    target_rate_hz
        Output rate. Output times are ``t_s[0] + i / target_rate_hz``.
    warnings
        Receives one-line notes (irregular input interpolated, NaN filled).
    label
        Names the device in those notes.

    Returns
    -------
    (t_out, channels_out)
    """
    if not target_rate_hz > 0:
        raise InputError(f"--resample must be a positive rate in Hz, got {target_rate_hz}")
    notes = warnings if warnings is not None else []
    t = np.asarray(t_s, dtype=np.float64)
    n = len(t)
    if n < 2:
        return t.copy(), {k: np.asarray(v, dtype=np.float64).copy() for k, v in channels.items()}
    dt = np.diff(t)
    if not np.all(dt > 0):
        raise InputError(f"{label or 'input'}: timestamps are not strictly increasing")
    dt_med = float(np.median(dt))
    fs_in = 1.0 / dt_med
    t0 = float(t[0])
    irregular = bool(np.any(np.abs(dt - dt_med) > IRREGULAR_TOLERANCE * dt_med))
    span_s = float(t[-1] - t0)
    name = label or "input"
    if irregular:
        n_grid_f = np.floor(span_s / dt_med + 1e-9) + 1
        _check_size(name, n_grid_f, span_s, fs_in, "a uniform grid at the median rate")
        n_grid = int(n_grid_f)
        grid = t0 + np.arange(n_grid) * dt_med
        notes.append(
            f"{label or 'input'}: irregular sample times (median {fs_in:.6g} Hz, intervals "
            f"{dt.min() * 1e3:.4g}–{dt.max() * 1e3:.4g} ms) interpolated onto a uniform grid "
            "before resampling"
        )
    else:
        grid = t
    up, down, exact = rate_fraction(fs_in, target_rate_hz)
    n_out_f = np.floor((grid[-1] - t0) * target_rate_hz + 1e-6) + 1
    _check_size(name, n_out_f, span_s, target_rate_hz, f"resampling to {target_rate_hz:g} Hz")
    n_out = int(n_out_f)
    t_out = t0 + np.arange(n_out) / target_rate_hz
    out: dict[str, FloatArray] = {}
    filled_total = 0
    for name, values in channels.items():
        x = np.asarray(values, dtype=np.float64)
        x, filled = _fill_nan(x, t)
        filled_total = max(filled_total, filled)
        if irregular:
            flat = x.reshape(n, -1)
            x = np.stack([np.interp(grid, t, flat[:, j]) for j in range(flat.shape[1])], axis=1)
            x = x.reshape((len(grid), *np.asarray(values).shape[1:]))
        y = signal.resample_poly(x, up, down, axis=0, padtype="line")
        if exact:
            y = y[:n_out]
            if len(y) < n_out:  # rounding at the very end
                y = np.concatenate([y, np.repeat(y[-1:], n_out - len(y), axis=0)])
        else:
            t_y = t0 + np.arange(len(y)) * (down / (up * fs_in))
            flat = y.reshape(len(y), -1)
            y = np.stack(
                [np.interp(t_out, t_y, flat[:, j]) for j in range(flat.shape[1])], axis=1
            ).reshape((n_out, *y.shape[1:]))
        out[name] = y
    if filled_total:
        notes.append(f"{label or 'input'}: {filled_total} missing values interpolated")
    return t_out, out


class ResampledSource:
    """A source resampled to ``rate_hz``: reads all of ``inner`` (a file), resamples each
    device's samples and yields them again in blocks of at most :data:`BLOCK_SAMPLES` and at
    most 1 s.

    Labels and link gaps pass through at their times: a block is no longer than a second, so a
    label comes before the samples a second after it (with 2048-sample blocks a label came
    after 40 s of samples at 51.2 Hz, after a walk it named had ended). ``devices`` report the
    new rate.
    """

    def __init__(self, inner: Source, rate_hz: float) -> None:
        if not rate_hz > 0:
            raise InputError(f"--resample must be a positive rate in Hz, got {rate_hz}")
        self.inner = inner
        self.rate_hz = float(rate_hz)
        self.path = inner.path
        self.format = inner.format
        self.devices = [dataclasses.replace(d, sample_rate_hz=self.rate_hz) for d in inner.devices]
        self.warnings = inner.warnings
        #: a recording's units lost for good (device → why) pass through
        self.units_lost: dict[str, str] = dict(getattr(inner, "units_lost", {}))

    @property
    def total_samples(self) -> int | None:
        """About the samples it will yield (for a progress bar): the input's, scaled by the
        rates, when its devices share one rate."""
        total = getattr(self.inner, "total_samples", None)
        rates = {d.sample_rate_hz for d in self.inner.devices}
        if total is None or len(rates) != 1 or not min(rates) > 0:
            return None
        return max(1, round(int(total) * self.rate_hz / rates.pop()))

    def items(self) -> Iterator[SourceItem]:
        per_device: dict[str, list[SampleBlock]] = {}
        others: list[tuple[float, SourceItem]] = []
        for item in self.inner.items():
            if isinstance(item, SampleBlock):
                if len(item):
                    per_device.setdefault(item.device, []).append(item)
            else:
                others.append((item_time(item), item))
        timed: list[tuple[float, int, SourceItem]] = [
            (t, i, it) for i, (t, it) in enumerate(others)
        ]
        order = len(timed)
        for device, blocks in per_device.items():
            t = np.concatenate([b.t_s for b in blocks])
            names = list(blocks[0].channels)
            chans = {
                k: np.concatenate([b.channels[k] for b in blocks])
                for k in names
                if all(k in b.channels for b in blocks)
            }
            units = dict(blocks[0].units)
            # each stretch between two link gaps on its own: resampled across a hole, the
            # samples either side were joined by made-up ones (a 2.6 m stride over a 5 s hole)
            cuts = sorted(
                {
                    int(np.searchsorted(t, it.start_s, side="right"))
                    for _, it in others
                    if isinstance(it, LinkGap) and it.device == device
                }
                - {0, len(t)}
            )
            seq0, made, last_t = 0, 0, 0.0
            for lo, hi in itertools.pairwise([0, *cuts, len(t)]):
                t_out, c_out = resample_arrays(
                    t[lo:hi],
                    {k: v[lo:hi] for k, v in chans.items()},
                    target_rate_hz=self.rate_hz,
                    warnings=self.warnings,
                    label=f"{self.path}: {device}",
                )
                if lo > 0:  # the samples the hole holds at the new rate count as missing
                    seq0 += max(1, round((t_out[0] - last_t) * self.rate_hz))
                seq = seq0 + np.arange(len(t_out), dtype=np.int64)
                seq0, last_t, made = int(seq[-1]), float(t_out[-1]), made + len(t_out)
                per = max(1, min(BLOCK_SAMPLES, math.ceil(self.rate_hz)))
                for start in range(0, len(t_out), per):
                    stop = start + per
                    block = SampleBlock(
                        device=device,
                        t_s=t_out[start:stop],
                        seq=seq[start:stop],
                        channels={k: v[start:stop] for k, v in c_out.items()},
                        units=units,
                    )
                    timed.append((float(t_out[start]), order, block))
                    order += 1
            logger.info(
                "%s: resampled %d → %d samples at %g Hz%s", device, len(t), made, self.rate_hz,
                f", in {len(cuts) + 1} stretches between link gaps" if cuts else "",
            )  # fmt: skip
        timed.sort(key=lambda x: (x[0], x[1]))
        for _, _, item in timed:
            yield item
