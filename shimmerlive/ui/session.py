"""What the panel asks for, and the default way to turn that into a run.

No Qt here: a :class:`SessionChoice` (the run builder's :class:`~shimmerlive.compose.RunOptions`)
is plain data, set in the panel's widgets or by ``live`` / ``demo`` from their options;
:func:`open_session` builds the :class:`~shimmerlive.pipeline.run.Run` (with an emulated unit for
a simulated scenario) exactly as the command line does.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

from shimmerlive.compose import RunOptions, build_live_run
from shimmerlive.pipeline.run import Run

logger = logging.getLogger(__name__)

SessionChoice = RunOptions
"""One streaming run as the panel describes it."""

SessionFactory = Callable[[RunOptions], Run]


def open_session(choice: RunOptions) -> Run:
    """The default :data:`SessionFactory`: the run ``live`` would build for ``choice``."""
    return build_live_run(choice, application="panel")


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
