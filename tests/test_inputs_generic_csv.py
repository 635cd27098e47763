"""Generic CSV input, resampling, and the real gaitmap walk."""

from __future__ import annotations

import math
import os
import re

import numpy as np
import pytest

from shimmerlive.errors import InputError, UsageError
from shimmerlive.records import SampleBlock
from shimmerlive.sources.base import InputOptions, MemorySource
from shimmerlive.sources.detect import detect_format, open_source
from shimmerlive.sources.generic_csv import classify
from shimmerlive.sources.resample import ResampledSource, resample_arrays
from tests.paths import GAITMAP_DIR

GAITMAP = str(GAITMAP_DIR / "imu_sample.csv")
G = 9.80665


def _write(tmp_path, text: str, name: str = "walk.csv") -> str:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return str(p)


def _all(src):
    out: dict[str, dict[str, list[np.ndarray]]] = {}
    for b in src.items():
        if not isinstance(b, SampleBlock):
            continue
        d = out.setdefault(b.device, {"t": [], "seq": [], **{k: [] for k in b.channels}})
        d["t"].append(b.t_s)
        d["seq"].append(b.seq)
        for k, v in b.channels.items():
            d[k].append(v)
    return {dev: {k: np.concatenate(v) for k, v in d.items()} for dev, d in out.items()}


@pytest.mark.parametrize(
    "name, kind, axis, unit",
    [
        ("acc_x", "acc", "x", ""),
        ("gyr_z", "gyro", "z", ""),
        ("AccX", "acc", "x", ""),
        ("ax", "acc", "x", ""),
        ("Accel_LN_Y", "accel_ln", "y", ""),
        ("Accel_WR_Z_CAL", "accel_wr", "z", ""),
        ("gyro_x [rad/s]", "gyro", "x", "rad/s"),
        ("acc_y_g", "acc", "y", "g"),
        ("Gyroscope Y (deg/s)", "gyro", "y", "deg/s"),
        ("mag_z", "mag", "z", ""),
        ("inertial-6253.76535:scaledAccelX", "acc", "x", ""),  # MicroStrain SensorConnect
        ("inertial-6253.76535:scaledGyroZ", "gyro", "z", ""),
        ("inertial-6253.76535:scaledMagY", "mag", "y", ""),
        ("inertial-6253.76535:roll", "", "", ""),
        ("temperature", "", "", ""),
        ("index", "", "", ""),
    ],
)
def test_column_names_are_recognised(name, kind, axis, unit):
    assert classify(name) == (kind, axis, unit)


def test_time_column_and_unit_options(tmp_path):
    text = "time,ax,ay,az,gx,gy,gz\n"
    text += "10.0,0,0,1,0,0,3.141592653589793\n10.01,0,0,1,0,0,0\n10.03,0.5,0,1,0,0,0\n"
    path = _write(tmp_path, text)
    assert detect_format(path) == "csv"
    src = open_source(path, InputOptions(acc_unit="g", gyro_unit="rad/s", device="right"))
    assert src.format == "csv"
    d = _all(src)["right"]
    np.testing.assert_allclose(d["t"], [0.0, 0.01, 0.03])  # irregular times kept as they are
    np.testing.assert_allclose(d["accel_ln"][0], [0, 0, G])
    np.testing.assert_allclose(d["accel_ln"][2], [0.5 * G, 0, G])
    np.testing.assert_allclose(d["gyro"][0], [0, 0, 180.0])
    assert d["seq"].tolist() == [0, 1, 2]
    assert src.devices[0].side == "right"


def test_units_in_column_names_and_milliseconds(tmp_path):
    text = "timestamp_ms;acc_x [g];acc_y [g];acc_z [g];gyr_x [rad/s];gyr_y [rad/s];gyr_z [rad/s]\n"
    text += "1000;0;0;1;0;0;1\n1005;0;0;1;0;0;1\n"
    d = _all(open_source(_write(tmp_path, text)))["walk"]
    np.testing.assert_allclose(d["t"], [0.0, 0.005])
    np.testing.assert_allclose(d["accel_ln"][0], [0, 0, G])
    np.testing.assert_allclose(d["gyro"][0], [0, 0, 180 / math.pi])


def test_units_the_command_line_names_win_over_the_file_s_own_with_a_warning(tmp_path):
    text = (
        "time,ax,ay,az,gx,gy,gz\ns,g,g,g,rad/s,rad/s,rad/s\n0,0,0,9.8,0,0,57\n0.01,0,0,9.8,0,0,57\n"
    )
    path = _write(tmp_path, text)
    d = _all(open_source(path))["walk"]  # the units row decides
    np.testing.assert_allclose(d["gyro"][0], [0, 0, 57 * 180 / math.pi])
    # a units row that is wrong: the options say so (they were overruled, and the error
    # advised the option again)
    src = open_source(path, InputOptions(acc_unit="m/s2", gyro_unit="deg/s",
                                         units_given=frozenset({"acc", "gyro"})))  # fmt: skip
    d = _all(src)["walk"]
    np.testing.assert_allclose(d["accel_ln"][0], [0, 0, 9.8])
    np.testing.assert_allclose(d["gyro"][0], [0, 0, 57])
    assert f"{path}: gyro columns say rad/s; read as deg/s, as --gyro-unit says" in src.warnings
    assert f"{path}: acc columns say g; read as m/s2, as --acc-unit says" in src.warnings


def test_a_unit_option_that_overrode_the_file_and_made_readings_impossible_says_so(tmp_path):
    """The file's own export says deg/s; ``--gyro-unit rad/s`` (the command line used on the
    original) made a reading of 54 000 deg/s, and the error gave no hint that the option had
    overruled the file (the warning saying so was never printed)."""
    text = "time,ax,ay,az,gx,gy,gz\ns,m/s2,m/s2,m/s2,deg/s,deg/s,deg/s\n"
    text += "".join(f"{i / 100},0,0,9.8,0,0,{950 if i == 5 else 0}\n" for i in range(20))
    path = _write(tmp_path, text)
    with pytest.raises(InputError) as exc:
        open_source(path, InputOptions(gyro_unit="rad/s", units_given=frozenset({"gyro"})))
    assert "is not a possible reading" in str(exc.value)
    assert str(exc.value).endswith(
        "the file says deg/s, which --gyro-unit overrode: drop --gyro-unit"
    )


def test_a_time_column_in_milliseconds_read_as_seconds_is_named(tmp_path):
    rows = [f"{i * 1000 / 204.8:.9f},0,0,1,0,0,1" for i in range(300)]
    path = _write(tmp_path, "time,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n" + "\n".join(rows))
    with pytest.raises(InputError) as exc:
        _all(open_source(path))
    msg = str(exc.value)
    assert "0.2048 Hz, not a sensor rate" in msg
    assert "looks like milliseconds (204.8 Hz)" in msg and "time_ms" in msg
    # a slow rate that is no IMU rate in milliseconds either gets the general hint only
    rows = [f"{i * 0.25:.3f},0,0,1,0,0,1" for i in range(30)]
    path = _write(tmp_path, "time,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n" + "\n".join(rows), "b.csv")
    with pytest.raises(InputError, match="is 4 Hz, not a sensor rate; check the time unit"):
        _all(open_source(path))


def test_each_way_the_milliseconds_advice_offers_reads_the_file(tmp_path):
    """The advice to a time column in milliseconds led nowhere: ``--csv-time time_ms`` read
    the column as seconds and gave the same advice, and ``--rate`` was refused as disagreeing
    with the column."""
    rows = [f"{i * 1000 / 204.8:.9f},{i * 1000 / 204.8:.9f},0,0,1,0,0,1" for i in range(300)]
    head = "time,time_ms,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n"
    path = _write(tmp_path, head + "\n".join(rows))
    with pytest.raises(InputError, match=r"or time the rows with --rate 204\.8$"):
        _all(open_source(path))
    for opts in (InputOptions(csv_time="time_ms"), InputOptions(rate_hz=204.8)):
        t = _all(open_source(path, opts))["walk"]["t"]
        np.testing.assert_allclose(np.diff(t), 1 / 204.8, rtol=1e-6)
    # a --rate that is neither the column's rate nor a thousand times it is still refused,
    # and so is a thousand times a column of seconds at a sensor's rate
    with pytest.raises(InputError, match="--rate 100 Hz disagrees with the file's time column"):
        _all(open_source(path, InputOptions(rate_hz=100.0)))
    seconds = [f"{i / 51.2:.9f},0,0,1,0,0,1" for i in range(300)]
    s_path = _write(tmp_path, "time,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n" + "\n".join(seconds),
                    "s.csv")  # fmt: skip
    with pytest.raises(InputError, match="--rate 51200 Hz disagrees"):
        _all(open_source(s_path, InputOptions(rate_hz=51200.0)))
    # the unit in other spellings of milliseconds
    for name in ("TimeStamp (msec)", "time_msec", "t (milliseconds)"):
        head = f"{name},acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n"
        rows = [f"{i * 1000 / 204.8:.9f},0,0,1,0,0,1" for i in range(300)]
        p = _write(tmp_path, head + "\n".join(rows), "m.csv")
        t = _all(open_source(p, InputOptions(csv_time=name)))["m"]["t"]
        np.testing.assert_allclose(np.diff(t), 1 / 204.8, rtol=1e-6)


def test_explicit_columns_and_rate(tmp_path):
    text = "A,B,C,D,E,F,junk\n1,2,3,4,5,6,x\n1,2,3,4,5,6,y\n"
    opts = InputOptions(csv_acc=("C", "B", "A"), csv_gyro=("D", "E", "F"), rate_hz=100.0)
    src = open_source(_write(tmp_path, text), opts)
    d = _all(src)["walk"]
    np.testing.assert_allclose(d["accel_ln"][0], [3, 2, 1])
    np.testing.assert_allclose(d["t"], [0.0, 0.01])
    assert src.devices[0].sample_rate_hz == 100.0


def test_device_column_splits_rows(tmp_path):
    text = "device,time_s,acc_x,acc_y,acc_z\nleft,0,1,1,1\nright,0,2,2,2\nleft,0.1,1,1,1\n"
    src = open_source(_write(tmp_path, text))
    d = _all(src)
    assert sorted(d) == ["left", "right"]
    np.testing.assert_allclose(d["left"]["t"], [0.0, 0.1])
    np.testing.assert_allclose(d["right"]["accel_ln"], [[2, 2, 2]])


SIDES = {
    "left": ["Left", "L", "left_ankle", "1-1_lf", "LeftFoot", "leftfoot", "footLeft", "sensor_l",
             "LEFT_FOOT", "left_sensor"],
    "right": ["Right", "R", "1-1_rf", "RFoot", "ankleright", "IMU-R", "rf_2", "right_sensor"],
    # no side: ordinary words that hold one, other body places, both sides, unit names
    "": ["dev1", "1-1_lb", "bright", "upright", "copyright", "leftover", "cleft", "self",
         "drift", "Shimmer_E2A0", "left_right", "Lara", "Ralph", "shelf", "lr", "walk"],
}  # fmt: skip


@pytest.mark.parametrize(("side", "name"), [(s, n) for s, names in SIDES.items() for n in names])
def test_a_side_is_a_word_of_the_name_never_part_of_another_word(side, name):
    """IPOL's ``1-1_lf.txt`` / ``1-1_rf.txt`` gave no side; "left"/"right" anywhere in a name
    gave one (``bright_unit`` was a right foot)."""
    from shimmerlive.sources.generic_csv import side_from_name

    assert side_from_name(name) == side


def test_ipol_foot_files_are_the_left_and_right_foot(tmp_path):
    rows = "\n".join(f"{i}\t0\t0\t9.81\t0\t0\t0" for i in range(20))
    text = (
        "Acquisition frequency: 100 Hz\nPacketCounter\tAcc_X\tAcc_Y\tAcc_Z\tGyr_X\tGyr_Y\tGyr_Z\n"
    )
    for name, side in (("1-1_lf.txt", "left"), ("1-1_rf.txt", "right"), ("1-1_lb.txt", "")):
        src = open_source(_write(tmp_path, text + rows + "\n", name), InputOptions(rate_hz=100.0))
        assert src.devices[0].side == side, name


def test_a_named_time_column_wins_over_the_file_s_rate_note(tmp_path):
    """With IPOL's "Acquisition frequency: 100 Hz" note, ``--csv-time`` was ignored, even a
    column the file lacks; a counter named as the time got advice to read it as
    milliseconds ("--rate 1000", which found 2 strides)."""
    rows = "\n".join(f"{i}\t{i * 0.01:.2f}\t0\t0\t9.81\t0\t0\t0" for i in range(200))
    head = "PacketCounter\tTime\tAcc_X\tAcc_Y\tAcc_Z\tGyr_X\tGyr_Y\tGyr_Z\n"
    path = _write(tmp_path, "Acquisition frequency: 100 Hz\n" + head + rows + "\n", "w.txt")
    with pytest.raises(UsageError, match="--csv-time column 'Tme' not in the header"):
        open_source(path, InputOptions(csv_time="Tme"))
    with pytest.raises(InputError, match=r"every row has the same Acc_Z \(9.81\)"):
        open_source(path, InputOptions(csv_time="Acc_Z"))  # the column named is used
    src = open_source(path, InputOptions(csv_time="Time"))
    assert src.devices[0].sample_rate_hz == pytest.approx(100.0)
    assert src.warnings == []  # the note's rate was not taken
    bare = _write(tmp_path, head + rows + "\n", "bare.txt")
    with pytest.raises(InputError, match="PacketCounter looks like a sample counter, not a "
                       "time: time the rows with --rate HZ"):  # fmt: skip
        open_source(bare, InputOptions(csv_time="PacketCounter"))


@pytest.mark.parametrize(
    "text, opts, message",
    [
        ("ax,ay,az\n1,2,3\n", InputOptions(), "no time column found .* --rate HZ"),
        ("t,ax,ay,az\n0,1,2,3\n0.2,1,2,3\n0.1,1,2,3\n", InputOptions(), r"line 4: t 0.1 goes back"),
        ("t,ax,ay,az\n0,1,2,3\nnan,1,2,3\n", InputOptions(), r"line 3: t is empty or not a num"),
        ("t,ax,ay,az\n0,1,2,3\n0.1,1e308,2,3\n", InputOptions(), r"line 3: ax = 1e\+308 m/s²"),
        ("t,gx,gy,gz\n0,1,2,3\n0.1,1,2,1e400\n", InputOptions(), r"line 3: gz = inf deg/s"),
        ("t,ax,ay,az\n0,1,2,3\n0.1,1,oops,3\n0.2,1,2,3\n", InputOptions(), r"line 3: ay is not"),
        ("t,ax,ay,az\n0,1,2,3\n0.1,1,2\n0.2,1,2,3\n", InputOptions(), r"line 3: 3 fields, exp"),
        ("t,p,q\n0,1,2\n", InputOptions(), "no accelerometer or gyroscope columns"),
        ("t,ax,ay,az\n0,1,2,3\n", InputOptions(csv_gyro=("gx", "gy", "gz")), "'gx' not in"),
        ("t,ax,ay,az\n", InputOptions(), r"line 1: no numeric data rows"),
        ("1,2,3\n4,5,6\n", InputOptions(), r"line 1: no header row"),
        ("a,b,c\nfoo,bar,baz\n1,2\n", InputOptions(), r"line 3: no data rows .*foo, bar, baz"),
        (
            "t,ax,ay,az,ax,ay,az\n0,1,2,3,4,5,6\n",
            InputOptions(),
            r"line 1: two columns .*'ax' .*2 and 5",
        ),
    ],
    ids=[
        "no-time",
        "time-back",
        "time-nan",
        "absurd-acc",
        "infinite-gyro",
        "bad-cell",
        "short-row",
        "no-imu",
        "missing-col",
        "empty",
        "no-header",
        "text-rows",
        "same-name-twice",
    ],
)
def test_bad_files_name_the_line_and_problem(tmp_path, text, opts, message):
    path = _write(tmp_path, text)
    # a column the options name that the file lacks is the option's mistake (exit 2)
    expected = UsageError if opts.csv_gyro else InputError
    with pytest.raises(expected, match=message) as info:
        open_source(path, opts)
    assert "\n" not in str(info.value)


def test_truncated_last_line_keeps_the_rows_before(tmp_path):
    path = _write(tmp_path, "t,ax,ay,az\n0,1,2,3\n0.1,1,2,3\n0.2,1,2")
    src = open_source(path)
    assert len(_all(src)["walk"]["t"]) == 2
    assert "line 4" in src.warnings[0] and "truncated" in src.warnings[0]


def test_g_values_without_a_unit_get_a_hint(tmp_path):
    path = _write(tmp_path, "t,ax,ay,az\n0,0,0,1\n0.1,0,0,1.01\n")
    src = open_source(path)
    assert any("--acc-unit g" in w for w in src.warnings)


def test_binary_file_as_csv_is_an_error(tmp_path):
    p = tmp_path / "x.csv"
    p.write_bytes(bytes(range(256)) * 2)
    with pytest.raises(InputError, match="binary data"):
        open_source(str(p), InputOptions(input_format="csv"))


def test_missing_file_and_unknown_format(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        open_source(str(tmp_path / "nope.csv"))
    from shimmerlive.errors import UsageError

    with pytest.raises(UsageError, match="--input-format 'xls'"):
        open_source(_write(tmp_path, "t,ax\n"), InputOptions(input_format="xls"))


# --- resampling ----------------------------------------------------------------------------


def test_resample_passes_slow_signals_without_delay_and_removes_aliases():
    fs, n = 204.8, 4096
    t = np.arange(n) / fs
    slow = np.sin(2 * np.pi * 2.0 * t)
    fast = np.sin(2 * np.pi * 40.0 * t)  # above the 25.6 Hz Nyquist of 51.2 Hz
    t_out, out = resample_arrays(t, {"slow": slow, "fast": fast}, target_rate_hz=51.2)
    assert len(t_out) == n // 4
    np.testing.assert_allclose(np.diff(t_out), 1 / 51.2)
    inner = slice(20, -20)
    np.testing.assert_allclose(
        out["slow"][inner], np.sin(2 * np.pi * 2.0 * t_out[inner]), atol=2e-3
    )
    assert np.max(np.abs(out["fast"][inner])) < 0.01  # aliased to 11.2 Hz without the filter


def test_resample_non_integer_ratio_and_irregular_input():
    rng = np.random.default_rng(1)
    fs = 32768 / 448  # 73.14 Hz → 51.2 Hz is 7/10
    t = np.arange(2000) / fs
    x = np.sin(2 * np.pi * 1.0 * t)
    t_out, out = resample_arrays(t, {"x": x}, target_rate_hz=51.2)
    np.testing.assert_allclose(out["x"][10:-10], np.sin(2 * np.pi * t_out[10:-10]), atol=2e-3)
    jitter = t + rng.uniform(-0.2, 0.2, t.shape) / fs * 0.5 + (np.arange(2000) > 1000) * 0.05
    notes: list[str] = []
    t2, out2 = resample_arrays(
        jitter, {"x": np.sin(2 * np.pi * jitter)}, target_rate_hz=51.2, warnings=notes
    )
    np.testing.assert_allclose(np.diff(t2), 1 / 51.2)
    away = (np.abs(t2 - jitter[1000]) > 0.15) & (t2 > 0.2) & (t2 < t2[-1] - 0.2)
    # linear interpolation bridges the 50 ms gap; elsewhere the sine comes through
    np.testing.assert_allclose(out2["x"][away], np.sin(2 * np.pi * t2[away]), atol=5e-3)
    assert any("irregular" in n for n in notes)


def test_resampled_source_keeps_labels_and_reports_the_rate():
    from shimmerlive.records import DeviceInfo, Label

    t = np.arange(1000) / 200.0
    block = SampleBlock("d", t, np.arange(1000), {"gyro": np.zeros((1000, 3)) + 5.0})
    src = MemorySource(
        "mem", "csv", [DeviceInfo("d", sample_rate_hz=200.0)], [Label("walk", 1.0, 2.0), block]
    )
    r = ResampledSource(src, 50.0)
    items = list(r.items())
    blocks = [i for i in items if isinstance(i, SampleBlock)]
    assert r.devices[0].sample_rate_hz == 50.0
    assert sum(len(b) for b in blocks) == 250
    assert all(len(b) <= 4096 for b in blocks)
    np.testing.assert_allclose(np.concatenate([b.channels["gyro"] for b in blocks]), 5.0)
    labels = [i for i in items if isinstance(i, Label)]
    assert labels == [Label("walk", 1.0, 2.0)]
    # in time order: no sample more than a second later than the label comes before it
    at = items.index(labels[0])
    before = [b for b in items[:at] if isinstance(b, SampleBlock)]
    assert before and max(float(b.t_s[-1]) for b in before) < 1.0 + 1.0


# --- the real walk ---------------------------------------------------------------------------


@pytest.mark.skipif(not os.path.exists(GAITMAP), reason="gaitmap example data not present")
def test_gaitmap_walk_at_its_own_rate_and_resampled():
    src = open_source(GAITMAP, InputOptions(rate_hz=204.8))
    assert src.format == "csv"
    assert [d.device for d in src.devices] == ["left_sensor", "right_sensor"]
    assert [d.side for d in src.devices] == ["left", "right"]
    data = _all(src)
    for dev in ("left_sensor", "right_sensor"):
        d = data[dev]
        assert len(d["t"]) == 7928
        assert d["t"][-1] == pytest.approx(7927 / 204.8)
        acc_norm = np.linalg.norm(d["accel_ln"][:200], axis=1)  # standing still at the start
        assert np.median(acc_norm) == pytest.approx(G, abs=0.15)
        assert np.max(np.abs(d["gyro"])) > 400  # deg/s: walking, not rad/s
    # first row of the file, left foot
    np.testing.assert_allclose(
        data["left_sensor"]["accel_ln"][0],
        [0.8808107066241624, 2.7622080650315652, 9.408650477990726],
    )
    res = open_source(GAITMAP, InputOptions(rate_hz=204.8, resample_hz=51.2))
    assert [d.sample_rate_hz for d in res.devices] == [51.2, 51.2]
    rdata = _all(res)
    for dev in ("left_sensor", "right_sensor"):
        d = rdata[dev]
        assert len(d["t"]) == 1982  # 7928 / 4
        np.testing.assert_allclose(np.diff(d["t"]), 1 / 51.2, rtol=1e-9)
        assert d["seq"].tolist() == list(range(1982))
        acc_norm = np.linalg.norm(d["accel_ln"][:50], axis=1)
        assert np.median(acc_norm) == pytest.approx(G, abs=0.15)
        assert np.linalg.norm(d["accel_ln"][0]) == pytest.approx(G, abs=0.3)  # no edge dip
        # the resampled signal follows the original at the common instants (low-passed)
        orig = data[dev]["gyro"][::4]
        corr = np.corrcoef(orig[:, 1], d["gyro"][:, 1])[0, 1]
        assert corr > 0.98
    assert res.warnings == []


@pytest.mark.skipif(not os.path.exists(GAITMAP), reason="gaitmap example data not present")
def test_gaitmap_one_foot_by_device_option():
    src = open_source(GAITMAP, InputOptions(rate_hz=204.8, device="right_sensor"))
    assert [d.device for d in src.devices] == ["right_sensor"]
    with pytest.raises(InputError, match="--rate HZ"):
        open_source(GAITMAP)


def test_empty_cells_are_reported_and_resampling_fills_them(tmp_path):
    rows = "\n".join(f"{i / 100},0,0,{'' if i == 5 else 9.81}" for i in range(40))
    path = _write(tmp_path, "t,ax,ay,az\n" + rows + "\n")
    src = open_source(path)
    assert any("1 row with empty" in w and "line 7" in w for w in src.warnings)
    assert np.isnan(_all(src)["walk"]["accel_ln"][5, 2])
    res = _all(open_source(path, InputOptions(resample_hz=50.0)))["walk"]
    np.testing.assert_allclose(res["accel_ln"][:, 2], 9.81, atol=1e-6)


def test_resample_notes_name_the_file(tmp_path):
    rows = "\n".join(f"{i / 100},0,0,{'' if i == 5 else 9.81}" for i in range(40))
    path = _write(tmp_path, "t,ax,ay,az\n" + rows + "\n")
    src = open_source(path, InputOptions(resample_hz=50.0))
    _all(src)
    assert any(w.startswith(f"{path}: walk: 1 missing values interpolated") for w in src.warnings)


def test_times_far_too_long_to_resample_are_an_input_error(tmp_path):
    # milliseconds since 1970 in a column read as seconds: 40 samples 10^9 s apart
    rows = "\n".join(f"{i * 1e9},0,0,9.81" for i in range(40))
    path = _write(tmp_path, "t,ax,ay,az\n" + rows + "\n")
    with pytest.raises(InputError, match=r"rate from the timestamps is 1e-09 Hz.*time unit"):
        open_source(path, InputOptions(resample_hz=51.2))


def test_large_but_possible_values_are_read_without_numeric_warnings(tmp_path):
    rows = "\n".join(f"{i / 100},1500,-1500,{'' if i == 3 else 9.81}" for i in range(40))
    path = _write(tmp_path, "t,ax,ay,az\n" + rows + "\n")
    src = open_source(path)  # warnings are errors in the test run: an overflow would fail here
    assert np.isnan(_all(src)["walk"]["accel_ln"][3, 2])
    assert any("1 row with empty or non-finite" in w for w in src.warnings)


def test_impossible_rate_option_is_a_usage_error(tmp_path):
    from shimmerlive.errors import UsageError

    path = _write(tmp_path, "ax,ay,az\n0,0,9.81\n0,0,9.81\n")
    with pytest.raises(UsageError, match=r"--rate 1e-06 Hz is not a sensor rate") as info:
        open_source(path, InputOptions(rate_hz=1e-6))
    assert info.value.exit_code == 2


def test_repeated_timestamps_are_merged_counted_and_warned_once(tmp_path):
    rows = ["0,0,0,9", "0.01,0,0,9", "0.01,0,0,11", "0.02,1,0,9", "0.03,0,0,9", "0.03,0,2,9"]
    path = _write(tmp_path, "t,ax,ay,az\n" + "\n".join(rows) + "\n")
    src = open_source(path)
    d = _all(src)["walk"]
    np.testing.assert_allclose(d["t"], [0.0, 0.01, 0.02, 0.03])
    # each repeated row is merged with the one it repeats: their mean
    np.testing.assert_allclose(d["accel_ln"], [[0, 0, 9], [0, 0, 10], [1, 0, 9], [0, 1, 9]])
    assert src.repeated_timestamps == 2
    notes = [w for w in src.warnings if "repeated timestamps" in w]
    assert len(notes) == 1
    assert "2 repeated timestamps" in notes[0] and "first at line 4" in notes[0]


def test_a_clock_coarser_than_the_rate_is_timed_by_rate_and_advised(tmp_path):
    # 400 rows a second stamped in 5 ms steps, and 200 Hz rows whose host times come in
    # bunches of 4: --rate was refused ("disagrees … (200 Hz)", "(50 Hz)") and without it half
    # or three quarters of the rows were merged away
    for name, stamp, rate in (("q400.csv", lambda k: k // 2 * 0.005, 400.0),
                              ("bunch.csv", lambda k: k // 4 * 0.02, 200.0)):  # fmt: skip
        rows = [f"{stamp(k):.3f},0,0,9.81,0,0,0" for k in range(2000)]
        path = _write(tmp_path, "time,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n" + "\n".join(rows),
                      name)  # fmt: skip
        d = _all(open_source(path, InputOptions(rate_hz=rate)))[name[:-4]]
        assert len(d["t"]) == 2000
        np.testing.assert_allclose(np.diff(d["t"]), 1 / rate)
        src = open_source(path)
        (note,) = [w for w in src.warnings if "repeated timestamps" in w]
        # the advice is the rows over the time span (the last row's stamp is early)
        assert f"--rate {1999 / stamp(1999):.4g} (the rows over the time span) keeps" in note
        with pytest.raises(InputError, match=r"--rate 100 Hz disagrees .* from its rows over"):
            open_source(path, InputOptions(rate_hz=100.0))
    # a few rows written twice are no coarse clock: no advice
    rows = [f"{k / 200:.4f},0,0,9.81,0,0,0" for k in range(400)]
    rows.insert(100, rows[100])
    src = open_source(_write(tmp_path, "time,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n"
                             + "\n".join(rows), "twice.csv"))  # fmt: skip
    (note,) = [w for w in src.warnings if "repeated timestamps" in w]
    assert "1 repeated" in note and "--rate" not in note


def test_a_rate_the_time_column_contradicts_is_refused_however_many_rows(tmp_path):
    """Rows over the span stand for a rate only for a clock coarser than it: a 100 Hz file with
    a 20 s hole has about 50 rows a second over its span, and --rate 50 was taken; a time that
    resets at the end made the span negative and --rate 100000 was taken, with "nan Hz"."""
    head = "time,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n"
    t = np.concatenate([np.arange(1000) / 100, 30 + np.arange(1000) / 100])
    hole = _write(tmp_path, head + "\n".join(f"{x:.4f},0,0,9.81,0,0,0" for x in t), "hole.csv")
    with pytest.raises(InputError, match=r"--rate 50 Hz disagrees .* \(100 Hz from its steps, "):
        open_source(hole, InputOptions(rate_hz=50.0))
    assert open_source(hole, InputOptions(rate_hz=100.0)).devices
    t = np.concatenate([np.arange(1000) / 100, [0.0]])
    wrap = _write(tmp_path, head + "\n".join(f"{x:.4f},0,0,9.81,0,0,0" for x in t), "wrap.csv")
    for rate in (100000.0, 50.0):
        with pytest.raises(InputError, match=r"\(100 Hz from its steps\); drop --rate") as err:
            open_source(wrap, InputOptions(rate_hz=rate))
        assert "nan" not in str(err.value)


def test_a_time_column_of_dates_is_left_for_rate(tmp_path):
    rows = [f"2026-01-01T00:00:{k / 200:09.6f},0,0,9.81,0,0,0" for k in range(400)]
    path = _write(tmp_path, "time,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n" + "\n".join(rows))
    d = _all(open_source(path, InputOptions(rate_hz=200.0)))["walk"]
    assert len(d["t"]) == 400
    with pytest.raises(InputError, match=r"column 'time' holds text.*--rate HZ instead"):
        open_source(path)


def test_jittered_timestamps_work_with_resample(tmp_path):
    # a 1 Hz sine at 200 Hz with ±1 ms of timestamp jitter, put on a 51.2 Hz grid
    rng = np.random.default_rng(3)
    t = np.arange(2000) / 200.0 + rng.uniform(-1e-3, 1e-3, 2000)
    t[0] = 0.0
    a = np.sin(2 * np.pi * t)
    rows = "\n".join(f"{ti:.6f},{ai:.6f},0,9.81" for ti, ai in zip(t, a, strict=True))
    path = _write(tmp_path, "t,ax,ay,az\n" + rows + "\n")
    d = _all(open_source(path, InputOptions(resample_hz=51.2)))["walk"]
    assert np.allclose(np.diff(d["t"]), 1 / 51.2)
    inner = slice(20, -20)
    err = d["accel_ln"][inner, 0] - np.sin(2 * np.pi * d["t"][inner])
    assert np.max(np.abs(err)) < 0.02, np.max(np.abs(err))


def test_skipped_samples_in_the_time_column_are_counted_as_lost_and_named(tmp_path):
    """A logger that lost packets (as a wireless IMU's export does): the rows go on at the
    rate, the time skips. The gaps become missing sample numbers, the engine counts them as
    lost, one warning says how many; jitter below 1.5 intervals is not a gap."""
    rng = np.random.default_rng(1)
    t = np.arange(400) / 100.0 + rng.uniform(-2e-3, 2e-3, 400)
    t[0] = 0.0
    keep = np.ones(400, dtype=bool)
    keep[[50, 51, 52, 200]] = False  # 3 samples, then 1, missing
    rows = "\n".join(f"{ti:.6f},0,0,9.81,0,0,0" for ti in t[keep])
    path = _write(tmp_path, "t,ax,ay,az,gx,gy,gz\n" + rows + "\n")
    src = open_source(path)
    blocks = [b for b in src.items() if isinstance(b, SampleBlock)]
    seq = np.concatenate([b.seq for b in blocks])
    np.testing.assert_array_equal(seq, np.flatnonzero(keep))
    assert src.devices[0].sample_rate_hz == pytest.approx(100.0, rel=1e-3)
    (note,) = [w for w in src.warnings if "skips samples" in w]
    assert "2 times" in note and "4 samples missing" in note and "--resample" in note
    from shimmerlive.algorithms import create_engine

    engine = create_engine("default", src.devices[0])
    for b in blocks:
        engine.update(b)
    assert engine.lost_samples == 4
    regular = _write(tmp_path, "t,ax,ay,az\n" + "\n".join(f"{ti:.6f},0,0,9.81" for ti in t) + "\n")
    plain = open_source(regular)
    assert all(b.seq.tolist() == list(range(b.seq[0], b.seq[0] + len(b))) for b in plain.items()
               if isinstance(b, SampleBlock))  # fmt: skip
    assert not [w for w in plain.warnings if "skips samples" in w]


def test_a_packet_counter_times_the_samples_with_rate(tmp_path):
    """An XSens-style export: a comment line, tab-separated, a u16 ``PacketCounter`` that wraps,
    skips (lost packets) and once repeats. With --rate the counter gives each sample's time;
    skipped numbers are lost samples, the repeat is merged, both are named once."""
    c = (np.arange(65530, 65530 + 40) % 65536).tolist()
    del c[10:12]  # two lost packets
    c.insert(20, c[19])  # a repeated packet
    rows = "\n".join(f"{n}\t0\t0\t9.81\t0\t0\t0" for n in c)
    text = (
        "Acquisition frequency: 100 Hz\nPacketCounter\tAcc_X\tAcc_Y\tAcc_Z\tGyr_X\tGyr_Y\tGyr_Z\n"
    )
    path = _write(tmp_path, text + rows + "\n", "xsens.txt")
    bare = _write(tmp_path, text.split("\n", 1)[1] + rows + "\n", "bare.txt")
    with pytest.raises(InputError, match="PacketCounter looks like a sample counter: --rate HZ"):
        open_source(bare)  # no rate anywhere
    noted = open_source(path)  # the rate from the file's own first line
    assert noted.devices[0].sample_rate_hz == 100.0
    assert any("line 1: the rate 100 Hz is taken from the file's note" in w for w in noted.warnings)
    src = open_source(path, InputOptions(rate_hz=100.0))
    blocks = [b for b in src.items() if isinstance(b, SampleBlock)]
    seq = np.concatenate([b.seq for b in blocks])
    t = np.concatenate([b.t_s for b in blocks])
    expected = [i for i in range(40) if i not in (10, 11)]
    np.testing.assert_array_equal(seq, expected)
    np.testing.assert_allclose(t, np.array(expected) / 100.0)
    (skip,) = [w for w in src.warnings if "skips samples" in w]
    assert "sample counter PacketCounter" in skip and "2 samples missing" in skip
    (rep,) = [w for w in src.warnings if "repeated" in w]
    assert "1 repeated sample numbers (PacketCounter)" in rep
    back = _write(tmp_path, text + "5\t0\t0\t9.81\t0\t0\t0\n3\t0\t0\t9.81\t0\t0\t0\n", "back.txt")
    with pytest.raises(InputError, match="line 4: PacketCounter 3 does not follow 5"):
        open_source(back, InputOptions(rate_hz=100.0))


@pytest.mark.skipif(not os.path.exists(GAITMAP), reason="gaitmap example data not present")
def test_gaitmap_walk_processed_at_its_own_rate_and_resampled(tmp_path):
    import json

    from shimmerlive.cli import main

    reports = {}
    for name, extra in (("own", []), ("resampled", ["--resample", "51.2"])):
        out = tmp_path / f"{name}.json"
        argv = ["process", GAITMAP, "--rate", "204.8", *extra, "--report", str(out), "--quiet"]
        assert main(argv) == 0
        reports[name] = {d["id"]: d for d in json.loads(out.read_text())["devices"]}
    for name, rate, samples in (("own", 204.8, 7928), ("resampled", 51.2, 1982)):
        devices = reports[name]
        assert sorted(devices) == ["left_sensor", "right_sensor"]
        for dev in devices.values():
            assert (dev["sample_rate_hz"], dev["samples"]) == (rate, samples)
            assert len(dev["strides"]) >= 20  # 2 x 20 m at ~1.3 m strides, per foot
    for dev in ("left_sensor", "right_sensor"):  # the same walk is found at both rates
        n_own = len(reports["own"][dev]["strides"])
        assert abs(n_own - len(reports["resampled"][dev]["strides"])) <= 2


def test_a_sensorconnect_export_is_read_with_its_units_named(tmp_path):
    """MicroStrain SensorConnect's node:channel columns (g and rad/s, which the file does not
    say): found without --csv-acc/--csv-gyro; the units come from the options."""
    node = "inertial-6253.76535:"
    head = ["Time"] + [f"{node}scaled{s}{a}" for s in ("Accel", "Gyro") for a in "XYZ"]
    rows = [f"{k * 0.005:.9f},0.0,0.0,-1.0,0.1,0.0,{0.01 * k}" for k in range(400)]
    path = _write(tmp_path, ",".join(head) + "\n" + "\n".join(rows) + "\n", "sc.csv")
    src = open_source(path, InputOptions(acc_unit="g", gyro_unit="rad/s"))
    (d,) = _all(src).values()
    np.testing.assert_allclose(d["accel_ln"][0], [0.0, 0.0, -G])
    np.testing.assert_allclose(d["gyro"][:2, 0], [math.degrees(0.1)] * 2)
    assert d["t"][-1] == pytest.approx(399 * 0.005)


@pytest.mark.skipif(not os.path.exists(GAITMAP), reason="gaitmap example data not present")
def _the_walk_of(path, t, rows):
    """``process`` of a generic CSV of one foot (time, acc x y z, gyro x y z): its one walk's
    summary from the report."""
    import json

    from shimmerlive.cli import main

    np.savetxt(path, np.column_stack([t, rows]), delimiter=",", comments="",
               header="time,ax,ay,az,gx,gy,gz")  # fmt: skip
    out = path.with_suffix(".json")
    argv = ["process", str(path), "--placement", "foot", "--csv-acc", "ax,ay,az",
            "--csv-gyro", "gx,gy,gz", "--report", str(out), "--quiet"]  # fmt: skip
    assert main(argv) == 0
    (walk,) = json.loads(out.read_text())["summary"]["walks"]
    return walk


@pytest.mark.skipif(not os.path.exists(GAITMAP), reason="gaitmap example data not present")
def test_rows_not_numbers_in_a_walk_are_counted_in_the_report_as_the_verdict_counts_them(
    tmp_path,
):
    """Ten rows with an empty axis in the middle of a walk: the walk's verdict said "10 samples
    lost during the walk" while the report's device gave lost_samples 0 and nothing else."""
    import json

    from shimmerlive.cli import main

    raw = np.loadtxt(GAITMAP, delimiter=",", skiprows=2)
    rows = raw[:, [2, 4, 6, 8, 10, 12]].copy()
    rows[2000:2010, 1] = np.nan
    path = tmp_path / "holes.csv"
    np.savetxt(path, np.column_stack([np.arange(len(rows)) / 204.8, rows]), delimiter=",",
               comments="", header="time,ax,ay,az,gx,gy,gz")  # fmt: skip
    out = tmp_path / "holes.json"
    argv = ["process", str(path), "--placement", "foot", "--csv-acc", "ax,ay,az",
            "--csv-gyro", "gx,gy,gz", "--report", str(out), "--quiet"]  # fmt: skip
    assert main(argv) == 0
    report = json.loads(out.read_text())
    (device,) = report["devices"]
    assert device["nonfinite_samples"] == 10 and device["lost_samples"] == 0
    (walk,) = report["summary"]["walks"]
    assert any("10 samples lost" in r for r in walk["reasons"]), walk["reasons"]


def test_a_walk_that_ended_standing_is_whole_when_the_recording_stops_on_a_movement(tmp_path):
    """A recording stopped as the subject stepped off: the walk ended in a long stance, then
    the last 0.1 s of the file move. That motion makes no stride, so the walk is not cut
    short (it was, when the last stance had to reach the last sample)."""
    raw = np.loadtxt(GAITMAP, delimiter=",", skiprows=2)
    right = raw[:, [2, 4, 6, 8, 10, 12]]  # acc x y z, gyro x y z of the right foot
    swing = int(np.argmax(np.abs(right[:, 4])))  # the fastest swing of the walk
    rows = np.vstack([right, right[swing - 10 : swing + 10]])  # 0.1 s of stepping off
    t = np.arange(len(rows)) / 204.8
    walk = _the_walk_of(tmp_path / "stepped_off.csv", t, rows)
    assert walk["strides"] >= 20
    assert walk["verdict"] == "valid", walk["reasons"]


def test_a_text_file_named_mcap_says_it_is_not_a_recording(tmp_path):
    path = _write(tmp_path, "hello\nworld\n", "x.mcap")
    with pytest.raises(InputError, match=r"x\.mcap: not an MCAP recording \(no MCAP magic; the "):
        open_source(path)
    # a CSV that happens to be named .mcap is still read from its content
    ok = _write(
        tmp_path,
        "t,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n0,0,0,1,0,0,0\n0.01,0,0,1,0,0,0\n",
        "y.mcap",
    )
    assert detect_format(ok) == "csv" and len(_all(open_source(ok))["y"]["t"]) == 2


def test_semicolons_with_decimal_commas_are_read_even_when_the_commas_outnumber_them(tmp_path):
    rows = "".join(f"{i / 100:.2f};0,5;0;9,81;0;0;0,25\n".replace(".", ",") for i in range(30))
    path = _write(tmp_path, "time;acc_x;acc_y;acc_z;gyr_x;gyr_y;gyr_z\n" + rows)
    d = _all(open_source(path))["walk"]
    assert len(d["t"]) == 30
    np.testing.assert_allclose(d["t"][:3], [0.0, 0.01, 0.02])
    np.testing.assert_allclose(d["accel_ln"][0], [0.5, 0, 9.81])


def test_a_rate_that_contradicts_the_file_s_own_timing_is_an_error(tmp_path):
    """--rate took over from a CSV's time column (or was ignored for a recording) without a
    word: a 51.2 Hz file read at 204.8 Hz gave 8 strides 'invalid', a wrong answer."""
    from shimmerlive.errors import InputError
    from shimmerlive.sources.base import InputOptions
    from shimmerlive.sources.detect import open_source

    t = np.arange(600) / 51.2
    rows = "\n".join(f"{x:.6f},0,0,9.81,0,0,0" for x in t)
    path = tmp_path / "timed.csv"
    path.write_text("time_s,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n" + rows + "\n")
    with pytest.raises(InputError, match=r"--rate 204.8 Hz disagrees with the file's time column "
                       r"time_s \(51.2 Hz from its steps"):  # fmt: skip
        open_source(str(path), InputOptions(rate_hz=204.8))
    assert open_source(str(path), InputOptions(rate_hz=51.2)).devices[0].sample_rate_hz == 51.2
    from tests.paths import SAMPLE_RECORDING

    sample = str(SAMPLE_RECORDING)
    with pytest.raises(InputError, match=r"disagrees with the file's own rate \(right: 51.2 Hz\)"):
        open_source(sample, InputOptions(rate_hz=204.8))
    assert open_source(sample, InputOptions(rate_hz=51.2)).devices


def test_a_sensor_with_an_axis_missing_is_one_line_naming_the_file_and_the_columns(tmp_path):
    """A CSV without its Accel_LN_Z column gave two warnings and then the engine's advice for
    a live unit ("enable them on the device"), without the file's name."""
    from shimmerlive.errors import InputError
    from shimmerlive.sources.base import InputOptions
    from shimmerlive.sources.detect import open_source

    rows = "\n".join(f"{k / 51.2:.6f},0,0,0,0,0" for k in range(300))
    path = tmp_path / "cut.csv"
    path.write_text("time_s,Accel_LN_X,Accel_LN_Y,Gyro_X,Gyro_Y,Gyro_Z\n" + rows + "\n")
    with pytest.raises(InputError, match=r"cut.csv: .*the accel_ln has columns for some axes only "
                       r"\(Accel_LN_X, Accel_LN_Y\); the analysis needs x, y and z"):  # fmt: skip
        open_source(str(path), InputOptions())


@pytest.mark.parametrize("hole", ["rows cut out", "rows not numbers"])
def test_a_hole_in_a_file_s_samples_makes_its_walk_attention(tmp_path, hole):
    """Samples lost in a file (a stretch cut out of the time column, or rows that are not
    numbers) made no difference to the verdict: a walk over a 1 h hole read valid. A live
    unit's and a recording's losses come as link gaps; a file's count the same way now."""
    raw = np.loadtxt(GAITMAP, delimiter=",", skiprows=2)
    right = raw[:, [2, 4, 6, 8, 10, 12]]
    t = np.arange(len(right)) / 204.8
    mid = len(t) // 2
    if hole == "rows cut out":
        keep = np.r_[0:mid, mid + 205 : len(t)]  # one second: over 0.5 s, a link gap
        t, right = t[keep], right[keep]
        reason = "205 samples lost in 1 link gap during the walk"
    else:
        right[mid : mid + 20] = np.nan
        reason = "20 samples lost during the walk"
    walk = _the_walk_of(tmp_path / "holed.csv", t, right)
    assert walk["verdict"] == "attention"
    assert reason in walk["reasons"]


@pytest.mark.parametrize(
    "preamble",
    [
        "# a\n# b\n# c\n# d\n",
        "# a\n# b\n# c\n\n",
        "Acquisition frequency: 100 Hz\n\n# subject 3\n",
        "rate,100\nSubject,3\n",  # keys and numbers
        "# a\n# b\n# c\n# d\nDate,2024-01-02,,,,,\n",  # a line padded by a spreadsheet
    ],
)
def test_lines_before_the_header_are_a_preamble(tmp_path, preamble):
    """Four comment lines (or three and a blank) before the header gave "line 5: no numeric
    data rows found after the header", with 2835 rows below it."""
    body = "t,ax,ay,az,gx,gy,gz\n" + "".join(
        f"{k / 100:.2f},0,0,9.81,0,0,{k % 7}\n" for k in range(300)
    )
    src = open_source(_write(tmp_path, preamble + body), InputOptions())
    blocks = [b for b in src.items() if isinstance(b, SampleBlock)]
    assert sum(len(b) for b in blocks) == 300
    assert blocks[0].t_s[0] == 0.0 and blocks[0].channels["gyro"][3, 2] == 3.0
    assert src.devices[0].device == "walk"  # the file's name, not a preamble's cell


def test_a_header_written_as_a_comment_is_read(tmp_path):
    """numpy's savetxt writes its header as "# t,ax,…" by default."""
    t = np.arange(300) / 100.0
    data = np.column_stack(
        [t, np.zeros(300), np.zeros(300), np.full(300, 9.81), np.zeros((300, 3))]
    )
    path = tmp_path / "saved.csv"
    np.savetxt(path, data, delimiter=",", header="t,ax,ay,az,gx,gy,gz")
    src = open_source(str(path), InputOptions())
    b = next(b for b in src.items() if isinstance(b, SampleBlock))
    assert b.t_s[1] == pytest.approx(0.01) and b.channels["accel_ln"][0, 2] == 9.81


def test_a_header_naming_fewer_columns_than_the_rows_is_named(tmp_path):
    path = _write(tmp_path, "t,ax,ay,az\n" + "0,1,2,3,4,5,6\n" * 5)
    with pytest.raises(InputError, match="line 1: the header names 4 columns and the rows below"):
        open_source(path, InputOptions())


@pytest.mark.parametrize("raw_first", [False, True])
def test_a_shimmercapture_export_is_read_from_its_calibrated_columns(tmp_path, raw_first):
    """ShimmerCapture writes four header rows (device id, names, CAL or RAW, units with a `*`
    for default calibration) and a separator after every value. It was not read: its units
    row was taken for the names. Exports list each signal's RAW column before its CAL one
    (Timestamp RAW, Timestamp CAL, ...), or the RAW ones after."""
    names = ["Timestamp", "Low Noise Accelerometer X", "Low Noise Accelerometer Y",
             "Low Noise Accelerometer Z", "Gyroscope X", "Gyroscope Y", "Gyroscope Z"]  # fmt: skip
    units = ["mSecs", "m/(sec^2)*", "m/(sec^2)*", "m/(sec^2)*", "deg/sec", "deg/sec", "deg/sec"]
    cols = [(n, "CAL", u, j) for j, (n, u) in enumerate(zip(names, units, strict=True))]
    raw = [(n, "RAW", "no units", -1) for n in names]
    cols = [c for pair in zip(raw, cols, strict=True) for c in pair] if raw_first else cols + raw
    header = [["Shimmer_9A3B"] * len(cols)] + [[c[k] for c in cols] for k in range(3)]
    rows = []
    for k in range(300):
        cal = [f"{k * 1000 / 51.2:.3f}", "0.1", "-0.2", "9.8", "1.5", "0", f"{k % 5}"]
        rows.append([cal[c[3]] if c[3] >= 0 else "2047" for c in cols])
    text = "".join(",".join(r) + ",\n" for r in header + rows)
    src = open_source(_write(tmp_path, text, "capture.csv"), InputOptions())
    blocks = [b for b in src.items() if isinstance(b, SampleBlock)]
    assert sum(len(b) for b in blocks) == 300
    b = blocks[0]
    assert b.t_s[1] == pytest.approx(1 / 51.2, abs=1e-6)  # milliseconds
    assert np.allclose(b.channels["accel_ln"][0], [0.1, -0.2, 9.8])  # not the raw 2047
    assert (
        np.allclose(b.channels["gyro"][:5, 2], [0, 1, 2, 3, 4]) and b.channels["gyro"][0, 0] == 1.5
    )


def test_milli_g_columns_are_read_and_an_unknown_unit_is_named(tmp_path):
    """`acc_z [mg]` was read as m/s² ("2192 m/s² is not a possible reading")."""
    rows = "".join(f"{k / 100:.2f},{k % 3},0,1000,0,0,1\n" for k in range(200))
    src = open_source(
        _write(tmp_path, "t,acc_x [mg],acc_y [mg],acc_z [mg],gx,gy,gz\n" + rows), InputOptions()
    )
    b = next(b for b in src.items() if isinstance(b, SampleBlock))
    assert np.allclose(
        b.channels["accel_ln"][:3], [[0, 0, G], [G / 1000, 0, G], [2 * G / 1000, 0, G]]
    )
    odd = open_source(
        _write(
            tmp_path,
            "t,acc_x [furlong],acc_y [furlong],acc_z [furlong],gx,gy,gz\n" + rows,
            "odd.csv",
        ),
        InputOptions(),
    )
    assert any("unit furlong not known, read as m/s2" in w for w in odd.warnings)


def test_milli_g_read_as_m_per_s2_names_the_option(tmp_path):
    """Unlabelled milli-g columns said only "2627.84 m/s² is not a possible reading"."""
    rows = "".join(f"{k / 100:.2f},{k % 3},0,{1000 + (2600 if k == 50 else 0)},0,0,1\n"
                   for k in range(200))  # fmt: skip
    with pytest.raises(
        InputError, match=r"typically 100\d: it looks like mg \(use --acc-unit mg\)"
    ):
        open_source(_write(tmp_path, "t,acc_x,acc_y,acc_z,gx,gy,gz\n" + rows), InputOptions())


def test_a_hole_of_over_half_a_second_in_the_time_column_is_a_link_gap(tmp_path, capsys):
    """A file without rows for 10 s (a logger that lost its link) had its samples counted as
    lost, but no link gap: the walk the hole cut off was given a closure as if it had ended."""
    from shimmerlive.cli import main
    from shimmerlive.records import LinkGap

    t = np.arange(1000) / 100.0
    keep = (t < 4.0) | (t >= 6.0)  # 2 s without rows
    keep[300] = False  # and a sample lost: no link gap, the filter bridges it
    rows = "\n".join(f"{ti:.6f},0,0,9.81,0,0,0" for ti in t[keep])
    path = _write(tmp_path, "t,ax,ay,az,gx,gy,gz\n" + rows + "\n")
    items = list(open_source(path, InputOptions(csv_time="t")).items())
    gaps = [i for i in items if isinstance(i, LinkGap)]
    assert gaps == [LinkGap("walk", 3.99, 6.0, 200, "no samples in the file for 2.01 s")]
    # the warning offers --resample only for the holes it interpolates over (it keeps a link
    # gap a hole): it said "--resample HZ interpolates over them" of this one too
    (note,) = [w for w in open_source(path, InputOptions(csv_time="t")).warnings if "skips" in w]
    assert "interpolates over those up to 0.5 s; the longer ones are link gaps" in note, note
    hole_only = "\n".join(f"{ti:.6f},0,0,9.81,0,0,0" for ti in t[(t < 4.0) | (t >= 6.0)])
    alone = _write(tmp_path, "t,ax,ay,az,gx,gy,gz\n" + hole_only + "\n", "alone.csv")
    (note,) = [w for w in open_source(alone, InputOptions(csv_time="t")).warnings if "skips" in w]
    assert "--resample" not in note and "gaps over 0.5 s are link gaps" in note, note
    # with --resample given, the short holes are filled, not lost (it said "counted as lost;
    # --resample HZ interpolates over them" of a run that had resampled them)
    resampled = InputOptions(csv_time="t", resample_hz=50.0)
    (note,) = [w for w in open_source(path, resampled).warnings if "skips" in w]
    assert "--resample interpolates over those up to 0.5 s; gaps over 0.5 s are link gaps" in note
    assert "they are counted as lost" not in note, note
    assert gaps[0].kind == "link"
    k = items.index(gaps[0])  # the blocks end at the hole and go on after it
    assert items[k - 1].t_s[-1] == pytest.approx(3.99) and items[k + 1].t_s[0] == 6.0
    blocks = [i for i in items if isinstance(i, SampleBlock)]
    assert sum(len(b) for b in blocks) == keep.sum()
    report = tmp_path / "r.json"
    assert main(["process", path, "--csv-time", "t", "--report", str(report), "--quiet"]) == 0
    import json

    device = json.loads(report.read_text())["devices"][0]
    assert device["link_gaps"] == 1 and device["lost_samples"] == 201


def test_jittered_timestamps_are_not_lost_samples_but_a_hole_among_them_is(tmp_path):
    """Timestamps jittering by 0.3 of a period counted their longer intervals as skipped
    samples (the walks attention for samples lost, with none missing)."""
    rng = np.random.default_rng(4)
    n = 2000
    t = (np.arange(n) + rng.uniform(-0.3, 0.3, n)) / 100.0
    rows = "".join(f"{v:.5f},0,0,9.81,0,0,1\n" for v in t)
    src = open_source(_write(tmp_path, "t,ax,ay,az,gx,gy,gz\n" + rows), InputOptions())
    seq = np.concatenate([b.seq for b in src.items() if isinstance(b, SampleBlock)])
    assert seq[-1] == n - 1 and not any("skips samples" in w for w in src.warnings)
    holed = np.r_[t[:1000], t[1010:]]  # ten samples cut out
    rows = "".join(f"{v:.5f},0,0,9.81,0,0,1\n" for v in holed)
    src = open_source(_write(tmp_path, "t,ax,ay,az,gx,gy,gz\n" + rows, "holed.csv"), InputOptions())
    seq = np.concatenate([b.seq for b in src.items() if isinstance(b, SampleBlock)])
    assert seq[-1] == n - 1 and any("10 samples missing" in w for w in src.warnings)


def test_a_filter_s_frequency_above_the_header_is_no_rate(tmp_path):
    """Only a note that names sampling gives the rate: a low-pass's cutoff frequency does not."""
    body = "PacketCounter\tAcc_X\tAcc_Y\tAcc_Z\tGyr_X\tGyr_Y\tGyr_Z\n" + "".join(
        f"{k}\t0\t0\t9.81\t0\t0\t0\n" for k in range(100)
    )
    path = _write(tmp_path, "Low-pass cutoff frequency: 20 Hz\n" + body, "filtered.txt")
    with pytest.raises(InputError, match="--rate HZ"):
        open_source(path)


def test_shimmer3_columns_named_with_csv_acc_keep_their_kind(tmp_path):
    """`--csv-acc Accel_LN_X,…` on a Shimmer3 CSV recorded the columns as a generic `acc`,
    so the file read as another make's (the heel-strike model off)."""
    from shimmerlive.records import samples_are_points

    rows = "".join(f"{k / 100:.2f},0,0,9.81,0,0,1,0,0,9.8\n" for k in range(200))
    head = "t,Accel_LN_X,Accel_LN_Y,Accel_LN_Z,Gyro_X,Gyro_Y,Gyro_Z,acc_x,acc_y,acc_z\n"
    path = _write(tmp_path, head + rows)
    named = open_source(path, InputOptions(csv_acc=("Accel_LN_X", "Accel_LN_Y", "Accel_LN_Z")))
    assert named.devices[0].extra["columns"].startswith("accel_ln=Accel_LN_X")
    assert samples_are_points(named.devices[0])
    other = open_source(path, InputOptions(csv_acc=("acc_x", "acc_y", "acc_z")))
    assert not samples_are_points(other.devices[0])


def test_options_name_a_column_by_its_name_after_a_logger_s_prefix(tmp_path):
    """MicroStrain's SensorConnect writes ``inertial-6253.76535:scaledAccelX``; the reader
    shows the names without the prefix, and ``--csv-acc scaledAccelX,…`` was refused."""
    cols = [f"inertial-6253.76535:scaled{s}{a}" for s in ("Accel", "Gyro") for a in "XYZ"]
    rows = "\n".join(f"{k * 0.01:.2f},0,0,1,0,0,0" for k in range(300))
    path = _write(tmp_path, "Time," + ",".join(cols) + "\n" + rows + "\n", "sc.csv")
    src = open_source(path, InputOptions(csv_acc=("scaledAccelX", "scaledAccelY",
                                                   "scaledaccelz"), acc_unit="g"))  # fmt: skip
    assert np.allclose(_all(src)["sc"]["accel_ln"][0], [0, 0, G])
    twice = _write(tmp_path, "Time,a:x,b:x,y,z\n0,1,2,3,4\n0.01,1,2,3,4\n", "two.csv")
    which = r"--csv-acc column 'x' is more than one column \(a:x, b:x\)"
    with pytest.raises(UsageError, match=which):
        open_source(twice, InputOptions(csv_acc=("x", "y", "z")))  # which x?


def test_resampling_keeps_a_link_gap_a_hole_and_makes_no_samples_in_it(tmp_path):
    """``--resample`` joined the samples either side of a file's hole by made-up ones (a stride
    of 2.6 m over 5 s with nothing in the file), while the hole's link gap still said the samples
    were lost. Each stretch between link gaps is resampled on its own."""
    import json

    from shimmerlive.cli import main
    from shimmerlive.records import LinkGap

    raw = np.loadtxt(GAITMAP, delimiter=",", skiprows=2)
    right = raw[:, [2, 4, 6, 8, 10, 12]]
    t = np.arange(len(right)) / 204.8
    mid = len(t) // 2
    keep = np.r_[0:mid, mid + 1024 : len(t)]  # 5 s cut out, mid-walk
    hole = (t[mid - 1], t[mid + 1024])
    path = tmp_path / "holed.csv"
    np.savetxt(path, np.column_stack([t[keep], right[keep]]), delimiter=",", comments="",
               header="time,ax,ay,az,gx,gy,gz")  # fmt: skip
    options = InputOptions(
        csv_acc=("ax", "ay", "az"), csv_gyro=("gx", "gy", "gz"), resample_hz=51.2
    )
    items = list(open_source(str(path), options).items())
    blocks = [b for b in items if isinstance(b, SampleBlock)]
    times = np.concatenate([b.t_s for b in blocks])
    seq = np.concatenate([b.seq for b in blocks])
    assert not np.any((times > hole[0]) & (times < hole[1]))  # nothing made up in the hole
    (jump,) = (np.diff(seq) > 1).nonzero()[0]
    assert seq[jump + 1] - seq[jump] == pytest.approx(5 * 51.2, abs=2)  # lost, at 51.2 Hz
    assert [it.device for it in items if isinstance(it, LinkGap)] == ["holed"]
    out = tmp_path / "r.json"
    argv = ["process", str(path), "--placement", "foot", "--csv-acc", "ax,ay,az", "--csv-gyro",
            "gx,gy,gz", "--resample", "51.2", "--report", str(out), "--quiet"]  # fmt: skip
    assert main(argv) == 0
    (device,) = json.loads(out.read_text())["devices"]
    spans = [(s["start_s"], s["end_s"]) for s in device["strides"]]
    assert len(spans) > 10 and not any(a < hole[0] and b > hole[1] for a, b in spans)
    assert max(s["length_m"] for s in device["strides"]) < 2.0


@pytest.mark.parametrize(("sep", "named"), [("|", "'|'"), (" ", "spaces")])
def test_a_file_separated_otherwise_says_so(tmp_path, sep, named):
    """A `|`- or space-separated file: "line 65: no numeric data rows found after the header"
    (line 65 being where the search for a header gave up)."""
    rows = [sep.join(["time", "ax", "ay", "az", "gx", "gy", "gz"])]
    rows += [sep.join([f"{k / 100:.2f}", "0", "0", "9.8", "0", "0", "0"]) for k in range(100)]
    path = _write(tmp_path, "\n".join(rows) + "\n")
    with pytest.raises(InputError, match=f"no line holds a comma, semicolon or tab \\(its columns "
                       f"look separated by {re.escape(named)}\\)"):  # fmt: skip
        open_source(path)


def test_two_nodes_of_a_sensorconnect_log_are_two_devices(tmp_path):
    """A SensorConnect log of two nodes was read as one device from the first node's columns,
    the second dropped without a word."""
    nodes = ("inertial-6253.76535", "inertial-7777.1")
    axes = [f"scaled{s}{a}" for s in ("Accel", "Gyro") for a in "XYZ"]
    head = ["Time"] + [f"{node}:{a}" for node in nodes for a in axes]
    rows = [",".join(head)]
    for k in range(300):
        one = ["0", "0", "-1", "0", "0", "0.01"]
        two = ["0", "0", "-1", "0", "0", "0.02"]
        rows.append(",".join([f"{k / 200:.4f}", *one, *two]))
    path = _write(tmp_path, "\n".join(rows) + "\n", "two.csv")
    got = _all(open_source(path, InputOptions(acc_unit="g", gyro_unit="rad/s")))
    assert sorted(got) == sorted(nodes)
    assert got[nodes[0]]["gyro"][0, 2] == pytest.approx(np.degrees(0.01))
    assert got[nodes[1]]["gyro"][0, 2] == pytest.approx(np.degrees(0.02))
    # an option naming a channel by its name after the node: each node's own
    named = InputOptions(acc_unit="g", gyro_unit="rad/s", csv_acc=axes[:3], csv_gyro=axes[3:])
    assert sorted(_all(open_source(path, named))) == sorted(nodes)
    # options naming one node's columns by their whole names: that node, as before
    whole = InputOptions(acc_unit="g", gyro_unit="rad/s",
                         csv_acc=[f"{nodes[1]}:{a}" for a in axes[:3]],
                         csv_gyro=[f"{nodes[1]}:{a}" for a in axes[3:]])  # fmt: skip
    (only,) = _all(open_source(path, whole)).values()
    assert only["gyro"][0, 2] == pytest.approx(np.degrees(0.02))
    # a node without a gyroscope is left out with a warning (the run stopped on it)
    head = ["Time"] + [f"{nodes[0]}:{a}" for a in axes] + [f"glink-2:{a}" for a in axes[:3]]
    rows = [",".join(head)] + [f"{k / 200:.4f},0,0,-1,0,0,0.01,0,0,-1" for k in range(300)]
    src = open_source(_write(tmp_path, "\n".join(rows) + "\n", "three.csv"),
                      InputOptions(acc_unit="g", gyro_unit="rad/s"))  # fmt: skip
    assert list(_all(src)) == [nodes[0]]
    assert any("node glink-2 has no accelerometer and gyroscope" in w for w in src.warnings)
    # beside a device column the rows are the device column's, and the other node's columns
    # are said to be left
    head = ["device", "Time"] + [f"{n}:{a}" for n in nodes for a in axes]
    rows = [",".join(head)] + [
        f"{'left' if k % 2 else 'right'},{k // 2 / 200:.4f},0,0,-1,0,0,0.01,0,0,-1,0,0,0.02"
        for k in range(600)
    ]
    src = open_source(_write(tmp_path, "\n".join(rows) + "\n", "dev.csv"),
                      InputOptions(acc_unit="g", gyro_unit="rad/s"))  # fmt: skip
    assert sorted(_all(src)) == ["left", "right"]
    assert any("columns of 2 nodes" in w and "device column" in w for w in src.warnings)


@pytest.mark.skipif(not os.path.exists(GAITMAP), reason="gaitmap example data not present")
def test_samples_lost_after_a_walk_s_end_are_not_the_walk_s(tmp_path):
    """A file's hole after a walk's last stride counted as lost during the walk (up to 1.5
    strides after its end): `process` of a recording said 261 samples lost where `live` had
    said 259, counting a packet loss after the walk."""
    raw = np.loadtxt(GAITMAP, delimiter=",", skiprows=2)
    right = raw[:, [2, 4, 6, 8, 10, 12]]
    t = np.arange(len(right)) / 204.8
    whole = _the_walk_of(tmp_path / "whole.csv", t, right)
    assert not any("lost" in r for r in whole["reasons"]), whole["reasons"]
    end = whole["end_s"]
    cut = (t > end + 0.3) & (t < end + 0.35)  # ten samples gone, 0.3 s after the walk's end
    assert cut.sum() == 10 and t[-1] > end + 1.0
    after = _the_walk_of(tmp_path / "after.csv", t[~cut], right[~cut])
    assert after["end_s"] == pytest.approx(end)
    assert not any("lost" in r for r in after["reasons"]), after["reasons"]
    inside = (t > end - 5.0) & (t < end - 4.95)  # and inside the walk they are counted
    within = _the_walk_of(tmp_path / "within.csv", t[~inside], right[~inside])
    assert any("10 samples lost" in r for r in within["reasons"]), within["reasons"]


def test_device_picks_a_unit_a_device_column_names_or_names_the_ones_there(tmp_path, capsys):
    """A file with a device column (a unit's export) holding the left unit: ``--device right``
    analysed it as ``left`` with no word. It is one line naming the file's units (exit 2), as
    for a recording; a file of one unnamed device still takes ``--device`` as its label."""
    from shimmerlive.cli import main

    t = np.arange(300) / 100.0
    rows = "\n".join(f"left,{x:.2f},0,0,9.81,0,0,0" for x in t)
    named = tmp_path / "L.csv"
    named.write_text("device,time_s,Acc_X,Acc_Y,Acc_Z,Gyro_X,Gyro_Y,Gyro_Z\n" + rows + "\n")
    with pytest.raises(
        UsageError, match=r"--device right is not one of the devices in the file \(left\)"
    ):
        open_source(str(named), InputOptions(device="right"))
    assert [d.device for d in open_source(str(named), InputOptions(device="left")).devices] == [
        "left"
    ]
    assert main(["process", str(named), "--device", "right"]) == 2
    assert "is not one of the devices in the file (left)" in capsys.readouterr().err
    bare = tmp_path / "walk.csv"
    bare.write_text(
        "time_s,Acc_X,Acc_Y,Acc_Z,Gyro_X,Gyro_Y,Gyro_Z\n"
        + "\n".join(f"{x:.2f},0,0,9.81,0,0,0" for x in t)
        + "\n"
    )
    assert [d.device for d in open_source(str(bare), InputOptions(device="right")).devices] == [
        "right"
    ]


def test_devices_of_one_file_keep_its_time_base_and_far_apart_starts_are_said(tmp_path):
    """Two devices in one file (a device column), the right one's rows from 30 s on: its times
    stay 30 s after the left's (each had started at 0), and a start that far apart is said."""
    rows = [f"left,{k / 100:.2f},0,0,9.81,0,0,0" for k in range(300)]
    rows += [f"right,{30 + k / 100:.2f},0,0,9.81,0,0,0" for k in range(300)]
    path = tmp_path / "two.csv"
    path.write_text("device,time_s,Acc_X,Acc_Y,Acc_Z,Gyro_X,Gyro_Y,Gyro_Z\n" + "\n".join(rows))
    src = open_source(str(path))
    first = {
        b.device: float(b.t_s[0]) for b in reversed(list(src.items())) if isinstance(b, SampleBlock)
    }
    assert first == {"left": 0.0, "right": pytest.approx(30.0)}
    (said,) = [w for w in src.warnings if "starts 30.0 s after left" in w]
    assert "kept apart" in said


def test_groups_timed_by_their_own_clocks_keep_their_own_starts(tmp_path):
    """Two feet in groups of one file, each with its own time column (its own clock, 6.3 s
    apart on them, the rows simultaneous): each from its own first sample, as the rows go.
    Put on one time base the right foot was 6.3 s late and the both-feet figures refused."""
    head = "Right Foot,,,,,,,Left Foot,,,,,,\n" + ",".join(
        ["Time (ms)", "AccX", "AccY", "AccZ", "GyroX", "GyroY", "GyroZ"] * 2
    )
    rows = [f"{50121 + 10 * k},0,0,1,0,0,0,{43848 + 10 * k},0,0,1,0,0,0" for k in range(300)]
    path = tmp_path / "feet.csv"
    path.write_text(head + "\n" + "\n".join(rows) + "\n")
    src = open_source(str(path), InputOptions(acc_unit="g"))
    first = {}
    for b in src.items():
        if isinstance(b, SampleBlock):
            first.setdefault(b.device, float(b.t_s[0]))
    assert first == {"Right Foot": 0.0, "Left Foot": 0.0}
    assert not any("starts" in w for w in src.warnings)


def test_a_blank_line_after_every_row_is_no_row_and_lines_keep_their_numbers(tmp_path):
    """A file written with a blank line after every row (CRLF CRLF) read as "no numeric data
    rows found after the header". Blank lines are no rows; a message names the line of the
    file, blank lines counted."""
    rows = [f"{k / 100:.2f},0,0,9.81,0,0,0" for k in range(300)]
    plain = tmp_path / "plain.csv"
    plain.write_text("t,ax,ay,az,gx,gy,gz\n" + "\n".join(rows) + "\n")
    spaced = tmp_path / "spaced.csv"
    spaced.write_bytes(("t,ax,ay,az,gx,gy,gz\r\n\r\n" + "\r\n\r\n".join(rows) + "\r\n").encode())
    a = [b for b in open_source(str(plain)).items() if isinstance(b, SampleBlock)]
    b = [b for b in open_source(str(spaced)).items() if isinstance(b, SampleBlock)]
    np.testing.assert_array_equal(
        np.concatenate([x.t_s for x in a]), np.concatenate([x.t_s for x in b])
    )
    bad = rows[:]
    bad[100] = "0.50,0,0,9.81,0,0,0"  # back in time: row 101, line 3 + 2 × 100 of the file
    spaced.write_bytes(("t,ax,ay,az,gx,gy,gz\r\n\r\n" + "\r\n\r\n".join(bad) + "\r\n").encode())
    with pytest.raises(InputError, match=r"line 203: t 0\.5 goes back in time"):
        open_source(str(spaced))


def test_side_suffixes_are_two_devices_and_another_sensor_s_columns_are_said(tmp_path):
    """acc_x_L … gyr_z_R: the right side's columns were dropped without a word and the L read
    as an unknown unit; they are a left and a right device. A second sensor's columns named
    acc2_x … (no device for them) are not read, and a warning names them."""
    rows = "\n".join(f"{k / 100:.2f}" + ",0,0,9.81,0,0,0" * 2 for k in range(300))
    sides = tmp_path / "feet.csv"
    names = [f"{s}_{a}_{side}" for side in "LR" for s in ("acc", "gyr") for a in "xyz"]
    sides.write_text("time," + ",".join(names) + "\n" + rows + "\n")
    src = open_source(str(sides))
    assert [(d.device, d.side) for d in src.devices] == [("left", "left"), ("right", "right")]
    assert not any("unit l not known" in w for w in src.warnings), src.warnings
    two = tmp_path / "two.csv"
    names = [f"{s}{n}_{a}" for n in ("", "2") for s in ("acc", "gyr") for a in "xyz"]
    two.write_text("time," + ",".join(names) + "\n" + rows + "\n")
    src = open_source(str(two))
    assert len(src.devices) == 1
    (said,) = [w for w in src.warnings if "look like another sensor's" in w]
    assert "acc2_x, acc2_y, acc2_z, gyr2_x, gyr2_y, gyr2_z" in said


def test_raw_counts_are_named_as_raw_counts(tmp_path):
    """An MPU6050's int16 counts: the gyro's 32768 read "looks like deg/s read as rad/s (use
    --gyro-unit deg/s)", the option already given. Whole numbers that large are raw counts."""
    rows = "\n".join(
        f"{k / 100:.2f},-6040,120,16384,{(k * 97) % 65536 - 32768},5,-3" for k in range(300)
    )
    path = tmp_path / "mpu.csv"
    path.write_text("t,ax,ay,az,gx,gy,gz\n" + rows + "\n")
    with pytest.raises(
        InputError, match=r"line 2: ax = -6040 m/s² .*whole numbers, as a chip's raw counts"
    ):
        open_source(str(path))
    with pytest.raises(
        InputError,
        match=r"gx, gy, gz: the angular rate reaches 32768 deg/s; the values are whole numbers",
    ):
        open_source(
            str(path),
            InputOptions(acc_unit="mg", gyro_unit="deg/s", units_given=frozenset({"acc", "gyro"})),
        )


def test_gravity_free_acceleration_is_said_to_hold_no_gravity(tmp_path, capsys):
    """A phone's linear acceleration (gravity removed) at the ankle: its rest read 1.22 m/s²,
    "it looks like g (use --acc-unit g)", and with that the strides came out 14.8 m. Readings
    whose mean is far below their magnitude hold no gravity, and the error says so."""
    from shimmerlive.cli import main
    from tests.paths import SAMPLE_RECORDING

    blocks = [b for b in open_source(str(SAMPLE_RECORDING)).items() if isinstance(b, SampleBlock)]
    t = np.concatenate([b.t_s for b in blocks])
    acc = np.concatenate([b.channels["accel_wr"] for b in blocks])
    gyro = np.concatenate([b.channels["gyro"] for b in blocks])
    kernel = np.ones(51) / 51  # a second's mean: the gravity a phone's fusion takes out
    gravity = np.column_stack([np.convolve(acc[:, k], kernel, mode="same") for k in range(3)])
    path = tmp_path / "linear.csv"
    np.savetxt(path, np.column_stack([t, acc - gravity, gyro]), delimiter=",", fmt="%.6f",
               header="t,ax,ay,az,gx,gy,gz", comments="")  # fmt: skip
    assert main(["process", str(path), "--placement", "ankle"]) == 3
    err = capsys.readouterr().err
    assert "the readings hold no gravity" in err and "looks like g" not in err
