"""Sensor calibration as in the seed's chapter 2, after Ferraris et al. 1995 (the method behind
Shimmer's "9DoF Calibration" tool): six-position accelerometer calibration and gyroscope
sensitivity from a 360° turn about each axis, with a stillness check that refuses a unit that
moves. Pure numpy.

Everything here works on *calibrated* samples, as the pipeline has them (m/s², deg/s, computed
with the calibration in force), and finds the linear correction ``c = A·t + d`` between the
values seen ``c`` and the true ones ``t``. :meth:`Correction.apply_to` folds that correction
into the calibration in force — offset b (raw counts), sensitivity K and alignment R of
Shimmer's model ``c = R⁻¹·K⁻¹·(u − b)`` — giving the unit's new calibration: with M₀ = K₀·R₀,
the new M = M₀·A is split into K (row norms) and R (unit rows), and b = b₀ + M₀·d.

Accelerometer (:class:`SixPositionCalibration`): the unit is laid on each of its six faces in
turn (+x, −x, +y, −y, +z, −z up). A face is taken automatically once the unit has been still on
it for ``hold_s``: its mean is m±ⱼ. Then (Ferraris, eqs. for the six-position test)
d = mean of the six, A's column j = (m₊ⱼ − m₋ⱼ) / 2g. That is also the least-squares fit of the
six faces; the residual of each face is |A⁻¹(m − d) ∓ g·eⱼ|, shown as the fit's quality.

Gyroscope (:class:`GyroTurnCalibration`): with the unit still, the offset d is the mean rate;
then one full turn (360°) about each axis, e.g. turning the unit on a table against a ruler.
The integrated rate over a turn about axis j is A·(±360°·eⱼ), so A's column j is
∫(c − d)dt / ±360°. A turn is taken when it ends still and its dominant axis turned by 270–450°
(with the calibration in force); anything else is refused with the reason.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from shimmerlive.errors import InputError
from shimmerlive.records import FloatArray

__all__ = [
    "FACES",
    "Correction",
    "FaceCapture",
    "GyroTurnCalibration",
    "SixPositionCalibration",
    "StillLimits",
    "Stillness",
    "TurnCapture",
    "check_still",
    "six_position_fit",
    "turn_fit",
]

GRAVITY_MPS2 = 9.81  # as Shimmer's calibration tool and the simulator use
FACES = ("+x", "-x", "+y", "-y", "+z", "-z")


@dataclass(frozen=True, slots=True)
class StillLimits:
    """When a stretch of samples counts as still: every gyro axis' standard deviation below
    ``gyro_std_dps``, every accelerometer axis' below ``accel_std_mps2``, and at least
    ``min_duration_s`` long."""

    gyro_std_dps: float = 1.0
    accel_std_mps2: float = 0.1
    min_duration_s: float = 1.0


@dataclass(frozen=True, slots=True)
class Stillness:
    """The still check of one stretch: its means and spreads, and whether it passed (else
    ``reason`` says which test failed and what to do)."""

    still: bool
    reason: str
    samples: int
    duration_s: float
    accel_mean: tuple[float, float, float]
    gyro_mean_dps: tuple[float, float, float]
    accel_std_mps2: float
    gyro_std_dps: float


def _triple(v: npt.ArrayLike) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=np.float64).reshape(3)
    return (float(a[0]), float(a[1]), float(a[2]))


def check_still(
    t_s: npt.ArrayLike,
    accel: npt.ArrayLike | None,
    gyro_dps: npt.ArrayLike | None,
    limits: StillLimits | None = None,
) -> Stillness:
    """Whether the unit was still over these samples (either sensor may be ``None``)."""
    lim = limits or StillLimits()
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    n = t.shape[0]
    duration = float(t[-1] - t[0]) if n > 1 else 0.0
    acc = None if accel is None else np.asarray(accel, dtype=np.float64).reshape(n, 3)
    gyr = None if gyro_dps is None else np.asarray(gyro_dps, dtype=np.float64).reshape(n, 3)
    reasons = []
    if n < 2 or duration < lim.min_duration_s:
        reasons.append(f"only {duration:.1f} s of samples (need {lim.min_duration_s:g} s)")
    a_std = float(acc.std(axis=0).max()) if acc is not None and n else 0.0
    g_std = float(gyr.std(axis=0).max()) if gyr is not None and n else 0.0
    if g_std > lim.gyro_std_dps:
        reasons.append(f"gyro varies by {g_std:.2f} deg/s (limit {lim.gyro_std_dps:g})")
    if a_std > lim.accel_std_mps2:
        reasons.append(f"accelerometer varies by {a_std:.2f} m/s² (limit {lim.accel_std_mps2:g})")
    reason = "; ".join(reasons)
    if g_std > lim.gyro_std_dps or a_std > lim.accel_std_mps2:
        reason += ": the unit moved; put it down and keep it still"
    return Stillness(
        still=not reasons,
        reason=reason,
        samples=n,
        duration_s=duration,
        accel_mean=_triple(acc.mean(axis=0)) if acc is not None and n else (0.0, 0.0, 0.0),
        gyro_mean_dps=_triple(gyr.mean(axis=0)) if gyr is not None and n else (0.0, 0.0, 0.0),
        accel_std_mps2=a_std,
        gyro_std_dps=g_std,
    )


@dataclass(frozen=True, eq=False)
class Correction:
    """The linear error ``c = matrix·t + offset`` of one sensor under the calibration in
    force, with the fit's residual (same unit as the sensor: m/s² or deg)."""

    matrix: FloatArray
    offset: FloatArray
    residual_rms: float = 0.0
    residual_max: float = 0.0
    residuals: Mapping[str, float] = field(default_factory=dict)

    def correct(self, values: npt.ArrayLike) -> FloatArray:
        """Values seen under the calibration in force → corrected values, (N, 3)."""
        c = np.asarray(values, dtype=np.float64)
        out = np.asarray(np.linalg.solve(self.matrix, (c - self.offset).T).T, dtype=np.float64)
        return out

    def apply_to(
        self, offset: npt.ArrayLike, sensitivity: npt.ArrayLike, alignment: npt.ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The new (offset b, sensitivity K, alignment R) of Shimmer's model from the ones in
        force, so that R⁻¹K⁻¹(u − b) gives the true values."""
        b0 = np.asarray(offset, dtype=np.float64).reshape(3)
        m0 = np.diag(np.asarray(sensitivity, dtype=np.float64).reshape(3)) @ np.asarray(
            alignment, dtype=np.float64
        ).reshape(3, 3)
        m = m0 @ self.matrix
        k = np.linalg.norm(m, axis=1)
        return b0 + m0 @ self.offset, k, m / k[:, None]


def _face_of(mean: FloatArray, min_fraction: float) -> str | None:
    """``"+x"`` … ``"-z"``: the axis pointing up (along +g as an accelerometer sees it), when
    it carries at least ``min_fraction`` of |mean|."""
    norm = float(np.linalg.norm(mean))
    if norm == 0.0:
        return None
    j = int(np.argmax(np.abs(mean)))
    if abs(float(mean[j])) < min_fraction * norm:
        return None
    return ("+" if mean[j] > 0 else "-") + "xyz"[j]


def six_position_fit(
    faces: Mapping[str, npt.ArrayLike], *, gravity_mps2: float = GRAVITY_MPS2
) -> Correction:
    """The accelerometer's correction from the mean of each of the six faces (m/s², under the
    calibration in force), keyed ``"+x"`` … ``"-z"`` (the axis pointing up)."""
    missing = [f for f in FACES if f not in faces]
    if missing:
        raise InputError(
            f"six-position calibration needs all six faces; missing {', '.join(missing)}"
        )
    m = {f: np.asarray(faces[f], dtype=np.float64).reshape(3) for f in FACES}
    d: FloatArray = np.mean([m[f] for f in FACES], axis=0)
    a = np.column_stack([(m["+" + ax] - m["-" + ax]) / (2.0 * gravity_mps2) for ax in "xyz"])
    if abs(np.linalg.det(a)) < 1e-6:
        raise InputError(
            "six-position calibration: the faces are not independent; lay the unit on each "
            "face in turn"
        )
    corr = Correction(a, d)
    residuals = {}
    for f in FACES:
        ideal = np.zeros(3)
        ideal["xyz".index(f[1])] = gravity_mps2 if f[0] == "+" else -gravity_mps2
        residuals[f] = float(np.linalg.norm(corr.correct(m[f][None, :])[0] - ideal))
    values = np.array(list(residuals.values()))
    return Correction(
        a,
        d,
        residual_rms=float(np.sqrt(np.mean(values**2))),
        residual_max=float(values.max()),
        residuals=residuals,
    )


def turn_fit(offset_dps: npt.ArrayLike, turns: Mapping[str, npt.ArrayLike]) -> Correction:
    """The gyroscope's correction from its still offset and the integrated rate (deg, offset
    removed) of one full turn about each axis, keyed ``"x"``, ``"y"``, ``"z"``; a turn's sign
    follows its dominant component (either direction of turning works)."""
    missing = [ax for ax in "xyz" if ax not in turns]
    if missing:
        raise InputError(f"gyro calibration needs a 360° turn about each axis; missing {missing}")
    cols = []
    for ax in "xyz":
        v = np.asarray(turns[ax], dtype=np.float64).reshape(3)
        sign = 1.0 if v["xyz".index(ax)] >= 0 else -1.0
        cols.append(v / (sign * 360.0))
    a = np.column_stack(cols)
    if abs(np.linalg.det(a)) < 1e-6:
        raise InputError("gyro calibration: the turns are not about three different axes")
    d = np.asarray(offset_dps, dtype=np.float64).reshape(3)
    return Correction(a, d)


# --- guided, incremental ----------------------------------------------------------------------


class _Window:
    """The last ``span_s`` of (t, accel, gyro) samples."""

    def __init__(self, span_s: float) -> None:
        self.span_s = span_s
        self.t = np.zeros(0)
        self.acc = np.zeros((0, 3))
        self.gyr = np.zeros((0, 3))

    def add(self, t: FloatArray, acc: FloatArray, gyr: FloatArray) -> None:
        self.t = np.concatenate([self.t, t])
        self.acc = np.concatenate([self.acc, acc])
        self.gyr = np.concatenate([self.gyr, gyr])
        if self.t.size:
            keep = self.t >= self.t[-1] - self.span_s
            self.t, self.acc, self.gyr = self.t[keep], self.acc[keep], self.gyr[keep]

    def full(self) -> bool:
        return self.t.size > 1 and self.t[-1] - self.t[0] >= self.span_s * 0.98


def _as_block(
    t_s: npt.ArrayLike, accel: npt.ArrayLike, gyro_dps: npt.ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    n = t.shape[0]
    return (
        t,
        np.asarray(accel, dtype=np.float64).reshape(n, 3),
        np.asarray(gyro_dps, dtype=np.float64).reshape(n, 3),
    )


@dataclass(frozen=True, slots=True)
class FaceCapture:
    """One face of the six-position calibration: the mean over the still stretch."""

    face: str
    start_s: float
    end_s: float
    mean: tuple[float, float, float]
    accel_std_mps2: float


class SixPositionCalibration:
    """Guided six-position accelerometer calibration, fed with samples as they arrive.

    Feed :meth:`add` with sensor time, accelerometer (m/s²) and gyro (deg/s) samples under the
    calibration in force. Each time the unit has been still for ``hold_s`` on a face not yet
    taken (one axis within about 25° of vertical), that face is taken; :attr:`prompt` says what
    to do next and :meth:`result` gives the :class:`Correction` once all six are in.
    """

    def __init__(
        self,
        *,
        hold_s: float = 2.0,
        limits: StillLimits | None = None,
        min_axis_fraction: float = 0.9,
        gravity_mps2: float = GRAVITY_MPS2,
    ) -> None:
        self.hold_s = hold_s
        self.limits = limits or StillLimits(min_duration_s=hold_s * 0.98)
        self.min_axis_fraction = min_axis_fraction
        self.gravity_mps2 = gravity_mps2
        self.faces: dict[str, FaceCapture] = {}
        self.last: Stillness | None = None
        self.note = ""
        self._window = _Window(hold_s)
        self._moved_since_capture = True

    @property
    def missing(self) -> list[str]:
        return [f for f in FACES if f not in self.faces]

    @property
    def complete(self) -> bool:
        return not self.missing

    @property
    def prompt(self) -> str:
        """What the operator should do now."""
        if self.complete:
            return "all six faces taken"
        nxt = self.missing[0]
        done = f"{len(self.faces)}/6 faces taken. " if self.faces else ""
        extra = f" ({self.note})" if self.note else ""
        return f"{done}Lay the unit with {nxt} pointing up and keep it still{extra}"

    def add(
        self, t_s: npt.ArrayLike, accel: npt.ArrayLike, gyro_dps: npt.ArrayLike
    ) -> FaceCapture | None:
        """Feed samples; returns the face taken by these samples, if one was."""
        t, acc, gyr = _as_block(t_s, accel, gyro_dps)
        taken = None
        # feed in pieces of at most a tenth of the hold time, so a face is seen as soon as the
        # unit has been still long enough, whatever the block size
        step = max(1, int(np.searchsorted(t, t[0] + self.hold_s / 10.0))) if t.size else 1
        for i in range(0, t.shape[0], step):
            self._window.add(t[i : i + step], acc[i : i + step], gyr[i : i + step])
            got = self._look()
            taken = got or taken
        return taken

    def _look(self) -> FaceCapture | None:
        w = self._window
        if not w.full():
            return None
        st = check_still(w.t, w.acc, w.gyr, self.limits)
        self.last = st
        if not st.still:
            self._moved_since_capture = True
            return None
        if not self._moved_since_capture:
            return None
        mean = np.asarray(st.accel_mean)
        face = _face_of(mean, self.min_axis_fraction)
        if face is None:
            self.note = "the unit is tilted: lay it flat on one face"
            return None
        if face in self.faces:
            self.note = f"{face} is taken already"
            return None
        self.note = ""
        cap = FaceCapture(face, float(w.t[0]), float(w.t[-1]), st.accel_mean, st.accel_std_mps2)
        self.faces[face] = cap
        self._moved_since_capture = False
        return cap

    def result(self) -> Correction:
        """The correction from the six faces (raises with the missing faces before that)."""
        return six_position_fit(
            {f: c.mean for f, c in self.faces.items()}, gravity_mps2=self.gravity_mps2
        )


@dataclass(frozen=True, slots=True)
class TurnCapture:
    """One turn of the gyro calibration: the axis, its span and the integrated rate (deg,
    offset removed, under the calibration in force)."""

    axis: str
    start_s: float
    end_s: float
    angle_deg: tuple[float, float, float]


class GyroTurnCalibration:
    """Guided gyroscope calibration: the still offset, then one 360° turn about each axis.

    Feed :meth:`add` with sensor time, accelerometer and gyro samples. While the unit is still
    the offset is measured (the mean rate of the last still ``hold_s``); when it moves, the rate
    minus that offset is integrated until it is still again. A turn whose dominant axis turned
    by 270–450° is taken for that axis; other motions are refused (:attr:`note` says why).
    """

    def __init__(
        self,
        *,
        hold_s: float = 2.0,
        limits: StillLimits | None = None,
        motion_dps: float = 10.0,
    ) -> None:
        self.hold_s = hold_s
        self.limits = limits or StillLimits(min_duration_s=hold_s * 0.98)
        self.motion_dps = motion_dps
        self.turns: dict[str, TurnCapture] = {}
        self.offsets: list[FloatArray] = []
        self.note = ""
        self._window = _Window(hold_s)
        self._offset: FloatArray | None = None
        self._turning = False
        self._angle = np.zeros(3)
        self._turn_start = 0.0
        self._last_t: float | None = None
        self._last_rate = np.zeros(3)

    @property
    def missing(self) -> list[str]:
        return [ax for ax in "xyz" if ax not in self.turns]

    @property
    def complete(self) -> bool:
        return not self.missing and bool(self.offsets)

    @property
    def offset_dps(self) -> FloatArray | None:
        return None if not self.offsets else np.mean(self.offsets, axis=0)

    @property
    def prompt(self) -> str:
        if self.complete:
            return "offset and three turns taken"
        extra = f" ({self.note})" if self.note else ""
        if self._offset is None:
            return f"Keep the unit still to measure the gyro offset{extra}"
        if self._turning:
            return f"Turning… stop and keep still after one full turn{extra}"
        return (
            f"Turn the unit one full turn (360°) about its {self.missing[0]} axis, "
            f"then keep it still{extra}"
        )

    def add(
        self, t_s: npt.ArrayLike, accel: npt.ArrayLike, gyro_dps: npt.ArrayLike
    ) -> TurnCapture | None:
        """Feed samples; returns the turn these samples completed, if one was taken."""
        t, acc, gyr = _as_block(t_s, accel, gyro_dps)
        taken = None
        for i in range(t.shape[0]):
            got = self._sample(float(t[i]), acc[i], gyr[i])
            taken = got or taken
        return taken

    def _sample(self, t: float, acc: FloatArray, rate: FloatArray) -> TurnCapture | None:
        w = self._window
        w.add(np.array([t]), acc[None, :], rate[None, :])
        if self._turning and self._last_t is not None and self._offset is not None:
            dt = t - self._last_t
            self._angle += 0.5 * (rate + self._last_rate - 2.0 * self._offset) * dt
        self._last_t, self._last_rate = t, rate
        taken = None
        if not self._turning:
            if self._offset is not None and np.max(np.abs(rate - self._offset)) > self.motion_dps:
                self._turning = True
                self._turn_start = t
                # the offset from the still part only: the last quarter of the window may hold
                # the start of the turn, below the motion threshold
                before = w.t <= t - self.hold_s / 4.0
                if before.sum() > 1:
                    self._offset = w.gyr[before].mean(axis=0)
                # the turn began before the rate crossed the threshold: integrate the whole
                # window (its still part adds only noise)
                self._angle = np.asarray(np.trapezoid(w.gyr - self._offset, w.t, axis=0))
            elif w.full():
                st = check_still(w.t, w.acc, w.gyr, self.limits)
                if st.still:
                    self._offset = np.asarray(st.gyro_mean_dps)
        elif w.full():
            st = check_still(w.t, w.acc, w.gyr, self.limits)
            if st.still:
                taken = self._end_turn(float(w.t[0]))
                self._offset = np.asarray(st.gyro_mean_dps)
        return taken

    def _end_turn(self, end_s: float) -> TurnCapture | None:
        self._turning = False
        assert self._offset is not None
        angle = self._angle.copy()
        j = int(np.argmax(np.abs(angle)))
        ax = "xyz"[j]
        turned = abs(float(angle[j]))
        if not 270.0 <= turned <= 450.0:
            self.note = (
                f"the last motion turned {turned:.0f}° about {ax}: make exactly one full turn"
            )
            return None
        if ax in self.turns:
            self.note = f"the {ax} axis is taken already"
            return None
        self.note = ""
        self.offsets.append(self._offset.copy())
        cap = TurnCapture(ax, self._turn_start, end_s, _triple(angle))
        self.turns[ax] = cap
        return cap

    def result(self) -> Correction:
        offset = self.offset_dps
        if offset is None:
            raise InputError("gyro calibration: no still offset measured; keep the unit still")
        return turn_fit(offset, {ax: c.angle_deg for ax, c in self.turns.items()})
