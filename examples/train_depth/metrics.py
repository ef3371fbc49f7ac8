"""The 7 depth metrics of Eigen et al. (2014) as the paper's Table 1 reports them."""

from __future__ import annotations

import numpy as np

METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
HEADERS = ("AbsRel", "SqRel", "RMSE", "RMSE log", "d<1.25", "d<1.25^2", "d<1.25^3")


def depth_metrics(gt, pred, min_depth: float = 1e-3, max_depth: float = 80.0, crop=None,
                  median_scaling: bool = True) -> dict[str, float]:
    """Errors of one predicted depth map against ground truth (both metres, same shape).

    Pixels count where ``min_depth < gt < max_depth`` and inside ``crop = (top, bottom, left,
    right)`` (pixel bounds, bottom/right exclusive). With ``median_scaling`` the prediction is
    multiplied by ``median(gt) / median(pred)`` over those pixels (monocular depth is up to
    scale); it is then clipped to ``[min_depth, max_depth]``. Returns the keys of
    :data:`METRICS`, plus ``scale`` (the ratio used, 1 without median scaling).
    """
    gt, pred = np.asarray(gt, dtype=np.float64), np.asarray(pred, dtype=np.float64)
    if gt.shape != pred.shape:
        raise ValueError(f"pred: expected the shape of gt {gt.shape}, got {pred.shape}")
    mask = (gt > min_depth) & (gt < max_depth)
    if crop is not None:
        top, bottom, left, right = crop
        window = np.zeros_like(mask)
        window[..., top:bottom, left:right] = True
        mask &= window
    if not mask.any():
        raise ValueError(f"gt: expected pixels in ({min_depth}, {max_depth}) m inside the crop, got none")
    g, p = gt[mask], pred[mask]
    scale = float(np.median(g) / np.median(p)) if median_scaling else 1.0
    p = np.clip(p * scale, min_depth, max_depth)
    ratio = np.maximum(g / p, p / g)
    return {
        "abs_rel": float(np.mean(np.abs(g - p) / g)),
        "sq_rel": float(np.mean((g - p) ** 2 / g)),
        "rmse": float(np.sqrt(np.mean((g - p) ** 2))),
        "rmse_log": float(np.sqrt(np.mean((np.log(g) - np.log(p)) ** 2))),
        "a1": float(np.mean(ratio < 1.25)),
        "a2": float(np.mean(ratio < 1.25**2)),
        "a3": float(np.mean(ratio < 1.25**3)),
        "scale": scale,
    }


def mean_metrics(per_image: list[dict]) -> dict[str, float]:
    """Mean of each metric over images (how Monodepth2, ADDS and RNW average)."""
    return {k: float(np.mean([m[k] for m in per_image])) for k in (*METRICS, "scale")}


def table_rows(name: str, metrics: dict, max_depth: float) -> str:
    """Header and one row in the layout of the paper's Table 1."""
    head = f"{'Method':<24} {'Max depth':>9} " + " ".join(f"{h:>9}" for h in HEADERS)
    row = f"{name:<24} {max_depth:>9g} " + " ".join(f"{metrics[k]:>9.3f}" for k in METRICS)
    return head + "\n" + row
