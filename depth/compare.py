"""``simdepth compare``: several ``eval-depth`` reports side by side, as the paper's Table I.

    simdepth compare reports/baseline reports/full --out docs/compare.md

Rows are reports (name, checkpoint, protocol, scaling, input size, images), columns the
metrics in the paper's order (the union of the reports' protocol columns); the best value of
each column is bold. Reports under different protocols are listed with a warning: their
numbers are not comparable.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from depth.eval_report import COLUMN_TITLES
from depth.metrics import HIGHER_IS_BETTER
from simdepth.errors import UserError
from simdepth.io import markdown_table


@dataclass
class CompareOptions:
    """The options of ``simdepth compare`` (beside its positional ``REPORT``s)."""

    out: Path | None = None
    """also write the table here (.md)"""
    names: list[str] | None = field(default=None, metadata={"nargs": "+", "metavar": "NAME"})
    """row names, one per report (default: the report folders' names)"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from simdepth.options import add_dataclass_arguments

    parser.add_argument(
        "reports",
        nargs="+",
        type=Path,
        metavar="REPORT",
        help="eval-depth report folders (or their metrics.json)",
    )
    add_dataclass_arguments(parser, CompareOptions)


def load_report(path: str | Path) -> tuple[Path, dict[str, Any]]:
    """``(metrics.json path, its dict)`` of a report folder or file."""
    p = Path(path)
    file = p / "metrics.json" if p.is_dir() else p
    if not file.is_file():
        raise UserError(f"{path}: no eval-depth report here (expected {file})")
    try:
        report = json.loads(file.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise UserError(f"{file}: not a readable metrics.json ({err})") from None
    if not isinstance(report, dict):
        raise UserError(f"{file}: not an eval-depth report (not a JSON object)")
    missing = [k for k in ("metrics", "protocol", "checkpoint", "n_images") if k not in report]
    if missing:
        raise UserError(f"{file}: not an eval-depth report (missing {', '.join(missing)})")
    return file, report


def _columns(reports: list[dict[str, Any]]) -> list[str]:
    """The union of the reports' protocol columns, in the order they first appear."""
    cols: list[str] = []
    for r in reports:
        for c in r["protocol"].get("columns", []):
            if c not in cols:
                cols.append(c)
    return cols


def _best(values: list[float | None], column: str) -> float | None:
    present = [v for v in values if v is not None]
    if len(present) < 2:
        return None
    return max(present) if column in HIGHER_IS_BETTER else min(present)


def _scaling(report: dict[str, Any]) -> str:
    s = report.get("scaling", {})
    if s.get("mode") == "median":
        return "median"
    return f"x{s.get('scale_factor', 1.0):g}"


def comparison_table(named: list[tuple[str, dict[str, Any]]]) -> str:
    """The Markdown table of ``(row name, report dict)`` pairs (with a note when the reports'
    protocols differ)."""
    reports = [r for _, r in named]
    columns = _columns(reports)
    best = {c: _best([r["metrics"].get(c) for r in reports], c) for c in columns}
    header = ["report", "checkpoint", "protocol", "scaling", "input", "images"]
    header += [COLUMN_TITLES.get(c, c) for c in columns]
    rows = []
    for name, r in named:
        size = r.get("eval", {}).get("input_size")
        cells = [
            name,
            f"`{r['checkpoint'].get('name', '?')}`",
            r["protocol"].get("name", "?"),
            _scaling(r),
            f"{size[1]}x{size[0]}" if size else "-",
            str(r["n_images"]),
        ]
        for c in columns:
            v = r["metrics"].get(c)
            text = "-" if v is None else f"{float(v):.3f}"
            bold = v is not None and v == best[c]  # ties are all bold
            cells.append(f"**{text}**" if bold else text)
        rows.append(cells)
    lines = markdown_table(header, rows)
    protocols = sorted({r["protocol"].get("name", "?") for r in reports})
    if len(protocols) > 1:
        lines += [
            "",
            f"Warning: these reports use different protocols ({', '.join(protocols)}); "
            "their numbers are not comparable.",
        ]
    lines += ["", "Mean over images; ↓ lower is better, ↑ higher; best of each column in bold."]
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    if args.names is not None and len(args.names) != len(args.reports):
        raise UserError(f"--names gives {len(args.names)} names for {len(args.reports)} reports")
    loaded = [load_report(p) for p in args.reports]
    if args.names is not None:
        names = list(args.names)
    else:
        names = [f.parent.name for f, _ in loaded]
        if len(set(names)) < len(names):  # same folder names: fall back to the paths
            names = [str(f.parent) for f, _ in loaded]
    table = comparison_table([(n, r) for n, (_, r) in zip(names, loaded, strict=True)])
    print(table, end="")
    if args.out is not None:
        from simdepth.io import atomic_write_text

        atomic_write_text(args.out, table)
        print(f"written to {args.out}")
    return 0
