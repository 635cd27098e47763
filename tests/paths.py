"""Where the shared read-only data lives: beside the checkout (``../shared``, as CI lays it
out), else the workplace's ``/work/shared``."""

from __future__ import annotations

from pathlib import Path

_REPO = Path(__file__).resolve().parents[1]


def _shared() -> Path:
    for candidate in (_REPO.parent / "shared", Path("/work/shared")):
        if (candidate / "data").is_dir():
            return candidate
    return _REPO.parent / "shared"


SHARED_DIR = _shared()
GAITMAP_DIR = SHARED_DIR / "data" / "gaitmap-example"
GAITMAP_CSV = GAITMAP_DIR / "imu_sample.csv"
#: the sample recording a newcomer processes first (recordings/samples)
SAMPLE_RECORDING = _REPO / "recordings" / "samples" / "demo.mcap"
