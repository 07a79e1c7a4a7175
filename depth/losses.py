"""BDEdepth's training losses (paper eqs. 3-5 and 12-18), as pure functions on batches.

* Photometric error ``pe`` (eq. 4): ``alpha / 2 (1 - SSIM) + (1 - alpha) L1``, ``alpha = 0.85``,
  SSIM over 3x3 windows with reflection padding as in Monodepth2; the per-pixel minimum over
  the sources (eq. 3) and Monodepth2's auto-mask ``mu`` (eqs. 15-17).
* Edge-aware smoothness (eq. 5) of the mean-normalised inverse depth, weighted by ``gamma``.
* The scale-invariant error SI (eq. 13, ``beta = 0.5``) and the self-distillation terms
  ``L_sd^rc`` (eq. 12) and ``L_sd^sp`` (eq. 14).
* The total, eq. (18), from already computed terms.

Shapes: images ``(B, C, H, W)``, depth and disparity ``(B, 1, H, W)``; per-pixel maps come back
as ``(B, 1, H, W)`` and losses as scalars (means over the batch).

Stop-gradient in the distillation terms. The paper calls the depths of the augmented views
"pseudo labels" for the original view (§III-B, Self-distillation) and does not say whether they
are detached; the released code detaches neither side, and so does the training default
(``depth.objective.ObjectiveConfig.detach = "none"``). The functions here keep the choice as an
argument (``"teacher"``: only ``D_t`` learns from the augmented views; ``"student"``: the
reverse). Measured in this project: with ``"teacher"`` in monocular (M) training the
original view chases ``f_s`` times the crop view's depth while nothing anchors the global scale
(the photometric loss is scale-free in M), so the depth scale ran away to ``max_depth`` and the
sigmoid saturated (disparity exactly 0 everywhere after ~120 steps on the street data). With
gradients on both sides the pair can agree by the crop view predicting ``1 / f_s`` of the depth,
which is the cue the augmentation teaches.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F

from depth.augment import ResizeCropParams, apply_resize_crop, crop_box_in_original
from depth.geometry import disp_to_depth

#: Weight of the SSIM term in eq. (4).
ALPHA = 0.85
#: SSIM stabilisers (Monodepth2; images in [0, 1]).
SSIM_C1 = 0.01**2
SSIM_C2 = 0.03**2
#: Smoothness weight ``gamma`` of eqs. (15)-(17).
GAMMA = 1e-3
#: ``beta`` of the scale-invariant error, eq. (13).
BETA = 0.5
#: Distillation weight ``lambda`` of eq. (18).
LAMBDA = 0.07
#: Standard deviation of the noise that breaks ties in the auto-mask (Monodepth2).
AUTOMASK_NOISE = 1e-5

DistillDetach = Literal["none", "teacher", "student"]
"""Which side of a distillation term gets no gradient: ``"teacher"`` (the augmented-view depth,
the pseudo label; default), ``"student"`` (the original view's ``D_t``) or ``"none"``."""


# --------------------------------------------------------------------------------------------
# Photometric error, eqs. (3)-(4)


def box_mean3(x: torch.Tensor) -> torch.Tensor:
    """The mean of every 3x3 window, ``(B, C, H, W) -> (B, C, H - 2, W - 2)``: the values of
    ``F.avg_pool2d(x, 3, 1)`` (up to float rounding), as two passes of three shifted sums, which
    on this CPU run several times faster than ``avg_pool2d`` forward and backward."""
    rows = x[:, :, :-2] + x[:, :, 1:-1] + x[:, :, 2:]
    return (rows[..., :-2] + rows[..., 1:-1] + rows[..., 2:]) / 9.0


def ssim(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Per-pixel SSIM ``(B, C, H, W)`` of two images ``(B, C, H, W)`` over 3x3 windows of the
    reflection-padded images, with population (co)variances and ``C1 = 0.01^2``,
    ``C2 = 0.03^2``."""
    x = F.pad(x, (1, 1, 1, 1), mode="reflect")
    y = F.pad(y, (1, 1, 1, 1), mode="reflect")
    mu_x = box_mean3(x)
    mu_y = box_mean3(y)
    sigma_x = box_mean3(x * x) - mu_x**2
    sigma_y = box_mean3(y * y) - mu_y**2
    sigma_xy = box_mean3(x * y) - mu_x * mu_y
    num = (2 * mu_x * mu_y + SSIM_C1) * (2 * sigma_xy + SSIM_C2)
    den = (mu_x**2 + mu_y**2 + SSIM_C1) * (sigma_x + sigma_y + SSIM_C2)
    return num / den


def photometric_error(
    target: torch.Tensor, prediction: torch.Tensor, alpha: float = ALPHA
) -> torch.Tensor:
    """Eq. (4) per pixel, averaged over channels: ``(B, 1, H, W)``.

    ``(1 - SSIM) / 2`` is clamped to [0, 1] against rounding, as in Monodepth2."""
    l1 = (target - prediction).abs().mean(1, keepdim=True)
    dssim = ((1.0 - ssim(target, prediction)) / 2.0).clamp(0.0, 1.0).mean(1, keepdim=True)
    return alpha * dssim + (1.0 - alpha) * l1


def min_photometric_error(
    target: torch.Tensor, predictions: Sequence[torch.Tensor], alpha: float = ALPHA
) -> torch.Tensor:
    """Eq. (3): the per-pixel minimum over sources of ``pe(target, prediction_s)``,
    ``(B, 1, H, W)``, for a sequence of predictions (or sources) ``(B, C, H, W)``."""
    errors = torch.cat([photometric_error(target, p, alpha) for p in predictions], 1)
    return errors.min(1, keepdim=True).values


def identity_error(
    target: torch.Tensor, sources: Sequence[torch.Tensor], alpha: float = ALPHA
) -> torch.Tensor:
    """``pe(target, source)`` of each unwarped source, ``(B, S, H, W)``: the auto-mask's
    reference (eq. 4 per source). It depends on the images only, so one computation serves
    every view and scale that compares the same target and sources."""
    with torch.no_grad():
        return torch.cat([photometric_error(target, s, alpha) for s in sources], 1)


def automask(
    reprojection: torch.Tensor,
    target: torch.Tensor,
    sources: Sequence[torch.Tensor] | torch.Tensor,
    alpha: float = ALPHA,
    noise_std: float = AUTOMASK_NOISE,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Monodepth2's auto-mask ``mu`` ``(B, 1, H, W)`` (bool): keep a pixel where its minimum
    reprojection error ``(B, 1, H, W)`` is strictly below the minimum identity error of the
    unwarped ``sources`` (plus ``N(0, noise_std)`` noise that breaks ties, e.g. in textureless
    regions). Drops pixels that do not change between frames (static camera, objects moving
    with the camera). ``sources`` may also be their :func:`identity_error`, already computed;
    the noise is drawn afresh on every call, as in Monodepth2."""
    if torch.is_tensor(sources):
        identity = sources
    else:
        identity = identity_error(target, sources, alpha)
    if noise_std > 0:
        device = generator.device if generator is not None else identity.device
        noise = torch.randn(identity.shape, generator=generator, device=device)
        identity = identity + noise_std * noise.to(identity)
    return reprojection < identity.min(1, keepdim=True).values


@dataclass(frozen=True)
class PhotometricLoss:
    """Result of :func:`photometric_loss`."""

    loss: torch.Tensor
    """Scalar: ``mean(mu * L_pe)`` over all pixels of the batch."""
    error: torch.Tensor
    """``(B, 1, H, W)``: ``L_pe``, the minimum reprojection error (eq. 3)."""
    mask: torch.Tensor
    """``(B, 1, H, W)`` bool: the auto-mask ``mu`` (all true without auto-masking)."""


def photometric_loss(
    target: torch.Tensor,
    warped: Sequence[torch.Tensor],
    sources: Sequence[torch.Tensor] | torch.Tensor | None = None,
    alpha: float = ALPHA,
    noise_std: float = AUTOMASK_NOISE,
    generator: torch.Generator | None = None,
) -> PhotometricLoss:
    """``mu L_pe`` of eqs. (15)-(17): the minimum over sources of the photometric error
    between ``target`` and the ``warped`` sources (eqs. 3, 9, 11), auto-masked with the
    unwarped ``sources`` or their :func:`identity_error` (``None``: no auto-mask), averaged
    over all pixels.

    Monodepth2 averages ``min(identity, reprojection)``; the gradient is the same, the value
    here leaves out the constant identity errors of the masked pixels. For the
    Splitting-Permuting view, ``target`` and ``sources`` are the original ``I_t`` and ``I_s``."""
    error = min_photometric_error(target, warped, alpha)
    if sources is None:
        mask = torch.ones_like(error, dtype=torch.bool)
    else:
        mask = automask(error, target, sources, alpha, noise_std, generator)
    loss = (error * mask.to(error.dtype)).mean()
    return PhotometricLoss(loss=loss, error=error, mask=mask)


# --------------------------------------------------------------------------------------------
# Smoothness, eq. (5)


def smoothness_loss(disp: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """Eq. (5), unweighted: ``|dx d*| exp(-|dx I|) + |dy d*| exp(-|dy I|)`` averaged over the
    pixels, with ``d* = d / mean(d)`` the disparity ``(B, 1, H, W)`` normalised by its
    per-image mean and the image gradients ``(B, C, H, W)`` averaged over channels. The
    caller weights it by ``gamma`` (:func:`self_supervised_loss`)."""
    d = disp / (disp.mean((2, 3), keepdim=True) + 1e-7)
    dx_d = (d[..., :, :-1] - d[..., :, 1:]).abs()
    dy_d = (d[..., :-1, :] - d[..., 1:, :]).abs()
    dx_i = (image[..., :, :-1] - image[..., :, 1:]).abs().mean(1, keepdim=True)
    dy_i = (image[..., :-1, :] - image[..., 1:, :]).abs().mean(1, keepdim=True)
    return (dx_d * torch.exp(-dx_i)).mean() + (dy_d * torch.exp(-dy_i)).mean()


def self_supervised_loss(
    photometric: torch.Tensor, smoothness: torch.Tensor, gamma: float = GAMMA
) -> torch.Tensor:
    """Eqs. (15)-(17): ``L_ss = mu L_pe + gamma L_sm`` from the two scalar terms."""
    return photometric + gamma * smoothness


# --------------------------------------------------------------------------------------------
# Self-distillation, eqs. (12)-(14)


def scale_invariant_error(
    depth_a: torch.Tensor, depth_b: torch.Tensor, beta: float = BETA
) -> torch.Tensor:
    """Eq. (13): ``mean(e^2) - beta mean(e)^2`` with ``e = log(depth_a) - log(depth_b)`` over
    the pixels of each image (depths ``(B, 1, H, W)``, positive), averaged over the batch.

    Symmetric in its arguments; with ``beta = 1`` it is the variance of ``e``, invariant to a
    global scale of either depth."""
    e = (torch.log(depth_a) - torch.log(depth_b)).flatten(1)
    return ((e**2).mean(1) - beta * e.mean(1) ** 2).mean()


def _detached(
    student: torch.Tensor, teacher: torch.Tensor, detach: DistillDetach
) -> tuple[torch.Tensor, torch.Tensor]:
    if detach == "teacher":
        return student, teacher.detach()
    if detach == "student":
        return student.detach(), teacher
    if detach == "none":
        return student, teacher
    raise ValueError(f"detach must be 'none', 'teacher' or 'student', got {detach!r}")


def rc_distillation_loss(
    depth: torch.Tensor,
    depth_rc: torch.Tensor,
    params: ResizeCropParams,
    beta: float = BETA,
    detach: DistillDetach = "teacher",
) -> torch.Tensor:
    """Eq. (12): ``L_sd^rc = SI(D~_t, f_s D~_t^rc)`` for the original view's depth ``D_t``
    and the crop view's depth ``D_t^rc``, both ``(B, 1, h, w)``.

    The region of ``D_t`` that the crop view shows is ``(h / f_s) x (w / f_s)`` pixels at
    ``(x0 / f_s, y0 / f_s)``, not aligned to its pixel grid. Rather than resizing ``D_t^rc``
    down onto a rounded box, ``D_t`` is resampled exactly onto the crop view's pixels (resized
    by ``f_s`` and cropped, bilinearly, by :func:`depth.augment.apply_resize_crop`, the same
    operation that made ``I_t^rc``), so the two maps are aligned to the sub-pixel and SI runs
    at the crop's ``h x w`` pixels."""
    student, teacher = _detached(depth, depth_rc, detach)
    region = apply_resize_crop(student, params)
    scale = params.scale.to(device=teacher.device, dtype=teacher.dtype).reshape(-1, 1, 1, 1)
    return scale_invariant_error(region, scale * teacher, beta)


def rc_distillation_loss_box(
    disp: torch.Tensor,
    disp_rc: torch.Tensor,
    params: ResizeCropParams,
    min_depth: float,
    max_depth: float,
    beta: float = BETA,
    detach: DistillDetach = "none",
) -> torch.Tensor:
    """Eq. (12) as the released code computes it (the training default): the crop view's
    *disparity* ``(B, 1, h, w)`` is resized bilinearly onto the rounded box of the original
    view that it shows (:func:`depth.augment.crop_box_in_original`), turned into depth and
    multiplied by ``f_s``, and compared by SI with the depth of the original view's full-scale
    disparity ``(B, 1, h, w)`` inside that box, image by image (the boxes differ in size).

    :func:`rc_distillation_loss` is the exact alternative: no rounding of the box, ``D_t``
    resampled onto the crop's pixels."""
    student, teacher = _detached(disp, disp_rc, detach)
    boxes = crop_box_in_original(params, tuple(disp.shape[-2:]))
    scale = params.scale.tolist()
    terms = []
    for i, (x, y, w, h) in enumerate(boxes):
        small = F.interpolate(teacher[i : i + 1], size=(h, w), mode="bilinear", align_corners=False)
        depth_rc = disp_to_depth(small, min_depth, max_depth)[1] * scale[i]
        depth = disp_to_depth(student[i : i + 1, :, y : y + h, x : x + w], min_depth, max_depth)[1]
        terms.append(scale_invariant_error(depth_rc, depth, beta))
    return torch.stack(terms).mean()


def sp_distillation_loss(
    depth: torch.Tensor,
    depth_sp: torch.Tensor,
    beta: float = BETA,
    detach: DistillDetach = "teacher",
) -> torch.Tensor:
    """Eq. (14): ``L_sd^sp = SI(D_t, D_t^sp)`` for the original view's depth ``D_t`` and the
    Splitting-Permuting view's depth already restored to the original layout
    (:func:`depth.augment.restore_split_permute`), both ``(B, 1, H, W)``."""
    student, teacher = _detached(depth, depth_sp, detach)
    return scale_invariant_error(student, teacher, beta)


# --------------------------------------------------------------------------------------------
# Depth hints (a departure from the paper: Watson et al., "Self-Supervised Monocular Depth
# Hints", ICCV 2019)


@dataclass(frozen=True)
class HintLoss:
    """Result of :func:`depth_hint_loss`."""

    loss: torch.Tensor
    """Scalar: the per-pixel distance to the hint averaged over the pixels that use it (0 if
    none)."""
    used: torch.Tensor
    """``(B, 1, H, W)`` bool: the pixels where the hint reprojects better than the depth."""


HINT_LOSSES = ("metric", "relative")
"""The distances :func:`depth_hint_loss` pulls the depth by."""


def depth_hint_loss(
    depth: torch.Tensor,
    hint: torch.Tensor,
    error: torch.Tensor,
    hint_error: torch.Tensor,
    kind: str = "metric",
) -> HintLoss:
    """The depth-hint term: where a hint exists (``hint > 0``) and warping the stereo partner
    with it gives a lower photometric error than the prediction's own minimum reprojection
    error (``hint_error < error``), the depth ``(B, 1, H, W)`` is pulled towards the hint;
    elsewhere the hint is ignored, so a wrong hint (occlusion, repeated texture) costs nothing
    while the photometric loss still decides. ``error`` is compared without its gradient: the
    choice of pixels is not trained.

    ``kind``: ``"metric"``, Watson et al.'s ``log(1 + |D - H|)``, whose pull on a pixel does
    not shrink with its distance (a 10 % error costs 0.03 at 0.3 m and 0.5 at 6 m, so the far
    pixels dominate it); ``"relative"``, ``|log D - log H|``, the same for the same relative
    error at any distance, so near obstacles weigh as much as the far wall."""
    if kind not in HINT_LOSSES:
        raise ValueError(f"hint loss must be one of {HINT_LOSSES}, got {kind!r}")
    used = (hint > 0) & (hint_error < error.detach())
    if kind == "metric":
        per_pixel = torch.log1p((depth - hint).abs())
    else:  # no-hint pixels are never used: any positive stand-in keeps the log finite
        per_pixel = (depth.clamp_min(1e-6).log() - hint.clamp_min(1e-6).log()).abs()
    n = used.sum()
    loss = (per_pixel * used.to(per_pixel.dtype)).sum() / n.clamp_min(1).to(per_pixel.dtype)
    return HintLoss(loss=loss, used=used)


# --------------------------------------------------------------------------------------------
# Total, eq. (18)


def total_loss(
    ss: torch.Tensor,
    ss_rc: torch.Tensor | None = None,
    ss_sp: torch.Tensor | None = None,
    sd_rc: torch.Tensor | None = None,
    sd_sp: torch.Tensor | None = None,
    lam: float = LAMBDA,
) -> torch.Tensor:
    """Eq. (18): ``(L_ss + L_ss^rc + L_ss^sp) / 3 + lambda (L_sd^rc + L_sd^sp)``.

    Terms left out (``None``, for the ablations without an augmentation or without
    distillation) are dropped: the self-supervised terms present are averaged and the
    distillation terms present summed, so with only ``ss`` this is Monodepth2's loss."""
    ss_terms = [t for t in (ss, ss_rc, ss_sp) if t is not None]
    out = torch.stack(ss_terms).mean()
    for t in (sd_rc, sd_sp):
        if t is not None:
            out = out + lam * t
    return out
