"""Albumentations 2.x adapter: :class:`DayToNight`, an ``ImageOnlyTransform``.

>>> import albumentations as A
>>> from daynight_aug.integrations.albumentations import DayToNight
>>> transform = A.Compose(
...     [A.HorizontalFlip(), DayToNight(intrinsics=K)],      # K: 3x3, pixels of the input
...     additional_targets={"depth": "mask"},                # depth follows geometric transforms
...     seed=137,                                            # reproducible nights
... )
>>> night = transform(image=image, depth=depth)["image"]    # image: HWC uint8 or float32

What it does per call: draws one 62-bit seed from Albumentations' random generator
(``self.random_generator``, which ``A.Compose(..., seed=S)`` seeds), samples a
:class:`~daynight_aug.DayToNightParams` record from a ``torch.Generator`` seeded with it, and
applies the wrapped :class:`daynight_aug.DayToNight` with that record. The record (as
``DayToNightParams.to_dict()``) is the transform's params, so ``ReplayCompose`` logs it and
replays the identical image.

Depth and intrinsics
--------------------
The depth map is read from the data dict under ``depth_key`` (default ``"depth"``), shape
``(H, W)`` or ``(H, W, 1)`` (``(N, H, W)`` with ``images=``), metres, or up to scale when
``camera_height`` is given (paper: the scale comes from the ground plane). Declare it as a mask
(``additional_targets={"depth": "mask"}``) so geometric transforms move it with the image (masks
are resampled with nearest-neighbour interpolation, right for depth). Intrinsics: a ``(3, 3)``
matrix under ``intrinsics_key`` (default ``"intrinsics"``) in the data dict wins over the
constructor's ``intrinsics``. Albumentations does not update intrinsics through crops and
resizes: give the matrix of the image as it reaches this transform (or place this transform
before the geometric ones). Depth without intrinsics is an error (``ValueError`` from
BrightnessPeak). Depth and intrinsics are read at apply time, not stored in the params, so
replay records stay small and ``ReplayCompose.replay`` uses the depth passed to it.

Serialization
-------------
``A.to_dict`` / ``A.from_dict`` (and ``A.save`` / ``A.load``) store the wrapped pipeline as its
``DayToNight.to_dict()`` (light-source bank by its description). A pipeline whose bank cannot be
described (an in-memory :class:`~daynight_aug.flares.TensorBank`) is stored as the pipeline object
itself: ``from_dict`` and ``ReplayCompose`` still work in the same process, but the dict is not
JSON (``A.save`` fails); use a ``ProceduralBank`` or ``Flare7KBank`` to save to files.
"""

from __future__ import annotations

import os

from . import missing

# Albumentations checks online for a newer release when imported; this library never uses the
# network at run time, so skip the check unless the user asked for it.
os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")

try:
    import albumentations
    from albumentations.core.transforms_interface import ImageOnlyTransform
except ImportError as error:
    raise missing("albumentations", "albumentations>=2.0", "albumentations") from error

import numpy as np
import torch

from .. import pipeline as _pipeline

if not hasattr(ImageOnlyTransform, "get_params_dependent_on_data") or str(getattr(albumentations, "__version__", "2")).split(".")[0] in ("0", "1"):
    raise missing("albumentations", f"albumentations>=2.0 (found {albumentations.__version__})", "-U albumentations")

__all__ = ["DayToNight"]

_SEED_BOUND = 2**62
_PIPELINE_ARGS = ("bpg", "ing", "bpg_probability", "ing_probability", "seed")


class DayToNight(ImageOnlyTransform):
    """Albumentations wrapper of :class:`daynight_aug.DayToNight` (BPG then ING, paper defaults).

    Parameters
    ----------
    pipeline : daynight_aug.DayToNight or dict, optional
        The pipeline to run, or its ``to_dict()``. None: ``daynight_aug.DayToNight(**pipeline_kwargs)``
        (with no kwargs, the paper's: each stage with probability 0.5, the procedural
        light-source bank, rendered and cached on first use).
    p : float
        Albumentations' probability of applying the transform at all (default 1: the stages
        have their own probabilities).
    intrinsics : array-like (3, 3), optional
        Camera matrix in pixels of the image this transform receives (see the module docstring).
    camera_height : float or None
        Camera height in metres used to make up-to-scale depth metric (KITTI: 1.65); None for
        depth already in metres.
    flat_ground : bool
        Without depth, assume a level ground plane ``camera_height`` below the camera (KITTI-like
        intrinsics unless given) so images without depth still get road reflections.
    depth_key, intrinsics_key : str
        Data-dict keys read for the depth map and a per-sample camera matrix.
    **pipeline_kwargs
        ``bpg``, ``ing``, ``bpg_probability``, ``ing_probability``, ``seed`` of
        :class:`daynight_aug.DayToNight`, when ``pipeline`` is None. (The pipeline's own ``seed``
        does not matter here: draws come from Albumentations' generator.)

    Targets: ``image`` ``(H, W, 3)`` and ``images`` ``(N, H, W, 3)``, ``uint8`` or ``float32``
    (float in [0, 1]); the output has the input's dtype and shape (``uint8`` rounded). Each image
    of ``images`` gets its own night.
    """

    def __init__(
        self,
        pipeline=None,
        p: float = 1.0,
        intrinsics=None,
        camera_height: float | None = 1.65,
        flat_ground: bool = False,
        depth_key: str = "depth",
        intrinsics_key: str = "intrinsics",
        **pipeline_kwargs,
    ):
        # ReplayCompose rebuilds a recorded transform from its dict, which carries the instance id.
        pipeline_kwargs.pop("id", None)
        super().__init__(p=p)
        unknown = sorted(set(pipeline_kwargs) - set(_PIPELINE_ARGS))
        if unknown:
            raise TypeError(f"DayToNight: unexpected keyword argument(s) {unknown}; pipeline kwargs are {list(_PIPELINE_ARGS)}")
        self.pipeline = _pipeline.DayToNight.from_any(pipeline, **pipeline_kwargs)
        self.intrinsics = None if intrinsics is None else _matrix(intrinsics, "intrinsics")
        self.camera_height = None if camera_height is None else float(camera_height)
        self.flat_ground = bool(flat_ground)
        self.depth_key = str(depth_key)
        self.intrinsics_key = str(intrinsics_key)

    @property
    def targets(self):
        return {"image": self.apply, "images": self.apply_to_images}

    # -- parameters ------------------------------------------------------------------------------

    def get_params(self) -> dict:
        """A torch seed from Albumentations' generator (seeded by ``A.Compose(..., seed=S)``)."""
        return {"daynight_seed": int(self.random_generator.integers(0, _SEED_BOUND))}

    def get_params_dependent_on_data(self, params: dict, data: dict) -> dict:
        """The pipeline's record for this call's images, as ``DayToNightParams.to_dict()``."""
        batch = 1 if "image" in data else len(data["images"])
        generator = torch.Generator().manual_seed(params["daynight_seed"])
        return {"daynight_params": self.pipeline.sample_params(batch, generator).to_dict()}

    def apply_with_params(self, params: dict, *args, **kwargs) -> dict:
        # Depth and intrinsics are routed from the data at apply time (also when replaying),
        # never stored in the params record.
        aux = {"daynight_depth": kwargs.get(self.depth_key), "daynight_intrinsics": kwargs.get(self.intrinsics_key)}
        return super().apply_with_params({**params, **aux}, *args, **kwargs)

    # -- application -----------------------------------------------------------------------------

    def apply(self, img: np.ndarray, daynight_params=None, daynight_depth=None, daynight_intrinsics=None, **params) -> np.ndarray:
        return self._run(img, daynight_params, daynight_depth, daynight_intrinsics, batched=False)

    def apply_to_images(self, images: np.ndarray, daynight_params=None, daynight_depth=None, daynight_intrinsics=None, **params) -> np.ndarray:
        return self._run(images, daynight_params, daynight_depth, daynight_intrinsics, batched=True)

    def _run(self, img, record, depth, intrinsics, batched: bool) -> np.ndarray:
        if record is None:
            raise ValueError("DayToNight: no 'daynight_params' in the params (was the transform called through get_params?)")
        image = _image_to_tensor(img, "images" if batched else "image", batched)
        h, w = image.shape[-2:]
        batch = image.shape[0] if batched else 1
        aux = {
            "depth": None if depth is None else _depth_to_tensor(depth, batch, (h, w), self.depth_key),
            "intrinsics": self.intrinsics if intrinsics is None else _matrix(intrinsics, self.intrinsics_key),
            "camera_height": self.camera_height,
            "flat_ground": self.flat_ground,
        }
        out = self.pipeline.apply(image, _pipeline.DayToNightParams.from_dict(record), **aux)
        return _tensor_to_image(out, img.dtype)

    # -- serialization ---------------------------------------------------------------------------

    def get_transform_init_args_names(self) -> tuple[str, ...]:
        return ("pipeline", "intrinsics", "camera_height", "flat_ground", "depth_key", "intrinsics_key")

    def get_transform_init_args(self) -> dict:
        try:
            pipeline = self.pipeline.to_dict()
        except TypeError:  # an in-memory bank has no description: keep the object (same process only)
            pipeline = self.pipeline
        return {
            "pipeline": pipeline,
            "intrinsics": None if self.intrinsics is None else self.intrinsics.tolist(),
            "camera_height": self.camera_height,
            "flat_ground": self.flat_ground,
            "depth_key": self.depth_key,
            "intrinsics_key": self.intrinsics_key,
        }

    def __repr__(self) -> str:
        return (
            f"DayToNight(p={self.p}, pipeline={self.pipeline!r}, camera_height={self.camera_height}, "
            f"flat_ground={self.flat_ground}, depth_key={self.depth_key!r}, intrinsics_key={self.intrinsics_key!r})"
        )


# -- conversions (numpy HWC at this boundary only) ---------------------------------------------------


def _image_to_tensor(img, name: str, batched: bool) -> torch.Tensor:
    """HWC (NHWC) uint8 or float numpy -> float32 (3, H, W) ((N, 3, H, W)) tensor in [0, 1]."""
    if not isinstance(img, np.ndarray):
        raise TypeError(f"{name}: expected a numpy array, got {type(img).__name__}")
    ndim = 4 if batched else 3
    if img.ndim != ndim or img.shape[-1] != 3:
        expected = "(N, H, W, 3)" if batched else "(H, W, 3)"
        raise ValueError(f"{name}: expected an RGB array of shape {expected}, got {img.shape}")
    if img.dtype == np.uint8:
        tensor = torch.from_numpy(np.ascontiguousarray(img)).float().div_(255.0)
    elif img.dtype in (np.float32, np.float64):
        tensor = torch.from_numpy(np.ascontiguousarray(img, dtype=np.float32))
    else:
        raise TypeError(f"{name}: expected dtype uint8 or float32 (values in [0, 1]), got {img.dtype}")
    return tensor.movedim(-1, -3)


def _tensor_to_image(tensor: torch.Tensor, dtype) -> np.ndarray:
    out = tensor.movedim(-3, -1)
    if dtype == np.uint8:
        return out.mul(255.0).round_().clamp_(0, 255).to(torch.uint8).contiguous().numpy()
    return out.contiguous().numpy().astype(dtype, copy=False)


def _depth_to_tensor(depth, batch: int, size, name: str) -> torch.Tensor:
    """(H, W), (H, W, 1) or (N, H, W[, 1]) depth -> float32 (B, 1, H, W)."""
    array = np.asarray(depth, dtype=np.float32)
    if array.ndim == 3 and array.shape[-1] == 1 and array.shape[:2] == tuple(size):
        array = array[..., 0]
    elif array.ndim == 4 and array.shape[-1] == 1:
        array = array[..., 0]
    if array.ndim == 2:
        array = array[None]
    if array.shape != (batch, *size):
        expected = f"({size[0]}, {size[1]}) or ({size[0]}, {size[1]}, 1)" if batch == 1 else f"({batch}, {size[0]}, {size[1]})"
        raise ValueError(f"{name}: expected a depth map of shape {expected} matching the image, got {np.shape(depth)}")
    return torch.from_numpy(np.ascontiguousarray(array))[:, None]


def _matrix(value, name: str) -> torch.Tensor:
    matrix = torch.as_tensor(np.asarray(value, dtype=np.float32))
    if matrix.shape != (3, 3):
        raise ValueError(f"{name}: expected a (3, 3) camera matrix in pixels, got shape {tuple(matrix.shape)}")
    return matrix
