"""How fast the simulator generates the thesis session (≈ 12 minutes at 51.2 Hz).

Run: python tests/benchmarks/sim_speed.py
"""

from __future__ import annotations

import time

from shimmerlive.sim import load_scenario, simulate


def main() -> None:
    sc = load_scenario("thesis")
    rows = []
    for rate in (51.2, 204.8, 1024.0):
        t0 = time.perf_counter()
        r = simulate(sc, rate_hz=rate)
        dt = time.perf_counter() - t0
        rows.append((rate, r.t_s[-1] / 60.0, r.t_s.shape[0], len(r.truth.strides), dt))
    print(f"{'rate Hz':>8} {'session min':>11} {'samples':>8} {'strides':>7} {'time s':>7}")
    for rate, minutes, n, strides, dt in rows:
        print(f"{rate:8.1f} {minutes:11.2f} {n:8d} {strides:7d} {dt:7.2f}")


if __name__ == "__main__":
    main()
