"""How the sampling of the simulated sensor shapes the default preset's errors.

    python tests/benchmarks/sampling.py [--seed 1] [--no-write]

The simulated `thesis` walks without sensor noise (``noise = "none"``), so that what remains is
the sampling and the algorithm: sampled directly at 51.2 Hz (as `simulate` does: the simulated
sensor has no bandwidth limit, so heel-strike transients alias), sampled at 204.8 Hz, and
sampled at 204.8 Hz through a causal 2nd-order Butterworth low-pass (a sensor's bandwidth) with
and without taking every 4th sample (51.2 Hz). Physical signals are fed to the engine directly
(no packet encoding), in 1 s blocks.

Prints the table and writes it into docs/results.md (between the ``sampling`` markers).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
from scipy.signal import butter, sosfilt

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import (
    RESULTS,
    fmt,
    markdown_table,
    match_strides,
    mean,
    rechunk,
    run_preset,
    sim_metrics,
    write_section,
)

from shimmerlive.records import DeviceInfo, Label, SampleBlock
from shimmerlive.sim import load_scenario, simulate

HIGH_HZ = 204.8
CHANNELS = ("accel_ln", "accel_wr", "gyro")

# (name, low-pass corner in Hz or None, keep every k-th sample)
CASES: tuple[tuple[str, float | None, int], ...] = (
    ("51.2 Hz, sampled directly (as simulated)", None, 4),
    ("204.8 Hz, sampled directly", None, 1),
    ("204.8 Hz through an 80 Hz low-pass", 80.0, 1),
    ("204.8 Hz through a 40 Hz low-pass", 40.0, 1),
    ("204.8 Hz through a 20 Hz low-pass", 20.0, 1),
    ("51.2 Hz: 40 Hz low-pass, every 4th sample", 40.0, 4),
    ("51.2 Hz: 20 Hz low-pass, every 4th sample", 20.0, 4),
)


def run_case(res, truth: dict, corner_hz: float | None, step: int) -> list[str]:
    ch = {k: np.asarray(res.channels[k], dtype=float) for k in CHANNELS if k in res.channels}
    if corner_hz is not None:
        sos = butter(2, corner_hz, fs=HIGH_HZ, output="sos")
        ch = {k: sosfilt(sos, v, axis=0) for k, v in ch.items()}
    t = res.t_s[::step]
    ch = {k: v[::step] for k, v in ch.items()}
    rate = HIGH_HZ / step
    info = DeviceInfo(device="right", placement="ankle", side="right", sample_rate_hz=rate)
    block = SampleBlock(device="right", t_s=t, seq=np.arange(len(t), dtype=np.int64), channels=ch)
    labels = [Label(w["label"], float(w["start_s"]), float(w["end_s"])) for w in truth["walks"]]
    run = run_preset("default", info, rechunk([block], round(rate)), labels, None)
    if run.result is None:
        return [f"not available: {run.error}", "", "", "", "", ""]
    m = sim_metrics(run.result, truth, run.timing_trim, run.timing_contacts)
    tstr = truth["strides"]
    tol = 0.25 * float(np.median([s["end_s"] - s["start_s"] for s in tstr]))
    pairs = match_strides(
        [(s["start_s"], s["end_s"]) for s in tstr],
        [(s.start_s, s.end_s) for s in run.result.strides],
        tol,
    )
    err = np.array([run.result.strides[j].length_m - tstr[i]["length_m"] for i, j in pairs])
    big = int(np.sum(np.abs(err) > 0.05))
    return [
        fmt(float(np.mean(err)) * 100, ".1f"),
        fmt(mean(m.sl_abs_err) * 100, ".1f"),
        f"{big}/{len(err)}",
        f"{fmt(mean(m.end_err_pct), '.2f')} / {fmt(max(m.end_err_pct), '.2f')}",
        fmt(float(np.max(np.abs(m.heading_err))), ".1f"),
    ]


def real_rows() -> list[list[str]]:
    """The real gaitmap walk (204.8 Hz) brought to lower rates by point sampling (every k-th
    sample, as a sensor with a wide bandwidth sampled slowly) or by the project's anti-alias
    resampler (`--resample`)."""
    from _common import foot_of, gaitmap_input, gaitmap_reference, real_metrics

    try:
        ref = gaitmap_reference()
        full = gaitmap_input(HIGH_HZ)
    except Exception as exc:  # the shared data is not there
        return [[f"real data not available: {type(exc).__name__}: {exc}", "", "", "", ""]]
    cases: list[tuple[str, int, bool]] = [
        ("204.8 Hz as recorded", 1, False),
        ("102.4 Hz, every 2nd sample", 2, False),
        ("51.2 Hz, every 4th sample", 4, False),
        ("51.2 Hz, anti-alias resampler", 4, True),
    ]
    rows = []
    for name, step, resample in cases:
        inp = gaitmap_input(HIGH_HZ / step) if resample else full
        cells = [name]
        for settings in (None, {"impact_hidden": 1.0}):
            for info in full.infos:
                foot = foot_of(info.device)
                blocks = inp.blocks[info.device]
                if not resample and step > 1:
                    t = np.concatenate([b.t_s for b in blocks])[::step]
                    ch = {k: np.concatenate([b.channels[k] for b in blocks])[::step]
                          for k in CHANNELS if k in blocks[0].channels}  # fmt: skip
                    one = SampleBlock(info.device, t, np.arange(len(t), dtype=np.int64), ch)
                    blocks = rechunk([one], round(HIGH_HZ / step))
                run_info = dataclasses.replace(info, sample_rate_hz=HIGH_HZ / step)
                run = run_preset("default", run_info, blocks, (), settings)
                if run.result is None:
                    cells.append(f"not available: {run.error}")
                    continue
                est = [(x.start_s, x.end_s, x.length_m, x.velocity_mps) for x in run.result.strides]
                m = real_metrics(ref[foot], est)
                sl, vel = fmt(mean(m.sl_abs_err) * 100, ".1f"), fmt(mean(m.vel_abs_err), ".3f")
                cells.append(f"{sl} cm, {vel} m/s")
        rows.append(cells)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-write", action="store_true", help="only print the table")
    args = ap.parse_args()
    sc = load_scenario("thesis")
    sc = dataclasses.replace(sc, sensor=dataclasses.replace(sc.sensor, noise="none"))
    res = simulate(sc, seed=args.seed, rate_hz=HIGH_HZ)
    truth = res.truth.to_json()
    header = [
        "sensor sampling (no noise)",
        "SL mean err. (cm)",
        "SL MAE (cm)",
        "strides off by > 5 cm",
        "end-of-walk error mean / max (%)",
        "heading change err. max (°)",
    ]
    rows = []
    for name, corner, step in CASES:
        rows.append([name, *run_case(res, truth, corner, step)])
        print(" | ".join(rows[-1]), flush=True)
    text = (
        f"Simulated `thesis` scenario, seed {args.seed}, without sensor noise, default preset. "
        "The low-pass is a causal 2nd-order Butterworth applied at 204.8 Hz to the "
        "accelerometers and the gyroscope; '51.2 Hz, sampled directly' takes every 4th sample "
        "of the 204.8 Hz simulation (the walk depends only on the seed, not on the rate).\n\n"
        + markdown_table(header, rows)
    )
    real = real_rows()
    text += (
        "\n\nThe real gaitmap walk (foot, 204.8 Hz, motion-capture reference) at lower rates, "
        "default preset: stride length MAE and velocity MAE (against the mocap gait velocity) "
        "per foot. 'Every k-th sample' is what a sensor whose own bandwidth is wider than half "
        "the sample rate delivers; the resampler low-passes first. The last two columns with "
        "the heel strike's sampling error modelled (`impact_hidden=1`, off for a generic CSV "
        "by default; docs/algorithms.md).\n\n"
        + markdown_table(
            ["sampling", "left foot", "right foot", "left, strike model", "right, strike model"],
            real,
        )
    )
    print()
    print(text)
    if not args.no_write:
        write_section("sampling", text)
        print(f"\nwritten to {RESULTS}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
