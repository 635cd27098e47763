"""A recorder killed with SIGKILL loses at most the last flush interval (real subprocesses)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from shimmerlive.sources.recording import read_recording

RATE_HZ = 100.0
WRITE_PERIOD_S = 0.05  # the child writes 5 samples every 50 ms: 100 samples per second

CHILD = """
import sys, time
import numpy as np
from shimmerlive.records import DeviceInfo, SampleBlock
from shimmerlive.sinks.mcap_recorder import McapRecorder

path, interval, idle_after = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
rec = McapRecorder(path, flush_interval_s=interval)
rec.add_device(DeviceInfo("right", sample_rate_hz=100.0))
written = 0
while True:
    seq = np.arange(written, written + 5)
    gyro = np.repeat(seq[:, None].astype(float), 3, axis=1)
    rec.write_samples(SampleBlock("right", seq / 100.0, seq, {"gyro": gyro}))
    written += 5
    print(written, flush=True)
    if idle_after and written >= idle_after:
        time.sleep(3600)
    time.sleep(WRITE_PERIOD_S)
""".replace("WRITE_PERIOD_S", repr(WRITE_PERIOD_S))

pytestmark = pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")


def _run_and_kill(
    path: Path, *, interval_s: float, until: int, idle_after: int = 0, linger_s: float = 0.0
) -> int:
    """Start the writer, wait until it reports ``until`` samples written (then ``linger_s``),
    SIGKILL it; return the number of samples it had handed to the recorder."""
    env = dict(os.environ)
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path), str(interval_s), str(idle_after)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        assert proc.stdout is not None
        written = 0
        deadline = time.monotonic() + 60
        while written < until:
            line = proc.stdout.readline()
            if not line:
                raise AssertionError(
                    f"writer exited early: {proc.stderr.read() if proc.stderr else ''}"
                )
            written = int(line)
            assert time.monotonic() < deadline, "writer too slow"
        if linger_s:
            time.sleep(linger_s)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        rest = proc.stdout.read().split()
        if rest:
            written = int(rest[-1])
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if proc.stdout:
            proc.stdout.close()
        if proc.stderr:
            proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    return written


def _samples(path: Path) -> tuple[np.ndarray, list[str]]:
    rec = read_recording(path)
    blocks = rec.samples.get("right", [])
    seq = np.concatenate([b.seq for b in blocks]) if blocks else np.zeros(0, np.int64)
    if blocks:  # the values arrived intact, in order, without holes
        gyro = np.concatenate([b.channels["gyro"] for b in blocks])
        np.testing.assert_array_equal(gyro[:, 0], seq.astype(float))
    np.testing.assert_array_equal(seq, np.arange(seq.shape[0]))
    return seq, rec.warnings


def test_sigkilled_writer_loses_at_most_the_flush_interval(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    interval_s = 0.3
    written = _run_and_kill(path, interval_s=interval_s, until=int(1.2 * RATE_HZ))
    seq, warnings = _samples(path)
    lost_s = (written - seq.shape[0]) / RATE_HZ
    assert seq.shape[0] > 0
    # At most one flush interval of data, plus one write period and scheduling slack.
    assert 0 <= lost_s <= interval_s + WRITE_PERIOD_S + 0.25, (written, seq.shape[0])
    assert len(warnings) == 1 and "was not closed" in warnings[0]


def test_data_reaches_the_file_when_writes_pause(tmp_path: Path) -> None:
    path = tmp_path / "idle.mcap"
    interval_s = 0.2
    # The writer stops writing after 50 samples; the background flush must still save them.
    written = _run_and_kill(
        path, interval_s=interval_s, until=50, idle_after=50, linger_s=3 * interval_s + 0.3
    )
    assert written == 50
    seq, warnings = _samples(path)
    assert seq.shape[0] == 50
    assert "was not closed" in warnings[0]


def test_a_disk_that_fills_mid_write_still_leaves_a_recording_with_its_footer(tmp_path):
    """A full disk takes part of a write and refuses the rest. Through a buffered file, the rest
    stayed in the buffer and every seek of the salvage tried it again and failed, so the run
    kept only NAME.part (seen on a 150 kB tmpfs); the recorder writes unbuffered."""
    import errno
    import io

    from mcap.reader import make_reader
    from mcap.writer import Writer

    from shimmerlive.sinks.recorder_sink import SalvageableFile

    class FullDisk(io.FileIO):
        room = 20_000

        def write(self, b):  # type: ignore[override]
            left = self.room - self.tell()
            if left <= 0:
                raise OSError(errno.ENOSPC, "No space left on device")
            return super().write(bytes(b)[:left])

    path = tmp_path / "full.mcap"
    buffered = io.BufferedRandom(FullDisk(path, "w+b"))
    out = SalvageableFile(buffered, str(path))
    writer = Writer(out, chunk_size=2048)
    writer.start(profile="test")
    channel = writer.register_channel("c", "json", writer.register_schema("s", "jsonschema", b"{}"))
    with pytest.raises(OSError):
        for i in range(5000):
            writer.add_message(channel, i, b'{"sample": %d, "pad": "%s"}' % (i, b"x" * 40), i)
    kept = out.salvage()
    buffered.close()  # nothing is left in its buffer to fail the close
    assert 0 < kept < FullDisk.room
    with path.open("rb") as f:
        assert sum(1 for _ in make_reader(f).iter_messages()) > 100
