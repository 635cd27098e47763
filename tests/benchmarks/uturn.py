"""Real out-and-back walks of 19 healthy subjects (two foot IMUs, 100 Hz) against their
reference gait events: strides found, contact times, the U-turn's heading, the distance.

    python tests/benchmarks/uturn.py --data DIR [--rates 100 51.2] [--no-write]

The data set: Voisard et al., "A reference data set for the study of healthy subject gait with
inertial measurement units", IPOL 2023 (https://www.ipol.im/pub/art/2023/497/), repository
``CyrilVoisard/ipol_dataset_1``, licence AGPL-3.0 (kept beside the data, not in this project).
110 trials: standing, 10 m straight, a U-turn, 10 m back, standing. XSens MTw Awinda on the
instep of each foot at 100 Hz (acceleration in m/s², angular rate in rad/s). Each trial's
``.json`` holds, per foot, the swing phases as [toe-off, heel-strike] sample indices, "provided
with two previously validated algorithms from the literature ... then manually checked", and
the U-turn's boundaries. The reference is therefore an algorithm checked by eye, not motion
capture: a constant offset between its event definition and the engine's is possible.

Every trial goes through the project's generic CSV reader as a user would give it (``--rate
100 --csv-acc Acc_X,Acc_Y,Acc_Z --csv-gyro Gyr_X,Gyr_Y,Gyr_Z --gyro-unit rad/s --placement foot
--resample R``: the rate times the samples by the file's packet counter, and the resampler
fills the lost packets), at 100 Hz and at 51.2 Hz, default preset, nothing chosen on this data.
Per foot:

- strides: a reference swing is found when exactly one stride (mid-stance to mid-stance)
  contains its middle; a stride containing none is extra, one containing two is a merge;
- contacts: the stride's terminal contact against the swing's toe-off, its initial contact
  against the heel-strike (estimate − reference);
- the U-turn: the walk goes out and comes back along the same line, so the heading of the
  stride positions after the turn should be the heading before it + 180°; the difference is
  the heading error of the turn (plus how far from parallel the subject walked);
- the distance: the sum of the stride lengths (about 2 × 10 m; the subject's start and stop
  points are not given, so it has no exact reference) and left against right in the same
  trial (the two feet walk the same path).

Prints the tables and writes them into docs/results.md (between the ``uturn`` markers).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import markdown_table, run_preset, wrap_deg, write_section

from shimmerlive.records import SampleBlock, Stride

DATA_ENV = "SHIMMERLIVE_UTURN_DATA"
NATIVE_HZ = 100.0


@dataclass
class Foot:
    """One foot of one trial at one rate."""

    trial: str
    foot: str
    rate_hz: float
    ref_swings: int = 0
    found: int = 0
    extra: int = 0  # in straight walking, within the trial's boundaries
    extra_turn: int = 0  # overlapping the U-turn
    extra_outside: int = 0  # before or after the trial's boundaries
    extra_lengths_m: list[float] = field(default_factory=list)
    #: the straight-walking extras by what they look like (:func:`extra_kind`)
    extra_kinds: dict[str, int] = field(default_factory=dict)
    merged: int = 0
    ic_err_ms: list[float] = field(default_factory=list)
    tc_err_ms: list[float] = field(default_factory=list)
    turn_err_deg: float = math.nan
    distance_m: float = math.nan
    #: the step frequency of the trial's walk (the walk with the most strides), and the
    #: reference's: 120 / the median interval between its heel strikes
    ppm: float = math.nan
    ref_ppm: float = math.nan
    error: str = ""
    #: the strides that hold one reference swing, and the same with the reference's contacts
    matched: list[tuple[Stride, Stride]] = field(default_factory=list)


def trials(data_dir: Path) -> list[Path]:
    return sorted(data_dir.glob("*.json"), key=lambda p: [int(x) for x in p.stem.split("-")])


def _blocks(path: Path, rate_hz: float) -> tuple[object, list[SampleBlock]]:
    """The trial as a new user reads it: ``--rate 100`` times the samples by the file's
    ``PacketCounter`` (the wireless link lost packets in 145 of the 220 files, and the
    reference events count samples on that counter), the skipped ones are counted as lost,
    and ``--resample`` fills them."""
    from shimmerlive.sources.base import InputOptions
    from shimmerlive.sources.detect import open_source

    opts = InputOptions(
        rate_hz=NATIVE_HZ,
        csv_acc=("Acc_X", "Acc_Y", "Acc_Z"),
        csv_gyro=("Gyr_X", "Gyr_Y", "Gyr_Z"),
        gyro_unit="rad/s",
        placement="foot",
        resample_hz=rate_hz,
    )
    src = open_source(str(path), opts)
    blocks = [b for b in src.items() if isinstance(b, SampleBlock)]
    return replace(src.devices[0], placement="foot"), blocks


def _leg_heading(strides: list[Stride]) -> float:
    """Heading (deg) of the line through the stride end positions (principal axis, pointing
    from the first to the last)."""
    p = np.array([s.position_xy_m for s in strides])
    d = p - p.mean(axis=0)
    _, _, vt = np.linalg.svd(d, full_matrices=False)
    axis = vt[0]
    if np.dot(p[-1] - p[0], axis) < 0:
        axis = -axis
    return math.degrees(math.atan2(axis[1], axis[0]))


#: what an extra stride in straight walking looks like, in the order they are tried: a foot that
#: hardly moved (a shuffle or weight shift: under 5 cm and lifted under 1.5 cm), a turning
#: stride (more than 30°: the reference's U-turn bounds are narrower than the turn), a whole
#: step (25 cm or more: a swing the reference does not list), else a short one (a stance split
#: in two, or a half step). A description of the data, not a rule of the engine.
EXTRA_KINDS = ("shuffle", "turning", "whole step", "short")


def extra_kind(s: Stride) -> str:
    lift = s.foot_clearance_m if math.isfinite(s.foot_clearance_m) else 0.0
    if s.length_m < 0.05 and lift < 0.015:
        return "shuffle"
    if math.isfinite(s.turning_angle_deg) and abs(s.turning_angle_deg) > 30.0:
        return "turning"
    return "whole step" if s.length_m >= 0.25 else "short"


def foot_result(
    meta: dict, path: Path, foot: str, rate_hz: float, settings: dict | None = None
) -> Foot:
    key = "LeftFootEvents" if foot == "left" else "RightFootEvents"
    out = Foot(meta["Filename"], foot, rate_hz)
    swings = [(a / NATIVE_HZ, b / NATIVE_HZ) for a, b in meta[key]]
    out.ref_swings = len(swings)
    info, blocks = _blocks(path, rate_hz)
    run = run_preset("default", info, blocks, (), settings)  # type: ignore[arg-type]
    if run.result is None:
        out.error = run.error
        return out
    strides = list(run.result.strides)
    mids = np.array([(a + b) / 2 for a, b in swings])
    u0, u1 = (x / NATIVE_HZ for x in meta["UTurnBoundaries"])
    first, last = (x / NATIVE_HZ for x in meta["TrialBoundaries"])
    holder: dict[int, list[int]] = {}
    straight: set[int] = set()
    for j, s in enumerate(strides):
        inside = np.flatnonzero((mids > s.start_s) & (mids < s.end_s))
        in_turn = s.end_s > u0 and s.start_s < u1
        if not in_turn:
            straight.add(j)
        if len(inside) == 0:
            out.extra_lengths_m.append(s.length_m)
            if s.end_s <= first or s.start_s >= last:
                out.extra_outside += 1
            elif in_turn:
                out.extra_turn += 1
            else:
                out.extra += 1
                kind = extra_kind(s)
                out.extra_kinds[kind] = out.extra_kinds.get(kind, 0) + 1
        elif len(inside) > 1:
            out.merged += 1
        else:
            holder.setdefault(int(inside[0]), []).append(j)
    for i, js in holder.items():
        if len(js) != 1:
            continue
        out.found += 1
        s = strides[js[0]]
        tc, ic = swings[i]
        ref = replace(s, initial_contact_s=ic, terminal_contact_s=tc, swing_time_s=ic - tc)
        out.matched.append((s, ref))
        if js[0] not in straight:
            continue
        if math.isfinite(s.terminal_contact_s):
            out.tc_err_ms.append(1000.0 * (s.terminal_contact_s - tc))
        if math.isfinite(s.initial_contact_s):
            out.ic_err_ms.append(1000.0 * (s.initial_contact_s - ic))
    before = [s for s in strides if s.end_s <= u0]
    after = [s for s in strides if s.start_s >= u1]
    if len(before) >= 3 and len(after) >= 3:
        out.turn_err_deg = float(wrap_deg(_leg_heading(after) - _leg_heading(before) - 180.0))
    out.distance_m = float(sum(s.length_m for s in strides))
    if run.result.walks:
        out.ppm = max(run.result.walks, key=lambda w: w.strides).step_frequency_ppm
    strikes = np.sort([b for _, b in swings])
    if len(strikes) >= 3:
        out.ref_ppm = 120.0 / float(np.median(np.diff(strikes)))
    return out


def _stat(xs: list[float]) -> str:
    a = np.asarray(xs, dtype=float)
    a = a[np.isfinite(a)]
    if not len(a):
        return "–"
    return f"{a.mean():+.1f} / {a.std():.1f} / {np.abs(a).mean():.1f}"


def tables(feet: list[Foot], rates: list[float], n_trials: int, seconds: float) -> str:
    rows, worst = [], []
    for rate in rates:
        for foot in ("left", "right"):
            fs = [f for f in feet if f.rate_hz == rate and f.foot == foot and not f.error]
            failed = sum(1 for f in feet if f.rate_hz == rate and f.foot == foot and f.error)
            ref = sum(f.ref_swings for f in fs)
            found = sum(f.found for f in fs)
            lengths = [x for f in fs for x in f.extra_lengths_m]
            turns = [abs(f.turn_err_deg) for f in fs if math.isfinite(f.turn_err_deg)]
            rows.append(
                [
                    f"{rate:g} Hz, {foot}" + (f" ({failed} failed)" if failed else ""),
                    f"{found}/{ref} ({100 * found / max(ref, 1):.2f} %)",
                    str(sum(f.merged for f in fs)),
                    f"{sum(f.extra for f in fs)} / {sum(f.extra_turn for f in fs)} / "
                    f"{sum(f.extra_outside for f in fs)}",
                    f"{np.median(lengths):.2f}" if lengths else "–",
                    _stat([e for f in fs for e in f.ic_err_ms]),
                    _stat([e for f in fs for e in f.tc_err_ms]),
                    f"{np.median(turns):.1f} / {np.percentile(turns, 90):.1f} / {max(turns):.1f}"
                    if turns
                    else "–",
                ]
            )
            if fs:
                bad = min(fs, key=lambda f: (f.found - f.extra - f.merged) / max(f.ref_swings, 1))
                worst.append(
                    f"{rate:g} Hz, {foot}: trial {bad.trial}, {bad.found}/{bad.ref_swings} "
                    f"found, {bad.merged} merged, {bad.extra} extra in straight walking"
                )
    head = [
        "rate, foot",
        "reference swings found",
        "merged strides",
        "extra strides: straight / U-turn / outside the trial",
        "extra strides' median length (m)",
        "IC error, straight walking: mean / SD / MAE (ms)",
        "TC error, straight walking: mean / SD / MAE (ms)",
        "U-turn heading error median / 90th pct / max (°)",
    ]
    krows = []
    for rate in rates:
        for foot in ("left", "right"):
            fs = [f for f in feet if f.rate_hz == rate and f.foot == foot and not f.error]
            krows.append(
                [f"{rate:g} Hz, {foot}", str(sum(f.extra for f in fs))]
                + [str(sum(f.extra_kinds.get(k, 0) for f in fs)) for k in EXTRA_KINDS]
            )
    khead = ["rate, foot", "extra strides, straight walking", *EXTRA_KINDS]
    drows = []
    for rate in rates:
        by_trial: dict[str, dict[str, float]] = {}
        for f in feet:
            if f.rate_hz == rate and math.isfinite(f.distance_m):
                by_trial.setdefault(f.trial, {})[f.foot] = f.distance_m
        d = [v for t in by_trial.values() for v in t.values()]
        lr = [abs(t["left"] - t["right"]) for t in by_trial.values() if len(t) == 2]
        drows.append(
            [
                f"{rate:g} Hz",
                f"{np.mean(d):.2f} ± {np.std(d):.2f} ({min(d):.1f}–{max(d):.1f})",
                f"{np.median(lr):.2f} / {np.percentile(lr, 90):.2f} / {max(lr):.2f}",
            ]
        )
    dhead = [
        "rate",
        "distance per foot, m (mean ± SD, range)",
        "|left − right| m, median / 90th pct / max",
    ]
    return (
        f"{n_trials} trials × 2 feet, default preset, online; {seconds:.0f} s. Reference: the "
        "data set's swing phases (validated algorithms, checked by hand; not motion capture).\n\n"
        + markdown_table(head, rows)
        + "\n\nWorst trial per cell (fewest found minus merged and extra in straight walking): "
        + "; ".join(worst)
        + ".\n\n"
        + "The extra strides in straight walking, by what they look like (a description, not a "
        "rule of the engine): a shuffle (under 5 cm, lifted under 1.5 cm: a weight shift while "
        "standing or a stance split in two), a turning stride (over 30°, outside the reference's "
        "U-turn bounds), a whole step (25 cm or more, where the reference lists no swing), or a "
        "short one (5-25 cm).\n\n"
        + markdown_table(khead, krows)
        + "\n\n"
        + markdown_table(dhead, drows)
    )


TWO_UNIT = (
    ("step_time_lr_s", "step time left → right"),
    ("step_time_rl_s", "step time right → left"),
    ("single_support_left_s", "single support, left"),
    ("single_support_right_s", "single support, right"),
    ("double_support_s", "double support"),
)


def cadence_table(feet: list[Foot], rates: list[float]) -> str:
    """The walk's step frequency: both feet of one trial walk the same steps, so they should
    agree; and against the reference's median heel-strike interval (which leaves out the
    U-turn's slower strides that the walk's figure holds, so a few steps/min apart is
    expected)."""
    rows = []
    for rate in rates:
        by_trial: dict[str, dict[str, Foot]] = {}
        for f in feet:
            if f.rate_hz == rate and not f.error and math.isfinite(f.ppm):
                by_trial.setdefault(f.trial, {})[f.foot] = f
        lr = [abs(b["left"].ppm - b["right"].ppm) for b in by_trial.values() if len(b) == 2]
        ref = [
            abs(f.ppm - f.ref_ppm)
            for b in by_trial.values()
            for f in b.values()
            if math.isfinite(f.ref_ppm)
        ]

        def stat(xs: list[float]) -> str:
            a = np.asarray(xs)
            return f"{np.median(a):.2f} / {np.percentile(a, 90):.2f} / {a.max():.2f}"

        rows.append([f"{rate:g} Hz", str(len(lr)), stat(lr), stat(ref)])
    head = [
        "rate",
        "trials",
        "left against right, steps/min apart: median / 90th pct / max",
        "walk against reference, steps/min apart: median / 90th pct / max",
    ]
    return markdown_table(head, rows)


def two_unit_table(feet: list[Foot], rates: list[float]) -> str:
    """Both feet of a trial through the report's two-unit parameters, once with the engine's
    contacts and once with the reference's on the same strides: the difference per trial."""
    from shimmerlive.algorithms.gait_params import two_unit_parameters

    rows = []
    for rate in rates:
        trials_: dict[str, dict[str, Foot]] = {}
        for f in feet:
            if f.rate_hz == rate and not f.error:
                trials_.setdefault(f.trial, {})[f.foot] = f
        diffs: dict[str, list[float]] = {k: [] for k, _ in TWO_UNIT}
        used = 0
        for both in trials_.values():
            if len(both) != 2:
                continue
            left, right = both["left"].matched, both["right"].matched
            ours = two_unit_parameters([o for o, _ in left], [o for o, _ in right])
            ref = two_unit_parameters([r for _, r in left], [r for _, r in right])
            if ours["reason"] or ref["reason"]:
                continue
            used += 1
            for k, _ in TWO_UNIT:
                if ours[k] is not None and ref[k] is not None:
                    diffs[k].append(1000.0 * (ours[k] - ref[k]))
        for k, name in TWO_UNIT:
            d = np.asarray(diffs[k])
            rows.append(
                [
                    f"{rate:g} Hz",
                    name,
                    str(used),
                    f"{d.mean():+.1f} / {np.abs(d).mean():.1f} / {np.abs(d).max():.1f}"
                    if len(d)
                    else "–",
                ]
            )
    head = ["rate", "parameter", "trials", "engine − reference per trial: mean / MAE / max (ms)"]
    return markdown_table(head, rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", help=f"the data set's GaitData folder (else ${DATA_ENV})")
    ap.add_argument("--rates", type=float, nargs="+", default=[NATIVE_HZ, 51.2])
    ap.add_argument("--trials", type=int, help="only the first N trials")
    ap.add_argument("--no-write", action="store_true", help="only print the tables")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="override a default-preset setting (comparisons)")  # fmt: skip
    args = ap.parse_args()
    settings: dict = {}
    for kv in args.set:
        k, v = kv.split("=", 1)
        settings[k] = {"true": True, "false": False}.get(v.lower(), v)
        if isinstance(settings[k], str):
            settings[k] = float(v)
    d = args.data or os.environ.get(DATA_ENV)
    if not d or not Path(d).is_dir():
        print(f"no data: give --data DIR (the GaitData folder) or set ${DATA_ENV}; see the "
              "script's docstring for where it comes from", file=sys.stderr)  # fmt: skip
        return 2
    files = trials(Path(d))[: args.trials]
    t0 = time.perf_counter()
    feet: list[Foot] = []
    for meta_path in files:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        for foot, suffix in (("left", "lf"), ("right", "rf")):
            imu = meta_path.with_name(f"{meta_path.stem}_{suffix}.txt")
            for rate in args.rates:
                feet.append(foot_result(meta, imu, foot, rate, settings or None))
    text = (
        tables(feet, args.rates, len(files), time.perf_counter() - t0)
        + "\n\nTwo-unit parameters (the report's steady-state rule, on the strides that hold a "
        "reference swing), the engine's contacts against the reference's:\n\n"
        + two_unit_table(feet, args.rates)
        + "\n\nStep frequency of each trial's walk (the report's figure), left against right "
        "and against the reference's median heel-strike interval:\n\n"
        + cadence_table(feet, args.rates)
    )
    print(text)
    bad = [f for f in feet if f.error]
    for f in bad[:5]:
        print(f"failed: {f.trial} {f.foot} {f.rate_hz:g} Hz: {f.error}", file=sys.stderr)
    if not args.no_write:
        write_section("uturn", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
