"""Depth hints (``train-depth --depth-hints``, a departure from the paper): the dataset's hint is
semi-global matching on the target's own stereo pair, aligned with the simulator's exact depth
for either camera and either flip; the hint term uses a hint only where it reprojects better
than the prediction, and pulls the depth towards it."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from depth import losses as L
from depth.data import SimTripletDataset, collate
from depth.geometry import disp_to_depth, warp
from depth.networks import PoseNet, build_depth_net
from depth.objective import BDEdepthObjective, ObjectiveConfig
from depth.stereo import StereoConfig
from depth.training.config import TrainConfig


def _dataset(root, flip_p: float, frame_ids=(0, "s")) -> SimTripletDataset:
    return SimTripletDataset(
        root, "train", 96, 320, frame_ids=frame_ids, flip_p=flip_p, with_depth=True,
        jitter=None, hints=StereoConfig(),
    )  # fmt: skip


@pytest.mark.parametrize("flip", [False, True])
@pytest.mark.parametrize("side", ["l", "r"])
def test_hint_matches_the_exact_depth_of_the_target(street_robot_data, side, flip):
    """For a left or a right target, flipped or not, the hint lies on the target's pixels: on
    the pixels it matches its median relative error to the exact depth is a few percent (the
    right camera's hint, matched on the mirrored pair, as well as the left one's)."""
    ds = _dataset(street_robot_data, 1.0 if flip else 0.0)
    index = next(i for i, e in enumerate(ds.entries) if e.side == side)
    item = ds[index]
    hint, exact = item["hint"][0].numpy(), item["depth_gt"].numpy()
    used = (hint > 0) & (exact > 0)
    assert used.mean() > 0.4, used.mean()
    rel = np.abs(hint[used] - exact[used]) / exact[used]
    assert np.median(rel) < 0.05, np.median(rel)
    # The unflipped hint mirrored is the flipped one: the flip is applied after matching.
    other = _dataset(street_robot_data, 0.0 if flip else 1.0)[index]["hint"][0].numpy()
    np.testing.assert_array_equal(other[:, ::-1], hint)


def test_preloaded_hints_are_the_matched_ones(street_robot_data):
    """``preload`` matches each target's hint once; the items then carry exactly the hints
    matched on demand, flipped or not."""
    lazy, eager = _dataset(street_robot_data, 0.5), _dataset(street_robot_data, 0.5)
    eager.preload(progress=False)
    assert len(eager._hint_cache) == len(eager.entries)
    for i in range(len(lazy)):
        torch.testing.assert_close(eager[i]["hint"], lazy[i]["hint"], rtol=0, atol=0)


def _stereo_item(root):
    item = _dataset(root, 0.0)[0]
    batch = collate([item])
    exact = batch["depth_gt"][:, None].float()
    warped = lambda d: warp(batch["color"]["s"], d, batch["stereo_T"], batch["K"])  # noqa: E731
    error = lambda d: L.photometric_error(batch["color"][0], warped(d))  # noqa: E731
    return batch, exact.clamp_min(0.1), error


def test_hint_loss_keeps_only_hints_that_reproject_better(street_robot_data):
    """Exact depth as the hint of a prediction 1.5x too far: the hint is used on most matched
    pixels and its gradient pulls the depth nearer. The other way round (the prediction exact,
    the hint 1.5x too far) almost no pixel uses it. No-hint pixels are never used."""
    batch, exact, error = _stereo_item(street_robot_data)
    hint = torch.where(batch["hint"] > 0, exact, torch.zeros_like(exact))
    far = (1.5 * exact).requires_grad_(True)
    out = L.depth_hint_loss(far, hint, error(far), error(exact))
    matched = hint > 0
    assert not out.used[~matched].any()
    assert out.used[matched].float().mean() > 0.7
    out.loss.backward()
    assert (far.grad[out.used] > 0).all()  # descending the loss brings the depth nearer
    wrong = L.depth_hint_loss(exact, 1.5 * hint, error(exact), error(1.5 * exact))
    assert wrong.used[matched].float().mean() < 0.1


def test_relative_hint_loss_weighs_every_distance_alike():
    """The relative distance is ``|log D - log H|`` on the used pixels: a prediction 20 % too
    far costs log(1.2) at 0.3 m and at 6 m alike, where the metric one costs 20x more at 6 m;
    per unit of log depth (what a disparity network moves) its pull is the same at both, and
    it is invariant to the scene's scale. A hint of 0 is never used, and an unknown kind is
    refused."""
    hint = torch.tensor([0.3, 6.0, 0.0]).reshape(1, 1, 1, 3)
    log_d = torch.tensor([0.36, 7.2, 1.0]).log().reshape(1, 1, 1, 3).requires_grad_(True)
    better, worse = torch.zeros_like(hint), torch.ones_like(hint)
    rel = L.depth_hint_loss(log_d.exp(), hint, worse, better, "relative")
    assert rel.used.tolist() == [[[[True, True, False]]]]
    torch.testing.assert_close(rel.loss, torch.tensor(math.log(1.2)))
    rel.loss.backward()
    torch.testing.assert_close(log_d.grad[..., 0], log_d.grad[..., 1])
    metric = L.depth_hint_loss(1.2 * hint, hint, worse, better, "metric")
    torch.testing.assert_close(metric.loss, torch.tensor((math.log1p(0.06) + math.log1p(1.2)) / 2))
    scaled = L.depth_hint_loss(10 * 1.2 * hint, 10 * hint, worse, better, "relative")
    torch.testing.assert_close(scaled.loss, rel.loss)
    with pytest.raises(ValueError, match="metric"):
        L.depth_hint_loss(hint, hint, worse, better, "squared")


@pytest.fixture(scope="module")
def hint_batch(street_robot_data):
    ds = SimTripletDataset(
        street_robot_data, "train", 96, 320, frame_ids=(0, -1, 1, "s"), hints=StereoConfig()
    )
    return collate([ds[i] for i in range(2)])


def test_objective_adds_the_weighted_hint_term(hint_batch):
    """With hints on, the total is BDEdepth's eq. (18) plus ``hint_weight`` times the hint
    term; at weight 0 it is eq. (18) exactly; without the batch's hint it refuses."""
    torch.manual_seed(0)
    net, pose = build_depth_net(), PoseNet()
    run = lambda cfg, b=hint_batch: BDEdepthObjective(net, pose, cfg)(  # noqa: E731
        b, torch.Generator().manual_seed(0)
    )
    with torch.no_grad():
        plain = run(ObjectiveConfig())
        zero = run(ObjectiveConfig(hints=True, hint_weight=0.0))
        two = run(ObjectiveConfig(hints=True, hint_weight=2.0))
        rel = run(ObjectiveConfig(hints=True, hint_loss="relative"))
    assert torch.equal(plain["loss"], zero["loss"])
    assert two["hint"] > 0 and 0 < two["hint_used"] < 1
    torch.testing.assert_close(two["loss"], plain["loss"] + 2.0 * two["hint"])
    # The term itself, from the same depth: the hint's error is the stereo partner's warp.
    b = hint_batch
    with torch.no_grad():
        objective = BDEdepthObjective(net, pose, ObjectiveConfig())
        poses = objective.poses(b)
        _, depth = disp_to_depth(net(b["color_aug"][0])[0], 0.1, 100.0)
        target, hint = b["color"][0], b["hint"]
        warp_with = lambda f, d: warp(b["color"][f], d, poses[f], b["K"])  # noqa: E731
        error = L.min_photometric_error(target, [warp_with(f, depth) for f in (-1, 1, "s")])
        far = torch.where(hint > 0, hint, torch.full_like(hint, 100.0))
        expected = L.depth_hint_loss(
            depth, hint, error, L.photometric_error(target, warp_with("s", far))
        )
    torch.testing.assert_close(two["hint"], expected.loss, rtol=1e-4, atol=1e-6)
    expected_rel = L.depth_hint_loss(
        depth, hint, error, L.photometric_error(target, warp_with("s", far)), "relative"
    )
    torch.testing.assert_close(rel["hint"], expected_rel.loss, rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(rel["loss"], plain["loss"] + rel["hint"])
    no_hint = {k: v for k, v in hint_batch.items() if k != "hint"}
    with pytest.raises(KeyError, match="hint"):
        run(ObjectiveConfig(hints=True), no_hint)


def test_hints_need_the_stereo_partner():
    with pytest.raises(ValueError, match="--mode MS or S"):
        TrainConfig(data="x", mode="M", depth_hints=True)
    assert TrainConfig(data="x", mode="MS", depth_hints=True).depth_hints
    with pytest.raises(ValueError, match="--hint-disparities must be a positive multiple of 16"):
        TrainConfig(data="x", mode="MS", depth_hints=True, hint_disparities=100)
    with pytest.raises(ValueError, match="--hint-loss must be one of metric, relative"):
        TrainConfig(data="x", mode="MS", depth_hints=True, hint_loss="squared")
