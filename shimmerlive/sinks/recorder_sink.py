"""The MCAP recorder as a pipeline sink: calibrated samples, gait events, strides, labels and
link gaps of a live session go into the recording beside the raw bytes (which the device
session hands to the recorder directly, on the acquisition thread)."""

from __future__ import annotations

from shimmerlive.algorithms.base import EngineOutput
from shimmerlive.records import Label, LinkGap, SampleBlock
from shimmerlive.sinks.mcap_recorder import McapRecorder


class RecorderSink:
    """Adapts :class:`McapRecorder` to the processing thread's sink calls."""

    def __init__(self, recorder: McapRecorder) -> None:
        self.recorder = recorder

    def log_samples(self, block: SampleBlock) -> None:
        self.recorder.write_samples(block)

    def log_output(self, device: str, out: EngineOutput) -> None:
        for event in out.events:
            self.recorder.write_event(event)
        for stride in out.strides:
            self.recorder.write_event(stride)

    def log_item(self, item: Label | LinkGap) -> None:
        if isinstance(item, Label):
            self.recorder.write_label(item)
        else:
            self.recorder.write_event(item)

    def close(self) -> None:
        self.recorder.close()
