"""A walk's trajectory against its known path (algorithms/pathfit.py)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from shimmerlive.algorithms.pathfit import MAX_LEGS, closest_points, fit_to_path

LOOP = np.array([[0, 0], [0, 8], [-8, 8], [0, 8], [0, 0]], dtype=float)  # the thesis path


def _along(path: np.ndarray, step_m: float = 1.0) -> np.ndarray:
    """Points every ``step_m`` along a polyline, its corners included."""
    out = [path[0]]
    for a, b in itertools.pairwise(path):
        n = max(1, round(float(np.hypot(*(b - a))) / step_m))
        out.extend(a + (b - a) * k / n for k in range(1, n + 1))
    return np.array(out)


def _turned(xy: np.ndarray, deg: float, shift: tuple[float, float]) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return xy @ np.array([[c, s], [-s, c]]) + np.array(shift)


def test_closest_points_lie_on_the_path():
    near = closest_points(np.array([[1.0, 4.0], [-4.0, 9.5], [-9.0, 8.0], [0.5, -1.0]]), LOOP)
    np.testing.assert_allclose(near, [[0, 4], [-4, 8], [-8, 8], [0, 0]])


def test_a_walk_on_its_path_at_any_heading_and_place_fits_it():
    walk = _turned(_along(LOOP), 123.0, (40.0, -7.0))
    fit = fit_to_path(walk, LOOP)
    assert fit is not None
    assert fit.rms_m < 1e-9 and fit.end_error_m < 1e-9
    assert fit.rotation_deg == pytest.approx(-123.0)


@pytest.mark.parametrize("first_m", [0.3, 0.8, 1.5])
def test_a_short_first_leg_does_not_turn_the_fit_off(first_m):
    """A first leg shorter than the metre the walk's heading is taken over: started from that
    leg's direction the fit settled 150° off (RMS 5.8 m for a walk exactly on its path)."""
    path = np.array([[0.0, 0.0], [0.0, first_m], [-4.0, first_m + 6.9], [-12.0, first_m + 6.9]])
    for deg in (0.0, 100.0, -140.0):
        fit = fit_to_path(_turned(_along(path, 0.5), deg, (2.0, -1.0)), path)
        assert fit is not None and fit.rms_m < 1e-6 and fit.end_error_m < 1e-6, (deg, fit)


@pytest.mark.parametrize("deg", [-170.0, -60.0, 0.0, 60.0, 170.0])
def test_a_long_walk_ends_as_far_past_the_path_s_end_as_it_is_long(deg):
    """A straight 20 m walked 5 % long ends 1 m past the end; the walk's shape is the path's,
    a little stretched (its RMS distance to the path: the metre past the end, over its points)."""
    path = np.array([[0.0, 0.0], [0.0, 20.0]])
    walk = _turned(_along(path) * 1.05, deg, (3.0, 3.0))
    fit = fit_to_path(walk, path)
    assert fit is not None
    assert fit.end_error_m == pytest.approx(1.0, abs=1e-6)
    assert fit.rms_m < 0.3


def test_drift_shows_in_both_figures():
    """A walk whose heading drifts 1° per metre round the loop: off the path by decimetres."""
    pts = _along(LOOP, 0.5)
    d = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    drifted = np.empty_like(pts)
    drifted[0] = pts[0]
    for k in range(1, len(pts)):
        step = pts[k] - pts[k - 1]
        a = math.radians(1.0 * d[k])
        c, s = math.cos(a), math.sin(a)
        drifted[k] = drifted[k - 1] + [c * step[0] - s * step[1], s * step[0] + c * step[1]]
    fit = fit_to_path(drifted, LOOP)
    assert fit is not None
    assert 0.2 < fit.rms_m < fit.end_error_m


def test_too_short_a_walk_or_path_has_no_fit():
    assert fit_to_path(np.array([[0.0, 0.0]]), LOOP) is None
    assert fit_to_path(np.array([[0.0, 0.0], [0.3, 0.2]]), LOOP) is None  # never 1 m away
    assert fit_to_path(_along(LOOP), np.array([[0.0, 0.0]])) is None
    assert fit_to_path(np.array([[0.0, 0.0], [np.nan, 2.0]]), LOOP) is None
    # a path of more legs than a gait protocol has is not fitted: the fit costs points × legs
    # on the analysis thread at the walk's end
    circle = np.c_[
        np.cos(np.linspace(0, 2 * np.pi, MAX_LEGS + 2)),
        np.sin(np.linspace(0, 2 * np.pi, MAX_LEGS + 2)),
    ]
    assert fit_to_path(_along(LOOP), circle) is None
    assert fit_to_path(_along(LOOP), circle[: MAX_LEGS + 1]) is not None
