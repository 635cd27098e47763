"""Speed benchmark of the gait presets (sinks excluded).

    python tests/benchmarks/speed.py [--repeat 7] [--long 10] [--no-write]

- throughput in samples/s per sensor for each preset, fed as live (1 s blocks) and as offline
  (one block per session), on the simulated ``thesis`` session (36 000 samples at 51.2 Hz);
- gaitmap's batch ``RtsKalman`` on the same samples, warm (after its numba compilation), and
  the ratio of each preset to it;
- start-up: a fresh interpreter importing the preset, creating an engine and processing its
  first second of data (and gaitmap's first RtsKalman call, which compiles);
- memory over a long session (the session repeated ``--long`` times, fed in 1 s blocks):
  traced memory held by the engine after each repetition.

Prints the tables and writes them into docs/results.md (between the ``speed`` markers).
"""

from __future__ import annotations

import argparse
import gc
import os
import subprocess
import sys
import textwrap
import time
import tracemalloc
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import PRESETS, RESULTS, fmt, markdown_table, rechunk, sim_session, write_section

from shimmerlive.algorithms import create_engine
from shimmerlive.records import SampleBlock

ROOT = Path(__file__).resolve().parents[2]


Rate = tuple[float, float]
"""Samples per second of wall time and per second of CPU time (best run of each)."""

Runner = Callable[[], tuple[float, float]]
"""One timed run: its wall and CPU seconds."""


def engine_runner(preset: str, info, blocks: list[SampleBlock]) -> Runner:
    def run() -> tuple[float, float]:
        engine = create_engine(preset, info)
        t0, c0 = time.perf_counter(), time.process_time()
        for b in blocks:
            engine.update(b)
        engine.finish()
        return time.perf_counter() - t0, time.process_time() - c0

    return run


def rts_runner(blocks: list[SampleBlock], rate_hz: float) -> Runner | str:
    """gaitmap's RtsKalman on the same samples, compiled before the first timed run."""
    try:
        import pandas as pd
        from gaitmap.trajectory_reconstruction import RtsKalman
        from gaitmap.utils.rotations import get_gravity_rotation
    except Exception as exc:
        return f"not available ({type(exc).__name__}: {exc})"
    name = "accel_wr" if "accel_wr" in blocks[0].channels else "accel_ln"
    acc = np.vstack([b.channels[name] for b in blocks])
    gyr = np.vstack([b.channels["gyro"] for b in blocks])
    cols = ["acc_x", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z"]
    df = pd.DataFrame(np.hstack([acc, gyr]), columns=cols)
    rot = get_gravity_rotation(acc[:25].mean(axis=0))
    RtsKalman(initial_orientation=rot).estimate(df.iloc[:500], sampling_rate_hz=rate_hz)  # JIT

    def run() -> tuple[float, float]:
        t0, c0 = time.perf_counter(), time.process_time()
        RtsKalman(initial_orientation=rot).estimate(df, sampling_rate_hz=rate_hz)
        return time.perf_counter() - t0, time.process_time() - c0

    return run


Runs = list[tuple[float, float]] | str
"""The wall and CPU seconds of each run, or why there are none."""


def interleaved(runners: dict[str, Runner], repeat: int) -> dict[str, Runs]:
    """Every runner once per round, ``repeat`` rounds: a change of the machine's load between
    rounds then moves all of one round alike, and the ratios within a round stay comparable.
    A runner that fails keeps its error message instead of times."""
    times: dict[str, Runs] = {k: [] for k in runners}
    for _ in range(repeat):
        for key, run in runners.items():
            runs = times[key]
            if isinstance(runs, str):
                continue
            try:
                runs.append(run())
            except Exception as exc:
                times[key] = f"not available ({type(exc).__name__}: {exc})"
    return times


def best_rate(n: int, runs: Runs) -> Rate | str:
    if isinstance(runs, str):
        return runs
    return n / min(w for w, _ in runs), n / max(min(c for _, c in runs), 1e-9)


def round_ratios(a: Runs, b: Runs) -> list[float]:
    """Speed of ``a`` over speed of ``b`` (wall time) in each round."""
    if isinstance(a, str) or isinstance(b, str):
        return []
    return sorted(tb / ta for (ta, _), (tb, _) in zip(a, b, strict=False))


def _ratio_range(r: list[float]) -> str:
    """The median ratio of the rounds and their range."""
    return f"median {float(np.median(r)):.2f}, {r[0]:.2f}–{r[-1]:.2f}"


def _rates(r: Rate | str) -> str:
    """``wall (CPU)`` samples/s, or why there is none."""
    return f"{r[0]:,.0f} ({r[1]:,.0f})" if isinstance(r, tuple) else r


_STARTUP = textwrap.dedent(
    """
    import time
    t0 = time.perf_counter()
    import numpy as np
    from shimmerlive.algorithms import create_engine
    from shimmerlive.records import DeviceInfo, SampleBlock
    info = DeviceInfo(device="right", sample_rate_hz=51.2, placement="ankle")
    e = create_engine({preset!r}, info)
    n = 51
    acc = np.zeros((n, 3)); acc[:, 2] = 9.81
    b = SampleBlock(device="right", t_s=np.arange(n) / 51.2, seq=np.arange(n),
                    channels={{"accel_wr": acc, "accel_ln": acc, "gyro": np.zeros((n, 3))}})
    e.update(b)
    print(time.perf_counter() - t0)
    """
)

_RTS_STARTUP = textwrap.dedent(
    """
    import time
    t0 = time.perf_counter()
    import numpy as np, pandas as pd
    from gaitmap.trajectory_reconstruction import RtsKalman
    n = 512
    a = np.zeros((n, 6)); a[:, 2] = 9.81
    df = pd.DataFrame(a, columns=["acc_x", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z"])
    RtsKalman().estimate(df, sampling_rate_hz=51.2)
    print(time.perf_counter() - t0)
    """
)


def startup(code: str) -> float | str:
    try:
        out = subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            timeout=300,
            cwd=ROOT,
            check=True,
        )
        return float(out.stdout.strip().splitlines()[-1])
    except Exception as exc:
        return f"failed ({type(exc).__name__})"


def long_blocks(base: list[SampleBlock], times: int) -> Iterator[tuple[int, SampleBlock]]:
    """The session repeated ``times`` times with continuous time and sequence numbers."""
    n = sum(len(b) for b in base)
    period = 1.0 / 51.2
    span = float(base[-1].t_s[-1]) + period
    for k in range(times):
        for b in base:
            yield (
                k,
                SampleBlock(
                    device=b.device,
                    t_s=b.t_s + k * span,
                    seq=b.seq + k * n,
                    channels=b.channels,
                    units=b.units,
                ),
            )


def memory(preset: str, info, base: list[SampleBlock], times: int) -> list[float] | str:
    """Traced memory (MiB) held after each repetition of the session (outputs dropped)."""
    gc.collect()
    tracemalloc.start()
    try:
        engine = create_engine(preset, info)
        first = tracemalloc.get_traced_memory()[0]
        marks: list[float] = []
        last_k = 0
        for k, b in long_blocks(base, times):
            if k != last_k:
                gc.collect()
                marks.append((tracemalloc.get_traced_memory()[0] - first) / 2**20)
                last_k = k
            engine.update(b)
        gc.collect()
        marks.append((tracemalloc.get_traced_memory()[0] - first) / 2**20)
        strides = len(engine.result().strides)
        marks.append(strides)
        return marks
    except Exception as exc:
        return f"not available ({type(exc).__name__}: {exc})"
    finally:
        tracemalloc.stop()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7, help="rounds")
    ap.add_argument("--long", type=int, default=10, help="session repetitions for memory")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()

    load_before = os.getloadavg()[0]
    ses = sim_session(1)
    n = sum(len(b) for b in ses.blocks)
    live = rechunk(ses.blocks, 51)
    whole = [
        SampleBlock(
            device=ses.blocks[0].device,
            t_s=np.concatenate([b.t_s for b in ses.blocks]),
            seq=np.concatenate([b.seq for b in ses.blocks]),
            channels={
                k: np.concatenate([b.channels[k] for b in ses.blocks])
                for k in ses.blocks[0].channels
            },
        )
    ]
    rts_run = rts_runner(ses.blocks, ses.info.sample_rate_hz)
    runners: dict[str, Runner] = {} if isinstance(rts_run, str) else {"rts": rts_run}
    for preset in PRESETS:
        runners[f"{preset} live"] = engine_runner(preset, ses.info, live)
        runners[f"{preset} whole"] = engine_runner(preset, ses.info, whole)
    times = interleaved(runners, args.repeat)
    rts = rts_run if isinstance(rts_run, str) else best_rate(n, times["rts"])
    rows = []
    measured: dict[str, tuple[Rate | str, Rate | str]] = {}
    spread: dict[str, list[float]] = {}
    for preset in PRESETS:
        r_live = best_rate(n, times[f"{preset} live"])
        r_whole = best_rate(n, times[f"{preset} whole"])
        measured[preset] = (r_live, r_whole)
        spread[preset] = round_ratios(times[f"{preset} live"], times.get("rts", "–"))
        ratio = (
            f"{r_live[0] / rts[0]:.2f} ({r_live[1] / rts[1]:.2f})"
            if isinstance(r_live, tuple) and isinstance(rts, tuple)
            else "–"
        )
        if spread[preset]:
            ratio += f"; rounds {_ratio_range(spread[preset])}"
        rows.append(
            [
                preset,
                _rates(r_live),
                _rates(r_whole),
                ratio,
                fmt(r_live[0] / 51.2, ",.0f") + "×" if isinstance(r_live, tuple) else "–",
            ]
        )
    rows.append(
        [
            "gaitmap RtsKalman (batch, warm)",
            "–",
            _rates(rts),
            "1.00" if isinstance(rts, tuple) else "–",
            "–",
        ]
    )
    t_header = [
        "method",
        "samples/s per sensor, 1 s blocks: wall (CPU)",
        "samples/s, one block: wall (CPU)",
        "ratio to RtsKalman, 1 s blocks: wall (CPU) of the best runs; within each round",
        "real time at 51.2 Hz",
    ]
    t_text = (
        f"Simulated `thesis` session, {n} samples (51.2 Hz, 11.7 min), decoded from Shimmer3 "
        f"packets; {args.repeat} rounds, each running every method once in turn, and the best "
        f"run of each; engine outputs dropped (no sinks). Load average of "
        f"the machine (1 min): {load_before:.1f} before, {os.getloadavg()[0]:.1f} after the "
        f"throughput runs, on {os.cpu_count()} cores. Per second of wall time and, in "
        "brackets, per second of CPU time of the process (on a loaded machine the wall time "
        "also holds the waits for a core).\n\n" + markdown_table(t_header, rows)
    )

    s_rows = []
    starts: dict[str, float | str] = {}
    for preset in PRESETS:
        s = startup(_STARTUP.format(preset=preset))
        starts[preset] = s
        s_rows.append([preset, fmt(s, ".2f") if isinstance(s, float) else s])
    s = startup(_RTS_STARTUP)
    s_rows.append(
        [
            "gaitmap RtsKalman (first call, numba compile or cache)",
            fmt(s, ".2f") if isinstance(s, float) else s,
        ]
    )
    s_text = "Fresh interpreter: imports, engine creation and the first 1 s block.\n\n" + (
        markdown_table(["method", "start-up (s)"], s_rows)
    )

    m_rows = []
    growth: dict[str, float] = {}
    for preset in PRESETS:
        marks = memory(preset, ses.info, live, args.long)
        if isinstance(marks, str):
            m_rows.append([preset, marks, "", "", ""])
            continue
        strides = int(marks[-1])
        mem = marks[:-1]
        per_stride = (mem[-1] - mem[0]) * 2**20 / max(1, strides * (1 - 1 / len(mem)))
        growth[preset] = per_stride
        m_rows.append(
            [
                preset,
                fmt(mem[0], ".2f"),
                fmt(mem[-1], ".2f"),
                str(strides),
                fmt(per_stride, ",.0f"),
            ]
        )
    m_text = (
        f"The session repeated {args.long}× ({args.long * n / 51.2 / 3600:.1f} h), fed in 1 s "
        "blocks; memory traced by tracemalloc, outputs dropped. The engines keep every stride "
        "and stance phase for the report, so some growth per stride is expected; buffers must not "
        "grow.\n\n"
        + markdown_table(
            [
                "preset",
                "held after 1 session (MiB)",
                f"after {args.long} sessions (MiB)",
                "strides kept",
                "bytes per stride",
            ],
            m_rows,
        )
    )
    tg: list[list[str]] = []
    live_d, whole_d = measured.get("default", ("–", "–"))
    if isinstance(live_d, tuple) and isinstance(whole_d, tuple):
        ok = min(live_d[0], whole_d[0]) >= 100_000
        tg.append(
            [
                "default ≥ 100 000 samples/s per sensor",
                f"{live_d[0]:,.0f} (1 s blocks), {whole_d[0]:,.0f} (one block); per CPU second "
                f"{live_d[1]:,.0f} and {whole_d[1]:,.0f}",
                "met" if ok else "**missed**",
            ]
        )
        if isinstance(rts, tuple):
            ratio, ratio_cpu = live_d[0] / rts[0], live_d[1] / rts[1]
            tg.append(
                [
                    "default ≥ 1.5 × gaitmap RtsKalman",
                    f"{ratio:.2f} × ({rts[0]:,.0f} samples/s warm); {ratio_cpu:.2f} × per CPU "
                    f"second; in the {len(spread['default'])} rounds "
                    f"{_ratio_range(spread['default']) if spread['default'] else '–'}",
                    "met" if ratio >= 1.5 else "**missed**",
                ]
            )
    else:
        tg.append(["default throughput", "default preset not available", "–"])
    sd = starts.get("default")
    if isinstance(sd, float):
        tg.append(["start-up ≤ 2 s", f"{sd:.2f} s", "met" if sd <= 2.0 else "**missed**"])
    if "default" in growth:
        tg.append(
            [
                "memory does not grow with session length",
                f"{growth['default']:,.0f} bytes per stride kept for the report; buffers bounded",
                "met" if growth["default"] < 4096 else "**missed**",
            ]
        )
    tg_text = markdown_table(["target", "measured", "verdict"], tg)
    text = (
        "### Throughput\n\n"
        + t_text
        + "\n\n### Start-up\n\n"
        + s_text
        + "\n\n### Memory over a long session\n\n"
        + m_text
        + "\n\n### Speed targets\n\n"
        + tg_text
    )
    print(text)
    if not args.no_write:
        write_section("speed", text)
        print(f"\nwritten to {RESULTS}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
