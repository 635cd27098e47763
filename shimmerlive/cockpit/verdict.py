"""A row and a verdict for each walk, the session's walk table and the per-walk CSV.

:func:`summarise_walk` turns a :class:`~shimmerlive.records.Walk`, its strides and what the run
knows about it (target cadence, expected distance, samples lost and link gaps during the walk,
clipped accelerometer samples, whether the baseline before it was still, the preset) into a
:class:`~shimmerlive.records.WalkSummary` with a verdict and plain reasons.

The rules (:class:`VerdictRules` holds the limits):

========================================================  ============
reason                                                    verdict
========================================================  ============
fewer than ``min_strides`` (10) strides                   ``invalid``
cadence more than 5 % off the target                      ``invalid``
stride length or speed beyond walking (2.5 m, 3 m/s)      ``invalid``
walk ratio (step length / cadence) under 0.002 m/(st/min)  ``attention``
stride duration varying by over 35 % (split, merged)      ``attention``
cadence outside 45-140 steps/min (validated: 50-130)      ``attention``
the run ended before the walk did (or the unit was lost)  ``attention``
the run began during the walk                             ``attention``
samples lost or a link gap during the walk                ``attention``
the accelerometer the analysis uses clipped               ``attention``
the gyroscope clipped                                     ``attention``
the baseline before the walk was not still                ``attention``
distance more than 10 % off the expected one (an uncut walk) ``attention``
the ``thesis`` preset (its lengths are off by metres)     ``attention``
sampled below ``min_rate_hz`` (40 Hz)                      ``attention``
the walk began during a baseline step                     ``attention``
========================================================  ============

``invalid`` means the walk cannot answer the protocol's question: too few strides for a cadence
or stride-length estimate, a walk not done at the cadence the step asked for (redo it), or
figures no walk gives (a wrong sampling rate or unit: check the input options).
``attention`` means the figures exist but one of them may be off for a known reason: look at it
before using it. A walk with no reason is ``valid``; the verdict is the worst of its reasons.
"""

from __future__ import annotations

import csv
import io
import math
from collections import Counter
from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from shimmerlive.algorithms.gait_params import steady_state
from shimmerlive.errors import OutputError
from shimmerlive.files import write_atomically
from shimmerlive.records import (
    Label,
    Stride,
    Verdict,
    Walk,
    WalkSummary,
    cadence_in_text,
    counted,
)
from shimmerlive.report import THESIS_WARNING as REPORT_THESIS_WARNING

__all__ = [
    "CSV_COLUMNS",
    "THESIS_WARNING",
    "VerdictRules",
    "analysis_clipped",
    "assess_walk",
    "format_number",
    "format_walk_row",
    "format_walk_table",
    "summarise_walk",
    "walk_csv_row",
    "walks_csv_text",
    "write_walks_csv",
]

THESIS_WARNING = REPORT_THESIS_WARNING
"""The thesis preset's warning, the report's own words (one text everywhere)."""

_RANK: dict[Verdict, int] = {"valid": 0, "attention": 1, "invalid": 2}


@dataclass(frozen=True, slots=True)
class VerdictRules:
    """The limits of the verdict rules (the defaults are issue 10's)."""

    min_strides: int = 10
    cadence_tolerance: float = 0.05  # fraction of the target
    distance_tolerance: float = 0.10  # fraction of the expected distance
    #: beyond these a walk's mean stride length or speed is no walk (running strides of elite
    #: sprinters reach 5 m; walking strides stay under 2 m, speeds under 2.5 m/s)
    max_stride_length_m: float = 2.5
    max_speed_mps: float = 3.0
    #: below this the stance phases of fast walking are a few samples long and the stride
    #: figures are rough (the validation matrix starts at 51.2 Hz)
    min_rate_hz: float = 40.0
    #: below this walk ratio (step length in m over cadence in steps/min; adults walk at
    #: 0.004-0.008 whatever their speed, Sekiya and Nagasaki 1998) the steps are far too short
    #: for their cadence: a file read at twice its sampling rate looks like this (0.0009, 140
    #: and 170 steps/min with 0.27 m strides); a toddler's steps come near it, hence attention
    min_walk_ratio: float = 0.002
    #: above this coefficient of variation of the steady strides' durations (five or more)
    #: the strides are not one walk's: merged (a stance missed: twice as long) or split (a
    #: swing found in a stance). A 30 steps/min walk read as 44.5 of split strides and a 180
    #: steps/min one read as 158.6 of merged strides varied by 42 %, both "valid". Real walks
    #: vary less: the 19 IPOL subjects' 232 walks (U-turns included) at most 27 % with five or
    #: more steady strides (median 8 %), the 9 loop walks at most 8 % (docs/results.md); the
    #: stride lengths are no test, their U-turns' short strides varied by up to 34 %
    max_stride_duration_cv: float = 0.35
    #: a cadence outside these is outside the 50-130 steps/min the stance detector was
    #: validated at (docs/results.md), with a margin: a 180 steps/min walk came out as 158.6
    #: with strides merged, "valid". The IPOL subjects walk at 75-130
    cadence_range_ppm: tuple[float, float] = (45.0, 140.0)


#: the cadences the validation matrix covers (docs/results.md)
VALIDATED_CADENCES = "50-130 steps/min"


def _mean_sd(values: Iterable[float]) -> tuple[float, float]:
    """Mean and sample SD of the finite ``values`` (NaN: none, or fewer than two for the SD)."""
    xs = [x for x in values if math.isfinite(x)]
    mean = sum(xs) / len(xs) if xs else float("nan")
    if len(xs) < 2:
        return mean, float("nan")
    return mean, math.sqrt(sum((x - mean) ** 2 for x in xs) / (len(xs) - 1))


def analysis_clipped(clipped: Mapping[str, int], channels: Collection[str] | None = None) -> int:
    """The clipped-sample count that matters for the analysis, from per-channel counts (as in
    :attr:`~shimmerlive.records.UnitStatus.clipped`): the wide-range accelerometer's when the
    unit streams it (the analysis replaces clipped low-noise samples by wide-range ones), else
    the low-noise one's. ``channels`` are the unit's channels; without them, a unit counts as
    streaming the wide-range accelerometer when ``clipped`` names it."""
    wide = "accel_wr" in (clipped if channels is None else channels)
    return int(clipped.get("accel_wr" if wide else "accel_ln", 0))


class WalkFactsLike(Protocol):
    """What the run knows about a walk (:class:`shimmerlive.pipeline.run.WalkFacts`)."""

    @property
    def label(self) -> Label | None: ...
    @property
    def lost_samples(self) -> int: ...
    @property
    def gaps(self) -> int: ...
    @property
    def clipped(self) -> Mapping[str, int]: ...
    @property
    def baseline_still(self) -> bool | None: ...
    @property
    def baseline_reason(self) -> str: ...
    @property
    def preset(self) -> str: ...


def assess_walk(
    walk: Walk,
    strides: Sequence[Stride],
    facts: WalkFactsLike,
    *,
    channels: Collection[str] | None = None,
) -> WalkSummary:
    """:func:`summarise_walk` with the run's facts: the ``assess_walk`` of a
    :class:`~shimmerlive.pipeline.run.Run` (``Run(..., assess_walk=assess_walk)``).
    ``channels`` (else ``facts.channels`` when the facts have them) are the unit's channels,
    to tell which accelerometer's clipping counts (see :func:`analysis_clipped`)."""
    if channels is None:
        channels = getattr(facts, "channels", None) or None  # () : not known
    return summarise_walk(
        walk,
        strides,
        label=facts.label,
        lost_samples=facts.lost_samples,
        link_gaps=facts.gaps,
        lost_packets=int(getattr(facts, "lost_packets", 0) or 0),
        marks=int(getattr(facts, "marks", 0) or 0),
        clipped_samples=analysis_clipped(facts.clipped, channels),
        gyro_clipped=int(facts.clipped.get("gyro", 0)),
        baseline_still=facts.baseline_still,
        baseline_reason=facts.baseline_reason,
        preset=facts.preset,
        cut_short=bool(getattr(facts, "cut_short", False)),
        unit_lost=bool(getattr(facts, "unit_lost", False)),
        cut_start=bool(getattr(facts, "cut_start", False)),
        link_cut=bool(getattr(facts, "link_cut", False)),
        sample_rate_hz=float(getattr(facts, "sample_rate_hz", 0.0) or 0.0),
    )


def lost_text(lost_samples: int, link_gaps: int = 0, lost_packets: int = 0) -> str:
    """How much was lost and in what, e.g. ``"106 samples lost in 103 packet losses"``, ``"256
    samples lost in 1 link gap"``, ``"300 samples lost in 1 link gap and 20 packet losses"``,
    ``"12 samples lost"`` (a file's holes). A packet loss (a skip of the sample counter the
    filter bridges) is no link gap (the link gone for a while)."""
    where = []
    if link_gaps > 0:
        where.append(f"{link_gaps} link gap{'s' if link_gaps > 1 else ''}")
    if lost_packets > 0:
        where.append(f"{lost_packets} packet loss{'es' if lost_packets > 1 else ''}")
    if lost_samples <= 0:
        return " and ".join(where) or "nothing lost"
    head = f"{lost_samples} sample{'s' if lost_samples != 1 else ''} lost"
    return head + (" in " + " and ".join(where) if where else "")


def summarise_walk(
    walk: Walk,
    strides: Sequence[Stride],
    *,
    label: Label | None = None,
    target_ppm: float | None = None,
    expected_distance_m: float | None = None,
    lost_samples: int = 0,
    link_gaps: int = 0,
    lost_packets: int = 0,
    marks: int = 0,
    clipped_samples: int = 0,
    gyro_clipped: int = 0,
    baseline_still: bool | None = None,
    baseline_reason: str = "",
    preset: str = "default",
    cut_short: bool = False,
    cut_start: bool = False,
    link_cut: bool = False,
    sample_rate_hz: float = 0.0,
    unit_lost: bool = False,
    rules: VerdictRules | None = None,
) -> WalkSummary:
    """The row of one walk, with its verdict and reasons (pure).

    The stride length mean ± SD is over the walk's steady-state strides (the variability rule,
    :func:`~shimmerlive.algorithms.gait_params.steady_state`: without the first and last
    strides and the turns), over all its strides when fewer than 3 are steady.

    Parameters
    ----------
    walk
        The walk as the walk splitter closed it.
    strides
        Its strides (strides of other walks or devices are ignored).
    label
        The protocol step's label; its ``target_ppm`` / ``expected_distance_m`` are used when
        those arguments are not given.
    lost_samples, link_gaps, lost_packets
        Samples lost during the walk, and the stretches they were lost in: link gaps (the link
        gone for a while, a reconnection) and lost packets (a skip of the sample counter the
        filter bridges; :attr:`~shimmerlive.records.LinkGap.kind`); a file's holes (a counter
        jump, a time step over 2.5 periods, rows not numbers) add to ``lost_samples`` only.
    marks
        Markers of implausible samples (a link without CRC) during the walk.
    clipped_samples
        Samples of the walk on which the accelerometer the analysis uses clipped (see
        :func:`analysis_clipped`).
    gyro_clipped
        Samples of the walk on which the gyroscope clipped: the orientation, and with it the
        strides and the path, are off (a ±250 deg/s range clipped every swing: strides 26 %
        long, "valid").
    baseline_still
        Whether the standing baseline before the walk passed the still check (``None``: not
        checked); ``baseline_reason`` says why not.
    preset
        The analysis preset; ``"thesis"`` adds :data:`THESIS_WARNING`.
    cut_short
        The run ended while the walk went on (no standing after its last stride); with
        ``unit_lost``, the unit was lost for good during the walk (the run went on without it).
    cut_start
        The run began while the walk went on (the unit moving at its first sample).
    link_cut
        A link gap (among ``link_gaps``) cut the walk's start or end off: no closure.
    sample_rate_hz
        The unit's sample rate (0: not known, no rule).
    """
    r = rules or VerdictRules()
    if label is not None:
        target_ppm = label.target_ppm if target_ppm is None else target_ppm
        if target_ppm is None:  # a typed or --label label naming its cadence: the viewer's too
            target_ppm = cadence_in_text(label.text)
        expected_distance_m = (
            label.expected_distance_m if expected_distance_m is None else expected_distance_m
        )
    own = [s for s in strides if s.walk == walk.index and s.device == walk.device]
    steady, _ = steady_state(own)
    # length and speed over the same strides: the steady state (the first and last strides,
    # into and out of standing, left out) when it has three or more
    used = steady if len(steady) >= 3 else own
    speeds = [x for x in (s.velocity_mps for s in used) if math.isfinite(x)]
    sl_mean, sl_sd = _mean_sd(s.length_m for s in used)
    n_strides = walk.strides
    ppm = walk.step_frequency_ppm
    reasons: list[tuple[Verdict, str]] = []
    if n_strides < r.min_strides:
        reasons.append(
            ("invalid", f"only {counted(n_strides, 'stride')} (at least {r.min_strides} needed)")
        )
    error_ppm: float | None = None
    if target_ppm is not None:
        error_ppm = ppm - target_ppm if math.isfinite(ppm) else None
        if n_strides < r.min_strides and len(steady) < 3:
            pass  # no steady strides to time: the cadence falls back to strides that touch
            # the standing (a 3-stride walk at 100 ppm read 91.7, "8.3 % off the target")
        elif error_ppm is None:
            reasons.append(("invalid", f"no cadence measured (target {target_ppm:g} ppm)"))
        elif abs(error_ppm) > r.cadence_tolerance * target_ppm:
            reasons.append(
                (
                    "invalid",
                    f"cadence {ppm:.1f} ppm is {100 * error_ppm / target_ppm:+.1f} % off the "
                    f"target {target_ppm:g} ppm (limit ±{100 * r.cadence_tolerance:g} %)",
                )
            )
    too_long = math.isfinite(sl_mean) and sl_mean > r.max_stride_length_m
    speed = sum(speeds) / len(speeds) if speeds else walk.mean_stride_velocity_mps
    too_fast = math.isfinite(speed) and speed > r.max_speed_mps
    if too_long or too_fast:
        what = f"stride length {sl_mean:.2f} m" if too_long else f"speed {speed:.2f} m/s"
        limit = f"{r.max_stride_length_m:g} m" if too_long else f"{r.max_speed_mps:g} m/s"
        if preset != "thesis":  # the thesis preset's lengths are known to be off by metres
            reasons.append(
                (
                    "invalid",
                    f"{what} is beyond any walk ({limit}): check the sampling rate and the "
                    "units of the input, and that the motion was walking",
                )
            )
    lo, hi = r.cadence_range_ppm
    if math.isfinite(ppm) and not lo <= ppm <= hi and n_strides >= r.min_strides:
        reasons.append(
            (
                "attention",
                f"cadence {ppm:.1f} steps/min is outside the {VALIDATED_CADENCES} the stance "
                "detector is validated at: check the stance phases for missed or extra ones",
            )
        )
    # over the steady strides only: the first and last hold standing, turns are not steady;
    # but with the pieces of split strides and merged ones, which this check is for
    timed, _ = steady_state(own, walking_only=False)
    d_mean, d_sd = _mean_sd(s.duration_s for s in timed)
    cv = d_sd / d_mean if len(timed) >= 5 and d_mean > 0 else float("nan")
    if math.isfinite(cv) and cv > r.max_stride_duration_cv:
        reasons.append(
            (
                "attention",
                f"stride duration varies by {100 * cv:.0f} % (SD over mean of the steady "
                f"strides; real walks stay under {100 * r.max_stride_duration_cv:g} %): strides "
                "merged or split? Look at the stance phases (the detector is validated at "
                f"{VALIDATED_CADENCES})",
            )
        )
    walk_ratio = 0.5 * sl_mean / ppm if math.isfinite(ppm) and ppm > 0 else float("nan")
    if math.isfinite(walk_ratio) and walk_ratio < r.min_walk_ratio and preset != "thesis":
        reasons.append(
            (
                "attention",
                f"steps of {0.5 * sl_mean:.2f} m at {ppm:.0f} steps/min are far shorter than any "
                f"walk takes at that cadence (walk ratio {walk_ratio:.4f} m/(steps/min), adults "
                "0.004-0.008): check the sampling rate, and that the motion was walking",
            )
        )
    if label is not None and label.kind == "baseline":
        reasons.append(
            (
                "attention",
                "the walk began during a standing baseline step (the subject set off before "
                "the protocol's next walk): its label, target and baseline are the baseline's",
            )
        )
    if 0 < sample_rate_hz < r.min_rate_hz:
        reasons.append(
            (
                "attention",
                f"sampled at {sample_rate_hz:.3g} Hz, below the {r.min_rate_hz:g} Hz the stride "
                "figures need (stance phases a few samples long): record at 51.2 Hz or more",
            )
        )
    if cut_short:
        reasons.append(
            (
                "attention",
                "the unit was lost for good during the walk: these are its strides up to the "
                "loss (no closure)"
                if unit_lost
                else "the run ended before the walk did: these are its first strides only "
                "(no closure)",
            )
        )
    if cut_start:
        reasons.append(
            (
                "attention",
                "the run began during the walk (the unit was moving at its first sample): "
                "its first strides are missing (no closure; its distance is of the rest)",
            )
        )
    if lost_samples > 0 or link_gaps > 0 or lost_packets > 0:
        cut = " (one cut its start or end off: no closure)" if link_cut else ""
        reasons.append(
            (
                "attention",
                lost_text(lost_samples, link_gaps, lost_packets) + " during the walk" + cut,
            )
        )
    if marks > 0:
        reasons.append(
            (
                "attention",
                f"implausible jumps in the samples marked {marks} time{'s' if marks > 1 else ''} "
                "during the walk (the link has no CRC: corrupted bytes can pass)",
            )
        )
    restarts = getattr(walk, "filter_restarts", 0)
    if restarts:
        times = "once" if restarts == 1 else f"{restarts} times"
        reasons.append(
            (
                "attention",
                f"no closure: the filter restarted {times} inside the walk after a data gap "
                "(the positions before and after a restart are not connected)",
            )
        )
    if clipped_samples > 0:
        reasons.append(
            (
                "attention",
                f"accelerometer clipped on {counted(clipped_samples, 'sample')} (velocity and "
                "stride length may be short; choose a wider range)",
            )
        )
    if gyro_clipped > 0:
        reasons.append(
            (
                "attention",
                f"gyroscope clipped on {counted(gyro_clipped, 'sample')} (the orientation, "
                "stride length and path are off; record with its widest range: ±2000 deg/s "
                "on a Shimmer3, as `live` sets it by default)",
            )
        )
    if baseline_still is False:
        why = f": {baseline_reason}" if baseline_reason else ""
        reasons.append(("attention", f"the baseline before the walk was not still{why}"))
    if expected_distance_m is not None and not (cut_short or cut_start or link_cut):
        # a walk the run's end, its start or a link gap cut: its part is short of the whole
        # by that cut (said above), not by the path walked or the estimate
        d = walk.distance_m
        off = (d - expected_distance_m) / expected_distance_m if math.isfinite(d) else math.inf
        if abs(off) > r.distance_tolerance:
            measured = f"{d:.1f} m" if math.isfinite(d) else "not measured"
            reasons.append(
                (
                    "attention",
                    f"distance {measured} is {100 * off:+.1f} % off the expected "
                    f"{expected_distance_m:g} m (limit ±{100 * r.distance_tolerance:g} %)"
                    if math.isfinite(off)
                    else f"distance {measured} (expected {expected_distance_m:g} m)",
                )
            )
    if preset == "thesis":
        reasons.append(("attention", THESIS_WARNING))
    verdict: Verdict = max((v for v, _ in reasons), key=_RANK.__getitem__, default="valid")
    return WalkSummary(
        device=walk.device,
        walk=walk.index,
        label=walk.label,
        start_s=walk.start_s,
        end_s=walk.end_s,
        strides=n_strides,
        step_frequency_ppm=ppm,
        stride_length_mean_m=sl_mean,
        stride_length_sd_m=sl_sd,
        velocity_mps=speed,
        distance_m=walk.distance_m,
        # a walk cut at either end does not end where it began: its closure means nothing
        closure_error_m=(math.nan if cut_short or cut_start or link_cut else walk.closure_error_m),
        target_ppm=target_ppm,
        step_frequency_error_ppm=error_ppm,
        expected_distance_m=expected_distance_m,
        verdict=verdict,
        reasons=tuple(text for _, text in reasons),
        filter_restarts=restarts,
    )


# --- output -----------------------------------------------------------------------------------


def _num(v: float | None, fmt: str, dash: str = "—") -> str:
    """``v`` formatted, ``dash`` when unknown; never a negative zero (``-0.0`` → ``+0.0``)."""
    if v is None or not math.isfinite(v):
        return dash
    text = format(v, fmt)
    return text.replace("-", "+" if "+" in fmt else "", 1) if float(text) == 0 else text


def _pct(a: float | None, b: float | None) -> float | None:
    if a is None or b is None or not math.isfinite(a) or b == 0:
        return None
    return 100.0 * (a - b) / b


format_number = _num


def walk_csv_row(s: WalkSummary) -> dict[str, Any]:
    """One walk's row of the per-walk CSV as plain data, with the errors in percent; numbers
    that are not known are ``None``."""

    def clean(v: float | None) -> float | None:
        return None if v is None or not math.isfinite(v) else float(v)

    return {
        "device": s.device,
        "walk": s.walk,
        "label": s.label,
        "start_s": clean(s.start_s),
        "end_s": clean(s.end_s),
        "verdict": s.verdict,
        "reasons": list(s.reasons),
        "target_ppm": clean(s.target_ppm),
        "step_frequency_ppm": clean(s.step_frequency_ppm),
        "step_frequency_error_ppm": clean(s.step_frequency_error_ppm),
        "step_frequency_error_percent": clean(_pct(s.step_frequency_ppm, s.target_ppm)),
        "strides": s.strides,
        "stride_length_mean_m": clean(s.stride_length_mean_m),
        "stride_length_sd_m": clean(s.stride_length_sd_m),
        "velocity_mps": clean(s.velocity_mps),
        "distance_m": clean(s.distance_m),
        "expected_distance_m": clean(s.expected_distance_m),
        "distance_error_percent": clean(_pct(s.distance_m, s.expected_distance_m)),
        "closure_error_m": clean(s.closure_error_m),
        "path_rms_m": clean(s.path_rms_m),
        "path_end_error_m": clean(s.path_end_error_m),
    }


CSV_COLUMNS = (
    "device", "walk", "label", "start_s", "end_s", "verdict", "reasons", "target_ppm",
    "step_frequency_ppm", "step_frequency_error_ppm", "step_frequency_error_percent", "strides",
    "stride_length_mean_m", "stride_length_sd_m", "velocity_mps", "distance_m",
    "expected_distance_m", "distance_error_percent", "closure_error_m", "path_rms_m",
    "path_end_error_m",
)  # fmt: skip
"""The per-walk CSV's columns: the keys of :func:`walk_csv_row`, in order."""


def walks_csv_text(summaries: Sequence[WalkSummary]) -> str:
    """The per-walk CSV (``--walks-csv``): a header row of :data:`CSV_COLUMNS`, one row per
    walk; ``reasons`` joined by ``"; "``, unknown numbers empty."""
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for s in summaries:
        d = walk_csv_row(s)
        d["reasons"] = "; ".join(s.reasons)
        w.writerow("" if d[c] is None else d[c] for c in CSV_COLUMNS)
    return out.getvalue()


def write_walks_csv(path: str | Path, summaries: Sequence[WalkSummary]) -> None:
    """Write :func:`walks_csv_text` to ``path``, all or nothing (``path.part``, locked, renamed
    when complete)."""
    try:
        with write_atomically(path) as f:
            f.write(walks_csv_text(summaries))
    except OutputError as exc:
        raise OutputError(f"cannot write the per-walk CSV: {exc}") from None
    except OSError as exc:
        raise OutputError(f"{path}: cannot write the per-walk CSV ({exc.strerror or exc})") from exc


def format_walk_row(s: WalkSummary) -> str:
    """One walk on one line, as printed when it ends, e.g.
    ``right  walk 70 ppm #1: 70.4 ppm (target 70, +0.4) · 14 strides · 1.21 ± 0.03 m · …``."""
    target = ""
    if s.target_ppm is not None:
        target = f" (target {s.target_ppm:g}, {_num(s.step_frequency_error_ppm, '+.1f')})"
    dist = f"{_num(s.distance_m, '.1f')} m"
    if s.expected_distance_m is not None:
        dist += f" of {s.expected_distance_m:g}"
    head = (
        f"{s.device}  {s.label}: {_num(s.step_frequency_ppm, '.1f')} ppm{target} · "
        f"{s.strides} strides · {_num(s.stride_length_mean_m, '.2f')} ± "
        f"{_num(s.stride_length_sd_m, '.2f')} m · {_num(s.velocity_mps, '.2f')} m/s · {dist} · "
        f"closure {_num(s.closure_error_m, '.2f')} m → {s.verdict}"
    )
    return head + "".join(f"\n    {reason}" for reason in s.reasons)


def _off_path(s: WalkSummary) -> str:
    if s.path_rms_m is None or s.path_end_error_m is None:
        return "—"
    return f"{_num(s.path_rms_m, '.2f')} / {_num(s.path_end_error_m, '.2f')}"


def format_walk_table(summaries: Sequence[WalkSummary], *, reasons: bool = True) -> str:
    """The session summary: one line per walk (device, label, target and measured ppm with the
    error, strides, stride length mean ± SD, speed, distance against the expected, closure,
    how far off its known path it ended when a walk has one, verdict), then each walk's reasons
    below the table (numbered by row). A reason every walk shares (the ``thesis`` preset's
    warning) is said once, above the table."""
    if not summaries:
        return "no walk"
    # in time order, then by unit, as the report's summary and the walks CSV: each walk's
    # units together (their walks overlap), and row 1 is the CSV's first row
    summaries = sorted(summaries, key=lambda s: (s.start_s, s.device))
    shared = set(summaries[0].reasons).intersection(*(s.reasons for s in summaries[1:]))
    shared_first = [r for r in summaries[0].reasons if r in shared and r == THESIS_WARNING]
    # how far off its known path each walk ended, when any walk had one (a protocol's paths)
    on_path = any(s.path_end_error_m is not None for s in summaries)
    cols = ("#", "device", "walk", "target", "ppm", "error", "strides", "stride m", "m/s",
            "dist m", "expected", "closure m", *(["off path m"] if on_path else []),
            "verdict")  # fmt: skip
    rows = []
    for i, s in enumerate(summaries, 1):
        rows.append(
            (
                str(i),
                s.device,
                s.label,
                _num(s.target_ppm, "g"),
                _num(s.step_frequency_ppm, ".1f"),
                _num(s.step_frequency_error_ppm, "+.1f"),
                str(s.strides),
                f"{_num(s.stride_length_mean_m, '.2f')} ± {_num(s.stride_length_sd_m, '.2f')}",
                _num(s.velocity_mps, ".2f"),
                _num(s.distance_m, ".1f"),
                _num(s.expected_distance_m, "g"),
                _num(s.closure_error_m, ".2f"),
                # RMS / end, as in the panel and the viewer (on a loop the end is the closure)
                *([_off_path(s)] if on_path else []),
                s.verdict,
            )
        )
    widths = [max(len(c), *(len(r[k]) for r in rows)) for k, c in enumerate(cols)]
    left = {1, 2, len(cols) - 1}

    def line(cells: Sequence[str]) -> str:
        return "  ".join(
            c.ljust(w) if k in left else c.rjust(w)
            for k, (c, w) in enumerate(zip(cells, widths, strict=True))
        ).rstrip()

    header = line(cols)
    out = [f"note: {r}" for r in shared_first]
    out += [header, "-" * len(header), *(line(r) for r in rows)]
    if reasons:
        for i, s in enumerate(summaries, 1):
            for reason in s.reasons:
                if reason not in shared_first:
                    out.append(f"  #{i} {s.label}: {reason}")
    valid = sum(s.verdict == "valid" for s in summaries)
    attention = sum(s.verdict == "attention" for s in summaries)
    invalid = sum(s.verdict == "invalid" for s in summaries)
    per_unit = Counter(s.device for s in summaries)
    walks = max(per_unit.values())
    # with two units each walk has a row per unit: say so (18 rows read as "18 walks", and
    # one walk on two feet as "2 walks")
    whose = f" on {len(per_unit)} units, a row per unit" if len(per_unit) > 1 else ""
    out.append(
        f"{walks} walk{'s' if walks != 1 else ''}{whose}: {valid} valid, {attention} attention, "
        f"{invalid} invalid"
    )
    return "\n".join(out)
