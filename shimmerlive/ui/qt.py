"""The one module that imports PyQt6: everything in :mod:`shimmerlive.ui` takes Qt from here.

Qt aborts the process (a core dump, exit 134) when its X11 platform plugin cannot load a
system library or reach the display. Before PyQt6 is imported, :func:`check_platform` looks for
those libraries and the display itself and raises a one-line :class:`UsageError` naming the
Debian packages to install (``scripts/install.sh`` installs or names them too).
"""

from __future__ import annotations

import ctypes
import os
import re
import sys
from collections.abc import Callable, Mapping
from typing import Any

from shimmerlive.errors import UsageError

#: the shared libraries Qt's xcb platform plugin loads, with the Debian package of each
XCB_LIBRARIES = {
    "libxcb-cursor.so.0": "libxcb-cursor0",
    "libxcb-icccm.so.4": "libxcb-icccm4",
    "libxcb-keysyms.so.1": "libxcb-keysyms1",
    "libxcb-image.so.0": "libxcb-image0",
    "libxcb-render-util.so.0": "libxcb-render-util0",
    "libxcb-randr.so.0": "libxcb-randr0",
    "libxcb-shape.so.0": "libxcb-shape0",
    "libxcb-shm.so.0": "libxcb-shm0",
    "libxcb-sync.so.1": "libxcb-sync1",
    "libxcb-xfixes.so.0": "libxcb-xfixes0",
    "libxcb-xkb.so.1": "libxcb-xkb1",
    "libxcb-render.so.0": "libxcb-render0",
    "libxcb-util.so.1": "libxcb-util1",
    "libxcb.so.1": "libxcb1",
    "libX11-xcb.so.1": "libx11-xcb1",
    "libxkbcommon-x11.so.0": "libxkbcommon-x11-0",
    "libxkbcommon.so.0": "libxkbcommon0",
}
#: libraries every Qt platform needs (PyQt6's own import fails without them)
QT_LIBRARIES = {
    "libEGL.so.1": "libegl1",
    "libGL.so.1": "libgl1",
    "libfontconfig.so.1": "libfontconfig1",
    "libglib-2.0.so.0": "libglib2.0-0",
    "libdbus-1.so.3": "libdbus-1-3",
}


def uses_xcb(environ: Mapping[str, str], platform: str = sys.platform) -> bool:
    """Whether Qt will pick its X11 (xcb) platform plugin."""
    if not platform.startswith("linux"):
        return False
    chosen = environ.get("QT_QPA_PLATFORM", "")
    if chosen:
        return chosen.split(";")[0].split(":")[0] == "xcb"
    return not environ.get("WAYLAND_DISPLAY") and bool(environ.get("DISPLAY"))


def _loads(name: str) -> bool:
    try:
        ctypes.CDLL(name)
    except OSError:
        return False
    return True


def _x_display_ok(display: str) -> bool:
    """Can an X client connect to ``display``? (libxcb, the way Qt will connect.)"""
    try:
        xcb = ctypes.CDLL("libxcb.so.1")
    except OSError:
        return False
    xcb.xcb_connect.restype = ctypes.c_void_p
    xcb.xcb_connect.argtypes = [ctypes.c_char_p, ctypes.c_void_p]
    xcb.xcb_connection_has_error.argtypes = [ctypes.c_void_p]
    xcb.xcb_disconnect.argtypes = [ctypes.c_void_p]
    conn = xcb.xcb_connect(display.encode(), None)
    try:
        return xcb.xcb_connection_has_error(conn) == 0
    finally:
        xcb.xcb_disconnect(conn)


def check_platform(
    environ: Mapping[str, str] | None = None,
    *,
    platform: str = sys.platform,
    loads: Callable[[str], bool] = _loads,
    display_ok: Callable[[str], bool] = _x_display_ok,
) -> None:
    """Raise :class:`UsageError` (one line) when Qt would abort for a missing library or an
    unreachable X display; nothing on other platforms or for ``offscreen``/Wayland."""
    env = os.environ if environ is None else environ
    if not platform.startswith("linux"):
        return
    needed = dict(QT_LIBRARIES)
    xcb = uses_xcb(env, platform)
    if xcb:
        needed.update(XCB_LIBRARIES)
    missing = sorted({pkg for lib, pkg in needed.items() if not loads(lib)})
    if missing:
        raise UsageError(
            f"the panel needs the system libraries {' '.join(missing)}, which are missing; "
            f"install them (sudo apt-get install {' '.join(missing)}, or bash scripts/install.sh "
            "as root), or use `shimmerlive live --headless`"
        )
    if xcb and not display_ok(env.get("DISPLAY", "")):
        raise UsageError(
            f"cannot connect to the X display {env.get('DISPLAY', '')!r} (DISPLAY); start the "
            "X server or set DISPLAY, or use `shimmerlive live --headless`"
        )


def _import_error(exc: ImportError) -> UsageError:
    found = re.search(r"(lib[\w.+-]+\.so[.\d]*)", str(exc))
    lib = found.group(1) if found else ""
    pkg = {**QT_LIBRARIES, **XCB_LIBRARIES}.get(lib)
    hint = f" (Debian package {pkg}: sudo apt-get install {pkg})" if pkg else ""
    return UsageError(f"PyQt6 cannot be loaded: {exc}{hint}; or use `shimmerlive live --headless`")


check_platform()
try:
    from PyQt6 import QtCore, QtGui, QtWidgets
    from PyQt6.QtCore import Qt
except ImportError as _exc:
    raise _import_error(_exc) from _exc

# typed loosely: the PyQt6 stubs make mypy demand keyword arguments a signal does not need
Signal: Any = QtCore.pyqtSignal
Slot: Any = QtCore.pyqtSlot

__all__ = ["Qt", "QtCore", "QtGui", "QtWidgets", "Signal", "Slot", "check_platform"]
