"""Geometry and losses of self-supervised depth (Monodepth2's, via kornia).

Images are ``(B, 3, H, W)`` sRGB floats in [0, 1]; depth ``(B, 1, H, W)`` in the units of the
translation of the poses (metres in stereo mode, up to scale in monocular mode); intrinsics
``(B, 3, 3)`` in pixels of the image they go with, pixel centres at integer coordinates.
"""

from __future__ import annotations

import kornia
import torch

SSIM_WEIGHT = 0.85  # alpha of the photometric error (Monodepth2)
SMOOTHNESS_WEIGHT = 1e-3
IDENTITY_OFFSET = 1e-5  # ties between a warp and the unwarped source go to the warp


def disp_to_depth(disp: torch.Tensor, min_depth: float = 0.1, max_depth: float = 100.0) -> torch.Tensor:
    """Depth from a sigmoid disparity: ``1 / depth`` spans ``[1 / max_depth, 1 / min_depth]``."""
    lo, hi = 1.0 / max_depth, 1.0 / min_depth
    return 1.0 / (lo + (hi - lo) * disp)


def warp(source: torch.Tensor, depth: torch.Tensor, source_T_target: torch.Tensor,
         k_target: torch.Tensor, k_source: torch.Tensor | None = None) -> torch.Tensor:
    """The source image seen from the target camera, given the target's depth.

    Target pixels are back-projected with ``k_target`` and ``depth``, moved by the ``(B, 4, 4)``
    ``source_T_target`` and projected with ``k_source`` (default: the same camera), then the
    source is sampled bilinearly; outside it, its border pixels repeat (monodepth2's
    ``padding_mode="border"``: a pixel that left the frame is compared with its edge, not black).
    """
    k_source = k_target if k_source is None else k_source
    points = kornia.geometry.depth.depth_to_3d_v2(depth[:, 0], k_target)  # (B, H, W, 3)
    points = kornia.geometry.transform_points(source_T_target[:, None], points)
    pixels = kornia.geometry.camera.project_points(points, k_source[:, None, None])
    h, w = depth.shape[-2:]
    grid = kornia.geometry.conversions.normalize_pixel_coordinates(pixels, h, w)
    return torch.nn.functional.grid_sample(source, grid, mode="bilinear", padding_mode="border", align_corners=True)


def photometric_error(pred: torch.Tensor, target: torch.Tensor, alpha: float = SSIM_WEIGHT) -> torch.Tensor:
    """Per-pixel ``alpha (1 - SSIM) / 2 + (1 - alpha) |pred - target|``, channel mean, ``(B, 1, H, W)``."""
    ssim = kornia.losses.ssim_loss(pred, target, window_size=3, reduction="none").mean(1, keepdim=True)
    l1 = (pred - target).abs().mean(1, keepdim=True)
    return alpha * ssim + (1 - alpha) * l1


@torch.no_grad()
def identity_errors(target: torch.Tensor, sources: list[torch.Tensor]) -> torch.Tensor:
    """``(B, S, H, W)`` errors of the unwarped sources, for the auto-mask (no gradient: data only)."""
    return torch.cat([photometric_error(s, target) + IDENTITY_OFFSET for s in sources], 1)


def min_reprojection(target: torch.Tensor, warped: list[torch.Tensor], identity: torch.Tensor | None = None
                     ) -> tuple[torch.Tensor, torch.Tensor]:
    """Monodepth2's per-pixel minimum reprojection error over the source frames, with auto-mask.

    ``identity``: :func:`identity_errors` of the sources (auto-mask on), or None (off).
    Returns the mean loss and the ``(B, 1, H, W)`` mask of pixels where a warp beat every
    unwarped source (auto-mask: static pixels, e.g. a car moving with the camera, are left out).
    """
    errors = [photometric_error(w, target) for w in warped] + ([] if identity is None else [identity])
    best, which = torch.cat(errors, 1).min(1, keepdim=True)
    mask = which < len(warped)
    return best.mean(), mask


def smoothness(disp: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """Edge-aware smoothness of the mean-normalised disparity (kornia's, image-gradient weighted)."""
    norm = disp / disp.mean((2, 3), keepdim=True).clamp(min=1e-7)
    return kornia.losses.inverse_depth_smoothness_loss(norm, image)
