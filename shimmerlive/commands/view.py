"""``shimmerlive view FILE.rrd``: open the Rerun viewer on a recording."""

from __future__ import annotations

import argparse
import subprocess
from pathlib import Path

from shimmerlive.errors import InputError
from shimmerlive.sinks.viewer import rerun_binary


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help="open the Rerun viewer on a .rrd or .mcap file")
    p.add_argument("file", metavar="FILE.rrd")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    path = Path(args.file)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    with path.open("rb") as fh:
        magic = fh.read(8)
    if not (magic.startswith(b"RRF") or magic.startswith(b"\x89MCAP")):
        raise InputError(f"{path}: not a Rerun (.rrd) or MCAP file")
    return subprocess.call([rerun_binary(), str(path)])
