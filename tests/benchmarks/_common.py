"""Shared pieces of the gait benchmarks: inputs, running presets robustly, metrics, tables.

Inputs
------
- the simulated ``thesis`` scenario, encoded to Shimmer3 packets and decoded again by the
  device layer (so the engines see the quantisation of a real recording);
- the real gaitmap walk (``/work/shared/data/gaitmap-example``), read by the project's generic
  CSV input at 204.8 Hz and resampled to 51.2 Hz by its anti-alias resampler.

Not collected by pytest (no ``test_`` prefix).
"""

from __future__ import annotations

import csv
import math
import time
import traceback
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from shimmerlive.algorithms import DeviceResult, create_engine
from shimmerlive.records import DeviceInfo, Label, SampleBlock

GAITMAP_DIR = Path("/work/shared/data/gaitmap-example")
GAITMAP_RATE_HZ = 204.8
PRESETS = ("default", "thesis")
#: rows of the accuracy tables: (name, preset, settings); the last is not the thesis's method,
#: it isolates how much of the thesis preset's error comes from its Euler-angle orientation
VARIANTS: tuple[tuple[str, str, dict[str, Any] | None], ...] = (
    ("default", "default", None),
    ("thesis", "thesis", None),
    ("thesis, quaternion orientation", "thesis", {"orientation": "quaternion"}),
)


# --- running presets ---------------------------------------------------------------------------


@dataclass
class Run:
    preset: str
    device: str
    result: DeviceResult | None
    error: str = ""
    seconds: float = 0.0
    samples: int = 0
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def timing_trim(self) -> int:
        """Strides beyond the first and last of a walk that the preset leaves out of its step
        frequency (the default preset's ``steady_state_trim_strides``; 0 for the thesis)."""
        return int(self.settings.get("steady_state_trim_strides", 0) or 0)

    @property
    def timing_contacts(self) -> bool:
        """The preset times its strides by their initial-contact intervals (the default
        preset's ``step_frequency_from_contacts``), not mid-stance to mid-stance."""
        return bool(self.settings.get("step_frequency_from_contacts", False))


def run_preset(
    preset: str,
    info: DeviceInfo,
    blocks: Sequence[SampleBlock],
    labels: Iterable[Label] = (),
    settings: dict[str, Any] | None = None,
) -> Run:
    """Feed ``blocks`` to a new engine; a preset that fails is reported, not raised."""
    n = sum(len(b) for b in blocks)
    try:
        engine = create_engine(preset, info, settings)
        for lab in labels:
            engine.add_label(lab)
        t0 = time.perf_counter()
        for b in blocks:
            engine.update(b)
        engine.finish()
        seconds = time.perf_counter() - t0
        return Run(
            preset,
            info.device,
            engine.result(),
            seconds=seconds,
            samples=n,
            settings=dict(engine.settings),
        )
    except Exception as exc:  # a preset still in progress must not stop the benchmark
        tb = traceback.format_exc(limit=3).strip().splitlines()
        where = tb[-3].strip() if len(tb) >= 3 else ""
        return Run(preset, info.device, None, error=f"{type(exc).__name__}: {exc} ({where})")


def rechunk(blocks: Sequence[SampleBlock], size: int) -> list[SampleBlock]:
    """The same samples in blocks of ``size`` (the last may be shorter)."""
    out: list[SampleBlock] = []
    for b in blocks:
        for i in range(0, len(b), size):
            out.append(b.slice(i, min(len(b), i + size)))
    return out


# --- simulated input ---------------------------------------------------------------------------


@dataclass
class SimSession:
    seed: int
    info: DeviceInfo
    blocks: list[SampleBlock]
    labels: list[Label]
    truth: dict[str, Any]
    raw_path: bool  # went through encode → decode


def sim_session(
    seed: int, scenario: str = "thesis", read_s: float = 1.0, rate_hz: float | None = None
) -> SimSession:
    """Simulate ``scenario`` with ``seed`` (at ``rate_hz``, default the scenario's); encode to
    packets and decode them, as a recording."""
    from shimmerlive.sim import load_scenario, simulate

    sc = load_scenario(scenario)
    res = simulate(sc, seed=seed, rate_hz=rate_hz)
    truth = res.truth.to_json()
    labels = [Label(w["label"], float(w["start_s"]), float(w["end_s"])) for w in truth["walks"]]
    try:
        from shimmerlive.commands._simulated import unit_for_scenario
        from shimmerlive.device.unit import StreamDecoder, encode_packets

        # the unit the scenario's sensor stands for (its gyro and WR-accel ranges), exactly as
        # `shimmerlive simulate` and `live --simulate` configure it
        unit = unit_for_scenario(sc, res.sample_rate_hz)
        info = unit.device_info(
            sc.sensor.side or "device", placement=sc.sensor.placement, side=sc.sensor.side
        )
        packets = encode_packets(unit, res.ticks, res.channels)
        dec = StreamDecoder(info)
        per = max(1, round(read_s * res.sample_rate_hz))
        blocks: list[SampleBlock] = []
        for i in range(0, len(packets), per):
            blocks.extend(dec.feed(packets[i : i + per].tobytes()))
        blocks.extend(dec.flush())
        return SimSession(seed, info, blocks, labels, truth, raw_path=True)
    except ImportError:
        n = len(res.t_s)
        info = DeviceInfo(
            device=sc.sensor.side or "device",
            placement=sc.sensor.placement,
            side=sc.sensor.side,
            sample_rate_hz=res.sample_rate_hz,
        )
        block = SampleBlock(
            device=info.device,
            t_s=res.t_s,
            seq=np.arange(n, dtype=np.int64),
            channels={k: v for k, v in res.channels.items()},
        )
        return SimSession(seed, info, rechunk([block], 51), labels, truth, raw_path=False)


# --- metrics on the simulation -----------------------------------------------------------------


def _overlap(a0: float, a1: float, b0: float, b1: float) -> float:
    return max(0.0, min(a1, b1) - max(a0, b0))


def match_intervals(
    true: Sequence[tuple[float, float]], est: Sequence[tuple[float, float]], min_share: float = 0.5
) -> list[tuple[int, int]]:
    """One-to-one pairs (true index, est index) of intervals overlapping by at least
    ``min_share`` of the shorter one; greedy on overlap, largest first."""
    cand: list[tuple[float, int, int]] = []
    j0 = 0
    est_sorted = sorted(range(len(est)), key=lambda j: est[j][0])
    for i, (a0, a1) in enumerate(true):
        while j0 < len(est_sorted) and est[est_sorted[j0]][1] < a0:
            j0 += 1
        for jj in range(j0, len(est_sorted)):
            j = est_sorted[jj]
            b0, b1 = est[j]
            if b0 > a1:
                break
            ov = _overlap(a0, a1, b0, b1)
            shorter = min(a1 - a0, b1 - b0)
            if shorter > 0 and ov >= min_share * shorter:
                cand.append((ov, i, j))
    cand.sort(reverse=True)
    used_t: set[int] = set()
    used_e: set[int] = set()
    pairs = []
    for _, i, j in cand:
        if i not in used_t and j not in used_e:
            used_t.add(i)
            used_e.add(j)
            pairs.append((i, j))
    return sorted(pairs)


def match_strides(
    true: Sequence[tuple[float, float]], est: Sequence[tuple[float, float]], tol_s: float
) -> list[tuple[int, int]]:
    """One-to-one pairs of strides whose start and end both lie within ``tol_s``; greedy on
    the summed time difference."""
    cand: list[tuple[float, int, int]] = []
    est_starts = np.array([e[0] for e in est]) if est else np.empty(0)
    for i, (a0, a1) in enumerate(true):
        lo = np.searchsorted(est_starts, a0 - tol_s)
        hi = np.searchsorted(est_starts, a0 + tol_s, side="right")
        for j in range(int(lo), int(hi)):
            b0, b1 = est[j]
            if abs(b1 - a1) <= tol_s:
                cand.append((abs(b0 - a0) + abs(b1 - a1), i, j))
    cand.sort()
    used_t: set[int] = set()
    used_e: set[int] = set()
    pairs = []
    for _, i, j in cand:
        if i not in used_t and j not in used_e:
            used_t.add(i)
            used_e.add(j)
            pairs.append((i, j))
    return sorted(pairs)


def rigid_align_2d(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """``src`` points moved by the rotation + translation that best fits them onto ``dst``."""
    ms, md = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - ms, dst - md
    u, _, vt = np.linalg.svd(a.T @ b)
    d = np.sign(np.linalg.det(u @ vt))
    r = (u @ np.diag([1.0, d]) @ vt).T
    out: np.ndarray = (r @ a.T).T + md
    return out


def wrap_deg(x: np.ndarray | float) -> Any:
    return (np.asarray(x) + 180.0) % 360.0 - 180.0


@dataclass
class SimMetrics:
    stance_recall: float = math.nan
    stance_precision: float = math.nan
    walks_found: int = 0
    walks_true: int = 0
    ppm_err: list[float] = field(default_factory=list)  # per walk, est - true
    stride_matched: int = 0
    stride_true: int = 0
    stride_est: int = 0
    sl_abs_err: list[float] = field(default_factory=list)
    sl_err_by_ppm: dict[float, list[float]] = field(default_factory=dict)  # signed, by target
    end_err_pct: list[float] = field(default_factory=list)  # per walk
    heading_err: list[float] = field(default_factory=list)  # per walk, degrees


def _true_contact(stances: Sequence[dict[str, Any]], t_s: float) -> float:
    """The true initial contact of the stance holding the instant ``t_s`` (a stride's end)."""
    for st in stances:
        if st["start_s"] <= t_s <= st["end_s"]:
            return float(st["start_s"])
    return math.nan


def sim_metrics(
    result: DeviceResult,
    truth: dict[str, Any],
    timing_trim: int = 0,
    timing_contacts: bool = False,
) -> SimMetrics:
    """All simulation metrics of one preset's result against the truth (see docs/results.md).

    The true step frequency of a walk is 120 / the mean true stride duration over the strides
    the preset times: without the first and last (they touch the standing baselines) and
    ``timing_trim`` more at each end (:attr:`Run.timing_trim`), so both sides use one rule.
    With ``timing_contacts`` (:attr:`Run.timing_contacts`) the preset times a stride from the
    previous stride's initial contact to its own, and so does the truth: the mean is the span
    from the true contact before the first of those strides to the last one's, over their
    count (the simulator's own stride times; the true mid-stances lie half a stance after the
    contacts, so they hold half the next stride's stance time as well)."""
    m = SimMetrics()
    ts = [(s["start_s"], s["end_s"]) for s in truth["stance_phases"]]
    es = [(p.start_s, p.end_s) for p in result.stance_phases]
    pairs = match_intervals(ts, es)
    m.stance_recall = len(pairs) / len(ts) if ts else math.nan
    m.stance_precision = len(pairs) / len(es) if es else math.nan

    tstr = truth["strides"]
    tw = truth["walks"]
    m.walks_true = len(tw)
    m.stride_true = len(tstr)
    m.stride_est = len(result.strides)
    # strides: start and end within a quarter of the stride's duration
    tol = 0.25 * float(np.median([s["end_s"] - s["start_s"] for s in tstr]))
    spairs = match_strides(
        [(s["start_s"], s["end_s"]) for s in tstr],
        [(s.start_s, s.end_s) for s in result.strides],
        tol,
    )
    m.stride_matched = len(spairs)
    for i, j in spairs:
        err = result.strides[j].length_m - tstr[i]["length_m"]
        m.sl_abs_err.append(abs(err))
        ppm = float(tw[tstr[i]["walk"]]["target_ppm"]) if tstr[i]["walk"] < len(tw) else math.nan
        m.sl_err_by_ppm.setdefault(ppm, []).append(err)

    # walks: matched by time overlap
    wpairs = match_intervals(
        [(w["start_s"], w["end_s"]) for w in tw],
        [(w.start_s, w.end_s) for w in result.walks],
        min_share=0.5,
    )
    m.walks_found = len(wpairs)
    for wi, wj in wpairs:
        w_true = tw[wi]
        w_est = result.walks[wj]
        in_walk = [s for s in tstr if s["walk"] == wi]
        # strides leaving/entering a baseline include standing; the preset's trim beyond them
        k = 1 + timing_trim if len(in_walk) >= 2 * timing_trim + 5 else 1
        inner = in_walk[k:-k] or in_walk
        true_ppm = 120.0 / float(np.mean([s["end_s"] - s["start_s"] for s in inner]))
        if timing_contacts:
            stances = truth["stance_phases"]
            span = _true_contact(stances, inner[-1]["end_s"]) - _true_contact(
                stances, inner[0]["start_s"]
            )
            if math.isfinite(span) and span > 0:
                true_ppm = 120.0 * len(inner) / span
        m.ppm_err.append(w_est.step_frequency_ppm - true_ppm)
        sp = [
            (i, j)
            for i, j in spairs
            if tstr[i]["walk"] == wi and result.strides[j].walk == w_est.index
        ]
        if len(sp) < 3:
            continue
        est_xy = np.array([result.strides[j].position_xy_m for _, j in sp])
        true_xy = np.array([tstr[i]["end_xy_m"] for i, _ in sp])
        aligned = rigid_align_2d(est_xy, true_xy)
        distance = sum(s["length_m"] for s in in_walk)
        m.end_err_pct.append(100.0 * float(np.linalg.norm(aligned[-1] - true_xy[-1])) / distance)
        # heading change over the walk: first and last matched strides of real length
        long = [
            (i, j) for i, j in sp if tstr[i]["length_m"] > 0.3 and result.strides[j].length_m > 0.05
        ]
        if len(long) >= 2:

            def direction_err(i: int, j: int) -> float:
                s = tstr[i]
                tdir = math.degrees(
                    math.atan2(
                        s["end_xy_m"][1] - s["start_xy_m"][1], s["end_xy_m"][0] - s["start_xy_m"][0]
                    )
                )
                return float(wrap_deg(result.strides[j].heading_deg - tdir))

            first, last = long[0], long[-1]
            m.heading_err.append(float(wrap_deg(direction_err(*last) - direction_err(*first))))
        _ = w_true
    return m


# --- the real gaitmap walk ---------------------------------------------------------------------


TURN_DEG = 45.0  # a reference stride turning more than this is a turning stride


@dataclass
class RefStride:
    foot: str  # "left" | "right"
    start: int  # min_vel, 204.8 Hz samples
    end: int
    length_m: float
    pre_ic: float = math.nan  # mocap initial contacts before and inside the stride
    ic: float = math.nan
    turn_deg: float = 0.0  # mocap heading change of the foot over the stride

    @property
    def straight(self) -> bool:
        """Straight walking: the foot turns by at most TURN_DEG over the stride."""
        return abs(self.turn_deg) <= TURN_DEG

    @property
    def start_s(self) -> float:
        return self.start / GAITMAP_RATE_HZ

    @property
    def end_s(self) -> float:
        return self.end / GAITMAP_RATE_HZ

    @property
    def stride_time_s(self) -> float:
        """Initial contact to initial contact (gaitmap's stride time for min_vel strides)."""
        return (self.ic - self.pre_ic) / GAITMAP_RATE_HZ

    @property
    def velocity_mps(self) -> float:
        """Gait velocity as gaitmap's parameter module defines it for min_vel strides: the
        stride length over the mocap initial-contact-to-initial-contact time."""
        return self.length_m / self.stride_time_s

    @property
    def velocity_border_mps(self) -> float:
        """The stride length over the min_vel-to-min_vel duration of the stride borders."""
        return self.length_m / (self.end_s - self.start_s)


def gaitmap_reference() -> dict[str, list[RefStride]]:
    """Reference strides per foot: mocap events (min_vel to min_vel) and heel positions."""
    events: dict[tuple[str, int], tuple[int, int, float, float]] = {}
    with open(GAITMAP_DIR / "stride_events_sample.csv", newline="") as f:
        for row in csv.DictReader(f):
            events[(row["foot"], int(row["s_id"]))] = (
                round(float(row["min_vel"])),
                round(float(row["end"])),
                float(row["pre_ic"]),
                float(row["ic"]),
            )
    pos: dict[tuple[str, int], list[tuple[float, float]]] = {}
    with open(GAITMAP_DIR / "position_sample.csv", newline="") as f:
        reader = csv.reader(f)
        next(reader)
        for row in reader:
            foot = row[0].replace("_sensor", "")
            key = (foot, int(row[1]))
            pos.setdefault(key, []).append((float(row[3]), float(row[4])))
    yaw: dict[tuple[str, int], list[float]] = {}
    with open(GAITMAP_DIR / "orientation_sample.csv", newline="") as f:
        reader = csv.reader(f)
        next(reader)
        for row in reader:
            x, y, z, w = (float(v) for v in row[3:7])
            key = (row[0].replace("_sensor", ""), int(row[1]))
            yaw.setdefault(key, []).append(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
    out: dict[str, list[RefStride]] = {"left": [], "right": []}
    for (foot, sid), (start, end, pre_ic, ic) in sorted(events.items(), key=lambda kv: kv[1][0]):
        p = pos.get((foot, sid))
        if not p:
            continue
        length = math.hypot(p[-1][0] - p[0][0], p[-1][1] - p[0][1])
        y = yaw.get((foot, sid), [0.0])
        turn = math.degrees((y[-1] - y[0] + math.pi) % (2 * math.pi) - math.pi)
        out[foot].append(RefStride(foot, start, end, length, pre_ic, ic, turn))
    return out


@dataclass
class RealInput:
    infos: list[DeviceInfo]
    blocks: dict[str, list[SampleBlock]]
    note: str


def gaitmap_input(rate_hz: float | None = 51.2) -> RealInput:
    """Both feet through the project's generic CSV reader, resampled to ``rate_hz`` (None: as
    recorded, 204.8 Hz)."""
    from shimmerlive.sources.base import InputOptions
    from shimmerlive.sources.detect import open_source

    opts = InputOptions(rate_hz=GAITMAP_RATE_HZ, resample_hz=rate_hz)
    src = open_source(str(GAITMAP_DIR / "imu_sample.csv"), opts)
    blocks: dict[str, list[SampleBlock]] = {}
    for item in src.items():
        if isinstance(item, SampleBlock):
            blocks.setdefault(item.device, []).append(item)
    infos = [replace(d, placement="foot") for d in src.devices]
    note = (
        "generic CSV input (--rate 204.8) with --resample 51.2 (the project's anti-alias resampler)"
    )
    return RealInput(infos, blocks, note)


def foot_of(device: str) -> str:
    return "left" if device.startswith("left") else "right"


@dataclass
class RealMetrics:
    ref: int = 0
    found: int = 0
    missed: int = 0
    extra: int = 0
    straight: int = 0  # the same three counts for straight-walking reference strides only
    straight_missed: int = 0
    straight_extra: int = 0
    sl_abs_err: list[float] = field(default_factory=list)
    sl_err: list[float] = field(default_factory=list)
    vel_abs_err: list[float] = field(default_factory=list)  # the velocity the method reports
    vel_dur_abs_err: list[float] = field(default_factory=list)  # length / stride duration


def reference_spans(ref: Sequence[RefStride]) -> list[tuple[float, float]]:
    """Contiguous stretches of reference strides (a stride ending where the next starts)."""
    spans: list[tuple[float, float]] = []
    for r in ref:
        if spans and abs(r.start_s - spans[-1][1]) < 0.05:
            spans[-1] = (spans[-1][0], r.end_s)
        else:
            spans.append((r.start_s, r.end_s))
    return spans


def real_metrics(
    ref: Sequence[RefStride], est: Sequence[tuple[float, ...]], tol_s: float = 0.25
) -> RealMetrics:
    """``est`` rows are (start_s, end_s, length_m[, reported velocity_mps]). An estimate is
    judged by the velocity it reports against the mocap gait velocity (length over the mocap
    initial-contact-to-initial-contact time, :attr:`RefStride.velocity_mps`), and like for like
    by its length over its own duration against the reference length over the border duration
    (min_vel to min_vel)."""
    m = RealMetrics(ref=len(ref))
    pairs = match_strides([(r.start_s, r.end_s) for r in ref], [(e[0], e[1]) for e in est], tol_s)
    m.found = len(pairs)
    m.missed = len(ref) - len(pairs)
    matched = {j for _, j in pairs}
    spans = reference_spans(ref)
    found = {i for i, _ in pairs}
    m.straight = sum(r.straight for r in ref)
    m.straight_missed = sum(r.straight and i not in found for i, r in enumerate(ref))
    for j, e in enumerate(est):
        mid = 0.5 * (e[0] + e[1])
        if j not in matched and any(a <= mid <= b for a, b in spans):
            m.extra += 1
            inside = [r for r in ref if r.start_s <= mid <= r.end_s]
            if all(r.straight for r in inside):
                m.straight_extra += 1
    for i, j in pairs:
        r, e = ref[i], est[j]
        m.sl_err.append(e[2] - r.length_m)
        m.sl_abs_err.append(abs(e[2] - r.length_m))
        v_dur = e[2] / (e[1] - e[0])
        v_rep = e[3] if len(e) > 3 and math.isfinite(e[3]) else v_dur
        m.vel_abs_err.append(abs(v_rep - r.velocity_mps))
        m.vel_dur_abs_err.append(abs(v_dur - r.velocity_border_mps))
    return m


def rts_positions(blocks: Sequence[SampleBlock], rate_hz: float) -> tuple[Any, str | None]:
    """gaitmap's batch RtsKalman over the whole of ``blocks`` (low-noise accelerometer, initial
    attitude from gravity over the first 0.5 s): positions (N, 3), or (None, why not)."""
    try:
        import pandas as pd
        from gaitmap.trajectory_reconstruction import RtsKalman
        from gaitmap.utils.rotations import get_gravity_rotation
    except Exception as exc:
        return None, f"gaitmap not available ({type(exc).__name__}: {exc})"
    acc = np.vstack([b.channels["accel_ln"] for b in blocks])
    gyr = np.vstack([b.channels["gyro"] for b in blocks])
    df = pd.DataFrame(
        np.hstack([acc, gyr]), columns=["acc_x", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z"]
    )
    n0 = max(1, round(0.5 * rate_hz))
    rot = get_gravity_rotation(acc[:n0].mean(axis=0))
    est = RtsKalman(initial_orientation=rot).estimate(df, sampling_rate_hz=rate_hz)
    return est.position_.to_numpy(), None


def gaitmap_rts(
    blocks: Sequence[SampleBlock], ref: Sequence[RefStride], rate_hz: float
) -> tuple[list[tuple[float, float, float, float]], float, Any]:
    """gaitmap's batch RtsKalman on one foot (:func:`rts_positions`); stride lengths at the
    reference stride borders, and the velocity gaitmap's parameter module would give from them
    with the mocap events (length over the mocap initial-contact-to-initial-contact time).
    Returns (strides, seconds, error)."""
    t0 = time.perf_counter()
    p, err = rts_positions(blocks, rate_hz)
    seconds = time.perf_counter() - t0
    if p is None:
        return [], 0.0, err
    scale = rate_hz / GAITMAP_RATE_HZ
    out = []
    for r in ref:
        a, b = round(r.start * scale), round(r.end * scale)
        if b < len(p):
            length = float(math.hypot(*(p[b, :2] - p[a, :2])))
            out.append((r.start_s, r.end_s, length, length / r.stride_time_s))
    return out, seconds, None


# --- tables ------------------------------------------------------------------------------------


def fmt(x: float, spec: str = ".3f") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return format(x, spec)


def mean(xs: Sequence[float]) -> float:
    return float(np.mean(xs)) if len(xs) else math.nan


def max_abs(xs: Sequence[float]) -> float:
    return float(np.max(np.abs(xs))) if len(xs) else math.nan


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


RESULTS = Path(__file__).resolve().parents[2] / "docs" / "results.md"


def write_section(name: str, text: str) -> None:
    """Replace the ``<!-- name:begin -->`` … ``<!-- name:end -->`` section of docs/results.md."""
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    block = f"{begin}\n{text}\n{end}"
    if RESULTS.exists():
        doc = RESULTS.read_text(encoding="utf-8")
        if begin in doc and end in doc:
            pre, rest = doc.split(begin, 1)
            _, post = rest.split(end, 1)
            RESULTS.write_text(pre + block + post, encoding="utf-8")
            return
        RESULTS.write_text(doc.rstrip() + "\n\n" + block + "\n", encoding="utf-8")
    else:
        RESULTS.write_text("# Results\n\n" + block + "\n", encoding="utf-8")
