"""The layers of the code base: ``simdepth`` (base) <- ``depth`` <- ``envs`` <- ``agents`` <-
``experiments``, ``benchmarks``. A module imports only from its own layer and those below it,
at module level or inside a function."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LAYERS = ["simdepth", "depth", "envs", "agents"]
# What each layer may not import: every layer above it, and what only agents need.
FORBIDDEN = {
    "simdepth": {"depth", "envs", "agents", "torch", "mujoco", "gymnasium", "stable_baselines3"},
    "depth": {"envs", "agents", "mujoco", "gymnasium", "stable_baselines3"},
    "envs": {"agents", "stable_baselines3"},
    "agents": set(),
}


def imported_roots(path: Path) -> set[tuple[str, int]]:
    """The top-level package of every ``import`` / ``from ... import`` in a file, with its line."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found |= {(a.name.split(".")[0], node.lineno) for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add((node.module.split(".")[0], node.lineno))
    return found


@pytest.mark.parametrize("layer", LAYERS)
def test_no_import_against_the_direction_of_the_layers(layer):
    wrong = [
        f"{path.relative_to(ROOT)}:{line} imports {root}"
        for path in sorted((ROOT / layer).rglob("*.py"))
        for root, line in sorted(imported_roots(path))
        if root in FORBIDDEN[layer]
    ]
    assert not wrong, "\n".join(wrong)


def test_geometry_metrics_and_the_sim_reader_load_no_simulator():
    code = (
        "import sys, depth.geometry, depth.metrics, depth.readers.sim\n"
        "print(sorted(m for m in ('mujoco', 'gymnasium', 'envs', 'stable_baselines3') "
        "if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True
    )
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_the_base_package_loads_without_torch():
    code = "import sys, simdepth.cli, simdepth.io, simdepth.errors, simdepth.options\n"
    code += "print('torch' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True
    )
    assert out.stdout.strip() == "False", out.stderr
