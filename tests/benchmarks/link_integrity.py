"""What 1 % byte corruption does to a stream, with the firmware's CRC and without it.

Run: ``python tests/benchmarks/link_integrity.py``. For the simulated demo walk (51.2 Hz, gait
ranges ±16 g / ±2000 deg/s) and the same walk at 102.4 Hz, the unit's packets are corrupted (each
byte replaced by a random other value with probability 1 %, as the emulator's ``flip=0.01``
does) and decoded again by the device layer:

* without CRC (BtStream, LogAndStream < 0.13.7): the share of decoded samples whose values are
  wrong; how many of the wrong ones the implausible-jump check flags (recall) and how many of
  its flags are wrong samples (precision);
* with the 2-byte CRC the session switches on: wrong samples (should be none), samples lost;
* strides: a stride of the corrupted stream with no stride of the clean stream within half a
  stride time of its end is a phantom (lost samples around a mid-stance can move a stride's
  end by a few samples; a phantom is a stride that is not there).

The check's thresholds were chosen on the real foot-mounted walk of the gaitmap example (no
flag there, ``tests/test_device_plausibility.py``); the seeds here were not used to choose them.
Not collected by pytest.
"""

from __future__ import annotations

import numpy as np

from shimmerlive.device.unit import TRIAXIAL, StreamDecoder, UnitConfig, encode_packets, raw_values
from shimmerlive.pipeline.processor import Processor
from shimmerlive.records import SampleBlock
from shimmerlive.sim import load_scenario, simulate
from shimmerlive.sources.emulated import unit_for_scenario

SEEDS = (1, 2, 3, 4, 5)


def _corrupt(rows: np.ndarray, p: float, seed: int) -> bytes:
    rng = np.random.default_rng(seed)
    out = rows.copy()
    hit = rng.random(out.shape) < p
    out[hit] ^= rng.integers(1, 256, int(hit.sum())).astype(np.uint8)
    return out.tobytes()


def _decode(unit: UnitConfig, data: bytes, crc: int) -> tuple[list[SampleBlock], int, list]:
    dec = StreamDecoder(unit.device_info("right"), crc_bytes=crc, check_jumps=True)
    blocks: list[SampleBlock] = []
    for i in range(0, len(data), 256):  # reads of about 50 ms
        blocks += dec.feed(data[i : i + 256])
    blocks += dec.flush()
    return [b for b in blocks if len(b)], dec.implausible_samples, dec.take_implausible()


def _strides(unit: UnitConfig, blocks: list[SampleBlock]) -> list[float]:
    proc = Processor(preset="default", devices=[unit.device_info("right")])
    for b in blocks:
        proc.feed_block(b)
    return [s.end_s for s in proc.finish_outputs()[0].strides]


def _wrong(
    unit: UnitConfig, channels: dict, blocks: list[SampleBlock]
) -> tuple[np.ndarray, np.ndarray]:
    """(signal index, wrong?) of each decoded sample. The decoder numbers samples from the
    first one it accepted, which is not the signal's first when that packet was corrupted: the
    offset (0..8) that explains the most samples is taken."""
    seq = np.concatenate([b.seq for b in blocks])
    n = len(next(iter(channels.values())))
    best: tuple[np.ndarray, np.ndarray] | None = None
    for k0 in range(9):
        idx = seq + k0
        if idx[-1] >= n:
            break
        want = raw_values(unit, {k: np.asarray(v)[idx] for k, v in channels.items()}, len(idx))
        wrong = np.zeros(idx.shape[0], dtype=bool)
        for name, axes in TRIAXIAL.items():
            if name in blocks[0].channels:
                exp = unit.calibration[name].calibrate(np.stack([want[a] for a in axes], 1))
                got = np.concatenate([b.channels[name] for b in blocks])
                wrong |= np.any(np.abs(got - exp) > 1e-9, axis=1)
        if best is None or wrong.sum() < best[1].sum():
            best = (idx, wrong)
    assert best is not None
    return best


def _flagged(blocks: list[SampleBlock], marks: list) -> np.ndarray:
    """Whether each sample lies inside a mark's span (a mark spans one block's flags)."""
    t = np.concatenate([b.t_s for b in blocks])
    inside = np.zeros(t.shape[0], dtype=bool)
    for m in marks:
        inside |= (t >= m.start_s) & (t <= m.end_s)
    return inside


def main() -> None:
    print(
        f"{'rate':>6} {'seed':>4} | {'no CRC: wrong':>13} {'flagged':>8} {'recall':>7} "
        f"{'precision':>9} "
        f"{'phantoms':>8} | {'CRC: wrong':>10} {'lost':>6} {'phantoms':>8} | strides"
    )
    worst = {"wrong_crc": 0, "phantoms_crc": 0, "recall": 1.0, "precision": 1.0, "wrong_nocrc": 0.0}
    for rate in (51.2, 102.4):
        scenario = load_scenario("demo")
        for seed in SEEDS:
            res = simulate(scenario, seed=seed, rate_hz=rate)
            unit = unit_for_scenario(scenario, res.sample_rate_hz)
            unit = unit.with_range("gyro", 3).with_range("accel_wr", 1)  # the gait setup
            clean = encode_packets(unit, res.ticks, res.channels)
            clean_blocks, _, _ = _decode(unit, clean.tobytes(), 0)
            truth = np.array(_strides(unit, clean_blocks))
            row = [f"{rate:>6g} {seed:>4} |"]
            for crc in (0, 2):
                rows = encode_packets(unit, res.ticks, res.channels, crc_bytes=crc)
                blocks, n_flagged, marks = _decode(unit, _corrupt(rows, 0.01, seed), crc)
                seq, wrong = _wrong(unit, res.channels, blocks)
                ends = _strides(unit, blocks)
                half = 0.5 * float(np.median(np.diff(truth)))  # half a stride time
                phantoms = sum(1 for e in ends if np.abs(truth - e).min() >= half)
                if crc == 0:
                    inside = _flagged(blocks, marks)
                    recall = float(inside[wrong].mean()) if wrong.any() else 1.0
                    precision = float(wrong[inside].mean()) if inside.any() else 1.0
                    worst["recall"] = min(worst["recall"], recall)
                    worst["precision"] = min(worst["precision"], precision)
                    worst["wrong_nocrc"] = max(worst["wrong_nocrc"], float(wrong.mean()))
                    row.append(
                        f"{wrong.mean():>13.1%} {n_flagged:>8} {recall:>7.0%} {precision:>9.0%} "
                        f"{phantoms:>8} |"
                    )
                else:
                    lost = 1 - len(seq) / len(res.t_s)
                    worst["wrong_crc"] = max(worst["wrong_crc"], int(wrong.sum()))
                    worst["phantoms_crc"] = max(worst["phantoms_crc"], phantoms)
                    row.append(f"{int(wrong.sum()):>10} {lost:>6.1%} {phantoms:>8} |")
            row.append(f" {len(truth)}")
            print(" ".join(row))
    print(
        f"worst case: with CRC {worst['wrong_crc']} wrong samples and {worst['phantoms_crc']} "
        f"phantom strides; without CRC up to {worst['wrong_nocrc']:.1%} of samples wrong; the "
        f"spans of the check's marks hold at least {worst['recall']:.0%} of them, and at least "
        f"{worst['precision']:.0%} of what they hold is wrong"
    )


if __name__ == "__main__":
    main()
