"""docs/status.md, the one-page current state, generated from the result files the
experiments and benchmarks keep in ``experiments/results/`` (small JSON): the shipped depth
models, navigation on exact / predicted / stereo / no depth, PPO, and inference and training
speed, each with the command that measured it.

    python -m experiments.status            # rewrites docs/status.md
    python -m experiments.status --check    # exits 1 when docs/status.md is out of date

``tests/simdepth/test_status.py`` runs the check: the page cannot drift from the files.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

from simdepth.io import markdown_table
from simdepth.options import parse_dataclasses

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "experiments" / "results"
PAGE = ROOT / "docs" / "status.md"
WORLDS = ("street", "indoor")


def _load(name: str) -> dict | None:
    path = RESULTS / name
    return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None


def _sentence(text: str) -> str:
    text = text.strip()
    return (text[:1].upper() + text[1:]).rstrip(".") + "." if text else ""


def _f(v, digits: int = 2) -> str:
    return "–" if v is None or v != v else f"{v:.{digits}f}"


def models_section() -> list[str]:
    models = _load("models.json")
    if models is None:
        return []
    rows = []
    for m in models["models"]:
        robot = _load(m["robot_frames"]) if m["robot_frames"] else None
        bands = {}
        if robot:
            bands = {(b["lo"], b["hi"]): b["abs_rel"] for b in robot["bins"]}
        near = [bands.get(k) for k in ((0.0, 0.5), (0.5, 1.0), (1.0, 2.0))]
        rows.append([f"`{m['name']}`", m["method"], f"**{_f(m['abs_rel'], 3)}**",
                     _f(robot["metrics"]["abs_rel"], 3) if robot else "–",
                     *(_f(v) for v in near)])  # fmt: skip
    lines = ["## Depth models", "", _sentence(models["what"]) + " Robot frames: the fixed "
             "evaluation episodes recorded from the robot's rig (`--protocol robot`).", ""]  # fmt: skip
    lines += markdown_table(["model", "method", "AbsRel, unseen worlds", "AbsRel, robot frames",
                     "0–0.5 m", "0.5–1 m", "1–2 m"], rows)  # fmt: skip
    lines += [""] + [f"- `{m['name']}`, unseen worlds: `{m['command']}`" for m in models["models"]]
    for m in models["models"]:
        robot = _load(m["robot_frames"]) if m["robot_frames"] else None
        if robot:
            lines.append(f"- `{m['name']}`, robot frames: " + ", then ".join(
                f"`{c}`" for c in robot["commands"]) + f" ({robot['cpu']})")  # fmt: skip
    return lines + [""]


def _nav_rows(world: str) -> dict[str, dict]:
    rows = {}
    nav = _load(f"nav_map_{world}.json")
    if nav:
        for r in nav["rows"]:
            rows[r["condition"]] = r
    fused = _load("nav_fused.json")
    if fused:
        for r in fused["rows"]:
            if r["world"] == world:
                rows["fused, filters" if r.get("filters") else "fused"] = r
    return rows


NAV_ORDER = (
    ("exact", "exact"),
    ("exact, planner defaults", "exact, the planner's defaults (no error allowance)"),
    ("model", "shipped model's prediction"),
    ("stereo (SGBM)", "classical stereo (SGBM)"),
    ("fused", "stereo, the model where SGBM has no match"),
    ("fused, filters", "the same, today's model, the planner's network filters"),
    ("noise 12.5%/m", "exact + noise 12.5 %/m"),
    ("no depth", "no depth"),
)


def navigation_section() -> list[str]:
    per_world = {w: _nav_rows(w) for w in WORLDS}
    if not any(per_world.values()):
        return []
    rows = []
    for key, label in NAV_ORDER:
        cells = [label]
        for w in WORLDS:
            r = per_world[w].get(f"model {w}" if key == "model" else key)
            cells += [_f(r and r["success_rate"]), _f(r and r["spl"], 3),
                      _f(r and r["depth_abs_rel"], 3)] if r else ["–", "–", "–"]  # fmt: skip
        rows.append(cells)
    nav = _load("nav_map_street.json") or {}
    what = nav.get("what", "").replace(", street,", ",")
    lines = ["## Navigation: the mapping planner", "", _sentence(what), ""]
    lines += markdown_table(["depth", "street success", "SPL", "AbsRel", "indoor success", "SPL",
                     "AbsRel"], rows)  # fmt: skip
    lines += [""]
    for w in WORLDS:
        got = _load(f"nav_map_{w}.json")
        if got:
            lines.append(f"- {w}: `{got['command']}` ({got['cpu']}; "
                         f"`experiments/results/nav_map_{w}.json`)")  # fmt: skip
    fused = _load("nav_fused.json")
    if fused:
        lines += [f"- fused, {r['world']}: `{r['command']}`" for r in fused["rows"]]
    return lines + [""]


def navigation_50_section() -> list[str]:
    lines: list[str] = []
    for world in ("street", "indoor"):
        nav = _load(f"nav50_{world}.json")
        if nav is None:
            continue
        rows = [[r["condition"], str(r["episodes"]), _f(r["success_rate"]), _f(r["spl"], 3),
                 _f(r["collisions"]), _f(r["depth_abs_rel"], 3)] for r in nav["rows"]]  # fmt: skip
        lines += [f"### The {world} on 50 episodes", "", _sentence(nav["what"]), ""]
        lines += markdown_table(
            ["depth", "episodes", "success", "SPL", "collisions / ep.", "AbsRel"], rows
        )
        lines += [""] + [f"- {r['condition']}: `{r['command']}`" for r in nav["rows"]] + [""]
    tuning = _load("planner_tuning.json")
    if tuning is not None:
        lines += ["The planner's allowance tuned on other episodes (`experiments/results/"
                  f"planner_tuning.json`): {tuning['finding']}", ""]  # fmt: skip
    filters = _load("planner_filters.json")
    if filters is not None:
        lines += ["The planner's filters for a network's errors (docs/agents.md), tuned on "
                  "other episodes (`experiments/results/planner_filters.json`): "
                  f"{_sentence(filters['finding'])}", ""]  # fmt: skip
    return lines


def ppo_section() -> list[str]:
    found = sorted(RESULTS.glob("ppo_*.json"))
    if not found:
        return []
    lines = ["## PPO", ""]
    for path in found:
        ppo = json.loads(path.read_text(encoding="utf-8"))
        lines += [ppo["what"], ""]
        lines += markdown_table(["condition", "seed", "steps", "success", "SPL", "collisions / ep."],
                        [[r["condition"], str(r["seed"]), str(r["steps"]),
                          _f(r["eval"]["success_rate"]), _f(r["eval"]["spl"], 3),
                          _f(r["eval"]["collisions"])] for r in ppo["runs"]])  # fmt: skip
        lines += _ppo_means(ppo["runs"])
        lines += ["", f"- `{ppo['command']}` (`experiments/results/{path.name}`)", ""]
    return lines


def _ppo_means(runs: list[dict]) -> list[str]:
    """Mean ± standard deviation over seeds per condition, where one has several seeds."""
    from experiments.ppo_pointnav import seed_means

    means = seed_means(runs)
    if all(n < 2 for _, n, _ in means):
        return []
    rows = [[cond, str(n), *(f"{m:.{d}f} ± {sd:.{d}f}" for (m, sd), d in zip(stats, (2, 3), strict=True))]
            for cond, n, stats in means]  # fmt: skip
    return ["", "Over the seeds (mean ± standard deviation):", "",
            *markdown_table(["condition", "seeds", "success", "SPL"], rows)]  # fmt: skip


def speed_section() -> list[str]:
    engines, agent = _load("engines.json"), _load("agent_speed.json")
    if not (engines or agent):
        return []
    lines = ["## Speed", ""]
    if engines:
        lines += [f"{engines['what']}, {engines['cpu']}; speed-up over torch float32 and the "
                  "depth's median relative difference from it:", ""]  # fmt: skip
        lines += markdown_table(["engine", "batch 1 ms", "× torch", "batch 8 ms / image", "× torch",
                         "depth diff"],
                        [[r["engine"], _f(r["batch1_ms"], 1), _f(r["batch1_x"]),
                          _f(r["batch8_ms_per_image"], 1), _f(r["batch8_x"]),
                          f"{r['depth_diff_median']:.1e}"] for r in engines["rows"]])  # fmt: skip
        lines += ["", f"- `{engines['command']}`", ""]
    if agent:
        lines += [f"{agent['what']}, {agent['cpu']}:", ""]
        lines += markdown_table(["observation", "engine", "envs", "steps/s"],
                        [[r["kind"], r["engine"] or "–", str(r["envs"]),
                          _f(r["steps_per_s"], 1)] for r in agent["rows"]])  # fmt: skip
        lines += ["", f"- `{agent['command']}`", ""]
    return lines


def render() -> str:
    lines = [
        "# Status",
        "",
        "What the project reaches now, generated by `python -m experiments.status` from the",
        "result files in `experiments/results/` (each names its command and CPU); the pages",
        "beside this one explain the methods. Do not edit by hand.",
        "",
    ]
    sections = (models_section, navigation_section, navigation_50_section, ppo_section,
                speed_section)  # fmt: skip
    for section in sections:
        lines += section()
    return "\n".join(lines).rstrip() + "\n"


@dataclass
class StatusOptions:
    """Write the page, or only check it."""

    check: bool = field(default=False, metadata={"action": "store_true"})
    """exit 1 if the page is out of date"""


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    (args,) = parse_dataclasses(p, StatusOptions, argv=argv)
    text = render()
    if args.check:
        if not PAGE.is_file() or PAGE.read_text(encoding="utf-8") != text:
            print(f"{PAGE} is out of date: run python -m experiments.status", file=sys.stderr)
            return 1
        return 0
    PAGE.write_text(text, encoding="utf-8")
    print(f"wrote {PAGE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
