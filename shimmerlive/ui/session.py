"""What the panel asks for, and the default way to turn that into a :class:`LiveSession`.

No Qt here: a :class:`SessionChoice` is plain data (set in the panel's widgets, or by ``live`` /
``demo`` from their options); :func:`open_session` builds the session — with an emulated unit for
a simulated scenario — and :meth:`SessionHandle.finish` writes the report and the stride table
and releases the emulator.
"""

from __future__ import annotations

import contextlib
import json
import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shimmerlive.algorithms import DeviceResult
from shimmerlive.errors import InputError, UsageError
from shimmerlive.pipeline.live import LiveOutputs, LiveSession
from shimmerlive.records import Label

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class SessionChoice:
    """One streaming run: which units, how fast, and where it writes.

    ``ports`` are ``(label, port)`` pairs; ``simulate`` names a scenario served by an emulated
    unit instead (``speed`` × real time). ``scenario_labels`` feeds the scenario's own walk
    labels (as ``live --simulate`` does) — off when the operator sets labels in the panel.
    """

    ports: tuple[tuple[str, str], ...] = ()
    simulate: str | None = None
    speed: float = 1.0
    seed: int | None = None
    faults: str | None = None
    scenario_labels: bool = False
    rate_hz: float | None = None
    record_path: str | None = None
    overwrite: bool = False  # may record_path replace an existing recording
    rrd_path: str | None = None
    report_path: str | None = None
    csv_path: str | None = None
    truth_path: str | None = None  # simulated: write the scenario's ground truth here
    viewer: bool = False
    preset: str = "default"
    duration_s: float | None = None
    labels: tuple[Label, ...] = ()
    metadata: Mapping[str, str] = field(default_factory=dict)

    def describe(self) -> str:
        if self.simulate:
            return f"simulated unit ({self.simulate}, ×{self.speed:g})"
        return ", ".join(f"{label}={port}" for label, port in self.ports) or "no unit"

    def validate(self) -> None:
        """Raise a clear error for a choice that cannot run."""
        if not self.simulate and not self.ports:
            raise UsageError("choose a port or a simulated unit")
        labels = [label for label, _ in self.ports]
        if not self.simulate and len(set(labels)) != len(labels):
            raise UsageError("two units have the same label; give each its own (e.g. left, right)")
        ports = [port for _, port in self.ports]
        if not self.simulate and len(set(ports)) != len(ports):
            raise UsageError("the same port is chosen twice")
        if not self.speed > 0:
            raise UsageError("the simulated unit's speed must be positive (1 = real time)")
        paths = (self.record_path, self.rrd_path, self.report_path, self.csv_path, self.truth_path)
        for path in paths:
            if path is not None and not Path(path).resolve().parent.is_dir():
                raise InputError(f"{path}: folder does not exist; create it or choose another")
        if self.record_path:
            refuse_existing_recording(self.record_path, overwrite=self.overwrite)


def refuse_existing_recording(path: str, *, overwrite: bool = False) -> None:
    """Raise :class:`UsageError` when ``path`` exists and may not be replaced: a recording is
    the one thing a session cannot make again."""
    if not overwrite and Path(path).exists():
        raise UsageError(
            f"{path}: a recording of that name exists and is kept; choose another name "
            "(or pass --overwrite to replace it)"
        )


class SessionHandle:
    """A built (not yet started) session and what must be released after it."""

    def __init__(
        self,
        session: LiveSession,
        choice: SessionChoice,
        *,
        cleanup: contextlib.ExitStack | None = None,
    ) -> None:
        self.session = session
        self.choice = choice
        self._cleanup = cleanup or contextlib.ExitStack()

    def finish(self, results: list[DeviceResult] | None) -> None:
        """After the run: write the report / stride table (when asked) and release the
        emulator. ``results`` is ``None`` when the run failed."""
        try:
            if results is not None and (self.choice.report_path or self.choice.csv_path):
                _write_outputs(self, results)
        finally:
            self._cleanup.close()


SessionFactory = Callable[[SessionChoice], SessionHandle]


def open_session(choice: SessionChoice) -> SessionHandle:
    """The default :data:`SessionFactory`: a :class:`LiveSession` for ``choice`` (with an
    emulated unit serving the scenario when ``choice.simulate`` is set)."""
    choice.validate()
    stack = contextlib.ExitStack()
    try:
        ports = list(choice.ports)
        labels = list(choice.labels)
        placement: dict[str, tuple[str, str]] = {}
        truth: dict[str, Any] | None = None
        duration = choice.duration_s
        metadata = dict(choice.metadata)
        if choice.simulate:
            from shimmerlive.commands._live import emulated_unit

            unit = stack.enter_context(
                emulated_unit(
                    choice.simulate, speed=choice.speed, seed=choice.seed, faults=choice.faults
                )
            )
            ports = [(unit.label, unit.port)]
            placement = {unit.label: (unit.placement, unit.side)}
            truth = unit.truth
            duration = unit.duration_s if duration is None else min(duration, unit.duration_s)
            if choice.scenario_labels and not labels:
                labels = list(unit.labels)
            if choice.truth_path:
                Path(choice.truth_path).write_text(json.dumps(truth, indent=1) + "\n")
            metadata.setdefault("scenario", choice.simulate)
            metadata.setdefault("emulated", "true")
        from shimmerlive.sinks.viewer import shared_viewer

        viewer = shared_viewer() if choice.viewer else False  # one viewer for every Start
        session = LiveSession(
            ports,
            outputs=LiveOutputs(choice.record_path, choice.rrd_path, viewer),
            preset=choice.preset,
            rate_hz=choice.rate_hz,
            duration_s=duration,
            labels=labels,
            placement=placement,
            truth=truth,
            metadata=metadata,
        )
    except BaseException:
        stack.close()
        raise
    return SessionHandle(session, choice, cleanup=stack)


def next_free_path(path: str) -> str:
    """``path`` when no such file exists, else the first free ``stem-N.suffix`` (N ≥ 2; an
    existing ``-N`` is counted on), so a new run never overwrites the last one's recording."""
    p = Path(path)
    if not p.exists():
        return path
    stem, n = p.stem, 2
    head, sep, tail = stem.rpartition("-")
    if sep and head and tail.isdigit():
        stem, n = head, int(tail) + 1
    while True:
        candidate = p.with_name(f"{stem}-{n}{p.suffix}")
        if not candidate.exists():
            return str(candidate)
        n += 1


def _write_outputs(handle: SessionHandle, results: list[DeviceResult]) -> None:
    from shimmerlive.report import build_report, write_report, write_stride_csv

    choice, session = handle.choice, handle.session
    if choice.report_path:
        assert session.processor is not None
        report = build_report(
            source_path=",".join(p for _, p in session.ports),
            source_format="live",
            preset=choice.preset,
            settings=session.processor.effective_settings,
            results=results,
        )
        write_report(choice.report_path, report)
    if choice.csv_path:
        write_stride_csv(choice.csv_path, results, session.labels)
