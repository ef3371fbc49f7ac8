"""The local engine: a run's images rendered in spawned processes of this machine, each holding
one :class:`~daynight_aug.render.worker.ImageRenderer`."""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

import torch

from .worker import ImageRenderer

__all__ = ["render_pool"]

_RENDERER: list = []  # this worker process's ImageRenderer


def render_pool(todo, args: tuple, workers: int, take) -> None:
    """Render ``todo`` (``(index, rel)`` pairs) in ``workers`` spawned processes, at most 4 images
    in flight per worker; ``args`` are :class:`ImageRenderer`'s, ``take(line)`` gets each result
    in this process as it completes."""
    import multiprocessing

    context = multiprocessing.get_context("spawn")  # fork is unsafe with torch's thread pools
    pending = iter(todo)
    with ProcessPoolExecutor(workers, mp_context=context, initializer=_worker_init, initargs=(args, os.getpid())) as pool:
        running = set()
        try:
            while True:
                while len(running) < 4 * workers:
                    item = next(pending, None)
                    if item is None:
                        break
                    running.add(pool.submit(_worker_render, *item))
                if not running:
                    break
                finished, running = wait(running, return_when=FIRST_COMPLETED)
                for future in finished:
                    take(future.result())
        except BaseException:
            for future in running:
                future.cancel()
            raise


def _worker_init(args: tuple, parent: int) -> None:
    torch.set_num_threads(1)
    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True).start()
    _RENDERER.append(ImageRenderer(*args))


def _exit_with_parent(parent: int) -> None:
    """A worker whose parent was killed (SIGKILL: no clean shutdown) exits instead of lingering."""
    while os.getppid() == parent:
        time.sleep(1.0)
    os._exit(1)


def _worker_render(index: int, rel: str) -> dict:
    return _RENDERER[0](index, rel)
