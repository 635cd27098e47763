"""Accuracy benchmark of the gait presets against ground truth.

    python tests/benchmarks/accuracy.py [--seeds 1 2 3] [--no-write]

(a) the simulated ``thesis`` scenario (noise on, encoded to Shimmer3 packets and decoded) for
several seeds, both presets: stance-phase recall/precision, per-walk step frequency error,
stride length MAE, end-of-walk position error after the best rigid 2D alignment, heading change
error per walk;
(b) the real gaitmap walk resampled to 51.2 Hz, both presets: reference strides found, missed
and extra, stride length and velocity MAE per foot against motion capture;
(c) gaitmap's batch ``RtsKalman`` on the same resampled data, at the reference stride borders.

Prints the tables and writes them into docs/results.md (between the ``accuracy`` markers).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import (
    RESULTS,
    VARIANTS,
    fmt,
    foot_of,
    gaitmap_input,
    gaitmap_reference,
    gaitmap_rts,
    markdown_table,
    max_abs,
    mean,
    real_metrics,
    run_preset,
    sim_metrics,
    sim_session,
    write_section,
)

#: the thesis's own per-walk step frequency estimates (seed document, chapter 5), walks 1-9
THESIS_REPORTED_PPM = (69.81, 69.63, 71.02, 83.33, 85.63, 85.78, 99.92, 100.13, 99.84)


# the same walks at other rates, default preset with the same settings
OTHER_RATES_HZ = (102.4, 204.8, 1024.0)


def _rate_name(rate_hz: float) -> str:
    return f"default, the same walks at {rate_hz:g} Hz"


def simulated(seeds: list[int]) -> tuple[str, dict]:
    # the same walks sampled at other rates (the default preset's settings are in seconds and
    # physical units, so they are unchanged): how much of the error is the 51.2 Hz sampling
    variants = (*VARIANTS, *((_rate_name(r), "default", None) for r in OTHER_RATES_HZ))
    per: dict[str, list] = {name: [] for name, _, _ in variants}
    errors: dict[str, str] = {}
    raw_path = True
    first_walks: dict[str, list] = {}
    first_truth: dict = {}
    for seed in seeds:
        ses = sim_session(seed)
        raw_path = raw_path and ses.raw_path
        if not first_truth:
            first_truth = ses.truth
        at_rate = {_rate_name(r): sim_session(seed, rate_hz=r) for r in OTHER_RATES_HZ}
        for name, preset, settings in variants:
            s = at_rate.get(name, ses)
            run = run_preset(preset, s.info, s.blocks, s.labels, settings)
            if run.result is None:
                errors[name] = run.error
                continue
            per[name].append(sim_metrics(run.result, s.truth, run.timing_trim, run.timing_contacts))
            first_walks.setdefault(name, run.result.walks)
    header = [
        "preset",
        "stance recall %",
        "stance precision %",
        "walks found",
        "step freq. err. mean |·| / max (ppm)",
        "strides matched",
        "stride length MAE (cm)",
        "end-of-walk error mean / max (% of distance)",
        "heading change err. mean |·| / max (°)",
    ]
    rows = []
    summary: dict = {}
    for preset, _, _ in variants:
        ms = per[preset]
        if not ms:
            rows.append([preset, f"not available: {errors.get(preset, '?')}"] + [""] * 8)
            continue
        ppm = [e for m in ms for e in m.ppm_err if math.isfinite(e)]
        n_nan_ppm = sum(1 for m in ms for e in m.ppm_err if not math.isfinite(e))
        sl = [e for m in ms for e in m.sl_abs_err]
        end = [e for m in ms for e in m.end_err_pct]
        hd = [e for m in ms for e in m.heading_err]
        rec = mean([m.stance_recall for m in ms]) * 100
        prec = mean([m.stance_precision for m in ms]) * 100
        by_ppm: dict[float, list[float]] = {}
        for m in ms:
            for k, v in m.sl_err_by_ppm.items():
                by_ppm.setdefault(k, []).extend(v)
        summary[preset] = dict(
            rec=rec, prec=prec, ppm=ppm, sl=sl, end=end, hd=hd, by_ppm=by_ppm, n_nan=n_nan_ppm
        )
        rows.append(
            [
                preset,
                fmt(rec, ".2f"),
                fmt(prec, ".2f"),
                f"{sum(m.walks_found for m in ms)}/{sum(m.walks_true for m in ms)}",
                f"{fmt(mean(np.abs(ppm)), '.2f')} / {fmt(max_abs(ppm), '.2f')}"
                + (f" ({n_nan_ppm} walks without a value)" if n_nan_ppm else ""),
                f"{sum(m.stride_matched for m in ms)}/{sum(m.stride_true for m in ms)} "
                f"({sum(m.stride_est for m in ms)} est.)",
                fmt(mean(sl) * 100, ".1f"),
                f"{fmt(mean(end), '.2f')} / {fmt(max(end) if end else math.nan, '.2f')}",
                f"{fmt(mean(np.abs(hd)), '.1f')} / {fmt(max_abs(hd), '.1f')}",
            ]
        )
    note = (
        f"Simulated `thesis` scenario (9 walks, 51.2 Hz, right ankle, `shimmer3` noise), seeds "
        f"{', '.join(map(str, seeds))}; "
        + (
            "signals encoded to Shimmer3 packets and decoded by the device layer."
            if raw_path
            else "physical signals fed directly (device codec not available)."
        )
    )
    cad = sorted({k for p in summary.values() for k in p["by_ppm"]})
    bias_rows = [
        [p]
        + [
            fmt(mean(summary[p]["by_ppm"].get(k, [])) * 100, ".1f")
            + " / "
            + fmt(mean(np.abs(summary[p]["by_ppm"].get(k, []))) * 100, ".1f")
            for k in cad
        ]
        for p in summary
    ]
    bias = markdown_table(
        ["preset"] + [f"{k:g} ppm walks: SL mean err. / MAE (cm)" for k in cad], bias_rows
    )
    walk_rows = []
    tw = first_truth.get("walks", [])
    for k, w in enumerate(tw):
        inner = [s for s in first_truth["strides"] if s["walk"] == k][1:-1]
        true_ppm = 120.0 / float(np.mean([s["end_s"] - s["start_s"] for s in inner]))
        row = [
            str(k + 1),
            f"{w['target_ppm']:g}",
            f"{true_ppm:.2f}",
            f"{THESIS_REPORTED_PPM[k]:.2f}" if k < len(THESIS_REPORTED_PPM) else "–",
        ]
        for name in ("default", "thesis"):
            walks = [x for x in first_walks.get(name, []) if x.label == w["label"]]
            row.append(fmt(walks[0].step_frequency_ppm, ".2f") if walks else "–")
        walk_rows.append(row)
    walk_table = markdown_table(
        [
            "walk",
            "metronome (ppm)",
            f"simulated truth, seed {seeds[0]}",
            "the thesis's estimate (its real walks)",
            "default preset",
            "thesis preset",
        ],
        walk_rows,
    )
    return (
        note
        + "\n\n"
        + markdown_table(header, rows)
        + "\n\n"
        + bias
        + "\n\nPer-walk step frequency next to the thesis's own table (its walks were real, "
        + "ours simulated, so only the size of the errors compares):\n\n"
        + walk_table,
        summary,
    )


def targets(sim: dict, real: dict) -> str:
    """The issue's accuracy targets for the default preset, with the measured values."""
    rows = []

    def add(target: str, value: str, ok: bool | None) -> None:
        rows.append([target, value, "–" if ok is None else ("met" if ok else "**missed**")])

    d = sim.get("default")
    if d is None:
        add("simulated thesis scenario", "default preset not available", None)
    else:
        add(
            "stance recall and precision ≥ 99.5 %",
            f"{d['rec']:.2f} / {d['prec']:.2f} %",
            d["rec"] >= 99.5 and d["prec"] >= 99.5,
        )
        worst = max_abs(d["ppm"])
        add(
            "per-walk step frequency within 0.3 ppm of truth",
            f"mean {mean(np.abs(d['ppm'])):.2f}, worst {worst:.2f} ppm"
            + (f", {d['n_nan']} walks without a value" if d["n_nan"] else ""),
            worst <= 0.3 and not d["n_nan"],
        )
        sl = mean(d["sl"]) * 100
        add("stride length MAE ≤ 3 cm", f"{sl:.1f} cm", sl <= 3.0)
        end = max(d["end"]) if d["end"] else math.nan
        add(
            "end-of-walk position error ≤ 0.5 % of distance (every walk)",
            f"mean {mean(d['end']):.2f} %, worst {end:.2f} %",
            end <= 0.5,
        )
        hd = max_abs(d["hd"])
        add("heading change within 3° of truth (every walk)", f"worst {hd:.1f}°", hd <= 3.0)
    for foot in ("left", "right"):
        m = real.get(("default", foot))
        r = real.get(("rts", foot))
        if m is None:
            add(f"real walk, {foot} foot", "default preset not available", None)
            continue
        add(
            f"real walk, {foot}: in straight walking every reference stride found, no extra",
            f"{m.straight - m.straight_missed}/{m.straight} found, {m.straight_extra} extra "
            f"(all strides, turns too: {m.found}/{m.ref} found, {m.extra} extra)",
            m.straight_missed == 0 and m.straight_extra == 0,
        )
        sl = mean(m.sl_abs_err) * 100
        rts = mean(r.sl_abs_err) * 100 if r is not None else math.nan
        add(
            f"real walk, {foot}: stride length MAE ≤ 3.5 cm and below RtsKalman",
            f"{sl:.1f} cm (RtsKalman {fmt(rts, '.1f')} cm)",
            sl <= 3.5 and (not math.isfinite(rts) or sl < rts),
        )
        v = mean(m.vel_abs_err)
        add(
            f"real walk, {foot}: velocity MAE ≤ 0.04 m/s (reported, against mocap gait velocity)",
            f"{v:.3f} m/s (length / border duration, like for like: {mean(m.vel_dur_abs_err):.3f})",
            v <= 0.04,
        )
    return markdown_table(["target (default preset)", "measured", "verdict"], rows)


def real() -> tuple[str, dict]:
    ref = gaitmap_reference()
    try:
        inp = gaitmap_input(51.2)
    except Exception as exc:
        return f"real data not available: {type(exc).__name__}: {exc}", {}
    header = [
        "method",
        "foot",
        "ref. strides",
        "found",
        "missed",
        "extra",
        "straight walking: found / missed / extra",
        "SL mean err. (cm)",
        "SL MAE (cm)",
        "velocity MAE, reported vs mocap gait velocity (m/s)",
        "velocity MAE, length / border duration, like for like (m/s)",
    ]
    rows = []
    summary: dict = {}
    for preset, engine, settings in VARIANTS:
        for info in inp.infos:
            foot = foot_of(info.device)
            run = run_preset(engine, info, inp.blocks[info.device], (), settings)
            if run.result is None:
                rows.append([preset, foot, f"not available: {run.error}"] + [""] * 8)
                continue
            est = [(s.start_s, s.end_s, s.length_m, s.velocity_mps) for s in run.result.strides]
            m = real_metrics(ref[foot], est)
            summary[(preset, foot)] = m
            rows.append(
                [
                    preset,
                    foot,
                    str(m.ref),
                    str(m.found),
                    str(m.missed),
                    str(m.extra),
                    f"{m.straight - m.straight_missed}/{m.straight} / {m.straight_missed} / "
                    f"{m.straight_extra}",
                    fmt(mean(m.sl_err) * 100, ".1f"),
                    fmt(mean(m.sl_abs_err) * 100, ".1f"),
                    fmt(mean(m.vel_abs_err), ".3f"),
                    fmt(mean(m.vel_dur_abs_err), ".3f"),
                ]
            )
    for info in inp.infos:
        foot = foot_of(info.device)
        est, _secs, err = gaitmap_rts(inp.blocks[info.device], ref[foot], 51.2)
        if err:
            rows.append(["gaitmap RtsKalman (batch)", foot, err] + [""] * 8)
            continue
        m = real_metrics(ref[foot], est)
        summary[("rts", foot)] = m
        rows.append(
            [
                "gaitmap RtsKalman (batch, given the reference borders)",
                foot,
                str(m.ref),
                "–",
                "–",
                "–",
                "–",
                fmt(mean(m.sl_err) * 100, ".1f"),
                fmt(mean(m.sl_abs_err) * 100, ".1f"),
                fmt(mean(m.vel_abs_err), ".3f"),
                fmt(mean(m.vel_dur_abs_err), ".3f"),
            ]
        )
    note = (
        "Real gaitmap example walk (two feet, instep, 2 × 20 m with a turn), read by the "
        f"{inp.note}. Strides match a reference stride (mocap min_vel to min_vel) when start and "
        "end are both within 0.25 s; extra = unmatched estimated strides inside a contiguous run "
        "of reference strides; 'straight walking' leaves out the reference strides over which the "
        "foot turns by more than 45° in the mocap orientation (left: the 167° turn stride; "
        "right: one stride of 119°), and extras inside them. 'Reported' compares the velocity "
        "each method reports with the mocap gait velocity as gaitmap's parameter module "
        "defines it for min_vel strides: the "
        "mocap stride length over the mocap initial-contact-to-initial-contact time (default "
        "preset: its length over its own initial-contact-to-initial-contact time; thesis: its "
        "mean swing speed; RtsKalman: its length over the mocap contact times, as gaitmap would "
        "compute it from these events). 'Like for like' divides each estimated length by its "
        "own stride duration (mid-stance to mid-stance) and the reference length by the "
        "reference border duration (min_vel to min_vel)."
    )
    return note + "\n\n" + markdown_table(header, rows), summary


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--no-write", action="store_true", help="only print the tables")
    args = ap.parse_args()
    sim_text, sim_summary = simulated(args.seeds)
    print("## (a) Simulated thesis scenario\n")
    print(sim_text)
    real_text, real_summary = real()
    target_text = targets(sim_summary, real_summary)
    print("\n## (b, c) Real gaitmap walk at 51.2 Hz\n")
    print(real_text)
    print("\n## Accuracy targets\n")
    print(target_text)
    if not args.no_write:
        write_section(
            "accuracy",
            "### (a) Simulated `thesis` scenario\n\n"
            + sim_text
            + "\n\n### (b) Real walk at 51.2 Hz, and (c) gaitmap's RtsKalman\n\n"
            + real_text
            + "\n\n### Accuracy targets\n\n"
            + target_text,
        )
        print(f"\nwritten to {RESULTS}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
