"""Losses of ``depth/losses.py``: known values, invariances, gradients, masks."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from depth.augment import apply_resize_crop, sample_resize_crop
from depth.losses import (
    ALPHA,
    SSIM_C1,
    SSIM_C2,
    automask,
    box_mean3,
    min_photometric_error,
    photometric_error,
    photometric_loss,
    rc_distillation_loss,
    scale_invariant_error,
    self_supervised_loss,
    smoothness_loss,
    sp_distillation_loss,
    ssim,
    total_loss,
)


def _rand(*shape: int, seed: int = 0, dtype=torch.float64) -> torch.Tensor:
    return torch.rand(*shape, generator=torch.Generator().manual_seed(seed), dtype=dtype)


def _ssim_numpy(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """SSIM of two (H, W) images, window by window, straight from the definition."""
    xp, yp = np.pad(x, 1, mode="reflect"), np.pad(y, 1, mode="reflect")
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        for j in range(x.shape[1]):
            a, b = xp[i : i + 3, j : j + 3].ravel(), yp[i : i + 3, j : j + 3].ravel()
            ma, mb = a.mean(), b.mean()
            va, vb = a.var(), b.var()
            cov = ((a - ma) * (b - mb)).mean()
            out[i, j] = ((2 * ma * mb + SSIM_C1) * (2 * cov + SSIM_C2)) / (
                (ma**2 + mb**2 + SSIM_C1) * (va + vb + SSIM_C2)
            )
    return out


def test_identical_images_give_ssim_one_and_zero_error():
    x = _rand(2, 3, 7, 9)
    torch.testing.assert_close(ssim(x, x), torch.ones_like(x))
    pe = photometric_error(x, x)
    assert pe.shape == (2, 1, 7, 9)
    assert float(pe.abs().max()) < 1e-12


def test_ssim_matches_direct_computation():
    x, y = _rand(1, 2, 6, 8, seed=1), _rand(1, 2, 6, 8, seed=2)
    out = ssim(x, y).numpy()
    for c in range(2):
        np.testing.assert_allclose(out[0, c], _ssim_numpy(x[0, c].numpy(), y[0, c].numpy()))


@pytest.mark.parametrize("channels_last", [False, True])
def test_box_mean_is_avg_pool_in_values_and_gradients(channels_last):
    x = _rand(2, 3, 7, 9, seed=3)
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(box_mean3(x), torch.nn.functional.avg_pool2d(x, 3, 1))
    xa, xb = x.clone().requires_grad_(), x.clone().requires_grad_()
    g = _rand(2, 3, 5, 7, seed=4)
    (box_mean3(xa) * g).sum().backward()
    (torch.nn.functional.avg_pool2d(xb, 3, 1) * g).sum().backward()
    torch.testing.assert_close(xa.grad, xb.grad)
    assert torch.autograd.gradcheck(box_mean3, (x[:1, :1].clone().requires_grad_(),))


def test_photometric_error_known_value():
    """Constant images a and b: SSIM reduces to (2ab + C1) / (a^2 + b^2 + C1)."""
    a, b = 0.2, 0.6
    x = torch.full((1, 3, 4, 5), a, dtype=torch.float64)
    y = torch.full((1, 3, 4, 5), b, dtype=torch.float64)
    s = (2 * a * b + SSIM_C1) / (a * a + b * b + SSIM_C1)
    expected = ALPHA / 2 * (1 - s) + (1 - ALPHA) * abs(a - b)
    torch.testing.assert_close(
        photometric_error(x, y), torch.full((1, 1, 4, 5), expected, dtype=torch.float64)
    )


def test_min_over_sources():
    target = _rand(2, 3, 6, 6, seed=3)
    good, bad = target + 0.01, _rand(2, 3, 6, 6, seed=4)
    out = min_photometric_error(target, [bad, good])
    torch.testing.assert_close(
        out, torch.minimum(photometric_error(target, bad), photometric_error(target, good))
    )


def _moving_scene():
    """The camera moves 3 px to the right, so the background shifts left by 3 px between the
    target and the source, except a patch (an object moving with the camera) which stays put.
    ``warped`` is the source warped with the background's correct motion."""
    h, w = 24, 32
    target = _rand(1, 3, h, w, seed=5)
    source = torch.roll(target, shifts=-3, dims=3)
    patch = (slice(None), slice(None), slice(8, 16), slice(10, 22))
    source[patch] = target[patch]
    warped = torch.roll(source, shifts=3, dims=3)
    return target, source, warped


def test_automask_keeps_moving_drops_static():
    target, source, warped = _moving_scene()
    gen = torch.Generator().manual_seed(0)
    res = photometric_loss(target, [warped], [source], generator=gen)
    mask = res.mask[0, 0]
    # Background away from the patch, the wrap-around columns and the SSIM window: kept.
    assert bool(mask[:5, 5:26].all()) and bool(mask[19:, 5:26].all())
    # Inside the patch, away from its border: the unwarped source explains it, so dropped.
    assert not bool(mask[10:14, 16:20].any())
    expected = (res.error * res.mask).mean()
    torch.testing.assert_close(res.loss, expected)


def test_automask_noise_is_seeded_and_breaks_ties():
    target = torch.full((1, 3, 5, 5), 0.5)
    same = target.clone()
    # Every error is exactly 0: without noise nothing is strictly better than identity.
    assert not bool(automask(photometric_error(target, same), target, [same], noise_std=0).any())
    a = automask(
        photometric_error(target, same), target, [same], generator=torch.Generator().manual_seed(1)
    )
    b = automask(
        photometric_error(target, same), target, [same], generator=torch.Generator().manual_seed(1)
    )
    assert torch.equal(a, b) and 0 < int(a.sum()) < a.numel()


def test_photometric_loss_without_automask():
    target, _, warped = _moving_scene()
    res = photometric_loss(target, [warped])
    assert bool(res.mask.all())
    torch.testing.assert_close(res.loss, res.error.mean())


def test_smoothness_zero_for_constant_disparity():
    image = _rand(2, 3, 8, 8, seed=6)
    assert float(smoothness_loss(torch.full((2, 1, 8, 8), 0.3), image)) == 0.0


def test_smoothness_edge_aware():
    disp = torch.ones(1, 1, 8, 8)
    disp[..., 4:] = 2.0
    flat = torch.full((1, 3, 8, 8), 0.5)
    edge = flat.clone()
    edge[..., 4:] = 0.9  # image edge where the disparity jumps
    assert float(smoothness_loss(disp, flat)) > float(smoothness_loss(disp, edge)) > 0.0


def test_smoothness_normalises_by_mean():
    disp, image = _rand(2, 1, 6, 7, seed=7) + 0.1, _rand(2, 3, 6, 7, seed=8)
    torch.testing.assert_close(smoothness_loss(disp, image), smoothness_loss(5 * disp, image))


def test_self_supervised_loss_weights():
    assert float(self_supervised_loss(torch.tensor(0.5), torch.tensor(2.0))) == pytest.approx(0.502)


def test_scale_invariant_error_values():
    d = _rand(2, 1, 5, 6, seed=9) + 0.5
    assert float(scale_invariant_error(d, d)) == 0.0
    other = _rand(2, 1, 5, 6, seed=10) + 0.5
    for k in (0.3, 7.0):
        torch.testing.assert_close(
            scale_invariant_error(d, k * other, beta=1.0), scale_invariant_error(d, other, beta=1.0)
        )
    # beta = 0.5 is not scale-invariant: a global factor k leaves 0.5 log(k)^2.
    torch.testing.assert_close(
        scale_invariant_error(d, 2.0 * d), torch.tensor(0.5 * np.log(2.0) ** 2, dtype=torch.float64)
    )


def test_scale_invariant_error_gradcheck():
    a = (_rand(2, 1, 3, 4, seed=11) + 0.5).requires_grad_()
    b = (_rand(2, 1, 3, 4, seed=12) + 0.5).requires_grad_()
    assert torch.autograd.gradcheck(scale_invariant_error, (a, b))
    loss = scale_invariant_error(a, b)
    loss.backward()
    assert torch.isfinite(a.grad).all() and torch.isfinite(b.grad).all()


def test_rc_distillation_zero_for_consistent_depths():
    """If the crop view predicts the original depth of its region divided by f_s, eq. (12)
    vanishes."""
    depth = _rand(3, 1, 12, 16, seed=13) * 10 + 1
    params = sample_resize_crop(3, (12, 16), generator=torch.Generator().manual_seed(0))
    depth_rc = apply_resize_crop(depth, params) / params.scale.reshape(-1, 1, 1, 1)
    assert float(rc_distillation_loss(depth, depth_rc, params)) < 1e-24
    # Predicting the undivided depth leaves the beta term of a global factor f_s.
    undivided = rc_distillation_loss(depth, depth_rc * params.scale.reshape(-1, 1, 1, 1), params)
    expected = (0.5 * torch.log(params.scale) ** 2).mean()
    torch.testing.assert_close(undivided, expected)


@pytest.mark.parametrize(
    ("detach", "student_grad", "teacher_grad"),
    [("teacher", True, False), ("student", False, True), ("none", True, True)],
)
def test_distillation_detach(detach: str, student_grad: bool, teacher_grad: bool):
    params = sample_resize_crop(2, (6, 8), generator=torch.Generator().manual_seed(1))
    for loss_fn, extra in ((rc_distillation_loss, (params,)), (sp_distillation_loss, ())):
        student = (_rand(2, 1, 6, 8, seed=14) + 1).requires_grad_()
        teacher = (_rand(2, 1, 6, 8, seed=15) + 1).requires_grad_()
        loss_fn(student, teacher, *extra, detach=detach).backward()
        assert (student.grad is not None) == student_grad
        assert (teacher.grad is not None) == teacher_grad


def test_distillation_detach_rejects_unknown():
    d = torch.ones(1, 1, 4, 4)
    with pytest.raises(ValueError, match="detach"):
        sp_distillation_loss(d, d, detach="both")


def test_total_loss():
    ss, ss_rc, ss_sp, sd_rc, sd_sp = (torch.tensor(v) for v in (0.3, 0.6, 0.9, 1.0, 2.0))
    torch.testing.assert_close(
        total_loss(ss, ss_rc, ss_sp, sd_rc, sd_sp), torch.tensor(0.6 + 0.07 * 3.0)
    )
    torch.testing.assert_close(total_loss(ss), ss)
    torch.testing.assert_close(total_loss(ss, ss_sp=ss_sp, sd_sp=sd_sp), torch.tensor(0.6 + 0.14))
