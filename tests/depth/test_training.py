"""BDEdepth training: Resizing-Cropping against exact ground truth, kill-and-resume equality,
a 2-process DDP run, and bad input (the short run that learns is in test_objective.py)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from _cli import SIMDEPTH, cli_env, start_cli

from depth import augment as A
from depth.data import SimTripletDataset
from depth.geometry import relative_pose, warp
from depth.readers.sim import SimDataset
from envs.generate import GenerateConfig, generate

TINY_ARGS = [
    "--height",
    "64",
    "--width",
    "96",
    "--batch-size",
    "2",
    "--workers",
    "0",
    "--no-preload",
    "--no-progress",
    "--val-images",
    "4",
    "--threads",
    "1",
]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny")
    generate(
        GenerateConfig(
            scene="street",
            sequences=2,
            frames=8,
            height=64,
            width=96,
            stereo=True,
            seed=21,
            val_sequences=1,
            test_sequences=0,
        ),
        out,
        progress=False,
    )
    return out


def _tiny_config(tiny, tmp_path, **overrides):
    """A TrainConfig on the tiny dataset, in the test's folder, quiet and in-process."""
    from depth.train import TrainConfig

    base = dict(
        data=str(tiny), out=str(tmp_path / "run"), height=64, width=96, batch_size=2,
        workers=0, preload=False, progress=False,
    )  # fmt: skip
    return TrainConfig(**{**base, **overrides})


def _patch_terms(monkeypatch, edit) -> dict:
    """Let ``edit(terms, call_number)`` change what the objective returns; counts the calls."""
    from depth import objective

    real = objective.BDEdepthObjective.__call__
    calls = {"n": 0}

    def patched(self, batch, generator=None, lam_scale=1.0):
        terms = real(self, batch, generator, lam_scale)
        calls["n"] += 1
        edit(terms, calls["n"])
        return terms

    monkeypatch.setattr(objective.BDEdepthObjective, "__call__", patched)
    return calls


def test_resize_crop_with_true_depth_and_pose(street_data):
    """Warping the cropped source into the cropped target with depth / f_s, unchanged K and the
    rectified pose (eqs. 6-9) matches; the unrectified pose does not."""
    ds = SimDataset(street_data)
    seq = ds.sequences[0]
    t, s = 2, 3
    img = lambda i: torch.from_numpy(ds.rgb(seq, i)).permute(2, 0, 1)[None].float() / 255  # noqa: E731
    depth = torch.from_numpy(ds.depth(seq, t))[None, None]
    K = torch.tensor(ds.intrinsics(seq), dtype=torch.float32)[None]
    T = torch.tensor(relative_pose(ds.pose(seq, t), ds.pose(seq, s)), dtype=torch.float32)[None]
    h, w = depth.shape[-2:]
    g = torch.Generator().manual_seed(0)
    good, bad = [], []
    for _ in range(4):
        p = A.sample_resize_crop(1, (h, w), generator=g)
        tgt, src = A.apply_resize_crop(img(t), p), A.apply_resize_crop(img(s), p)
        # nearest-like depth: resample, then drop pixels where the depth varies (edges, sky)
        d_rc = A.apply_resize_crop(depth, p)
        d_max = -torch.nn.functional.max_pool2d(-d_rc.clamp_min(1e-3), 3, 1, 1)
        valid = (d_rc > 0) & ((torch.nn.functional.max_pool2d(d_rc, 3, 1, 1) - d_max) < 0.05 * d_rc)
        d_rc = d_rc / p.scale.float().reshape(-1, 1, 1, 1)
        for pose, out in ((A.rectify_pose(T, K, p, (h, w)), good), (T, bad)):
            warped = warp(src, d_rc, pose, K)
            out.append((warped - tgt).abs().mean(1, keepdim=True)[valid].mean().item())
    assert np.mean(good) < 0.035, good
    assert np.mean(bad) > 1.5 * np.mean(good), (good, bad)


def _weights(path: Path) -> dict:
    from depth.checkpoint import load_checkpoint

    ck = load_checkpoint(path)
    return {f"{k}.{n}": v for k, sd in ck.states.items() for n, v in sd.items()}


def test_kill_and_stop_both_resume_to_the_unbroken_run(tiny, tmp_path, monkeypatch, capsys):
    """One unbroken reference run, and two broken ones that must end bit-identical to it.

    SIGKILL (a subprocess, killed once its first checkpoint exists): a plain rerun is refused
    with a pointer to --resume, and the resume ends where the unbroken run ends. SIGTERM at the
    end of an epoch's last step (in-process): last.pth is saved, the CLI exits 143, and the
    resume (which first runs the validation the stop skipped, and clears what a kill left:
    temporary files, log lines after the checkpoint) ends there too, log included."""
    from depth.checkpoint import load_checkpoint
    from simdepth.cli import main

    # Batches of 4: 3 steps an epoch, so the stop at step 3 lands on the epoch's end.
    argv = ["train-depth", "--data", str(tiny), *TINY_ARGS, "--max-steps", "4", "--seed", "4",
            "--checkpoint-every", "2", "--val-images", "2", "--batch-size", "4",
            "--mode", "MS"]  # fmt: skip
    clean, killed, stopped = tmp_path / "clean", tmp_path / "killed", tmp_path / "stopped"
    assert main([*argv, "--out", str(clean)]) == 0
    reference = _weights(clean / "last.pth")

    def assert_same_weights(run):
        b = _weights(run / "last.pth")
        assert reference.keys() == b.keys()
        assert all(torch.equal(reference[k], b[k]) for k in b), run.name
        assert not list(run.glob(".*.tmp")) and not (run / ".lock").exists()

    proc = start_cli(*argv, "--out", killed)
    deadline = time.time() + 300
    while time.time() < deadline and not (killed / "last.pth").exists():
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert int(load_checkpoint(killed / "last.pth").extra["step"]) < 4, "the kill lands mid-run"
    capsys.readouterr()
    assert main([*argv, "--out", str(killed)]) == 2
    assert "--resume" in capsys.readouterr().err
    assert main([*argv, "--out", str(killed), "--resume"]) == 0
    assert_same_weights(killed)

    def terminate(terms, n):
        if n == 3:
            os.kill(os.getpid(), signal.SIGTERM)

    _patch_terms(monkeypatch, terminate)
    argv += ["--out", str(stopped)]
    assert main(argv) == 143
    at_stop = load_checkpoint(stopped / "last.pth").extra
    assert int(at_stop["step"]) == 3
    assert not (stopped / "log.jsonl").exists()  # stopped before the epoch's validation
    assert not (stopped / ".lock").exists()
    monkeypatch.undo()
    # What a kill can leave: a half-written checkpoint and a validation after the checkpoint.
    (stopped / ".last.pth.x1y2.tmp").write_bytes(b"partial")
    (stopped / "log.jsonl").write_text(json.dumps({"step": 4, "abs_rel": 0.0}) + "\n")
    assert main([*argv, "--resume"]) == 0
    assert_same_weights(stopped)
    rows = [[json.loads(x) for x in (r / "log.jsonl").read_text().splitlines()]
            for r in (stopped, clean)]  # fmt: skip
    assert [r["step"] for r in rows[0]] == [r["step"] for r in rows[1]] == [3, 4]
    assert [r["abs_rel"] for r in rows[0]] == [r["abs_rel"] for r in rows[1]]
    for r in rows:  # each line has the training time so far, a resumed run's included
        assert 0 < r[0]["train_seconds"] <= r[1]["train_seconds"]
    assert rows[0][0]["train_seconds"] >= at_stop["train_seconds"] > 0  # resumed after the stop


def test_val_every_validates_within_epochs_and_a_stop_resumes_to_the_same_log(
    tiny, tmp_path, monkeypatch
):
    """``--val-every 2`` with 3 steps an epoch and 5 steps: validations after steps 2 and 4
    (within the epochs) besides 3 and 5 (an epoch's end, the last step), once each. A run
    stopped by SIGTERM at step 4 has saved last.pth but not validated; its resume validates step
    4 first and ends with the unbroken run's log, line for line; and the weights are those of
    the same run without ``--val-every``."""
    from simdepth.cli import main

    argv = ["train-depth", "--data", str(tiny), *TINY_ARGS, "--max-steps", "5", "--seed", "2",
            "--checkpoint-every", "10", "--val-images", "2", "--batch-size", "4",
            "--val-every", "2"]  # fmt: skip
    clean, stopped = tmp_path / "clean", tmp_path / "stopped"
    assert main([*argv, "--out", str(clean)]) == 0

    def log(run):
        return [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines()]

    assert [r["step"] for r in log(clean)] == [2, 3, 4, 5]
    assert [r["epoch"] for r in log(clean)] == [0, 0, 1, 1]

    def terminate(terms, n):
        if n == 4:
            os.kill(os.getpid(), signal.SIGTERM)

    _patch_terms(monkeypatch, terminate)
    assert main([*argv, "--out", str(stopped)]) == 143
    assert [r["step"] for r in log(stopped)] == [2, 3]
    monkeypatch.undo()
    assert main([*argv, "--out", str(stopped), "--resume"]) == 0
    a, b = log(stopped), log(clean)
    assert [r["step"] for r in a] == [2, 3, 4, 5]
    assert [r["abs_rel"] for r in a] == [r["abs_rel"] for r in b]
    assert (stopped / "best.pth").is_file()
    # The validations leave the training as it is: the same weights as without them.
    plain = tmp_path / "plain"
    assert main([*argv[:-2], "--out", str(plain)]) == 0
    assert [r["step"] for r in log(plain)] == [3, 5]
    w, v = _weights(plain / "last.pth"), _weights(clean / "last.pth")
    assert w.keys() == v.keys() and all(torch.equal(w[k], v[k]) for k in w)
    assert main([*argv, "--out", str(tmp_path / "bad"), "--val-every", "-1"]) == 2


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(c) for c in path.read_text().split()] if path.exists() else []


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads /proc for the workers")
def test_sigterm_to_the_whole_group_with_loader_workers_stops_cleanly(tiny, tmp_path):
    """Ctrl-C, or ``pkill -f train-depth``, signals the DataLoader workers too: the trainer still
    saves and stops at the end of its step (exit 143, the resume hint) instead of failing with
    "DataLoader worker is killed by signal"."""
    from depth.checkpoint import load_checkpoint

    out = tmp_path / "run"
    args = ["train-depth", "--data", str(tiny), "--out", str(out), *TINY_ARGS,
            "--workers", "1", "--max-steps", "100000", "--checkpoint-every", "1"]  # fmt: skip
    proc = subprocess.Popen(
        [*SIMDEPTH, *args],
        env=cli_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a terminal's foreground job
    )
    try:
        deadline = time.time() + 300
        while time.time() < deadline and not ((out / "last.pth").exists() and _children(proc.pid)):
            time.sleep(0.02)
        assert _children(proc.pid), "a loader worker runs when the signal comes"
        os.killpg(proc.pid, signal.SIGTERM)
        err = proc.communicate(timeout=120)[1]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 143, err
    assert "stopped by SIGTERM" in err and "--resume" in err
    assert "killed by signal" not in err
    assert int(load_checkpoint(out / "last.pth").extra["step"]) >= 1
    assert not (out / ".lock").exists()


def test_init_depth_starts_from_a_checkpoint_and_refuses_another_architecture(tiny, tmp_path):
    """``--init-depth``: the run's networks start as the file's (DepthNet and, when the file has
    one, PoseNet), bit for bit; a file of another architecture or none at all is refused
    before the run folder is written."""
    from depth.checkpoint import CheckpointError
    from depth.networks import PoseNet, build_depth_net
    from depth.train import init_from_checkpoint, train

    train(_tiny_config(tiny, tmp_path, out=str(tmp_path / "src"), max_steps=1, seed=3))
    src = _weights(tmp_path / "src" / "last.pth")
    torch.manual_seed(0)
    net, pose = build_depth_net("resnet18", "grid", True), PoseNet()
    init_from_checkpoint(net, pose, str(tmp_path / "src" / "last.pth"), verbose=False)
    from depth.checkpoint import to_released

    for prefix, module in (("encoder", net.encoder), ("depth", net.decoder),
                           ("pose_encoder", pose.encoder), ("pose", pose.decoder)):  # fmt: skip
        for name, value in to_released(module).items():
            assert torch.equal(value, src[f"{prefix}.{name}"]), (prefix, name)
    # A trained run started from the file changes the weights from there.
    out = train(_tiny_config(tiny, tmp_path, out=str(tmp_path / "ft"), max_steps=1,
                             init_depth=str(tmp_path / "src" / "best.pth")))  # fmt: skip
    assert out["step"] == 1
    # One AdamW step (lr 1e-4) moves each weight by about the learning rate: from the file's.
    tuned = _weights(tmp_path / "ft" / "last.pth")
    learned = [k for k in src if k.split(".")[0] in ("encoder", "depth") and "running" not in k
               and "num_batches" not in k]  # fmt: skip
    assert max(float((tuned[k] - src[k]).abs().max()) for k in learned) < 5e-4
    with pytest.raises(CheckpointError, match="--decoder"):
        train(_tiny_config(tiny, tmp_path, out=str(tmp_path / "u"), max_steps=1,
                           preset="monodepth2", init_depth=str(tmp_path / "src" / "best.pth")))  # fmt: skip
    with pytest.raises(CheckpointError, match="nothing.pth"):
        train(_tiny_config(tiny, tmp_path, out=str(tmp_path / "m"), max_steps=1,
                           init_depth=str(tmp_path / "nothing.pth")))  # fmt: skip
    assert not (tmp_path / "u").exists() and not (tmp_path / "m").exists()
    # --init-encoder: the encoder as the file's, the decoder as a fresh network's.
    torch.manual_seed(0)
    fresh = build_depth_net("resnet18", "grid", True)
    torch.manual_seed(0)
    net = build_depth_net("resnet18", "grid", True)
    init_from_checkpoint(net, PoseNet(), str(tmp_path / "src" / "best.pth"), False, True)
    for name, value in to_released(net.encoder).items():
        assert torch.equal(value, src[f"encoder.{name}"]), name
    decoders = zip(
        net.decoder.state_dict().values(), fresh.decoder.state_dict().values(), strict=True
    )
    for a, b in decoders:
        assert torch.equal(a, b)
    with pytest.raises(CheckpointError, match="--full-scale"):
        init_from_checkpoint(build_depth_net("resnet18", "grid", False), PoseNet(),
                             str(tmp_path / "src" / "best.pth"), False, True)  # fmt: skip
    with pytest.raises(ValueError, match="keep one"):
        _tiny_config(tiny, tmp_path, init_depth="street", init_encoder="street")


def test_resume_refuses_what_it_cannot_honour(tiny, tmp_path):
    from depth.train import train
    from simdepth.io import FolderLocked

    cfg = _tiny_config(tiny, tmp_path, max_steps=2, checkpoint_every=1, val_split="")
    train(cfg)
    run = Path(cfg.out)
    before = (run / "config.json").read_bytes()
    from dataclasses import replace

    with pytest.raises(ValueError, match=r"--lr 0.0001 -> 0.001.*--seed 0 -> 5"):
        train(replace(cfg, lr=1e-3, seed=5, max_steps=3), resume=True)
    assert (run / "config.json").read_bytes() == before  # untouched by the refusal
    train(replace(cfg, progress=False, workers=0, threads=1), resume=True)  # allowed changes
    # A second writer: the lock of a live process refuses it; a stale one is taken over.
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (run / ".lock").write_text(json.dumps({"pid": holder.pid, "host": os.uname().nodename,
                                               "command": "train-depth"}))  # fmt: skip
        with pytest.raises(FolderLocked, match=f"pid {holder.pid}"):
            train(cfg, resume=True)
    finally:
        holder.kill()
        holder.wait()
    train(cfg, resume=True)  # the holder is gone: its lock is stale
    assert not (run / ".lock").exists()
    # --resume without a checkpoint, or on another command's folder.
    (tmp_path / "fresh").mkdir()
    (tmp_path / "fresh" / "config.json").write_text(before.decode())
    with pytest.raises(FileNotFoundError, match="no last.pth.*--resume-or-start"):
        train(replace(cfg, out=str(tmp_path / "fresh")), resume=True)
    # --resume-or-start: such a run starts again from step 0, its log and events replaced;
    # with a file it did not write in the folder, it is refused and nothing is deleted.
    fresh = tmp_path / "fresh"
    (fresh / "tb").mkdir()
    (fresh / "tb" / "events.out.tfevents.1.host").write_bytes(b"old")
    (fresh / "log.jsonl").write_text('{"step": 1}\n')
    (fresh / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="notes.txt"):
        train(replace(cfg, out=str(fresh)), or_start=True)
    assert (fresh / "log.jsonl").exists() and (fresh / "tb" / "events.out.tfevents.1.host").exists()
    assert not (fresh / ".lock").exists()
    (fresh / "notes.txt").unlink()
    train(replace(cfg, out=str(fresh)), or_start=True)
    from depth.checkpoint import load_checkpoint

    assert int(load_checkpoint(fresh / "last.pth").extra["step"]) == 2
    assert not (fresh / "log.jsonl").exists()  # no validation split: the old line is gone
    assert not (fresh / "tb" / "events.out.tfevents.1.host").exists()
    train(replace(cfg, out=str(fresh)), or_start=True)  # now it resumes (nothing left to do)
    train(replace(cfg, out=str(tmp_path / "new")), or_start=True)  # a missing folder: a start
    assert (tmp_path / "new" / "last.pth").exists()
    (tmp_path / "agent").mkdir()
    (tmp_path / "agent" / "config.json").write_text(json.dumps({"algo": "ppo"}))
    with pytest.raises(ValueError, match="not a train-depth run"):
        train(replace(cfg, out=str(tmp_path / "agent")), resume=True)
    with pytest.raises(FileNotFoundError, match="no config.json"):
        train(replace(cfg, out=str(tmp_path / "nothing")), resume=True)
    assert not (tmp_path / "nothing").exists()


def test_two_process_ddp(tiny, tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nproc_per_node",
        "2",
        "--master_port",
        "29517",
        "-m",
        "simdepth",
        "train-depth",
        "--data",
        str(tiny),
        *TINY_ARGS,
        "--max-steps",
        "2",
        "--out",
        str(tmp_path / "ddp"),
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    result = json.loads(r.stdout.strip().splitlines()[-1])
    assert result["step"] == 2
    assert (tmp_path / "ddp" / "last.pth").exists()


def test_time_budget_stops_the_run(tiny, tmp_path, capsys):
    from depth.train import learning_rate, train

    cfg = _tiny_config(
        tiny, tmp_path, max_steps=10_000, time_budget_min=0.03, progress=True, val_images=2
    )
    result = train(cfg)
    assert 0 < result["step"] < 10_000 and result["train_seconds"] < 60
    # The bar counts the budget's seconds (not the 10000-step upper bound) and shows the step.
    err = capsys.readouterr().err
    assert "train-depth (time budget)" in err and "/2 s [" in err and "step=" in err
    assert "/10000" not in err
    assert result["val"] is not None  # validated at the stop
    assert learning_rate(cfg, 0, 10, 0.0) == cfg.lr
    assert learning_rate(cfg, 0, 10, 0.8 * 0.03 * 60) == pytest.approx(cfg.lr / 10)


def test_nan_loss_stops_and_keeps_last_good_checkpoint(tiny, tmp_path, monkeypatch):
    from depth.train import train

    def poison(terms, n):
        if n == 3:
            terms["loss"] = terms["loss"] * float("nan")

    _patch_terms(monkeypatch, poison)
    cfg = _tiny_config(tiny, tmp_path, max_steps=6, checkpoint_every=1, val_split="")
    with pytest.raises(FloatingPointError, match="step 2"):
        train(cfg)
    from depth.checkpoint import load_checkpoint

    assert int(load_checkpoint(tmp_path / "run" / "last.pth").extra["step"]) == 2


def test_collapsed_disparity_stops_the_run(tiny, tmp_path, monkeypatch, capsys):
    """A disparity saturated at 0 (depth = max depth) or at 1 (depth = min depth, as a run
    with the distillation's student side detached did by step 30) has no gradient: training
    stops after COLLAPSE_STEPS such steps with a message naming the end and the remedies."""
    from depth.train import TrainingCollapsed, saturated_end, train
    from depth.training import health

    for value, end in ((0.0, "max-depth"), (1.0, "min-depth")):
        almost = torch.full((2, 1, 4, 4), value)
        assert saturated_end(almost) == end
        almost[1, 0, 3, 2] = 0.5  # one pixel off the end: not saturated
        assert saturated_end(almost) is None

    def collapse(terms, n):
        if n >= 2:  # from the second step on, as a collapsed network would give
            terms["disp"] = torch.ones_like(terms["disp"])

    calls = _patch_terms(monkeypatch, collapse)
    monkeypatch.setattr(health, "COLLAPSE_STEPS", 3)
    cfg = _tiny_config(tiny, tmp_path, max_steps=10, val_split="")
    with pytest.raises(TrainingCollapsed, match=r"--min-depth\) since step 2"):
        train(cfg)
    err = capsys.readouterr().err
    assert "training collapsed" in err and "at 1 (depth = --min-depth everywhere)" in err
    assert "--clip-grad" in err and calls["n"] == 4


def test_clip_grad_bounds_the_gradient_the_optimizer_sees(tiny, tmp_path, monkeypatch):
    """With --clip-grad the optimizer steps on gradients of at most that norm; the norm before
    clipping (far larger for an untrained net) goes to TensorBoard."""
    from depth.train import train

    seen = []
    real_step = torch.optim.AdamW.step

    def recording_step(self, *args, **kwargs):
        grads = [p.grad for g in self.param_groups for p in g["params"] if p.grad is not None]
        seen.append(float(torch.nn.utils.get_total_norm(grads)))
        return real_step(self, *args, **kwargs)

    monkeypatch.setattr(torch.optim.AdamW, "step", recording_step)
    train(_tiny_config(tiny, tmp_path, max_steps=2, val_split="", log_every=1, clip_grad=1e-3))
    assert len(seen) == 2 and max(seen) <= 1e-3 * (1 + 1e-4), seen
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ea = EventAccumulator(str(tmp_path / "run" / "tb"))
    ea.Reload()
    norms = [e.value for e in ea.Scalars("grad_norm")]
    assert len(norms) == 2 and min(norms) > 1e-2


def test_bad_inputs(tiny, tmp_path, capsys):
    from simdepth.cli import main

    def refused(*argv: str) -> str:  # in this process: four CLI starts cost a minute
        try:
            code = main(["train-depth", *argv])
        except SystemExit as err:  # argparse's own refusals
            code = err.code
        assert code == 2
        return capsys.readouterr().err

    err = refused("--data", str(tiny), "--out", str(tmp_path / "a"), "--height", "100")
    assert "multiples of 32" in err
    err = refused("--data", str(tmp_path / "nothing"), "--out", str(tmp_path / "b"))
    assert "not a simdepth dataset" in err
    assert "mode must be one of M, MS, S" in refused("--data", str(tiny), "--out", str(tmp_path / "c"),
                                             "--mode", "X")  # fmt: skip
    lines = (tiny / "splits" / "train_files.txt").read_text().splitlines()
    bad = tmp_path / "bad_split"
    import shutil

    shutil.copytree(tiny, bad)
    (bad / "splits" / "train_files.txt").write_text(
        "\n".join(lines + ["street_021_0000 99 l"]) + "\n"
    )
    err = refused("--data", str(bad), "--out", str(tmp_path / "d"), *TINY_ARGS)
    assert "missing files" in err and "0000000100.png" in err
    assert not any((tmp_path / x).exists() for x in "abcd")  # refused before writing
    # Data files that are not the dataset's: a depth map of another shape, a truncated PNG.
    first = lines[0].split()
    seq_dir = bad / "sequences" / first[0]
    np.save(
        seq_dir / "depth_02" / "data" / f"{int(first[1]):010d}.npy", np.zeros((5, 7), np.float32)
    )
    from depth.readers.sim import SimDataset

    with pytest.raises(OSError, match=r"has shape \(5, 7\).*64x96"):
        SimDataset(bad).depth(first[0], int(first[1]))
    png = seq_dir / "image_02" / "data" / f"{int(first[1]):010d}.png"
    png.write_bytes(png.read_bytes()[:100])
    (bad / "splits" / "train_files.txt").write_text("\n".join(lines) + "\n")
    err = refused("--data", str(bad), "--out", str(tmp_path / "e"), *TINY_ARGS, "--max-steps", "3")
    assert "cannot read image" in err and png.name in err


def test_objective_ablations_run(tiny):
    from depth.data import collate
    from depth.networks import PoseNet, build_depth_net
    from depth.objective import BDEdepthObjective, ObjectiveConfig

    ds = SimTripletDataset(tiny, "train", 64, 96, frame_ids=(0, -1, 1, "s"))
    batch = collate([ds[0], ds[1]])
    for net, cfg in (
        (build_depth_net(), ObjectiveConfig()),
        (build_depth_net(), ObjectiveConfig(resize_crop=False, split_permute=False)),
        (build_depth_net(decoder="unet", full_scale=False), ObjectiveConfig(distill=False)),
    ):
        terms = BDEdepthObjective(net, PoseNet(), cfg)(batch, torch.Generator().manual_seed(0))
        assert torch.isfinite(terms["loss"])
        assert ("sd_rc" in terms) == (cfg.resize_crop and cfg.distill)
        terms["loss"].backward()


def test_objective_with_exact_depth_and_pose_is_low(street_data):
    """Feed the objective the simulator's exact depth (as disparity, for all three views) and
    the true poses: every view's photometric loss is low; a constant depth is clearly worse.
    This checks the whole wiring of eq. (18): crops, rectified poses, restore, warps."""
    from depth.data import collate
    from depth.geometry import disp_to_depth
    from depth.objective import BDEdepthObjective, ObjectiveConfig

    ds = SimTripletDataset(
        street_data,
        "train",
        96,
        320,
        frame_ids=(0, -1, 1),
        flip_p=0.0,
        jitter=None,
        with_depth=True,
    )
    sim = ds.ds
    idx = [i for i, e in enumerate(ds.entries) if e.side == "l"][:2]
    batch = collate([ds[i] for i in idx])
    entries = [ds.entries[i] for i in idx]
    true_T = {
        f: torch.stack(
            [
                torch.tensor(
                    relative_pose(sim.pose(e.sequence, e.frame), sim.pose(e.sequence, e.frame + f)),
                    dtype=torch.float32,
                )
                for e in entries
            ]
        )
        for f in (-1, 1)
    }
    depth = batch["depth_gt"][:, None].float()
    depth = torch.where(depth > 0, depth, torch.full_like(depth, 100.0)).clamp(0.1, 100.0)
    min_disp, max_disp = 1 / 100.0, 1 / 0.1

    def as_disp(d):
        return ((1.0 / d) - min_disp) / (max_disp - min_disp)

    class Oracle(torch.nn.Module):
        """Returns disparities of the exact depth for the views, in the order the objective
        passes them (original, Resizing-Cropping, Splitting-Permuting), one per call."""

        def __init__(self, constant: bool = False):
            super().__init__()
            self.constant = constant
            self.views = []

        def forward(self, x):
            if self.constant:
                return {0: torch.full_like(x[:, :1], float(as_disp(torch.tensor(20.0))))}
            return {0: self.views.pop(0)}

    for constant in (False, True):
        oracle = Oracle(constant)
        obj = BDEdepthObjective(oracle, None, ObjectiveConfig(automask=False))
        obj.poses = lambda batch: true_T  # noqa: B023
        g = torch.Generator().manual_seed(0)
        # the objective draws rc then sp from its generator: draw the same to build the views
        g2 = torch.Generator().manual_seed(0)
        rc = A.sample_resize_crop(2, (96, 320), generator=g2)
        sp = A.sample_split_permute(2, (96, 320), generator=g2)
        d_rc = A.apply_resize_crop(depth, rc) / rc.scale.float().reshape(-1, 1, 1, 1)
        d_sp = A.apply_split_permute(depth, sp)
        oracle.views = [as_disp(depth), as_disp(d_rc.clamp(0.1, 100)), as_disp(d_sp)]
        _, back = disp_to_depth(oracle.views[0], 0.1, 100.0)
        assert torch.allclose(back, depth, rtol=1e-4)
        terms = obj(batch, g)
        if not constant:
            exact = {k: float(terms[k]) for k in ("pe", "ss_rc", "ss_sp")}
            assert all(v < 0.06 for v in exact.values()), exact
            # the distillation terms vanish for consistent depths (up to edge resampling)
            assert float(terms["sd_sp"]) < 1e-6 and float(terms["sd_rc"]) < 0.02
        else:
            flat = {k: float(terms[k]) for k in ("pe", "ss_rc", "ss_sp")}
    assert all(flat[k] > 1.5 * exact[k] for k in exact), (exact, flat)


def test_presets_give_defaults_and_components_switch_over_them():
    from depth.train import TrainConfig

    full = TrainConfig(data="d", out="o")
    assert (full.resize_crop, full.split_permute, full.distill, full.full_scale) == (True,) * 4
    assert full.decoder == "grid"
    md2 = TrainConfig(data="d", out="o", preset="monodepth2")
    assert (md2.resize_crop, md2.split_permute, md2.distill, md2.full_scale) == (False,) * 4
    assert md2.decoder == "unet"
    # Table V, "baseline + X" and "ours w/o X".
    plus_rc = TrainConfig(data="d", out="o", preset="monodepth2", resize_crop=True)
    assert plus_rc.resize_crop and not plus_rc.distill and plus_rc.decoder == "unet"
    plus_grid = TrainConfig(data="d", out="o", preset="monodepth2", decoder="grid")
    assert plus_grid.decoder == "grid" and not plus_grid.full_scale
    no_dednet = TrainConfig(data="d", out="o", decoder="unet", full_scale=False)
    assert no_dednet.distill and no_dednet.resize_crop and no_dednet.decoder == "unet"
    # Both views off leaves nothing to distil: off by default, an error when asked for.
    assert not TrainConfig(data="d", out="o", resize_crop=False, split_permute=False).distill
    with pytest.raises(ValueError, match="needs an augmented view"):
        TrainConfig(data="d", out="o", preset="monodepth2", distill=True)
    with pytest.raises(ValueError, match="decoder must be grid or unet"):
        TrainConfig(data="d", out="o", decoder="fpn")


def test_cli_switches_a_component_over_the_preset():
    import argparse

    from depth.train import add_arguments, config_from_args

    p = argparse.ArgumentParser()
    add_arguments(p)
    args = p.parse_args(["--data", "d", "--out", "o", "--preset", "monodepth2", "--full-scale"])
    cfg = config_from_args(args)
    assert cfg.full_scale and not cfg.resize_crop and cfg.decoder == "unet"
    args = p.parse_args(["--data", "d", "--out", "o", "--no-split-permute"])
    cfg = config_from_args(args)
    assert not cfg.split_permute and cfg.resize_crop and cfg.distill


def test_no_automask_trains_on_every_pixel():
    """``--no-automask`` reaches the objective: with a static camera (every source equals the
    target) the auto-mask drops every pixel that a wrong pose moves; without it all are kept."""
    import argparse

    from depth.objective import BDEdepthObjective
    from depth.train import add_arguments, config_from_args, objective_config

    p = argparse.ArgumentParser()
    add_arguments(p)
    base = ["--data", "d", "--out", "o", "--preset", "monodepth2", "--decoder", "grid"]
    assert objective_config(config_from_args(p.parse_args(base))).automask
    cfg = objective_config(config_from_args(p.parse_args([*base, "--no-automask"])))
    assert not cfg.automask

    img = torch.rand(1, 3, 32, 64, generator=torch.Generator().manual_seed(0))
    K = torch.tensor([[[40.0, 0, 32], [0, 40, 16], [0, 0, 1]]])
    shift = torch.eye(4)[None].clone()
    shift[0, 0, 3] = 0.5  # a sideways pose that moves every pixel of a 2 m plane

    def kept(config):
        net = lambda x: {0: torch.full_like(x[:, :1], 0.05)}  # noqa: E731
        obj = BDEdepthObjective(net, None, config)
        obj.poses = lambda batch: {-1: shift, 1: shift}
        colors = {0: img, -1: img.clone(), 1: img.clone()}
        return float(obj({"color": colors, "color_aug": colors, "K": K})["automask_kept"])

    assert kept(objective_config(config_from_args(p.parse_args(base)))) < 0.05
    assert kept(cfg) == 1.0


def test_stereo_only_training_has_no_posenet_and_resumes(tiny, tmp_path):
    """``--mode S``: the targets are warped from their stereo partners alone (known pose), no
    PoseNet is built or saved, the depth is metric, resume continues the run; an MS file
    starts its DepthNet; ``--pose-pretrained`` is refused."""
    from depth.checkpoint import load_checkpoint
    from depth.train import MODES, build_datasets, train

    cfg = _tiny_config(tiny, tmp_path, mode="S", max_steps=2)
    ds, _ = build_datasets(cfg)
    assert MODES["S"] == (0, "s") and set(ds[0]["color"]) == {0, "s"}
    train(cfg)
    ck = load_checkpoint(tmp_path / "run" / "last.pth")
    assert "pose_encoder" not in ck.states and ck.build_pose_net() is None
    assert ck.meta.scale == "metric"
    out = train(_tiny_config(tiny, tmp_path, mode="S", max_steps=3), resume=True)
    assert out["step"] == 3
    ms = _tiny_config(tiny, tmp_path, out=str(tmp_path / "ms"), mode="MS", max_steps=1)
    train(ms)
    src = _weights(tmp_path / "ms" / "last.pth")
    start = _tiny_config(tiny, tmp_path, out=str(tmp_path / "s0"), mode="S", max_steps=1,
                         lr=1e-12, init_depth=str(tmp_path / "ms" / "last.pth"))  # fmt: skip
    train(start)
    got = _weights(tmp_path / "s0" / "last.pth")
    assert not any(k.startswith("pose") for k in got)
    for k in (k for k in src if k.startswith("depth.")):
        assert torch.allclose(got[k], src[k], atol=1e-9), k
    with pytest.raises(ValueError, match="S training has none"):
        _tiny_config(tiny, tmp_path, mode="S", pose_pretrained="weights.pth")


def test_validation_scale_and_median_abs_rel_on_depth_four_times_too_short(tiny, tmp_path):
    """A 'network' that predicts each val image's exact depth divided by 4: ``scale`` is 4,
    the median-scaled AbsRel is 0 and the metric one 0.75 (|d/4 - d| / d), and the warning
    names the factor and the calibration."""
    from depth.train import build_datasets, scale_warning, selection_key, validate

    cfg = _tiny_config(tiny, tmp_path, mode="MS", val_images=3)
    val_ds = build_datasets(cfg)[1]
    idx = np.linspace(0, len(val_ds) - 1, 3).round().astype(int)
    maps = [val_ds[int(i)]["depth_gt"].clamp(1.0, 80.0) for i in idx]
    truth = iter(maps)

    class QuarterDepth(torch.nn.Module):
        def forward(self, x):
            depth = next(truth)[None, None] / 4  # (1, 1, H, W), within [0.25, 20] m
            disp = (1 / depth - 1 / cfg.max_depth) / (1 / cfg.min_depth - 1 / cfg.max_depth)
            return {0: disp}

    val = validate(cfg, QuarterDepth(), val_ds, torch.device("cpu"), "street")
    assert val["scale"] == pytest.approx(4.0, rel=1e-4)
    assert val["abs_rel_median"] == pytest.approx(0.0, abs=1e-4)
    assert val["abs_rel"] == pytest.approx(0.75, abs=1e-4)
    assert val["n_images"] == 3
    truth = iter(maps)  # M: median-scaled already, so both AbsRels are the median-scaled one
    val_m = validate(_tiny_config(tiny, tmp_path, mode="M", val_images=3), QuarterDepth(),
                     val_ds, torch.device("cpu"), "street")  # fmt: skip
    assert val_m["abs_rel"] == val_m["abs_rel_median"] == pytest.approx(0.0, abs=1e-4)
    assert val_m["scale"] == pytest.approx(4.0, rel=1e-4)
    warning = scale_warning(cfg, val)
    assert "4.0 times too short" in warning and f"--calibrate {tiny}" in warning
    assert scale_warning(cfg, val | {"scale": 1.5}) is None
    assert "2.5 times too long" in scale_warning(cfg, val | {"scale": 0.4})
    assert scale_warning(_tiny_config(tiny, tmp_path, mode="M"), val) is None  # no scale in M
    assert selection_key(cfg) == "abs_rel"  # MS: metric, as the paper's tables
    assert selection_key(_tiny_config(tiny, tmp_path, mode="MS", select_by="median")) == (
        "abs_rel_median"
    )
    assert selection_key(_tiny_config(tiny, tmp_path, mode="M")) == "abs_rel"  # median-scaled
    with pytest.raises(ValueError, match="monocular"):
        _tiny_config(tiny, tmp_path, mode="M", select_by="metric")
    with pytest.raises(ValueError, match="--select-by must be one of"):
        _tiny_config(tiny, tmp_path, select_by="best")


def test_select_by_median_picks_best_pth_by_the_median_scaled_abs_rel(tiny, tmp_path, capsys):
    """An MS run validated after every step with ``--select-by median``: best.pth is the step
    whose median-scaled AbsRel is lowest, and the end says so when the scale is off."""
    from depth.checkpoint import load_checkpoint
    from simdepth.cli import main

    run = tmp_path / "run"
    argv = ["train-depth", "--data", str(tiny), *TINY_ARGS, "--mode", "MS", "--max-steps", "4",
            "--val-every", "1", "--val-images", "2", "--select-by", "median", "--out", str(run)]  # fmt: skip
    assert main(argv) == 0
    rows = [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [1, 2, 3, 4]
    best = min(rows, key=lambda r: r["abs_rel_median"])
    assert load_checkpoint(run / "best.pth").extra["step"] == best["step"]
    out = capsys.readouterr()
    assert json.loads(out.out.strip().splitlines()[-1])["best_by"] == "abs_rel_median"
    # Four steps from random weights do not learn the scale, and the end says so.
    assert not 0.5 < rows[-1]["scale"] < 2.0
    assert "times too" in out.err and "--calibrate" in out.err
