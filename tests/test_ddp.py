"""Multi-GPU (DDP) training: with keys ``(epoch, global index)``, every sample gets the same night
whatever the number of ranks.

Real ``torch.distributed`` process groups (gloo backend, CPU): 1 rank in this process, then 2
ranks in two spawned processes, over the same dataset with ``DistributedSampler``; each rank runs
the batched pipeline on its own batches, as a rank does on its GPU in training.
"""

import socket

import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from daynight_aug import BrightnessPeak, DayToNight, ImagingNoise
from synthetic import blob_bank

FRAMES = 7  # odd: with 2 ranks, DistributedSampler pads one rank with a repeated index
EPOCHS = 2


class Frames(torch.utils.data.Dataset):
    """Item ``i``: ``(i, a small (3, 12, 20) day image)``, the same in every process."""

    def __len__(self):
        return FRAMES

    def __getitem__(self, i):
        day = torch.rand(3, 12, 20, generator=torch.Generator().manual_seed(i)) * 0.6 + 0.2
        return i, day


def nights_of_this_rank() -> dict:
    """``{(epoch, global index): night}`` of the samples this rank's sampler hands it."""
    pipeline = DayToNight(BrightnessPeak(blob_bank(size=16), light_resolution=16), ImagingNoise(), 1.0, 1.0, seed=7)
    sampler = torch.utils.data.distributed.DistributedSampler(Frames(), shuffle=True, seed=0)  # rank, world: the group's
    loader = torch.utils.data.DataLoader(Frames(), batch_size=2, sampler=sampler)
    nights = {}
    for epoch in range(EPOCHS):
        sampler.set_epoch(epoch)
        for index, day in loader:
            keys = torch.stack([torch.full_like(index, epoch), index], dim=1)  # the global index, not the rank's
            for i, night in zip(index.tolist(), pipeline(day, key=keys)):
                assert (epoch, i) not in nights or torch.equal(nights[(epoch, i)], night)  # a padded repeat
                nights[(epoch, i)] = night
    return nights


def run_rank(rank: int, world: int, port: int, out: str) -> None:
    """One rank: join the group at 127.0.0.1:``port``, render, gather every rank's nights on rank 0,
    which saves them to ``out``."""
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=world)
    try:
        gathered = [None] * world
        dist.all_gather_object(gathered, nights_of_this_rank())
        if rank == 0:
            torch.save({key: night for part in gathered for key, night in part.items()}, out)
    finally:
        dist.destroy_process_group()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_one_rank_and_two_ranks_give_the_same_night_for_every_global_index(tmp_path):
    threads = torch.get_num_threads()
    run_rank(0, 1, free_port(), str(tmp_path / "one.pt"))
    torch.set_num_threads(threads)
    mp.spawn(run_rank, args=(2, free_port(), str(tmp_path / "two.pt")), nprocs=2, join=True)
    one, two = torch.load(tmp_path / "one.pt"), torch.load(tmp_path / "two.pt")

    assert set(one) == set(two) == {(epoch, i) for epoch in range(EPOCHS) for i in range(FRAMES)}
    for key in one:
        assert torch.equal(one[key], two[key]), f"sample (epoch, index) = {key} differs between 1 and 2 ranks"
    assert not any(torch.equal(one[(0, i)], one[(1, i)]) for i in range(FRAMES))  # a new night each epoch
