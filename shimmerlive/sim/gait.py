"""Kinematics of one walking foot (and of the shank above it) with exact derivatives.

The model, in brief (details and figures in docs/simulator.md):

* The foot is a rigid body (frame: origin at the heel contact point, x to the toe, y left,
  z up). Each stance has an impact (the heel pad stops the heel in ``impact_s``), a heel rocker
  (the foot rotates about the heel down to flat), foot-flat (the foot does not move at all), and
  a toe rocker (the foot rotates about the ball of the foot, heel rising, and pivots about the
  vertical through the ball when the walker turns). In swing the ball of the foot follows a
  quintic from toe-off to the state that lands the heel on its next footprint, plus a
  clearance bump; pitch, yaw and roll are C2 splines through knots at the gait events.
* The shank is a rigid segment on the ankle joint (a fixed point of the foot); its sagittal
  inclination follows a C2 spline through knots at the gait events (forward rotation through
  stance, fast backward swing), plus a small quiet-standing sway.
* Sensor position, velocity, acceleration, orientation and angular rate follow analytically
  from these (rigid-body formulas), so the IMU signals are exact derivatives of the truth.

Only the sensor's own foot is simulated: the other foot's steps are implicit (a stride of this
foot is two steps). Everything is in the ENU frame; yaw is measured from east, counter-clockwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from shimmerlive.sim.rotation import euler_kinematics, rigid_point, rot_zyx
from shimmerlive.sim.scenario import Scenario, StandSegment, WalkSegment
from shimmerlive.sim.spline import (
    KnotSpline,
    Piecewise,
    hermite_coefficients,
)

FloatArray = npt.NDArray[np.float64]

# Foot geometry (foot frame, metres): heel contact point at the origin.
HEEL = np.array([0.0, 0.0, 0.0])
BALL = np.array([0.19, 0.0, 0.0])  # metatarsal heads: the toe-rocker pivot
ANKLE = np.array([0.07, 0.0, 0.085])  # ankle joint centre
INSTEP = np.array([0.13, 0.0, 0.075])  # where a foot sensor sits (top of the shoe)
# Shank sensor relative to the ankle joint, shank frame: above the malleoli, lateral side.
SHANK_SENSOR_HEIGHT_M = 0.09
SHANK_SENSOR_LATERAL_M = 0.045
NORTH = math.pi / 2


@dataclass(frozen=True, slots=True)
class GaitParameters:
    """Tunable parameters of the walking model (fractions are of the gait cycle)."""

    foot_flat_fraction: float = 0.12  # heel strike -> foot flat
    toe_rocker_fraction: float = 0.20  # heel off -> toe off
    impact_s: float = 0.009  # heel pad compression after initial contact (foot sensor)
    ankle_impact_s: float = 0.025  # the same seen through the soft tissue of the shank
    pivot_fraction: float = 0.3  # share of a stride's heading change done pivoting in stance
    stride_time_cv: float = 0.02
    stride_length_cv: float = 0.025
    lateral_jitter_m: float = 0.01
    yaw_jitter_deg: float = 1.0
    toe_off_pitch_deg: float = 62.0  # foot pitch (toe down) at toe off, at 1.3 m strides
    contact_pitch_deg: float = 24.0  # toe up at initial contact, at 1.3 m strides
    toe_off_rate_dps: float = 360.0  # toe-down pitch rate as the toe leaves the floor
    heel_contact_speed_mps: float = 1.05  # heel speed when it hits the floor (1.3 m strides)
    swing_ball_height_m: float = 0.045  # ball of the foot above the floor in mid swing
    swing_speed_ratio: float = 1.35  # mid-swing speed of the ball / its mean swing speed
    max_turn_per_stride_deg: float = 60.0
    standing_shank_deg: float = 2.0
    sway_amplitude_deg: tuple[float, float, float] = (0.2, 0.12, 0.06)
    sway_frequency_hz: tuple[float, float, float] = (0.13, 0.33, 0.6)
    # ankle placement: where the shank pivots and where the sensor sits on it
    ankle_height_m: float = 0.085  # ankle joint centre above the floor (the stance pivot)
    shank_sensor_height_m: float = SHANK_SENSOR_HEIGHT_M  # sensor above the joint, along the shank
    # soft tissue: after each heel strike the ankle sensor rocks about the joint in a decaying
    # oscillation, amplitude (deg) x (s/tau)² e^(2 - 2 s/tau) sin(2 pi f s); 0 = a rigid shank
    tissue_wobble_deg: float = 0.0
    tissue_wobble_hz: float = 12.0
    tissue_wobble_decay_s: float = 0.03


def stance_fraction(cadence_ppm: float) -> float:
    """Stance share of the gait cycle: 64 % at 100 steps/min, 1.5 points more per 10 steps/min
    slower (68.5 % at 70 ppm), within 55–72 %. Between textbook values (60–62 %) and the real
    gaitmap walk (67 % at 110 steps/min); see docs/simulator.md."""
    return min(0.72, max(0.55, 0.64 + 0.0015 * (100.0 - cadence_ppm)))


@dataclass(frozen=True, slots=True)
class Footprint:
    """Where the foot rests flat: the reference point's ground position and the yaw."""

    xy: tuple[float, float]
    yaw: float
    in_place: bool = False


@dataclass(slots=True)
class StanceTruth:
    start_s: float  # initial contact (or start of a standing period)
    end_s: float  # toe off (or end of the recording)
    still_start_s: float  # foot flat begins
    still_end_s: float  # heel off
    mid_s: float  # the instant strides are cut at


@dataclass(slots=True)
class WalkTruth:
    label: str
    target_ppm: float
    stride_length_m: float
    start_s: float
    end_s: float
    path_xy_m: list[tuple[float, float]]
    mids_s: list[float]  # the instants its strides are cut at (one more than strides)


@dataclass(slots=True)
class KinematicState:
    """True sensor state at times ``t_s``: position, velocity, acceleration (ENU), rotation
    sensor→ENU (N,3,3) and angular velocity (ENU, rad/s)."""

    t_s: FloatArray
    position_m: FloatArray
    velocity_mps: FloatArray
    acceleration_mps2: FloatArray
    rotation: FloatArray
    omega_radps: FloatArray


def _unit(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw), math.sin(yaw)])


def plan_footprints(
    walk: WalkSegment,
    start_xy: tuple[float, float],
    start_yaw: float,
    params: GaitParameters,
    rng: np.random.Generator,
) -> tuple[list[Footprint], list[float], list[tuple[float, float]], tuple[float, float], float]:
    """Footprints of the sensor foot along ``walk.path`` from a standing pose.

    Returns the footprints after each stride, each stride's nominal length, the nominal path
    vertices, and the nominal end position and heading. A turn of angle a is spread over
    m = max(2, ceil(|a| / 60°)) strides: the stride into the vertex turns a/m, m−2 strides turn
    on the spot, the stride out of the vertex turns the rest.
    """
    L = walk.effective_stride_length_m
    items: list[tuple[str, float]] = []
    for kind, amount in walk.path:  # merge consecutive turns
        if kind == "turn" and items and items[-1][0] == "turn":
            items[-1] = ("turn", items[-1][1] + amount)
        else:
            items.append((kind, amount))
    items = [it for it in items if not (it[0] == "turn" and abs(it[1]) < 1e-9)]

    def n_turn(a_deg: float) -> int:
        return max(2, math.ceil(abs(a_deg) / params.max_turn_per_stride_deg - 1e-9))

    pos = np.array(start_xy, float)
    hd = float(start_yaw)
    vertices = [(float(pos[0]), float(pos[1]))]
    fps: list[Footprint] = []
    lengths: list[float] = []
    jit_l = params.lateral_jitter_m
    jit_y = math.radians(params.yaw_jitter_deg)

    def add(xy: np.ndarray, yaw: float, nominal: float, in_place: bool = False) -> None:
        side = np.array([-math.sin(yaw), math.cos(yaw)])
        xy = xy + side * rng.normal(0.0, jit_l)
        fps.append(Footprint((float(xy[0]), float(xy[1])), yaw + rng.normal(0.0, jit_y), in_place))
        lengths.append(nominal)

    legs = [i for i, it in enumerate(items) if it[0] == "straight"]
    first_leg, last_leg = legs[0], legs[-1]
    for i, (what, amount) in enumerate(items):
        if what == "turn":
            a = math.radians(amount)
            m = n_turn(amount)
            leading = i < first_leg
            j0 = 1 if leading else 2  # the arriving stride already turned a/m
            j1 = m if i > last_leg else m - 1  # a departing stride turns the last a/m
            for j in range(j0, j1 + 1):
                add(pos.copy(), hd + a * j / m, 0.0, in_place=True)
            hd += a
            continue
        d = amount
        turn_before = i > 0 and items[i - 1][0] == "turn"
        turn_after = i + 1 < len(items) and items[i + 1][0] == "turn"

        def weights(
            n: int, tb: bool = turn_before, ta: bool = turn_after, ii: int = i
        ) -> np.ndarray:
            w = np.ones(n)
            if tb:
                w[0] *= 0.75
            elif ii == first_leg:
                w[0] *= 0.6  # gait initiation
            if ta:
                w[-1] *= 0.75
            elif ii == last_leg:
                w[-1] *= 0.6  # gait termination
            return w

        best = min(range(1, max(2, int(d / L) + 3)), key=lambda n: abs(d / weights(n).sum() - L))
        w = weights(best) * (1.0 + params.stride_length_cv * rng.standard_normal(best))
        w = np.clip(w, 0.2, None)
        seg_len = d * w / w.sum()
        cum = np.cumsum(seg_len)
        direction = _unit(hd)
        a_next = math.radians(items[i + 1][1]) if turn_after else 0.0
        m_next = n_turn(items[i + 1][1]) if turn_after else 1
        for j in range(best):
            yaw = hd + (a_next / m_next if (turn_after and j == best - 1) else 0.0)
            add(pos + direction * cum[j], yaw, float(seg_len[j]))
        pos = pos + direction * d
        vertices.append((float(pos[0]), float(pos[1])))
    return fps, lengths, vertices, (float(pos[0]), float(pos[1])), hd


@dataclass
class _Builder:
    """Accumulates knots and reference-point pieces while the session is laid out."""

    params: GaitParameters
    r_ref: np.ndarray  # foot-frame point that footprints place (z = 0)
    yaw: KnotSpline = field(default_factory=KnotSpline)
    pitch: KnotSpline = field(default_factory=KnotSpline)
    roll: KnotSpline = field(default_factory=KnotSpline)
    shank: KnotSpline = field(default_factory=KnotSpline)
    shank_zero_acc: set[int] = field(default_factory=set)
    # reference pieces: (t0, t1, kind, data); kinds: "fixed" (ref id, point) or
    # "impact" (heel) or "swing" (ball; end state resolved after the angle splines exist)
    pieces: list[tuple[float, float, str, dict]] = field(default_factory=list)

    def heel_of(self, fp: Footprint) -> np.ndarray:
        rz = rot_zyx(np.array(fp.yaw), np.array(0.0), np.array(0.0))
        return np.array([fp.xy[0], fp.xy[1], 0.0]) - rz @ self.r_ref

    def ball_of(self, fp: Footprint) -> np.ndarray:
        rz = rot_zyx(np.array(fp.yaw), np.array(0.0), np.array(0.0))
        return self.heel_of(fp) + rz @ BALL

    def shank_knot(
        self, t: float, deg: float, rate_dps: float = 0.0, zero_acc: bool = False
    ) -> None:
        self.shank.add(t, math.radians(deg), math.radians(rate_dps))
        if zero_acc:
            self.shank_zero_acc.add(len(self.shank.knots) - 1)


class WalkModel:
    """The laid-out session: gait events, footprints and C2 trajectories; call
    :meth:`evaluate` for the exact sensor state at any times."""

    def __init__(
        self, scenario: Scenario, rng: np.random.Generator, params: GaitParameters | None = None
    ) -> None:
        self.params = params or GaitParameters()
        self.placement = scenario.sensor.placement
        self.side_sign = 1.0 if scenario.sensor.side == "right" else -1.0
        p = self.params
        r_shank = np.array([0.0, -self.side_sign * SHANK_SENSOR_LATERAL_M, p.shank_sensor_height_m])
        self.r_shank_sensor = r_shank
        self.ankle = np.array([ANKLE[0], ANKLE[1], p.ankle_height_m])
        if self.placement == "foot":
            r_ref = np.array([INSTEP[0], INSTEP[1], 0.0])
        else:
            rs = rot_zyx(np.array(0.0), np.array(math.radians(p.standing_shank_deg)), np.array(0.0))
            top = self.ankle + rs @ r_shank
            r_ref = np.array([top[0], top[1], 0.0])
        self.r_ref = r_ref
        mr, mp, my = (math.radians(v) for v in scenario.sensor.mount_rpy_deg)
        self.r_mount = rot_zyx(np.array(my), np.array(mp), np.array(mr))
        self.sway_phase = rng.uniform(0.0, 2.0 * math.pi, 3)
        b = _Builder(p, r_ref)
        self.stances: list[StanceTruth] = []
        self.walks: list[WalkTruth] = []
        self._contacts: list[float] = []  # initial contacts (start of each soft-tissue wobble)
        self._layout(scenario, rng, b)
        self._ic = np.array(sorted(self._contacts))
        self._finish(b)

    # ------------------------------------------------------------------ layout
    def _layout(self, scenario: Scenario, rng: np.random.Generator, b: _Builder) -> None:
        p = self.params
        fp = Footprint((0.0, 0.0), NORTH)
        nominal_xy, nominal_yaw = (0.0, 0.0), NORTH
        t = 0.0
        stand_deg = p.standing_shank_deg
        # standing at the start
        b.yaw.add(0.0, fp.yaw)
        b.pitch.add(0.0, 0.0)
        b.roll.add(0.0, 0.0)
        b.shank_knot(0.0, stand_deg, zero_acc=True)
        stance = StanceTruth(0.0, math.nan, 0.0, math.nan, math.nan)
        piece_start = 0.0  # the current fixed-heel piece starts here
        lag = scenario.sensor.lag_strides  # the other foot: steps off this much later
        late = 0.0  # how much later than the scenario's timeline this foot stopped
        for seg in scenario.segments:
            if isinstance(seg, StandSegment):
                # the stand after a walk the foot ended late is as much shorter (never shorter
                # than a few samples), so every later segment starts on the scenario's time
                taken = min(late, max(0.0, seg.seconds - 0.05))
                t += seg.seconds - taken
                late -= taken
                continue
            assert isinstance(seg, WalkSegment)
            fps, lengths, vertices, nominal_xy, nominal_yaw = plan_footprints(
                seg, nominal_xy, nominal_yaw, p, rng
            )
            n = len(fps)
            T_nom = 120.0 / seg.cadence_ppm
            S = stance_fraction(seg.cadence_ppm)
            r = p.toe_rocker_fraction
            f_ff = p.foot_flat_fraction
            T = T_nom * (1.0 + p.stride_time_cv * rng.standard_normal(n))
            T = np.where([f.in_place for f in fps], T * 1.15, T)
            walk_start = t
            # a stand too short to take up the last walk's lateness leaves this foot late
            # already: that much less lag, so each walk steps off lag_strides behind the
            # scenario's timeline
            carried = min(late, lag * T_nom)
            late -= carried
            lead = (0.35 + lag) * T_nom - carried
            ho = t + lead
            ic = ho - (S - r) * T[0]  # virtual contact of the standing foot
            # shank leans forward before the first heel off
            b.shank_knot(walk_start, stand_deg, zero_acc=True)
            stance.end_s = ic + S * T[0]
            stance.still_end_s = ho
            stance.mid_s = ic + 0.5 * S * T[0]
            mids = [stance.mid_s]
            self.stances.append(stance)
            # fixed heel until heel off
            b.pieces.append((piece_start, ho, "fixed", {"ref": 0, "point": b.heel_of(fp)}))
            yaw_prev = fp.yaw
            for k in range(n):
                nxt = fps[k]
                Tk = float(T[k])
                g = min(1.4, max(0.12, lengths[k] / 1.3))
                tc = ic + S * Tk
                ic_next = ic + Tk
                T_next = float(T[k + 1]) if k + 1 < n else T_nom
                ff_next = ic_next + f_ff * T_next
                ho_next = ic_next + (S - r) * T_next
                t_sw = ic_next - tc
                ms = tc + 0.5 * t_sw
                # --- yaw: pivot about the ball in the toe rocker, the rest in swing, plus
                # the foot's internal/external rotation in swing (mirrored left/right)
                sgn = self.side_sign
                dyaw = nxt.yaw - yaw_prev
                w_tc = dyaw / (ic_next - ho)
                b.yaw.add(ho, yaw_prev)
                b.yaw.add(
                    tc, yaw_prev + p.pivot_fraction * dyaw + math.radians(5.0 * g) * sgn, w_tc
                )
                b.yaw.add(ms, yaw_prev + 0.65 * dyaw - math.radians(4.0 * g) * sgn, w_tc)
                b.yaw.add(ic_next, nxt.yaw)
                # --- pitch (positive = toe down). The foot leaves the floor still rotating
                # toe-down fast, snaps back, crosses swing at a near-constant rate and lands
                # toe-up; the heel rocker brings it flat.
                th_tc = math.radians(max(10.0, p.toe_off_pitch_deg * g))
                th_ic = -math.radians(max(3.0, p.contact_pitch_deg * g))
                t_hr = f_ff * T_next
                w_tc_p = math.radians(p.toe_off_rate_dps) * min(1.0, g) * (1.09 / Tk)
                # ramps of 15 % and 20 % of swing around a constant-rate middle
                w_plateau = ((th_ic - th_tc) / t_sw - 0.075 * w_tc_p) / 0.825
                a_tc = (w_plateau - w_tc_p) / (0.12 * t_sw)
                b.pitch.add(ho, 0.0)
                b.pitch.add(tc, th_tc, w_tc_p, a_tc)
                t_a, t_b = tc + 0.15 * t_sw, tc + 0.8 * t_sw
                b.pitch.add(t_a, th_tc + 0.5 * (w_tc_p + w_plateau) * 0.15 * t_sw, w_plateau)
                b.pitch.add(t_b, th_ic - 0.5 * w_plateau * 0.2 * t_sw, w_plateau)
                b.pitch.add(ic_next, th_ic, 0.0, -th_ic * 12.0 / (t_hr * t_hr))
                b.pitch.add(ff_next, 0.0)
                # --- roll (frontal plane), mirrored for the left foot: everted at toe off,
                # inverted at contact (lands on the lateral heel), flat at foot flat
                b.roll.add(ho, 0.0)
                b.roll.add(tc, -math.radians(16.0 * g) * sgn)
                b.roll.add(ms, 0.0, math.radians(30.0 * g) / t_sw * sgn)
                b.roll.add(ic_next, math.radians(12.0 * g) * sgn)
                b.roll.add(ff_next, 0.0)
                # --- shank inclination (positive = knee ahead of the ankle)
                c = 1.2 / Tk
                b.shank_knot(ho, 10.0 * g, 75.0 * g * c)
                b.shank_knot(tc, 38.0 * g, 90.0 * g * c)
                pk = tc + 0.12 * t_sw
                tsw = tc + 0.92 * t_sw
                b.shank_knot(pk, 44.0 * g)
                b.shank_knot(tc + 0.55 * t_sw, 11.0 * g, -1.75 * (66.0 * g) / (tsw - pk))
                b.shank_knot(tsw, -22.0 * g)
                b.shank_knot(ic_next, -18.0 * g, 25.0 * g * c)
                b.shank_knot(ff_next, -10.0 * g, 60.0 * g * c)
                # --- reference pieces
                ball = b.ball_of(fps[k - 1] if k > 0 else fp)
                b.pieces.append((ho, tc, "fixed", {"ref": 1, "point": ball}))
                heel_land = b.heel_of(nxt)
                fwd = np.array([math.cos(nxt.yaw), math.sin(nxt.yaw), 0.0])
                v_heel = (
                    p.heel_contact_speed_mps
                    * min(1.0, g)
                    * (0.6 * fwd + np.array([0.0, 0.0, -0.8]))
                )
                tau = p.impact_s if self.placement == "foot" else p.ankle_impact_s
                heel_ic = heel_land - v_heel * tau / 2.0
                b.pieces.append(
                    (
                        tc,
                        ic_next,
                        "swing",
                        {
                            "ball0": ball,
                            "heel_ic": heel_ic,
                            "v_heel": v_heel,
                            "lift": p.swing_ball_height_m * min(1.0, 0.4 + g),
                        },
                    )
                )
                b.pieces.append(
                    (
                        ic_next,
                        ic_next + tau,
                        "impact",
                        {"heel_ic": heel_ic, "v_heel": v_heel, "heel_land": heel_land},
                    )
                )
                self._contacts.append(ic_next)
                # next stance
                stance_end = ic_next + S * T_next
                stance = StanceTruth(
                    ic_next, stance_end, ff_next, ho_next, ic_next + 0.5 * S * T_next
                )
                mids.append(stance.mid_s)
                piece_start = ic_next + tau
                if k + 1 < n:
                    self.stances.append(stance)
                    b.pieces.append((piece_start, ho_next, "fixed", {"ref": 0, "point": heel_land}))
                    piece_start = ho_next
                ho, ic, yaw_prev = ho_next, ic_next, nxt.yaw
            # after the last contact the foot stays flat; the shank settles
            last_ff = stance.still_start_s
            walk_end = last_ff + 0.35 * T_nom
            b.yaw.add(walk_end, yaw_prev)
            b.pitch.add(walk_end, 0.0)
            b.roll.add(walk_end, 0.0)
            b.shank_knot(walk_end, stand_deg, zero_acc=True)
            stance.end_s = math.nan
            stance.still_end_s = math.nan
            self.walks.append(
                WalkTruth(
                    label=seg.label,
                    target_ppm=seg.cadence_ppm,
                    stride_length_m=seg.effective_stride_length_m,
                    start_s=walk_start,
                    end_s=walk_end,
                    path_xy_m=vertices,
                    mids_s=mids,
                )
            )
            fp = fps[-1]
            t = walk_end
            late += lag * T_nom
        self.duration_s = t
        stance.end_s = t
        stance.still_end_s = t
        if math.isnan(stance.mid_s):
            stance.mid_s = 0.5 * (stance.start_s + t)
        self.stances.append(stance)
        b.pieces.append(
            (piece_start, max(t, piece_start + 1e-3), "fixed", {"ref": 0, "point": b.heel_of(fp)})
        )
        b.yaw.add(t + 1.0, fp.yaw)
        b.pitch.add(t + 1.0, 0.0)
        b.roll.add(t + 1.0, 0.0)
        b.shank_knot(t + 1.0, stand_deg, zero_acc=True)

    # ------------------------------------------------------------------ finish
    def _finish(self, b: _Builder) -> None:
        self._yaw = b.yaw.build()
        self._pitch = b.pitch.build()
        self._roll = b.roll.build()
        b.shank.set_fd_accelerations(b.shank_zero_acc)
        self._shank = b.shank.build()
        # resolve swing end states: ball state at initial contact from the heel's state
        swings = [pc for pc in b.pieces if pc[2] == "swing"]
        if swings:
            t_ic = np.array([pc[1] for pc in swings])
            rot, om, al = self._foot_angles(t_ic)
            heel_p = np.array([pc[3]["heel_ic"] for pc in swings])
            heel_v = np.array([pc[3]["v_heel"] for pc in swings])
            bp, bv, ba = rigid_point(
                heel_p, heel_v, np.zeros_like(heel_p), rot, om, al, BALL - HEEL
            )
        pieces = []
        refs = []
        zero = np.zeros(3)
        j = 0
        for t0, t1, kind, d in b.pieces:
            if t1 <= t0 + 1e-9:
                continue
            if kind == "fixed":
                c = hermite_coefficients(d["point"], zero, zero, d["point"], zero, zero, t1 - t0)
                refs.append(d["ref"])
            elif kind == "impact":
                c = hermite_coefficients(
                    d["heel_ic"], d["v_heel"], zero, d["heel_land"], zero, zero, t1 - t0
                )
                refs.append(0)
            else:  # swing: two quintics through a mid-swing state (flat speed profile)
                tm = 0.5 * (t0 + t1)
                pm = 0.5 * (d["ball0"] + bp[j])
                pm[2] = d["lift"]
                vm = self.params.swing_speed_ratio * (bp[j] - d["ball0"]) / (t1 - t0)
                vm[2] = 0.0
                c = hermite_coefficients(d["ball0"], zero, zero, pm, vm, zero, tm - t0)
                pieces.append((t0, tm, c))
                refs.append(1)
                c = hermite_coefficients(pm, vm, zero, bp[j], bv[j], ba[j], t1 - tm)
                t0 = tm
                refs.append(1)
                j += 1
            pieces.append((t0, t1, c))
        self._ref = Piecewise.from_pieces(pieces, 3)
        self._ref_id = np.array(refs)

    # ------------------------------------------------------------------ evaluation
    def _foot_angles(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        y = self._yaw.evaluate(t)
        p = self._pitch.evaluate(t)
        r = self._roll.evaluate(t)
        return euler_kinematics(
            (y[0][:, 0], y[1][:, 0], y[2][:, 0]),
            (p[0][:, 0], p[1][:, 0], p[2][:, 0]),
            (r[0][:, 0], r[1][:, 0], r[2][:, 0]),
        )

    def _sway(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        v = np.zeros_like(t)
        d1 = np.zeros_like(t)
        d2 = np.zeros_like(t)
        if self.placement != "ankle":
            return v, d1, d2
        for a_deg, f, ph in zip(
            self.params.sway_amplitude_deg,
            self.params.sway_frequency_hz,
            self.sway_phase,
            strict=True,
        ):
            a = math.radians(a_deg)
            w = 2.0 * math.pi * f
            v += a * np.sin(w * t + ph)
            d1 += a * w * np.cos(w * t + ph)
            d2 -= a * w * w * np.sin(w * t + ph)
        return v, d1, d2

    def foot_point(
        self, t: FloatArray, r_body: np.ndarray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """Position, velocity, acceleration of a foot-frame point, and the foot's rotation,
        angular velocity and angular acceleration (ENU)."""
        t = np.asarray(t, float)
        rot, om, al = self._foot_angles(t)
        pr, vr, ar = self._ref.evaluate(t)
        k = np.clip(np.searchsorted(self._ref.t0, t, side="right") - 1, 0, len(self._ref_id) - 1)
        ref_pt = np.where((self._ref_id[k] == 1)[:, None], BALL[None, :], HEEL[None, :])
        p, v, a = rigid_point(pr, vr, ar, rot, om, al, r_body[None, :] - ref_pt)
        return p, v, a, rot, om, al

    def _wobble(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Soft-tissue rocking of the ankle sensor after the last initial contact, with exact
        derivatives: A E(s) sin(w s), E(s) = u² e^(2 − 2u), u = s/tau, s = time since contact.
        E peaks at 1 when s = tau; E and its first two derivatives are zero at contact, so the
        angular acceleration does not jump (a jump between two samples would bias any
        integration by half a sample of it)."""
        z = np.zeros_like(t)
        p = self.params
        if self.placement != "ankle" or p.tissue_wobble_deg == 0.0 or len(self._ic) == 0:
            return z, z.copy(), z.copy()
        k = np.searchsorted(self._ic, t, side="right") - 1
        s = np.where(k >= 0, t - self._ic[np.maximum(k, 0)], -1.0)
        on = (s >= 0.0) & (s < 15.0 * p.tissue_wobble_decay_s)
        tau = p.tissue_wobble_decay_s
        u = np.where(on, s, 0.0) / tau
        w = 2.0 * math.pi * p.tissue_wobble_hz
        a = math.radians(p.tissue_wobble_deg) * on
        ex = np.exp(2.0 - 2.0 * u)
        e0 = u * u * ex
        e1 = 2.0 * u * (1.0 - u) * ex / tau
        e2 = 2.0 * (1.0 - 4.0 * u + 2.0 * u * u) * ex / (tau * tau)
        ws = w * u * tau
        sn, cs = np.sin(ws), np.cos(ws)
        return (
            a * e0 * sn,
            a * (e1 * sn + e0 * w * cs),
            a * (e2 * sn + 2.0 * e1 * w * cs - e0 * w * w * sn),
        )

    def shank_angle(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Shank inclination (rad, positive = knee ahead of the ankle) with its derivatives,
        including quiet-standing sway and the soft-tissue wobble after heel strikes."""
        t = np.asarray(t, float)
        s0, s1, s2 = self._shank.evaluate(t)
        w0, w1, w2 = self._sway(t)
        x0, x1, x2 = self._wobble(t)
        return s0[:, 0] + w0 + x0, s1[:, 0] + w1 + x1, s2[:, 0] + w2 + x2

    def evaluate(self, t: FloatArray) -> KinematicState:
        """Exact sensor state at sensor times ``t`` (s)."""
        t = np.asarray(t, float)
        if self.placement == "foot":
            p, v, a, rot, om, _al = self.foot_point(t, INSTEP)
        else:
            pj, vj, aj, _rf, _omf, _alf = self.foot_point(t, self.ankle)
            yv, yd, ydd = (x[:, 0] for x in self._yaw.evaluate(t))
            b0, b1, b2 = self.shank_angle(t)
            zero = np.zeros_like(t)
            rot, om, al = euler_kinematics((yv, yd, ydd), (b0, b1, b2), (zero, zero, zero))
            p, v, a = rigid_point(pj, vj, aj, rot, om, al, self.r_shank_sensor)
        rot_s = rot @ self.r_mount
        return KinematicState(t, p, v, a, rot_s, om)
