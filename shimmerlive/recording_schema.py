"""Protobuf message types of the recording format, built in Python (no protoc, no generated code).

The descriptors below are the single definition of the recording's protobuf schemas
(``docs/recording-format.md`` lists them as ``.proto`` text). The recorder embeds the serialized
``FileDescriptorSet`` in each MCAP schema record, so Rerun, Foxglove and any protobuf tool decode
the channels without this package; the reader decodes with the same classes.

This module is pure: it imports protobuf only, no I/O.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any, Literal

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from shimmerlive import records

SCHEMA_VERSION = "shimmerlive.recording/1"
"""Value of the MCAP header profile and of the ``schema`` metadata key of a v1 recording."""

STOPPED_METADATA = "shimmerlive.stopped"
"""The metadata record a recording stopped early by a write error (a full disk) ends with, its
``reason`` in words: the salvaged file is a valid MCAP, and only this record tells it from one
closed at the run's end."""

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

# (name, type, label, message type name or "", field number); a record's ``X | None`` number is
# a proto3 ``optional`` field (its presence says whether it was set)
_Field = tuple[str, int, int, str, int]
_OPTIONAL_PRESENCE = -1  # the label of a proto3 "optional" field in these tuples


def _scalar(name: str, kind: int, number: int) -> _Field:
    return (name, kind, _OPTIONAL, "", number)


def _message(name: str, type_name: str, number: int, label: int = _OPTIONAL) -> _Field:
    return (name, _MESSAGE, label, type_name, number)


_BOOL = _F.TYPE_BOOL
_PY_TYPES = {str: _STRING, int: _INT64, float: _DOUBLE, bytes: _BYTES, bool: _BOOL}

#: record types stored as messages of the same name: their fields and numbers come from
#: :mod:`shimmerlive.records` (``wire(n)``), nothing here repeats them
RECORD_MESSAGES: dict[str, type] = {
    "Label": records.Label,
    "GaitEvent": records.GaitEvent,
    "Stride": records.Stride,
    "LinkGap": records.LinkGap,
    "CalibrationChange": records.CalibrationChange,
    "Walk": records.Walk,
    "WalkSummary": records.WalkSummary,
    "MetronomeBeat": records.MetronomeBeat,
}


def _wire_kind(hint: Any) -> tuple[int, int]:
    """(protobuf type, label) of a record field's type hint."""
    origin = typing.get_origin(hint)
    if origin is Literal:
        return _STRING, _OPTIONAL
    if origin in (typing.Union, types.UnionType):  # X | None: None is "not set"
        (inner,) = [a for a in typing.get_args(hint) if a is not type(None)]
        return _wire_kind(inner)[0], _OPTIONAL_PRESENCE
    if origin is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return _PY_TYPES[args[0]], _REPEATED
        return _PY_TYPES[args[0]], _OPTIONAL  # a pair: one scalar per part
    return _PY_TYPES[hint], _OPTIONAL


def record_fields(cls: type) -> list[_Field]:
    """The protobuf fields of a record type, from its ``wire`` numbers."""
    hints = typing.get_type_hints(cls)
    out: list[_Field] = []
    for f in dataclasses.fields(cls):
        number = f.metadata.get("proto")
        if number is None:
            continue
        kind, label = _wire_kind(hints[f.name])
        if isinstance(number, tuple):
            names = f.metadata["names"]
            out.extend((n, kind, label, "", k) for n, k in zip(names, number, strict=True))
        else:
            out.append((f.name, kind, label, "", number))
    return out


_MESSAGES: dict[str, list[_Field]] = {
    "Vector3": [_scalar("x", _DOUBLE, 1), _scalar("y", _DOUBLE, 2), _scalar("z", _DOUBLE, 3)],
    # One calibrated sample of one device (topic /{dev}/imu).
    "ImuSample": [
        _scalar("t_s", _DOUBLE, 1),  # sensor time, s from the device's first sample
        _scalar("seq", _INT64, 2),  # sample index from the first sample
        _scalar("host_time_ns", _INT64, 3),  # host receive time; 0 when unknown
        _message("accel_ln", "Vector3", 4),  # m/s², low-noise accelerometer
        _message("accel_wr", "Vector3", 5),  # m/s², wide-range accelerometer
        _message("gyro", "Vector3", 6),  # deg/s
        _message("mag", "Vector3", 7),  # gauss
        _message("signals", "ImuSample.SignalsEntry", 8, _REPEATED),  # other channels, e.g. battery
    ],
    # Configuration of one device (topic /{dev}/config); a later message supersedes.
    "DeviceConfig": [
        _scalar("device", _STRING, 1),
        _scalar("name", _STRING, 2),
        _scalar("placement", _STRING, 3),
        _scalar("side", _STRING, 4),
        _scalar("sample_rate_hz", _DOUBLE, 5),
        _scalar("firmware", _STRING, 6),
        _scalar("hardware", _STRING, 7),
        _scalar("timestamp_bytes", _INT64, 8),
        ("channels", _STRING, _REPEATED, "", 9),
        _scalar("inquiry", _BYTES, 10),
        _scalar("calibration", _BYTES, 11),
        _message("ranges", "DeviceConfig.RangesEntry", 12, _REPEATED),
        _message("extra", "DeviceConfig.ExtraEntry", 13, _REPEATED),
    ],
    # A step of a device's link that changes how its raw bytes decode (topic /{dev}/raw/link),
    # in order with the raw chunks (shimmerlive.device.link.LinkEvent); elapsed_ticks -1: unknown
    "LinkEvent": [
        _scalar("device", _STRING, 1),
        _scalar("kind", _STRING, 2),
        _scalar("host_time_ns", _INT64, 3),
        _message("config", "DeviceConfig", 4),
        _scalar("crc_bytes", _INT64, 5),
        _scalar("elapsed_ticks", _INT64, 6),
        _scalar("reason", _STRING, 7),
    ],
    **{name: record_fields(cls) for name, cls in RECORD_MESSAGES.items()},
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
        for name, kind, label, type_name, number in fields:
            if label == _OPTIONAL_PRESENCE:
                field = msg.field.add(
                    name=name,
                    number=number,
                    type=kind,
                    label=_OPTIONAL,
                    proto3_optional=True,
                    oneof_index=len(msg.oneof_decl),
                )
                msg.oneof_decl.add(name=f"_{name}")
                continue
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
WalkSummaryMsg = message_class("WalkSummary")


def to_message(record: Any) -> Any:
    """A record (one of :data:`RECORD_MESSAGES`) as its protobuf message; ``None`` becomes
    NaN for a number and is left unset otherwise."""
    cls = message_class(type(record).__name__)
    msg = cls()
    for f in dataclasses.fields(record):
        number = f.metadata.get("proto")
        if number is None:
            continue
        value = getattr(record, f.name)
        if isinstance(number, tuple):
            for part, v in zip(f.metadata["names"], value, strict=True):
                setattr(msg, part, v)
        elif isinstance(value, tuple):
            getattr(msg, f.name).extend(value)
        elif value is None:
            continue  # an optional field left unset
        else:
            setattr(msg, f.name, value)
    return msg


def from_message(cls: type, msg: Any) -> Any:
    """The record of type ``cls`` a protobuf message holds (the inverse of :func:`to_message`;
    NaN in an optional number is ``None`` again)."""
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        number = f.metadata.get("proto")
        if number is None:
            continue
        hint = hints[f.name]
        optional = type(None) in typing.get_args(hint)
        if isinstance(number, tuple):
            values[f.name] = tuple(getattr(msg, part) for part in f.metadata["names"])
            continue
        kind, label = _wire_kind(hint)
        if optional and not msg.HasField(f.name):
            values[f.name] = None
            continue
        value = getattr(msg, f.name)
        if label == _REPEATED:
            value = tuple(value)
        elif kind == _INT64:
            value = int(value)
        elif kind == _BYTES:
            value = bytes(value)
        elif kind == _BOOL:
            value = bool(value)
        elif kind == _DOUBLE and optional and math.isnan(value):
            value = None  # an open label's end as older recordings store it
        values[f.name] = value
    return cls(**values)


def proto_text() -> str:
    """The schema as ``.proto`` source text (for the documentation and for readers using protoc)."""
    names = {
        _DOUBLE: "double",
        _INT64: "int64",
        _STRING: "string",
        _BYTES: "bytes",
        _BOOL: "bool",
    }
    maps = {(p, e): (k, v) for p, e, k, v in _MAP_ENTRIES}
    lines = ['syntax = "proto3";', f"package {PROTO_PACKAGE};", ""]
    for msg_name, fields in _MESSAGES.items():
        lines.append(f"message {msg_name} {{")
        for name, kind, label, type_name, number in fields:
            if type_name and "." in type_name:
                parent, entry = type_name.split(".")
                k, v = maps[(parent, entry)]
                decl = f"map<{names[k]}, {names[v]}>"
            else:
                decl = type_name or names[kind]
                if label == _REPEATED:
                    decl = f"repeated {decl}"
                elif label == _OPTIONAL_PRESENCE:
                    decl = f"optional {decl}"
            lines.append(f"  {decl} {name} = {number};")
        lines.append("}")
        lines.append("")
    return "\n".join(lines)
