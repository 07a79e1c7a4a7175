"""The BDEdepth objective as the released trainer computes it: which views the DepthNet sees
together, the training precision, the rounded crop box and the coarse-scale restore."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from depth import augment as A
from depth import losses as L
from depth.data import SimTripletDataset, collate
from depth.networks import PoseNet, build_depth_net
from depth.objective import BDEdepthObjective, ObjectiveConfig


@pytest.fixture(scope="module")
def batch(street_data):
    ds = SimTripletDataset(street_data, "train", 64, 96, frame_ids=(0, -1, 1), train=True)
    return collate([ds[i] for i in range(3)])


def _first_batch_norm(net: torch.nn.Module) -> torch.nn.BatchNorm2d:
    return next(m for m in net.modules() if isinstance(m, torch.nn.BatchNorm2d))


def test_each_view_is_normalised_by_its_own_batch_statistics(batch):
    """The released trainer runs the DepthNet once per view, so train-mode batch norm sees one
    view at a time; a concatenated pass would normalise the three views together."""
    torch.manual_seed(0)
    net, pose = build_depth_net(), PoseNet()
    seen = []
    hook = _first_batch_norm(net).register_forward_hook(
        lambda m, inp, out: seen.append(inp[0].detach())
    )
    terms = BDEdepthObjective(net, pose, ObjectiveConfig())(batch, torch.Generator().manual_seed(0))
    hook.remove()
    b = batch["color"][0].shape[0]
    assert [x.shape[0] for x in seen] == [b, b, b]  # original, resizing-cropping, split-permuting
    means = torch.stack([x.mean((0, 2, 3)) for x in seen])
    assert (means[0] - means[1]).abs().max() > 1e-4 and (means[0] - means[2]).abs().max() > 1e-4
    # The original view's disparity is that of the original view alone, in train mode.
    with torch.no_grad():
        alone = net(batch["color_aug"][0])[0]
    assert torch.allclose(terms["disp"], alone, rtol=0, atol=1e-7)
    # ... and a concatenated pass of the three views gives another one.
    joint = BDEdepthObjective(net, pose, ObjectiveConfig(views_forward="joint"))(
        batch, torch.Generator().manual_seed(0)
    )
    assert not torch.allclose(joint["disp"], alone, rtol=0, atol=1e-7)


@pytest.mark.parametrize("decoder, full_scale", [("grid", True), ("unet", False)])
def test_untrained_depth_net_is_not_constant_in_bf16(batch, decoder, full_scale):
    """Under bf16 autocast (the training default) the untrained DepthNet's disparity varies
    over the image as it does in float32: the disparity head runs in float32. Rounded to bf16
    the grid decoder's output at its released initialisation would be exactly 0.5."""
    torch.manual_seed(0)
    net = build_depth_net(decoder=decoder, full_scale=full_scale)
    x = batch["color"][0]
    with torch.no_grad():
        fp32 = net(x)[0]
        with torch.autocast("cpu", dtype=torch.bfloat16):
            bf16 = net(x)[0]
    assert bf16.dtype == torch.float32
    assert bf16.unique().numel() > 100 and bf16.std() > 0.5 * fp32.std() > 0
    assert torch.corrcoef(torch.stack([bf16.flatten(), fp32.flatten()]))[0, 1] > 0.9
    if decoder == "grid":
        assert bf16.to(torch.bfloat16).unique().numel() == 1  # what a bf16 head would give


def test_lambda_scale_weights_only_the_distillation_terms(batch):
    """``lam_scale`` multiplies lambda of eq. (18): at 0 the loss is the three views' mean
    self-supervised loss, at 1 it adds lambda times both distillation terms."""
    torch.manual_seed(0)
    net, pose = build_depth_net(), PoseNet()
    objective = BDEdepthObjective(net, pose, ObjectiveConfig())
    with torch.no_grad():
        terms = {k: objective(batch, torch.Generator().manual_seed(0), k) for k in (0.0, 0.5, 1.0)}
    t = terms[1.0]
    ss = (t["ss"] + t["ss_rc"] + t["ss_sp"]) / 3
    assert t["sd_rc"] > 0 and t["sd_sp"] > 0
    torch.testing.assert_close(terms[0.0]["loss"], ss)
    for k in (0.5, 1.0):
        expected = ss + k * L.LAMBDA * (t["sd_rc"] + t["sd_sp"])
        torch.testing.assert_close(terms[k]["loss"], expected)


class _ImageDisparity(torch.nn.Module):
    """A stand-in DepthNet whose disparity is a fixed float32 function of the image, the same
    under autocast or not."""

    def forward(self, x):
        with torch.autocast("cpu", enabled=False):
            return {0: 0.02 + 0.3 * x.float().mean(1, keepdim=True)}


class _FixedPose(torch.nn.Module):
    def forward(self, first, second):
        b = first.shape[0]
        return torch.tensor([[0.01, -0.02, 0.005]]).expand(b, 3), torch.tensor(
            [[0.1, 0.0, -0.8]]
        ).expand(b, 3)


def test_under_bf16_autocast_only_the_networks_change_precision(batch):
    """With networks whose outputs do not depend on the precision, the objective under bf16
    autocast gives the float32 terms: warps, rectified poses and losses stay in float32
    (autocast would round the projection's matrix products, about 2.5 px at 320x96)."""
    objective = BDEdepthObjective(_ImageDisparity(), _FixedPose(), ObjectiveConfig())
    fp32 = objective(batch, torch.Generator().manual_seed(0))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        bf16 = objective(batch, torch.Generator().manual_seed(0))
    for key in ("ss", "ss_rc", "ss_sp", "sd_rc", "sd_sp", "loss"):
        assert bf16[key].dtype == torch.float32, key
        torch.testing.assert_close(bf16[key], fp32[key], rtol=1e-6, atol=1e-7, msg=key)


def test_warp_under_autocast_is_float32():
    from depth.geometry import warp

    torch.manual_seed(0)
    h, w = 24, 320
    K = torch.tensor([[[0.58 * w, 0, w / 2], [0, 1.92 * h, h / 2], [0, 0, 1.0]]])
    T = torch.eye(4)[None]
    T[0, :3, 3] = torch.tensor([0.05, 0.0, -0.5])
    src, depth = torch.rand(1, 3, h, w), 5 + 10 * torch.rand(1, 1, h, w)
    ref = warp(src, depth, T, K)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = warp(src, depth, T, K)
    assert out.dtype == torch.float32
    torch.testing.assert_close(out, ref, rtol=0, atol=1e-6)


def test_crop_box_is_the_shown_region_rounded():
    """The rounded box of the distillation lies within a pixel of the region the crop view
    shows (``x0 / f_s`` to ``(x0 + W) / f_s`` in pixel edges) and inside the image."""
    g = torch.Generator().manual_seed(3)
    h, w = 96, 320
    params = A.sample_resize_crop(200, (h, w), generator=g)
    for (bx, by, bw, bh), s, x0, y0 in zip(
        A.crop_box_in_original(params, (h, w)),
        params.scale.tolist(),
        params.x0.tolist(),
        params.y0.tolist(),
        strict=True,
    ):
        assert abs(bx - x0 / s) <= 1.0 and abs(by - y0 / s) <= 1.0
        assert abs(bw - w / s) <= 0.5 and abs(bh - h / s) <= 0.5
        assert 0 <= bx and bx + bw <= w and 0 <= by and by + bh <= h


def _as_disp(depth, lo=0.1, hi=100.0):
    return (1.0 / depth - 1.0 / hi) / (1.0 / lo - 1.0 / hi)


def test_box_distillation_vanishes_for_consistent_depths_only():
    """L_sd^rc on the rounded box: near 0 when the crop view predicts the crop of the
    original depth divided by f_s (eq. 12), clearly larger for an unrelated depth."""
    g = torch.Generator().manual_seed(0)
    h, w = 64, 192
    yy, xx = torch.meshgrid(torch.linspace(0, 1, h), torch.linspace(0, 1, w), indexing="ij")
    depth = (8.0 + 30.0 * yy + 5.0 * torch.sin(6 * xx))[None, None].repeat(4, 1, 1, 1)
    rc = A.sample_resize_crop(4, (h, w), generator=g)
    depth_rc = A.apply_resize_crop(depth, rc) / rc.scale.float().reshape(-1, 1, 1, 1)
    good = L.rc_distillation_loss_box(_as_disp(depth), _as_disp(depth_rc), rc, 0.1, 100.0)
    bad = L.rc_distillation_loss_box(_as_disp(depth), _as_disp(depth_rc.flip(-1)), rc, 0.1, 100.0)
    assert float(good) < 2e-3 and 10 * float(good) < float(bad)
    exact = L.rc_distillation_loss(depth, depth_rc, rc)
    assert float(exact) < float(good)  # no rounding, no resize: closer still


def test_restore_at_a_coarser_scale_inverts_the_permutation():
    """A decoder output at 1/2 of the split image is restored with the seam moved to half its
    rows and columns (even splits: exactly the coarse map of the unpermuted image)."""
    h, w = 32, 64
    image = torch.rand(2, 1, h, w)
    params = A.split_permute_params(torch.tensor([0.25, 0.5]), torch.tensor([0.125, 0.75]), (h, w))
    assert all(int(r) % 2 == 0 for r in params.rows) and all(int(c) % 2 == 0 for c in params.cols)
    coarse = torch.nn.functional.avg_pool2d(A.apply_split_permute(image, params), 2)
    restored = A.restore_split_permute(coarse, params, stride=2)
    assert torch.allclose(restored, torch.nn.functional.avg_pool2d(image, 2))
    assert torch.equal(A.restore_split_permute(A.apply_split_permute(image, params), params), image)


def test_split_permute_smoothness_options(batch):
    """``sp_smooth``: the released smoothness of the restored disparity with I_t, or the raw
    disparity with the permuted I_t; the photometric terms are the same either way."""
    torch.manual_seed(0)
    net, pose = build_depth_net(), PoseNet()
    out = {}
    for option in ("restored", "permuted"):
        cfg = ObjectiveConfig(resize_crop=False, sp_smooth=option)
        with torch.no_grad():
            out[option] = BDEdepthObjective(net, pose, cfg)(batch, torch.Generator().manual_seed(1))
    assert torch.equal(out["restored"]["pe"], out["permuted"]["pe"])
    assert not torch.equal(out["restored"]["ss_sp"], out["permuted"]["ss_sp"])


def test_multi_scale_decoder_trains_every_view_at_every_scale(batch):
    """With the U-Net's four scales (the Table V rows "baseline + RC / SP"), the augmented
    views' losses and the distillation use every scale, as the released trainer's do: the
    coarsest output of each augmented view has a gradient from its terms."""
    torch.manual_seed(0)

    class Recording(torch.nn.Module):
        def __init__(self, net):
            super().__init__()
            self.net, self.outputs = net, []

        def forward(self, x):
            self.outputs.append(self.net(x))
            return self.outputs[-1]

    net = Recording(build_depth_net(decoder="unet", full_scale=False))
    terms = BDEdepthObjective(net, PoseNet(), ObjectiveConfig())(
        batch, torch.Generator().manual_seed(0)
    )
    original, crop, permuted = net.outputs
    assert set(crop) == {0, 1, 2, 3}
    for term, view in (("ss_rc", crop), ("sd_rc", crop), ("ss_sp", permuted), ("sd_sp", permuted)):
        (grad,) = torch.autograd.grad(terms[term], view[3], retain_graph=True)
        assert grad.abs().sum() > 0, term
    (grad,) = torch.autograd.grad(terms["sd_sp"], original[3], retain_graph=True)
    assert grad.abs().sum() > 0  # distilled at the coarse scale too, both sides


def test_short_training_grows_depth_structure_from_the_flat_start(street_train_data, tmp_path):
    """The untrained BDEdepth DepthNet predicts an almost flat map (training-batch spread, std
    / mean of the depth, below 0.005 at step 2); trained with the default objective, learning
    rate and precision, the maps it trains on gain the structure of a depth map and keep it
    (a flat map is below 0.05; measured: 0.0001 at step 2, 0.08-0.12 from step 26 on), its
    validation prediction is not the untrained flat map either (0.04), its loss falls and its
    error does not grow; the run folder is complete and its checkpoint an inference one."""
    import json

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from depth import DepthEstimator
    from depth.readers.sim import SimDataset
    from depth.train import TrainConfig, train

    run = tmp_path / "run"
    cfg = TrainConfig(
        data=str(street_train_data), out=str(run), height=64, width=96, batch_size=4,
        max_steps=36, workers=0, preload=False, progress=False, threads=1, val_images=6,
        checkpoint_every=1000, log_every=2,
    )  # fmt: skip
    losses = train(cfg)["losses"]
    log = [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines()]
    first, last = log[0], log[-1]
    events = EventAccumulator(str(run / "tb"), size_guidance={"scalars": 0})
    events.Reload()
    spread = {e.step: round(e.value, 4) for e in events.Scalars("train/spread")}
    vals = [round(x["spread"], 4) for x in log]
    assert spread[2] < 0.005, spread  # flat at the start
    late = [v for k, v in spread.items() if k > 24]
    assert np.mean(late) > 0.05 and min(late) > 0.02, (spread, vals)  # not flat, nor again
    assert last["spread"] > 0.01, (spread, vals)
    # On 48 training images its error moves little in 36 steps (measured 0.6813 -> 0.6804):
    # it must not grow.
    assert last["abs_rel"] < first["abs_rel"] + 0.005, [round(x["abs_rel"], 4) for x in log]
    assert len(losses) == 36 and all(np.isfinite(losses))
    assert np.mean(losses[-9:]) < np.mean(losses[:9]), losses
    assert (run / "last.pth").exists() and (run / "best.pth").exists()
    assert {"abs_rel", "rmse", "delta1"} <= set(last)
    est = DepthEstimator.from_checkpoint(run / "last.pth")
    ds = SimDataset(street_train_data)
    rgb = ds.rgb(ds.sequences[0], 0)
    assert est.predict(rgb).shape == (1, *rgb.shape[:2])  # at the image's own size
    assert est.scale == "relative"


def test_native_and_fast_kernels_give_the_same_training_gradients(batch):
    """benchmarks.bench_train times the step before issue 11 with nn.PReLU and avg_pool2d:
    in float32 it is the same computation as today's kernels, to float rounding."""
    from benchmarks.bench_train import native_kernels, with_native_prelu

    grads = []
    for native in (False, True):
        torch.manual_seed(0)
        net, pose = build_depth_net(), PoseNet()
        if native:
            net = with_native_prelu(net)
        assert any(type(m) is torch.nn.PReLU for m in net.modules()) == native
        with native_kernels(native):
            loss = BDEdepthObjective(net, pose)(batch, torch.Generator().manual_seed(0))["loss"]
        loss.backward()
        grads.append(torch.cat([p.grad.flatten() for p in net.parameters()]))
    torch.testing.assert_close(grads[0], grads[1], rtol=1e-4, atol=1e-6)


def test_pyramid_term_on_the_exact_depth_and_a_scaled_one(indoor_data):
    """``pyramid``: the stereo warp of the pooled images with the pooled exact depth and the
    pooled K matches at every scale (the intrinsics are right); with the depth 2.5 times too
    far the coarse scales' error is higher and its gradient pulls the scale back more
    strongly, relative to the error, than at full resolution (the point of the pyramid);
    ``pyramid=1`` is the released loss, unchanged."""
    from depth.geometry import warp
    from depth.objective import pooled_intrinsics, pyramid_photometric_loss

    ds = SimTripletDataset(indoor_data, "train", 96, 320, frame_ids=(0, "s"), train=False,
                           with_depth=True)  # fmt: skip
    b = collate([ds[i] for i in range(4)])
    gt = b["depth_gt"].float()[:, None]
    depth = torch.where(gt > 0, gt, torch.full_like(gt, 10.0))
    target, sources, poses = b["color"][0], {"s": b["color"]["s"]}, {"s": b["stereo_T"]}
    K = b["K"]
    exact = pyramid_photometric_loss(target, sources, depth, poses, K, 4, automask=False)
    assert len(exact) == 3 and all(float(v) < 0.06 for v in exact), exact
    # pooled K of a 2x pool: focal halved, centre moved with the pixel edges
    K2 = pooled_intrinsics(K, 2)
    assert torch.allclose(K2[:, 0, 2], (K[:, 0, 2] + 0.5) / 2 - 0.5)
    assert torch.allclose(K2[:, 1, 1], K[:, 1, 1] / 2)
    log_s = torch.tensor(np.log(2.5), requires_grad=True)
    far = depth * log_s.exp()
    coarse = pyramid_photometric_loss(target, sources, far, poses, K, 4, automask=False)
    assert all(float(c.detach()) > 2 * float(e) for c, e in zip(coarse, exact, strict=True))
    (g_coarse,) = torch.autograd.grad(coarse[-1], log_s)
    far = depth * log_s.exp()
    full = L.photometric_loss(target, [warp(sources["s"], far, poses["s"], K)]).loss
    (g_full,) = torch.autograd.grad(full, log_s)
    rel_coarse = float(g_coarse) / float(coarse[-1].detach())
    assert float(g_coarse) > 0 and rel_coarse > float(g_full) / float(full.detach())
    # the objective's default is the released single-scale term
    assert ObjectiveConfig().pyramid == 1
    with pytest.raises(ValueError, match="pyramid must be 1 to 6"):
        ObjectiveConfig(pyramid=0)
