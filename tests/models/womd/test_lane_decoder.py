"""The lane decoder: path frame, candidate paths from map chunks, targets, the decoder itself."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from models.training.checkpoint import CheckpointError
from models.womd.checkpoints import load_womd_cvae
from models.womd.config import WomdCVAETrainConfig, WomdModelConfig
from models.womd.cvae import WomdCVAE
from models.womd.encoders import SceneEncoding
from models.womd.lane_paths import (
    LaneInputError,
    build_lane_paths,
    lane_targets,
    path_to_xy,
    xy_to_path,
)
from models.womd.presets import load_preset
from preprocess.womd.scenario import MapType

LANE = int(MapType.LANE_SURFACE_STREET)
EDGE = int(MapType.ROAD_EDGE_BOUNDARY)
K = 20  # points per chunk, 1 m apart (the preprocessing default)


def _path(points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One path (P, 2) as the (1, P, 2), (1, P), (1,) tensors the path frame takes."""
    seg = (points[1:] - points[:-1]).norm(dim=-1)
    arc = torch.cat([torch.zeros(1), torch.cumsum(seg, 0)])
    return points[None].double(), arc[None].double(), torch.tensor([len(points)])


def _arc_points(radius: float, n: int, start: float = 0.0) -> torch.Tensor:
    """n points 1 m apart (by arc) on a left-turning circle from (0, 0) heading +x."""
    theta = start + torch.arange(n, dtype=torch.float64) / radius
    return torch.stack([radius * torch.sin(theta), radius * (1 - torch.cos(theta))], -1)


def test_straight_path_round_trip_is_exact() -> None:
    pts = torch.stack([torch.arange(30.0), torch.zeros(30)], -1)
    points, arc, count = _path(pts)
    s = torch.tensor([[-5.0, 0.0, 3.3, 17.25, 29.0, 40.0]], dtype=torch.float64)
    d = torch.tensor([[1.0, -2.0, 0.0, 3.5, -0.5, 2.0]], dtype=torch.float64)
    xy, tangent = path_to_xy(points, arc, count, s, d)
    # On the x axis: s is x (also beyond both ends), d is y (left positive).
    assert torch.allclose(xy, torch.stack([s, d], -1))
    assert torch.allclose(tangent, torch.tensor([1.0, 0.0], dtype=torch.float64).expand(1, 6, 2))
    s2, d2 = xy_to_path(points, arc, count, xy)
    assert torch.allclose(s2, s) and torch.allclose(d2, d)


def test_curved_path_round_trip() -> None:
    radius = 20.0
    points, arc, count = _path(_arc_points(radius, 40))
    # Mid-segment points, both sides, within the curve's radius.
    s = torch.tensor([[0.5, 5.3, 12.6, 20.4, 33.5]], dtype=torch.float64)
    d = torch.tensor([[2.0, -3.0, 1.5, -0.7, 3.0]], dtype=torch.float64)
    xy, _ = path_to_xy(points, arc, count, s, d)
    s2, d2 = xy_to_path(points, arc, count, xy)
    assert torch.allclose(s2, s, atol=1e-9) and torch.allclose(d2, d, atol=1e-9)
    # d = 0 lies on the circle within the polyline's chord error (r (1 - cos(1 / 2r))).
    on, _ = path_to_xy(points, arc, count, s, torch.zeros_like(s))
    centre = torch.tensor([0.0, radius], dtype=torch.float64)
    gap = ((on - centre).norm(dim=-1) - radius).abs()
    assert float(gap.max()) <= radius * (1 - math.cos(0.5 / radius)) + 1e-9
    # Left offsets move towards the centre of a left turn.
    inner, _ = path_to_xy(points, arc, count, s, torch.ones_like(s))
    assert torch.allclose((inner - centre).norm(dim=-1), (on - centre).norm(dim=-1) - 1.0,
                          atol=1e-3)


def test_path_frame_rejects_mismatched_shapes() -> None:
    points, arc, count = _path(torch.stack([torch.arange(5.0), torch.zeros(5)], -1))
    with pytest.raises(LaneInputError, match="do not match"):
        path_to_xy(points, arc, count, torch.zeros(1, 3), torch.zeros(1, 4))


def _chunks(polylines: list[torch.Tensor], types: list[int]) -> tuple[torch.Tensor, ...]:
    """Cut polylines into chunks of K points sharing end points, as the preprocessing does."""
    chunks, kinds = [], []
    for line, kind in zip(polylines, types, strict=True):
        for start in range(0, max(len(line) - 1, 1), K - 1):
            piece = line[start:start + K]
            chunks.append(piece)
            kinds.append(kind)
    m = len(chunks)
    points = torch.zeros(1, m, K, 2)
    valid = torch.zeros(1, m, K, dtype=torch.bool)
    for i, piece in enumerate(chunks):
        points[0, i, :len(piece)] = piece.float()
        valid[0, i, :len(piece)] = True
    return points, valid, torch.tensor([kinds])


def _scene() -> tuple[torch.Tensor, ...]:
    """The agent at the origin heading +x on a lane that forks 19 m ahead: straight on, or
    a left turn of radius 15 m; an oncoming lane 3.5 m to the left, a lane 10 m to the right,
    and a road edge along the agent's lane."""
    own = torch.stack([torch.arange(-10.0, 20.0), torch.zeros(30)], -1)
    straight = torch.stack([torch.arange(19.0, 60.0), torch.zeros(41)], -1)
    turn = _arc_points(15.0, 30) + torch.tensor([19.0, 0.0], dtype=torch.float64)
    oncoming = torch.stack([torch.arange(60.0, -10.0, -1.0), torch.full((70,), 3.5)], -1)
    far = torch.stack([torch.arange(-10.0, 40.0), torch.full((50,), -10.0)], -1)
    edge = torch.stack([torch.arange(-10.0, 40.0), torch.full((50,), -1.8)], -1)
    return _chunks([own, straight, turn.float(), oncoming, far, edge],
                   [LANE, LANE, LANE, LANE, LANE, EDGE])


def _lanes(candidates: int = 16):  # noqa: ANN202 - a LanePaths
    points, valid, types = _scene()
    return build_lane_paths(points, valid, types, torch.zeros(1, 2), torch.zeros(1),
                            candidates, 6.0, 20.0)


def test_candidates_follow_the_fork() -> None:
    lanes = _lanes()
    assert lanes.valid[0, 0]  # the straight line is always there
    usable = lanes.valid[0].nonzero().flatten().tolist()
    ends = []
    for c in usable[1:]:
        # Every usable lane path passes through the agent (it starts on the agent's lane).
        assert abs(float(lanes.d0[0, c])) < 1e-4
        n = int(lanes.count[0, c])
        ends.append(lanes.points[0, c, n - 1])
    # Both branches are candidates: one ends far along +x, one ends up the left turn.
    assert any(float(e[0]) > 55 and abs(float(e[1])) < 1e-3 for e in ends)
    assert any(float(e[1]) > 10 for e in ends)
    # Oncoming (wrong direction), far (10 m aside) lanes and the road edge are not usable.
    for c in range(1, lanes.valid.shape[1]):
        if not lanes.valid[0, c]:
            continue
        pts = lanes.points[0, c, : int(lanes.count[0, c])]
        assert float(pts[:, 1].min()) > -1.0  # never the lane 10 m to the right or the edge
        assert not bool(((pts[:, 1] - 3.5).abs() < 1e-3).all())  # never the oncoming lane


def test_targets_pick_the_branch_taken() -> None:
    lanes = _lanes()
    t = torch.arange(1, 81, dtype=torch.float64) * 0.1
    valid = torch.ones(1, 80, dtype=torch.bool)
    straight = torch.stack([5.0 * t, torch.zeros_like(t)], -1)[None].float()
    # Along the own lane for 19 m, then along the turn (arc length 5 m/s * t).
    s = 5.0 * t
    theta = (s - 19.0).clamp(min=0) / 15.0
    turn = torch.stack([torch.where(s < 19, s, 19 + 15 * torch.sin(theta)),
                        torch.where(s < 19, 0 * s, 15 * (1 - torch.cos(theta)))], -1)[None]
    for future, check in [
        (straight, lambda e: float(e[0]) > 55),
        (turn.float(), lambda e: float(e[1]) > 10),
    ]:
        target, same, has = lane_targets(lanes, future, valid)
        c = int(target[0])
        assert c > 0 and bool(has[0]) and bool(same[0, c])
        assert check(lanes.points[0, c, int(lanes.count[0, c]) - 1])
    # An agent 3 m beside its lane going straight on keeps to the line, the lane being 3 m
    # off (more than the line's margin); the same future 0.5 m off is charged to the lane.
    points, valid_m, types = _scene()
    for offset, want_line in [(3.0, True), (0.5, False)]:
        pos = torch.tensor([[0.0, -offset]])
        beside = build_lane_paths(points, valid_m, types, pos, torch.zeros(1), 16, 6.0, 20.0)
        future = straight + pos[:, None]
        target, _, _ = lane_targets(beside, future, valid)
        assert (int(target[0]) == 0) == want_line
    none_valid = torch.zeros(1, 80, dtype=torch.bool)
    _, _, has = lane_targets(lanes, straight, none_valid)
    assert not bool(has[0])


def test_scene_without_lanes_keeps_the_line_only() -> None:
    points, valid, types = _scene()
    lanes = build_lane_paths(points, valid, torch.full_like(types, EDGE), torch.zeros(1, 2),
                             torch.zeros(1), 8, 6.0, 20.0)
    assert lanes.valid[0].tolist() == [True] + [False] * 8


def test_a_walker_keeps_the_line_only() -> None:
    points, valid, types = _scene()
    lanes = build_lane_paths(points, valid, types, torch.zeros(1, 2), torch.zeros(1), 8, 6.0,
                             20.0, torch.tensor([False]))
    assert lanes.valid[0].tolist() == [True] + [False] * 8
    assert bool(_lanes(8).valid[0, 1:].any())  # the same scene for a vehicle has lanes


def test_bad_map_tensors_are_refused() -> None:
    points, valid, types = _scene()
    with pytest.raises(LaneInputError, match="map_points"):
        build_lane_paths(points[0], valid, types, torch.zeros(1, 2), torch.zeros(1), 4, 6.0, 20.0)
    with pytest.raises(LaneInputError, match="do not match"):
        build_lane_paths(points, valid[:, :-1], types, torch.zeros(1, 2), torch.zeros(1), 4,
                         6.0, 20.0)
    # A NaN point is treated as missing, not propagated.
    bad = points.clone()
    bad[0, 0, 3] = float("nan")
    lanes = build_lane_paths(bad, valid, types, torch.zeros(1, 2), torch.zeros(1), 4, 6.0, 20.0)
    assert torch.isfinite(lanes.points).all() and torch.isfinite(lanes.features).all()


def _lane_model() -> WomdCVAE:
    preset = load_preset("womd-tiny")
    model = dataclasses.replace(preset.model, decoder_output="lane", lane_candidates=8)
    torch.manual_seed(0)
    return WomdCVAE(model)


def _encoding(cvae: WomdCVAE, speed: float = 5.0) -> SceneEncoding:
    d = cvae.config.width
    return SceneEncoding(torch.zeros(1, 3 * d), torch.zeros(1, d), torch.zeros(1, 2),
                         torch.tensor([[speed, 0.0]]), _lanes(8))


@pytest.mark.parametrize("branch", ["straight", "turn"])
def test_zero_accelerations_stay_on_the_chosen_lane(branch: str) -> None:
    cvae = _lane_model()
    last = cvae.decoder[-1]
    torch.nn.init.zeros_(last.weight)
    torch.nn.init.zeros_(last.bias)
    enc = _encoding(cvae)
    lanes = enc.lanes
    assert lanes is not None
    usable = lanes.valid[0].nonzero().flatten().tolist()[1:]
    ends = {c: lanes.points[0, c, int(lanes.count[0, c]) - 1] for c in usable}
    c = next(c for c, e in ends.items()
             if (float(e[1]) > 10 if branch == "turn" else float(e[0]) > 55))
    z = torch.randn(1, 3, cvae.latent_size)
    with torch.no_grad():
        xy = cvae.decode(enc, z, torch.full((1, 3), c))
    assert xy.shape == (1, 3, 80, 2)
    # Constant speed along the path, no lateral motion: every point on the lane polyline
    # (within float error), and 5 m/s * 8 s = 40 m of arc from the start at the last step.
    pts = lanes.points[0, c, : int(lanes.count[0, c])].double()
    for sample in xy[0].double():
        s, dist = xy_to_path(pts[None], lanes.arc[0, c, : int(lanes.count[0, c])][None].double(),
                             torch.tensor([len(pts)]), sample[None])
        assert float(dist.abs().max()) < 1e-3
        assert abs(float(s[0, -1] - lanes.s0[0, c]) - 40.0) < 1e-3
    if branch == "turn":
        assert float(xy[0, 0, -1, 1]) > 5.0  # it went up the left turn


def test_lane_decoder_shapes_seeds_and_choice() -> None:
    cvae = _lane_model()
    enc = _encoding(cvae)
    g1, g2 = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    z1 = torch.randn(1, 16, cvae.latent_size, generator=g1)
    z2 = torch.randn(1, 16, cvae.latent_size, generator=g2)
    with torch.no_grad():
        a, b = cvae.decode(enc, z1), cvae.decode(enc, z2)
    assert a.shape == (1, 16, 80, 2) and torch.equal(a, b)
    logits, _ = cvae.lane_logits(enc, z1)
    assert logits.shape == (1, 16, 9)
    assert enc.lanes is not None
    assert torch.isneginf(logits[0, :, ~enc.lanes.valid[0]]).all()
    # Every sample starts next to the agent, whatever lane it picked.
    assert float(a[0, :, 0].norm(dim=-1).max()) < 1.0
    with pytest.raises(ValueError, match="lane_choice"):
        cvae.decode(enc, z1, torch.zeros(1, 3, dtype=torch.long))
    plain = SceneEncoding(enc.features, enc.ego, enc.current_pos_m, enc.current_vel_mps)
    with pytest.raises(ValueError, match="lane paths"):
        cvae.decode(plain, z1)


def test_lane_elbo_on_fixture_batch(womd_shards) -> None:  # noqa: ANN001 - fixture path
    from preprocess.data.loader import iter_batches, shard_paths

    cvae = _lane_model()
    batch = next(iter(iter_batches(shard_paths(womd_shards), batch_size=4))).to("cpu")
    g = torch.Generator().manual_seed(0)
    loss, parts = cvae.elbo_loss(batch, 1.0, 0.01, g, lane_choice_weight=10.0)
    assert torch.isfinite(loss) and {"lane_ce", "lane_acc"} <= parts.keys()
    loss.backward()
    assert cvae.lane_query[0].weight.grad is not None
    g = torch.Generator().manual_seed(0)
    again, _ = cvae.elbo_loss(batch, 1.0, 0.01, g, lane_choice_weight=10.0)
    assert torch.equal(loss.detach(), again.detach())


@pytest.mark.parametrize(("field", "value", "name"), [
    ("lane_candidates", 0, "model.lane_candidates"),
    ("lane_max_offset_m", -1.0, "model.lane_max_offset_m"),
    ("lane_max_offset_m", float("nan"), "model.lane_max_offset_m"),
    ("decoder_output", "lanes", "model.decoder_output"),
])
def test_bad_lane_options_name_the_field(field: str, value: object, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        WomdModelConfig(**{field: value})  # type: ignore[arg-type]


@pytest.mark.parametrize("value", [0.0, -1.0, float("inf")])
def test_bad_lane_choice_weight(value: float) -> None:
    with pytest.raises(ValueError, match="cvae.lane_choice_weight"):
        WomdCVAETrainConfig(lane_choice_weight=value)


def test_lane_preset_is_the_predicted_preset_with_the_lane_decoder() -> None:
    lane = load_preset("womd-small-lane")
    base = load_preset("womd-small-predicted")
    assert lane.model.decoder_output == "lane"
    assert dataclasses.replace(lane.model, decoder_output="acceleration") == base.model
    assert lane.data == base.data
    assert (lane.cvae.energy_weight, lane.cvae.lane_choice_weight) == (20.0, 10.0)
    assert dataclasses.replace(lane.cvae, epochs=base.cvae.epochs, energy_weight=0.0,
                               lane_choice_weight=1.0) == base.cvae
    # The paper presets keep the acceleration decoder.
    for name in ("womd", "womd-small", "womd-tiny"):
        assert load_preset(name).model.decoder_output == "acceleration"


def test_lane_checkpoint_with_another_decoder_is_refused(tmp_path) -> None:  # noqa: ANN001
    from models.training.checkpoint import save_checkpoint

    cvae = _lane_model()
    config = {"family": "womd", "phase": "cvae",
              "model": dataclasses.asdict(cvae.config)}
    save_checkpoint(tmp_path / "best.pt",
                    {"config": config, "modules": {"cvae": cvae.state_dict()}})
    loaded, _, _ = load_womd_cvae(tmp_path, expect_model=cvae.config)
    assert loaded.is_lane
    plain = dataclasses.replace(cvae.config, decoder_output="acceleration")
    with pytest.raises(CheckpointError, match="model.decoder_output"):
        load_womd_cvae(tmp_path, expect_model=plain)
