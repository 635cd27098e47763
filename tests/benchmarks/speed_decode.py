"""Decode + calibrate throughput of the Shimmer3 stream decoder (target ≥ 200 000 packets/s).

Run: ``python tests/benchmarks/speed_decode.py``. Prints a table: CRC off / 2-byte CRC (the
session's default where the firmware has it), clean stream vs 1 % corrupted bytes, chunk size,
packets per second through ``StreamDecoder.feed`` (framing, timestamp or CRC check, unwrap,
loss counting, channel decode, calibration into SampleBlocks). Each figure is the best of a few
runs in CPU time (the machine is shared: wall time and single runs vary by a factor of two).
"""

from __future__ import annotations

import time

import numpy as np

from shimmerlive.device.unit import StreamDecoder, default_unit, encode_samples, sample_ticks


def _stream(n: int, corrupt: float, crc: int, seed: int = 0) -> bytes:
    cfg = default_unit()
    rng = np.random.default_rng(seed)
    chans = {
        "accel_ln": rng.normal(0, 4, (n, 3)),
        "accel_wr": rng.normal(0, 4, (n, 3)),
        "gyro": rng.normal(0, 100, (n, 3)),
        "mag": rng.normal(0, 0.4, (n, 3)),
        "battery": np.full(n, 3900.0),
    }
    data = encode_samples(cfg, sample_ticks(n, cfg.divider), chans, crc_bytes=crc)
    if corrupt:
        arr = np.frombuffer(data, np.uint8).copy()
        hit = rng.random(arr.shape[0]) < corrupt
        arr[hit] ^= rng.integers(1, 256, int(hit.sum())).astype(np.uint8)
        data = arr.tobytes()
    return data


def _run(data: bytes, chunk: int, crc: int) -> tuple[float, int]:
    dec = StreamDecoder(default_unit().device_info("bench"), crc_bytes=crc)
    t0 = time.process_time()
    n = 0
    for i in range(0, len(data), chunk):
        n += sum(len(b) for b in dec.feed(data[i : i + chunk]))
    n += sum(len(b) for b in dec.flush())
    return time.process_time() - t0, n


def main() -> None:
    n = 200_000
    print(f"{'CRC':<4}{'stream':<14}{'chunk B':>10}{'packets':>10}{'CPU s':>10}{'packets/s':>14}")
    for crc in (0, 2):
        for label, corrupt in (("clean", 0.0), ("1% corrupted", 0.01)):
            data = _stream(n, corrupt, crc)
            for chunk in (1 << 20, 1 << 16, 4096, 512):
                if corrupt and chunk < 4096:
                    continue
                dt, got = min(_run(data, chunk, crc) for _ in range(3))
                print(f"{crc:<4}{label:<14}{chunk:>10}{got:>10}{dt:>10.3f}{got / dt:>14,.0f}")


if __name__ == "__main__":
    main()
