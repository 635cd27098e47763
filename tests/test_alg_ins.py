"""The segment-wise ESKF: attitude from gravity, strapdown, zero-velocity updates, smoothing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shimmerlive.algorithms.ins import (
    Ins,
    InsNoise,
    StanceMeasurement,
    _quat_from_rotvec,
    _quat_mul,
    quat_from_gravity,
    quat_to_matrix,
    rotation_increments,
    yaw_between,
)

G = 9.80665


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return quat_to_matrix(q)


def test_attitude_from_gravity_maps_the_measured_gravity_up() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        f_body = _random_rotation(rng).T @ np.array([0.0, 0.0, G])
        R = quat_to_matrix(np.asarray(quat_from_gravity(f_body)))
        assert R @ f_body == pytest.approx([0.0, 0.0, G], abs=1e-9)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_yaw_between_is_mounting_independent() -> None:
    rng = np.random.default_rng(1)
    mount = _random_rotation(rng)
    ra = quat_to_matrix(np.asarray(quat_from_gravity(mount.T @ [0, 0, 1.0])))
    c, s = math.cos(0.7), math.sin(0.7)
    rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    assert yaw_between(ra, rz @ ra) == pytest.approx(0.7, abs=1e-12)


def _still(n: int, fs: float, mount: np.ndarray, bias_rps: np.ndarray, rng) -> tuple:
    t = np.arange(n) / fs
    acc = np.tile(mount.T @ np.array([0.0, 0.0, G]), (n, 1)) + rng.normal(0, 0.01, (n, 3))
    gyr = np.tile(bias_rps, (n, 1)) + rng.normal(0, math.radians(0.05), (n, 3))
    return t, acc, gyr


def test_standing_stays_put_and_learns_the_gyro_bias() -> None:
    rng = np.random.default_rng(2)
    fs = 102.4
    mount = _random_rotation(rng)
    bias = np.radians([0.4, -0.3, 0.25])
    ins = Ins(InsNoise())
    t, acc, gyr = _still(21, fs, mount, bias, rng)
    ins.start(acc, gyr, still=False)  # bias unknown at start
    for _ in range(30):
        t, acc, gyr = _still(257, fs, mount, bias, rng)
        meas = StanceMeasurement(
            start=0, stop=257, zupt_sigma_mps=0.02, gravity_sigma_mps2=0.3, zaru_sigma_dps=0.05
        )
        ins.segment(t, acc, gyr, meas)
    assert np.linalg.norm(ins.p) < 0.01
    assert np.linalg.norm(ins.v) < 0.005
    assert np.degrees(ins.bg) == pytest.approx(np.degrees(bias), abs=0.02)
    assert ins.rotation @ (mount.T @ [0, 0, 1.0]) == pytest.approx([0, 0, 1.0], abs=2e-3)


def test_one_stride_between_zero_velocity_updates() -> None:
    """A sensor moved 1.2 m forward in 0.5 s (smooth profile, no rotation) between two still
    phases: the update at the end recovers the displacement and the smoother the path."""
    fs = 204.8
    n_move = round(0.5 * fs)
    tau = np.arange(n_move) / n_move
    x = 1.2 * (tau - np.sin(2 * np.pi * tau) / (2 * np.pi))
    x = np.concatenate([np.zeros(20), x, np.full(30, 1.2)])
    dt = 1.0 / fs
    ax = np.gradient(np.gradient(x, dt), dt)
    n = len(x)
    acc = np.zeros((n, 3))
    acc[:, 0] = ax
    acc[:, 2] = G
    gyr = np.zeros((n, 3))
    t = np.arange(n) * dt
    ins = Ins(InsNoise())
    ins.start(acc[:5], gyr[:5], still=True)
    meas = StanceMeasurement(start=n - 10, stop=n, zupt_sigma_mps=0.01, gravity_sigma_mps2=0.3)
    res = ins.segment(t, acc, gyr, meas)
    assert res.end_position_m[0] == pytest.approx(1.2, abs=0.01)
    assert np.abs(res.position_m[:, 0] - x).max() < 0.02
    assert np.linalg.norm(ins.v) < 0.01


def test_rotation_matrices_match_the_explicit_formula() -> None:
    rng = np.random.default_rng(4)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    R = quat_to_matrix(q)
    for (w, x, y, z), r in zip(q, R, strict=True):
        ref = [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
        np.testing.assert_allclose(r, ref, rtol=0, atol=1e-14)
    assert quat_to_matrix(q[0]).shape == (3, 3)
    np.testing.assert_array_equal(quat_to_matrix(q.reshape(5, 10, 4)), R.reshape(5, 10, 3, 3))


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array(_quat_mul(tuple(a), tuple(b)))


def _qexp(v: np.ndarray) -> np.ndarray:
    return np.array(_quat_from_rotvec(v))


def _angle_deg(qa: np.ndarray, qb: np.ndarray) -> float:
    d = _qmul(np.array([qa[0], -qa[1], -qa[2], -qa[3]]), qb)
    return 2.0 * math.degrees(math.asin(min(1.0, float(np.linalg.norm(d[1:])))))


#: coning: a spin of B rad/s about the body x axis inside a turn of A rad/s about the vertical,
#: q(t) = exp(A t ẑ) ⊗ exp(B t x̂), body rate ω(t) = (B, A sin Bt, A cos Bt)
_A, _B = 3.0, 8.0


def _coning(fs: float, seconds: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.arange(round(seconds * fs) + 1) / fs
    w = np.stack([np.full_like(t, _B), _A * np.sin(_B * t), _A * np.cos(_B * t)], axis=1)
    q_end = _qmul(_qexp(np.array([0.0, 0.0, _A * t[-1]])), _qexp(np.array([_B * t[-1], 0.0, 0.0])))
    return t, w, q_end


def _compose(inc: np.ndarray) -> np.ndarray:
    q = np.array([1.0, 0.0, 0.0, 0.0])
    for v in inc:
        q = _qmul(q, _qexp(v))
    return q


def test_rotation_increments_reduce_to_the_classic_coning_term_for_a_linear_rate() -> None:
    """A rate linear in time: the cubic through the samples is that line, and the increment is
    the mean rate plus (ω₀ × ω₁) Δt² / 12 in every interval, the two ends included."""
    dt = np.full(9, 0.02)
    w = np.array([0.5, -1.0, 2.0]) + np.arange(10)[:, None] * np.array([0.3, 0.4, -0.2])
    ref = 0.5 * (w[:-1] + w[1:]) * dt[:, None] + np.cross(w[:-1], w[1:]) * dt[:, None] ** 2 / 12
    np.testing.assert_allclose(rotation_increments(w, dt), ref, rtol=0, atol=1e-15)
    # a constant rate about a fixed axis: exactly ω Δt
    wc = np.tile([1.0, 2.0, -0.5], (6, 1))
    np.testing.assert_allclose(rotation_increments(wc, dt[:5]), wc[:5] * 0.02, rtol=0, atol=1e-16)


def test_rotation_increments_follow_a_closed_form_coning_motion() -> None:
    """Against the exact attitude of a coning motion after 1 s (8 rad/s spin, 3 rad/s turn):
    third order in the sample interval, against second order for the mean rate alone."""
    errs = {}
    for fs in (51.2, 102.4, 204.8):
        t, w, q_end = _coning(fs)
        dt = np.diff(t)
        mean_rate = _compose(0.5 * (w[:-1] + w[1:]) * dt[:, None])
        cubic = _compose(rotation_increments(w, dt))
        errs[fs] = (_angle_deg(q_end, mean_rate), _angle_deg(q_end, cubic))
    assert errs[51.2][1] < 0.02 < 0.5 < errs[51.2][0]  # 0.008° against 0.7°
    for lo, hi in ((51.2, 102.4), (102.4, 204.8)):
        assert errs[lo][0] / errs[hi][0] == pytest.approx(4.0, rel=0.1)  # second order
        assert errs[lo][1] / errs[hi][1] > 7.0  # third order


def test_the_filter_uses_the_cubic_attitude_when_asked() -> None:
    """The nominal attitude of a segment over the coning motion, with and without the cubic."""
    t, w, q_end = _coning(51.2)
    acc = np.tile([0.0, 0.0, G], (len(t), 1))
    meas = StanceMeasurement(
        start=len(t) - 3, stop=len(t), zupt_sigma_mps=0.01, gravity_sigma_mps2=0.3
    )
    got = {}
    for cubic in (True, False):
        ins = Ins(InsNoise(), cubic=cubic)
        ins.start(acc[:5], np.zeros((5, 3)), still=True)
        res = ins.segment(t, acc, w, meas)
        got[cubic] = _angle_deg(q_end, res.quat_wxyz[-1])
    assert got[True] < 0.02 < 0.5 < got[False]


def _stride_with_impact(fs: float, impact: str) -> tuple:
    """A 1.2 s segment: still, a forward swing whose last velocity (0.65 m/s) an impact shorter
    than one sample removes, still again. ``impact``: ``"caught"`` (one sample holds the whole
    impact), ``"missed"`` (it falls between two samples: the data never shows it)."""
    dt = 1.0 / fs
    n = round(1.2 * fs)
    t = np.arange(n) * dt
    t0, t_hit = 0.25, 0.75  # swing start, impact (between two samples)
    w = 1.4 * math.pi / (t_hit - t0)  # v = (1 − cos wτ) / 2 m/s, 0.65 m/s at the impact
    tau = t - t0
    swing = (tau > 0) & (t < t_hit)
    ax = np.where(swing, 0.5 * w * np.sin(w * tau), 0.0)
    k = int(np.searchsorted(t, t_hit))  # first sample after the impact
    v_hit = 0.5 * (1.0 - math.cos(w * (t_hit - t0)))
    if impact == "caught":
        ax[k] = -v_hit / dt  # its integral, as the trapezoid rule sees one spike sample
    # the true displacement: the swing's integral up to the impact
    tt = np.linspace(0.0, t_hit - t0, 20001)
    x_true = float(np.trapezoid(0.5 * (1.0 - np.cos(w * tt)), tt))
    acc = np.zeros((n, 3))
    acc[:, 0] = ax
    acc[:, 2] = G
    return t, acc, np.zeros((n, 3)), x_true


@pytest.mark.parametrize("on", [True, False])
def test_an_impact_the_samples_missed_is_placed_at_the_strike(on: bool) -> None:
    """At 51.2 Hz a heel strike shorter than a sample is caught by one sample or missed; missed,
    the integrated velocity keeps the impact's 0.65 m/s until the next zero-velocity update.
    Spread over the whole stride (plain white noise), the update's correction leaves the
    stride 9 cm short; placed at the strike (what the samples may hide: the largest recent
    impact less this one), the stride ends where it truly ended."""
    fs = 51.2
    noise = InsNoise(impact_hidden=1.0, impact_curvature=0.3) if on else InsNoise()
    ins = Ins(noise)
    t, acc, gyr, _ = _stride_with_impact(fs, "caught")
    ins.start(acc[:5], gyr[:5], still=True)
    n = len(t)
    meas = StanceMeasurement(
        start=n - 10, stop=n, zupt_sigma_mps=0.01, gravity_sigma_mps2=0.3, strike=True
    )
    for impact in ("caught", "missed"):
        t, acc, gyr, x_true = _stride_with_impact(fs, impact)
        x0 = float(ins.p[0])
        res = ins.segment(t, acc, gyr, meas)
        err = float(res.end_position_m[0]) - x0 - x_true
        if impact == "caught":  # nothing to correct either way
            assert abs(err) < 0.01
    if on:
        assert abs(err) < 0.02
    else:
        assert err < -0.06


@pytest.mark.parametrize("floor", [0.0, 1.0])
def test_a_walks_first_strike_missed_is_placed_at_the_strike_by_the_floor(floor: float) -> None:
    """A walk's first heel strike, missed by the samples, has no history to show its size (the
    largest recent impact is this one): without a floor its error is spread over the stride, as
    white noise, and the stride ends short; the floor (an impact's error is at most about the
    heel's speed at contact) places it at the strike."""
    fs = 51.2
    ins = Ins(InsNoise(impact_hidden=1.0, impact_curvature=0.3, impact_floor_mps=floor))
    t, acc, gyr, x_true = _stride_with_impact(fs, "missed")
    ins.start(acc[:5], gyr[:5], still=True)
    n = len(t)
    meas = StanceMeasurement(
        start=n - 10, stop=n, zupt_sigma_mps=0.01, gravity_sigma_mps2=0.3, strike=True
    )
    x0 = float(ins.p[0])
    res = ins.segment(t, acc, gyr, meas)
    err = float(res.end_position_m[0]) - x0 - x_true
    if floor > 0:
        assert abs(err) < 0.02
    else:
        assert err < -0.06


def test_a_window_that_moves_weighs_less_as_gravity() -> None:
    """The stance's gravity measurement takes the window's mean specific force for gravity; a
    window with a jolt in it (a turning step's, mean 1.9 m/s² besides gravity) would tilt the
    attitude by 3.1°. Its own spread goes into the measurement's noise, which keeps the tilt
    under 2°; a still window is believed as before."""
    fs, n, w = 102.4, 103, 20
    t = np.arange(n) / fs
    acc = np.tile([0.0, 0.0, 9.80665], (n, 1))
    gyr = np.zeros((n, 3))
    acc[n - w :, 0] = 3.0 * np.sin(np.linspace(0.0, math.pi, w))

    def tilt_after(a: np.ndarray) -> float:
        ins = Ins(InsNoise())
        ins.start(a[:5], gyr[:5], still=True)
        meas = StanceMeasurement(start=n - w, stop=n, zupt_sigma_mps=0.01, gravity_sigma_mps2=0.3)
        ins.segment(t, a, gyr, meas)
        r = quat_to_matrix(np.array(ins.q)[None])[0]
        return math.degrees(math.acos(min(1.0, float(r[2, 2]))))

    assert 0.5 < tilt_after(acc) < 2.0
    still = np.tile([0.0, 0.0, 9.80665], (n, 1))
    assert tilt_after(still) < 1e-6
