"""Open any input file as a :class:`~shimmerlive.sources.base.Source` (``process`` / ``replay`` /
``export``).

The format comes from ``options.input_format`` or else from the file's content:

* ``mcap`` — the MCAP magic ``89 4D 43 41 50 30 0D 0A``: the project's recording
  (:class:`shimmerlive.sources.recording.RecordingSource`);
* ``consensys`` — text whose first line is ``sep=`` or whose column names are
  ``<Device>_<Channel>_<CAL|UNCAL>``;
* ``csv`` — any other text table;
* ``bids-motion`` — a ``*_motion.tsv`` file of a BIDS-motion dataset, with its
  ``*_channels.tsv`` and ``*_motion.json`` beside it (:mod:`shimmerlive.sources.bids_motion`);
* ``shimmer-sd`` — binary with a plausible Shimmer3 SD-log header (sampling divider, sensor
  bitmap, firmware identifier), or a session directory holding the data files ``000``, ``001``…

``options.resample_hz`` wraps the source in :class:`~shimmerlive.sources.resample.ResampledSource`.
"""

from __future__ import annotations

import dataclasses
import logging
import os

from shimmerlive.errors import InputError, UsageError
from shimmerlive.sources.base import InputOptions, Source

logger = logging.getLogger(__name__)

MCAP_MAGIC = b"\x89MCAP0\r\n"
#: the start of a Rerun .rrd file (its stream header; "RRF2" in the files of rerun-sdk 0.41)
RRD_MAGICS = (b"RRF0", b"RRF1", b"RRF2")
INPUT_FORMATS = ("mcap", "consensys", "shimmer-sd", "csv", "bids-motion")
_ALIASES = {"sd": "shimmer-sd", "sdlog": "shimmer-sd", "shimmer_sd": "shimmer-sd",
            "bids": "bids-motion", "bids_motion": "bids-motion"}  # fmt: skip


def _head(path: str, n: int = 8192) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read(n)
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, not an input file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror or exc})") from None


def _is_text(head: bytes) -> bool:
    """Text when it decodes (UTF-8, else Latin-1) to ≥ 97 % printable characters."""
    if not head or b"\x00" in head:
        return False
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError as exc:
        if exc.start >= len(head) - 4:  # a multi-byte character cut by the read size
            text = head[: exc.start].decode("utf-8")
        else:
            text = head.decode("latin-1")
    printable = sum(ch.isprintable() or ch in "\r\n\t" for ch in text)
    return printable >= 0.97 * max(len(text), 1)


def detect_format(path: str) -> str:
    """The format of ``path`` from its content (one of :data:`INPUT_FORMATS`).

    Raises
    ------
    InputError
        The file is missing, empty or of no known format.
    """
    if os.path.isdir(path):
        from shimmerlive.sources.sdlog import session_files

        session_files(path)  # raises when there are no SD data files in it
        return "shimmer-sd"
    head = _head(path)
    if not head:
        raise InputError(f"{path}: empty file")
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head[:4] in RRD_MAGICS:
        raise InputError(
            f"{path}: is a Rerun recording (.rrd), an output of the analysis, not an input: "
            f"look at it with `shimmerlive view {path}`; the inputs are .mcap recordings, CSV "
            "files and Shimmer3 SD logs"
        )
    is_text = _is_text(head)
    if path.lower().endswith(".mcap") and not is_text:
        return "mcap"  # a damaged recording: its reader names what is wrong
    if is_text:
        from shimmerlive.sources.bids_motion import is_bids_motion
        from shimmerlive.sources.consensys import looks_like_consensys

        if is_bids_motion(path):
            return "bids-motion"

        text = head.decode("utf-8", errors="replace").lstrip("\ufeff")
        _refuse_own_outputs(path, text)
        return "consensys" if looks_like_consensys(text) else "csv"
    from shimmerlive.sources.sdlog import header_problem

    problem = header_problem(head, file_size=os.path.getsize(path))
    if problem is None:
        return "shimmer-sd"
    raise InputError(
        f"{path}: unknown format (binary, not an MCAP recording; as a Shimmer3 SD log: "
        f"{problem}); pass --input-format if you know what it is"
    )


def _refuse_own_outputs(path: str, text: str) -> None:
    """A report, a truth file or a CSV the analysis wrote is an output, not sensor data (it
    was read as a generic CSV: "line 65: no numeric data rows", "name them with --csv-acc")."""
    first = text.lstrip()[:1]
    if first in ("{", "["):
        raise InputError(
            f"{path}: is a JSON file (a report or a simulation's truth?), not sensor data; "
            "process reads .mcap recordings, CSV files of samples and Shimmer3 SD logs"
        )
    from shimmerlive.cockpit.verdict import CSV_COLUMNS
    from shimmerlive.report import STRIDE_CSV_COLUMNS

    line = text.splitlines()[0].strip() if text.strip() else ""
    own = {  # the first columns of the analysis' own CSV outputs, as their writers name them
        ",".join(STRIDE_CSV_COLUMNS[:5]): "the stride CSV (--csv)",
        ",".join(CSV_COLUMNS[:6]): "the per-walk CSV (--walks-csv)",
    }
    for head, what in own.items():
        if line.startswith(head):
            raise InputError(
                f"{path}: is {what} the analysis wrote, an output, not sensor data; give the "
                "recording or the samples it came from (`shimmerlive export` writes a CSV of "
                "samples)"
            )


def folder_recordings(path: str) -> list[str]:
    """The ``*_motion.tsv`` files under ``path`` when it is a folder of BIDS-motion recordings
    (``process`` analyses each); ``[]`` for a file, an SD-card session folder (data files
    ``000``, ``001``, …) or a folder without recordings."""
    from shimmerlive.sources.bids_motion import recordings_in
    from shimmerlive.sources.sdlog import has_session_files

    if not os.path.isdir(path) or has_session_files(path):
        return []
    return recordings_in(path)


def _one_recording_in(path: str, device: str | None = None) -> str:
    """A folder given where one input is read (``replay``, ``export``): its one BIDS-motion
    recording (of ``device``, by its tracksys- name, when given); else ``path`` (an SD session
    folder, a file)."""
    from shimmerlive.sources.bids_motion import recordings_of

    found = folder_recordings(path)
    if device and found:
        found = recordings_of(found, device)
    if len(found) > 1:
        names = ", ".join(os.path.relpath(f, path) for f in found[:3])
        raise InputError(
            f"{path}: a folder of {len(found)} BIDS-motion recordings ({names}"
            f"{', …' if len(found) > 3 else ''}); pass one *_motion.tsv file, or give the "
            "folder to `shimmerlive process`, which analyses each"
        )
    return found[0] if found else path


def open_source(path: str, options: InputOptions | None = None) -> Source:
    """Open ``path`` as a source, detecting its format unless ``options.input_format`` is set.

    Raises
    ------
    InputError
        Unreadable, corrupt, truncated beyond use or mislabelled input (one line naming the
        file, the line or byte offset, and the problem).
    UsageError
        An unknown ``--input-format``.
    """
    opts = options or InputOptions()
    path = _one_recording_in(path, opts.device)
    fmt = opts.input_format
    if fmt is not None:
        fmt = _ALIASES.get(fmt.lower(), fmt.lower())
        if fmt not in INPUT_FORMATS:
            raise UsageError(
                f"--input-format {opts.input_format!r} is not one of {', '.join(INPUT_FORMATS)}"
            )
        if not (fmt == "shimmer-sd" and os.path.isdir(path)):
            _head(path, 1)  # missing file → InputError
    else:
        fmt = detect_format(path)
    logger.info("%s: reading as %s", path, fmt)
    source: Source
    if fmt == "mcap":
        from shimmerlive.sources.recording import RecordingSource

        if not path.lower().endswith(".mcap") and not _head(path, 8).startswith(MCAP_MAGIC):
            raise InputError(f"{path}: byte 0: not an MCAP recording (no MCAP magic)")
        recording = RecordingSource(path)
        if opts.device:
            recording.select(opts.device)
        source = recording
    elif fmt == "consensys":
        from shimmerlive.sources.consensys import ConsensysSource

        source = ConsensysSource(path, opts)
    elif fmt == "bids-motion":
        from shimmerlive.sources.bids_motion import BidsMotionSource

        source = BidsMotionSource(path, opts)
    elif fmt == "csv":
        from shimmerlive.sources.generic_csv import GenericCsvSource

        try:
            source = GenericCsvSource(path, opts)
        except InputError as exc:
            if opts.input_format is None and path.lower().endswith(".mcap"):
                # named as a recording but text: say so before what the CSV reader found
                raise InputError(
                    f"{path}: not an MCAP recording (no MCAP magic; the file is text), and read "
                    f"as a CSV file: {str(exc).removeprefix(f'{path}: ')}"
                ) from None
            raise
    else:
        from shimmerlive.sources.sdlog import SdLogSource

        source = SdLogSource(path, opts)
    if opts.rate_hz is not None and fmt != "csv":
        # a recording, an SD log or a Consensys export carries its own rate: --rate is for a
        # generic CSV without one, and a rate it contradicts would be used by nothing
        for d in source.devices:
            if d.sample_rate_hz > 0 and abs(float(opts.rate_hz) / d.sample_rate_hz - 1) > 0.02:
                raise InputError(
                    f"{path}: --rate {opts.rate_hz:g} Hz disagrees with the file's own rate "
                    f"({d.device}: {d.sample_rate_hz:g} Hz); drop --rate (the file's rate counts)"
                )
    if opts.placement is not None:
        placement = opts.placement.strip().lower()
        if placement not in ("ankle", "foot"):
            raise UsageError(f"--placement {opts.placement!r}: use ankle or foot")
        for d in source.devices:
            recorded = d.placement.strip().lower()
            if recorded in ("ankle", "foot") and recorded != placement:
                # strides change with it (the demo's ankle recording read as foot: 5 % short)
                source.warnings.append(
                    f"{path}: --placement {placement} overrides the placement the file records "
                    f"for {d.device} ({recorded})"
                )
        source.devices = [dataclasses.replace(d, placement=placement) for d in source.devices]
    if opts.resample_hz is not None:
        from shimmerlive.sources.resample import ResampledSource

        source = ResampledSource(source, opts.resample_hz)
    return source
