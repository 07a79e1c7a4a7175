"""The BDEdepth training objective for one batch (paper Fig. 2, eqs. 1–18).

``BDEdepthObjective(depth_net, pose_net, config)(batch, generator)`` returns the total loss and
every term for logging. Three views of each target frame go through the DepthNet: the
original ``I_t``, the Resizing-Cropping view ``I_t^rc`` and the Splitting-Permuting view
``I_t^sp``, each in its own forward pass as in the released training code, so that train-mode
batch norm normalises each view by its own statistics (one concatenated pass would share them
across views and change the encoder's gradient by more than 100 % at initialisation).

Where the released code and the paper's equations leave a choice, the default is the released
code's, and the alternative is a named option (docs/bdedepth.md, "what we do, per term"):

======================  ==============================  =====================================
term                    default (released)              option
======================  ==============================  =====================================
DepthNet passes         one per view                    ``views_forward="joint"``
L_sm of the SP view     restored disparity, ``I_t``     ``sp_smooth="permuted"``
L_sd^rc (eq. 12)        crop disparity resized onto     ``rc_distill="exact"``: ``D_t``
                        the rounded box of ``D_t``      resampled onto the crop's pixels
multi-scale decoder     every view at every scale       (the U-Net rows of Table V)
photometric scales      full resolution                 ``pyramid=N``: also pooled by 2..2**(N-1)
auto-mask               on                              ``automask=False``
depth hints             off (not in the paper)          ``hints=True``: SGBM hints of the
                                                        stereo pair, original view
hint distance           log(1 + |D - H|) (Watson)       ``hint_loss="relative"``: |log D/H|
======================  ==============================  =====================================
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from depth import augment as A
from depth import losses as L
from depth.geometry import disp_to_depth, pose_vec_to_matrix, warp

#: The values each choice of :class:`ObjectiveConfig` takes, the released code's first.
CHOICES: dict[str, tuple[str, ...]] = {
    "views_forward": ("separate", "joint"),
    "sp_smooth": ("restored", "permuted"),
    "rc_distill": ("box", "exact"),
    "detach": ("none", "teacher", "student"),
    "hint_loss": L.HINT_LOSSES,
}


@dataclass(frozen=True)
class ObjectiveConfig:
    """Which terms of eq. (18) are on, and their constants."""

    resize_crop: bool = True
    """the Resizing-Cropping view and its losses (L_ss^rc, L_sd^rc)"""
    split_permute: bool = True
    """the Splitting-Permuting view and its losses (L_ss^sp, L_sd^sp)"""
    distill: bool = True
    """the self-distillation terms L_sd^rc and L_sd^sp"""
    detach: str = "none"
    """stop-gradient in distillation: none (default, as the released code), teacher, student.
    With ``teacher`` in monocular training the original view chases f_s times the crop view's
    depth, which nothing anchors (M is scale-free): the depth scale runs away to max_depth and
    the sigmoid saturates (measured: disparity 0 everywhere after ~120 steps)."""
    lam: float = L.LAMBDA
    """lambda of eq. (18)"""
    gamma: float = L.GAMMA
    """smoothness weight gamma"""
    automask: bool = True
    """Monodepth2 auto-masking"""
    min_depth: float = 0.1
    max_depth: float = 100.0
    scale_range: tuple[float, float] = A.SCALE_RANGE
    split_range: tuple[float, float] = A.SPLIT_RANGE
    views_forward: str = "separate"
    """separate (a DepthNet pass per view, batch norm per view, as released) or joint (one
    pass over the three views concatenated: shared batch-norm statistics, a departure)"""
    sp_smooth: str = "restored"
    """smoothness of the SP view: restored (its restored disparity with I_t, as released) or
    permuted (the raw disparity with the permuted I_t, whose edges include the seams)"""
    rc_distill: str = "box"
    """L_sd^rc: box (the crop view resized onto the rounded box of D_t, as released) or exact
    (D_t resampled onto the crop view's pixels, aligned to the sub-pixel)"""
    pyramid: int = 1
    """image scales of the photometric term: 1 (full resolution only, as released), or n > 1:
    its mean over the images, depth and K average-pooled by 1, 2, ..., 2**(n-1) (a departure:
    a depth that is far off moves the warp by many pixels, where the full-resolution error
    is flat; at the coarse scales the same error is a few pixels)"""

    hints: bool = False
    """depth hints (a departure, Watson et al. 2019): the batch's ``hint`` (semi-global
    matching on the stereo pair, ``depth.data``) pulls the original view's depth towards it by
    ``log(1 + |D - H|)`` where warping the stereo partner with the hint reprojects better than
    the prediction; needs the stereo partner ``"s"`` (MS or S training)"""
    hint_weight: float = 1.0
    """weight of the hint term in the total"""
    hint_loss: str = "metric"
    """the hint term's distance: metric, ``log(1 + |D - H|)`` (Watson et al.), or relative,
    ``|log D - log H|`` (a departure: the near range weighs as much as the far)"""

    def __post_init__(self) -> None:
        if self.hint_weight < 0:
            raise ValueError(f"hint_weight must be 0 or more, got {self.hint_weight}")
        if not 1 <= self.pyramid <= 6:
            raise ValueError(f"pyramid must be 1 to 6 image scales, got {self.pyramid}")
        for name, allowed in CHOICES.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")


def _resize(x: torch.Tensor, hw: tuple[int, int]) -> torch.Tensor:
    if tuple(x.shape[-2:]) == tuple(hw):
        return x
    return F.interpolate(x, size=tuple(hw), mode="bilinear", align_corners=False)


def pooled_intrinsics(K: torch.Tensor, f: int) -> torch.Tensor:
    """``K`` ``(B, 3, 3)`` of images average-pooled by ``f`` (pixel edges aligned)."""
    out = K.clone()
    out[:, :2, :2] /= f
    out[:, :2, 2] = (K[:, :2, 2] + 0.5) / f - 0.5
    return out


def pyramid_photometric_loss(
    target: torch.Tensor,
    sources: dict,
    depth: torch.Tensor,
    poses: dict,
    K: torch.Tensor,
    levels: int,
    automask: bool,
    generator: torch.Generator | None = None,
) -> list[torch.Tensor]:
    """The (auto-masked) minimum reprojection term at the coarse scales ``2, 4, ...,
    2**(levels - 1)`` of :attr:`ObjectiveConfig.pyramid`, one scalar per scale: target,
    sources and depth average-pooled, ``K`` with them, the auto-mask's identity errors from the
    pooled images."""
    out = []
    for k in range(1, levels):
        f = 2**k
        t = F.avg_pool2d(target, f)
        src = {i: F.avg_pool2d(x, f) for i, x in sources.items()}
        Kf = pooled_intrinsics(K, f)
        d = F.avg_pool2d(depth, f)
        warped = [warp(src[i], d, poses[i], Kf) for i in src]
        identity = L.identity_error(t, list(src.values())) if automask else None
        out.append(L.photometric_loss(t, warped, identity, generator=generator).loss)
    return out


class BDEdepthObjective:
    """Computes eq. (18) for a batch from ``depth.data`` (``color``, ``color_aug``, ``K``,
    optional ``stereo_T``). Temporal sources are the frame ids -1 and +1 (PoseNet), the stereo
    partner is ``"s"`` (known baseline). Works with any DepthNet: with a multi-scale one (the
    Monodepth2 U-Net) every view's loss is Monodepth2's per-scale average (each disparity
    up-sampled to full size for the warp, smoothness at its own scale weighted by
    ``1 / 2**s``), and the distillation terms are averaged over the scales, as released."""

    def __init__(self, depth_net, pose_net, config: ObjectiveConfig = ObjectiveConfig()) -> None:
        self.depth_net, self.pose_net, self.cfg = depth_net, pose_net, config
        self._autocast: tuple[str, bool, torch.dtype] = ("cpu", False, torch.bfloat16)

    def _net(self, net, *inputs):
        """``net(*inputs)`` under the caller's autocast (bf16 training runs the networks in
        bf16); everything else in the objective runs in float32."""
        device, enabled, dtype = self._autocast
        with torch.autocast(device, dtype=dtype, enabled=enabled):
            return net(*inputs)

    def poses(self, batch: dict) -> dict:
        """``T_t->s`` ``(B, 4, 4)`` for every source frame id."""
        aug = batch["color_aug"]
        out = {}
        for f in aug:
            if f == 0:
                continue
            if f == "s":
                out[f] = batch["stereo_T"]
                continue
            # PoseNet sees frames in temporal order; the pose of an earlier frame is inverted.
            first, second = (aug[f], aug[0]) if f < 0 else (aug[0], aug[f])
            axis, trans = self._net(self.pose_net, first, second)
            out[f] = pose_vec_to_matrix(axis.float(), trans.float(), invert=f < 0)
        return out

    def _forward(self, views: list[torch.Tensor]) -> list[dict[int, torch.Tensor]]:
        """The DepthNet's float32 outputs ``{s: disp_s}`` for each view."""
        if self.cfg.views_forward == "joint":
            b = views[0].shape[0]
            out = self._net(self.depth_net, torch.cat(views, 0))
            return [
                {s: d[k * b : (k + 1) * b].float() for s, d in out.items()}
                for k in range(len(views))
            ]
        return [{s: d.float() for s, d in self._net(self.depth_net, v).items()} for v in views]

    def _ss(
        self, disps, target, sources, poses, K, gen, smooth_images, identity, terms=None,
        reprojected=None,
    ):  # fmt: skip
        """``L_ss`` of one view (eqs. 15-17) averaged over the decoder's scales: the auto-masked
        minimum reprojection error of each disparity up-sampled to ``target``'s size, plus
        ``gamma`` times the smoothness of ``smooth_images[s] = (disp_s, image_s)`` over
        ``2**s``. ``identity``: the auto-mask's identity errors of ``sources`` (or None).
        ``reprojected``: a list that receives ``(depth, min reprojection error)`` per scale."""
        cfg = self.cfg
        hw = target.shape[-2:]
        ids = list(sources)
        per_scale = []
        for s, d in disps.items():
            _, depth = disp_to_depth(_resize(d, hw), cfg.min_depth, cfg.max_depth)
            warped = [warp(sources[f], depth, poses[f], K) for f in ids]
            pe = L.photometric_loss(target, warped, identity, generator=gen)
            if reprojected is not None:
                reprojected.append((depth, pe.error))
            pe_loss = pe.loss
            if cfg.pyramid > 1:
                coarse = pyramid_photometric_loss(
                    target, sources, depth, poses, K, cfg.pyramid, cfg.automask, gen
                )
                pe_loss = torch.stack([pe_loss, *coarse]).mean()
            sm_disp, sm_image = smooth_images[s]
            sm = L.smoothness_loss(sm_disp, sm_image) / (2**s)
            per_scale.append(L.self_supervised_loss(pe_loss, sm, cfg.gamma))
            if terms is not None and s == 0:
                terms["pe"], terms["smooth"] = pe.loss.detach(), sm.detach()
                terms["automask_kept"] = pe.mask.float().mean().detach()
        return torch.stack(per_scale).mean()

    def __call__(
        self, batch: dict, generator: torch.Generator | None = None, lam_scale: float = 1.0
    ) -> dict:
        """The terms and ``loss`` of eq. (18) for ``batch``, with ``lambda * lam_scale`` as the
        distillation weight (``train-depth --distill-ramp-steps`` ramps it up from 0).

        Called under autocast, only the DepthNet and PoseNet run in its precision: the
        geometry (pose matrices, back-projection and projection, whose matrix products autocast
        would round to bf16, about 2.5 pixels of error in the sampling grid at 320x96), the
        augmentations of the loss images and every loss stay in float32."""
        device = batch["color"][0].device.type
        self._autocast = (
            device,
            torch.is_autocast_enabled(device),
            torch.get_autocast_dtype(device),
        )
        with torch.autocast(device, enabled=False):
            return self._terms(batch, generator, lam_scale)

    def _terms(self, batch: dict, generator: torch.Generator | None, lam_scale: float) -> dict:
        cfg = self.cfg
        color, aug, K = batch["color"], batch["color_aug"], batch["K"]
        target = color[0]
        b, _, h, w = target.shape
        source_ids = [f for f in color if f != 0]
        sources = {f: color[f] for f in source_ids}
        poses = self.poses(batch)

        views = [aug[0]]
        if cfg.resize_crop:
            rc = A.sample_resize_crop(b, (h, w), cfg.scale_range, generator=generator)
            views.append(A.apply_resize_crop(aug[0], rc))
        if cfg.split_permute:
            sp = A.sample_split_permute(b, (h, w), cfg.split_range, generator=generator)
            views.append(A.apply_split_permute(aug[0], sp))
        outs = self._forward(views)
        disps = outs[0]
        strides = {s: h // d.shape[-2] for s, d in disps.items()}
        terms: dict[str, torch.Tensor] = {}
        images = {s: _resize(target, d.shape[-2:]) for s, d in disps.items()}
        # The auto-mask's identity errors depend on the images only: one computation serves
        # the original and the Splitting-Permuting view (same I_t, I_s) at every scale.
        identity = None
        if cfg.automask:
            identity = L.identity_error(target, [sources[f] for f in source_ids])

        # Original view (eqs. 3-5).
        reprojected: list | None = [] if cfg.hints else None
        ss = self._ss(
            disps, target, sources, poses, K, generator,
            {s: (d, images[s]) for s, d in disps.items()}, identity, terms, reprojected,
        )  # fmt: skip
        terms["ss"] = ss
        disp = _resize(disps[0], (h, w))

        ss_rc = ss_sp = sd_rc = sd_sp = None
        k = 1
        if cfg.resize_crop:
            disps_rc = outs[k]
            k += 1
            crop = lambda x: A.apply_resize_crop(x, rc)  # noqa: E731
            poses_rc = {f: A.rectify_pose(poses[f], K, rc, (h, w)) for f in source_ids}
            target_rc = crop(target)
            src_rc = {f: crop(sources[f]) for f in source_ids}
            identity_rc = None
            if cfg.automask:
                identity_rc = L.identity_error(target_rc, [src_rc[f] for f in source_ids])
            # eqs. (8)-(9): the crop views with the unchanged K and the rectified poses
            ss_rc = self._ss(
                disps_rc, target_rc, src_rc, poses_rc, K, generator,
                {s: (d, _resize(target_rc, d.shape[-2:])) for s, d in disps_rc.items()},
                identity_rc,
            )  # fmt: skip
            terms["ss_rc"] = ss_rc
            if cfg.distill:
                sd_rc = self._rc_distillation(disps, disps_rc, rc, (h, w))
                terms["sd_rc"] = sd_rc
        if cfg.split_permute:
            raw_sp = outs[k]
            restored = {
                s: A.restore_split_permute(d, sp, stride=strides[s]) for s, d in raw_sp.items()
            }
            if cfg.sp_smooth == "restored":
                smooth = {s: (d, images[s]) for s, d in restored.items()}
            else:  # the permuted layout, whose image edges include the split seams
                permuted = A.apply_split_permute(target, sp)
                smooth = {s: (d, _resize(permuted, d.shape[-2:])) for s, d in raw_sp.items()}
            # eqs. (10)-(11): the restored depth with the original I_t and I_s
            ss_sp = self._ss(restored, target, sources, poses, K, generator, smooth, identity)
            terms["ss_sp"] = ss_sp
            if cfg.distill:
                sd_sp = self._sp_distillation(disps, restored)
                terms["sd_sp"] = sd_sp
        terms["loss"] = L.total_loss(ss, ss_rc, ss_sp, sd_rc, sd_sp, cfg.lam * lam_scale)
        if cfg.hints:
            hint = self._hint_loss(batch, target, sources, poses, K, reprojected, terms)
            terms["loss"] = terms["loss"] + cfg.hint_weight * hint
        terms["disp"] = disp.detach()
        return terms

    def _hint_loss(self, batch, target, sources, poses, K, reprojected, terms) -> torch.Tensor:
        """The depth-hint term of the original view, averaged over the decoder's scales
        (:func:`depth.losses.depth_hint_loss`): the hint's own photometric error is that of the
        stereo partner warped with the hint."""
        if "hint" not in batch:
            raise KeyError("ObjectiveConfig.hints needs the batch's 'hint' (TripletDataset hints=)")
        if "s" not in sources:
            raise ValueError("depth hints need the stereo partner 's': train in MS or S mode")
        hint = batch["hint"].to(target.dtype)
        with torch.no_grad():
            # warp() needs a positive depth everywhere; no-hint pixels are never used.
            hint_or_far = torch.where(hint > 0, hint, torch.full_like(hint, self.cfg.max_depth))
            warped = warp(sources["s"], hint_or_far, poses["s"], K)
            hint_error = L.photometric_error(target, warped)
        per_scale = [
            L.depth_hint_loss(d, hint, e, hint_error, self.cfg.hint_loss) for d, e in reprojected
        ]
        loss = torch.stack([h.loss for h in per_scale]).mean()
        terms["hint"] = loss.detach()
        terms["hint_used"] = per_scale[0].used.float().mean().detach()
        return loss

    def _rc_distillation(self, disps: dict, disps_rc: dict, rc, size: tuple[int, int]):
        """Eq. (12), ``L_sd^rc``, averaged over the scales: the original view's disparities
        ``disps`` against the Resizing-Cropping view's ``disps_rc`` (crop ``rc``), both at the
        input ``size``; as the released code computes it (``rc_distill`` box) or exactly."""
        cfg = self.cfg
        per_scale = []
        for s, d_rc in disps_rc.items():
            d0 = _resize(disps[s], size)
            if cfg.rc_distill == "box":
                per_scale.append(
                    L.rc_distillation_loss_box(
                        d0, d_rc, rc, cfg.min_depth, cfg.max_depth, detach=cfg.detach
                    )
                )
            else:
                _, depth0 = disp_to_depth(d0, cfg.min_depth, cfg.max_depth)
                _, depth_rc = disp_to_depth(_resize(d_rc, size), cfg.min_depth, cfg.max_depth)
                per_scale.append(L.rc_distillation_loss(depth0, depth_rc, rc, detach=cfg.detach))
        return torch.stack(per_scale).mean()

    def _sp_distillation(self, disps: dict, restored: dict):
        """Eq. (14), ``L_sd^sp``, averaged over the scales: the original view's disparities
        ``disps`` against the Splitting-Permuting view's, ``restored`` to the original layout."""
        cfg = self.cfg
        per_scale = []
        for s, d_sp in restored.items():
            _, depth0 = disp_to_depth(disps[s], cfg.min_depth, cfg.max_depth)
            _, depth_sp = disp_to_depth(d_sp, cfg.min_depth, cfg.max_depth)
            per_scale.append(L.sp_distillation_loss(depth0, depth_sp, detach=cfg.detach))
        return torch.stack(per_scale).mean()
