"""WOMD protobuf message classes built at run time, without the official `waymo` package.

Generated `_pb2.py` modules are tied to the protobuf runtime they were generated for, and the
official package cannot be installed beside a current TensorFlow/numpy. So the descriptors
are written here in code (descriptor_pb2.FileDescriptorProto), loaded into a PRIVATE
descriptor pool (nothing clashes with an installed waymo or TensorFlow package), and turned
into classes by message_factory.

Only the subset of the Scenario proto that the toolkit reads, plus lane topology, is
declared (docs/formats.md, field numbers as in waymo.open_dataset), so a plain parse does
the work an official-package user's parse does; everything else - lidar and camera data
(12, 13), the empty top-level field 3 of the real interactive record - is kept as unknown
fields, which protobuf tolerates. Enum
fields are declared as int32 (the same varint on the wire) so an unexpected code is kept, not
dropped into the unknown fields.

The tf.train.Example messages are declared in the package `rap.tfexample`, so they never
clash with TensorFlow's `tensorflow.Example` in the default pool.
"""

from __future__ import annotations

from typing import Any, Final

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

_F = descriptor_pb2.FieldDescriptorProto
_OPT: Final[int] = _F.LABEL_OPTIONAL
_REP: Final[int] = _F.LABEL_REPEATED

SCENARIO_PACKAGE: Final[str] = "rap.womd"
EXAMPLE_PACKAGE: Final[str] = "rap.tfexample"

# (name, number, label, type, type_name or None, packed, oneof index or None)
_FieldSpec = tuple[str, int, int, int, str | None, bool, int | None]


def _field(
    name: str,
    number: int,
    label: int,
    ftype: int,
    type_name: str | None = None,
    packed: bool = False,
    oneof: int | None = None,
) -> _FieldSpec:
    return (name, number, label, ftype, type_name, packed, oneof)


def _message(
    file_proto: descriptor_pb2.FileDescriptorProto,
    name: str,
    fields: list[_FieldSpec],
    oneofs: tuple[str, ...] = (),
) -> descriptor_pb2.DescriptorProto:
    msg = file_proto.message_type.add(name=name)
    for oneof_name in oneofs:
        msg.oneof_decl.add(name=oneof_name)
    for fname, number, label, ftype, type_name, packed, oneof in fields:
        fproto = msg.field.add(name=fname, number=number, label=label, type=ftype)
        if type_name is not None:
            fproto.type_name = type_name
        if packed:
            fproto.options.packed = True
        if oneof is not None:
            fproto.oneof_index = oneof
    return msg


def _scenario_file() -> descriptor_pb2.FileDescriptorProto:
    """Describe the Scenario subset of waymo.open_dataset (scenario/map.proto), proto2."""
    fp = descriptor_pb2.FileDescriptorProto(
        name="rap/womd_scenario.proto", package=SCENARIO_PACKAGE, syntax="proto2"
    )
    p = f".{SCENARIO_PACKAGE}."
    i32, i64, dbl, flt, boo, st, msg = (
        _F.TYPE_INT32, _F.TYPE_INT64, _F.TYPE_DOUBLE, _F.TYPE_FLOAT, _F.TYPE_BOOL,
        _F.TYPE_STRING, _F.TYPE_MESSAGE,
    )  # fmt: skip
    _message(fp, "MapPoint", [
        _field("x", 1, _OPT, dbl), _field("y", 2, _OPT, dbl), _field("z", 3, _OPT, dbl),
    ])  # fmt: skip
    _message(fp, "ObjectState", [
        _field("center_x", 2, _OPT, dbl), _field("center_y", 3, _OPT, dbl),
        _field("center_z", 4, _OPT, dbl), _field("length", 5, _OPT, flt),
        _field("width", 6, _OPT, flt), _field("height", 7, _OPT, flt),
        _field("heading", 8, _OPT, flt), _field("velocity_x", 9, _OPT, flt),
        _field("velocity_y", 10, _OPT, flt), _field("valid", 11, _OPT, boo),
    ])  # fmt: skip
    _message(fp, "Track", [
        _field("id", 1, _OPT, i32), _field("object_type", 2, _OPT, i32),
        _field("states", 3, _REP, msg, p + "ObjectState"),
    ])  # fmt: skip
    _message(fp, "TrafficSignalLaneState", [
        _field("lane", 1, _OPT, i64), _field("state", 2, _OPT, i32),
        _field("stop_point", 3, _OPT, msg, p + "MapPoint"),
    ])  # fmt: skip
    _message(
        fp,
        "DynamicMapState",
        [
            _field("lane_states", 1, _REP, msg, p + "TrafficSignalLaneState"),
        ],
    )
    _message(fp, "RequiredPrediction", [
        _field("track_index", 1, _OPT, i32), _field("difficulty", 2, _OPT, i32),
    ])  # fmt: skip
    _message(fp, "BoundarySegment", [
        _field("lane_start_index", 1, _OPT, i32), _field("lane_end_index", 2, _OPT, i32),
        _field("boundary_feature_id", 3, _OPT, i64), _field("boundary_type", 4, _OPT, i32),
    ])  # fmt: skip
    _message(fp, "LaneNeighbor", [
        _field("feature_id", 1, _OPT, i64), _field("self_start_index", 2, _OPT, i32),
        _field("self_end_index", 3, _OPT, i32), _field("neighbor_start_index", 4, _OPT, i32),
        _field("neighbor_end_index", 5, _OPT, i32),
        _field("boundaries", 6, _REP, msg, p + "BoundarySegment"),
    ])  # fmt: skip
    _message(fp, "LaneCenter", [
        _field("speed_limit_mph", 1, _OPT, dbl), _field("type", 2, _OPT, i32),
        _field("interpolating", 3, _OPT, boo), _field("polyline", 8, _REP, msg, p + "MapPoint"),
        _field("entry_lanes", 9, _REP, i64, packed=True),
        _field("exit_lanes", 10, _REP, i64, packed=True),
        _field("left_neighbors", 11, _REP, msg, p + "LaneNeighbor"),
        _field("right_neighbors", 12, _REP, msg, p + "LaneNeighbor"),
        _field("left_boundaries", 13, _REP, msg, p + "BoundarySegment"),
        _field("right_boundaries", 14, _REP, msg, p + "BoundarySegment"),
    ])  # fmt: skip
    for name in ("RoadLine", "RoadEdge"):
        _message(fp, name, [
            _field("type", 1, _OPT, i32), _field("polyline", 2, _REP, msg, p + "MapPoint"),
        ])  # fmt: skip
    _message(fp, "StopSign", [
        _field("lane", 1, _REP, i64), _field("position", 2, _OPT, msg, p + "MapPoint"),
    ])  # fmt: skip
    for name in ("Crosswalk", "SpeedBump", "Driveway"):
        _message(fp, name, [_field("polygon", 1, _REP, msg, p + "MapPoint")])
    _message(
        fp,
        "MapFeature",
        [
            _field("id", 1, _OPT, i64),
            _field("lane", 3, _OPT, msg, p + "LaneCenter", oneof=0),
            _field("road_line", 4, _OPT, msg, p + "RoadLine", oneof=0),
            _field("road_edge", 5, _OPT, msg, p + "RoadEdge", oneof=0),
            _field("stop_sign", 7, _OPT, msg, p + "StopSign", oneof=0),
            _field("crosswalk", 8, _OPT, msg, p + "Crosswalk", oneof=0),
            _field("speed_bump", 9, _OPT, msg, p + "SpeedBump", oneof=0),
            _field("driveway", 10, _OPT, msg, p + "Driveway", oneof=0),
        ],
        oneofs=("feature_data",),
    )
    _message(fp, "Scenario", [
        _field("timestamps_seconds", 1, _REP, dbl),
        _field("tracks", 2, _REP, msg, p + "Track"),
        _field("objects_of_interest", 4, _REP, i32),
        _field("scenario_id", 5, _OPT, st),
        _field("sdc_track_index", 6, _OPT, i32),
        _field("dynamic_map_states", 7, _REP, msg, p + "DynamicMapState"),
        _field("map_features", 8, _REP, msg, p + "MapFeature"),
        _field("current_time_index", 10, _OPT, i32),
        _field("tracks_to_predict", 11, _REP, msg, p + "RequiredPrediction"),
    ])  # fmt: skip
    return fp


def _example_file() -> descriptor_pb2.FileDescriptorProto:
    """Describe tf.train.Example and its parts (example.proto, feature.proto), proto3."""
    fp = descriptor_pb2.FileDescriptorProto(
        name="rap/tf_example.proto", package=EXAMPLE_PACKAGE, syntax="proto3"
    )
    p = f".{EXAMPLE_PACKAGE}."
    _message(fp, "BytesList", [_field("value", 1, _REP, _F.TYPE_BYTES)])
    _message(fp, "FloatList", [_field("value", 1, _REP, _F.TYPE_FLOAT, packed=True)])
    _message(fp, "Int64List", [_field("value", 1, _REP, _F.TYPE_INT64, packed=True)])
    _message(
        fp,
        "Feature",
        [
            _field("bytes_list", 1, _OPT, _F.TYPE_MESSAGE, p + "BytesList", oneof=0),
            _field("float_list", 2, _OPT, _F.TYPE_MESSAGE, p + "FloatList", oneof=0),
            _field("int64_list", 3, _OPT, _F.TYPE_MESSAGE, p + "Int64List", oneof=0),
        ],
        oneofs=("kind",),
    )
    features = _message(
        fp, "Features", [_field("feature", 1, _REP, _F.TYPE_MESSAGE, p + "Features.FeatureEntry")]
    )
    entry = features.nested_type.add(name="FeatureEntry")
    entry.options.map_entry = True
    entry.field.add(name="key", number=1, label=_OPT, type=_F.TYPE_STRING)
    entry.field.add(
        name="value", number=2, label=_OPT, type=_F.TYPE_MESSAGE, type_name=p + "Feature"
    )
    _message(fp, "Example", [_field("features", 1, _OPT, _F.TYPE_MESSAGE, p + "Features")])
    return fp


def _build_classes() -> dict[str, Any]:
    pool = descriptor_pool.DescriptorPool()  # private: never the default pool
    classes: dict[str, Any] = {}
    for file_proto in (_scenario_file(), _example_file()):
        pool.Add(file_proto)
        for msg in file_proto.message_type:
            full = f"{file_proto.package}.{msg.name}"
            classes[full] = message_factory.GetMessageClass(pool.FindMessageTypeByName(full))
    return classes


_CLASSES: Final[dict[str, Any]] = _build_classes()

# Scenario proto (waymo.open_dataset subset).
Scenario: Final[Any] = _CLASSES["rap.womd.Scenario"]
Track: Final[Any] = _CLASSES["rap.womd.Track"]
ObjectState: Final[Any] = _CLASSES["rap.womd.ObjectState"]
DynamicMapState: Final[Any] = _CLASSES["rap.womd.DynamicMapState"]
TrafficSignalLaneState: Final[Any] = _CLASSES["rap.womd.TrafficSignalLaneState"]
MapFeature: Final[Any] = _CLASSES["rap.womd.MapFeature"]
MapPoint: Final[Any] = _CLASSES["rap.womd.MapPoint"]
LaneCenter: Final[Any] = _CLASSES["rap.womd.LaneCenter"]
RequiredPrediction: Final[Any] = _CLASSES["rap.womd.RequiredPrediction"]

# tf.train.Example (private package rap.tfexample).
Example: Final[Any] = _CLASSES["rap.tfexample.Example"]
Feature: Final[Any] = _CLASSES["rap.tfexample.Feature"]
