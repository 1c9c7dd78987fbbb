"""Map polylines -> fixed-length chunks, traffic-light states per chunk, nearest-M selection.

Every map feature (lanes, road lines, road edges, crosswalks, speed bumps, driveways, stop
signs) is resampled by arc length at a fixed spacing and cut into chunks of K points that share
their end points (a chunk spans (K - 1) * spacing metres). Polygons are closed before
resampling; a stop sign is a chunk with one valid point. All of it is vectorised over the whole
map: one pass per scenario, then a cheap nearest-M selection per sample.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import as_strided

from preprocess.womd.scenario import MapFeatures, MapType, TrafficLights

POLYGON_TYPES: frozenset[int] = frozenset(
    {int(MapType.CROSSWALK), int(MapType.SPEED_BUMP), int(MapType.DRIVEWAY)}
)
LANE_TYPES: frozenset[int] = frozenset(
    {int(MapType.LANE_FREEWAY), int(MapType.LANE_SURFACE_STREET), int(MapType.LANE_BIKE)}
)


def _code_table(codes: frozenset[int]) -> np.ndarray:
    table = np.zeros(256, dtype=bool)
    table[sorted(codes)] = True
    return table


_POLYGON_TABLE = _code_table(POLYGON_TYPES)
_LANE_TABLE = _code_table(LANE_TYPES)


def _has_type(types: np.ndarray, table: np.ndarray) -> np.ndarray:
    """`np.isin(types, codes)` for a (256,) table of the codes: a lookup, ~8x faster."""
    return table[np.clip(types, 0, 255)]


NO_SIGNAL: int = -1
"""Traffic-light state code of a chunk step with no signal information."""
MAX_RESAMPLED_POINTS: int = 1_000_000
"""Most resampled points a scenario's map may have (1000 km of polylines at 1 m spacing;
a real WOMD map has 10-30 km). Bounds the memory of resampling (~100 MB at the limit)
whatever a single map point says: a lane point a billion metres away would otherwise ask
for a billion points."""


class MapTooLongError(ValueError):
    """Resampling the map would exceed its point budget (`MAX_RESAMPLED_POINTS`).

    Attributes:
        points: the points it would have made.
        feature: index of the longest polyline.
        length_m: that polyline's length, metres.
    """

    def __init__(self, points: int, feature: int, length_m: float) -> None:
        super().__init__(
            f"{points} resampled points; the longest polyline (feature {feature}) is "
            f"{length_m:.6g} m long"
        )
        self.points = points
        self.feature = feature
        self.length_m = length_m


@dataclass
class MapChunks:
    """All chunks of a scenario map, world coordinates. C = chunks, K = points per chunk.

    Attributes:
        points_xy_m: (C, K, 2) float64 world points, metres (0 where invalid).
        valid: (C, K) bool.
        types: (C,) int8 `MapType` of the feature the chunk came from.
        feature_ids: (C,) int64 map feature IDs.
        tl_states: (C, S_past) int8 `SignalState` of the chunk's lane per past step, NO_SIGNAL
            (-1) where no signal controls it at that step (always for non-lane chunks).
    """

    points_xy_m: np.ndarray
    valid: np.ndarray
    types: np.ndarray
    feature_ids: np.ndarray
    tl_states: np.ndarray

    @property
    def num_chunks(self) -> int:
        """Number of chunks C."""
        return int(self.types.shape[0])

    @functools.cached_property
    def xy_by_point(self) -> tuple[np.ndarray, np.ndarray]:
        """((K, C), (K, C)) contiguous x and y coordinates, point index first (metres).

        x is +inf at invalid points: a squared distance through an inf is inf, so
        `chunk_distance2` takes its minimum without masking the invalid points on every call
        (same values as masking). Point-major, so that the minimum over a chunk's K points is
        an elementwise minimum of K contiguous rows: a reduction over the short last axis of
        (C, K) took 2/3 of the whole distance computation.
        """
        x = np.where(self.valid, self.points_xy_m[..., 0], np.inf)
        return np.ascontiguousarray(x.T), np.ascontiguousarray(self.points_xy_m[..., 1].T)

    def with_signals(self, tl_states: np.ndarray) -> MapChunks:
        """Return the same chunks (arrays shared, not copied) with other signal states (C, S).

        The point-major coordinates (`xy_by_point`) go along when already computed: chunks of
        one map serve every window of a scene's signal states.
        """
        out = MapChunks(self.points_xy_m, self.valid, self.types, self.feature_ids, tl_states)
        if "xy_by_point" in self.__dict__:
            out.__dict__["xy_by_point"] = self.__dict__["xy_by_point"]
        return out


def resample_polylines(
    points_xy_m: np.ndarray,
    point_offsets: np.ndarray,
    closed: np.ndarray,
    spacing_m: float,
    max_points: int | None = MAX_RESAMPLED_POINTS,
) -> tuple[np.ndarray, np.ndarray]:
    """Resample every polyline by arc length at `spacing_m`, end points kept.

    Args:
        points_xy_m: (P, 2) concatenated polyline points, metres.
        point_offsets: (F + 1,) polyline f owns points[offsets[f]:offsets[f + 1]] (may be empty).
        closed: (F,) bool, True to close the polyline (polygon outline) before resampling.
        spacing_m: arc-length step, metres.
        max_points: the most points Q may have, None for no limit.

    Returns:
        ((Q, 2) float64 resampled points, (F + 1,) int64 offsets into them). A polyline of
        length L gets ceil(L / spacing) + 1 points (1 for a single point, 0 when empty).

    Raises:
        MapTooLongError: Q would exceed `max_points`; raised before anything of that size is
            allocated.
    """
    offsets = np.asarray(point_offsets, dtype=np.int64)
    counts = np.diff(offsets)
    closed = np.asarray(closed, dtype=bool) & (counts > 1)
    num_features = counts.shape[0]
    if num_features == 0 or counts.sum() == 0:
        return np.zeros((0, 2), np.float64), np.zeros(num_features + 1, np.int64)
    pts = np.asarray(points_xy_m, dtype=np.float64)
    # x and y as contiguous vectors: every later pass (diff, hypot, interp) over a column of a
    # (P, 2) or (P, 3) array would walk memory with a stride and cost ~2x more.
    xs, ys = np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1])
    if closed.any():  # extended point list: each closed polyline gets its first point appended
        ext_counts = counts + closed
        ext_offsets = np.concatenate([[0], np.cumsum(ext_counts)])
        shut = np.flatnonzero(closed)
        # np.insert puts each closing point before the next polyline's first point: the same
        # list as gathering every point through an index, without an index per point.
        xs = np.insert(xs, offsets[shut + 1], xs[offsets[shut]])
        ys = np.insert(ys, offsets[shut + 1], ys[offsets[shut]])
    else:
        ext_counts, ext_offsets = counts, offsets
    # One global, strictly increasing abscissa for np.interp: arc length within a polyline,
    # and a gap of 1 between consecutive polylines (so no interpolation crosses them).
    seg = np.empty(xs.shape[0])
    seg[0] = 0.0
    seg[1:] = np.hypot(np.diff(xs), np.diff(ys))
    nonempty = ext_counts > 0
    first = ext_offsets[:-1][nonempty]
    seg[first[1:]] = 1.0
    abscissa = np.cumsum(seg)
    start = np.zeros(num_features)
    length = np.zeros(num_features)
    start[nonempty] = abscissa[first]
    length[nonempty] = abscissa[ext_offsets[1:][nonempty] - 1] - start[nonempty]
    steps = np.ceil(length / spacing_m - 1e-9)
    if max_points is not None:  # checked in float64, before an int64 cast could overflow
        total = float(steps[nonempty].sum() + np.count_nonzero(nonempty))
        if not total <= max_points:
            longest = int(np.argmax(np.where(nonempty, length, -1.0)))
            raise MapTooLongError(int(min(total, 2**62)), longest, float(length[longest]))
    num_out = np.where(nonempty, steps.astype(np.int64) + 1, 0)
    out_offsets = np.concatenate([[0], np.cumsum(num_out)]).astype(np.int64)
    feat_of_out = np.repeat(np.arange(num_features), num_out)
    j = np.arange(out_offsets[-1]) - out_offsets[feat_of_out]
    query = np.minimum(j * spacing_m, length[feat_of_out]) + start[feat_of_out]
    out = np.empty((query.shape[0], 2))
    out[:, 0] = np.interp(query, abscissa, xs)
    out[:, 1] = np.interp(query, abscissa, ys)
    return out, out_offsets


def chunk_polylines(
    points_xy_m: np.ndarray, offsets: np.ndarray, chunk_points: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cut resampled polylines into chunks of K points sharing their end points.

    Args:
        points_xy_m: (Q, 2) resampled points.
        offsets: (F + 1,) polyline offsets into them.
        chunk_points: K.

    Returns:
        ((C, K, 2) points, (C, K) bool valid, (C,) int64 polyline index of each chunk).
    """
    counts = np.diff(offsets)
    step = chunk_points - 1
    num_chunks = np.where(counts > 0, np.maximum(1, -(-(counts - 1) // step)), 0)
    feat = np.repeat(np.arange(counts.shape[0]), num_chunks)
    chunk_starts = np.cumsum(num_chunks) - num_chunks
    # First point of each chunk: the feature's offset + step * (chunk index within it).
    shift = np.repeat(chunk_starts * step - offsets[:-1], num_chunks)
    first = np.arange(feat.shape[0]) * step - shift
    valid = np.arange(chunk_points) < (offsets[1:][feat] - first)[:, None]
    num_points = points_xy_m.shape[0]
    # Every chunk is the window of K consecutive points from its first one: one gather of
    # (K, 2) blocks through a sliding-window view (K zero rows appended so that the last
    # window fits), instead of an index per point. Only a feature's last chunk can run past
    # the feature's points; those entries are zeroed, as the invalid points always were.
    padded = np.zeros((num_points + chunk_points, 2))
    padded[:num_points] = points_xy_m
    row = padded.strides[0]
    windows = as_strided(
        padded, (num_points + 1, chunk_points, 2), (row, row, padded.strides[1]), writeable=False
    )
    pts = windows[first]
    last = (chunk_starts + num_chunks - 1)[num_chunks > 0]
    tail = pts[last]
    tail[~valid[last]] = 0.0
    pts[last] = tail
    return pts, valid, feat.astype(np.int64)


def chunk_traffic_lights(
    types: np.ndarray,
    feature_ids: np.ndarray,
    lights: TrafficLights,
    steps: np.ndarray,
) -> np.ndarray:
    """Signal state of each chunk's lane at the given steps.

    Args:
        types: (C,) chunk map types.
        feature_ids: (C,) chunk feature IDs (lane IDs for lane chunks).
        lights: the scenario's traffic lights, (T, S) per step.
        steps: (S_past,) step indices to read.

    Returns:
        (C, S_past) int8 `SignalState` codes, NO_SIGNAL where no valid signal names the lane.
    """
    out = np.full((types.shape[0], steps.shape[0]), NO_SIGNAL, np.int8)
    if lights.lane_ids.shape[1] == 0 or types.shape[0] == 0:
        return out
    # The valid (step, lane, state) entries, then the lane chunks of each entry's lane, found
    # in the lane chunks sorted by id (a (chunks x entries) comparison and its np.nonzero cost
    # ~9 ns a pair: 0.4 ms on a real scene).
    lane_ids = lights.lane_ids[steps]  # (S_past, S)
    ok = lights.valid[steps] & (lane_ids >= 0)
    step_of, slot_of = np.nonzero(ok)
    entry_lane = lane_ids[step_of, slot_of]
    entry_state = lights.states[steps][step_of, slot_of]
    lane_chunks = np.flatnonzero(_has_type(types, _LANE_TABLE))
    chunk_lane = feature_ids[lane_chunks]
    order = np.argsort(chunk_lane, kind="stable")
    sorted_lane = chunk_lane[order]
    first = np.searchsorted(sorted_lane, entry_lane, side="left")
    matches = np.searchsorted(sorted_lane, entry_lane, side="right") - first
    entry_of = np.repeat(np.arange(entry_lane.shape[0]), matches)
    k = np.arange(entry_of.shape[0]) - np.repeat(np.cumsum(matches) - matches, matches)
    chunk_of = order[np.repeat(first, matches) + k]
    # Entries in (step, slot) order, as before: where two slots of one step name the same
    # lane, the later slot's state is written last and kept.
    out[lane_chunks[chunk_of], step_of[entry_of]] = entry_state[entry_of]
    return out


def build_map_chunks(
    map_features: MapFeatures,
    lights: TrafficLights,
    past_steps: np.ndarray,
    chunk_points: int,
    spacing_m: float,
    geometry: MapChunks | None = None,
) -> MapChunks:
    """All chunks of a scenario map (world coordinates), with traffic-light states.

    Args:
        map_features: the scenario map.
        lights: its traffic lights.
        past_steps: (S_past,) the past steps whose signal states are attached.
        chunk_points: K.
        spacing_m: resampling step, metres.
        geometry: the chunks of this same map, built before (`map_chunk_geometry` with the
            same K and spacing): only the signal states are computed then. A caller that
            writes one map with many signal windows (a closed loop's replanning steps)
            resamples it once.

    Returns:
        The scenario's `MapChunks`.
    """
    if geometry is None:
        geometry = map_chunk_geometry(map_features, chunk_points, spacing_m)
    tl = chunk_traffic_lights(geometry.types, geometry.feature_ids, lights, past_steps)
    return geometry.with_signals(tl)


def map_chunk_geometry(
    map_features: MapFeatures, chunk_points: int, spacing_m: float
) -> MapChunks:
    """Cut a map into chunks, without signal states (an empty (C, 0) `tl_states`).

    Raises:
        MapTooLongError: see `resample_polylines`.
    """
    types = np.asarray(map_features.types, dtype=np.int64)
    closed = _has_type(types, _POLYGON_TABLE)
    res_pts, res_off = resample_polylines(
        map_features.points_m[:, :2], map_features.point_offsets, closed, spacing_m
    )
    pts, valid, feat = chunk_polylines(res_pts, res_off, chunk_points)
    chunk_types = types[feat].astype(np.int8)
    chunk_ids = np.asarray(map_features.ids, dtype=np.int64)[feat]
    return MapChunks(pts, valid, chunk_types, chunk_ids, np.zeros((feat.shape[0], 0), np.int8))


def nearest_chunks(
    chunks: MapChunks, centres_xy_m: np.ndarray, max_chunks: int, radius_m: float
) -> np.ndarray:
    """Return the indices of the chunks nearest to any of the centres, nearest first.

    Args:
        chunks: the scenario's chunks.
        centres_xy_m: (N, 2) world points (the pair at the current step).
        max_chunks: M.
        radius_m: chunks whose nearest valid point is farther than this are dropped.

    Returns:
        (M',) int64 chunk indices, M' <= M.
    """
    if chunks.num_chunks == 0:
        return np.zeros(0, np.int64)
    d2 = np.full(chunks.num_chunks, np.inf)
    for centre in np.asarray(centres_xy_m, dtype=np.float64):
        np.minimum(d2, chunk_distance2(chunks, centre), out=d2)
    return nearest_from_distance2(d2, max_chunks, radius_m)


def chunk_distance2(chunks: MapChunks, centre_xy_m: np.ndarray) -> np.ndarray:
    """(C,) squared distance (m^2) from a world point to each chunk's nearest valid point.

    The sample builder computes it once per agent and scenario, not once per sample: in sdc
    mode every sample shares the ego. inf for a chunk without a valid point. (Measuring only
    the chunks whose bounding box comes within the map radius was tried: in a WOMD scene
    most chunks do, and the gathers cost more than they save.)
    """
    x, y = chunks.xy_by_point
    cx, cy = np.asarray(centre_xy_m, dtype=np.float64)
    d2 = x - cx
    d2 *= d2
    dy = y - cy
    dy *= dy
    d2 += dy  # (K, C): (x - cx)^2 + (y - cy)^2, inf at invalid points
    return d2.min(axis=0)


def nearest_from_distance2(d2: np.ndarray, max_chunks: int, radius_m: float) -> np.ndarray:
    """(M',) indices of the chunks with d2 (m^2) within radius_m, nearest first, M' <= M.

    Ties at the ranking resolution go to the lower chunk index.
    """
    inside = np.flatnonzero(d2 <= radius_m * radius_m)
    order = np.lexsort((inside, quantise_distance(np.sqrt(d2[inside]))))
    return inside[order[:max_chunks]].astype(np.int64)


def nearest_from_distance2_many(
    d2: np.ndarray, max_chunks: int, radius_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """`nearest_from_distance2` of every row of d2 (N, C) at once.

    Returns:
        ((S,) int64 chunk indices, (N,) int64 how many of them belong to each row): row 0's
        selection first, then row 1's, ... Each row's selection is the one
        `nearest_from_distance2(d2[row], ...)` returns (same keys, same order).
    """
    rows, inside = np.nonzero(d2 <= radius_m * radius_m)
    key = quantise_distance(np.sqrt(d2[rows, inside]))
    return first_per_row(rows, key, inside, d2.shape[0], d2.shape[1], max_chunks)


def first_per_row(
    rows: np.ndarray,
    key: np.ndarray,
    index: np.ndarray,
    num_rows: int,
    num_index: int,
    keep: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Rank the entries of each row by (key, index) and keep the first `keep` of each row.

    Args:
        rows: (S,) int64 row of each entry, in [0, num_rows).
        key: (S,) int64 ranking key (>= 0), smaller first.
        index: (S,) int64 the entry's index in [0, num_index), the tie-break.
        num_rows: rows.
        num_index: bound on the indices.
        keep: the most entries kept per row.

    Returns:
        ((S',) int64 indices of the kept entries, row by row, each row ranked; (num_rows,)
        int64 kept per row).
    """
    span = int(key.max()) + 1 if key.shape[0] else 1
    if num_rows * span * max(num_index, 1) < 2**62:
        # (row, key, index) packed into one int64 and sorted by value: 10-20x faster here
        # than a lexsort of the three keys, and the same order (indices are unique per row).
        packed = np.sort((rows * span + key) * num_index + index)
        sorted_rows, sorted_index = packed // (span * num_index), packed % num_index
    else:
        order = np.lexsort((index, key, rows))
        sorted_rows, sorted_index = rows[order], index[order]
    counts = np.bincount(sorted_rows, minlength=num_rows)
    rank = np.arange(sorted_rows.shape[0]) - np.repeat(np.cumsum(counts) - counts, counts)
    return sorted_index[rank < keep].astype(np.int64), np.minimum(counts, keep).astype(np.int64)


ORDER_RESOLUTION_M: float = 0.1
"""Distances are ranked at this resolution, ties broken by index: the same scene decoded from
float32 (tf.Example) or float64 (Scenario proto) coordinates then ranks its chunks and
neighbours the same way, symmetric scenes included."""


def quantise_distance(dist_m: np.ndarray) -> np.ndarray:
    """(N,) distances -> (N,) int64 multiples of ORDER_RESOLUTION_M (the ranking key)."""
    return np.round(np.asarray(dist_m) / ORDER_RESOLUTION_M).astype(np.int64)
