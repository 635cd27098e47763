"""scripts/install.sh's system-library step: as root it installs what is missing, otherwise it
names the packages and the command (run with stand-ins for id, dpkg-query and apt-get)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(tmp_path: Path, uid: int) -> subprocess.CompletedProcess[str]:
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(exist_ok=True)
    stubs = {
        "id": f"echo {uid}",
        # every package installed except two
        "dpkg-query": 'case "$3" in libxcb-icccm4|libportaudio2) exit 1;; esac\n'
        'echo "install ok installed"',
        "apt-get": f'echo "$@" >> {tmp_path / "apt.log"}',
        "uname": "echo Linux",
    }
    for name, body in stubs.items():
        stub = bin_dir / name
        stub.write_text(f"#!/bin/sh\n{body}\n")
        stub.chmod(0o755)
    env = {**os.environ, "PATH": f"{bin_dir}:/usr/bin:/bin"}
    return subprocess.run(
        ["bash", str(ROOT / "scripts" / "install.sh"), "--system-only"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_without_root_the_missing_libraries_are_named(tmp_path):
    proc = _run(tmp_path, 1000)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == [
        "install.sh: the panel and the metronome click need these system libraries: "
        "libxcb-icccm4 libportaudio2",
        "install.sh: install them with: sudo apt-get install libxcb-icccm4 libportaudio2",
    ]
    assert not (tmp_path / "apt.log").exists()


def test_as_root_the_missing_libraries_are_installed(tmp_path):
    proc = _run(tmp_path, 0)
    assert proc.returncode == 0, proc.stderr
    assert "installing the system libraries: libxcb-icccm4 libportaudio2" in proc.stdout
    assert (tmp_path / "apt.log").read_text().split() == [
        "install", "-y", "-q", "--no-install-recommends", "libxcb-icccm4", "libportaudio2",
    ]  # fmt: skip
