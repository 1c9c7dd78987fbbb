"""Which (predicted agent, ego) pairs a scenario yields, and which neighbours each keeps.

Selection follows the paper's WOMD setting (section 5.4): in interactive mode the two
objects_of_interest form the pair; in sdc mode the self-driving car is the ego of every
tracks_to_predict agent. Anything that cannot make a sample is returned as a skip with a
reason, never dropped silently.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from preprocess.build.polylines import first_per_row, quantise_distance
from preprocess.config import PairMode, PreprocessConfig
from preprocess.womd.scenario import Scenario


class SkipReason(str, enum.Enum):
    """Why a scenario or a candidate pair made no sample (counted in the manifest)."""

    OOI_NOT_TWO = "objects_of_interest_not_two"
    OOI_NOT_IN_TRACKS = "objects_of_interest_not_in_tracks"
    NO_TRACKS_TO_PREDICT = "no_tracks_to_predict"
    NO_SDC = "sdc_index_out_of_range"
    PREDICTED_IS_SDC = "predicted_agent_is_sdc"
    INVALID_AT_CURRENT = "agent_invalid_at_current_step"
    BAD_RECORD = "bad_record"


@dataclass(frozen=True)
class PairSelection:
    """One candidate sample: indices into `scenario.tracks`.

    Attributes:
        predicted_index: the agent to forecast in the stored role assignment (agent row 0).
        ego_index: the conditioning robot in the stored role assignment (agent row 1).
    """

    predicted_index: int
    ego_index: int


@dataclass(frozen=True)
class Skip:
    """A skipped scenario or candidate pair: reason and a human-readable detail."""

    reason: SkipReason
    detail: str


def select_pairs(scenario: Scenario, mode: PairMode) -> tuple[list[PairSelection], list[Skip]]:
    """Candidate pairs of a scenario, and the skipped ones with their reasons.

    Interactive: the two objects_of_interest, in track order; the first is stored as the
    predicted agent, the second as the ego (the loader can swap them). Sdc: the sdc is the ego
    of each tracks_to_predict agent, in tracks_to_predict order.

    Args:
        scenario: the decoded scenario.
        mode: pair mode.

    Returns:
        (pairs whose two agents are valid at the current step, skips).
    """
    tracks = scenario.tracks
    num_tracks = int(tracks.ids.shape[0])
    cur = scenario.current_time_index
    skips: list[Skip] = []
    candidates: list[PairSelection] = []
    if mode is PairMode.INTERACTIVE:
        ooi = np.asarray(scenario.objects_of_interest, dtype=np.int64)
        if ooi.shape[0] != 2:
            return [], [Skip(SkipReason.OOI_NOT_TWO, f"{ooi.shape[0]} objects_of_interest")]
        match = tracks.ids[None, :] == ooi[:, None]
        if not match.any(axis=1).all():
            return [], [Skip(SkipReason.OOI_NOT_IN_TRACKS, f"objects_of_interest {ooi.tolist()}")]
        first, second = sorted(int(np.argmax(row)) for row in match)
        candidates.append(PairSelection(predicted_index=first, ego_index=second))
    elif mode is PairMode.SDC:
        sdc = scenario.sdc_index
        if not 0 <= sdc < num_tracks:
            return [], [Skip(SkipReason.NO_SDC, f"sdc_index {sdc} with {num_tracks} tracks")]
        ttp = np.asarray(scenario.tracks_to_predict, dtype=np.int64)
        if ttp.shape[0] == 0:
            return [], [Skip(SkipReason.NO_TRACKS_TO_PREDICT, "tracks_to_predict is empty")]
        for idx in ttp.tolist():
            if idx == sdc:
                skips.append(Skip(SkipReason.PREDICTED_IS_SDC, f"track {int(tracks.ids[idx])}"))
            elif not 0 <= idx < num_tracks:
                skips.append(
                    Skip(SkipReason.NO_TRACKS_TO_PREDICT, f"track index {idx} out of range")
                )
            else:
                candidates.append(PairSelection(predicted_index=int(idx), ego_index=sdc))
    else:
        raise ValueError(f"unknown pair mode {mode!r}")

    pairs: list[PairSelection] = []
    for pair in candidates:
        invalid = [i for i in (pair.predicted_index, pair.ego_index) if not tracks.valid[i, cur]]
        if invalid:
            ids = ", ".join(str(int(tracks.ids[i])) for i in invalid)
            skips.append(
                Skip(SkipReason.INVALID_AT_CURRENT, f"track {ids} invalid at current step {cur}")
            )
        else:
            pairs.append(pair)
    return pairs, skips


def select_neighbours(
    scenario: Scenario, pair: PairSelection, config: PreprocessConfig
) -> np.ndarray:
    """Nearest neighbours of a pair at the current step (reference rule, docs/design.md section 5).

    An agent valid at the current step is kept when it is moving (speed >= static_speed_mps)
    within moving_radius_m, or static within static_radius_m, of the nearer agent of the pair.
    Nearest first (at 10 cm resolution), ties by track order; at most max_neighbours.

    Args:
        scenario: the decoded scenario.
        pair: the pair (excluded from the neighbours).
        config: radii and count.

    Returns:
        (N,) int64 indices into `scenario.tracks`, N <= config.max_neighbours.
    """
    scene = NeighbourScene.of(scenario, config)
    distances = (scene.distance_m(pair.predicted_index), scene.distance_m(pair.ego_index))
    return scene.rank(pair, np.minimum(*distances), config.max_neighbours)


@dataclass
class NeighbourScene:
    """What the neighbour rule needs of a scenario at the current step, computed once.

    The sample builder keeps one per scenario, so the agents' distances to a track (the ego
    of every sdc-mode sample) are computed once, not once per sample.

    Attributes:
        xy_m: (A, 2) float64 world positions at the current step.
        radius_m: (A,) the keep radius of each agent (moving or static).
        valid: (A,) bool, valid at the current step.
    """

    xy_m: np.ndarray
    radius_m: np.ndarray
    valid: np.ndarray
    _distances: dict[int, np.ndarray] = field(default_factory=dict)

    @classmethod
    def of(cls, scenario: Scenario, config: PreprocessConfig) -> NeighbourScene:
        """Build it from a scenario's current step and the radii of `config`."""
        tracks = scenario.tracks
        cur = scenario.current_time_index
        speed_mps = np.linalg.norm(tracks.velocity_mps[:, cur].astype(np.float64), axis=-1)
        moving = speed_mps >= config.static_speed_mps
        radius_m = np.where(moving, config.moving_radius_m, config.static_radius_m)
        return cls(tracks.xyz_m[:, cur, :2], radius_m, tracks.valid[:, cur])

    def distance_m(self, track: int) -> np.ndarray:
        """Return the (A,) distances of every agent to agent `track` at the current step (m)."""
        if track not in self._distances:
            self._distances[track] = np.linalg.norm(self.xy_m - self.xy_m[track], axis=-1)
        return self._distances[track]

    def rank_many(
        self, pairs: list[PairSelection], dist_m: np.ndarray, max_neighbours: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """`rank` of several pairs at once, given their (N, A) distances.

        Returns:
            ((S,) int64 kept neighbours, pair by pair; (N,) int64 how many per pair). Pair
            i's are the ones `rank(pairs[i], dist_m[i], max_neighbours)` returns, in order.
        """
        num = len(pairs)
        keep = self.valid & np.isfinite(dist_m) & (dist_m <= self.radius_m)
        index = np.arange(num)
        keep[index, [p.predicted_index for p in pairs]] = False
        keep[index, [p.ego_index for p in pairs]] = False
        rows, candidates = np.nonzero(keep)
        key = quantise_distance(dist_m[rows, candidates])
        return first_per_row(rows, key, candidates, num, dist_m.shape[1], max_neighbours)

    def rank(self, pair: PairSelection, dist_m: np.ndarray, max_neighbours: int) -> np.ndarray:
        """(N,) kept neighbours of `pair` given their (A,) distances to the nearer of the pair."""
        keep = self.valid & np.isfinite(dist_m) & (dist_m <= self.radius_m)
        keep[[pair.predicted_index, pair.ego_index]] = False
        candidates = np.flatnonzero(keep)
        # Ranked at 10 cm resolution, ties by track order (see polylines.ORDER_RESOLUTION_M).
        order = np.lexsort((candidates, quantise_distance(dist_m[candidates])))
        return candidates[order[:max_neighbours]].astype(np.int64)
