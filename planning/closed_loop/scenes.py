"""Episodes' scenes: synth scenes regenerated from their seed, and the scene so far as a sample.

An episode is scene `index` of a synth seed (`synth.build`): the same plan, past and world
placement as the record `rap synth generate` wrote, so the sample the loop builds at the
current step is the one `rap preprocess` makes of that record, and the oracle's futures
(futures.parquet) belong to it.

At a replanning step t the scene so far is written as a WOMD `Scenario` whose current step is
t: steps t - 10 .. t are the history, the 80 future steps are marked invalid (unknown to the
planner); map and signals as in the record (signal states of the window's steps). It goes
through the preprocessing sample builder (`preprocess.build.samples.build_samples`, the same
code as `rap preprocess`) and the shard's Arrow layout (`to_record_batch`, read back with
`batch_from_table`), all in memory.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from preprocess.build.polylines import MapChunks, map_chunk_geometry
from preprocess.build.samples import SampleArrays, build_samples
from preprocess.config import PreprocessConfig
from preprocess.data.loader import SampleBatch, batch_from_table
from preprocess.shards.schema import arrow_schema, to_record_batch
from preprocess.womd.scenario import MapFeatures, ObjectType, Scenario, SourceFormat, Tracks
from synth.build import GeneratedScene, generate_scenes
from synth.families import FAMILIES
from synth.motion import DT_S
from synth.rules import logistic
from synth.scene import (
    CURRENT,
    STEPS,
    Layout,
    Placement,
    Rollout,
    ScenePlan,
    SceneStreams,
    scenario_map,
)

PAST: int = CURRENT + 1
"""Steps of history in a sample (the current one included)."""


class UnknownFamilyError(ValueError):
    """A family name that `rap synth` does not have."""


def check_families(families: Sequence[str]) -> tuple[str, ...]:
    """Return the names if every one is a synth family, else raise UnknownFamilyError."""
    for name in families:
        if name not in FAMILIES:
            raise UnknownFamilyError(
                f"unknown family {name!r}; known: {', '.join(FAMILIES)}"
            )
    if not families:
        raise UnknownFamilyError("no family given")
    return tuple(families)


@dataclass(frozen=True)
class SceneMap:
    """A scene's map as the record holds it, and its chunks (no signal states).

    Attributes:
        key: (chunk points, chunk spacing) the chunks were cut with.
        features: the world map features (`synth.scene.scenario_map`).
        geometry: `preprocess.build.polylines.map_chunk_geometry` of them.
    """

    key: tuple[int, float]
    features: MapFeatures
    geometry: MapChunks


@dataclass
class EpisodeScene:
    """One scene, ready for a closed-loop episode.

    Attributes:
        index: scene index of the seed.
        family: its family.
        plan: a fresh plan (its controller's caches unused).
        streams: fresh streams; the past stream has planned the scene (as in the generator).
        generated: the recorded scene (its record, labels, placement, track ids).
        order: (A,) plan agent index of each written track.
        micros: (91,) timestamps of the record, microseconds.
    """

    index: int
    family: str
    plan: ScenePlan
    streams: SceneStreams
    generated: GeneratedScene | None = None
    order: np.ndarray | None = None
    micros: np.ndarray | None = None
    maps: dict[tuple[int, float], SceneMap] = field(default_factory=dict)

    def scene_map(self, config: PreprocessConfig) -> SceneMap:
        """Return the record's map and its chunks, built on first use and kept (one per scene).

        Every replanning step writes the same map; only the signal states of the window
        change, and the sample builder recomputes those (`build_samples(map_geometry=...)`).
        A copy made by `dataclasses.replace` (a fresh plan for another row) shares the
        cache: the map is the scene's, whatever its plan's draws.
        """
        key = (config.chunk_points, config.chunk_spacing_m)
        if key not in self.maps:
            features = scenario_map(self.plan.layout, self.placement)
            geometry = map_chunk_geometry(features, config.chunk_points, config.chunk_spacing_m)
            self.maps[key] = SceneMap(key, features, geometry)
        return self.maps[key]

    @property
    def record(self) -> GeneratedScene:
        """The recorded scene (a scene built by hand has none: no samples, no futures)."""
        if self.generated is None:
            raise ValueError(f"scene {self.index} ({self.family}) has no record")
        return self.generated

    @property
    def placement(self) -> Placement:
        """World placement of the layout frame."""
        place = self.record.placement
        assert place is not None
        return place

    @property
    def scenario_id(self) -> str:
        """The record's scenario_id (or the family and index of a scene without one)."""
        if self.generated is None:
            return f"{self.family}-{self.index}"
        return self.generated.scenario.scenario_id

    def track_id(self, agent: int) -> int:
        """Track ID of a plan agent in the record."""
        return int(self.record.track_ids[agent])


def fresh_streams(seed: int, index: int, family: str) -> tuple[ScenePlan, SceneStreams]:
    """Plan scene `index` of `seed` again from its own streams (`synth.build` derivation)."""
    past, future, resample, _ = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed, spawn_key=(index,)).spawn(4)
    )
    plan = FAMILIES[family](past)
    return plan, SceneStreams(past, future, resample)


def load_episode_scenes(
    seed: int, indices: Sequence[int], families: Sequence[str]
) -> list[EpisodeScene]:
    """Regenerate scenes `indices` of `seed` (families cycled as in `rap synth generate`).

    Raises:
        UnknownFamilyError: a family name synth does not have.
    """
    check_families(families)
    generated = generate_scenes(seed, list(indices), list(families))
    out = []
    for index, gen in zip(indices, generated, strict=True):
        plan, streams = fresh_streams(seed, index, gen.plan.family)
        ids = gen.scenario.tracks.ids
        where = {int(t): i for i, t in enumerate(gen.track_ids)}
        order = np.array([where[int(t)] for t in ids], dtype=np.int64)
        micros = np.round(gen.scenario.timestamps_s * 1e6).astype(np.int64)
        out.append(EpisodeScene(index, gen.plan.family, plan, streams, gen, order, micros))
    return out


def _shifted_plan(plan: ScenePlan, offset: int) -> ScenePlan:
    """Return the plan with validity windows and signal states moved `offset` steps earlier."""
    agents = [
        replace(a, valid=(max(a.valid[0] - offset, 0), max(min(a.valid[1] - offset, STEPS), 0)))
        for a in plan.agents
    ]
    signals = []
    for feature, point, states in plan.layout.signals:
        idx = np.clip(np.arange(STEPS) + offset, 0, len(states) - 1)
        signals.append((feature, point, states[idx]))
    layout = Layout(plan.layout.features, signals)
    return replace(plan, agents=agents, layout=layout)


def window_scenario(
    scene: EpisodeScene,
    history: Rollout,
    t: int,
    next_known: bool = False,
    map_features: MapFeatures | None = None,
) -> Scenario:
    """Write the scene so far at step t as a WOMD Scenario whose current step is t.

    A record's velocities are central differences of the positions, so the current step's
    uses the next position. A planner does not know it: the next step is extrapolated at
    constant velocity, which makes the current velocity the backward difference. With
    `next_known` the history's step t + 1 is used instead (what the record holds; tests).

    Args:
        scene: the episode's scene.
        history: its agents' s, d, v (B = 1, A, >= t + 1 steps), absolute step index.
        t: the step the planner is at (>= CURRENT).
        next_known: take step t + 1 from the history.
        map_features: the scene's map (`EpisodeScene.scene_map`), None to write it again.

    Returns:
        Steps t - 10 .. t as the past; the future steps invalid.
    """
    off = t - CURRENT
    n = len(scene.plan.agents)
    roll = Rollout(
        np.empty((1, n, STEPS)), np.empty((1, n, STEPS)), np.empty((1, n, STEPS)),
        history.decision[:1],
    )  # fmt: skip
    for name in ("s_m", "d_m", "v_mps"):
        src = getattr(history, name)
        dst = getattr(roll, name)
        dst[:, :, :PAST] = src[:, :, off : t + 1]
        if next_known:
            dst[:, :, PAST:] = src[:, :, t + 1 : t + 2]
        elif name == "v_mps":
            dst[:, :, PAST:] = src[:, :, t : t + 1]
        else:  # one step at constant velocity, then held: unknown, marked invalid below
            dst[:, :, PAST:] = 2.0 * src[:, :, t : t + 1] - src[:, :, t - 1 : t]
    shifted = _shifted_plan(scene.plan, off)
    from synth.scene import to_scenario

    assert scene.order is not None and scene.micros is not None
    sc = to_scenario(
        shifted, roll, scene.placement, scene.scenario_id, scene.record.track_ids,
        scene.order, scene.micros, map_features,
    )  # fmt: skip
    tr = sc.tracks
    valid = tr.valid.copy()
    valid[:, PAST:] = False
    xyz = np.where(valid[..., None], tr.xyz_m, 0.0)
    xyz[~valid, 2] = -1.0
    tracks = Tracks(
        ids=tr.ids,
        types=tr.types,
        xyz_m=xyz,
        size_m=np.where(valid[..., None], tr.size_m, 0.0).astype(np.float32),
        heading_rad=np.where(valid, tr.heading_rad, 0.0).astype(np.float32),
        velocity_mps=np.where(valid[..., None], tr.velocity_mps, 0.0).astype(np.float32),
        valid=valid,
    )
    return replace(sc, tracks=tracks)


class SampleBuildError(ValueError):
    """The scene so far gave no sample of its pair (the pair left the sensor range)."""


def scenario_batch(scenarios: Sequence[Scenario], config: PreprocessConfig) -> SampleBatch:
    """Build the samples of several scenarios (one pair each) as a stored-role loader batch.

    Built by `build_samples` and laid out as a shard record batch, in memory.

    Raises:
        SampleBuildError: a scenario without exactly one sample.
    """
    parts = []
    for sc in scenarios:
        samples, skips = build_samples(sc, config)
        if samples.num_samples != 1:
            why = "; ".join(f"{s.reason.value}: {s.detail}" for s in skips) or "no pair"
            raise SampleBuildError(f"{sc.scenario_id}: {samples.num_samples} samples ({why})")
        parts.append(samples)
    return _as_shard_batch(parts, config)


def _as_shard_batch(parts: list[SampleArrays], config: PreprocessConfig) -> SampleBatch:
    """Lay samples out as a shard's record batch and read it back as the loader does."""
    schema = arrow_schema(config)
    rb = to_record_batch(schema, parts, list(range(len(parts))), SourceFormat.SCENARIO.value)
    return batch_from_table(rb)


def scenario_samples(
    scenarios: Sequence[Scenario],
    config: PreprocessConfig,
    geometries: Sequence[MapChunks | None] | None = None,
) -> tuple[SampleBatch | None, list[int]]:
    """`scenario_batch` of the scenarios that give their pair's sample, and which those are.

    A pair whose agent has left the sensor range (invalid at the current step) gives none.
    `geometries`: each scenario's map chunks built before (`SceneMap.geometry`), or None.
    """
    kept, parts = [], []
    for k, sc in enumerate(scenarios):
        geometry = None if geometries is None else geometries[k]
        samples, _ = build_samples(sc, config, geometry)
        if samples.num_samples == 1:
            kept.append(k)
            parts.append(samples)
    if not kept:
        return None, kept
    return _as_shard_batch(parts, config), kept


def world_to_layout(place: Placement, xy_w: np.ndarray) -> np.ndarray:
    """(..., 2) world points -> the layout frame (inverse of `Placement.to_world`)."""
    c, s = math.cos(place.yaw_rad), math.sin(place.yaw_rad)
    x = xy_w[..., 0] - place.origin_xy_m[0]
    y = xy_w[..., 1] - place.origin_xy_m[1]
    return np.stack([c * x + s * y, -s * x + c * y], axis=-1)


def layout_to_world(place: Placement, xy_l: np.ndarray) -> np.ndarray:
    """(..., 2) layout points -> world, float64 (no float32 rounding)."""
    c, s = math.cos(place.yaw_rad), math.sin(place.yaw_rad)
    x, y = xy_l[..., 0], xy_l[..., 1]
    return np.stack(
        [place.origin_xy_m[0] + c * x - s * y, place.origin_xy_m[1] + s * x + c * y], -1
    )


# Behaviour shift ---------------------------------------------------------------------------


@dataclass(frozen=True)
class BehaviourShift:
    """Humans more aggressive than in the training scenes.

    Attributes:
        gap_scale: factor on the critical gaps of the families' decision rules (0.75 =
            25% shorter). Where a rule has a threshold c and a spread w,
            P = logistic((x - c) / w); with c scaled by g the log-odds grow by
            (1 - g) c / w. Merge and all-way stop have no critical gap in their rule
            (docs/synth.md) and keep their probabilities.
        pedestrian_speed_scale: factor on a predicted pedestrian's walking speed.
    """

    gap_scale: float = 1.0
    pedestrian_speed_scale: float = 1.0

    def __post_init__(self) -> None:
        if not self.gap_scale > 0:
            raise ValueError(f"gap_scale must be > 0, got {self.gap_scale}")
        if not self.pedestrian_speed_scale > 0:
            raise ValueError(
                f"pedestrian_speed_scale must be > 0, got {self.pedestrian_speed_scale}"
            )

    @property
    def nominal(self) -> bool:
        """True for the training behaviour."""
        return self.gap_scale == 1.0 and self.pedestrian_speed_scale == 1.0


NOMINAL = BehaviourShift()
AGGRESSIVE = BehaviourShift(gap_scale=0.75, pedestrian_speed_scale=1.25)
"""The shift of the closed-loop table: critical gaps 25% shorter, pedestrians 25% faster."""


def critical_gap_logit(plan: ScenePlan) -> float:
    """(critical gap) / (spread) of the family's decision rule, 0 where it has none."""
    from synth.families import cut_in, left_turn, pedestrian
    from synth.rules import HCM_LEFT_FROM_MAJOR_S

    if plan.family == left_turn.NAME:
        return HCM_LEFT_FROM_MAJOR_S / left_turn.SPREAD_S
    if plan.family == pedestrian.NAME:
        ctl = plan.controller
        assert isinstance(ctl, pedestrian.PedestrianController)
        return ctl.t_c_s / pedestrian.SPREAD_S
    if plan.family == cut_in.NAME:
        return CUT_IN_LAG_S / CUT_IN_SPREAD_S
    return 0.0


CUT_IN_LAG_S: float = 0.8
CUT_IN_SPREAD_S: float = 0.4
"""The cut-in rule's lag-gap threshold and spread (synth/families/cut_in.py docstring)."""


def shifted_probability(p: float, plan: ScenePlan, shift: BehaviourShift) -> float:
    """Return the probability of outcome 1 (the bold one) under the shift; 0 and 1 stay."""
    if shift.gap_scale == 1.0 or p <= 0.0 or p >= 1.0:
        return float(p)
    delta = (1.0 - shift.gap_scale) * critical_gap_logit(plan)
    return logistic(math.log(p / (1.0 - p)) + delta)


def speed_up_pedestrian(plan: ScenePlan, v_des_mps: np.ndarray, shift: BehaviourShift) -> None:
    """Scale a predicted pedestrian's desired speed in place ((B, A) view of the scene)."""
    if plan.agents[plan.predicted].kind == ObjectType.PEDESTRIAN:
        v_des_mps[:, plan.predicted] *= shift.pedestrian_speed_scale


def time_s(t: int) -> float:
    """Time of step t since the current step."""
    return (t - CURRENT) * DT_S
