"""The live pipeline end to end against the emulator: recording, live == offline, faults,
Ctrl-C, a missing port."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from unittest import mock

import pytest

from shimmerlive.cli import main
from shimmerlive.compose import parse_placement
from shimmerlive.sources.recording import read_recording


def _strip(report):
    """The report without what legitimately differs between live and offline: the source, and
    the fit of the device clock to host time (live, the receive times as the bytes arrived;
    offline, those the recording kept per raw chunk)."""
    devices = [
        {k: v for k, v in d.items() if k not in ("name", "clock")} for d in report["devices"]
    ]
    return devices, report["settings"]


@pytest.fixture(scope="module")
def live_session(tmp_path_factory):
    d = tmp_path_factory.mktemp("live")
    rec, report = d / "s.mcap", d / "live.json"
    code = main(
        [
            "live", "--simulate", "demo", "--speed", "20", "--headless",
            "--record", str(rec), "--report", str(report), "--save", str(d / "s.rrd"),
        ]
    )  # fmt: skip
    assert code == 0
    return d, rec, report


def test_live_recording_holds_raw_bytes_both_ways_config_and_labels(live_session):
    _, rec, _ = live_session
    r = read_recording(rec)
    assert r.complete and not r.warnings
    (dev,) = r.devices
    assert dev.inquiry and dev.calibration and dev.sample_rate_hz == pytest.approx(51.2)
    directions = {c.direction for c in r.raw[dev.device]}
    assert directions == {"rx", "tx"}  # commands and the unit's answers are recorded too
    assert [lab.text for lab in r.labels] == ["demo walk 100 ppm"]
    assert any(type(e).__name__ == "Stride" for e in r.events)


def test_live_and_offline_give_the_same_report(live_session, tmp_path):
    _, rec, report = live_session
    offline = tmp_path / "off.json"
    assert main(["process", str(rec), "--report", str(offline)]) == 0
    live_r, off_r = json.loads(report.read_text()), json.loads(offline.read_text())
    assert live_r["source"]["format"] == "live" and off_r["source"]["format"] == "mcap"
    assert _strip(live_r) == _strip(off_r)
    assert live_r["devices"][0]["strides"]


def test_hangup_mid_stream_is_survived_and_the_gap_counted(tmp_path):
    rec, report = tmp_path / "f.mcap", tmp_path / "f.json"
    code = main(
        [
            "live", "--simulate", "demo", "--speed", "10", "--headless", "--duration", "30",
            "--faults", "hangup@12+1", "--record", str(rec), "--report", str(report),
        ]
    )  # fmt: skip
    assert code == 0
    r = read_recording(rec)
    gaps = [e for e in r.events if type(e).__name__ == "LinkGap"]
    assert gaps and gaps[0].lost_samples > 0
    dev = json.loads(report.read_text())["devices"][0]
    assert dev["lost_samples"] >= gaps[0].lost_samples
    # data after the reconnection arrived
    last = max(b.t_s[-1] for b in r.samples[r.devices[0].device])
    assert last > 25.0
    # the recording's reconnection is counted when it is analysed again (its units table said
    # 0 reconnects)
    again = tmp_path / "again.rrd"
    assert main(["process", str(rec), "--save", str(again)]) == 0
    from tests.rrd_helpers import column

    table = column(again, "/session/status", "TextDocument:text")[-1][0]
    row = next(line for line in table.splitlines() if line.startswith("| right |"))
    assert [c.strip() for c in row.split("|")][5] == "1", table  # reconnects


def test_dropped_packets_are_lost_samples_not_link_gaps(tmp_path, capsys):
    """``--faults drop=0.05``: each dropped packet is a skip of the sample counter the filter
    bridges, and the walk read "106 samples lost and 103 link gaps"; the link never went. The
    status line, the walk's reason and the report say packet losses, and no link gap."""
    report = tmp_path / "d.json"
    code = main(
        [
            "live", "--simulate", "demo", "--speed", "10", "--headless", "--faults",
            "drop=0.05", "--report", str(report),
        ]
    )  # fmt: skip
    assert code == 0
    r = json.loads(report.read_text())
    dev = r["devices"][0]
    assert dev["lost_samples"] > 50 and dev["link_gaps"] == 0 and dev["lost_packets"] > 50
    (walk,) = r["summary"]["walks"]
    lost = [x for x in walk["reasons"] if "lost" in x]
    assert lost and "packet losses during the walk" in lost[0], walk["reasons"]
    assert not any("link gap" in x for x in walk["reasons"]), walk["reasons"]
    out = capsys.readouterr()
    assert "packet losses)" in out.err + out.out and "link gap" not in out.err + out.out


def test_the_status_line_tells_link_gaps_from_packet_losses():
    from shimmerlive.commands._terminal import format_status
    from shimmerlive.pipeline.run import Status

    st = Status(
        samples={"left": 900, "right": 950},
        gaps={"left": 1},
        lost_packets={"left": 3, "right": 1},
        gap_samples={"left": 80, "right": 1},
    )
    line = format_status(st)
    assert "left: 900 samples, 80 lost (1 link gap and 3 packet losses), 0 strides" in line
    assert "right: 950 samples, 1 lost (1 packet loss), 0 strides" in line
    st.units_lost["left"] = "link lost for good"
    assert "packet losses), the unit lost for good, 0 strides" in format_status(st)
    st.reconnecting.add("right")  # the status line said nothing while the link was reopened
    assert "right: 950 samples, 1 lost (1 packet loss), reconnecting, 0 strides" in format_status(
        st
    )


def test_a_walk_row_of_one_stride_has_no_nan():
    """A unit lost after one stride printed "stride 0.67 ± nan m"."""
    from shimmerlive.commands._terminal import format_walk_row
    from shimmerlive.records import WalkSummary

    nan = float("nan")
    row = WalkSummary("right", 0, "walk 1", 10.0, 11.2, 1, 100.7, 0.67, nan, 0.57, 0.7, nan,
                      None, None, None, "invalid", ("only 1 stride",))  # fmt: skip
    text = format_walk_row(row)
    assert "stride 0.67 ± — m" in text and "nan" not in text


def test_missing_port_is_a_device_error(capsys, tmp_path):
    rec = tmp_path / "never.mcap"
    code = main(
        ["live", "--port", "/dev/does-not-exist-shimmer", "--headless", "--duration", "1",
         "--record", str(rec)]
    )  # fmt: skip
    err = capsys.readouterr().err
    assert code == 4
    assert len(err.strip().splitlines()) == 1 and "does-not-exist-shimmer" in err
    assert not rec.exists()  # no unit answered: no header-only file is left behind
    assert "no such file or directory" in err and "Errno" not in err
    gone = tmp_path / "right.pty"  # the link an emulator that ended would leave
    gone.symlink_to(tmp_path / "pts-99")
    assert main(["live", "--port", str(gone), "--headless"]) == 4
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "which is gone" in err


def test_an_existing_recording_is_never_overwritten_unless_asked(capsys, live_session):
    _, rec, _ = live_session
    before = rec.read_bytes()
    args = ["live", "--simulate", "demo", "--speed", "20", "--headless", "--duration", "1"]
    assert main([*args, "--record", str(rec)]) == 2
    err = capsys.readouterr().err
    assert "exists and is kept" in err and "--overwrite" in err
    assert rec.read_bytes() == before
    copy = rec.with_name("copy.mcap")
    copy.write_bytes(before)
    assert main([*args, "--record", str(copy), "--overwrite"]) == 0
    assert copy.read_bytes() != before and read_recording(copy).complete


def test_ctrl_c_exits_130_and_leaves_a_readable_recording(tmp_path):
    rec = tmp_path / "c.mcap"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "shimmerlive", "live", "--simulate", "demo", "--headless",
         "--record", str(rec)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
    )  # fmt: skip
    part = rec.with_name(rec.name + ".part")  # the recording's name while it is written
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not part.exists() or part.stat().st_size < 20_000):
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert not part.exists()
    r = read_recording(rec)
    assert r.complete  # closed properly: footer written
    assert sum(len(b) for b in r.samples[r.devices[0].device]) > 50


def test_labels_set_mid_session_name_the_walk_and_are_recorded(tmp_path):
    from shimmerlive.compose import RunOptions, build_live_run

    rec = tmp_path / "l.mcap"
    run = build_live_run(
        RunOptions(simulate="demo", speed=20.0, scenario_labels=False, record_path=str(rec))
    )
    run.start()
    while run.poll(0.05) and run.now_s() < 5.0:
        pass
    first = run.add_label("walk 100 ppm #1")  # during the first baseline
    end = run.finish()
    assert 4.0 < first.start_s < 10.0
    assert [w.label for w in end.results[0].walks] == ["walk 100 ppm #1"]
    labels = read_recording(rec).labels
    assert [lab.text for lab in labels] == ["walk 100 ppm #1"]


def test_two_units_at_once_left_and_right(tmp_path):
    """Two emulated units on their own ptys, one session: both analysed, both recorded."""
    from shimmerlive.compose import RunOptions, build_live_run
    from shimmerlive.sources.emulated import emulated_unit

    rec, report = tmp_path / "two.mcap", tmp_path / "two.json"
    with (
        emulated_unit("demo", speed=20.0, seed=1) as a,
        emulated_unit("demo", speed=20.0, seed=2) as b,
    ):
        run = build_live_run(
            RunOptions(
                ports=(("left", a.port), ("right", b.port)),
                duration_s=min(a.duration_s, b.duration_s),
                record_path=str(rec),
                report_path=str(report),
            )
        )
        end = run.run_to_end()
    results = end.results
    assert [r.device for r in results] == ["left", "right"]
    assert all(r.strides and r.samples > 2000 for r in results)
    r = read_recording(rec)
    assert sorted(d.device for d in r.devices) == ["left", "right"]
    assert {d for d in r.raw} == {"left", "right"}
    devices = json.loads(report.read_text())["devices"]
    assert [d["id"] for d in devices] == ["left", "right"]
    assert [d["side"] for d in devices] == ["left", "right"]  # the labels say the sides


def test_one_of_two_units_lost_for_good_the_run_goes_on_with_the_other(tmp_path, caplog):
    """A battery that dies on one foot used to end the whole session (both units, exit 4).
    The other unit now streams on to the end; the lost one's samples so far are analysed and
    recorded, the report says which unit was lost and why, and the exit code is still 4."""
    from shimmerlive.commands._run import report_end
    from shimmerlive.compose import RunOptions, build_live_run
    from shimmerlive.sources.emulated import emulated_unit

    rec, report = tmp_path / "two.mcap", tmp_path / "two.json"
    with (
        emulated_unit("demo", speed=6.0, seed=1) as a,
        emulated_unit("demo", speed=6.0, seed=2, faults="hangup@20+100") as b,
    ):
        run = build_live_run(
            RunOptions(
                ports=(("left", a.port), ("right", b.port)),
                duration_s=36.0,
                record_path=str(rec),
                report_path=str(report),
                reconnect_for_s=1.0,
            )
        )
        end = run.run_to_end()
    assert end.stopped_by == "end" and end.exit_code == 4
    assert list(end.units_lost) == ["right"] and "lost for good" in end.units_lost["right"]
    left, right = end.results
    assert left.samples >= int(35.9 * 51.2)  # the whole 36 s
    assert int(19 * 51.2) < right.samples < int(22 * 51.2)  # up to the hang-up at 20 s
    devices = {d["id"]: d for d in json.loads(report.read_text())["devices"]}
    assert devices["left"]["lost_for_good"] is None
    assert "lost for good" in devices["right"]["lost_for_good"]
    samples = read_recording(rec).samples
    assert sum(len(b) for b in samples["left"]) == left.samples
    assert sum(len(b) for b in samples["right"]) == right.samples
    assert "right: lost for good, the run goes on with left" in caplog.text
    # the lost unit's walk ended when it was lost (its row then), not at the run's end
    assert [w.device for w in run.status().walks] == ["right", "left"]
    (cut,) = [w for w in end.walk_summaries if w.device == "right"]  # the walk it was lost in
    assert cut.verdict != "valid"
    assert any("the unit was lost for good during the walk" in r for r in cut.reasons)
    # the recording keeps the loss: its replay says so, as the run did (it said "the run ended
    # before the walk did" while the run went on 16 s, and lost_for_good was null)
    replayed = tmp_path / "replayed.json"
    assert main(["process", str(rec), "--report", str(replayed)]) == 0
    again = {d["id"]: d for d in json.loads(replayed.read_text())["devices"]}
    assert again["right"]["lost_for_good"] == devices["right"]["lost_for_good"]
    assert again["left"]["lost_for_good"] is None
    walks = json.loads(replayed.read_text())["summary"]["walks"]
    (cut_again,) = [w for w in walks if w["device"] == "right"]
    assert any("the unit was lost for good during the walk" in r for r in cut_again["reasons"])
    report_end(end, out := io.StringIO())
    assert out.getvalue().startswith("shimmerlive: error: right: ")
    assert "the run went on with the other units" in out.getvalue()


def test_both_units_lost_for_good_end_the_run_as_unit_lost(tmp_path):
    from shimmerlive.compose import RunOptions, build_live_run
    from shimmerlive.sources.emulated import emulated_unit

    with (
        emulated_unit("demo", speed=20.0, seed=1, faults="hangup@4+100") as a,
        emulated_unit("demo", speed=20.0, seed=2, faults="hangup@6+100") as b,
    ):
        run = build_live_run(
            RunOptions(
                ports=(("left", a.port), ("right", b.port)),
                report_path=str(tmp_path / "r.json"),
                reconnect_for_s=1.0,
            )
        )
        end = run.run_to_end()
    assert end.stopped_by == "unit_lost" and end.exit_code == 4
    assert sorted(end.units_lost) == ["left", "right"]
    # the last one lost is named as the first was, not by its port alone
    assert end.message.split(":", 1)[0] in ("left", "right"), end.message
    devices = json.loads((tmp_path / "r.json").read_text())["devices"]
    assert all("lost for good" in d["lost_for_good"] for d in devices)


def test_a_walk_cut_by_the_end_of_the_run_says_so_and_a_finished_one_does_not(
    live_session, tmp_path
):
    _, _, report = live_session
    (whole,) = json.loads(report.read_text())["summary"]["walks"]
    assert whole["verdict"] == "valid", whole["reasons"]  # the subject stood at the end
    cut = tmp_path / "cut.json"
    argv = ["live", "--simulate", "demo", "--speed", "20", "--headless", "--duration", "30"]
    assert main([*argv, "--report", str(cut)]) == 0
    (part,) = json.loads(cut.read_text())["summary"]["walks"]
    assert part["verdict"] == "attention"
    assert any("the run ended before the walk did" in r for r in part["reasons"])


def test_acceleration_in_the_wrong_unit_is_named_even_without_a_stance(capsys):
    """m/s² read as g: no stance is ever found (so no stance-time check runs); the first 10 s
    of samples still say what is wrong."""
    from tests.paths import GAITMAP_DIR

    csv = str(GAITMAP_DIR / "imu_sample.csv")
    assert main(["process", csv, "--rate", "204.8", "--acc-unit", "g"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("shimmerlive: error: left_sensor: ")  # the unit, named by its label
    assert "scaled by g twice" in err[-1] and "--acc-unit g" in err[-1]


def test_ctrl_c_stops_a_command_started_with_sigint_ignored(capsys):
    """A script's background job (bash without job control) starts with SIGINT ignored; a run
    takes SIGINT once it has started, and a SIGINT in the moments before that was lost and the
    run went on. The command line now takes it from its first step."""
    seen = []

    def ports(_args):
        seen.append(signal.getsignal(signal.SIGINT))
        return 0

    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with mock.patch("shimmerlive.commands.ports.run", ports):
            assert main(["ports"]) == 0
        assert seen == [signal.default_int_handler]  # taken while the command ran
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN  # and given back
    finally:
        signal.signal(signal.SIGINT, previous)
    capsys.readouterr()


def test_a_unit_without_a_placement_is_said_to_be_analysed_as_a_foot(tmp_path, caplog):
    """live --port without --placement analysed an ankle unit as a foot (strides about 6 %
    short) without a word; it now says so before connecting."""
    code = main(["live", "--port", f"right={tmp_path / 'nothing'}", "--headless"])
    assert code == 4  # no such port
    assert "right: where the unit is worn is not given: analysed as foot-mounted" in caplog.text
    caplog.clear()
    code = main(["live", "--port", f"right={tmp_path / 'nothing'}", "--placement", "ankle",
                 "--headless"])  # fmt: skip
    assert code == 4 and "where the unit is worn" not in caplog.text


def test_placement_choices_that_cannot_apply_are_usage_errors_named_before_any_warning(
    tmp_path, capsys, caplog
):
    """--placement with --simulate was ignored (foot) or stored for a unit that does not exist
    (left=foot); the same port twice did not name it, after an unrelated placement warning."""
    for spec in ("foot", "left=foot"):
        assert main(["live", "--simulate", "demo", "--headless", "--placement", spec]) == 2
        err = capsys.readouterr().err
        assert f"--placement {spec}: a simulated unit is worn where its scenario says" in err
    port = str(tmp_path / "u")
    assert main(["live", "--headless", "--port", f"right={port}", "--port", f"left={port}"]) == 2
    assert f"the same port is chosen twice ({port})" in capsys.readouterr().err
    assert "where the unit is worn" not in caplog.text
    # the same port by two names: a link and what it points to (the second open was blamed on
    # "another program (another shimmerlive live, panel or serial terminal)", exit 4)
    (tmp_path / "u").write_text("")
    (tmp_path / "link").symlink_to(tmp_path / "u")
    link = str(tmp_path / "link")
    assert main(["live", "--headless", "--port", f"right={port}", "--port", f"left={link}"]) == 2
    assert f"the same port is chosen twice ({port} and {link})" in capsys.readouterr().err
    # --simulate twice streams one unit: said, not dropped without a word
    with pytest.raises(SystemExit) as exc:
        main(["live", "--simulate", "demo", "--simulate", "demo", "--headless"])
    assert exc.value.code == 2 and "--simulate is given twice" in capsys.readouterr().err
    code = main(["live", "--headless", "--port", f"right={port}", "--placement", "left=ankle"])
    assert code == 2 and "no unit is labelled 'left' (units: right)" in capsys.readouterr().err
    # two placements for one unit: the last had won, without a word; the same one twice is fine
    for a, b, whom in (("right=ankle", "right=foot", "right"), ("foot", "ankle", "every unit")):
        code = main(["live", "--headless", "--port", f"right={port}", "--placement", a,
                     "--placement", b])  # fmt: skip
        err = capsys.readouterr().err
        assert code == 2 and f"--placement says {whom} is on the " in err, err
    assert parse_placement(["right=ankle", "right=ankle", "left=foot"]) == {
        "right": "ankle", "left": "foot"
    }  # fmt: skip


def test_the_emulator_s_options_with_a_port_are_refused(tmp_path, capsys):
    """``--faults``, ``--speed`` and ``--seed`` with ``--port`` did nothing, without a word:
    a fault run against an emulated port injected no fault."""
    port = ["--port", f"right={tmp_path / 'u'}", "--headless", "--placement", "ankle"]
    for extra, named in (
        (["--faults", "drop=0.2"], "--faults sets"),
        (["--speed", "7", "--seed", "9"], "--seed, --speed set"),
    ):
        assert main(["live", *port, *extra]) == 2
        err = capsys.readouterr().err
        assert f"{named} up the emulated unit of --simulate" in err and "emulate --faults" in err
    assert not list(tmp_path.iterdir())  # refused before anything ran


def test_out_makes_one_folder_and_a_failed_start_leaves_none(tmp_path, capsys):
    """``--out`` made a whole tree of missing folders (a typo scattered sessions), and a
    start that reached no unit left the empty folder behind."""
    deep = tmp_path / "typo" / "session"
    argv = ["live", "--simulate", "--speed", "20", "--headless", "--duration", "2"]
    assert main([*argv, "--out", str(deep)]) == 2
    assert "does not exist; create it first" in capsys.readouterr().err
    assert not (tmp_path / "typo").exists()
    missing = tmp_path / "new"
    assert main(["live", "--port", "/dev/does-not-exist-shimmer", "--headless", "--out",
                 str(missing)]) == 4  # fmt: skip
    assert not missing.exists()  # created for the session, removed as it never started
    assert main([*argv, "--out", str(missing)]) == 0
    assert any(p.suffix == ".mcap" for p in missing.iterdir())


def test_the_free_protocol_leaves_a_simulated_walk_its_scenario_s_label(tmp_path, capsys):
    """``--protocol free`` (no steps) turned the scenario's labels off: the demo's walk came
    out "walk 1" without its target and expected distance."""
    report = tmp_path / "r.json"
    argv = ["live", "--simulate", "demo", "--protocol", "free", "--headless", "--speed", "20",
            "--report", str(report)]  # fmt: skip
    assert main(argv) == 0
    (walk,) = json.loads(report.read_text())["summary"]["walks"]
    assert (walk["label"], walk["target_ppm"], walk["expected_distance_m"]) == (
        "demo walk 100 ppm",
        100.0,
        32.0,
    )


def test_a_recording_stopped_by_a_full_disk_says_so_when_it_is_read(tmp_path, monkeypatch, capsys):
    """A full disk mid-run: the recording is cut back and closed as a valid MCAP, which then
    read as whole (``process`` said nothing of the 20 s it lacks). It ends with a record of
    why it stopped, and every reader of it warns how far it reaches."""
    import errno

    from shimmerlive import files

    class SmallDisk:
        """The part file's unbuffered file, on a disk of ``room`` bytes."""

        room = 120_000

        def __init__(self, file):  # type: ignore[no-untyped-def]
            self._buffered = file  # kept: its collection would close the file under it
            self._file = getattr(file, "raw", file)

        @property
        def raw(self):  # type: ignore[no-untyped-def]
            return self

        def write(self, data):  # type: ignore[no-untyped-def]
            if self._file.tell() + len(data) > self.room:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            return self._file.write(data)

        def __getattr__(self, name):  # type: ignore[no-untyped-def]
            return getattr(self._file, name)

    opened = files.PendingFile.__init__

    def small_disk(self, *a, **kw):  # type: ignore[no-untyped-def]
        opened(self, *a, **kw)
        if str(self.path).endswith(".mcap"):
            self.file = SmallDisk(self.file)

    monkeypatch.setattr(files.PendingFile, "__init__", small_disk)
    rec = tmp_path / "s.mcap"
    code = main(["live", "--simulate", "demo", "--speed", "20", "--headless", "--record", str(rec)])
    assert code == 5
    assert "No space left on device" in capsys.readouterr().err
    r = read_recording(rec)
    assert r.complete  # a valid MCAP, footer and all
    (warning,) = r.warnings
    assert "stopped early (No space left on device)" in warning and "sensor time" in warning
    monkeypatch.undo()
    report = tmp_path / "r.json"
    assert main(["process", str(rec), "--report", str(report)]) == 0
    assert "the recording stopped early" in capsys.readouterr().err
    # the report keeps it too (a later reader of the JSON had no trace of the cut)
    (said,) = json.loads(report.read_text())["source"]["warnings"]
    assert "stopped early (No space left on device)" in said
    # an export of it says so as well (it read as a whole session)
    for extra in ([], ["--resample", "102.4"]):
        again = tmp_path / f"again{len(extra)}.mcap"
        assert main(["export", str(rec), "-o", str(again), *extra]) == 0
        assert read_recording(again).stopped_reason == "No space left on device"
