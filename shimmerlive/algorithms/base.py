"""The engine interface every gait preset implements.

An engine belongs to one device and one thread. It is fed calibrated sample blocks in time order
(``update``) and returns what became final with each block: events, stance phases, strides, poses
and diagnostics for the sinks. ``finish`` flushes what the end of input makes final. Feeding any
partition of the same samples gives exactly the same outputs as one block ("incremental equals
batch"). ``result`` summarises everything so far for the report.

Called on the processing thread; must not block; pure (no clock, no I/O).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from shimmerlive.records import (
    FloatArray,
    GaitEvent,
    Label,
    Pose,
    SampleBlock,
    StancePhase,
    Stride,
    Walk,
)


@dataclass
class EngineOutput:
    """What one ``update``/``finish`` call made final.

    ``diagnostics`` maps a name (e.g. ``"steps/variance"``, ``"steps/threshold"``) to a pair
    ``(t_s, values)`` of equal-length arrays, for the sinks to plot (detector internals).
    """

    events: list[GaitEvent] = field(default_factory=list)
    stance_phases: list[StancePhase] = field(default_factory=list)
    strides: list[Stride] = field(default_factory=list)
    walks: list[Walk] = field(default_factory=list)
    poses: list[Pose] = field(default_factory=list)
    diagnostics: dict[str, tuple[FloatArray, FloatArray]] = field(default_factory=dict)

    def extend(self, other: EngineOutput) -> None:
        self.events.extend(other.events)
        self.stance_phases.extend(other.stance_phases)
        self.strides.extend(other.strides)
        self.walks.extend(other.walks)
        self.poses.extend(other.poses)
        for name, (t, v) in other.diagnostics.items():
            if name in self.diagnostics:
                t0, v0 = self.diagnostics[name]
                self.diagnostics[name] = (np.concatenate([t0, t]), np.concatenate([v0, v]))
            else:
                self.diagnostics[name] = (t, v)


@dataclass
class DeviceResult:
    """Everything one engine found for one device, as the report needs it.

    ``trajectory_xy_m`` rows are ``[t_s, x, y]``, one per stride end, starting with the position
    at the first stance (docs/interfaces.md).
    """

    device: str
    name: str
    sample_rate_hz: float
    samples: int
    lost_samples: int
    stance_phases: list[StancePhase]
    strides: list[Stride]
    walks: list[Walk]
    trajectory_xy_m: list[tuple[float, float, float]]


class GaitEngine(Protocol):
    """One preset's online gait analysis for one device. A preset's class is made as
    ``cls(info, settings, session_walks=...)`` (:func:`~shimmerlive.algorithms.create_engine`;
    ``session_walks``: the walk numbers its units share, ``None`` for its own)."""

    preset: str

    @property
    def settings(self) -> Mapping[str, Any]:
        """The effective settings (plain JSON-able values) for the report."""
        ...

    def update(self, block: SampleBlock) -> EngineOutput: ...

    def add_label(self, label: Label) -> None:
        """A session label came into force (names the walk it falls in)."""
        ...

    def finish(self) -> EngineOutput: ...

    def result(self) -> DeviceResult: ...
