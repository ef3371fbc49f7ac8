"""Evaluate a checkpoint: the 7 metrics, printed as a row of the paper's Table 1.

    python examples/train_depth/evaluate.py --checkpoint DIR/last.pt --data synthetic --out DIR/eval.json
    python examples/train_depth/evaluate.py --checkpoint DIR/last.pt --eval robotcar-night --root PATH
    python examples/train_depth/evaluate.py --checkpoint DIR/last.pt --eval nuscenes-night --root PATH
    python examples/train_depth/evaluate.py --checkpoint DIR/last.pt --data stereo   # metric, no median scaling
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

import data as datasets  # noqa: E402
from losses import disp_to_depth  # noqa: E402
from metrics import depth_metrics, mean_metrics, table_rows  # noqa: E402
from networks import DepthNet  # noqa: E402

SYNTHETIC_TEST_FIRST_FRAME = 400  # a stretch of the road the training frames never reach


@torch.no_grad()
def predict(net: DepthNet, image: torch.Tensor, size, min_depth: float, max_depth: float) -> torch.Tensor:
    """Depth ``(B, H, W)`` at ``size = (H, W)``: the disparity is resized, then inverted."""
    disp = F.interpolate(net(image)[0], size=size, mode="bilinear", align_corners=False)
    return disp_to_depth(disp, min_depth, max_depth)[:, 0]


def test_set(name: str, root, height: int, width: int, seed: int = 0):
    """``(dataset, max_depth, median_scaling)`` for a test set name."""
    if name == "synthetic":
        ds = datasets.SyntheticSequence(12, height, width, seed=seed, first_frame=SYNTHETIC_TEST_FIRST_FRAME)
        return [{"image": s["target"], "depth": s["depth"]} for s in ds], 80.0, True
    if name == "stereo":
        pair = datasets.StereoPair(height, width)
        return [{"image": pair.images[0], "depth": pair.depth}], 80.0, False
    if root is None:
        raise ValueError(f"root: --eval {name} needs --root PATH, got none")
    loader = {"robotcar-night": datasets.robotcar_night, "nuscenes-night": datasets.nuscenes_night}[name]
    ds = loader(root, height=height, width=width)
    return ds, ds.max_depth, True


def evaluate(net: DepthNet, samples, max_depth: float, median_scaling: bool, min_depth: float = 0.1,
             net_max_depth: float = 100.0, device="cpu") -> dict:
    """Mean metrics over ``samples`` (dicts with ``image`` and ground-truth ``depth``)."""
    net.eval()
    per_image = []
    for s in samples:
        gt = s["depth"][0]
        pred = predict(net, s["image"][None].to(device), gt.shape, min_depth, net_max_depth)[0].cpu()
        per_image.append(depth_metrics(gt.numpy(), pred.numpy(), 1e-3, max_depth, median_scaling=median_scaling))
    return mean_metrics(per_image)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", help="last.pt of train.py; omitted: an untrained network")
    parser.add_argument("--data", choices=("synthetic", "stereo"), help="evaluate on a built-in test set")
    parser.add_argument("--eval", choices=("robotcar-night", "nuscenes-night"), help="evaluate on a night test set")
    parser.add_argument("--root", help="root of the night test set")
    parser.add_argument("--out", help="write the metrics here as JSON")
    parser.add_argument("--no-median-scaling", action="store_true", help="metric depth (stereo training)")
    args = parser.parse_args(argv)
    name = args.eval or args.data or "synthetic"
    torch.manual_seed(0)
    net, opts = DepthNet(), {}
    if args.checkpoint:
        state = torch.load(args.checkpoint, map_location="cpu", weights_only=True)
        net.load_state_dict(state["depth"])
        opts = state["config"]["options"]
    default = {"synthetic": (32, 96), "stereo": (128, 192)}.get(name, (256, 768))
    height, width = opts.get("height") or default[0], opts.get("width") or default[1]
    device = "cuda" if torch.cuda.is_available() else "cpu"
    samples, max_depth, median = test_set(name, args.root, height, width, opts.get("seed", 0))
    median = median and not args.no_median_scaling
    result = evaluate(net.to(device), samples, max_depth, median, opts.get("min_depth", 0.1), opts.get("max_depth", 100.0), device)
    result.update(test_set=name, max_depth=max_depth, median_scaling=median, checkpoint=args.checkpoint)
    print(table_rows(Path(args.checkpoint).parent.name if args.checkpoint else "untrained", result, max_depth))
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
