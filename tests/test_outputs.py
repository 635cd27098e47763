"""No command destroys a file: an output that is an input or another output, or that already
exists, is refused with exit 2 before anything runs (unless --overwrite), and the files are left
exactly as they were."""

from __future__ import annotations

import hashlib

import pytest

from shimmerlive.cli import main


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    d = tmp_path_factory.mktemp("rec")
    rec = d / "in.mcap"
    assert main(["simulate", "--scenario", "demo", "--seed", "2", "-o", str(rec)]) == 0
    return rec


def _digest(folder):
    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.iterdir())
        if p.is_file()
    }


def _refused(capsys, argv, folder, *, why):
    before = _digest(folder)
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert why in err and len(err.strip().splitlines()) == 1, err
    assert _digest(folder) == before  # nothing created, nothing changed
    assert not list(folder.glob("*.part"))


LIVE = ["live", "--simulate", "demo", "--speed", "50", "--headless", "--duration", "2"]


@pytest.mark.parametrize(
    ("argv", "why"),
    [
        ([*LIVE, "--record", "{d}/s.mcap", "--report", "{d}/s.mcap"],
         "--record and --report both name"),
        (["process", "{rec}", "--report", "{rec}"], "is the input"),
        (["process", "{rec}", "--csv", "{d}/link-to-input"], "is the input"),
        (["replay", "{rec}", "--speed", "max", "--headless", "--save", "{rec}"], "is the input"),
        (["simulate", "--scenario", "demo", "-o", "{d}/t.mcap", "--truth", "{d}/t.mcap"],
         "-o and --truth both name"),
        (["export", "{rec}", "-o", "{d}/link-to-input.mcap"], "is the input"),
        (["process", "{rec}", "--report", "{d}/old.json"], "exists and is kept"),
        (["replay", "{rec}", "--speed", "max", "--headless", "--report", "{d}/old.json"], "exists"),
        (["export", "{rec}", "-o", "{d}/old.csv"], "exists and is kept"),
        (["simulate", "--scenario", "demo", "-o", "{d}/old.mcap"], "exists and is kept"),
        ([*LIVE, "--save", "{d}/old.rrd"], "exists and is kept"),
        ([*LIVE, "--report", "{d}/old.json"], "exists and is kept"),
        (["demo", "--headless", "--out", "{d}"], "exists and is kept"),
        (["process", "{rec}", "--save", "{d}/nowhere/x.rrd"], "does not exist"),
        (["process", "{rec}", "--report", "{d}/old.json", "--save", "{d}/old.rrd"],
         "old.json, {d}/old.rrd: exist and are kept"),
    ],
    ids=[
        "live-record-is-report", "process-report-is-input", "process-csv-symlink-to-input",
        "replay-save-is-input", "simulate-truth-is-output", "export-symlink-to-input",
        "process-existing", "replay-existing", "export-existing", "simulate-existing",
        "live-save-existing", "live-report-existing", "demo-existing", "missing-folder",
        "process-two-existing",
    ],
)  # fmt: skip
def test_an_output_that_would_destroy_data_is_refused(capsys, tmp_path, recording, argv, why):
    (tmp_path / "link-to-input").symlink_to(recording)
    (tmp_path / "link-to-input.mcap").symlink_to(recording)
    for name in ("old.json", "old.csv", "old.mcap", "old.rrd", "demo.mcap"):
        (tmp_path / name).write_text("an earlier run's file")
    args = [a.format(d=tmp_path, rec=recording) for a in argv]
    digest = hashlib.sha256(recording.read_bytes()).hexdigest()
    _refused(capsys, args, tmp_path, why=why.format(d=tmp_path))
    assert hashlib.sha256(recording.read_bytes()).hexdigest() == digest


def test_overwrite_replaces_an_existing_output_once_the_run_is_complete(
    capsys, tmp_path, recording
):
    old = tmp_path / "r.json"
    old.write_text("an earlier run's report")
    assert main(["process", str(recording), "--report", str(old), "--overwrite"]) == 0
    assert '"shimmerlive.report/1"' in old.read_text()


def test_an_input_without_samples_leaves_an_existing_output_untouched(capsys, tmp_path, recording):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(recording.read_bytes()[:2000])  # a recording cut before the first data
    save = tmp_path / "kept.rrd"
    save.write_bytes(b"an earlier analysis")
    code = main(["process", str(cut), "--save", str(save), "--overwrite"])
    assert code == 3 and "no samples" in capsys.readouterr().err
    assert save.read_bytes() == b"an earlier analysis"
    assert not list(tmp_path.glob("*.part"))


def test_export_of_a_recording_without_samples_is_exit_3_and_writes_nothing(
    capsys, tmp_path, recording
):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(recording.read_bytes()[:2000])
    code = main(["export", str(cut), "-o", str(tmp_path / "out.csv")])
    assert code == 3 and "no samples" in capsys.readouterr().err
    assert not (tmp_path / "out.csv").exists() and not list(tmp_path.glob("*.part"))


def test_a_second_writer_of_the_same_recording_is_refused_at_its_start(tmp_path):
    """Two runs started together on one --record file: the second is refused, the first's
    recording is complete."""
    import os
    import subprocess
    import sys
    import time

    from shimmerlive.sources.recording import read_recording

    rec = tmp_path / "s.mcap"
    live = ["live", "--simulate", "demo", "--speed", "1", "--headless", "--duration", "8"]
    args = [sys.executable, "-m", "shimmerlive", *live, "--record", str(rec)]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    first = subprocess.Popen(args, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, env=env)
    deadline = time.monotonic() + 30
    part = rec.with_name("s.mcap.part")
    while not part.exists() and time.monotonic() < deadline:
        time.sleep(0.02)
    second = subprocess.run(
        [*args, "--overwrite"], capture_output=True, text=True, env=env, timeout=60
    )
    first.communicate(timeout=60)
    assert first.returncode == 0
    assert second.returncode == 5 and "another shimmerlive run is writing it" in second.stderr
    assert read_recording(rec).complete


def test_what_a_killed_run_left_is_kept_when_a_new_run_writes_the_same_name(tmp_path, caplog):
    """A run killed with SIGKILL leaves NAME.part, often the only copy of its recording: the
    next run on NAME moves it aside (NAME.unfinished-N.part) instead of truncating it."""
    import subprocess
    import sys
    import time

    from shimmerlive.sources.recording import read_recording

    rec = tmp_path / "k.mcap"
    argv = ["live", "--simulate", "demo", "--speed", "5", "--headless", "--record", str(rec)]
    killed = subprocess.Popen(
        [sys.executable, "-m", "shimmerlive", *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    part = tmp_path / "k.mcap.part"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not part.exists() or part.stat().st_size < 50_000):
        time.sleep(0.05)
    killed.kill()
    killed.wait(timeout=30)
    left = part.read_bytes()
    assert len(left) >= 50_000
    samples = sum(len(b) for b in read_recording(part).samples.get("right", []))
    assert samples > 0
    assert main([*argv, "--duration", "2"]) == 0
    kept = tmp_path / "k.mcap.unfinished-1.part"
    assert kept.read_bytes() == left  # byte for byte, still readable
    assert sum(len(b) for b in read_recording(kept).samples.get("right", [])) == samples
    assert read_recording(rec).complete and not part.exists()
    assert "it is kept as" in caplog.text and "k.mcap.unfinished-1.part" in caplog.text
    assert "shimmerlive process" in caplog.text  # a recording: say how to use it
    # the killed run's lock went with it: reading the kept file says it was not closed (or,
    # when the kill cut a record, where it ends), not that a run is still writing it
    recording = read_recording(kept)
    assert any("was not closed" in w or "ends mid-" in w for w in recording.warnings)
    assert not any("still writing" in w for w in recording.warnings)


def test_a_partial_file_says_whether_a_run_is_still_writing_it(tmp_path, caplog):
    """``NAME.part`` while its run is on is not a crash's leftover: its lock says so. What a
    killed run left that is not a recording is described as incomplete, not as processable."""
    from shimmerlive.files import PendingFile, being_written

    pending = PendingFile(tmp_path / "live.rrd")
    pending.file.write(b"x" * 10)
    assert being_written(pending.temp)
    pending.commit()
    assert not being_written(tmp_path / "live.rrd")
    (tmp_path / "crash.rrd.part").write_bytes(b"y" * 10)  # as a SIGKILL leaves it
    PendingFile(tmp_path / "crash.rrd").discard()
    assert "crash.rrd.unfinished-1.part" in caplog.text and "incomplete" in caplog.text
    assert "processed as it is" not in caplog.text


def test_names_typed_in_the_panel_get_the_extension_check_too(tmp_path):
    """The panel checks the names typed in it through the run's options, not the command line:
    the same refusal of a recording named .rrd."""
    from shimmerlive.compose import RunOptions
    from shimmerlive.errors import UsageError

    with pytest.raises(UsageError, match=r"--record .*must end in \.mcap"):
        RunOptions(simulate="demo", record_path=str(tmp_path / "s.rrd")).check_outputs()
    RunOptions(simulate="demo", record_path=str(tmp_path / "s.MCAP")).check_outputs()


def test_a_file_written_whole_or_not_at_all_leaves_no_part_when_its_flush_fails(
    tmp_path, monkeypatch
):
    """A full disk often shows only at the flush before the rename: the walks CSV then left its
    .part behind (the report and the stride table did not, failing at the write)."""
    import errno
    import os

    from shimmerlive.cockpit.verdict import write_walks_csv
    from shimmerlive.errors import OutputError

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    out = tmp_path / "w.csv"
    with pytest.raises(OutputError, match="No space left on device"):
        write_walks_csv(out, [])
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.parametrize(("how", "code"), [("interrupted", 130), ("terminated", 143)])
def test_a_signal_while_an_input_is_read_says_what_was_and_was_not_analysed(
    tmp_path, monkeypatch, capsys, how, code
):
    """Ctrl-C while `process` read a large CSV said only "interrupted; files closed" (a SIGTERM
    ended it without a word), and the inputs never started were not named."""
    import os
    import signal

    from shimmerlive.sources import detect
    from tests.paths import SAMPLE_RECORDING

    real = detect.open_source
    calls = []

    def open_source(path, options):
        calls.append(path)
        if len(calls) == 2:  # the second input: the signal arrives while it is read
            if how == "interrupted":
                raise KeyboardInterrupt
            os.kill(os.getpid(), signal.SIGTERM)
        return real(path, options)

    monkeypatch.setattr(detect, "open_source", open_source)
    a, b, c = (tmp_path / f"{k}.mcap" for k in "abc")
    for p in (a, b, c):
        p.write_bytes(SAMPLE_RECORDING.read_bytes())
    out = str(tmp_path / "{name}.json")
    assert main(["process", str(a), str(b), str(c), "--report", out, "--quiet"]) == code
    err = capsys.readouterr().err
    assert f"{how} while reading {b}: it was not analysed" in err
    assert f"analysed and written: {a}" in err and f"not started: {c}" in err
    assert (tmp_path / "a.json").exists() and not (tmp_path / "b.json").exists()


def test_a_placement_that_overrides_the_recorded_one_is_warned_about(tmp_path, capsys):
    """`process rec.mcap --placement foot` silently analysed an ankle recording as a foot
    (strides 1.24 -> 1.16 m)."""
    from tests.paths import SAMPLE_RECORDING

    assert main(["process", str(SAMPLE_RECORDING), "--placement", "foot", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "--placement foot overrides the placement the file records for right (ankle)" in err
    assert main(["process", str(SAMPLE_RECORDING), "--placement", "ankle", "--quiet"]) == 0
    assert "overrides" not in capsys.readouterr().err


def test_the_analysis_own_outputs_given_as_inputs_are_named(tmp_path, capsys):
    """A report or truth JSON read as a generic CSV said "line 65: no numeric data rows", the
    per-walk CSV "name them with --csv-acc"."""
    from tests.paths import SAMPLE_RECORDING

    outs = {k: tmp_path / n for k, n in (("report", "r.json"), ("csv", "s.csv"),
                                          ("walks-csv", "w.csv"))}  # fmt: skip
    args = [a for k, p in outs.items() for a in (f"--{k}", str(p))]
    assert main(["process", str(SAMPLE_RECORDING), *args, "--quiet"]) == 0
    capsys.readouterr()
    for path, words in (
        (outs["report"], "is a JSON file (a report or a simulation's truth?), not sensor data"),
        (outs["csv"], "is the stride CSV (--csv) the analysis wrote, an output"),
        (outs["walks-csv"], "is the per-walk CSV (--walks-csv) the analysis wrote, an output"),
    ):
        assert main(["process", str(path)]) == 3
        err = capsys.readouterr().err
        assert words in err and len(err.strip().splitlines()) == 1


def test_a_sigterm_inside_the_recording_reader_is_not_taken_for_a_bad_record(
    tmp_path, monkeypatch, capsys
):
    """The handler's exception, raised wherever the reader was, met its `except Exception` for
    corrupt records: the record was skipped with a warning and the run went on to exit 0."""
    import os
    import signal

    import shimmerlive.sources.recording as recmod
    from tests.paths import SAMPLE_RECORDING

    real = recmod._Reader.chunk
    seen = [0]

    def chunk(self, c):
        seen[0] += 1
        if seen[0] == 2:
            os.kill(os.getpid(), signal.SIGTERM)
        return real(self, c)

    monkeypatch.setattr(recmod._Reader, "chunk", chunk)
    report = tmp_path / "r.json"
    assert main(["process", str(SAMPLE_RECORDING), "--report", str(report), "--quiet"]) == 143
    err = capsys.readouterr().err
    assert f"terminated while reading {SAMPLE_RECORDING}" in err and "corrupt" not in err
    assert not report.exists()
