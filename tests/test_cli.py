"""The command line as a user meets it: exit codes, one-line errors, the files it writes."""

from __future__ import annotations

import csv
import errno
import json
import os
import stat
import subprocess
import sys

import numpy as np
import pytest

from shimmerlive.cli import main


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_help_lists_the_commands(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for name in ("demo", "simulate", "process", "export", "emulate", "ports", "view"):
        assert name in out


def _subcommands() -> list[str]:
    import argparse

    from shimmerlive.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sorted(sub.choices)


@pytest.mark.parametrize("command", _subcommands())
def test_every_command_has_a_help_text(command, capsys):
    # argparse formats each option's help with %: a bare % in a help text is a traceback
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: ")
    assert command in out.splitlines()[0]


def test_unknown_command_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["frobnicate"])
    assert exc.value.code == 2


def test_an_unknown_option_points_to_the_command_s_own_help(capsys):
    for argv, prog in ((["live", "--simulate", "demo", "--bogus"], "shimmerlive live"),
                       (["--bogus"], "shimmerlive")):  # fmt: skip
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert err == f"{prog}: error: unrecognized arguments: --bogus (see `{prog} --help`)"


def test_console_script_runs_as_module():
    proc = subprocess.run(
        [sys.executable, "-m", "shimmerlive", "--version"], capture_output=True, text=True
    )
    assert proc.returncode == 0
    assert proc.stdout.startswith("shimmerlive ")


@pytest.fixture(scope="module")
def demo_recording(tmp_path_factory):
    d = tmp_path_factory.mktemp("sim")
    rec, truth = d / "demo.mcap", d / "truth.json"
    assert (
        main(
            ["simulate", "--scenario", "demo", "--seed", "3", "-o", str(rec), "--truth", str(truth)]
        )
        == 0
    )
    return rec, truth


def test_simulate_writes_recording_and_truth(demo_recording):
    rec, truth = demo_recording
    assert rec.stat().st_size > 10_000
    t = json.loads(truth.read_text())
    assert t["schema"] == "shimmerlive.truth/1"
    assert t["walks"] and t["strides"] and t["stance_phases"]


def test_simulate_is_reproducible(tmp_path, demo_recording):
    rec, _ = demo_recording
    again = tmp_path / "again.mcap"
    assert main(["simulate", "--scenario", "demo", "--seed", "3", "-o", str(again)]) == 0
    from shimmerlive.sources.recording import read_recording

    a, b = read_recording(rec), read_recording(again)
    raw_a = b"".join(c.data for c in next(iter(a.raw.values())))
    raw_b = b"".join(c.data for c in next(iter(b.raw.values())))
    assert raw_a == raw_b


def test_process_writes_report_and_stride_csv(tmp_path, capsys, demo_recording):
    rec, truth_path = demo_recording
    report, table = tmp_path / "r.json", tmp_path / "s.csv"
    code, out, err = _run(capsys, "process", str(rec), "--report", str(report), "--csv", str(table))
    assert code == 0, err
    r = json.loads(report.read_text())
    assert r["schema"] == "shimmerlive.report/1"
    assert r["source"]["format"] == "mcap"
    (dev,) = r["devices"]
    truth = json.loads(truth_path.read_text())
    # every true stride of the walk is found, give or take the first and last
    assert abs(len(dev["strides"]) - len(truth["strides"])) <= 2
    assert len(dev["walks"]) == len(truth["walks"])
    with table.open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(dev["strides"])
    assert {"device", "walk", "label", "length_m"} <= set(rows[0])
    assert "walk" in out  # the per-walk table


@pytest.mark.parametrize("preset", ["default", "thesis"])
def test_both_presets_run_from_the_cli(tmp_path, capsys, demo_recording, preset):
    rec, _ = demo_recording
    report = tmp_path / "r.json"
    code, _, err = _run(capsys, "process", str(rec), "--preset", preset, "--report", str(report))
    assert code == 0, err
    assert json.loads(report.read_text())["devices"][0]["strides"]


def test_the_report_says_what_a_unit_of_unknown_placement_was_analysed_as(tmp_path, capsys):
    """A CSV that does not say where it was worn is analysed as foot-mounted with a warning;
    the report said only ``placement: ""``."""
    from tests.paths import GAITMAP_CSV

    report = tmp_path / "r.json"
    code, _, err = _run(capsys, "process", str(GAITMAP_CSV), "--rate", "204.8",
                        "--report", str(report))  # fmt: skip
    assert code == 0 and "analysed as foot-mounted" in err
    devices = json.loads(report.read_text())["devices"]
    assert [(d["placement"], d["analysed_as"]) for d in devices] == [("", "foot")] * 2
    code, _, _ = _run(capsys, "process", str(GAITMAP_CSV), "--rate", "204.8", "--placement",
                      "ankle", "--report", str(report), "--overwrite")  # fmt: skip
    devices = json.loads(report.read_text())["devices"]
    assert code == 0 and [d["analysed_as"] for d in devices] == ["ankle"] * 2


def test_missing_input_is_exit_3_with_one_line(capsys, tmp_path):
    code, _, err = _run(capsys, "process", str(tmp_path / "nope.mcap"))
    assert code == 3
    assert len(err.strip().splitlines()) == 1
    assert "nope.mcap" in err and "Traceback" not in err


def test_garbage_input_is_exit_3(capsys, tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x00\x01garbage" * 100)
    code, _, err = _run(capsys, "process", str(bad))
    assert code == 3
    assert "bad.mcap" in err and "Traceback" not in err


def test_a_rerun_file_given_to_process_is_named_and_pointed_to_view(capsys, tmp_path):
    rrd = tmp_path / "walk.rrd"
    rrd.write_bytes(b"RRF2\x00\x29\x00\x00" + b"\x00" * 200)  # a Rerun stream header
    code, _, err = _run(capsys, "process", str(rrd))
    assert code == 3 and "is a Rerun recording" in err and "shimmerlive view" in err


def test_bad_settings_file_is_exit_3(capsys, tmp_path, demo_recording):
    rec, _ = demo_recording
    cfg = tmp_path / "c.toml"
    cfg.write_text('preset = "default"\nbogus = 1\n')
    code, _, err = _run(capsys, "process", str(rec), "--config", str(cfg))
    assert code == 3 and "bogus" in err


def test_unknown_setting_is_exit_3(capsys, tmp_path, demo_recording):
    rec, _ = demo_recording
    cfg = tmp_path / "c.toml"
    cfg.write_text("[settings]\nno_such_setting = 1\n")
    code, _, err = _run(capsys, "process", str(rec), "--config", str(cfg))
    assert code == 3 and "no_such_setting" in err and "c.toml" in err


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ('preset = "nosuch"\n', "unknown preset 'nosuch'"),
        ('[settings]\nzupt_sigma_mps = "x"\n', "'zupt_sigma_mps' must be a number"),
        # windows of absurd lengths ran out of memory (572 GiB) or for minutes
        ("[settings]\nshoe_window_s = 1e9\n", "settings too long: shoe_window_s (at most 60 s)"),
        ("[settings]\nshoe_adapt_window_s = 1e7\n", "shoe_adapt_window_s (at most 60 s)"),
        (
            'preset = "thesis"\n[settings]\nvariance_half_window_samples = 100000000\n',
            "'variance_half_window_samples' must be within 1..5120 (samples)",
        ),
    ],
)
def test_a_bad_value_in_a_settings_file_names_the_file(
    capsys, tmp_path, demo_recording, text, words
):
    rec, _ = demo_recording
    cfg = tmp_path / "c.toml"
    cfg.write_text(text)
    report = tmp_path / "r.json"
    code, _, err = _run(capsys, "process", str(rec), "--config", str(cfg), "--report", str(report))
    assert code == 3 and f"{cfg}: " in err and words in err and "Traceback" not in err
    assert not report.exists()  # refused before any input is read


def test_several_inputs_need_name_placeholder(capsys, tmp_path, demo_recording):
    rec, _ = demo_recording
    code, _, err = _run(capsys, "process", str(rec), str(rec), "--report", str(tmp_path / "r.json"))
    assert code == 2 and "{name}" in err


def test_standard_output_as_an_output_file_gets_advice_that_works(capsys, tmp_path, demo_recording):
    rec, _ = demo_recording
    code, _, err = _run(capsys, "process", str(rec), "--report", "-")
    assert (
        code == 2 and "to a file, not to standard output; give a file name (e.g. out.json)" in err
    )
    assert "-.json" not in err


def test_an_unknown_placeholder_is_refused(capsys, tmp_path, demo_recording):
    """'{nam}.csv' was taken literally: a file named {nam}.csv, exit 0."""
    rec, _ = demo_recording
    code, _, err = _run(capsys, "process", str(rec), "--csv", str(tmp_path / "{nam}.csv"))
    assert code == 2 and "{nam} is not a placeholder; the only one is {name}" in err
    assert not list(tmp_path.iterdir())


def test_several_inputs_with_one_name_are_refused_before_any_is_read(
    capsys, tmp_path, demo_recording
):
    rec, _ = demo_recording
    (tmp_path / "sub").mkdir()
    twin = tmp_path / "sub" / rec.name
    twin.write_bytes(rec.read_bytes())
    out = str(tmp_path / "{name}.json")
    code, _, err = _run(capsys, "process", str(rec), str(twin), "--report", out)
    assert code == 2 and f"have the same name {rec.stem!r}" in err and "rename one" in err
    code, _, err = _run(capsys, "process", str(rec), str(rec), "--report", out)
    assert code == 2 and "is given twice" in err
    assert not list(tmp_path.glob("*.json"))
    # without outputs too (it was analysed twice, exit 0); two files of one name are fine there
    code, _, err = _run(capsys, "process", str(rec), str(rec), "--quiet")
    assert code == 2 and "is given twice" in err
    code, _, err = _run(capsys, "process", str(rec), str(twin), "--quiet")
    assert code == 0, err
    code, _, err = _run(capsys, "process", str(rec), "--report", str(tmp_path))
    assert code == 2 and "is a folder; give the name of a file in it" in err and ".json" in err


def test_bad_scenario_is_exit_3(capsys, tmp_path):
    sc = tmp_path / "s.toml"
    sc.write_text(
        "sample_rate_hz = 51.2\n[[segment]]\n"
        'kind = "walk"\ncadence_ppm = -5\npath = [["straight", 8]]\n'
    )
    code, _, err = _run(capsys, "simulate", "--scenario", str(sc), "-o", str(tmp_path / "x.mcap"))
    assert code == 3
    assert len(err.strip().splitlines()) == 1 and "cadence" in err


def test_demo_headless_writes_everything(tmp_path, capsys):
    out = tmp_path / "demo"
    code, _, err = _run(capsys, "demo", "--headless", "--out", str(out))
    assert code == 0, err
    for name in ("demo.mcap", "demo.rrd", "demo-report.json"):
        assert (out / name).stat().st_size > 0, name
    report = json.loads((out / "demo-report.json").read_text())
    assert report["devices"][0]["walks"]
    from tests.rrd_helpers import rows_per_entity, scalars

    rows = rows_per_entity(out / "demo.rrd")
    dev = report["devices"][0]["id"]
    assert len(scalars(out / "demo.rrd", f"/{dev}/imu/accel")) == report["devices"][0]["samples"]
    assert f"/map/{dev}/trajectory" in rows and "/map/truth" in rows


def test_process_draws_the_known_path_of_a_simulated_recording(tmp_path, capsys, demo_recording):
    """``process`` of a simulated recording had no way to show the path walked, which the live
    run of the same walk showed."""
    from tests.rrd_helpers import column, static_entities

    rec, truth = demo_recording
    out = tmp_path / "k.rrd"
    code, _, err = _run(capsys, "process", str(rec), "--known-path", str(truth), "--save", str(out))
    assert code == 0, err
    assert "/map/truth" in static_entities(out)
    (strips,) = [s for s in column(out, "/map/truth", "LineStrips2D:strips") if s]
    path = json.loads(truth.read_text())["walks"][0]["path_xy_m"]
    assert len(strips[0]) == len(path)
    # without --save the walks are still measured against it
    report = tmp_path / "k.json"
    code, _, err = _run(capsys, "process", str(rec), "--known-path", str(truth), "--report",
                        str(report))  # fmt: skip
    assert code == 0, err
    (walk,) = json.loads(report.read_text())["summary"]["walks"]
    assert walk["path_rms_m"] is not None and walk["path_end_error_m"] is not None
    # the recording keeps its known path; none leaves it off
    code, _, err = _run(capsys, "process", str(rec), "--known-path", "none", "--report",
                        str(report), "--overwrite")  # fmt: skip
    assert code == 0, err
    (walk,) = json.loads(report.read_text())["summary"]["walks"]
    assert walk["path_rms_m"] is None and walk["path_end_error_m"] is None
    bad = tmp_path / "bad.json"
    for text, words in [
        ('{"schema": "shimmerlive.report/1"}', "not a shimmerlive.truth/1 file"),
        ('{"schema": "shimmerlive.truth/1", "walks": [{"path_xy_m": [[0, "a"]]}]}',
         "walks[1].path_xy_m is not a list of [x, y] numbers"),
        ("[1, 2", "not a truth JSON"),
        # an integer too large for a float (an internal error: OverflowError)
        ('{"schema": "shimmerlive.truth/1", "walks": [{"path_xy_m": [[0, 1' + "9" * 400 + ']]}]}',
         "walks[1].path_xy_m is not a list of [x, y] numbers"),
        # finite but beyond any walk: the map's bounds and the path fit overflowed
        ('{"schema": "shimmerlive.truth/1", "walks": [{"path_xy_m": [[0, 1e308], [0, -1e308]]}]}',
         "walks[1].path_xy_m is not a list of [x, y] numbers within 100000 m"),
    ]:  # fmt: skip
        bad.write_text(text)
        code, _, err = _run(capsys, "process", str(rec), "--known-path", str(bad), "--save",
                            str(tmp_path / "b.rrd"))  # fmt: skip
        assert code == 3 and words in err and "simulate --truth" in err, err
        assert len(err.strip().splitlines()) == 1 and not (tmp_path / "b.rrd").exists()
    # a protocol's walks' paths are a known path too (a real session has no truth file)
    protocol = tmp_path / "demo-walk.toml"
    protocol.write_text(
        '[[step]]\nkind = "walk"\nlabel = "demo walk 100 ppm"\ntarget_ppm = 100\npath = '
        '[["straight", 8], ["turn", 90], ["straight", 8], ["turn", 180], ["straight", 8], '
        '["turn", -90], ["straight", 8]]\n'
    )
    out = tmp_path / "p.rrd"
    code, _, err = _run(capsys, "process", str(rec), "--known-path", str(protocol), "--save",
                        str(out))  # fmt: skip
    assert code == 0, err
    (from_protocol,) = [s for s in column(out, "/map/truth", "LineStrips2D:strips") if s]
    assert np.allclose(from_protocol[0], strips[0], atol=1e-6)
    # each walk's path carries its label (shown on hover: an out-and-back's walks overlap)
    (names,) = [n for n in column(out, "/map/truth", "LineStrips2D:labels") if n]
    assert list(names) == ["demo walk 100 ppm"]
    code, _, err = _run(capsys, "process", str(rec), "--known-path", "free", "--save",
                        str(tmp_path / "f.rrd"))  # fmt: skip
    assert code == 3 and "the protocol has no walk with a path" in err
    for given, words in [("thesiss", "no such file"), (str(tmp_path), "is a folder")]:
        code, _, err = _run(capsys, "process", str(rec), "--known-path", given, "--save",
                            str(tmp_path / "f.rrd"))  # fmt: skip
        assert code == 3 and f"--known-path {given}: {words}; give a truth JSON" in err, err
        assert "or a protocol whose walks have paths (thesis, or a protocol .toml file)" in err


def test_replay_through_the_live_threads_gives_the_process_report(tmp_path, capsys, demo_recording):
    rec, _ = demo_recording
    a, b = tmp_path / "replay.json", tmp_path / "process.json"
    code, _, err = _run(
        capsys, "replay", str(rec), "--speed", "max", "--headless", "--report", str(a),
        "--save", str(tmp_path / "r.rrd"), "--walks-csv", str(tmp_path / "rw.csv"),
    )  # fmt: skip
    assert code == 0, err
    assert _run(capsys, "process", str(rec), "--report", str(b),
                "--walks-csv", str(tmp_path / "pw.csv"))[0] == 0  # fmt: skip
    # the walk rows as process writes them (replay had no --walks-csv)
    assert (tmp_path / "rw.csv").read_text() == (tmp_path / "pw.csv").read_text()
    ra, rb = json.loads(a.read_text()), json.loads(b.read_text())
    assert ra["devices"] == rb["devices"] and ra["devices"][0]["strides"]
    assert (tmp_path / "r.rrd").stat().st_size > 0
    # --quiet as for process: no per-walk table
    code, out, _ = _run(capsys, "replay", str(rec), "--speed", "max", "--headless", "--quiet")
    assert code == 0 and " valid, " not in out
    code, out, _ = _run(capsys, "replay", str(rec), "--speed", "max", "--headless")
    assert code == 0 and "1 walk: 1 valid, 0 attention, 0 invalid" in out


def test_truth_path_that_is_a_folder_is_exit_2_before_simulating(capsys, tmp_path):
    code, _, err = _run(
        capsys, "simulate", "--scenario", "demo", "-o", str(tmp_path / "x.mcap"), "--truth",
        str(tmp_path),
    )  # fmt: skip
    assert code == 2 and "folder" in err and "Traceback" not in err
    assert not (tmp_path / "x.mcap").exists()


def test_simulate_to_a_name_that_is_not_mcap_is_exit_2(capsys, tmp_path):
    code, _, err = _run(capsys, "simulate", "--scenario", "demo", "-o", str(tmp_path / "a.csv"))
    assert code == 2 and "must end in .mcap" in err and "export" in err
    assert not (tmp_path / "a.csv").exists()


def test_recording_cut_before_any_data_is_exit_3(capsys, tmp_path, demo_recording):
    rec, _ = demo_recording
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(rec.read_bytes()[:2000])
    code, _, err = _run(capsys, "process", str(cut))
    assert code == 3 and "no samples" in err
    assert err.count("cut.mcap") == 2  # the warning and the error, each naming the file once


def test_warnings_read_as_the_command_s_own_lines_and_name_the_fix(tmp_path):
    from tests.paths import GAITMAP_DIR

    proc = subprocess.run(
        [sys.executable, "-m", "shimmerlive", "process", str(GAITMAP_DIR / "imu_sample.csv"),
         "--rate", "204.8", "--preset", "thesis", "--device", "left_sensor", "--quiet"],
        capture_output=True, text=True, timeout=120, cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.splitlines()
    assert any(
        line.startswith("shimmerlive: warning: left_sensor at 204.8 Hz: the thesis preset")
        and line.endswith("pass --resample 51.2 to analyse it as designed")
        for line in lines
    ), proc.stderr
    assert not [line for line in lines if line.startswith(("WARNING ", "INFO ", "ERROR "))]


def test_device_picks_one_unit_of_a_recording_and_an_unknown_one_is_named(capsys, tmp_path):
    from tests.paths import GAITMAP_DIR

    rec = tmp_path / "two.mcap"
    csv_in = str(GAITMAP_DIR / "imu_sample.csv")
    assert _run(capsys, "export", csv_in, "--rate", "204.8", "-o", str(rec))[0] == 0
    report = tmp_path / "r.json"
    code, _, err = _run(capsys, "process", str(rec), "--device", "left_sensor", "--quiet",
                        "--report", str(report))  # fmt: skip
    assert code == 0, err
    devices = json.loads(report.read_text())["devices"]
    assert [d["id"] for d in devices] == ["left_sensor"] and devices[0]["strides"]
    code, _, err = _run(capsys, "process", str(rec), "--device", "middle")
    assert code == 2 and "'middle' is not in the recording" in err and "left_sensor" in err
    # the same mistake on the CSV the recording was made from is the same kind of error
    code, _, err = _run(capsys, "process", csv_in, "--rate", "204.8", "--device", "middle")
    assert code == 2 and "--device middle is not one of the devices" in err and "left_sensor" in err


def test_every_input_is_there_before_the_first_is_analysed(capsys, tmp_path, demo_recording):
    rec, _ = demo_recording
    out = tmp_path / "{name}.json"
    code, _, err = _run(
        capsys, "process", str(rec), str(tmp_path / "nosuch.mcap"), "--report", str(out)
    )
    assert code == 3 and "nosuch.mcap: no such file" in err
    assert not list(tmp_path.glob("*.json"))  # the first input's report was not written
    code, _, err = _run(capsys, "process", str(rec), "--resample", "0.001")
    assert code == 2 and "below 5 Hz" in err


@pytest.mark.parametrize(
    ("argv", "needs"),
    [
        (["live", "--simulate", "demo", "--record", "{d}/new.rrd"], "--record writes an MCAP"),
        (["live", "--simulate", "demo", "--save", "{d}/x.mcap"], "--save writes a Rerun"),
        (["process", "{rec}", "--save", "{d}/zz.json"], "its name must end in .rrd"),
        (["process", "{rec}", "--report", "{d}/zz.rrd"], "its name must end in .json"),
        (["process", "{rec}", "--csv", "{d}/zz.json"], "its name must end in .csv"),
        (["replay", "{rec}", "--report", "{d}/r.txt", "--headless"], "end in .json"),
    ],
)
def test_an_output_named_for_another_kind_of_file_is_exit_2(
    capsys, tmp_path, demo_recording, argv, needs
):
    rec, _ = demo_recording
    args = [a.format(d=tmp_path, rec=rec) for a in argv]
    code, _, err = _run(capsys, *args)
    assert code == 2 and needs in err
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_an_output_that_is_a_device_pipe_or_link_is_refused_and_left_alone(
    capsys, tmp_path, demo_recording
):
    rec, _ = demo_recording
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    link = tmp_path / "link.json"
    link.symlink_to(os.devnull)
    for out, why in ((fifo, "is not a regular file"), (link, "is a symbolic link")):
        code, _, err = _run(capsys, "process", str(rec), "--report", str(out), "--overwrite")
        assert code == 2 and why in err
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and os.readlink(link) == os.devnull
    # a device whose name has no extension is named as a device (it was told to "end in .csv
    # (e.g. /dev/full.csv)")
    code, _, err = _run(capsys, "process", str(rec), "--csv", "/dev/full", "--overwrite")
    assert code == 2 and "/dev/full: is not a regular file" in err and ".csv" not in err


def test_a_rate_a_shimmer3_cannot_sample_at_is_exit_2_everywhere(capsys, tmp_path):
    for argv in (
        ["live", "--simulate", "demo", "--rate", "-1", "--headless"],
        ["live", "--simulate", "demo", "--rate", "0.5", "--headless"],
        ["simulate", "--scenario", "demo", "-o", str(tmp_path / "x.mcap"), "--rate", "0"],
        ["emulate", "--scenario", "demo", "--rate", "100000"],
        ["live", "--simulate", "demo", "--rate", "40000", "--headless"],
    ):
        code, _, err = _run(capsys, *argv)
        assert code == 2 and "a Shimmer3 samples at more than 0.50001 Hz" in err, argv


def test_an_out_folder_that_cannot_be_made_is_exit_2(capsys, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = _run(capsys, "demo", "--headless", "--out", str(blocker / "sub"))
    assert code == 2 and "cannot create the folder" in err


def test_a_time_column_that_never_changes_is_exit_3(capsys, tmp_path):
    csv = tmp_path / "same.csv"
    csv.write_text("time_s,ax,ay,az,gx,gy,gz\n" + "0,0,0,9.81,0,0,0\n" * 200)
    code, _, err = _run(capsys, "process", str(csv))
    assert code == 3 and "every row has the same time_s" in err


def test_a_preset_given_over_the_settings_file_s_says_so(capsys, caplog, tmp_path, demo_recording):
    rec, _ = demo_recording
    cfg = tmp_path / "s.toml"
    cfg.write_text('preset = "thesis"\n')
    code, _, _ = _run(capsys, "process", str(rec), "--config", str(cfg), "--preset", "default")
    assert code == 0 and "--preset default overrides preset = 'thesis'" in caplog.text


def test_process_writes_the_per_walk_table_as_live_does(capsys, tmp_path, demo_recording):
    rec, _ = demo_recording
    walks = tmp_path / "w.csv"
    code, _, _ = _run(capsys, "process", str(rec), "--walks-csv", str(walks), "--quiet")
    assert code == 0
    with walks.open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 1 and rows[0]["verdict"] == "valid" and rows[0]["target_ppm"] == "100.0"
    code, _, err = _run(capsys, "process", str(rec), str(rec.with_name("x.mcap")), "--walks-csv",
                        str(walks))  # fmt: skip
    assert code == 2 and "--walks-csv with several inputs needs '{name}'" in err


def test_the_terminal_status_line_is_not_repeated_while_nothing_changes():
    """During a reconnection no data comes: the same status line every 5 s said nothing new."""
    import io

    from shimmerlive.commands._terminal import TerminalStatus
    from shimmerlive.pipeline.run import Status

    out = io.StringIO()
    term = TerminalStatus(out, every_s=0.0)
    status = Status()
    status.samples["right"] = 100
    term.tick(status)
    term.tick(status)
    status.samples["right"] = 151
    term.tick(status)
    lines = out.getvalue().splitlines()
    assert len(lines) == 2 and "100 samples" in lines[0] and "151 samples" in lines[1]


def test_two_units_on_one_side_are_said_at_the_start():
    """``--port Left=… --port left=…``: both units on the left, no both-feet figures, and
    nothing said of it."""
    import io
    import types

    from shimmerlive.commands._terminal import TerminalStatus
    from shimmerlive.records import DeviceInfo

    units = [DeviceInfo("Left", side="left"), DeviceInfo("left", side="left")]
    out = io.StringIO()
    TerminalStatus(out).started(types.SimpleNamespace(devices=units, sources=[]))  # type: ignore[arg-type]
    assert "warning: Left, left are all on the left: the both-feet figures" in out.getvalue()
    out = io.StringIO()
    pair = [DeviceInfo("left", side="left"), DeviceInfo("right", side="right")]
    TerminalStatus(out).started(types.SimpleNamespace(devices=pair, sources=[]))  # type: ignore[arg-type]
    assert "warning" not in out.getvalue()


def test_an_output_that_fails_is_said_when_it_fails():
    """A full disk stopped the recording 16 s in; the status lines went on as before and the
    error came only when the run ended."""
    import io

    from shimmerlive.commands._terminal import TerminalStatus
    from shimmerlive.pipeline.run import Status

    out = io.StringIO()
    term = TerminalStatus(out, every_s=60.0)
    status = Status()
    term.tick(status)
    status.sink_errors.append("recording s.mcap failed: No space left on device")
    term.tick(status)
    term.tick(status)
    warned = [line for line in out.getvalue().splitlines() if "warning" in line]
    assert warned == [
        "shimmerlive: warning: recording s.mcap failed: No space left on device; "
        "the run goes on without it"
    ]


class _FullAfter:
    """A part file's file object that takes ``room`` bytes, then fails as a full disk."""

    def __init__(self, file, room: int) -> None:  # type: ignore[no-untyped-def]
        self._file, self._room = file, room

    @property
    def raw(self):  # type: ignore[no-untyped-def]
        return self  # a recording writes to the unbuffered file: through this one too

    def write(self, data):  # type: ignore[no-untyped-def]
        self._room -= len(data)
        if self._room < 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return getattr(self._file, "raw", self._file).write(data)

    def __getattr__(self, name):  # type: ignore[no-untyped-def]
        return getattr(self._file, name)


@pytest.mark.parametrize("what", ["export-csv", "export-mcap", "simulate"])
def test_a_full_disk_is_an_output_error_that_names_the_file(
    what, tmp_path, capsys, monkeypatch, demo_recording
):
    """export and simulate to a full disk exited 3 (bad input), one naming a file descriptor
    ("cannot write 3") and the other saying that what was written stays readable (none was)."""
    from shimmerlive import files

    opened = files.PendingFile.__init__

    def small_disk(self, *a, **kw):  # type: ignore[no-untyped-def]
        opened(self, *a, **kw)
        self.file = _FullAfter(self.file, 20_000)

    monkeypatch.setattr(files.PendingFile, "__init__", small_disk)
    rec, _ = demo_recording
    out = tmp_path / ("x.csv" if what == "export-csv" else "x.mcap")
    args = ["simulate", "--scenario", "demo", "-o", str(out)] if what == "simulate" else [
        "export", str(rec), "-o", str(out)]  # fmt: skip
    code, _, err = _run(capsys, *args)
    assert code == 5, err
    assert f"cannot write {out}: No space left on device" in err and "nothing was written" in err
    assert "free some disk space" in err and len(err.strip().splitlines()) == 1, err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("what", ["export-csv", "export-mcap", "simulate", "simulate-truth"])
def test_a_disk_that_fills_at_the_last_flush_leaves_no_part_file(
    what, tmp_path, capsys, monkeypatch, demo_recording
):
    """A full disk often shows only when the file is flushed: export and simulate then left
    their ``.part`` files (which the next run called "left unfinished by an earlier run"), and
    a truth JSON that could not be written was an internal error (exit 1)."""
    rec, _ = demo_recording
    fsync = os.fsync
    failing = ".json.part" if what == "simulate-truth" else ".part"

    def full_at_flush(fd: int) -> None:
        if os.readlink(f"/proc/self/fd/{fd}").endswith(failing):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        fsync(fd)

    monkeypatch.setattr(os, "fsync", full_at_flush)
    out = tmp_path / ("x.csv" if what == "export-csv" else "x.mcap")
    truth = tmp_path / "t.json"
    args = {
        "export-csv": ["export", str(rec), "-o", str(out)],
        "export-mcap": ["export", str(rec), "-o", str(out)],
        "simulate": ["simulate", "--scenario", "demo", "-o", str(out)],
        "simulate-truth": ["simulate", "--scenario", "demo", "-o", str(out), "--truth", str(truth)],
    }[what]
    code, _, err = _run(capsys, *args)
    assert code == 5, err
    named = truth if what == "simulate-truth" else out
    assert f"{named}: No space left on device" in err and "nothing was written to it" in err
    assert "free some disk space" in err and len(err.strip().splitlines()) == 1, err
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == (["x.mcap"] if what == "simulate-truth" else []), left  # the recording stays


def test_verbose_is_accepted_after_the_command_too():
    """`process FILE -v` was refused ("unrecognized arguments: -v")."""
    from shimmerlive.cli import _verbosity, build_parser

    parser = build_parser()
    assert _verbosity(parser.parse_args(["process", "x.csv", "-v"])) == 1
    assert _verbosity(parser.parse_args(["-vv", "process", "x.csv"])) == 2
    assert _verbosity(parser.parse_args(["-vv", "process", "x.csv", "-v"])) == 3  # added up
    assert _verbosity(parser.parse_args(["view", "x.rrd"])) == 0


def _foot_csv(path, side: str) -> str:
    """The demo scenario's walk on one ankle (``side``), as a plain CSV of one unit: time,
    wide-range acceleration (m/s²) and angular rate (deg/s), the two files on one time base."""
    import numpy as np

    from shimmerlive.sim import load_scenario, simulate
    from shimmerlive.sim.scenario import with_side

    res = simulate(with_side(load_scenario("demo"), side))
    t = np.asarray(res.t_s)
    acc = np.asarray(res.channels["accel_wr"], dtype=float)
    gyr = np.asarray(res.channels["gyro"], dtype=float)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", "acc_x", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z"])
        for row in zip(t, *acc.T, *gyr.T, strict=True):
            w.writerow([f"{x:.6f}" for x in row])
    return str(path)


def test_process_together_analyses_two_units_files_as_one_session(tmp_path, capsys):
    """Two single-unit files of one session (IPOL's ``_lf`` and ``_rf``): one run per file gave
    no both-feet figures; ``--together`` analyses them as one session."""
    left = _foot_csv(tmp_path / "walk_lf.csv", "left")
    right = _foot_csv(tmp_path / "walk_rf.csv", "right")
    common = ["--placement", "ankle", "--quiet"]
    assert main(["process", left, right, *common]) == 0
    assert "--together analyses them as one" in capsys.readouterr().err
    report = tmp_path / "{name}.json"
    assert main(["process", left, right, "--together", "--report", str(report), *common]) == 0
    r = json.loads((tmp_path / "walk_lf+walk_rf.json").read_text())
    assert [(d["id"], d["side"]) for d in r["devices"]] == [
        ("walk_lf", "left"),
        ("walk_rf", "right"),
    ]
    (pair,) = r["bilateral"]
    assert (pair["left_device"], pair["right_device"]) == ("walk_lf", "walk_rf")
    steps = pair["steps"]
    assert steps["reason"] is None, steps["reason"]
    assert steps["step_time_lr_s"] == pytest.approx(0.6, abs=0.03)  # 100 steps/min
    assert r["source"]["path"] == f"{left},{right}"
    # files that did not start together are said to be so (each starts at its first sample)
    lines = (tmp_path / "walk_rf.csv").read_text().splitlines()
    (tmp_path / "late_rf.csv").write_text("\n".join([lines[0], *lines[600:]]) + "\n")
    capsys.readouterr()
    assert main(["process", left, str(tmp_path / "late_rf.csv"), "--together", *common]) == 0
    assert "the inputs must have started together" in capsys.readouterr().err
    # the printed table's rows come in the walks CSV's order (it was by walk index, then
    # unit, and the CSV and the report's summary by start time)
    walks = tmp_path / "w.csv"
    capsys.readouterr()
    assert main(["process", left, right, "--together", "--walks-csv", str(walks),
                 "--placement", "ankle"]) == 0  # fmt: skip
    out = capsys.readouterr().out.splitlines()
    printed = [ln.split()[1] for ln in out if ln[:1].isdigit() and " walk_" in ln[:12]]
    with walks.open(newline="") as f:
        in_csv = [row["device"] for row in csv.DictReader(f)]
    assert printed == in_csv and len(in_csv) == 2
    # one foot analysed as a foot, the other as an ankle: their lengths come from two models
    # (a 5-7 % "asymmetry" of one symmetric walk, with no word); times still compare
    placed = []
    for name, where in ((left, "foot"), (right, "ankle")):
        lines = (tmp_path / os.path.basename(name)).read_text().splitlines()  # says where worn
        out = tmp_path / f"placed_{where}_{os.path.basename(name)}"
        out.write_text("\n".join([lines[0] + ",placement"] + [f"{ln},{where}" for ln in lines[1:]]))
        placed.append(str(out))
    mixed = tmp_path / "mixed.json"
    assert main(["process", *placed, "--together", "--report", str(mixed), "--quiet"]) == 0
    (pair,) = json.loads(mixed.read_text())["bilateral"]
    asym = pair["asymmetry"]
    assert asym["stride_length_si_percent"] is None and asym["stride_time_si_percent"] is not None
    assert "different placements (left foot, right ankle)" in asym["stride_length_reason"]
    # a file given twice, or one input only, is refused
    assert main(["process", left, left, "--together", *common]) == 2
    assert main(["process", left, "--together", *common]) == 2
    # two subjects' files (four: two left, two right) paired the last two and dropped the
    # others without a word
    other = _foot_csv(tmp_path / "other_lf.csv", "left")
    capsys.readouterr()
    assert main(["process", left, right, other, "--together", *common]) == 2
    assert "walk_lf, other_lf are all on the left" in capsys.readouterr().err


def test_one_bad_input_of_several_is_said_and_the_others_are_analysed(
    capsys, tmp_path, demo_recording
):
    rec, _ = demo_recording
    bad = tmp_path / "header_only.csv"
    bad.write_text("time,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n")
    later = tmp_path / "later.mcap"
    later.write_bytes(rec.read_bytes())
    code, _, err = _run(
        capsys, "process", str(rec), str(bad), str(later), "--report",
        str(tmp_path / "r-{name}.json"), "--quiet",
    )  # fmt: skip
    assert code == 3 and "Traceback" not in err
    # the input after the bad one is analysed too (it was skipped without a word)
    assert (tmp_path / "r-demo.json").exists() and (tmp_path / "r-later.json").exists()
    assert not (tmp_path / "r-header_only.json").exists()
    assert "header_only.csv: line 1: no numeric data rows" in err
    assert err.strip().endswith(f"1 of 3 inputs not analysed (the errors above): {bad}")
    # one input alone: its error, as before
    code, _, err = _run(capsys, "process", str(bad))
    assert code == 3 and err.startswith("shimmerlive: error: ") and "not analysed" not in err


def test_simulate_option_mistakes_are_usage_errors(capsys, tmp_path):
    out = str(tmp_path / "s.mcap")
    code, _, err = _run(capsys, "simulate", "--scenario", "demo", "--seed", "-1", "-o", out)
    assert code == 2 and "--seed -1: give a non-negative integer" in err  # was exit 3
    truth = str(tmp_path / "t.txt")  # it was written, JSON under a .txt name
    code, _, err = _run(capsys, "simulate", "--scenario", "demo", "-o", out, "--truth", truth)
    assert code == 2 and "--truth writes the truth JSON, so its name must end in .json" in err
    assert not list(tmp_path.iterdir())


def test_a_bug_is_one_line_and_a_print_into_any_file_like_works(capsys, monkeypatch):
    import contextlib
    import io

    from shimmerlive.commands import ports

    def broken(args):
        raise RuntimeError("some bug")

    monkeypatch.setattr(ports, "run", broken)
    code, _, err = _run(capsys, "ports")
    assert code == 1 and "Traceback" not in err
    assert err == (
        "shimmerlive: internal error: RuntimeError: some bug (a bug; run again with -v for "
        "the traceback and report it)\n"
    )

    class Sink(io.TextIOBase):  # a write that returns None, as many file-likes' do
        def __init__(self):
            self.text = ""

        def write(self, s):  # type: ignore[override]
            self.text += s

    def prints(args):
        print("a line")
        return 0

    monkeypatch.setattr(ports, "run", prints)
    sink = Sink()
    with contextlib.redirect_stdout(sink):
        assert main(["ports"]) == 0
    assert sink.text == "a line\n"


def test_the_report_always_has_its_notes_and_failed_outputs(capsys, tmp_path, demo_recording):
    rec, _ = demo_recording
    report = tmp_path / "r.json"
    code, _, _ = _run(capsys, "process", str(rec), "--report", str(report))
    r = json.loads(report.read_text())
    assert code == 0 and r["notes"] == [] and r["failed_outputs"] == []  # were left out


def test_the_progress_line_ends_with_the_count_before_the_last_lines(tmp_path, demo_recording):
    """On a terminal the progress line was left open: "…14336 samplesshimmerlive: wrote …",
    and redrawn after it with a stale count (0, or 14 336 of 16 601)."""
    import os
    import pty
    import re
    import subprocess
    import sys

    rec, _ = demo_recording
    leader, follower = pty.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "shimmerlive", "process", str(rec), "--report",
         str(tmp_path / "r.json")],
        stdout=subprocess.DEVNULL, stderr=follower, env=dict(os.environ, RUST_LOG="off"),
    )  # fmt: skip
    os.close(follower)
    chunks = []
    while True:
        try:
            data = os.read(leader, 4096)
        except OSError:  # the follower closed: the process ended
            break
        if not data:
            break
        chunks.append(data)
    assert proc.wait(60) == 0
    os.close(leader)
    text = b"".join(chunks).decode("utf-8", "replace").replace("\r\n", "\n")
    wrote = text.index("shimmerlive: wrote")
    assert text[wrote - 1] == "\n"  # on a line of its own
    assert "\r" not in text[wrote:]  # nothing redrawn after it
    last = re.findall(r"\((\d+)/(\d+) samples\)", text[:wrote])[-1]
    samples = json.loads((tmp_path / "r.json").read_text())["devices"][0]["samples"]
    assert int(last[0]) == int(last[1]) == samples


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs Linux's /proc")
def test_a_folder_no_file_can_be_made_in_is_refused_before_the_run(capsys, demo_recording):
    """The permission bits say yes to root everywhere: ``--report /proc/x.json`` analysed the
    whole input and then failed with exit 5. A file is now tried in the folder first."""
    rec, _ = demo_recording
    code, out, err = _run(capsys, "process", str(rec), "--report", "/proc/x.json")
    assert code == 2 and "folder /proc is not writable" in err
    assert "walk" not in out  # refused before anything ran


def test_the_progress_line_never_shows_more_done_than_its_total():
    """A resampled input's total is about right: 1946 of 1945 samples was shown."""
    import io

    from shimmerlive.commands._progress import Progress

    stream = io.StringIO()
    progress = Progress("processing x.csv", 1945, stream=stream, enabled=True)
    progress.close(1946)
    assert stream.getvalue().endswith("100% (1946/1946 samples)\n")
    stream = io.StringIO()
    Progress("processing x.csv", 1945, stream=stream, enabled=True).close(973)
    assert stream.getvalue().endswith(" 50% (973/1945 samples)\n")


def test_two_placements_for_process_are_refused(capsys):
    """`process x.csv --placement ankle --placement foot` took the last without a word."""
    from tests.paths import SAMPLE_RECORDING

    with pytest.raises(SystemExit) as exc:  # an argument error, as argparse's own
        main(["process", str(SAMPLE_RECORDING), "--placement", "ankle", "--placement", "foot"])
    assert exc.value.code == 2
    assert "--placement says ankle and foot: give one" in capsys.readouterr().err
    args = ["process", str(SAMPLE_RECORDING), "--placement", "ankle", "--placement", "ankle"]
    assert main([*args, "--quiet"]) == 0  # the same one twice is one


def test_a_resample_rate_beyond_any_sensor_is_a_usage_error(capsys):
    """`process REC --resample 1e6` made samples without a word until the memory ran out."""
    from tests.paths import SAMPLE_RECORDING

    assert main(["process", str(SAMPLE_RECORDING), "--resample", "1e6"]) == 2
    assert "above 10000 Hz resampling only makes samples" in capsys.readouterr().err
    assert main(["process", str(SAMPLE_RECORDING), "--resample", "2"]) == 2
    assert "below 5 Hz no stride is left to see" in capsys.readouterr().err


def test_a_ctrl_c_in_a_command_s_first_moments_is_exit_130_not_a_traceback(capsys, monkeypatch):
    """Ctrl-C while the pipeline's modules were imported (the first 0.3 s of `process` or
    `live`) printed a KeyboardInterrupt traceback and ended by the signal (exit -2)."""
    import types

    class Importing(types.ModuleType):
        def __getattr__(self, name):  # type: ignore[no-untyped-def]
            if name == "remove_empty_created_folders":
                return lambda: None
            raise KeyboardInterrupt  # the signal arrives while the module is imported

    monkeypatch.setitem(sys.modules, "shimmerlive.commands._run", Importing("_run"))
    assert main(["process", "x.mcap"]) == 130
    assert capsys.readouterr().err == "shimmerlive: interrupted\n"


def test_an_interrupt_handled_inside_code_run_from_a_string_leaves_the_exit_code(tmp_path):
    """CPython takes a KeyboardInterrupt that left ``exec(text)`` (as ``dataclasses`` runs
    while a module is imported) for unhandled, even once handled, and a ``python -m`` process
    ended by SIGINT after the command had returned 130 with its line."""
    (tmp_path / "quirk.py").write_text(
        "import sys\n"
        "from shimmerlive.cli import _forget_handled_interrupt\n"
        "try:\n"
        "    exec('raise KeyboardInterrupt')\n"
        "except KeyboardInterrupt:\n"
        "    pass\n"
        "if sys.argv[1] == 'forget':\n"
        "    _forget_handled_interrupt()\n"
        "raise SystemExit(130)\n"
    )
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), *sys.path]))
    codes = {
        how: subprocess.run(
            [sys.executable, "-m", "quirk", how], cwd=tmp_path, env=env, timeout=60
        ).returncode
        for how in ("keep", "forget")
    }
    assert codes == {"keep": -2, "forget": 130}  # the quirk, and what clears it


def test_rerun_s_own_log_is_off_for_the_command_and_on_for_its_viewer(monkeypatch, capsys):
    """The command's RUST_LOG=off (Rerun's ANSI-coloured lines before its own one) reaches no
    viewer it starts (whose log says why it could not open) and leaves the environment as it
    was; a user's own RUST_LOG is kept."""
    from shimmerlive.sinks.viewer import viewer_env

    seen = {}

    def command(args):  # type: ignore[no-untyped-def]
        seen["command"] = os.environ.get("RUST_LOG")
        seen["viewer"] = viewer_env().get("RUST_LOG")
        return 0

    from shimmerlive.commands import ports

    monkeypatch.setattr(ports, "run", command)  # `ports` runs the probe above
    monkeypatch.delenv("RUST_LOG", raising=False)
    assert main(["ports"]) == 0
    assert seen == {"command": "off", "viewer": None} and "RUST_LOG" not in os.environ
    monkeypatch.setenv("RUST_LOG", "info")
    assert main(["ports"]) == 0
    assert seen == {"command": "info", "viewer": "info"}


def test_a_known_path_no_walk_is_named_for_says_so(tmp_path, capsys):
    """``--known-path thesis`` on a file whose walks are under none of its labels (a CSV
    export keeps no labels: ``walk 1``) measured nothing against it, with no word. A note in
    the report and under the table says so, and what names a walk's path."""
    from tests.paths import SAMPLE_RECORDING

    csv_file = tmp_path / "demo.csv"
    assert _run(capsys, "export", str(SAMPLE_RECORDING), "-o", str(csv_file))[0] == 0
    report = tmp_path / "r.json"
    code, out, err = _run(capsys, "process", str(csv_file), "--known-path", "thesis",
                          "--report", str(report))  # fmt: skip
    assert code == 0, err
    (note,) = json.loads(report.read_text())["notes"]
    assert "no walk here is under one of those labels (walk 1)" in note
    assert "walk 70 ppm #1" in note and "no session labels" in note
    assert "note: the known path's walks are" in out
    # the recording itself: its walk under its recorded path's label, measured, no note
    code, _, err = _run(capsys, "process", str(SAMPLE_RECORDING), "--report", str(report),
                        "--overwrite")  # fmt: skip
    assert code == 0, err
    again = json.loads(report.read_text())
    assert again["notes"] == [] and again["summary"]["walks"][0]["path_rms_m"] is not None


def test_two_ports_with_one_label_are_named(capsys):
    """ "two --port options have the same label; give each LABEL=PORT" named neither."""
    code, _, err = _run(capsys, "live", "--port", "left=/dev/null", "--port", "left=/dev/zero")
    assert code == 2
    assert "--port left=/dev/null and --port left=/dev/zero: two units labelled left" in err
