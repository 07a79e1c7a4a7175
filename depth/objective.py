"""The BDEdepth training objective for one batch (paper Fig. 2, eqs. 1–18).

``BDEdepthObjective(depth_net, pose_net, config)(batch, generator)`` returns the total loss and
every term for logging. Three views of each target frame go through the DepthNet in one
forward pass: the original ``I_t``, the Resizing-Cropping view ``I_t^rc`` and the
Splitting-Permuting view ``I_t^sp``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from depth import augment as A
from depth import losses as L
from depth.geometry import disp_to_depth, pose_vec_to_matrix, warp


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


def _to_full(disp: torch.Tensor, hw: tuple[int, int]) -> torch.Tensor:
    if disp.shape[-2:] == hw:
        return disp
    return F.interpolate(disp, size=hw, mode="bilinear", align_corners=False)


class BDEdepthObjective:
    """Computes eq. (18) for a batch from ``depth.data`` (``color``, ``color_aug``, ``K``,
    optional ``stereo_T``). Temporal sources are the frame ids -1 and +1 (PoseNet), the stereo
    partner is ``"s"`` (known baseline). Works with any DepthNet: a multi-scale one (the
    Monodepth2 U-Net) gets Monodepth2's per-scale loss on the original view."""

    def __init__(self, depth_net, pose_net, config: ObjectiveConfig = ObjectiveConfig()) -> None:
        self.depth_net, self.pose_net, self.cfg = depth_net, pose_net, config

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
            axis, trans = self.pose_net(first, second)
            out[f] = pose_vec_to_matrix(axis.float(), trans.float(), invert=f < 0)
        return out

    def _view_loss(self, disp, target, sources, poses, K, identity_sources, gen):
        """L_ss of one view: auto-masked min reprojection (eq. 3) + gamma * smoothness (eq. 5)."""
        _, depth = disp_to_depth(disp, self.cfg.min_depth, self.cfg.max_depth)
        warped = [warp(sources[f], depth, poses[f], K) for f in sources]
        pe = L.photometric_loss(
            target, warped, identity_sources if self.cfg.automask else None, generator=gen
        )
        return pe

    def __call__(self, batch: dict, generator: torch.Generator | None = None) -> dict:
        cfg = self.cfg
        color, aug, K = batch["color"], batch["color_aug"], batch["K"]
        target = color[0]
        b, _, h, w = target.shape
        source_ids = [f for f in color if f != 0]
        sources = {f: color[f] for f in source_ids}
        poses = self.poses(batch)
        id_sources = [color[f] for f in source_ids]

        views = [aug[0]]
        if cfg.resize_crop:
            rc = A.sample_resize_crop(b, (h, w), cfg.scale_range, generator=generator)
            views.append(A.apply_resize_crop(aug[0], rc))
        if cfg.split_permute:
            sp = A.sample_split_permute(b, (h, w), cfg.split_range, generator=generator)
            views.append(A.apply_split_permute(aug[0], sp))
        out = self.depth_net(torch.cat(views, 0))
        disps = {s: d.float() for s, d in out.items()}
        terms: dict[str, torch.Tensor] = {}

        # Original view; a multi-scale decoder averages its scales, each up-sampled (Monodepth2).
        ss_scales = []
        for s, d in disps.items():
            d0 = _to_full(d[:b], (h, w))
            pe = self._view_loss(d0, target, sources, poses, K, id_sources, generator)
            d_native = d[:b]
            img = (
                target
                if d_native.shape[-2:] == (h, w)
                else F.interpolate(
                    target, size=d_native.shape[-2:], mode="bilinear", align_corners=False
                )
            )
            sm = L.smoothness_loss(d_native, img) / (2**s)
            ss_scales.append(L.self_supervised_loss(pe.loss, sm, cfg.gamma))
            if s == 0:
                terms["pe"], terms["smooth"] = pe.loss.detach(), sm.detach()
                terms["automask_kept"] = pe.mask.float().mean().detach()
        ss = torch.stack(ss_scales).mean()
        disp = _to_full(disps[0][:b], (h, w))
        _, depth = disp_to_depth(disp, cfg.min_depth, cfg.max_depth)
        terms["ss"] = ss

        ss_rc = ss_sp = sd_rc = sd_sp = None
        k = 1
        if cfg.resize_crop:
            disp_rc = _to_full(disps[0][k * b : (k + 1) * b], (h, w))
            k += 1
            crop = lambda x: A.apply_resize_crop(x, rc)  # noqa: E731
            poses_rc = {f: A.rectify_pose(poses[f], K, rc, (h, w)) for f in source_ids}
            target_rc = crop(target)
            src_rc = {f: crop(sources[f]) for f in source_ids}
            pe = self._view_loss(
                disp_rc, target_rc, src_rc, poses_rc, K, [src_rc[f] for f in source_ids], generator
            )
            ss_rc = L.self_supervised_loss(
                pe.loss, L.smoothness_loss(disp_rc, target_rc), cfg.gamma
            )
            terms["ss_rc"] = ss_rc
            if cfg.distill:
                _, depth_rc = disp_to_depth(disp_rc, cfg.min_depth, cfg.max_depth)
                sd_rc = L.rc_distillation_loss(depth, depth_rc, rc, detach=cfg.detach)
                terms["sd_rc"] = sd_rc
        if cfg.split_permute:
            disp_sp_raw = _to_full(disps[0][k * b : (k + 1) * b], (h, w))
            disp_sp = A.restore_split_permute(disp_sp_raw, sp)
            # eqs. (10)-(11): the restored depth with the original I_t and I_s
            pe = self._view_loss(disp_sp, target, sources, poses, K, id_sources, generator)
            # smoothness in the permuted layout, whose image edges include the split seams
            sm = L.smoothness_loss(disp_sp_raw, A.apply_split_permute(target, sp))
            ss_sp = L.self_supervised_loss(pe.loss, sm, cfg.gamma)
            terms["ss_sp"] = ss_sp
            if cfg.distill:
                _, depth_sp = disp_to_depth(disp_sp, cfg.min_depth, cfg.max_depth)
                sd_sp = L.sp_distillation_loss(depth, depth_sp, detach=cfg.detach)
                terms["sd_sp"] = sd_sp
        terms["loss"] = L.total_loss(ss, ss_rc, ss_sp, sd_rc, sd_sp, cfg.lam)
        terms["disp"] = disp.detach()
        return terms
