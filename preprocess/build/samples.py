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

from preprocess.config import PreprocessConfig
from preprocess.build.frames import points_to_local, wrap_angle
from preprocess.build.polylines import NO_SIGNAL, MapChunks, build_map_chunks, nearest_chunks
from preprocess.womd.scenario import (
    WOMD_CURRENT_INDEX,
    WOMD_NUM_PAST_STEPS,
    WOMD_NUM_STEPS,
    Scenario,
)
from preprocess.build.select import PairSelection, Skip, select_neighbours, select_pairs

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
            a map point.
    """
    tracks = scenario.tracks
    if tracks.xyz_m.shape[1] != WOMD_NUM_STEPS or scenario.current_time_index != WOMD_CURRENT_INDEX:
        raise BadScenarioError(
            f"expected {WOMD_NUM_STEPS} steps with current index {WOMD_CURRENT_INDEX}, got "
            f"{tracks.xyz_m.shape[1]} steps, current index {scenario.current_time_index}"
        )
    # One sum per state: a NaN or inf anywhere in it makes the sum non-finite (cheap, one pass).
    total = tracks.xyz_m[..., 0] + tracks.xyz_m[..., 1] + tracks.heading_rad
    total = total + tracks.velocity_mps[..., 0] + tracks.velocity_mps[..., 1]
    total = total + tracks.size_m[..., 0] + tracks.size_m[..., 1]
    with np.errstate(invalid="ignore", over="ignore"):
        bad = tracks.valid & ~np.isfinite(total)
    if bad.any():
        a, t = np.argwhere(bad)[0]
        raise BadScenarioError(
            f"NaN coordinates: track id {int(tracks.ids[a])} (index {int(a)}) step {int(t)} "
            f"is marked valid but not finite ({int(bad.sum())} such states)"
        )
    pts = scenario.map.points_m
    if not np.isfinite(pts[:, 0] + pts[:, 1]).all():
        map_bad = ~np.isfinite(pts[:, 0] + pts[:, 1])
        p = int(np.argmax(map_bad))
        f = int(np.searchsorted(scenario.map.point_offsets, p, side="right") - 1)
        raise BadScenarioError(
            f"NaN coordinates: map feature id {int(scenario.map.ids[f])} point {p} is not finite"
        )


def build_samples(scenario: Scenario, config: PreprocessConfig) -> tuple[SampleArrays, list[Skip]]:
    """All samples of one scenario, and the skipped candidates with their reasons.

    Args:
        scenario: the decoded scenario, world coordinates.
        config: preprocessing settings.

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
    chunks = build_map_chunks(
        scenario.map,
        scenario.traffic_lights,
        past_steps,
        config.chunk_points,
        config.chunk_spacing_m,
    )
    flags = _agent_flags(scenario)
    per_sample = [_one_sample(scenario, pair, chunks, flags, config) for pair in pairs]
    stacked = {k: np.stack([s[k] for s in per_sample]) for k in per_sample[0]}
    return SampleArrays(scenario_id=scenario.scenario_id, **stacked), skips


def empty_samples(scenario: Scenario, config: PreprocessConfig) -> SampleArrays:
    """Return a `SampleArrays` with N = 0 and the configured shapes."""
    a, m, k = config.max_agents, config.max_map_chunks, config.chunk_points
    t, p = WOMD_NUM_STEPS, WOMD_NUM_PAST_STEPS
    z = np.zeros
    return SampleArrays(
        scenario_id=scenario.scenario_id,
        agent_track_ids=z((0, a), np.int64),
        agent_track_index=z((0, a), np.int32),
        agent_types=z((0, a), np.int8),
        agent_flags=z((0, a), np.uint8),
        agent_states=z((0, a, t, NUM_AGENT_FEATURES), np.float32),
        agent_valid=z((0, a, t), np.uint8),
        map_points=z((0, m, k, 2), np.float32),
        map_valid=z((0, m, k), np.uint8),
        map_types=z((0, m), np.int8),
        map_feature_ids=z((0, m), np.int64),
        map_tl_state=z((0, m, p), np.int8),
        frame_origin_xy_m=z((0, 2), np.float64),
        frame_yaw_rad=z((0,), np.float64),
        timestamps_s=z((0, t), np.float32),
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
    ooi = np.isin(tracks.ids, np.asarray(scenario.objects_of_interest, dtype=np.int64))
    flags[ooi] |= FLAG_OBJECT_OF_INTEREST
    return flags


def _one_sample(
    scenario: Scenario,
    pair: PairSelection,
    chunks: MapChunks,
    flags: np.ndarray,
    config: PreprocessConfig,
) -> dict[str, np.ndarray]:
    tracks = scenario.tracks
    cur = scenario.current_time_index
    neighbours = select_neighbours(scenario, pair, config)
    rows = np.concatenate([[pair.predicted_index, pair.ego_index], neighbours]).astype(np.int64)
    n_rows = rows.shape[0]
    origin = tracks.xyz_m[pair.predicted_index, cur, :2].astype(np.float64)
    yaw = float(tracks.heading_rad[pair.predicted_index, cur])

    valid = tracks.valid[rows]  # (n, T)
    a = config.max_agents
    agent_states = np.zeros((a, WOMD_NUM_STEPS, NUM_AGENT_FEATURES), np.float32)
    # Written feature by feature into the float32 output (positions computed in float64):
    # the same maths as frames.points_to_local / vectors_to_local, without temporaries.
    c, s = np.cos(yaw), np.sin(yaw)
    out = agent_states[:n_rows]
    dx = tracks.xyz_m[rows, :, 0] - origin[0]
    dy = tracks.xyz_m[rows, :, 1] - origin[1]
    out[..., 0] = c * dx + s * dy
    out[..., 1] = c * dy - s * dx
    out[..., 2] = wrap_angle(tracks.heading_rad[rows].astype(np.float64) - yaw)
    vel = tracks.velocity_mps[rows].astype(np.float64)
    out[..., 3] = c * vel[..., 0] + s * vel[..., 1]
    out[..., 4] = c * vel[..., 1] - s * vel[..., 0]
    out[..., 5:7] = tracks.size_m[rows, :, :2]
    np.copyto(out, 0.0, where=~valid[..., None])

    agent_valid = np.zeros((a, WOMD_NUM_STEPS), np.uint8)
    agent_valid[:n_rows] = valid
    track_ids = np.full(a, -1, np.int64)
    track_ids[:n_rows] = tracks.ids[rows]
    track_index = np.full(a, -1, np.int32)
    track_index[:n_rows] = rows
    types = np.zeros(a, np.int8)
    types[:n_rows] = tracks.types[rows]
    agent_flags = np.zeros(a, np.uint8)
    agent_flags[:n_rows] = flags[rows]

    m, k = config.max_map_chunks, config.chunk_points
    centres = tracks.xyz_m[[pair.predicted_index, pair.ego_index], cur, :2].astype(np.float64)
    sel = nearest_chunks(chunks, centres, m, config.map_radius_m)
    n_chunks = sel.shape[0]
    map_points = np.zeros((m, k, 2), np.float32)
    map_valid = np.zeros((m, k), np.uint8)
    map_types = np.full(m, -1, np.int8)
    map_ids = np.full(m, -1, np.int64)
    map_tl = np.full((m, WOMD_NUM_PAST_STEPS), NO_SIGNAL, np.int8)
    if n_chunks:
        ch_valid = chunks.valid[sel]
        local = points_to_local(chunks.points_xy_m[sel], origin, yaw)
        map_points[:n_chunks] = np.where(ch_valid[..., None], local, 0.0)
        map_valid[:n_chunks] = ch_valid
        map_types[:n_chunks] = chunks.types[sel]
        map_ids[:n_chunks] = chunks.feature_ids[sel]
        map_tl[:n_chunks] = chunks.tl_states[sel]

    return {
        "agent_track_ids": track_ids,
        "agent_track_index": track_index,
        "agent_types": types,
        "agent_flags": agent_flags,
        "agent_states": agent_states,
        "agent_valid": agent_valid,
        "map_points": map_points,
        "map_valid": map_valid,
        "map_types": map_types,
        "map_feature_ids": map_ids,
        "map_tl_state": map_tl,
        "frame_origin_xy_m": origin,
        "frame_yaw_rad": np.asarray(yaw, np.float64),
        "timestamps_s": np.asarray(scenario.timestamps_s, np.float32),
    }
