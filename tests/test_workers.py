"""Every public transform in real DataLoader workers: pickling for spawn and forkserver (the
default start methods on macOS and Windows), and adapter nights that differ per worker."""

import itertools
import multiprocessing
import os
import pickle

import pytest
import torch

os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")  # no network check on import

from daynight_aug import BrightnessPeak, DayToNight, ImagingNoise  # noqa: E402
from synthetic import blob_bank  # noqa: E402
from worker_datasets import AlbumentationsNight, EveryTransform, KeyedNight, KeyedNoise, SameImage  # noqa: E402

A = pytest.importorskip("albumentations")
pytest.importorskip("torchvision")
from daynight_aug.integrations import albumentations as albumentations_adapter  # noqa: E402
from daynight_aug.integrations import torchvision as torchvision_adapter  # noqa: E402


def small_bpg():
    return BrightnessPeak(blob_bank(size=16), light_resolution=16)


def small_pipeline(seed=0):
    return DayToNight(small_bpg(), ImagingNoise(), 1.0, 1.0, seed=seed)


def every_transform():
    return EveryTransform(
        small_pipeline(),
        small_bpg(),
        ImagingNoise(),
        A.Compose([albumentations_adapter.DayToNight(small_pipeline())], seed=1),
        torchvision_adapter.DayToNight(small_pipeline()),
    )


def load(dataset, **loader_kwargs):
    return list(torch.utils.data.DataLoader(dataset, batch_size=None, **loader_kwargs))


def test_pickling_keeps_the_generator_stream():
    """A pickled pipeline and adapter continue the random stream where the original stood."""
    pipeline = small_pipeline()
    pipeline.sample_params(1)  # advance the stream
    copy = pickle.loads(pickle.dumps(pipeline))
    assert torch.equal(copy.sample_params(3).bpg.scale, pipeline.sample_params(3).bpg.scale)
    transform = torchvision_adapter.DayToNight(small_pipeline(), generator=torch.Generator().manual_seed(5))
    day = torch.rand(3, 8, 8)
    transform(day)
    again = pickle.loads(pickle.dumps(transform))
    assert torch.equal(again(day), transform(day))


def start_method(name):
    """The multiprocessing context; the forkserver imports the heavy modules once, and its workers
    fork from it (they still unpickle the dataset, which is what used to fail)."""
    context = multiprocessing.get_context(name)
    if name == "forkserver":
        context.set_forkserver_preload(["worker_datasets", *(m.__name__ for m in (albumentations_adapter, torchvision_adapter))])
    return context


def test_noise_kernel_gives_the_same_nights_under_fork_and_spawn():
    """The fused CPU kernel (compiled in this process before the fork, loaded from numba's cache
    or compiled again after a spawn) replays every record exactly in workers."""
    dataset = KeyedNoise(ImagingNoise(row=True, quantize=True))
    in_process = load(dataset)
    for context in ("fork", "spawn"):
        in_workers = load(dataset, num_workers=2, multiprocessing_context=context)
        assert all(torch.equal(a, b) for a, b in zip(in_workers, in_process)), context


def test_every_kernel_gives_the_same_nights_under_fork_and_spawn():
    """DayToNight with reflections from depth (all the CPU kernels) replays every key exactly in
    fork and spawn workers."""
    from daynight_aug.functional import cpu

    dataset = KeyedNight(DayToNight(small_bpg(), ImagingNoise(), 1.0, 1.0, seed=3))
    in_process = load(dataset)
    assert cpu.enabled()  # no kernel failed over to the torch path
    assert not any(torch.equal(in_process[0], other) for other in in_process[1:])
    for context in ("fork", "spawn"):
        in_workers = load(dataset, num_workers=2, multiprocessing_context=context)
        assert all(torch.equal(a, b) for a, b in zip(in_workers, in_process)), context


@pytest.mark.parametrize("context", ["spawn", "forkserver"])
def test_every_public_transform_runs_in_spawned_workers(context):
    """Used to crash: 'unable to resize file' while a worker unpickled a torch.Generator."""
    dataset = every_transform()
    in_workers = load(dataset, num_workers=2, multiprocessing_context=start_method(context))
    in_process = load(every_transform())
    assert len(in_workers) == len(dataset)
    for got, want in zip(in_workers, in_process):
        for name in ("pipeline", "bpg", "ing"):  # keyed: the same wherever it runs
            assert torch.equal(got[name], want[name]), name
        for name in ("albumentations", "torchvision"):
            assert got[name].shape == want[name].shape and torch.isfinite(got[name]).all(), name


def nights_per_worker(night, seed):
    torch.manual_seed(seed)  # the DataLoader's base seed, hence get_worker_info().seed
    return load(SameImage(night), num_workers=2)


@pytest.mark.parametrize("adapter", ["albumentations", "torchvision"])
def test_adapter_nights_differ_per_worker_and_repeat_for_a_fixed_seed(adapter):
    """Albumentations 2.0.8 copies its generator into each worker (and the torchvision adapter its
    seed stream): 4 of 8 nights used to repeat with 2 workers. The worker seed is now mixed in."""
    if adapter == "albumentations":
        night = AlbumentationsNight(A.Compose([albumentations_adapter.DayToNight(small_pipeline())], seed=137))
    else:
        night = torchvision_adapter.DayToNight(small_pipeline())
    first = nights_per_worker(night, seed=0)
    assert len(first) == 8
    assert not any(torch.equal(a, b) for a, b in itertools.combinations(first, 2))
    assert all(torch.equal(a, b) for a, b in zip(nights_per_worker(night, seed=0), first))
    assert not any(torch.equal(a, b) for a, b in zip(nights_per_worker(night, seed=1), first))
    torch.manual_seed(0)
    loader = torch.utils.data.DataLoader(SameImage(night), batch_size=None, num_workers=2)
    epochs = [list(loader), list(loader)]
    assert all(torch.equal(a, b) for a, b in zip(epochs[0], first))
    assert not any(torch.equal(a, b) for a, b in zip(epochs[1], first))  # the next epoch differs
