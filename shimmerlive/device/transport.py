"""Serial transport: the one module that imports pyserial.

:class:`SerialTransport` opens ``/dev/rfcommN``, ``COMn``, the USB dock or an emulator's pty,
and turns pyserial's exceptions into the project's :class:`~shimmerlive.errors.DeviceError`
family (:class:`LinkLost` when an open link drops). :func:`list_ports` lists serial ports with
likely Shimmers marked.
"""

from __future__ import annotations

import logging
import os
import select
import stat
from dataclasses import dataclass

import serial
from serial.tools import list_ports as _list_ports

from shimmerlive.errors import DeviceError

logger = logging.getLogger(__name__)

DEFAULT_BAUDRATE = 115200  # no effect on rfcomm; the dock's UART runs at 115.2 kbaud


class LinkLost(DeviceError):
    """An open serial link dropped (Bluetooth out of range, unit switched off, port closed)."""


class SerialTransport:
    """A byte pipe over pyserial with a short read timeout (for a poll loop).

    Not thread-safe: one reader thread owns it (``read``), writes come from the same thread.
    """

    def __init__(
        self,
        port: str,
        *,
        baudrate: int = DEFAULT_BAUDRATE,
        read_timeout_s: float = 0.05,
        write_timeout_s: float = 2.0,
    ) -> None:
        self.port = port
        self.baudrate = baudrate
        self.read_timeout_s = read_timeout_s
        self.write_timeout_s = write_timeout_s
        self._serial: serial.Serial | None = None

    @property
    def is_open(self) -> bool:
        return self._serial is not None and self._serial.is_open

    def open(self) -> None:
        if self.is_open:
            return
        try:
            self._serial = serial.Serial(
                self.port,
                self.baudrate,
                timeout=self.read_timeout_s,
                write_timeout=self.write_timeout_s,
                # a second reader on the port would take half the bytes of each (POSIX: an
                # advisory lock that every shimmerlive takes; Windows ports are exclusive)
                exclusive=True,
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            hint = (
                "check the name with `shimmerlive ports`; for Bluetooth bind it first "
                "(`rfcomm bind 0 <MAC>`) and make sure the unit is on"
            )
            if "exclusively lock" in str(exc):
                raise DeviceError(
                    f"cannot open serial port {self.port}: another program (another shimmerlive "
                    "live, panel or serial terminal) has it open; close that one first"
                ) from exc
            if os.path.islink(self.port) and not os.path.exists(self.port):
                hint = (
                    f"it is a link to {os.readlink(self.port)}, which is gone (an emulator or "
                    "a binding that ended): start it again, or check the name with "
                    "`shimmerlive ports`"
                )
            what = ""
            if os.path.exists(self.port) and not _is_char_device(self.port):
                what = "a folder," if os.path.isdir(self.port) else "a file,"
            elif "Inappropriate ioctl" in str(exc):  # ENOTTY: a device that is no terminal
                what = "a device but"
            if what:
                raise DeviceError(
                    f"cannot open serial port {self.port}: it is {what} not a serial port; give "
                    "the unit's port (e.g. /dev/rfcomm0, COM5: `shimmerlive ports` lists them)"
                ) from exc
            raise DeviceError(f"cannot open serial port {self.port}: {_why(exc)}; {hint}") from exc

    def close(self) -> None:
        ser, self._serial = self._serial, None
        if ser is not None:
            try:
                ser.close()
            except (serial.SerialException, OSError):
                logger.debug("closing %s failed", self.port, exc_info=True)

    def write(self, data: bytes) -> None:
        ser = self._require()
        try:
            ser.write(data)
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(f"link to {self.port} lost while sending: {_why(exc)}") from exc

    def read(self, max_bytes: int = 65536) -> bytes:
        """Bytes available now (waits up to ``read_timeout_s`` for the first); b"" on timeout."""
        ser = self._require()
        fd = getattr(ser, "fd", None)
        try:
            if isinstance(fd, int):
                return self._read_fd(fd, max_bytes)
            n = ser.in_waiting
            data = ser.read(min(max(n, 1), max_bytes))
            if n == 0 and data:  # waited for the first byte: take the rest of what came with it
                more = ser.in_waiting
                if more:
                    data += ser.read(min(more, max_bytes - len(data)))
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(f"link to {self.port} lost: {_why(exc)}") from exc
        return bytes(data)

    def _read_fd(self, fd: int, max_bytes: int) -> bytes:
        """POSIX: one ``select`` and one read of everything that is there (pyserial opens the
        port non-blocking); two system calls instead of pyserial's five or six per read."""
        ready, _, _ = select.select([fd], [], [], self.read_timeout_s)
        if not ready:
            return b""
        try:
            data = os.read(fd, max_bytes)
        except BlockingIOError:
            return b""
        if not data:  # readable but empty: the other end hung up
            raise LinkLost(f"link to {self.port} lost: the device hung up")
        return data

    def _require(self) -> serial.Serial:
        if self._serial is None:
            raise LinkLost(f"serial port {self.port} is not open")
        return self._serial


def _why(exc: BaseException) -> str:
    """The reason in a few words: the system's text for an errno (pyserial's own message
    repeats the port and the errno twice), else the first line of the message."""
    errno = getattr(exc, "errno", None)
    if isinstance(errno, int) and errno > 0:
        return os.strerror(errno).lower()
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]


@dataclass(frozen=True, slots=True)
class PortInfo:
    """One serial port; ``likely_shimmer`` marks Bluetooth SPP links and the Shimmer dock."""

    device: str
    description: str
    hwid: str
    kind: str  # "rfcomm" | "bluetooth" | "usb" | "serial"
    likely_shimmer: bool


# FTDI chips are used in the Shimmer docks (marked "possible" by the description only)
_SHIMMER_WORDS = ("shimmer", "rn42", "rn4678", "consensys")


def classify_port(device: str, description: str, hwid: str) -> PortInfo:
    text = f"{device} {description} {hwid}".lower()
    if "rfcomm" in device:
        kind = "rfcomm"
    elif "bthenum" in text or "bluetooth" in text:
        kind = "bluetooth"
    elif "usb" in text or "vid:pid" in text:
        kind = "usb"
    else:
        kind = "serial"
    likely = any(w in text for w in _SHIMMER_WORDS) or kind in ("rfcomm", "bluetooth")
    likely = likely or ("0403:" in text and "shimmer" in text)
    return PortInfo(device, description, hwid, kind, likely)


def list_ports() -> list[PortInfo]:
    """Serial ports of this machine (rfcomm, COM, USB), likely Shimmers first."""
    out: dict[str, PortInfo] = {}
    for p in _list_ports.comports():
        out[p.device] = classify_port(p.device, p.description or "", p.hwid or "")
    # bound but currently unconnected rfcomm devices may be missing from comports()
    if os.path.isdir("/dev"):
        for name in sorted(os.listdir("/dev")):
            if name.startswith("rfcomm"):
                dev = f"/dev/{name}"
                out.setdefault(dev, classify_port(dev, "Bluetooth serial (rfcomm)", "rfcomm"))
    return sorted(out.values(), key=lambda p: (not p.likely_shimmer, p.device))


def _is_char_device(path: str) -> bool:
    """Whether ``path`` is a character device (a serial port, a pty); True where that cannot
    be told (Windows' COM names are no files)."""
    try:
        return stat.S_ISCHR(os.stat(path).st_mode) or os.name == "nt"
    except OSError:
        return True
