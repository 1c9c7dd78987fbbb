"""In-memory scenario decoded from either WOMD format.

The one interface between the record decoders (`preprocess.womd.*`) and the sample builder
(`preprocess.build.samples`).

Everything is in world coordinates, as stored in the records. Arrays are numpy; the
decoders fill them, nothing downstream knows which format a scenario came from.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Final

import numpy as np

# WOMD facts (docs/formats.md).
WOMD_NUM_STEPS: Final[int] = 91
"""Steps per scenario: 10 past, 1 current, 80 future, at 10 Hz."""
WOMD_CURRENT_INDEX: Final[int] = 10
WOMD_NUM_PAST_STEPS: Final[int] = 11
"""Past steps including the current one."""
WOMD_NUM_FUTURE_STEPS: Final[int] = 80
WOMD_DT_S: Final[float] = 0.1
WOMD_TF_EXAMPLE_AGENT_SLOTS: Final[int] = 128
WOMD_TF_EXAMPLE_TL_SLOTS: Final[int] = 16


class ObjectType(enum.IntEnum):
    """Track.object_type of the Scenario proto (same codes in tf.Example `state/type`)."""

    UNSET = 0
    VEHICLE = 1
    PEDESTRIAN = 2
    CYCLIST = 3
    OTHER = 4


class MapType(enum.IntEnum):
    """One code per map element type, shared by both formats.

    The values are the tf.Example `roadgraph_samples/type` codes; Scenario-proto map features
    are mapped onto them (lane type, road-line type and road-edge type select the code).
    """

    UNKNOWN = 0
    LANE_FREEWAY = 1
    LANE_SURFACE_STREET = 2
    LANE_BIKE = 3
    ROAD_LINE_BROKEN_SINGLE_WHITE = 6
    ROAD_LINE_SOLID_SINGLE_WHITE = 7
    ROAD_LINE_SOLID_DOUBLE_WHITE = 8
    ROAD_LINE_BROKEN_SINGLE_YELLOW = 9
    ROAD_LINE_BROKEN_DOUBLE_YELLOW = 10
    ROAD_LINE_SOLID_SINGLE_YELLOW = 11
    ROAD_LINE_SOLID_DOUBLE_YELLOW = 12
    ROAD_LINE_PASSING_DOUBLE_YELLOW = 13
    ROAD_EDGE_BOUNDARY = 15
    ROAD_EDGE_MEDIAN = 16
    STOP_SIGN = 17
    CROSSWALK = 18
    SPEED_BUMP = 19
    DRIVEWAY = 20


class SignalState(enum.IntEnum):
    """TrafficSignalLaneState.state (same codes in tf.Example `traffic_light_state/*/state`)."""

    UNKNOWN = 0
    ARROW_STOP = 1
    ARROW_CAUTION = 2
    ARROW_GO = 3
    STOP = 4
    CAUTION = 5
    GO = 6
    FLASHING_STOP = 7
    FLASHING_CAUTION = 8


class SourceFormat(str, enum.Enum):
    """Which WOMD record format a file holds."""

    SCENARIO = "scenario"
    TF_EXAMPLE = "tf_example"


@dataclass
class Tracks:
    """All agent tracks of a scenario. A = number of tracks, T = steps (91 in WOMD).

    Attributes:
        ids: (A,) int64 track IDs (arbitrary integers, not 0..A-1).
        types: (A,) int8 `ObjectType` codes.
        xyz_m: (A, T, 3) float64 box centre in world coordinates, metres.
        size_m: (A, T, 3) float32 length, width, height, metres.
        heading_rad: (A, T) float32 yaw in world coordinates, radians.
        velocity_mps: (A, T, 2) float32 world-frame velocity, m/s.
        valid: (A, T) bool, False where the record marks the state invalid.
    """

    ids: np.ndarray
    types: np.ndarray
    xyz_m: np.ndarray
    size_m: np.ndarray
    heading_rad: np.ndarray
    velocity_mps: np.ndarray
    valid: np.ndarray


@dataclass
class MapFeatures:
    """Map polylines and polygons, flattened. F = features, P = points in all.

    Attributes:
        ids: (F,) int64 map feature IDs (lane IDs are what traffic lights refer to).
        types: (F,) int8 `MapType` codes.
        point_offsets: (F + 1,) int64; feature f owns points[point_offsets[f]:point_offsets[f+1]].
        points_m: (P, 3) float64 world coordinates, metres. Polygons (crosswalk, speed bump,
            driveway) are stored as their outline, not closed; a stop sign is one point.
    """

    ids: np.ndarray
    types: np.ndarray
    point_offsets: np.ndarray
    points_m: np.ndarray

    @property
    def num_features(self) -> int:
        """Number of map features F."""
        return int(self.ids.shape[0])


@dataclass
class TrafficLights:
    """Traffic-signal states per step. S = signal slots per step (padded).

    Attributes:
        lane_ids: (T, S) int64 controlled lane ID, -1 where the slot is empty.
        states: (T, S) int8 `SignalState` codes.
        stop_points_m: (T, S, 3) float64 stop point, world coordinates.
        valid: (T, S) bool.
    """

    lane_ids: np.ndarray
    states: np.ndarray
    stop_points_m: np.ndarray
    valid: np.ndarray


@dataclass
class Scenario:
    """One decoded WOMD scenario, format-independent, world coordinates.

    Attributes:
        scenario_id: the record's scenario id string.
        timestamps_s: (T,) float64 (jittered in real data, not exactly 0.1 s apart).
        current_time_index: index of the current step (10 in WOMD).
        sdc_index: index into the tracks of the self-driving car.
        objects_of_interest: (I,) int64 track IDs (not indices).
        tracks_to_predict: (K,) int64 indices into the tracks.
        tracks, map, traffic_lights: see their classes.
        source: the format this scenario was decoded from.
    """

    scenario_id: str
    timestamps_s: np.ndarray
    current_time_index: int
    sdc_index: int
    objects_of_interest: np.ndarray
    tracks_to_predict: np.ndarray
    tracks: Tracks
    map: MapFeatures
    traffic_lights: TrafficLights
    source: SourceFormat
    extras: dict[str, object] = field(default_factory=dict)
