"""Validation matrix of the default preset on walks it was not tuned on.

    python tests/benchmarks/validation.py [--quick | --full] [--tuning] [--data DIR]
                                          [--jobs 2] [--no-write] [--sensor-error NAME=VALUE]

``--sensor-error scale_sigma=0`` (repeatable) takes one of the simulated sensor's errors out
(``sim.ErrorModel``), to measure what it costs; such a run does not write the results file.

(a) Simulated grid: cadence 50 … 130 steps/min × placement (foot, ankle) × 51.2, 102.4 and
    204.8 Hz × mount (level, yaw ±30°, roll and pitch ±10°) × path (the thesis path,
    rectangles turning left and right, 50 m straight, a figure-eight) × 3 seeds. By default
    every (cadence, placement, rate, path) with the mounts rotated through them so that every
    mount meets every cadence, path and placement: 240 cells, 720 walks, about a minute on 2
    idle cores. ``--full`` runs the whole product (1200 cells, 3600 walks, about 5 minutes idle,
    half an hour on a loaded machine); ``--quick`` one seed of 48 cells (every cadence ×
    placement × rate).
(b) Ankle variants the engine does not assume: other pivot (ankle joint) heights and sensor
    heights on the shank, a soft-tissue wobble after heel strike, harder and softer heel strikes.
(c) gaitmap's real walk at 204.8, 102.4 and 51.2 Hz: strides against the mocap strides and the
    whole path against the mocap heel-marker path after the best rigid 2D alignment.
(d) Real loop walks from another lab (``--data DIR`` or ``SHIMMERLIVE_LOOP_DATA``; see
    docs/results.md for where to get them): closure at the native rate and at 51.2 Hz, beside
    gaitmap's ``RtsKalman`` on the same resampled samples (bench extra), and the 51.2 Hz
    strides against the native rate's (last heading, path RMS after a rigid fit).

Every simulated cell also reports issue 12's gait-event targets (initial and terminal contact
bias and MAE, stance and swing time MAE) against the truth's stance phases, matched as
``events.py`` does. The real out-and-back walks of 19 subjects are ``uturn.py``.

``--set NAME=VALUE`` applies to every part, the real walks included.

Seeds: settings are chosen on the tuning seeds (1, 2, 3; ``--tuning``) and reported on the
held-out seeds (11, 12, 13, the default). The simulated signals (with the ``shimmer3`` error
model) go to the engine directly, in 1 s blocks, without packet encoding.

Prints the tables, writes them into docs/results.md (between the ``validation`` markers) and
draws docs/img/validation.png (matplotlib, bench extra). Runs on ``--jobs`` processes.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from multiprocessing import Pool
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import (
    GAITMAP_DIR,
    GAITMAP_RATE_HZ,
    RESULTS,
    fmt,
    foot_of,
    gaitmap_input,
    gaitmap_reference,
    gaitmap_rts,
    markdown_table,
    match_strides,
    mean,
    real_metrics,
    rechunk,
    rigid_align_2d,
    rts_positions,
    run_preset,
    sim_metrics,
    write_section,
)

from shimmerlive.algorithms.ins import quat_to_matrix, yaw_between
from shimmerlive.records import DeviceInfo, Label, SampleBlock
from shimmerlive.sim.imu import ErrorModel

CADENCES = (50.0, 60.0, 70.0, 85.0, 100.0, 110.0, 120.0, 130.0)
PLACEMENTS = ("foot", "ankle")
RATES = (51.2, 102.4, 204.8)
MOUNTS: dict[str, tuple[float, float, float]] = {
    "level": (0.0, 0.0, 0.0),
    "yaw +30°": (0.0, 0.0, 30.0),
    "yaw −30°": (0.0, 0.0, -30.0),
    "roll/pitch +10°": (10.0, 10.0, 0.0),
    "roll/pitch −10°": (-10.0, -10.0, 0.0),
}
_S, _T = "straight", "turn"
PATHS: dict[str, tuple[tuple[str, float], ...]] = {
    "thesis": ((_S, 8), (_T, 90), (_S, 8), (_T, 180), (_S, 8), (_T, -90), (_S, 8)),
    "rectangle left": ((_S, 10), (_T, 90), (_S, 5), (_T, 90), (_S, 10), (_T, 90), (_S, 5)),
    "rectangle right": ((_S, 10), (_T, -90), (_S, 5), (_T, -90), (_S, 10), (_T, -90), (_S, 5)),
    "straight 50 m": ((_S, 50),),
    "figure-eight": (
        (_S, 5), (_T, 90), (_S, 5), (_T, 90), (_S, 5), (_T, 90), (_S, 10),
        (_T, -90), (_S, 5), (_T, -90), (_S, 5), (_T, -90), (_S, 5),
    ),
}  # fmt: skip
TUNING_SEEDS = (1, 2, 3)
HELD_OUT_SEEDS = (11, 12, 13)
#: ankle variants: (name, GaitParameters overrides)
VARIANTS: tuple[tuple[str, dict[str, float]], ...] = (
    ("as simulated (joint 8.5 cm up, sensor 9 cm above it)", {}),
    ("ankle joint 7 cm above the floor", {"ankle_height_m": 0.07}),
    ("ankle joint 10.5 cm above the floor", {"ankle_height_m": 0.105}),
    ("sensor 5 cm above the joint", {"shank_sensor_height_m": 0.05}),
    ("sensor 15 cm above the joint", {"shank_sensor_height_m": 0.15}),
    ("soft tissue: 1° wobble at 12 Hz", {"tissue_wobble_deg": 1.0}),
    ("soft tissue: 2.5° wobble at 8 Hz", {"tissue_wobble_deg": 2.5, "tissue_wobble_hz": 8.0}),
    ("hard heel strike (12 ms, heel at 1.3 m/s)", {"ankle_impact_s": 0.012,
                                                   "heel_contact_speed_mps": 1.3}),
    ("soft heel strike (50 ms, heel at 0.7 m/s)", {"ankle_impact_s": 0.05,
                                                   "heel_contact_speed_mps": 0.7}),
)  # fmt: skip
VARIANT_CADENCES = (50.0, 85.0, 120.0)
STRAIGHT_DEG = 15.0  # a true stride turning less than this is straight walking
STAND_S = 10.0

# issue 8's targets (default preset, online, worst cell)
T_RECALL = 99.8
T_MAE_FAST_CM, T_MAE_51_CM = 2.0, 2.5
T_STRAIGHT_MAX_CM = 8.0
T_PPM = 0.2
T_END_PCT = 0.5
T_GAITMAP_MAE_CM = 1.8
T_GAITMAP_END_PCT = 0.3
T_LOOP_PCT = 0.5
# issue 12's event targets (the same cells)
T_EVENT_BIAS_MS = 10.0
T_EVENT_MAE_FAST_MS, T_EVENT_MAE_51_MS = 15.0, 20.0
T_PHASE_MAE_MS = 20.0


# --- one simulated walk ------------------------------------------------------------------------


@dataclass(frozen=True)
class Job:
    cadence: float
    placement: str
    rate: float
    mount: str
    path: str
    seed: int
    variant: str = ""
    gait: tuple[tuple[str, float], ...] = ()
    settings: tuple[tuple[str, Any], ...] = ()
    errors: tuple[tuple[str, float], ...] = ()  # overrides of the `shimmer3` sensor errors

    @property
    def cell(self) -> tuple:
        return (self.variant, self.placement, self.rate, self.cadence, self.mount, self.path)


@dataclass
class WalkResult:
    job: Job
    error: str = ""
    stances_true: int = 0
    stances_matched: int = 0
    stances_est: int = 0
    strides_true: int = 0
    straight_true: int = 0
    straight_merged: int = 0
    straight_split: int = 0
    sl_err: list[float] = field(default_factory=list)  # matched strides, est - true (m)
    straight_err: list[float] = field(default_factory=list)
    ppm_err: float = math.nan
    end_pct: float = math.nan
    seconds: float = 0.0
    # gait events against the truth's stance phases (events.py's matching), ms
    ic_err: list[float] = field(default_factory=list)
    tc_err: list[float] = field(default_factory=list)
    stance_err: list[float] = field(default_factory=list)
    swing_err: list[float] = field(default_factory=list)


def _scenario(job: Job):
    from shimmerlive.sim import Scenario, SensorSpec, StandSegment, WalkSegment

    return Scenario(
        name="validation",
        sample_rate_hz=job.rate,
        seed=job.seed,
        sensor=SensorSpec(
            placement=job.placement,  # type: ignore[arg-type]
            side="right",
            mount_rpy_deg=MOUNTS[job.mount],
            noise="shimmer3",
        ),
        segments=(
            StandSegment(STAND_S),
            WalkSegment(
                label=f"{job.cadence:g} ppm {job.path}",
                cadence_ppm=job.cadence,
                path=PATHS[job.path],  # type: ignore[arg-type]
            ),
            StandSegment(STAND_S),
        ),
    )


def run_walk(job: Job) -> WalkResult:
    from shimmerlive.sim import GaitParameters, simulate

    out = WalkResult(job)
    t0 = time.perf_counter()
    errors = replace(ErrorModel(), **dict(job.errors)) if job.errors else None
    res = simulate(_scenario(job), params=GaitParameters(**dict(job.gait)), errors=errors)
    truth = res.truth.to_json()
    n = len(res.t_s)
    info = DeviceInfo(
        device="right", placement=job.placement, side="right", sample_rate_hz=res.sample_rate_hz
    )
    ch = {k: res.channels[k] for k in ("accel_ln", "accel_wr", "gyro")}
    block = SampleBlock("right", res.t_s, np.arange(n, dtype=np.int64), ch)
    labels = [Label(w["label"], float(w["start_s"]), float(w["end_s"])) for w in truth["walks"]]
    run = run_preset(
        "default",
        info,
        rechunk([block], round(res.sample_rate_hz)),
        labels,
        dict(job.settings) or None,
    )
    out.seconds = time.perf_counter() - t0
    if run.result is None:
        out.error = run.error
        return out
    result = run.result
    m = sim_metrics(result, truth, run.timing_trim, run.timing_contacts)
    ts = truth["stance_phases"]
    out.stances_true = len(ts)
    out.stances_est = len(result.stance_phases)
    out.stances_matched = round(m.stance_recall * len(ts)) if ts else 0
    out.ppm_err = m.ppm_err[0] if m.ppm_err else math.nan
    out.end_pct = m.end_err_pct[0] if m.end_err_pct else math.nan
    # strides: straight ones turn less than STRAIGHT_DEG (foot yaw at the stride's ends)
    tstr = truth["strides"]
    out.strides_true = len(tstr)
    rot = quat_to_matrix(res.truth.quat_wxyz)
    fs = res.sample_rate_hz

    def at(t: float) -> np.ndarray:
        return rot[min(n - 1, max(0, round(t * fs)))]

    straight = [
        abs(math.degrees(yaw_between(at(s["start_s"]), at(s["end_s"])))) < STRAIGHT_DEG
        for s in tstr
    ]
    out.straight_true = sum(straight)
    tol = 0.25 * float(np.median([s["end_s"] - s["start_s"] for s in tstr]))
    pairs = match_strides(
        [(s["start_s"], s["end_s"]) for s in tstr],
        [(s.start_s, s.end_s) for s in result.strides],
        tol,
    )
    for i, j in pairs:
        e = result.strides[j].length_m - tstr[i]["length_m"]
        out.sl_err.append(e)
        if straight[i]:
            out.straight_err.append(e)
    # merged: an estimated stride with a boundary between two straight true strides inside it;
    # split: a straight true stride with an estimated stride boundary inside it (both farther
    # than the matching tolerance from the stride's ends)
    est = [(s.start_s, s.end_s) for s in result.strides]
    ends = np.array(sorted({x for e in est for x in e}))
    inner = [
        tstr[i]["end_s"]
        for i in range(len(tstr) - 1)
        if straight[i] and straight[i + 1] and tstr[i + 1]["walk"] == tstr[i]["walk"]
    ]
    inner_t = np.array(inner)
    for a, b in est:
        out.straight_merged += int(np.any((inner_t > a + tol) & (inner_t < b - tol)))
    edge = {0, len(tstr) - 1}  # strides leaving and entering standing: their ends are conventions
    edge |= {i for i in range(1, len(tstr)) if tstr[i]["walk"] != tstr[i - 1]["walk"]}
    edge |= {i - 1 for i in range(1, len(tstr)) if tstr[i]["walk"] != tstr[i - 1]["walk"]}
    for i, x in enumerate(tstr):
        if straight[i] and i not in edge:
            out.straight_split += int(
                np.any((ends > x["start_s"] + tol) & (ends < x["end_s"] - tol))
            )
    from events import EventErrors, match_truth  # issue 12's event targets, same matching

    ev = EventErrors()
    match_truth(list(result.strides), truth, ev)
    out.ic_err = [1000.0 * x for x in ev.ic]
    out.tc_err = [1000.0 * x for x in ev.tc]
    out.stance_err = [1000.0 * x for x in ev.stance]
    out.swing_err = [1000.0 * x for x in ev.swing]
    return out


# --- the designs -------------------------------------------------------------------------------


def grid_jobs(
    mode: str,
    seeds: Sequence[int],
    settings: dict[str, Any],
    errors: tuple[tuple[str, float], ...] = (),
) -> list[Job]:
    """Simulated grid: ``full`` the whole product; ``sampled`` every (cadence, placement, rate,
    path) with the mount rotated through (every mount meets every cadence, path and
    placement); ``quick`` every (cadence, placement, rate) with path and mount rotated."""
    mounts, paths = list(MOUNTS), list(PATHS)
    st = tuple(sorted(settings.items()))
    jobs = []
    for ci, c in enumerate(CADENCES):
        for pi, pl in enumerate(PLACEMENTS):
            for ri, r in enumerate(RATES):
                if mode == "quick":
                    combos = [(paths[(ci + ri) % 5], mounts[(ci + 2 * pi + ri) % 5])]
                elif mode == "full":
                    combos = [(p, mo) for p in paths for mo in mounts]
                else:
                    combos = [
                        (p, mounts[(ci + ki + 2 * pi + ri) % 5]) for ki, p in enumerate(paths)
                    ]
                for p, mo in combos:
                    for s in seeds:
                        jobs.append(Job(c, pl, r, mo, p, s, settings=st, errors=errors))
    return jobs


def variant_jobs(
    mode: str,
    seeds: Sequence[int],
    settings: dict[str, Any],
    errors: tuple[tuple[str, float], ...] = (),
) -> list[Job]:
    st = tuple(sorted(settings.items()))
    jobs = []
    for vi, (name, gait) in enumerate(VARIANTS):
        for ci, c in enumerate(VARIANT_CADENCES):
            rates = RATES if mode != "quick" else (RATES[(vi + ci) % 3],)
            for r in rates:
                for s in seeds:
                    jobs.append(
                        Job(c, "ankle", r, "level", "rectangle left", s, name,
                            tuple(sorted(gait.items())), st, errors)
                    )  # fmt: skip
    return jobs


# --- aggregation -------------------------------------------------------------------------------


@dataclass
class Cell:
    key: tuple
    walks: list[WalkResult]

    def _all(self, name: str) -> list[float]:
        return [x for w in self.walks for x in getattr(w, name)]

    @property
    def errors(self) -> list[str]:
        return [w.error for w in self.walks if w.error]

    @property
    def recall(self) -> float:
        t = sum(w.stances_true for w in self.walks)
        return 100.0 * sum(w.stances_matched for w in self.walks) / t if t else math.nan

    @property
    def precision(self) -> float:
        e = sum(w.stances_est for w in self.walks)
        return 100.0 * sum(w.stances_matched for w in self.walks) / e if e else math.nan

    @property
    def merged_split(self) -> int:
        return sum(w.straight_merged + w.straight_split for w in self.walks)

    @property
    def mae_cm(self) -> float:
        return 100.0 * mean(np.abs(self._all("sl_err")))

    @property
    def bias_cm(self) -> float:
        return 100.0 * mean(self._all("sl_err"))

    @property
    def straight_max_cm(self) -> float:
        e = self._all("straight_err")
        return 100.0 * float(np.max(np.abs(e))) if e else math.nan

    @property
    def ppm_max(self) -> float:
        v = [abs(w.ppm_err) for w in self.walks]
        return max(v) if v and all(math.isfinite(x) for x in v) else math.inf

    @property
    def end_max(self) -> float:
        v = [w.end_pct for w in self.walks]
        return max(v) if v and all(math.isfinite(x) for x in v) else math.inf

    def event_bias_ms(self, name: str) -> float:
        """|mean| of an event's error (``ic`` or ``tc``) over the cell's strides, ms."""
        return abs(mean(self._all(f"{name}_err")))

    def event_mae_ms(self, name: str) -> float:
        return mean(np.abs(self._all(f"{name}_err")))


def cells_of(results: Sequence[WalkResult]) -> list[Cell]:
    by: dict[tuple, list[WalkResult]] = defaultdict(list)
    for r in results:
        by[r.job.cell].append(r)
    return [Cell(k, v) for k, v in sorted(by.items(), key=lambda kv: _sort_key(kv[0]))]


def _sort_key(k: tuple) -> tuple:
    variant, pl, rate, cad, mount, path = k
    vi = next((i for i, (n, _) in enumerate(VARIANTS) if n == variant), -1)
    return (vi, PLACEMENTS.index(pl), rate, cad, list(MOUNTS).index(mount), list(PATHS).index(path))


def mae_target(rate: float) -> float:
    return T_MAE_51_CM if rate < 100 else T_MAE_FAST_CM


def event_mae_target(rate: float) -> float:
    return T_EVENT_MAE_51_MS if rate < 100 else T_EVENT_MAE_FAST_MS


def cell_name(c: Cell, with_variant: bool = False) -> str:
    variant, pl, rate, cad, mount, path = c.key
    base = f"{pl}, {rate:g} Hz, {cad:g} ppm, {mount}, {path}"
    return f"{variant}: {base}" if with_variant else base


# measures: (name, value, worst-is-max?, target check)
def worst_rows(cells: Sequence[Cell], with_variant: bool = False) -> list[list[str]]:
    rows = []

    def add(measure: str, target: str, value, ok) -> None:
        vals = [(value(c), c) for c in cells]
        vals = [(v, c) for v, c in vals if not (isinstance(v, float) and math.isnan(v))]
        if not vals:
            rows.append([measure, target, "–", "–", "–"])
            return
        v, c = max(vals, key=lambda vc: vc[0]) if ok[1] else min(vals, key=lambda vc: vc[0])
        failing = sum(1 for vv, cc in vals if not ok[0](vv, cc))
        rows.append(
            [
                measure,
                target,
                fmt(v, ".2f") if isinstance(v, float) else str(v),
                cell_name(c, with_variant),
                "met" if failing == 0 else f"**missed** in {failing} of {len(vals)} cells",
            ]
        )

    add(
        "stance recall (%)",
        f"≥ {T_RECALL}",
        lambda c: c.recall,
        (lambda v, c: v >= T_RECALL, False),
    )
    add(
        "stance precision (%)",
        f"≥ {T_RECALL}",
        lambda c: c.precision,
        (lambda v, c: v >= T_RECALL, False),
    )
    add(
        "merged or split strides in straight walking",
        "0",
        lambda c: c.merged_split,
        (lambda v, c: v == 0, True),
    )
    add(
        "stride length MAE (cm)",
        f"≤ {T_MAE_FAST_CM} (≥ 102.4 Hz), ≤ {T_MAE_51_CM} (51.2 Hz)",
        lambda c: c.mae_cm,
        (lambda v, c: v <= mae_target(c.key[2]), True),
    )
    add(
        "stride length MAE over its target",
        "≤ 1",
        lambda c: c.mae_cm / mae_target(c.key[2]),
        (lambda v, c: v <= 1.0, True),
    )
    add(
        "largest straight-walking stride error (cm)",
        f"≤ {T_STRAIGHT_MAX_CM}",
        lambda c: c.straight_max_cm,
        (lambda v, c: v <= T_STRAIGHT_MAX_CM, True),
    )
    add(
        "step frequency error (ppm)",
        f"≤ {T_PPM}",
        lambda c: c.ppm_max,
        (lambda v, c: v <= T_PPM, True),
    )
    add(
        "end-of-walk error (% of distance)",
        f"≤ {T_END_PCT}",
        lambda c: c.end_max,
        (lambda v, c: v <= T_END_PCT, True),
    )
    for ev, name in (("ic", "initial contact"), ("tc", "terminal contact")):
        add(
            f"{name}: mean bias, absolute (ms; issue 12)",
            f"≤ {T_EVENT_BIAS_MS:g}",
            lambda c, ev=ev: c.event_bias_ms(ev),
            (lambda v, c: v <= T_EVENT_BIAS_MS, True),
        )
        add(
            f"{name}: MAE over its target (issue 12: ≤ {T_EVENT_MAE_FAST_MS:g} ms at ≥ 102.4 "
            f"Hz, ≤ {T_EVENT_MAE_51_MS:g} ms at 51.2 Hz)",
            "≤ 1",
            lambda c, ev=ev: c.event_mae_ms(ev) / event_mae_target(c.key[2]),
            (lambda v, c: v <= 1.0, True),
        )
    add(
        "stance and swing time MAE, the larger (ms; issue 12)",
        f"≤ {T_PHASE_MAE_MS:g}",
        lambda c: max(c.event_mae_ms("stance"), c.event_mae_ms("swing")),
        (lambda v, c: v <= T_PHASE_MAE_MS, True),
    )
    return rows  # fmt: skip


WORST_HEADER = ["measure (worst cell)", "target", "worst value", "worst cell", "verdict"]


def cell_rows(cells: Sequence[Cell], with_variant: bool = False) -> list[list[str]]:
    rows = []
    for c in cells:
        variant, pl, rate, cad, mount, path = c.key
        head = [variant] if with_variant else []
        if c.errors:
            rows.append([*head, pl, f"{rate:g}", f"{cad:g}", mount, path, f"failed: {c.errors[0]}"]
                        + [""] * 7)  # fmt: skip
            continue
        rows.append(
            [
                *head,
                pl,
                f"{rate:g}",
                f"{cad:g}",
                mount,
                path,
                str(len(c.walks)),
                f"{fmt(c.recall, '.1f')} / {fmt(c.precision, '.1f')}",
                str(c.merged_split),
                f"{fmt(c.bias_cm, '.1f')} / {fmt(c.mae_cm, '.1f')}",
                fmt(c.straight_max_cm, ".1f"),
                fmt(c.ppm_max, ".2f"),
                fmt(c.end_max, ".2f"),
            ]
        )
    return rows


CELL_HEADER = [
    "placement",
    "Hz",
    "ppm",
    "mount",
    "path",
    "walks",
    "stance recall / precision (%)",
    "straight merged + split",
    "SL mean err. / MAE (cm)",
    "max straight stride err. (cm)",
    "max step freq. err. (ppm)",
    "max end err. (%)",
]


def by_cadence_rows(cells: Sequence[Cell]) -> list[list[str]]:
    """Worst over mounts and paths, per placement, rate and cadence."""
    groups: dict[tuple, list[Cell]] = defaultdict(list)
    for c in cells:
        groups[(c.key[1], c.key[2], c.key[3])].append(c)
    rows = []
    order = sorted(groups, key=lambda k: (PLACEMENTS.index(k[0]), k[1], k[2]))
    for pl, rate, cad in order:
        cs = groups[(pl, rate, cad)]
        rows.append(
            [
                pl,
                f"{rate:g}",
                f"{cad:g}",
                fmt(min(c.recall for c in cs), ".1f"),
                str(sum(c.merged_split for c in cs)),
                f"{fmt(mean([c.mae_cm for c in cs]), '.1f')} / "
                f"{fmt(max(c.mae_cm for c in cs), '.1f')}",
                fmt(max(c.straight_max_cm for c in cs), ".1f"),
                fmt(max(c.ppm_max for c in cs), ".2f"),
                fmt(max(c.end_max for c in cs), ".2f"),
            ]
        )
    return rows


CADENCE_HEADER = [
    "placement",
    "Hz",
    "ppm",
    "worst recall (%)",
    "straight merged + split",
    "SL MAE mean / worst cell (cm)",
    "max straight stride err. (cm)",
    "max step freq. err. (ppm)",
    "max end err. (%)",
]


def plot(cells: Sequence[Cell], path: Path) -> str:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except Exception as exc:
        return f"(plot not drawn: matplotlib not available, {type(exc).__name__})"
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), sharex=True)
    colours = {51.2: "tab:red", 102.4: "tab:blue", 204.8: "tab:green"}
    for col, pl in enumerate(PLACEMENTS):
        for row, (what, label, target) in enumerate(
            (
                ("mae_cm", "stride length MAE (cm)", None),
                ("end_max", "end-of-walk error (% of distance)", T_END_PCT),
            )
        ):
            ax = axes[row][col]
            for rate in RATES:
                cs = [c for c in cells if c.key[1] == pl and c.key[2] == rate]
                cads = sorted({c.key[3] for c in cs})
                worst = [max(getattr(c, what) for c in cs if c.key[3] == k) for k in cads]
                avg = [mean([getattr(c, what) for c in cs if c.key[3] == k]) for k in cads]
                ax.plot(cads, worst, "o-", color=colours[rate], label=f"{rate:g} Hz, worst cell")
                ax.plot(
                    cads, avg, "s--", color=colours[rate], alpha=0.5, label=f"{rate:g} Hz, mean"
                )
            if target is not None:
                ax.axhline(target, color="k", lw=0.8, ls=":", label="target")
            else:
                ax.axhline(T_MAE_FAST_CM, color="k", lw=0.8, ls=":", label="target ≥ 102.4 Hz")
                ax.axhline(T_MAE_51_CM, color="tab:red", lw=0.8, ls=":", label="target 51.2 Hz")
            ax.set_title(f"{pl}: {label}")
            ax.set_xlabel("cadence (steps/min)")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            ax.set_ylim(bottom=0)
    axes[0][0].legend(fontsize=7)
    fig.suptitle("Default preset on the held-out simulated walks (worst over mounts and paths)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return f"![validation matrix: error against cadence](img/{path.name})"


MEASURES = ("recall", "precision", "merged_split", "mae_cm", "straight_max_cm", "ppm_max",
            "end_max")  # fmt: skip
HIGHER_IS_BETTER = ("recall", "precision")


def save_cells(cells: Sequence[Cell], path: str) -> None:
    import json

    data = {"|".join(map(str, c.key)): {m: getattr(c, m) for m in MEASURES} for c in cells}
    Path(path).write_text(json.dumps(data, indent=0), encoding="utf-8")


def compare_cells(cells: Sequence[Cell], path: str) -> str:
    """Per measure: cells better / worse than in a saved run (beyond a small tolerance), the
    largest worsening and the worst cell before and now."""
    import json

    old = json.loads(Path(path).read_text(encoding="utf-8"))
    tol = {"recall": 0.01, "precision": 0.01, "merged_split": 0, "mae_cm": 0.2,
           "straight_max_cm": 1.0, "ppm_max": 0.03, "end_max": 0.1}  # fmt: skip
    lines = [f"compared with {path}:"]
    for m in MEASURES:
        better = worse = 0
        big, where = 0.0, ""
        now_vals, old_vals = [], []
        for c in cells:
            o = old.get("|".join(map(str, c.key)))
            if o is None:
                continue
            a, b = float(o[m]), float(getattr(c, m))
            old_vals.append(a)
            now_vals.append(b)
            d = (a - b) if m in HIGHER_IS_BETTER else (b - a)  # > 0: worse now
            if not math.isfinite(d):
                continue
            if d > tol[m]:
                worse += 1
                if d > big:
                    big, where = d, cell_name(c)
            elif d < -tol[m]:
                better += 1
        pick = min if m in HIGHER_IS_BETTER else max
        lines.append(
            f"  {m}: worst {pick(old_vals):.2f} -> {pick(now_vals):.2f}; {better} cells better, "
            f"{worse} worse" + (f" (most: +{big:.2f} in {where})" if worse else "")
        )
    return "\n".join(lines)


# --- real walks --------------------------------------------------------------------------------


def _mocap_heel() -> dict[str, np.ndarray]:
    """Heel (FCC) and toe markers per foot, (N, 4) x, y heel and x, y toe, metres, 100 Hz."""
    import csv

    with open(GAITMAP_DIR / "mocap_sample.csv", newline="") as f:
        rows = list(csv.reader(f))
    names, axes = rows[0], rows[1]
    data = np.array([[float(v) for v in r] for r in rows[2:]])
    col = {(names[i], axes[i]): i for i in range(1, len(names))}
    out = {}
    for foot, p in (("left", "L"), ("right", "R")):
        idx = [col[(f"{p}_FCC", "x")], col[(f"{p}_FCC", "y")]]
        idx += [col[(f"{p}_TOE", "x")], col[(f"{p}_TOE", "y")]]
        out[foot] = data[:, idx] / 1000.0
    return out


MOCAP_HZ = 100.0


def align_with_offset(
    est: np.ndarray, heel: np.ndarray, heading: np.ndarray, iters: int = 50
) -> tuple[np.ndarray, np.ndarray]:
    """Rigid 2D alignment of the sensor points ``est`` onto the heel points, with the sensor's
    constant offset from the heel in the foot frame (rotated by the mocap foot ``heading``)
    fitted too: the instep sensor is not on the heel. Returns (aligned est, reference points =
    heel + offset)."""
    d = np.zeros(2)
    for _ in range(iters):
        c, s = np.cos(heading), np.sin(heading)
        ref = heel + np.stack([c * d[0] - s * d[1], s * d[0] + c * d[1]], axis=1)
        aligned = rigid_align_2d(est, ref)
        # with the rotation fixed, the translation and the offset are linear
        r = aligned - heel
        a = np.zeros((2 * len(est), 4))
        a[0::2, 0], a[1::2, 1] = 1.0, 1.0
        a[0::2, 2], a[0::2, 3] = c, -s
        a[1::2, 2], a[1::2, 3] = s, c
        sol = np.linalg.lstsq(a, r.reshape(-1), rcond=None)[0]
        d = sol[2:]
    c, s = np.cos(heading), np.sin(heading)
    ref = heel + np.stack([c * d[0] - s * d[1], s * d[0] + c * d[1]], axis=1)
    return rigid_align_2d(est, ref), ref


def gaitmap_rows(
    settings: dict[str, Any] | None = None,
) -> tuple[list[list[str]], list[list[str]], dict]:
    ref = gaitmap_reference()
    markers = _mocap_heel()
    rows, path_rows = [], []
    summary: dict = {}
    for rate in (204.8, 102.4, 51.2):
        inp = gaitmap_input(rate if rate < GAITMAP_RATE_HZ else None)
        for info in inp.infos:
            foot = foot_of(info.device)
            run = run_preset(
                "default", replace(info, sample_rate_hz=rate), inp.blocks[info.device], (), settings
            )
            if run.result is None:
                rows.append([f"{rate:g}", foot, f"not available: {run.error}"] + [""] * 5)
                continue
            strides = run.result.strides
            est = [(s.start_s, s.end_s, s.length_m, s.velocity_mps) for s in strides]
            m = real_metrics(ref[foot], est)
            rts, _, err = gaitmap_rts(inp.blocks[info.device], ref[foot], rate)
            rts_mae = mean(real_metrics(ref[foot], rts).sl_abs_err) * 100 if not err else 0.0
            rows.append(
                [
                    f"{rate:g}",
                    foot,
                    f"{m.found}/{m.ref}",
                    f"{m.straight - m.straight_missed}/{m.straight} / {m.straight_extra}",
                    fmt(mean(m.sl_err) * 100, ".1f"),
                    fmt(mean(m.sl_abs_err) * 100, ".1f"),
                    fmt(mean(m.vel_abs_err), ".3f"),
                    fmt(rts_mae, ".1f") if not err else "not available",
                ]
            )
            # whole path: stride end points (mid-stance) against the heel marker there
            mk = markers[foot]
            ends = [(s.end_s, *s.position_xy_m) for s in strides]
            starts = strides[0].start_s if strides else 0.0
            pts_t = np.array([starts] + [e[0] for e in ends])
            first = np.array(run.result.trajectory_xy_m[0][1:]) if run.result.trajectory_xy_m else 0
            est_xy = np.vstack([np.atleast_2d(first), np.array([e[1:] for e in ends])])
            k = np.clip(np.round(pts_t * MOCAP_HZ).astype(int), 0, len(mk) - 1)
            heel = mk[k, :2]
            toe = mk[k, 2:]
            heading = np.arctan2(toe[:, 1] - heel[:, 1], toe[:, 0] - heel[:, 0])
            aligned, refp = align_with_offset(est_xy, heel, heading)
            dist = float(np.sum(np.linalg.norm(np.diff(heel, axis=0), axis=1)))
            end_pct = 100.0 * float(np.linalg.norm(aligned[-1] - refp[-1])) / dist
            rms = float(np.sqrt(np.mean(np.sum((aligned - refp) ** 2, axis=1))))
            plain = rigid_align_2d(est_xy, heel)
            plain_end = 100.0 * float(np.linalg.norm(plain[-1] - heel[-1])) / dist
            path_rows.append(
                [
                    f"{rate:g}",
                    foot,
                    str(len(est_xy)),
                    f"{dist:.1f}",
                    f"{rms * 100:.1f}",
                    f"{end_pct:.2f}",
                    f"{plain_end:.2f}",
                ]
            )
            summary[(rate, foot)] = (mean(m.sl_abs_err) * 100, end_pct)
    return rows, path_rows, summary


LOOP_ENV = "SHIMMERLIVE_LOOP_DATA"


#: the NGIMU loop walks of xioTechnologies/Gait-Tracking (their README: the foot ends where
#: it started)
NGIMU_LOOPS = ("short_walk.csv", "long_walk.csv")


def loop_files(data_dirs: Sequence[str] | str | None) -> list[Path]:
    """The loop walks in the folders given (``--data``, more than once; else ``$LOOP_ENV``,
    folders joined by ``os.pathsep``): MicroStrain's ``SensorConnectData_*.csv`` and the
    NGIMU walks :data:`NGIMU_LOOPS`."""
    given = [data_dirs] if isinstance(data_dirs, str) else list(data_dirs or [])
    dirs = given or [d for d in os.environ.get(LOOP_ENV, "").split(os.pathsep) if d]
    out: list[Path] = []
    for d in dirs:
        if Path(d).is_dir():
            out += sorted(Path(d).glob("SensorConnectData_*.csv"))
            out += [Path(d) / n for n in NGIMU_LOOPS if (Path(d) / n).is_file()]
    return out


def loop_rows(
    files: Sequence[Path], settings: dict[str, Any] | None = None
) -> tuple[list[list[str]], dict]:
    """Closure of the default preset and of RtsKalman on the same resampled samples."""
    from shimmerlive.sources.base import InputOptions
    from shimmerlive.sources.detect import open_source

    rows = []
    summary: dict = {}
    for f in files:
        with open(f, encoding="utf-8") as fh:
            cols = fh.readline().strip().split(",")
        acc = tuple(c for c in cols if c.endswith("scaledAccelX") or c.endswith("scaledAccelY")
                    or c.endswith("scaledAccelZ"))  # fmt: skip
        gyr = tuple(c for c in cols if c.endswith(("scaledGyroX", "scaledGyroY", "scaledGyroZ")))
        native_strides: list = []
        for rate in (None, 51.2):
            opts = (
                InputOptions(
                    csv_time="Time",
                    csv_acc=acc,
                    csv_gyro=gyr,
                    acc_unit="g",
                    gyro_unit="rad/s",
                    placement="foot",
                )
                if acc
                else InputOptions(placement="foot")  # NGIMU: the names give units and axes
            )
            probe = open_source(str(f), opts)
            native = probe.devices[0].sample_rate_hz
            target = float(rate or round(native))
            src = open_source(str(f), replace(opts, resample_hz=target))
            blocks = [b for b in src.items() if isinstance(b, SampleBlock)]
            info = replace(src.devices[0], placement="foot", sample_rate_hz=target)
            run = run_preset("default", info, blocks, (), settings or None)
            repeated = getattr(probe, "repeated_timestamps", 0)
            if run.result is None or not run.result.walks:
                rows.append([f.name, f"{target:g}", "failed", run.error] + [""] * 5)
                continue
            if rate is None:
                native_strides = run.result.strides
                against = "–"
            else:
                against = _against_native(run.result.strides, native_strides)
            tr = np.array([(x, y) for _, x, y in run.result.trajectory_xy_m])
            dist = sum(s.length_m for s in run.result.strides)
            closure = float(np.linalg.norm(tr[-1] - tr[0]))
            pos, err = rts_positions(blocks, target)
            rts_closure = float(np.linalg.norm(pos[-1, :2] - pos[0, :2])) if pos is not None else 0
            rows.append(
                [
                    f.name,
                    f"{target:g}",
                    str(repeated),
                    str(len(run.result.strides)),
                    f"{dist:.1f}",
                    f"{closure:.2f} m, {100 * closure / dist:.2f} %",
                    err or f"{rts_closure:.2f} m, {100 * rts_closure / dist:.2f} %",
                    against,
                ]
            )
            summary[(f.name, target)] = (
                100 * closure / dist,
                100 * rts_closure / dist if not err else math.nan,
            )
    return rows, summary


def _against_native(strides: Sequence[Any], native: Sequence[Any]) -> str:
    """The 51.2 Hz strides against those at the native rate of the same walk: the last
    stride's heading difference and the RMS distance of the stride ends after the best rigid
    2D fit (the native rate as the reference: what resampling costs)."""
    n = min(len(strides), len(native))
    if n < 2 or len(strides) != len(native):
        return f"strides differ ({len(strides)} against {len(native)})"
    dh = (strides[n - 1].heading_deg - native[n - 1].heading_deg + 180.0) % 360.0 - 180.0
    a = np.array([s.position_xy_m for s in native[:n]])
    fit = rigid_align_2d(np.array([s.position_xy_m for s in strides[:n]]), a)
    rms = float(np.sqrt(np.mean(np.sum((fit - a) ** 2, axis=1))))
    return f"{dh:+.1f}°, {rms:.2f} m"


LOOP_HEADER = [
    "file",
    "Hz",
    "repeated timestamps merged",
    "strides",
    "distance (m)",
    "default preset: closure",
    "RtsKalman (same samples): closure",
    "against the native rate: last heading, path RMS",
]


# --- main --------------------------------------------------------------------------------------


def run_all(jobs: Sequence[Job], n_jobs: int) -> list[WalkResult]:
    t0 = time.perf_counter()
    out: list[WalkResult] = []
    if n_jobs <= 1:
        for j in jobs:
            out.append(run_walk(j))
    else:
        with Pool(n_jobs) as pool:
            for i, r in enumerate(pool.imap_unordered(run_walk, jobs, chunksize=2)):
                out.append(r)
                if (i + 1) % 50 == 0:
                    print(f"  {i + 1}/{len(jobs)} walks, {time.perf_counter() - t0:.0f} s",
                          flush=True)  # fmt: skip
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true", help="one seed, 48 cells")
    g.add_argument("--full", action="store_true", help="the whole product (1200 cells)")
    ap.add_argument("--tuning", action="store_true", help="the tuning seeds (1, 2, 3)")
    ap.add_argument("--seeds", type=int, nargs="+", help="other seeds")
    ap.add_argument(
        "--data",
        action="append",
        default=[],
        help=f"a folder of real loop walks; more than once (else ${LOOP_ENV})",
    )
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="override a default-preset setting (for tuning)")  # fmt: skip
    ap.add_argument("--sensor-error", action="append", default=[], metavar="NAME=VALUE",
                    help="override one of the simulated `shimmer3` sensor errors (sim.ErrorModel), "
                    "e.g. scale_sigma=0: what that error costs")  # fmt: skip
    ap.add_argument("--only", choices=("grid", "variants", "real"), help="one part only")
    ap.add_argument("--save", metavar="JSON", help="write every cell's figures to this file")
    ap.add_argument("--compare", metavar="JSON", help="compare every cell with a --save file")
    ap.add_argument("--no-write", action="store_true", help="only print the tables")
    args = ap.parse_args()
    mode = "quick" if args.quick else "full" if args.full else "sampled"
    seeds = args.seeds or (TUNING_SEEDS if args.tuning else HELD_OUT_SEEDS)
    if args.quick and not args.seeds:
        seeds = seeds[:1]
    settings: dict[str, Any] = {}
    for kv in args.set:
        k, v = kv.split("=", 1)
        settings[k] = {"true": True, "false": False}.get(v.lower(), v)
        if isinstance(settings[k], str):
            settings[k] = float(v)
    names = {f.name for f in fields(ErrorModel)}
    err: dict[str, float] = {}
    for kv in args.sensor_error:
        k, _, v = kv.partition("=")
        if k not in names or k == "gyro_bias_dps":
            known = ", ".join(sorted(names - {"gyro_bias_dps"}))
            ap.error(f"--sensor-error {kv}: no such scalar sensor error; one of {known}")
        try:
            err[k] = float(v)
        except ValueError:
            ap.error(f"--sensor-error {kv}: give a number, e.g. {k}=0")
    errors = tuple(sorted(err.items()))
    if errors:  # not the default sensor: the results file keeps the default's tables
        args.no_write = True
    error_text = "`shimmer3` sensor errors" + (
        " but " + ", ".join(f"{k} = {v:g}" for k, v in errors) if errors else ""
    )
    t_start = time.perf_counter()
    parts: list[str] = []
    seed_text = (
        f"seeds {', '.join(map(str, seeds))} ("
        + ("tuning" if tuple(seeds) == TUNING_SEEDS else "held out: never used to choose settings")
        + ")"
    )
    grid_cells: list[Cell] = []
    if args.only in (None, "grid"):
        jobs = grid_jobs(mode, seeds, settings, errors)
        print(f"(a) simulated grid: {len(jobs)} walks", flush=True)
        res = run_all(jobs, args.jobs)
        grid_cells = cells_of(res)
        if args.save:
            save_cells(grid_cells, args.save)
        if args.compare:
            print(compare_cells(grid_cells, args.compare))
        worst = markdown_table(WORST_HEADER, worst_rows(grid_cells))
        per_cad = markdown_table(CADENCE_HEADER, by_cadence_rows(grid_cells))
        cells = markdown_table(CELL_HEADER, cell_rows(grid_cells))
        img = (
            plot(grid_cells, RESULTS.parent / "img" / "validation.png") if not args.no_write else ""
        )
        design = {
            "quick": "every cadence × placement × rate once, path and mount rotated through them",
            "sampled": "every cadence × placement × rate × path, the mount rotated through them "
            "so that every mount meets every cadence, path and placement",
            "full": "the whole product of the axes",
        }[mode]
        parts.append(
            f"### (a) Simulated grid, {len(grid_cells)} cells × {len(seeds)} seeds\n\n"
            f"Design: {design}; {seed_text}; {error_text}, right side, 10 s standing "
            f"before and after each walk. {len(res)} walks, "
            f"{sum(w.strides_true for w in res)} true strides. A stride is straight when the "
            f"foot turns by less than {STRAIGHT_DEG:g}° over it.\n\n"
            + worst
            + "\n\nWorst over mounts and paths, by placement, rate and cadence:\n\n"
            + per_cad
            + ("\n\n" + img if img else "")
            + "\n\n<details><summary>Every cell</summary>\n\n"
            + cells
            + "\n\n</details>"
        )
        print(parts[-1], flush=True)
    if args.only in (None, "variants"):
        jobs = variant_jobs(mode, seeds, settings, errors)
        print(f"(b) ankle variants: {len(jobs)} walks", flush=True)
        vcells = cells_of(run_all(jobs, args.jobs))
        vrows = []
        for name, _ in VARIANTS:
            cs = [c for c in vcells if c.key[0] == name]
            for rate in RATES:
                cr = [c for c in cs if c.key[2] == rate]
                if not cr:
                    continue
                vrows.append(
                    [
                        name,
                        f"{rate:g}",
                        fmt(min(c.recall for c in cr), ".1f"),
                        str(sum(c.merged_split for c in cr)),
                        " / ".join(f"{c.bias_cm:.1f}" for c in cr),
                        " / ".join(f"{c.mae_cm:.1f}" for c in cr),
                        fmt(max(c.straight_max_cm for c in cr), ".1f"),
                        fmt(max(c.end_max for c in cr), ".2f"),
                    ]
                )
        cad_text = " / ".join(f"{c:g}" for c in VARIANT_CADENCES)
        parts.append(
            "### (b) Ankle variants the engine does not assume\n\n"
            f"Ankle, level mount, the left-turning rectangle, {seed_text}. Each variant changes "
            "only the simulated shank or heel strike; the engine keeps its defaults (its lever "
            "arm starts at 8 cm and is learnt from the walk).\n\n"
            + markdown_table(
                [
                    "variant",
                    "Hz",
                    "worst recall (%)",
                    "straight merged + split",
                    f"SL mean err. at {cad_text} ppm (cm)",
                    f"SL MAE at {cad_text} ppm (cm)",
                    "max straight stride err. (cm)",
                    "max end err. (%)",
                ],
                vrows,
            )
            + "\n\n"
            + markdown_table(WORST_HEADER, worst_rows(vcells, with_variant=True))
        )
        print(parts[-1], flush=True)
    if args.only in (None, "real"):
        try:
            srows, prow, _ = gaitmap_rows(settings or None)
            parts.append(
                "### (c) gaitmap's real walk at three rates\n\n"
                "Both feet, instep, 2 × 20 m with a turn, 204.8 Hz as recorded and brought to "
                "102.4 and 51.2 Hz by the project's anti-alias resampler. Strides against the "
                "mocap strides as in the accuracy benchmark; RtsKalman is given the reference "
                "stride borders.\n\n"
                + markdown_table(
                    [
                        "Hz",
                        "foot",
                        "strides found",
                        "straight: found / extra",
                        "SL mean err. (cm)",
                        "SL MAE (cm)",
                        "velocity MAE (m/s)",
                        "RtsKalman SL MAE (cm)",
                    ],
                    srows,
                )
                + "\n\nThe whole path: the estimated position at every mid-stance (the stride "
                "ends) against the mocap heel marker (FCC) at the same instant, after the best "
                "rigid 2D alignment. The instep sensor is not on the heel: the fit also finds "
                "the constant sensor-to-heel offset in the foot frame (foot heading from the "
                "heel→toe markers). The last column aligns onto the bare heel points.\n\n"
                + markdown_table(
                    [
                        "Hz",
                        "foot",
                        "points",
                        "heel path (m)",
                        "RMS after alignment (cm)",
                        "end error (% of the path)",
                        "end error, no offset fitted (%)",
                    ],
                    prow,
                )
            )
        except FileNotFoundError as exc:
            parts.append(f"### (c) gaitmap's real walk\n\nnot available: {exc}")
        print(parts[-1], flush=True)
        files = loop_files(args.data)
        if not files:
            parts.append(
                "### (d) Real loop walks\n\nskipped: no data (give `--data DIR` or "
                f"`{LOOP_ENV}`; docs/results.md says where to get it)"
            )
        else:
            lrows, _ = loop_rows(files, settings)
            parts.append(
                "### (d) Real loop walks (MicroStrain and NGIMU foot IMUs, other labs)\n\n"
                f"{len(files)} walks round circuits that end where they start (the "
                "MicroStrain circuits rectangular; the NGIMU walks `short_walk.csv`, "
                "`long_walk.csv`, by their README ending where they started); read by the "
                "generic CSV input (MicroStrain: `--csv-time Time`, g and rad/s; NGIMU: no "
                "options, the column names give the units) and put on a "
                "grid by `--resample` at the native rate and at 51.2 Hz. Closure = distance "
                "from the first to the last position, in % of the preset's distance (sum of "
                "stride lengths) for both methods; RtsKalman runs on the same resampled "
                "samples. The last column compares the preset's 51.2 Hz strides with its own "
                "strides at the native rate (heading of the last stride, RMS distance of the "
                "stride ends after the best rigid 2D fit): what the lower rate costs, without "
                "assuming that the walk ends where it started.\n\n"
                + markdown_table(LOOP_HEADER, lrows)
            )
        print(parts[-1], flush=True)
    text = "\n\n".join(parts)
    print(f"\n(validation took {time.perf_counter() - t_start:.0f} s)")
    if not args.no_write and args.only is None:
        write_section("validation", text)
        print(f"written to {RESULTS}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
