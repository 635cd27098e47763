"""``shimmerlive emulate`` / ``ports`` commands and the fault SPEC parser."""

import os
import subprocess
import sys

import pytest

from shimmerlive.device.faults import FaultSpec, TimedFault, parse_faults
from shimmerlive.device.session import DeviceSession
from shimmerlive.device.transport import classify_port
from shimmerlive.errors import UsageError


def test_fault_spec_syntax():
    spec = parse_faults("drop=0.01, flip=0.001,garbage=0.02:4,stall@30,hangup@5+2,hangup@1,seed=7")
    assert spec == FaultSpec(
        drop_p=0.01,
        flip_p=0.001,
        garbage_p=0.02,
        garbage_max_bytes=4,
        stalls=(TimedFault(30.0, None),),
        hangups=(TimedFault(1.0, 1.0), TimedFault(5.0, 2.0)),
        seed=7,
    )
    assert parse_faults(None) == FaultSpec() and not parse_faults("").any
    # the link dropped at a command, while a host sets the unit up
    spec = parse_faults("hangup#9,hangup#3+0.5")
    assert spec.any and spec.command_hangups == (TimedFault(3.0, 0.5), TimedFault(9.0, 1.0))
    for bad in ("drop=2", "flip", "hangup@x", "stall=3", "drop=0.1:3", "seed=a", "hangup#0"):
        with pytest.raises(UsageError, match="bad --faults item"):
            parse_faults(bad)


def test_port_classification():
    assert classify_port("/dev/rfcomm0", "n/a", "n/a").likely_shimmer
    assert (
        classify_port("COM7", "Standard Serial over Bluetooth link (COM7)", "BTHENUM\\{...}").kind
        == "bluetooth"
    )
    assert not classify_port("/dev/ttyS0", "n/a", "n/a").likely_shimmer
    usb = classify_port("/dev/ttyUSB0", "Shimmer Dock", "USB VID:PID=0403:6001")
    assert usb.kind == "usb" and usb.likely_shimmer


def test_emulate_command_serves_a_unit(tmp_path):
    link = tmp_path / "shimmer"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "shimmerlive",
            "emulate",
            "--speed",
            "10",
            "--duration",
            "30",
            "--link",
            str(link),
            "--firmware",
            "btstream",
            "--chipset",
            "lsm303dlhc",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        port = proc.stdout.readline().strip()
        assert port == str(link)
        with DeviceSession(port) as s:
            cfg = s.initialise()
            assert str(cfg.firmware) == "BtStream v0.7.0" and cfg.timestamp_bytes == 2
            assert cfg.chipset == "lsm303dlhc"  # from the daughter-card ID the unit reports
    finally:
        proc.terminate()  # SIGTERM ends it as Ctrl-C does: exit 0, the link removed
        proc.communicate(timeout=10)
    assert proc.returncode == 0
    assert not link.is_symlink(), "a stopped emulator left its port link behind"


def test_a_hangup_ends_the_emulator_and_removes_its_link(tmp_path):
    """SIGHUP (its terminal closed) killed it by the default handler (exit 129) and left the
    link dangling."""
    import signal

    link = tmp_path / "unit.pty"
    proc = subprocess.Popen(
        [sys.executable, "-m", "shimmerlive", "emulate", "--duration", "30", "--link", str(link)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout.readline().strip() == str(link)
        proc.send_signal(signal.SIGHUP)
        proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0 and not link.is_symlink()


def test_emulate_rejects_bad_faults():
    r = subprocess.run(
        [sys.executable, "-m", "shimmerlive", "emulate", "--faults", "explode=1"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "bad --faults item 'explode=1'" in r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize(
    "args, says",
    [
        (["--rate", "0"], "--rate 0.0: a Shimmer3 samples at more than 0.50001 Hz"),
        (["--rate", "1e9"], "a Shimmer3 samples at more than 0.50001 Hz"),
        (["--speed", "inf"], "emulator speed inf is not possible"),
        (["--speed", "0"], "emulator speed 0 is not possible"),
        (["--drift-ppm", "5000"], "clock drift 5000 ppm is not possible"),
        (["--clock-offset", "-1"], "clock offset -1 s is not possible"),
        (["--duration", "0"], "--duration 0: give a positive number"),
        (["--side", "left"], "--side left: is the foot of a simulated walk; give --scenario"),
    ],
)
def test_impossible_emulator_values_are_one_line_usage_errors(capsys, args, says):
    from shimmerlive.cli import main

    assert main(["emulate", *args]) == 2
    err = capsys.readouterr().err
    assert says in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_emulate_link_refuses_a_path_that_is_not_its_own_link(tmp_path, capsys):
    from shimmerlive.cli import main

    data = tmp_path / "notes.txt"
    data.write_text("keep me")
    other = tmp_path / "elsewhere"
    other.symlink_to(data)
    for path in (data, other, tmp_path):
        assert main(["emulate", "--link", str(path), "--duration", "0.1"]) == 2
        assert "is not an emulator's port link" in capsys.readouterr().err
    assert data.read_text() == "keep me" and other.is_symlink()
    # a link an emulator left behind (to a pty that is gone) is taken over
    stale = tmp_path / "stale"
    stale.symlink_to("/dev/pts/999999")
    assert main(["emulate", "--link", str(stale), "--duration", "0.2"]) == 0
    assert not stale.exists() and not stale.is_symlink()  # removed again at the end


def test_emulate_link_refuses_a_link_another_emulator_serves(tmp_path, capsys):
    """A second ``emulate --link`` on a link a running emulator serves replaced it, and the
    live run reading the first lost its unit to a reconnection to the second."""
    from shimmerlive.cli import main
    from shimmerlive.device.emulator import EmulatedShimmer

    link = tmp_path / "right.pty"
    with EmulatedShimmer(link=str(link)) as first:
        served = os.readlink(link)
        assert main(["emulate", "--link", str(link), "--duration", "0.1"]) == 2
        err = capsys.readouterr().err
        assert "another emulator is serving this port" in err
        assert os.readlink(link) == served and first.connected.is_set()
    # a killed emulator's link, its pty number another program's since: taken over (the pty's
    # being open had been taken for an emulator serving it)
    import pty

    mine, theirs = pty.openpty()
    try:
        link.symlink_to(os.ttyname(theirs))
        assert main(["emulate", "--link", str(link), "--duration", "0.1"]) == 0
    finally:
        os.close(mine)
        os.close(theirs)


def test_two_emulators_on_their_own_links_are_two_units(tmp_path):
    """Two `emulate --link` for a two-unit session named themselves alike (Shimmer_E2A0), so
    their saved calibrations and BIDS serial numbers were one; with --link each has a name of
    its own, the same for the same link name (--name still sets one)."""
    from shimmerlive.commands.emulate import link_unit_name

    names = {}
    for side in ("left", "right"):
        link = tmp_path / f"{side}.pty"
        proc = subprocess.Popen(
            [sys.executable, "-m", "shimmerlive", "emulate", "--duration", "30", "--link",
             str(link)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        try:
            assert proc.stdout.readline().strip() == str(link)
            with DeviceSession(str(link)) as s:
                names[side] = s.initialise().name
        finally:
            proc.terminate()
            proc.communicate(timeout=10)
    assert names == {s: link_unit_name(f"{s}.pty") for s in ("left", "right")}
    assert names["left"] != names["right"] and names["left"].startswith("Shimmer_")
    assert link_unit_name("/elsewhere/left.pty") == names["left"]
