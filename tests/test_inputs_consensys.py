"""Consensys CSV input: header parsing, devices, units, CAL/UNCAL, errors."""

from __future__ import annotations

import numpy as np
import pytest

from shimmerlive.errors import InputError, UsageError
from shimmerlive.records import LinkGap, SampleBlock
from shimmerlive.sources.base import InputOptions
from shimmerlive.sources.consensys import ConsensysSource, split_column_name
from shimmerlive.sources.detect import detect_format, open_source
from tests import _sd_fixtures as fx

IMU = ["Accel_LN_X", "Accel_LN_Y", "Accel_LN_Z", "Accel_WR_X", "Accel_WR_Y", "Accel_WR_Z"]
IMU += ["Gyro_X", "Gyro_Y", "Gyro_Z", "Mag_X", "Mag_Y", "Mag_Z"]
UNITS = ["m/(s^2)"] * 6 + ["deg/s"] * 3 + ["local_flux"] * 3

FIRST = [*fx.FIRST_LN, *fx.FIRST_WR, *fx.FIRST_GYRO, *fx.FIRST_MAG]


def _consensys(
    device: str,
    rows: list[list[object]],
    *,
    channels: list[str],
    units: list[str],
    sep: str = "\t",
    fmt: str = "CAL",
    newline: str = "\r\n",
    sep_line: bool = True,
) -> str:
    lines = [f'"sep={sep}"'] if sep_line else []
    lines.append(sep.join(f"{device}_{c}_{fmt}" for c in channels) + sep)
    lines.append(sep.join(units) + sep)
    lines += [
        sep.join(repr(float(v)) if isinstance(v, float) else str(v) for v in r) + sep for r in rows
    ]
    return newline.join(lines) + newline


def _write(tmp_path, text: str, name: str = "Session1_Shimmer_952D_Calibrated_SD.csv") -> str:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8", newline="")
    return str(p)


def _all(src):
    out = {}
    for b in src.items():
        if not isinstance(b, SampleBlock):  # a link gap (a hole in the time column)
            continue
        d = out.setdefault(b.device, {"t": [], "seq": [], **{k: [] for k in b.channels}})
        d["t"].append(b.t_s)
        d["seq"].append(b.seq)
        for k, v in b.channels.items():
            d[k].append(v)
    return {dev: {k: np.concatenate(v) for k, v in d.items()} for dev, d in out.items()}


@pytest.mark.parametrize(
    "name, expected",
    [
        ("Shimmer_952D_Accel_LN_X_CAL", ("Shimmer_952D", "Accel_LN_X", True)),
        ("S_PPG_PPG_A13_CAL", ("S_PPG", "PPG_A13", True)),
        ("My_Left_Foot_Gyro_Z_UNCAL", ("My_Left_Foot", "Gyro_Z", False)),
        ("RWrist_Timestamp_Unix_CAL", ("RWrist", "Timestamp_Unix", True)),
        ("Shimmer_820D_ECG_LA-RA_24BIT_CAL", ("Shimmer_820D", "ECG_LA-RA_24BIT", True)),
        ("Shimmer_40AC_Battery_CAL", ("Shimmer_40AC", "Battery", True)),
        ("acc_x", None),
        ("Timestamp_CAL", None),  # no device part
    ],
)
def test_split_column_name(name, expected):
    assert split_column_name(name) == expected


def test_calibrated_export_with_the_public_values(tmp_path):
    channels = ["Timestamp", *IMU, "Battery"]
    units = ["ms", *UNITS, "mV"]
    rows = [[0.0, *FIRST, fx.FIRST_BATTERY_MV], [13.671875, *FIRST, 4160.0]]
    path = _write(tmp_path, _consensys("Shimmer_952D", rows, channels=channels, units=units))
    src = open_source(path)
    assert src.format == "consensys"
    data = _all(src)["Shimmer_952D"]
    np.testing.assert_allclose(data["accel_ln"][0], fx.FIRST_LN, rtol=0, atol=1e-9)
    np.testing.assert_allclose(data["accel_wr"][0], fx.FIRST_WR, rtol=0, atol=1e-9)
    np.testing.assert_allclose(data["gyro"][0], fx.FIRST_GYRO, rtol=0, atol=1e-9)
    np.testing.assert_allclose(data["mag"][0], fx.FIRST_MAG, rtol=0, atol=1e-9)
    np.testing.assert_allclose(data["battery"], [fx.FIRST_BATTERY_MV, 4160.0])
    np.testing.assert_allclose(data["t"], [0.0, 448 / 32768])
    assert data["seq"].tolist() == [0, 1]
    assert src.devices[0].sample_rate_hz == pytest.approx(32768 / 448)
    assert src.warnings == []


def test_a_decimal_comma_export_reads_the_same_values(tmp_path):
    """A locale with decimal commas exports `sep=;` and 0,0: it was "Timestamp_CAL is not a
    number ('0,0')", and --input-format csv was refused as a Consensys export."""
    channels = ["Timestamp", *IMU, "Battery"]
    units = ["ms", *UNITS, "mV"]
    rows = [[0.0, *FIRST, fx.FIRST_BATTERY_MV], [13.671875, *FIRST, 4160.0]]
    dot = _consensys("Shimmer_952D", rows, channels=channels, units=units, sep=";")
    comma = "\n".join(
        line if i < 3 else line.replace(".", ",") for i, line in enumerate(dot.split("\n"))
    )
    assert "0,0;" in comma
    want = _all(open_source(_write(tmp_path, dot, "dot.csv")))
    src = open_source(_write(tmp_path, comma, "comma.csv"))
    assert src.format == "consensys" and src.warnings == []
    got = _all(src)
    for key, values in want["Shimmer_952D"].items():
        np.testing.assert_array_equal(got["Shimmer_952D"][key], values)


def test_same_values_as_the_sd_log_of_the_same_records(tmp_path):
    (tmp_path / "000").write_bytes(fx.sd_file())
    sd = open_source(str(tmp_path / "000"))
    block = next(iter(sd.items()))
    channels = ["Timestamp", *IMU, "Battery"]
    units = ["ms", *UNITS, "mV"]
    rows = []
    for i in range(len(block)):
        vals = [*block.channels["accel_ln"][i], *block.channels["accel_wr"][i]]
        vals += [*block.channels["gyro"][i], *block.channels["mag"][i]]
        rows.append([block.t_s[i] * 1000, *map(float, vals), float(block.channels["battery"][i])])
    csv_src = open_source(
        _write(tmp_path, _consensys("Shimmer_952D", rows, channels=channels, units=units, sep=","))
    )
    data = _all(csv_src)["Shimmer_952D"]
    for k in ("accel_ln", "accel_wr", "gyro", "mag", "battery"):
        np.testing.assert_allclose(data[k], block.channels[k], rtol=0, atol=1e-12)


def test_several_devices_with_underscores_in_one_file(tmp_path):
    names = ["Timestamp_Unix", "Accel_LN_X", "Accel_LN_Y", "Accel_LN_Z", "PPG_A13"]
    header = ";".join(f"S_PPG_{c}_CAL" for c in names)
    header += ";" + ";".join(f"Left_Foot_2_{c}_CAL" for c in ["Timestamp", *IMU[6:9]])
    units = ";".join(["ms", "m/(s^2)", "m/(s^2)", "m/(s^2)", "mV", "ms", "deg/s", "deg/s", "deg/s"])
    rows = [
        "1.595933810034E12;1;2;3;1500;0;10;20;30",
        "1.595933810054E12;1;2;3;1501;20;11;21;31",
        "1.595933810074E12;1;2;3;1502;;;;",
    ]
    text = "\n".join(['"sep=;"', header + ";", units + ";", *[r + ";" for r in rows]]) + "\n"
    src = open_source(_write(tmp_path, text))
    assert [d.device for d in src.devices] == ["S_PPG", "Left_Foot_2"]
    data = _all(src)
    np.testing.assert_allclose(data["S_PPG"]["t"], [0.0, 0.02, 0.04], atol=1e-9)
    np.testing.assert_allclose(data["S_PPG"]["ppg_a13"], [1500, 1501, 1502])
    assert "gyro" not in data["S_PPG"]
    np.testing.assert_allclose(data["Left_Foot_2"]["gyro"], [[10, 20, 30], [11, 21, 31]])
    np.testing.assert_allclose(data["Left_Foot_2"]["t"], [0.0, 0.02])
    assert any("1 rows without a timestamp" in w for w in src.warnings)
    assert src.devices[1].side == "left"
    # --device picks one device of a multi-device file
    one = open_source(src.path, InputOptions(device="Left_Foot_2"))
    assert [d.device for d in one.devices] == ["Left_Foot_2"]
    with pytest.raises(UsageError, match="--device Right is not one of the devices"):
        open_source(src.path, InputOptions(device="Right"))


def test_uncalibrated_export_uses_default_calibration_and_raw_ticks(tmp_path):
    channels = ["Timestamp", "Accel_LN_X", "Accel_LN_Y", "Accel_LN_Z", "Battery"]
    units = ["no_units"] * 5
    # raw 24-bit ticks that wrap
    t0 = (1 << 24) - 640
    rows = [[t0, 1953, 1925, 1904, 2846], [(t0 + 640) % (1 << 24), 2253, 2253, 2253, 2846]]
    path = _write(
        tmp_path, _consensys("Shimmer_E2A0", rows, channels=channels, units=units, fmt="UNCAL")
    )
    src = open_source(path)
    data = _all(src)["Shimmer_E2A0"]
    np.testing.assert_allclose(data["t"], [0.0, 640 / 32768])
    u = np.array([1953, 1925, 1904]) - 2253.0  # LN default b = 2253, k = 92, R swaps X/Y
    np.testing.assert_allclose(data["accel_ln"][0], [-u[1] / 92, -u[0] / 92, -u[2] / 92])
    np.testing.assert_allclose(data["accel_ln"][1], [0, 0, 0], atol=1e-12)
    assert data["battery"][0] == pytest.approx(fx.FIRST_BATTERY_MV)
    assert any("default calibration" in w for w in src.warnings)


def test_calibrated_column_wins_over_uncalibrated(tmp_path):
    cols = ["Timestamp_CAL", "Gyro_X_UNCAL", "Gyro_Y_UNCAL", "Gyro_Z_UNCAL"]
    cols += ["Gyro_X_CAL", "Gyro_Y_CAL", "Gyro_Z_CAL"]
    header = "\t".join(f"D_{c}" for c in cols)
    units = "\t".join(["ms", "no_units", "no_units", "no_units", "deg/s*", "deg/s*", "deg/s*"])
    text = f'"sep=\t"\n{header}\t\n{units}\t\n0\t100\t200\t300\t1.5\t2.5\t3.5\t\n'
    text += "20\t100\t200\t300\t1.5\t2.5\t3.5\t\n"
    src = open_source(_write(tmp_path, text))
    data = _all(src)["D"]
    np.testing.assert_allclose(data["gyro"][0], [1.5, 2.5, 3.5])
    assert src.devices[0].extra["default_calibration"] == "gyro"  # the trailing '*'
    assert not any("default calibration" in w for w in src.warnings)


def test_detected_without_sep_line(tmp_path):
    text = _consensys(
        "Shimmer_40AC",
        [[0, 1, 2, 3], [10, 1, 2, 3]],
        channels=["Timestamp", *IMU[:3]],
        units=["ms", *UNITS[:3]],
        sep=",",
        sep_line=False,
    )
    path = _write(tmp_path, text)
    assert detect_format(path) == "consensys"
    assert _all(open_source(path))["Shimmer_40AC"]["accel_ln"].shape == (2, 3)


def test_truncated_last_row_is_dropped_with_a_warning(tmp_path):
    text = _consensys(
        "S",
        [[0, 1, 2, 3], [10, 1, 2, 3]],
        channels=["Timestamp", *IMU[:3]],
        units=["ms", *UNITS[:3]],
        sep=",",
        newline="\n",
    )
    text += "20,1,2"  # cut mid-row, no newline
    src = ConsensysSource(_write(tmp_path, text))
    assert len(_all(src)["S"]["t"]) == 2
    assert len(src.warnings) == 1 and "line 6" in src.warnings[0]
    assert "truncated" in src.warnings[0]


def test_bad_row_in_the_middle_is_an_error(tmp_path):
    rows = [[0, 1, 2, 3], [10, 1, "x?", 3], [20, 1, 2, 3]]
    text = _consensys("S", rows, channels=["Timestamp", *IMU[:3]], units=["ms", *UNITS[:3]])
    with pytest.raises(InputError, match=r"line 5: S_Accel_LN_Y_CAL is not a number"):
        open_source(_write(tmp_path, text))


def test_mislabelled_files(tmp_path):
    generic = '"sep=,"\ntime,acc_x,acc_y,acc_z,\ns,g,g,g,\n0,1,2,3,\n'
    with pytest.raises(InputError, match=r"line 2: column names do not follow"):
        open_source(_write(tmp_path, generic, "a.csv"))
    wrong_unit = _consensys(
        "S", [[0, 1, 2, 3]], channels=["Timestamp", *IMU[:3]], units=["ms", "no_units"] * 2
    )
    with pytest.raises(InputError, match=r"line 3: S_Accel_LN_X_CAL is marked calibrated"):
        open_source(_write(tmp_path, wrong_unit, "b.csv"))
    backwards = _consensys(
        "S",
        [[0, 1, 2, 3], [10, 1, 2, 3], [5, 1, 2, 3]],
        channels=["Timestamp", *IMU[:3]],
        units=["ms", *UNITS[:3]],
    )
    with pytest.raises(InputError, match=r"line 6: S_Timestamp_CAL does not increase"):
        open_source(_write(tmp_path, backwards, "c.csv"))
    no_time = _consensys("S", [[1, 2, 3]], channels=IMU[:3], units=UNITS[:3])
    with pytest.raises(InputError, match="no Timestamp column"):
        open_source(_write(tmp_path, no_time, "d.csv"))
    binary = tmp_path / "e.csv"
    binary.write_bytes(b"\x00\x01\x02" * 100)
    with pytest.raises(InputError, match="binary"):
        open_source(str(binary), InputOptions(input_format="consensys"))


def test_host_unix_times_with_repeats_are_put_on_the_constant_rate(tmp_path):
    # Consensys exports of streamed data carry host times in whole ms: jitter and repeats
    rng = np.random.default_rng(3)
    n = 400
    true_ms = 1.595933810034e12 + np.arange(n) * 1000 / 51.2
    host_ms = np.round(true_ms + rng.uniform(0, 12, n))
    host_ms[7] = host_ms[6]  # a repeated time, as in real exports
    rows = [[f"{t:.12E}", 1.0, 2.0, 3.0] for t in host_ms]
    text = _consensys(
        "Shimmer_40AC",
        rows,
        channels=["Timestamp_Unix", *IMU[:3]],
        units=["ms", *UNITS[:3]],
        sep=";",
    )
    src = open_source(_write(tmp_path, text))
    d = _all(src)["Shimmer_40AC"]
    assert np.all(np.diff(d["t"]) > 0)
    assert src.devices[0].sample_rate_hz == pytest.approx(51.2, rel=2e-3)
    assert np.max(np.abs(d["t"] - (true_ms - true_ms[0]) / 1000)) < 0.015
    assert any("Unix times in whole ms (jittery or repeated)" in w for w in src.warnings)


def test_formatted_unix_time_alone(tmp_path):
    header = (
        "GSR_Timestamp_FormattedUnix_CAL,GSR_Accel_LN_X_CAL,GSR_Accel_LN_Y_CAL,GSR_Accel_LN_Z_CAL,"
    )
    units = "yyyy/mm/dd hh:mm:ss.000,m/(s^2),m/(s^2),m/(s^2),"
    rows = [f"2020/07/28 10:56:50.{ms:03d},1,2,3," for ms in (0, 100, 200, 300)]
    text = "\n".join(['"sep=,"', header, units, *rows]) + "\n"
    src = open_source(_write(tmp_path, text))
    np.testing.assert_allclose(_all(src)["GSR"]["t"], [0.0, 0.1, 0.2, 0.3], atol=1e-9)
    bad = text.replace("2020/07/28 10:56:50.200", "yesterday")
    with pytest.raises(InputError, match="line 6: GSR_Timestamp_FormattedUnix_CAL is not a date"):
        open_source(_write(tmp_path, bad, "bad.csv"))


def test_missing_units_row_and_nan_values_are_reported(tmp_path):
    rows = [[0, 1, 2, 3], [10, "NaN", 2, 3], [20, 1, 2, 3]]
    text = _consensys("S", rows, channels=["Timestamp", *IMU[:3]], units=["ms", *UNITS[:3]])
    lines = text.split("\r\n")
    no_units = "\r\n".join(lines[:2] + lines[3:])  # the units row dropped
    src = ConsensysSource(_write(tmp_path, no_units, "a.csv"))
    data = _all(src)["S"]
    assert len(data["t"]) == 3  # no data row is taken for the units row
    np.testing.assert_allclose(data["t"], [0.0, 0.01, 0.02])
    assert len(src.warnings) == 2, src.warnings
    assert "line 3: no units row" in src.warnings[0]
    assert "1 row with empty or non-finite IMU values (first at line 4)" in src.warnings[1]
    complete = ConsensysSource(_write(tmp_path, text, "b.csv"))
    _all(complete)
    assert len(complete.warnings) == 1
    assert "(first at line 5)" in complete.warnings[0]


def test_a_gap_in_the_device_timestamps_counts_its_samples_as_lost(tmp_path):
    """A 5 s hole in a Consensys export's device Timestamp was 0 samples lost, with no
    warning (the generic CSV reader warned and counted them)."""
    t_ms = [k * 1000 / 51.2 for k in range(300)]
    t_ms = t_ms[:100] + [v + 5000.0 for v in t_ms[100:]]  # 256 samples lost after row 100
    rows = [[v, 0.1, 0.2, 9.8] for v in t_ms]
    text = _consensys("S", rows, channels=["Timestamp", *IMU[:3]], units=["ms", *UNITS[:3]])
    src = ConsensysSource(_write(tmp_path, text))
    seq = _all(src)["S"]["seq"]
    assert seq[99] == 99 and seq[100] == 100 + 256 and seq[-1] == 299 + 256
    assert any("Timestamp_CAL skips samples once (256 samples missing" in w for w in src.warnings)
    (gap,) = [i for i in src.items() if isinstance(i, LinkGap)]  # over 0.5 s: a link gap
    assert gap.lost_samples == 256 and gap.kind == "link"
