"""The ablation of the paper's Table V on simulated street data.

Each component of BDEdepth is added alone to the Monodepth2 baseline, and removed alone from
the full method; every row trains with the same budget and seed (M, ResNet18, from random
weights unless ``--train-extra "--pretrained PATH"``) and is scored on the street test split
against the exact depth (``sim`` protocol, median scaling).

On this project's 2-core CPU (the numbers in docs/results.md)::

    python -m experiments.ablation --jobs 2

On a GPU, the same script with a larger budget::

    python -m experiments.ablation --device cuda --threads 0 --steps 20000 --height 192 \\
        --width 640 --batch-size 10 --jobs 1

``--seeds 0 1`` trains every row with each seed (runs in ``OUT/seed{S}/{row}``) and tabulates
mean and standard deviation. Rows already trained to ``--steps`` and reports already written are kept, so a killed run
continues where it stopped; the table goes to ``OUT/ablation.md`` and ``OUT/ablation.json``.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path

from experiments.common import (
    Budget,
    eval_job,
    generate_if_missing,
    last_validation,
    load_metrics,
    mark_if_collapsed,
    nan_mean,
    over_seeds,
    row_note,
    run_jobs,
    seed_cell,
    seeds_text,
    train_job,
    train_minutes,
    write_result,
)
from simdepth.io import markdown_table
from simdepth.options import parse_dataclasses

MD2 = ["--preset", "monodepth2"]
# (run name, row title, train-depth options, the paper's Table V AbsRel on KITTI)
ROWS = [
    ("baseline", "Baseline (Monodepth2)", MD2, 0.115),
    ("baseline_rc", "Baseline + resizing-cropping", [*MD2, "--resize-crop"], 0.108),
    ("baseline_sp", "Baseline + splitting-permuting", [*MD2, "--split-permute"], 0.109),
    ("baseline_fs", "Baseline + full-scale branch", [*MD2, "--full-scale"], 0.112),
    ("baseline_grid", "Baseline + grid decoder", [*MD2, "--decoder", "grid"], 0.111),
    ("ours_no_rc", "Ours w/o resizing-cropping", ["--no-resize-crop"], 0.107),
    ("ours_no_sp", "Ours w/o splitting-permuting", ["--no-split-permute"], 0.106),
    ("ours_no_sd", "Ours w/o self-distillation loss", ["--no-distill"], 0.110),
    (
        "ours_no_dednet",
        "Ours w/o detail-enhanced DepthNet",
        ["--decoder", "unet", "--no-full-scale"],
        0.106,
    ),
    # From random weights the full method ends near flat at the paper's 1e-4 in every seed
    # measured, and trains at 3e-4; every other row trains at 1e-4 (docs/training.md).
    ("ours", "Ours (lr 3e-4)", ["--lr", "3e-4"], 0.102),
]

METRICS = ("abs_rel", "sq_rel", "rmse", "delta1", "dbe_acc", "spread")

STREET = [
    "--scene", "street", "--sequences", "8", "--frames", "100", "--height", "192",
    "--width", "640", "--stereo", "--seed", "0", "--workers", "2",
]  # fmt: skip


@dataclass
class AblationOptions:
    """Where the ablation's data, runs and table go, and which rows and seeds it trains."""

    data: Path = Path("data/street")
    """street dataset"""
    out: Path = Path("runs/ablation")
    """runs and table"""
    rows: list[str] | None = field(default=None, metadata={"nargs": "+"})
    """only these run names"""
    seeds: list[int] | None = field(default=None, metadata={"nargs": "+"})
    """train every row with each (default: --seed)"""
    jobs: int = 1
    """rows trained at the same time"""


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    args, budget = parse_dataclasses(p, AblationOptions, Budget, argv=argv)
    seeds = args.seeds or [budget.seed]
    rows = [r for r in ROWS if args.rows is None or r[0] in args.rows]
    if args.rows and len(rows) != len(args.rows):
        known = ", ".join(r[0] for r in ROWS)
        p.error(f"unknown row in {args.rows}; rows are: {known}")

    generate_if_missing(args.data, STREET)
    runs = {(name, s): args.out / f"seed{s}" / name for name, *_ in rows for s in seeds}
    budgets = {s: replace(budget, seed=s) for s in seeds}
    jobs = [
        train_job(f"{title} (seed {s})", args.data, runs[name, s], opts, budgets[s])
        for s in seeds
        for name, title, opts, _ in rows
    ]
    run_jobs(jobs, args.jobs)
    reports = {key: run / "report_street" for key, run in runs.items()}
    jobs = [
        eval_job(
            f"{name} (seed {s})", runs[name, s], args.data, "sim", reports[name, s], budget.device
        )
        for (name, s) in runs
    ]
    run_jobs(jobs, args.jobs)

    for run in runs.values():
        mark_if_collapsed(run, args.data)
    results = []
    for name, title, opts, paper in rows:
        per_seed = []
        for s in seeds:
            run = runs[name, s]
            per_seed.append(
                {"seed": s, **dict.fromkeys(METRICS, float("nan")), **load_metrics(reports[name, s]), "spread": last_validation(run).get("spread", float("nan")),
                 "train_minutes": train_minutes(run), "note": row_note(run, budget.steps)}
            )  # fmt: skip
        results.append(
            {"name": name, "title": title, "options": opts, "paper_abs_rel": paper, "seeds": per_seed,
             **over_seeds(per_seed, METRICS)}
        )  # fmt: skip

    def cell(r: dict, k: str, digits: int) -> str:
        return seed_cell(r, k, digits, seeds)

    header = [
        "method", "AbsRel ↓", "SqRel ↓", "RMSE ↓", "δ<1.25 ↑", "DBE acc ↓", "depth spread",
        "train min", "paper AbsRel (KITTI)", "note",
    ]  # fmt: skip
    table = [
        [r["title"], cell(r, "abs_rel", 3), cell(r, "sq_rel", 3), cell(r, "rmse", 3),
         cell(r, "delta1", 3), cell(r, "dbe_acc", 2), cell(r, "spread", 2),
         f"{nan_mean([x['train_minutes'] for x in r['seeds']]):.1f}", f"{r['paper_abs_rel']:.3f}",
         "; ".join(f"seed {x['seed']}: {x['note']}" for x in r["seeds"] if x["note"])]
        for r in results
    ]  # fmt: skip
    text = (
        f"Budget: {budget.describe()}; {seeds_text(seeds)}; data {args.data}; `sim` protocol.\n\n"
    )
    text += "\n".join(markdown_table(header, table)) + "\n"
    write_result(
        args.out, "ablation", text, {"budget": budget.__dict__, "seeds": seeds, "rows": results}
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
