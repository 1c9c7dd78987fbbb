"""Scenarios built in code for the pipeline tests (world coordinates, seeded)."""

from __future__ import annotations

import numpy as np

from preprocess.womd.scenario import (
    WOMD_NUM_STEPS,
    MapFeatures,
    MapType,
    Scenario,
    SignalState,
    SourceFormat,
    Tracks,
    TrafficLights,
)


def make_scenario(
    seed: int = 0,
    num_tracks: int = 12,
    ooi_indices: tuple[int, ...] = (3, 1),
    origin_xy_m: tuple[float, float] = (1200.0, -3400.0),
) -> Scenario:
    """A plausible crossing: two straight lanes, a road edge, a crosswalk, a stop sign,
    `num_tracks` agents with constant velocities, a few invalid steps, one signal."""
    rng = np.random.default_rng(seed)
    t = WOMD_NUM_STEPS
    ox, oy = origin_xy_m
    # Map: lane along x (id 100), lane along y (id 200), road edge, crosswalk polygon, stop sign.
    lane_x = np.stack([np.linspace(-60, 60, 241), np.zeros(241)], axis=1)
    lane_y = np.stack([np.full(161, 2.0), np.linspace(-40, 40, 161)], axis=1)
    edge = np.stack([np.linspace(-60, 60, 121), np.full(121, -4.0)], axis=1)
    crosswalk = np.array([[5.0, -4.0], [8.0, -4.0], [8.0, 4.0], [5.0, 4.0]])
    stop = np.array([[-3.0, -2.0]])
    polys = [lane_x, lane_y, edge, crosswalk, stop]
    types = np.array(
        [
            MapType.LANE_SURFACE_STREET,
            MapType.LANE_SURFACE_STREET,
            MapType.ROAD_EDGE_BOUNDARY,
            MapType.CROSSWALK,
            MapType.STOP_SIGN,
        ],
        np.int8,
    )
    pts = np.concatenate(polys)
    pts3 = np.concatenate([pts + [ox, oy], np.zeros((len(pts), 1))], axis=1)
    offsets = np.concatenate([[0], np.cumsum([len(p) for p in polys])]).astype(np.int64)
    map_features = MapFeatures(
        ids=np.array([100, 200, 300, 400, 500], np.int64),
        types=types,
        point_offsets=offsets,
        points_m=pts3,
    )
    # Tracks: constant velocity, random start within 40 m.
    start = rng.uniform(-35, 35, size=(num_tracks, 2))
    vel = rng.uniform(-8, 8, size=(num_tracks, 2))
    vel[::4] = 0.0  # some static agents
    steps = np.arange(t)[None, :, None] * 0.1
    xy = start[:, None, :] + vel[:, None, :] * steps
    xyz = np.concatenate([xy + [ox, oy], np.zeros((num_tracks, t, 1))], axis=2)
    heading = np.where(
        np.linalg.norm(vel, axis=1) > 0,
        np.arctan2(vel[:, 1], vel[:, 0]),
        rng.uniform(-np.pi, np.pi, num_tracks),
    )
    heading_t = np.repeat(heading[:, None], t, axis=1).astype(np.float32)
    size = np.tile(np.array([4.5, 2.0, 1.6], np.float32), (num_tracks, t, 1))
    valid = np.ones((num_tracks, t), bool)
    valid[0, :5] = False
    valid[2 % num_tracks, 60:] = False
    valid[5 % num_tracks, 30:40] = False
    xyz[~valid] = -1.0
    tracks = Tracks(
        ids=(np.arange(num_tracks) * 7 + 11).astype(np.int64),
        types=np.ones(num_tracks, np.int8),
        xyz_m=xyz,
        size_m=size,
        heading_rad=heading_t,
        velocity_mps=np.repeat(vel[:, None, :], t, axis=1).astype(np.float32),
        valid=valid,
    )
    # One signal on lane 100: STOP for steps 0-5, GO after.
    s = 2
    lane_ids = np.full((t, s), -1, np.int64)
    lane_ids[:, 0] = 100
    states = np.zeros((t, s), np.int8)
    states[:, 0] = SignalState.GO
    states[:6, 0] = SignalState.STOP
    lights_valid = np.zeros((t, s), bool)
    lights_valid[:, 0] = True
    lights = TrafficLights(
        lane_ids=lane_ids, states=states, stop_points_m=np.zeros((t, s, 3)), valid=lights_valid
    )
    return Scenario(
        scenario_id=f"synthetic-{seed}",
        timestamps_s=np.arange(t) * 0.1,
        current_time_index=10,
        sdc_index=num_tracks - 1,
        objects_of_interest=tracks.ids[list(ooi_indices)].astype(np.int64),
        tracks_to_predict=np.array([i for i in (3, 1, 4) if i < num_tracks - 1], np.int64),
        tracks=tracks,
        map=map_features,
        traffic_lights=lights,
        source=SourceFormat.SCENARIO,
    )


def transform_scenario(
    scenario: Scenario, yaw_rad: float, shift_xy_m: tuple[float, float]
) -> Scenario:
    """The same scene under a rigid motion: rotate by yaw about the world origin, then shift."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    rot = np.array([[c, -s], [s, c]])
    shift = np.asarray(shift_xy_m)
    tr = scenario.tracks
    xyz = tr.xyz_m.copy()
    xyz[..., :2] = xyz[..., :2] @ rot.T + shift
    tracks = Tracks(
        ids=tr.ids.copy(),
        types=tr.types.copy(),
        xyz_m=xyz,
        size_m=tr.size_m.copy(),
        heading_rad=(tr.heading_rad.astype(np.float64) + yaw_rad).astype(np.float32),
        velocity_mps=(tr.velocity_mps.astype(np.float64) @ rot.T).astype(np.float32),
        valid=tr.valid.copy(),
    )
    pts = scenario.map.points_m.copy()
    pts[:, :2] = pts[:, :2] @ rot.T + shift
    map_features = MapFeatures(
        ids=scenario.map.ids.copy(),
        types=scenario.map.types.copy(),
        point_offsets=scenario.map.point_offsets.copy(),
        points_m=pts,
    )
    return Scenario(
        scenario_id=scenario.scenario_id,
        timestamps_s=scenario.timestamps_s.copy(),
        current_time_index=scenario.current_time_index,
        sdc_index=scenario.sdc_index,
        objects_of_interest=scenario.objects_of_interest.copy(),
        tracks_to_predict=scenario.tracks_to_predict.copy(),
        tracks=tracks,
        map=map_features,
        traffic_lights=scenario.traffic_lights,
        source=scenario.source,
    )


def scenario_to_proto_bytes(scenario: Scenario) -> bytes:
    """Serialize a scenario built in code as a WOMD Scenario proto (lanes, edges, crosswalks,
    stop signs; signals), for tests that need real records on disk."""
    from preprocess.womd import proto as wp

    msg = wp.Scenario()
    msg.scenario_id = scenario.scenario_id
    msg.timestamps_seconds.extend(scenario.timestamps_s.tolist())
    msg.current_time_index = scenario.current_time_index
    msg.sdc_track_index = scenario.sdc_index
    msg.objects_of_interest.extend(int(i) for i in scenario.objects_of_interest)
    for idx in scenario.tracks_to_predict:
        msg.tracks_to_predict.add(track_index=int(idx), difficulty=1)
    tr = scenario.tracks
    for a in range(tr.ids.shape[0]):
        track = msg.tracks.add(id=int(tr.ids[a]), object_type=int(tr.types[a]))
        for t in range(tr.xyz_m.shape[1]):
            x, y, z = tr.xyz_m[a, t]
            length, width, height = tr.size_m[a, t]
            track.states.add(
                center_x=x,
                center_y=y,
                center_z=z,
                length=length,
                width=width,
                height=height,
                heading=tr.heading_rad[a, t],
                velocity_x=tr.velocity_mps[a, t, 0],
                velocity_y=tr.velocity_mps[a, t, 1],
                valid=bool(tr.valid[a, t]),
            )
    m = scenario.map
    for f in range(m.num_features):
        pts = m.points_m[m.point_offsets[f] : m.point_offsets[f + 1]]
        feat = msg.map_features.add(id=int(m.ids[f]))
        kind = MapType(int(m.types[f]))
        if kind in (MapType.LANE_FREEWAY, MapType.LANE_SURFACE_STREET, MapType.LANE_BIKE):
            target = feat.lane.polyline
            feat.lane.type = int(kind)
        elif kind in (MapType.ROAD_EDGE_BOUNDARY, MapType.ROAD_EDGE_MEDIAN):
            target = feat.road_edge.polyline
            feat.road_edge.type = 1 if kind == MapType.ROAD_EDGE_BOUNDARY else 2
        elif kind == MapType.CROSSWALK:
            target = feat.crosswalk.polygon
        elif kind == MapType.STOP_SIGN:
            feat.stop_sign.position.x, feat.stop_sign.position.y = (
                float(pts[0, 0]),
                float(pts[0, 1]),
            )
            continue
        else:
            raise ValueError(f"builder does not encode {kind!r}")
        for x, y, z in pts:
            target.add(x=x, y=y, z=z)
    lights = scenario.traffic_lights
    for t in range(lights.lane_ids.shape[0]):
        dyn = msg.dynamic_map_states.add()
        for s in range(lights.lane_ids.shape[1]):
            if lights.valid[t, s]:
                dyn.lane_states.add(lane=int(lights.lane_ids[t, s]), state=int(lights.states[t, s]))
    return msg.SerializeToString()
