"""Gait events and per-stride parameters of the default preset against motion capture and the
simulator's truth.

    python tests/benchmarks/events.py [--seeds 2 3] [--no-write] [--tune-level [--tuning-seed 1]]

(a) the real gaitmap walk (two instep IMUs, mocap events ``ic``/``tc``) at 204.8 Hz and, through
the project's anti-alias resampler, at 102.4 and 51.2 Hz: initial and terminal contact bias and
MAE, stance and swing time MAE per stride (gaitmap's definitions: swing = IC − TC, stance = TC −
the previous IC); pitch at the contacts against the mocap foot orientation; sensor lift against
the heel and toe markers.

(b) simulated walks (foot and ankle, 51.2 / 102.4 / 204.8 Hz, 70 / 100 / 120 steps/min, out,
turn, back): contacts against the truth's stance phases (IC = stance start, TC = stance end),
stance and swing times, pitch at the contacts and lift against the true sensor states.

The contact settings were chosen on the right foot at 204.8 Hz (real walk) and on the tuning
seed 1 (simulation); every other cell is reported as it comes. ``--tune-level`` repeats the
choice of the terminal contact's rise level (setting ``event_tc_rise_level``): for each level,
the worst |mean TC bias| over the tuning cells; the smallest wins.

Prints the tables and writes them into docs/results.md (between the ``events`` markers).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import (
    GAITMAP_DIR,
    GAITMAP_RATE_HZ,
    fmt,
    foot_of,
    gaitmap_input,
    markdown_table,
    match_strides,
    rechunk,
    run_preset,
    sim_session,
    write_section,
)

from shimmerlive.algorithms.engine import DefaultSettings
from shimmerlive.algorithms.gait_params import TURN_DEG, pitch_deg, quat_to_matrix
from shimmerlive.records import DeviceInfo, SampleBlock, Stride

RATES_HZ = (204.8, 102.4, 51.2)
CADENCES = (70, 100, 120)
PLACEMENTS = ("foot", "ankle")
MOCAP_HZ = 100.0

SCENARIO = """
sample_rate_hz = {rate}
seed = 1
[sensor]
placement = "{placement}"
side = "right"
mount_rpy_deg = [3, -8, 20]
noise = "shimmer3"
[[segment]]
kind = "stand"
seconds = 6
[[segment]]
kind = "walk"
label = "walk"
cadence_ppm = {cadence}
path = [["straight", 15], ["turn", 180], ["straight", 15]]
[[segment]]
kind = "stand"
seconds = 6
"""

#: targets of issue 12 (ms): (bias, MAE at >= 102.4 Hz, MAE at 51.2 Hz, phase MAE)
TARGET_BIAS_MS = 10.0
TARGET_MAE_MS = 15.0
TARGET_MAE_LOW_MS = 20.0
TARGET_PHASE_MS = 20.0


@dataclass
class EventErrors:
    """Signed errors (s) of one cell: estimate − reference."""

    ic: list[float] = field(default_factory=list)
    tc: list[float] = field(default_factory=list)
    stance: list[float] = field(default_factory=list)
    swing: list[float] = field(default_factory=list)
    ic_angle: list[float] = field(default_factory=list)  # degrees
    tc_angle: list[float] = field(default_factory=list)
    lift: list[float] = field(default_factory=list)  # m
    lift_ref: list[float] = field(default_factory=list)
    extra: dict[str, list[float]] = field(default_factory=dict)
    stance_straight: list[float] = field(default_factory=list)  # no turn in or before it
    strides: int = 0
    missing: int = 0  # matched strides without a contact
    merged: int = 0  # estimated strides spanning two true strides (a missed stance)


def _ms(xs: list[float]) -> tuple[float, float]:
    a = np.asarray(xs, dtype=float)
    a = a[np.isfinite(a)]
    if not len(a):
        return math.nan, math.nan
    return 1e3 * float(a.mean()), 1e3 * float(np.abs(a).mean())


def _stats(xs: list[float], scale: float = 1.0) -> tuple[float, float]:
    a = np.asarray(xs, dtype=float)
    a = a[np.isfinite(a)]
    if not len(a):
        return math.nan, math.nan
    return scale * float(a.mean()), scale * float(np.abs(a).mean())


# --- the real walk -----------------------------------------------------------------------------


def _mocap_events() -> dict[str, list[dict[str, float]]]:
    out: dict[str, list[dict[str, float]]] = {"left": [], "right": []}
    with open(GAITMAP_DIR / "stride_events_sample.csv", newline="") as f:
        for row in csv.DictReader(f):
            out[row["foot"]].append(
                {
                    k: float(row[k]) / GAITMAP_RATE_HZ
                    for k in ("start", "end", "ic", "tc", "pre_ic", "min_vel")
                }
                | {"s_id": float(row["s_id"])}
            )
    return out


def _mocap_orientation() -> dict[tuple[str, int], np.ndarray]:
    """Per stride (foot, s_id): the mocap orientation (w, x, y, z) at 100 Hz from its start."""
    rows: dict[tuple[str, int], list[list[float]]] = {}
    with open(GAITMAP_DIR / "orientation_sample.csv", newline="") as f:
        reader = csv.reader(f)
        next(reader)
        for row in reader:
            x, y, z, w = (float(v) for v in row[3:7])
            rows.setdefault((row[0].replace("_sensor", ""), int(row[1])), []).append([w, x, y, z])
    return {k: np.asarray(v) for k, v in rows.items()}


def _mocap_markers() -> dict[str, np.ndarray]:
    """Marker trajectories (m), 100 Hz: ``L_TOE``, ``L_FCC`` (heel), ``L_FM5``, same for R."""
    with open(GAITMAP_DIR / "mocap_sample.csv", newline="") as f:
        rows = list(csv.reader(f))
    names, data = rows[0][1:], np.array([[float(v) for v in r[1:]] for r in rows[2:]])
    out: dict[str, np.ndarray] = {}
    for i in range(0, len(names), 3):
        out[names[i]] = data[:, i : i + 3] / 1000.0
    return out


def _marker_lift(z: np.ndarray, a: int, b: int) -> float:
    """Highest point of a marker over samples a..b above the line joining its ends."""
    seg = z[a : b + 1]
    line = np.linspace(seg[0], seg[-1], len(seg))
    return float((seg - line).max())


def real_cell(rate_hz: float, settings: dict[str, Any] | None = None) -> dict[str, EventErrors]:
    inp = gaitmap_input(rate_hz)
    events = _mocap_events()
    orient = _mocap_orientation()
    markers = _mocap_markers()
    out: dict[str, EventErrors] = {}
    for info in inp.infos:
        foot = foot_of(info.device)
        run = run_preset("default", info, inp.blocks[info.device], settings=settings)
        assert run.result is not None, run.error
        strides = run.result.strides
        refs = events[foot]
        pairs = match_strides(
            [(r["start"], r["end"]) for r in refs], [(s.start_s, s.end_s) for s in strides], 0.25
        )
        e = EventErrors(strides=len(pairs))
        side = "L" if foot == "left" else "R"
        for i, j in pairs:
            r, s = refs[i], strides[j]
            if not (math.isfinite(s.initial_contact_s) and math.isfinite(s.terminal_contact_s)):
                e.missing += 1
                continue
            e.ic.append(s.initial_contact_s - r["ic"])
            e.tc.append(s.terminal_contact_s - r["tc"])
            e.swing.append(s.swing_time_s - (r["ic"] - r["tc"]))
            e.stance.append(s.stance_time_s - (r["tc"] - r["pre_ic"]))
            if _straight(strides, j):
                e.stance_straight.append(e.stance[-1])
            q = orient.get((foot, int(r["s_id"])))
            if q is not None:
                k = round(r["start"] * MOCAP_HZ)
                sole = markers[f"{side}_TOE"][k] - markers[f"{side}_FCC"][k]
                ref_ic, ref_tc = _mocap_pitch(q, r, math.atan2(sole[1], sole[0]))
                e.ic_angle.append(s.ic_angle_deg - ref_ic)
                e.tc_angle.append(s.tc_angle_deg - ref_tc)
            a, b = round(r["start"] * MOCAP_HZ), round(r["end"] * MOCAP_HZ)
            heel = _marker_lift(markers[f"{side}_FCC"][:, 2], a, b)
            toe = _marker_lift(markers[f"{side}_TOE"][:, 2], a, b)
            e.lift.append(s.max_sensor_lift_m)
            e.lift_ref.append(0.5 * (heel + toe))
            e.extra.setdefault("heel", []).append(heel)
            e.extra.setdefault("toe", []).append(toe)
        out[foot] = e
    return out


def _mocap_pitch(q_wxyz: np.ndarray, r: dict[str, float], heading: float) -> tuple[float, float]:
    """Mocap foot pitch (toe up +) at IC relative to the stride's last sample (the stance it
    lands in) and at TC relative to its first (the stance it leaves), as the engine does;
    ``heading`` is the walking direction (from the heel and toe markers).

    The file's quaternions map the marker frame onto the foot's (their transposes are foot →
    world): so read, the foot's axes turn with the walker and its toe-up pitch at IC has the
    same sign before and after the turn, as the heel and toe markers show."""
    rot = np.transpose(quat_to_matrix(q_wxyz), (0, 2, 1))
    k_ic = min(len(rot) - 1, round((r["ic"] - r["start"]) * MOCAP_HZ))
    k_tc = min(len(rot) - 1, round((r["tc"] - r["start"]) * MOCAP_HZ))
    ic = pitch_deg(rot[k_ic], rot[-1], heading)
    tc = pitch_deg(rot[k_tc], rot[0], heading)
    return float(ic), float(tc)


# --- the simulation ----------------------------------------------------------------------------


def sim_cell(
    placement: str,
    rate_hz: float,
    cadence: int,
    seed: int,
    settings: dict[str, Any] | None = None,
) -> EventErrors:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "events.toml"
        path.write_text(
            SCENARIO.format(rate=rate_hz, placement=placement, cadence=cadence), encoding="utf-8"
        )
        ses = sim_session(seed, str(path), rate_hz=rate_hz)
        run = run_preset("default", ses.info, ses.blocks, ses.labels, settings)
        assert run.result is not None, run.error
        _sim_angles(run.result.strides, ses, path, seed, rate_hz, e := EventErrors())
    match_truth(run.result.strides, ses.truth, e)
    return e


def match_truth(strides: list[Stride], truth: dict[str, Any], e: EventErrors) -> None:
    """Contacts, stance and swing times of ``strides`` against the truth's stance phases."""
    phases = [(p["start_s"], p["end_s"]) for p in truth["stance_phases"]]
    starts = np.array([p[0] for p in phases])
    ends = np.array([p[1] for p in phases])
    mids = np.array([0.5 * (p["still_start_s"] + p["still_end_s"]) for p in truth["stance_phases"]])
    tol = 0.15
    for j, s in enumerate(strides):
        if not (math.isfinite(s.initial_contact_s) and math.isfinite(s.terminal_contact_s)):
            e.missing += 1
            continue
        i = int(np.argmin(np.abs(starts - s.initial_contact_s)))
        k = int(np.argmin(np.abs(ends - s.terminal_contact_s)))
        if abs(starts[i] - s.initial_contact_s) > tol or abs(ends[k] - s.terminal_contact_s) > tol:
            e.missing += 1
            continue
        if i != k + 1 or k == 0:
            continue  # the stride's contacts must be TC of stance k and IC of stance k + 1
        if abs(s.start_s - mids[k]) > 0.3 or abs(s.end_s - mids[i]) > 0.3:
            e.merged += 1  # a stance missed by the detector: not one stride (issue 8's count)
            continue
        e.strides += 1
        e.ic.append(s.initial_contact_s - starts[i])
        e.tc.append(s.terminal_contact_s - ends[k])
        e.swing.append(s.swing_time_s - (starts[i] - ends[k]))
        e.stance.append(s.stance_time_s - (ends[k] - starts[k]))
        if _straight(strides, j):
            e.stance_straight.append(e.stance[-1])


def variant_cell(gait: dict[str, float], rate_hz: float, cadence: int, seed: int) -> EventErrors:
    """The ankle walk of the simulated cells with other gait parameters (validation.py's
    ankle variants), fed to the engine directly (as validation.py does)."""
    from shimmerlive.sim import GaitParameters, parse_scenario, simulate

    text = SCENARIO.format(rate=rate_hz, placement="ankle", cadence=cadence)
    res = simulate(parse_scenario(text), seed=seed, params=GaitParameters(**gait))
    n = len(res.t_s)
    info = DeviceInfo("right", placement="ankle", side="right", sample_rate_hz=res.sample_rate_hz)
    ch = {k: res.channels[k] for k in ("accel_ln", "accel_wr", "gyro")}
    block = SampleBlock("right", res.t_s, np.arange(n, dtype=np.int64), ch)
    run = run_preset("default", info, rechunk([block], round(res.sample_rate_hz)))
    assert run.result is not None, run.error
    match_truth(run.result.strides, res.truth.to_json(), e := EventErrors())
    return e


VARIANT_HEADER = [
    "ankle variant",
    "Hz",
    "strides",
    "IC bias, worst cadence (ms)",
    "IC MAE, worst (ms)",
    "TC bias, worst (ms)",
    "TC MAE, worst (ms)",
    "cadences meeting the event targets",
]


def variant_table(seeds: list[int]) -> str:
    """Per ankle variant and rate, the worst of the three cadences."""
    from validation import VARIANTS

    rows = []
    for name, gait in VARIANTS[1:]:  # the first is the default model, in the table above
        for rate in RATES_HZ:
            cells = []
            for cad in CADENCES:
                merged = EventErrors()
                for seed in seeds:
                    e = variant_cell(gait, rate, cad, seed)
                    for attr in ("ic", "tc", "stance", "swing"):
                        getattr(merged, attr).extend(getattr(e, attr))
                    merged.strides += e.strides
                cells.append((cad, merged))
            ok = sum(_cell_row("", e, rate)[1] for _, e in cells)
            rows.append(
                [name, f"{rate:g}", str(sum(e.strides for _, e in cells))]
                + [_worst_cadence(cells, attr, stat) for attr in ("ic", "tc") for stat in (0, 1)]
                + [f"{ok} of {len(cells)}" + ("" if ok == len(cells) else " (**missed**)")]
            )
    return markdown_table(VARIANT_HEADER, rows)


def _worst_cadence(cells: list[tuple[int, EventErrors]], attr: str, stat: int) -> str:
    """The largest |bias| (``stat`` 0) or MAE (1) of ``attr`` over the cadences, and where."""
    v, cad = max(((_ms(getattr(e, attr))[stat], c) for c, e in cells), key=lambda x: abs(x[0]))
    return f"{fmt(v, '+.1f' if stat == 0 else '.1f')} ({cad} ppm)"


def _straight(strides: list[Stride], j: int) -> bool:
    """Neither stride ``j`` nor the one before it (whose contact starts its stance) turns."""
    return all(abs(strides[i].turning_angle_deg) <= TURN_DEG for i in (j - 1, j) if i >= 0)


def _sim_angles(
    strides: list[Stride], ses: Any, path: Path, seed: int, rate_hz: float, e: EventErrors
) -> None:
    """Pitch at the contacts and sensor lift against the true sensor states. The true pitch
    at a contact is the model's exact attitude at the true instant (the nearest sample would be
    up to a sample off: 3–7° at 51.2 Hz as the foot rolls over at toe-off)."""
    from shimmerlive.sim import load_scenario, simulate

    res = simulate(load_scenario(str(path)), seed=seed, rate_hz=rate_hz)
    truth = res.truth
    t = truth.t_s
    rot = quat_to_matrix(truth.quat_wxyz)
    mids = np.array([p.mid_s for p in truth.stance_phases])
    for s in strides:
        if not math.isfinite(s.ic_angle_deg):
            continue
        i0 = int(np.argmin(np.abs(mids - s.start_s)))
        i1 = int(np.argmin(np.abs(mids - s.end_s)))
        if i1 != i0 + 1 or abs(mids[i0] - s.start_s) > 0.1 or abs(mids[i1] - s.end_s) > 0.1:
            continue
        a, b = (int(np.searchsorted(t, x)) for x in (mids[i0], mids[i1]))
        p = truth.position_m[a : b + 1]
        chord = p[-1, :2] - p[0, :2]
        heading = math.atan2(chord[1], chord[0])
        if float(np.hypot(*chord)) < 0.3:
            continue  # turning on the spot: no walking direction
        at = np.array([truth.stance_phases[i1].start_s, truth.stance_phases[i0].end_s])
        rot_ic, rot_tc = res.model.evaluate(at).rotation
        e.ic_angle.append(s.ic_angle_deg - float(pitch_deg(rot_ic, rot[b], heading)))
        e.tc_angle.append(s.tc_angle_deg - float(pitch_deg(rot_tc, rot[a], heading)))
        z = p[:, 2]
        line = np.linspace(z[0], z[-1], len(z))
        e.lift.append(s.max_sensor_lift_m - float((z - line).max()))
        e.lift_ref.append(float((z - line).max()))


# --- tables ------------------------------------------------------------------------------------


def _cell_row(name: str, e: EventErrors, rate_hz: float) -> tuple[list[str], bool]:
    icb, icm = _ms(e.ic)
    tcb, tcm = _ms(e.tc)
    _, stm = _ms(e.stance)
    _, stm_straight = _ms(e.stance_straight)
    _, swm = _ms(e.swing)
    lim = TARGET_MAE_MS if rate_hz >= 102.4 else TARGET_MAE_LOW_MS
    ok = (
        abs(icb) <= TARGET_BIAS_MS
        and abs(tcb) <= TARGET_BIAS_MS
        and icm <= lim
        and tcm <= lim
        and stm <= TARGET_PHASE_MS
        and swm <= TARGET_PHASE_MS
    )
    row = [
        name,
        f"{e.strides}"
        + (f" ({e.missing} unmatched)" if e.missing else "")
        + (f" ({e.merged} merged, left out)" if e.merged else ""),
        f"{fmt(icb, '+.1f')} / {fmt(icm, '.1f')}",
        f"{fmt(tcb, '+.1f')} / {fmt(tcm, '.1f')}",
        f"{fmt(stm, '.1f')} ({fmt(stm_straight, '.1f')})",
        fmt(swm, ".1f"),
        "met" if ok else "**missed**",
        "{} / {}".format(*(fmt(v, ".1f") for v in _stats(e.ic_angle))),
        "{} / {}".format(*(fmt(v, ".1f") for v in _stats(e.tc_angle))),
        _lift_text(e),
    ]
    return row, ok


def _lift_text(e: EventErrors) -> str:
    if "heel" in e.extra:  # real walk: the sensor's lift beside the heel and toe markers'
        lift, heel, toe = (np.asarray(x) for x in (e.lift, e.extra["heel"], e.extra["toe"]))
        between = np.mean((lift >= np.minimum(heel, toe)) & (lift <= np.maximum(heel, toe)))
        return (
            f"{100 * lift.mean():.1f} (heel {100 * heel.mean():.1f}, toe {100 * toe.mean():.1f}; "
            f"between them in {100 * between:.0f} % of strides)"
        )
    bias, mae = _stats(e.lift, 100.0)
    return f"error {fmt(bias, '+.2f')} / {fmt(mae, '.2f')}"


HEADER = [
    "cell",
    "strides",
    "IC bias / MAE (ms)",
    "TC bias / MAE (ms)",
    "stance time MAE (ms): all (straight walking)",
    "swing time MAE (ms)",
    "event targets",
    "IC pitch err. mean / MAE (°)",
    "TC pitch err. mean / MAE (°)",
    "sensor lift (cm)",
]


def real_tables() -> tuple[str, list[tuple[float, str, EventErrors]]]:
    rows = []
    cells = []
    for rate in RATES_HZ:
        for foot, e in real_cell(rate).items():
            name = f"real, {foot} foot, {rate:g} Hz" + (
                " (tuning cell)" if (foot == "right" and rate == 204.8) else ""
            )
            row, _ = _cell_row(name, e, rate)
            rows.append(row)
            cells.append((rate, name, e))
    return markdown_table(HEADER, rows), cells


def sim_tables(seeds: list[int]) -> tuple[str, list[tuple[float, str, EventErrors]]]:
    rows = []
    cells = []
    for placement in PLACEMENTS:
        for rate in RATES_HZ:
            for cad in CADENCES:
                merged = EventErrors()
                for seed in seeds:
                    e = sim_cell(placement, rate, cad, seed)
                    for name in (
                        "ic",
                        "tc",
                        "stance",
                        "swing",
                        "ic_angle",
                        "tc_angle",
                        "lift",
                        "stance_straight",
                    ):
                        getattr(merged, name).extend(getattr(e, name))
                    merged.strides += e.strides
                    merged.missing += e.missing
                    merged.merged += e.merged
                name = f"simulated {placement}, {rate:g} Hz, {cad} ppm"
                row, _ = _cell_row(name, merged, rate)
                rows.append(row)
                cells.append((rate, name, merged))
    return markdown_table(HEADER, rows), cells


def worst(cells: list[tuple[float, str, EventErrors]]) -> str:
    """The worst cell of each measure."""
    out = []
    for label, attr, stat in (
        ("IC |bias|", "ic", 0),
        ("IC MAE", "ic", 1),
        ("TC |bias|", "tc", 0),
        ("TC MAE", "tc", 1),
        ("stance time MAE", "stance", 1),
        ("swing time MAE", "swing", 1),
    ):
        vals = [(abs(_ms(getattr(e, attr))[stat]), name) for _, name, e in cells]
        vals = [v for v in vals if math.isfinite(v[0])]
        if vals:
            v, name = max(vals)
            out.append(f"{label}: {v:.1f} ms ({name})")
    return "; ".join(out)


#: terminal-contact rise levels tried by ``--tune-level``
RISE_LEVELS = (0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.9, 1.0)


def tune_rise_level(tuning_seed: int) -> int:
    """Print, per rise level, the worst |mean TC bias| over the tuning cells (the real right
    foot at 204.8 Hz, every simulated cell of ``tuning_seed``) and the level that minimises it."""
    worst_by_level: dict[float, float] = {}
    for level in RISE_LEVELS:
        settings = {"event_tc_rise_level": level}
        biases = [abs(_ms(real_cell(204.8, settings)["right"].tc)[0])]
        for placement in PLACEMENTS:
            for rate in RATES_HZ:
                for cad in CADENCES:
                    e = sim_cell(placement, rate, cad, tuning_seed, settings)
                    biases.append(abs(_ms(e.tc)[0]))
        worst_by_level[level] = max(biases)
        print(f"rise level {level:.2f}: worst |TC bias| on the tuning cells {max(biases):.1f} ms")
    best = min(worst_by_level, key=lambda lv: worst_by_level[lv])
    print(f"chosen: {best:.2f} (the default is {DefaultSettings().event_tc_rise_level:.2f})")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[2, 3])
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--real-only", action="store_true")
    ap.add_argument("--tune-level", action="store_true", help="choose the TC rise level")
    ap.add_argument("--tuning-seed", type=int, default=1)
    args = ap.parse_args()
    if args.tune_level:
        return tune_rise_level(args.tuning_seed)
    real_text, real_cells = real_tables()
    print(real_text)
    print("worst:", worst(real_cells))
    if args.real_only:
        return 0
    sim_text, sim_cells = sim_tables(args.seeds)
    print(sim_text)
    print("worst:", worst(sim_cells))
    var_text = variant_table(args.seeds)
    print(var_text)
    if not args.no_write:
        write_section(
            "events",
            intro(args.seeds, worst(real_cells), worst(sim_cells))
            + "\n\n"
            + real_text
            + "\n\n"
            + sim_text
            + "\n\n"
            + VARIANT_TEXT
            + "\n\n"
            + var_text,
        )
    return 0


VARIANT_TEXT = """Robustness, not tuned on: the ankle walks above with the gait model changed \
as in `validation.py`'s ankle variants (seeds as above; per rate the worst of 70, 100 and \
120 steps/min)."""


def intro(seeds: list[int], worst_real: str, worst_sim: str) -> str:
    """The text above the tables in docs/results.md."""
    return f"""### Gait events and per-stride parameters (issue 12)

`tests/benchmarks/events.py`. Targets: mean bias ≤ {TARGET_BIAS_MS:g} ms and MAE ≤ \
{TARGET_MAE_MS:g} ms (≤ {TARGET_MAE_LOW_MS:g} ms at 51.2 Hz) for initial (IC) and terminal \
contact (TC), MAE ≤ {TARGET_PHASE_MS:g} ms for stance and swing time. Published foot and shank \
methods reach an MAE of 10–35 ms. The real walk's reference events are motion-capture events \
(100 Hz) given as whole IMU samples (4.9 ms). Settings were chosen on the tuning cells: the real \
right foot at 204.8 Hz (marked) and the simulator's seed 1 (not in the tables); the simulated \
rows are seeds {", ".join(str(x) for x in seeds)}.

- Worst, real walk: {worst_real}.
- Worst, simulated: {worst_sim}."""


if __name__ == "__main__":
    raise SystemExit(main())
