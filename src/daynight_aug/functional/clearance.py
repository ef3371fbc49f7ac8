"""Light placement that spares labelled objects (boxes or masks): where the light sources of
:class:`~daynight_aug.transforms.BrightnessPeak` may go, and how many fit.

Units and conventions: light centres ``light_xy`` are fractions of (width, height) of the frame
in [0, 1) (``BrightnessPeakParams``); pixel ``(x, y)`` spans ``[x, x + 1) x [y, y + 1)``, x right,
y down; boxes are ``x0, y0, x1, y1`` (xyxy) in those continuous pixel coordinates; distances and
radii are in pixels. Every function is pure: the output depends on its inputs only.

The rule (:func:`spare_objects`), per image:

1. The *core* of a light is the disc of radius ``r = CORE_RADIUS * s_F * max(H, W)`` pixels about
   its centre: ``ss`` scales the light source to a square of side ``s_F max(H, W)`` (paper
   Sec. 3.3), and :data:`CORE_RADIUS` is the saturated core's radius as a fraction of that side.
2. A pixel is *allowed* where the Euclidean distance transform of the object-free mask (distance
   from its centre to the nearest object pixel's centre, ``cv2.distanceTransform``, exact L2) is
   at least ``r + sqrt(2)``. Any point of an allowed pixel is then at least ``r`` from every
   point of every object pixel (each pixel's points lie within ``sqrt(2) / 2`` of its centre):
   **a light centred in an allowed pixel puts none of its core on an object.** The light's glow
   beyond ``r`` may still fall on objects.
3. A light whose centre is in an allowed pixel stays where it is. Any other goes to an allowed
   pixel chosen by counter-based uniforms (``daynight_aug._rng.counter_uniform``) keyed by the
   bits of its own drawn ``(x, y)``: a pure function of the record and the mask, the same in any
   batch. Since the drawn centre is uniform on the frame, the result is uniform on the allowed
   pixels. It lands at an offset in [0.05, 0.95] of a pixel from the allowed pixel's corner,
   so float32 fractions put it back in that pixel: applying the rule again changes nothing.
4. The paper's count ``N_F`` is kept while the allowed area holds that many cores side by side
   (``N_F a <= allowed pixels``, ``a = max(pi r^2, 1)`` pixels a core); otherwise only the
   first ``floor(allowed / a)`` lights are kept (none where no pixel is allowed), the rest
   turned off in ``light_mask``.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import torch

from .._rng import counter_uniform

# Radius of a light source's saturated core as a fraction of its square's side: the procedural
# bank saturates at most a fraction 3e-3 of a light source's pixels (core_fraction drawn in
# [3e-4, 3e-3], optics.light_source.render_light_source), a disc of radius sqrt(3e-3 / pi) of the side.
CORE_RADIUS = math.sqrt(3e-3 / math.pi)
# A point of a pixel is within sqrt(2) / 2 of its centre; two pixels' points, within sqrt(2).
PIXEL_MARGIN = math.sqrt(2.0)
# Where in its pixel a moved light lands: away from the pixel's edges by this fraction.
EDGE_OFFSET = 0.05


def spare_lights(params, avoid, size):
    """``params`` (a ``BrightnessPeakParams``) with its lights sparing the objects of ``avoid``
    in frames of ``size = (H, W)``: ``light_xy`` and ``light_mask`` from :func:`spare_objects`,
    ``light_intensity`` zeroed where a light was turned off (as on padded slots)."""
    objects = object_mask(avoid, params.batch_size, size)
    xy, lit = spare_objects(params.light_xy, params.light_mask, params.scale, objects)
    return dataclasses.replace(params, light_xy=xy, light_mask=lit, light_intensity=params.light_intensity * lit.to(params.light_intensity.device))


def object_mask(avoid, batch: int, size) -> torch.Tensor:
    """The objects of ``avoid`` as a CPU bool mask ``(B, H, W)``, True on object pixels.

    ``avoid``: a bool mask ``(B, 1, H, W)`` (for one image also ``(1, H, W)`` or ``(H, W)``), or
    boxes: a list of ``B`` float tensors ``(N_b, 4)`` xyxy in pixels (one tensor for one image),
    each box covering every pixel it overlaps (boxes may reach outside the frame; ``N_b`` may be
    0). ``TypeError``/``ValueError`` naming ``avoid`` otherwise.
    """
    h, w = size
    if isinstance(avoid, torch.Tensor) and avoid.dtype == torch.bool:
        return _mask_batch(avoid, batch, size)
    if isinstance(avoid, torch.Tensor) and avoid.ndim == 2 and avoid.shape[1] == 4 and batch == 1:
        avoid = [avoid]  # one image's boxes
    if not isinstance(avoid, (list, tuple)) or not all(isinstance(boxes, torch.Tensor) for boxes in avoid):
        raise TypeError(
            "avoid: expected a bool mask (B, 1, H, W) or a list of B (N, 4) xyxy box tensors in pixels, "
            f"got {_describe(avoid)}"
        )
    if len(avoid) != batch:
        raise ValueError(f"avoid: expected boxes for each of the {batch} images (a list of {batch} (N, 4) tensors), got {len(avoid)}")
    objects = torch.zeros(batch, h, w, dtype=torch.bool)
    for b, boxes in enumerate(avoid):
        for x0, y0, x1, y1 in _checked_boxes(boxes, f"avoid[{b}]").tolist():
            objects[b, _pixel(y0, h) : _pixel(y1, h, end=True), _pixel(x0, w) : _pixel(x1, w, end=True)] = True
    return objects


def _mask_batch(mask: torch.Tensor, batch: int, size) -> torch.Tensor:
    """A bool mask of any accepted shape as CPU ``(B, H, W)``."""
    given = tuple(mask.shape)
    accepted = [(batch, 1, *size)] + ([(1, *size), tuple(size)] if batch == 1 else [])
    if given not in accepted:
        raise ValueError(f"avoid: expected a bool mask of shape {' or '.join(map(str, accepted))} matching the image, got {given}")
    return mask.reshape(batch, *size).cpu()


def _checked_boxes(boxes: torch.Tensor, name: str) -> torch.Tensor:
    """Finite float ``(N, 4)`` xyxy boxes with ``x0 <= x1`` and ``y0 <= y1``, as float64."""
    if not boxes.is_floating_point() or boxes.ndim != 2 or boxes.shape[1] != 4:
        raise ValueError(f"{name}: expected a floating-point (N, 4) tensor of xyxy boxes in pixels, got {boxes.dtype} of shape {tuple(boxes.shape)}")
    boxes = boxes.detach().cpu().double()
    bad = ~torch.isfinite(boxes).all(1) | (boxes[:, 2] < boxes[:, 0]) | (boxes[:, 3] < boxes[:, 1])
    if bool(bad.any()):
        row = int(torch.nonzero(bad)[0])
        raise ValueError(f"{name}: expected finite xyxy boxes with x0 <= x1 and y0 <= y1, got {boxes[row].tolist()} in row {row}")
    return boxes


def _pixel(coordinate: float, size: int, end: bool = False) -> int:
    """The first pixel a box edge at ``coordinate`` covers (``end``: one past the last), in
    ``[0, size]``: pixel ``i`` spans ``[i, i + 1)``, so an edge inside a pixel covers it."""
    index = math.ceil(coordinate) if end else math.floor(coordinate)
    return min(max(index, 0), size)


def _describe(value) -> str:
    if isinstance(value, torch.Tensor):
        return f"a {value.dtype} tensor of shape {tuple(value.shape)}"
    return type(value).__name__


def core_radius(scale: torch.Tensor, size) -> torch.Tensor:
    """Core radius in pixels ``(B,)`` float64 of lights of drawn scale ``s_F`` ``(B,)`` in a frame
    of ``size = (H, W)``: ``CORE_RADIUS * s_F * max(H, W)``."""
    return CORE_RADIUS * scale.detach().cpu().double() * max(size)


def allowed_pixels(objects: np.ndarray, radius: float) -> np.ndarray:
    """Where a light of core ``radius`` px may be centred, bool ``(H, W)``: pixels whose centre is
    at least ``radius + sqrt(2)`` from every object pixel's centre (module docstring)."""
    if not objects.any():
        return np.ones(objects.shape, dtype=bool)
    free = np.ascontiguousarray(~objects, dtype=np.uint8)
    distance = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return distance >= radius + PIXEL_MARGIN


def spare_objects(light_xy: torch.Tensor, light_mask: torch.Tensor, scale: torch.Tensor, objects: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Light centres moved off the objects and the lights that fit (module docstring's rule).

    Parameters
    ----------
    light_xy : (B, N, 2) float32 light centres, fractions of (width, height).
    light_mask : (B, N) bool, which slots hold a light.
    scale : (B,) the lights' drawn size ``s_F`` (fraction of the long side).
    objects : (B, H, W) bool, True on object pixels (:func:`object_mask`).

    Returns
    -------
    ``(light_xy, light_mask)`` on the devices they came from: float32 ``(B, N, 2)`` with every
    kept light in an allowed pixel, and bool ``(B, N)`` with the lights that do not fit turned
    off. Samples without objects are returned as they were.
    """
    h, w = objects.shape[-2:]
    xy, mask = light_xy.detach().cpu().float().clone(), light_mask.detach().cpu().clone()
    radii = core_radius(scale, (h, w)).tolist()
    for b in range(xy.shape[0]):
        allowed = allowed_pixels(objects[b].numpy(), radii[b])
        if allowed.all():
            continue
        slots = torch.nonzero(mask[b]).flatten()
        fit = min(len(slots), int(allowed.sum() / max(math.pi * radii[b] ** 2, 1.0)))  # cores side by side
        mask[b, slots[fit:]] = False
        kept = slots[:fit]
        if fit:
            xy[b, kept] = _into_allowed(xy[b, kept], allowed)
    return xy.to(light_xy.device), mask.to(light_mask.device)


def _into_allowed(xy: torch.Tensor, allowed: np.ndarray) -> torch.Tensor:
    """Centres ``xy`` (M, 2) float32 fractions with each one outside the ``allowed`` pixels
    (H, W) moved into one of them, chosen by counter uniforms keyed by its own bits."""
    h, w = allowed.shape
    pixel = (xy * torch.tensor([w, h], dtype=torch.float32)).floor().long()  # as BrightnessPeak places them
    x, y = pixel.unbind(1)
    inside = (x >= 0) & (x < w) & (y >= 0) & (y < h)
    ok = inside.clone()
    ok[inside] = torch.from_numpy(allowed[y[inside].numpy(), x[inside].numpy()])
    if bool(ok.all()):
        return xy
    bits = xy[~ok].contiguous().view(torch.int32).long() & 0xFFFFFFFF  # the float32 bits of x and y
    u = counter_uniform((bits[:, 0] << 32) | bits[:, 1], 3).double()  # int64 wraps: the same 64 bits
    free = np.flatnonzero(allowed)
    index = torch.from_numpy(free[np.minimum((u[:, 0].numpy() * len(free)).astype(np.int64), len(free) - 1)])
    offset = EDGE_OFFSET + (1 - 2 * EDGE_OFFSET) * u[:, 1:]
    moved = torch.stack([(index % w + offset[:, 0]) / w, (index // w + offset[:, 1]) / h], 1)
    out = xy.clone()
    out[~ok] = moved.float()
    return out
