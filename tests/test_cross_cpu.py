"""The same night on every CPU: records and images do not depend on the CPU's vector ISA.

A subprocess runs every preset (with and without depth) with torch's scalar kernels
(``ATEN_CPU_CAPABILITY=default``), numba compiling for a generic x86-64/AArch64 CPU
(``NUMBA_CPU_NAME=generic``: no AVX, no FMA) and OpenCV's AVX dispatch switched off
(``OPENCV_CPU_DISABLE``); its records and nights must equal this process's bit for bit. Before
format 5 the records differed in the last bit (torch's vectorised ``uniform_``/``exp``) and so did
the nights (also OpenCV's AVX2 ``sepFilter2D``).

The first run after a kernel changes compiles numba's kernels for the generic CPU (about a
minute on 2 cores); later runs load them from numba's cache and take a few seconds.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import torch

from daynight_aug import DayToNight
from daynight_aug.pipeline import PRESETS
from synthetic import blob_bank

TESTS = Path(__file__).resolve().parent
PORTABLE_CPU = {
    "ATEN_CPU_CAPABILITY": "default",
    "NUMBA_CPU_NAME": "generic",
    "OPENCV_CPU_DISABLE": "AVX,FP16,AVX2,AVX512_SKX",
}


def _scene():
    """A (2, 3, 24, 32) day batch with a level road's depth and a KITTI-like camera."""
    g = torch.Generator().manual_seed(0)
    image = torch.rand(2, 3, 24, 32, generator=g)
    rows = torch.arange(24, dtype=torch.float32)[:, None].expand(24, 32)
    depth = (40.0 / (rows - 9.5).clamp(min=0.5)).clamp(max=80.0)[None].expand(2, 1, 24, 32).contiguous()
    intrinsics = torch.tensor([[30.0, 0.0, 15.5], [0.0, 30.0, 9.5], [0.0, 0.0, 1.0]])
    return image, depth, intrinsics


def nights() -> dict[str, tuple[str, torch.Tensor]]:
    """``{case: (record JSON, night)}`` for every preset, without and with depth."""
    image, depth, intrinsics = _scene()
    keys = torch.tensor([[0, 0], [2, 5]])
    out = {}
    for preset in PRESETS:
        pipeline = DayToNight.preset(preset, seed=7, bank=blob_bank(size=32))
        for aux in ({}, {"depth": depth, "intrinsics": intrinsics}):
            night, params = pipeline(image, key=keys, return_params=True, **aux)
            out[f"{preset}/{'depth' if aux else 'nodepth'}"] = (json.dumps(params.to_dict(), sort_keys=True), night)
    return out


def _main(path: str) -> None:
    torch.save(nights(), path)


def test_every_preset_gives_the_same_records_and_nights_without_vector_isa(tmp_path):
    path = tmp_path / "portable.pt"
    env = {**os.environ, **PORTABLE_CPU, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    code = f"import torch, test_cross_cpu; assert torch.backends.cpu.get_cpu_capability() == 'DEFAULT'; test_cross_cpu._main({str(path)!r})"
    run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    portable, here = torch.load(path), nights()
    assert sorted(portable) == sorted(here) and len(here) == 2 * len(PRESETS)
    for case, (record, night) in here.items():
        assert portable[case][0] == record, f"{case}: the record differs without vector ISA"
        assert torch.equal(portable[case][1], night), f"{case}: the night differs without vector ISA"
