"""Training-step throughput: BDEdepth vs the Monodepth2 preset, M vs MS, float32 vs bf16.

    python benchmarks/bench_train.py [--sizes 96x320 192x640] [--steps 3] [--batch 4]

Each configuration runs in its own process (so peak memory is its own) on a generated street
dataset, with the data loader as in training (preloaded frames, 2 workers). Prints samples/s,
peak RSS, the split of step time into data / forward / backward / optimizer, and the ratios
bf16 / fp32 (target >= 1.5) and data share of the step (target < 10 %).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "egl")


def measure(spec: dict) -> dict:
    import torch

    from depth.data import collate
    from depth.networks import PoseNet, build_depth_net
    from depth.objective import BDEdepthObjective, ObjectiveConfig
    from depth.train import TrainConfig, build_datasets, step_generator

    cfg = TrainConfig(
        data=spec["data"],
        out="unused",
        mode=spec["mode"],
        preset=spec["preset"],
        height=spec["h"],
        width=spec["w"],
        batch_size=spec["batch"],
        val_split="",
        precision=spec["precision"],
        progress=False,
    )
    train_ds, _ = build_datasets(cfg)
    train_ds.preload(progress=False)
    depth_net = build_depth_net(cfg.backbone, cfg.decoder, cfg.full_scale)
    pose_net = PoseNet()
    opt = torch.optim.AdamW(list(depth_net.parameters()) + list(pose_net.parameters()), lr=1e-4)
    objective = BDEdepthObjective(
        depth_net,
        pose_net,
        ObjectiveConfig(
            resize_crop=cfg.resize_crop, split_permute=cfg.split_permute, distill=cfg.distill
        ),
    )
    loader = torch.utils.data.DataLoader(
        train_ds,
        batch_size=cfg.batch_size,
        shuffle=True,
        num_workers=2,
        collate_fn=collate,
        drop_last=True,
        persistent_workers=True,
    )
    autocast = torch.autocast("cpu", dtype=torch.bfloat16, enabled=cfg.precision == "bf16")
    times = {"data": 0.0, "forward": 0.0, "backward": 0.0, "optimizer": 0.0}
    n = 0
    it = iter(loader)
    for step in range(spec["steps"] + 1):
        t0 = time.perf_counter()
        try:
            batch = next(it)
        except StopIteration:
            it = iter(loader)
            batch = next(it)
        t1 = time.perf_counter()
        with autocast:
            loss = objective(batch, step_generator(cfg, step, 0))["loss"]
        t2 = time.perf_counter()
        opt.zero_grad()
        loss.backward()
        t3 = time.perf_counter()
        opt.step()
        t4 = time.perf_counter()
        if step == 0:
            continue  # warm-up
        for k, dt in zip(times, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
            times[k] += dt
        n += 1
    total = sum(times.values())
    return {
        **spec,
        "samples_s": n * cfg.batch_size / total,
        "step_s": total / n,
        "split": {k: v / total for k, v in times.items()},
        "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
    }


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--sizes", nargs="+", default=["96x320", "192x640"])
    p.add_argument("--steps", type=int, default=3)
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--one", default=None, help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.one:
        print(json.dumps(measure(json.loads(a.one))))
        return
    from envs.generate import GenerateConfig, generate

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for size in a.sizes:
            h, w = (int(v) for v in size.split("x"))
            data = Path(tmp) / size
            generate(
                GenerateConfig(
                    scene="street",
                    sequences=2,
                    frames=12,
                    height=h,
                    width=w,
                    stereo=True,
                    val_sequences=0,
                    test_sequences=0,
                ),
                data,
                workers=2,
                progress=False,
            )
            for preset in ("bdedepth", "monodepth2"):
                for mode in ("M", "MS"):
                    for precision in ("fp32", "bf16"):
                        spec = dict(
                            data=str(data),
                            h=h,
                            w=w,
                            preset=preset,
                            mode=mode,
                            precision=precision,
                            steps=a.steps,
                            batch=a.batch,
                        )
                        r = subprocess.run(
                            [sys.executable, __file__, "--one", json.dumps(spec)],
                            capture_output=True,
                            text=True,
                            check=True,
                        )
                        row = json.loads(r.stdout.strip().splitlines()[-1])
                        rows.append(row)
                        s = row["split"]
                        print(
                            f"{w}x{h} {preset:10s} {mode:2s} {precision}: {row['samples_s']:6.2f} samples/s "
                            f"({row['step_s']:.2f} s/step, batch {a.batch}), peak RSS {row['peak_rss_gb']:.2f} GB, "
                            f"data {s['data']:.1%} fwd {s['forward']:.1%} bwd {s['backward']:.1%} "
                            f"opt {s['optimizer']:.1%}",
                            flush=True,
                        )
    print("\nratios")
    for r in rows:
        if r["precision"] != "bf16":
            continue
        base = next(
            x
            for x in rows
            if x["precision"] == "fp32" and all(x[k] == r[k] for k in ("h", "w", "preset", "mode"))
        )
        print(
            f"{r['w']}x{r['h']} {r['preset']:10s} {r['mode']:2s}: bf16/fp32 = {r['samples_s'] / base['samples_s']:.2f}"
        )
    for r in rows:
        if r["preset"] == "bdedepth":
            base = next(
                x
                for x in rows
                if x["preset"] == "monodepth2"
                and all(x[k] == r[k] for k in ("h", "w", "mode", "precision"))
            )
            print(
                f"{r['w']}x{r['h']} {r['mode']:2s} {r['precision']}: bdedepth/monodepth2 step time = "
                f"{base['samples_s'] / r['samples_s']:.2f}x"
            )


if __name__ == "__main__":
    main()
