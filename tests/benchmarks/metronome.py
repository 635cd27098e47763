"""Metronome timing: the beats given against the target period over a 60 s walk.

For each cadence of the thesis protocol (70, 85, 100 steps/min) the metronome runs for
``--seconds`` (60) and every beat is recorded. Reported per cadence: the beats, the worst
distance of a beat from its due time ``start + k·period`` (drift would make this grow through
the walk), the worst and mean interval error against the period, and the mean period achieved.
The target: every beat within 5 ms. With ``--load`` a busy process per core runs alongside, as
when the analysis and the viewer share the machine; with ``--busy`` a busy Python thread runs in
this process, as the processing thread does in the panel (it holds the GIL).

The beat thread asks for soft real-time scheduling (SCHED_FIFO) and says whether it got it:
most user accounts on Linux do not have it (``ulimit -r`` is 0), root and members of an audio
group with an rtprio limit do.

Where there is no audio output (a headless machine) this measures the visible beat's thread;
with audio, the clicks are placed by frame on the sound card's clock (see
``shimmerlive/cockpit/metronome.py``) and the figures are those of its frame grid.

Run: nice -n 10 .venv/bin/python tests/benchmarks/metronome.py [--seconds 60] [--load]
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import threading
import time

import numpy as np

from shimmerlive.cockpit.metronome import open_metronome, period_ns


def _burn(stop_at: float) -> None:
    x = 0
    while time.monotonic() < stop_at:
        x += 1


def _busy_python(stop: threading.Event) -> None:
    """Work like the processing thread's, in this process: numpy and Python holding the GIL."""
    rng = np.random.default_rng(0)
    while not stop.is_set():
        a = rng.standard_normal((256, 3))
        for _ in range(200):
            a = np.cumsum(a, axis=0) * 0.5


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--load", action="store_true", help="a busy process per core alongside")
    ap.add_argument(
        "--busy", action="store_true", help="a busy Python thread in this process (the GIL)"
    )
    ap.add_argument(
        "--in-process", action="store_true", help="the metronome in this process (not its own)"
    )
    ap.add_argument("--ppm", type=float, nargs="*", default=[70.0, 85.0, 100.0])
    args = ap.parse_args()
    m = open_metronome(isolated=not args.in_process)
    m.prepare()
    print(m.status)
    print("metronome in", "this process" if args.in_process else "a process of its own")
    stop = threading.Event()
    if args.busy:
        threading.Thread(target=_busy_python, args=(stop,), daemon=True).start()
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(
        f"{'ppm':>5} {'beats':>5} {'|beat - due| ms: median':>23} {'p99':>6} {'max':>7} "
        f"{'over 5 ms':>9} {'|interval - P| ms: max':>22} {'period achieved ms':>18}"
    )
    worst_all = 0.0
    for ppm in args.ppm:
        burners = []
        if args.load:
            stop_at = time.monotonic() + args.seconds + 1
            burners = [
                multiprocessing.Process(target=_burn, args=(stop_at,))
                for _ in range(os.cpu_count() or 1)
            ]
            for b in burners:
                b.start()
        n0 = len(m.beats)
        m.start(ppm)
        time.sleep(args.seconds)
        m.stop()
        for b in burners:
            b.join()
        beats = m.beats[n0:]
        given = np.array([b.given_ns for b in beats], dtype=np.int64)
        due = np.array([b.due_ns for b in beats], dtype=np.int64)
        p = period_ns(ppm)
        late_ms = np.abs(given - due) / 1e6
        intervals = np.diff(given)
        interval_err = np.abs(intervals - p) / 1e6
        worst = max(float(late_ms.max()), float(interval_err.max()))
        worst_all = max(worst_all, worst)
        print(
            f"{ppm:5.0f} {len(beats):5d} {np.median(late_ms):23.3f} "
            f"{np.percentile(late_ms, 99):6.3f} {late_ms.max():7.3f} "
            f"{int((late_ms > 5.0).sum()):9d} {interval_err.max():22.3f} "
            f"{intervals.mean() / 1e6:18.3f}"
        )
    m.close()
    stop.set()
    print(f"beat thread with soft real-time scheduling: {'yes' if m.realtime else 'no'}")
    verdict = "met" if worst_all <= 5.0 else "NOT met"
    print(f"worst case {worst_all:.3f} ms: target 5 ms {verdict}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
