"""SHA-256 digests of what the public API produces on a fixed set of seeded cases.

A refactor that must change no output bit is checked by recording the digests before it and
comparing after it, on the same machine::

    python tests/output_digests.py record tests/data/output_digests.json
    python tests/output_digests.py check tests/data/output_digests.json

Each case hashes the night's bytes and its record (``to_dict()`` as canonical JSON), for every
preset, with and without depth, batched with keys and per sample, and for each stage alone. The
records and the float32 nights of the CPU path do not depend on the CPU's vector ISA (record
format 5, ``tests/test_cross_cpu.py``); the float64/float16 cases take torch's ops, whose
vectorised transcendentals may, so ``check`` says which machine recorded the digests.
"""

from __future__ import annotations

import hashlib
import json
import platform
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from synthetic import blob_bank  # noqa: E402

from daynight_aug import BrightnessPeak, DayToNight, ImagingNoise  # noqa: E402
from daynight_aug.pipeline import PRESETS  # noqa: E402


def _digest(tensor: torch.Tensor) -> str:
    return hashlib.sha256(tensor.detach().contiguous().cpu().numpy().tobytes()).hexdigest()[:24]


def _record_digest(params) -> str:
    text = json.dumps(params.to_dict(), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def _scene(height: int = 48, width: int = 64):
    """A small crop of the motorcycle photo with its real stereo depth and matching intrinsics."""
    from daynight_aug.io import default_depth, default_photo

    photo = default_photo()[:, 200:392, 300:556]  # (3, 192, 256)
    depth, k = default_depth()
    depth = depth[:, 200:392, 300:556]
    photo = torch.nn.functional.interpolate(photo[None], size=(height, width), mode="area")[0].clamp(0, 1)
    depth = torch.nn.functional.interpolate(depth[None], size=(height, width), mode="nearest")[0]
    sx, sy = width / 256, height / 192
    k = torch.tensor([[k[0, 0] * sx, 0, (k[0, 2] - 300 + 0.5) * sx - 0.5], [0, k[1, 1] * sy, (k[1, 2] - 200 + 0.5) * sy - 0.5], [0, 0, 1.0]])
    return photo, depth, k


def cases() -> dict[str, str]:
    """Every case's digests, by name."""
    torch.set_num_threads(1)
    photo, depth, k = _scene()
    batch = torch.stack([photo, photo.flip(-1), photo * 0.8])
    depths = torch.stack([depth, depth.flip(-1), depth])
    keys = torch.tensor([[0, 0], [0, 1], [3, 7]])
    # up-to-scale depth (the ground fit makes it metric, or falls back), metric depth (the
    # reflections are rendered) and the level ground of flat_ground
    scenes = {
        "nodepth": {},
        "depth": {"depth": depths, "intrinsics": k},
        "metric": {"depth": depths, "intrinsics": k, "camera_height": None},
        "flat": {"flat_ground": True, "intrinsics": k},
    }
    out = {}
    for preset in PRESETS:
        pipeline = DayToNight.preset(preset, seed=11, bank=blob_bank())
        for scene, aux in scenes.items():
            name = f"{preset}/{scene}"
            night, params = pipeline(batch, key=keys, return_params=True, **aux)
            out[f"{name}/keys/image"] = _digest(night)
            out[f"{name}/keys/record"] = _record_digest(params)
            out[f"{name}/replay"] = _digest(pipeline.apply(batch, params, **aux))
            one, one_params = pipeline(batch[1], key=(0, 1), return_params=True, **{k_: v[1] if k_ == "depth" else v for k_, v in aux.items()})
            out[f"{name}/single/image"] = _digest(one)
            out[f"{name}/single/record"] = _record_digest(one_params)
            gen = torch.Generator().manual_seed(5)
            night, params = pipeline(batch, generator=gen, return_params=True, **aux)
            out[f"{name}/generator/image"] = _digest(night)
            out[f"{name}/generator/record"] = _record_digest(params)
    stages = {
        "bpg/physical": BrightnessPeak(blob_bank()),
        "bpg/paper": BrightnessPeak(blob_bank(), lighting="paper"),
        "bpg/normals-paper": BrightnessPeak(blob_bank(), normals="paper"),
        "ing/gamma": ImagingNoise(),
        "ing/unprocess": ImagingNoise(isp="unprocess"),
        "ing/row-quantize": ImagingNoise(row=True, quantize=True),
    }
    for name, stage in stages.items():
        for scene, aux in scenes.items():
            if name.startswith("ing") and scene != "nodepth":
                continue
            gen = torch.Generator().manual_seed(9)
            night, params = stage(batch, generator=gen, return_params=True, **aux)
            tag = f"{name}/{scene}"
            out[f"{tag}/image"] = _digest(night)
            out[f"{tag}/record"] = _record_digest(params)
    for dtype in (torch.float64, torch.float16):
        gen = torch.Generator().manual_seed(3)
        night = DayToNight.preset("physical", seed=2, bank=blob_bank())(batch.to(dtype), key=keys, **scenes["metric"])
        out[f"dtype/{dtype}"] = _digest(night)
    return out


def main(argv: list[str]) -> int:
    if len(argv) != 3 or argv[1] not in ("record", "check"):
        print(__doc__)
        return 2
    path = Path(argv[2])
    machine = f"{platform.machine()} {platform.processor()} torch {torch.__version__} {torch.backends.cpu.get_cpu_capability()}"
    now = cases()
    if argv[1] == "record":
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"machine": machine, "digests": now}, indent=1, sort_keys=True) + "\n")
        print(f"recorded {len(now)} digests to {path} ({machine})")
        return 0
    saved = json.loads(path.read_text())
    if saved["machine"] != machine:
        print(f"warning: recorded on {saved['machine']!r}, checked on {machine!r}")
    before = saved["digests"]
    changed = sorted(name for name in before if now.get(name) != before[name])
    added = sorted(set(now) - set(before))
    for name in changed:
        print(f"changed: {name}")
    for name in added:
        print(f"new: {name}")
    print(f"{len(before) - len(changed)} of {len(before)} digests unchanged")
    return 1 if changed else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
