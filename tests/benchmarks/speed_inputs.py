"""Read speed of the file inputs (SD log, Consensys CSV, generic CSV) and of resampling.

Run: ``python tests/benchmarks/speed_inputs.py [minutes]`` (default 10 minutes of data at 512 Hz).
Prints samples per second for each reader.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))

from shimmerlive.records import SampleBlock
from shimmerlive.sources.base import InputOptions
from shimmerlive.sources.detect import open_source
from tests import _sd_fixtures as fx


def _drain(src) -> int:
    return sum(len(b) for b in src.items() if isinstance(b, SampleBlock))


def main() -> None:
    minutes = float(sys.argv[1]) if len(sys.argv) > 1 else 10.0
    rate = 512.0
    n = int(minutes * 60 * rate)
    divider = 64
    rng = np.random.default_rng(0)
    bodies = [fx.RECORD_1[3:], fx.RECORD_2[3:]]
    ticks = (1000 + divider * np.arange(n)) % (1 << 24)
    with tempfile.TemporaryDirectory() as d:
        sd = os.path.join(d, "000")
        with open(sd, "wb") as f:
            f.write(fx.sd_header(divider=divider))
            ts = np.stack([ticks & 0xFF, (ticks >> 8) & 0xFF, ticks >> 16], axis=1).astype(np.uint8)
            body = np.frombuffer(b"".join(bodies[i % 2] for i in range(2)), np.uint8).reshape(2, 26)
            recs = np.concatenate([ts, body[np.arange(n) % 2]], axis=1)
            f.write(recs.tobytes())
        gen = os.path.join(d, "generic.csv")
        data = rng.normal(size=(n, 6))
        t = np.arange(n) / rate
        with open(gen, "w") as f:
            f.write("time,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n")
            np.savetxt(f, np.column_stack([t, data]), fmt="%.9g", delimiter=",")
        cons = os.path.join(d, "consensys.csv")
        with open(cons, "w") as f:
            cols = [
                "Timestamp",
                "Accel_LN_X",
                "Accel_LN_Y",
                "Accel_LN_Z",
                "Gyro_X",
                "Gyro_Y",
                "Gyro_Z",
            ]
            f.write('"sep=,"\n' + ",".join(f"Shimmer_1_{c}_CAL" for c in cols) + ",\n")
            f.write("ms," + "m/(s^2)," * 3 + "deg/s," * 3 + "\n")
            np.savetxt(
                f, np.column_stack([t * 1000, data]), fmt="%.9g", delimiter=",", newline=",\n"
            )
        _drain(open_source(sd))  # warm up imports
        print(f"{n} samples ({minutes:g} min at {rate:g} Hz)")
        print(f"{'input':<28}{'seconds':>10}{'samples/s':>14}")
        for label, path, opts in [
            ("SD log", sd, InputOptions()),
            ("SD log + resample 51.2 Hz", sd, InputOptions(resample_hz=51.2)),
            ("Consensys CSV", cons, InputOptions()),
            ("generic CSV", gen, InputOptions()),
            ("generic CSV + export CSV", gen, None),
        ]:
            t0 = time.perf_counter()
            if opts is None:
                from shimmerlive.sources.csv_export import write_calibrated_csv

                count = sum(
                    write_calibrated_csv(open_source(path), os.path.join(d, "o.csv")).values()
                )
            else:
                count = _drain(open_source(path, opts))
            dt = time.perf_counter() - t0
            print(f"{label:<28}{dt:>10.2f}{n / dt:>14.0f}   ({count} out)")


if __name__ == "__main__":
    main()
