"""Compare the simulator (foot placement) with the real gaitmap walk (instep IMUs, 204.8 Hz).

Per stride (initial contact to initial contact): peak |gyro|, peak |accel|, stance fraction and
swing duration; medians over strides. Writes docs/img/sim_vs_gaitmap.png when matplotlib is
installed (a docs-only tool: ``pip install matplotlib``).

Run: python tests/benchmarks/sim_vs_gaitmap.py
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from shimmerlive.sim import parse_scenario, simulate

DATA = Path("/work/shared/data/gaitmap-example")
if not DATA.exists():
    DATA = Path(__file__).resolve().parents[3] / "shared" / "data" / "gaitmap-example"
FIG = Path(__file__).resolve().parents[2] / "docs" / "img" / "sim_vs_gaitmap.png"
FS = 204.8

SCENARIO = """
sample_rate_hz = 204.8
seed = 3
[sensor]
placement = "foot"
side = "right"
noise = "none"
[[segment]]
kind = "stand"
seconds = 3
[[segment]]
kind = "walk"
cadence_ppm = {cad}
{length}
path = [["straight", 20], ["turn", 180], ["straight", 20]]
[[segment]]
kind = "stand"
seconds = 3
"""


def load_gaitmap(foot: str) -> dict[str, np.ndarray]:
    with open(DATA / "imu_sample.csv", newline="") as f:
        rows = list(csv.reader(f))
    sensors, axes = rows[0][1:], rows[1][1:]
    data = np.array([[float(x) for x in r[1:]] for r in rows[2:]])

    def col(name: str) -> np.ndarray:
        i = next(
            i for i in range(len(sensors)) if sensors[i] == f"{foot}_sensor" and axes[i] == name
        )
        return data[:, i]

    acc = np.stack([col(f"acc_{c}") for c in "xyz"], axis=1)
    gyr = np.stack([col(f"gyr_{c}") for c in "xyz"], axis=1)
    with open(DATA / "stride_events_sample.csv", newline="") as f:
        ev = [e for e in csv.DictReader(f) if e["foot"] == foot]
    ic = np.array([float(e["pre_ic"]) for e in ev]) / FS
    tc = np.array([float(e["tc"]) for e in ev]) / FS
    ic2 = np.array([float(e["ic"]) for e in ev]) / FS
    t = np.arange(len(acc)) / FS
    return {"t": t, "acc": acc, "gyr": gyr, "ic": ic, "tc": tc, "ic2": ic2}


def simulated(cadence: float, stride_m: float | None) -> dict[str, np.ndarray]:
    length = "" if stride_m is None else f"stride_length_m = {stride_m}"
    r = simulate(parse_scenario(SCENARIO.format(cad=cadence, length=length)))
    st = r.truth.stance_phases[1:-1]
    ic = np.array([s.start_s for s in st[:-1]])
    tc = np.array([s.end_s for s in st[:-1]])
    ic2 = np.array([s.start_s for s in st[1:]])
    return {
        "t": r.t_s,
        "acc": r.ideal["accel_wr"],
        "gyr": r.ideal["gyro"],
        "ic": ic,
        "tc": tc,
        "ic2": ic2,
    }


def metrics(d: dict[str, np.ndarray]) -> dict[str, float]:
    an = np.linalg.norm(d["acc"], axis=1)
    gn = np.linalg.norm(d["gyr"], axis=1)
    keep = (d["ic2"] - d["ic"]) < 1.6  # drop the strides around the turn/stop
    pk_g, pk_a, pk_gy = [], [], []
    for a, b in zip(d["ic"][keep], d["ic2"][keep], strict=True):
        sel = (d["t"] >= a) & (d["t"] < b)
        pk_g.append(gn[sel].max())
        pk_a.append(an[sel].max())
        pk_gy.append(np.abs(d["gyr"][sel, 1]).max())
    cyc = (d["ic2"] - d["ic"])[keep]
    return {
        "strides": float(keep.sum()),
        "cycle_s": float(np.median(cyc)),
        "peak_gyro_dps": float(np.median(pk_g)),
        "peak_gyro_ml_dps": float(np.median(pk_gy)),
        "peak_acc_mps2": float(np.median(pk_a)),
        "stance_fraction": float(np.median((d["tc"] - d["ic"])[keep] / cyc)),
        "swing_s": float(np.median((d["ic2"] - d["tc"])[keep])),
    }


def main() -> None:
    cols = {
        "gaitmap right": load_gaitmap("right"),
        "gaitmap left": load_gaitmap("left"),
        "sim 100 ppm": simulated(100.0, None),
        "sim 110 ppm 1.34 m": simulated(110.0, 1.34),
    }
    table = {k: metrics(v) for k, v in cols.items()}
    keys = [
        "strides",
        "cycle_s",
        "peak_gyro_dps",
        "peak_gyro_ml_dps",
        "peak_acc_mps2",
        "stance_fraction",
        "swing_s",
    ]
    print(f"{'median per stride':<20}" + "".join(f"{k:>20}" for k in table))
    for key in keys:
        print(f"{key:<20}" + "".join(f"{table[c][key]:>20.3f}" for c in table))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib not installed: no figure")
        return
    real, sim = cols["gaitmap right"], cols["sim 110 ppm 1.34 m"]
    fig, axes = plt.subplots(2, 2, figsize=(11, 5.5), sharex=True, sharey="row")
    for j, (name, d) in enumerate(
        [("gaitmap right foot (real)", real), ("simulator, foot, 110 ppm, 1.34 m", sim)]
    ):
        t0 = d["ic"][3]
        sel = (d["t"] >= t0) & (d["t"] < t0 + 3.3)
        t = d["t"][sel] - t0
        ax = axes[0, j]
        for k, lab in enumerate("xyz"):
            ax.plot(t, d["gyr"][sel, k], lw=1, label=f"gyro {lab}")
        ax.set_title(name)
        ax.set_ylabel("deg/s")
        ax = axes[1, j]
        ax.plot(t, np.linalg.norm(d["acc"][sel], axis=1), lw=1, color="k", label="|accel|")
        ax.axhline(2 * 9.81, color="r", ls=":", lw=1, label="±2 g (low-noise range)")
        ax.set_ylabel("m/s²")
        ax.set_xlabel("s from an initial contact")
        for a, b in zip(d["ic"], d["tc"], strict=True):
            if t0 <= a < t0 + 3.3:
                for axx in axes[:, j]:
                    axx.axvspan(a - t0, min(b - t0, 3.3), color="0.9", zorder=0)
    axes[0, 0].legend(loc="lower left", fontsize=7)
    axes[1, 0].legend(loc="upper right", fontsize=7)
    fig.suptitle(
        "Instep IMU, 204.8 Hz, sensor frame x to the toe, y left, z up; grey = stance (IC to TC)",
        fontsize=9,
    )
    fig.tight_layout()
    FIG.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIG, dpi=110)
    print(f"figure: {FIG}")


if __name__ == "__main__":
    main()
