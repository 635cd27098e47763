"""The processing step shared by live, replayed and offline runs: source items in, engine outputs
out. One :class:`Processor` owns one engine per device; it has no threads of its own (the
processing thread of the live pipeline, or ``process`` on the main thread, drives it), so live and
offline runs go through exactly the same code and give the same results.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from shimmerlive.algorithms import DeviceResult, EngineOutput, GaitEngine, create_engine
from shimmerlive.records import DeviceInfo, Label, LinkGap, SampleBlock
from shimmerlive.sources.base import SourceItem

logger = logging.getLogger(__name__)

OutputCallback = Callable[[str, EngineOutput], None]


@dataclass
class Processor:
    """Runs one preset's engine per device over a stream of source items.

    ``on_output(device, output)`` is called (on the caller's thread) with whatever each item made
    final; sinks hang off it.
    """

    preset: str
    devices: list[DeviceInfo]
    settings: Mapping[str, Any] | None = None
    on_output: OutputCallback | None = None
    labels: list[Label] = field(default_factory=list)
    gaps: list[LinkGap] = field(default_factory=list)
    _engines: dict[str, GaitEngine] = field(default_factory=dict, init=False)

    def __post_init__(self) -> None:
        for info in self.devices:
            self._engines[info.device] = create_engine(self.preset, info, self.settings)

    @property
    def effective_settings(self) -> dict[str, Any]:
        """The effective settings of the first engine (all share the preset and overrides)."""
        for engine in self._engines.values():
            return dict(engine.settings)
        return {}

    def feed(self, item: SourceItem) -> None:
        """Process one source item (called on the processing thread)."""
        if isinstance(item, SampleBlock):
            engine = self._engines.get(item.device)
            if engine is None:
                logger.warning("samples for unknown device %r ignored", item.device)
                return
            self._emit(item.device, engine.update(item))
        elif isinstance(item, Label):
            self.labels.append(item)
            for engine in self._engines.values():
                engine.add_label(item)
        elif isinstance(item, LinkGap):
            self.gaps.append(item)

    def feed_all(self, items: Iterable[SourceItem]) -> None:
        for item in items:
            self.feed(item)

    def finish(self) -> list[DeviceResult]:
        """Flush every engine and return their results, in device order."""
        for device, engine in self._engines.items():
            self._emit(device, engine.finish())
        return [engine.result() for engine in self._engines.values()]

    def _emit(self, device: str, output: EngineOutput) -> None:
        if self.on_output is not None:
            self.on_output(device, output)
