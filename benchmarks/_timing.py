"""Shared timing helpers for the benchmark scripts (not part of the library)."""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import time
import warnings

import cv2
import numpy as np
import torch
import torch.nn.functional as F


def set_threads(n: int) -> None:
    """Limit torch, OpenCV (Albumentations' backend) and BLAS to ``n`` threads."""
    torch.set_num_threads(n)
    cv2.setNumThreads(n)
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(n)
    except ImportError:
        pass


def interleaved(fns: dict, seconds: float = 1.0, rounds: int = 7) -> dict:
    """Median images/s of each ``fns[name]()`` (one image per call), the rows timed in turn.

    Every function is called once first (warm-up: caches, tables, JIT); then ``rounds`` rounds
    each time every row for ``seconds / rounds``, so a load change on a shared machine hits all
    rows alike, and the ratios between rows stay fair.
    """
    for fn in fns.values():
        fn()
    rates = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            calls, start = 0, time.perf_counter()
            while True:
                fn()
                calls += 1
                elapsed = time.perf_counter() - start
                if elapsed >= seconds / rounds:
                    break
            rates[name].append(calls / elapsed)
    return {name: statistics.median(r) for name, r in rates.items()}


# aten ops that read no data: views, allocations, and conversions that return their input
_NO_PASS = {
    "aten::alias", "aten::as_strided", "aten::detach", "aten::empty", "aten::empty_like", "aten::expand",
    "aten::lift_fresh", "aten::permute", "aten::reshape", "aten::resolve_conj", "aten::resolve_neg",
    "aten::select", "aten::slice", "aten::squeeze", "aten::t", "aten::transpose", "aten::unbind",
    "aten::unsqueeze", "aten::view", "aten::movedim", "aten::numpy_T",
}


def passes_per_call(fn, pixels: int) -> tuple[int, int]:
    """``(aten ops, passes)`` of one ``fn()`` call from ``torch.profiler``: the top-level aten ops,
    and those of them that read an input of at least ``pixels`` elements (a pass over a full
    image plane or more; views, allocations and ``to``/``contiguous`` calls that copy nothing are
    not passes). A numba kernel is not an aten op: it is not counted (one fused pass each)."""
    from torch.profiler import ProfilerActivity, profile

    fn()
    with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
        fn()
    events = [e for e in prof.events() if e.name.startswith("aten::")]
    ids = {id(e) for e in events}
    top = [e for e in events if e.cpu_parent is None or id(e.cpu_parent) not in ids or not e.cpu_parent.name.startswith("aten::")]

    def reads_data(e) -> bool:
        if e.name in _NO_PASS:
            return False
        if e.name in ("aten::to", "aten::contiguous", "aten::clone") and not e.cpu_children:
            return False  # returned its input
        return any(math.prod(shape) >= pixels for shape in e.input_shapes if shape)

    return len(top), sum(reads_data(e) for e in top)


def load_average() -> str:
    """The 1-minute load average and the core count (what else ran while timing)."""
    try:
        return f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"
    except OSError:
        return "load average unknown"


def vector_isa() -> str:
    """The vector instruction sets that decide which math libraries' code paths run: torch's ATen
    CPU capability and the ``/proc/cpuinfo`` flags avx512f, avx2, fma, neon/asimd present."""
    flags: set[str] = set()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith(("flags", "Features")):
                    flags.update(line.split(":", 1)[1].split())
    except OSError:
        pass
    present = [name for name in ("avx512f", "avx2", "fma", "neon", "asimd") if name in flags]
    return f"ATen CPU capability {torch.backends.cpu.get_cpu_capability()}, flags {' '.join(present) or 'none of avx512f/avx2/fma/neon'}"


def numba_target() -> str:
    """The CPU numba compiles the kernels for: ``NUMBA_CPU_NAME`` if set, else LLVM's name of the
    host (e.g. ``znver5``, ``skylake-avx512``: the microarchitecture, which the model name
    "AMD EPYC" of a virtual machine does not tell)."""
    try:
        import llvmlite.binding as llvm
        import numba
    except ImportError:
        return "no numba"
    return numba.config.CPU_NAME or llvm.get_host_cpu_name()


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, {vector_isa()}, numba target {numba_target()}, "
        f"torch {torch.__version__}, OpenCV {cv2.__version__}"
    )


def print_table(title: str, rows: list[tuple[str, float]], reference: dict[str, float]) -> None:
    """Rows of (name, images/s) with ratios against the named reference rows."""
    print(f"\n{title}")
    widths = [max(14, len(k) + 2) for k in reference]
    header = f"  {'transform':44s} {'img/s':>9s}" + "".join(f" {'x ' + k:>{n}s}" for k, n in zip(reference, widths))
    print(header)
    for name, rate in rows:
        ratios = "".join(f" {rate / ref:{n}.2f}" for ref, n in zip(reference.values(), widths))
        print(f"  {name:44s} {rate:9.1f}{ratios}")


def demo_inputs(height: int, width: int) -> tuple[torch.Tensor, np.ndarray]:
    """The demo photo resized to ``height x width``: a float32 (3, H, W) tensor and HWC uint8
    (Albumentations' float32 feed is :func:`float_feed` of the latter)."""
    from daynight_aug.io import default_photo

    tensor = F.interpolate(default_photo()[None], size=(height, width), mode="bilinear", align_corners=False)
    tensor = tensor[0].clamp(0, 1)
    return tensor, (tensor.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)


def float_feed(uint8: np.ndarray) -> np.ndarray:
    """The float32 HWC image in [0, 1] that Albumentations takes as its other feed (its
    transforms run different code on float32 than on uint8, at different speeds)."""
    return uint8.astype(np.float32) / np.float32(255.0)


def start(description: str, configure=None):
    """Parse ``--seconds`` (and what ``configure(parser)`` adds), import Albumentations without
    its online update check, print the machine; returns ``(args, albumentations)``."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--seconds", type=float, default=1.0, help="timed seconds per row")
    if configure is not None:
        configure(parser)
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")
    import albumentations

    print(f"machine: {machine()}, albumentations {albumentations.__version__}")
    return args, albumentations
