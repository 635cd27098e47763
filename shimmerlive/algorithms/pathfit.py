"""A walk's trajectory against the path it was asked to walk (pure: numpy only).

A protocol's walk may give its path (docs/panel.md, "Protocol files"). A walk is started on the
path's start; without a compass its heading is free. :func:`fit_to_path` turns the walk's
positions about their start to lie as close as they can to the path (the rotation that
minimises the summed squared distances to the path, by alternating closest points and the
best rotation, from a start along the path's first leg) and gives:

- ``rms_m``: the RMS distance of the turned positions to the path: how well the walk's shape
  follows the path;
- ``end_error_m``: the distance from the turned walk's end to the path's end: how far the
  estimate ended from where the subject did (on a closed loop, the closure error measured
  against the path rather than against the walk's own start).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from shimmerlive.records import FloatArray, Stride

#: the walk's first heading is taken from its first position this far from its start (m)
FIRST_LEG_M = 1.0
ITERATIONS = 50
#: a path of more legs is not fitted (a walk's end must not stall the live analysis: the
#: fit costs points × legs; a gait protocol's path has tens of legs)
MAX_LEGS = 200
#: the rotation is found on at most this many of the walk's positions, evenly spread
FIT_POINTS = 500
#: point-segment pairs worked on at once by :func:`closest_points`
PAIRS_PER_PIECE = 100_000


@dataclass(frozen=True, slots=True)
class PathFit:
    rms_m: float
    end_error_m: float
    rotation_deg: float  # how far the walk was turned (positive left)


def stride_start_xy(stride: Stride) -> FloatArray:
    """Where a stride began: its end minus its displacement (its end when that is not known)."""
    h = math.radians(stride.heading_deg)
    d = stride.length_m * np.array([math.cos(h), math.sin(h)])
    out: FloatArray = np.asarray(stride.position_xy_m, dtype=float) - (
        d if np.all(np.isfinite(d)) else 0.0
    )
    return out


def closest_points(points: FloatArray, path: FloatArray) -> FloatArray:
    """For each of ``points`` (n × 2) the nearest point of the polyline ``path`` (m × 2), in
    pieces of points so that a long path (a circle in 1 m legs) holds memory to a few MB."""
    a, b = path[:-1], path[1:]
    ab = b - a  # (m-1) × 2
    length2 = np.einsum("ij,ij->i", ab, ab)
    safe = np.where(length2 > 0, length2, 1.0)
    out: FloatArray = np.empty_like(points, dtype=float)
    per = max(1, PAIRS_PER_PIECE // max(1, len(ab)))
    for lo in range(0, len(points), per):
        pts = points[lo : lo + per]
        rel = pts[:, None, :] - a[None, :, :]  # k × (m-1) × 2
        s = np.einsum("nij,ij->ni", rel, ab) / safe
        s = np.clip(np.where(length2 > 0, s, 0.0), 0.0, 1.0)
        foot = a[None, :, :] + s[:, :, None] * ab[None, :, :]
        diff = pts[:, None, :] - foot
        best = np.argmin(np.einsum("nij,nij->ni", diff, diff), axis=1)
        out[lo : lo + per] = foot[np.arange(len(pts)), best]
    return out


def first_heading(
    path_xy_m: FloatArray | Sequence[Sequence[float]], within_m: float = 2.0
) -> float | None:
    """Direction (rad from east) from a path's start to where it first gets ``within_m`` from
    its start (its farthest point when it never does): the direction the map turns a unit's
    first ``within_m`` to, the same chord on both. ``None`` for a path that never leaves its
    start. (The first leg's direction, taken before, turned a path whose first leg is shorter
    than ``within_m`` by the corner after it: a 1 m leg then a 90° turn drew the walk 70° off.)"""
    pts = np.asarray(path_xy_m, dtype=float).reshape(-1, 2)
    if len(pts) < 2:
        return None
    rel = pts - pts[0]
    far = np.hypot(rel[:, 0], rel[:, 1])
    if float(far.max()) <= 1e-6:
        return None
    k = int(np.argmax(far >= within_m)) if float(far.max()) >= within_m else int(np.argmax(far))
    point = rel[k]
    if k > 0 and far[k] > within_m:  # on the leg into it: where that leg crosses within_m
        a, d = rel[k - 1], rel[k] - rel[k - 1]
        # |a + s d| = within_m for s in (0, 1]: the larger root of a quadratic in s
        qa, qb, qc = float(d @ d), 2.0 * float(a @ d), float(a @ a) - within_m**2
        s = (-qb + math.sqrt(max(qb * qb - 4.0 * qa * qc, 0.0))) / (2.0 * qa)
        point = a + min(max(s, 0.0), 1.0) * d
    return math.atan2(float(point[1]), float(point[0]))


def fit_to_path(positions: FloatArray, path: FloatArray) -> PathFit | None:
    """The walk's ``positions`` (n × 2, its start first; metres, any heading) turned about
    their start, put on ``path``'s start (m × 2), to lie closest to the path. ``None`` when
    either is too short to fit (under 2 points, or no point 1 m from the start), or the path
    has more than :data:`MAX_LEGS` legs."""
    p = np.asarray(positions, dtype=float).reshape(-1, 2)
    q = np.asarray(path, dtype=float).reshape(-1, 2)
    if len(p) < 2 or not 2 <= len(q) <= MAX_LEGS + 1 or not np.all(np.isfinite(p)):
        return None
    rel = p - p[0]
    reach = np.hypot(rel[:, 0], rel[:, 1])
    far = np.nonzero(reach >= FIRST_LEG_M)[0]
    if not len(far):
        return None
    walked = rel[far[0]]
    # from the path's chord of the same length (its first leg's direction was a poor start
    # when that leg is shorter: the fit settled on a rotation 150° off)
    chord = first_heading(q, within_m=float(reach[far[0]]))
    if chord is None:
        return None
    theta = chord - math.atan2(walked[1], walked[0])
    target = q - q[0]
    some = rel[np.unique(np.linspace(0, len(rel) - 1, min(len(rel), FIT_POINTS)).astype(int))]
    for _ in range(ITERATIONS):
        turned = _turn(some, theta)
        near = closest_points(turned, target)
        # the best rotation about the start of ``rel`` onto ``near``
        step = math.atan2(
            float(np.sum(turned[:, 0] * near[:, 1] - turned[:, 1] * near[:, 0])),
            float(np.sum(turned[:, 0] * near[:, 0] + turned[:, 1] * near[:, 1])),
        )
        theta += step
        if abs(step) < 1e-9:
            break
    turned = _turn(rel, theta)
    near = closest_points(turned, target)
    rms = math.sqrt(float(np.mean(np.sum((turned - near) ** 2, axis=1))))
    end = float(np.hypot(*(turned[-1] - target[-1])))
    angle = (math.degrees(theta) + 180.0) % 360.0 - 180.0
    return PathFit(rms_m=rms, end_error_m=end, rotation_deg=angle)


def _turn(xy: FloatArray, theta: float) -> FloatArray:
    c, s = math.cos(theta), math.sin(theta)
    out: FloatArray = xy @ np.array([[c, s], [-s, c]])
    return out
