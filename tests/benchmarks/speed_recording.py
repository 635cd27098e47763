"""Recording speed and size for a thesis-length session (≈12 min at 51.2 Hz, one device).

Run: ``python tests/benchmarks/speed_recording.py``. Prints one table: write time of the raw
channel, the calibrated channel, both; read time; file size; bytes per sample.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from shimmerlive.records import DeviceInfo, RawChunk, SampleBlock
from shimmerlive.sinks.mcap_recorder import McapRecorder
from shimmerlive.sources.recording import read_recording

RATE_HZ = 51.2
MINUTES = 12
PACKET_BYTES = 31  # LogAndStream packet: type, 3-byte timestamp, 13 channels


def _session(n: int) -> tuple[list[RawChunk], list[SampleBlock]]:
    rng = np.random.default_rng(0)
    raw = [
        RawChunk(
            "right", 10**18 + i * 19_531_250, bytes(rng.integers(0, 256, PACKET_BYTES, np.uint8))
        )
        for i in range(n)
    ]
    blocks = []
    for start in range(0, n, 8):  # decoder output arrives in small blocks
        seq = np.arange(start, min(start + 8, n))
        k = seq.shape[0]
        blocks.append(
            SampleBlock(
                "right",
                seq / RATE_HZ,
                seq,
                {
                    "accel_ln": rng.normal(0, 2, (k, 3)),
                    "accel_wr": rng.normal(0, 5, (k, 3)),
                    "gyro": rng.normal(0, 50, (k, 3)),
                    "mag": rng.normal(0, 0.3, (k, 3)),
                    "battery": rng.uniform(3600, 4100, k),
                },
                host_time_ns=10**18 + seq * 19_531_250,
            )
        )
    return raw, blocks


def main() -> None:
    n = int(MINUTES * 60 * RATE_HZ)
    raw, blocks = _session(n)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for what in ("raw", "calibrated", "both"):
            path = Path(tmp) / f"{what}.mcap"
            t0 = time.perf_counter()
            with McapRecorder(path) as rec:
                rec.add_device(DeviceInfo("right", sample_rate_hz=RATE_HZ))
                if what in ("raw", "both"):
                    for chunk in raw:
                        rec.write_raw(chunk)
                if what in ("calibrated", "both"):
                    for block in blocks:
                        rec.write_samples(block)
            write_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            got = read_recording(path)
            read_s = time.perf_counter() - t0
            assert not got.warnings
            size = path.stat().st_size
            rows.append((what, write_s, read_s, size / 1e6, size / n))
    print(f"session: {n} samples ({MINUTES} min at {RATE_HZ} Hz), one device")
    print(f"{'channels':<12}{'write s':>10}{'read s':>10}{'MB':>10}{'B/sample':>10}")
    for what, w, r, mb, bps in rows:
        print(f"{what:<12}{w:>10.2f}{r:>10.2f}{mb:>10.2f}{bps:>10.1f}")


if __name__ == "__main__":
    main()
