"""``simdepth eval-depth``: score a depth checkpoint under a named protocol and write a report.

    simdepth eval-depth --checkpoint run/best.pth --data data/street --protocol sim --out rep

``REPORT/`` then holds:

==========================  ====================================================================
``metrics.json``            the :class:`~depth.metrics.MetricAccumulator` summary (mean over
                            images, pixel-pooled, scaling ratios, caps, distance bins, boundary
                            errors, per-image values with names), the abs_rel curve over fine
                            distance bins, and what was evaluated (checkpoint, protocol, options)
``report.md``               the metrics in the paper's column order, the distance-bin and
                            boundary tables, the figures
``examples.png``            RGB | true depth | predicted depth | abs rel error, ``--figures`` rows
``abs_rel_vs_distance.png`` abs_rel of the fine distance bins against true depth
==========================  ====================================================================

The evaluation core, :func:`evaluate`, takes any ``predict(rgb) -> depth`` callable, so the same
code path scores a checkpoint, another method's predictions, or the exact depth itself.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from depth.figures import Example, example_grid, line_plot, write_png
from depth.metrics import MetricAccumulator, MetricConfig, evaluate_image, valid_mask
from depth.protocols import Protocol, apply_crop, get_protocol, protocol_names
from envs.errors import UserError

REPORT_VERSION = 1
"""Layout version of ``metrics.json``."""
CURVE_BINS = 40
"""Equal-width distance bins of the abs_rel curve, from 0 to the protocol's cap."""
EXAMPLES_FILE = "examples.png"
CURVE_FILE = "abs_rel_vs_distance.png"

Predictor = Callable[[np.ndarray], np.ndarray]
"""``predict(rgb)``: a ``(H, W, 3)`` uint8 network input -> its ``(h, w)`` depth [m] (any size;
the protocol resizes it to the ground truth)."""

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


# --------------------------------------------------------------------------------------------
# The evaluation core


@dataclass
class EvalSample:
    """One test image as a reader gives it: uncropped RGB and true depth [m], 0 = none."""

    name: str
    rgb: np.ndarray
    depth: np.ndarray


def sim_samples(ds: Any, entries: Iterable[tuple[str, int, str]]) -> Iterator[EvalSample]:
    """The ``(sequence, index, side)`` entries of a generated dataset (``SimDataset``) as
    samples, read one at a time."""
    for seq, i, side in entries:
        yield EvalSample(f"{seq} {i} {side}", ds.rgb(seq, i, side), ds.depth(seq, i, side))


@dataclass
class Evaluation:
    """What :func:`evaluate` measured."""

    protocol: Protocol
    config: MetricConfig
    accumulator: MetricAccumulator
    """One result per scored image, under ``config``."""
    curve: MetricAccumulator
    """The same images over :data:`CURVE_BINS` fine distance bins (no boundary errors)."""
    names: list[str] = field(default_factory=list)
    """Names of the scored images, in the accumulator's order."""
    skipped: list[str] = field(default_factory=list)
    """Images without a single valid true-depth pixel (nothing to score)."""
    examples: list[Example] = field(default_factory=list)
    seconds: float = 0.0

    def summary(self) -> dict[str, Any]:
        """The accumulator's summary with image names in ``per_image``, and the abs_rel curve."""
        out = self.accumulator.summary(per_image=True)
        for entry, name in zip(out["per_image"], self.names, strict=True):
            entry["name"] = name
        out["abs_rel_by_distance"] = [
            {k: b[k] for k in ("lo", "hi", "n_pixels", "n_images", "abs_rel")}
            for b in self.curve.summary()["bins"]
        ]
        return out


def curve_edges(protocol: Protocol) -> tuple[float, ...]:
    """Edges of the abs_rel curve's bins: 0 to the true-depth cap (the clamp when the protocol
    has no cap, as ``kitti-benchmark``)."""
    cap = protocol.max_depth if math.isfinite(protocol.max_depth) else protocol.clamp_max
    if cap is None or not math.isfinite(cap):
        raise ValueError(f"protocol {protocol.name} has neither a depth cap nor a clamp")
    return tuple(float(e) for e in np.linspace(0.0, cap, CURVE_BINS + 1))


def _rgb_region(image: np.ndarray, gt_hw: tuple[int, int], protocol: Protocol) -> np.ndarray:
    """The part of the network input that the scored region (``eval_crop`` of the ``gt_hw``
    true depth) covers, at the input's own resolution."""
    if protocol.eval_crop is None:
        return image
    rows, cols = protocol.eval_crop.slices(gt_hw)
    r0, r1, _ = rows.indices(gt_hw[0])
    c0, c1, _ = cols.indices(gt_hw[1])
    h, w = image.shape[:2]
    return image[
        round(r0 * h / gt_hw[0]) : round(r1 * h / gt_hw[0]),
        round(c0 * w / gt_hw[1]) : round(c1 * w / gt_hw[1]),
    ]


def scaled_prediction(pred: np.ndarray, ratio: float, config: MetricConfig) -> np.ndarray:
    """The prediction as :func:`depth.metrics.evaluate_image` scores it: known scale, median
    ratio when median scaling, clamp."""
    p = pred * config.scale_factor
    if config.median_scaling:
        p = p * ratio
    if config.clamp_min is not None or config.clamp_max is not None:
        p = np.clip(p, config.clamp_min, config.clamp_max)
    return p


def _example_indices(total: int, n: int) -> set[int]:
    """Indices of the ``n`` images drawn, spread evenly over a run of ``total``."""
    if n <= 0:
        return set()
    if total <= n:
        return set(range(n))
    return {int(i) for i in np.round(np.linspace(0, total - 1, n))}


def evaluate(
    samples: Iterable[EvalSample],
    predict: Predictor,
    protocol: Protocol,
    config: MetricConfig,
    *,
    input_size: tuple[int, int] | None = None,
    n_examples: int = 4,
    total: int | None = None,
    progress: bool = True,
) -> Evaluation:
    """Score ``predict`` on ``samples`` under ``protocol``.

    Per image: :meth:`Protocol.prepare_image` (crop, resize to ``input_size``; None keeps the
    image's size) -> ``predict`` -> :meth:`Protocol.prepare` (resize to the true depth, crops)
    -> :func:`depth.metrics.evaluate_image` with ``config``. Images without valid true depth are
    skipped and listed. ``total`` sizes the progress bar and spreads the ``n_examples`` figure
    rows over the run.
    """
    from tqdm import tqdm

    acc = MetricAccumulator(config)
    curve = MetricAccumulator(replace(config, bin_edges=curve_edges(protocol), boundary=False))
    result = Evaluation(protocol, config, acc, curve)
    drawn = _example_indices(total, n_examples) if total is not None else None
    start = time.perf_counter()
    bar = tqdm(
        samples, total=total, desc=f"eval-depth {protocol.name}", unit="img", disable=not progress
    )
    for index, sample in enumerate(bar):
        image = protocol.prepare_image(sample.rgb, input_size)
        pred = np.asarray(predict(image), dtype=np.float64)
        if pred.ndim != 2:
            raise ValueError(f"{sample.name}: predict must return (h, w) depth, got {pred.shape}")
        gt, p = protocol.prepare(sample.depth, pred)
        valid = valid_mask(gt, config.min_depth, config.max_depth)
        if not valid.any():
            result.skipped.append(sample.name)
            continue
        try:
            scored = evaluate_image(gt, p, config)
        except ValueError as err:
            raise ValueError(f"{sample.name}: {err}") from None
        acc.add_result(scored)
        curve.add_result(evaluate_image(gt, p, curve.config))
        result.names.append(sample.name)
        if (index in drawn) if drawn is not None else len(result.examples) < n_examples:
            gt_hw = apply_crop(np.asarray(sample.depth), protocol.gt_crop).shape[:2]
            result.examples.append(
                Example(
                    name=sample.name,
                    rgb=_rgb_region(image, gt_hw, protocol),
                    gt=gt,
                    pred=scaled_prediction(p, scored.ratio, config),
                    valid=valid,
                )
            )
        bar.set_postfix(abs_rel=f"{float(scored.metrics['abs_rel']):.3f}", refresh=False)
    bar.close()
    result.seconds = time.perf_counter() - start
    if not len(acc):
        raise ValueError("no image had valid ground truth; nothing was scored")
    return result


# --------------------------------------------------------------------------------------------
# Report files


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


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """The lines of a Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(r) + " |" for r in rows]


def report_markdown(report: dict[str, Any]) -> str:
    """``report.md`` of a ``metrics.json`` dict."""
    ck, proto, ev = report["checkpoint"], report["protocol"], report["eval"]
    columns = proto["columns"]
    scaling = report["scaling"]
    if scaling["mode"] == "median":
        scale_text = (
            f"median scaling per image (ratio median {_fmt(scaling['ratio_median'])}, "
            f"relative spread {_fmt(scaling['ratio_rel_std'])})"
        )
    else:
        scale_text = (
            f"known scale x{scaling['scale_factor']:g} (no median scaling; median gt/pred "
            f"ratio {_fmt(scaling['ratio_median'])})"
        )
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
    setting += [
        ["images", images],
        ["scaling", scale_text],
        ["true depth scored", f"{_fmt(caps['min_depth'])} m < gt < {max_depth}"],
        ["prediction clamped to", clamp],
    ]
    lines = [
        f"# Depth evaluation: `{ck.get('name', 'predictions')}` under `{proto['name']}`",
        "",
        *markdown_table(["", "evaluated"], setting),
        "",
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
    if report.get("bins"):
        lines += [
            "",
            "## Errors by distance",
            "",
            "Pixel-pooled over the dataset, by true depth; the scaling is each whole image's.",
            "",
            *markdown_table(
                ["true depth [m]", "pixels", "images", *(COLUMN_TITLES[c] for c in BIN_COLUMNS)],
                [
                    [
                        f"{b['lo']:g}–{b['hi']:g}",
                        str(b["n_pixels"]),
                        str(b["n_images"]),
                        *(_fmt(b[c]) for c in BIN_COLUMNS),
                    ]
                    for b in report["bins"]
                ],
            ),
        ]
    if report.get("boundary"):
        b = report["boundary"]
        lines += [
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
    figures = report.get("figures", {})
    if figures:
        lines += ["", "## Figures", ""]
        if "examples" in figures:
            lines += [
                f"![RGB, true depth, predicted depth, error]({figures['examples']})",
                "",
                "RGB | true depth | predicted depth (scaled as scored) | abs rel error "
                f"(0 to {ev['error_max']:g}; grey: no ground truth). True and predicted depth "
                "of a row share one colour scale.",
                "",
            ]
        if "abs_rel_vs_distance" in figures:
            lines += [f"![abs_rel against distance]({figures['abs_rel_vs_distance']})", ""]
    lines += [
        "",
        f"Evaluated in {ev['seconds']:.1f} s. All numbers, per image too, are in `metrics.json`.",
        "",
    ]
    return "\n".join(lines)


def write_report(
    out: str | Path, evaluation: Evaluation, info: dict[str, Any], error_max: float = 0.5
) -> dict[str, Any]:
    """Write ``metrics.json``, ``report.md`` and the figures of ``evaluation`` under ``out``.

    ``info`` holds ``checkpoint`` and ``eval`` dicts (what was evaluated, how); the protocol
    and the numbers come from ``evaluation``. Returns the ``metrics.json`` dict. Every file is
    written atomically (a temporary file, then a rename)."""
    from envs.io import atomic_write_text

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


# --------------------------------------------------------------------------------------------
# Data sources


def _guarded(samples: Iterator[EvalSample], what: str) -> Iterator[EvalSample]:
    """``samples`` with read errors of the readers turned into one clear :class:`UserError`."""
    while True:
        try:
            sample = next(samples)
        except StopIteration:
            return
        except (FileNotFoundError, OSError, ValueError, KeyError) as err:
            raise UserError(f"reading {what}: {err}") from None
        yield sample


def _real(samples: Iterator[Any]) -> Iterator[EvalSample]:
    for s in samples:
        yield EvalSample(s.name, s.rgb, s.depth)


@dataclass
class DataSource:
    """The images of a ``--data`` folder under a protocol."""

    protocol: Protocol
    samples: Iterator[EvalSample]
    total: int | None
    """Number of images, when known before reading them."""
    split: str | None = None


def _need_file(path: Path | None, option: str, protocol: str) -> Path:
    if path is None:
        raise UserError(f"--protocol {protocol} needs {option}")
    if not path.exists():
        raise UserError(f"{option} {path}: no such file or folder")
    return path


def _refuse(args: argparse.Namespace, protocol: str, *options: str) -> None:
    """Options the protocol does not use are errors, not silently ignored."""
    for opt in options:
        if getattr(args, opt.lstrip("-").replace("-", "_")) is not None:
            raise UserError(f"{opt} is not used by --protocol {protocol}")


def open_data(args: argparse.Namespace) -> DataSource:
    """The protocol and the samples of ``args.data`` for ``args.protocol``."""
    name, root = args.protocol, Path(args.data)
    if not root.exists():
        raise UserError(f"--data {root}: no such file or folder")
    if name.startswith("sim"):
        from envs.dataset import DatasetError, SimDataset

        _refuse(args, name, "--split-file", "--gt")
        try:
            ds = SimDataset(root)
            protocol = get_protocol(name, ds.scene)
            split = args.split or "test"
            entries = ds.split(split)
        except (DatasetError, ValueError) as err:
            raise UserError(str(err)) from None
        if not entries:
            raise UserError(f"split {split!r} of {root} is empty")
        samples = sim_samples(ds, entries)
        return DataSource(protocol, _guarded(samples, str(root)), len(entries), split)

    protocol = get_protocol(name)
    if name in ("kitti-eigen", "kitti-benchmark"):
        from depth.readers.kitti import iter_kitti, read_split_file

        _refuse(args, name, "--split")
        split_file = _need_file(args.split_file, "--split-file", name)
        total = len(read_split_file(split_file))
        if name == "kitti-eigen":
            gt_kind = "npz" if args.gt is not None else "velodyne"
            gt_path = args.gt
        else:
            gt_kind, gt_path = "improved", args.gt or root
        if args.gt is not None and not args.gt.exists():
            raise UserError(f"--gt {args.gt}: no such file or folder")
        try:
            it = iter_kitti(root, split_file, gt=gt_kind, gt_path=gt_path)
        except ValueError as err:
            raise UserError(str(err)) from None
    elif name == "make3d":
        from depth.readers.make3d import iter_make3d, make3d_names

        _refuse(args, name, "--split", "--gt")
        if args.split_file is not None:
            _need_file(args.split_file, "--split-file", name)
        total = len(make3d_names(root, args.split_file))
        if not total:
            raise UserError(f"--data {root}: no Test134/img-*.jpg (not a Make3D folder?)")
        it = iter_make3d(root, args.split_file)
    elif name == "nyuv2":
        from depth.readers.nyuv2 import iter_nyuv2

        _refuse(args, name, "--split", "--gt")
        if args.split_file is not None:
            _need_file(args.split_file, "--split-file", name)
        try:
            it = iter_nyuv2(root, args.split_file)
        except (FileNotFoundError, ValueError, ImportError) as err:
            raise UserError(str(err)) from None
        total = None
    elif name == "cityscapes":
        from depth.readers.cityscapes import iter_cityscapes, read_cityscapes_split

        split_file = _need_file(args.split_file, "--split-file", name)
        if args.gt is not None and not args.gt.exists():
            raise UserError(f"--gt {args.gt}: no such folder")
        total = len(read_cityscapes_split(split_file))
        it = iter_cityscapes(root, split_file, gt_dir=args.gt, split=args.split or "test")
    else:
        raise UserError(f"--protocol {name} has no data reader")
    return DataSource(protocol, _guarded(_real(it), f"{name} data in {root}"), total, args.split)


# --------------------------------------------------------------------------------------------
# Command line


def parse_size(text: str) -> tuple[int, int]:
    """``"HxW"`` (e.g. ``192x640``) -> ``(H, W)``."""
    parts = text.lower().split("x")
    try:
        h, w = (int(p) for p in parts)
    except ValueError:
        raise UserError(f"--input-size must read HxW, e.g. 192x640; got {text!r}") from None
    if h < 32 or w < 32:
        raise UserError(f"--input-size {text}: each side must be at least 32 px")
    return h, w


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--checkpoint",
        type=Path,
        required=True,
        metavar="CKPT",
        help="a depth checkpoint file, or the name of a shipped model",
    )
    parser.add_argument(
        "--data",
        type=Path,
        required=True,
        metavar="DIR",
        help="a generated dataset (sim) or the real dataset's root (NYUv2: also its .mat file)",
    )
    parser.add_argument(
        "--protocol", required=True, metavar="NAME", help=f"one of: {', '.join(protocol_names())}"
    )
    parser.add_argument("--out", type=Path, required=True, metavar="REPORT", help="report folder")
    parser.add_argument(
        "--input-size",
        metavar="HxW",
        default=None,
        help="run the network at this size instead of its training size (paper Table VI)",
    )
    parser.add_argument(
        "--median-scaling",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="median-scale each prediction; default: the protocol's rule (yes for relative-"
        "scale M models, no for metric ones; yes for every model on nyuv2)",
    )
    parser.add_argument(
        "--scale-factor",
        type=float,
        default=1.0,
        help="known scale applied to every prediction first (1 for metric models)",
    )
    parser.add_argument(
        "--max-images", type=int, default=None, metavar="N", help="score only the first N images"
    )
    parser.add_argument(
        "--split", default=None, help="sim: which split (default test); cityscapes: folder split"
    )
    parser.add_argument(
        "--split-file",
        type=Path,
        default=None,
        help="kitti-*, cityscapes: the split file (required); make3d: image names (optional); "
        "nyuv2: splits.mat for the labelled .mat",
    )
    parser.add_argument(
        "--gt",
        type=Path,
        default=None,
        help="kitti-eigen: gt_depths.npz from export-kitti-gt (default: project the velodyne "
        "scans); kitti-benchmark: folder of the improved ground truth (default --data); "
        "cityscapes: folder of ManyDepth's NNN_depth.npy",
    )
    parser.add_argument("--figures", type=int, default=4, help="example rows in examples.png")
    parser.add_argument(
        "--error-max", type=float, default=0.5, help="abs rel error at the top of the error map"
    )
    parser.add_argument("--device", default="cpu", help="torch device, e.g. cpu or cuda")
    parser.add_argument(
        "--progress", action=argparse.BooleanOptionalAction, default=True, help="progress bar"
    )


def _load_estimator(args: argparse.Namespace, input_size: tuple[int, int] | None) -> Any:
    import torch

    from depth.estimator import DepthEstimator
    from depth.networks.weights import CheckpointError

    try:
        device = torch.device(args.device)
    except (RuntimeError, ValueError):
        raise UserError(f"not a torch device: {args.device!r} (try cpu or cuda)") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise UserError("--device cuda given, but no CUDA device is available here")
    from depth.pretrained import looks_like_a_name

    name = looks_like_a_name(str(args.checkpoint))
    if not name and not args.checkpoint.is_file():
        raise UserError(f"--checkpoint {args.checkpoint}: not found")
    try:
        return DepthEstimator.from_checkpoint(args.checkpoint, device, input_size=input_size)
    except CheckpointError as err:
        raise UserError(str(err)) from None


def checkpoint_info(path: Path, est: Any) -> dict[str, Any]:
    """What ``metrics.json`` records about the evaluated checkpoint."""
    meta = est.meta
    return {
        "path": str(path),
        "name": path.stem,
        "scale": est.scale,
        "model_type": model_type(est.scale),
        "train_size": [meta.height, meta.width],
        "network": meta.net.to_dict(),
        "min_depth": meta.min_depth,
        "max_depth": meta.max_depth,
        "depth_scale": meta.depth_scale,
        "released": meta.released,
        "train_config": meta.config,
    }


def model_type(scale: str) -> str:
    """Protocol model type of an estimator scale: relative -> "M", metric -> "MS"."""
    return "MS" if scale == "metric" else "M"


def run(args: argparse.Namespace) -> int:
    if args.protocol not in protocol_names():
        raise UserError(f"unknown protocol {args.protocol!r}; known: {', '.join(protocol_names())}")
    if args.max_images is not None and args.max_images < 1:
        raise UserError("--max-images must be at least 1")
    if args.figures < 0 or not args.error_max > 0:
        raise UserError("--figures must be >= 0 and --error-max > 0")
    if not (args.scale_factor > 0 and math.isfinite(args.scale_factor)):
        raise UserError("--scale-factor must be a positive number")
    input_size = parse_size(args.input_size) if args.input_size else None
    source = open_data(args)
    est = _load_estimator(args, input_size)
    config = source.protocol.metric_config(
        model_type(est.scale), median_scaling=args.median_scaling, scale_factor=args.scale_factor
    )
    samples: Iterator[EvalSample] = source.samples
    total = source.total
    if args.max_images is not None:
        samples = itertools.islice(samples, args.max_images)
        total = args.max_images if total is None else min(total, args.max_images)

    from depth.estimator import ImageInputError

    try:
        evaluation = evaluate(
            samples,
            lambda image: est.predict(image)[0],
            source.protocol,
            config,
            input_size=est.input_size,
            n_examples=args.figures,
            total=total,
            progress=args.progress,
        )
    except (ImageInputError, ValueError) as err:
        raise UserError(str(err)) from None
    info = {
        "checkpoint": checkpoint_info(args.checkpoint, est),
        "eval": {
            "requested_protocol": args.protocol,
            "data": str(args.data),
            "split": source.split,
            "split_file": None if args.split_file is None else str(args.split_file),
            "gt": None if args.gt is None else str(args.gt),
            "input_size": list(est.input_size),
            "max_images": args.max_images,
            "device": str(est.device),
        },
    }
    report = write_report(args.out, evaluation, info, args.error_max)
    m = report["metrics"]
    cols = ", ".join(f"{c} {m[c]:.3f}" for c in report["protocol"]["columns"])
    print(f"{report['n_images']} images under {source.protocol.name}: {cols}")
    print(f"report written to {args.out / 'report.md'}")
    return 0


__all__ = [
    "COLUMN_TITLES",
    "EvalSample",
    "Evaluation",
    "Predictor",
    "add_arguments",
    "evaluate",
    "open_data",
    "run",
    "write_report",
]
