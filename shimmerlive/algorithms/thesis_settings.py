"""Settings of the ``thesis`` preset and their validation.

The seed's parameters are counted in samples, as the thesis counts them; they were designed at
51.2 Hz and are used as they are at any rate (see docs/algorithms.md, "The thesis preset").
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from shimmerlive.algorithms.common import parse_settings
from shimmerlive.errors import ConfigError

__all__ = ["DESIGN_RATE_HZ", "ThesisSettings", "parse_thesis_settings"]

DESIGN_RATE_HZ = 51.2
"""The sample rate the seed's sample-counted parameters were chosen at."""

_CHOICES: dict[str, tuple[str, ...]] = {
    "accel_channel": ("auto", "accel_wr", "accel_ln"),
    "orientation": ("euler", "quaternion"),
    "velocity_definition": ("swing_mean", "stride"),
}


@dataclass(frozen=True, slots=True)
class ThesisSettings:
    """Parameters of the ``thesis`` preset (names carry their units; variances in (m/s²)²).

    Attributes
    ----------
    sample_rate_hz
        Sample rate used for ``Ts``; 0 takes the device's configured rate.
    accel_channel
        ``auto`` uses the wide-range accelerometer when present (the ±2 g low-noise one clips at
        the ankle), else the low-noise one.
    variance_half_window_samples
        ω of eq. 3.2: the moving variance of |a| uses 2ω+1 samples centred on each sample.
    peak_min_variance_m2_s4, min_peak_distance_samples
        Variance peaks above this height, at least MinPeakDistance samples apart (step 3).
    slow_mean_peak_distance_samples
        Mean peak distance above which the slow-walking thresholds apply (step 4).
    initial_mean_peak_distance_samples
        The mean peak distance assumed before two peaks have been seen (0 = fast thresholds).
    t1_slow_m2_s4, t2_slow_m2_s4, t1_fast_m2_s4, t2_fast_m2_s4
        T1 (swing) and T2 (stance) for slow and fast walking (eqs. 3.3, 3.4), as the thesis
        writes them (T2 > T1 in the fast case).
    cap_t2_at_t1
        Use min(T2, T1) as the stance threshold, so that stance never lies above swing (the
        fast pair as written has T2 = 4 > T1 = 2); false applies the values as written.
    below_t1_lookahead_samples, below_t2_lookahead_samples, min_event_gap_samples
        The look-aheads and minimum gap of conditions 3.6/3.11, 3.7 and 3.8/3.12; -1 derives
        them from MinPeakDistance as the thesis does (MPD/30 → 2, MPD/7 → 8 samples).
    implicit_initial_stance
        The input starts with the foot at rest (a stance begins at sample 0) when the first
        variance value is below T1; without it, the first toe-off of the input is never found.
    still_variance_m2_s4, baseline_min_s, baseline_trim_samples
        A run of variance below ``still_variance_m2_s4`` lasting ``baseline_min_s`` is a standing
        baseline: it closes the walk, and its samples (less ``baseline_trim_samples`` at each
        end) give the gyro bias and the gravity direction.
    orientation
        ``euler``: the thesis's integration of body rates as ZYX Euler angles (eq. 3.14);
        ``quaternion``: not the thesis — the exact body-rate quaternion update, to measure how much
        of the thesis method's error is its orientation.
    gyro_bias_from_baseline
        Subtract the mean gyro of the latest baseline (else the raw rates are integrated).
    level_from_gravity
        At each baseline's end set roll and pitch from the mean accelerometer (else the
        attitude integrates from zero, the seed's ENU-remapped sensor assumption).
    gravity_mps2
        Gravity removed from the vertical acceleration; 0 uses |mean a| of the latest baseline
        (9.80665 before the first one).
    midstance_search_samples
        Strides run from mid-stance to mid-stance (the sample of lowest angular rate); in a
        long stance the instant is searched only this close to the stance's start (stride
        ending there) or end (stride starting there).
    velocity_definition
        ``swing_mean``: a stride's velocity is the mean horizontal speed during its swing, the
        thesis's "step velocity"; ``stride``: stride length / stride duration.
    pose_interval_samples
        One pose is output every this many samples.
    """

    sample_rate_hz: float = 0.0
    accel_channel: str = "auto"
    variance_half_window_samples: int = 10
    peak_min_variance_m2_s4: float = 6.0
    min_peak_distance_samples: int = 60
    slow_mean_peak_distance_samples: float = 81.0
    initial_mean_peak_distance_samples: float = 0.0
    t1_slow_m2_s4: float = 5.0
    t2_slow_m2_s4: float = 0.35
    t1_fast_m2_s4: float = 2.0
    t2_fast_m2_s4: float = 4.0
    cap_t2_at_t1: bool = True
    below_t1_lookahead_samples: int = -1
    below_t2_lookahead_samples: int = -1
    min_event_gap_samples: int = -1
    implicit_initial_stance: bool = True
    still_variance_m2_s4: float = 0.35
    baseline_min_s: float = 5.0
    baseline_trim_samples: int = 20
    orientation: str = "euler"
    gyro_bias_from_baseline: bool = True
    level_from_gravity: bool = True
    gravity_mps2: float = 0.0
    midstance_search_samples: int = 64
    velocity_definition: str = "swing_mean"
    pose_interval_samples: int = 4

    def resolved(self) -> ThesisSettings:
        """A copy with the derived (-1) look-aheads replaced by their values."""
        mpd = self.min_peak_distance_samples
        repl: dict[str, Any] = {}
        if self.below_t1_lookahead_samples < 0:
            repl["below_t1_lookahead_samples"] = math.floor(mpd / 30)
        if self.below_t2_lookahead_samples < 0:
            repl["below_t2_lookahead_samples"] = math.floor(mpd / 7)
        if self.min_event_gap_samples < 0:
            repl["min_event_gap_samples"] = math.floor(mpd / 30)
        return dataclasses.replace(self, **repl) if repl else self

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


#: the longest window in samples a thesis setting may ask for (100 s at the design rate; a
#: window of 10⁸ samples found no walk in any input, without a word)
MAX_WINDOW_SAMPLES = 5120


def parse_thesis_settings(overrides: Mapping[str, Any] | None) -> ThesisSettings:
    """Defaults overridden by ``overrides`` (names as in :class:`ThesisSettings`), validated.

    Raises ConfigError naming the bad key or value.
    """
    s = parse_settings(ThesisSettings, overrides, "thesis setting", _CHOICES)
    positive_int = ("variance_half_window_samples", "min_peak_distance_samples")
    for name in positive_int:
        if not 1 <= getattr(s, name) <= MAX_WINDOW_SAMPLES:
            raise ConfigError(
                f"thesis setting {name!r} must be within 1..{MAX_WINDOW_SAMPLES} (samples)"
            )
    if s.pose_interval_samples < 1:
        raise ConfigError("thesis setting 'pose_interval_samples' must be at least 1")
    if not 1 <= s.midstance_search_samples <= 512:
        raise ConfigError("thesis setting 'midstance_search_samples' must be within 1..512")
    if s.baseline_trim_samples < 0:
        raise ConfigError("thesis setting 'baseline_trim_samples' must be 0 or more")
    for name in ("t1_slow_m2_s4", "t2_slow_m2_s4", "t1_fast_m2_s4", "t2_fast_m2_s4"):
        if getattr(s, name) <= 0:
            raise ConfigError(f"thesis setting {name!r} must be positive (a variance threshold)")
    if s.baseline_min_s <= 0:
        raise ConfigError("thesis setting 'baseline_min_s' must be positive")
    if s.sample_rate_hz < 0 or s.gravity_mps2 < 0:
        raise ConfigError("thesis settings 'sample_rate_hz' and 'gravity_mps2' must be >= 0")
    for name in (
        "below_t1_lookahead_samples",
        "below_t2_lookahead_samples",
        "min_event_gap_samples",
    ):
        if getattr(s, name) < -1 or getattr(s, name) > 1000:
            raise ConfigError(f"thesis setting {name!r} must be -1 (derived) or 0..1000")
    return s.resolved()
