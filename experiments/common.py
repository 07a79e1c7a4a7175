"""What the experiment scripts share: train a row, evaluate it, and tabulate the reports.

Every step is a ``simdepth`` command run as a subprocess, so an experiment is exactly the
commands it prints; each is skipped when its output is already complete, and a killed
experiment continues where it stopped (``train-depth --resume``).
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

SIMDEPTH = [sys.executable, "-m", "simdepth"]
REPO = Path(__file__).resolve().parents[1]


@dataclass
class Budget:
    """The training budget every row of an experiment gets (same for all rows)."""

    steps: int = 400
    """training steps of every row"""
    height: int = 64
    """training height"""
    width: int = 192
    """training width"""
    batch_size: int = 4
    """images per step"""
    precision: str = "auto"
    """auto (train-depth's default: bf16 with the grid decoder, fp32 with the U-Net), bf16,
    bf16-encoder or fp32"""
    threads: int = 1
    """torch threads per run"""
    device: str = "cpu"
    """cpu or cuda"""
    seed: int = 0
    """seed of every row"""
    train_extra: str = ""
    """more train-depth options for every row, one string"""

    def train_args(self) -> list[str]:
        return [
            "--max-steps", str(self.steps), "--height", str(self.height),
            "--width", str(self.width), "--batch-size", str(self.batch_size),
            "--precision", self.precision, "--threads", str(self.threads),
            "--device", self.device, "--seed", str(self.seed), "--workers", "1",
            "--val-images", "40", "--checkpoint-every", "50", "--no-progress",
            *self.train_extra.split(),
        ]  # fmt: skip

    def describe(self) -> str:
        return (
            f"{self.steps} steps, {self.width}x{self.height}, batch {self.batch_size}, "
            f"{self.precision}, seed {self.seed}, {self.device}"
        )


PRECISIONS = ("auto", "bf16", "bf16-encoder", "fp32")
"""train-depth's ``--precision`` choices."""


@dataclass
class EvalEpisodes:
    """The fixed evaluation episodes of the navigation experiments."""

    env_id: str = field(default="SimDepth/PointNav-Indoor-v0", metadata={"metavar": "ID"})
    """environment id"""
    scene_seeds: str = field(default="100-107", metadata={"metavar": "SEEDS"})
    """unseen scenes of the evaluation episodes (e.g. 100-107 or 1,4,9)"""
    episodes: int = 50
    """fixed evaluation episodes (per condition)"""
    seed: int = 1000
    """evaluation episode i is reset(seed=seed + i)"""


def nan_mean(values: list[float]) -> float:
    """Mean over the seeds that have the value (a collapsed run has no spread or minutes)."""
    kept = [v for v in values if not np.isnan(v)]
    return float(np.mean(kept)) if kept else float("nan")


def nan_std(values: list[float]) -> float:
    kept = [v for v in values if not np.isnan(v)]
    return float(np.std(kept)) if kept else float("nan")


def over_seeds(per_seed: list[dict], metrics: Sequence[str]) -> dict:
    """Each metric's mean (``k``) and standard deviation (``k_std``) over the seeds' rows."""
    mean = {k: nan_mean([r[k] for r in per_seed]) for k in metrics}
    return mean | {f"{k}_std": nan_std([r[k] for r in per_seed]) for k in metrics}


def seed_cell(row: dict, key: str, digits: int, seeds: Sequence[int]) -> str:
    """A table cell: the value of one seed, or the mean ± std of several (:func:`over_seeds`)."""
    if len(seeds) == 1:
        return f"{row[key]:.{digits}f}"
    return f"{row[key]:.{digits}f} ± {row[key + '_std']:.{digits}f}"


def seeds_text(seeds: Sequence[int]) -> str:
    return f"seed {seeds[0]}" if len(seeds) == 1 else f"mean ± std over seeds {seeds}"


def checkpoint_step(run: Path) -> int:
    """The step ``run/last.pth`` was saved at (0 when there is none)."""
    path = run / "last.pth"
    if not path.is_file():
        return 0
    return int(torch.load(path, map_location="cpu", weights_only=True).get("step", 0))


def trained_seconds(run: Path) -> float:
    """The wall-clock seconds ``run/last.pth`` had trained when it was saved (0 without one)."""
    path = run / "last.pth"
    if not path.is_file():
        return 0.0
    ck = torch.load(path, map_location="cpu", weights_only=True)
    return float(ck.get("train_seconds", 0.0))


def record_collapse(run: Path) -> int:
    """Mark ``run`` as collapsed (``collapsed.json``); returns the step it is scored at."""
    step = checkpoint_step(run)
    (run / "collapsed.json").write_text(json.dumps({"checkpoint_step": step}))
    return step


@dataclass
class Job:
    name: str
    argv: list[str]
    log: Path
    proc: subprocess.Popen | None = None
    started: float = 0.0
    run: Path | None = None
    """a train-depth run folder: a collapse (exit with "training collapsed") is recorded in
    ``run/collapsed.json`` and is a result of the row, not a failure of the experiment"""

    def handle_exit(self, returncode: int) -> str | None:
        """The status to print, or None when the job failed."""
        if returncode == 0:
            return "done"
        if self.run is not None and "training collapsed" in self.log.read_text(errors="replace"):
            step = record_collapse(self.run)
            return f"collapsed (disparity saturated; last checkpoint at step {step})"
        return None


def run_jobs(jobs: Sequence[Job | None], parallel: int) -> None:
    """Run the commands (None: nothing left to do), ``parallel`` at a time, each logging to
    its file; fail loudly."""
    pending = [j for j in jobs if j is not None]
    running: list[Job] = []
    failed: list[Job] = []
    total = len(pending)
    done = 0
    while pending or running:
        while pending and len(running) < max(1, parallel):
            job = pending.pop(0)
            job.log.parent.mkdir(parents=True, exist_ok=True)
            print(f"[start] {job.name}: {' '.join(job.argv[2:])}", flush=True)
            with open(job.log, "a", encoding="utf-8") as log:
                job.proc = subprocess.Popen(
                    job.argv, stdout=log, stderr=subprocess.STDOUT, cwd=REPO
                )
            job.started = time.time()
            running.append(job)
        time.sleep(2.0)
        for job in list(running):
            if job.proc is not None and job.proc.poll() is not None:
                running.remove(job)
                done += 1
                minutes = (time.time() - job.started) / 60
                status = job.handle_exit(job.proc.returncode)
                if status is None:
                    status = f"FAILED ({job.proc.returncode})"
                    failed.append(job)
                print(f"[{done}/{total}] {job.name}: {status} in {minutes:.1f} min", flush=True)
    if failed:
        names = ", ".join(f"{j.name} (log {j.log})" for j in failed)
        raise SystemExit(f"failed: {names}")


def train_job(
    name: str, data: Path, run: Path, row_args: Sequence[str], budget: Budget
) -> Job | None:
    """The ``train-depth`` command of one row, or None when ``run`` already has its steps."""
    if checkpoint_step(run) >= budget.steps or collapsed_at(run) is not None:
        return None
    argv = [*SIMDEPTH, "train-depth", "--data", str(data), "--out", str(run), "--mode", "M"]
    argv += [*row_args, *budget.train_args()]
    if (run / "last.pth").exists():
        argv.append("--resume")
    elif run.exists():
        shutil.rmtree(run)  # a run killed before its first checkpoint: nothing to keep
    return Job(name, argv, run.parent / f"{run.name}.log", run=run)


def collapsed_at(run: Path) -> int | None:
    """The checkpoint step of a run that collapsed, None for a healthy one."""
    path = run / "collapsed.json"
    return json.loads(path.read_text())["checkpoint_step"] if path.is_file() else None


def row_note(run: Path, steps: int) -> str:
    """What the table says of a run besides its metrics."""
    at = collapsed_at(run)
    if at is not None:
        return f"collapsed (scored at step {at})"
    done = checkpoint_step(run)
    return "" if done >= steps else f"{done} of {steps} steps"


def eval_job(
    name: str,
    run: Path,
    data: Path,
    protocol: str,
    report: Path,
    device: str = "cpu",
    checkpoint: str = "last.pth",
) -> Job | None:
    """The ``eval-depth`` command of one (model, test set), or None when the report exists."""
    if (report / "metrics.json").is_file():
        return None
    argv = [
        *SIMDEPTH, "eval-depth", "--checkpoint", str(run / checkpoint), "--data", str(data),
        "--protocol", protocol, "--out", str(report), "--device", device, "--no-progress",
    ]  # fmt: skip
    return Job(name, argv, report.parent / f"{report.name}.log")


def generate_if_missing(out: Path, args: Sequence[str]) -> None:
    """``simdepth generate`` into ``out`` unless a complete dataset is there (resumes one)."""
    manifest = out / "manifest.json"
    if manifest.is_file():
        seqs = json.loads(manifest.read_text())["sequences"].values()
        if all(s["complete"] for s in seqs):
            return
        args = [*args, "--resume"]
    argv = [*SIMDEPTH, "generate", *args, "--out", str(out)]
    print(f"[generate] {' '.join(argv[2:])}", flush=True)
    subprocess.run(argv, check=True, cwd=REPO)


def load_metrics(report: Path) -> dict:
    data = json.loads((report / "metrics.json").read_text())
    row = dict(data["metrics"])
    row.update({k: data["boundary"][k] for k in ("dbe_acc", "dbe_comp") if data.get("boundary")})
    return row


def last_validation(run: Path) -> dict:
    """The run's last validation (``depth.train.validation_log``), {} when there is none."""
    from depth.train import validation_log

    return (validation_log(run) or [{}])[-1]


def train_minutes(run: Path) -> float:
    """Training wall time of a run: ``train_seconds`` of the last summary ``train-depth``
    printed to the row's log (NaN when it never finished)."""
    log = run.parent / f"{run.name}.log"
    seconds = math.nan
    if log.is_file():
        for line in log.read_text(errors="replace").splitlines():
            if line.startswith("{") and '"train_seconds"' in line:
                seconds = json.loads(line)["train_seconds"]
    return seconds / 60


def mark_if_collapsed(run: Path, data: Path, n: int = 4) -> bool:
    """Whether ``run/last.pth`` predicts a saturated disparity (depth = max or min depth everywhere)
    on ``n`` val images of ``data``; a collapse found so is recorded as ``train-depth``'s
    own stop would (for runs trained before it checked, or that collapsed in their last
    steps)."""
    if collapsed_at(run) is not None:
        return True
    import cv2

    from depth.checkpoint import load_checkpoint
    from depth.readers.sim import SimDataset
    from depth.train import saturated_end

    ck = load_checkpoint(run / "last.pth")
    net = ck.build_depth_net().eval()
    ds = SimDataset(data)
    entries = ds.split("val") or ds.split("train")
    picks = [entries[int(k)] for k in np.linspace(0, len(entries) - 1, n).round()]
    size = (ck.meta.width, ck.meta.height)
    images = [cv2.resize(ds.rgb(*e), size, interpolation=cv2.INTER_AREA) for e in picks]
    x = torch.from_numpy(np.stack(images)).permute(0, 3, 1, 2).float() / 255
    with torch.inference_mode():
        saturated = saturated_end(net(x)[0]) is not None
    if saturated:
        record_collapse(run)
    return saturated


def write_result(out: Path, name: str, text: str, data: dict) -> None:
    """``out/name.md`` (the table) and ``out/name.json`` (every number), then print the table."""
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.md").write_text(text, encoding="utf-8")
    (out / f"{name}.json").write_text(json.dumps(data, indent=1), encoding="utf-8")
    print(text)
    print(f"wrote {out / f'{name}.md'}")
