"""Utilities shared by the gait presets: constants, growable sample buffers, a typed settings
parser.

Pure numpy; no I/O, no clock.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping, MutableMapping
from typing import Any, TypeVar

import numpy as np

from shimmerlive.errors import ConfigError
from shimmerlive.records import FloatArray

__all__ = [
    "STANDARD_GRAVITY_MPS2",
    "GrowableArrays",
    "correlate",
    "drop_rows",
    "einsum",
    "grow_rows",
    "interp",
    "parse_settings",
]

STANDARD_GRAVITY_MPS2 = 9.80665
"""Standard gravity (m/s²): the presets' default local gravity."""

MIN_ROWS = 1024

_multiarray: Any
try:  # numpy's compiled functions behind its Python wrappers
    from numpy._core import multiarray as _multiarray
except ImportError:  # a numpy that moved them: the public functions below
    _multiarray = None
# np.einsum, np.correlate and np.interp without their Python wrappers (which, for the calls
# made here, pass the same arguments on to these): the same values, less time per call on the
# few samples of a block or a stride (np.einsum: 0.8 of its 1.7 µs)
einsum: Any = getattr(_multiarray, "c_einsum", np.einsum)
correlate: Any = getattr(_multiarray, "correlate2", np.correlate)
interp: Any = getattr(_multiarray, "interp", np.interp)


def grow_rows(arrays: MutableMapping[str, FloatArray], live: int, need: int) -> int:
    """Give every array of ``arrays`` room for ``need`` rows (in place in the mapping), keeping
    its first ``live`` rows; capacity at least doubles, so appending is amortised O(1).
    Returns the capacity."""
    cap = len(next(iter(arrays.values())))
    if need <= cap:
        return cap
    cap = max(need, 2 * cap, MIN_ROWS)
    for name, old in arrays.items():
        new = np.empty((cap, *old.shape[1:]))
        new[:live] = old[:live]
        arrays[name] = new
    return cap


def drop_rows(arrays: Iterable[FloatArray], cut: int, live: int) -> None:
    """Move rows ``cut … live`` of every array to the front (the first ``cut`` rows are dropped)."""
    for arr in arrays:
        arr[: live - cut] = arr[cut:live].copy()


class GrowableArrays:
    """Per-sample arrays of one length (any trailing shape) with a moving origin.

    Sample ``k`` (counted from the first ever appended) sits at row ``k − base``; samples
    before ``base`` have been dropped by :meth:`trim`. ``n`` is the number of samples so far.
    The arrays are read as attributes (``buf.t``), rows from ``base`` on.
    """

    def __init__(self, shapes: Mapping[str, tuple[int, ...]]) -> None:
        self.base = 0
        self.n = 0
        self._arrays: dict[str, FloatArray] = {
            name: np.empty((MIN_ROWS, *shape)) for name, shape in shapes.items()
        }
        self.__dict__.update(self._arrays)  # plain attributes: no lookup hook on the hot path
        self._cap = MIN_ROWS  # rows of every array

    def __getattr__(self, name: str) -> FloatArray:  # only for names not set (typing aid)
        raise AttributeError(name)

    def extend(self, m: int) -> tuple[int, int]:
        """Room for ``m`` more samples; returns their rows ``(r0, r1)`` (to be written)."""
        live = self.n - self.base
        if live + m > self._cap:
            self._cap = grow_rows(self._arrays, live, live + m)
            self.__dict__.update(self._arrays)
        self.n += m
        return live, live + m

    def append(self, **values: FloatArray) -> None:
        """Append the same number of samples to the named arrays (the others keep garbage rows
        until written)."""
        m = len(next(iter(values.values())))
        r0 = self.n - self.base
        r1 = r0 + m
        if r1 > self._cap:
            self._cap = grow_rows(self._arrays, r0, r1)
            self.__dict__.update(self._arrays)
        self.n += m
        arrays = self._arrays
        for name, v in values.items():
            arrays[name][r0:r1] = v

    def trim(self, keep_from: int, min_cut: int) -> None:
        """Drop the samples before ``keep_from`` when that frees more than ``min_cut`` rows
        (amortised: memory stays bounded without moving rows at every call)."""
        cut = keep_from - self.base
        if cut <= min_cut:
            return
        drop_rows(self._arrays.values(), cut, self.n - self.base)
        self.base = keep_from

    def sl(self, name: str, a: int, b: int) -> FloatArray:
        """Samples ``a … b − 1`` of array ``name`` (a view)."""
        arr: FloatArray = self._arrays[name][a - self.base : b - self.base]
        return arr


S = TypeVar("S")

_KINDS: dict[str, type] = {"int": int, "float": float, "bool": bool, "str": str}


def _coerce(what: str, name: str, kind: type, value: Any, choices: tuple[str, ...]) -> Any:
    if kind is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{what} {name!r} must be true or false, not {value!r}")
    if kind is str:
        if not isinstance(value, str) or value not in choices:
            raise ConfigError(f"{what} {name!r} must be one of {', '.join(choices)}, not {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        noun = "a whole number" if kind is int else "a number"
        raise ConfigError(f"{what} {name!r} must be {noun}, not {value!r}")
    if not math.isfinite(float(value)):
        raise ConfigError(f"{what} {name!r} must be finite, not {value!r}")
    if kind is int:
        if float(value) != int(value):
            raise ConfigError(f"{what} {name!r} must be a whole number, not {value!r}")
        return int(value)
    return float(value)


def parse_settings(
    cls: type[S],
    values: Mapping[str, Any] | None,
    what: str,
    choices: Mapping[str, tuple[str, ...]] | None = None,
) -> S:
    """``cls()`` (a dataclass of ``int``/``float``/``bool``/``str`` fields) with ``values``
    applied by name, each converted to its field's type: counts stay ints, a whole float is
    accepted for an int, a string must be one of ``choices[name]``. Unknown names and bad values
    raise a one-line :class:`ConfigError` (``what`` names the settings, e.g. "thesis setting").
    """
    fields = {f.name: _KINDS[str(f.type)] for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    kwargs: dict[str, Any] = {}
    for name, value in (values or {}).items():
        if name not in fields:
            import difflib

            close = difflib.get_close_matches(name, list(fields), n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise ConfigError(f"unknown {what} {name!r}; {hint}known: {', '.join(sorted(fields))}")
        kwargs[name] = _coerce(what, name, fields[name], value, (choices or {}).get(name, ()))
    return cls(**kwargs)
