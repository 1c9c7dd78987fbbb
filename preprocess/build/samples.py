"""Scenario -> training samples (pure numpy, vectorised over agents, steps and map points).

One sample per (predicted agent, ego) pair. Everything is stored in the *sample frame*: origin
at the stored predicted agent (agent row 0) at the current step, x axis along its heading. The
world pose of that frame is stored with the sample, so forecasts map back to world coordinates
and the loader can re-centre on the ego instead (role swap). Because only relative geometry is
stored, a rigid motion of the whole scene leaves every stored array unchanged (tested).

Agent rows: 0 = predicted agent, 1 = ego (stored roles), 2.. = neighbours, nearest first;
padding rows have track id -1 and no valid step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from preprocess.build.frames import wrap_angle
from preprocess.build.polylines import (
    MAX_RESAMPLED_POINTS,
    NO_SIGNAL,
    MapChunks,
    MapTooLongError,
    build_map_chunks,
    chunk_distance2,
    nearest_from_distance2_many,
)
from preprocess.build.select import NeighbourScene, PairSelection, Skip, select_pairs
from preprocess.config import PreprocessConfig
from preprocess.womd.checks import MAX_ABS_VALUE, find_bad_map_point, find_bad_state
from preprocess.womd.scenario import (
    WOMD_CURRENT_INDEX,
    WOMD_NUM_PAST_STEPS,
    WOMD_NUM_STEPS,
    Scenario,
)

AGENT_FEATURES: tuple[str, ...] = (
    "x_m",
    "y_m",
    "heading_rad",
    "vx_mps",
    "vy_mps",
    "length_m",
    "width_m",
)
"""Last axis of `agent_states`, in order."""
NUM_AGENT_FEATURES: int = len(AGENT_FEATURES)

FLAG_SDC: int = 1
FLAG_TRACKS_TO_PREDICT: int = 2
FLAG_OBJECT_OF_INTEREST: int = 4


class BadScenarioError(ValueError):
    """The scenario content cannot make samples (NaN coordinates, wrong number of steps).

    The pipeline turns it into an `InvalidScenarioError` naming the file, record and offset.
    """


@dataclass
class SampleArrays:
    """Samples of one scenario, stacked.

    N = samples, A = agent rows, M = map chunks, K = points per chunk, T = 91 steps,
    P = 11 past steps (incl. current).

    Attributes:
        scenario_id: the scenario id (same for all N).
        agent_track_ids: (N, A) int64 track IDs, -1 for padding rows.
        agent_track_index: (N, A) int32 index into the scenario's tracks (tf.Example: the slot).
        agent_types: (N, A) int8 `ObjectType`, 0 for padding.
        agent_flags: (N, A) uint8 bit set: 1 sdc, 2 tracks_to_predict, 4 object_of_interest.
        agent_states: (N, A, T, 7) float32 (x, y, heading, vx, vy, length, width) in the sample
            frame (m, rad, m/s); 0 where invalid.
        agent_valid: (N, A, T) uint8.
        map_points: (N, M, K, 2) float32 sample-frame points, metres; 0 where invalid.
        map_valid: (N, M, K) uint8.
        map_types: (N, M) int8 `MapType`, -1 for padding chunks.
        map_feature_ids: (N, M) int64, -1 for padding chunks.
        map_tl_state: (N, M, P) int8 `SignalState` per past step, -1 = no signal.
        frame_origin_xy_m: (N, 2) float64 world position of the sample-frame origin.
        frame_yaw_rad: (N,) float64 world yaw of the sample-frame x axis.
        timestamps_s: (N, T) float32 record timestamps, seconds.
    """

    scenario_id: str
    agent_track_ids: np.ndarray
    agent_track_index: np.ndarray
    agent_types: np.ndarray
    agent_flags: np.ndarray
    agent_states: np.ndarray
    agent_valid: np.ndarray
    map_points: np.ndarray
    map_valid: np.ndarray
    map_types: np.ndarray
    map_feature_ids: np.ndarray
    map_tl_state: np.ndarray
    frame_origin_xy_m: np.ndarray
    frame_yaw_rad: np.ndarray
    timestamps_s: np.ndarray

    @property
    def num_samples(self) -> int:
        """Number of samples N."""
        return int(self.agent_states.shape[0])


def check_scenario(scenario: Scenario) -> None:
    """Reject content no sample can be built from.

    Raises:
        BadScenarioError: wrong step count or current index, NaN/inf in a valid track state or
            a map point, or a value there beyond +-MAX_ABS_VALUE (docs/preprocess.md, "Bad
            values"; the decoders reject all of these already, this guards scenarios built
            in code).
    """
    tracks = scenario.tracks
    if tracks.xyz_m.shape[1] != WOMD_NUM_STEPS or scenario.current_time_index != WOMD_CURRENT_INDEX:
        raise BadScenarioError(
            f"expected {WOMD_NUM_STEPS} steps with current index {WOMD_CURRENT_INDEX}, got "
            f"{tracks.xyz_m.shape[1]} steps, current index {scenario.current_time_index}"
        )
    # Two reductions per array when all is well (the decoders checked the same already).
    bad_state = find_bad_state(tracks)
    if bad_state is not None:
        a, t, name, value = bad_state
        where = f"track id {int(tracks.ids[a])} (index {a}) step {t}"
        if not np.isfinite(value):
            raise BadScenarioError(f"NaN coordinates: {where} is marked valid but not finite")
        raise BadScenarioError(
            f"absurd value: {name} = {value:.6g} of {where} is beyond +-{MAX_ABS_VALUE:.0e}"
        )
    bad_point = find_bad_map_point(scenario.map)
    if bad_point is not None:
        f, p, value = bad_point
        where = f"map feature id {int(scenario.map.ids[f])} point {p}"
        if not np.isfinite(value):
            raise BadScenarioError(f"NaN coordinates: {where} is not finite")
        raise BadScenarioError(
            f"absurd coordinate: {where} is at {value:.6g} m, beyond +-{MAX_ABS_VALUE:.0e} m"
        )


def build_samples(
    scenario: Scenario, config: PreprocessConfig, map_geometry: MapChunks | None = None
) -> tuple[SampleArrays, list[Skip]]:
    """All samples of one scenario, and the skipped candidates with their reasons.

    Args:
        scenario: the decoded scenario, world coordinates.
        config: preprocessing settings.
        map_geometry: the chunks of this scenario's map built before
            (`polylines.map_chunk_geometry` with the config's chunk points and spacing), or
            None to build them: the same samples either way.

    Returns:
        (samples, possibly N = 0; skips).

    Raises:
        BadScenarioError: see `check_scenario`.
    """
    check_scenario(scenario)
    pairs, skips = select_pairs(scenario, config.pairs)
    if not pairs:
        return empty_samples(scenario, config), skips
    cur = scenario.current_time_index
    past_steps = np.arange(cur - WOMD_NUM_PAST_STEPS + 1, cur + 1)
    try:
        chunks = build_map_chunks(
            scenario.map,
            scenario.traffic_lights,
            past_steps,
            config.chunk_points,
            config.chunk_spacing_m,
            map_geometry,
        )
    except MapTooLongError as exc:
        feature_id = int(scenario.map.ids[exc.feature])
        raise BadScenarioError(
            f"map too long: resampled at {config.chunk_spacing_m} m it would have {exc.points} "
            f"points, more than {MAX_RESAMPLED_POINTS}; the longest is map feature id "
            f"{feature_id} (feature {exc.feature}), {exc.length_m:.6g} m long (a point far from "
            "the others?)"
        ) from exc
    scene = _SceneCache(scenario, chunks, config)
    out = padded_samples(scenario, config, len(pairs))
    _fill_samples(out, scene, pairs, config)
    return out, skips


def empty_samples(scenario: Scenario, config: PreprocessConfig) -> SampleArrays:
    """Return a `SampleArrays` with N = 0 and the configured shapes."""
    return padded_samples(scenario, config, 0)


def padded_samples(scenario: Scenario, config: PreprocessConfig, num: int) -> SampleArrays:
    """`num` samples of padding only (the fill values of every array), to be filled in.

    Filled in place, sample by sample: no per-sample arrays to stack afterwards.
    """
    a, m, k = config.max_agents, config.max_map_chunks, config.chunk_points
    t, p = WOMD_NUM_STEPS, WOMD_NUM_PAST_STEPS
    z, full = np.zeros, np.full
    return SampleArrays(
        scenario_id=scenario.scenario_id,
        agent_track_ids=full((num, a), -1, np.int64),
        agent_track_index=full((num, a), -1, np.int32),
        agent_types=z((num, a), np.int8),
        agent_flags=z((num, a), np.uint8),
        agent_states=z((num, a, t, NUM_AGENT_FEATURES), np.float32),
        agent_valid=z((num, a, t), np.uint8),
        map_points=z((num, m, k, 2), np.float32),
        map_valid=z((num, m, k), np.uint8),
        map_types=full((num, m), -1, np.int8),
        map_feature_ids=full((num, m), -1, np.int64),
        map_tl_state=full((num, m, p), NO_SIGNAL, np.int8),
        frame_origin_xy_m=z((num, 2), np.float64),
        frame_yaw_rad=z((num,), np.float64),
        timestamps_s=np.broadcast_to(
            np.asarray(scenario.timestamps_s, np.float32), (num, t)
        ).copy(),
    )


def _agent_flags(scenario: Scenario) -> np.ndarray:
    tracks = scenario.tracks
    num = tracks.ids.shape[0]
    flags = np.zeros(num, np.uint8)
    if 0 <= scenario.sdc_index < num:
        flags[scenario.sdc_index] |= FLAG_SDC
    ttp = np.asarray(scenario.tracks_to_predict, dtype=np.int64)
    ttp = ttp[(ttp >= 0) & (ttp < num)]
    flags[ttp] |= FLAG_TRACKS_TO_PREDICT
    ooi_ids = np.asarray(scenario.objects_of_interest, dtype=np.int64)
    ooi = (tracks.ids[:, None] == ooi_ids[None, :]).any(axis=1)  # np.isin, 3x faster for 2 ids
    flags[ooi] |= FLAG_OBJECT_OF_INTEREST
    return flags


class _SceneCache:
    """Per-scenario quantities shared by its samples, computed once (or on first use).

    The distances of the agents and of the map chunks to an agent of a pair depend on that
    agent only, so in sdc mode (the sdc is the ego of every sample) they are computed once
    per scenario instead of once per sample; the track columns are split into contiguous
    (A, T) arrays once, so that each sample gathers its rows without strided copies. Same
    arithmetic as `select_neighbours`, `nearest_chunks` and `frames.points_to_local`, hence
    the same bits.
    """

    def __init__(self, scenario: Scenario, chunks: MapChunks, config: PreprocessConfig) -> None:
        tracks = scenario.tracks
        self.scenario = scenario
        self.chunks = chunks
        self.neighbours = NeighbourScene.of(scenario, config)
        self.flags = _agent_flags(scenario)
        self.x_m = np.ascontiguousarray(tracks.xyz_m[..., 0])  # (A, T) float64
        self.y_m = np.ascontiguousarray(tracks.xyz_m[..., 1])
        self.heading_rad = tracks.heading_rad.astype(np.float64)
        self.vx_mps = tracks.velocity_mps[..., 0].astype(np.float64)
        self.vy_mps = tracks.velocity_mps[..., 1].astype(np.float64)
        self.length_m = np.ascontiguousarray(tracks.size_m[..., 0])  # float32
        self.width_m = np.ascontiguousarray(tracks.size_m[..., 1])
        self.invalid = ~tracks.valid
        self._chunk_d2: dict[int, np.ndarray] = {}

    def chunk_distance2(self, track: int) -> np.ndarray:
        """(C,) squared distance (m^2) of each map chunk to agent `track` at the current step."""
        if track not in self._chunk_d2:
            centre = self.neighbours.xy_m[track].astype(np.float64)
            self._chunk_d2[track] = chunk_distance2(self.chunks, centre)
        return self._chunk_d2[track]


def _fill_samples(
    out: SampleArrays, scene: _SceneCache, pairs: list[PairSelection], config: PreprocessConfig
) -> None:
    """Write every sample of `out` (padding already in place): pairs, neighbours and map.

    Vectorised over the samples: the (sample, row) entries of all samples are gathered and
    transformed at once, as are the (sample, chunk) entries. Each value goes through the
    same float64 operations in the same order as one sample at a time would (per entry:
    subtract its sample's origin, rotate by its sample's yaw), hence the same bits.
    """
    scenario = scene.scenario
    tracks = scenario.tracks
    cur = scenario.current_time_index
    num = len(pairs)
    predicted = np.fromiter((p.predicted_index for p in pairs), np.int64, num)
    origin = tracks.xyz_m[predicted, cur, :2].astype(np.float64)  # (N, 2)
    yaw = tracks.heading_rad[predicted, cur].astype(np.float64)  # (N,)
    out.frame_origin_xy_m[:] = origin
    out.frame_yaw_rad[:] = yaw
    cos, sin = np.cos(yaw), np.sin(yaw)

    # Neighbours of all pairs ranked at once (the same keys and order as one pair at a time).
    near = scene.neighbours
    ego = np.fromiter((p.ego_index for p in pairs), np.int64, num)
    dist = np.minimum(
        np.stack([near.distance_m(int(t)) for t in predicted]),
        np.stack([near.distance_m(int(t)) for t in ego]),
    )
    kept, per_pair = near.rank_many(pairs, dist, config.max_neighbours)
    sample, slot = _entries((per_pair + 2).tolist())
    rows = np.empty(sample.shape[0], np.int64)  # (E,) track of each entry: pair, neighbours
    starts = slot == 0
    rows[starts] = predicted
    rows[np.flatnonzero(starts) + 1] = ego
    rows[slot >= 2] = kept

    # Scratch in the output's layout (E, T, F): each feature is written with a stride, then
    # the entries go in place as whole contiguous rows (a scatter of E blocks). Measured
    # about twice as fast as a feature-major scratch scattered through a transposed view,
    # whose element-by-element copy cost more than the strided writes save. Positions in
    # float64, as frames.points_to_local does.
    c, s = cos[sample, None], sin[sample, None]
    feats = np.empty((rows.shape[0], WOMD_NUM_STEPS, NUM_AGENT_FEATURES), np.float32)
    dx = scene.x_m[rows]
    dx -= origin[sample, 0, None]
    dy = scene.y_m[rows]
    dy -= origin[sample, 1, None]
    feats[..., 0] = c * dx + s * dy
    feats[..., 1] = c * dy - s * dx
    heading = scene.heading_rad[rows]
    heading -= yaw[sample, None]
    feats[..., 2] = wrap_angle(heading)
    vx, vy = scene.vx_mps[rows], scene.vy_mps[rows]
    feats[..., 3] = c * vx + s * vy
    feats[..., 4] = c * vy - s * vx
    feats[..., 5] = scene.length_m[rows]
    feats[..., 6] = scene.width_m[rows]
    invalid = scene.invalid[rows]
    _zero_rows(feats, invalid)
    num_rows = out.agent_states.shape[1]
    out.agent_states.reshape(-1, WOMD_NUM_STEPS, NUM_AGENT_FEATURES)[sample * num_rows + slot] = (
        feats
    )
    out.agent_valid[sample, slot] = ~invalid
    out.agent_track_ids[sample, slot] = tracks.ids[rows]
    out.agent_track_index[sample, slot] = rows
    out.agent_types[sample, slot] = tracks.types[rows]
    out.agent_flags[sample, slot] = scene.flags[rows]

    chunks = scene.chunks
    if chunks.num_chunks == 0:
        return
    d2 = np.minimum(
        np.stack([scene.chunk_distance2(int(t)) for t in predicted]),
        np.stack([scene.chunk_distance2(int(t)) for t in ego]),
    )
    sel, per_sample = nearest_from_distance2_many(d2, config.max_map_chunks, config.map_radius_m)
    if sel.shape[0] == 0:
        return
    counts = per_sample.tolist()
    sample, slot = _entries(counts)
    ch_valid = chunks.valid[sel]
    local = _points_to_local_many(chunks.points_xy_m[sel], counts, origin, cos, sin)
    _zero_rows(local, ~ch_valid)  # as np.where(valid, local, 0.0), in place
    out.map_points[sample, slot] = local
    out.map_valid[sample, slot] = ch_valid
    out.map_types[sample, slot] = chunks.types[sel]
    out.map_feature_ids[sample, slot] = chunks.feature_ids[sel]
    out.map_tl_state[sample, slot] = chunks.tl_states[sel]


def _zero_rows(values: np.ndarray, mask: np.ndarray) -> None:
    """Set `values[mask] = 0` in place, for C-contiguous `values` of shape (*mask.shape, W).

    Each masked row of W values is written as one opaque item (a void view) at the indices
    of the mask: numpy's boolean-mask assignment loops over the W values of every row, 3-5x
    slower here (1024 x 20 map points: 480 -> 90 us). Zero bytes are +0.0, as before.
    """
    row = np.dtype((np.void, values[(0,) * mask.ndim].nbytes)) if values.size else None
    if row is None or not values.flags.c_contiguous:
        values[mask] = 0
        return
    values.view(row).reshape(mask.size)[np.flatnonzero(mask)] = np.zeros((), row)


def _entries(counts: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """((E,) sample, (E,) slot within the sample) of `counts[i]` entries per sample i."""
    sizes = np.asarray(counts, dtype=np.int64)
    sample = np.repeat(np.arange(sizes.shape[0]), sizes)
    slot = np.arange(sample.shape[0]) - np.repeat(np.cumsum(sizes) - sizes, sizes)
    return sample, slot


def _points_to_local_many(
    points_xy_m: np.ndarray,
    counts: list[int],
    origin_xy_m: np.ndarray,
    cos: np.ndarray,
    sin: np.ndarray,
) -> np.ndarray:
    """`frames.points_to_local` of the chunks of several samples, each in its sample's frame.

    Args:
        points_xy_m: (E, K, 2) world points, metres: `counts[0]` entries of sample 0, then
            `counts[1]` of sample 1, ...
        counts: (N,) entries per sample.
        origin_xy_m: (N, 2) frame origin of each sample, metres.
        cos: (N,) cosine of each sample's frame yaw.
        sin: (N,) its sine.

    Returns:
        (E, K, 2) float64 local points. Per sample one (E_i * K, 2) @ (2, 2) product: the
        matrix product rounds as `points_to_local`'s (K, 2) @ (2, 2) per chunk does (the
        BLAS kernel fuses the multiply-adds, so elementwise x * c + y * s would differ in the
        last bit), in one call instead of one per chunk.
    """
    points = np.asarray(points_xy_m, dtype=np.float64)
    local = np.empty(points.shape)
    start = 0
    for i, count in enumerate(counts):
        if count == 0:
            continue
        part = points[start : start + count].reshape(-1, 2) - origin_xy_m[i]
        rot = np.array([[cos[i], -sin[i]], [sin[i], cos[i]]], dtype=np.float64)
        np.matmul(part, rot, out=local[start : start + count].reshape(-1, 2))
        start += count
    return local
