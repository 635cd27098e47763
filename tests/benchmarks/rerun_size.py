"""Size of the Rerun recording, and the time ``process`` takes to write it.

    python tests/benchmarks/rerun_size.py [--repeat 3] [--hours 2] [--speed 10] [--no-write]
                                          [--process-only]

- ``process`` of the simulated 12-minute ``thesis`` recording (36 019 samples at 51.2 Hz, one
  unit): wall and CPU time with and without ``--save`` (a fresh interpreter each time, best of
  ``--repeat``), also with pandas hidden (as in a base install: only the dev tools pull it in,
  and pyarrow imports it at Rerun's first conversion of a list), where the time goes (imports,
  reading the recording, the rest), the ``.rrd`` size and its largest entities;
- a live session of the same scenario (``live --simulate thesis --record … --save …``, the
  emulated unit at ``--speed`` × real time) against ``process --save`` of what it recorded;
- size against length: the thesis session repeated up to ``--hours`` (fed in 1 s blocks to the
  default preset and the Rerun sink, as ``process`` does).

Prints the tables and writes them into docs/results.md (between the ``rerun-size`` markers;
with ``--process-only`` only the ``process`` table, between the ``rerun-process`` markers).
Not collected by pytest.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
from _common import markdown_table, sim_session, write_section

from shimmerlive.records import SampleBlock

CLI = [sys.executable, "-m", "shimmerlive"]
#: the command line with pandas not importable (as in a base install)
NO_PANDAS = [
    sys.executable,
    "-c",
    "import sys\n"
    "class Hidden:\n"
    "    def find_spec(self, name, path=None, target=None):\n"
    "        if name.partition('.')[0] == 'pandas':\n"
    "            raise ModuleNotFoundError(f'No module named {name!r}', name=name)\n"
    "sys.meta_path.insert(0, Hidden())\n"
    "sys.argv[0] = 'shimmerlive'\n"
    "from shimmerlive.cli import main\n"
    "raise SystemExit(main())\n",
]


def _run(*args: str) -> float:
    return _timed(*args)[0]


def _timed(*args: str, cli: list[str] = CLI, cwd: Path | None = None) -> tuple[float, float]:
    """Wall time and CPU time (user + system) of one command in a fresh interpreter (run in
    ``cwd``: a source tree there is the one imported)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([*cli, *args], check=True, stdout=subprocess.DEVNULL, cwd=cwd)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def entity_sizes(path: Path) -> dict[str, int]:
    """Uncompressed Arrow bytes per entity (what the viewer holds in memory)."""
    from rerun.chunk import RrdReader

    sizes: dict[str, int] = defaultdict(int)
    for chunk in RrdReader(str(path)).stream():
        sizes[chunk.entity_path] += chunk.to_record_batch().nbytes
    return dict(sizes)


def chunks(path: Path) -> int:
    from rerun.chunk import RrdReader

    return sum(1 for _ in RrdReader(str(path)).stream())


def _import_seconds(*args: str) -> float:
    """Seconds the imports of one command take (``-X importtime``, the top-level modules)."""
    out = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", "shimmerlive", *args],
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    total = 0
    for line in out.stderr.splitlines():
        parts = line.split("|")
        if len(parts) == 3 and parts[2].startswith(" ") and not parts[2].startswith("  "):
            with contextlib.suppress(ValueError):
                total += int(parts[1])
    return total / 1e6


def _read_seconds(rec: Path, repeat: int) -> float:
    """Best time of opening the recording as ``process`` does (read, ready to replay)."""
    from shimmerlive.sources.recording import RecordingSource

    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        RecordingSource(rec)
        best = min(best, time.perf_counter() - t0)
    return best


def _best(
    repeat: int, *args: str, cli: list[str] = CLI, baseline: Path | None = None
) -> tuple[tuple[float, float], tuple[float, float] | None]:
    """Best wall and best CPU time of ``repeat`` runs, and of the baseline tree's runs
    alternating with them (the same moments of a shared machine's load)."""
    ours, theirs = [], []
    for _ in range(repeat):
        ours.append(_timed(*args, cli=cli))
        if baseline is not None:
            theirs.append(_timed(*args, cli=cli, cwd=baseline))
    best = (min(w for w, _ in ours), min(c for _, c in ours))
    return best, (min(w for w, _ in theirs), min(c for _, c in theirs)) if theirs else None


def _seconds(t: tuple[float, float] | None) -> str:
    return "–" if t is None else f"{t[0]:.2f} s wall, {t[1]:.2f} s CPU"


def process_rows(
    tmp: Path, repeat: int, baseline: Path | None = None
) -> tuple[list[list[str]], dict[str, float]]:
    rec = tmp / "thesis.mcap"
    _run("simulate", "--scenario", "thesis", "--seed", "1", "-o", str(rec))
    rrd = tmp / "process.rrd"
    save = ("--save", str(rrd), "--overwrite")
    plain, plain_0 = _best(repeat, "process", str(rec), "--quiet", baseline=baseline)
    saved, saved_0 = _best(repeat, "process", str(rec), "--quiet", *save, baseline=baseline)
    bare, bare_0 = _best(
        repeat, "process", str(rec), "--quiet", *save, cli=NO_PANDAS, baseline=baseline
    )
    imports = min(_import_seconds("process", str(rec), "--quiet", *save) for _ in range(repeat))
    reading = _read_seconds(rec, repeat)
    size = rrd.stat().st_size
    big = sorted(entity_sizes(rrd).items(), key=lambda kv: -kv[1])[:6]
    timed = [
        (f"`process` (report only), best of {repeat}", plain, plain_0),
        (f"`process --save` (with the .rrd), best of {repeat}", saved, saved_0),
        ("the same without pandas (a base install)", bare, bare_0),
        (
            "the .rrd's share",
            (saved[0] - plain[0], saved[1] - plain[1]),
            None if saved_0 is None or plain_0 is None else (
                saved_0[0] - plain_0[0], saved_0[1] - plain_0[1]
            ),
        ),
    ]  # fmt: skip
    extra = [""] if baseline is not None else []
    rows = [[what, _seconds(t), *([_seconds(t0)] if baseline else [])] for what, t, t0 in timed]
    rows += [
        [
            "where `process --save` goes",
            f"imports {imports:.2f} s (`-X importtime`), reading the recording {reading:.2f} s, "
            f"the rest (analysis, outputs, start and exit) {saved[0] - imports - reading:.2f} s",
            *extra,
        ],
        [
            ".rrd size, one unit, 703.5 s",
            f"{size / 1e6:.2f} MB ({size / 36019:.0f} B/sample)",
            *extra,
        ],
        ["chunks in the .rrd", f"{chunks(rrd)}", *extra],
        [
            "largest entities (uncompressed Arrow)",
            ", ".join(f"`{e}` {b / 1e6:.1f} MB" for e, b in big),
            *extra,
        ],
    ]
    return rows, {"plain_s": plain[0], "saved_s": saved[0], "bare_s": bare[0], "size": size}


def live_rows(tmp: Path, speed: float) -> tuple[list[list[str]], float]:
    live_rrd, live_mcap, proc_rrd = tmp / "live.rrd", tmp / "live.mcap", tmp / "replayed.rrd"
    wall = _run(
        "live", "--simulate", "thesis", "--seed", "1", "--speed", str(speed), "--headless",
        "--record", str(live_mcap), "--save", str(live_rrd), "--overwrite",
    )  # fmt: skip
    _run("process", str(live_mcap), "--quiet", "--save", str(proc_rrd))
    a, b = live_rrd.stat().st_size, proc_rrd.stat().st_size
    diff = (a - b) / b
    rows = [
        [f"`live --save` (emulator at {speed:g}×, {wall:.0f} s wall)", f"{a / 1e6:.3f} MB",
         f"{chunks(live_rrd)}"],
        ["`process --save` of its recording", f"{b / 1e6:.3f} MB", f"{chunks(proc_rrd)}"],
        ["difference", f"{100 * diff:+.1f} %", ""],
    ]  # fmt: skip
    return rows, diff


def _shifted(blocks: list[SampleBlock], k: int, span_s: float, n: int) -> list[SampleBlock]:
    out = []
    for b in blocks:
        host = None if b.host_time_ns is None else b.host_time_ns + int(k * span_s * 1e9)
        out.append(
            SampleBlock(b.device, b.t_s + k * span_s, b.seq + k * n, b.channels, b.units, host)
        )
    return out


def length_rows(tmp: Path, hours: float) -> tuple[list[list[str]], list[tuple[float, int]]]:
    from shimmerlive.pipeline.processor import Processor
    from shimmerlive.records import Label
    from shimmerlive.sinks.base import RunContext, RunEnd
    from shimmerlive.sinks.rerun import RerunSink

    sim = sim_session(1)
    n = sum(len(b) for b in sim.blocks)
    span = n / sim.info.sample_rate_hz
    total = max(1, round(hours * 3600 / span))
    rows, points = [], []
    for reps in sorted({1, 2, max(1, total // 2), total}):
        path = tmp / f"long{reps}.rrd"
        sink = RerunSink(str(path), application="bench")
        sink.open(RunContext((sim.info,), "default", {}, "bench", "mcap"))
        proc = Processor(preset="default", devices=[sim.info])
        t0 = time.perf_counter()
        for k in range(reps):
            for lab in sim.labels:
                moved = Label(lab.text, lab.start_s + k * span, (lab.end_s or 0) + k * span)
                proc.feed(moved)
                sink.log_item(moved)
            for b in _shifted(sim.blocks, k, span, n):
                out = proc.feed_block(b)
                if out is not None:
                    sink.log_output(b.device, out)
                sink.log_samples(b)
        results = proc.finish_outputs(sink.log_output)
        sink.finish(RunEnd("end", results, {}))
        sink.close()
        seconds = time.perf_counter() - t0
        size = path.stat().st_size
        minutes = reps * span / 60
        points.append((minutes, size))
        rows.append(
            [f"{minutes:.0f} min", f"{size / 1e6:.1f} MB", f"{size / minutes / 1e3:.0f} kB",
             f"{chunks(path)}", f"{seconds:.1f} s"]
        )  # fmt: skip
        path.unlink()
    return rows, points


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--hours", type=float, default=2.0)
    p.add_argument("--speed", type=float, default=10.0, help="emulator speed of the live run")
    p.add_argument("--no-write", action="store_true")
    p.add_argument("--process-only", action="store_true", help="only the `process` table")
    p.add_argument(
        "--baseline",
        type=Path,
        metavar="DIR",
        help="a source tree to compare `process` with, its runs alternating with these "
        "(e.g. `git archive main | tar -x -C DIR`)",
    )
    args = p.parse_args(argv)
    os.environ.setdefault("RERUN_ANALYTICS", "off")
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        prows, pm = process_rows(tmp, args.repeat, args.baseline)
        header = ["measure", "value"]
        if args.baseline is not None:
            header = ["measure", "this version", "before (runs alternating with these)"]
        process_text = (
            f"### `process` of the 12-minute thesis recording\n\nLoad average (1 min) "
            f"{load:.1f} before, {os.getloadavg()[0]:.1f} after, on {os.cpu_count()} cores.\n\n"
            + markdown_table(header, prows)
        )
        summary = (
            f"process with .rrd {pm['saved_s']:.2f} s, without pandas {pm['bare_s']:.2f} s "
            f"(target 1.5 s); .rrd {pm['size'] / 1e6:.2f} MB (target 3 MB)"
        )
        if args.process_only:
            print(process_text)
            print(f"\n{summary}")
            if not args.no_write:
                write_section("rerun-process", process_text)
            return 0
        lrows, diff = live_rows(tmp, args.speed)
        grow, points = length_rows(tmp, args.hours)
    minutes, sizes = np.array(points, dtype=float).T
    slope, intercept = np.polyfit(minutes, sizes, 1)
    worst = float(np.max(np.abs(sizes - (slope * minutes + intercept)) / sizes))
    text = "\n\n".join(
        [
            "### Live and offline give the same file\n\n"
            + markdown_table(["run", ".rrd", "chunks"], lrows),
            f"### Size against session length (the thesis session repeated, up to "
            f"{args.hours:g} h)\n\n"
            + markdown_table(["session", ".rrd", "per minute", "chunks", "sink + engine"], grow)
            + f"\n\nA straight line fits every size within {100 * worst:.1f} %: "
            f"{slope / 1e3:.0f} kB per minute plus {intercept / 1e3:.0f} kB (layout, static "
            "data, the walk table's first rows); nothing grows with the square of the length.",
        ]
    )
    print(process_text)
    print(text)
    print(f"\n{summary}; live vs process {100 * diff:+.1f} % (target within 10 %)")
    if not args.no_write:
        write_section("rerun-process", process_text)
        write_section("rerun-size", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
