"""Turning what the user asked for into a :class:`~shimmerlive.pipeline.run.Run`: the sources
(units on ports, an emulated unit, a file) and one sink per output. ``live``, ``demo``,
``process``, ``replay`` and the panel all build their runs here, so every output behaves the
same wherever it is asked for.

Layer: above the sinks and sources, below the user interfaces (``ui/``, ``commands/``).
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import IO, TYPE_CHECKING, Any

from shimmerlive.errors import UsageError
from shimmerlive.pipeline.run import Run
from shimmerlive.records import Label
from shimmerlive.sinks.base import Sink
from shimmerlive.sources.base import Source

if TYPE_CHECKING:
    from shimmerlive.device.session import RawSinkItem

logger = logging.getLogger(__name__)

PLACEMENTS = ("ankle", "foot")


@dataclass(frozen=True)
class RunOptions:
    """One run as the user asked for it (plain data: set by the command line or the panel).

    Input: ``ports`` are ``(label, port)`` pairs of units; ``simulate`` names a scenario served
    by an emulated unit instead (``speed`` × real time, ``seed``, ``faults``). ``placement``
    maps a unit's label (or ``"*"`` for every unit) to ``ankle`` or ``foot``.
    Outputs: a path per file; ``viewer`` streams to a Rerun viewer; ``table`` is a text stream
    the per-walk table is printed to at the end; an existing file is refused unless
    ``overwrite``.
    """

    ports: tuple[tuple[str, str], ...] = ()
    simulate: str | None = None
    speed: float = 1.0
    seed: int | None = None
    faults: str | None = None
    scenario_labels: bool = False
    rate_hz: float | None = None
    duration_s: float | None = None
    placement: Mapping[str, str] = field(default_factory=dict)
    keep_config: bool = False
    reconnect_for_s: float = 60.0
    preset: str = "default"
    settings: Mapping[str, Any] = field(default_factory=dict)
    labels: tuple[Label, ...] = ()
    session: Mapping[str, Any] = field(default_factory=dict)
    metadata: Mapping[str, str] = field(default_factory=dict)
    record_path: str | None = None
    rrd_path: str | None = None
    report_path: str | None = None
    csv_path: str | None = None
    walks_csv_path: str | None = None
    truth_path: str | None = None
    #: the walks' known paths (``process --known-path``: ``sim.truth.read_known_path``; a
    #: protocol's: ``Protocol.known_path``), for the Rerun map and the walk table's targets
    known_path: Mapping[str, Any] | None = None
    viewer: bool = False
    overwrite: bool = False
    table: IO[str] | None = None
    lsl: bool = False
    lsl_scope: str = "machine"
    extra_sinks: tuple[Sink, ...] = ()

    def describe(self) -> str:
        if self.simulate:
            return f"simulated unit ({self.simulate}, ×{self.speed:g})"
        return ", ".join(f"{label}={port}" for label, port in self.ports) or "no unit"

    def outputs(self) -> list[str]:
        """The files this run will write."""
        paths = (
            self.record_path,
            self.rrd_path,
            self.report_path,
            self.csv_path,
            self.walks_csv_path,
            self.truth_path,
        )
        return [p for p in paths if p] + [p for s in self.extra_sinks for p in s.outputs()]

    def check_outputs(self, *, panel: bool = False) -> None:
        """Refuse outputs that would destroy data (UsageError, exit 2), before anything runs
        (``panel``: the messages name the panel's recording, not command-line flags)."""
        from shimmerlive.pipeline.run import check_output_kinds, check_outputs

        check_output_kinds(
            {
                "record": self.record_path,
                "save": self.rrd_path,
                "report": self.report_path,
                "csv": self.csv_path,
                "walks_csv": self.walks_csv_path,
                "truth": self.truth_path,
            },
            flags={"record": "Recording"} if panel else None,
        )
        check_outputs(self.outputs(), overwrite=self.overwrite, replace_hint=not panel)

    def placement_of(self, label: str) -> str:
        return self.placement.get(label, self.placement.get("*", ""))

    def validate(self) -> None:
        """Raise a clear error for options that cannot run (before anything starts)."""
        if not self.simulate and not self.ports:
            raise UsageError("choose a port or a simulated unit")
        labels = [label for label, _ in self.ports]
        if not self.simulate and len(set(labels)) != len(labels):
            raise UsageError("two units have the same label; give each its own (e.g. left, right)")
        # compared as the files they name: a link and its pseudo-terminal, or ./X and X, are
        # one port (the second open was blamed on "another program")
        ports = [port for _, port in self.ports]
        real = [os.path.realpath(p) if os.path.exists(p) else p for p in ports]
        if not self.simulate and len(set(real)) != len(real):
            i, j = next((i, j) for i in range(len(real)) for j in range(i) if real[i] == real[j])
            same = ports[j] if ports[i] == ports[j] else f"{ports[j]} and {ports[i]}"
            raise UsageError(f"the same port is chosen twice ({same}); give each unit its own")
        check_speed(self.speed)
        check_rate(self.rate_hz)
        if not (0 < self.reconnect_for_s < float("inf")):
            raise UsageError("--reconnect-for must be a positive number of seconds")
        if self.duration_s is not None and not (0 < self.duration_s < float("inf")):
            raise UsageError("--duration must be a positive number of seconds")
        for label, where in self.placement.items():
            if where not in PLACEMENTS:
                raise UsageError(
                    f"placement {where!r} for {label}: choose ankle or foot (e.g. --placement "
                    "ankle, or --placement right=ankle)"
                )
            if self.simulate:
                # the emulated unit is worn where its scenario puts it ([sensor] placement):
                # another placement would analyse it as what it is not
                raise UsageError(
                    f"--placement {where if label == '*' else f'{label}={where}'}: a simulated "
                    "unit is worn where its scenario says ([sensor] placement); --placement is "
                    "for units on --port"
                )
            if label != "*" and label not in labels:
                raise UsageError(
                    f"--placement {label}={where}: no unit is labelled {label!r} "
                    f"(units: {', '.join(labels)})"
                )


MAX_SPEED = 1000.0


def check_rate(rate_hz: float | None, *, flag: str = "--rate") -> None:
    """A sampling rate a Shimmer3 can be set to (UsageError, exit 2, otherwise)."""
    from shimmerlive.device.protocol import CLOCK_HZ, sampling_divider

    if rate_hz is None:
        return
    try:
        sampling_divider(rate_hz)
    except ValueError:
        raise UsageError(
            f"{flag} {rate_hz!r}: a Shimmer3 samples at more than 0.50001 Hz (32768 Hz over a "
            f"divider of at most 65535) and at most {CLOCK_HZ} Hz; give a rate in that range "
            "(e.g. 51.2, 102.4 or 204.8)"
        ) from None


def check_speed(speed: float | None, *, flag: str = "--speed") -> None:
    """A replay or emulator speed: positive and finite (``None``: as fast as possible)."""
    if speed is None:
        return
    if not (0 < speed < float("inf")):
        raise UsageError(f"{flag} must be a positive number (1 = real time), not {speed:g}")
    if speed > MAX_SPEED:
        raise UsageError(f"{flag} above {MAX_SPEED:g}: use --speed max (as fast as possible)")


def parse_placement(specs: Sequence[str] | None) -> dict[str, str]:
    """``--placement ankle`` (every unit) or ``--placement LABEL=foot`` (repeatable)."""
    out: dict[str, str] = {}
    for spec in specs or ():
        label, sep, where = spec.partition("=")
        if not sep:
            label, where = "*", spec
        if not label or where not in PLACEMENTS:
            raise UsageError(
                f"--placement {spec!r}: write ankle, foot, or LABEL=ankle / LABEL=foot"
            )
        other = out.get(label)
        if other is not None and other != where:
            whom = "every unit" if label == "*" else label
            raise UsageError(
                f"--placement says {whom} is on the {other} and on the {where}: give one"
            )
        out[label] = where
    return out


def parse_port(spec: str, index: int) -> tuple[str, str]:
    """``LABEL=PORT`` or ``PORT`` (labelled ``dev1``, ``dev2`` …)."""
    if "=" in spec:
        label, _, port = spec.partition("=")
        if not label or not port:
            raise UsageError(f"--port {spec!r}: write LABEL=PORT (e.g. right=/dev/rfcomm0) or PORT")
        return label, port
    return f"dev{index + 1}", spec


def parse_ports(specs: Sequence[str]) -> tuple[tuple[str, str], ...]:
    """Every ``--port`` (:func:`parse_port`), each label once."""
    ports = tuple(parse_port(spec, i) for i, spec in enumerate(specs))
    seen: dict[str, str] = {}
    for label, port in ports:
        if label in seen:
            raise UsageError(
                f"--port {label}={seen[label]} and --port {label}={port}: two units labelled "
                f"{label}; give each its own label (e.g. --port left=PORT --port right=PORT)"
            )
        seen[label] = port
    return ports


# -- sinks ---------------------------------------------------------------------------------------


def output_sinks(options: RunOptions, *, application: str) -> list[Sink]:
    """One sink per output asked for, in the order they should see the data."""
    from shimmerlive.sinks.report_sinks import (
        ReportSink,
        StrideCsvSink,
        TruthSink,
        WalksCsvSink,
        WalkTableSink,
    )

    sinks: list[Sink] = []
    if options.record_path:
        from shimmerlive.sinks.recorder_sink import RecorderSink

        sinks.append(RecorderSink(options.record_path, metadata=dict(options.metadata)))
    if options.rrd_path or options.viewer:
        from shimmerlive.sinks.rerun_output import RerunOutput

        sinks.append(
            RerunOutput(path=options.rrd_path, viewer=options.viewer, application=application)
        )
    if options.report_path:
        sinks.append(ReportSink(options.report_path))
    if options.csv_path:
        sinks.append(StrideCsvSink(options.csv_path))
    if options.walks_csv_path:
        sinks.append(WalksCsvSink(options.walks_csv_path))
    if options.truth_path:
        sinks.append(TruthSink(options.truth_path))
    sinks.extend(options.extra_sinks)
    if options.table is not None:
        sinks.append(WalkTableSink(options.table))
    return sinks


# -- live runs -----------------------------------------------------------------------------------


class _RawTap:
    """Forwards a unit's raw bytes and link events to the run (set once the run exists)."""

    def __init__(self) -> None:
        self.target: Callable[[RawSinkItem], None] | None = None

    def __call__(self, chunk: RawSinkItem) -> None:
        if self.target is not None:
            self.target(chunk)


def build_live_run(options: RunOptions, *, application: str = "live") -> Run:
    """A run acquiring from the units (or an emulated unit) of ``options``, with every output
    asked for. Nothing is opened yet but an emulator; :meth:`Run.start` connects the units.
    The emulator is stopped when the run finishes (or fails to start)."""
    from shimmerlive.device.session import SessionSettings
    from shimmerlive.pipeline.run import check_outputs
    from shimmerlive.sources.live import DeviceSource

    options.validate()
    check_outputs(  # before the emulator or a unit is touched
        [p for s in output_sinks(options, application=application) for p in s.outputs()],
        overwrite=options.overwrite,
    )
    stack = contextlib.ExitStack()
    try:
        ports = list(options.ports)
        labels = list(options.labels)
        # a unit labelled left or right is on that side (the report's `side`, as the two-unit
        # parameters pair them), by the rule a file's device names follow ("Left", "L",
        # "left_ankle"; only "left" and "right" were, and "Left"/"Right" had no two-unit figures)
        from shimmerlive.sources.generic_csv import side_from_name

        placement = {
            label: (options.placement_of(label), side_from_name(label)) for label, _ in ports
        }
        truth: dict[str, Any] | None = None
        duration = options.duration_s
        metadata = dict(options.metadata)
        if options.simulate:
            from shimmerlive.sources.emulated import emulated_unit

            unit = stack.enter_context(
                emulated_unit(
                    options.simulate, speed=options.speed, seed=options.seed, faults=options.faults
                )
            )
            ports = [(unit.label, unit.port)]
            placement = {unit.label: (unit.placement, unit.side)}
            truth = unit.truth
            duration = unit.duration_s if duration is None else min(duration, unit.duration_s)
            if options.scenario_labels and not labels:
                labels = list(unit.labels)
            metadata.setdefault("scenario", options.simulate)
            metadata.setdefault("emulated", "true")
        tap = _RawTap()
        sources = [
            DeviceSource(
                port,
                label=label,
                rate_hz=options.rate_hz,
                placement=placement.get(label, ("", ""))[0],
                side=placement.get(label, ("", ""))[1],
                duration_s=duration,
                raw_sink=tap,
                settings=SessionSettings(reconnect_for_s=options.reconnect_for_s),
                gait_setup=not options.keep_config,
            )
            for label, port in ports
        ]
        # the known path the run uses (the truth's, else the protocol's): process and replay of
        # the recording draw the same map and give the same path figures
        from shimmerlive.sim.truth import known_path_of

        known = known_path_of(truth) if truth is not None else options.known_path
        if known is not None:
            metadata[KNOWN_PATH_KEY] = known_path_text(known)
        session = dict(options.session)
        worn = {label: placement.get(label, ("", ""))[0] for label, _ in ports}
        session["placement"] = {**worn, **dict(session.get("placement") or {})}
        sinks = output_sinks(_with_metadata(options, metadata), application=application)
        run = Run(
            sources,
            sinks=sinks,
            preset=options.preset,
            settings=options.settings,
            overwrite=options.overwrite,
            labels=labels,
            session=session,
            truth=truth,
            known_path=options.known_path,
            source_path=",".join(p for _, p in ports),
            source_format="live",
            assess_walk=default_assessor(),
        )
        tap.target = run.on_raw
        if options.lsl:
            run.sinks.append(lsl_sink(run, scope=options.lsl_scope))
        run.add_cleanup(stack.close)
    except BaseException:
        stack.close()
        raise
    return run


def lsl_sink(run: Run, *, scope: str = "machine") -> Sink:
    """LSL outlets for ``run``; a marker from another LSL stream (e.g. PsychoPy) becomes a
    session label of the run, in force from the moment it arrived."""
    from shimmerlive.sinks.lsl_sink import ExternalMarker, LslSink

    def on_marker(marker: ExternalMarker) -> None:
        run.add_label(marker.text)

    return LslSink(on_marker=on_marker, scope=scope)


def _with_metadata(options: RunOptions, metadata: Mapping[str, str]) -> RunOptions:
    from dataclasses import replace

    return replace(options, metadata=dict(metadata))


# -- file runs -----------------------------------------------------------------------------------


def build_file_run(
    source: Source,
    options: RunOptions,
    *,
    application: str = "process",
    speed: float | None = None,
    inputs: Sequence[str] = (),
) -> Run:
    """A run of a file source (``process``: ``speed`` None; ``replay``: paced)."""
    return Run(
        [source],
        sinks=output_sinks(options, application=application),
        preset=options.preset,
        settings=options.settings,
        speed=speed,
        inputs=[*inputs, source.path],
        overwrite=options.overwrite,
        labels=options.labels,
        session=options.session or recorded_session(source),
        source_path=source.path,
        source_format=source.format,
        require_samples=True,
        assess_walk=default_assessor(),
        known_path=options.known_path or recorded_known_path(source),
    )


def build_session_run(sources: Sequence[Source], options: RunOptions) -> Run:
    """One run of several file sources as one session (``process --together``): the units of
    one subject recorded apart (IPOL's ``_lf`` and ``_rf`` files), each file its device(s),
    with the two-unit figures of a left and a right one. Each file's time starts at its first
    sample, so the files must have started together (IPOL's counters start on one trigger)."""
    formats = list(dict.fromkeys(s.format for s in sources))
    return Run(
        list(sources),
        sinks=output_sinks(options, application="process"),
        preset=options.preset,
        settings=options.settings,
        inputs=[s.path for s in sources],
        overwrite=options.overwrite,
        labels=options.labels,
        session=options.session or recorded_session(sources[0]),
        source_format=formats[0] if len(formats) == 1 else ",".join(formats),
        require_samples=True,
        assess_walk=default_assessor(),
        known_path=options.known_path or recorded_known_path(sources[0]),
    )


def recorded_session(source: Source) -> dict[str, Any]:
    """The session record a recording was made with (subject, name, protocol, placement …,
    docs/interfaces.md), so that ``process`` of a live or panel recording reports it as the
    live run did; ``{}`` for other inputs."""
    from shimmerlive.sinks.recorder_sink import session_from_metadata

    return session_from_metadata(_recording_metadata(source))


def _recording_metadata(source: Source) -> dict[str, str]:
    """A recording's session metadata (``{}`` for other inputs)."""
    inner = getattr(source, "inner", source)  # a resampled recording
    metadata = getattr(getattr(inner, "recording", None), "metadata", None)
    return metadata if isinstance(metadata, dict) else {}


#: the recording's metadata key of the walks' known paths (a protocol's), as JSON
KNOWN_PATH_KEY = "known_path"
#: a known path longer than this is no protocol's (the thesis protocol's is 1.3 kB)
MAX_KNOWN_PATH_BYTES = 1 << 20


def known_path_text(known: Mapping[str, Any]) -> str:
    """A known path as a recording's metadata keeps it (:data:`KNOWN_PATH_KEY`)."""
    import json

    return json.dumps(known, separators=(",", ":"))


def recorded_known_path(source: Source) -> dict[str, Any] | None:
    """The walks' known paths a live recording was made with (its protocol's), so that
    ``process`` and ``replay`` draw the map the live run drew; ``None`` for other inputs. The
    file is untrusted: a known path that is not one is left out with a warning."""
    import json

    from shimmerlive.errors import InputError
    from shimmerlive.sim.truth import known_path_from_doc

    text = _recording_metadata(source).get(KNOWN_PATH_KEY)
    if not isinstance(text, str):
        return None
    where = f"{source.path}: the recorded known path"
    try:
        if len(text) > MAX_KNOWN_PATH_BYTES:
            raise InputError(f"{where} is too large; left off the map")
        try:
            doc = json.loads(text)
        except (ValueError, RecursionError) as exc:
            raise InputError(f"{where} is no JSON ({exc}); left off the map") from None
        return known_path_from_doc(doc, where=where, fix="left off the map")
    except InputError as exc:
        logging.getLogger("shimmerlive.inputs").warning("%s", exc)
        return None


def default_assessor() -> Any:
    """Each walk's row and verdict (docs/panel.md, "Verdicts")."""
    from shimmerlive.cockpit.verdict import assess_walk

    return assess_walk


def wall_clock_label(text: str) -> Label:
    """A label set before a run starts (in force from sensor time 0)."""
    return Label(text, 0.0, host_time_ns=time.time_ns())


__all__ = [
    "PLACEMENTS",
    "RunOptions",
    "build_file_run",
    "build_live_run",
    "check_speed",
    "output_sinks",
    "parse_placement",
    "parse_port",
]
