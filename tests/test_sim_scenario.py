"""Scenario files: built-ins, validation errors, clock and reproducibility."""

from __future__ import annotations

import dataclasses
import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from shimmerlive.errors import ConfigError, UsageError
from shimmerlive.sim import (
    TRUTH_SCHEMA,
    ErrorModel,
    StandSegment,
    WalkSegment,
    load_scenario,
    parse_scenario,
    simulate,
)

SHORT = """
sample_rate_hz = 51.2
seed = 4
[sensor]
placement = "foot"
side = "left"
noise = "shimmer3"
[[segment]]
kind = "stand"
seconds = 2
[[segment]]
kind = "walk"
label = "short"
cadence_ppm = 100
path = [["straight", 4], ["turn", 90], ["straight", 2]]
[[segment]]
kind = "stand"
seconds = 2
"""


def test_thesis_is_the_seed_protocol() -> None:
    sc = load_scenario("thesis")
    assert sc.sample_rate_hz == 51.2
    assert sc.sensor.placement == "ankle" and sc.sensor.side == "right"
    walks = sc.walks
    assert [w.cadence_ppm for w in walks] == [70.0] * 3 + [85.0] * 3 + [100.0] * 3
    stands = [s for s in sc.segments if isinstance(s, StandSegment)]
    assert len(stands) == 10 and all(s.seconds == 30 for s in stands)
    assert isinstance(sc.segments[0], StandSegment) and isinstance(sc.segments[-1], StandSegment)
    path = walks[0].path
    assert path == (
        ("straight", 8.0),
        ("turn", 90.0),
        ("straight", 8.0),
        ("turn", 180.0),
        ("straight", 8.0),
        ("turn", -90.0),
        ("straight", 8.0),
    )


def test_demo_is_short_with_one_walk() -> None:
    sc = load_scenario("demo")
    assert len(sc.walks) == 1
    assert isinstance(sc.segments[0], StandSegment) and isinstance(sc.segments[-1], StandSegment)


def _write(tmp_path: Path, text: str) -> str:
    p = tmp_path / "bad.toml"
    p.write_text(text, encoding="utf-8")
    return str(p)


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (("seed = 4", "seed = 4\ncolour = 3"), "colour"),
        (("cadence_ppm = 100", "cadence_ppm = -70"), "cadence_ppm"),
        (('["turn", 90]', '["spin", 90]'), "path[2]"),
        (('["straight", 4]', '["straight", "far"]'), "path[1]"),
        (('path = [["straight", 4], ["turn", 90], ["straight", 2]]', 'path = "north"'), "path"),
        (("seconds = 2", 'seconds = "two"'), "seconds"),
        (('placement = "foot"', 'placement = "wrist"'), "placement"),
        (('noise = "shimmer3"', "noise = 1"), "noise"),
        (("sample_rate_hz = 51.2", "sample_rate_hz = -5"), "sample_rate_hz"),
        (('side = "left"', 'side = "left"\nmount_rpy_deg = [0, 0]'), "mount_rpy_deg"),
        (('side = "left"', 'side = "left"\ngyro_range_dps = 300'), "gyro_range_dps"),
        (('kind = "walk"', 'kind = "run"'), "kind"),
    ],
)
def test_bad_files_name_file_key_and_fix(tmp_path: Path, edit: tuple[str, str], key: str) -> None:
    old, new = edit
    assert old in SHORT
    path = _write(tmp_path, SHORT.replace(old, new, 1))
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert path in msg and key in msg
    assert ";" in msg  # problem; fix
    assert info.value.exit_code == 3


def test_negative_cadence_says_negative(tmp_path: Path) -> None:
    path = _write(tmp_path, SHORT.replace("cadence_ppm = 100", "cadence_ppm = -70"))
    with pytest.raises(ConfigError, match="negative"):
        load_scenario(path)


def test_broken_toml_and_missing_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_scenario(_write(tmp_path, "sample_rate_hz = = 3"))
    with pytest.raises(ConfigError, match="not found"):
        load_scenario(str(tmp_path / "nope.toml"))
    with pytest.raises(UsageError, match="unknown scenario 'marathon'"):
        load_scenario("marathon")  # the argument is wrong (exit 2), not a file (exit 3)


def test_defaults_and_types() -> None:
    sc = parse_scenario(SHORT)
    walk = sc.walks[0]
    assert isinstance(walk, WalkSegment) and walk.stride_length_m is None
    assert 1.2 < walk.effective_stride_length_m < 1.45
    assert sc.sensor.mount_rpy_deg == (0.0, 0.0, 0.0)


def test_clock_is_the_shimmer_clock() -> None:
    sc = parse_scenario(SHORT)
    r = simulate(sc)
    assert r.divider == 640 and r.sample_rate_hz == 51.2
    assert r.ticks.dtype == np.int64 and r.ticks[0] > 0
    assert np.all(np.diff(r.ticks) == 640)
    assert r.t_s[0] == 0.0
    np.testing.assert_allclose(np.diff(r.t_s), 1 / 51.2, rtol=0, atol=1e-12)
    r2 = simulate(sc, rate_hz=100.0)
    assert r2.divider == 328 and r2.sample_rate_hz == pytest.approx(32768 / 328)
    with pytest.raises(ConfigError):
        simulate(sc, rate_hz=0.1)


def test_reproducible_and_rate_independent_walk() -> None:
    sc = parse_scenario(SHORT)
    a, b = simulate(sc), simulate(sc)
    for name in a.channels:
        np.testing.assert_array_equal(a.channels[name], b.channels[name])
    c = simulate(sc, seed=5)
    assert not np.array_equal(a.channels["gyro"], c.channels["gyro"])
    fast = simulate(sc, rate_hz=102.4)
    assert [s.length_m for s in fast.truth.strides] == [s.length_m for s in a.truth.strides]


def test_an_error_model_given_replaces_the_preset_s() -> None:
    """``simulate(errors=…)`` takes one kind of sensor error out and keeps the rest: the walk
    and the other errors' draws are the same, so what the error costs can be measured."""
    sc = parse_scenario(SHORT)
    base = simulate(sc)
    none = simulate(sc, errors=dataclasses.replace(ErrorModel(), scale_sigma=0.0))
    same = simulate(sc, errors=ErrorModel())
    np.testing.assert_array_equal(base.channels["gyro"], same.channels["gyro"])
    assert not np.array_equal(base.channels["gyro"], none.channels["gyro"])
    # the scale error is a fraction of the signal: without it the difference stays that small
    d = np.abs(base.channels["accel_wr"] - none.channels["accel_wr"])
    assert 0 < float(d.max()) < 0.02 * float(np.abs(base.channels["accel_wr"]).max())
    assert [s.length_m for s in none.truth.strides] == [s.length_m for s in base.truth.strides]


def test_strides_stay_inside_their_walks() -> None:
    second = SHORT[SHORT.index('[[segment]]\nkind = "walk"') :]
    sc = parse_scenario(SHORT + second)  # stand, walk, stand, walk, stand
    assert len(sc.walks) == 2
    r = simulate(sc)
    walks = r.truth.walks
    per_walk = [[s for s in r.truth.strides if s.walk == i] for i in range(2)]
    for w, strides in zip(walks, per_walk, strict=True):
        assert len(strides) >= 4
        assert w.start_s <= strides[0].start_s and strides[-1].end_s <= w.end_s
        assert max(s.end_s - s.start_s for s in strides) < 2.0
    assert walks[0].end_s < walks[1].start_s


def test_channels_shapes_units_and_battery() -> None:
    r = simulate(parse_scenario(SHORT))
    n = r.t_s.shape[0]
    for name in ("accel_ln", "accel_wr", "gyro", "mag"):
        assert r.channels[name].shape == (n, 3) and r.ideal[name].shape == (n, 3)
    assert r.channels["battery"].shape == (n,)
    assert 3000 < r.channels["battery"].mean() < 4300
    # battery discharges slowly
    assert r.ideal["battery"][-1] < r.ideal["battery"][0]
    field = np.linalg.norm(r.ideal["mag"], axis=1)
    np.testing.assert_allclose(field, 0.48, rtol=1e-9)
    assert r.truth.position_m.shape == (n, 3) and r.truth.quat_wxyz.shape == (n, 4)


def test_truth_json_schema() -> None:
    r = simulate(load_scenario("demo"))
    doc = json.loads(json.dumps(r.truth.to_json()))
    assert doc["schema"] == TRUTH_SCHEMA
    assert doc["sample_rate_hz"] == 51.2
    (walk,) = doc["walks"]
    assert set(walk) >= {"label", "target_ppm", "start_s", "end_s", "path_xy_m"}
    assert walk["target_ppm"] == 100.0 and walk["label"] == "demo walk 100 ppm"
    np.testing.assert_allclose(
        walk["path_xy_m"], [[0, 0], [0, 8], [-8, 8], [0, 8], [0, 0]], atol=1e-9
    )
    assert 8.0 < walk["start_s"] < walk["end_s"] < r.t_s[-1]
    st = doc["stance_phases"]
    assert all(set(s) >= {"start_s", "end_s"} for s in st)
    starts = [s["start_s"] for s in st]
    assert starts == sorted(starts)
    assert all(a["end_s"] <= b["start_s"] for a, b in itertools.pairwise(st))
    strides = doc["strides"]
    assert all(set(s) >= {"start_s", "end_s", "length_m", "end_xy_m"} for s in strides)
    assert all(a["end_s"] == b["start_s"] for a, b in itertools.pairwise(strides))
    # strides add up to the path (32 m; the foot cuts no corners on this path)
    total = sum(s["length_m"] for s in strides)
    assert total == pytest.approx(32.0, rel=0.03)
    # the walk ends where it began
    assert np.hypot(*strides[-1]["end_xy_m"]) < 0.1
    # stride timing follows the cadence (120 / 100 ppm = 1.2 s), turns are slower
    durations = np.array([s["end_s"] - s["start_s"] for s in strides])
    assert np.median(durations) == pytest.approx(1.2, rel=0.03)


@pytest.mark.parametrize(
    "segments",
    [
        '[[segment]]\nkind = "stand"\nseconds = 3\n',
        '[[segment]]\nkind = "walk"\ncadence_ppm = 90\npath = [["turn", 90], ["straight", 3]]\n',
        '[[segment]]\nkind = "walk"\ncadence_ppm = 140\npath = [["straight", 3], ["turn", -180]]\n'
        '[[segment]]\nkind = "walk"\ncadence_ppm = 60\npath = [["straight", 1]]\n',
    ],
)
def test_odd_but_valid_scenarios(segments: str) -> None:
    r = simulate(parse_scenario("sample_rate_hz = 51.2\n" + segments))
    assert np.all(np.isfinite(r.channels["gyro"]))
    doc = r.truth.to_json()
    assert len(doc["walks"]) == segments.count('"walk"')
    assert len(doc["stance_phases"]) >= 1
    if '["turn", 90]' in segments:
        # turned on the spot first, then walked 3 m west
        end = doc["strides"][-1]["end_xy_m"]
        assert end[0] == pytest.approx(-3.0, abs=0.1) and abs(end[1]) < 0.1


def test_directory_and_segment_that_is_not_a_table(tmp_path: Path) -> None:
    folder = tmp_path / "walks.toml"
    folder.mkdir()
    with pytest.raises(ConfigError, match="is a directory, not a scenario file"):
        load_scenario(str(folder))
    with pytest.raises(ConfigError, match=r"segment: expected \[\[segment\]\] tables, got 5"):
        load_scenario(_write(tmp_path, "segment = 5\n"))


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"seed": -1}, "seed -1: give a non-negative integer"),
        ({"rate_hz": 1e9}, "1e\\+09 Hz is out of range; use a rate between 0.50 and 2048 Hz"),
        ({"rate_hz": 0.1}, "out of range"),
    ],
)
def test_command_line_overrides_are_checked_like_the_file(override: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message) as info:
        simulate(load_scenario("demo"), **override)
    assert info.value.exit_code == 3


TWO_WALKS = (
    SHORT.replace('side = "left"', 'side = "right"')
    + """
[[segment]]
kind = "walk"
label = "again"
cadence_ppm = 80
path = [["straight", 5]]
[[segment]]
kind = "stand"
seconds = 3
"""
)


def test_the_other_foot_walks_the_same_walks_half_a_gait_cycle_later(tmp_path: Path) -> None:
    """Two units of one subject: a scenario simulates one sensor, and its other foot was the
    same foot (with the side changed, in phase: no two-unit figures). The other side steps
    half a gait cycle later and ends its walks as much later; with a stand last, the session
    is as long."""
    from shimmerlive.sim.scenario import with_side

    right = parse_scenario(TWO_WALKS)
    assert with_side(right, "right") is right
    left = with_side(right, "left")
    assert left.sensor.side == "left" and left.sensor.lag_strides == 0.5
    assert with_side(left, "right").sensor.lag_strides == 0.0
    sim_r, sim_l = simulate(right), simulate(left)
    assert sim_l.t_s.shape == sim_r.t_s.shape
    r, lt = sim_r.truth.to_json(), sim_l.truth.to_json()
    assert len(r["strides"]) == len(lt["strides"]) and len(r["walks"]) == 2
    for walk_r, walk_l in zip(r["walks"], lt["walks"], strict=True):
        assert walk_l["start_s"] == walk_r["start_s"]  # the scenario's timeline for both
        half = 60.0 / walk_r["target_ppm"]
        assert walk_l["end_s"] - walk_r["end_s"] == pytest.approx(half, abs=1e-6)
    lag = [b["start_s"] - a["start_s"] for a, b in zip(r["strides"], lt["strides"], strict=True)]
    cycle = [a["end_s"] - a["start_s"] for a in r["strides"]]
    assert np.allclose(np.array(lag) / np.array(cycle), 0.5, atol=0.15)
    path = tmp_path / "s.toml"
    path.write_text(TWO_WALKS.replace('side = "right"', 'side = "left"\nlag_strides = 0.25'))
    assert load_scenario(str(path)).sensor.lag_strides == 0.25
    path.write_text(TWO_WALKS.replace('side = "right"', "lag_strides = 1.5"))
    with pytest.raises(ConfigError, match=r"sensor\.lag_strides"):
        load_scenario(str(path))
    # a stand shorter than the lag: the next walk still steps off half a cycle late, not more
    stand = '[[segment]]\nkind = "stand"\nseconds = 2\n'
    assert TWO_WALKS.count(stand) == 2
    head, _, tail = TWO_WALKS.rpartition(stand)
    short = parse_scenario(head + stand.replace("2", "0.3") + tail)
    a_r, a_l = simulate(short).truth.to_json(), simulate(with_side(short, "left")).truth.to_json()
    second = [x["walks"][1] for x in (a_r, a_l)]
    first = [min(s["start_s"] for s in x["strides"] if s["start_s"] >= w["start_s"])
             for x, w in zip((a_r, a_l), second, strict=True)]  # fmt: skip
    cycle = 120.0 / second[0]["target_ppm"]
    assert (first[1] - first[0]) / cycle == pytest.approx(0.5, abs=0.15)
