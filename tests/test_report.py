"""Report JSON (schema shimmerlive.report/1) and the per-stride CSV table."""

from __future__ import annotations

import csv
import json
import math

import pytest

from shimmerlive.algorithms.base import DeviceResult
from shimmerlive.errors import OutputError
from shimmerlive.records import Label, StancePhase, Stride, Walk
from shimmerlive.report import SCHEMA, build_report, write_report, write_stride_csv

INTERFACE_STRIDE_KEYS = {
    "index",
    "walk",
    "start_s",
    "end_s",
    "duration_s",
    "length_m",
    "velocity_mps",
    "heading_deg",
    "position_xy_m",
}
INTERFACE_WALK_KEYS = {
    "index",
    "label",
    "start_s",
    "end_s",
    "strides",
    "step_frequency_ppm",
    "stride_duration_s",
    "mean_stride_length_m",
    "mean_stride_velocity_mps",
    "distance_m",
    "start_xy_m",
    "end_xy_m",
    "closure_error_m",
    "filter_restarts",
}


def _result() -> DeviceResult:
    strides = [
        Stride(
            "right", 0, 0, 1.0, 2.2, 1.3, 1.3 / 1.2, 90.0, (0.0, 1.3), 2.1, 1.5, 0.7, 0.5, 1.0, 0.11
        ),
        Stride("right", 1, 0, 2.2, 3.4, 1.2, 1.0, 90.0, (0.0, 2.5)),  # optional fields: nan
    ]
    walk = Walk(
        "right",
        0,
        "walk 70 ppm #1",
        1.0,
        3.4,
        2,
        100.0,
        1.2,
        1.25,
        1.04,
        2.5,
        (0.0, 0.0),
        (0.0, 2.5),
        2.5,
    )
    return DeviceResult(
        device="right",
        name="Shimmer_ABCD",
        sample_rate_hz=51.2,
        samples=512,
        lost_samples=3,
        stance_phases=[StancePhase(0.5, 1.3), StancePhase(1.9, 2.5)],
        strides=strides,
        walks=[walk],
        trajectory_xy_m=[(1.0, 0.0, 0.0), (2.2, 0.0, 1.3), (3.4, 0.0, 2.5)],
    )


def test_report_has_interface_layout_and_nan_becomes_null(tmp_path) -> None:
    settings = {"shoe_window_s": 0.1, "level_walking": True, "odd": float("nan")}
    rep = build_report(
        source_path="in.mcap",
        source_format="mcap",
        preset="default",
        settings=settings,
        results=[_result()],
    )
    assert rep["schema"] == SCHEMA == "shimmerlive.report/1"
    assert rep["software"]["name"] == "shimmerlive"
    assert rep["source"] == {"path": "in.mcap", "format": "mcap"}
    assert rep["settings"]["preset"] == "default"
    assert rep["settings"]["odd"] is None
    (dev,) = rep["devices"]
    assert dev["id"] == "right" and dev["name"] == "Shimmer_ABCD"
    assert dev["sample_rate_hz"] == 51.2 and dev["samples"] == 512 and dev["lost_samples"] == 3
    assert dev["stance_phases"][0] == {"start_s": 0.5, "end_s": 1.3}
    s0, s1 = dev["strides"]
    assert set(s0) >= INTERFACE_STRIDE_KEYS
    assert s0["duration_s"] == pytest.approx(1.2)
    assert s0["cadence_ppm"] == pytest.approx(100.0)
    assert s0["position_xy_m"] == [0.0, 1.3]
    assert s0["initial_contact_s"] == 2.1 and s0["terminal_contact_s"] == 1.5
    assert s0["foot_clearance_m"] == 0.11
    assert s1["stance_time_s"] is None and s1["foot_clearance_m"] is None
    (w,) = dev["walks"]
    assert set(w) == INTERFACE_WALK_KEYS
    assert w["label"] == "walk 70 ppm #1" and w["end_xy_m"] == [0.0, 2.5]
    assert dev["trajectory_xy_m"][0] == [1.0, 0.0, 0.0]
    path = tmp_path / "r.json"
    write_report(path, rep)
    text = path.read_text(encoding="utf-8")
    assert "NaN" not in text
    assert json.loads(text) == rep


def test_write_report_to_missing_directory_is_a_clean_error(tmp_path) -> None:
    rep = build_report(
        source_path="x", source_format="csv", preset="default", settings={}, results=[]
    )
    with pytest.raises(OutputError, match="cannot write"):
        write_report(tmp_path / "no" / "r.json", rep)


def test_stride_csv_rows_labels_and_empty_cells(tmp_path) -> None:
    res = _result()
    # a stride of a walk that was not summarised: the label in force at its start names it
    extra = Stride("right", 2, 1, 40.0, 41.2, 1.2, 1.0, 0.0, (1.0, 2.5))
    res.strides.append(extra)
    path = tmp_path / "s.csv"
    write_stride_csv(path, [res], [Label("second", 39.0, None)])
    with path.open(encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3
    assert rows[0]["device"] == "right" and rows[0]["walk"] == "0"
    assert rows[0]["label"] == "walk 70 ppm #1"
    assert float(rows[0]["length_m"]) == 1.3
    assert float(rows[0]["position_y_m"]) == 1.3
    assert math.isclose(float(rows[0]["cadence_ppm"]), 100.0)
    assert rows[1]["stance_time_s"] == ""
    assert rows[2]["label"] == "second"
    with path.open(encoding="utf-8") as f:
        header = next(csv.reader(f))
    assert header[:3] == ["device", "walk", "label"]
    assert {"start_s", "end_s", "duration_s", "velocity_mps", "heading_deg"} <= set(header)


def test_the_terminal_table_gives_each_two_foot_walk_its_step_and_support_times():
    from shimmerlive.report import two_unit_lines

    steps = {"step_time_lr_s": 0.54, "step_time_rl_s": 0.548, "double_support_percent": 32.7,
             "gait_cycle_s": 1.098, "single_support_left_percent": 32.9,
             "single_support_right_percent": None, "reason": None}  # fmt: skip
    withheld = dict.fromkeys(steps) | {"reason": "the two units move in phase"}
    walks = [{"label": "walk 1", "steps": steps}, {"label": "w2", "steps": withheld}]
    lines = two_unit_lines(walks)
    assert lines[0] == (
        "both feet, walk 1: step time left→right 0.540 s, right→left 0.548 s; double support "
        "32.7 % of the gait cycle 1.098 s; single support left 32.9 %, right —"
    )
    assert lines[1] == "both feet, w2: no step or support times (the two units move in phase)"
    assert two_unit_lines(walks, prefix="")[1].startswith("w2: no step")
    # the same reason again is said in full once (it was printed whole for each of 9 walks)
    again = two_unit_lines([*walks, {"label": "w3", "steps": withheld}])
    assert again[2] == "both feet, w3: no step or support times (the same reason)"
    # a figure left out beside given ones says why (it printed "double support —" alone)
    partial = steps | {"double_support_percent": None, "reason": "no double support measured"}
    assert two_unit_lines([{"label": "w3", "steps": partial}])[0].endswith(
        "right — (no double support measured)"
    )


def test_a_unit_without_a_walk_says_how_long_its_samples_last_at_its_rate():
    """A 204.8 Hz file read with --rate 2048 said only 'no walk found in 7928 samples'; 3.9 s
    of a 39 s walk shows the rate is wrong."""
    from dataclasses import replace

    from shimmerlive.algorithms.base import DeviceResult
    from shimmerlive.sinks.report_sinks import session_table

    r = DeviceResult(device="left", name="left", sample_rate_hz=2048.0, samples=7928,
                     lost_samples=0, stance_phases=[], strides=[], walks=[],
                     trajectory_xy_m=[])  # fmt: skip
    assert session_table([r]) == "left: no walk found in 7928 samples (3.9 s at 2048 Hz)"
    # one sample has no span: its rate is a guess (51.2 Hz), not said as a fact
    one = replace(r, samples=1)
    assert session_table([one]) == "left: no walk found in 1 sample"
