"""Figure of a checkpoint's depth on the Middlebury motorcycle: the photo, its stereo ground
truth and the prediction, as inverse depth on one colour scale (near is bright).

    python examples/train_depth/figure.py --checkpoint DIR/last.pt --out docs/images/stereo_depth.png
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

import data as datasets  # noqa: E402
from evaluate import predict  # noqa: E402
from networks import DepthNet  # noqa: E402


def inverse_depth_colours(depth: np.ndarray, near: float, far: float) -> np.ndarray:
    """``(H, W)`` metres -> ``(H, W, 3)`` uint8 BGR; invalid depth (<= 0) is black."""
    valid = depth > 0
    inverse = np.where(valid, 1.0 / np.clip(depth, near, far), 0.0)
    scaled = (inverse - 1.0 / far) / (1.0 / near - 1.0 / far)
    colours = cv2.applyColorMap(np.clip(scaled * 255, 0, 255).astype(np.uint8), cv2.COLORMAP_MAGMA)
    return colours * valid[..., None]


def main(argv=None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", required=True, help="last.pt of train.py --data stereo")
    parser.add_argument("--out", type=Path, default=Path("stereo_depth.png"))
    args = parser.parse_args(argv)
    state = torch.load(args.checkpoint, map_location="cpu", weights_only=True)
    opts = state["config"]["options"]
    net = DepthNet()
    net.load_state_dict(state["depth"])
    net.eval()
    pair = datasets.StereoPair(opts.get("height") or 128, opts.get("width") or 192)  # evaluate.py's stereo default
    gt = pair.depth[0].numpy()
    pred = predict(net, pair.images[0][None], gt.shape, opts["min_depth"], opts["max_depth"])[0].numpy()
    near, far = float(np.percentile(gt[gt > 0], 1)), float(np.percentile(gt[gt > 0], 99))
    photo = cv2.cvtColor((pair.images[0].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8), cv2.COLOR_RGB2BGR)
    photo = cv2.resize(photo, (gt.shape[1], gt.shape[0]), interpolation=cv2.INTER_LINEAR)
    sheet = np.concatenate([photo, inverse_depth_colours(gt, near, far), inverse_depth_colours(pred, near, far)], axis=1)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), sheet)
    print(f"wrote {args.out}: photo | ground truth | prediction ({near:.2f}-{far:.2f} m)")
    return args.out


if __name__ == "__main__":
    main()
