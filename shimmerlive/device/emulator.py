"""A Shimmer3 firmware emulator on a pseudo-terminal.

:class:`EmulatedShimmer` serves :class:`~shimmerlive.device.firmware.Firmware` (the unit's
behaviour, free of I/O) on a pty from one thread, in real time (or ``speed`` times faster), with
optional fault injection (:mod:`shimmerlive.device.faults`). The port is exposed as a symlink,
so that a reconnecting client finds the unit again after a simulated hang-up (which closes the
pty and opens a new one).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import logging
import math
import os
import select
import tempfile
import threading
import time
import tty
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from shimmerlive.device import protocol as P
from shimmerlive.device.faults import FaultSpec, parse_faults
from shimmerlive.device.firmware import (
    UNIT_PRESETS,
    Firmware,
    Signals,
    builtin_signals,
    real_unit_952d,
)
from shimmerlive.device.unit import UnitConfig
from shimmerlive.errors import DeviceError, UsageError

logger = logging.getLogger(__name__)

__all__ = [
    "UNIT_PRESETS",
    "EmulatedShimmer",
    "Firmware",
    "Signals",
    "builtin_signals",
    "real_unit_952d",
]


MAX_SPEED = 1000.0
MAX_DRIFT_PPM = 1000.0


def check_emulation(*, speed: float, drift_ppm: float = 0.0, clock_offset_s: float = 0.0) -> None:
    """Refuse impossible emulator settings with a one-line :class:`UsageError` naming the fix."""
    if not (math.isfinite(speed) and 0 < speed <= MAX_SPEED):
        raise UsageError(
            f"emulator speed {speed:g} is not possible; give a factor above 0 and at most "
            f"{MAX_SPEED:g} (1 = real time)"
        )
    if not (math.isfinite(drift_ppm) and abs(drift_ppm) <= MAX_DRIFT_PPM):
        raise UsageError(
            f"clock drift {drift_ppm:g} ppm is not possible; give at most ±{MAX_DRIFT_PPM:g} ppm "
            "(a Shimmer3's crystal is within about ±50)"
        )
    if not (math.isfinite(clock_offset_s) and 0 <= clock_offset_s < 1e9):
        raise UsageError(
            f"clock offset {clock_offset_s:g} s is not possible; give the device clock's reading "
            "at the start, 0 or more seconds"
        )


def claim_link(path: str) -> int:
    """Check that ``path`` may become the port's symlink: absent, or a symlink to a pseudo-
    terminal (an emulator's port link, perhaps left by one that was killed), and that no other
    emulator serves it. Anything else is refused with a :class:`UsageError`, never replaced.

    Returns the descriptor of the link's lock (:func:`link_lock_path`), held while the link is
    served and closed at the end: the lock, not the pseudo-terminal, says whether an emulator
    serves the link (a killed emulator's pty number is soon another program's)."""
    if not os.path.lexists(path):
        if not os.path.isdir(os.path.dirname(path) or "."):
            raise UsageError(f"--link {path}: folder does not exist; create it or choose another")
    else:
        target = os.readlink(path) if os.path.islink(path) else None
        if target is None or not target.startswith(("/dev/pts/", "/dev/tty")):
            raise UsageError(
                f"--link {path}: the path exists and is not an emulator's port link; remove it "
                "or choose another path"
            )
    fd = os.open(link_lock_path(path), os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise UsageError(
            f"--link {path}: another emulator is serving this port; stop it or choose another path"
        ) from None
    return fd


def link_lock_path(path: str) -> str:
    """The lock file of the emulator serving the link ``path`` (in the temporary folder, named
    after the link's absolute path: nothing is left beside the link)."""
    key = hashlib.sha1(os.path.abspath(path).encode()).hexdigest()[:16]
    return os.path.join(tempfile.gettempdir(), f"shimmerlive-link-{key}.lock")


# --- serving it on a pty -----------------------------------------------------------------------


class EmulatedShimmer:
    """One emulated unit on a pseudo-terminal, served from a background thread.

    ``port`` is a symlink to the current pty (``link`` or one in a private temporary directory).
    ``speed`` scales device time against the host clock. ``faults`` is a :class:`FaultSpec` or a
    ``--faults`` SPEC string. ``drift_ppm`` makes the device clock run that much fast (or slow,
    negative) against the host clock, ``clock_offset_s`` is the device clock's reading at the
    start: two units can disagree as real ones do. Use as a context manager or call
    :meth:`start` / :meth:`stop`.
    """

    def __init__(
        self,
        config: UnitConfig | None = None,
        signals: Signals | None = None,
        *,
        speed: float = 1.0,
        faults: FaultSpec | str | None = None,
        link: str | None = None,
        loop: bool = False,
        drift_ppm: float = 0.0,
        clock_offset_s: float = 0.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        check_emulation(speed=speed, drift_ppm=drift_ppm, clock_offset_s=clock_offset_s)
        self.firmware = Firmware(config, signals, loop=loop)
        self.speed = speed
        self.drift_ppm = float(drift_ppm)
        self.clock_offset_s = float(clock_offset_s)
        self.faults = faults if isinstance(faults, FaultSpec) else parse_faults(faults)
        self._rng = np.random.default_rng(self.faults.seed)
        self._clock = clock
        self._link_given = link
        self._tmpdir: str | None = None
        self.port = ""
        self._master = -1
        self._slave = -1
        self._pty_name = ""
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._t0 = 0.0
        self._out = bytearray()
        self._injected = bytearray()
        self._stalled_until: float | None = None  # device seconds; inf = for good
        self._down_until: float | None = None  # host time when the link comes back
        self._fault_idx = {"stall": 0, "hangup": 0, "command": 0}
        self._arm_command_hangup()
        self.error: BaseException | None = None
        self.hangups = 0
        self.tx_log: list[bytes] = []  # bytes the unit sent (for tests), when ``record_tx``
        self.record_tx = False
        self._link_lock = -1  # the --link's lock (claim_link), held while serving it
        self.connected = threading.Event()  # set while the link is up
        self.streamed = threading.Event()  # set once a data packet was sent

    # -- lifecycle --

    def __enter__(self) -> EmulatedShimmer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> EmulatedShimmer:
        if self._link_given:
            link = os.path.abspath(self._link_given)
            self._link_lock = claim_link(link)
        else:
            self._tmpdir = tempfile.mkdtemp(prefix="shimmerlive-emu-")
            link = os.path.join(self._tmpdir, "shimmer")
        self.port = link
        self._t0 = self._clock()
        self._open_pty()
        self._thread = threading.Thread(target=self._run, name=f"emulator {link}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        own = self._pty_name
        self._close_pty()
        with contextlib.suppress(OSError):
            if os.path.islink(self.port) and os.readlink(self.port) == own:
                os.unlink(self.port)  # only our own link (another emulator may have taken it)
        if self._link_lock >= 0:  # the link is free for another emulator
            with contextlib.suppress(OSError):
                os.close(self._link_lock)
            self._link_lock = -1
        if self._tmpdir:
            with contextlib.suppress(OSError):
                os.rmdir(self._tmpdir)
        if self.error is not None:
            raise DeviceError(f"emulator failed: {self.error}") from self.error

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        name = os.ttyname(slave)
        self._pty_name = name
        tmp = f"{self.port}.{os.getpid()}.tmp"
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        os.symlink(name, tmp)
        os.replace(tmp, self.port)
        self.connected.set()
        logger.info("emulated Shimmer3 on %s (%s)", self.port, name)

    def _close_pty(self) -> None:
        self.connected.clear()
        for fd in (self._master, self._slave):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = -1

    # -- time --

    def device_ticks(self) -> int:
        """The device clock now (32768 Hz ticks): host time since the start × speed, running
        ``drift_ppm`` fast, from ``clock_offset_s``."""
        elapsed = (self._clock() - self._t0) * self.speed * (1.0 + self.drift_ppm * 1e-6)
        return int((self.clock_offset_s + elapsed) * P.CLOCK_HZ)

    def stream_time_s(self) -> float:
        origin = self.firmware._origin_tick
        if origin is None:
            return 0.0
        return (self.device_ticks() - origin) / P.CLOCK_HZ

    # -- faults and injection --

    def inject_command(self, data: bytes) -> None:
        """Process host bytes as if a previous client had sent them (their answers are
        discarded); handled on the emulator thread."""
        with self._lock:
            self._injected += data

    def dock(self, docked: bool = True) -> None:
        """Put the unit in (or take it out of) its dock: it pushes a status update."""
        with self._lock:
            self.firmware.docked = docked
            self._out += self.firmware.unsolicited_status()

    def _timed_faults(self) -> None:
        t = self.stream_time_s()
        if self.firmware._origin_tick is None:
            return
        stalls = self.faults.stalls
        i = self._fault_idx["stall"]
        if i < len(stalls) and t >= stalls[i].at_s:
            self._fault_idx["stall"] = i + 1
            d = stalls[i].duration_s
            self._stalled_until = float("inf") if d is None else stalls[i].at_s + d
            logger.info("emulator: stalling at %.2f s", t)
        hang = self.faults.hangups
        j = self._fault_idx["hangup"]
        if j < len(hang) and t >= hang[j].at_s:
            self._fault_idx["hangup"] = j + 1
            self._hang_up((hang[j].duration_s or 1.0) / self.speed)

    def _emit_before_fault(self) -> None:
        """Queue the packets due before the next timed fault, so that a fault starts at its
        stream time exactly however late this thread runs."""
        origin = self.firmware._origin_tick
        stalled = self._stalled_until is not None
        if origin is None or stalled or self._master < 0:
            return
        pending = [
            f.at_s
            for kind, faults in (("stall", self.faults.stalls), ("hangup", self.faults.hangups))
            for f in faults[self._fault_idx[kind] :]
        ]
        if not pending:
            return
        at_tick = origin + int(min(pending) * P.CLOCK_HZ)
        if self.device_ticks() >= at_tick:
            rows, _, trailer = self.firmware.due(at_tick - 1)
            if rows.shape[0] or trailer:
                payload = self._apply_byte_faults(rows) + trailer
                with self._lock:
                    self._out += payload
                self.streamed.set()

    def _arm_command_hangup(self) -> None:
        """Tell the firmware the command at which the next ``hangup#N`` fault drops the link."""
        faults = self.faults.command_hangups
        i = self._fault_idx["command"]
        self.firmware.hang_up_at_command = int(faults[i].at_s) if i < len(faults) else None

    def _hang_up_at_command(self) -> None:
        fault = self.faults.command_hangups[self._fault_idx["command"]]
        self._fault_idx["command"] += 1
        self._arm_command_hangup()
        self._hang_up((fault.duration_s or 1.0) / self.speed)

    def _hang_up(self, down_s: float) -> None:
        logger.info("emulator: hanging up for %.2f s", down_s)
        self.hangups += 1
        # the port disappears while the link is down (the freed pty number may be reused)
        with contextlib.suppress(OSError):
            os.unlink(self.port)
        self._close_pty()
        self.firmware.link_lost()
        self._out.clear()
        self._down_until = self._clock() + down_s

    def _apply_byte_faults(self, rows: npt.NDArray[np.uint8]) -> bytes:
        f = self.faults
        if not (f.drop_p or f.flip_p or f.garbage_p):
            return rows.tobytes()
        rng = self._rng
        if f.drop_p:
            rows = rows[rng.random(rows.shape[0]) >= f.drop_p]
        parts = []
        for row in rows:
            if f.garbage_p and rng.random() < f.garbage_p:
                n = int(rng.integers(1, f.garbage_max_bytes + 1))
                parts.append(rng.integers(0, 256, n).astype(np.uint8).tobytes())
            b = row.copy()
            if f.flip_p:
                hit = rng.random(b.shape[0]) < f.flip_p
                if hit.any():
                    b[hit] ^= rng.integers(1, 256, int(hit.sum())).astype(np.uint8)
            parts.append(b.tobytes())
        return b"".join(parts)

    # -- the loop --

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                self._step()
        except BaseException as exc:  # kept and re-raised by stop()
            logger.exception("emulator thread failed")
            self.error = exc

    def _step(self) -> None:
        fw = self.firmware
        if self._down_until is not None:
            if self._clock() < self._down_until:
                self._stop.wait(0.005)
                return
            self._down_until = None
            self._open_pty()
        self._emit_before_fault()
        self._timed_faults()
        if self._master < 0:
            return
        stalled = self._stalled_until is not None and self.stream_time_s() < self._stalled_until
        if self._stalled_until is not None and not stalled:
            self._stalled_until = None
        # how long to wait for host bytes
        wait = 0.05
        nxt = fw.next_due_tick()
        if nxt is not None and not stalled:
            wait = max(0.0, (nxt - self.device_ticks()) / P.CLOCK_HZ / self.speed)
            wait = min(wait, 0.05)
        wlist = [self._master] if self._out else []
        try:
            r, _w, _ = select.select([self._master], wlist, [], wait)
        except (OSError, ValueError):
            return
        now = self.device_ticks()
        if self._injected:
            with self._lock:
                injected, self._injected = bytes(self._injected), bytearray()
            fw.receive(injected, now)
        if r and not stalled:
            try:
                data = os.read(self._master, 4096)
            except BlockingIOError:
                data = b""
            except OSError:
                data = b""
            if data:
                with self._lock:
                    self._out += fw.receive(data, now)
                if fw.hang_up_due:
                    fw.hang_up_due = False
                    self._hang_up_at_command()
                    return
        if not stalled:
            rows, _, trailer = fw.due(self.device_ticks())
            if rows.shape[0] or trailer:
                payload = self._apply_byte_faults(rows) + trailer
                with self._lock:
                    self._out += payload
                if rows.shape[0]:
                    self.streamed.set()
            if len(self._out) > 1 << 20:  # a unit's buffer overflows when nobody reads
                del self._out[: len(self._out) - (1 << 20)]
        if self._out:
            with self._lock:
                try:
                    n = os.write(self._master, bytes(self._out[:4096]))
                except (BlockingIOError, InterruptedError):
                    n = 0
                except OSError:
                    n = 0
                if n and self.record_tx:
                    self.tx_log.append(bytes(self._out[:n]))
                del self._out[:n]
