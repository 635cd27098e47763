"""The Rerun output of a run: a ``.rrd`` file and/or a live viewer, as a run's sink.

The file is written under ``NAME.rrd.part`` and renamed when the run finished it; a run that
could not finish it (a full disk, a write error) leaves the previous ``NAME.rrd`` untouched and
says so, and the run's exit code says an output failed. The sink itself is
:class:`shimmerlive.sinks.rerun.RerunSink` (docs/rerun.md).
"""

from __future__ import annotations

from typing import Any

from shimmerlive.sinks.rerun.sink import RRD_FOOTER, RerunSink, rrd_is_complete


class RerunOutput(RerunSink):
    """Rerun to ``path`` (``.rrd``) and/or to a live viewer: ``viewer`` true streams to this
    process's viewer (one for every run, started again if the user closed it), or give a
    :class:`~shimmerlive.sinks.viewer.Viewer` to use."""

    def __init__(self, *, path: str | None, viewer: Any = False, application: str = "") -> None:
        from shimmerlive.sinks.viewer import shared_viewer

        chosen = shared_viewer() if viewer is True else (viewer or None)
        super().__init__(path, viewer=chosen, application=application or "session")
        self.name = f"Rerun file {path}" if path else "Rerun viewer"


__all__ = ["RRD_FOOTER", "RerunOutput", "rrd_is_complete"]
