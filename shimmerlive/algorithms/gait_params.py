"""Gait parameters beyond stride length and timing: per stride, per walk, and from two units.

Per stride (filled in by the default engine as each stride closes):

- :func:`stride_shape`: foot (or shank) pitch at initial and terminal contact and the lateral
  deviation of the sensor's path;
- :func:`stance_time_s`: the stance time of a stride as gaitmap defines it (terminal contact
  minus the previous initial contact).

Per walk (plain dicts of named values, ready for the report's ``walks[].variability`` and
``walks[].asymmetry``; ``None`` values with a ``reason`` when there are too few strides):

- :func:`steady_state` picks the strides that count (the rule is in docs/gait-parameters.md);
- :func:`variability`: SD and CV of stride time, stride length and velocity;
- :func:`asymmetry`: symmetry indices left/right of stride time, swing time and stride length;
- :func:`two_unit_parameters`: step time and step length left→right and right→left, double
  and single support, from the contacts of both feet on one time base
  (:func:`on_common_time` maps a unit's strides from its device clock).

Every definition is in docs/gait-parameters.md. Pure module: numpy only, no clock, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from shimmerlive.algorithms.common import interp
from shimmerlive.algorithms.ins import quat_to_matrix, same_rotation_path
from shimmerlive.algorithms.walks import END_LENGTH_SHARE, FRAGMENT_SHARE, MERGED_SHARE
from shimmerlive.records import FloatArray, Stride

__all__ = [
    "MIN_ASYMMETRY_STRIDES",
    "MIN_VARIABILITY_STRIDES",
    "TRIM_STRIDES",
    "TURN_DEG",
    "StrideShape",
    "asymmetry",
    "on_common_time",
    "pitch_deg",
    "quat_to_matrix",
    "stance_time_s",
    "steady_state",
    "stride_shape",
    "symmetry_index",
    "two_unit_parameters",
    "variability",
]

#: strides left out at each end of a walk (gait initiation and termination)
TRIM_STRIDES = 2
#: a stride turning more than this (degrees, either way) is a turn stride
TURN_DEG = 20.0
#: a stride shorter than this with neither an initial nor a terminal contact is no step: the
#: foot turned or rocked inside one stance (a pivot), and the detector saw two stances
NO_SWING_M = 0.05
#: fewest steady-state strides for variability (fewer: null with a reason)
MIN_VARIABILITY_STRIDES = 10
#: fewest steady-state strides of each foot for asymmetry and the two-unit parameters
MIN_ASYMMETRY_STRIDES = 5


# --- per stride ----------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class StrideShape:
    """Pitch at the contacts (degrees, toe up positive) and lateral deviation (m, + = left)."""

    ic_angle_deg: float = math.nan
    tc_angle_deg: float = math.nan
    lateral_deviation_m: float = math.nan


def pitch_deg(rot: FloatArray, rot_flat: FloatArray, heading_rad: float) -> FloatArray:
    """Pitch (degrees, toe up positive) of each attitude ``rot`` (…, 3, 3; sensor → navigation,
    z up) relative to ``rot_flat``, the attitude with the foot flat, about the horizontal axis
    perpendicular to ``heading_rad``.

    The direction that pointed along the walking direction at ``rot_flat`` is followed: its
    elevation above the horizontal is the pitch. It does not depend on how the sensor's axes sit
    on the foot.
    """
    fwd = np.array([math.cos(heading_rad), math.sin(heading_rad), 0.0])
    body = rot_flat.T @ fwd  # the sensor-frame direction that points forward at flat foot
    d = np.asarray(rot) @ body
    along = d[..., 0] * fwd[0] + d[..., 1] * fwd[1]
    out: FloatArray = np.degrees(np.arctan2(d[..., 2], along))
    return out


def _bracket(t: FloatArray, at: float) -> int:
    """The sample ``j`` with ``t[j] ≤ at < t[j + 1]`` (``len(t) − 2`` at the last sample), or
    −1 when ``at`` is not finite or lies outside ``t``."""
    if not math.isfinite(at) or at < t[0] or at > t[-1]:
        return -1
    return min(int(t.searchsorted(at, side="right")) - 1, len(t) - 2)


def _pitch_at(
    t: FloatArray, rot: FloatArray, flat: FloatArray, heading_rad: float, at: float
) -> float:
    """:func:`pitch_deg` of ``rot`` relative to ``flat``, linearly interpolated at time ``at``
    (``nan`` outside ``t``). Only the two samples around ``at`` are evaluated: the same values
    as interpolating the pitch of every sample."""
    j = _bracket(t, at)
    if j < 0:
        return math.nan
    return float(interp(at, t[j : j + 2], pitch_deg(rot[j : j + 2], flat, heading_rad), None, None))


def stride_shape(
    t_s: FloatArray,
    quat_wxyz: FloatArray,
    position_m: FloatArray,
    heading_rad: float,
    initial_contact_s: float,
    terminal_contact_s: float,
    rot: FloatArray | None = None,
) -> StrideShape:
    """Pitch at the contacts and lateral deviation of one stride (mid-stance to mid-stance).

    ``t_s``, ``quat_wxyz`` (sensor → navigation) and ``position_m`` are the stride's samples
    from (near) the opening mid-stance to the closing one; ``rot``, if given, is
    ``quat_to_matrix(quat_wxyz)`` already computed. The terminal contact's pitch is taken
    relative to the attitude at the stride's first sample (the stance it leaves), the initial
    contact's relative to the last (the stance it lands in); both are foot-flat instants.

    ``lateral_deviation_m`` is the signed largest distance of the sensor's horizontal path from
    the straight line joining its first and last points (+ = left of the direction of travel):
    gaitmap's ``max_lateral_excursion`` with a side.
    """
    n = len(t_s)
    if n < 3:
        return StrideShape()
    t = np.asarray(t_s, dtype=float)
    if rot is None:
        rot = quat_to_matrix(np.asarray(quat_wxyz, dtype=float))
    tc = _pitch_at(t, rot, rot[0], heading_rad, terminal_contact_s)
    ic = _pitch_at(t, rot, rot[-1], heading_rad, initial_contact_s)
    p = np.asarray(position_m, dtype=float)[:, :2]
    chord = p[-1] - p[0]
    length = float(np.hypot(chord[0], chord[1]))
    lateral = math.nan
    if length > 1e-3:
        normal = np.array([-chord[1], chord[0]]) / length
        d = (p - p[0]) @ normal
        lateral = float(d[int(np.abs(d).argmax())])
    return StrideShape(ic, tc, lateral)


def stance_time_s(
    previous_ic_s: float, terminal_contact_s: float, start_s: float, duration_s: float
) -> float:
    """Stance time of a stride: terminal contact minus the initial contact of the same stance
    (the previous stride's), as gaitmap's stride time − swing time. ``nan`` when that contact
    is unknown (the first stride of a walk, after standing) or is not the one of the stance
    the stride starts in (it must precede the stride's start, the mid-stance, by less than half
    the stride's duration)."""
    st = terminal_contact_s - previous_ic_s
    lead = start_s - previous_ic_s
    ok = math.isfinite(st) and 0.0 < st < duration_s and 0.0 <= lead < 0.5 * duration_s
    return st if ok else math.nan


# --- per walk ------------------------------------------------------------------------------------


def steady_state(
    strides: Sequence[Stride], *, walking_only: bool = True
) -> tuple[list[Stride], dict[str, int]]:
    """The steady-state strides of one walk of one unit (in time order) and what was left out.

    Left out: the first and last :data:`TRIM_STRIDES` strides of the walk (gait initiation and
    termination, including any stride that starts or ends standing), turn strides (turning
    angle beyond ±:data:`TURN_DEG`), strides without a finite length or duration, strides
    without a swing (under :data:`NO_SWING_M` with no initial or terminal contact: a pivot or
    a rocking foot inside one stance, which put a 0.26 s, 1.5 cm "stride" into a real walk's
    mean ± SD), and strides that are no walking strides: not one gait cycle long (shorter
    than ``FRAGMENT_SHARE``, 0.6, of the walk's median duration, or ``MERGED_SHARE``, 1.75, of
    it or longer, as the step frequency counts them: ``walks.gait_cycles``) or shorter than
    ``END_LENGTH_SHARE`` (half) of the walk's median length. Real U-turns left 0.40 s, 9 cm,
    0.57 s, 7 cm and 0.74 s, 9 cm "strides" that turned less than the turn limit, and walk rows
    of 1.19 ± 0.34 and 1.35 ± 0.42 m; two strides read as one are no steady-state stride either.
    ``walking_only=False`` keeps these (the verdict's check of how much stride durations vary
    looks for them).
    """
    ordered = sorted(strides, key=lambda s: s.start_s)
    n = len(ordered)
    durations = [s.duration_s for s in ordered if math.isfinite(s.duration_s) and s.duration_s > 0]
    median = float(np.median(durations)) if durations else math.nan
    lengths = [s.length_m for s in ordered if math.isfinite(s.length_m)]
    median_length = float(np.median(lengths)) if lengths else math.nan
    inner = ordered[TRIM_STRIDES : n - TRIM_STRIDES] if n > 2 * TRIM_STRIDES else []
    left_out = {
        "walk_ends": n - len(inner),
        "turns": 0,
        "incomplete": 0,
        "no_swing": 0,
        "not_walking": 0,
    }
    keep = []
    for s in inner:
        if math.isfinite(s.turning_angle_deg) and abs(s.turning_angle_deg) > TURN_DEG:
            left_out["turns"] += 1
        elif not (math.isfinite(s.length_m) and s.duration_s > 0):
            left_out["incomplete"] += 1
        elif (
            s.length_m < NO_SWING_M
            and not math.isfinite(s.initial_contact_s)
            and not math.isfinite(s.terminal_contact_s)
        ):
            left_out["no_swing"] += 1
        elif walking_only and (
            not FRAGMENT_SHARE * median <= s.duration_s < MERGED_SHARE * median
            or s.length_m < END_LENGTH_SHARE * median_length
        ):
            left_out["not_walking"] += 1
        else:
            keep.append(s)
    return keep, left_out


def _mean_sd_cv(values: Sequence[float]) -> tuple[float, float, float]:
    a = np.asarray([v for v in values if math.isfinite(v)], dtype=float)
    if len(a) < 2:
        return math.nan, math.nan, math.nan
    mean = float(a.mean())
    sd = float(a.std(ddof=1))
    return mean, sd, 100.0 * sd / mean if mean > 0 else math.nan


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


VARIABILITY_FIELDS = (
    "stride_time_mean_s",
    "stride_time_sd_s",
    "stride_time_cv_percent",
    "stride_length_mean_m",
    "stride_length_sd_m",
    "stride_length_cv_percent",
    "velocity_mean_mps",
    "velocity_sd_mps",
    "velocity_cv_percent",
)


def variability(strides: Sequence[Stride]) -> dict[str, Any]:
    """SD and CV (%, SD / mean) of stride time, stride length and velocity over the
    steady-state strides of one walk of one unit (sample SD, n − 1).

    Returns ``{"steady_state_strides": n, "left_out": {…}, <VARIABILITY_FIELDS>, "reason"}``;
    with fewer than :data:`MIN_VARIABILITY_STRIDES` steady-state strides every value is
    ``None`` and ``reason`` says why (else ``reason`` is ``None``).
    """
    keep, left_out = steady_state(strides)
    out: dict[str, Any] = {"steady_state_strides": len(keep), "left_out": left_out}
    if len(keep) < MIN_VARIABILITY_STRIDES:
        out.update(dict.fromkeys(VARIABILITY_FIELDS))
        out["reason"] = (
            f"{len(keep)} steady-state strides, {MIN_VARIABILITY_STRIDES} needed "
            f"(left out: {left_out['walk_ends']} at the walk's ends, {left_out['turns']} turning, "
            f"{left_out['incomplete']} incomplete, {left_out['no_swing']} without a swing, "
            f"{left_out['not_walking']} no walking strides)"
        )
        return out
    for name, values in (
        ("stride_time", [s.duration_s for s in keep]),
        ("stride_length", [s.length_m for s in keep]),
        ("velocity", [s.velocity_mps for s in keep]),
    ):
        unit = {"stride_time": "s", "stride_length": "m", "velocity": "mps"}[name]
        mean, sd, cv = _mean_sd_cv(values)
        out[f"{name}_mean_{unit}"] = _num(mean)
        out[f"{name}_sd_{unit}"] = _num(sd)
        out[f"{name}_cv_percent"] = _num(cv)
    out["reason"] = None
    return out


def symmetry_index(left: float, right: float) -> float:
    """Symmetry index (%) of a left and a right value: 100 (R − L) / ((R + L) / 2); 0 is
    symmetric, positive means the right value is larger (Robinson et al. 1987)."""
    m = 0.5 * (left + right)
    if not (math.isfinite(m) and m != 0.0):
        return math.nan
    return 100.0 * (right - left) / m


ASYMMETRY_FIELDS = (
    "stride_time_si_percent",
    "swing_time_si_percent",
    "stride_length_si_percent",
)


def asymmetry(left: Sequence[Stride], right: Sequence[Stride]) -> dict[str, Any]:
    """Left/right symmetry indices of one walk from the two units' strides (each foot's
    steady-state strides, means compared by :func:`symmetry_index`).

    Returns ``{"steady_state_strides": {"left": n, "right": m}, <ASYMMETRY_FIELDS>, "reason"}``;
    with fewer than :data:`MIN_ASYMMETRY_STRIDES` steady-state strides on either foot the values
    are ``None`` and ``reason`` says why.
    """
    kl, kr, out = _both_feet(left, right, ASYMMETRY_FIELDS)
    if out["reason"]:
        return out

    def mean(xs: Sequence[Stride], attr: str) -> float:
        a = np.asarray([getattr(s, attr) for s in xs], dtype=float)
        a = a[np.isfinite(a)]
        return float(a.mean()) if len(a) else math.nan

    for name, attr in (
        ("stride_time", "duration_s"),
        ("swing_time", "swing_time_s"),
        ("stride_length", "length_m"),
    ):
        out[f"{name}_si_percent"] = _num(symmetry_index(mean(kl, attr), mean(kr, attr)))
    out["reason"] = None
    return out


def _both_feet(
    left: Sequence[Stride], right: Sequence[Stride], fields: Sequence[str]
) -> tuple[list[Stride], list[Stride], dict[str, Any]]:
    """Both feet's steady-state strides and the result object: every field ``None`` with a
    ``reason`` when either foot has too few or their mean stride times are too far apart to be
    one walk's, else only the counts (``reason`` empty)."""
    kl, _ = steady_state(left)
    kr, _ = steady_state(right)
    out: dict[str, Any] = {"steady_state_strides": {"left": len(kl), "right": len(kr)}}
    out["reason"] = _too_few(len(kl), len(kr)) or _not_one_cadence(
        _mean_duration(kl), _mean_duration(kr)
    )
    if out["reason"]:
        out.update(dict.fromkeys(fields))
    return kl, kr, out


def _mean_duration(strides: Sequence[Stride]) -> float:
    values = [s.duration_s for s in strides if math.isfinite(s.duration_s)]
    return sum(values) / len(values) if values else math.nan


def _too_few(n_left: int, n_right: int) -> str:
    if n_left >= MIN_ASYMMETRY_STRIDES and n_right >= MIN_ASYMMETRY_STRIDES:
        return ""
    return (
        f"{n_left} left and {n_right} right steady-state strides, "
        f"{MIN_ASYMMETRY_STRIDES} of each foot needed"
    )


# --- two units -----------------------------------------------------------------------------------


def on_common_time(strides: Sequence[Stride], to_common: Callable[[float], float]) -> list[Stride]:
    """``strides`` of one unit with every time mapped from its device clock onto the common
    time base by ``to_common`` (e.g. the device-clock → host-time fit: offset and drift).
    Durations are scaled by the local rate of the mapping."""
    out = []
    for s in strides:
        a, b = to_common(s.start_s), to_common(s.end_s)
        rate = (b - a) / s.duration_s if s.duration_s > 0 else 1.0

        def f(x: float) -> float:
            return to_common(x) if math.isfinite(x) else math.nan

        out.append(
            replace(
                s,
                start_s=a,
                end_s=b,
                initial_contact_s=f(s.initial_contact_s),
                terminal_contact_s=f(s.terminal_contact_s),
                stance_time_s=s.stance_time_s * rate,
                swing_time_s=s.swing_time_s * rate,
            )
        )
    return out


@dataclass(frozen=True, slots=True)
class _Foot:
    ic: FloatArray  # initial contacts, sorted
    tc: FloatArray  # terminal contacts, sorted
    strides: list[Stride]


def _foot(strides: Sequence[Stride]) -> _Foot:
    ic = np.array(
        sorted(s.initial_contact_s for s in strides if math.isfinite(s.initial_contact_s))
    )
    tc = np.array(
        sorted(s.terminal_contact_s for s in strides if math.isfinite(s.terminal_contact_s))
    )
    return _Foot(ic, tc, sorted(strides, key=lambda s: s.start_s))


def _next(times: FloatArray, after: float) -> float:
    i = int(np.searchsorted(times, after, side="right"))
    return float(times[i]) if i < len(times) else math.inf


def _steps(a: _Foot, b: _Foot) -> tuple[list[float], list[float], list[float]]:
    """Steps from a contact of foot ``a`` to the next of foot ``b``: (step times, double
    support after each contact of ``a``, the contact times of ``b``)."""
    steps, ds, lands = [], [], []
    stride = float(np.median([s.duration_s for s in a.strides])) if a.strides else math.inf
    for t0 in a.ic:
        t1 = _next(b.ic, t0)
        if t1 >= _next(a.ic, t0) or t1 - t0 >= stride:
            continue  # foot b made no step before foot a's next one: not a step a → b
        steps.append(t1 - t0)
        lands.append(t1)
        # the trailing foot b leaves the floor: initial double support after a's contact
        off = _next(b.tc, t0)
        if off < t1 and off < _next(a.tc, t0):
            ds.append(off - t0)
    return steps, ds, lands


def _step_lengths(lands: list[float], steps: list[float], foot: _Foot) -> list[float]:
    """Step lengths under constant walking speed over each stride: the stride of the landing
    foot that ends with that contact, its length × step time / its stride time."""
    out = []
    for t1, dt in zip(lands, steps, strict=True):
        for s in foot.strides:
            if math.isfinite(s.initial_contact_s) and abs(s.initial_contact_s - t1) < 1e-9:
                prev = _next_before(foot.ic, t1)
                period = t1 - prev if math.isfinite(prev) else s.duration_s
                if 0.5 * s.duration_s < period < 2.0 * s.duration_s:
                    out.append(s.length_m * dt / period)
                break
    return out


def _next_before(times: FloatArray, t: float) -> float:
    i = int(np.searchsorted(times, t, side="left")) - 1
    return float(times[i]) if i >= 0 else math.nan


TWO_UNIT_FIELDS = (
    "step_time_lr_s",
    "step_time_rl_s",
    "step_length_lr_m",
    "step_length_rl_m",
    "double_support_s",
    "double_support_percent",
    "single_support_left_s",
    "single_support_right_s",
    "single_support_left_percent",
    "single_support_right_percent",
    "gait_cycle_s",
)


def two_unit_parameters(left: Sequence[Stride], right: Sequence[Stride]) -> dict[str, Any]:
    """Step and support times of one walk from both feet's strides, **on one time base**.

    ``lr`` is a step from a left initial contact to the next right one (the right foot steps
    forward), ``rl`` the other way. Double support is the time both feet are on the floor
    per gait cycle (the two periods after each initial contact, until the other foot's terminal
    contact, summed); single support of a foot is the time it alone is on the floor, i.e. the
    other foot's swing. Percentages are of the mean gait cycle (the mean of both feet's stride
    times). Step length assumes the walking speed is constant over each stride (see
    docs/gait-parameters.md). Only steady-state strides count; with fewer than
    :data:`MIN_ASYMMETRY_STRIDES` on either foot every value is ``None`` with a ``reason``.
    """
    kl, kr, out = _both_feet(left, right, TWO_UNIT_FIELDS)
    if out["reason"]:
        return out
    fl, fr = _foot(kl), _foot(kr)
    lr, ds_after_l, lands_r = _steps(fl, fr)
    rl, ds_after_r, lands_l = _steps(fr, fl)

    def mean(xs: Sequence[float]) -> float:
        a = np.asarray([x for x in xs if math.isfinite(x)], dtype=float)
        return float(a.mean()) if len(a) else math.nan

    cycle = mean([s.duration_s for s in kl + kr])
    ds = mean(ds_after_l) + mean(ds_after_r)
    ss_left = mean([s.swing_time_s for s in kr])  # left alone on the floor: right swings
    ss_right = mean([s.swing_time_s for s in kl])

    def pct(x: float) -> float:
        return 100.0 * x / cycle if cycle > 0 else math.nan

    values = {
        "step_time_lr_s": mean(lr),
        "step_time_rl_s": mean(rl),
        "step_length_lr_m": mean(_step_lengths(lands_r, lr, fr)),
        "step_length_rl_m": mean(_step_lengths(lands_l, rl, fl)),
        "double_support_s": ds,
        "double_support_percent": pct(ds),
        "single_support_left_s": ss_left,
        "single_support_right_s": ss_right,
        "single_support_left_percent": pct(ss_left),
        "single_support_right_percent": pct(ss_right),
        "gait_cycle_s": cycle,
    }
    steps = {"lr": len(lr), "rl": len(rl)}
    misfit = _not_one_gait(values)
    if misfit:
        # two walks that are no one gait (two subjects, units not worn together, clocks not
        # on one time base): figures such as a double support longer than the gait cycle are
        # not reported
        out.update(dict.fromkeys(TWO_UNIT_FIELDS))
        out["steps"] = steps
        out["reason"] = misfit
        return out
    out.update({k: _num(v) for k, v in values.items()})
    out["steps"] = steps
    missing = [k for k in TWO_UNIT_FIELDS if out[k] is None]
    out["reason"] = (
        f"not measured: {', '.join(missing)} (no contact of the other foot between the steps)"
        if missing
        else None
    )
    return out


#: how far the two step times, and double plus the two single supports, may be from the gait
#: cycle (each sums to one cycle in any walk: Perry's gait cycle)
ONE_GAIT_TOLERANCE = 0.2
#: a step shorter than this share of the gait cycle (or longer than 1 − it) is no alternating
#: step: the units move together
IN_PHASE_SHARE = 0.2


#: how far apart the two feet's mean steady-state stride times may be, as a share of their
#: mean: the two feet of one walk take the same strides (the 110 IPOL walks: at most 7 %,
#: median 1.3 %); two subjects' feet paired by mistake were 28 % apart
STRIDE_TIME_TOLERANCE = 0.15


def _not_one_cadence(left_s: float, right_s: float) -> str:
    """Why the two feet's strides are not one walk's ("" when they can be)."""
    both = 0.5 * (left_s + right_s)
    if not (math.isfinite(both) and both > 0):
        return ""
    apart = abs(left_s - right_s) / both
    if apart <= STRIDE_TIME_TOLERANCE:
        return ""
    return (
        f"the left foot's strides take {left_s:.2f} s and the right's {right_s:.2f} s on "
        f"average, {100 * apart:.0f} % apart (the two feet of one walk take the same strides; "
        f"more than {100 * STRIDE_TIME_TOLERANCE:.0f} % is not one walk): the two units did not "
        "walk together (are they the two feet of one subject, in one trial?)"
    )


def _not_one_gait(v: Mapping[str, float]) -> str:
    """Why the two feet's figures do not make one gait cycle ("" when they do)."""
    cycle = v["gait_cycle_s"]
    steps = v["step_time_lr_s"] + v["step_time_rl_s"]
    phases = v["double_support_s"] + v["single_support_left_s"] + v["single_support_right_s"]
    if not (math.isfinite(cycle) and cycle > 0):
        return ""
    for side, step in (
        ("left → right", v["step_time_lr_s"]),
        ("right → left", v["step_time_rl_s"]),
    ):
        if math.isfinite(step) and not IN_PHASE_SHARE < step / cycle < 1.0 - IN_PHASE_SHARE:
            return (
                f"the step {side} takes {step:.2f} s, {100 * step / cycle:.0f} % of the gait cycle "
                f"of {cycle:.2f} s (a walk's steps take 30-70 %; below "
                f"{100 * IN_PHASE_SHARE:.0f} % or above {100 * (1 - IN_PHASE_SHARE):.0f} % they "
                "are no alternating steps): the two units move in phase, "
                "not as a subject's two feet (on one foot, or not walking together?)"
            )
    for what, total in (("the two step times", steps), ("double and single support", phases)):
        if math.isfinite(total) and abs(total - cycle) > ONE_GAIT_TOLERANCE * cycle:
            return (
                f"{what} add up to {total:.2f} s against a gait cycle of {cycle:.2f} s: the two "
                "units did not walk one gait together (are they the two feet of one subject, "
                "and do their clocks run at real time?)"
            )
    return ""


def stride_shape_fields(
    seg: Any, m: int, heading_rad: float, initial_contact_s: float, terminal_contact_s: float
) -> dict[str, float]:
    """:func:`stride_shape` of the default engine's stride over the samples ``0 … m`` of its
    filter segment (``seg``: an :class:`~shimmerlive.algorithms.ins.SegmentResult`), as
    :class:`~shimmerlive.records.Stride` keyword arguments. The segment's rotation matrices are
    reused when the stride's own would be computed the same way (see
    :func:`~shimmerlive.algorithms.ins.same_rotation_path`)."""
    rot = seg.rotation[: m + 1] if same_rotation_path(len(seg.t_s), m + 1) else None
    shape = stride_shape(
        seg.t_s[: m + 1],
        seg.quat_wxyz[: m + 1],
        seg.position_m[: m + 1],
        heading_rad,
        initial_contact_s,
        terminal_contact_s,
        rot,
    )
    return {
        "ic_angle_deg": shape.ic_angle_deg,
        "tc_angle_deg": shape.tc_angle_deg,
        "lateral_deviation_m": shape.lateral_deviation_m,
    }
