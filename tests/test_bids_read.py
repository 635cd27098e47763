"""Reading a BIDS-motion recording (``process X_motion.tsv``): the project's own export read
back to the same strides and labels, a layout others use (no latency column, two tracked points
in one file, g and rad/s) read to the same strides as the same samples from a CSV, and bad
datasets named in one line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from shimmerlive.cli import main
from shimmerlive.errors import InputError
from shimmerlive.sources.detect import open_source
from tests.paths import GAITMAP_CSV, SAMPLE_RECORDING

G = 9.80665
needs_gaitmap = pytest.mark.skipif(not GAITMAP_CSV.exists(), reason="gaitmap data not present")


def _report(capsys, *argv) -> dict:
    out = Path(argv[-1])
    code = main([*map(str, argv[:-1]), "--report", str(out)])
    err = capsys.readouterr().err
    assert code == 0, err
    return json.loads(out.read_text())


def _strides(report: dict) -> dict[str, np.ndarray]:
    return {
        d["id"]: np.array([[s["start_s"], s["end_s"], s["length_m"]] for s in d["strides"]])
        for d in report["devices"]
    }


def test_the_export_reads_back_to_the_same_strides_and_labels(tmp_path, capsys):
    assert main(["export", str(SAMPLE_RECORDING), "--format", "bids-motion", "-o",
                 str(tmp_path / "ds")]) == 0  # fmt: skip
    (motion,) = (tmp_path / "ds").rglob("*_motion.tsv")
    source = open_source(str(motion))
    assert source.format == "bids-motion"
    a = _report(capsys, "process", SAMPLE_RECORDING, tmp_path / "a.json")
    b = _report(capsys, "process", motion, tmp_path / "b.json")
    (da,), (db,) = a["devices"], b["devices"]
    assert (db["id"], db["side"], db["placement"]) == (da["id"], da["side"], da["placement"])
    sa, sb = _strides(a)[da["id"]], _strides(b)[db["id"]]
    assert sa.shape == sb.shape and len(sa) > 20
    assert np.abs(sa - sb).max() < 1e-4  # the latency's 6 decimals: µs and µm
    assert [w["label"] for w in da["walks"]] == [w["label"] for w in db["walks"]]
    for key in ("target_ppm", "expected_distance_m", "verdict", "reasons"):
        assert b["summary"]["walks"][0][key] == a["summary"]["walks"][0][key], key
    assert a["summary"]["walks"][0]["expected_distance_m"] is not None  # was lost on the way


def test_a_hole_in_an_export_is_counted_at_the_rate_the_sidecar_declares(tmp_path):
    """A recording with a link gap, exported and read back: its samples missing were counted
    "at 51.2007 Hz" (the rate its latencies give) beside the SamplingFrequency of 51.2."""
    assert main(["export", str(SAMPLE_RECORDING), "--format", "bids-motion", "-o",
                 str(tmp_path / "ds")]) == 0  # fmt: skip
    (motion,) = (tmp_path / "ds").rglob("*_motion.tsv")
    rows = motion.read_text().splitlines(keepends=True)
    motion.write_text("".join(rows[:500] + rows[700:]))  # 200 rows, 3.9 s, cut out
    source = open_source(str(motion))
    (note,) = [w for w in source.warnings if "skips samples" in w]
    assert "200 samples missing at 51.2 Hz" in note, note
    assert source.devices[0].sample_rate_hz == 51.2


def test_a_dataset_folder_is_every_recording_under_it(tmp_path, capsys):
    """A BIDS dataset folder was refused as "a directory without SD data files"."""
    ds = tmp_path / "ds"
    for subject in ("01", "02"):
        more = ["--add"] if subject == "02" else []
        assert main(["export", str(SAMPLE_RECORDING), "--format", "bids-motion", "-o",
                     str(ds), "--subject", subject, *more]) == 0  # fmt: skip
    (ds / "derivatives").mkdir()  # BIDS keeps other things there: not read
    (ds / "derivatives" / "x_motion.tsv").write_text("not a recording\n")
    capsys.readouterr()
    out = tmp_path / "out"
    out.mkdir()
    assert main(["process", str(ds), "--report", str(out / "{name}.json")]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == [f"sub-{s}_task-walk_tracksys-right_motion.json" for s in ("01", "02")]
    one = _strides(json.loads((out / names[0]).read_text()))
    two = _strides(json.loads((out / names[1]).read_text()))
    assert np.array_equal(one["right"], two["right"]) and len(one["right"]) > 20
    capsys.readouterr()
    assert main(["export", str(ds), "-o", str(tmp_path / "x.csv")]) == 3
    err = capsys.readouterr().err
    assert "a folder of 2 BIDS-motion recordings (sub-01/motion/" in err
    assert "give the folder to `shimmerlive process`" in err and "Traceback" not in err
    assert main(["export", str(ds / "sub-02"), "-o", str(tmp_path / "x.csv")]) == 0  # one
    # a folder's recording given again beside it, and --together with one, say the folder
    again = str(ds / "sub-01" / "motion" / names[0].replace(".json", ".tsv"))
    assert main(["process", str(ds), again, "--report", str(out / "x{name}.json")]) == 2
    assert f"is given twice ({ds} holds 2 BIDS-motion recordings)" in capsys.readouterr().err
    assert main(["process", str(ds / "sub-02"), "--together"]) == 2
    assert "needs two or more inputs (the units of one session) (" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["process", str(tmp_path / "empty")]) == 3
    assert "or BIDS-motion recordings (*_motion.tsv)" in capsys.readouterr().err


@needs_gaitmap
def test_another_device_s_export_reads_back_as_that_device_s(tmp_path, capsys):
    """gaitmap's CSV exported to BIDS had its accelerometer named ``Accel_LN_X``, so it read
    back as a Shimmer3's: the heel-strike model came on and the closures went 0.07 → 0.24 m."""
    rate = ["--rate", "204.8", "--resample", "51.2", "--placement", "foot"]
    ds = tmp_path / "ds"
    assert main(["export", str(GAITMAP_CSV), *rate, "--format", "bids-motion", "-o",
                 str(ds)]) == 0  # fmt: skip
    motion = sorted(ds.rglob("*_motion.tsv"))
    assert len(motion) == 2
    a = _report(capsys, "process", GAITMAP_CSV, *rate, tmp_path / "a.json")
    b = _report(capsys, "process", *motion, "--together", tmp_path / "b.json")
    assert a["settings"]["impact_hidden"] == b["settings"]["impact_hidden"] == 0
    for da, db in zip(a["devices"], b["devices"], strict=True):
        sa, sb = _strides(a)[da["id"]], _strides(b)[db["id"]]
        assert sa.shape == sb.shape and np.abs(sa - sb).max() < 1e-4


def _write_bids(tmp_path: Path, samples: np.ndarray, channels: list[list[str]], rate) -> Path:
    stem = tmp_path / "sub-01_task-walk_tracksys-imu"
    head = "name\tcomponent\ttype\ttracked_point\tunits"
    (tmp_path / f"{stem.name}_channels.tsv").write_text(
        "\n".join([head, *("\t".join(c) for c in channels)]) + "\n"
    )
    (tmp_path / f"{stem.name}_motion.json").write_text(
        json.dumps({"TaskName": "walk", "SamplingFrequency": rate})
    )
    rows = ["\t".join("n/a" if np.isnan(v) else f"{v:.10g}" for v in r) for r in samples]
    path = tmp_path / f"{stem.name}_motion.tsv"
    path.write_text("\n".join(rows) + "\n")
    return path


@needs_gaitmap
def test_another_layout_two_tracked_points_in_g_and_rad_s(tmp_path, capsys):
    """gaitmap's two feet as one tracking system (LeftFoot, RightFoot), without a latency
    column (SamplingFrequency times the rows), accelerometer in g and gyroscope in rad/s: the
    same strides as the CSV of the same samples (told it is on the foot, as the tracked points
    say; and, as another device's file, without the Shimmer3's heel-strike model)."""
    raw = np.loadtxt(GAITMAP_CSV, delimiter=",", skiprows=2)
    cols, channels = [], []
    for side, first in (("Left", 1), ("Right", 2)):  # the CSV alternates left, right
        for k, axis in enumerate("xyz"):
            cols.append(raw[:, first + 2 * k] / G)
            channels.append([f"acc_{axis}", axis, "ACCEL", f"{side}Foot", "g"])
        for k, axis in enumerate("xyz"):
            cols.append(np.radians(raw[:, first + 6 + 2 * k]))
            channels.append([f"gyr_{axis}", axis, "GYRO", f"{side}Foot", "rad/s"])
    path = _write_bids(tmp_path, np.column_stack(cols), channels, 204.8)
    b = _report(capsys, "process", path, tmp_path / "b.json")
    a = _report(capsys, "process", GAITMAP_CSV, "--rate", "204.8", "--placement", "foot",
                tmp_path / "a.json")  # fmt: skip
    assert [d["id"] for d in b["devices"]] == ["LeftFoot", "RightFoot"]
    assert [(d["side"], d["placement"]) for d in b["devices"]] == [("left", "foot"),
                                                                   ("right", "foot")]  # fmt: skip
    sa, sb = _strides(a), _strides(b)
    for csv_name, bids_name in (("left_sensor", "LeftFoot"), ("right_sensor", "RightFoot")):
        assert sa[csv_name].shape == sb[bids_name].shape and len(sb[bids_name]) >= 10
        assert np.abs(sa[csv_name] - sb[bids_name]).max() < 1e-6


def _small(tmp_path: Path, **change) -> Path:
    t = np.arange(400) / 100.0
    acc = np.tile([0.0, 0.0, 9.81], (400, 1))
    gyro = np.zeros((400, 3))
    samples = np.column_stack([t, acc, gyro])
    chans = [["t", "n/a", "LATENCY", "n/a", "s"]]
    chans += [[f"a{x}", x, "ACCEL", "Foot", "m/s^2"] for x in "xyz"]
    chans += [[f"g{x}", x, "GYRO", "Foot", "deg/s"] for x in "xyz"]
    if "back_at" in change:
        samples[change["back_at"], 0] = 0.5
    if "unit" in change:
        chans[1][4] = change["unit"]
    return _write_bids(tmp_path, samples, chans, 100)


def test_bad_datasets_are_one_line_naming_the_file(tmp_path, capsys):
    path = _small(tmp_path, back_at=99)  # line 100 of the motion.tsv
    with pytest.raises(InputError, match=r"_motion\.tsv: line 100: time 0\.5 goes back"):
        open_source(str(path))
    path = _small(tmp_path, unit="furlong/s^2")
    with pytest.raises(InputError, match="unit 'furlong/s\\^2' is not one the analysis reads"):
        open_source(str(path))
    (tmp_path / "sub-01_task-walk_tracksys-imu_channels.tsv").unlink()
    assert main(["process", str(path)]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs its sub-01_task-walk_tracksys-imu_channels.tsv" in err[0]
    _small(tmp_path)
    with (tmp_path / "sub-01_task-walk_tracksys-imu_motion.tsv").open("a") as f:
        f.write("4.0\t2\n")  # a short row
    source = open_source(str(path))  # the short row is a row without values: warned about
    assert any("empty or non-finite IMU values" in w for w in source.warnings)


def test_other_labs_layouts_from_a_review(tmp_path):
    """What a valid BIDS-motion file from another lab may hold, each of which refused the file
    or mis-read it: a row of one tracked point all n/a, ANGVEL for the gyroscope, a tracked
    point with a gyroscope only, a magnetometer in tesla, a component that contradicts the
    channel's name, trailing tabs, no motion.json beside a latency column, the task's events
    file, an n/a trial type."""
    n = 300
    t = np.arange(n) / 100.0
    cols = [t]
    chans = [["t", "n/a", "LATENCY", "n/a", "s"]]
    for point, gyro_type in (("LeftFoot", "GYRO"), ("RightFoot", "ANGVEL")):
        acc = np.tile([0.0, 0.0, 9.81], (n, 1))
        acc[:, 0] = np.linspace(0, 1, n)  # x rises: tells the axes apart
        cols += [acc[:, 2], acc[:, 1], acc[:, 0]]  # written z, y, x ...
        chans += [
            [f"acc_{a}", c, "ACCEL", point, "m/s^2"] for a, c in zip("xyz", "zyx", strict=True)
        ]
        cols += [np.zeros(n)] * 3  # ... with a component that says so
        chans += [[f"g{x}", x, gyro_type, point, "deg/s"] for x in "xyz"]
    cols += [np.zeros(n)] * 3
    chans += [[f"p{x}", x, "GYRO", "Pelvis", "deg/s"] for x in "xyz"]  # no accelerometer
    cols += [np.full(n, 4e-5)] * 3
    chans += [[f"m{x}", x, "MAGN", "LeftFoot", "T"] for x in "xyz"]  # tesla: not read
    samples = np.column_stack(cols)
    samples[100, 1:7] = np.nan  # LeftFoot lost one sample: every value n/a
    path = _write_bids(tmp_path, samples, chans, 100)
    path.write_text("\n".join(r + "\t" for r in path.read_text().splitlines()) + "\n")
    (tmp_path / "sub-01_task-walk_tracksys-imu_motion.json").unlink()  # latency times the rows
    (tmp_path / "sub-01_task-walk_events.tsv").write_text(
        "onset\tduration\ttrial_type\n0.5\t1.0\twalk\n1.0\t0.5\tn/a\n"
    )
    source = open_source(str(path))
    assert [d.device for d in source.devices] == ["LeftFoot", "RightFoot"]
    assert any("Pelvis has no accelerometer and gyroscope both" in w for w in source.warnings)
    assert any("in 'T', a unit not read" in w for w in source.warnings)
    assert [(lab.text, lab.start_s) for lab in source.labels] == [("walk", 0.5)]
    blocks = [b for b in source.items() if hasattr(b, "channels")]
    left = np.concatenate([b.channels["accel_ln"] for b in blocks if b.device == "LeftFoot"])
    assert len(left) == n and np.isnan(left[100]).all()  # the n/a row kept as a row
    np.testing.assert_allclose(left[[0, -1], 0], [0.0, 1.0])  # x by its component
    np.testing.assert_allclose(left[:, 2][~np.isnan(left[:, 2])], 9.81)


def test_label_columns_another_lab_wrote_are_read_with_their_units(tmp_path, capsys):
    """The label columns were read as steps/min and metres whatever ``*_events.json`` said,
    a cell that was no number was dropped without a word, ``Baseline`` stayed no baseline,
    and a file without ``label_kind`` never had one."""
    ds = tmp_path / "ds"
    assert main(["export", str(SAMPLE_RECORDING), "--format", "bids-motion", "-o",
                 str(ds)]) == 0  # fmt: skip
    (motion,) = ds.rglob("*_motion.tsv")
    events = Path(str(motion).replace("_motion.tsv", "_events.tsv"))
    head = "onset\tduration\ttrial_type\tvalue\tlabel_kind\ttarget_cadence\texpected_distance"
    events.write_text(
        "\n".join([head, "0.5\t9\tlabel\tstanding still\tBaseline\tn/a\tn/a",
                   "10\t35\tlabel\tdemo walk\twalk\t50\t3200",
                   "46\t5\tlabel\tbaseline 2\tn/a\tn/a\tn/a",
                   "52\t3\tlabel\tmore\tWALK\tfast\t-3"]) + "\n"
    )  # fmt: skip
    sidecar = Path(str(events).replace(".tsv", ".json"))
    sidecar.write_text(json.dumps({"target_cadence": {"Units": "strides/min"},
                                   "expected_distance": {"Units": "cm"}}))  # fmt: skip
    source = open_source(str(motion))
    got = [(lab.text, lab.kind, lab.target_ppm, lab.expected_distance_m) for lab in source.labels]
    assert got == [
        ("standing still", "baseline", None, None),
        ("demo walk", "walk", 100.0, 32.0),  # 50 strides/min, 3200 cm
        ("baseline 2", "baseline", None, None),  # no kind given: by its text
        ("more", "walk", None, None),
    ]
    said = [w for w in source.warnings if "events.tsv" in w]
    assert len(said) == 2 and "line 5: target_cadence 'fast' is not a positive number" in said[0]
    assert "line 5: expected_distance '-3' is not a positive number" in said[1]
    sidecar.write_text(json.dumps({"expected_distance": {"Units": "yards"}}))
    source = open_source(str(motion))
    assert source.labels[1].expected_distance_m is None
    assert any("expected_distance is in 'yards', which is not read" in w for w in source.warnings)


def test_a_folder_s_hidden_files_are_left_out_and_its_links_followed(tmp_path, capsys):
    ds = tmp_path / "ds"
    assert main(["export", str(SAMPLE_RECORDING), "--format", "bids-motion", "-o",
                 str(ds)]) == 0  # fmt: skip
    (motion,) = ds.rglob("*_motion.tsv")
    (motion.parent / f"._{motion.name}").write_bytes(b"\x00\x05\x16\x07 a Mac's resource fork")
    linked = tmp_path / "linked"
    linked.mkdir()
    (linked / "sub-01").symlink_to(ds / "sub-01", target_is_directory=True)
    (linked / "sub-01" / "motion" / "loop").symlink_to(linked, target_is_directory=True)
    from shimmerlive.sources.bids_motion import recordings_in

    assert recordings_in(str(ds)) == [str(motion)]
    assert [Path(p).name for p in recordings_in(str(linked))] == [motion.name]
    capsys.readouterr()
    assert main(["export", str(linked), "-o", str(tmp_path / "x.csv")]) == 0


@needs_gaitmap
def test_device_reads_one_unit_of_a_dataset_or_names_the_ones_there(tmp_path, capsys):
    """``--device`` was ignored for BIDS-motion input: ``process DATASET --device L`` analysed
    every unit, and a recording of another unit was analysed under its own name. A dataset's
    recordings of that unit are read (by their tracksys- names); a recording without it is one
    line naming the units it holds."""
    ds = tmp_path / "ds"
    assert main(["export", str(GAITMAP_CSV), "--rate", "204.8", "--format", "bids-motion",
                 "-o", str(ds)]) == 0  # fmt: skip
    out = tmp_path / "out"
    out.mkdir()
    capsys.readouterr()
    assert main(["process", str(ds), "--device", "rightsensor", "--quiet",
                 "--report", str(out / "{name}.json")]) == 0  # fmt: skip
    (name,) = [p.name for p in out.iterdir()]
    report = json.loads((out / name).read_text())
    assert "tracksys-rightsensor" in name and [d["id"] for d in report["devices"]] == [
        "rightsensor"
    ]
    (left,) = ds.rglob("*tracksys-leftsensor_motion.tsv")
    capsys.readouterr()
    assert main(["process", str(left), "--device", "rightsensor"]) == 2
    err = capsys.readouterr().err
    assert "--device rightsensor is not one of the devices in the recording (leftsensor)" in err
    assert "Traceback" not in err
    # a command that reads one recording takes the folder's recording of that unit
    assert main(["export", str(ds), "--device", "leftsensor", "-o", str(tmp_path / "l.csv"),
                 "--quiet"]) == 0  # fmt: skip
