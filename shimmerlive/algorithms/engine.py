"""The default gait engine: SHOE zero-velocity detection and a closed-loop ZUPT-aided ESKF.

Stages (docs/algorithms.md has the equations):

1. Input conditioning: accelerometer per sample from the low-noise channel, or the wide-range
   one where the low-noise one clips; gyro to rad/s; the sample period from device timestamps;
   a units check at the first stance (|a| ≈ g).
2. Zero-velocity detection (:mod:`.zupt`): SHOE statistic, adaptive threshold, hysteresis,
   long stances (standing baselines) and a forced update per stride.
3. Navigation (:mod:`.ins`): one filter update per stance (zero velocity, gravity direction,
   zero angular rate when still, level walking, heading-drift reduction on straight walking);
   the finished stride is smoothed before it is output (latency: one stride).
4. Gait parameters per stride (mid-stance to mid-stance) with initial/terminal contact from the
   sagittal angular rate; walks split at standing baselines (:mod:`.walks`).

Called on the processing thread; pure (no clock, no I/O).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from itertools import repeat
from typing import Any

import numpy as np

from shimmerlive.algorithms.base import DeviceResult, EngineOutput
from shimmerlive.algorithms.common import STANDARD_GRAVITY_MPS2, GrowableArrays, parse_settings
from shimmerlive.algorithms.contacts import ContactParams, find_contacts
from shimmerlive.algorithms.gait_params import stance_time_s, stride_shape_fields
from shimmerlive.algorithms.ins import Ins, InsNoise, SegmentResult, StanceMeasurement, yaw_between
from shimmerlive.algorithms.lever import LeverArmEstimate
from shimmerlive.algorithms.walks import SessionWalks, WalkSettings, WalkSplitter, label_for
from shimmerlive.algorithms.zupt import (
    Baseline,
    Instant,
    SegmenterParams,
    ShoeParams,
    StanceClosed,
    StanceSegmenter,
    shoe,
    trailing_max,
    trailing_min,
)
from shimmerlive.errors import ConfigError, InputError
from shimmerlive.records import (
    DeviceInfo,
    FloatArray,
    GaitEvent,
    Label,
    Pose,
    SampleBlock,
    StancePhase,
    Stride,
    Walk,
    merge_label,
    samples_are_points,
)

logger = logging.getLogger(__name__)

#: data-gap restarts reported one by one before the log goes quiet
MAX_GAP_WARNINGS = 5
#: samples the buffer may hold beyond what is still needed before it is compacted
BUFFER_SLACK = 8192

__all__ = ["DefaultEngine", "DefaultSettings"]

_LEVER_BY_PLACEMENT = {"ankle": 0.08, "foot": 0.0}


#: reductions called as the ufuncs themselves: ``a.max()``, ``a.sum()`` … are these behind a
#: Python wrapper (the same values, half a µs less per call)
_max, _min, _sum = np.maximum.reduce, np.minimum.reduce, np.add.reduce

#: the span of the first samples whose median |acc| is checked when no stance comes in it (s)
UNITS_WINDOW_S = 10.0
#: the span of an input's first samples judged against ``shoe_gamma_min`` alone (s): too short
#: a history for the adaptive threshold
FIRST_SAMPLES_S = 0.1
#: an angular rate above this is no gyroscope's reading: twice the widest range of a
#: Shimmer3's gyro (±2000 deg/s; a walking foot peaks at 500-1000 deg/s). ``IMPLAUSIBLE_RATES``
#: samples beyond it (not one glitch) make the unit an input error (deg/s read as rad/s)
MAX_PLAUSIBLE_RATE_DPS = 4000.0
#: readings whose mean is less than this share of their mean magnitude hold no gravity: with
#: gravity in them 0.70-1.0 on 50 real foot and ankle units (gaitmap, IPOL, Shimmer3 files of
#: other labs, MicroStrain, NGIMU), over their first 200 and 1000 samples and the whole file;
#: 0.29-0.34 for a phone's gravity-free linear acceleration
NO_GRAVITY_SHARE = 0.5
IMPLAUSIBLE_RATES = 10


#: settings that may be 0 (the rest must be > 0)
#: the longest window or duration (a setting in seconds) the default preset takes, and the
#: exceptions: a standing that splits walks may be asked to last minutes
MAX_WINDOW_S = 60.0
_MAX_SECONDS = {"baseline_min_s": 600.0}

_MAY_BE_ZERO = (
    "zupt_lever_arm_m",
    "steady_state_trim_strides",
    "shoe_exit_ratio",
    "impact_hidden",
    "impact_curvature",
    "impact_floor_mps",
)


#: the heel-strike model for a point-sampled sensor, on the foot and above a stance pivot (the
#: ankle), chosen on the tuning seeds: ``impact_curvature`` and ``impact_floor_mps`` on the
#: foot (``impact_hidden`` 1), ``impact_hidden`` and ``impact_curvature`` on the ankle (no floor)
IMPACT_CURVATURE = 0.3
IMPACT_FLOOR_MPS = 1.0
IMPACT_HIDDEN_ABOVE_PIVOT = 0.5
IMPACT_CURVATURE_ABOVE_PIVOT = 0.15


def impact_model(info: DeviceInfo, *, above_pivot: bool) -> tuple[float, float, float]:
    """``(impact_hidden, impact_curvature, impact_floor_mps)`` by source: for a sensor whose
    samples are points of an unfiltered signal (1.0, 0.3, 1.0) on the foot and (0.5, 0.15, 0)
    above a stance pivot (the ankle), else (0, 0, 0).

    A Shimmer3 is such a sensor (its gyro runs without its low-pass filter, at 8 kHz / (1 + d),
    and its wide-range accelerometer at an output rate at or above the sample rate:
    docs/shimmer3-protocol.md): every source but a generic CSV is one, and so is a generic CSV
    with Shimmer3 column names (``Accel_LN_X`` …). Another device's file may hold means over
    each interval or filtered samples (XSens MTw sends strapdown-integrated increments), where
    no impact falls between the samples: modelling one made the 19 IPOL subjects' left and
    right feet disagree more (docs/results.md). Above a stance pivot (the ankle) the shank's
    impact is softer and the floor made every cell worse, so it has none. The setting
    ``impact_hidden = 1`` (a settings file's ``[settings]``) turns it on for any source (the
    curvature and the floor by placement follow)."""
    if not samples_are_points(info):
        return 0.0, 0.0, 0.0
    if above_pivot:
        return IMPACT_HIDDEN_ABOVE_PIVOT, IMPACT_CURVATURE_ABOVE_PIVOT, 0.0
    return 1.0, IMPACT_CURVATURE, IMPACT_FLOOR_MPS


@dataclass(frozen=True, slots=True)
class DefaultSettings:
    """Settings of the default preset (all physical units; see docs/algorithms.md).

    ``zupt_lever_arm_m`` < 0 means "by placement": 0.08 m on the ankle (sensor above the ankle
    joint, about which the shank pivots in stance), 0 on the foot.

    ``impact_hidden``, ``impact_curvature`` and ``impact_floor_mps`` < 0 mean "by source"
    (:func:`impact_model`): the heel strike's sampling error (``InsNoise``) is modelled for a
    sensor whose samples are points of an unfiltered signal (a Shimmer3), on the foot and, with
    a smaller hidden part and curvature and no floor, above a stance pivot; not for other
    devices' files.
    """

    # input conditioning
    accel_ln_clip_mps2: float = 19.0
    gravity_mps2: float = STANDARD_GRAVITY_MPS2
    units_tolerance: float = 0.25
    max_gap_s: float = 0.5
    # SHOE detector
    shoe_window_s: float = 0.1
    shoe_accel_sigma_mps2: float = 1.0
    shoe_gyro_sigma_dps: float = 20.0
    shoe_gamma_min: float = 1.0
    shoe_gamma_max: float = 300.0
    shoe_adapt_fraction: float = 0.5
    shoe_adapt_window_s: float = 2.5
    shoe_hysteresis: float = 2.0
    shoe_exit_ratio: float = 30.0
    # stance segmentation
    min_stance_s: float = 0.08
    min_swing_s: float = 0.15
    max_swing_s: float = 1.5
    forced_zupt_factor: float = 20.0
    long_stance_s: float = 1.5
    standing_edge_s: float = 0.75
    still_update_interval_s: float = 2.5
    update_window_s: float = 0.1
    midstance_tolerance_dps: float = 5.0
    # filter measurements
    zupt_sigma_mps: float = 0.02
    zupt_lever_arm_m: float = -1.0
    lever_arm_estimate: bool = True
    lever_arm_prior_weight: float = 20.0
    lever_arm_stances: int = 30
    gravity_sigma_mps2: float = 0.3
    zaru_sigma_dps: float = 0.05
    zaru_max_dps: float = 3.0
    start_bias_max_dps: float = 10.0
    level_walking: bool = True
    level_sigma_m: float = 0.02
    heading_drift_reduction: bool = False
    hdr_gate_deg: float = 3.0
    hdr_sigma_deg: float = 1.0
    # filter noise model
    accel_noise_mps2_rthz: float = 0.15
    gyro_noise_dps_rthz: float = 0.3
    accel_bias_walk_mps2_rts: float = 1e-3
    gyro_bias_walk_dps_rts: float = 1e-3
    impact_hidden: float = -1.0
    impact_curvature: float = -1.0
    impact_floor_mps: float = -1.0
    attitude_cubic: bool = True
    # gait events and walks
    event_min_swing_rate_dps: float = 50.0
    event_tc_rise_level: float = 0.65
    baseline_min_s: float = 5.0
    steady_state_trim_strides: int = 1
    step_frequency_from_contacts: bool = True
    pose_interval_s: float = 0.05

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any] | None) -> DefaultSettings:
        """Defaults overridden by ``values``; unknown names or bad values raise ConfigError."""
        s = parse_settings(cls, values, "setting of the default preset")
        s.validate()
        return s

    def validate(self) -> None:
        positive = [
            f.name
            for f in dataclasses.fields(self)
            if f.name not in _MAY_BE_ZERO
            and not isinstance(getattr(self, f.name), bool)
            and getattr(self, f.name) <= 0
        ]
        if positive:
            raise ConfigError(f"settings must be > 0: {', '.join(positive)}")
        # windows and durations are buffers and searches of that length: an absurd one ran
        # out of memory (shoe_window_s = 1e9) or for minutes (shoe_adapt_window_s = 1e7)
        too_long = [
            f"{f.name} (at most {_MAX_SECONDS.get(f.name, MAX_WINDOW_S):g} s)"
            for f in dataclasses.fields(self)
            if f.name.endswith("_s")
            and getattr(self, f.name) > _MAX_SECONDS.get(f.name, MAX_WINDOW_S)
        ]
        if too_long:
            raise ConfigError(f"settings too long: {', '.join(too_long)}")
        if not 0.0 < self.shoe_adapt_fraction < 1.0:
            raise ConfigError("shoe_adapt_fraction must be between 0 and 1 (exclusive)")
        if self.shoe_exit_ratio < 0:
            raise ConfigError("shoe_exit_ratio must be >= 0 (0: off)")
        if self.steady_state_trim_strides < 0:
            raise ConfigError("steady_state_trim_strides must be >= 0")
        if self.shoe_gamma_max < self.shoe_gamma_min:
            raise ConfigError("shoe_gamma_max must be >= shoe_gamma_min")
        if self.shoe_hysteresis < 1.0:
            raise ConfigError("shoe_hysteresis must be >= 1 (exit threshold over entry)")
        if self.event_tc_rise_level > 1.0:
            raise ConfigError("event_tc_rise_level must be <= 1 (a share of the jerk's rise)")


def _trailing_min_max(
    lo_in: FloatArray, hi_in: FloatArray, w: int
) -> tuple[FloatArray, FloatArray]:
    """:func:`trailing_min` of ``lo_in`` and :func:`trailing_max` of ``hi_in`` (equal lengths)
    when at most ``w`` values are new (``len − w + 1 ≤ w``) and none is NaN.

    Window ``r`` is the older values from ``r`` on (of the first ``w − 1``) and the new values
    up to ``r``: a suffix extreme and a prefix extreme. Exact: it only compares.
    """
    old = w - 1
    m = len(lo_in) - old
    r = min(m, old)
    floor = np.minimum.accumulate(lo_in[old:])
    peak = np.maximum.accumulate(hi_in[old:])
    np.minimum(floor[:r], np.minimum.accumulate(lo_in[old - 1 :: -1])[::-1][:r], out=floor[:r])
    np.maximum(peak[:r], np.maximum.accumulate(hi_in[old - 1 :: -1])[::-1][:r], out=peak[:r])
    return floor, peak


class DefaultEngine:
    """The default preset's engine for one device (see the module docstring)."""

    preset = "default"

    def __init__(
        self,
        info: DeviceInfo,
        settings: Mapping[str, Any] | None = None,
        *,
        session_walks: SessionWalks | None = None,
    ) -> None:
        self.info = info
        self.s = DefaultSettings.from_mapping(settings)
        lever = self.s.zupt_lever_arm_m
        if lever < 0:
            lever = _LEVER_BY_PLACEMENT.get(info.placement.strip().lower(), 0.0)
        self.lever = LeverArmEstimate(
            lever,
            prior_weight=self.s.lever_arm_prior_weight,
            stances=self.s.lever_arm_stances,
            gravity_mps2=self.s.gravity_mps2,
        )
        self._contact_params = ContactParams(
            info.placement,
            self.s.event_min_swing_rate_dps,
            tc_rise_level=self.s.event_tc_rise_level,
        )
        self.fs = float(info.sample_rate_hz) if info.sample_rate_hz > 0 else 0.0
        self._pending_t: list[FloatArray] = []  # samples held until the rate is known
        self._pending_a: list[FloatArray] = []
        self._pending_g: list[FloatArray] = []
        self.buf = GrowableArrays({"t": (), "acc": (3,), "gyro": (3,), "logT": ()})
        self.samples = 0
        self.lost_samples = 0
        self.nonfinite_samples = 0
        self.gap_restarts = 0
        self._not_at_rest: list[float] = []  # the first stances' mean |acc|, none at rest
        self._acc_sum = np.zeros(3)  # the readings' sum and their magnitudes' before the start
        self._acc_norm_sum = 0.0
        self._warned_nonfinite = False
        self._last_seq: int | None = None
        self._first_t: float | None = None
        self._last_t: float | None = None
        self._appended_t: float | None = None  # time of the last sample in the buffer
        self._ready = False
        self.splitter = WalkSplitter(
            info.device,
            WalkSettings(
                baseline_min_s=self.s.baseline_min_s,
                steady_state_trim=self.s.steady_state_trim_strides,
                contact_timing=self.s.step_frequency_from_contacts,
            ),
            session_walks,
        )
        hidden, curvature, floor = impact_model(info, above_pivot=lever > 0)
        if self.s.impact_hidden >= 0:  # set: the curvature and floor by source follow it
            hidden = self.s.impact_hidden
            foot = lever <= 0
            on = hidden > 0
            curvature = (IMPACT_CURVATURE if foot else IMPACT_CURVATURE_ABOVE_PIVOT) if on else 0.0
            floor = IMPACT_FLOOR_MPS if on and foot else 0.0
        if self.s.impact_curvature >= 0:
            curvature = self.s.impact_curvature
        if self.s.impact_floor_mps >= 0:
            floor = self.s.impact_floor_mps
        self.impact = (hidden, curvature, floor)
        self.ins = Ins(
            InsNoise(
                accel_noise_mps2_rthz=self.s.accel_noise_mps2_rthz,
                gyro_noise_dps_rthz=self.s.gyro_noise_dps_rthz,
                accel_bias_walk_mps2_rts=self.s.accel_bias_walk_mps2_rts,
                gyro_bias_walk_dps_rts=self.s.gyro_bias_walk_dps_rts,
                impact_hidden=hidden,
                impact_curvature=curvature,
                impact_floor_mps=floor,
            ),
            gravity_mps2=self.s.gravity_mps2,
            cubic=self.s.attitude_cubic,
        )
        self.stance_phases: list[StancePhase] = []
        self.strides: list[Stride] = []
        self.walks: list[Walk] = []
        self.trajectory: list[tuple[float, float, float]] = []
        self.labels: list[Label] = []
        # filter bookkeeping
        self._last_u = 0
        self._prev_kind = ""
        self._prev_mid_t = 0.0
        self._prev_mid_pos = np.zeros(3)
        self._prev_rot = np.eye(3)
        self._strides_checked = 0
        self._implausible_rates = 0
        #: |acc| of the first UNITS_WINDOW_S of samples, checked when no stance came in them
        self._early_norms: list[FloatArray] | None = []
        self._max_rate_dps = 0.0
        self._prev_ic = math.nan
        self._stance_start = (-1, math.nan)  # (sample, time) of a stance start trimmed away

    # -- set-up once the sample rate is known -------------------------------------------------

    def _setup(self) -> None:
        s = self.s
        fs = self.fs
        self.h = max(1, round(0.5 * s.shoe_window_s * fs))
        self.n_adapt = max(2, round(s.shoe_adapt_window_s * fs))
        #: the first samples, judged against ``shoe_gamma_min`` only (see ``_detect``)
        self.n_first = max(1, round(FIRST_SAMPLES_S * fs))
        self.shoe_params = ShoeParams(
            window_s=s.shoe_window_s,
            accel_sigma_mps2=s.shoe_accel_sigma_mps2,
            gyro_sigma_dps=s.shoe_gyro_sigma_dps,
            gamma_min=s.shoe_gamma_min,
            gamma_max=s.shoe_gamma_max,
            adapt_fraction=s.shoe_adapt_fraction,
            adapt_window_s=s.shoe_adapt_window_s,
            hysteresis=s.shoe_hysteresis,
            gravity_mps2=s.gravity_mps2,
        )
        self.seg = StanceSegmenter(
            SegmenterParams(
                min_stance_s=s.min_stance_s,
                min_swing_s=s.min_swing_s,
                max_swing_s=s.max_swing_s,
                force_factor=s.forced_zupt_factor,
                long_stance_s=s.long_stance_s,
                standing_edge_s=s.standing_edge_s,
                still_interval_s=s.still_update_interval_s,
                update_window_s=s.update_window_s,
                baseline_min_s=s.baseline_min_s,
                midstance_tolerance_dps=s.midstance_tolerance_dps,
                exit_ratio=s.shoe_exit_ratio,
            ),
            fs,
            hysteresis=s.shoe_hysteresis,
        )
        self.pose_every = max(1, round(s.pose_interval_s * fs))
        #: the threshold's bounds in log space
        self._log_gamma = (math.log(s.shoe_gamma_min), math.log(s.shoe_gamma_max))
        self.det_next = 0  # next sample whose statistic is to be computed
        self.n_still_run = self.n_adapt
        self._still_run = 0  # samples of the still run in progress (T below gamma_min)
        self._floor_from = -(10**9)  # the stance floor looks no further back than this sample
        self._ready = True

    @property
    def lever_arm_m(self) -> float:
        """The sensor's height above the stance pivot in use (learnt on the ankle, m)."""
        return self.lever.value

    @property
    def settings(self) -> Mapping[str, Any]:
        out = dataclasses.asdict(self.s)
        out["zupt_lever_arm_m"] = self.lever_arm_m
        out["impact_hidden"], out["impact_curvature"], out["impact_floor_mps"] = self.impact
        return out

    # -- input --------------------------------------------------------------------------------

    def _condition(self, block: SampleBlock) -> tuple[FloatArray, FloatArray, FloatArray]:
        ch = block.channels
        ln = ch.get("accel_ln")
        wr = ch.get("accel_wr")
        gyro = ch.get("gyro")
        if gyro is None or (ln is None and wr is None):
            have = ", ".join(sorted(ch)) or "no channel"
            # a CSV may have them under other names; a unit's own file holds what it recorded
            fix = (
                "name its columns with --csv-acc and --csv-gyro"
                if self.info.extra.get("source_format") == "csv"
                else "the unit recorded without them: enable both on the unit and record again"
            )
            raise InputError(
                f"{block.device}: the default preset needs a gyroscope and an "
                f"accelerometer channel (accel_ln or accel_wr), and the input has {have}: {fix}"
            )
        acc: FloatArray
        acc_finite = False  # known to hold only finite values
        if ln is not None and wr is not None:
            clip = self.s.accel_ln_clip_mps2
            ln = np.asarray(ln, dtype=float)
            if float(_max(ln, axis=None)) < clip and float(_min(ln, axis=None)) > -clip:
                acc = ln  # nothing clips (the common case, checked cheaply)
                acc_finite = True  # within ±clip: no NaN, no infinity
            else:
                # (a sample reached ±clip, unless the extremes were NaN: then none may be
                # clipped, and the result is a copy of ln)
                clipped = np.logical_or.reduce(np.abs(ln) >= clip, axis=1)
                acc = np.where(clipped[:, None], wr, ln)
        elif ln is not None:
            acc = ln
        else:
            assert wr is not None
            acc = wr
        t = np.asarray(block.t_s, dtype=float)
        acc = np.asarray(acc, dtype=float)
        gyr = np.asarray(gyro, dtype=float)
        # a finite sum means every value is finite; otherwise (or on overflow) check each
        acc_sum = 0.0 if acc_finite else float(_sum(acc, axis=None))
        finite = math.isfinite(float(_sum(t)) + float(_sum(gyr, axis=None)) + acc_sum)
        ok = (
            None
            if finite
            else np.isfinite(t) & np.isfinite(acc).all(axis=1) & np.isfinite(gyr).all(axis=1)
        )
        if ok is not None and not ok.all():
            # a sample that is not a number carries nothing: treat it as lost
            if not self._warned_nonfinite:
                logger.warning(
                    "%s: samples with missing (NaN) or infinite values are skipped",
                    block.device,
                )
                self._warned_nonfinite = True
            self.nonfinite_samples += int((~ok).sum())
            t, acc, gyr = t[ok], acc[ok], gyr[ok]
        return t, acc, np.radians(gyr)

    def update(self, block: SampleBlock) -> EngineOutput:
        out = EngineOutput()
        n = len(block)
        if n == 0:
            return out
        seq = block.seq
        if self._last_seq is not None:
            self.lost_samples += max(0, int(seq[0]) - self._last_seq - 1)
        if n > 1:
            d = seq[1:] - seq[:-1]
            if seq.dtype.kind == "i" and _min(d) >= 1:
                # increasing (signed, no wrap-around): the missing ones are the span's excess
                self.lost_samples += int(seq[-1]) - int(seq[0]) - (n - 1)
            else:
                self.lost_samples += int(np.sum(np.maximum(d - 1, 0)))
        self._last_seq = int(seq[-1])
        self.samples += n
        t, acc, gyro = self._condition(block)
        if len(t) == 0:
            return out
        if self._first_t is None:
            self._first_t = float(t[0])
        self._last_t = float(t[-1])
        if not self._ready:
            if self.fs <= 0:
                self._pending_t.append(t)
                self._pending_a.append(acc)
                self._pending_g.append(gyro)
                tt = np.concatenate(self._pending_t)
                if len(tt) < 64:
                    return out
                self.fs = 1.0 / float(np.median(np.diff(tt[:64])))
                if not math.isfinite(self.fs) or self.fs <= 0:
                    raise InputError("sample times do not increase; cannot infer the sample rate")
                t = tt
                acc = np.concatenate(self._pending_a)
                gyro = np.concatenate(self._pending_g)
                self._pending_t, self._pending_a, self._pending_g = [], [], []
            self._setup()
        self._check_rates(gyro)
        if not self.ins.started:  # for the units hint: is gravity in the readings at all?
            self._acc_sum += acc.sum(axis=0)
            self._acc_norm_sum += float(np.sqrt(_sum(acc * acc, axis=1)).sum())
        self._note_gaps(t)
        self.buf.append(t=t, acc=acc, gyro=gyro)
        self._detect(out, final=False)
        if self._early_norms is not None:
            self._early_units_check(t, acc)
        return out

    def _note_gaps(self, t: FloatArray) -> None:
        """Tell the stance segmenter where samples are missing (a time step of more than 1.5
        sample periods) before the samples ``t`` are appended: a still phase across a gap
        counts the gap's time for its length (:meth:`StanceSegmenter.gap`)."""
        if not len(t):
            return
        b = self.buf
        prev = self._appended_t
        self._appended_t = float(t[-1])
        steps = np.diff(t) if prev is None else np.diff(t, prepend=prev)
        first = 1 if prev is None else 0  # steps[i] leads to sample first + i of t
        if not len(steps) or float(_max(steps)) * self.fs <= 1.5:
            return
        periods = steps * self.fs
        for i in np.flatnonzero(periods > 1.5).tolist():
            bridged = float(steps[i]) <= self.s.max_gap_s
            self.seg.gap(b.n + first + i, round(float(periods[i])) - 1, bridged=bridged)

    def _early_units_check(self, t: FloatArray, acc: FloatArray) -> None:
        """A unit error no stance reveals: with acceleration in the wrong unit no stance is
        ever found, so the check of the first stance never runs. Over the first
        :data:`UNITS_WINDOW_S` of samples (the same whatever the blocks), if no stance came, the
        median |acc| must be within a factor of 2 of gravity."""
        assert self._first_t is not None and self._early_norms is not None
        if self.stance_phases:
            self._early_norms = None
            return
        end = self._first_t + UNITS_WINDOW_S
        inside = t < end
        self._early_norms.append(np.linalg.norm(acc[inside], axis=1))
        if inside.all():
            return
        norms = np.concatenate(self._early_norms)
        self._early_norms = None
        med = float(np.median(norms)) if len(norms) else math.nan
        g = self.s.gravity_mps2
        if math.isfinite(med) and not 0.5 * g <= med <= 2.0 * g:
            raise InputError(self._units_message(med, "median |acceleration|"))

    def add_label(self, label: Label) -> None:
        merge_label(self.labels, label)
        self.splitter.add_label(label)

    def finish(self) -> EngineOutput:
        out = EngineOutput()
        if not self._ready and self._pending_t:
            tt = np.concatenate(self._pending_t)
            self.fs = 1.0 / float(np.median(np.diff(tt))) if len(tt) > 1 else 51.2
            acc = np.concatenate(self._pending_a)
            gyro = np.concatenate(self._pending_g)
            self._pending_t = []
            self._setup()
            self._note_gaps(tt)
            self.buf.append(t=tt, acc=acc, gyro=gyro)
        if self._ready:
            self._detect(out, final=True)
            self._handle(self.seg.flush(), out)
        walk = self.splitter.finish()
        if walk is not None:
            self.walks.append(walk)
            out.walks.append(walk)
        self._check_started()
        return out

    # -- detection ----------------------------------------------------------------------------

    def _detect(self, out: EngineOutput, *, final: bool) -> None:
        b = self.buf
        h = self.h
        k0 = self.det_next
        k1 = b.n if final else b.n - h
        if k1 <= k0:
            return
        lo = max(k0 - h, b.base)
        hi = min(k1 + h, b.n)
        acc = b.sl("acc", lo, hi)
        gyr = b.sl("gyro", lo, hi)
        pad_l = h - (k0 - lo)
        pad_r = h - (hi - k1)
        if pad_l or pad_r:
            acc = np.concatenate([np.repeat(acc[:1], pad_l, 0), acc, np.repeat(acc[-1:], pad_r, 0)])
            gyr = np.concatenate([np.repeat(gyr[:1], pad_l, 0), gyr, np.repeat(gyr[-1:], pad_r, 0)])
        T, energy = shoe(acc, gyr, h, self.shoe_params)
        log_new = b.logT[k0 - b.base : k1 - b.base]
        np.log(np.maximum(T, 1e-12, out=log_new), out=log_new)
        w = self.n_adapt
        hist_lo = max(k0 - w + 1, b.base)
        hist = b.logT[hist_lo - b.base : k1 - b.base]
        missing = w - 1 - (k0 - hist_lo)
        lo_in = np.concatenate([np.full(missing, np.inf), hist]) if missing else hist
        hi_in = np.concatenate([np.full(missing, -np.inf), hist]) if missing else hist
        if len(hist) - (w - 1 - missing) <= w and not math.isnan(float(_sum(hist))):
            floor, peak = _trailing_min_max(lo_in, hi_in, w)
        else:
            floor = trailing_min(lo_in, w)
            peak = trailing_max(hi_in, w)
        p = self.shoe_params
        self._floor_after_still(T, floor, k0)
        # log γ = clip(floor + κ (peak − floor)), in place in ``peak`` (a new array)
        thr = np.subtract(peak, floor, out=peak)
        thr *= p.adapt_fraction
        thr += floor
        np.maximum(thr, self._log_gamma[0], out=thr)
        np.minimum(thr, self._log_gamma[1], out=thr)
        if k0 < self.n_first:
            # the input's first samples have too short a history for an adaptive threshold:
            # of one sample it is that sample's own value (exp(log T) lands on either side of
            # T), and an input begun in a swing started with a stance at its first sample
            thr[: self.n_first - k0] = self._log_gamma[0]
        np.exp(thr, out=thr)
        tk = b.sl("t", k0, k1).copy()
        out.diagnostics["steps/shoe"] = (tk, T)
        out.diagnostics["steps/threshold"] = (tk, thr)
        self.det_next = k1
        self._handle(self.seg.feed(T, thr, energy), out)
        keep = max(b.base, min(self._last_u, self.seg.trim_before(), self.det_next - h - w))
        seg = self.seg
        if b.base <= seg.s < keep and (seg.in_stance or seg.pending):
            # a long stance (standing) may outlive its first samples in the buffer: its start
            # time is kept for the stance phase and the baseline it will report
            self._stance_start = (seg.s, float(b.t[seg.s - b.base]))
        b.trim(keep, BUFFER_SLACK)

    def _floor_after_still(self, stat: FloatArray, floor: FloatArray, k0: int) -> None:
        """Keep the stance floor (in place, log space) from reaching back past the end of a
        still run: ``shoe_adapt_window_s`` or more of T below ``shoe_gamma_min`` (standing, longer
        than any stance while walking, even at 40 steps/min). A standing
        floor is sensor noise, orders of magnitude below the floor of walking stances on the
        ankle; left in the window it would pull the threshold of the first strides down.

        Sequential over samples (the run length is carried between calls), so independent of
        block sizes."""
        n = len(stat)
        below = stat < self.shoe_params.gamma_min
        if self._floor_from < k0 - self.n_adapt + 1:
            # none ended within a window: when no still run can end in this block (too short
            # to count, or still going on at its end), only the length of the run in progress
            # changes (the common cases while walking and while standing)
            above = (~below).nonzero()[0]
            if not len(above):
                self._still_run += n
                return
            if self._still_run + n < self.n_still_run:
                self._still_run = n - 1 - int(above[-1])
                return
        pos = np.arange(n)
        last_above = np.maximum.accumulate(np.where(below, -1, pos))
        run = np.where(last_above >= 0, pos - last_above, pos + 1 + self._still_run)
        prev = np.empty(n, dtype=np.int64)
        prev[0] = self._still_run
        prev[1:] = run[:-1]
        closes = (~below) & (prev >= self.n_still_run)
        self._still_run = int(run[-1])
        start = np.maximum.accumulate(np.where(closes, pos + k0, self._floor_from))
        if len(start):
            self._floor_from = int(start[-1])
        # samples whose trailing window reaches back past the end of the still run
        late = (start > pos + k0 - self.n_adapt + 1).nonzero()[0]
        if not len(late):
            return
        b = self.buf
        for r in np.unique(start[late]).tolist():
            sel = late[start[late] == r]
            top = k0 + int(sel[-1]) + 1
            run_min = np.minimum.accumulate(b.logT[r - b.base : top - b.base])
            floor[sel] = run_min[sel + k0 - r]

    # -- events -------------------------------------------------------------------------------

    def _t(self, k: int) -> float:
        b = self.buf
        if k < b.base and k == self._stance_start[0]:
            return self._stance_start[1]
        k = min(max(k, b.base), b.n - 1)
        return float(b.t[k - b.base])

    def _handle(self, events: list[Any], out: EngineOutput) -> None:
        for ev in events:
            if isinstance(ev, Instant):
                self._instant(ev, out)
            elif isinstance(ev, StanceClosed):
                phase = StancePhase(self._t(ev.start), self._t(ev.stop - 1))
                self.stance_phases.append(phase)
                out.stance_phases.append(phase)
                if not ev.forced:
                    self.splitter.end_still()
            elif isinstance(ev, Baseline):
                t0 = self._t(ev.start)
                # a gap inside the still phase counts (the foot was still on both sides)
                walk = self.splitter.still(t0, t0 + (ev.now - ev.start + ev.missing) / self.fs)
                if walk is not None:
                    self.walks.append(walk)
                    out.walks.append(walk)

    def _instant(self, ev: Instant, out: EngineOutput) -> None:
        b = self.buf
        s = self.s
        u = min(ev.update, b.n - 1)
        w0 = max(ev.window_start, b.base, self._last_u if self.ins.started else b.base)
        w0 = min(w0, u)
        if not self.ins.started:
            acc = b.sl("acc", w0, u + 1)
            gyr = b.sl("gyro", w0, u + 1)
            if not self._at_rest(acc, self._t(u), standing=ev.kind == "still"):
                return  # a contact not at rest: the filter starts at a later stance
            self.ins.start(acc, gyr, still=self._still_start(gyr, ev.kind))
            self._last_u = u
            self._prev_kind = ev.kind
            self._prev_mid_t = self._t(ev.mid)
            self._prev_mid_pos = np.zeros(3)
            self._prev_rot = self.ins.rotation
            self.trajectory.append((self._prev_mid_t, 0.0, 0.0))
            return
        a = self._last_u
        if u <= a:
            if ev.kind == "depart":  # the update just made (still) was at the stance's end
                self._prev_kind = ev.kind
            return
        t = b.sl("t", a, u + 1)
        acc = b.sl("acc", a, u + 1)
        gyr = b.sl("gyro", a, u + 1)
        steps = t[1:] - t[:-1]
        if float(_max(steps)) > s.max_gap_s:
            # from the first gap's start to the last one's end
            big = np.flatnonzero(steps > s.max_gap_s)
            gap_s = (float(t[big[0]]), float(t[big[-1] + 1]))
            self._restart_after_gap(ev, w0, u, gap_s, out)
            return
        wa, wb = w0 - a, u - a + 1
        r = gyr[wa:wb] - self.ins.bg
        still = float(_max(np.sqrt(_sum(r * r, axis=1)))) < math.radians(s.zaru_max_dps)
        walking = self._prev_kind in ("mid", "depart") and ev.kind in ("mid", "arrive")
        meas = StanceMeasurement(
            start=wa,
            stop=wb,
            zupt_sigma_mps=s.zupt_sigma_mps,
            gravity_sigma_mps2=s.gravity_sigma_mps2,
            lever_arm_m=0.0 if still else self.lever_arm_m,
            # zero angular rate: on the foot in every still stance; a sensor above a stance
            # pivot (the ankle) is never still while walking, so there only when standing (a
            # slow step on the spot stays below zaru_max_dps and taught the filter a 0.3 deg/s
            # gyro bias error)
            zaru_sigma_dps=(
                s.zaru_sigma_dps
                if still and (self.lever_arm_m <= 0 or ev.kind == "still")
                else None
            ),
            level_sigma_m=s.level_sigma_m if s.level_walking else None,
            heading_sigma_deg=s.hdr_sigma_deg if (s.heading_drift_reduction and walking) else None,
            heading_gate_deg=s.hdr_gate_deg,
            strike=walking,
        )
        ba = self.ins.ba.copy()
        seg = self.ins.segment(t, acc, gyr, meas)
        self._poses(seg, a, out)
        m_rel = min(max(ev.mid - a, 0), len(t) - 1)
        if walking and meas.lever_arm_m > 0 and s.lever_arm_estimate:
            self.lever.add(seg, acc, ba, (wa, wb), m_rel)
        if walking:
            self._stride(seg, m_rel, ev, out)
        else:
            self._prev_ic = math.nan
        self._last_u = u
        self._prev_kind = ev.kind
        self._prev_mid_t = float(t[m_rel])
        self._prev_mid_pos = seg.position_m[m_rel].copy()
        self._prev_rot = seg.end_rotation

    def _still_start(self, gyr: FloatArray, kind: str) -> bool:
        """Whether a start window (no bias known yet) is still, so that its mean rate is the
        gyro bias: the rate steady within ``zaru_max_dps``, and the stance a long one (standing:
        any steady rate is the bias, up to the ±20 deg/s a Shimmer3's gyro may have on its
        default calibration) or its mean small enough to be a bias. A walking stance on the
        ankle is steady too, with the shank turning at 15–40 deg/s about the ankle: taken as
        still, that turn became a gyro bias, and every later stride turned and stretched (a
        file starting mid-walk: 1.87 m strides against 1.24)."""
        s = self.s
        mean = gyr.mean(0)
        steady = float(np.max(np.linalg.norm(gyr - mean, axis=1))) < math.radians(s.zaru_max_dps)
        standing = kind in ("arrive", "still")
        small = float(np.linalg.norm(mean)) < math.radians(s.start_bias_max_dps)
        return steady and (standing or small)

    def _restart_after_gap(
        self, ev: Instant, w0: int, u: int, gap_s: tuple[float, float], out: EngineOutput
    ) -> None:
        """A data gap (from its last sample before to its first after, ``gap_s``) inside the
        segment: no stride across it; the filter restarts at this stance, its tilt from
        gravity, keeping its position, its heading and its sensor biases (the same unit a few
        seconds later: a bias learnt again in a walking stance was the shank's turn, 33 deg/s,
        and every stride after the gap went wrong). A label change in the gap closes the walk
        in progress (:meth:`WalkSplitter.restart`)."""
        b = self.buf
        self.gap_restarts += 1
        walk = self.splitter.restart(*gap_s)
        if walk is not None:
            self.walks.append(walk)
            out.walks.append(walk)
        if self.gap_restarts <= MAX_GAP_WARNINGS:
            logger.warning(
                "%s: data gap before %.2f s; the filter restarts at this stance%s",
                self.info.device,
                self._t(u),
                " (further gaps are not reported one by one)"
                if self.gap_restarts == MAX_GAP_WARNINGS
                else "",
            )
        ins = self.ins
        p, ba, bg, rot = ins.p.copy(), ins.ba.copy(), ins.bg.copy(), ins.rotation
        P_bias = ins.P[9:15, 9:15].copy()
        # the biases' random walk over the gap (the unit kept running, unseen)
        t_gap = self._t(u) - self._t(self._last_u)
        nz = ins.noise
        P_bias[0:3, 0:3] += np.eye(3) * (nz.accel_bias_walk_mps2_rts**2 * t_gap)
        P_bias[3:6, 3:6] += np.eye(3) * (math.radians(nz.gyro_bias_walk_dps_rts) ** 2 * t_gap)
        acc = b.sl("acc", w0, u + 1)
        gyr = b.sl("gyro", w0, u + 1)
        ins.start(acc - ba, gyr, still=False)  # the tilt of the bias-corrected gravity
        ins.p, ins.ba, ins.bg = p, ba, bg
        ins.P[9:15, 9:15] = P_bias
        ins.turn_heading(yaw_between(ins.rotation, rot))
        self._last_u = u
        self._prev_kind = ev.kind
        self._prev_mid_t = self._t(ev.mid)
        self._prev_mid_pos = p.copy()
        self._prev_rot = self.ins.rotation
        self._prev_ic = math.nan

    def _check_rates(self, gyro_rps: FloatArray) -> None:
        """deg/s read as rad/s: rates 57 times too large gave "valid" walks of 300-500 m
        strides (the rate check of the first strides saw the standing's noise as strides)."""
        limit = math.radians(MAX_PLAUSIBLE_RATE_DPS)
        if not len(gyro_rps) or float(_max(np.abs(gyro_rps), axis=None)) <= limit:
            return
        self._implausible_rates += int(np.count_nonzero(np.abs(gyro_rps).max(axis=1) > limit))
        if self._implausible_rates >= IMPLAUSIBLE_RATES:
            peak = math.degrees(float(np.abs(gyro_rps).max()))
            raise InputError(
                f"{self.info.device}: the angular rate reaches {peak:.3g} deg/s, "
                "beyond any gyroscope's range; the gyro looks like deg/s read as rad/s "
                "(use --gyro-unit deg/s)"
            )

    def _at_rest(self, acc: FloatArray, t_s: float, *, standing: bool) -> bool:
        """Whether the first stance's window is at rest: its mean acceleration about gravity.
        A mean off gravity is an :class:`InputError` when a unit mix-up explains it (g, mg,
        read twice) or the unit stands (a still phase): the units or the calibration are
        wrong (an accelerometer scaled by 1.6 would be analysed from a later contact into
        1.6 m strides). A walking contact whose mean nothing explains is not at rest (a file
        that starts while running: "acceleration at rest is 15.8 m/s²", with no fix), and the
        filter starts at the first stance that is (:meth:`_check_started` says if none came)."""
        g = self.s.gravity_mps2
        mag = float(np.linalg.norm(acc.mean(axis=0)))
        if abs(mag - g) <= self.s.units_tolerance * g:
            return True
        if self._units_hint(mag):
            raise InputError(self._units_message(mag, "acceleration at rest"))
        if standing:
            raise InputError(
                self._units_message(mag, "acceleration while standing")
                + ": check the accelerometer's units (--acc-unit) and its calibration"
            )
        if not self._not_at_rest:
            logger.warning(
                "%s: the first stance, at %.2f s, is not at rest (its mean acceleration is "
                "%.3g m/s², gravity %.2f): the analysis starts at the first stance that is "
                "(the recording starts in motion?)",
                self.info.device, t_s, mag, g,
            )  # fmt: skip
        self._not_at_rest.append(mag)
        return False

    def _check_started(self) -> None:
        """At the end: stances were found, none at rest (:meth:`_at_rest`)."""
        if self.ins.started or not self._not_at_rest:
            return
        lo, hi = min(self._not_at_rest), max(self._not_at_rest)
        g = self.s.gravity_mps2
        raise InputError(
            f"{self.info.device}: no stance at rest: the mean acceleration of each of the "
            f"{len(self._not_at_rest)} stances found is {lo:.3g}–{hi:.3g} m/s², where gravity "
            f"is {g:.2f} m/s² (a recording that never stands or steps still, or an accelerometer "
            "in units the analysis cannot tell: give --acc-unit)"
        )

    def _units_hint(self, mag: float) -> str:
        """A unit mix-up that explains a mean acceleration of ``mag`` at rest ("" for none)."""
        g = self.s.gravity_mps2
        hint = ""
        norms = self._acc_norm_sum
        if norms > 0 and float(np.linalg.norm(self._acc_sum)) < NO_GRAVITY_SHARE * norms:
            # the mean reading is near zero while the readings are not: no gravity in them (a
            # phone's gravity-free linear acceleration read "looks like g", and with
            # --acc-unit g gave 14.8 m strides)
            return (
                "; the readings hold no gravity: their mean is "
                f"{float(np.linalg.norm(self._acc_sum)) / norms:.0%} of their mean magnitude "
                "(linear acceleration with gravity removed, as a phone's linear-acceleration "
                "sensor gives?): the analysis needs the accelerometer's own readings"
            )
        if abs(mag - 1.0) < 0.25:
            hint = "; it looks like g, not m/s² (use --acc-unit g)"
        elif abs(mag - g * g) < 0.25 * g * g:
            hint = "; it looks scaled by g twice (m/s² read with --acc-unit g?)"
        elif abs(mag - g * g / 1000.0) < 0.25 * g * g / 1000.0:
            hint = "; it looks like m/s² read as mg (drop --acc-unit mg)"
        elif abs(mag - g / 1000.0) < 0.25 * g / 1000.0:
            hint = "; it looks like g read as mg (use --acc-unit g)"
        elif abs(mag - 1000.0) < 250.0:
            hint = "; it looks like mg, not m/s² (use --acc-unit mg)"
        elif mag < 0.1:
            hint = "; the accelerometer reads zero (channel disabled or uncalibrated?)"
        return hint

    def _units_message(self, mag: float, what: str) -> str:
        g = self.s.gravity_mps2
        hint = self._units_hint(mag)
        return f"{self.info.device}: {what} is {mag:.3g} m/s², expected about {g:.2f} m/s²{hint}"

    def _poses(self, seg: SegmentResult, a: int, out: EngineOutput) -> None:
        k = self.pose_every
        first = (a // k + 1) * k
        dev = self.info.device
        i0 = first - a
        t = seg.t_s[i0::k].tolist()
        q = zip(*seg.quat_wxyz[i0::k].T.tolist(), strict=True)  # tuples of floats, by row
        p = zip(*seg.position_m[i0::k].T.tolist(), strict=True)
        out.poses.extend(map(Pose, repeat(dev, len(t)), t, q, p))

    def _stride(self, seg: SegmentResult, m: int, ev: Instant, out: EngineOutput) -> None:
        dev = self.info.device
        p0 = self._prev_mid_pos
        p1 = seg.position_m[m]
        t0 = self._prev_mid_t
        t1 = float(seg.t_s[m])
        dx, dy = float(p1[0] - p0[0]), float(p1[1] - p0[1])
        length = math.hypot(dx, dy)
        duration = t1 - t0
        heading = math.atan2(dy, dx)
        # sagittal (toe-up positive) angular rate: about the horizontal axis left of travel
        left = np.array([-math.sin(heading), math.cos(heading), 0.0])
        rates = seg.rate_nav_rps(m + 1)
        w_up = -np.degrees(rates @ left)
        if self._strides_checked < 3 and len(rates):  # the units check of the first strides
            rate_max = float(np.sqrt(np.add.reduce(rates * rates, axis=1)).max())
            self._max_rate_dps = max(self._max_rate_dps, math.degrees(rate_max))
        acc_seg = self.buf.sl("acc", self._last_u, self._last_u + m + 1)  # the segment's samples
        found = find_contacts(seg.t_s[: m + 1], w_up, acc_seg, self._contact_params)
        ic, tc = found.initial_s, found.terminal_s
        swing = ic - tc if (math.isfinite(ic) and math.isfinite(tc)) else math.nan
        z = seg.position_m[: m + 1, 2]
        tt = seg.t_s[: m + 1]
        z0 = float(p0[2])
        z_line = z0 + (float(p1[2]) - z0) * (tt - tt[0]) / max(tt[-1] - tt[0], 1e-9)
        clearance = float(_max(z - z_line)) if len(z) else math.nan
        turn = math.degrees(yaw_between(self._prev_rot, seg.end_rotation))
        # velocity over the initial-contact-to-initial-contact time when both contacts are known
        # (sharper than the mid-stance instants), else over the stride duration
        velocity = length / duration if duration > 0 else math.nan
        ic_time = ic - self._prev_ic
        if math.isfinite(ic_time) and 0.5 * duration < ic_time < 2.0 * duration:
            velocity = length / ic_time
        stride = Stride(
            device=dev,
            index=len(self.strides),
            walk=self.splitter.current_index,
            start_s=t0,
            end_s=t1,
            length_m=length,
            velocity_mps=velocity,
            heading_deg=math.degrees(heading),
            position_xy_m=(float(p1[0]), float(p1[1])),
            initial_contact_s=ic,
            terminal_contact_s=tc,
            stance_time_s=stance_time_s(self._prev_ic, tc, t0, duration),
            swing_time_s=swing,
            turning_angle_deg=turn,
            foot_clearance_m=clearance,
            **stride_shape_fields(seg, m, heading, ic, tc),
        )
        self._prev_ic = ic
        stride = self.splitter.add_stride(stride, start_xy_m=(float(p0[0]), float(p0[1])))
        self.strides.append(stride)
        out.strides.append(stride)
        self.trajectory.append((t1, stride.position_xy_m[0], stride.position_xy_m[1]))
        fs = self.fs
        base_t = float(seg.t_s[0])
        for kind, tk in (("stance_end", tc), ("stance_start", ic)):
            if math.isfinite(tk):
                idx = round((tk - base_t) * fs) + self._last_u
                out.events.append(GaitEvent(dev, kind, tk, idx))  # type: ignore[arg-type]
        out.events.append(GaitEvent(dev, "mid_stance", t1, ev.mid))
        self._strides_checked += 1
        if self._strides_checked == 3 and self._max_rate_dps < 20.0:
            raise InputError(
                f"{dev}: peak angular rate over three strides is only "
                f"{self._max_rate_dps:.2g} deg/s; the gyro looks like rad/s, not deg/s "
                "(use --gyro-unit rad/s)"
            )

    # -- summary ------------------------------------------------------------------------------

    def result(self) -> DeviceResult:
        rate = self.fs
        if self._first_t is not None and self._last_t is not None and self.samples > 1:
            span = self._last_t - self._first_t
            if span > 0:
                rate = (self.samples + self.lost_samples - 1) / span
        walks = [
            dataclasses.replace(
                w,
                label=label_for(self.labels, w.start_s, w.end_s, self.splitter.number(w.index)),
            )
            for w in self.walks
        ]
        return DeviceResult(
            device=self.info.device,
            name=self.info.name,
            sample_rate_hz=rate,
            samples=self.samples,
            lost_samples=self.lost_samples,
            stance_phases=list(self.stance_phases),
            strides=list(self.strides),
            walks=walks,
            trajectory_xy_m=list(self.trajectory),
        )
