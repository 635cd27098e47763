"""``shimmerlive process FILE …``: offline analysis, as fast as possible, same results as live."""

from __future__ import annotations

import argparse
import logging
import os
import re
from pathlib import Path
from typing import Any

from shimmerlive.commands._input_options import (
    add_input_options,
    add_preset_option,
    analysis_warnings,
    input_options_from_args,
)
from shimmerlive.errors import ConfigError, InputError, UsageError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "process",
        help="analyse recordings or imported files offline",
        description="Offline gait analysis of one or more inputs (recordings, Consensys CSV, "
        "Shimmer3 SD logs, BIDS-motion files, generic CSV; a BIDS folder stands for every "
        "*_motion.tsv under it). Prints the per-walk table.",
    )
    p.add_argument(
        "files",
        nargs="+",
        metavar="FILE",
        help="input file(s), an SD-card session folder or a BIDS-motion folder",
    )
    p.add_argument(
        "--report",
        metavar="OUT.json",
        help="write the report JSON (with several inputs, include {name} in the path)",
    )
    p.add_argument("--csv", metavar="OUT.csv", help="write the per-stride table")
    p.add_argument(
        "--walks-csv", metavar="OUT.csv", help="write the per-walk table (rows and verdicts)"
    )
    p.add_argument("--save", metavar="OUT.rrd", help="write a Rerun recording of the analysis")
    p.add_argument(
        "--known-path",
        metavar="TRUTH.json|PROTOCOL|none",
        help="the path walked, from the truth JSON of a simulated session (`simulate --truth`, "
        "`demo`) or from the walks' paths of a protocol (a built-in name such as thesis, or a "
        "protocol .toml file), for every input: each walk is measured against it (the report's "
        "path_rms_m, path_end_error_m) and, with --save, it is drawn on the map; instead of the "
        "one a recording keeps; none: no known path",
    )
    p.add_argument("--config", metavar="FILE.toml", help="processing settings (preset, [settings])")
    add_preset_option(p, default=None)
    p.add_argument(
        "--together",
        action="store_true",
        help="analyse the inputs as one session: the units of one subject recorded in separate "
        "files that started together (e.g. IPOL's 1-1_lf.txt and 1-1_rf.txt), one report with "
        "the two-unit figures of a left and a right unit ({name}: the inputs' names joined by +)",
    )
    p.add_argument("--quiet", action="store_true", help="do not print the per-walk table")
    p.add_argument("--overwrite", action="store_true", help="replace existing output files")
    add_input_options(p)
    p.set_defaults(func=run)


def _out_path(template: str | None, src: str) -> str | None:
    if template is None:
        return None
    return template.replace("{name}", Path(src).stem)


def _one(given: list[str]) -> str:
    """What a single input given as a folder held (for ``--together``'s message)."""
    folder = next((g for g in given if os.path.isdir(g)), None)
    return f" ({folder} holds one recording)" if folder is not None else ""


def _together_name(files: list[str]) -> str:
    """``{name}`` of ``--together``'s outputs: the inputs' names joined by ``+``."""
    return "+".join(Path(f).stem for f in files)


def run(args: argparse.Namespace) -> int:
    import sys

    from shimmerlive.commands._run import (
        STOPPED_BY_SIGNAL,
        Interrupted,
        check_output_names,
        signals_interrupt,
    )
    from shimmerlive.compose import build_file_run
    from shimmerlive.config import ProcessingConfig, load_processing_config
    from shimmerlive.pipeline.run import check_outputs
    from shimmerlive.sources.bids_motion import recordings_of
    from shimmerlive.sources.detect import folder_recordings, open_source

    given = [(path, folder_recordings(path)) for path in args.files]
    if getattr(args, "device", None):  # a folder's recordings of that unit (one per unit)
        given = [(path, recordings_of(found, args.device)) for path, found in given]
    args.files = [f for path, found in given for f in (found or [path])]
    several = len(args.files) > 1
    counts = {path: len(found) for path, found in given if found}
    held = (
        " ("
        + ", ".join(
            f"{f} holds {n} BIDS-motion recording{'' if n == 1 else 's'}" for f, n in counts.items()
        )
        + ")"
        if counts
        else ""
    )
    together = bool(getattr(args, "together", False))
    if together and not several:
        what = held or _one(args.files)
        raise UsageError(f"--together needs two or more inputs (the units of one session){what}")
    check_output_names(args, args.files)
    for flag in _OUTPUT_FLAGS:
        value = getattr(args, flag)
        unknown = sorted(set(re.findall(r"\{[^{}]*\}", value or "")) - {"{name}"})
        if unknown:  # '{nam}.csv' was written as a file of that name
            raise UsageError(
                f"--{flag.replace('_', '-')} {value}: {', '.join(unknown)} is not a placeholder; "
                "the only one is {name} (the input's name)"
            )
        if several and not together and value and "{name}" not in value:
            ext = {"report": "json", "walks_csv": "csv", "save": "rrd"}.get(flag, flag)
            raise UsageError(
                f"--{flag.replace('_', '-')} with several inputs{held} needs '{{name}}' in the "
                f"path (e.g. out/{{name}}.{ext})"
            )
    if args.known_path:
        args.known_path = _known_path(args.known_path)
    cfg = load_processing_config(args.config) if args.config else ProcessingConfig()
    preset = args.preset or cfg.preset
    if args.preset and cfg.preset_given and args.preset != cfg.preset:
        logging.getLogger("shimmerlive.process").warning(
            "--preset %s overrides preset = %r of %s (its settings are checked against %s)",
            args.preset,
            cfg.preset,
            args.config,
            args.preset,
        )
    if args.config:
        _check_config(args.config, preset, cfg.settings)
    options = input_options_from_args(args)
    if together:
        return _run_together(args, preset, cfg, options)
    # every output of every input is checked before the first input is read
    outputs = [
        p
        for path in args.files
        for p in (_out_path(getattr(args, flag), path) for flag in _OUTPUT_FLAGS)
        if p is not None
    ]
    if several:
        # the same input twice is refused with or without outputs (without, it was analysed
        # twice, exit 0; with them, refused)
        stems: dict[str, str] = {}
        for path in args.files:
            other = stems.get(Path(path).stem)
            stems[Path(path).stem] = path
            if other is not None and Path(other).resolve() == Path(path).resolve():
                raise UsageError(f"{path} is given twice{held}; give each input once")
            if other is not None and any(getattr(args, f) for f in _OUTPUT_FLAGS):
                raise UsageError(
                    f"{other} and {path} have the same name {Path(path).stem!r}, so '{{name}}' "
                    "gives them the same output files; rename one, or process them (or the "
                    "datasets that hold them) one at a time"
                )
    check_outputs(outputs, args.files, overwrite=args.overwrite)
    _check_inputs_exist(args.files)
    code = 0
    done: list[str] = []
    failed: list[str] = []
    sides: list[tuple[str, ...]] = []
    for i, path in enumerate(args.files):
        if not args.quiet and several:
            print(f"== {path}")  # noqa: T201
        try:
            with signals_interrupt():
                source = open_source(path, options)
            _warn(analysis_warnings(source))
            outputs_of = {flag: _out_path(getattr(args, flag), path) for flag in _OUTPUT_FLAGS}
            options_of = _run_options(args, preset, cfg, outputs_of)
            run = build_file_run(source, options_of, inputs=args.files)
        except Interrupted as exc:
            _say_what_was_left(path, done, args.files[i + 1 :], exc.how)
            return exc.exit_code
        except (InputError, ConfigError, UsageError) as exc:  # this input's (--device X absent)
            if not several:
                raise
            # one bad file of many: said, and the others analysed (they were skipped unsaid)
            print(f"shimmerlive: error: {exc}", file=sys.stderr)  # noqa: T201
            failed.append(path)
            code = code or exc.exit_code
            continue
        end = _execute(run, f"processing {Path(path).name}", [source])
        code = code or end.exit_code
        done.append(path)
        sides.append(tuple(d.side for d in source.devices))
        if end.stopped_by in STOPPED_BY_SIGNAL:
            code = end.exit_code  # how it was stopped says more than an earlier bad input
            rest = args.files[i + 1 :]
            if rest:
                print(f"shimmerlive: not started: {', '.join(rest)}", file=sys.stderr)  # noqa: T201
            break
    if failed:
        print(  # noqa: T201
            f"shimmerlive: {len(failed)} of {len(args.files)} inputs not analysed (the errors "
            f"above): {', '.join(failed)}",
            file=sys.stderr,
        )
    if len(args.files) == 2 and sorted(sides) == [("left",), ("right",)]:
        print(  # noqa: T201
            f"shimmerlive: note: {args.files[0]} and {args.files[1]} look like the left and "
            "the right unit of one session: --together analyses them as one, with the "
            "two-unit figures (if the files started together)",
            file=sys.stderr,
        )
    return code


def _run_together(args: argparse.Namespace, preset: str, cfg: Any, options: Any) -> int:
    """``process --together``: every input opened, then one run of them all."""

    from shimmerlive.commands._run import Interrupted, signals_interrupt
    from shimmerlive.compose import build_session_run
    from shimmerlive.pipeline.run import check_outputs
    from shimmerlive.sources.detect import open_source

    name = _together_name(args.files)
    paths = {
        flag: getattr(args, flag).replace("{name}", name) if getattr(args, flag) else None
        for flag in _OUTPUT_FLAGS
    }
    seen: dict[str, str] = {}
    for path in args.files:
        real = str(Path(path).resolve())
        if real in seen:
            raise UsageError(f"{path} is given twice; give each input once")
        seen[real] = path
    check_outputs([p for p in paths.values() if p], args.files, overwrite=args.overwrite)
    _check_inputs_exist(args.files)
    sources = []
    for i, path in enumerate(args.files):
        try:
            with signals_interrupt():
                sources.append(open_source(path, options))
        except Interrupted as exc:
            _say_what_was_left(path, [], args.files[i + 1 :], exc.how)
            return exc.exit_code
    owner: dict[str, str] = {}
    for source in sources:
        for info in source.devices:
            if info.device in owner:
                raise UsageError(
                    f"{owner[info.device]} and {source.path} both hold a device {info.device!r}: "
                    "--together needs each unit once, as the units of one session are (two "
                    "recordings of one unit are analysed one at a time, without --together)"
                )
            owner[info.device] = source.path
        _warn(analysis_warnings(source))
    _one_pair(sources)
    run = build_session_run(sources, _run_options(args, preset, cfg, paths))
    end = _execute(run, f"processing {len(sources)} inputs together", sources)
    _warn(_apart(end.results))
    return end.exit_code


def _one_pair(sources: list[Any]) -> None:
    """``--together`` is one session: one left and one right unit at most (four files of two
    subjects paired the last two and dropped the others without a word)."""
    from shimmerlive.pipeline.bilateral import units_by_side

    by_side = units_by_side([info for source in sources for info in source.devices])
    for side, units in by_side.items():
        if len(units) > 1:
            raise UsageError(
                f"--together analyses one session, with one left and one right unit, and "
                f"{', '.join(units)} are all on the {side}: give the files of one subject's "
                "trial at a time"
            )


_OUTPUT_FLAGS = ("report", "csv", "walks_csv", "save")


def _warn(warnings: Any) -> None:
    import sys

    for warning in warnings:
        print(f"shimmerlive: warning: {warning}", file=sys.stderr)  # noqa: T201


def _check_inputs_exist(files: list[str]) -> None:
    """Every input is there before the first is analysed."""
    for path in files:
        if not os.path.exists(path):
            raise InputError(f"{path}: no such file")


def _run_options(args: argparse.Namespace, preset: str, cfg: Any, paths: dict[str, Any]) -> Any:
    """The run's options: ``paths`` the outputs by flag (checked before, for every input)."""
    import sys

    from shimmerlive.compose import RunOptions

    return RunOptions(
        preset=preset,
        settings=cfg.settings,
        report_path=paths["report"],
        csv_path=paths["csv"],
        walks_csv_path=paths["walks_csv"],
        rrd_path=paths["save"],
        overwrite=True,  # checked before, for every input at once
        table=None if args.quiet else sys.stdout,
        known_path=args.known_path,
    )


def _execute(run: Any, title: str, sources: list[Any]) -> Any:
    """Run to the end with a progress line, then the warnings known only at the end."""
    import sys

    from shimmerlive.commands._progress import Progress
    from shimmerlive.commands._run import execute
    from shimmerlive.commands._terminal import final_clip_warnings

    counts = [_total_samples(s) for s in sources]
    total = None if None in counts else sum(c or 0 for c in counts)
    progress = Progress(title, total)

    def stopping() -> None:  # before the lines that end the run ("wrote …"), with its count
        progress.close(sum(run.status().samples.values()))

    try:
        end = execute(run, on_tick=_progress_tick(progress), on_stopping=stopping)
    finally:
        progress.close()
    for warning in final_clip_warnings(run):
        print(f"shimmerlive: {warning}", file=sys.stderr)  # noqa: T201
    for source in sources:
        _warn(getattr(source, "late_warnings", []))
    return end


def _apart(results: Any) -> list[str]:
    """A warning when the units' spans (samples and lost samples over the rate) differ by
    more than 2 s and 5 %: each file's time starts at its first sample, so files analysed as
    one session must have started together (IPOL's do: one trigger starts their counters)."""
    spans = {
        r.device: (r.samples + r.lost_samples - 1) / r.sample_rate_hz
        for r in results
        if r.sample_rate_hz > 0 and r.samples > 1
    }
    if len(spans) < 2:
        return []
    (short, a), (long, b) = (
        min(spans.items(), key=lambda x: x[1]),
        max(spans.items(), key=lambda x: x[1]),
    )
    if b - a <= max(2.0, 0.05 * b):
        return []
    return [
        f"{short} lasts {a:.1f} s and {long} {b:.1f} s: with --together each input's time "
        "starts at its first sample, so the inputs must have started together (else their "
        "walks are paired by order and their two-unit figures mean nothing)"
    ]


def _say_what_was_left(path: str, done: list[str], rest: list[str], how: str) -> None:
    import sys

    parts = [f"{how} while reading {path}: it was not analysed and none of its outputs written"]
    if done:
        parts.append(f"analysed and written: {', '.join(done)}")
    if rest:
        parts.append(f"not started: {', '.join(rest)}")
    print(f"shimmerlive: {'; '.join(parts)}", file=sys.stderr)  # noqa: T201


def _progress_tick(progress: Any) -> Any:
    return lambda status: progress.update(sum(status.samples.values()))


def _total_samples(source: object) -> int | None:
    """How many samples the source will yield, when it can tell (for the progress bar)."""
    total = getattr(source, "total_samples", None)
    if total is not None:
        return int(total)
    recording = getattr(source, "recording", None)
    if recording is not None:
        return sum(len(b) for blocks in recording.samples.values() for b in blocks) or None
    return None


def _check_config(path: str, preset: str, settings: Any) -> None:
    """The settings file's preset and settings, checked before any input is read, an error
    naming the file (the engine checks them again for each device)."""
    from shimmerlive.algorithms import create_engine
    from shimmerlive.errors import ConfigError
    from shimmerlive.records import DeviceInfo

    try:
        create_engine(preset, DeviceInfo("settings-check", sample_rate_hz=51.2), settings)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def _known_path(spec: str) -> dict[str, Any]:
    """``--known-path``: a truth JSON, or a protocol (built-in name or .toml) whose walks have
    paths; a bad one is the one error that names it."""
    from shimmerlive.cockpit.protocol import BUILTIN_PROTOCOLS, Protocol
    from shimmerlive.sim.truth import read_known_path

    if spec == "none":  # not even the recording's own
        return {"walks": []}

    def what() -> str:  # the built-in protocols whose walks have paths (free's have none)
        with_paths = [name for name in BUILTIN_PROTOCOLS if Protocol.load(name).known_path()]
        return (
            "give a truth JSON (`simulate --truth`) or a protocol whose walks have paths "
            f"({' or '.join(with_paths)}, or a protocol .toml file)"
        )

    if spec not in BUILTIN_PROTOCOLS:
        if os.path.isdir(spec):
            raise InputError(f"--known-path {spec}: is a folder; {what()}")
        if not os.path.exists(spec):
            raise InputError(f"--known-path {spec}: no such file; {what()}")
        if not spec.lower().endswith(".toml"):
            return read_known_path(spec)
    known = Protocol.load(spec).known_path()
    if known is None:
        raise ConfigError(
            f"--known-path {spec}: the protocol has no walk with a path; give its walks a "
            'path = [["straight", 8], ["turn", 90], …], or pass a truth JSON'
        )
    return known
