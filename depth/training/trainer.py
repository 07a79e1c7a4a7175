"""``Trainer``: one training run. Its setup goes in the order that makes a resumed run draw
the random numbers of the run it resumes; then the loop of epochs and steps, with their
checkpoints, validations and best-model selection."""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import time
from dataclasses import asdict
from pathlib import Path

import torch
import torch.distributed as dist

from depth.training.checkpoints import init_from_checkpoint, save_run_checkpoint, start_weights
from depth.training.config import TrainConfig, objective_config
from depth.training.health import CollapseWatch
from depth.training.run_folder import RUN_FILES, truncate_log
from depth.training.schedule import (
    EpochSampler,
    build_datasets,
    distill_scale,
    learning_rate,
    step_generator,
)
from depth.training.validation import batch_spread, scale_warning, selection_key, validate


class Trainer:
    """One training run: the processes and seeding, the data, the networks and optimiser
    (resumed from ``last.pth`` with ``resume``), then :meth:`run`'s epochs of steps with their
    checkpoints, validations and best-model selection. Built in that order, the random
    numbers each part draws are those of the run it resumes."""

    def __init__(self, cfg: TrainConfig, resume: bool) -> None:
        self.cfg, self.resume = cfg, resume
        self._processes()
        self._data()
        self._networks()
        self.step, self.best, self.last_val, self.trained_s = 0, math.inf, None, 0.0
        self.select = selection_key(cfg)
        if resume and self.last_path.exists():
            self._resume()
        self._parallel()
        self._logging()

    # -- setup

    def _processes(self) -> None:
        cfg = self.cfg
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        if self.world > 1 and not dist.is_initialized():
            dist.init_process_group("nccl" if cfg.device == "cuda" else "gloo")
        local = int(os.environ.get("LOCAL_RANK", 0))
        self.device = torch.device(f"cuda:{local}" if cfg.device == "cuda" else "cpu")
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)
        self.out = Path(cfg.out)
        self.last_path = self.out / "last.pth"
        if self.rank == 0 and self.resume:  # the folder is ours (locked): a kill's leftovers
            from simdepth.io import remove_stale_temporaries

            remove_stale_temporaries(self.out, RUN_FILES)

    def _data(self) -> None:
        from depth.data import steps_per_epoch
        from simdepth.io import atomic_write_json

        cfg, world = self.cfg, self.world
        self.train_ds, self.val_ds = build_datasets(cfg)
        # The loader drops the last partial batch: a split smaller than one step's batches
        # would train nothing (steps_per_epoch still says 1). Refused before the folder is.
        if len(self.train_ds) < cfg.batch_size * world:
            procs = f" x {world} processes = {cfg.batch_size * world}" if world > 1 else ""
            raise ValueError(
                f"--batch-size {cfg.batch_size}{procs} is larger than the training split "
                f"({len(self.train_ds)} samples in {cfg.train_split!r}): not even one step per "
                f"epoch; use --batch-size {max(1, len(self.train_ds) // world)} or less, or a "
                "larger split" + (" or fewer processes" if world > 1 else "")
            )
        if self.rank == 0:
            self.out.mkdir(parents=True, exist_ok=True)
            atomic_write_json(self.out / "config.json", asdict(cfg))
        self.scene = getattr(getattr(self.train_ds, "ds", None), "scene", "street")
        if cfg.preload:
            self.train_ds.preload(progress=cfg.progress and self.rank == 0)
        self.per_epoch = steps_per_epoch(len(self.train_ds), cfg.batch_size, world)
        self.total = cfg.max_steps or self.per_epoch * cfg.epochs
        self.epochs = math.ceil(self.total / self.per_epoch)

    def _networks(self) -> None:
        from depth.networks import PoseNet, build_depth_net

        cfg, device = self.cfg, self.device
        depth_net = build_depth_net(
            cfg.backbone, cfg.decoder, cfg.full_scale, cfg.pretrained or None
        ).to(device)
        # S trains on stereo pairs alone, whose pose is known: no PoseNet.
        pose_net = None if cfg.mode == "S" else PoseNet(cfg.pose_pretrained or None).to(device)
        start = start_weights(cfg)
        if start and not (self.resume and self.last_path.exists()):
            init_from_checkpoint(
                depth_net, pose_net, start[0], self.rank == 0, encoder_only=start[1]
            )
        depth_net.float32_decoder = cfg.precision == "bf16-encoder"
        if cfg.channels_last:
            depth_net = depth_net.to(memory_format=torch.channels_last)
            if pose_net is not None:
                pose_net = pose_net.to(memory_format=torch.channels_last)
        self.params = list(depth_net.parameters())
        if pose_net is not None:
            self.params += list(pose_net.parameters())
        self.depth_net, self.pose_net = depth_net, pose_net
        # The fused kernel does AdamW's update in one pass over each parameter (same update).
        self.optimizer = torch.optim.AdamW(
            self.params, lr=cfg.lr, weight_decay=cfg.weight_decay, fused=True
        )

    def _resume(self) -> None:
        from depth.checkpoint import load_checkpoint, load_released

        ck = load_checkpoint(self.last_path)
        if "optimizer" not in ck.extra:
            raise ValueError(
                f"{self.last_path} holds networks only (an inference file, such as best.pth), "
                "not the optimizer state --resume needs; resume from a run's own last.pth"
            )
        nets = [(self.depth_net.encoder, "encoder"), (self.depth_net.decoder, "depth")]
        if self.pose_net is not None:
            nets += [(self.pose_net.encoder, "pose_encoder"), (self.pose_net.decoder, "pose")]
        for module, key in nets:
            load_released(module, ck.states[key], key)
        self.optimizer.load_state_dict(ck.extra["optimizer"])
        self.step, self.best = int(ck.extra["step"]), float(ck.extra["best_abs_rel"])
        self.last_val = ck.extra.get("val") or None
        self.trained_s = float(ck.extra.get("train_seconds", 0.0))
        if self.rank == 0:
            print(f"resumed {self.last_path} at step {self.step}", file=sys.stderr)
            # Validations up to the checkpoint stay, later ones are run again; the best of
            # those kept counts (best.pth may have been written after the checkpoint).
            for row in truncate_log(self.out / "log.jsonl", self.step):
                self.best = min(self.best, float(row.get(self.select, math.inf)))
                if int(row.get("step", -1)) == self.step:
                    self.last_val = row

    def _parallel(self) -> None:
        from depth.objective import BDEdepthObjective

        cfg = self.cfg
        if self.world > 1:
            if cfg.sync_bn:
                convert = torch.nn.SyncBatchNorm.convert_sync_batchnorm
                self.depth_net = convert(self.depth_net)
                if self.pose_net is not None:
                    self.pose_net = convert(self.pose_net)
            ddp = torch.nn.parallel.DistributedDataParallel
            self.depth_net = ddp(self.depth_net)
            if self.pose_net is not None:
                self.pose_net = ddp(self.pose_net)
        self.objective = BDEdepthObjective(self.depth_net, self.pose_net, objective_config(cfg))
        self.autocast = torch.autocast(
            self.device.type, dtype=torch.bfloat16, enabled=cfg.precision != "fp32"
        )

    def _logging(self) -> None:
        from torch.utils.tensorboard import SummaryWriter
        from tqdm import tqdm

        cfg, rank = self.cfg, self.rank
        self.writer = (
            SummaryWriter(str(self.out / "tb"), purge_step=self.step) if rank == 0 else None
        )
        if self.writer is not None and self.step == 0:
            self.writer.add_text(
                "config", "\n".join(f"    {k}: {v}" for k, v in asdict(cfg).items())
            )
        # A time budget is what ends such a run: the bar then counts its seconds (with a true
        # ETA) and shows the step beside, instead of a step total that is only an upper bound.
        self.timed = cfg.time_budget_min > 0
        self.bar = tqdm(
            total=round(cfg.time_budget_min * 60) if self.timed else self.total,
            initial=round(self.trained_s) if self.timed else self.step,
            unit="s" if self.timed else "step",
            desc="train-depth (time budget)" if self.timed else "train-depth",
            dynamic_ncols=True,
            disable=not cfg.progress or rank != 0,
            bar_format=(
                "{l_bar}{bar}| {n:.0f}/{total_fmt} s [{elapsed}<{remaining}{postfix}]"
                if self.timed
                else None
            ),
        )
        self.t_data = self.t_step = 0.0
        self.out_of_time = False
        self.losses: list[float] = []
        self.collapse = CollapseWatch(verbose=rank == 0)

    # -- checkpoints and validation

    def elapsed(self) -> float:
        """Training seconds, those of the run it resumes included."""
        return time.perf_counter() - self.t_start

    def checkpoint(self, epoch: int) -> None:
        if self.rank == 0:
            save_run_checkpoint(
                self.last_path, self.cfg, self.depth_net, self.pose_net, self.optimizer,
                self.step, epoch, self.best, self.last_val, train_seconds=self.elapsed(),
            )  # fmt: skip

    def validate(self, epoch: int) -> None:
        """Validation against the exact depth, its log line, and the best checkpoint."""
        net = self.depth_net.module if hasattr(self.depth_net, "module") else self.depth_net
        val = validate(self.cfg, net, self.val_ds, self.device, self.scene)
        self.last_val = val | {"step": self.step, "epoch": epoch}
        self.last_val["train_seconds"] = round(self.elapsed(), 1)
        if self.writer is not None:
            for k in ("abs_rel", "rmse", "delta1", "abs_rel_median", "scale", "spread"):
                self.writer.add_scalar(f"val/{k}", self.last_val[k], self.step)
        with open(self.out / "log.jsonl", "a") as f:
            f.write(json.dumps(self.last_val) + "\n")
        if self.last_val[self.select] < self.best:
            self.best = self.last_val[self.select]
            save_run_checkpoint(
                self.out / "best.pth", self.cfg, self.depth_net, self.pose_net, self.optimizer,
                self.step, epoch, self.best, self.last_val, resume_state=False,
            )  # fmt: skip

    def validates_at(self, n: int) -> bool:
        """Whether the run validates after step ``n`` (an epoch's end, or --val-every)."""
        return n % self.per_epoch == 0 or (self.cfg.val_every > 0 and n % self.cfg.val_every == 0)

    def validated_at(self, n: int) -> bool:
        return (self.last_val or {}).get("step") == n

    # -- the loop

    def run(self) -> dict:
        from simdepth.io import StopSignals

        self.t_start = time.perf_counter() - self.trained_s  # a resumed run's time counts
        step, per_epoch = self.step, self.per_epoch
        # A kill (or a stop) between a checkpoint and the validation of its step: now.
        if self.val_ds is not None and self.rank == 0 and step > 0 and self.validates_at(step):
            if not self.validated_at(step):
                self.validate((step - 1) // per_epoch)
        self.depth_net.train()
        if self.pose_net is not None:
            self.pose_net.train()
        with StopSignals() as stop:  # Ctrl-C / SIGTERM: save at the end of the step
            for epoch in range(self.step // per_epoch, self.epochs):
                self._epoch(epoch, stop)
                # -- end of epoch: validation against the exact depth, best checkpoint
                ended = self.step >= self.total or self.out_of_time
                if (
                    self.val_ds is not None
                    and self.rank == 0
                    and (self.step % per_epoch == 0 or ended)
                    and not self.validated_at(self.step)
                ):
                    self.validate(epoch)
                if ended:
                    break
        return self._finish()

    def _loader(self, epoch: int):
        from depth.data import collate
        from simdepth.io import StopSignals

        cfg = self.cfg
        self.train_ds.set_epoch(epoch)
        skip = self.step - epoch * self.per_epoch
        sampler = EpochSampler(
            len(self.train_ds), cfg.seed, epoch, self.rank, self.world,
            self.per_epoch * cfg.batch_size, skip * cfg.batch_size,
        )  # fmt: skip
        return torch.utils.data.DataLoader(
            self.train_ds,
            batch_size=cfg.batch_size,
            sampler=sampler,
            num_workers=cfg.workers,
            collate_fn=collate,
            drop_last=True,
            persistent_workers=False,
            worker_init_fn=StopSignals.ignore_in_worker,
        )

    def _epoch(self, epoch: int, stop) -> None:
        """The steps of one epoch (from where a resumed run stopped), until its end, the step
        total or the time budget."""
        from simdepth.errors import Interrupted

        cfg = self.cfg
        t0 = time.perf_counter()
        for batch in self._loader(epoch):
            if self.step >= self.total:
                break
            if cfg.time_budget_min > 0 and self.elapsed() >= cfg.time_budget_min * 60.0:
                self.out_of_time = True
                break
            t1 = time.perf_counter()
            loss, terms, lr, grad_norm = self._step(batch)
            t2 = time.perf_counter()
            self.t_data, self.t_step = self.t_data + (t1 - t0), self.t_step + (t2 - t1)
            self._report(loss, terms, lr, grad_norm, t2 - t0)
            step = self.step
            if step % cfg.checkpoint_every == 0 or stop.signum is not None:
                self.checkpoint(epoch)
            # --val-every within the epoch (its end validates after the loop); a stop leaves
            # it to the resume, which runs it first.
            mid_epoch = step % self.per_epoch != 0 and step < self.total
            if self.val_ds is not None and self.rank == 0 and stop.signum is None:
                if mid_epoch and self.validates_at(step):
                    self.validate(epoch)
            if stop.signum is not None:
                name = signal.Signals(stop.signum).name
                raise Interrupted(
                    f"stopped by {name} after step {step}: saved {self.last_path}; run the same "
                    "command with --resume to continue",
                    stop.signum,
                )
            t0 = time.perf_counter()

    def _step(self, batch: dict):
        """One optimisation step on ``batch``: ``(loss, terms, lr, grad_norm)``."""
        cfg, step = self.cfg, self.step
        batch = {
            k: ({f: v.to(self.device) for f, v in b.items()} if isinstance(b, dict)
                else b.to(self.device))
            for k, b in batch.items()
        }  # fmt: skip
        lr = learning_rate(cfg, step, self.total, self.elapsed())
        for g in self.optimizer.param_groups:
            g["lr"] = lr
        with self.autocast:
            terms = self.objective(
                batch, step_generator(cfg, step, self.rank), distill_scale(cfg, step)
            )
        loss = terms["loss"]
        if not torch.isfinite(loss):
            if self.rank == 0:
                print(
                    f"\nloss is {loss.item()} at step {step}: stopping; the last good checkpoint "
                    f"{self.last_path} is kept (resume with a lower --lr or fp32)",
                    file=sys.stderr,
                )
            raise FloatingPointError(f"non-finite loss at step {step}")
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        # The norm is only worked out when it is clipped or logged (pre-clip in both).
        grad_norm = None
        if cfg.clip_grad > 0:
            grad_norm = torch.nn.utils.clip_grad_norm_(self.params, cfg.clip_grad)
        elif self._logging_now():
            grad_norm = torch.nn.utils.get_total_norm(
                [p.grad for p in self.params if p.grad is not None]
            )
        self.optimizer.step()
        self.step += 1
        self.collapse.check(terms["disp"], self.step)
        self.losses.append(float(loss.detach()))
        return loss, terms, lr, grad_norm

    def _logging_now(self, after: int = 0) -> bool:
        """Whether step ``self.step + 1 - after`` is one the log records."""
        return self.writer is not None and (self.step + 1 - after) % self.cfg.log_every == 0

    def _report(self, loss, terms: dict, lr: float, grad_norm, seconds: float) -> None:
        """The progress bar after a step, and the TensorBoard log on logging steps."""
        cfg, step, writer = self.cfg, self.step, self.writer
        if self.timed:
            self.bar.n = min(self.elapsed(), self.bar.total)
        else:
            self.bar.update(1)
        self.bar.set_postfix(
            step=step,
            loss=f"{loss.item():.4f}",
            samples_s=f"{cfg.batch_size * self.world / max(seconds, 1e-9):.1f}",
        )
        if not self._logging_now(after=1):
            return
        for k, v in terms.items():
            if v.dim() == 0:
                writer.add_scalar(f"loss/{k}", float(v.detach()), step)
        writer.add_scalar("lr", lr, step)
        writer.add_scalar("grad_norm", float(grad_norm), step)
        writer.add_scalar("train/spread", batch_spread(terms["disp"], cfg), step)
        fraction = self.t_data / max(self.t_data + self.t_step, 1e-9)
        writer.add_scalar("time/data_fraction", fraction, step)
        writer.add_image("disp", (terms["disp"][0] / terms["disp"][0].max()).cpu(), step)

    def _finish(self) -> dict:
        self.checkpoint(self.epochs - 1)
        self.bar.close()
        warning = scale_warning(self.cfg, self.last_val) if self.rank == 0 else None
        if warning:
            print(f"warning: {warning}", file=sys.stderr)
        if self.writer is not None:
            self.writer.close()
        if self.world > 1:
            dist.barrier()
        return {
            "step": self.step,
            "val": self.last_val,
            "best_abs_rel": self.best,
            "best_by": self.select,
            "losses": self.losses,
            "train_seconds": self.elapsed(),
            "data_fraction": self.t_data / max(self.t_data + self.t_step, 1e-9),
        }
