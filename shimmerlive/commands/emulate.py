"""``shimmerlive emulate``: serve one emulated Shimmer3 on a pseudo-terminal.

The unit speaks the real protocol (LogAndStream by default, or BtStream), streams a simulated
scenario, a recording's data or a built-in signal in real time (or ``--speed X``), with
optional fault injection (``--faults``, see docs/protocol.md). The port path is printed on
stdout (first line) so scripts can read it; with ``--link PATH`` the port is also a symlink there.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import sys
import threading
from typing import Any

from shimmerlive.errors import ConfigError, InputError, UsageError

logger = logging.getLogger(__name__)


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
    p.add_argument(
        "--side",
        choices=("left", "right"),
        help="the foot the unit is on (--scenario): the scenario's own, or the other foot of the "
        "same walks, mirrored and half a gait cycle later (two emulators with one scenario and "
        "seed, one --side left and one --side right, are a subject's two feet)",
    )
    p.add_argument("--rate", type=float, default=None, metavar="HZ", help="sampling rate")
    p.add_argument("--speed", type=float, default=1.0, metavar="X", help="time factor (default 1)")
    p.add_argument("--faults", metavar="SPEC", help="fault injection, e.g. drop=0.01,hangup@30+2")
    p.add_argument(
        "--link",
        metavar="PATH",
        help="symlink the port at PATH (an existing path is refused unless it is an emulator's "
        "port link)",
    )
    p.add_argument(
        "--drift-ppm",
        type=float,
        default=0.0,
        metavar="PPM",
        help="the unit's clock runs this much fast (negative: slow) against the host's (default 0)",
    )
    p.add_argument(
        "--clock-offset",
        type=float,
        default=0.0,
        metavar="S",
        help="the unit's clock reading at the start, seconds (default 0)",
    )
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
    p.add_argument(
        "--name",
        default=None,
        help="the unit's name (default Shimmer_E2A0; with --link, Shimmer_ and four hex digits "
        "of the link's name, so two emulated units are told apart, as their saved calibrations "
        "and exports are)",
    )
    p.add_argument("--once", action="store_true", help="stop streaming at the end of the signal")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="serve for S seconds")
    p.set_defaults(func=run)


def link_unit_name(link: str) -> str:
    """A unit name of its own for the emulator served at ``link`` (the same for the same link
    name): ``Shimmer_`` and four hex digits, as a real unit's name ends in its address's."""
    import os
    import zlib

    return f"Shimmer_{zlib.crc32(os.path.basename(link).encode()) & 0xFFFF:04X}"


def _check_args(args: argparse.Namespace) -> None:
    """Impossible values are a one-line usage error (exit 2), before anything starts."""
    from shimmerlive.compose import check_rate
    from shimmerlive.device.emulator import check_emulation

    check_emulation(speed=args.speed, drift_ppm=args.drift_ppm, clock_offset_s=args.clock_offset)
    check_rate(args.rate)
    if args.duration is not None and not (0 < args.duration < float("inf")):
        raise UsageError(f"--duration {args.duration:g}: give a positive number of seconds")
    if args.side and not args.scenario:
        raise UsageError(f"--side {args.side}: is the foot of a simulated walk; give --scenario")


def _signals(args: argparse.Namespace) -> tuple[Any, Any, str]:
    """(signals, unit overrides, note)."""
    from shimmerlive.device.emulator import Signals, builtin_signals
    from shimmerlive.device.unit import UnitConfig

    rate = 51.2 if args.rate is None else args.rate
    if args.recording:
        from shimmerlive.records import SampleBlock
        from shimmerlive.sources.recording import RecordingSource

        source = RecordingSource(args.recording)
        if not source.devices:
            raise InputError(f"{args.recording}: the recording holds no device")
        names = [d.device for d in source.devices]
        if args.device is not None and args.device not in names:
            raise UsageError(
                f"--device {args.device!r} is not in the recording ({', '.join(names)})"
            )
        info = source.devices[names.index(args.device) if args.device else 0]
        blocks = [
            i for i in source.items() if isinstance(i, SampleBlock) and i.device == info.device
        ]
        for warning in source.warnings:  # a cut or damaged recording: say what is streamed
            logger.warning("%s", warning)
        cfg = UnitConfig.from_device_info(info)
        return (
            Signals.from_blocks(info.sample_rate_hz or cfg.sample_rate_hz, blocks),
            cfg,
            f"recording {args.recording} ({info.device})",
        )
    if args.scenario:
        try:
            from shimmerlive.sim import load_scenario, simulate
        except ImportError:
            note = "the simulator is not available; streaming the built-in signal"
            return builtin_signals(rate), None, note
        from shimmerlive.sim.scenario import with_side

        scenario = load_scenario(args.scenario)
        if args.side:
            scenario = with_side(scenario, args.side)
        res = simulate(scenario, seed=args.seed, rate_hz=args.rate)
        side = f", {args.side} foot" if args.side else ""
        return Signals(res.sample_rate_hz, res.channels), None, f"scenario {args.scenario}{side}"
    return builtin_signals(rate), None, "built-in signal"


def run(args: argparse.Namespace) -> int:
    from shimmerlive.device.emulator import EmulatedShimmer
    from shimmerlive.device.faults import parse_faults
    from shimmerlive.device.protocol import sampling_divider
    from shimmerlive.device.unit import BTSTREAM, LOGANDSTREAM, UnitConfig

    _check_args(args)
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
    name = args.name or (link_unit_name(args.link) if args.link else None)
    if name:
        from dataclasses import replace

        cfg = replace(cfg, name=name)
    emu = EmulatedShimmer(
        cfg,
        signals,
        speed=args.speed,
        faults=faults,
        link=args.link,
        loop=not args.once,
        drift_ppm=args.drift_ppm,
        clock_offset_s=args.clock_offset,
    )
    emu.start()
    try:
        done = threading.Event()
        # SIGTERM (kill, systemd, a test's terminate()) and SIGHUP (its terminal closed) end it
        # as Ctrl-C does: the port and its --link are removed, never left dangling
        ending = [s for s in (signal.SIGTERM, getattr(signal, "SIGHUP", None)) if s is not None]
        previous = {s: signal.signal(s, lambda signum, frame: done.set()) for s in ending}
        print(emu.port, flush=True)  # noqa: T201
        print(  # noqa: T201
            f"shimmerlive: emulated Shimmer3 {cfg.name!r} ({cfg.firmware}, {cfg.chipset}, "
            f"{cfg.sample_rate_hz:g} Hz) streaming {note}"
            f"{'' if args.once else ' in a loop (--once: one pass)'} on {emu.port}; Ctrl-C to stop",
            file=sys.stderr,
            flush=True,
        )
        try:
            with contextlib.suppress(KeyboardInterrupt):
                done.wait(args.duration)
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)
    finally:
        emu.stop()
    return 0
