"""``shimmerlive export``: any input to calibrated CSV or .mcap; exit codes and messages."""

from __future__ import annotations

import csv
import os

import numpy as np
import pytest

from shimmerlive.cli import main
from shimmerlive.records import SampleBlock
from shimmerlive.sources.base import InputOptions
from shimmerlive.sources.detect import open_source
from tests import _sd_fixtures as fx
from tests.paths import GAITMAP_DIR

GAITMAP = str(GAITMAP_DIR / "imu_sample.csv")


def _sd(tmp_path, records=None) -> str:
    p = tmp_path / "000"
    p.write_bytes(fx.sd_file(records))
    return str(p)


def _samples(src) -> dict[str, dict[str, np.ndarray]]:
    out: dict[str, dict[str, list[np.ndarray]]] = {}
    for b in src.items():
        if isinstance(b, SampleBlock):
            d = out.setdefault(b.device, {"t": [], **{k: [] for k in b.channels}})
            d["t"].append(b.t_s)
            for k, v in b.channels.items():
                d.setdefault(k, []).append(v)
    return {dev: {k: np.concatenate(v) for k, v in d.items()} for dev, d in out.items()}


def test_sd_log_to_csv(tmp_path, capsys):
    out = tmp_path / "out.csv"
    assert main(["export", _sd(tmp_path), "-o", str(out)]) == 0
    assert "Shimmer_952D: 2 samples" in capsys.readouterr().out
    with out.open(encoding="utf-8", newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0][:5] == ["device", "time_s", "Accel_LN_X", "Accel_LN_Y", "Accel_LN_Z"]
    assert rows[0][-1] == "Battery"
    assert rows[1][:3] == ["", "s", "m/s²"]
    assert rows[1][rows[0].index("Gyro_X")] == "deg/s"
    assert rows[1][rows[0].index("Battery")] == "mV"
    assert len(rows) == 4
    first = dict(zip(rows[0], rows[2], strict=True))
    assert first["device"] == "Shimmer_952D"
    assert float(first["time_s"]) == 0.0
    assert float(first["Accel_LN_X"]) == pytest.approx(fx.FIRST_LN[0], abs=1e-12)
    assert float(first["Gyro_Z"]) == pytest.approx(fx.FIRST_GYRO[2], abs=1e-12)
    assert float(first["Battery"]) == pytest.approx(fx.FIRST_BATTERY_MV, abs=1e-9)
    assert float(rows[3][1]) == pytest.approx(448 / 32768)


def test_csv_export_reads_back_through_the_generic_reader(tmp_path):
    bodies = (fx.RECORD_1[3:], fx.RECORD_2[3:])
    records = [(1000 + 448 * i).to_bytes(3, "little") + bodies[i % 2] for i in range(10)]
    sd = _sd(tmp_path, records)
    out = tmp_path / "out.csv"
    assert main(["export", sd, "-o", str(out), "--quiet"]) == 0
    back = open_source(str(out))
    assert back.format == "csv"
    orig = _samples(open_source(sd))["Shimmer_952D"]
    again = _samples(back)["Shimmer_952D"]
    for k in ("t", "accel_ln", "accel_wr", "gyro", "mag", "battery"):
        np.testing.assert_allclose(again[k], orig[k], rtol=1e-13, atol=1e-12)


def test_sd_log_to_mcap_replays_the_calibrated_samples(tmp_path):
    out = tmp_path / "out.mcap"
    assert main(["export", _sd(tmp_path), "-o", str(out), "--quiet"]) == 0
    rec = open_source(str(out))
    assert rec.format == "mcap"
    info = rec.devices[0]
    assert info.device == "Shimmer_952D"
    assert info.sample_rate_hz == pytest.approx(32768 / 448)
    assert info.extra["source_format"] == "shimmer-sd"
    got = _samples(rec)["Shimmer_952D"]
    np.testing.assert_allclose(got["accel_ln"][0], fx.FIRST_LN, atol=1e-9)
    np.testing.assert_allclose(got["gyro"][0], fx.FIRST_GYRO, atol=1e-9)
    np.testing.assert_allclose(got["t"], [0.0, 448 / 32768])


@pytest.mark.skipif(not os.path.exists(GAITMAP), reason="gaitmap example data not present")
def test_gaitmap_export_resampled_two_devices(tmp_path):
    out = tmp_path / "walk.csv"
    args = ["export", GAITMAP, "-o", str(out), "--rate", "204.8", "--resample", "51.2", "--quiet"]
    assert main(args) == 0
    back = _samples(open_source(str(out)))
    assert sorted(back) == ["left_sensor", "right_sensor"]
    assert all(len(d["t"]) == 1982 for d in back.values())
    direct = _samples(open_source(GAITMAP, InputOptions(rate_hz=204.8, resample_hz=51.2)))
    np.testing.assert_allclose(
        back["right_sensor"]["gyro"], direct["right_sensor"]["gyro"], rtol=1e-12, atol=1e-9
    )
    # another make's accelerometer stays a generic one: exported as Accel_LN_X it read back as
    # a Shimmer3's, and the default preset's heel-strike model came on (other strides)
    assert out.read_text().splitlines()[0].split(",")[2:5] == ["Acc_X", "Acc_Y", "Acc_Z"]
    from shimmerlive.records import samples_are_points

    assert not any(samples_are_points(d) for d in open_source(str(out)).devices)
    assert not any(
        samples_are_points(d) for d in open_source(GAITMAP, InputOptions(rate_hz=204.8)).devices
    )


@pytest.mark.parametrize(
    "argv, code, message",
    [
        (["export", "{tmp}/missing.csv", "-o", "{tmp}/o.csv"], 3, "missing.csv: no such file"),
        (["export", "{sd}", "-o", "{tmp}/o.txt"], 2, "must end in .csv or .mcap"),
        (["export", "{sd}", "-o", "{tmp}/o.csv", "--csv-acc", "a,b"], 2, "three column names"),
        (["export", "{sd}", "-o", "{tmp}/o.csv", "--resample", "-3"], 2, "positive rate"),
        (["export", "{bad}", "-o", "{tmp}/o.csv"], 3, "no numeric data rows"),
        (["export", "{sd}", "-o", "{tmp}/o.csv", "--input-format", "consensys"], 3, "binary"),
    ],
    ids=["missing", "extension", "columns", "resample", "not-data", "mislabelled"],
)
def test_errors_are_one_line_with_exit_codes(tmp_path, capsys, argv, code, message):
    bad = tmp_path / "notes.csv"
    bad.write_text("hello,world\nthis is,not data\n", encoding="utf-8")
    subst = {"{tmp}": str(tmp_path), "{sd}": _sd(tmp_path), "{bad}": str(bad)}
    args = []
    for a in argv:
        for k, v in subst.items():
            a = a.replace(k, v)
        args.append(a)
    assert main(args) == code
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err
    assert len([ln for ln in err.splitlines() if ln.startswith("shimmerlive: error")]) == 1


def test_truncated_input_exports_what_is_there_with_a_warning(tmp_path, capsys):
    p = tmp_path / "001"
    p.write_bytes(fx.sd_file()[:-5])
    out = tmp_path / "o.csv"
    assert main(["export", str(p), "-o", str(out)]) == 0
    captured = capsys.readouterr()
    assert "warning" in captured.err and "truncated" in captured.err
    assert "1 sample" in captured.out and "1 samples" not in captured.out
    assert len(out.read_text(encoding="utf-8").splitlines()) == 3


def test_damaged_mcap_is_read_by_the_recording_reader(tmp_path):
    from shimmerlive.errors import InputError

    p = tmp_path / "broken.mcap"
    p.write_bytes(bytes(range(256)) * 3)
    with pytest.raises(InputError, match="MCAP"):
        open_source(str(p))


def test_input_options_from_the_command_line():
    import argparse

    from shimmerlive.commands._input_options import add_input_options, input_options_from_args
    from shimmerlive.errors import UsageError

    parser = argparse.ArgumentParser()
    add_input_options(parser)
    args = parser.parse_args(
        ["--csv-acc", "ax, ay ,az", "--rate", "204.8", "--gyro-unit", "rad/s", "--device", "L"]
    )
    opts = input_options_from_args(args)
    assert opts == InputOptions(
        csv_acc=("ax", "ay", "az"),
        rate_hz=204.8,
        gyro_unit="rad/s",
        device="L",
        units_given=frozenset({"gyro"}),  # named: it wins over a file's own unit
    )
    both = parser.parse_args(["--rate", "100", "--csv-time", "t"])
    with pytest.raises(UsageError, match="exclude each other"):
        input_options_from_args(both)


def test_placement_option_reaches_the_devices_and_the_exported_recording(tmp_path):
    sd = _sd(tmp_path)
    assert open_source(sd).devices[0].placement == ""  # an SD log does not say
    ankle = InputOptions(placement="ankle", resample_hz=51.2)
    assert [d.placement for d in open_source(sd, ankle).devices] == ["ankle"]
    out = tmp_path / "out.mcap"
    assert main(["export", sd, "-o", str(out), "--placement", "foot", "--quiet"]) == 0
    assert open_source(str(out)).devices[0].placement == "foot"
    with pytest.raises(SystemExit) as info:
        main(["export", sd, "-o", str(out), "--placement", "wrist"])
    assert info.value.code == 2


def test_exported_recording_replays_without_a_raw_channel_warning(tmp_path):
    out = tmp_path / "out.mcap"
    assert main(["export", _sd(tmp_path), "-o", str(out), "--quiet"]) == 0
    rec = open_source(str(out))
    assert rec.plan == {"Shimmer_952D": "calibrated"}  # type: ignore[attr-defined]
    assert rec.warnings == []


def test_a_recording_s_mcap_export_says_once_that_the_raw_bytes_stay_behind(tmp_path, capsys):
    """``export LIVE.mcap -o OUT.mcap`` keeps the calibrated samples only; it said nothing, and
    every later read of OUT.mcap warned per unit "it has no raw channel". The export says it
    once; its replay does not."""
    from tests.paths import SAMPLE_RECORDING

    out = tmp_path / "copy.mcap"
    assert main(["export", str(SAMPLE_RECORDING), "-o", str(out), "--quiet"]) == 0
    assert "the raw bytes the units sent are not copied" in capsys.readouterr().err
    rec = open_source(str(out))
    assert rec.plan == {"right": "calibrated"}  # type: ignore[attr-defined]
    assert rec.warnings == []


def test_csv_export_keeps_the_placement_for_the_analysis(tmp_path):
    out = tmp_path / "out.csv"
    sd = _sd(tmp_path)
    assert main(["export", sd, "-o", str(out), "--placement", "ankle", "--quiet"]) == 0
    with out.open(encoding="utf-8", newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0][-1] == "placement" and rows[1][-1] == ""
    assert {r[-1] for r in rows[2:]} == {"ankle"}
    back = open_source(str(out))
    assert [d.placement for d in back.devices] == ["ankle"]
    orig = _samples(open_source(sd))["Shimmer_952D"]
    again = _samples(back)["Shimmer_952D"]
    assert set(again) == set(orig)  # the placement column is not read as a channel
    np.testing.assert_allclose(again["gyro"], orig["gyro"], rtol=1e-13, atol=1e-12)
    plain = tmp_path / "plain.csv"  # an SD log does not say where it sat: no column
    assert main(["export", sd, "-o", str(plain), "--quiet"]) == 0
    assert "placement" not in plain.read_text(encoding="utf-8").splitlines()[0]


def test_a_csv_export_says_the_labels_stay_behind(tmp_path, capsys):
    """The CSV holds samples only: exporting a labelled recording to it says so (process of the
    CSV names the walks walk 1 … without targets, with nothing to say why)."""
    from tests.test_sample_recording import SAMPLES

    out = tmp_path / "x.csv"
    assert main(["export", str(SAMPLES / "demo.mcap"), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "1 session labels" in err and "are not in it" in err


@pytest.mark.skipif(not os.path.exists(GAITMAP), reason="gaitmap example data not present")
def test_every_file_source_tells_how_many_samples_it_holds(tmp_path):
    """The progress line of ``process`` showed no share done for a CSV, an SD log or a
    BIDS-motion input: only a recording told its sample count."""
    from shimmerlive.commands.process import _total_samples

    bids, exported = tmp_path / "bids", tmp_path / "gaitmap.csv"
    rate = ["--rate", "204.8"]
    assert main(["export", GAITMAP, *rate, "--format", "bids-motion", "-o", str(bids)]) == 0
    assert main(["export", GAITMAP, *rate, "-o", str(exported)]) == 0
    inputs = [
        (GAITMAP, InputOptions(rate_hz=204.8)),
        (str(exported), InputOptions()),
        (_sd(tmp_path), InputOptions()),
        (str(sorted(bids.rglob("*_motion.tsv"))[0]), InputOptions()),
    ]
    for path, options in inputs:
        src = open_source(path, options)
        held = sum(len(b) for b in src.items() if isinstance(b, SampleBlock))
        assert held > 0 and _total_samples(src) == held, path
    resampled = open_source(GAITMAP, InputOptions(rate_hz=204.8, resample_hz=51.2))
    held = sum(len(b) for b in resampled.items() if isinstance(b, SampleBlock))
    assert _total_samples(resampled) == pytest.approx(held, rel=0.01)


def test_a_two_unit_export_keeps_the_units_on_one_time_base(tmp_path):
    """Two units whose clocks start 0.39 s apart and drift ±40 ppm, with host receive times
    (a live recording of two feet). The CSV's ``time_s`` puts both on one time base, so the
    file read back gives the recording's step and support times; each unit's time from its own
    first sample had put the feet 0.39 s apart (every step time off by it, with no word)."""
    from shimmerlive.compose import default_assessor
    from shimmerlive.pipeline.run import Run
    from shimmerlive.records import DeviceInfo
    from shimmerlive.sim import load_scenario, simulate
    from shimmerlive.sim.scenario import with_side
    from shimmerlive.sources.base import MemorySource
    from shimmerlive.sources.csv_export import write_calibrated_csv

    demo = load_scenario("demo")
    res = {side: simulate(with_side(demo, side)) for side in ("left", "right")}
    late = {"left": 0, "right": 20}  # the right unit's first sample 20 samples later
    ppm = {"left": 40e-6, "right": -40e-6}
    rng = np.random.default_rng(5)
    records = []
    for a in range(0, len(res["left"].t_s), 51):
        for side, r in res.items():
            lo, hi = max(a, late[side]), a + 51
            t = np.asarray(r.t_s)[lo:hi]
            if not len(t):
                continue
            device_t = (t - r.t_s[late[side]]) * (1.0 + ppm[side])
            host = 1.7e9 + t + 0.02 + rng.uniform(-0.005, 0.005, len(t))
            part = {k: np.asarray(v, dtype=float)[lo:hi] for k, v in r.channels.items()}
            seq = np.arange(lo, lo + len(t)) - late[side]
            records.append(SampleBlock(side, device_t, seq, part, host_time_ns=host * 1e9))
    infos = [DeviceInfo(device=s, sample_rate_hz=51.2, placement="ankle", side=s) for s in res]
    source = MemorySource("two.mcap", "recording", infos, records)

    def steps(src) -> dict:
        (pair,) = Run([src], assess_walk=default_assessor()).run_to_end().report["bilateral"]
        assert pair["steps"]["reason"] is None, pair["steps"]["reason"]
        return pair["steps"]

    want = steps(source)
    out = tmp_path / "two.csv"
    write_calibrated_csv(source, out)
    back = open_source(str(out))
    firsts = {d: v["t"][0] for d, v in _samples(back).items()}
    assert firsts["left"] == 0.0 and firsts["right"] == pytest.approx(20 / 51.2, abs=0.005)
    got = steps(back)
    for name in ("step_time_lr_s", "step_time_rl_s", "double_support_s"):
        assert got[name] == pytest.approx(want[name], abs=0.003), name
    assert not source.warnings  # the fit's pass over the source repeated none


def test_a_two_unit_export_keeps_time_increasing_across_the_first_unit_s_link_gap(tmp_path):
    """The first unit's link down for 5 s, its receive delay 60 ms longer after it: the other
    unit's times went onto the first unit's clock by its stretch in force, 40 ms back at the
    gap, and the CSV did not read back ("goes back in time"). One line maps them all."""
    from shimmerlive.records import DeviceInfo, LinkGap
    from shimmerlive.sim import load_scenario, simulate
    from shimmerlive.sim.scenario import with_side
    from shimmerlive.sources.base import MemorySource
    from shimmerlive.sources.csv_export import write_calibrated_csv

    demo = load_scenario("demo")
    res = {side: simulate(with_side(demo, side)) for side in ("left", "right")}
    n = len(res["left"].t_s)
    gap = (int(n * 0.4), int(n * 0.4) + 256)
    rng = np.random.default_rng(5)
    records: list = []
    for a in range(0, n, 51):
        for side, r in res.items():
            if side == "left" and gap[0] <= a < gap[1]:
                continue
            idx = np.arange(a, min(a + 51, n))
            t = np.asarray(r.t_s)[idx]
            late = side == "left" and a >= gap[1]
            host = 1.7e9 + t + 0.02 + (0.06 if late else 0.0) + rng.uniform(-0.003, 0.003, len(t))
            if late and a < gap[1] + 51:
                records.append(LinkGap("left", float(r.t_s[gap[0] - 1]), float(t[0]),
                                       gap[1] - gap[0], "link lost"))  # fmt: skip
            part = {k: np.asarray(v, dtype=float)[idx] for k, v in r.channels.items()}
            records.append(SampleBlock(side, t, idx, part, host_time_ns=host * 1e9))
    infos = [DeviceInfo(device=s, sample_rate_hz=51.2, placement="ankle", side=s) for s in res]
    out = tmp_path / "two.csv"
    write_calibrated_csv(MemorySource("two.mcap", "recording", infos, records), out)
    back = _samples(open_source(str(out)))  # read back: no time going backwards
    for dev in ("left", "right"):
        assert np.all(np.diff(back[dev]["t"]) > 0), dev
