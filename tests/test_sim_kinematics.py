"""The simulated motion and signals are consistent: strapdown reproduces the path, the foot is
still in foot-flat, the sensor at rest reads gravity and the gyro bias."""

from __future__ import annotations

import numpy as np
import pytest

from shimmerlive.sim import ErrorModel, GaitParameters, parse_scenario, simulate
from shimmerlive.sim.gait import INSTEP

WALK = """
sample_rate_hz = {rate}
seed = 11
[sensor]
placement = "{placement}"
side = "right"
mount_rpy_deg = [10, -20, 30]
noise = "{noise}"
[[segment]]
kind = "stand"
seconds = 1.5
[[segment]]
kind = "walk"
cadence_ppm = {cadence}
path = [["straight", 5], ["turn", 90], ["straight", 2], ["turn", 180], ["straight", 2]]
[[segment]]
kind = "stand"
seconds = 1.5
"""


def _scenario(
    placement: str = "foot", noise: str = "none", rate: float = 51.2, cadence: float = 100
):
    return parse_scenario(WALK.format(placement=placement, noise=noise, rate=rate, cadence=cadence))


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def _qrot(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    return r @ v


def _strapdown(t: np.ndarray, gyro_dps: np.ndarray, acc: np.ndarray, q0, v0, p0):
    """RK4 over pairs of samples (t_k, t_k+1 as the midpoint, t_k+2)."""
    w = np.radians(gyro_dps)
    g = np.array([0.0, 0.0, 9.81])

    def deriv(q, v, k):
        dq = 0.5 * _qmul(q, np.array([0.0, *w[k]]))
        dv = _qrot(q / np.linalg.norm(q), acc[k]) - g
        return dq, dv, v

    q, v, p = np.array(q0, float), np.array(v0, float), np.array(p0, float)
    out = [p.copy()]
    for k in range(0, len(t) - 2, 2):
        h = t[k + 2] - t[k]
        k1 = deriv(q, v, k)
        k2 = deriv(q + 0.5 * h * k1[0], v + 0.5 * h * k1[1], k + 1)
        k3 = deriv(q + 0.5 * h * k2[0], v + 0.5 * h * k2[1], k + 1)
        k4 = deriv(q + h * k3[0], v + h * k3[1], k + 2)
        q = q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        dv = h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        p = p + h / 6 * (
            k1[2] + 2 * (v + 0.5 * h * k1[1]) + 2 * (v + 0.5 * h * k2[1]) + (v + h * k3[1])
        )
        v = v + dv
        q = q / np.linalg.norm(q)
        out.append(p.copy())
    return np.array(out), q


def _strapdown_error(r) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Largest horizontal strapdown error of the ideal signals against the true path, the
    distance walked, and the final and true final attitudes."""
    tr = r.truth
    pos, q_end = _strapdown(
        r.t_s,
        r.ideal["gyro"],
        r.ideal["accel_wr"],
        tr.quat_wxyz[0],
        tr.velocity_mps[0],
        tr.position_m[0],
    )
    true = tr.position_m[0::2][: len(pos)]
    distance = float(np.sum(np.linalg.norm(np.diff(tr.position_m[:, :2], axis=0), axis=1)))
    err = float(np.linalg.norm(pos[:, :2] - true[:, :2], axis=1).max())
    return err, distance, q_end, tr.quat_wxyz[2 * (len(pos) - 1)]


@pytest.mark.parametrize("placement", ["foot", "ankle"])
def test_strapdown_of_ideal_signals_reproduces_the_path(placement: str) -> None:
    # 4096 Hz: the heel impact lasts 9 ms and starts with a jump in jerk
    err, distance, q_end, q_true = _strapdown_error(simulate(_scenario(placement), rate_hz=4096.0))
    assert distance > 8.0
    assert err < 0.005 * distance, (err, distance)
    # orientation at the end agrees too
    assert abs(float(np.dot(q_end, q_true))) > 1 - 1e-6


def test_ankle_variants_stay_consistent_and_change_the_motion() -> None:
    # other pivot height, sensor height and a soft-tissue wobble: the signals are still exact
    # derivatives of the truth (strapdown reproduces the path) and differ from the default shank
    variant = GaitParameters(ankle_height_m=0.10, shank_sensor_height_m=0.14, tissue_wobble_deg=1.5)
    r = simulate(_scenario("ankle"), rate_hz=4096.0, params=variant)
    tr = r.truth
    err, distance, _, _ = _strapdown_error(r)
    assert err < 0.005 * distance, (err, distance)
    base = simulate(_scenario("ankle"), rate_hz=4096.0)
    # the sensor sits higher: at rest it is 0.015 m + 0.05 m (cos 2°) further from the floor
    dz = float(tr.position_m[0, 2] - base.truth.position_m[0, 2])
    assert abs(dz - (0.015 + 0.05 * np.cos(np.radians(2.0)))) < 1e-3, dz
    # the wobble adds angular rate right after each contact, not in mid-swing
    ic = np.array([s.start_s for s in base.truth.stance_phases[1:]])  # every initial contact
    wob = GaitParameters(tissue_wobble_deg=1.5)
    rw = simulate(_scenario("ankle"), rate_hz=4096.0, params=wob)
    diff = np.linalg.norm(rw.ideal["gyro"] - base.ideal["gyro"], axis=1)
    near = np.zeros(len(r.t_s), bool)
    for t0 in ic:
        near |= (r.t_s >= t0) & (r.t_s < t0 + 0.45)
    assert diff[near].max() > 50.0  # deg/s: 1.5° at 12 Hz, peak rate ≈ 110 deg/s
    assert diff[~near].max() < 1e-6


def test_strapdown_catches_a_wrong_signal() -> None:
    # the same integration with a 1 % gyro scale error must fail the 0.5 % bound
    r = simulate(_scenario("foot"), rate_hz=1024.0)
    r.ideal["gyro"] *= 1.01
    err, distance, _, _ = _strapdown_error(r)
    assert err > 0.005 * distance


def test_foot_is_exactly_still_in_foot_flat_and_moves_otherwise() -> None:
    r = simulate(_scenario("foot"))
    model = r.model
    walking = 0
    for s in r.truth.stance_phases:
        t = np.linspace(s.still_start_s, s.still_end_s, 50)
        p, v, _a, _rot, om, _al = model.foot_point(t, INSTEP)
        assert np.all(v == 0.0) and np.all(om == 0.0)
        np.testing.assert_allclose(p, np.repeat(p[:1], len(p), axis=0), rtol=0, atol=1e-12)
        walking += 1
    assert walking >= 8
    # swing: the foot moves fast
    assert np.linalg.norm(r.truth.velocity_mps, axis=1).max() > 3.0


def test_ankle_is_never_quite_still_while_walking() -> None:
    r = simulate(_scenario("ankle"))
    st = r.truth.stance_phases[1:-1]  # walking stances (not the standing baselines)
    speeds = []
    for s in st:
        t = np.linspace(s.still_start_s, s.still_end_s, 50)
        state = r.model.evaluate(t)
        speeds.append(np.linalg.norm(state.velocity_mps, axis=1))
        assert np.degrees(np.linalg.norm(state.omega_radps, axis=1)).min() > 5.0
    sp = np.concatenate(speeds)
    assert sp.min() > 0.005  # never zero (slowest when stepping round on the spot) ...
    assert np.median(sp) > 0.05
    assert sp.max() < 0.25  # ... but small (documented bound)


def test_at_rest_accelerometer_reads_g_and_gyro_zero_without_errors() -> None:
    r = simulate(_scenario("foot", "none"))
    rest = r.t_s < 1.4
    np.testing.assert_allclose(
        np.linalg.norm(r.channels["accel_ln"][rest], axis=1), 9.81, rtol=0, atol=1e-9
    )
    np.testing.assert_allclose(r.channels["gyro"][rest], 0.0, atol=1e-9)


def test_at_rest_gyro_reads_the_configured_bias() -> None:
    sc = parse_scenario(
        WALK.format(placement="foot", noise="shimmer3", rate=51.2, cadence=100).replace(
            "seconds = 1.5", "seconds = 25", 1
        )
    )
    r = simulate(sc)
    rest = r.t_s < 24.0
    bias = np.array(ErrorModel().gyro_bias_dps)
    mean = r.channels["gyro"][rest].mean(axis=0)
    np.testing.assert_allclose(mean, bias, atol=0.01)
    assert np.abs(mean - bias).max() > 0  # there is noise
    sd = r.channels["gyro"][rest].std(axis=0)
    np.testing.assert_allclose(sd, 0.01 * np.sqrt(51.2 / 2), rtol=0.25)
    norm = np.linalg.norm(r.channels["accel_ln"][rest].mean(axis=0))
    assert norm == pytest.approx(9.81, abs=0.15)


def test_ranges_clip_the_low_noise_accelerometer_at_the_foot() -> None:
    r = simulate(_scenario("foot", "shimmer3"))
    lim = 2.0 * 9.81
    assert np.abs(r.channels["accel_ln"]).max() <= lim
    assert np.any(np.abs(r.channels["accel_ln"]) == lim)  # the foot exceeds 2 g
    assert np.abs(r.ideal["accel_ln"]).max() > lim
    assert np.abs(r.channels["accel_wr"]).max() < 16 * 9.81


def test_slow_walking_has_longer_stance() -> None:
    fast = simulate(_scenario("foot", cadence=100)).truth.stance_phases[2]
    slow = simulate(_scenario("foot", cadence=70)).truth.stance_phases[2]

    def frac(s, cad):
        return (s.end_s - s.start_s) / (120.0 / cad)

    assert frac(fast, 100) == pytest.approx(0.64, abs=0.03)
    assert frac(slow, 70) > frac(fast, 100) + 0.03
