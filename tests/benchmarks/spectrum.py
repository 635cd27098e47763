"""How the simulated foot's signals compare with real foot-mounted IMUs: spectra and heel strikes.

    python tests/benchmarks/spectrum.py [--ipol DIR] [--llio DIR] [--no-write]

The worst cells of the validation matrix are the foot at 51.2 Hz, where the signals go to the
engine point-sampled. Whether that says anything about real walks depends on whether the
simulated foot's high-frequency content is like a real one's. This compares, over the walking
parts of each recording (mean removed, Welch spectra in 2 s windows):

- the power of |acceleration| in bands up to 100 Hz ((m/s²)²), and of |angular rate| above
  20 Hz ((deg/s)²);
- at each heel strike (the |acceleration| peak in the 0.2 s before the foot's rotation falls
  below 60 deg/s after a swing): the peak |acceleration|, the width of the impact at half its
  height above the local median, and the change of the pitch rate (the angular rate's
  principal axis while walking) over the 20 ms around the strike.

Real data: gaitmap's example walk (two feet, 204.8 Hz, always), and when given the 19-subject
IPOL walks (XSens MTw, 100 Hz; ``--ipol``, see ``uturn.py``) and the MicroStrain loops (about
200 Hz; ``--llio``, see ``validation.py``). Simulated: the foot, 50 m straight, seed 1, no sensor
errors, at 204.8 Hz, at 70, 100 and 120 steps/min. Bands above a data set's Nyquist frequency
are left empty. Nothing here is chosen: it is a measurement.

Prints the tables and writes them into docs/results.md (between the ``spectrum`` markers).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import signal

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import GAITMAP_DIR, fmt, markdown_table, write_section

G = 9.80665
BANDS = ((10, 20), (20, 30), (30, 50), (50, 75), (75, 100))
CADENCES = (70.0, 100.0, 120.0)


@dataclass
class Record:
    """One foot's walking: acceleration (m/s²) and angular rate (deg/s) on a uniform grid."""

    name: str
    fs: float
    acc: np.ndarray
    gyr: np.ndarray
    walk: np.ndarray | None = None  # bool mask of the walking samples (None: from the gyro)


@dataclass
class Summary:
    name: str
    fs: float
    files: int = 0
    band_power: dict[tuple[int, int], list[float]] = field(default_factory=dict)
    gyro_hf: list[float] = field(default_factory=list)
    strikes: list[tuple[float, float, float]] = field(default_factory=list)


def _smooth(x: np.ndarray, fs: float, win_s: float) -> np.ndarray:
    k = max(1, round(win_s * fs))
    return np.convolve(x, np.ones(k) / k, mode="same")


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    d = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def _psd(x: np.ndarray, fs: float, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Welch PSD over the walking runs (each at least one 2 s window), weighted by length."""
    n = int(2.0 * fs)
    ps, ws, f = [], [], None
    for a, b in _runs(mask):
        if b - a < n:
            continue
        f, p = signal.welch(x[a:b] - x[a:b].mean(), fs=fs, nperseg=n)
        ps.append(p)
        ws.append(b - a)
    if f is None:
        return None
    return f, np.average(np.array(ps), axis=0, weights=ws)


def _strikes(rec: Record, mask: np.ndarray) -> list[tuple[float, float, float]]:
    """(peak |a| m/s², impact width at half height ms, pitch-rate change over ±10 ms deg/s)."""
    fs, acc, gyr = rec.fs, rec.acc, rec.gyr
    gn = _smooth(np.linalg.norm(gyr, axis=1), fs, 0.03)
    an = np.linalg.norm(acc, axis=1)
    g = gyr[mask] - gyr[mask].mean(axis=0)
    axis = np.linalg.eigh(g.T @ g)[1][:, -1]
    pitch = gyr @ axis
    fast = gn > 200.0
    w = round(0.05 * fs)
    out = []
    for a, b in _runs((gn < 60.0) & mask):
        if b - a < 0.06 * fs or not fast[max(0, a - int(fs)) : a].any():
            continue
        lo = max(0, a - int(0.2 * fs))
        i = lo + int(np.argmax(an[lo : a + 1]))
        if i - 3 * w < 0 or i + 3 * w >= len(an):
            continue
        seg = an[i - w : i + w + 1] - np.median(an[i - 3 * w : i + 3 * w])
        tt = np.linspace(-w, w, 32 * w + 1)
        s = np.interp(tt, np.arange(-w, w + 1), seg)
        j = int(np.argmax(s))
        above = s > 0.5 * s[j]
        left = j - int(np.argmin(above[j::-1])) if not above[: j + 1].all() else 0
        right = j + int(np.argmin(above[j:])) if not above[j:].all() else len(s) - 1
        h = 0.010 * fs
        p = np.interp(np.linspace(-h, h, 41), np.arange(-w, w + 1), pitch[i - w : i + w + 1])
        out.append((float(an[i]), float((tt[right] - tt[left]) / fs * 1e3), float(np.ptp(p))))
    return out


def summarise(name: str, records: list[Record]) -> Summary:
    out = Summary(name, records[0].fs if records else math.nan, files=len(records))
    for rec in records:
        mask = rec.walk
        if mask is None:
            mask = _smooth(np.linalg.norm(rec.gyr, axis=1), rec.fs, 2.0) > 40.0
        acc_norm, gyr_norm = np.linalg.norm(rec.acc, axis=1), np.linalg.norm(rec.gyr, axis=1)
        for x, is_acc in ((acc_norm, True), (gyr_norm, False)):
            psd = _psd(x, rec.fs, mask)
            if psd is None:
                continue
            f, p = psd
            df = f[1] - f[0]
            if is_acc:
                for lo, hi in BANDS:
                    if hi <= rec.fs / 2 + 1e-9:
                        sel = (f > lo) & (f <= hi)
                        out.band_power.setdefault((lo, hi), []).append(float(p[sel].sum() * df))
            else:
                out.gyro_hf.append(float(p[f > 20].sum() * df))
        out.strikes.extend(_strikes(rec, mask))
    return out


# --- data ----------------------------------------------------------------------------------------


def gaitmap() -> list[Record]:
    raw = np.loadtxt(GAITMAP_DIR / "imu_sample.csv", delimiter=",", skiprows=2)
    out = []
    with open(GAITMAP_DIR / "stride_events_sample.csv", newline="") as f:
        events = list(csv.DictReader(f))
    for k, side in enumerate(("left", "right")):
        rows = [e for e in events if e["foot"] == side]
        walk = np.zeros(len(raw), dtype=bool)
        first = int(min(float(e["start"]) for e in rows))
        walk[first : int(max(float(e["end"]) for e in rows))] = True
        acc = raw[:, [1 + k, 3 + k, 5 + k]]
        gyr = raw[:, [7 + k, 9 + k, 11 + k]]
        out.append(Record(f"gaitmap {side}", 204.8, acc, gyr, walk))
    return out


def ipol(folder: Path) -> list[Record]:
    out = []
    for meta_path in sorted(folder.glob("*.json")):
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        for suffix in ("lf", "rf"):
            d = np.loadtxt(meta_path.with_name(f"{meta_path.stem}_{suffix}.txt"), skiprows=2)
            walk = np.zeros(len(d), dtype=bool)
            a, b = (int(x) for x in meta["TrialBoundaries"])
            walk[a:b] = True
            out.append(Record(meta_path.stem, 100.0, d[:, 1:4], np.degrees(d[:, 4:7]), walk))
    return out


def llio(folder: Path) -> list[Record]:
    out = []
    for path in sorted(folder.glob("SensorConnectData_*.csv")):
        d = np.genfromtxt(path, delimiter=",", skip_header=1)
        d = d[np.isfinite(d[:, :7]).all(axis=1)]
        d = d[np.concatenate([[True], np.diff(d[:, 0]) > 0])]  # repeated timestamps
        t = d[:, 0]
        fs = 1.0 / float(np.median(np.diff(t)))
        tu = np.arange(t[0], t[-1], 1.0 / fs)
        acc = np.stack([np.interp(tu, t, d[:, k]) for k in (1, 2, 3)], axis=1) * G
        gyr = np.degrees(np.stack([np.interp(tu, t, d[:, k]) for k in (4, 5, 6)], axis=1))
        out.append(Record(path.stem, fs, acc, gyr))
    return out


def simulated(cadence: float) -> list[Record]:
    from shimmerlive.sim import Scenario, SensorSpec, StandSegment, WalkSegment, simulate

    sc = Scenario(
        name="spectrum",
        sample_rate_hz=204.8,
        seed=1,
        sensor=SensorSpec(placement="foot", side="right", noise="none"),
        segments=(
            StandSegment(5.0),
            WalkSegment(label="w", cadence_ppm=cadence, path=(("straight", 50.0),)),
            StandSegment(5.0),
        ),
    )
    res = simulate(sc)
    fs = res.sample_rate_hz
    acc, gyr = res.ideal["accel_ln"], res.ideal["gyro"]  # no errors, no clipping
    t = np.arange(len(acc)) / fs
    walk = (t > 5.5) & (t < t[-1] - 5.5)
    return [Record(f"simulated foot, {cadence:g} steps/min", fs, acc, gyr, walk)]


# --- tables --------------------------------------------------------------------------------------


def _med(xs: list[float], spec: str = ".1f") -> str:
    return fmt(float(np.median(xs)), spec) if xs else "–"


def tables(rows: list[Summary]) -> str:
    head = ["data", "rate (Hz)", "files", *(f"acceleration {lo}–{hi} Hz" for lo, hi in BANDS),
            "angular rate above 20 Hz ((deg/s)²)", "heel strikes", "peak acceleration (m/s²)",
            "impact width (ms)", "pitch-rate change ±10 ms (deg/s)"]  # fmt: skip
    body = []
    for s in rows:
        st = np.array(s.strikes) if s.strikes else np.empty((0, 3))
        body.append(
            [s.name, fmt(s.fs, ".1f"), str(s.files)]
            + [_med(s.band_power.get(b, []), ".2f") for b in BANDS]
            + [_med(s.gyro_hf, ".0f"), str(len(st))]
            + [_med(list(st[:, k]), ".0f" if k != 1 else ".1f") for k in range(3)]
        )
    return (
        "Medians over the files (band powers of |acceleration| in (m/s²)², walking parts only) "
        "and over the heel strikes.\n\n" + markdown_table(head, body)
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ipol", type=Path, help="the IPOL GaitData folder (uturn.py)")
    ap.add_argument("--llio", type=Path, help="the MicroStrain loop CSV folder (validation.py)")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    rows = [summarise("gaitmap (NilsPod, instep)", gaitmap())]
    if args.ipol:
        rows.append(summarise("IPOL, 19 subjects (XSens MTw, instep)", ipol(args.ipol)))
    if args.llio:
        rows.append(summarise("loops (MicroStrain, foot)", llio(args.llio)))
    for c in CADENCES:
        recs = simulated(c)
        rows.append(summarise(recs[0].name, recs))
    text = tables(rows)
    print(text)
    if not args.no_write:
        write_section("spectrum", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
