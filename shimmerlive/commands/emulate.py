"""``shimmerlive emulate``: serve one emulated Shimmer3 on a pseudo-terminal.

The unit speaks the real protocol (LogAndStream by default, or BtStream), streams a simulated
scenario, a recording's data or a built-in signal in real time (or ``--speed X``), with
optional fault injection (``--faults``, see docs/protocol.md). The port path is printed on
stdout (first line) so scripts can read it; with ``--link PATH`` the port is also a symlink there.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import threading
from typing import Any

from shimmerlive.errors import ConfigError, InputError, UsageError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "emulate",
        help="serve an emulated Shimmer3 on a pseudo-terminal",
        description="Serve one emulated Shimmer3 on a pseudo-terminal; prints its port.",
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument("--scenario", metavar="S", help="simulate a scenario (name or FILE.toml)")
    src.add_argument("--recording", metavar="FILE.mcap", help="stream a recording's data")
    p.add_argument("--device", metavar="LABEL", help="device of the recording (default: first)")
    p.add_argument("--seed", type=int, default=None, help="simulation seed")
    p.add_argument("--rate", type=float, default=None, metavar="HZ", help="sampling rate")
    p.add_argument("--speed", type=float, default=1.0, metavar="X", help="time factor (default 1)")
    p.add_argument("--faults", metavar="SPEC", help="fault injection, e.g. drop=0.01,hangup@30+2")
    p.add_argument("--link", metavar="PATH", help="symlink the port at PATH")
    p.add_argument(
        "--firmware",
        choices=("logandstream", "btstream"),
        default="logandstream",
        help="firmware to emulate (default logandstream)",
    )
    p.add_argument(
        "--chipset",
        choices=("lsm303ah", "lsm303dlhc"),
        default="lsm303ah",
        help="IMU chip set of the unit (default lsm303ah)",
    )
    p.add_argument(
        "--unit",
        choices=("default", "952d"),
        default="default",
        help="unit preset: default (new-IMU board, default calibration) or 952d (a real unit's "
        "configuration and calibration)",
    )
    p.add_argument("--name", default=None, help="the unit's name")
    p.add_argument("--once", action="store_true", help="stop streaming at the end of the signal")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="serve for S seconds")
    p.set_defaults(func=run)


def _signals(args: argparse.Namespace) -> tuple[Any, Any, str]:
    """(signals, unit overrides, note)."""
    from shimmerlive.device.emulator import Signals, builtin_signals
    from shimmerlive.device.unit import UnitConfig

    if args.recording:
        from shimmerlive.sources.recording import read_recording

        rec = read_recording(args.recording)
        if not rec.devices:
            raise InputError(f"{args.recording}: the recording holds no device")
        try:
            info = rec.device(args.device) if args.device else rec.devices[0]
        except KeyError:
            names = ", ".join(d.device for d in rec.devices)
            raise UsageError(
                f"--device {args.device!r} is not in the recording ({names})"
            ) from None
        data = b"".join(c.data for c in rec.raw.get(info.device, []) if c.direction == "rx")
        cfg = UnitConfig.from_device_info(info)
        return (
            Signals.from_recording(info, data),
            cfg,
            f"recording {args.recording} ({info.device})",
        )
    if args.scenario:
        try:
            from shimmerlive.sim import load_scenario, simulate
        except ImportError:
            note = "the simulator is not available; streaming the built-in signal"
            return builtin_signals(args.rate or 51.2), None, note
        res = simulate(load_scenario(args.scenario), seed=args.seed, rate_hz=args.rate)
        return Signals(res.sample_rate_hz, res.channels), None, f"scenario {args.scenario}"
    return builtin_signals(args.rate or 51.2), None, "built-in signal"


def run(args: argparse.Namespace) -> int:
    from shimmerlive.device.emulator import EmulatedShimmer
    from shimmerlive.device.faults import parse_faults
    from shimmerlive.device.protocol import sampling_divider
    from shimmerlive.device.unit import BTSTREAM, LOGANDSTREAM, UnitConfig

    if not args.speed > 0:
        raise UsageError(f"--speed must be positive, got {args.speed}")
    faults = parse_faults(args.faults)
    signals, cfg, note = _signals(args)
    if cfg is None:
        try:
            divider = sampling_divider(signals.sample_rate_hz)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        if args.unit == "952d":
            from dataclasses import replace as _replace

            from shimmerlive.device.emulator import real_unit_952d

            fw = BTSTREAM if args.firmware == "btstream" else None
            cfg = real_unit_952d()
            cfg = _replace(cfg, divider=divider, firmware=fw or cfg.firmware)
        else:
            cfg = UnitConfig(
                divider=divider,
                chipset=args.chipset,
                firmware=BTSTREAM if args.firmware == "btstream" else LOGANDSTREAM,
            )
    if args.name:
        from dataclasses import replace

        cfg = replace(cfg, name=args.name)
    emu = EmulatedShimmer(
        cfg, signals, speed=args.speed, faults=faults, link=args.link, loop=not args.once
    )
    emu.start()
    try:
        print(emu.port, flush=True)  # noqa: T201
        print(  # noqa: T201
            f"shimmerlive: emulated Shimmer3 {cfg.name!r} ({cfg.firmware}, {cfg.chipset}, "
            f"{cfg.sample_rate_hz:g} Hz) streaming {note} on {emu.port}; Ctrl-C to stop",
            file=sys.stderr,
            flush=True,
        )
        done = threading.Event()
        with contextlib.suppress(KeyboardInterrupt):
            done.wait(args.duration)
    finally:
        emu.stop()
    return 0
