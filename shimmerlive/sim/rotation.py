"""Rotations and rigid-body kinematics (pure numpy, vectorised over time).

Conventions: ENU navigation frame; a limb's Euler angles are ZYX (yaw about z, then pitch about
the new y, then roll about the new x), ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` maps limb-frame
vectors to ENU. Quaternions are (w, x, y, z), unit, scalar first.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def rot_zyx(yaw: FloatArray, pitch: FloatArray, roll: FloatArray) -> FloatArray:
    """Rotation matrices (N, 3, 3) from ZYX Euler angles in radians."""
    yaw, pitch, roll = np.broadcast_arrays(
        np.asarray(yaw, float), np.asarray(pitch, float), np.asarray(roll, float)
    )
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    r = np.empty((*yaw.shape, 3, 3))
    r[..., 0, 0] = cy * cp
    r[..., 0, 1] = cy * sp * sr - sy * cr
    r[..., 0, 2] = cy * sp * cr + sy * sr
    r[..., 1, 0] = sy * cp
    r[..., 1, 1] = sy * sp * sr + cy * cr
    r[..., 1, 2] = sy * sp * cr - cy * sr
    r[..., 2, 0] = -sp
    r[..., 2, 1] = cp * sr
    r[..., 2, 2] = cp * cr
    return r


def euler_kinematics(
    yaw: tuple[FloatArray, FloatArray, FloatArray],
    pitch: tuple[FloatArray, FloatArray, FloatArray],
    roll: tuple[FloatArray, FloatArray, FloatArray],
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Rotation (N,3,3), angular velocity and angular acceleration in ENU (N,3), rad/s and
    rad/s², from ZYX angles given as (value, rate, acceleration) triples of (N,) arrays."""
    (y, yd, ydd), (p, pd, pdd), (r, rd, rdd) = yaw, pitch, roll
    rot = rot_zyx(y, p, r)
    n = y.shape[0]
    ez = np.zeros((n, 3))
    ez[:, 2] = 1.0
    cy, sy = np.cos(y), np.sin(y)
    cp, sp = np.cos(p), np.sin(p)
    e2 = np.stack([-sy, cy, np.zeros(n)], axis=1)  # yawed y axis
    e1 = np.stack([cy * cp, sy * cp, -sp], axis=1)  # limb x axis
    w_zy = yd[:, None] * ez + pd[:, None] * e2
    omega = w_zy + rd[:, None] * e1
    de2 = yd[:, None] * np.stack([-cy, -sy, np.zeros(n)], axis=1)
    de1 = np.cross(w_zy, e1)
    alpha = ydd[:, None] * ez + pdd[:, None] * e2 + pd[:, None] * de2
    alpha = alpha + rdd[:, None] * e1 + rd[:, None] * de1
    return rot, omega, alpha


def rigid_point(
    p_ref: FloatArray,
    v_ref: FloatArray,
    a_ref: FloatArray,
    rot: FloatArray,
    omega: FloatArray,
    alpha: FloatArray,
    r_body: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Position, velocity, acceleration (N,3) of the body point at ``r_body`` (N,3 or 3,) from
    the reference point, in the body frame, given the body's rotation and rates (all ENU)."""
    r_w = np.einsum("nij,nj->ni", rot, np.broadcast_to(r_body, p_ref.shape))
    v = v_ref + np.cross(omega, r_w)
    a = a_ref + np.cross(alpha, r_w) + np.cross(omega, np.cross(omega, r_w))
    return p_ref + r_w, v, a


def quat_from_matrix(rot: FloatArray) -> FloatArray:
    """Unit quaternions (N,4) w,x,y,z (w >= 0) of rotation matrices (N,3,3)."""
    m = rot
    n = m.shape[0]
    q = np.empty((n, 4))
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    cand = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    k = np.argmax(cand, axis=1)
    for case in range(4):
        sel = k == case
        if not np.any(sel):
            continue
        a = m[sel]
        if case == 0:
            s = np.sqrt(1.0 + a[:, 0, 0] + a[:, 1, 1] + a[:, 2, 2]) * 2.0
            q[sel] = np.stack(
                [
                    0.25 * s,
                    (a[:, 2, 1] - a[:, 1, 2]) / s,
                    (a[:, 0, 2] - a[:, 2, 0]) / s,
                    (a[:, 1, 0] - a[:, 0, 1]) / s,
                ],
                axis=1,
            )
        elif case == 1:
            s = np.sqrt(1.0 + a[:, 0, 0] - a[:, 1, 1] - a[:, 2, 2]) * 2.0
            q[sel] = np.stack(
                [
                    (a[:, 2, 1] - a[:, 1, 2]) / s,
                    0.25 * s,
                    (a[:, 0, 1] + a[:, 1, 0]) / s,
                    (a[:, 0, 2] + a[:, 2, 0]) / s,
                ],
                axis=1,
            )
        elif case == 2:
            s = np.sqrt(1.0 + a[:, 1, 1] - a[:, 0, 0] - a[:, 2, 2]) * 2.0
            q[sel] = np.stack(
                [
                    (a[:, 0, 2] - a[:, 2, 0]) / s,
                    (a[:, 0, 1] + a[:, 1, 0]) / s,
                    0.25 * s,
                    (a[:, 1, 2] + a[:, 2, 1]) / s,
                ],
                axis=1,
            )
        else:
            s = np.sqrt(1.0 + a[:, 2, 2] - a[:, 0, 0] - a[:, 1, 1]) * 2.0
            q[sel] = np.stack(
                [
                    (a[:, 1, 0] - a[:, 0, 1]) / s,
                    (a[:, 0, 2] + a[:, 2, 0]) / s,
                    (a[:, 1, 2] + a[:, 2, 1]) / s,
                    0.25 * s,
                ],
                axis=1,
            )
    q[q[:, 0] < 0] *= -1.0
    return q / np.linalg.norm(q, axis=1, keepdims=True)
