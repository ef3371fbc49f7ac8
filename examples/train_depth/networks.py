"""The trainable part: DepthNet (ResNet-18 + disparity decoder), PoseNet and the ICN.

Monodepth2's architecture (Godard et al. 2019), written small. The paper (Yang et al., IJCAI 2024,
Sec. 3.1) uses MonoViT's Transformer-CNN DepthNet; swap it in by replacing :class:`DepthNet`, which
only has to map an image ``(B, 3, H, W)`` to ``len(SCALES)`` disparities in (0, 1).
"""

from __future__ import annotations

import kornia
import torch
import torch.nn.functional as F
import torchvision
from torch import nn

SCALES = (0, 1, 2, 3)  # output scale s has resolution (H / 2**s, W / 2**s)
_MEAN, _STD = 0.45, 0.225  # input normalisation of the encoders (ImageNet-like)


def resnet18_encoder(in_frames: int = 1, weights: str | None = None) -> torchvision.models.ResNet:
    """A torchvision ResNet-18 trunk for ``in_frames`` stacked RGB frames, never downloaded.

    ``weights``: path of a local torchvision ``resnet18`` state dict (e.g. ImageNet's
    ``resnet18-f37072fd.pth``). For several frames the first convolution's weights are repeated
    and divided by ``in_frames``, so stacked copies of one image give the pretrained response.
    """
    net = torchvision.models.resnet18(weights=None)
    if weights is not None:
        net.load_state_dict(torch.load(weights, map_location="cpu", weights_only=True))
    if in_frames > 1:
        old = net.conv1.weight.data
        net.conv1 = nn.Conv2d(3 * in_frames, 64, 7, 2, 3, bias=False)
        net.conv1.weight.data = old.repeat(1, in_frames, 1, 1) / in_frames
    net.fc = nn.Identity()
    return net


def encode(net: torchvision.models.ResNet, x: torch.Tensor) -> list[torch.Tensor]:
    """Features at strides 2, 4, 8, 16, 32 (64, 64, 128, 256, 512 channels)."""
    x = net.relu(net.bn1(net.conv1((x - _MEAN) / _STD)))
    feats = [x]
    x = net.layer1(net.maxpool(x))
    feats.append(x)
    for layer in (net.layer2, net.layer3, net.layer4):
        x = layer(x)
        feats.append(x)
    return feats


def conv_block(cin: int, cout: int) -> nn.Sequential:
    """3x3 edge-padded convolution + ELU (edge padding works down to 1x1 feature maps)."""
    return nn.Sequential(nn.Conv2d(cin, cout, 3, padding=1, padding_mode="replicate"), nn.ELU(inplace=True))


class DepthNet(nn.Module):
    """Image ``(B, 3, H, W)`` in [0, 1] -> disparities ``{s: (B, 1, H / 2**s, W / 2**s)}`` in (0, 1).

    ``H`` and ``W`` must be multiples of 32. The disparity is the network's sigmoid output; turn
    it into depth with :func:`losses.disp_to_depth`.
    """

    enc_channels = (64, 64, 128, 256, 512)
    dec_channels = (16, 32, 64, 128, 256)

    def __init__(self, weights: str | None = None):
        super().__init__()
        self.encoder = resnet18_encoder(1, weights)
        self.up = nn.ModuleList()
        self.fuse = nn.ModuleList()
        for i in range(4, -1, -1):
            cin = self.enc_channels[-1] if i == 4 else self.dec_channels[i + 1]
            skip = self.enc_channels[i - 1] if i > 0 else 0
            self.up.append(conv_block(cin, self.dec_channels[i]))
            self.fuse.append(conv_block(self.dec_channels[i] + skip, self.dec_channels[i]))
        self.heads = nn.ModuleDict(
            {str(s): nn.Conv2d(self.dec_channels[s], 1, 3, padding=1, padding_mode="replicate") for s in SCALES}
        )

    def forward(self, image: torch.Tensor) -> dict[int, torch.Tensor]:
        feats = encode(self.encoder, image)
        x = feats[-1]
        disps = {}
        for j, i in enumerate(range(4, -1, -1)):
            x = F.interpolate(self.up[j](x), scale_factor=2, mode="nearest")
            x = self.fuse[j](torch.cat([x, feats[i - 1]], 1) if i > 0 else x)
            if i in SCALES:
                disps[i] = torch.sigmoid(self.heads[str(i)](x))
        return disps


class PoseNet(nn.Module):
    """Two frames ``(target, source)`` -> the ``(B, 4, 4)`` transform ``source_T_target``
    (target-camera points to source-camera points), from an axis-angle and a translation."""

    def __init__(self, weights: str | None = None):
        super().__init__()
        self.encoder = resnet18_encoder(2, weights)
        self.head = nn.Sequential(
            nn.Conv2d(512, 256, 1), nn.ReLU(inplace=True),
            nn.Conv2d(256, 256, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(256, 6, 1),
        )

    def forward(self, target: torch.Tensor, source: torch.Tensor) -> torch.Tensor:
        out = 0.01 * self.head(encode(self.encoder, torch.cat([target, source], 1))[-1]).mean((2, 3))
        transform = torch.eye(4, dtype=out.dtype, device=out.device).repeat(out.shape[0], 1, 1)
        transform[:, :3, :3] = kornia.geometry.conversions.axis_angle_to_rotation_matrix(out[:, :3])
        transform[:, :3, 3] = out[:, 3:]
        return transform


class IlluminationChangeNet(nn.Module):
    """ICN (paper Sec. 3.1, after Vankadari et al. 2022): a per-pixel linear brightness change
    between two frames, ``source' = C * source + B``, predicted from ``(target, source)``.

    Returns ``(C, B)``, each ``(B, 1, H, W)``: ``C = exp(0.5 tanh(c))`` in [0.61, 1.65] and
    ``B = 0.2 tanh(b)``; the last layer starts at zero, so the ICN starts as the identity.
    Shallow and at a quarter of the resolution: illumination changes are smooth.
    """

    def __init__(self, width: int = 32):
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(6, width, 3, 2, 1), nn.ELU(inplace=True),
            nn.Conv2d(width, width, 3, 2, 1), nn.ELU(inplace=True),
            conv_block(width, width), conv_block(width, width),
        )
        self.out = nn.Conv2d(width, 2, 3, padding=1)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def forward(self, target: torch.Tensor, source: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.out(self.body(torch.cat([target, source], 1) - 0.5))
        x = F.interpolate(x, size=target.shape[-2:], mode="bilinear", align_corners=False)
        return torch.exp(0.5 * torch.tanh(x[:, :1])), 0.2 * torch.tanh(x[:, 1:])
