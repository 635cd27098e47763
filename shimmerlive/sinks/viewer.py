"""Finding and starting the Rerun viewer binary (no ``rerun`` import: cheap for the CLI)."""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

from shimmerlive.errors import UsageError


def rerun_binary() -> str:
    """The ``rerun`` viewer of this Python environment (or on PATH)."""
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
