"""The ``thesis`` preset: the seed thesis's step detector and ZUPT dead reckoning, online.

The method (seed chapter 3, after Jiménez et al.), run sample by sample:

1. |a| and its moving variance σ² over 2ω+1 centred samples (eqs. 3.1, 3.2).
2. Peaks of σ² above a height, at least MinPeakDistance apart; a running mean of the peak
   distance within the current walk chooses the slow or fast thresholds T1/T2 (steps 3, 4).
3. Stance start and end by conditions 3.5–3.13, with their short look-ahead: each event is final
   ω + MPD/7 samples (≈ 0.35 s at 51.2 Hz) after its sample.
4. Gyro rates (less the bias of the latest standing baseline) integrated as ZYX Euler angles
   (eq. 3.14), R = Rz(yaw)·Ry(pitch)·Rx(roll) maps the sensor frame to ENU; the acceleration
   rotated to ENU less gravity is integrated to velocity during swing only, velocity is zero in
   stance (eqs. 3.15–3.17), position is the integral of velocity.
5. Strides run from mid-stance to mid-stance; their length is the horizontal displacement
   (eq. 3.20: with velocity zero in stance, the same as from stance start to stance start);
   walks split at standing baselines, each with the thesis's step frequency (eqs. 3.21–3.24).

The choices where the thesis is ambiguous are documented in docs/algorithms.md. Incremental
equals batch: any partition of the input into blocks gives exactly the same outputs.

Called on the processing thread; pure (no clock, no I/O).
"""

from __future__ import annotations

import heapq
import itertools
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from shimmerlive.algorithms.base import DeviceResult, EngineOutput
from shimmerlive.algorithms.common import STANDARD_GRAVITY_MPS2, drop_rows, grow_rows
from shimmerlive.algorithms.thesis_settings import (
    DESIGN_RATE_HZ,
    ThesisSettings,
    parse_thesis_settings,
)
from shimmerlive.algorithms.walks import (
    SessionWalks,
    WalkSettings,
    WalkSplitter,
    summarise_walk,
)
from shimmerlive.errors import ConfigError, InputError
from shimmerlive.records import (
    BRIDGED_GAP_S,
    DeviceInfo,
    FloatArray,
    GaitEvent,
    GaitEventKind,
    Label,
    Pose,
    SampleBlock,
    StancePhase,
    Stride,
    Walk,
)

__all__ = [
    "ThesisEngine",
    "ThesisSettings",
    "euler_zyx_to_quat",
    "moving_variance",
    "step_frequency_ppm",
]

logger = logging.getLogger(__name__)

_DEG = math.pi / 180.0


def moving_variance(amag: FloatArray, half_window: int) -> FloatArray:
    """σ² of eq. 3.2 for every sample with a full centred window (len(amag) − 2ω values).

    The window mean is taken over the same 2ω+1 samples and the sum is divided by 2ω+1.
    Summed column by column in a fixed order, so any split of the input gives the same values.
    """
    w = 2 * half_window + 1
    n = amag.shape[0] - w + 1
    if n <= 0:
        return np.empty(0)
    win = np.lib.stride_tricks.sliding_window_view(amag, w)
    total = np.zeros(n)
    for k in range(w):
        total += win[:, k]
    mean = total / w
    sq = np.zeros(n)
    for k in range(w):
        d = win[:, k] - mean
        sq += d * d
    return sq / w


def step_frequency_ppm(stance_starts: list[int] | np.ndarray, sample_rate_hz: float) -> float:
    """Eqs. 3.21–3.24: steps of both feet per minute from one foot's stance-start samples.

    The mean interval skips the first one (the thesis's "baseline" stride) when there are at
    least two; nan with fewer than two stance starts.
    """
    starts = np.asarray(stance_starts, dtype=float)
    if starts.shape[0] < 2:
        return math.nan
    diffs = np.diff(starts)
    used = diffs[1:] if diffs.shape[0] >= 2 else diffs
    stride_duration = float(np.mean(used)) / sample_rate_hz
    step_duration = stride_duration / 2.0
    return 60.0 / step_duration if step_duration > 0 else math.nan


def _rotations(ang: FloatArray) -> FloatArray:
    """R = Rz(yaw)·Ry(pitch)·Rx(roll) for rows ``[roll, pitch, yaw]`` (rad), shape (n, 3, 3)."""
    cr, sr = np.cos(ang[:, 0]), np.sin(ang[:, 0])
    cp, sp = np.cos(ang[:, 1]), np.sin(ang[:, 1])
    cy, sy = np.cos(ang[:, 2]), np.sin(ang[:, 2])
    r = np.empty((ang.shape[0], 3, 3))
    r[:, 0, 0] = cy * cp
    r[:, 0, 1] = cy * sp * sr - sy * cr
    r[:, 0, 2] = cy * sp * cr + sy * sr
    r[:, 1, 0] = sy * cp
    r[:, 1, 1] = sy * sp * sr + cy * cr
    r[:, 1, 2] = sy * sp * cr - cy * sr
    r[:, 2, 0] = -sp
    r[:, 2, 1] = cp * sr
    r[:, 2, 2] = cp * cr
    return r


def euler_zyx_to_quat(ang: FloatArray) -> FloatArray:
    """Unit quaternions (w, x, y, z) of R = Rz(yaw)·Ry(pitch)·Rx(roll); rows [roll, pitch, yaw]."""
    hr, hp, hy = ang[:, 0] / 2, ang[:, 1] / 2, ang[:, 2] / 2
    cr, sr = np.cos(hr), np.sin(hr)
    cp, sp = np.cos(hp), np.sin(hp)
    cy, sy = np.cos(hy), np.sin(hy)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=1,
    )


def _quat_to_rot(q: FloatArray) -> FloatArray:
    """Rotation matrices (n, 3, 3) of unit quaternions rows (w, x, y, z)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    r = np.empty((q.shape[0], 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - w * z)
    r[:, 0, 2] = 2 * (x * z + w * y)
    r[:, 1, 0] = 2 * (x * y + w * z)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - w * x)
    r[:, 2, 0] = 2 * (x * z - w * y)
    r[:, 2, 1] = 2 * (y * z + w * x)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def _quat_yaw(q: FloatArray) -> float:
    """The ZYX yaw (rad) of one unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(v) for v in q)
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _integrate_quat(q0: FloatArray, rotvec: FloatArray) -> FloatArray:
    """q_i = q_{i-1} ⊗ exp(rotvec_i / 2) for body-frame rotation vectors (rad), in sequence."""
    theta = np.sqrt(np.sum(rotvec * rotvec, axis=1))
    half = 0.5 * theta
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(theta > 1e-12, np.sin(half) / theta, 0.5)
    dq = np.column_stack([np.cos(half), rotvec * k[:, None]]).tolist()
    out = np.empty((rotvec.shape[0], 4))
    w, x, y, z = (float(v) for v in q0)
    for i, (bw, bx, by, bz) in enumerate(dq):
        w, x, y, z = (
            w * bw - x * bx - y * by - z * bz,
            w * bx + x * bw + y * bz - z * by,
            w * by - x * bz + y * bw + z * bx,
            w * bz + x * by - y * bx + z * bw,
        )
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w / norm, x / norm, y / norm, z / norm
        out[i] = (w, x, y, z)
    return out


_BUFFERS = (
    "_t",
    "_acc",
    "_gyr",
    "_amag",
    "_cum_g",
    "_cum_a",
    "_sig",
    "_wn",
    "_gsum",
    "_pos",
)


def _accumulate(carry: FloatArray, steps: FloatArray) -> FloatArray:
    """carry + running sum of ``steps`` rows, summed strictly in sequence (split-invariant)."""
    out: FloatArray = np.add.accumulate(np.vstack([carry[None, :], steps]), axis=0)[1:]
    return out


def _hold_nonfinite(values: FloatArray, last: FloatArray | None) -> FloatArray:
    """Replace non-finite rows by the previous finite row (``last`` carries across blocks)."""
    bad = ~np.isfinite(values).all(axis=1)
    if not bad.any():
        return values
    values = values.copy()
    fill = np.zeros(values.shape[1]) if last is None else last
    idx = np.where(~bad, np.arange(values.shape[0]), -1)
    idx = np.maximum.accumulate(idx)
    out = np.where((idx >= 0)[:, None], values[np.maximum(idx, 0)], fill[None, :])
    return out


@dataclass
class _Run:
    """A still run of σ² below the still threshold, from ``start`` (global sample index)."""

    start: int
    start_s: float  # its time (the sample may be trimmed before the baseline closes)
    end: int | None = None
    closed_walk: bool = False  # its baseline-length point has been scheduled


@dataclass
class _Stance:
    start: int
    start_s: float
    pos: tuple[float, float, float]
    swing_speed: float  # mean horizontal speed of the swing that ended here (nan: none)
    swing_samples: int
    enter_anchor: int | None = None
    end: int | None = None
    leave_anchor: int | None = None


class ThesisEngine:
    """The ``thesis`` preset for one device (see the module docstring).

    Parameters
    ----------
    info
        The device (its label and configured sample rate).
    settings
        Overrides of :class:`ThesisSettings` by name; unknown names raise ConfigError.
    """

    preset = "thesis"

    def __init__(
        self,
        info: DeviceInfo,
        settings: Mapping[str, Any] | None = None,
        *,
        session_walks: SessionWalks | None = None,
    ) -> None:
        self.info = info
        self._s = s = parse_thesis_settings(settings)
        fs = s.sample_rate_hz or info.sample_rate_hz
        own = info.sample_rate_hz
        if s.sample_rate_hz and own and own > 0 and abs(s.sample_rate_hz - own) > 0.01 * own:
            raise ConfigError(
                f"{info.device}: the thesis setting 'sample_rate_hz' ({s.sample_rate_hz:g} Hz) "
                f"disagrees with the input's own rate ({own:g} Hz); remove the setting (the "
                "input's rate is used), or --resample the input to the rate wanted"
            )
        if not fs or fs <= 0:
            raise ConfigError(
                f"{info.device}: no sample rate known; set the thesis setting "
                "'sample_rate_hz' (or give the input's rate)"
            )
        self.fs = float(fs)
        self.ts = 1.0 / self.fs
        if abs(self.fs - DESIGN_RATE_HZ) > 0.5:
            logger.warning(
                "%s at %.4g Hz: the thesis preset counts its windows in samples and was "
                "designed at %.1f Hz; pass --resample %.1f to analyse it as designed",
                info.device,
                self.fs,
                DESIGN_RATE_HZ,
                DESIGN_RATE_HZ,
            )
        self._w = s.variance_half_window_samples
        self._la1 = s.below_t1_lookahead_samples
        self._la2 = s.below_t2_lookahead_samples
        self._look = max(self._la1, self._la2)
        self._gap = s.min_event_gap_samples
        self._mpd = s.min_peak_distance_samples
        self._baseline_n = max(1, math.ceil(s.baseline_min_s * self.fs - 1e-9))
        self._keep = max(256, 2 * s.midstance_search_samples + 4 * self._w + self._look + 8)
        self._splitter = WalkSplitter(
            info.device, WalkSettings(baseline_min_s=s.baseline_min_s), session_walks
        )
        self._data_gaps: list[tuple[float, float]] = []  # (last sample before, first after)
        self._t_last: float | None = None
        self._accel_name: str | None = None

        # sample buffers, row 0 is global sample index self._b0
        self._b0 = 0
        self._n = 0  # samples received
        # per-sample buffers (grown by grow_rows); rows [0, n - b0) are valid
        self._t = np.empty(0)
        self._acc = np.empty((0, 3))
        self._gyr = np.empty((0, 3))  # deg/s
        self._amag = np.empty(0)
        self._cum_g = np.empty((0, 3))  # sequential running sums (global) for baseline means
        self._cum_a = np.empty((0, 3))
        self._sig = np.empty(0)  # σ², nan where not computed
        self._wn = np.empty(0)  # |ω − b| in deg/s (nav)
        self._gsum = np.empty(0)  # running sum of horizontal speed (nav)
        self._pos = np.empty((0, 3))
        self._cg_last = np.zeros(3)
        self._ca_last = np.zeros(3)
        self._last_acc: FloatArray | None = None
        self._last_gyr: FloatArray | None = None
        self._last_seq: int | None = None
        self.lost_samples = 0

        # σ², peaks, still runs
        self._S = 0  # σ² computed for global indices < S (valid from ω)
        self._Q = self._w + 1  # next peak candidate index
        self._pending_peak: tuple[int, float] | None = None
        self._last_peak: int | None = None
        self._walk_intervals: list[int] = []
        self._conf_idx: list[int] = []  # thresholds in force from these indices on
        self._conf_mean: list[float] = []
        self._mean_distance = s.initial_mean_peak_distance_samples
        self._run: _Run | None = None
        self._baseline_ends: list[int] = []  # ends of baseline-length still runs (recent)
        self._run_sums: dict[int, tuple[FloatArray, FloatArray]] = {}  # run start → cum at trim

        # events
        self._E = self._w + 1  # next event candidate index
        self._last_kind: str | None = None
        self._last_start: int | None = None
        self._last_end: int | None = None
        self._initial_checked = False
        self._pending_events: list[tuple[int, str]] = []  # decided, not yet navigated
        # discrete actions for the navigation stage: (index, priority, seq, kind, payload)
        self._actions: list[tuple[int, int, int, str, Any]] = []
        self._seq = itertools.count()

        # navigation
        self._nav = 0  # samples navigated
        self._in_stance = True  # before the first event the foot is taken as at rest
        self._ang = np.zeros(3)  # roll, pitch, yaw (rad)
        self._quat_mode = s.orientation == "quaternion"
        self._q = np.array([1.0, 0.0, 0.0, 0.0])  # attitude in quaternion mode
        self._vel = np.zeros(3)
        self._p = np.zeros(3)
        self._gcarry = np.zeros(1)
        self._bias = np.zeros(3)  # deg/s
        self._gravity = s.gravity_mps2 or STANDARD_GRAVITY_MPS2
        self._stance: _Stance | None = None
        # the last stance's leave anchor: its sample, its time (the sample may be trimmed
        # from the buffers before the next stride closes) and the position there
        self._prev_leave: tuple[int, float, tuple[float, float, float]] | None = None
        self._swing_start: int | None = None
        self._swing_g0 = 0.0
        self._anchor_due: int | None = None

        # results
        self.stance_phases: list[StancePhase] = []
        self.strides: list[Stride] = []
        self.walks: list[Walk] = []
        self.trajectory: list[tuple[float, float, float]] = []
        self._stride_stance_start: dict[int, int] = {}
        self._walk_start_xy: tuple[float, float] | None = None
        self._finished = False

    # -- public interface ---------------------------------------------------------------------

    @property
    def settings(self) -> Mapping[str, Any]:
        """The effective settings by name (derived look-aheads resolved); they round-trip
        through a ``--config`` file's ``[settings]`` table."""
        return self._s.as_dict()

    def add_label(self, label: Label) -> None:
        self._splitter.add_label(label)

    def update(self, block: SampleBlock) -> EngineOutput:
        if self._finished:
            raise InputError(f"{self.info.device}: samples after the end of input")
        out = EngineOutput()
        if len(block) == 0:
            return out
        self._append(block)
        self._variance_stage()
        self._peak_stage()
        self._event_stage(out)
        self._navigate(self._E_frontier(), out)
        self._trim()
        return out

    def finish(self) -> EngineOutput:
        out = EngineOutput()
        if self._finished:
            return out
        self._finished = True
        self._navigate(self._n, out)
        st = self._stance
        if self._in_stance and st is not None and self._n > 0:
            if st.enter_anchor is None:
                self._finalize_enter_anchor(self._n, out)
            self._add_stance_phase(st.start_s, self._n - 1, out)
        walk = self._splitter.finish()
        if walk is not None:
            out.walks.append(self._seed_walk(walk))
        return out

    def result(self) -> DeviceResult:
        walks = list(self.walks)
        pending = self._splitter.pending_strides
        if pending and not self._finished and self._walk_start_xy is not None:
            w = summarise_walk(
                self.info.device,
                self._splitter.current_index,
                f"walk {self._splitter.number(self._splitter.current_index) + 1}",
                pending,
                start_xy_m=self._walk_start_xy,
            )
            walks.append(self._seed_frequency(w, pending))
        return DeviceResult(
            device=self.info.device,
            name=self.info.name,
            sample_rate_hz=self.fs,
            samples=self._n,
            lost_samples=self.lost_samples,
            stance_phases=list(self.stance_phases),
            strides=list(self.strides),
            walks=walks,
            trajectory_xy_m=list(self.trajectory),
        )

    # -- input --------------------------------------------------------------------------------

    def _channel(self, block: SampleBlock) -> FloatArray:
        if self._accel_name is None:
            choice = self._s.accel_channel
            if choice == "auto":
                choice = "accel_wr" if "accel_wr" in block.channels else "accel_ln"
            self._accel_name = choice
        name = self._accel_name
        if name not in block.channels:
            raise InputError(
                f"{block.device}: no {name} channel; the thesis preset needs an "
                "accelerometer (set 'accel_channel' to one the input has)"
            )
        return np.asarray(block.channels[name], dtype=float).reshape(-1, 3)

    def _append(self, block: SampleBlock) -> None:
        acc = self._channel(block)
        if "gyro" not in block.channels:
            raise InputError(f"{block.device}: no gyro channel; the thesis preset needs one")
        gyr = np.asarray(block.channels["gyro"], dtype=float).reshape(-1, 3)
        acc = _hold_nonfinite(acc, self._last_acc)
        gyr = _hold_nonfinite(gyr, self._last_gyr)
        self._last_acc, self._last_gyr = acc[-1].copy(), gyr[-1].copy()
        seq = np.asarray(block.seq, dtype=np.int64)
        if seq.shape[0]:
            jumps = np.diff(seq)
            lost = int(np.sum(jumps[jumps > 1] - 1))
            if self._last_seq is not None and seq[0] - self._last_seq > 1:
                lost += int(seq[0] - self._last_seq - 1)
            self.lost_samples += lost
            self._last_seq = int(seq[-1])
        k = acc.shape[0]
        # the data gaps (a link down), for the walks only: the thesis's strides go across them
        t = np.asarray(block.t_s, dtype=float)
        times = t if self._t_last is None else np.concatenate([[self._t_last], t])
        for i in np.flatnonzero(np.diff(times) > BRIDGED_GAP_S):
            self._data_gaps.append((float(times[i]), float(times[i + 1])))
        self._t_last = float(t[-1])
        cg = _accumulate(self._cg_last, gyr)
        ca = _accumulate(self._ca_last, acc)
        self._cg_last, self._ca_last = cg[-1].copy(), ca[-1].copy()
        self._reserve(k)
        r0 = self._n - self._b0
        r1 = r0 + k
        self._t[r0:r1] = block.t_s
        self._acc[r0:r1] = acc
        self._gyr[r0:r1] = gyr
        self._amag[r0:r1] = np.sqrt(np.sum(acc * acc, axis=1))
        self._cum_g[r0:r1] = cg
        self._cum_a[r0:r1] = ca
        self._sig[r0:r1] = np.nan
        self._wn[r0:r1] = np.nan
        self._gsum[r0:r1] = np.nan
        self._pos[r0:r1] = np.nan
        self._n += k

    def _trim(self) -> None:
        """Drop buffered samples no stage can need again."""
        need = min(self._nav, self._S) - self._keep
        if self._stance is not None and self._stance.enter_anchor is None:
            need = min(need, self._stance.start)
        if self._run is not None and self._run.start not in self._run_sums:
            need = min(need, self._run.start)
        cut = need - self._b0
        size = self._n - self._b0
        # compact only when it frees a good share of the buffer (amortised, bounded memory)
        if cut <= 0 or cut < max(self._keep, size // 2):
            return
        drop_rows((getattr(self, name) for name in _BUFFERS), cut, size)
        self._b0 += cut

    def _reserve(self, k: int) -> None:
        """Room for ``k`` more rows in every buffer."""
        size = self._n - self._b0
        arrays = {name: getattr(self, name) for name in _BUFFERS}
        grow_rows(arrays, size, size + k)
        for name, arr in arrays.items():
            setattr(self, name, arr)

    # -- step detection -----------------------------------------------------------------------

    def _variance_stage(self) -> None:
        w = self._w
        lo = max(self._S, w)
        hi = self._n - w
        if hi <= lo:
            return
        b0 = self._b0
        sig = moving_variance(self._amag[lo - w - b0 : hi + w - b0], w)
        self._sig[lo - b0 : hi - b0] = sig
        self._S = hi
        self._still_runs(lo, sig)

    def _still_runs(self, lo: int, sig: FloatArray) -> None:
        """Track runs of σ² below the still threshold; schedule baseline actions."""
        still = sig < self._s.still_variance_m2_s4
        n = still.shape[0]
        change = np.flatnonzero(np.diff(still.astype(np.int8))) + 1
        bounds = [0, *change.tolist(), n]
        for a, b in itertools.pairwise(bounds):
            if still[a]:
                if self._run is None:
                    self._run = _Run(start=lo + a, start_s=self._time(lo + a))
                self._run_progress(lo + b)
            elif self._run is not None:
                self._run_end(lo + a)

    def _run_progress(self, upto: int) -> None:
        """The current still run covers σ² indices [start, upto)."""
        run = self._run
        assert run is not None
        trim = self._s.baseline_trim_samples
        k = run.start + trim - 1
        if run.start not in self._run_sums and k < self._n:
            if k < run.start:  # no trim: the sums start at the run's first sample
                k = run.start - 1
            self._run_sums[run.start] = (self._cum_at(self._cum_g, k), self._cum_at(self._cum_a, k))
        if not run.closed_walk and upto - run.start >= self._baseline_n:
            run.closed_walk = True
            self._schedule(run.start + self._baseline_n, 3, "close", (run.start, run.start_s))

    def _cum_at(self, arr: FloatArray, k: int) -> FloatArray:
        if k < 0:
            return np.zeros(3)
        return arr[k - self._b0].copy()

    def _run_end(self, end: int) -> None:
        run = self._run
        assert run is not None
        self._run = None
        sums = self._run_sums.pop(run.start, None)
        if end - run.start < self._baseline_n:
            return
        self._baseline_ends.append(end)
        trim = self._s.baseline_trim_samples
        k_end = end - trim - 1
        payload: dict[str, Any] = {"start": run.start, "end": end}
        if sums is not None and k_end > run.start + trim - 1:
            n = k_end - (run.start + trim - 1)
            g0, a0 = sums
            payload["gyro"] = (self._cum_at(self._cum_g, k_end) - g0) / n
            payload["accel"] = (self._cum_at(self._cum_a, k_end) - a0) / n
        self._schedule(end, 5, "reset", payload)
        self._schedule(end, 4, "end_still", None)

    def _peak_stage(self) -> None:
        b0 = self._b0
        lo, hi = self._Q, self._S - 1  # candidates need σ² at q-1 and q+1
        if hi > lo:
            s = self._sig[lo - 1 - b0 : hi + 1 - b0]
            c = s[1:-1]
            is_peak = (c > s[:-2]) & (c >= s[2:]) & (c > self._s.peak_min_variance_m2_s4)
            for j in np.flatnonzero(is_peak).tolist():
                self._peak(lo + j, float(c[j]))
            self._Q = hi
        pend = self._pending_peak
        if pend is not None and pend[0] + self._mpd <= self._S - 1:
            self._confirm(pend[0])
            self._pending_peak = None

    def _peak(self, q: int, value: float) -> None:
        pend = self._pending_peak
        if pend is not None and q - pend[0] >= self._mpd:
            self._confirm(pend[0])
            pend = self._pending_peak = None
        if pend is None or value > pend[1]:
            self._pending_peak = (q, value)

    def _confirm(self, p: int) -> None:
        prev = self._last_peak
        self._last_peak = p
        if prev is not None:
            ends = self._baseline_ends
            split = any(prev < e <= p for e in ends)
            self._baseline_ends = [e for e in ends if e > p]
            if split:
                self._walk_intervals = []
            else:
                self._walk_intervals.append(p - prev)
                self._mean_distance = sum(self._walk_intervals) / len(self._walk_intervals)
        self._conf_idx.append(p + self._mpd)
        self._conf_mean.append(self._mean_distance)

    def _thresholds(self, d: np.ndarray) -> tuple[FloatArray, FloatArray]:
        """T1, T2 in force for decisions made at indices ``d``."""
        s = self._s
        init = s.initial_mean_peak_distance_samples
        if self._conf_idx:
            k = np.searchsorted(np.asarray(self._conf_idx), d, side="right") - 1
            means = np.where(k >= 0, np.asarray(self._conf_mean)[np.maximum(k, 0)], init)
        else:
            means = np.full(d.shape[0], init)
        slow = means > s.slow_mean_peak_distance_samples
        t1 = np.where(slow, s.t1_slow_m2_s4, s.t1_fast_m2_s4)
        t2 = np.where(slow, s.t2_slow_m2_s4, s.t2_fast_m2_s4)
        if s.cap_t2_at_t1:
            t2 = np.minimum(t2, t1)
        return t1, t2

    def _E_frontier(self) -> int:
        """Samples before this index have all their events decided."""
        return self._E if self._initial_checked else 0

    def _event_stage(self, out: EngineOutput) -> None:
        s, b0, w, look = self._s, self._b0, self._w, self._look
        lo, hi = self._E, self._S - look
        if hi <= lo:
            return
        idx = np.arange(lo, hi)
        t1, t2 = self._thresholds(idx + look)
        sig = self._sig
        if not self._initial_checked:
            self._initial_checked = True
            if s.implicit_initial_stance and sig[w - b0] <= t1[0]:
                self._accept(0, "stance_start")
        prev = sig[lo - 1 - b0 : hi - 1 - b0]
        cur = sig[lo - b0 : hi - b0]
        win1 = np.lib.stride_tricks.sliding_window_view(
            sig[lo - b0 : hi + self._la1 - b0], self._la1 + 1
        )
        win2 = np.lib.stride_tricks.sliding_window_view(
            sig[lo - b0 : hi + self._la2 - b0], self._la2 + 1
        )
        start_c = ((prev > t1) & (cur <= t1) & np.all(win1 <= t1[:, None], axis=1)) & np.any(
            win2 < t2[:, None], axis=1
        )
        end_c = (prev <= t1) & (cur > t1) & np.any(win1 >= t2[:, None], axis=1)
        for j in np.flatnonzero(start_c | end_c).tolist():
            e = lo + j
            if start_c[j]:
                if self._last_kind != "stance_start" and (
                    self._last_end is None or e - self._last_end > self._gap
                ):
                    self._accept(e, "stance_start")
            elif self._last_kind == "stance_start" and (
                self._last_start is None or e - self._last_start > self._gap
            ):
                self._accept(e, "stance_end")
        self._E = hi
        # confirmations older than the last one in force at the frontier are no longer needed
        k = int(np.searchsorted(np.asarray(self._conf_idx), hi + look, side="right")) - 1
        if k > 0:
            del self._conf_idx[:k]
            del self._conf_mean[:k]
        t = self._t[lo - b0 : hi - b0].copy()
        out.diagnostics["steps/variance"] = (t, cur.copy())
        out.diagnostics["steps/threshold_t1"] = (t.copy(), t1)
        out.diagnostics["steps/threshold_t2"] = (t.copy(), t2)

    def _accept(self, e: int, kind: str) -> None:
        self._last_kind = kind
        if kind == "stance_start":
            self._last_start = e
            self._schedule(e, 2, "start", None)
        else:
            self._last_end = e
            self._schedule(e, 1, "end", None)

    def _schedule(self, index: int, priority: int, kind: str, payload: Any) -> None:
        heapq.heappush(self._actions, (index, priority, next(self._seq), kind, payload))

    # -- navigation ---------------------------------------------------------------------------

    def _navigate(self, frontier: int, out: EngineOutput) -> None:
        """Integrate samples [nav, frontier) and run the discrete actions due in that range."""
        while True:
            nxt = self._actions[0][0] if self._actions else frontier
            anchor_first = self._anchor_due is not None and self._anchor_due <= nxt
            if anchor_first:
                assert self._anchor_due is not None
                nxt = self._anchor_due
            nxt = max(min(nxt, frontier), self._nav)
            if nxt > self._nav:
                self._segment(self._nav, nxt, out)
                self._nav = nxt
            if nxt >= frontier:
                return
            if anchor_first:
                self._finalize_enter_anchor(nxt, out)
                continue
            _, _, _, kind, payload = heapq.heappop(self._actions)
            self._act(nxt, kind, payload, out)

    def _segment(self, a: int, b: int, out: EngineOutput) -> None:
        """Samples [a, b): one stance/swing state, one bias and attitude regime."""
        b0 = self._b0
        ts = self.ts
        gyr = self._gyr[a - b0 : b - b0] - self._bias[None, :]
        self._wn[a - b0 : b - b0] = np.sqrt(np.sum(gyr * gyr, axis=1))
        if self._quat_mode:
            quat_all = _integrate_quat(self._q, gyr * (_DEG * ts))
            self._q = quat_all[-1].copy()
        else:
            ang = _accumulate(self._ang, gyr * (_DEG * ts))
            self._ang = ang[-1].copy()
        n = b - a
        if self._in_stance:
            vel = np.zeros((n, 3))
            pos = np.repeat(self._p[None, :], n, axis=0)
            speed = np.zeros(n)
        else:
            r = _quat_to_rot(quat_all) if self._quat_mode else _rotations(ang)
            acc_n = np.einsum("nij,nj->ni", r, self._acc[a - b0 : b - b0])
            acc_n[:, 2] -= self._gravity
            vel = _accumulate(self._vel, acc_n * ts)
            pos = _accumulate(self._p, vel * ts)
            speed = np.sqrt(vel[:, 0] ** 2 + vel[:, 1] ** 2)
        self._vel = vel[-1].copy()
        self._p = pos[-1].copy()
        self._pos[a - b0 : b - b0] = pos
        g = _accumulate(self._gcarry, speed[:, None])
        self._gcarry = g[-1].copy()
        self._gsum[a - b0 : b - b0] = g[:, 0]
        k = self._s.pose_interval_samples
        first = a + (-a) % k
        if first < b:
            sel = np.arange(first - a, n, k)
            quats = quat_all[sel] if self._quat_mode else euler_zyx_to_quat(ang[sel])
            tt = self._t[a - b0 : b - b0][sel]
            dev = self.info.device
            for j, i in enumerate(sel.tolist()):
                q, p, v = quats[j], pos[i], vel[i]
                out.poses.append(
                    Pose(
                        device=dev,
                        t_s=float(tt[j]),
                        quat_wxyz=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
                        position_m=(float(p[0]), float(p[1]), float(p[2])),
                        velocity_mps=(float(v[0]), float(v[1]), float(v[2])),
                    )
                )

    def _act(self, i: int, kind: str, payload: Any, out: EngineOutput) -> None:
        if kind == "end":
            self._stance_end(i, out)
        elif kind == "start":
            self._stance_start(i, out)
        elif kind == "close":
            run_start, start_s = payload
            self._close_walk(run_start, start_s, i, out)
        elif kind == "end_still":
            self._splitter.end_still()
        elif kind == "reset":
            self._reset(payload)

    def _event(self, kind: GaitEventKind, i: int, out: EngineOutput) -> None:
        out.events.append(
            GaitEvent(device=self.info.device, kind=kind, t_s=self._time(i), sample=i)
        )

    def _time(self, i: int) -> float:
        r = i - self._b0
        if not 0 <= r < self._n - self._b0:
            # a negative row would read another row (or one never written) without a sound
            raise RuntimeError(f"thesis preset: sample {i} is no longer buffered")
        return float(self._t[r])

    def _stance_start(self, i: int, out: EngineOutput) -> None:
        speed, count = math.nan, 0
        if self._swing_start is not None and i > self._swing_start:
            count = i - self._swing_start
            speed = float(self._gcarry[0] - self._swing_g0) / count
        self._in_stance = True
        self._vel = np.zeros(3)
        p = (float(self._p[0]), float(self._p[1]), float(self._p[2]))
        self._stance = _Stance(
            start=i, start_s=self._time(i), pos=p, swing_speed=speed, swing_samples=count
        )
        m = self._s.midstance_search_samples
        self._anchor_due = i + m
        self._event("stance_start", i, out)

    def _argmin_wn(self, a: int, b: int) -> int:
        seg = self._wn[a - self._b0 : b - self._b0]
        return a + int(np.argmin(seg))

    def _finalize_enter_anchor(self, i: int, out: EngineOutput) -> None:
        st = self._stance
        self._anchor_due = None
        if st is None or st.enter_anchor is not None or i <= st.start:
            return
        m = self._argmin_wn(st.start, i)
        st.enter_anchor = m
        self._event("mid_stance", m, out)
        if self._prev_leave is not None:
            self._emit_stride(self._prev_leave, m, st, out)
        elif not self.trajectory:
            self.trajectory.append((self._time(m), st.pos[0], st.pos[1]))

    def _stance_end(self, i: int, out: EngineOutput) -> None:
        st = self._stance
        if st is not None and self._in_stance:
            if st.enter_anchor is None:
                self._finalize_enter_anchor(i, out)
            lo = max(st.start, i - self._s.midstance_search_samples)
            leave = self._argmin_wn(lo, i) if i > st.start else st.start
            st.leave_anchor = leave
            if leave != st.enter_anchor:
                self._event("mid_stance", leave, out)
            st.end = i
            self._prev_leave = (leave, self._time(leave), st.pos)
            self._add_stance_phase(st.start_s, i, out)
            if not self.trajectory:
                self.trajectory.append((self._time(leave), st.pos[0], st.pos[1]))
        self._in_stance = False
        self._swing_start = i
        self._swing_g0 = float(self._gcarry[0])
        self._stance = None
        self._anchor_due = None
        self._event("stance_end", i, out)

    def _add_stance_phase(self, start_s: float, end: int, out: EngineOutput) -> None:
        ph = StancePhase(start_s=start_s, end_s=self._time(end))
        self.stance_phases.append(ph)
        out.stance_phases.append(ph)

    def _emit_stride(
        self,
        prev: tuple[int, float, tuple[float, float, float]],
        anchor: int,
        st: _Stance,
        out: EngineOutput,
    ) -> None:
        _, t0, p_pos = prev
        dx, dy = st.pos[0] - p_pos[0], st.pos[1] - p_pos[1]
        length = math.hypot(dx, dy)
        t1 = self._time(anchor)
        duration = t1 - t0
        if self._s.velocity_definition == "stride":
            velocity = length / duration if duration > 0 else math.nan
        else:
            velocity = st.swing_speed
        stride = Stride(
            device=self.info.device,
            index=len(self.strides),
            walk=0,
            start_s=t0,
            end_s=t1,
            length_m=length,
            velocity_mps=velocity,
            heading_deg=math.degrees(math.atan2(dy, dx)),
            position_xy_m=(st.pos[0], st.pos[1]),
        )
        # a link gap the stride spans, over which a session label began or ended: the walk
        # before it ended unseen (WalkSplitter.restart), as in the default preset
        while self._data_gaps and self._data_gaps[0][1] <= t1:
            gap = self._data_gaps.pop(0)
            if gap[0] >= t0 - 1e-9:
                walk = self._splitter.gap(*gap)
                if walk is not None:
                    out.walks.append(self._seed_walk(walk))
        if not self._splitter.pending_strides:
            self._walk_start_xy = (p_pos[0], p_pos[1])
        stride = self._splitter.add_stride(stride, start_xy_m=(p_pos[0], p_pos[1]))
        self._stride_stance_start[stride.index] = st.start
        self.strides.append(stride)
        out.strides.append(stride)
        if not self.trajectory:
            self.trajectory.append((t0, p_pos[0], p_pos[1]))
        self.trajectory.append((t1, st.pos[0], st.pos[1]))

    def _close_walk(self, run_start: int, start_s: float, i: int, out: EngineOutput) -> None:
        now_s = start_s + max(self._s.baseline_min_s, (i - run_start) / self.fs)
        walk = self._splitter.still(start_s, now_s)
        if walk is not None:
            out.walks.append(self._seed_walk(walk))

    def _seed_walk(self, walk: Walk) -> Walk:
        strides = [s for s in self.strides if s.walk == walk.index]
        w = self._seed_frequency(walk, strides)
        self.walks.append(w)
        for s in strides:
            self._stride_stance_start.pop(s.index, None)
        return w

    def _seed_frequency(self, walk: Walk, strides: list[Stride]) -> Walk:
        """The walk with the thesis's step frequency (eqs. 3.21–3.24) from its stance starts."""
        starts = [self._stride_stance_start[s.index] for s in strides]
        ppm = step_frequency_ppm(starts, self.fs)
        duration = 120.0 / ppm if ppm > 0 else math.nan
        return replace(walk, step_frequency_ppm=ppm, stride_duration_s=duration)

    def _reset(self, payload: dict[str, Any]) -> None:
        """A standing baseline ended: new gyro bias, roll and pitch from gravity, gravity."""
        s = self._s
        if "gyro" not in payload:
            return
        n = payload["end"] - payload["start"]
        if self._quat_mode:
            self._ang = np.array([0.0, 0.0, _quat_yaw(self._q)])
        if s.gyro_bias_from_baseline:
            new_bias = np.asarray(payload["gyro"], dtype=float)
            # the yaw integrated over the baseline with the old bias, corrected to the new one
            self._ang[2] += n * (self._bias[2] - new_bias[2]) * _DEG * self.ts
            self._bias = new_bias
        acc = np.asarray(payload["accel"], dtype=float)
        norm = float(np.linalg.norm(acc))
        if s.gravity_mps2 == 0 and norm > 0:
            self._gravity = norm
        if s.level_from_gravity and norm > 0:
            self._ang[0] = math.atan2(acc[1], acc[2])
            self._ang[1] = math.atan2(-acc[0], math.hypot(acc[1], acc[2]))
        if self._quat_mode:
            if not s.level_from_gravity:  # keep roll and pitch, apply the yaw correction only
                dyaw = self._ang[2] - _quat_yaw(self._q)
                c, sz = math.cos(dyaw / 2), math.sin(dyaw / 2)
                w, x, y, z = (float(v) for v in self._q)
                # a rotation about the navigation z axis: turn ⊗ q
                self._q = np.array([c * w - sz * z, c * x - sz * y, c * y + sz * x, c * z + sz * w])
            else:
                self._q = euler_zyx_to_quat(self._ang[None, :])[0]
