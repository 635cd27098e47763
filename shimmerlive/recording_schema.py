"""Protobuf message types of the recording format, built in Python (no protoc, no generated code).

The descriptors below are the single definition of the recording's protobuf schemas
(``docs/recording-format.md`` lists them as ``.proto`` text). The recorder embeds the serialized
``FileDescriptorSet`` in each MCAP schema record, so Rerun, Foxglove and any protobuf tool decode
the channels without this package; the reader decodes with the same classes.

This module is pure: it imports protobuf only, no I/O.
"""

from __future__ import annotations

from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

SCHEMA_VERSION = "shimmerlive.recording/1"
"""Value of the MCAP header profile and of the ``schema`` metadata key of a v1 recording."""

PROFILE_PREFIX = "shimmerlive.recording/"
PROTO_PACKAGE = "shimmerlive.recording.v1"
PROTO_FILE = "shimmerlive/recording/v1/recording.proto"

_F = descriptor_pb2.FieldDescriptorProto
_DOUBLE = _F.TYPE_DOUBLE
_INT64 = _F.TYPE_INT64
_STRING = _F.TYPE_STRING
_BYTES = _F.TYPE_BYTES
_MESSAGE = _F.TYPE_MESSAGE
_OPTIONAL = _F.LABEL_OPTIONAL
_REPEATED = _F.LABEL_REPEATED

# (name, type, label, message type name or "") — field numbers follow list order from 1.
_Field = tuple[str, int, int, str]


def _scalar(name: str, kind: int) -> _Field:
    return (name, kind, _OPTIONAL, "")


def _message(name: str, type_name: str, label: int = _OPTIONAL) -> _Field:
    return (name, _MESSAGE, label, type_name)


_MESSAGES: dict[str, list[_Field]] = {
    "Vector3": [_scalar("x", _DOUBLE), _scalar("y", _DOUBLE), _scalar("z", _DOUBLE)],
    # One calibrated sample of one device (topic /{dev}/imu).
    "ImuSample": [
        _scalar("t_s", _DOUBLE),  # sensor time, s from the device's first sample
        _scalar("seq", _INT64),  # sample index from the first sample
        _scalar("host_time_ns", _INT64),  # host receive time; 0 when unknown
        _message("accel_ln", "Vector3"),  # m/s², low-noise accelerometer
        _message("accel_wr", "Vector3"),  # m/s², wide-range accelerometer
        _message("gyro", "Vector3"),  # deg/s
        _message("mag", "Vector3"),  # gauss
        _message("signals", "ImuSample.SignalsEntry", _REPEATED),  # other channels, e.g. battery
    ],
    # Configuration of one device (topic /{dev}/config); a later message supersedes.
    "DeviceConfig": [
        _scalar("device", _STRING),
        _scalar("name", _STRING),
        _scalar("placement", _STRING),
        _scalar("side", _STRING),
        _scalar("sample_rate_hz", _DOUBLE),
        _scalar("firmware", _STRING),
        _scalar("hardware", _STRING),
        _scalar("timestamp_bytes", _INT64),
        ("channels", _STRING, _REPEATED, ""),
        _scalar("inquiry", _BYTES),
        _scalar("calibration", _BYTES),
        _message("ranges", "DeviceConfig.RangesEntry", _REPEATED),
        _message("extra", "DeviceConfig.ExtraEntry", _REPEATED),
    ],
    # Session label (topic /session/labels); end_s is NaN while the label is open.
    "Label": [
        _scalar("text", _STRING),
        _scalar("start_s", _DOUBLE),
        _scalar("end_s", _DOUBLE),
        _scalar("host_time_ns", _INT64),
    ],
    "GaitEvent": [
        _scalar("device", _STRING),
        _scalar("kind", _STRING),
        _scalar("t_s", _DOUBLE),
        _scalar("sample", _INT64),
    ],
    "Stride": [
        _scalar("device", _STRING),
        _scalar("index", _INT64),
        _scalar("walk", _INT64),
        _scalar("start_s", _DOUBLE),
        _scalar("end_s", _DOUBLE),
        _scalar("length_m", _DOUBLE),
        _scalar("velocity_mps", _DOUBLE),
        _scalar("heading_deg", _DOUBLE),
        _scalar("position_x_m", _DOUBLE),
        _scalar("position_y_m", _DOUBLE),
        _scalar("initial_contact_s", _DOUBLE),
        _scalar("terminal_contact_s", _DOUBLE),
        _scalar("stance_time_s", _DOUBLE),
        _scalar("swing_time_s", _DOUBLE),
        _scalar("turning_angle_deg", _DOUBLE),
        _scalar("foot_clearance_m", _DOUBLE),
    ],
    "LinkGap": [
        _scalar("device", _STRING),
        _scalar("start_s", _DOUBLE),
        _scalar("end_s", _DOUBLE),
        _scalar("lost_samples", _INT64),
        _scalar("reason", _STRING),
    ],
    "CalibrationChange": [
        _scalar("device", _STRING),
        _scalar("t_s", _DOUBLE),
        _scalar("host_time_ns", _INT64),
        _scalar("calibration", _BYTES),
        _scalar("description", _STRING),
    ],
    # A step of a device's link that changes how its raw bytes decode (topic /{dev}/raw/link),
    # in order with the raw chunks. Field numbers: device 1, kind 2, host_time_ns 3, config 4,
    # crc_bytes 5, elapsed_ticks 6 (-1: unknown), reason 7.
    "LinkEvent": [
        _scalar("device", _STRING),
        _scalar("kind", _STRING),
        _scalar("host_time_ns", _INT64),
        _message("config", "DeviceConfig"),
        _scalar("crc_bytes", _INT64),
        _scalar("elapsed_ticks", _INT64),
        _scalar("reason", _STRING),
    ],
}

# map<key, value> entries: (parent, entry name, key type, value type)
_MAP_ENTRIES = [
    ("ImuSample", "SignalsEntry", _STRING, _DOUBLE),
    ("DeviceConfig", "RangesEntry", _STRING, _INT64),
    ("DeviceConfig", "ExtraEntry", _STRING, _STRING),
]


def _build_file() -> descriptor_pb2.FileDescriptorProto:
    fdp = descriptor_pb2.FileDescriptorProto(
        name=PROTO_FILE, package=PROTO_PACKAGE, syntax="proto3"
    )
    by_name: dict[str, descriptor_pb2.DescriptorProto] = {}
    for msg_name, fields in _MESSAGES.items():
        msg = fdp.message_type.add(name=msg_name)
        by_name[msg_name] = msg
        for number, (name, kind, label, type_name) in enumerate(fields, start=1):
            field = msg.field.add(name=name, number=number, type=kind, label=label)
            if type_name:
                field.type_name = f".{PROTO_PACKAGE}.{type_name}"
    for parent, entry_name, key_type, value_type in _MAP_ENTRIES:
        entry = by_name[parent].nested_type.add(name=entry_name)
        entry.options.map_entry = True
        entry.field.add(name="key", number=1, type=key_type, label=_OPTIONAL)
        entry.field.add(name="value", number=2, type=value_type, label=_OPTIONAL)
    return fdp


_FILE = _build_file()
_POOL = descriptor_pool.DescriptorPool()
_POOL.Add(_FILE)

FILE_DESCRIPTOR_SET: bytes = descriptor_pb2.FileDescriptorSet(file=[_FILE]).SerializeToString()
"""Serialized ``FileDescriptorSet`` embedded as the data of every protobuf schema record."""


def full_name(message: str) -> str:
    """Fully qualified protobuf name of a message, e.g. ``shimmerlive.recording.v1.ImuSample``."""
    return f"{PROTO_PACKAGE}.{message}"


def message_class(message: str) -> Any:
    """The protobuf message class of ``message`` (one of the names in :data:`MESSAGE_NAMES`)."""
    return message_factory.GetMessageClass(_POOL.FindMessageTypeByName(full_name(message)))


MESSAGE_NAMES = tuple(n for n in _MESSAGES if n != "Vector3")

ImuSample = message_class("ImuSample")
DeviceConfig = message_class("DeviceConfig")
LabelMsg = message_class("Label")
GaitEventMsg = message_class("GaitEvent")
StrideMsg = message_class("Stride")
LinkGapMsg = message_class("LinkGap")
CalibrationChangeMsg = message_class("CalibrationChange")
LinkEventMsg = message_class("LinkEvent")


def proto_text() -> str:
    """The schema as ``.proto`` source text (for the documentation and for readers using protoc)."""
    names = {
        _DOUBLE: "double",
        _INT64: "int64",
        _STRING: "string",
        _BYTES: "bytes",
    }
    maps = {(p, e): (k, v) for p, e, k, v in _MAP_ENTRIES}
    lines = ['syntax = "proto3";', f"package {PROTO_PACKAGE};", ""]
    for msg_name, fields in _MESSAGES.items():
        lines.append(f"message {msg_name} {{")
        for number, (name, kind, label, type_name) in enumerate(fields, start=1):
            if type_name and "." in type_name:
                parent, entry = type_name.split(".")
                k, v = maps[(parent, entry)]
                decl = f"map<{names[k]}, {names[v]}>"
            else:
                decl = type_name or names[kind]
                if label == _REPEATED:
                    decl = f"repeated {decl}"
            lines.append(f"  {decl} {name} = {number};")
        lines.append("}")
        lines.append("")
    return "\n".join(lines)
