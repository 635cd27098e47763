"""The processing step shared by every run: source items in, engine outputs out. One
:class:`Processor` owns one engine per device; it has no threads of its own (the run's
processing thread drives it), so live, replayed and offline runs go through exactly the same code
and give the same results.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from shimmerlive.algorithms import DeviceResult, EngineOutput, GaitEngine, create_engine
from shimmerlive.algorithms.walks import SessionWalks
from shimmerlive.records import DeviceInfo, Label, LinkGap, SampleBlock, Stride, merge_label

logger = logging.getLogger(__name__)


@dataclass
class Processor:
    """Runs one preset's engine per device over a stream of samples, labels and gaps."""

    preset: str
    devices: list[DeviceInfo]
    settings: Mapping[str, Any] | None = None
    labels: list[Label] = field(default_factory=list)
    gaps: list[LinkGap] = field(default_factory=list)
    _engines: dict[str, GaitEngine] = field(default_factory=dict, init=False)
    _strides: dict[str, list[Stride]] = field(default_factory=dict, init=False)
    _finished: set[str] = field(default_factory=set, init=False)
    walk_numbers: SessionWalks = field(init=False)

    def __post_init__(self) -> None:
        #: the units' unlabelled walks named by one count (its ``to_common`` the run's clocks)
        self.walk_numbers = numbers = SessionWalks()
        for info in self.devices:
            self._engines[info.device] = create_engine(
                self.preset, info, self.settings, session_walks=numbers
            )
            self._strides[info.device] = []

    @property
    def effective_settings(self) -> dict[str, Any]:
        """The effective settings of the first engine (all share the preset and overrides)."""
        for engine in self._engines.values():
            return dict(engine.settings)
        return {}

    def feed_block(self, block: SampleBlock) -> EngineOutput | None:
        """Analyse one block; what it made final (``None`` for an unknown device)."""
        engine = self._engines.get(block.device)
        if engine is None:
            logger.warning("samples for unknown device %r ignored", block.device)
            return None
        if block.device in self._finished:
            logger.warning("samples for %r after its end ignored", block.device)
            return None
        out = engine.update(block)
        self._strides[block.device].extend(out.strides)
        return out

    def feed(self, item: Label | LinkGap) -> None:
        """A label comes into force (every engine), or a link gap is noted."""
        if isinstance(item, Label):
            merge_label(self.labels, item)
            for engine in self._engines.values():
                engine.add_label(item)
        elif isinstance(item, LinkGap):
            self.gaps.append(item)

    def strides(self, device: str) -> list[Stride]:
        """The strides of ``device`` made final so far."""
        return self._strides.get(device, [])

    def finish_device(self, device: str) -> EngineOutput | None:
        """Flush one engine before the others (its unit was lost: nothing more will come);
        what that made final (``None`` for an unknown or already finished device)."""
        engine = self._engines.get(device)
        if engine is None or device in self._finished:
            return None
        self._finished.add(device)
        out = engine.finish()
        self._strides[device].extend(out.strides)
        return out

    def finish_outputs(
        self, on_output: Callable[[str, EngineOutput], None] | None = None
    ) -> list[DeviceResult]:
        """Flush every engine not finished yet (``on_output`` sees what that made final); the
        results."""
        for device in self._engines:
            out = self.finish_device(device)
            if out is not None and on_output is not None:
                on_output(device, out)
        return self.results()

    def results(self) -> list[DeviceResult]:
        """Every engine's result so far, in device order."""
        return [engine.result() for engine in self._engines.values()]
