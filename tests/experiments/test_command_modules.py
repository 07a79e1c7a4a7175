"""Every script of experiments/ and benchmarks/ is a module: it imports without running, its
``--help`` lists its options, and ``python -m`` runs it from the repository root."""

from __future__ import annotations

import importlib
import os
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

import pytest

import benchmarks
import experiments

ROOT = Path(__file__).resolve().parents[2]
COMMANDS = [
    f"{package.__name__}.{info.name}"
    for package in (experiments, benchmarks)
    for info in pkgutil.iter_modules(package.__path__)
    if info.name != "common"  # helpers, no command
]


def test_every_script_is_listed():
    scripts = {f"{p.parent.name}.{p.stem}" for d in ("experiments", "benchmarks")
               for p in (ROOT / d).glob("*.py") if p.stem not in ("__init__", "common")}  # fmt: skip
    assert scripts == set(COMMANDS) and len(COMMANDS) >= 16


@pytest.mark.parametrize("name", COMMANDS)
def test_imports_quietly_and_prints_its_help(name, capsys):
    module = importlib.import_module(name)
    assert capsys.readouterr() == ("", "")  # importing runs nothing
    with pytest.raises(SystemExit) as stop:
        module.main(["--help"])
    assert stop.value.code == 0
    text = capsys.readouterr().out
    assert text.startswith("usage:") and "--help" in text


@pytest.mark.parametrize("name", ["experiments.status", "benchmarks.bench_train_ceiling"])
def test_runs_as_a_module_from_the_repository_root(name):
    """``python -m`` with nothing on the path but the working directory (the ceiling imports
    its sibling benchmarks.bench_train)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    r = subprocess.run([sys.executable, "-m", name, "--help"], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=120)  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    assert "usage:" in r.stdout


def test_no_module_edits_sys_path():
    edit = re.compile(r"sys\.path\.(insert|append)\(|sys\.path\s*\+?=")
    folders = [d for d in ROOT.iterdir() if (d / "__init__.py").is_file() or d.name == "tests"]
    files = [*ROOT.glob("*.py"), *(f for d in folders for f in d.rglob("*.py"))]
    assert [f for f in files if edit.search(f.read_text(encoding="utf-8"))] == []
