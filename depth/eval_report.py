"""The report of an evaluation: ``metrics.json``, ``report.md`` and the figures
(:func:`write_report`; the files are listed in ``depth.eval_depth``)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from depth.evaluation import Evaluation
from depth.figures import example_grid, line_plot, write_png
from simdepth.io import markdown_table

REPORT_VERSION = 1
"""Layout version of ``metrics.json``."""
EXAMPLES_FILE = "examples.png"
CURVE_FILE = "abs_rel_vs_distance.png"


COLUMN_TITLES: dict[str, str] = {
    "abs_rel": "AbsRel ↓",
    "sq_rel": "SqRel ↓",
    "rmse": "RMSE ↓",
    "rmse_log": "RMSE log ↓",
    "log10": "log10 ↓",
    "rmse_log10": "RMSE log10 ↓",
    "delta1": "δ<1.25 ↑",
    "delta2": "δ<1.25² ↑",
    "delta3": "δ<1.25³ ↑",
}
"""Table headings of the metrics (↓ lower is better, ↑ higher)."""

BIN_COLUMNS: tuple[str, ...] = ("abs_rel", "sq_rel", "rmse", "rmse_log", "delta1")
"""Metrics shown per distance bin in ``report.md`` (``metrics.json`` has them all)."""


def _jsonable(x: Any) -> Any:
    """Plain JSON data: NumPy scalars and arrays to Python, non-finite floats to None (an
    infinite cap is "no cap"), tuples to lists."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, int | np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        return float(x) if math.isfinite(x) else None
    if x is None or isinstance(x, str):
        return x
    return str(x)


def _fmt(x: Any, digits: int = 3) -> str:
    return "-" if x is None else f"{float(x):.{digits}f}"


def report_markdown(report: dict[str, Any]) -> str:
    """``report.md`` of a ``metrics.json`` dict."""
    ck, proto, ev = report["checkpoint"], report["protocol"], report["eval"]
    lines = [
        f"# Depth evaluation: `{ck.get('name', 'predictions')}` under `{proto['name']}`",
        "",
        *markdown_table(["", "evaluated"], _setting_rows(report)),
        "",
        *_metric_lines(report),
        *_distance_lines(report),
        *_boundary_lines(report),
        *_figure_lines(report),
        "",
        f"Evaluated in {ev['seconds']:.1f} s. All numbers, per image too, are in `metrics.json`.",
        "",
    ]
    return "\n".join(lines)


def _scale_text(scaling: dict[str, Any]) -> str:
    if scaling["mode"] == "median":
        return (
            f"median scaling per image (ratio median {_fmt(scaling['ratio_median'])}, "
            f"relative spread {_fmt(scaling['ratio_rel_std'])})"
        )
    return (
        f"known scale x{scaling['scale_factor']:g} (no median scaling; median gt/pred "
        f"ratio {_fmt(scaling['ratio_median'])})"
    )


def _setting_rows(report: dict[str, Any]) -> list[list[str]]:
    """The "what was evaluated" table: checkpoint, network, input size, protocol, data, ..."""
    ck, proto, ev = report["checkpoint"], report["protocol"], report["eval"]
    caps = report["caps"]
    max_depth = "none" if caps["max_depth"] is None else f"{caps['max_depth']:g} m"
    clamp = f"[{_fmt(caps['clamp_min'], 3)}, {_fmt(caps['clamp_max'], 1)}] m"
    images = f"{report['n_images']}"
    if ev["skipped"]:
        images += f" ({len(ev['skipped'])} without valid ground truth skipped)"
    setting: list[list[str]] = []
    if ck:  # absent when a predictor other than a checkpoint was scored
        net = ck["network"]
        setting += [
            ["checkpoint", f"`{ck['path']}`"],
            [
                "network",
                f"{net['backbone']} + {net['decoder']} decoder, "
                f"{ck['scale']} depth ({ck['model_type']})",
            ],
        ]
    if "input_size" in ev:
        (in_h, in_w), trained = ev["input_size"], ""
        if ck:
            trained = f" (trained at {ck['train_size'][1]}x{ck['train_size'][0]})"
        setting.append(["input size", f"{in_w}x{in_h}{trained}"])
    setting.append(["protocol", f"`{proto['name']}`: {proto['description']}"])
    if "data" in ev:
        split = f", split `{ev['split']}`" if ev.get("split") else ""
        setting.append(["data", f"`{ev['data']}`{split}"])
    return setting + [
        ["images", images],
        ["scaling", _scale_text(report["scaling"])],
        ["true depth scored", f"{_fmt(caps['min_depth'])} m < gt < {max_depth}"],
        ["prediction clamped to", clamp],
    ]


def _metric_lines(report: dict[str, Any]) -> list[str]:
    columns = report["protocol"]["columns"]
    lines = [
        "## Metrics",
        "",
        "Mean over images (the paper's numbers), in the paper's column order; the second row",
        "pools every pixel.",
        "",
        *markdown_table(
            [""] + [COLUMN_TITLES[c] for c in columns],
            [
                ["mean over images", *(_fmt(report["metrics"][c]) for c in columns)],
                ["pixel-pooled", *(_fmt(report["pooled"][c]) for c in columns)],
            ],
        ),
    ]
    fit = report.get("depth_range") or {}
    if fit.get("slope") is not None:
        lines += [
            "",
            f"Depth-range slope **{_fmt(fit['slope'])}**: the least-squares fit of log predicted",
            "on log true depth over every scored pixel (1: the true depth range at any scale;",
            "below 1 the range is compressed, near things too far and far things too near).",
        ]
    return lines


def _distance_lines(report: dict[str, Any]) -> list[str]:
    if not report.get("bins"):
        return []
    rows = [
        [f"{b['lo']:g}–{b['hi']:g}", str(b["n_pixels"]), str(b["n_images"]),
         *(_fmt(b[c]) for c in BIN_COLUMNS)]
        for b in report["bins"]
    ]  # fmt: skip
    return [
        "",
        "## Errors by distance",
        "",
        "Pixel-pooled over the dataset, by true depth; the scaling is each whole image's.",
        "",
        *markdown_table(
            ["true depth [m]", "pixels", "images", *(COLUMN_TITLES[c] for c in BIN_COLUMNS)], rows
        ),
    ]


def _boundary_lines(report: dict[str, Any]) -> list[str]:
    if not report.get("boundary"):
        return []
    b = report["boundary"]
    return [
        "",
        "## Depth boundaries (iBims-1)",
        "",
        f"Canny edges of the true and predicted depth ({b['edge_space']} space), distances",
        f"truncated at {b['max_dist_px']:g} px; lower is better.",
        "",
        *markdown_table(
            ["accuracy dbe_acc [px]", "completeness dbe_comp [px]", "images with edges"],
            [[_fmt(b["dbe_acc"], 2), _fmt(b["dbe_comp"], 2), str(b["n_images"])]],
        ),
    ]


def _figure_lines(report: dict[str, Any]) -> list[str]:
    figures = report.get("figures", {})
    if not figures:
        return []
    lines = ["", "## Figures", ""]
    if "examples" in figures:
        lines += [
            f"![RGB, true depth, predicted depth, error]({figures['examples']})",
            "",
            "RGB | true depth | predicted depth (scaled as scored) | abs rel error "
            f"(0 to {report['eval']['error_max']:g}; grey: no ground truth). True and predicted "
            "depth of a row share one colour scale.",
            "",
        ]
    if "abs_rel_vs_distance" in figures:
        lines += [f"![abs_rel against distance]({figures['abs_rel_vs_distance']})", ""]
    return lines


def write_report(
    out: str | Path, evaluation: Evaluation, info: dict[str, Any], error_max: float = 0.5
) -> dict[str, Any]:
    """Write ``metrics.json``, ``report.md`` and the figures of ``evaluation`` under ``out``.

    ``info`` holds ``checkpoint`` and ``eval`` dicts (what was evaluated, how); the protocol
    and the numbers come from ``evaluation``. Returns the ``metrics.json`` dict. Every file is
    written atomically (a temporary file, then a rename)."""
    from simdepth.io import atomic_write_text

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    proto = evaluation.protocol
    summary = evaluation.summary()
    figures: dict[str, str] = {}
    if evaluation.examples:
        write_png(out / EXAMPLES_FILE, example_grid(evaluation.examples, error_max))
        figures["examples"] = EXAMPLES_FILE
    curve = summary["abs_rel_by_distance"]
    mean_abs_rel = float(summary["metrics"]["abs_rel"])
    plot = line_plot(
        [(b["lo"] + b["hi"]) / 2 for b in curve],
        [b["abs_rel"] for b in curve],
        x_max=curve[-1]["hi"],
        x_label="true depth [m]",
        y_label="abs_rel",
        title=f"abs_rel against distance: {proto.name}, {summary['n_images']} images",
        hline=(mean_abs_rel, f"mean over images {mean_abs_rel:.3f}"),
    )
    write_png(out / CURVE_FILE, plot)
    figures["abs_rel_vs_distance"] = CURVE_FILE

    report = {
        "report_version": REPORT_VERSION,
        "checkpoint": info.get("checkpoint", {}),
        "protocol": {
            "name": proto.name,
            "description": proto.description,
            "columns": list(proto.columns),
            "official_images": proto.n_images,
        },
        "eval": {
            **info.get("eval", {}),
            "median_scaling": evaluation.config.median_scaling,
            "scale_factor": evaluation.config.scale_factor,
            "bin_edges": list(evaluation.config.bin_edges),
            "boundary": evaluation.config.boundary,
            "error_max": error_max,
            "skipped": evaluation.skipped,
            "seconds": evaluation.seconds,
        },
        **summary,
        "figures": figures,
    }
    report = _jsonable(report)
    text = json.dumps(report, indent=2, ensure_ascii=False, allow_nan=False) + "\n"
    atomic_write_text(out / "metrics.json", text)
    atomic_write_text(out / "report.md", report_markdown(report))
    return report
