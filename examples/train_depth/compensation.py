"""The paper's compensation, as a training loop uses it (Yang et al., IJCAI 2024, Sec. 3.1 and
appendix "Training detail").

1. Only the depth network's input is compensated; the pose network, the ICN and the
   photometric loss see the clean frames.
2. Reflections are re-rendered from the depth network's own prediction on the clean frame,
   detached (no gradient), with the intrinsics of the training size and a 1.65 m camera height
   to make the up-to-scale depth metric.
3. Both stages' probabilities follow ``ramp_probability``: 0 before the start step (paper:
   20,000 of 40,000; the trainer's default: half of ``--steps``), then 0.5.
4. Keys are ``(epoch, dataset index)``, so a sample's night does not depend on the workers,
   the batch or the device; on CUDA the whole batch is compensated on the GPU.
"""

from __future__ import annotations

import torch
from daynight_aug import ramp_probability

from losses import disp_to_depth


class DepthInputCompensation:
    """Wraps a ``daynight_aug.DayToNight`` (or anything with its call signature and
    ``bpg_probability`` / ``ing_probability`` attributes) for the depth network's input."""

    def __init__(self, pipeline, start_step: int = 20_000, ramp_steps: int = 0, final: float = 0.5,
                 camera_height: float = 1.65, min_depth: float = 0.1, max_depth: float = 100.0):
        self.pipeline, self.start_step, self.ramp_steps, self.final = pipeline, start_step, ramp_steps, final
        self.camera_height, self.min_depth, self.max_depth = camera_height, min_depth, max_depth

    def set_step(self, step: int) -> float:
        """Set both stage probabilities for training ``step``; returns the probability."""
        p = ramp_probability(step, self.start_step, self.ramp_steps, self.final)
        self.pipeline.bpg_probability = self.pipeline.ing_probability = p
        return p

    @property
    def active(self) -> bool:
        return self.pipeline.bpg_probability > 0 or self.pipeline.ing_probability > 0

    @torch.no_grad()
    def __call__(self, image: torch.Tensor, keys: torch.Tensor, intrinsics: torch.Tensor, depth_net) -> torch.Tensor:
        """The depth network's input for clean frames ``image`` ``(B, 3, H, W)``.

        ``keys``: ``(B, 2)`` ``(epoch, index)``; ``intrinsics``: ``(B, 3, 3)`` at the image's size.
        The depth for the reflections is the network's prediction on ``image`` in eval mode
        (batch-norm statistics untouched), detached.
        """
        if not self.active:
            return image
        was_training = depth_net.training
        depth_net.eval()
        depth = disp_to_depth(depth_net(image)[0], self.min_depth, self.max_depth)
        depth_net.train(was_training)
        return self.pipeline(image, key=keys, depth=depth.detach(), intrinsics=intrinsics, camera_height=self.camera_height)
