"""Every way a live run can end × every output: the files are complete and readable (the mcap
package's ordinary seeking reader, `rerun rrd verify`), the report is there with `stopped_by`,
and the exit code says why the run ended.

Each case is a real `shimmerlive live --simulate demo` process against an emulated Shimmer3 on a
pty. A full disk is a size limit on the files the process may write (RLIMIT_FSIZE), which fails
writes the way a full disk does; it applies to every file of the process, so the case that fills
the recording's "disk" asks for no .rrd (which grows fastest), and the .rrd case sets a limit the
recording and the report stay under.
"""

from __future__ import annotations

import json
import os
import re
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from shimmerlive.sinks.viewer import rerun_binary
from shimmerlive.sources.recording import read_recording


def _limit_files(limit_bytes: int | None):
    def pre() -> None:
        if limit_bytes is not None:
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a failed write, not a killed process
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return pre


def _live(
    tmp: Path, extra: tuple[str, ...], *, rrd: bool, limit_bytes: int | None
) -> subprocess.Popen[str]:
    args = [
        sys.executable, "-m", "shimmerlive", "live", "--simulate", "demo", "--speed", "20",
        "--headless", "--record", str(tmp / "s.mcap"), "--report", str(tmp / "s.json"),
        "--csv", str(tmp / "s.csv"), *extra,
    ]  # fmt: skip
    if rrd:
        args += ["--save", str(tmp / "s.rrd")]
    return subprocess.Popen(
        args,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # no RUST_LOG: the command keeps Rerun's own log lines off the terminal itself
        env={k: v for k, v in dict(os.environ, PYTHONUNBUFFERED="1").items() if k != "RUST_LOG"},
        preexec_fn=_limit_files(limit_bytes),
    )


def _signal_when_streaming(proc: subprocess.Popen[str], tmp: Path, signum: int) -> None:
    part = tmp / "s.mcap.part"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not part.exists() or part.stat().st_size < 30_000):
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    proc.send_signal(signum)


def _check_mcap(path: Path, *, stopped: bool = False) -> int:
    """Readable by the mcap package's seeking reader and by the project's reader; samples.
    ``stopped``: a write error stopped it, which its reader says (and nothing else)."""
    from mcap.reader import make_reader

    with path.open("rb") as f:
        messages = sum(1 for _ in make_reader(f).iter_messages())
    assert messages > 0
    rec = read_recording(path)
    assert rec.complete, rec.warnings
    if stopped:
        (said,) = rec.warnings
        assert rec.stopped_reason and "the recording stopped early" in said, said
    else:
        assert not rec.warnings, rec.warnings
    return sum(len(b) for blocks in rec.samples.values() for b in blocks)


def _check_rrd(path: Path) -> None:
    out = subprocess.run(
        [rerun_binary(), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr


# name: (extra args, signal, write .rrd, file size limit, exit code, stopped_by, failed output);
# 30 s of the demo: the recording is about 0.22 MB, the .rrd 0.48 MB (its layout, written at
# the end, alone 0.23 MB)
CASES = {
    "normal-end": (("--duration", "20"), None, True, None, 0, "end", None),
    "ctrl-c": ((), signal.SIGINT, True, None, 130, "interrupt", None),
    "sigterm": ((), signal.SIGTERM, True, None, 143, "sigterm", None),
    "sighup": ((), signal.SIGHUP, True, None, 129, "sighup", None),  # the terminal closed
    "hang-up": (("--duration", "30", "--faults", "hangup@8+1"), None, True, None, 0, "end", None),
    "setup-hang-up": (("--duration", "20", "--faults", "hangup#7+1"), None, True, None, 0, "end", None),  # noqa: E501
    "unit-lost": (("--faults", "stall@5", "--reconnect-for", "2"), None, True, None, 4, "unit_lost", None),  # noqa: E501
    "disk-full": (("--duration", "30",), None, False, 150_000, 5, "end", "s.mcap"),
    "rrd-write-fails": (("--duration", "30",), None, True, 350_000, 5, "end", "s.rrd"),
}  # fmt: skip


@pytest.mark.parametrize("case", list(CASES))
def test_every_way_a_run_ends_leaves_complete_files_and_says_why(tmp_path, case):
    extra, signum, rrd, limit, code, stopped_by, failed = CASES[case]
    proc = _live(tmp_path, extra, rrd=rrd, limit_bytes=limit)
    if signum is not None:
        _signal_when_streaming(proc, tmp_path, signum)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    assert "Traceback" not in err

    report = json.loads((tmp_path / "s.json").read_text())
    assert report["stopped_by"] == stopped_by
    dev = report["devices"][0]
    assert dev["samples"] > 100
    assert (tmp_path / "s.csv").read_text().startswith("device,walk,label")
    # the per-walk table whichever way it ended, or, when no walk was reached, a line per unit
    no_walk = re.search(r"^right: no walk found in \d+ samples \([\d.]+ s at [\d.]+ Hz\)$",
                        out, re.M)  # fmt: skip
    assert ("device" in out and "strides" in out) or no_walk
    leftovers = {p.name for p in tmp_path.glob("*.part")}
    assert leftovers == ({"s.rrd.part"} if failed == "s.rrd" else set())

    samples = _check_mcap(tmp_path / "s.mcap", stopped=failed == "s.mcap")
    if failed == "s.mcap":
        assert "recording" in err and 0 < samples < dev["samples"]
        assert any("s.mcap" in f for f in report["failed_outputs"])
    else:
        assert samples == dev["samples"]  # the recording holds every sample analysed
    if failed == "s.rrd":
        assert not (tmp_path / "s.rrd").exists()
        assert "could not be written completely" in err
        # one line says it: Rerun's own ANSI-coloured WARN lines and the flush's and the
        # close's warnings came before it
        assert "\x1b[" not in err and "WARN" not in err and "flush did not finish" not in err, err
        assert any("s.rrd" in f for f in report["failed_outputs"])
    elif rrd:
        _check_rrd(tmp_path / "s.rrd")
    if case == "hang-up":
        assert dev["link_gaps"] >= 1 and dev["lost_samples"] > 0
    if case == "setup-hang-up":  # reconnected and set up again: the stream from its start
        assert "while setting the unit up; reconnecting" in err and "the unit is set up" in err
        assert dev["link_gaps"] == 0 and dev["lost_samples"] == 0
    if case == "sighup":
        assert "the terminal hung up; everything analysed so far is written" in err
    if stopped_by == "unit_lost":
        assert "everything before is written" in err


def test_a_run_whose_terminal_went_away_writes_its_files(tmp_path):
    """`live … | head`, or a terminal that closed: the output pipes are gone from the start;
    the run goes on to its end and writes everything (a failed write to the terminal ended it
    with its files unfinished, and exit 0)."""
    proc = _live(tmp_path, ("--duration", "20"), rrd=True, limit_bytes=None)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()
    proc.stderr.close()
    assert proc.wait(timeout=120) == 0
    assert not list(tmp_path.glob("*.part"))
    report = json.loads((tmp_path / "s.json").read_text())
    assert report["stopped_by"] == "end"
    assert _check_mcap(tmp_path / "s.mcap") == report["devices"][0]["samples"] > 900
    _check_rrd(tmp_path / "s.rrd")


@pytest.fixture(scope="module")
def thesis_recording(tmp_path_factory) -> Path:
    from shimmerlive.cli import main

    path = tmp_path_factory.mktemp("thesis") / "thesis.mcap"
    assert main(["simulate", "--scenario", "thesis", "-o", str(path)]) == 0
    return path


@pytest.mark.parametrize(
    ("command", "signum", "code", "how"),
    [
        ("simulate", signal.SIGTERM, 143, "terminated"),
        ("simulate", signal.SIGINT, 130, "interrupted"),
        ("export", signal.SIGTERM, 143, "terminated"),
        ("export", signal.SIGHUP, 129, "stopped: the terminal hung up"),
    ],
)
def test_a_signal_while_a_file_is_made_leaves_nothing_and_says_so(
    tmp_path, thesis_recording, command, signum, code, how
):
    """`simulate` and `export` write one file, complete or not at all: a SIGTERM killed them
    and left NAME.part without a word; Ctrl-C said "files closed" of a file it had deleted."""
    out = tmp_path / ("s.mcap" if command == "simulate" else "e.csv")
    args = (
        ["simulate", "--scenario", "thesis", "-o", str(out)]
        if command == "simulate"
        else ["export", str(thesis_recording), "-o", str(out)]
    )
    proc = subprocess.Popen(
        [sys.executable, "-m", "shimmerlive", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    part = Path(f"{out}.part")
    deadline = time.monotonic() + 60
    while not part.exists():
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.01)
    time.sleep(0.2)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert err.strip().endswith(f"shimmerlive: {how}; nothing was written to {out}"), err
    assert "Traceback" not in err and not list(tmp_path.iterdir())


def test_a_signal_after_a_bad_input_of_several_is_the_exit_code(tmp_path, thesis_recording):
    """`process bad good good` stopped by SIGTERM in the second exited 3 (the bad input's)."""
    bad = tmp_path / "bad.csv"
    bad.write_text("time,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n")
    later = tmp_path / "later.mcap"
    later.write_bytes(thesis_recording.read_bytes())
    proc = subprocess.Popen(
        [
            sys.executable, "-m", "shimmerlive", "process", str(bad), str(thesis_recording),
            str(later), "--save", str(tmp_path / "r-{name}.rrd"), "--quiet",
        ],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    part = tmp_path / "r-thesis.rrd.part"  # the second input's run has started
    deadline = time.monotonic() + 60
    while not part.exists():
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.01)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert f"not started: {later}" in err and "bad.csv: line 1" in err


@pytest.mark.parametrize(
    ("signum", "code", "how"),
    [(signal.SIGTERM, 143, "terminated"), (signal.SIGHUP, 129, "stopped: the terminal hung up"),
     (signal.SIGINT, 130, "interrupted")],
)  # fmt: skip
def test_a_signal_while_a_unit_is_set_up_ends_the_command_with_its_code(
    tmp_path, signum, code, how
):
    """SIGTERM or SIGHUP during the unit's handshake killed `live` without a word (return code
    −15), and Ctrl-C there said "files closed" of files never made."""
    # a port whose unit never answers: the handshake waits
    returncode, err = _signal_live_on_a_silent_port(
        signum, 0.3, ["--record", str(tmp_path / "r.mcap")]
    )  # started, talking to the port
    assert returncode == code, err
    last = err.strip().splitlines()[-1]
    assert last == f"shimmerlive: {how} while the units were set up; nothing was recorded", err
    assert "Traceback" not in err and not list(tmp_path.iterdir())
    # and before the run took the signals over (the command's first moments): its code too
    # (SIGTERM and SIGHUP; a Ctrl-C there ends the command too, but now and then by the signal
    # itself, after its line: not checked)
    if signum == signal.SIGINT:
        return
    # reading its options, importing, opening the port
    returncode, err = _signal_live_on_a_silent_port(signum, 0.8, still_running=False)
    assert returncode == code, err
    assert "Traceback" not in err and err.strip().splitlines()[-1].startswith(f"shimmerlive: {how}")


def _signal_live_on_a_silent_port(
    signum: int, after_s: float, more: list[str] | None = None, *, still_running: bool = True
) -> tuple[int, str]:
    """`live` on a pseudo-terminal nobody answers, sent ``signum`` after ``after_s`` (with
    ``still_running``: ``after_s`` after its first command reached the port, the handshake
    under way, and checked to be running then): its return code and its standard error."""
    import select

    master, slave = os.openpty()
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "shimmerlive", "live", "--port", f"right={os.ttyname(slave)}",
             "--placement", "ankle", "--headless", *(more or [])],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        if still_running:
            # its first command to the unit, not a fixed time: on a fresh clone (no compiled
            # modules yet) 2 s could still be its imports
            ready, _, _ = select.select([master], [], [], 60.0)
            assert ready, "live sent the unit nothing within 60 s"
        time.sleep(after_s)
        if still_running:
            assert proc.poll() is None, proc.communicate()
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=30)
    finally:
        os.close(master)
        os.close(slave)
    return proc.returncode, err
