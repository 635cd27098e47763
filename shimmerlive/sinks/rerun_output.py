"""The Rerun output of a run: a ``.rrd`` file and/or a live viewer, as a run's sink.

The file is written under ``NAME.rrd.part`` and renamed when the run finished it; a run that
could not finish it (a full disk, a write error) leaves the previous ``NAME.rrd`` untouched and
says so, and the run's exit code says an output failed.
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Sequence
from typing import Any

from shimmerlive.errors import OutputError
from shimmerlive.files import PendingFile
from shimmerlive.records import Label, LinkGap, SampleBlock
from shimmerlive.sinks.base import RunContext, RunEnd, RunItem, Sink

logger = logging.getLogger(__name__)


RRD_FOOTER = b"RRF2FOOT"


def rrd_is_complete(path: str) -> bool:
    """Whether an .rrd file ends with Rerun's footer (a writer that failed or was killed
    leaves none)."""
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - 64))
            return RRD_FOOTER in f.read()
    except OSError:
        return False


class RerunOutput(Sink):
    """Rerun to ``path`` (``.rrd``) and/or to a live viewer (``viewer``)."""

    def __init__(self, *, path: str | None, viewer: bool = False, application: str = "") -> None:
        self.path = path
        self.viewer_wanted = viewer
        self.application = application
        self.name = f"Rerun file {path}" if path else "Rerun viewer"
        self.viewer: Any = None
        self._sink: Any = None
        self._file: PendingFile | None = None

    def outputs(self) -> Sequence[str]:
        return (self.path,) if self.path else ()

    def open(self, ctx: RunContext) -> None:
        from shimmerlive.sinks.rerun_sink import RerunSink

        temp = None
        if self.path:
            self._file = PendingFile(self.path)
            temp = self._file.temp
        devices = list(ctx.devices)
        if self.viewer_wanted:
            self._sink, self.viewer = RerunSink.to_viewer(
                devices=devices, save_path=temp, application=self.application
            )
        else:
            assert temp is not None
            self._sink = RerunSink.to_file(temp, devices=devices, application=self.application)
        if ctx.truth is not None:
            self._sink.log_truth_path([w["path_xy_m"] for w in ctx.truth.get("walks", [])])

    def log_samples(self, block: SampleBlock) -> None:
        self._sink.log_samples(block)

    def log_output(self, device: str, out: Any) -> None:
        self._sink.log_output(device, out)

    def log_item(self, item: RunItem) -> None:
        if isinstance(item, Label | LinkGap):
            self._sink.log_item(item)

    def finish(self, end: RunEnd) -> None:
        if self._sink is not None:
            self._sink.close()
        if self._file is None:
            return
        if not rrd_is_complete(self._file.temp):
            self._file.file.close()
            self._file.committed = True  # keep the partial file under its .part name
            raise OutputError(
                f"{self.path}: the Rerun recording could not be written completely (a full "
                f"disk?); what was written is kept in {self._file.temp} (repair it with `rerun "
                "rrd merge`), and a recording (.mcap) gives it again with `shimmerlive process "
                "REC.mcap --save OUT.rrd`"
            )
        self._file.commit()

    def close(self) -> None:
        if self._sink is not None:
            with contextlib.suppress(Exception):
                self._sink.close()
        if self._file is not None and not self._file.committed:
            self._file.discard()
