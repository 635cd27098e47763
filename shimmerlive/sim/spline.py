"""Piecewise polynomial trajectories with exact first and second derivatives.

Every degree of freedom of the simulated limb (angles, reference-point coordinates) is a
sequence of polynomial pieces in the normalised time ``s = (t - t0) / (t1 - t0)``. Pieces are
built as quintic Hermite interpolants between two states (value, rate, acceleration), so a chain
of pieces that share their end states is C2; an optional ``s^3 (1 - s)^3`` bump (degree 6) can be
added to a piece without changing its end states (used for foot clearance).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

_DEGREE = 6  # quintic Hermite plus the degree-6 bump
_BUMP = np.array([0.0, 0.0, 0.0, 1.0, -3.0, 3.0, -1.0]) * 64.0  # peak 1 at s = 0.5


def hermite_coefficients(
    p0: FloatArray,
    v0: FloatArray,
    a0: FloatArray,
    p1: FloatArray,
    v1: FloatArray,
    a1: FloatArray,
    duration_s: float,
) -> FloatArray:
    """Coefficients (7, D) in ``s`` of the quintic that joins state 0 to state 1 in
    ``duration_s`` (rates in units/s, accelerations in units/s²)."""
    h = float(duration_s)
    p0, v0, a0 = np.asarray(p0, float), np.asarray(v0, float) * h, np.asarray(a0, float) * h * h
    p1, v1, a1 = np.asarray(p1, float), np.asarray(v1, float) * h, np.asarray(a1, float) * h * h
    d = p1 - p0
    c = np.zeros((_DEGREE + 1, *np.shape(p0)))
    c[0] = p0
    c[1] = v0
    c[2] = a0 / 2.0
    c[3] = 10.0 * d - 6.0 * v0 - 4.0 * v1 - (3.0 * a0 - a1) / 2.0
    c[4] = -15.0 * d + 8.0 * v0 + 7.0 * v1 + (3.0 * a0 - 2.0 * a1) / 2.0
    c[5] = 6.0 * d - 3.0 * (v0 + v1) - (a0 - a1) / 2.0
    return c


def bump_coefficients(amplitude: FloatArray) -> FloatArray:
    """Coefficients (7, D) of ``amplitude * 64 s^3 (1-s)^3``: zero value, rate and acceleration
    at both ends, ``amplitude`` at the middle."""
    amplitude = np.asarray(amplitude, float)
    return _BUMP.reshape((-1,) + (1,) * amplitude.ndim) * amplitude


@dataclass(frozen=True, slots=True)
class Piecewise:
    """Polynomial pieces over consecutive intervals ``[t0[k], t1[k]]``.

    ``coef`` has shape (K, 7, D). Outside the covered span the value of the nearest end is held
    with zero derivatives (all trajectories start and end at rest).
    """

    t0: FloatArray
    t1: FloatArray
    coef: FloatArray

    @staticmethod
    def from_pieces(pieces: Sequence[tuple[float, float, FloatArray]], dim: int) -> Piecewise:
        if not pieces:
            raise ValueError("no pieces")
        t0 = np.array([p[0] for p in pieces], float)
        t1 = np.array([p[1] for p in pieces], float)
        coef = np.stack([np.asarray(p[2], float).reshape(_DEGREE + 1, dim) for p in pieces])
        if np.any(t1 <= t0) or np.any(t0[1:] < t1[:-1] - 1e-9):
            raise ValueError("pieces must be ordered and not overlap")
        return Piecewise(t0, t1, coef)

    def evaluate(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Value, first and second time derivative at times ``t`` (N,), each (N, D)."""
        t = np.asarray(t, float)
        k = np.clip(np.searchsorted(self.t0, t, side="right") - 1, 0, len(self.t0) - 1)
        t0, t1 = self.t0[k], self.t1[k]
        h = t1 - t0
        s = (t - t0) / h
        inside = (s >= 0.0) & (s <= 1.0)
        s = np.clip(s, 0.0, 1.0)
        c = self.coef[k]  # (N, 7, D)
        powers = s[:, None] ** np.arange(_DEGREE + 1)[None, :]  # (N, 7)
        j = np.arange(_DEGREE + 1, dtype=float)
        d1p = np.zeros_like(powers)
        d1p[:, 1:] = powers[:, :-1] * j[1:]
        d2p = np.zeros_like(powers)
        d2p[:, 2:] = powers[:, :-2] * (j[2:] * (j[2:] - 1.0))
        val = np.einsum("nj,njd->nd", powers, c)
        d1 = np.einsum("nj,njd->nd", d1p, c) / h[:, None]
        d2 = np.einsum("nj,njd->nd", d2p, c) / (h * h)[:, None]
        # between pieces (gaps) and outside: hold the value, derivatives zero
        d1[~inside] = 0.0
        d2[~inside] = 0.0
        return val, d1, d2


class KnotSpline:
    """A scalar C2 trajectory through knots ``(t, value, rate, acceleration)``.

    Knots at (nearly) the same time are merged, keeping the later one.
    """

    def __init__(self) -> None:
        self._knots: list[tuple[float, float, float, float]] = []

    def add(self, t: float, value: float, rate: float = 0.0, accel: float = 0.0) -> None:
        if self._knots and t <= self._knots[-1][0] + 1e-6:
            if t < self._knots[-1][0] - 1e-6:
                raise ValueError(f"knot at {t} s is before the previous one")
            self._knots[-1] = (self._knots[-1][0], value, rate, accel)
            return
        self._knots.append((float(t), float(value), float(rate), float(accel)))

    @property
    def knots(self) -> list[tuple[float, float, float, float]]:
        return list(self._knots)

    def set_fd_accelerations(self, keep_zero: set[int] | None = None) -> None:
        """Replace the accelerations of all knots (except the indices in ``keep_zero``, set to
        zero) by central differences of the neighbouring rates."""
        kn = self._knots
        out = []
        for i, (t, p, v, _a) in enumerate(kn):
            if (keep_zero is not None and i in keep_zero) or i == 0 or i == len(kn) - 1:
                out.append((t, p, v, 0.0))
                continue
            a = (kn[i + 1][2] - kn[i - 1][2]) / (kn[i + 1][0] - kn[i - 1][0])
            out.append((t, p, v, a))
        self._knots = out

    def build(self) -> Piecewise:
        kn = self._knots
        if len(kn) == 1:
            t, p, _, _ = kn[0]
            kn = [(t, p, 0.0, 0.0), (t + 1.0, p, 0.0, 0.0)]
        pieces = []
        for (ta, pa, va, aa), (tb, pb, vb, ab) in itertools.pairwise(kn):
            c = hermite_coefficients(
                np.array([pa]),
                np.array([va]),
                np.array([aa]),
                np.array([pb]),
                np.array([vb]),
                np.array([ab]),
                tb - ta,
            )
            pieces.append((ta, tb, c))
        return Piecewise.from_pieces(pieces, 1)
