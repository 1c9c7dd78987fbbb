"""Scenario-proto map features -> `MapType` codes, shared by both Scenario decoders.

Map types (MapType codes are the tf.Example `roadgraph_samples/type` codes): lanes map to
LANE_FREEWAY / LANE_SURFACE_STREET / LANE_BIKE, road lines to ROAD_LINE_* by their type,
road edges to ROAD_EDGE_BOUNDARY / ROAD_EDGE_MEDIAN; stop signs, crosswalks, speed bumps and
driveways to their own codes. A lane of type UNDEFINED, a road line of type UNKNOWN and a
road edge of type UNKNOWN have no code of their own and become MapType.UNKNOWN (0), as do
features with no known oneof member set (docs/formats.md).
"""

from __future__ import annotations

from typing import Final

from preprocess.womd.scenario import MapType

LANE_TYPE_TO_MAP: Final[dict[int, MapType]] = {
    0: MapType.UNKNOWN,  # TYPE_UNDEFINED
    1: MapType.LANE_FREEWAY,
    2: MapType.LANE_SURFACE_STREET,
    3: MapType.LANE_BIKE,
}
ROAD_LINE_TYPE_TO_MAP: Final[dict[int, MapType]] = {
    0: MapType.UNKNOWN,  # TYPE_UNKNOWN
    1: MapType.ROAD_LINE_BROKEN_SINGLE_WHITE,
    2: MapType.ROAD_LINE_SOLID_SINGLE_WHITE,
    3: MapType.ROAD_LINE_SOLID_DOUBLE_WHITE,
    4: MapType.ROAD_LINE_BROKEN_SINGLE_YELLOW,
    5: MapType.ROAD_LINE_BROKEN_DOUBLE_YELLOW,
    6: MapType.ROAD_LINE_SOLID_SINGLE_YELLOW,
    7: MapType.ROAD_LINE_SOLID_DOUBLE_YELLOW,
    8: MapType.ROAD_LINE_PASSING_DOUBLE_YELLOW,
}
ROAD_EDGE_TYPE_TO_MAP: Final[dict[int, MapType]] = {
    0: MapType.UNKNOWN,  # TYPE_UNKNOWN
    1: MapType.ROAD_EDGE_BOUNDARY,
    2: MapType.ROAD_EDGE_MEDIAN,
}
# MapFeature oneof member -> (sub-message field holding the points, fixed MapType or None
# when the member's `type` field selects it through one of the tables above).
FEATURE_KINDS: Final[dict[str, tuple[str, MapType | dict[int, MapType]]]] = {
    "lane": ("polyline", LANE_TYPE_TO_MAP),
    "road_line": ("polyline", ROAD_LINE_TYPE_TO_MAP),
    "road_edge": ("polyline", ROAD_EDGE_TYPE_TO_MAP),
    "stop_sign": ("position", MapType.STOP_SIGN),
    "crosswalk": ("polygon", MapType.CROSSWALK),
    "speed_bump": ("polygon", MapType.SPEED_BUMP),
    "driveway": ("polygon", MapType.DRIVEWAY),
}


def map_type_of(kind: str, subtype: int) -> MapType:
    """MapType of a Scenario-proto map feature.

    Args:
        kind: the MapFeature oneof member set ("lane", "road_line", ...), or "" for none.
        subtype: the member's `type` field (lanes, road lines, road edges; else ignored).
    """
    if kind not in FEATURE_KINDS:
        return MapType.UNKNOWN
    mapping = FEATURE_KINDS[kind][1]
    if isinstance(mapping, MapType):
        return mapping
    return mapping.get(subtype, MapType.UNKNOWN)
