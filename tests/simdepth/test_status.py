"""docs/status.md is generated from the kept result files: regenerating it must give the
page as committed, and a changed result must change the page."""

from __future__ import annotations

import json
import shutil

from experiments import status


def test_the_status_page_is_what_the_result_files_say():
    assert status.PAGE.read_text(encoding="utf-8") == status.render(), (
        "docs/status.md is out of date: run python -m experiments.status"
    )
    assert status.main(["--check"]) == 0


def test_a_changed_result_changes_the_page(tmp_path, monkeypatch):
    copy = tmp_path / "results"
    shutil.copytree(status.RESULTS, copy)
    monkeypatch.setattr(status, "RESULTS", copy)
    before = status.render()
    path = copy / "nav_map_indoor.json"
    data = json.loads(path.read_text())
    exact = next(r for r in data["rows"] if r["condition"] == "exact")
    exact["success_rate"] = 0.123
    path.write_text(json.dumps(data))
    after = status.render()
    assert after != before and "| exact | 1.00 | 0.989 | 0.006 | 0.12 |" in after
    monkeypatch.setattr(status, "PAGE", tmp_path / "status.md")
    assert status.main(["--check"]) == 1  # a page that differs fails the check


def test_ppo_seeds_are_averaged_per_condition(tmp_path, monkeypatch):
    copy = tmp_path / "results"
    shutil.copytree(status.RESULTS, copy)
    monkeypatch.setattr(status, "RESULTS", copy)
    run = {
        "condition": "exact",
        "seed": 0,
        "steps": 10,
        "eval": {"success_rate": 0.8, "spl": 0.7, "collisions": 0.1},
    }
    one = {"what": "PPO test", "command": "ppo", "runs": [run]}
    (copy / "ppo_zz.json").write_text(json.dumps(one))
    assert "Over the seeds" not in status.render().split("PPO test")[1]  # one seed: no means
    second = {**run, "seed": 1, "eval": {"success_rate": 0.6, "spl": 0.5, "collisions": 0.3}}
    (copy / "ppo_zz.json").write_text(json.dumps({**one, "runs": [run, second]}))
    assert "| exact | 2 | 0.70 ± 0.10 | 0.600 ± 0.100 |" in status.render().split("PPO test")[1]
