"""The run folder: whether it can take a new run or a ``--resume``, the options a resume may
change, and the folder's validation log (``log.jsonl``)."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

from depth.training.config import TrainConfig

#: Options a resumed run may change: they do not change what it trains (``threads`` may change
#: float rounding, as any change of thread count does), except where it ends — ``max_steps``,
#: ``epochs``, ``time_budget_min``: raising them is how a run is trained on across sessions,
#: and its learning-rate drop (at ``lr_drop`` of the end) moves with them. Every other field
#: must match.
RESUME_MAY_CHANGE = (
    "out", "progress", "workers", "threads", "preload", "log_every", "checkpoint_every",
    "max_steps", "epochs", "time_budget_min",
)  # fmt: skip
_PATH_FIELDS = ("data", "pretrained", "pose_pretrained", "init_depth", "init_encoder")
#: Files of a run folder written atomically, whose temporaries a kill can leave.
RUN_FILES = ("last.pth", "best.pth", "config.json")


def resume_conflicts(old: dict, cfg: TrainConfig) -> dict[str, tuple]:
    """The fields of ``cfg`` that differ from a run's saved ``config.json`` (``old``) and would
    change its result, as ``{field: (saved, given)}``. Fields a run was made before had their
    defaults then; paths are compared resolved."""
    saved = {**asdict(TrainConfig()), **old}
    diff = {}
    for key, given in asdict(cfg).items():
        if key in RESUME_MAY_CHANGE:
            continue
        was = saved.get(key)
        if key in _PATH_FIELDS and was and given:
            same = Path(was).resolve() == Path(given).resolve()
        else:
            same = was == given
        if not same:
            diff[key] = (was, given)
    return diff


def check_run_folder(cfg: TrainConfig, resume: bool, or_start: bool = False) -> bool:
    """Refuse, before anything is written, a start or resume the folder cannot honour; returns
    whether the run resumes.

    ``or_start`` (``--resume-or-start``): resume when the folder holds a ``last.pth``, and
    otherwise start from step 0 — in a missing or empty folder, or in a train-depth run
    stopped before its first checkpoint (its log and TensorBoard files, the only other files
    such a run writes, are replaced)."""
    out = Path(cfg.out)
    config = out / "config.json"
    if or_start:
        if not out.exists() or all(p.name == ".lock" for p in out.iterdir()):
            return False
        resume = True
    if not resume:
        if out.exists() and any(out.iterdir()):
            raise FileExistsError(
                f"run folder {out} is not empty: pass --resume to continue it "
                "or choose another --out"
            )
        return
    if not config.is_file():
        raise FileNotFoundError(
            f"--resume: {out} is not a train-depth run (no config.json); drop --resume to "
            "start a new run in an empty folder"
        )
    try:
        old = json.loads(config.read_text())
    except ValueError as err:
        raise ValueError(f"--resume: {config} is not valid JSON ({err})") from None
    if not isinstance(old, dict) or not {"preset", "backbone", "mode"} <= old.keys():
        raise ValueError(
            f"--resume: {out} is not a train-depth run ({config} is another command's); "
            "choose the run's own folder"
        )
    if not (out / "last.pth").is_file():
        if or_start:
            _clear_unstarted_run(out)
            return False
        raise FileNotFoundError(
            f"--resume: {out} has no last.pth (it was stopped before its first checkpoint); "
            f"nothing to resume: start it again with --resume-or-start, or without --resume "
            "in another --out"
        )
    diff = resume_conflicts(old, cfg)
    if diff:
        raise ValueError(
            f"--resume with options that change the run in {out}: "
            + ", ".join(f"--{k.replace('_', '-')} {a!r} -> {b!r}" for k, (a, b) in diff.items())
            + "; resume with the run's own options (config.json) or start a new run "
            f"(options a resume may change: {', '.join(RESUME_MAY_CHANGE)})"
        )
    return True


def _clear_unstarted_run(out: Path) -> None:
    """Remove what a train-depth run stopped before its first checkpoint wrote (config.json,
    log.jsonl, TensorBoard events, temporaries), so that it starts again from step 0; refuse,
    deleting nothing, if anything else is in the folder. Call it holding the folder's lock."""
    tb = out / "tb"
    ours = [out / "config.json", out / "log.jsonl", *out.glob(".*.tmp")]
    ours += list(tb.glob("events.out.tfevents.*"))
    others = [p for p in out.iterdir() if p not in ours and p.name not in (".lock", "tb")]
    if tb.is_dir():
        others += [p for p in tb.iterdir() if p not in ours]
    if others:
        names = ", ".join(sorted(str(p.relative_to(out)) for p in others)[:5])
        raise FileExistsError(
            f"--resume-or-start: {out} has no last.pth but holds files a train-depth run does "
            f"not write before its first checkpoint ({names}); choose another --out"
        )
    for p in ours:
        p.unlink(missing_ok=True)


def _log_entries(lines: list[str]) -> list[tuple[str, dict]]:
    """``(line, row)`` for each validation line of a ``log.jsonl``'s ``lines``; lines a kill cut
    short (or that are not a JSON object) are left out."""
    entries = []
    for line in lines:
        try:
            row = json.loads(line)
        except ValueError:
            continue
        if isinstance(row, dict):
            entries.append((line, row))
    return entries


def validation_log(run: Path | str) -> list[dict]:
    """The validations of a training run (``RUN/log.jsonl``), oldest first; [] without one."""
    path = Path(run) / "log.jsonl"
    lines = path.read_text().splitlines() if path.is_file() else []
    return [row for _, row in _log_entries(lines)]


def truncate_log(path: Path, step: int) -> list[dict]:
    """Drop the validation lines of ``log.jsonl`` after ``step`` (a kill after a validation
    but before the next checkpoint would otherwise give them twice once the run resumes) and
    lines a kill cut short; returns the rows kept."""
    from simdepth.io import atomic_write_text

    if not path.is_file():
        return []
    lines = path.read_text().splitlines()
    keep = [(line, row) for line, row in _log_entries(lines) if int(row.get("step", 0)) <= step]
    if [line for line, _ in keep] != lines:
        atomic_write_text(path, "".join(f"{line}\n" for line, _ in keep))
    return [row for _, row in keep]
