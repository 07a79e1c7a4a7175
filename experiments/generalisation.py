"""Generalisation (the paper's Tables II-IV in spirit): train on one simulated world, test on
others, against the exact depth.

Monodepth2 and BDEdepth (M, ResNet18) are trained on street and on indoor sequences with the
same budget and seed, then each is scored on three test sets it was not trained on or was:
the street test split (unseen street worlds), a street variant with unseen appearance (cast
shadows, which no training frame has, and twice the colour and light jitter), and the indoor
test split. The street runs are the ablation's ``baseline`` and ``ours`` rows (same budget),
so after ``experiments/ablation.py`` only the indoor runs are trained here.

    python experiments/generalisation.py --jobs 2

Writes ``OUT/generalisation.md`` and ``.json``; completed runs and reports are kept.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from experiments.common import (  # noqa: E402
    add_budget_arguments,
    budget_from_args,
    eval_job,
    generate_if_missing,
    load_metrics,
    mark_if_collapsed,
    row_note,
    run_jobs,
    train_job,
    write_result,
)
from simdepth.io import markdown_table  # noqa: E402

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


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data-root", type=Path, default=Path("data"), help="datasets folder")
    p.add_argument("--street-runs", type=Path, default=Path("runs/ablation"),
                   help="where the street-trained baseline/ours runs are (or go)")  # fmt: skip
    p.add_argument("--out", type=Path, default=Path("runs/generalisation"), help="indoor runs")
    add_budget_arguments(p)
    args = p.parse_args(argv)
    budget = budget_from_args(args)

    data = {name: args.data_root / name for name in DATASETS}
    for name, gen_args in DATASETS.items():
        generate_if_missing(data[name], gen_args)
    roots = {"street": args.street_runs, "indoor": args.out / "indoor"}
    runs = {(w, name): roots[w] / name for w in roots for name, _, _ in MODELS}
    jobs = [
        train_job(f"{title} on {w}", data[w], runs[w, name], opts, budget)
        for w in roots
        for name, title, opts in MODELS
    ]
    run_jobs(jobs, args.jobs)
    reports = {(key, test): runs[key] / f"report_{test}" for key in runs for test, _ in TESTS}
    jobs = [
        eval_job(f"{key[1]} ({key[0]}) on {test}", runs[key], data[test], "sim", rep, args.device)
        for (key, test), rep in reports.items()
    ]
    run_jobs(jobs, args.jobs)

    for (w, _), run in runs.items():
        mark_if_collapsed(run, data[w])
    titles = dict((n, t) for n, t, _ in MODELS)
    header = ["model", "trained on"] + [f"{t}: AbsRel ↓ / δ<1.25 ↑" for _, t in TESTS]
    header.append("note")
    rows, results = [], []
    for train_on, name in runs:
        cells = [titles[name], train_on]
        for test, _ in TESTS:
            m = load_metrics(reports[(train_on, name), test])
            cell = f"{m['abs_rel']:.3f} / {m['delta1']:.3f}"
            cells.append(f"**{cell}**" if test == train_on else cell)
            results.append({"model": name, "trained_on": train_on, "test": test, **m})
        rows.append([*cells, row_note(runs[train_on, name], budget.steps)])
    text = (
        (
            f"Budget: {budget.describe()}; `sim` protocol (median scaling; cap 80 m street, "
            f"10 m indoor). Bold: the test split of the training world.\n\n"
        )
        + "\n".join(markdown_table(header, rows))
        + "\n"
    )
    data = {"budget": budget.__dict__, "results": results}
    write_result(args.out, "generalisation", text, data)
    return 0


if __name__ == "__main__":
    sys.exit(main())
