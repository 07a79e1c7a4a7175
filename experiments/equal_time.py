"""BDEdepth against Monodepth2 at equal wall clock, on the generated street data.

For each seed, the rows (the two presets, and any ``--variant``) train at the same time for
``--minutes`` of wall clock with one torch thread each, so that they share the machine alike;
each is then scored on the street test split against the exact depth (``sim`` protocol,
median scaling): the metrics, AbsRel per distance band, the depth-boundary errors, the depth
spread of its last validation and the steps it reached in the time.

On this project's 2-core CPU (docs/results.md)::

    python -m experiments.equal_time --minutes 40 --seeds 0 1

``--variant NAME "OPTIONS"`` adds a BDEdepth row with more ``train-depth`` options, e.g.
``--variant ramp "--distill-ramp-steps 500"``. A killed experiment continues where it
stopped: each run resumes with what is left of its time budget, and finished runs and reports
are kept. The table goes to ``OUT/equal_time.md`` and ``OUT/equal_time.json``, the validation
AbsRel of every run against its training minutes to ``OUT/equal_time_curves.png`` (a point
at each epoch's end, and every ``--val-every`` steps besides).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from depth.figures import scatter_plot, write_png
from depth.train import validation_log
from experiments import common
from experiments.ablation import STREET
from experiments.common import PRECISIONS, SIMDEPTH, Budget, Job, collapsed_at, trained_seconds
from simdepth.io import markdown_table
from simdepth.options import parse_dataclasses

# (run name, row title, train-depth options)
ROWS = [
    ("monodepth2", "Monodepth2 (ResNet18 + U-Net)", ["--preset", "monodepth2"]),
    ("bdedepth", "BDEdepth (ResNet18, full-scale + grid, RC + SP + SD)", ["--preset", "bdedepth"]),
]
BANDS = ((0.0, 10.0), (10.0, 20.0), (20.0, 40.0), (40.0, 80.0))
METRICS = ("abs_rel", "sq_rel", "rmse", "delta1", "dbe_acc", "dbe_comp", "spread", "steps")
METRICS += tuple(f"band_{lo:g}_{hi:g}" for lo, hi in BANDS)


@dataclass
class EqualTimeOptions:
    """The data, the wall clock and the training setting every row shares, and more rows."""

    data: Path = Path("data/street")
    """street dataset"""
    out: Path = Path("runs/equal_time")
    """runs and table"""
    minutes: float = 40.0
    """wall clock of every run"""
    seeds: list[int] = field(default_factory=lambda: [0, 1], metadata={"nargs": "+"})
    """training seeds: the rows train once per seed"""
    height: int = 96
    """training height"""
    width: int = 320
    """training width"""
    batch_size: int = 4
    """images per step"""
    precision: str = field(default="auto", metadata={"choices": PRECISIONS})
    """train-depth's precision"""
    threads: int = 1
    """torch threads per run"""
    device: str = "cpu"
    """cpu or cuda"""
    val_every: int = 0
    """train-depth's validations within an epoch, for the curves (0: epoch ends only)"""
    variant: list[list[str]] = field(
        default_factory=list,
        metadata={"nargs": 2, "action": "append", "metavar": ("NAME", "OPTIONS")},
    )
    """another BDEdepth row with these train-depth options (repeatable)"""


def train_args(args: EqualTimeOptions, seed: int) -> list[str]:
    """The budget every row gets: ``--minutes`` of wall clock, no step limit in practice."""
    budget = Budget(
        steps=1_000_000, height=args.height, width=args.width, batch_size=args.batch_size,
        precision=args.precision, threads=args.threads, device=args.device, seed=seed,
        train_extra=f"--time-budget-min {args.minutes} --val-every {args.val_every}",
    )  # fmt: skip
    return ["--mode", "M", *budget.train_args()]


def timed_train_job(
    name: str, data: Path, run: Path, opts: list[str], args: EqualTimeOptions, seed: int
):
    """The ``train-depth`` command of one row, or None when it has trained its minutes."""
    if trained_seconds(run) >= args.minutes * 60 or collapsed_at(run) is not None:
        return None
    argv = [*SIMDEPTH, "train-depth", "--data", str(data), "--out", str(run)]
    argv += [*opts, *train_args(args, seed)]
    if (run / "last.pth").exists():
        argv.append("--resume")
    elif run.exists() and (run / "config.json").is_file():
        shutil.rmtree(run)  # ours, killed before its first checkpoint: nothing to keep
    return Job(name, argv, run.parent / f"{run.name}.log", run=run)


def band_metrics(report: Path) -> dict:
    """AbsRel of each distance band of ``BANDS`` from the report's ``bins``."""
    bins = json.loads((report / "metrics.json").read_text()).get("bins") or []
    out = {}
    for lo, hi in BANDS:
        hit = [b for b in bins if (b["lo"], b["hi"]) == (lo, hi)]
        out[f"band_{lo:g}_{hi:g}"] = hit[0]["abs_rel"] if hit else float("nan")
    return out


def validation_curve(run: Path) -> list[tuple[float, float]]:
    """(training minutes, validation AbsRel) at each validation of ``run``. The minutes are the
    ``train_seconds`` of the ``log.jsonl`` line; a run from before ``train-depth`` logged them
    takes the time of its TensorBoard ``val/abs_rel`` event since the run's first event (a
    resumed run's event files one after the other, the pause between them left out)."""
    rows = validation_log(run)
    if all("train_seconds" in r for r in rows):
        return [(r["train_seconds"] / 60, r["abs_rel"]) for r in rows]
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    curve, before = [], 0.0  # before: seconds in the earlier event files
    for events in sorted((run / "tb").glob("events.out.tfevents.*")):
        acc = EventAccumulator(str(events), size_guidance={"scalars": 0})
        acc.Reload()
        tags = acc.Tags()["scalars"]
        if not tags:
            continue
        times = [e.wall_time for t in tags for e in acc.Scalars(t)]
        t0 = min(times) - before
        if "val/abs_rel" in tags:
            curve += [((e.wall_time - t0) / 60, e.value) for e in acc.Scalars("val/abs_rel")]
        before = max(times) - t0
    return curve


def curve_figure(curves: dict[str, list[tuple[float, float]]], minutes: float) -> np.ndarray:
    """Validation AbsRel against training minutes, a joined series per run."""
    y_top = max([y for c in curves.values() for _, y in c] or [1.0])
    minutes = max([minutes] + [x for c in curves.values() for x, _ in c])
    series = [(name, [(x, y, "") for x, y in c]) for name, c in curves.items()]
    return scatter_plot(
        series, x_max=minutes, y_max=float(np.ceil(y_top * 11) / 10), x_label="training minutes",
        y_label="val AbsRel", title="Validation AbsRel during the equal-time runs", joined=True,
    )  # fmt: skip


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    (args,) = parse_dataclasses(p, EqualTimeOptions, argv=argv)
    if args.minutes <= 0:
        p.error(f"--minutes must be positive, got {args.minutes}")
    rows = list(ROWS)
    for name, opts in args.variant:
        if not name.isidentifier() or name in {r[0] for r in rows}:
            p.error(f"--variant name {name!r} must be a new identifier (rows: {rows})")
        rows.append((name, f"BDEdepth, {opts}", ["--preset", "bdedepth", *opts.split()]))

    common.generate_if_missing(args.data, STREET)
    runs = {(name, s): args.out / f"seed{s}" / name for name, *_ in rows for s in args.seeds}
    for s in args.seeds:  # the rows of a seed share the machine for the same minutes
        jobs = [
            timed_train_job(f"{title} (seed {s})", args.data, runs[name, s], opts, args, s)
            for name, title, opts in rows
        ]
        if any(jobs) and not all(jobs):
            print(
                f"seed {s}: some rows already trained their minutes; the others train alone, "
                "with more of the machine than their rivals had",
                flush=True,
            )
        common.run_jobs(jobs, len(rows))
    reports = {key: run / "report_street" for key, run in runs.items()}
    common.run_jobs([common.eval_job(f"{n} (seed {s})", runs[n, s], args.data, "sim", reports[n, s],
                       args.device) for (n, s) in runs], 1)  # fmt: skip

    results = []
    for name, title, opts in rows:
        per_seed = []
        for s in args.seeds:
            run = runs[name, s]
            common.mark_if_collapsed(run, args.data)
            val = common.last_validation(run)
            per_seed.append(
                {"seed": s, **dict.fromkeys(METRICS, float("nan")), **common.load_metrics(reports[name, s]),
                 **band_metrics(reports[name, s]), "spread": val.get("spread", float("nan")),
                 "steps": val.get("step", float("nan")),
                 "minutes": trained_seconds(run) / 60, "note": common.row_note(run, 0)}
            )  # fmt: skip
        results.append(
            {"name": name, "title": title, "options": opts, "seeds": per_seed,
             **common.over_seeds(per_seed, METRICS)}
        )  # fmt: skip

    def cell(r: dict, k: str, digits: int) -> str:
        return common.seed_cell(r, k, digits, args.seeds)

    bands = [f"band_{lo:g}_{hi:g}" for lo, hi in BANDS]
    header = ["model", "steps", "AbsRel ↓", "SqRel ↓", "RMSE ↓", "δ<1.25 ↑",
              *(f"{lo:g}–{hi:g} m" for lo, hi in BANDS), "DBE acc ↓", "DBE comp ↓",
              "depth spread", "note"]  # fmt: skip
    table = [
        [r["title"], cell(r, "steps", 0), cell(r, "abs_rel", 3), cell(r, "sq_rel", 3),
         cell(r, "rmse", 3), cell(r, "delta1", 3), *(cell(r, b, 3) for b in bands),
         cell(r, "dbe_acc", 2), cell(r, "dbe_comp", 2), cell(r, "spread", 2),
         "; ".join(f"seed {x['seed']}: {x['note']}" for x in r["seeds"] if x["note"])]
        for r in results
    ]  # fmt: skip
    text = (
        f"Budget: {args.minutes:g} minutes of wall clock per run, the rows of a seed at the "
        f"same time, {args.threads} thread(s) each; {args.width}x{args.height}, batch "
        f"{args.batch_size}, {args.precision}, M, {args.device}; {common.seeds_text(args.seeds)}; data "
        f"{args.data}; `sim` protocol, median scaling.\n\n"
    )
    text += "\n".join(markdown_table(header, table)) + "\n"
    curves = {f"{n} seed {s}": validation_curve(runs[n, s]) for (n, s) in runs}
    if any(curves.values()):
        write_png(args.out / "equal_time_curves.png", curve_figure(curves, args.minutes))
        text += "\n![validation AbsRel against training minutes](equal_time_curves.png)\n"
    common.write_result(args.out, "equal_time", text, {"args": asdict(args) | {"data": str(args.data),
                 "out": str(args.out)}, "seeds": args.seeds, "rows": results})  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
