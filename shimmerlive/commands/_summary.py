"""The per-walk table printed by ``process`` and ``demo``."""

from __future__ import annotations

from collections.abc import Sequence

from shimmerlive.algorithms import DeviceResult


def walk_table(results: Sequence[DeviceResult]) -> str:
    """One line per walk of every device: label, strides, step frequency, stride length, speed,
    distance and closure error."""
    dw = max([len("device"), *(len(r.device) for r in results)])
    lw = max([len("walk"), *(len(w.label) for r in results for w in r.walks)])
    header = (
        f"{'device':<{dw}} {'walk':<{lw}} {'strides':>7} {'ppm':>7} {'stride m':>8} "
        f"{'speed m/s':>9} {'dist m':>7} {'closure m':>9}"
    )
    lines = [header, "-" * len(header)]
    for res in results:
        if not res.walks:
            lines.append(f"{res.device:<{dw}} (no walk found in {res.samples} samples)")
        for w in res.walks:
            lines.append(
                f"{res.device:<{dw}} {w.label:<{lw}} {w.strides:>7d} {w.step_frequency_ppm:>7.2f} "
                f"{w.mean_stride_length_m:>8.3f} {w.mean_stride_velocity_mps:>9.3f} "
                f"{w.distance_m:>7.2f} {w.closure_error_m:>9.2f}"
            )
    return "\n".join(lines)
