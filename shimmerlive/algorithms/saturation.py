"""Where an imported file's sensor axes saturate: the clip levels its clipping is counted at.

A unit's clipping is counted against its chips' full scales (:mod:`shimmerlive.pipeline.
clipping`). An imported file (a Consensys export, a generic CSV) has no configuration record,
so its clip levels come from what the file says, else from the data:

- **a known range**: the file names the sensor and its range is fixed, as for the Shimmer3's
  low-noise accelerometer (``Accel_LN`` columns: the KXTC9-2050's ±2 g). Its levels are
  ±full scale on every axis (:func:`known_levels`) when the data's peak reaches it (90 to
  110 % of full scale); beyond, the column is not that chip, and short of it nothing reached
  the rail or the chip has another range (a Shimmer3R's): the data rule below decides;
- **the data** (:func:`flat_top_levels`, any channel whose range the file does not give: a
  generic CSV, a Consensys export's wide-range accelerometer and gyroscope, whose ranges the
  export does not keep). A sensor driven beyond its range reads its last value: the axis sits
  at exactly its extreme value for a few samples at a time, again at every stride. Per axis and
  sign (the largest and the smallest value), the extreme value ``L`` is a clip level when

  1. it has the side's sign and is within 10 % of the axis's largest ``|value|`` (the end of
     the range, not the zero of an axis that is one-signed);
  2. at least :data:`MIN_RUNS` separate runs of at least :data:`MIN_RUN` consecutive samples
     sit exactly at ``L`` (within :data:`TOLERANCE` · ``|L|``), or at least :data:`MIN_HITS`
     single samples do (a rail hit by impacts shorter than two samples); a run longer than
     :data:`MAX_RUN_S` does not count (a sensor at rest on a value is not at a rail);
  3. each run is a plateau, not the rounded top of a peak: its length times its steeper edge
     step (to the samples before and after it) is at least :data:`FLATNESS` × the data's
     resolution near ``L`` (the smallest gap between the :data:`RESOLUTION_VALUES` largest
     distinct values). Quantised data (integer counts, few decimals) reach the top of a smooth
     peak one resolution step at a time and may stay on it for a few samples; a clipped signal
     runs into the rail;
  4. samples pile up at ``L``: at least :data:`PILE_UP` × as many as at any of the
     :data:`PILE_UP_VALUES` distinct values below it (a peak passes through those on its way
     up and down; a periodic signal sampled alike in every period repeats them as often as its
     top);
  5. ``L`` is not where the axis rests: it lies more than one median absolute deviation from
     the axis's median (a column constant while standing, whose constant is its extreme, or
     constant throughout, never clips), and the column is not held (at most
     :data:`HELD_FRACTION` of its samples repeat the one before, as when a sensor sampled
     slower than the file is written at the file's rate).

  The axes of one sensor share its range: a level found on one axis applies to the others'
  same sign too (an axis that reaches it only for single samples still clips there).

- **a rail the calibration mixed** (:func:`unmixed_levels`): a unit's own calibration
  (Consensys's, from its alignment matrix) makes each calibrated axis a mix of the chip's
  three axes, so a chip axis at its rail is no calibrated axis at a constant value: the
  samples at it lie on a plane ``v_a − m · v_others = c`` with a small ``m`` (a few % of cross
  talk). A gyroscope clipped on 123 samples of an ankle walk read "valid". Per axis and sign
  where the rule above finds nothing, the plane through three of the samples near the axis's
  extreme that the most of them share (:data:`MIX_TRIES` trials, fixed seed; ``|m|`` at most
  :data:`MAX_MIX`, every sample near the extreme on or below it, at least six distinct samples
  on it: an input that repeats itself exactly puts its copies of three points on any plane
  through them) is refitted on those samples,
  and the mixed coordinate ``v · w`` (``w = e_a ∓ m``) must pass every test of the rule above.
  The levels then apply to ``v · w``: the channel's ``axes`` (one row ``w`` per axis).

A sample then clips when any axis is within 1 % of its level (``FULL_SCALE_MARGIN``, as for a
unit). The levels travel in the device's ``extra["clip_levels"]`` (:func:`encode_levels`), so a
recording made from the file counts the same.

Pure module: numpy only.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from shimmerlive.records import FloatArray

G_MPS2 = 9.80665
#: the Shimmer3 low-noise accelerometer's full scale (KXTC9-2050, ±2 g fixed), m/s²
ACCEL_LN_FULL_SCALE = 2.0 * G_MPS2
#: the known full scale holds when the data's peak is within these shares of it (a chip's
#: rail, calibrated, sits within a few % of its nominal full scale; beyond, the column is not
#: that chip or has another range)
KNOWN_RANGE_REACHED = 0.9
KNOWN_RANGE_SLACK = 1.1
#: runs of at least this many samples at the extreme value …
MIN_RUN = 2
#: … at least this many times
MIN_RUNS = 3
#: a run at the extreme longer than this is a sensor at rest, not at a rail (s)
MAX_RUN_S = 1.0
#: a run's length times its steeper edge step, in units of the data's resolution near the level
FLATNESS = 16.0
#: or this many flat single samples at the level …
MIN_HITS = 10
#: … at least this many times as many as at any of the next few distinct values below it
PILE_UP = 3.0
PILE_UP_VALUES = 3
#: the extreme must be within this fraction of the axis's largest |value|
EXTREME_FRACTION = 0.9
#: most samples repeating the one before: a held column
HELD_FRACTION = 0.5
#: the largest distinct values the resolution near the extreme is taken from
RESOLUTION_VALUES = 16
#: values within this fraction of the level are at it
TOLERANCE = 1e-9
#: the key of the levels in ``DeviceInfo.extra``
EXTRA_KEY = "clip_levels"
#: a mixed rail's plane takes in at most this much of each other axis (a calibration's cross
#: talk is a few %)
MAX_MIX = 0.15
#: planes tried through three samples near the extreme, and the most of those samples used
#: (the highest; with a third of them at the rail, a trial is all rail 1 time in 27)
MIX_TRIES = 300
MIX_CANDIDATES = 400
#: a sample near the extreme lies on a tried plane within this fraction of its level
MIX_TOLERANCE = 1e-6
#: the suffix of a channel's axes in the encoded levels (``gyro@axes=…``)
AXES_SUFFIX = "@axes"

Levels = tuple[FloatArray, FloatArray]
"""Per axis, the lower and the upper clip level (``-inf`` / ``inf``: that side does not clip)."""


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and stop indices of the runs of True in ``mask``."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def _flat_top(x: FloatArray, rate_hz: float) -> float | None:
    """The upper clip level of one axis by the data rule (module docstring), else None."""
    finite = np.isfinite(x)
    xf = x[finite]
    if len(xf) < MIN_HITS:
        return None
    level = float(xf.max())
    if level <= 0 or level < EXTREME_FRACTION * float(np.abs(xf).max()):
        return None
    steps = np.diff(xf)
    if np.count_nonzero(steps == 0) > HELD_FRACTION * len(steps):
        return None
    median = float(np.median(xf))
    if level - median <= float(np.median(np.abs(xf - median))):
        return None
    # values equal within TOLERANCE of the level are one value (a unit conversion or a mean of
    # equal rows may change the last bit)
    step = TOLERANCE * abs(level)
    keys = np.round(x / step)
    level_key = float(keys[finite].max())
    at = finite & (keys == level_key)
    distinct, counts = np.unique(keys[finite], return_counts=True)
    if len(distinct) < 2:
        return None
    distinct = distinct * step
    top = distinct[-RESOLUTION_VALUES:]
    resolution = float(np.diff(top).min())
    max_run = MAX_RUN_S * rate_hz if rate_hz > 0 else np.inf
    starts, stops = _runs(at)
    runs = long_runs = 0
    for s, e in zip(starts.tolist(), stops.tolist(), strict=True):
        if e - s > max_run:
            continue
        edges = [level - x[i] for i in (s - 1, e) if 0 <= i < len(x) and np.isfinite(x[i])]
        if not edges or (e - s) * max(edges) < FLATNESS * resolution:
            continue  # the top of a smooth peak of quantised data, or a whole-file constant
        runs += 1
        long_runs += e - s >= MIN_RUN
    # a rail piles samples up: many more sit at the level than at any value just below it (a
    # smooth peak passes through those on its way up and down; a periodic signal, sampled
    # alike in every period, repeats them as often as its top)
    n_at = int(np.count_nonzero(at))
    if n_at < PILE_UP * int(counts[-1 - PILE_UP_VALUES : -1].max()):
        return None
    # runs of two or more samples, repeated; or many single samples at the rail (a sensor
    # sampled too slowly to stay on it for two, e.g. heel-strike impacts at the foot)
    return level if long_runs >= MIN_RUNS or runs >= MIN_HITS else None


def flat_top_levels(values: FloatArray, rate_hz: float = 0.0) -> Levels:
    """Per axis of an (N, 3) channel (or (N,) one), the levels it clips at by the data rule
    (module docstring); ``rate_hz`` bounds a run's duration (0: not known, no bound)."""
    v = np.asarray(values, dtype=np.float64)
    v = v.reshape(len(v), -1)
    k = v.shape[1]
    lo, hi = np.full(k, -np.inf), np.full(k, np.inf)
    for a in range(k):
        top = _flat_top(v[:, a], rate_hz)
        bottom = _flat_top(-v[:, a], rate_hz)
        if top is not None:
            hi[a] = top
        if bottom is not None:
            lo[a] = -bottom
    # one sensor, one range: a level found on an axis holds for the others' same sign; of
    # several, the one farthest out (a spurious level found too low on one axis would count
    # the others' samples near it)
    if np.isfinite(hi).any():
        hi = np.where(np.isfinite(hi), hi, float(hi[np.isfinite(hi)].max()))
    if np.isfinite(lo).any():
        lo = np.where(np.isfinite(lo), lo, float(lo[np.isfinite(lo)].min()))
    return lo, hi


def _mixed_rail(v: FloatArray, a: int, sign: float, rate_hz: float) -> FloatArray | None:
    """The row ``w`` (``w[a] = 1``) whose coordinate ``sign · v · w`` is flat-topped at a rail
    the calibration mixed (module docstring), else None."""
    finite = np.isfinite(v).all(axis=1)
    x = sign * v[:, a]
    if np.count_nonzero(finite) < MIN_HITS:
        return None
    top = float(x[finite].max())
    if top <= 0:
        return None
    near = np.flatnonzero(finite & (x >= EXTREME_FRACTION * top))
    if len(near) < MIN_HITS:
        return None
    near = near[np.argsort(-x[near], kind="stable")[:MIX_CANDIDATES]]
    others = [j for j in range(v.shape[1]) if j != a]
    vo, y = v[near][:, others], x[near]
    design = np.column_stack([np.ones(len(near)), vo])
    # every trial at once: a plane through each of MIX_TRIES triples of those samples
    picks = np.random.default_rng(0).integers(0, len(near), size=(MIX_TRIES, len(others) + 1))
    systems = design[picks]
    with np.errstate(invalid="ignore", over="ignore"):  # triples not far from one line out
        scale = np.prod(np.linalg.norm(systems, axis=2), axis=1)
        solvable = np.abs(np.linalg.det(systems)) > 1e-9 * scale
    if not solvable.any():
        return None
    sol = np.linalg.solve(systems[solvable], y[picks[solvable]][..., None])[..., 0]
    c, m = sol[:, 0], sol[:, 1:]
    keep = (c > 0) & np.all(np.abs(m) <= MAX_MIX, axis=1)
    if not keep.any():
        return None
    c, m = c[keep], m[keep]
    r = y[None, :] - m @ vo.T
    tol = (MIX_TOLERANCE * c)[:, None]
    on = np.abs(r - c[:, None]) <= tol
    counts = np.where(np.any(r > c[:, None] + tol, axis=1), 0, on.sum(axis=1))  # none beyond
    k = int(np.argmax(counts))
    if counts[k] < MIN_RUNS * MIN_RUN:
        return None
    best = on[k]
    if len(np.unique(vo[best], axis=0)) < MIN_RUNS * MIN_RUN:
        # three points fix a plane: an input that repeats itself exactly (an emulator's walk
        # played again and again) put 27 samples on one, three points 9 times over; a rail
        # holds samples whose other axes differ
        return None
    sol = np.linalg.lstsq(design[best], y[best], rcond=None)[0]
    m = sol[1:]
    if not np.all(np.abs(m) <= MAX_MIX):
        return None
    w = np.zeros(v.shape[1])
    w[a] = 1.0
    w[others] = -sign * m
    return w if _flat_top(sign * (v @ w), rate_hz) is not None else None


def unmixed_levels(values: FloatArray, rate_hz: float = 0.0) -> tuple[Levels, FloatArray | None]:
    """:func:`flat_top_levels`, with the rails a calibration mixed found where those are
    not (module docstring): ``(levels, axes)``, the levels of ``values @ axes.T`` (``axes``
    None: of ``values`` itself)."""
    v = np.asarray(values, dtype=np.float64)
    v = v.reshape(len(v), -1)
    lo, hi = flat_top_levels(v, rate_hz)
    k = v.shape[1]
    if k < 2 or (np.isfinite(lo).all() and np.isfinite(hi).all()):
        return (lo, hi), None
    axes = np.eye(k)
    mixed = False
    for a in range(k):
        if np.isfinite(hi[a]) and np.isfinite(lo[a]):
            continue
        for sign in (1.0, -1.0):
            w = _mixed_rail(v, a, sign, rate_hz)
            if w is not None:
                axes[a], mixed = w, True
                break
    if not mixed:
        return (lo, hi), None
    lo, hi = flat_top_levels(v @ axes.T, rate_hz)
    return (lo, hi), axes


def known_levels(values: FloatArray, full_scale: float, rate_hz: float = 0.0) -> Levels:
    """±``full_scale`` on every axis of a channel whose range is known, when its peak is
    :data:`KNOWN_RANGE_REACHED` to :data:`KNOWN_RANGE_SLACK` × the full scale; else the data
    rule."""
    v = np.asarray(values, dtype=np.float64)
    v = v.reshape(len(v), -1)
    with np.errstate(invalid="ignore"):
        peak = float(np.nanmax(np.abs(v))) if np.isfinite(v).any() else 0.0
    if not KNOWN_RANGE_REACHED <= peak / full_scale <= KNOWN_RANGE_SLACK:
        # far beyond it: not that sensor; short of it: nothing reached the rail, or a sensor
        # of another range (a Shimmer3R's low-noise accelerometer at ±4 g peaking at 2.5 g
        # would otherwise count every sample above 1.98 g): the data rule decides
        return flat_top_levels(v, rate_hz)
    k = v.shape[1]
    return np.full(k, -full_scale), np.full(k, full_scale)


#: the channels a file's clip levels are found for
LEVEL_CHANNELS = ("accel_ln", "accel_wr", "gyro", "mag")


def channel_levels(
    channels: Mapping[str, FloatArray], rate_hz: float, *, known_ln: bool
) -> tuple[dict[str, Levels], dict[str, FloatArray]]:
    """The clip levels of a file's IMU channels, and the axes of those whose rails the
    calibration mixed (:func:`unmixed_levels`): the low-noise accelerometer at the Shimmer3's
    ±2 g when ``known_ln`` (the file names it ``Accel_LN``), every other channel by the data
    rule."""
    levels: dict[str, Levels] = {}
    axes: dict[str, FloatArray] = {}
    for name in LEVEL_CHANNELS:
        if name not in channels:
            continue
        if name == "accel_ln" and known_ln:
            levels[name] = known_levels(channels[name], ACCEL_LN_FULL_SCALE, rate_hz)
            continue
        levels[name], mix = unmixed_levels(channels[name], rate_hz)
        if mix is not None:
            axes[name] = mix
    return levels, axes


def encode_levels(
    levels: Mapping[str, Levels], axes: Mapping[str, FloatArray] | None = None
) -> str:
    """``"accel_ln=lo_x,lo_y,lo_z,hi_x,hi_y,hi_z;gyro=…;gyro@axes=w_xx,w_xy,…"`` (``inf``:
    that side never clips; ``@axes``: the rows the levels apply to, row by row)."""
    parts = [
        f"{name}=" + ",".join(repr(float(x)) for x in (*lo, *hi))
        for name, (lo, hi) in levels.items()
    ]
    parts += [
        f"{name}{AXES_SUFFIX}=" + ",".join(repr(float(x)) for x in np.ravel(w))
        for name, w in (axes or {}).items()
    ]
    return ";".join(parts)


def _entries(text: str) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for part in text.split(";"):
        name, _, numbers = part.partition("=")
        try:
            xs = np.array([float(x) for x in numbers.split(",")], dtype=np.float64)
        except ValueError:
            continue
        if name.strip() and len(xs):
            out[name.strip()] = xs
    return out


def decode_levels(text: str) -> dict[str, Levels]:
    """The levels of :func:`encode_levels` (malformed entries are skipped)."""
    out: dict[str, Levels] = {}
    for name, xs in _entries(text).items():
        if AXES_SUFFIX in name or len(xs) % 2:
            continue
        k = len(xs) // 2
        out[name] = (xs[:k], xs[k:])
    return out


def decode_axes(text: str) -> dict[str, FloatArray]:
    """The channels' axes of :func:`encode_levels` (k × k; malformed entries are skipped)."""
    out: dict[str, FloatArray] = {}
    for name, xs in _entries(text).items():
        k = round(len(xs) ** 0.5)
        if name.endswith(AXES_SUFFIX) and k * k == len(xs) and np.isfinite(xs).all():
            out[name.removesuffix(AXES_SUFFIX)] = xs.reshape(k, k)
    return out
