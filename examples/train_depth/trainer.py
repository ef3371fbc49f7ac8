"""The training loop: Monodepth2's self-supervision with the paper's compensation.

One step (``Trainer.process_batch``):

0. Monodepth2's augmentation (``augment``, ``--augment``): each sample flipped with its camera
   or not, and the networks' inputs colour-jittered or not, drawn from its key.
1. ``DepthInputCompensation`` turns the (jittered) target into the depth network's input (only
   from ``--compensation-start`` on; reflections from the detached depth of that frame).
2. The depth network predicts 4 disparities from that input.
3. The pose network (or the known stereo pose) sees the jittered target and sources, as in
   Monodepth2; the ICN sees them without jitter.
4. At each scale the disparity is upsampled to full size, the sources are warped into the
   target, the ICN's ``C * warped + B`` corrects their brightness, and the loss is the minimum
   reprojection error (auto-masked) against the clean target plus 1e-3 edge-aware smoothness.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import torch
import torch.nn.functional as F
from tqdm import tqdm

import augment
import data as datasets
import losses
from compensation import DepthInputCompensation
from networks import SCALES, DepthNet, IlluminationChangeNet, PoseNet
from options import Options


def build_dataset(opts) -> torch.utils.data.Dataset:
    """The training set named by ``opts.data``."""
    h, w = opts.resolved_size()
    if opts.data == "synthetic":
        return datasets.SyntheticSequence(opts.frames, h, w, seed=opts.seed)
    if opts.data == "stereo":
        return datasets.StereoPair(h, w)
    if opts.root is None:
        raise ValueError(f"root: --data {opts.data} needs --root PATH, got none")
    if opts.data == "kitti":
        if opts.split is None:
            raise ValueError("split: --data kitti needs --split FILE (e.g. Eigen–Zhou train_files.txt), got none")
        return datasets.kitti_raw(opts.root, opts.split, h, w)
    return datasets.folder_sequences(opts.root, h, w)


def build_pipeline(opts, lazy: bool = False):
    """``DayToNight.preset(opts.preset)`` with the procedural light-source bank: rendered now,
    with a progress bar, where missing from the cache (about 23 s for the default 32 items on
    one core, once); ``lazy``: rendered item by item on first use (a run that never compensates)."""
    from daynight_aug import DayToNight
    from daynight_aug.flares import ProceduralBank

    return DayToNight.preset(opts.preset, seed=opts.seed, bank=ProceduralBank(lazy=lazy, progress=opts.progress))


# Options a resumed run must share with its checkpoint: they fix the data, its order, the keys
# and the networks (the learning rates come back with the optimizer state).
RUN_OPTIONS = ("data", "root", "split", "frames", "seed", "weights", "icn", "augment", "compensation", "preset")


def load_checkpoint(opts) -> dict:
    """The ``last.pt`` named by ``opts.resume``, checked against ``opts`` (``ValueError`` naming
    the options that differ, or what the checkpoint lacks)."""
    state = torch.load(opts.resume, map_location="cpu", weights_only=True)
    missing = [k for k in ("optimizer", "scheduler", "epoch", "epoch_batches") if k not in state]
    if missing:
        raise ValueError(f"resume: {opts.resume} holds no {', '.join(missing)} (saved by an older trainer); start a new run")
    saved = Options(**state["config"]["options"])
    def run(o: Options) -> dict:
        return {k: getattr(o, k) for k in RUN_OPTIONS} | {"size": o.resolved_size(), "batch_size": o.resolved_batch_size()}

    theirs, ours = run(saved), run(opts)
    differ = [k for k in theirs if theirs[k] != ours[k]]
    if differ:
        listed = ", ".join(f"{k} (checkpoint {theirs[k]!r}, got {ours[k]!r})" for k in differ)
        raise ValueError(f"resume: this run's options differ from the checkpoint's: {listed}; give the checkpoint's")
    if state["step"] >= opts.steps:
        raise ValueError(f"steps: expected more than the checkpoint's {state['step']} steps to resume, got --steps {opts.steps}")
    return state


class Trainer:
    """Networks, optimiser, data and logging of one run (``opts``: :class:`options.Options`).

    ``dataset`` and ``pipeline`` replace the ones ``opts`` names (tests pass tiny ones). With
    ``opts.resume``, the networks, the optimizer and scheduler states and the position (step,
    epoch, batch within it) come from that checkpoint, and so does the compensation's start
    step unless ``--compensation-start`` is given: the run continues as if never stopped.
    """

    def __init__(self, opts, dataset=None, pipeline=None):
        self.opts = opts
        resumed = None if opts.resume is None else load_checkpoint(opts)
        if resumed is not None and opts.compensation_start is None:
            self.compensation_start = resumed["config"]["compensation_start"]
        else:
            self.compensation_start = opts.resolved_compensation_start()
        torch.manual_seed(opts.seed)
        self.device = torch.device("cuda" if torch.cuda.is_available() and not opts.cpu else "cpu")
        self.dataset = build_dataset(opts) if dataset is None else dataset
        self.stereo = "pose" in self.dataset[0]
        self.depth = DepthNet(opts.weights).to(self.device)
        self.pose = None if self.stereo else PoseNet(opts.weights).to(self.device)
        self.icn = IlluminationChangeNet().to(self.device) if opts.icn and not self.stereo else None
        encoder_lr = opts.lr_pretrained if opts.weights else opts.lr
        rest = [p for name, p in self.depth.named_parameters() if not name.startswith("encoder.")]
        for net in (self.pose, self.icn):
            rest += [] if net is None else list(net.parameters())
        self.optimizer = torch.optim.AdamW([
            {"params": self.depth.encoder.parameters(), "lr": encoder_lr},
            {"params": rest, "lr": opts.lr},
        ])
        self.scheduler = torch.optim.lr_scheduler.ExponentialLR(self.optimizer, opts.lr_decay)
        if opts.compensation:
            pipeline = build_pipeline(opts, lazy=self.compensation_start >= opts.steps) if pipeline is None else pipeline
            self.compensation = DepthInputCompensation(
                pipeline, self.compensation_start, opts.compensation_ramp, camera_height=opts.camera_height,
                min_depth=opts.min_depth, max_depth=opts.max_depth,
            )
        else:
            self.compensation = None
        # the position: steps done, the epoch and the batches of it done, seconds trained
        self.step, self.epoch, self.epoch_batches, self.elapsed_s = 0, 0, 0, 0.0
        if resumed is not None:
            self.restore(resumed)

    def restore(self, state: dict) -> None:
        """Networks, optimizer, scheduler and position from a checkpoint of :meth:`save`."""
        for name in ("depth", "pose", "icn"):
            if getattr(self, name) is not None:
                getattr(self, name).load_state_dict(state[name])
        self.optimizer.load_state_dict(state["optimizer"])
        self.scheduler.load_state_dict(state["scheduler"])
        self.step, self.epoch, self.epoch_batches, self.elapsed_s = state["step"], state["epoch"], state["epoch_batches"], state["elapsed_s"]

    def loader(self, epoch: int, skip: int = 0) -> torch.utils.data.DataLoader:
        """The batches of ``epoch`` from batch ``skip`` on. The order is a permutation drawn
        from a generator seeded with ``(seed, epoch)``, so a resumed run gets the batches the
        stopped one would have had."""
        batch_size = self.opts.resolved_batch_size()
        g = torch.Generator().manual_seed(self.opts.seed * 1_000_003 + epoch)
        order = torch.randperm(len(self.dataset), generator=g).tolist()
        return torch.utils.data.DataLoader(
            self.dataset, batch_size=batch_size, sampler=order[skip * batch_size:],
            num_workers=self.opts.num_workers, drop_last=len(self.dataset) > batch_size,
        )

    def networks(self) -> list:
        return [n for n in (self.depth, self.pose, self.icn) if n is not None]

    def process_batch(self, batch: dict, epoch: int) -> tuple[torch.Tensor, dict]:
        """Loss of one batch and what went into it (``depth_input``, ``disp``, ``warped``)."""
        batch = {k: v.to(self.device) for k, v in batch.items()}
        if self.opts.augment:
            batch, target_in, sources_in = augment.augment_batch(batch, self.opts.seed, epoch)
        else:
            target_in, sources_in = batch["target"], batch["sources"]
        target, sources, k = batch["target"], batch["sources"], batch["K"]
        depth_input = target_in
        if self.compensation is not None:
            keys = torch.stack([torch.full_like(batch["index"], epoch), batch["index"]], 1)
            depth_input = self.compensation(target_in, keys, k, self.depth)
        disps = self.depth(depth_input)
        n_src = sources.shape[1]
        src = [sources[:, j] for j in range(n_src)]
        if self.stereo:
            poses, k_src = [batch["pose"][:, j] for j in range(n_src)], [batch["K_source"][:, j] for j in range(n_src)]
        else:
            poses, k_src = [self.pose(target_in, sources_in[:, j]) for j in range(n_src)], [k] * n_src
        brightness = [self.icn(target, s) for s in src] if self.icn is not None else None
        identity = losses.identity_errors(target, src) if self.opts.automask else None
        photometric = smooth = 0.0
        for s in SCALES:
            disp = F.interpolate(disps[s], size=target.shape[-2:], mode="bilinear", align_corners=False)
            depth = losses.disp_to_depth(disp, self.opts.min_depth, self.opts.max_depth)
            warped = [losses.warp(s_img, depth, p, k, ks) for s_img, p, ks in zip(src, poses, k_src)]
            if brightness is not None:
                warped = [c * w + b for w, (c, b) in zip(warped, brightness)]
            loss, _ = losses.min_reprojection(target, warped, identity)
            photometric = photometric + loss / len(SCALES)
            small = F.interpolate(target, size=disps[s].shape[-2:], mode="area")
            smooth = smooth + losses.smoothness(disps[s], small) / 2**s / len(SCALES)
        total = photometric + losses.SMOOTHNESS_WEIGHT * smooth
        return total, {"depth_input": depth_input, "disp": disps, "warped": warped,
                       "photometric": float(photometric.detach()), "smoothness": float(smooth.detach())}

    def train(self) -> dict:
        """Train up to step ``opts.steps``; writes ``OUT/log.jsonl`` (appended to when resuming),
        ``OUT/options.json`` and ``OUT/last.pt``; returns the last epoch's summary (``lr``: the
        learning rate its steps used, before the epoch's decay)."""
        out = Path(self.opts.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "options.json").write_text(json.dumps(self.config(), indent=2))
        per_epoch = len(self.loader(0))
        if per_epoch == 0:
            raise ValueError(f"dataset: expected at least one batch of {self.opts.resolved_batch_size()} samples, got {len(self.dataset)} samples")
        log = (out / "log.jsonl").open("a" if self.opts.resume else "w", buffering=1)  # a line per step, kept if stopped
        bar = tqdm(total=self.opts.steps, initial=self.step, disable=not self.opts.progress, desc="train", unit="step")
        summary = {}
        start = time.perf_counter() - self.elapsed_s
        while self.step < self.opts.steps:
            epoch_losses, lr = [], self.optimizer.param_groups[1]["lr"]
            for batch in self.loader(self.epoch, skip=self.epoch_batches):
                if self.step >= self.opts.steps:
                    break
                p = self.compensation.set_step(self.step) if self.compensation is not None else 0.0
                loss, parts = self.process_batch(batch, self.epoch)
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
                record = {"step": self.step, "epoch": self.epoch, "loss": float(loss.detach()), "photometric": parts["photometric"],
                          "smoothness": parts["smoothness"], "compensation_p": p, "lr": lr,
                          "time_s": round(time.perf_counter() - start, 3)}
                log.write(json.dumps(record) + "\n")
                epoch_losses.append(record["loss"])
                self.step += 1
                self.epoch_batches += 1
                bar.update(1)
                bar.set_postfix(loss=f"{record['loss']:.4f}", epoch=self.epoch)
            summary = {"epoch": self.epoch, "steps": self.step, "mean_loss": sum(epoch_losses) / max(len(epoch_losses), 1),
                       "lr": lr, "elapsed_s": round(time.perf_counter() - start, 1)}
            bar.write(f"epoch {self.epoch:3d}  steps {self.step:6d}  loss {summary['mean_loss']:.4f}  "
                      f"lr {summary['lr']:.2e}  {summary['elapsed_s']:.1f} s")
            if self.epoch_batches == per_epoch:  # a whole epoch: decay; a stopped one resumes
                self.scheduler.step()
                self.epoch, self.epoch_batches = self.epoch + 1, 0
        bar.close()
        log.close()
        self.elapsed_s = time.perf_counter() - start
        self.save(out / "last.pt")
        return summary

    def config(self) -> dict:
        """Options and, when compensating, the pipeline's configuration (JSON)."""
        config = {"options": dataclasses.asdict(self.opts), "compensation_start": self.compensation_start, "device": str(self.device)}
        pipeline = None if self.compensation is None else self.compensation.pipeline
        if hasattr(pipeline, "to_dict"):
            try:
                config["pipeline"] = pipeline.to_dict()
            except TypeError:  # an in-memory light-source bank has no description
                config["pipeline"] = {"seed": pipeline.seed, "repr": repr(pipeline)}
        return config

    def save(self, path) -> None:
        """Networks, optimizer and scheduler states and the position: what ``--resume`` reads."""
        state = {"step": self.step, "epoch": self.epoch, "epoch_batches": self.epoch_batches, "elapsed_s": self.elapsed_s,
                 "config": self.config(), "depth": self.depth.state_dict(),
                 "optimizer": self.optimizer.state_dict(), "scheduler": self.scheduler.state_dict()}
        for name in ("pose", "icn"):
            if getattr(self, name) is not None:
                state[name] = getattr(self, name).state_dict()
        torch.save(state, path)
