"""``shimmerlive ports``: list serial ports, likely Shimmers marked."""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "ports",
        help="list serial ports (rfcomm, COM, USB dock), likely Shimmers marked",
        description="List serial ports; '*' marks likely Shimmer3 links (Bluetooth SPP, dock).",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from shimmerlive.device.transport import list_ports

    ports = list_ports()
    if not ports:
        print(  # noqa: T201
            "no serial ports found; pair the Shimmer3 and bind it (rfcomm bind 0 <MAC>) "
            "or plug in the dock",
            file=sys.stderr,
        )
        return 0
    width = max(len(p.device) for p in ports)
    for p in ports:
        mark = "*" if p.likely_shimmer else " "
        print(f"{mark} {p.device:<{width}}  {p.kind:<9}  {p.description}")  # noqa: T201
    return 0
