"""``shimmerlive export FILE --format bids-motion -o DIR``: the BIDS-motion dataset of any input,
checked by the BIDS project's validator and, independently, against the specification's own
rules (bids-specification ``src/modality-specific-files/motion.md`` and its schema rules
``tabular_data/motion.yaml``, ``files/raw/motion.yaml``, ``sidecars/motion.yaml``); the samples,
the gait events and the output checks."""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest

from shimmerlive.cli import main
from shimmerlive.records import DeviceInfo, Label, SampleBlock
from shimmerlive.sinks.base import RunContext, RunEnd
from shimmerlive.sinks.bids import (
    GAUSS_TO_MICROTESLA,
    BidsMotionSink,
    PendingFolder,
    tracked_point,
    tracksys_labels,
)
from shimmerlive.sources.base import InputOptions
from shimmerlive.sources.detect import open_source
from tests import _sd_fixtures as fx
from tests.paths import GAITMAP_CSV, GAITMAP_DIR, SAMPLE_RECORDING
from tests.test_inputs_consensys import IMU, UNITS, _consensys

DEMO = SAMPLE_RECORDING
GAITMAP = GAITMAP_CSV
GAITMAP_EVENTS = GAITMAP_DIR / "stride_events_sample.csv"
needs_gaitmap = pytest.mark.skipif(not GAITMAP.exists(), reason="gaitmap example data not present")


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _export(capsys, src, out, *extra):
    code, stdout, err = _run(capsys, "export", src, "--format", "bids-motion", "-o", out, *extra)
    assert code == 0, err
    return stdout, err


def _tsv(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f, delimiter="\t"))


def _motion(path: Path) -> np.ndarray:
    rows = [ln.split("\t") for ln in path.read_text(encoding="utf-8").splitlines()]
    return np.array([[np.nan if v == "n/a" else float(v) for v in r] for r in rows])


def _sd(tmp_path) -> Path:
    p = tmp_path / "000"
    p.write_bytes(fx.sd_file())
    return p


def _consensys_two_devices(tmp_path) -> Path:
    """Two units in one Consensys export, one with an empty IMU value."""
    rows_a = [[t, *(float(i + k) for i in range(12))] for k, t in enumerate((0, 10, 20, 30))]
    rows_a[1][1] = "NaN"
    a = _consensys("Shimmer_952D", rows_a, channels=["Timestamp", *IMU], units=["ms", *UNITS])
    b = _consensys("Shimmer_E2A0", rows_a, channels=["Timestamp", *IMU], units=["ms", *UNITS])
    la, lb = a.split("\r\n"), b.split("\r\n")
    text = "\r\n".join([la[0]] + [x + y for x, y in zip(la[1:-1], lb[1:-1], strict=True)]) + "\r\n"
    p = tmp_path / "two.csv"
    p.write_text(text, encoding="utf-8", newline="")
    return p


# -- the specification's rules, checked without the validator -------------------------------

ENTITY = r"[0-9A-Za-z]+"
MOTION_NAME = re.compile(
    rf"^(sub-{ENTITY})(?:_(ses-{ENTITY}))?_task-({ENTITY})_tracksys-({ENTITY})_motion\.tsv$"
)
CHANNEL_TYPES = {"ACCEL", "ANGACCEL", "GYRO", "JNTANG", "LATENCY", "MAGN", "MISC", "ORNT", "POS",
                 "VEL"}  # fmt: skip
AXIAL_TYPES = {"ACCEL", "ANGACCEL", "GYRO", "MAGN", "POS", "VEL"}  # "component MUST be x, y or z"
COMPONENTS = {"x", "y", "z", "quat_x", "quat_y", "quat_z", "quat_w", "n/a"}
NUMBER = re.compile(r"^-?\d+(\.\d+)?([eE][-+]?\d+)?$")
LATENCY = re.compile(r"^\d+(\.\d{1,6})?$")  # "MUST be in form of s[.000000]"


def check_against_spec(root: Path) -> list[Path]:
    """Assert the rules of BIDS-motion on the dataset at ``root``; the motion files found."""
    desc = json.loads((root / "dataset_description.json").read_text(encoding="utf-8"))
    assert desc["Name"] and desc["BIDSVersion"]  # REQUIRED keys
    participants = _tsv(root / "participants.tsv")
    assert participants and next(iter(participants[0])) == "participant_id"
    motions = sorted(root.rglob("*_motion.tsv"))
    assert motions, "no *_motion.tsv"
    for motion in motions:
        m = MOTION_NAME.match(motion.name)
        assert m, motion.name
        sub, ses, task, _ = m.groups()
        expected_dir = root / sub / ses / "motion" if ses else root / sub / "motion"
        assert motion.parent == expected_dir
        assert {"participant_id": sub} in [
            {"participant_id": r["participant_id"]} for r in participants
        ]
        stem = motion.name[: -len("_motion.tsv")]
        # channels.tsv: REQUIRED, its first columns in this order, one row per motion column
        channels = _tsv(motion.with_name(f"{stem}_channels.tsv"))
        header = motion.with_name(f"{stem}_channels.tsv").read_text(encoding="utf-8").split("\n")[0]
        assert header.split("\t")[:5] == ["name", "component", "type", "tracked_point", "units"]
        for ch in channels:
            assert ch["type"] in CHANNEL_TYPES, ch  # the restricted list, upper-case
            assert ch["component"] in COMPONENTS, ch
            if ch["type"] in AXIAL_TYPES:
                assert ch["component"] in ("x", "y", "z"), ch
            assert ch["name"] and ch["units"] and ch["tracked_point"], ch
        assert len({ch["name"] for ch in channels}) == len(channels)
        # motion.tsv: no header row, one column per channel, numbers or n/a
        lines = motion.read_text(encoding="utf-8").splitlines()
        assert lines
        for line in lines:
            cells = line.split("\t")
            assert len(cells) == len(channels), line
            assert all(c == "n/a" or NUMBER.match(c) for c in cells), line
        for i, ch in enumerate(channels):
            if ch["type"] == "LATENCY":
                col = [ln.split("\t")[i] for ln in lines]
                assert all(LATENCY.match(c) for c in col)
                assert np.all(np.diff([float(c) for c in col]) >= 0)
                assert ch["units"] == "s"
        # motion.json: REQUIRED keys; the channel counts say what channels.tsv says
        side = json.loads(motion.with_name(f"{stem}_motion.json").read_text(encoding="utf-8"))
        assert isinstance(side["SamplingFrequency"], int | float) and side["SamplingFrequency"] > 0
        assert side["TaskName"] == task
        assert side["MotionChannelCount"] == len(channels)
        for kind in CHANNEL_TYPES:  # (BIDS 1.11.1 spells them all TYPEChannelCount)
            assert side.get(f"{kind}ChannelCount", 0) == sum(c["type"] == kind for c in channels)
        assert "MiscChannelCount" not in side  # the next version's spelling: one key, not two
        # events.tsv: onset and duration first, numbers (or n/a), every other column described
        events_path = motion.with_name(f"{stem}_events.tsv")
        ev_header = events_path.read_text(encoding="utf-8").split("\n")[0].split("\t")
        assert ev_header[:2] == ["onset", "duration"]
        described = json.loads(motion.with_name(f"{stem}_events.json").read_text(encoding="utf-8"))
        assert set(ev_header) <= set(described)
        for ev in _tsv(events_path):
            assert NUMBER.match(ev["onset"]) or ev["onset"] == "n/a", ev
            assert ev["duration"] == "n/a" or float(ev["duration"]) >= 0, ev
    return motions


def _validator() -> str | None:
    exe = Path(sys.executable).with_name("bids-validator-deno")
    return str(exe) if exe.exists() else shutil.which("bids-validator-deno")


def validate(root: Path) -> list[dict]:
    """The BIDS validator's issues on ``root`` (skips when it cannot run here)."""
    exe = _validator()
    if exe is None:
        pytest.skip("bids-validator-deno is not installed (pip install -e '.[dev]')")
    try:
        proc = subprocess.run(
            [exe, "--format", "json", "--max-rows", "-1", "--no-color", str(root)],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
    except OSError as exc:
        pytest.skip(f"bids-validator-deno cannot run here: {exc}")
    try:
        result = json.loads(proc.stdout)
    except json.JSONDecodeError:
        pytest.skip(
            f"bids-validator-deno gave no report (exit {proc.returncode}): {proc.stderr[-300:]}"
        )
    return result["issues"]["issues"]


def _errors(issues: list[dict]) -> list[str]:
    return [f"{i['code']} {i.get('subCode', '')} {i.get('location', '')}" for i in issues
            if i["severity"] == "error"]  # fmt: skip


# -- every input the project reads ----------------------------------------------------------


def test_recording_passes_the_validator_and_the_spec(tmp_path, capsys):
    out = tmp_path / "ds"
    stdout, _ = _export(capsys, DEMO, out)
    assert "right: 2839 samples" in stdout
    issues = validate(out)
    assert _errors(issues) == []
    # every channel count the validator recommends is there
    assert not [i for i in issues if i["code"] == "SIDECAR_KEY_RECOMMENDED"
                and i.get("subCode", "").endswith("ChannelCount")]  # fmt: skip
    [motion] = check_against_spec(out)
    assert motion.name == "sub-01_task-walk_tracksys-right_motion.tsv"
    channels = _tsv(motion.with_name("sub-01_task-walk_tracksys-right_channels.tsv"))
    units = {c["type"]: c["units"] for c in channels}
    assert units == {"LATENCY": "s", "ACCEL": "m/s^2", "GYRO": "deg/s", "MAGN": "uT", "MISC": "mV"}
    assert {c["tracked_point"] for c in channels if c["type"] != "LATENCY"} == {"RightAnkle"}
    sidecar = json.loads(
        motion.with_name("sub-01_task-walk_tracksys-right_motion.json").read_text()
    )
    assert sidecar["SamplingFrequency"] == 51.2
    assert sidecar["Manufacturer"] == "Shimmer"
    assert sidecar["ManufacturersModelName"] == "Shimmer3"
    assert "Shimmer_E2A0" in sidecar["TrackingSystemName"]
    assert (sidecar["ACCELChannelCount"], sidecar["GYROChannelCount"]) == (6, 3)
    [scan] = _tsv(out / "sub-01" / "sub-01_scans.tsv")
    assert scan["filename"] == f"motion/{motion.name}"
    # the first sample's host time by a line through every sample's host receive time
    blocks = [b for b in open_source(str(DEMO)).items() if isinstance(b, SampleBlock)]
    t = np.concatenate([b.t_s for b in blocks])
    host = np.concatenate([b.host_time_ns for b in blocks]) * 1e-9
    _, offset = np.polyfit(t - t[0], host - host[0], 1)
    start = datetime.fromtimestamp(host[0] + offset, tz=UTC)
    acq = datetime.strptime(scan["acq_time"], "%Y-%m-%dT%H:%M:%S.%fZ").replace(tzinfo=UTC)
    assert abs((acq - start).total_seconds()) < 2e-6
    assert abs(host[0] - acq.timestamp()) < 0.05  # within 50 ms of the first packet's arrival
    assert not (tmp_path / "ds.part").exists()


@needs_gaitmap
def test_generic_csv_two_units_with_session_pass(tmp_path, capsys):
    out = tmp_path / "gait"
    _export(capsys, GAITMAP, out, "--rate", "204.8", "--placement", "foot", "--subject", "sub-07",
            "--session", "2", "--task", "walk20m")  # fmt: skip
    assert _errors(validate(out)) == []
    motions = check_against_spec(out)
    assert [m.name for m in motions] == [
        "sub-07_ses-2_task-walk20m_tracksys-leftsensor_motion.tsv",
        "sub-07_ses-2_task-walk20m_tracksys-rightsensor_motion.tsv",
    ]
    points = {_tsv(m.with_name(m.name.replace("_motion.tsv", "_channels.tsv")))[1]["tracked_point"]
              for m in motions}  # fmt: skip
    assert points == {"LeftFoot", "RightFoot"}
    sidecar = json.loads(motions[0].with_name(motions[0].name[:-4] + ".json").read_text())
    assert sidecar["Manufacturer"] == "n/a"  # a generic CSV does not say which IMU it came from
    assert not list(out.rglob("*_scans.tsv"))  # nor when it started
    channels = sorted(out.rglob("*_channels.tsv"))
    assert len(channels) == 2 and "accelerometer (calibrated)" in channels[0].read_text()
    assert "Shimmer3" not in "".join(c.read_text() for c in channels)  # nor that it is one
    assert "magnetometer" not in (out / "README").read_text()  # it has none


def test_consensys_two_units_and_missing_values_pass(tmp_path, capsys):
    out = tmp_path / "c"
    _export(capsys, _consensys_two_devices(tmp_path), out)
    assert _errors(validate(out)) == []
    motions = check_against_spec(out)
    assert [m.name for m in motions] == [
        "sub-01_task-walk_tracksys-Shimmer952D_motion.tsv",
        "sub-01_task-walk_tracksys-ShimmerE2A0_motion.tsv",
    ]
    data = _motion(motions[0])
    assert data.shape == (4, 13)
    assert np.isnan(data[1, 1]) and np.isfinite(np.delete(data, 1, axis=1)).all()
    np.testing.assert_allclose(data[:, 0], [0.0, 0.01, 0.02, 0.03])
    # Mag columns: local flux (gauss) as uT
    np.testing.assert_allclose(data[:, 10:13], (np.arange(9, 12) + np.arange(4)[:, None]) * 100)


def test_sd_log_passes(tmp_path, capsys):
    out = tmp_path / "sd"
    _export(capsys, _sd(tmp_path), out)
    assert _errors(validate(out)) == []
    [motion] = check_against_spec(out)
    sidecar = json.loads(motion.with_name(motion.name[:-4] + ".json").read_text())
    assert sidecar["DeviceSerialNumber"] == "00:06:66:80:95:2D"
    assert sidecar["SoftwareVersions"].startswith("LogAndStream")


def test_the_spec_check_catches_what_it_is_for(tmp_path, capsys):
    """The independent check fails on a header row, a lower-case type and a column too many."""
    out = tmp_path / "ds"
    _export(capsys, _sd(tmp_path), out)
    [motion] = check_against_spec(out)
    channels = motion.with_name(motion.name.replace("_motion.tsv", "_channels.tsv"))
    good_motion, good_channels = motion.read_text(), channels.read_text()
    broken = [
        (motion, "\t".join(r["name"] for r in _tsv(channels)) + "\n" + good_motion),
        (channels, good_channels.replace("\tACCEL\t", "\taccel\t", 1)),
        (motion, good_motion.replace("\n", "\t0\n")),
    ]
    for path, text in broken:
        path.write_text(text)
        with pytest.raises(AssertionError):
            check_against_spec(out)
        motion.write_text(good_motion)
        channels.write_text(good_channels)


def test_the_validator_reports_a_broken_export(tmp_path, capsys):
    """The validator run is a real check: a motion file with a column too few is an error."""
    out = tmp_path / "ds"
    _export(capsys, _sd(tmp_path), out)
    [motion] = sorted(out.rglob("*_motion.tsv"))
    motion.write_text(
        "".join(ln.rsplit("\t", 1)[0] + "\n" for ln in motion.read_text().splitlines())
    )
    assert any("TSV_EQUAL_ROWS" in e for e in _errors(validate(out)))


# -- what is in the files -------------------------------------------------------------------


def test_samples_are_the_inputs_calibrated_samples(tmp_path, capsys):
    out = tmp_path / "ds"
    _export(capsys, DEMO, out)
    [motion] = sorted(out.rglob("*_motion.tsv"))
    data = _motion(motion)
    blocks = [b for b in open_source(str(DEMO)).items() if isinstance(b, SampleBlock)]
    t = np.concatenate([b.t_s for b in blocks])
    src = {k: np.concatenate([b.channels[k] for b in blocks]) for k in blocks[0].channels}
    assert data.shape == (len(t), 14)
    np.testing.assert_allclose(data[:, 0], t - t[0], atol=5e-7)
    np.testing.assert_allclose(data[:, 1:4], src["accel_ln"], rtol=1e-13)
    np.testing.assert_allclose(data[:, 4:7], src["accel_wr"], rtol=1e-13)
    np.testing.assert_allclose(data[:, 7:10], src["gyro"], rtol=1e-13)
    np.testing.assert_allclose(data[:, 10:13], src["mag"] * GAUSS_TO_MICROTESLA, rtol=1e-13)
    np.testing.assert_allclose(data[:, 13], src["battery"], rtol=1e-13)


def test_events_are_the_analysis_contacts_and_the_labels(tmp_path, capsys):
    out, report = tmp_path / "ds", tmp_path / "r.json"
    _export(capsys, DEMO, out)
    assert main(["process", str(DEMO), "--report", str(report), "--quiet"]) == 0
    strides = json.loads(report.read_text())["devices"][0]["strides"]
    [events_path] = sorted(out.rglob("*_events.tsv"))
    events = _tsv(events_path)
    onsets = [float(e["onset"]) for e in events]
    assert onsets == sorted(onsets)
    for kind, key in (("initial_contact", "initial_contact_s"),
                      ("terminal_contact", "terminal_contact_s")):  # fmt: skip
        got = [(int(e["stride"]), float(e["onset"])) for e in events if e["trial_type"] == kind]
        want = [(s["index"], s[key]) for s in strides if s[key] is not None]
        assert len(got) == len(want) > 20
        for (i, t), (j, u) in zip(got, want, strict=True):
            assert i == j and t == pytest.approx(u, abs=5e-7)  # first sample at t = 0
    motion = _motion(events_path.with_name(events_path.name.replace("_events", "_motion")))
    for e in events:
        if e["trial_type"] in ("initial_contact", "terminal_contact"):
            k = int(e["sample"])
            assert abs(motion[k, 0] - float(e["onset"])) <= 0.5 / 51.2 + 1e-6
    [label] = [e for e in events if e["trial_type"] == "label"]
    assert label["value"] == "demo walk 100 ppm"
    assert float(label["onset"]) == 10.0 and float(label["duration"]) == pytest.approx(35.442626)


@needs_gaitmap
def test_exported_contacts_match_motion_capture(tmp_path, capsys):
    """gaitmap's real walk: the events file's contacts against the motion-capture events
    (issue 12's targets at 204.8 Hz: mean bias <= 10 ms, MAE <= 15 ms)."""
    out = tmp_path / "gait"
    _export(capsys, GAITMAP, out, "--rate", "204.8", "--placement", "foot")
    with GAITMAP_EVENTS.open(encoding="utf-8") as f:
        ref = list(csv.DictReader(f))
    for side in ("left", "right"):
        [path] = out.rglob(f"*tracksys-{side}sensor_events.tsv")
        events = _tsv(path)
        for kind, col in (("initial_contact", "ic"), ("terminal_contact", "tc")):
            t = np.array([float(e["onset"]) for e in events if e["trial_type"] == kind])
            samples = np.array([int(e["sample"]) for e in events if e["trial_type"] == kind])
            assert np.all(np.abs(samples - t * 204.8) <= 0.5 + 1e-3)  # the nearest row
            truth = np.array([float(r[col]) for r in ref if r["foot"] == side]) / 204.8
            err = np.array([t[np.argmin(np.abs(t - x))] - x for x in truth]) * 1000.0
            assert abs(err.mean()) <= 10.0, (side, kind, err)
            assert np.abs(err).mean() <= 15.0, (side, kind, err)


def test_names_tracked_points_and_labels():
    devs = [DeviceInfo("Shimmer_952D"), DeviceInfo("Shimmer-952D"), DeviceInfo("__")]
    assert tracksys_labels(devs) == {
        "Shimmer_952D": "Shimmer952D",
        "Shimmer-952D": "Shimmer952D2",
        "__": "imu3",
    }
    assert tracked_point(DeviceInfo("a", placement="ankle", side="left")) == "LeftAnkle"
    assert tracked_point(DeviceInfo("right", placement="foot")) == "RightFoot"  # side from label
    assert tracked_point(DeviceInfo("Shimmer_952D")) == "Shimmer_952D"


# -- the output folder ------------------------------------------------------------------------


def test_existing_folder_is_kept_unless_overwrite_and_then_replaced(tmp_path, capsys):
    out = tmp_path / "ds"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    code, _, err = _run(capsys, "export", _sd(tmp_path), "--format", "bids-motion", "-o", out)
    assert code == 2 and "not empty" in err and "--overwrite" in err and "Traceback" not in err
    code, _, err = _run(capsys, "export", _sd(tmp_path), "--format", "bids-motion", "-o", out,
                        "--overwrite")  # fmt: skip
    assert code == 2 and "not a BIDS dataset" in err  # --overwrite never wipes any other folder
    assert (out / "notes.txt").read_text() == "mine"
    (out / "notes.txt").unlink()  # an empty folder is fine
    _export(capsys, _sd(tmp_path), out, "--task", "first")
    code, _, err = _run(capsys, "export", _sd(tmp_path), "--format", "bids-motion", "-o", out)
    assert code == 2 and "not empty" in err
    _export(capsys, _sd(tmp_path), out, "--task", "second", "--overwrite")
    names = sorted(p.name for p in out.rglob("*_motion.tsv"))
    assert names == ["sub-01_task-second_tracksys-Shimmer952D_motion.tsv"]  # the old one is gone
    assert sorted(p.name for p in tmp_path.iterdir()) == ["000", "ds"]  # nothing left beside it


@pytest.mark.parametrize(
    "where, message",
    [
        ("input_folder", "holds the input"),
        ("file", "is a file"),
        ("no_parent", "does not exist"),
        # a file's name for the dataset's folder: a folder named b1.csv was made
        ("file_name", "a BIDS-motion dataset is a folder, and this names a csv file"),
    ],
)
def test_refused_output_folders_are_exit_2(tmp_path, capsys, where, message):
    sd = _sd(tmp_path)
    (tmp_path / "notes.txt").write_text("mine")
    out = {
        "input_folder": tmp_path,
        "file": tmp_path / "notes.txt",
        "no_parent": tmp_path / "x" / "y",
        "file_name": tmp_path / "b1.csv",
    }[where]
    code, _, err = _run(capsys, "export", sd, "--format", "bids-motion", "-o", out, "--overwrite")
    assert code == 2 and message in err and "Traceback" not in err
    assert sd.read_bytes() == fx.sd_file() and (tmp_path / "notes.txt").read_text() == "mine"
    assert not (tmp_path / "b1.csv").exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--subject", "a_1"], "--subject 'a_1': a BIDS label holds only letters and digits"),
        (["--task", "walk fast"], "--task 'walk fast'"),
    ],
)
def test_bad_labels_are_exit_2(tmp_path, capsys, argv, message):
    out = tmp_path / "ds"
    code, _, err = _run(
        capsys, "export", _sd(tmp_path), "--format", "bids-motion", "-o", out, *argv
    )
    assert code == 2 and message in err
    assert not out.exists()


def test_bids_options_and_format_must_fit_the_output(tmp_path, capsys):
    sd = _sd(tmp_path)
    code, _, err = _run(capsys, "export", sd, "-o", tmp_path / "o.csv", "--subject", "02")
    assert code == 2 and "--subject is for --format bids-motion only" in err
    code, _, err = _run(capsys, "export", sd, "-o", tmp_path / "o.mcap", "--format", "csv")
    assert code == 2 and "does not end in .csv" in err
    code, _, err = _run(capsys, "export", sd, "-o", tmp_path / "dir")
    assert code == 2 and "--format bids-motion" in err
    assert _run(capsys, "export", sd, "-o", tmp_path / "o.csv", "--format", "csv")[0] == 0


def test_input_without_samples_is_exit_3_and_writes_nothing(tmp_path, capsys):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(DEMO.read_bytes()[:2000])
    out = tmp_path / "ds"
    code, _, err = _run(capsys, "export", cut, "--format", "bids-motion", "-o", out)
    assert code == 3 and "no samples" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.mcap"]


def test_a_failed_write_is_exit_5_and_keeps_the_earlier_export(tmp_path, capsys, monkeypatch):
    out = tmp_path / "ds"
    _export(capsys, _sd(tmp_path), out, "--task", "first")
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    from shimmerlive.sinks import bids

    def full_disk(path, text):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(bids, "_write_text", full_disk)
    code, _, err = _run(capsys, "export", _sd(tmp_path), "--format", "bids-motion", "-o", out,
                        "--overwrite")  # fmt: skip
    assert code == 5 and "No space left on device" in err and "Traceback" not in err
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before
    assert not (tmp_path / "ds.part").exists()


def test_a_folder_being_written_is_refused_and_a_stale_one_replaced(tmp_path, capsys):
    out = tmp_path / "ds"
    busy = PendingFolder(out)  # another export writing it now
    try:
        code, _, err = _run(capsys, "export", _sd(tmp_path), "--format", "bids-motion", "-o", out)
        assert code == 5 and "another shimmerlive export is writing it" in err
    finally:
        busy._unlock()  # as if that export were killed: its folder is left behind
    (Path(busy.temp) / "junk.tsv").write_text("half")
    _export(capsys, _sd(tmp_path), out)
    assert not (out / "junk.tsv").exists() and not Path(busy.temp).exists()


def test_a_run_that_did_not_reach_the_end_writes_nothing(tmp_path):
    """Ctrl-C or SIGTERM during an export: nothing under the name, the partial folder gone."""
    out = tmp_path / "ds"
    sink = BidsMotionSink(out)
    info = DeviceInfo("right", sample_rate_hz=100.0)
    sink.open(RunContext(devices=(info,), preset="default", settings={}, source_path="x",
                         source_format="mcap"))  # fmt: skip
    t = np.arange(100) / 100.0
    sink.log_samples(SampleBlock("right", t, np.arange(100), {"gyro": np.zeros((100, 3))}))
    sink.log_item(Label("walk", 0.2))
    sink.finish(RunEnd(stopped_by="interrupt", results=[], report={}))
    sink.close()
    assert not sink.committed
    assert sorted(tmp_path.iterdir()) == []


def test_generic_csv_options_reach_the_export(tmp_path, capsys):
    """Input options apply as for process: the gaitmap walk resampled to 51.2 Hz."""
    if not GAITMAP.exists():
        pytest.skip("gaitmap example data not present")
    out = tmp_path / "g"
    _export(capsys, GAITMAP, out, "--rate", "204.8", "--resample", "51.2", "--quiet")
    direct = [b for b in open_source(str(GAITMAP), InputOptions(rate_hz=204.8, resample_hz=51.2))
              .items() if isinstance(b, SampleBlock) and b.device == "right_sensor"]  # fmt: skip
    gyro = np.concatenate([b.channels["gyro"] for b in direct])
    [motion] = out.rglob("*tracksys-rightsensor_motion.tsv")
    data = _motion(motion)
    np.testing.assert_allclose(data[:, 4:7], gyro, rtol=1e-13, atol=1e-12)
    sidecar = json.loads(motion.with_name(motion.name[:-4] + ".json").read_text())
    assert sidecar["SamplingFrequency"] == 51.2
    assert os.path.getsize(motion) > 0


def test_subjects_and_sessions_are_added_to_one_dataset(tmp_path, capsys):
    """A lab's dataset grows one recording at a time: --add puts a new subject (or a new
    session of a subject exported with sessions) beside the ones there, and the whole still
    passes the validator. (Before, the only way was --overwrite, which removed sub-01.)"""
    out = tmp_path / "ds"
    _export(capsys, DEMO, out, "--subject", "01")
    _export(capsys, DEMO, out, "--subject", "02", "--session", "a", "--add")
    _export(capsys, DEMO, out, "--subject", "02", "--session", "b", "--add")
    assert [p["participant_id"] for p in _tsv(out / "participants.tsv")] == ["sub-01", "sub-02"]
    motions = {p.name for p in check_against_spec(out)}
    assert motions == {
        "sub-01_task-walk_tracksys-right_motion.tsv",
        "sub-02_ses-a_task-walk_tracksys-right_motion.tsv",
        "sub-02_ses-b_task-walk_tracksys-right_motion.tsv",
    }
    assert _errors(validate(out)) == []
    before = sorted(str(p.relative_to(out)) for p in out.rglob("*"))
    for extra, message in (
        (["--subject", "01", "--add"], "sub-01 is already in the dataset"),
        (["--subject", "01", "--session", "x", "--add"], "was exported without a session"),
        (["--subject", "03", "--add", "--overwrite"], "--add and --overwrite exclude"),
    ):
        code, _, err = _run(capsys, "export", DEMO, "--format", "bids-motion", "-o", out, *extra)
        assert code == 2 and message in err, err
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*")) == before  # untouched
    code, _, err = _run(capsys, "export", DEMO, "--format", "bids-motion", "-o",
                        tmp_path / "empty", "--add")  # fmt: skip
    assert code == 2 and "holds no BIDS dataset to add to" in err


def test_the_subject_is_the_recording_s_code_unless_given(tmp_path, capsys, monkeypatch):
    """Every export was ``sub-01`` though the recording names its subject (``live --subject
    S08``); ``--subject Anna`` was taken, where the panel and ``live`` refuse a name."""
    import shimmerlive.sources.detect as detect

    opened = detect.open_source

    def with_subject(path, options=None):
        source = opened(path, options)
        source.recording.metadata["subject"] = "S-08"
        return source

    monkeypatch.setattr(detect, "open_source", with_subject)
    assert main(["export", str(SAMPLE_RECORDING), "--format", "bids-motion", "-o",
                 str(tmp_path / "a")]) == 0  # fmt: skip
    assert [p.name for p in (tmp_path / "a").glob("sub-*")] == ["sub-S08"]
    assert main(["export", str(SAMPLE_RECORDING), "--format", "bids-motion", "-o",
                 str(tmp_path / "b"), "--subject", "07"]) == 0  # fmt: skip
    assert [p.name for p in (tmp_path / "b").glob("sub-*")] == ["sub-07"]
    capsys.readouterr()
    assert main(["export", str(SAMPLE_RECORDING), "--format", "bids-motion", "-o",
                 str(tmp_path / "c"), "--subject", "Anna"]) == 2  # fmt: skip
    assert "never the person's name" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


def test_an_export_says_the_recording_s_known_path_stays_behind(tmp_path, capsys):
    """The demo recording keeps its walk's path; BIDS-motion has no place for it, and the
    export dropped it with no word (the CSV export says its labels stay behind)."""
    assert main(["export", str(SAMPLE_RECORDING), "--format", "bids-motion", "-o",
                 str(tmp_path / "ds"), "--quiet"]) == 0  # fmt: skip
    assert "holds no known path" in capsys.readouterr().err
    assert main(["export", str(GAITMAP_CSV), "--rate", "204.8", "--format", "bids-motion",
                 "-o", str(tmp_path / "gm"), "--quiet"]) == 0  # fmt: skip
    assert "known path" not in capsys.readouterr().err  # a file without one: nothing to say
