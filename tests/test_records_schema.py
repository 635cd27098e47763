"""records.py is the one schema: the recording's protobuf field numbers are frozen (a recording
written today must decode tomorrow), and the report, the stride CSV and the recording all follow
from the record types."""

from __future__ import annotations

import dataclasses
import math

import pytest

from shimmerlive import recording_schema as rs
from shimmerlive.records import Label, LinkGap, Stride, WalkSummary
from shimmerlive.report import STRIDE_CSV_COLUMNS, stride_dict

# Written out by hand on purpose: changing a number here must be a deliberate format change.
FROZEN = {
    "ImuSample": {"t_s": 1, "seq": 2, "host_time_ns": 3, "accel_ln": 4, "accel_wr": 5, "gyro": 6, "mag": 7, "signals": 8},  # noqa: E501
    "LinkEvent": {"device": 1, "kind": 2, "host_time_ns": 3, "config": 4, "crc_bytes": 5, "elapsed_ticks": 6, "reason": 7},  # noqa: E501
    "DeviceConfig": {"device": 1, "name": 2, "placement": 3, "side": 4, "sample_rate_hz": 5, "firmware": 6, "hardware": 7, "timestamp_bytes": 8, "channels": 9, "inquiry": 10, "calibration": 11, "ranges": 12, "extra": 13},  # noqa: E501
    "Label": {"text": 1, "start_s": 2, "end_s": 3, "host_time_ns": 4, "kind": 5, "target_ppm": 6, "expected_distance_m": 7},  # noqa: E501
    "GaitEvent": {"device": 1, "kind": 2, "t_s": 3, "sample": 4},
    "Stride": {"device": 1, "index": 2, "walk": 3, "start_s": 4, "end_s": 5, "length_m": 6, "velocity_mps": 7, "heading_deg": 8, "position_x_m": 9, "position_y_m": 10, "initial_contact_s": 11, "terminal_contact_s": 12, "stance_time_s": 13, "swing_time_s": 14, "turning_angle_deg": 15, "foot_clearance_m": 16, "ic_angle_deg": 17, "tc_angle_deg": 18, "lateral_deviation_m": 19},  # noqa: E501
    "LinkGap": {"device": 1, "start_s": 2, "end_s": 3, "lost_samples": 4, "reason": 5},
    "CalibrationChange": {"device": 1, "t_s": 2, "calibration": 4, "description": 5, "host_time_ns": 3},  # noqa: E501
    "Walk": {"device": 1, "index": 2, "label": 3, "start_s": 4, "end_s": 5, "strides": 6, "step_frequency_ppm": 7, "stride_duration_s": 8, "mean_stride_length_m": 9, "mean_stride_velocity_mps": 10, "distance_m": 11, "start_x_m": 12, "start_y_m": 13, "end_x_m": 14, "end_y_m": 15, "closure_error_m": 16},  # noqa: E501
    "WalkSummary": {"device": 1, "walk": 2, "label": 3, "start_s": 4, "end_s": 5, "strides": 6, "step_frequency_ppm": 7, "stride_length_mean_m": 8, "stride_length_sd_m": 9, "velocity_mps": 10, "distance_m": 11, "closure_error_m": 12, "target_ppm": 13, "step_frequency_error_ppm": 14, "expected_distance_m": 15, "verdict": 16, "reasons": 17, "metronome_ppm": 18, "metronome_beats": 19},  # noqa: E501
    "MetronomeBeat": {"host_time_ns": 1, "ppm": 2, "index": 3, "audible": 4, "t_s": 5},
}  # fmt: skip


@pytest.mark.parametrize("message", sorted(FROZEN))
def test_field_numbers_are_frozen(message):
    fields = rs.message_class(message).DESCRIPTOR.fields
    numbers = {f.name: f.number for f in fields}
    for name, number in FROZEN[message].items():
        assert numbers.get(name) == number, f"{message}.{name} must stay field {number}"
    added = set(numbers) - set(FROZEN[message])
    used = set(FROZEN[message].values())
    assert not {numbers[n] for n in added} & used, "a new field took a number already used"


def test_every_record_field_reaches_the_recording_the_report_and_the_csv():
    stride_wire = {f.name for f in rs.message_class("Stride").DESCRIPTOR.fields}
    for f in dataclasses.fields(Stride):
        names = f.metadata.get("names", (f.name,))
        assert set(names) <= stride_wire
        if f.metadata.get("report", True):
            assert f.name in stride_dict(Stride("r", 0, 0, 0.0, 1.0, 1.0, 1.0, 0.0, (0.0, 0.0)))
            assert set(names) <= set(STRIDE_CSV_COLUMNS)
    for derived in Stride.DERIVED:
        assert derived in STRIDE_CSV_COLUMNS


@pytest.mark.parametrize(
    "record",
    [
        Stride("r", 3, 1, 1.0, 2.2, 1.3, 1.1, 90.0, (0.5, 1.5), ic_angle_deg=12.0),
        Label("walk 70 ppm #1", 31.0, None, 7, "walk", 70.0, 32.0),
        Label("baseline", 0.0, 30.0, kind="baseline"),
        LinkGap("r", 4.0, 5.0, 51, "reconnected"),
        WalkSummary(
            "r",
            0,
            "w",
            30.0,
            60.0,
            12,
            69.5,
            1.2,
            0.03,
            0.7,
            31.5,
            0.4,
            70.0,
            -0.5,
            32.0,
            "attention",
            ("cadence 5.2 % off the target",),
        ),
    ],
    ids=["stride", "open-label", "closed-label", "gap", "walk-summary"],
)
def test_records_survive_the_recording_unchanged(record):
    data = rs.to_message(record).SerializeToString()
    back = rs.from_message(type(record), rs.message_class(type(record).__name__).FromString(data))
    for f in dataclasses.fields(record):
        a, b = getattr(record, f.name), getattr(back, f.name)
        if isinstance(a, float) and math.isnan(a):
            assert math.isnan(b)
        else:
            assert a == b, f.name


def test_an_open_label_of_an_older_recording_reads_as_open():
    old = rs.message_class("Label")(text="walk", start_s=3.0, end_s=math.nan)
    label = rs.from_message(Label, old)
    assert label.end_s is None and label.target_ppm is None and label.kind == ""
