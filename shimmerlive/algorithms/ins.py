"""Closed-loop error-state Kalman filter for a foot- or ankle-mounted IMU (ZUPT-aided INS).

Navigation frame: ENU, z up, gravity ``(0, 0, -g)``. Nominal state: position ``p``, velocity
``v``, attitude ``q`` (unit quaternion w, x, y, z, sensor to navigation), accelerometer bias
``b_a`` (m/s²) and gyro bias ``b_g`` (rad/s). Error state (15): ``δp, δv, δθ, δb_a, δb_g`` with
the attitude error in the navigation frame, ``R = exp([δθ]×) R̂`` (Solà 2017, global error).

The filter runs *segment by segment*: between two update instants (one per stance phase while
walking, a few per second while standing) the nominal state is integrated sample by sample
(trapezoidal, quaternion exponential map) and the error transition over the whole segment is
built in closed form from cumulative sums, because the error dynamics are a nilpotent chain
(``b_g → δθ → δv → δp``, ``b_a → δv``)::

    δθ_t = δθ_0 − G_t δb_g                         G_t = Σ_{k<t} dt_k R_k
    δv_t = δv_0 − S_t δθ_0 + M_t δb_g − G_t δb_a   S_t = Σ dt_k [f_k]×,  M_t = Σ dt_k [f_k]× G_k
    δp_t = δp_0 + τ_t δv_0 − U_t δθ_0 + N_t δb_g − H_t δb_a
                                                   U_t = Σ dt_k S_k, N_t = Σ dt_k M_k,
                                                   H_t = Σ dt_k G_k, τ_t = Σ dt_k

with ``f_k = R_k (a_k − b_a)`` the specific force in the navigation frame. Process noise (white
accelerometer and gyro noise, bias random walks) is accumulated in closed form too. At the end
of a segment the measurements of the stance are applied at once (zero velocity, gravity
direction, zero angular rate when still, level walking, heading-drift reduction), the error is
injected into the nominal state (closed loop) and the covariance reset accordingly. The
positions inside the finished segment are then refined by fixed-interval smoothing over the
segment (Rauch–Tung–Striebel, in its conditioning form ``δx_t = C(t, u) P_u⁻ ⁻¹ δx̂_u``).

Pure numpy; called on the processing thread.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from shimmerlive.algorithms.common import STANDARD_GRAVITY_MPS2
from shimmerlive.records import FloatArray

__all__ = [
    "Ins",
    "InsNoise",
    "SegmentResult",
    "StanceMeasurement",
    "quat_from_gravity",
    "quat_to_matrix",
    "rotation_increments",
    "same_rotation_path",
    "yaw_between",
]

G = STANDARD_GRAVITY_MPS2
_gesv: Any
try:  # the gufunc behind np.linalg.solve, without its Python wrapper (see _solve)
    from numpy.linalg import _umath_linalg

    _gesv = _umath_linalg.solve
except (ImportError, AttributeError):  # a numpy without it: the public function
    _gesv = None
_I3 = np.eye(3)
_I15 = np.eye(15)


def _diag(*blocks: tuple[int, int]) -> npt.NDArray[np.intp]:
    """Flat indices into a 15 × 15 matrix of the diagonals of the 3 × 3 blocks at (row, col)."""
    return np.array([(r + i) * 15 + c + i for r, c in blocks for i in range(3)])


#: the diagonals of Q's isotropic 3 × 3 blocks, in order: pp, pv and vp, θθ, b_a, b_g
_DIAG_Q = _diag((0, 0), (0, 3), (3, 0), (6, 6), (9, 9), (12, 12))
#: the series of cos(θ/2) and sin(θ/2)/θ in θ²: c0 − θ² (c1 − θ² c2), one row each
_HALF_ANGLE = (
    np.array([[1.0], [0.5]]),
    np.array([[0.125], [0.020833333333333332]]),
    np.array([[0.0026041666666666665], [0.00026041666666666666]]),
)


def _skew3(x: float, y: float, z: float) -> FloatArray:
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _rot3(q: tuple[float, float, float, float]) -> FloatArray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def skew(v: FloatArray) -> FloatArray:
    """``[v]×`` for one vector (3,) or many (n, 3) → (n, 3, 3)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


#: quaternion batches at least this long go through scipy's Rotation (measured: 1.3 against
#: 16 ms for 36 000 samples); shorter ones, such as the ~100 samples of one stride, are faster by
#: hand (67 against 125 µs per stride inside the filter)
SCIPY_BATCH = 1000
#: row by row, the index into (2w v, −2w v, w² − v·v) that each element of R adds
_ROT_TAKE = np.array([6, 5, 1, 2, 6, 3, 4, 0, 6])
#: row and column of each element of R, row by row
_ROT_I, _ROT_J = np.array([0, 0, 0, 1, 1, 1, 2, 2, 2]), np.array([0, 1, 2, 0, 1, 2, 0, 1, 2])


def quat_to_matrix(q: FloatArray) -> FloatArray:
    """Rotation matrices (…, 3, 3) of unit quaternions (…, 4) in w, x, y, z order.

    ``R = (w² − v·v) I + 2 v vᵀ + 2 w [v]×``; batches of :data:`SCIPY_BATCH` or more by
    :class:`scipy.spatial.transform.Rotation`. By hand each element is one product and one
    addition (``x − y`` equals ``x + (−y)`` exactly), computed component by component over the
    batch (contiguous rows: fewer, longer loops).
    """
    q = np.asarray(q, dtype=float)
    if q.ndim > 1 and q.size >= 4 * SCIPY_BATCH:
        from scipy.spatial.transform import Rotation  # imported when first needed: 0.5 s

        flat = q.reshape(-1, 4)
        big: FloatArray = Rotation.from_quat(flat, scalar_first=True).as_matrix()
        return big.reshape(*q.shape[:-1], 3, 3)
    return _rows_to_matrix(q.reshape(-1, 4).T.copy()).reshape(*q.shape[:-1], 3, 3)


def _rows_to_matrix(rows: FloatArray) -> FloatArray:
    """:func:`quat_to_matrix` by hand of the quaternions as rows (4, N): w, x, y, z → (N, 3, 3)."""
    w, v = rows[0], rows[1:]
    out = v[_ROT_I] * v[_ROT_J]  # (9, N): v_i v_j
    # what each element adds to 2 v vᵀ: (2w v, −2w v, w² − v·v); v·v from the diagonal of v vᵀ
    add = np.empty((7, rows.shape[1]))
    np.subtract(w * w, (out[0] + out[4]) + out[8], out=add[6])  # as numpy sums 3 values
    out *= 2.0
    np.multiply(2.0 * w, v, out=add[0:3])
    np.negative(add[0:3], out=add[3:6])
    out += add[_ROT_TAKE]
    return np.ascontiguousarray(out.T).reshape(-1, 3, 3)


#: the coning terms of a Catmull-Rom rate (see :func:`rotation_increments`): the weights of
#: the cross products of samples one, two and three apart
_CONING_1 = (17.0 / 6720.0, 709.0 / 6720.0)
_CONING_2 = -1.0 / 140.0
_CONING_3 = 1.0 / 2240.0


def rotation_increments(w: FloatArray, dt: FloatArray) -> FloatArray:
    """Rotation vector of each sample interval, (n, 3), from the angular rates ``w`` (n+1, 3,
    rad/s) at its ends and its neighbours.

    The rate is taken as the Catmull-Rom cubic through the samples (at the two ends of the
    segment the missing neighbour is extrapolated linearly), and the rotation vector is the
    solution of Bortz's equation φ̇ = ω + ½ φ × ω to second order: φ = ∫ω + ½ ∫θ × ω with
    θ(t) = ∫₀ᵗ ω. Both integrals are exact for the cubic:

        ∫ω = Δt (−ω₋₁ + 13 ω₀ + 13 ω₁ − ω₂) / 24,
        ½ ∫θ × ω = Δt² Σ k_ij ω_i × ω_j   (samples −1 … 2; k = 17/6720 for neighbours at
                   the interval's edges, 709/6720 across it, −1/140 two apart, 1/2240 three
                   apart),

    which for a rate varying linearly reduces to the classic coning term (ω₀ × ω₁) Δt² / 12.
    The local error is third order in Δt against second order for the mean rate of the
    interval alone (½(ω₀ + ω₁) Δt): on a coning motion (8 rad/s spin inside a 3 rad/s turn) the
    attitude after 1 s is 0.008° off at 51.2 Hz, against 0.7°. On real foot-mounted loops
    resampled from 200 to 51.2 Hz, the heading of the last stride of the four 80–90 m walks
    moved by −4.6 to −11.6° from the native rate's with the mean rate, and by −0.3 to +2.7°
    with this (docs/results.md, validation (d)).

    The neighbours come from the segment only (the missing ones extrapolated), so a segment's
    increments do not depend on how the samples arrived in blocks.
    """
    if len(w) < 3:
        return 0.5 * (w[:-1] + w[1:]) * dt[:, None]
    return _increment_rows(w, dt).T


#: rows of the rates (x, y, z) and of the two component orders of a cross product
#: a × b = a_yzx b_zxy − a_zxy b_yzx, the first order once more at the end: [yzx; zxy] and
#: [zxy; yzx] are then both contiguous blocks of rows
_E_ROWS = np.array([0, 1, 2, 1, 2, 0, 2, 0, 1, 1, 2, 0])


def _increment_rows(w: FloatArray, dt: FloatArray) -> FloatArray:
    """:func:`rotation_increments` (at least 3 rates) as rows, (3, n): the same values."""
    n = len(w) - 1
    ext = np.empty((n + 3, 3))  # the rates, one extrapolated sample at each end
    ext[1:-1] = w
    ext[0] = 2.0 * w[0] - w[1]
    ext[-1] = 2.0 * w[-1] - w[-2]
    e = ext.T[_E_ROWS]  # (12, n + 3)

    def cross(s: int) -> FloatArray:  # e_k × e_{k+s}, k = 0 … n + 2 − s
        prod = e[3:9, :-s] * e[6:12, s:]  # yzx_k zxy_{k+s}, then zxy_k yzx_{k+s}
        out: FloatArray = prod[:3] - prod[3:]
        return out

    x1, x2, x3 = cross(1), cross(2), cross(3)
    cone = _CONING_1[0] * (x1[:, :-2] + x1[:, 2:])
    cone += _CONING_1[1] * x1[:, 1:-1]
    cone += _CONING_2 * (x2[:, :-1] + x2[:, 1:])
    cone += _CONING_3 * x3
    cone *= dt * dt
    mean = 13.0 * (e[:3, 1:-2] + e[:3, 2:-1]) - e[:3, :-3] - e[:3, 3:]
    mean *= dt / 24.0
    mean += cone
    return mean


def same_rotation_path(n_a: int, n_b: int) -> bool:
    """Whether :func:`quat_to_matrix` of ``n_a`` and of ``n_b`` quaternions takes the same
    path (by hand or through scipy), so that the matrices of a part of a batch equal the
    batch's, bit for bit."""
    return (n_a >= SCIPY_BATCH) == (n_b >= SCIPY_BATCH)


def _quat_mul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _quat_from_rotvec(r: FloatArray) -> tuple[float, float, float, float]:
    x, y, z = float(r[0]), float(r[1]), float(r[2])
    th = math.sqrt(x * x + y * y + z * z)
    if th < 1e-12:
        return (1.0, 0.5 * x, 0.5 * y, 0.5 * z)
    s = math.sin(0.5 * th) / th
    return (math.cos(0.5 * th), x * s, y * s, z * s)


def _normalise(q: tuple[float, ...]) -> tuple[float, float, float, float]:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    w, x, y, z = q[0] / n, q[1] / n, q[2] / n, q[3] / n
    if w < 0:
        return (-w, -x, -y, -z)
    return (w, x, y, z)


def quat_from_gravity(f_body: FloatArray) -> tuple[float, float, float, float]:
    """The attitude that maps the measured specific force at rest onto +z with no twist about z.

    Heading is unobservable without a compass: the smallest rotation is taken, so the start
    heading is arbitrary but deterministic.
    """
    f = np.asarray(f_body, dtype=float)
    u = f / np.linalg.norm(f)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(u, z)
    s = float(np.linalg.norm(axis))
    c = float(np.dot(u, z))
    if s < 1e-12:
        return (1.0, 0.0, 0.0, 0.0) if c > 0 else (0.0, 1.0, 0.0, 0.0)
    angle = math.atan2(s, c)
    return _quat_from_rotvec(axis / s * angle)


def yaw_between(r_a: FloatArray, r_b: FloatArray) -> float:
    """Rotation about the vertical (rad, positive = left turn) taking attitude ``r_a`` to
    ``r_b`` (both sensor to navigation); independent of how the sensor is mounted."""
    d = r_b @ r_a.T
    return math.atan2(d[1, 0] - d[0, 1], d[0, 0] + d[1, 1])


#: how many segments' strikes the largest impact height (``InsNoise.impact_hidden``) is taken
#: over: the last ten strides, a few seconds of walking
IMPACT_HISTORY = 10


@dataclass(frozen=True, slots=True)
class InsNoise:
    """Noise model (physical units; converted to SI inside).

    Attributes
    ----------
    accel_noise_mps2_rthz
        White specific-force noise including model errors, m/s²/√Hz.
    gyro_noise_dps_rthz
        White angular-rate noise including scale-factor errors in fast swing, deg/s/√Hz.
    accel_bias_walk_mps2_rts
        Accelerometer bias random walk, m/s²/√s.
    gyro_bias_walk_dps_rts
        Gyro bias random walk, deg/s/√s.
    impact_hidden, impact_curvature
        The heel strike's sampling error, as velocity noise at the strike: the sample with the
        largest second difference |Δ²f| of the specific force after the swing's horizontal
        speed peak, the noise spread over the three intervals next to it. An impact shorter
        than the sample interval falls between the samples or on one, and its integral is then
        too small or too large by up to its height times Δt. Its std is
        √((impact_hidden · Δt · (H − h))² + (impact_curvature · Δt · h)²), with h = |Δ²f| at the
        strike and H the largest h of the last ``IMPACT_HISTORY`` segments: what the samples
        may hide (a strike that fell between them) and what the caught spike shows. A sensor
        whose impacts are band-limited shows the same h at every strike (H − h ≈ 0). 0 and 0:
        none.
    impact_floor_mps
        The least std of that velocity error (m/s), added in quadrature: what no history shows
        (a walk's first strides, or a run of strikes that all fell between the samples, as
        when the stride period is close to a whole number of samples). An impact's integral
        is bounded by the heel's speed at contact, about 1 m/s.
    """

    accel_noise_mps2_rthz: float = 0.15
    gyro_noise_dps_rthz: float = 0.3
    accel_bias_walk_mps2_rts: float = 1e-3
    gyro_bias_walk_dps_rts: float = 1e-3
    impact_hidden: float = 0.0
    impact_curvature: float = 0.0
    impact_floor_mps: float = 0.0
    init_tilt_deg: float = 2.0
    init_accel_bias_mps2: float = 0.1
    init_gyro_bias_dps: float = 1.0


@dataclass(frozen=True, slots=True)
class StanceMeasurement:
    """What one stance update measures, over the sample window ``[start, stop)`` of a segment's
    end (indices relative to the segment arrays).

    ``zupt_sigma_mps``: std of the zero-velocity pseudo-measurement (sensor velocity equals the
    pivot velocity ``ω × r`` with ``r = lever_arm_m`` up); ``gravity_sigma_mps2``: std of the
    mean specific force over the window equalling gravity; ``zaru_sigma_dps`` (or ``None``): std
    of the zero-angular-rate measurement, only when the window is still; ``level_sigma_m`` (or
    ``None``): height equals the height at the previous update; ``heading_sigma_deg`` (or
    ``None``): heading equals the heading at the previous update, applied only when the heading
    changed by less than ``heading_gate_deg`` over the segment (straight walking); ``strike``:
    the segment is a walking stride, with a heel strike before the window (``InsNoise``'s
    impact noise applies).
    """

    start: int
    stop: int
    zupt_sigma_mps: float
    gravity_sigma_mps2: float
    lever_arm_m: float = 0.0
    zaru_sigma_dps: float | None = None
    level_sigma_m: float | None = None
    heading_sigma_deg: float | None = None
    heading_gate_deg: float = 0.0
    strike: bool = False


@dataclass
class SegmentResult:
    """A processed segment: times, smoothed positions and the state at its end (after update)."""

    t_s: FloatArray  # (n+1,) sample times, from the segment start to its end
    position_m: FloatArray  # (n+1, 3) smoothed positions
    quat_wxyz: FloatArray  # (n+1, 4) nominal attitude (filtered)
    rotation: FloatArray  # (n+1, 3, 3) the same as rotation matrices (quat_to_matrix)
    rate_body_rps: FloatArray  # (n+1, 3) bias-corrected angular rate, sensor frame
    end_position_m: FloatArray
    end_velocity_mps: FloatArray
    end_rotation: FloatArray  # (3, 3)
    yaw_change_before_update_rad: float

    def rate_nav_rps(self, stop: int) -> FloatArray:
        """The bias-corrected angular rate in the navigation frame at samples ``0 … stop − 1``
        (each sample's own rotation: the same values whatever ``stop``)."""
        out: FloatArray = (self.rotation[:stop] @ self.rate_body_rps[:stop, :, None])[:, :, 0]
        return out


class Ins:
    """Segment-wise closed-loop ESKF. Create with :meth:`start` at the first stance.

    Parameters
    ----------
    noise
        :class:`InsNoise`.
    gravity_mps2
        Local gravity magnitude.
    """

    def __init__(self, noise: InsNoise, *, gravity_mps2: float = G, cubic: bool = True) -> None:
        self.noise = noise
        self.g = gravity_mps2
        self.cubic = cubic
        self.p = np.zeros(3)
        self.v = np.zeros(3)
        self.q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
        self.ba = np.zeros(3)
        self.bg = np.zeros(3)
        self.P = np.zeros((15, 15))
        self.started = False
        self._impact_heights: list[float] = []

    # -- initialisation -------------------------------------------------------------------

    def start(self, acc: FloatArray, gyro_rps: FloatArray, *, still: bool) -> None:
        """Initialise at rest from a stance window: attitude from gravity, gyro bias from the
        mean rate when ``still``, position at the origin, heading arbitrary (0)."""
        n = self.noise
        self.q = quat_from_gravity(acc.mean(axis=0))
        self.bg = gyro_rps.mean(axis=0) if still else np.zeros(3)
        self.p = np.zeros(3)
        self.v = np.zeros(3)
        self.ba = np.zeros(3)
        P = np.zeros((15, 15))
        P[3:6, 3:6] = _I3 * 0.01**2
        P[6:8, 6:8] = np.eye(2) * math.radians(n.init_tilt_deg) ** 2
        P[8, 8] = 1e-6  # heading: fixed by convention
        P[9:12, 9:12] = _I3 * n.init_accel_bias_mps2**2
        bg0 = 0.05 if still else n.init_gyro_bias_dps
        P[12:15, 12:15] = _I3 * math.radians(bg0) ** 2
        self.P = P
        self.started = True

    @property
    def rotation(self) -> FloatArray:
        return _rot3(self.q)

    def turn_heading(self, yaw_rad: float) -> None:
        """Turn the attitude by ``yaw_rad`` about the vertical (positive = left)."""
        half = 0.5 * yaw_rad
        self.q = _normalise(_quat_mul((math.cos(half), 0.0, 0.0, math.sin(half)), self.q))

    # -- one segment ----------------------------------------------------------------------

    def segment(
        self, t_s: FloatArray, acc: FloatArray, gyro_rps: FloatArray, meas: StanceMeasurement
    ) -> SegmentResult:
        """Propagate over the samples ``t_s[0] … t_s[n]`` (sample 0 is the previous update
        instant, where the state is), then apply ``meas`` at sample ``n`` and smooth.

        Stages: :meth:`_propagate` (nominal strapdown), :meth:`_transition` (closed-form error
        transition), :meth:`_predict` (covariance), :meth:`_measure` and :meth:`_update` (the
        stance's measurements), :meth:`_smooth` (positions inside the segment), :meth:`_inject`
        (closed loop)."""
        nav = self._propagate(t_s, acc, gyro_rps)
        tr = self._transition(nav, meas.start if meas.strike else 0)
        P0 = self.P
        Pm = self._predict(nav, tr)
        H, y, r, yaw_change = self._measure(nav, gyro_rps, meas)
        dx, lam, Pp = self._update(Pm, H, y, r)
        p_s = self._smooth(nav, tr, P0, lam, dx)
        self._inject(nav, dx, Pp)
        return SegmentResult(
            t_s=t_s,
            position_m=p_s,
            quat_wxyz=nav.q,
            rotation=nav.R,
            rate_body_rps=nav.w,
            end_position_m=self.p.copy(),
            end_velocity_mps=self.v.copy(),
            end_rotation=self.rotation,
            yaw_change_before_update_rad=yaw_change,
        )

    def _propagate(self, t_s: FloatArray, acc: FloatArray, gyro_rps: FloatArray) -> _Nominal:
        """The nominal attitude, velocity and position at every sample of the segment."""
        n = len(t_s) - 1
        w = gyro_rps - self.bg
        f_b = acc - self.ba
        dt = t_s[1:] - t_s[:-1]
        # nominal attitude: quaternion exponential map with the mean rate of each interval;
        # the increments (cos(θ/2), sin(θ/2)/θ · θ) are computed for all intervals at once and
        # only the (sequential) quaternion products run per sample
        if self.cubic and n >= 2:
            inc = _increment_rows(w, dt)  # (3, n)
        else:
            inc = (0.5 * (w[:-1] + w[1:]) * dt[:, None]).T
        sq = inc * inc
        th2 = (sq[0] + sq[1]) + sq[2]
        # series of cos(θ/2) and sin(θ/2)/θ (the two rows) below θ² = 2.5e-3; error below 1e-12
        cs = _HALF_ANGLE[0] - th2 * (_HALF_ANGLE[1] - th2 * _HALF_ANGLE[2])
        big = (~(th2 < 2.5e-3)).nonzero()[0]
        if len(big):
            sqrt, sin, cos = math.sqrt, math.sin, math.cos
            cb: list[float] = []
            sb: list[float] = []
            for x2 in th2[big].tolist():
                th = sqrt(x2)
                cb.append(cos(0.5 * th))
                sb.append(sin(0.5 * th) / th)
            cs[0, big] = cb
            cs[1, big] = sb
        qw, qx, qy, qz = self.q
        flat = [qw, qx, qy, qz]
        extend = flat.extend
        cw = cs[0].tolist()  # the increments' components
        xs, ys, zs = (inc * cs[1]).tolist()
        for c0, x0, y0, z0 in zip(cw, xs, ys, zs, strict=True):
            q = (
                qw * c0 - qx * x0 - qy * y0 - qz * z0,
                qw * x0 + qx * c0 + qy * z0 - qz * y0,
                qw * y0 - qx * z0 + qy * c0 + qz * x0,
                qw * z0 + qx * y0 - qy * x0 + qz * c0,
            )
            extend(q)
            qw, qx, qy, qz = q
        # normalised as rows (4, n+1), each |q|² summed as w² + x² + y² + z² in turn
        rows = np.fromiter(flat, float, 4 * (n + 1)).reshape(n + 1, 4).T.copy()
        rows /= np.sqrt(np.add.reduce(rows * rows, axis=0))
        qa = rows.T  # (n+1, 4)
        R = _rows_to_matrix(rows) if n + 1 < SCIPY_BATCH else quat_to_matrix(qa)  # (n+1, 3, 3)
        f_n = (R @ f_b[:, :, None])[:, :, 0]  # specific force, nav frame
        a_n = f_n.copy()
        a_n[:, 2] -= self.g
        # trapezoidal velocity and position
        dtc = dt[:, None]
        v = np.empty((n + 1, 3))
        v[0] = self.v
        np.add.accumulate(0.5 * (a_n[:-1] + a_n[1:]) * dtc, axis=0, out=v[1:])
        v[1:] += self.v
        p = np.empty((n + 1, 3))
        p[0] = self.p
        np.add.accumulate(0.5 * (v[:-1] + v[1:]) * dtc, axis=0, out=p[1:])
        p[1:] += self.p
        tau = np.empty(n + 1)
        tau[0] = 0.0
        np.add.accumulate(dt, out=tau[1:])
        return _Nominal(n=n, dt=dt, tau=tau, w=w, q=qa, R=R, f_n=f_n, v=v, p=p)

    def _transition(self, nav: _Nominal, strike_before: int = 0) -> _Transition:
        """The error transition Φ from the segment start to its end, in closed form (rectangle
        rule), and the cumulative sums the process noise and the smoother reuse.

        The three running sums (``G_t``, ``s_t`` and the accelerometer-noise terms) are the
        columns of one cumulative sum: each column is summed sample by sample, as alone.
        ``strike_before``: a heel strike lies before this sample (the update window's start;
        0: none), where the impact noise goes."""
        n, dt, R = nav.n, nav.dt, nav.R
        fk = nav.f_n[:-1]
        dtv = dt[:, None]
        # accelerometer noise terms (isotropic): sums over k < t of q_k τ_{k+1}^j
        qa_k = self.noise.accel_noise_mps2_rthz**2 * dt  # velocity random walk per step
        nz = self.noise
        impact = max(nz.impact_hidden, nz.impact_curvature, nz.impact_floor_mps) > 0.0
        if strike_before >= 3 and impact:
            qa_k = qa_k + self._impact_noise(nav, min(strike_before, n))
        t1 = nav.tau[1:]
        steps = np.empty((n, 15))
        np.multiply(R[:-1].reshape(n, 9), dtv, out=steps[:, 0:9])  # G_t
        np.multiply(fk, dtv, out=steps[:, 9:12])  # S_t = [s_t]×
        steps[:, 12] = qa_k
        np.multiply(qa_k, t1, out=steps[:, 13])
        np.multiply(steps[:, 13], t1, out=steps[:, 14])
        sums = _cum0(steps)
        # contiguous copies: BLAS may sum a strided matrix in another order
        G_ = sums[:, 0:9].reshape(n + 1, 3, 3).copy()
        s_ = sums[:, 9:12].copy()
        T = float(nav.tau[n])
        FGdt = skew(fk) @ G_[:-1] * dt[:, None, None]  # dt_k [f_k]× G_k
        rest = T - t1  # τ_n − τ_{k+1}
        M_n = np.add.reduce(FGdt, axis=0)
        N_n = (rest @ FGdt.reshape(n, 9)).reshape(3, 3)
        H_n = (dt @ G_[:-1].reshape(n, 9)).reshape(3, 3)
        ux, uy, uz = (dt @ s_[:-1]).tolist()
        sx, sy, sz = s_[n].tolist()
        S_n = _skew3(sx, sy, sz)
        G_n = G_[n]
        Phi = _I15.copy()
        Phi[0, 3] = Phi[1, 4] = Phi[2, 5] = T
        Phi[0:3, 6:9] = ((-0.0, uz, -uy), (-uz, -0.0, ux), (uy, -ux, -0.0))  # −[u]×
        np.negative(H_n, out=Phi[0:3, 9:12])
        Phi[0:3, 12:15] = N_n
        Phi[3:6, 6:9] = ((-0.0, sz, -sy), (-sz, -0.0, sx), (sy, -sx, -0.0))  # −S_n
        np.negative(G_n, out=Phi[3:6, 9:12])
        Phi[3:6, 12:15] = M_n
        Phi[6:9, 12:15] = Phi[3:6, 9:12]
        return _Transition(T=T, Phi=Phi, G=G_, s=s_, S_n=S_n, FGdt=FGdt, A=sums[:, 12:15])

    def _impact_noise(self, nav: _Nominal, stop: int) -> FloatArray:
        """The heel strike's sampling error as velocity variance per interval (see
        :class:`InsNoise`): zero but at the three intervals next to the sample with the largest
        second difference of the specific force between the swing's horizontal speed peak and
        sample ``stop`` (the stance's update window)."""
        n, f, dt = nav.n, nav.f_n, nav.dt
        out = np.zeros(n)
        vh = nav.v[:stop, 0] * nav.v[:stop, 0] + nav.v[:stop, 1] * nav.v[:stop, 1]
        peak = max(int(vh.argmax()), 1)
        if peak >= stop - 1:
            return out
        dd = f[peak + 1 : stop] - 2.0 * f[peak : stop - 1] + f[peak - 1 : stop - 2]
        d2 = np.add.reduce(dd * dd, axis=1)  # samples peak … stop − 2
        k = int(d2.argmax())
        j = peak + k
        height = math.sqrt(float(d2[k]))
        heights = self._impact_heights
        heights.append(height)
        del heights[:-IMPACT_HISTORY]
        nz = self.noise
        h = float(dt[j - 1])
        hidden = nz.impact_hidden * h * (max(heights) - height)
        shown = nz.impact_curvature * h * height
        floor = nz.impact_floor_mps
        out[max(j - 2, 0) : min(j + 1, n)] = (hidden * hidden + shown * shown + floor * floor) / 3.0
        return out

    def _predict(self, nav: _Nominal, tr: _Transition) -> FloatArray:
        """P⁻ = Φ P Φᵀ + Q with the accumulated process noise in closed form."""
        nz = self.noise
        T, Sn = tr.T, tr.S_n
        n = nav.n
        qg_k = math.radians(nz.gyro_noise_dps_rthz) ** 2 * nav.dt
        # gyro noise terms: Σ q S_{k+1} and Σ q S_{k+1} S_{k+1}ᵀ = Σ q (|s|² I − s sᵀ)
        B0 = float(np.add.reduce(qg_k))
        s1 = tr.s[1:]
        bx, by, bz = (qg_k @ s1).tolist()
        BS = _skew3(bx, by, bz)
        qs1 = s1 * qg_k[:, None]
        BSS = _I3 * float(np.add.reduce(qs1 * s1, axis=None)) - qs1.T @ s1
        a0, a1, a2 = tr.A[n].tolist()
        Q = np.zeros((15, 15))
        # the isotropic blocks, diagonal by diagonal (the variances are ≥ 0: their off-diagonal
        # zeros are +0, as in I·x)
        pp, pv = T * T * a0 - 2 * T * a1 + a2, T * a0 - a1
        ba = nz.accel_bias_walk_mps2_rts**2 * T
        bg = math.radians(nz.gyro_bias_walk_dps_rts) ** 2 * T
        Q.flat[_DIAG_Q] = (pp, pp, pp, pv, pv, pv, pv, pv, pv, B0, B0, B0, ba, ba, ba, bg, bg, bg)
        vth = BS - B0 * Sn  # Cov(δv_n, δθ_n) from gyro noise
        Q[3:6, 6:9] = vth
        Q[6:9, 3:6] = vth.T
        Q[3:6, 3:6] = _I3 * a0 + B0 * Sn @ Sn.T - Sn @ BS.T - BS @ Sn.T + BSS
        Pm = tr.Phi @ self.P @ tr.Phi.T + Q
        out: FloatArray = 0.5 * (Pm + Pm.T)
        return out

    def _measure(
        self, nav: _Nominal, gyro_rps: FloatArray, meas: StanceMeasurement
    ) -> tuple[FloatArray, FloatArray, FloatArray, float]:
        """The stacked measurements at the segment end: (H, y, r, yaw change)."""
        n, R, f_n, v, p = nav.n, nav.R, nav.f_n, nav.v, nav.p
        g = self.g
        Rn = R[n]
        yaw_change = yaw_between(R[0], Rn)
        a, b = meas.start, meas.stop
        zaru = meas.zaru_sigma_dps is not None
        level = meas.level_sigma_m is not None
        heading = meas.heading_sigma_deg is not None and abs(yaw_change) < math.radians(
            meas.heading_gate_deg
        )
        m = 6 + 3 * zaru + level + heading
        H = np.zeros((m, 15))
        y = np.empty(m)
        r = np.empty(m)
        # zero velocity (pivot velocity ω × r for a sensor above the ankle joint: ω × (0,0,L))
        wx, wy, _ = (Rn @ nav.w[n]).tolist()
        lever = meas.lever_arm_m
        H[0, 3] = H[1, 4] = H[2, 5] = 1.0
        vx, vy, vz = v[n].tolist()
        y[0:3] = (wy * lever - vx, -wx * lever - vy, 0.0 - vz)
        r[0:3] = meas.zupt_sigma_mps**2
        # gravity direction from the mean navigation-frame specific force over the window
        # (3-vectors in plain floats: the same products and sums as numpy's); its noise grows by
        # the window's own spread (a window that moves, as a turning step's on the ankle, holds
        # accelerations its mean would take for a tilt and a bias)
        inv_nw = 1.0 / (b - a)
        fw = f_n[a:b]
        fx, fy, fz = (f * inv_nw for f in np.add.reduce(fw, axis=0).tolist())
        H[3:6, 6:9] = ((0.0, fz, -fy), (-fz, 0.0, fx), (fy, -fx, 0.0))  # [−f̄]×
        H[3:6, 9:12] = np.add.reduce(R[a:b], axis=0) * -inv_nw
        y[3:6] = (-fx, -fy, -fz + g)
        dev = fw - np.array((fx, fy, fz))
        r[3:6] = meas.gravity_sigma_mps2**2 + np.add.reduce(dev * dev, axis=0) * inv_nw
        i = 6
        if zaru:
            H[6, 12] = H[7, 13] = H[8, 14] = 1.0
            y[6:9] = np.add.reduce(gyro_rps[a:b], axis=0) * inv_nw - self.bg
            r[6:9] = math.radians(meas.zaru_sigma_dps or 0.0) ** 2
            i = 9
        if level:
            H[i, 2] = 1.0
            y[i] = p[0, 2] - p[n, 2]
            r[i] = (meas.level_sigma_m or 0.0) ** 2
            i += 1
        if heading:
            H[i, 8] = 1.0
            y[i] = -yaw_change
            r[i] = math.radians(meas.heading_sigma_deg or 0.0) ** 2
        return H, y, r, yaw_change

    def _update(
        self, Pm: FloatArray, H: FloatArray, y: FloatArray, r: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Kalman update (Joseph form): the error estimate δx̂, λ = Hᵀ S⁻¹ y for the smoother
        (one solve gives both) and P⁺."""
        m = len(y)
        PHt = Pm @ H.T
        Smat = H @ PHt
        Smat.flat[:: m + 1] += r
        rhs = np.empty((m, 16))
        rhs[:, :15] = PHt.T
        rhs[:, 15] = y
        sol = _solve(Smat, rhs)
        K = sol[:, :15].T
        dx = K @ y
        lam = H.T @ sol[:, 15]
        IKH = _I15 - K @ H
        Pp = IKH @ Pm @ IKH.T + (K * r) @ K.T
        return dx, lam, 0.5 * (Pp + Pp.T)

    def _smooth(
        self, nav: _Nominal, tr: _Transition, P0: FloatArray, lam: FloatArray, dx: FloatArray
    ) -> FloatArray:
        """Fixed-interval smoothing of the positions inside the segment:
        δx_t = Cov(δx_t, δx_n) Pm⁻¹ δx̂_n with Cov = Φ_t P0 Φ_nᵀ + accelerometer-noise terms."""
        n, dt, tau = nav.n, nav.dt, nav.tau
        dtv = dt[:, None]
        T = tr.T
        A0, A1, A2 = tr.A[:, 0], tr.A[:, 1], tr.A[:, 2]
        mu = P0 @ (tr.Phi.T @ lam)
        mx, my, mz = mu[6:9].tolist()
        # U_t μθ = Σ_{k<t} dt_k (s_k × μθ); H_t μ_ba = Σ dt_k G_k μ_ba; N_t μ_bg = Σ dt_k M_k μ_bg
        # (the first three running sums as the columns of one)
        steps = np.empty((n, 9))
        ks = tr.s[:-1] @ _skew3(mx, my, mz)  # rows s_k × μθ
        np.multiply(ks, dtv, out=steps[:, 0:3])
        np.multiply((tr.G[:-1].reshape(3 * n, 3) @ mu[9:12]).reshape(n, 3), dtv, out=steps[:, 3:6])
        steps[:, 6:9] = (tr.FGdt.reshape(3 * n, 3) @ mu[12:15]).reshape(n, 3)
        sums = _cum0(steps)
        corr = sums[:, 0:3] + sums[:, 3:6]
        corr *= -1.0
        corr += _cum0(sums[:-1, 6:9] * dtv)
        corr += mu[0:3]
        corr += tau[:, None] * mu[3:6]
        pp_t = tau * T * A0 - (tau + T) * A1 + A2
        pv_t = tau * A0 - A1
        corr += pp_t[:, None] * lam[0:3] + pv_t[:, None] * lam[3:6]
        corr[n] = dx[0:3]
        out: FloatArray = nav.p + corr
        return out

    def _inject(self, nav: _Nominal, dx: FloatArray, Pp: FloatArray) -> None:
        """Closed loop: the error estimate into the nominal state, and the attitude block of the
        covariance reset to first order (J ≈ I − ½[δθ]×)."""
        n = nav.n
        self.p = nav.p[n] + dx[0:3]
        self.v = nav.v[n] + dx[3:6]
        dq = _quat_from_rotvec(dx[6:9])
        self.q = _normalise(_quat_mul(dq, tuple(nav.q[n].tolist())))
        self.ba = self.ba + dx[9:12]
        self.bg = self.bg + dx[12:15]
        hx, hy, hz = (0.5 * dx[6:9]).tolist()
        # I − [h]× element by element, as numpy subtracts (0 − (−h) is 0 + h exactly)
        J = np.array(
            ((1.0, 0.0 + hz, 0.0 - hy), (0.0 - hz, 1.0, 0.0 + hx), (0.0 + hy, 0.0 - hx, 1.0))
        )
        Pp[6:9, :] = J @ Pp[6:9, :]
        Pp[:, 6:9] = Pp[:, 6:9] @ J.T
        self.P = Pp


@dataclass(slots=True)
class _Nominal:
    """The nominal state over a segment's samples 0 … n."""

    n: int
    dt: FloatArray  # (n,) sample intervals
    tau: FloatArray  # (n+1,) time since the segment start
    w: FloatArray  # (n+1, 3) bias-corrected angular rate, sensor frame
    q: FloatArray  # (n+1, 4) attitude
    R: FloatArray  # (n+1, 3, 3)
    f_n: FloatArray  # (n+1, 3) specific force, navigation frame
    v: FloatArray  # (n+1, 3)
    p: FloatArray  # (n+1, 3)


@dataclass(slots=True)
class _Transition:
    """The closed-form error transition over a segment and its cumulative sums."""

    T: float  # segment duration
    Phi: FloatArray  # (15, 15)
    G: FloatArray  # (n+1, 3, 3) G_t
    s: FloatArray  # (n+1, 3) s_t, S_t = [s_t]×
    S_n: FloatArray  # (3, 3)
    FGdt: FloatArray  # (n, 3, 3) dt_k [f_k]× G_k
    A: FloatArray  # (n+1, 3) accelerometer-noise sums


def _solve(a: FloatArray, b: FloatArray) -> FloatArray:
    """``np.linalg.solve(a, b)`` for float64 matrices: its own LAPACK call (the same values)
    without its Python wrapper, which cost 13 of its 21 µs per update inside the engine. A
    result that is not finite (``a`` singular, which ``S = H P Hᵀ + R`` with ``R > 0`` is not)
    is solved again by ``np.linalg.solve``, which raises LinAlgError as before; numpy's
    RuntimeWarning about the invalid value of the first call comes before it."""
    if _gesv is None:
        return np.asarray(np.linalg.solve(a, b), dtype=float)
    out: FloatArray = _gesv(a, b, signature="dd->d")
    if math.isfinite(float(np.add.reduce(out, axis=None))):
        return out
    return np.asarray(np.linalg.solve(a, b), dtype=float)


def _cum0(x: FloatArray) -> FloatArray:
    """Exclusive cumulative sum along axis 0 with a leading zero: out[t] = Σ_{k<t} x[k]."""
    out = np.empty((x.shape[0] + 1, *x.shape[1:]))
    out[0] = 0.0
    np.add.accumulate(x, axis=0, out=out[1:])
    return out
