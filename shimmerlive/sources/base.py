"""The sources interface: what every input (live device, recording replay, file importers) offers.

Live, emulated, replayed and imported sources are interchangeable: the pipeline and the
algorithms see only :class:`Source`. A source yields, in sensor-time order per device,
:class:`~shimmerlive.records.SampleBlock` records and, interleaved where they happened,
:class:`~shimmerlive.records.Label` and :class:`~shimmerlive.records.LinkGap` records.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Protocol

from shimmerlive.records import DeviceInfo, Label, LinkGap, MetronomeBeat, SampleBlock

SourceItem = SampleBlock | Label | LinkGap | MetronomeBeat

FORMATS = ("mcap", "consensys", "shimmer-sd", "csv", "bids-motion", "live")


def item_time(item: SourceItem) -> float:
    """The sensor time an item belongs at: a block's first sample, a label's or gap's start, a
    beat's time (``-inf`` for an empty block or a beat not yet placed)."""
    import math

    if isinstance(item, SampleBlock):
        return float(item.t_s[0]) if len(item) else -math.inf
    if isinstance(item, MetronomeBeat):
        return item.t_s if math.isfinite(item.t_s) else -math.inf
    return float(item.start_s)


@dataclass(frozen=True, slots=True)
class InputOptions:
    """Input options of ``process`` / ``replay`` / ``export`` (docs/interfaces.md).

    Column names for the generic CSV reader, units, and optional resampling of any input.
    """

    input_format: str | None = None  # None: detect from content
    csv_time: str | None = None  # column with time in seconds
    rate_hz: float | None = None  # constant rate when there is no time column
    #: the rate a file declares beside its time column (BIDS' SamplingFrequency): taken over
    #: the timestamps' estimate when within 2 % of it (not a command-line option)
    nominal_rate_hz: float | None = None
    csv_acc: tuple[str, str, str] | None = None
    csv_gyro: tuple[str, str, str] | None = None
    csv_mag: tuple[str, str, str] | None = None
    acc_unit: str = "m/s2"  # "m/s2" | "g"
    gyro_unit: str = "deg/s"  # "deg/s" | "rad/s"
    #: the units the command line named ("acc", "gyro"): they win over a file's own
    units_given: frozenset[str] = frozenset()
    resample_hz: float | None = None
    device: str | None = None  # label to give the device when the file has none
    placement: str | None = None  # "ankle" | "foot": where the sensor sat (files do not say)


class Source(Protocol):
    """An input of samples from one or more devices."""

    path: str
    format: str  # one of FORMATS
    devices: list[DeviceInfo]
    warnings: list[str]

    def items(self) -> Iterator[SourceItem]:
        """Yield sample blocks, labels and gaps in time order (per device)."""
        ...


@dataclass
class MemorySource:
    """A source over records already in memory (tests, simulator output, importers)."""

    path: str
    format: str
    devices: list[DeviceInfo]
    records: list[SourceItem]
    warnings: list[str] = field(default_factory=list)

    def items(self) -> Iterator[SourceItem]:
        yield from self.records
