"""A walk against its known path, as a real session measures it, against the truth.

    python tests/benchmarks/path_fit.py [--seeds 11,12] [--jobs 2] [--no-write]

A real session has no truth, only the path the protocol asked for: each walk's
``path_end_error_m`` and ``path_rms_m`` (``algorithms/pathfit.py``) put the walk's positions on
the path's start and turn them to fit the path. Here simulated walks (held-out seeds; the
validation grid's paths, both placements, 51.2 and 102.4 Hz, 60/100/120 steps/min) give both
that figure and the validation benchmark's truth figure (the stride ends rigidly aligned to
the true stride ends, the end error as a share of the distance), to show what the real-session
figure says about the truth one. Prints the tables and writes them into docs/results.md
(between the ``path-fit`` markers). Not collected by pytest.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import itertools
import math
import sys
from dataclasses import dataclass

import numpy as np
from _common import markdown_table, sim_metrics, write_section
from validation import PATHS, STAND_S

PLACEMENTS = ("foot", "ankle")
RATES = (51.2, 102.4)
CADENCES = (60.0, 100.0, 120.0)
GRID_PATHS = ("thesis", "rectangle left", "straight 50 m", "figure-eight")


@dataclass(frozen=True)
class Job:
    placement: str
    rate: float
    cadence: float
    path: str
    seed: int


@dataclass
class Result:
    job: Job
    distance_m: float = math.nan
    truth_end_pct: float = math.nan
    path_end_pct: float = math.nan
    path_rms_cm: float = math.nan
    #: the true walk's own figures against the path (the subject's foot is not on the line)
    true_path_end_pct: float = math.nan
    true_path_rms_cm: float = math.nan


def run(job: Job) -> Result:
    from shimmerlive.algorithms.pathfit import fit_to_path
    from shimmerlive.compose import default_assessor
    from shimmerlive.pipeline.run import Run
    from shimmerlive.records import DeviceInfo, Label, SampleBlock
    from shimmerlive.sim import Scenario, SensorSpec, StandSegment, WalkSegment, simulate
    from shimmerlive.sources.base import MemorySource

    scenario = Scenario(
        name="path-fit",
        sample_rate_hz=job.rate,
        seed=job.seed,
        sensor=SensorSpec(placement=job.placement, side="right", noise="shimmer3"),  # type: ignore[arg-type]
        segments=(
            StandSegment(STAND_S),
            WalkSegment(label="walk", cadence_ppm=job.cadence, path=PATHS[job.path]),  # type: ignore[arg-type]
            StandSegment(STAND_S),
        ),
    )
    res = simulate(scenario)
    truth = res.truth.to_json()
    n = len(res.t_s)
    info = DeviceInfo("right", placement=job.placement, side="right", sample_rate_hz=job.rate)
    ch = {k: res.channels[k] for k in ("accel_ln", "accel_wr", "gyro")}
    per = round(job.rate)
    blocks = [
        SampleBlock("right", res.t_s[a : a + per], np.arange(a, min(a + per, n)),
                    {k: v[a : a + per] for k, v in ch.items()})
        for a in range(0, n, per)
    ]  # fmt: skip
    labels = [Label(w["label"], float(w["start_s"]), float(w["end_s"])) for w in truth["walks"]]
    source = MemorySource("sim", "sim", [info], [*labels, *blocks])
    end = Run([source], truth=truth, assess_walk=default_assessor()).run_to_end()
    out = Result(job)
    (result,) = end.results
    m = sim_metrics(result, truth)
    if m.end_err_pct:
        out.truth_end_pct = m.end_err_pct[0]
    if end.walk_summaries:
        s = end.walk_summaries[0]
        out.distance_m = s.distance_m
        if s.path_end_error_m is not None and s.path_rms_m is not None:
            true_distance = sum(st["length_m"] for st in truth["strides"])
            out.path_end_pct = 100.0 * s.path_end_error_m / true_distance
            out.path_rms_cm = 100.0 * s.path_rms_m
        tstr = truth["strides"]
        true_xy = np.array([tstr[0]["start_xy_m"], *(st["end_xy_m"] for st in tstr)])
        own = fit_to_path(true_xy, np.asarray(truth["walks"][0]["path_xy_m"]))
        if own is not None:
            out.true_path_end_pct = 100.0 * own.end_error_m / true_distance
            out.true_path_rms_cm = 100.0 * own.rms_m
    return out


def _stats(values: list[float]) -> str:
    v = [x for x in values if math.isfinite(x)]
    return f"{np.mean(v):.2f} / {max(v):.2f}" if v else "–"


def tables(results: list[Result]) -> str:
    rows = []
    for path in GRID_PATHS:
        for placement in PLACEMENTS:
            rs = [r for r in results if r.job.path == path and r.job.placement == placement]
            rows.append([
                path, placement, str(len(rs)),
                _stats([r.truth_end_pct for r in rs]),
                _stats([r.path_end_pct for r in rs]),
                _stats([r.true_path_end_pct for r in rs]),
                _stats([r.path_rms_cm for r in rs]),
                _stats([r.true_path_rms_cm for r in rs]),
            ])  # fmt: skip
    a = np.array([r.truth_end_pct for r in results])
    b = np.array([r.path_end_pct for r in results])
    ok = np.isfinite(a) & np.isfinite(b)
    corr = float(np.corrcoef(a[ok], b[ok])[0, 1]) if ok.sum() > 2 else math.nan
    diff = b[ok] - a[ok]
    head = [
        "path", "placement", "walks", "end error, truth (%): mean / max",
        "end error, against the known path (%): mean / max",
        "the true walk's own, against the known path (%)", "RMS off the path (cm): mean / max",
        "the true walk's own (cm)",
    ]  # fmt: skip
    seeds = sorted({r.job.seed for r in results})
    text = (
        "### A walk against its known path, as a real session measures it\n\n"
        f"`tests/benchmarks/path_fit.py`: {len(results)} simulated walks (seeds "
        f"{', '.join(map(str, seeds))}; foot and ankle, 51.2 and 102.4 Hz, 60, 100 and 120 "
        "steps/min), default preset. *Truth*: the validation's end-of-walk error (the stride "
        "ends rigidly aligned to the true ones). *Known path*: `path_end_error_m` of the report, "
        "which needs only the path the protocol asked for (the walk put on the path's start and "
        "turned to fit it), over the true distance.\n\n"
        + markdown_table(head, rows)
        + f"\nOver all {int(ok.sum())} walks the known-path figure minus the truth one: mean "
        f"{np.mean(diff):+.2f}, from {diff.min():+.2f} to {diff.max():+.2f} points of the "
        f"distance; correlation {corr:.2f}. The true walks lie within "
        f"{np.nanmax([r.true_path_rms_cm for r in results]):.1f} cm RMS of their paths, so "
        "the known-path figures measure the estimate. The known-path end error pins the walk's "
        "start on the path's start (the subject set off there) and fits only its heading; the "
        "truth figure fits all the stride ends, the start's place as well, which mostly lowers "
        f"the end error: the known-path figure is the larger in {int((diff > 0).sum())} of "
        f"{int(ok.sum())} walks, by {np.mean(b[ok]) / np.mean(a[ok]):.1f} × on average. It is "
        "what a real session can report.\n"
    )
    return text


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="11,12")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    jobs = [
        Job(p, r, c, path, s)
        for p, r, c, path, s in itertools.product(PLACEMENTS, RATES, CADENCES, GRID_PATHS, seeds)
    ]
    with concurrent.futures.ProcessPoolExecutor(args.jobs) as pool:
        results = list(pool.map(run, jobs))
    text = tables(results)
    print(text)
    if not args.no_write:
        write_section("path-fit", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
