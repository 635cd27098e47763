"""Finding and starting the Rerun viewer (no ``rerun`` import: cheap for the CLI).

A :class:`Viewer` is one viewer process for a whole session of work: the panel keeps one and
hands it to every run's Rerun sink, which calls :meth:`Viewer.ensure_running` (a viewer the user
closed is started again). It listens on loopback only, with a memory limit after which it drops
the oldest data instead of growing without bound.
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import os
import re
import shutil
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

from shimmerlive.errors import UsageError

logger = logging.getLogger(__name__)

#: the viewer drops its oldest data beyond this (a size like "2GB" or a share of the RAM)
DEFAULT_MEMORY_LIMIT = "25%"
#: what the viewer's own gRPC server keeps for viewers that connect late
SERVER_MEMORY_LIMIT = "256MiB"
LOOPBACK = "127.0.0.1"

NO_DISPLAY = (
    "no display: the Rerun viewer needs a desktop session (DISPLAY or WAYLAND_DISPLAY is not "
    "set); run it on the computer's own screen, or copy the file to one that has a screen"
)


def rerun_binary() -> str:
    """The ``rerun`` viewer executable of this Python environment (or on PATH).

    The viewer binary itself, not the Python wrapper script, so that ending the process ends
    the viewer.
    """
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin:
        exe = Path(spec.origin).with_name("rerun" + (".exe" if sys.platform == "win32" else ""))
        if exe.exists():
            return str(exe)
    exe = Path(sys.executable).with_name("rerun")
    if exe.exists():
        return str(exe)
    found = shutil.which("rerun")
    if not found:
        raise UsageError("the 'rerun' viewer is not installed; pip install 'rerun-sdk==0.41.*'")
    return found


def has_display() -> bool:
    """Whether a window can be shown (an X or Wayland display, or a desktop OS)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) or (
        sys.platform in ("win32", "darwin")
    )


def require_display() -> None:
    """A one-line :class:`UsageError` (exit 2) when no window can be shown."""
    if not has_display():
        raise UsageError(NO_DISPLAY)


#: what the viewer's --memory-limit takes (its parser, tried: the units are case-sensitive, a
#: share has no space before its %, and a bare number is refused)
_MEMORY_SIZE = re.compile(r"^\d+(\.\d+)? ?(B|kB|MB|GB|TB|KiB|MiB|GiB|TiB)$")
_MEMORY_SHARE = re.compile(r"^(\d+(\.\d+)?)%$")


def check_memory_limit(value: str) -> str:
    """``value`` when the viewer takes it as a memory limit, else a one-line
    :class:`UsageError` (the viewer refused it at start, and the error blamed the display)."""
    share = _MEMORY_SHARE.match(value)
    if _MEMORY_SIZE.match(value) or (share and 0 < float(share.group(1)) <= 100):
        return value
    raise UsageError(
        f"--memory-limit {value!r}: give a size such as 2GB or 500MiB (B, kB, MB, GB, TB, KiB, "
        "MiB, GiB or TiB, as written) or a share of the RAM such as 25%"
    )


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


#: set beside the RUST_LOG=off a command sets itself (not the user's own RUST_LOG): a viewer it
#: starts gets its own log back (:func:`viewer_env`)
QUIET_RUST_MARK = "SHIMMERLIVE_QUIET_RUST"


def viewer_env() -> dict[str, str]:
    """The environment a viewer process starts with: this one, less the ``RUST_LOG=off`` the
    command set for its own Rerun log (:data:`QUIET_RUST_MARK`): the viewer's log says why it
    could not open a window, and a user's own RUST_LOG stays."""
    env = dict(os.environ)
    if env.pop(QUIET_RUST_MARK, None) == "1":
        env.pop("RUST_LOG", None)
    return env


def viewer_command(
    *,
    port: int | None = None,
    memory_limit: str = DEFAULT_MEMORY_LIMIT,
    files: tuple[str, ...] = (),
    headless: bool = False,
) -> list[str]:
    """The viewer's command line: loopback only, with a memory limit (``headless``: no
    window, for screenshots and tests; needs a Vulkan driver such as Mesa's lavapipe)."""
    cmd = [rerun_binary(), "--bind", LOOPBACK, "--memory-limit", memory_limit]
    cmd += ["--server-memory-limit", SERVER_MEMORY_LIMIT]
    if port is not None:
        cmd += ["--port", str(port), "--expect-data-soon", "--hide-welcome-screen"]
    if headless:
        cmd.append("--headless")
    return cmd + list(files)


class Viewer:
    """One Rerun viewer process, started on demand and kept across runs."""

    def __init__(
        self,
        *,
        memory_limit: str = DEFAULT_MEMORY_LIMIT,
        port: int | None = None,
        headless: bool = False,
        log: Any = None,
    ) -> None:
        self.memory_limit = memory_limit
        self.port = port
        self.headless = headless
        #: where the viewer's own messages go (a file; none: discarded)
        self.log = log
        self.process: subprocess.Popen[bytes] | None = None
        self.spawned = 0

    @property
    def url(self) -> str:
        """Where a recording stream connects (``rerun+http://127.0.0.1:PORT/proxy``)."""
        if self.port is None:
            raise RuntimeError("the viewer has not been started")
        return f"rerun+http://{LOOPBACK}:{self.port}/proxy"

    @property
    def running(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def ensure_running(self) -> str:
        """Start the viewer unless it runs already; its URL."""
        if not self.running:
            if self.port is None:
                self.port = free_port()
            self.process = subprocess.Popen(
                viewer_command(
                    port=self.port, memory_limit=self.memory_limit, headless=self.headless
                ),
                stdin=subprocess.DEVNULL,
                stdout=self.log or subprocess.DEVNULL,
                stderr=self.log or subprocess.DEVNULL,
                env=viewer_env(),
            )
            self.spawned += 1
            logger.info("Rerun viewer started on %s (pid %d)", self.url, self.process.pid)
        return self.url

    # the Popen-like surface callers of the earlier API used
    def poll(self) -> int | None:
        return None if self.process is None else self.process.poll()

    def wait(self, timeout: float | None = None) -> int:
        return 0 if self.process is None else self.process.wait(timeout)

    def terminate(self) -> None:
        """End the viewer process this object started (if it still runs)."""
        if self.running:
            assert self.process is not None
            self.process.terminate()
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.process.wait(5.0)
            if self.process.poll() is None:
                self.process.kill()


_shared: Viewer | None = None


def shared_viewer() -> Viewer:
    """The viewer of this process (one per session of work, e.g. the panel's): made on first
    use, started by the first sink that streams to it, started again if the user closed it."""
    global _shared
    if _shared is None:
        _shared = Viewer()
    return _shared


def close_shared_viewer() -> None:
    """End this process's viewer, if one was started (the panel closes it with its window)."""
    global _shared
    if _shared is not None:
        _shared.terminate()
        _shared = None
