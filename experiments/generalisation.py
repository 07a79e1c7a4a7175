"""Generalisation (the paper's Tables II-IV in spirit): train on one simulated world, test on
others, against the exact depth.

Monodepth2 and BDEdepth (M, ResNet18) are trained on street and on indoor sequences with the
same budget and seed, then each is scored on three test sets it was not trained on or was:
the street test split (unseen street worlds), a street variant with unseen appearance (cast
shadows, which no training frame has, and twice the colour and light jitter), and the indoor
test split. The street runs are the ablation's ``baseline`` and ``ours`` rows (same budget),
so after ``python -m experiments.ablation`` only the indoor runs are trained here.

    python -m experiments.generalisation --jobs 2

Writes ``OUT/generalisation.md`` and ``.json``; completed runs and reports are kept.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

from experiments import common
from experiments.common import Budget
from simdepth.io import markdown_table
from simdepth.options import parse_dataclasses

MODELS = [
    ("baseline", "Monodepth2", ["--preset", "monodepth2"]),
    ("ours", "BDEdepth", ["--lr", "3e-4"]),
]  # as the ablation's rows

DATASETS = {
    "street": [
        "--scene", "street", "--sequences", "8", "--frames", "100", "--height", "192",
        "--width", "640", "--stereo", "--seed", "0", "--workers", "2",
    ],
    "street_variant": [
        "--scene", "street", "--sequences", "3", "--val-sequences", "0",
        "--test-sequences", "2", "--frames", "100", "--height", "192", "--width", "640",
        "--seed", "7", "--shadows", "--color-jitter", "0.6", "--light-jitter", "0.6",
    ],
    "indoor": [
        "--scene", "indoor", "--sequences", "8", "--frames", "100", "--height", "128",
        "--width", "384", "--seed", "3",
    ],
}  # fmt: skip
TESTS = [
    ("street", "street test"),
    ("street_variant", "street, unseen appearance"),
    ("indoor", "indoor test"),
]


@dataclass
class GeneralisationOptions:
    """Where the datasets, the street-trained runs and the indoor runs are (or go)."""

    data_root: Path = Path("data")
    """datasets folder"""
    street_runs: Path = Path("runs/ablation")
    """where the street-trained baseline/ours runs are (or go)"""
    out: Path = Path("runs/generalisation")
    """indoor runs"""
    jobs: int = 1
    """rows trained at the same time"""


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    args, budget = parse_dataclasses(p, GeneralisationOptions, Budget, argv=argv)

    data = {name: args.data_root / name for name in DATASETS}
    for name, gen_args in DATASETS.items():
        common.generate_if_missing(data[name], gen_args)
    roots = {"street": args.street_runs, "indoor": args.out / "indoor"}
    runs = {(w, name): roots[w] / name for w in roots for name, _, _ in MODELS}
    jobs = [
        common.train_job(f"{title} on {w}", data[w], runs[w, name], opts, budget)
        for w in roots
        for name, title, opts in MODELS
    ]
    common.run_jobs(jobs, args.jobs)
    reports = {(key, test): runs[key] / f"report_{test}" for key in runs for test, _ in TESTS}
    jobs = [
        common.eval_job(
            f"{key[1]} ({key[0]}) on {test}", runs[key], data[test], "sim", rep, budget.device
        )
        for (key, test), rep in reports.items()
    ]
    common.run_jobs(jobs, args.jobs)

    for (w, _), run in runs.items():
        common.mark_if_collapsed(run, data[w])
    titles = dict((n, t) for n, t, _ in MODELS)
    header = ["model", "trained on"] + [f"{t}: AbsRel ↓ / δ<1.25 ↑" for _, t in TESTS]
    header.append("note")
    rows, results = [], []
    for train_on, name in runs:
        cells = [titles[name], train_on]
        for test, _ in TESTS:
            m = common.load_metrics(reports[(train_on, name), test])
            cell = f"{m['abs_rel']:.3f} / {m['delta1']:.3f}"
            cells.append(f"**{cell}**" if test == train_on else cell)
            results.append({"model": name, "trained_on": train_on, "test": test, **m})
        rows.append([*cells, common.row_note(runs[train_on, name], budget.steps)])
    text = (
        (
            f"Budget: {budget.describe()}; `sim` protocol (median scaling; cap 80 m street, "
            f"10 m indoor). Bold: the test split of the training world.\n\n"
        )
        + "\n".join(markdown_table(header, rows))
        + "\n"
    )
    data = {"budget": budget.__dict__, "results": results}
    common.write_result(args.out, "generalisation", text, data)
    return 0


if __name__ == "__main__":
    sys.exit(main())
