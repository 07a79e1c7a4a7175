"""The layers of the code base: ``simdepth`` (base) <- ``depth`` <- ``envs`` <- ``agents`` <-
``experiments``, ``benchmarks``. A module imports only from its own layer and those below it,
at module level or inside a function; and no import cycle within a package."""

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


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph(root: Path = ROOT, packages=LAYERS) -> dict[str, set[str]]:
    """Which project modules each project module imports, at module level, inside functions
    or under ``TYPE_CHECKING`` alike; ``from pkg import name`` counts as importing the
    submodule ``pkg.name`` where there is one, else ``pkg`` itself."""
    files = {_module_name(p, root): p for pkg in packages for p in (root / pkg).rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for mod, path in files.items():
        here = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
        edges = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                edges |= {a.name for a in node.names if a.name in files}
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    prefix = here[: len(here) - node.level + 1]
                    base = ".".join(prefix + ([node.module] if node.module else []))
                for a in node.names:
                    sub = f"{base}.{a.name}"
                    edges |= {sub} if sub in files else ({base} if base in files else set())
        graph[mod] = edges - {mod}
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return cycles


def test_no_import_cycles_within_the_packages():
    cycles = import_cycles(import_graph())
    assert not cycles, "import cycles (function-level imports included):\n" + "\n".join(
        " <-> ".join(c) for c in cycles
    )


def test_the_cycle_check_sees_a_function_level_cycle(tmp_path):
    pkg = tmp_path / "agents"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from agents.b import g\n\ndef f():\n    return g()\n")
    (pkg / "b.py").write_text("def g():\n    from agents import a  # hidden in a function\n")
    (pkg / "c.py").write_text("from . import a\n")
    graph = import_graph(tmp_path, ["agents"])
    assert graph["agents.c"] == {"agents.a"}  # relative imports resolve
    assert import_cycles(graph) == [["agents.a", "agents.b"]]


def test_library_modules_import_no_command_module():
    # A command module (one that `simdepth` runs: its options and `run`) may import library
    # modules, never the reverse: what a command module defines for others lives in a library
    # module that it imports (the planner's GapFollower, AgentConfig, the model registry).
    # The demo's stages (agents.demo_*) are the demo command's own parts, which run the others.
    from simdepth.cli import COMMANDS

    commands = {module for module, _ in COMMANDS.values()}
    graph = import_graph()
    wrong = [
        f"{mod} imports {target}"
        for mod, targets in sorted(graph.items())
        if mod not in commands and not mod.startswith("agents.demo_")
        for target in sorted(targets & commands)
    ]
    assert not wrong, "library modules import command modules:\n" + "\n".join(wrong)
