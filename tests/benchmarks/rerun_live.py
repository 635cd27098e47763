"""Live path with the Rerun output: latency to the viewer, CPU, sustained 2 × 1024 Hz, memory.

    python tests/benchmarks/rerun_live.py [--only latency|cpu|sustained|memory]
        [--seconds 120] [--sustained-min 10] [--memory-hours 2] [--memory-speed 20] [--no-write]

Each run is a live ``Run`` (``compose.build_live_run``, the path ``shimmerlive live`` takes) in
this process, reading
emulated Shimmer3 units served by separate ``shimmerlive emulate`` processes on pseudo-terminals
(the real protocol; the thesis scenario, looping). The Rerun output streams to a gRPC endpoint
that stands for the viewer — ``rerun --serve-grpc``, the viewer's own server without its
renderer, in its own process — and, with ``--save``, to a ``.rrd`` file. "Viewer excluded"
means that process and the emulators are not counted.

- **latency**: for every accelerometer sample, host time of its ``send_columns`` call to the
  viewer minus the host time its packet was read (``SampleBlock.host_time_ns``); 1 unit at
  51.2 Hz and at 1024 Hz, ``--seconds`` each;
- **cpu**: user + system CPU of this process over ``--seconds`` (after 10 s of warm-up), two
  units at 51.2 Hz, with the viewer endpoint and ``--save``;
- **sustained**: two units at 1024 Hz for ``--sustained-min`` minutes of real time with the
  viewer endpoint and ``--save``: lost samples, link gaps, and how far the analysis is behind
  (host time when the Rerun sink gets a block minus the arrival of the block's newest sample);
- **memory**: one unit at 51.2 Hz, ``--save`` (no viewer), the emulator at ``--memory-speed`` ×
  real time until ``--memory-hours`` of sensor time; resident memory of this process.

Prints the tables and writes them into docs/results.md (between the ``rerun-live`` markers).
Not collected by pytest.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from _common import markdown_table, write_section

from shimmerlive.compose import RunOptions, build_live_run
from shimmerlive.sinks.rerun import columns as rerun_columns
from shimmerlive.sinks.rerun.sink import RerunSink
from shimmerlive.sinks.viewer import SERVER_MEMORY_LIMIT, free_port, rerun_binary

CLI = [sys.executable, "-m", "shimmerlive"]


class GrpcEndpoint:
    """``rerun --serve-grpc`` on loopback: what the sink streams to, without a renderer."""

    def __init__(self) -> None:
        self.port = free_port()
        self.process = subprocess.Popen(
            [rerun_binary(), "--serve-grpc", "--bind", "127.0.0.1", "--port", str(self.port),
             "--server-memory-limit", SERVER_MEMORY_LIMIT],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        time.sleep(1.0)

    def ensure_running(self) -> str:
        return f"rerun+http://127.0.0.1:{self.port}/proxy"

    def terminate(self) -> None:
        self.process.terminate()
        self.process.wait(10)


_runs = itertools.count(1)


@contextlib.contextmanager
def emulators(n: int, rate_hz: float, speed: float, tmp: Path) -> Iterator[list[tuple[str, str]]]:
    procs, ports = [], []
    labels = ("right", "left")[:n]
    run = next(_runs)
    for k, label in enumerate(labels):
        link = tmp / f"unit-{label}-{run}"  # a new name: an ended emulator may leave its link
        procs.append(
            subprocess.Popen(
                [
                    *CLI,
                    "emulate",
                    "--scenario",
                    "thesis",
                    "--seed",
                    str(k + 1),
                    "--rate",
                    f"{rate_hz:g}",
                    "--speed",
                    f"{speed:g}",
                    "--link",
                    str(link),
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        ports.append((label, str(link)))
    deadline = time.monotonic() + 180.0  # simulating the scenario at 1024 Hz takes a while
    while not all(Path(p).exists() for _, p in ports):
        if time.monotonic() > deadline or any(p.poll() is not None for p in procs):
            raise RuntimeError("an emulator did not start")
        time.sleep(0.2)
    try:
        yield ports
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(10)


@dataclass
class Probe:
    """Measurements hooked into a running session.

    Live sample blocks carry no host receive time, so the probe reads it off the clock: the
    emulator sends each packet on schedule at its sensor time, so the time a packet reached the
    host is ``t0 + t_s`` with ``t0`` the earliest (read time − sensor time) seen for the unit
    (the packets that waited least). Latency then includes the decoder's one-packet look-ahead,
    the queue and the batching.
    """

    offset_ns: dict[str, int] = field(default_factory=dict)
    sends: list[tuple[str, int, np.ndarray]] = field(default_factory=list)
    handled: list[tuple[str, int, float]] = field(default_factory=list)
    _undo: list[tuple[object, str, object]] = field(default_factory=list)
    reads: int = 0  # reads that handed over samples
    viewer_sends: int = 0  # chunks sent to the viewer

    def install(self) -> None:
        from shimmerlive.device.session import DeviceSession
        from shimmerlive.records import SampleBlock

        read = DeviceSession.read
        send = rerun_columns.Outlet._send
        log_samples = RerunSink.log_samples
        probe = self

        def stamped_read(session):  # type: ignore[no-untyped-def]
            items = read(session)
            now = time.time_ns()
            probe.reads += any(isinstance(i, SampleBlock) and len(i) for i in items)
            for item in items:
                if isinstance(item, SampleBlock) and len(item):
                    off = now - int(float(item.t_s[0]) * 1e9)
                    dev = item.device
                    probe.offset_ns[dev] = min(probe.offset_ns.get(dev, off), off)
            return items

        def timed_send(outlet, held):  # type: ignore[no-untyped-def]
            probe.viewer_sends += outlet.name == "viewer"
            if outlet.name == "viewer" and held.entity.endswith("/imu/accel"):
                dev = held.entity.split("/")[1]
                t = np.concatenate(held.times["sensor_time"])
                probe.sends.append((dev, time.time_ns(), t))
            return send(outlet, held)

        def timed_log_samples(sink, block):  # type: ignore[no-untyped-def]
            if len(block):
                probe.handled.append((block.device, time.time_ns(), float(block.t_s[-1])))
            return log_samples(sink, block)

        self._undo = [
            (DeviceSession, "read", read),
            (rerun_columns.Outlet, "_send", send),
            (RerunSink, "log_samples", log_samples),
        ]
        DeviceSession.read = stamped_read  # type: ignore[method-assign]
        rerun_columns.Outlet._send = timed_send  # type: ignore[method-assign]
        RerunSink.log_samples = timed_log_samples  # type: ignore[method-assign]

    def remove(self) -> None:
        for owner, name, original in self._undo:
            setattr(owner, name, original)

    def clear(self) -> None:
        self.sends.clear()
        self.handled.clear()
        self.reads = self.viewer_sends = 0

    @property
    def latency_ms(self) -> list[float]:
        """Per sample: its send to the viewer minus its arrival at the host."""
        out: list[float] = []
        for dev, now, t in self.sends:
            out.extend(((now - self.offset_ns[dev] - t * 1e9) / 1e6).tolist())
        return out

    @property
    def behind_ms(self) -> list[float]:
        """Per block: the Rerun sink gets it (after the analysis) minus its newest sample's
        arrival."""
        return [(now - self.offset_ns[d] - t * 1e9) / 1e6 for d, now, t in self.handled]


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _cpu_s() -> float:
    t = os.times()
    return t.user + t.system


def _thread_cpu_s() -> dict[int, tuple[str, float]]:
    """User + system CPU of each thread of this process (``/proc/self/task``), by thread id,
    with its name: the Python name of our threads, the system's (Rerun's) for the others."""
    names = {t.native_id: t.name for t in threading.enumerate()}
    tick = os.sysconf("SC_CLK_TCK")
    out: dict[int, tuple[str, float]] = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            stat = Path(f"/proc/self/task/{tid}/stat").read_text()
        except OSError:  # the thread ended meanwhile
            continue
        comm = stat[stat.index("(") + 1 : stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2 :].split()
        out[int(tid)] = (names.get(int(tid), comm), (int(fields[11]) + int(fields[12])) / tick)
    return out


def _per_thread(
    before: dict[int, tuple[str, float]], after: dict[int, tuple[str, float]], wall_s: float
) -> dict[str, float]:
    """Share of one core per thread name (threads of one name summed, e.g. the two readers)
    between two :func:`_thread_cpu_s` snapshots."""
    shares: dict[str, float] = {}
    for tid, (name, cpu) in after.items():
        used = cpu - before.get(tid, (name, 0.0))[1]
        key = name.split("::")[0]
        shares[key] = shares.get(key, 0.0) + 100 * used / wall_s
    return dict(sorted(shares.items(), key=lambda kv: -kv[1]))


@dataclass
class Run:
    seconds: float
    sensor_s: float
    cpu_s: float
    samples: dict[str, int]
    lost: dict[str, int]
    gaps: dict[str, int]
    probe: Probe
    rss_mb: list[tuple[float, float]]
    threads: dict[str, float] = field(default_factory=dict)  # % of a core per thread name


def live_run(
    tmp: Path,
    *,
    units: int,
    rate_hz: float,
    seconds: float | None = None,
    sensor_s: float | None = None,
    speed: float = 1.0,
    viewer: bool = True,
    save: bool = True,
    warmup_s: float = 10.0,
) -> Run:
    endpoint = GrpcEndpoint() if viewer else None
    probe = Probe()
    probe.install()
    rss: list[tuple[float, float]] = []
    try:
        with emulators(units, rate_hz, speed, tmp) as ports:
            # the sink `live --save` makes (RerunOutput), with the endpoint as its viewer;
            # neither a viewer nor a file: no Rerun output at all (what the rest costs)
            sinks = ()
            if viewer or save:
                sinks = (
                    RerunSink(
                        str(tmp / f"live-{time.monotonic_ns()}.rrd") if save else None,
                        viewer=endpoint,  # type: ignore[arg-type]
                        live=True,
                        application="live",
                    ),
                )
            session = build_live_run(
                RunOptions(ports=tuple(ports), rate_hz=rate_hz, extra_sinks=sinks)
            )
            session.start()
            t_start = time.monotonic()
            cpu0 = t0 = None
            threads0: dict[int, tuple[str, float]] = {}
            last_rss = 0.0
            try:
                while session.poll(0.2):
                    now = time.monotonic()
                    st = session.status()
                    sensor = min(st.last_t_s.values(), default=0.0)
                    if cpu0 is None and now - t_start >= warmup_s:
                        cpu0, t0, threads0 = _cpu_s(), now, _thread_cpu_s()
                        probe.clear()
                    if now - last_rss >= 5.0:
                        rss.append((sensor, _rss_mb()))
                        last_rss = now
                    if t0 is not None and seconds is not None and now - t0 >= seconds:
                        break
                    if sensor_s is not None and sensor >= sensor_s:
                        break
                assert cpu0 is not None and t0 is not None, "the run ended during the warm-up"
                wall, cpu = time.monotonic() - t0, _cpu_s() - cpu0
                threads = _per_thread(threads0, _thread_cpu_s(), wall)
                st = session.status()
            finally:
                session.stop("user")
                session.finish()
    finally:
        probe.remove()
        if endpoint is not None:
            endpoint.terminate()
    return Run(
        wall, min(st.last_t_s.values(), default=0.0), cpu, dict(st.samples),
        dict(st.lost_samples), dict(st.gap_samples), probe, rss, threads,
    )  # fmt: skip


def _p(values: list[float], q: float) -> str:
    return f"{np.percentile(values, q):.0f}" if values else "–"


def latency_section(tmp: Path, seconds: float) -> tuple[str, str]:
    rows, p99 = [], {}
    for rate in (51.2, 1024.0):
        run = live_run(tmp, units=1, rate_hz=rate, seconds=seconds, save=False)
        lat = run.probe.latency_ms
        p99[f"{rate:g}"] = float(np.percentile(lat, 99))
        rows.append(
            [f"{rate:g} Hz", f"{len(lat)}", _p(lat, 50), _p(lat, 99), f"{max(lat):.0f}",
             f"{run.seconds:.0f} s"]
        )  # fmt: skip
    text = markdown_table(
        ["rate", "samples", "p50 (ms)", "p99 (ms)", "max (ms)", "measured over"], rows
    )
    line = (
        f"latency p99 {p99['51.2']:.0f} ms at 51.2 Hz (target 50), "
        f"{p99['1024']:.0f} ms at 1024 Hz (target 100)"
    )
    return "### Latency to the viewer (1 unit)\n\n" + text, line


def cpu_section(tmp: Path, seconds: float) -> tuple[str, str]:
    run = live_run(tmp, units=2, rate_hz=51.2, seconds=seconds)
    share = 100 * run.cpu_s / run.seconds
    rows = [
        ["2 units at 51.2 Hz, viewer endpoint + `--save`", f"{run.cpu_s:.2f} s",
         f"{run.seconds:.0f} s", f"{share:.1f} %"]
    ]  # fmt: skip
    text = markdown_table(["session", "CPU (user + system)", "wall", "of one core"], rows)
    text += "\n\n" + _threads_table(run)
    # what the CPU is spent per: the reads (each a wake, a decode and a block through the
    # analysis and the sinks) and the chunks sent to the viewer (each a Rerun call, and work on
    # Rerun's own threads)
    packets = sum(run.samples.values()) * run.seconds / max(run.sensor_s, 1e-9)
    rerun_threads = sum(v for k, v in run.threads.items() if k in _RERUN_THREADS)
    per = [
        ["reads handing over samples", f"{run.probe.reads / run.seconds:.1f} /s",
         f"{1000 * run.cpu_s / max(run.probe.reads, 1):.2f} ms of the process's CPU per read"],
        ["chunks sent to the viewer", f"{run.probe.viewer_sends / run.seconds:.1f} /s",
         f"{10 * rerun_threads * run.seconds / max(run.probe.viewer_sends, 1):.2f} ms "
         "of Rerun's threads per chunk"],
        ["packets (samples) in", f"{packets / run.seconds:.1f} /s",
         f"{1000 * run.cpu_s / max(packets, 1):.2f} ms of the process's CPU per packet"],
    ]  # fmt: skip
    text += "\n\n" + markdown_table(["per", "rate", "cost"], per)
    text += "\n\n" + _outputs_table(tmp, seconds, share)
    text += "\n\n" + _wake_table()
    return "### CPU of `live` (viewer excluded)\n\n" + text, f"CPU {share:.1f} % (target 5 %)"


def _outputs_table(tmp: Path, seconds: float, both: float) -> str:
    """The same two units with less Rerun output: what the acquisition and the analysis cost
    alone, and what the file and the viewer stream add."""
    rows = []
    for name, viewer, save in (
        ("no Rerun output (readers, analysis, status)", False, False),
        ("`--save` only (the `.rrd` file)", False, True),
        ("viewer endpoint only", True, False),
    ):
        run = live_run(tmp, units=2, rate_hz=51.2, seconds=seconds, viewer=viewer, save=save)
        ours = {k: v for k, v in run.threads.items() if k.startswith("shimmerlive")}
        rerun = sum(v for k, v in run.threads.items() if k in _RERUN_THREADS)
        rows.append(
            [name, f"{100 * run.cpu_s / run.seconds:.1f} %",
             f"{ours.get('shimmerlive-reader', 0.0):.1f} %",
             f"{ours.get('shimmerlive-processing', 0.0):.1f} %", f"{rerun:.1f} %"]
        )  # fmt: skip
    rows.append(["viewer endpoint + `--save` (the run above)", f"{both:.1f} %", "", "", ""])
    return markdown_table(
        ["2 units at 51.2 Hz, Rerun output", "process", "readers", "processing thread",
         "Rerun's threads"],
        rows,
    )  # fmt: skip


def _wake_table(reads: int = 400) -> str:
    """One live read's decode (one or two packets, 2-byte CRC, as at 51.2 Hz) back to back and
    spaced as live reads are: the same code costs more CPU after the thread slept."""
    from speed_decode import _stream

    from shimmerlive.device.unit import StreamDecoder, default_unit

    data = _stream(2 * reads, 0.0, 2)
    size = len(data) // (2 * reads)
    rows = []
    for spacing_ms in (0.0, 15.0, 30.0):
        dec = StreamDecoder(default_unit().device_info("bench"), crc_bytes=2)
        pos, cpu_ns = 0, 0
        for i in range(reads):
            piece = data[pos : pos + size * (1 + i % 2)]
            pos += len(piece)
            if spacing_ms:
                time.sleep(spacing_ms / 1000)
            t = time.thread_time_ns()
            list(dec.feed_items(piece))
            cpu_ns += time.thread_time_ns() - t
        what = (
            "back to back" if not spacing_ms else f"one every {spacing_ms:g} ms (a sleep between)"
        )
        rows.append([what, f"{cpu_ns / reads / 1000:.0f} µs"])
    rows.append(["the clock fit's share of one read, back to back", f"{_clock_fit_us():.0f} µs"])
    return markdown_table(["decode of one read (1 or 2 packets)", "CPU per read"], rows)


def _clock_fit_us(reads: int = 6000) -> float:
    """The reader's clock fit (``ClockFit.add``) per read, amortised over its refits, with a
    full window (5 min of reads every 30 ms, jittered as a link delivers them)."""
    from shimmerlive.device.clock import ClockFit

    rng = np.random.default_rng(1)
    fit = ClockFit()
    n = int(300 / 0.03)
    for i in range(n):
        fit.add(i * 0.03, int(1e9 + (i * 0.03 * 1.00002 + rng.uniform(0, 0.004)) * 1e9))
    t = time.thread_time_ns()
    for i in range(n, n + reads):
        fit.add(i * 0.03, int(1e9 + (i * 0.03 * 1.00002 + rng.uniform(0, 0.004)) * 1e9))
    return (time.thread_time_ns() - t) / reads / 1000


#: the threads rerun-sdk starts (the gRPC client, the recording stream, the batcher)
_RERUN_THREADS = ("message_proxy_c", "RecordingStream", "ChunkBatcher")


def _threads_table(run: Run) -> str:
    """Per thread (``/proc/self/task/*/stat``): where the process's CPU goes."""
    rows = [[f"`{name}`", f"{share:.1f} %"] for name, share in run.threads.items() if share >= 0.05]
    return markdown_table(["thread (same names summed)", "of one core"], rows)


def sustained_section(tmp: Path, minutes: float) -> tuple[str, str]:
    run = live_run(tmp, units=2, rate_hz=1024.0, seconds=60 * minutes)
    behind = run.probe.behind_ms
    lost = sum(run.lost.values()) + sum(run.gaps.values())
    rows = [
        [f"2 × 1024 Hz, {run.seconds / 60:.1f} min", f"{sum(run.samples.values())}", f"{lost}",
         _p(behind, 50), _p(behind, 99), f"{max(behind):.0f}",
         f"{100 * run.cpu_s / run.seconds:.0f} %", _p(run.probe.latency_ms, 99)]
    ]  # fmt: skip
    text = markdown_table(
        ["session", "samples", "lost", "behind p50 (ms)", "behind p99 (ms)", "behind max (ms)",
         "CPU", "viewer latency p99 (ms)"],
        rows,
    )  # fmt: skip
    line = (
        f"2×1024 Hz: {lost} lost, behind p99 {np.percentile(behind, 99):.0f} ms, "
        f"max {max(behind):.0f} ms (target 100)"
    )
    text += "\n\n" + _threads_table(run)
    return "### 2 × 1024 Hz sustained (viewer endpoint + `--save`)\n\n" + text, line


def memory_section(tmp: Path, hours: float, speed: float) -> tuple[str, str]:
    run = live_run(
        tmp, units=1, rate_hz=51.2, sensor_s=hours * 3600, speed=speed, viewer=False,
        warmup_s=5.0,
    )  # fmt: skip
    pts = [(t, m) for t, m in run.rss_mb if t >= 600.0]
    first, last = pts[0], pts[-1]
    peak = max(m for _, m in pts)
    growth = last[1] - first[1]
    rows = [
        [f"1 unit at 51.2 Hz, `--save`, emulator at {speed:g}×", f"{first[1]:.0f} MB",
         f"{last[1]:.0f} MB ({last[0] / 3600:.2f} h)", f"{peak:.0f} MB", f"{growth:+.0f} MB"]
    ]  # fmt: skip
    text = markdown_table(
        ["session", "resident at 10 min", "at the end", "peak after 10 min", "growth"], rows
    )
    line = f"memory growth {growth:+.0f} MB (target 50)"
    return "### Memory of `live --save` over a long session\n\n" + text, line


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--only", choices=("latency", "cpu", "sustained", "memory"))
    p.add_argument("--seconds", type=float, default=120.0)
    p.add_argument("--sustained-min", type=float, default=10.0)
    p.add_argument("--memory-hours", type=float, default=2.0)
    p.add_argument("--memory-speed", type=float, default=20.0)
    p.add_argument("--no-write", action="store_true")
    args = p.parse_args(argv)
    os.environ.setdefault("RERUN_ANALYTICS", "off")
    sections = {
        "latency": lambda tmp: latency_section(tmp, args.seconds),
        "cpu": lambda tmp: cpu_section(tmp, args.seconds),
        "sustained": lambda tmp: sustained_section(tmp, args.sustained_min),
        "memory": lambda tmp: memory_section(tmp, args.memory_hours, args.memory_speed),
    }
    parts, summary = [], []
    with tempfile.TemporaryDirectory() as d:
        for name, section in sections.items():
            if args.only in (None, name):
                text, line = section(Path(d))
                load = os.getloadavg()[1]  # the machine is shared: how busy it was
                parts.append(f"{text}\n\n(load average over the last 5 min: {load:.1f} on "
                             f"{os.cpu_count()} cores)")  # fmt: skip
                summary.append(line)
    text = "\n\n".join(parts)
    print(text)
    print("\n" + "; ".join(summary))
    if not args.no_write and args.only is None:
        write_section("rerun-live", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
