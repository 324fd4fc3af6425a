"""The package's house rules, read from the source: data flows one way, no cycles, no reaching into private state.

Every ``import`` counts, including the lazy ones inside functions and those under
``TYPE_CHECKING``: a dependency is a dependency. ``ALLOWED`` is the architecture of
``docs/ARCHITECTURE.md``; a new edge must be added there and here on purpose.
"""

from __future__ import annotations

import ast
import collections
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

PACKAGE_ROOT = Path(__file__).resolve().parents[1] / "senseexpo_gym"

#: package -> the packages it may import (top-level modules such as ``errors`` count as packages).
#: Bottom to top: errors / atomic, core, the world's parts (maps, sensor, robot, metrics, runtime
#: predictors), policies, envs, then what runs envs (evaluation, research, CLIs).
ALLOWED: dict[str, set[str]] = {
    "errors": set(),
    "atomic": {"errors"},
    "core": {"errors"},
    "loaders": {"core", "errors", "atomic"},
    "generators": {"core", "errors"},
    "sensors": {"core", "errors"},
    "metrics": {"core", "errors"},
    "robot": {"core", "errors", "loaders"},
    "predictors": {"core", "errors", "atomic"},
    "policies": {"core", "errors", "atomic", "metrics", "predictors", "sensors", "robot"},  # atomic: learned_frontier's weights file
    "envs": {"core", "errors", "atomic", "generators", "loaders", "metrics", "predictors", "robot", "sensors"},
    # Learned goal selectors (added with the frontier-choice env): the macro-step env composes the env (envs) with the
    # planners' candidate goals (policies), neither of which may import the other, so it sits above both; evaluation
    # runs its trained models (rl:PATH) and research trains them. envs/registration.py names its env class by entry
    # point string only (an id registered with Gymnasium, no import).
    "rl": {"core", "errors", "envs", "loaders", "policies"},
    "<root>": {"core", "envs", "errors"},
    "cli_common": {"errors", "predictors"},
    "evaluation": {"<root>", "atomic", "cli_common", "core", "envs", "errors", "loaders", "metrics", "policies", "predictors", "rl"},
    "research": {"<root>", "atomic", "cli_common", "core", "envs", "errors", "evaluation", "generators", "loaders", "metrics",
                 "policies", "predictors", "rl", "robot", "sensors"},
}


def module_name(path: Path) -> str:
    parts = ("senseexpo_gym", *path.relative_to(PACKAGE_ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def package_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "<root>"


def source_modules() -> dict[str, ast.Module]:
    return {module_name(path): ast.parse(path.read_text(), str(path)) for path in sorted(PACKAGE_ROOT.rglob("*.py"))}


def imports_of(module: str, tree: ast.Module, top_level_only: bool = False) -> list[tuple[str, list[str], int]]:
    """(imported module, imported names, line) of every senseexpo_gym import, relative ones resolved."""
    found = []
    nodes = tree.body if top_level_only else ast.walk(tree)
    for node in nodes:
        if isinstance(node, ast.Import):
            found += [(alias.name, [], node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                is_package = module.count(".") == 0 or (PACKAGE_ROOT / Path(*module.split(".")[1:]) / "__init__.py").exists()
                anchor = module.split(".")[: len(module.split(".")) - node.level + (1 if is_package else 0)]
                base = ".".join([*anchor, base] if base else anchor)
            found.append((base, [alias.name for alias in node.names], node.lineno))
    return [(name, names, line) for name, names, line in found if name == "senseexpo_gym" or name.startswith("senseexpo_gym.")]


MODULES = source_modules()


def test_every_package_is_in_the_architecture():
    packages = {package_of(m) for m in MODULES}
    assert packages <= set(ALLOWED), f"add these packages to ALLOWED (and docs/ARCHITECTURE.md): {sorted(packages - set(ALLOWED))}"


def test_packages_import_only_downwards():
    wrong = []
    for module, tree in MODULES.items():
        source = package_of(module)
        for imported, _, line in imports_of(module, tree):
            target = package_of(imported)
            if target != source and target not in ALLOWED[source]:
                wrong.append(f"{module}:{line} imports {imported} ({source} -> {target})")
    assert not wrong, "\n".join(wrong)


def test_the_allowed_package_graph_has_no_cycle():
    state: dict[str, int] = {}

    def visit(package: str, path: list[str]) -> None:
        if state.get(package) == 1:
            pytest.fail(f"package cycle: {' -> '.join([*path, package])}")
        if state.get(package) == 2:
            return
        state[package] = 1
        for dependency in ALLOWED.get(package, ()):
            visit(dependency, [*path, package])
        state[package] = 2

    for package in ALLOWED:
        visit(package, [])


def test_no_module_import_cycle_at_import_time():
    """Top-level imports between modules form no cycle (lazy imports inside functions may break one on purpose)."""
    graph = collections.defaultdict(set)
    for module, tree in MODULES.items():
        for imported, names, _ in imports_of(module, tree, top_level_only=True):
            targets = [f"{imported}.{n}" for n in names if f"{imported}.{n}" in MODULES] or [imported]
            graph[module] |= {t for t in targets if t in MODULES and t != module}
    # a package's __init__ importing its own submodules is the normal layout, not a cycle
    for module in list(graph):
        graph[module] = {t for t in graph[module] if not (module.startswith(t + ".") and t in MODULES)}
    state: dict[str, int] = {}
    cycles = []

    def visit(module: str, path: list[str]) -> None:
        if state.get(module) == 1:
            cycles.append(" -> ".join([*path[path.index(module):], module]))
            return
        if state.get(module) == 2:
            return
        state[module] = 1
        for target in sorted(graph[module]):
            visit(target, [*path, module])
        state[module] = 2

    for module in sorted(MODULES):
        visit(module, [])
    assert not cycles, "\n".join(cycles)


def private_names_defined(package: str) -> set[str]:
    """Every ``_name`` a package defines: functions, classes, module globals, attributes assigned on anything."""
    names = set()
    for module, tree in MODULES.items():
        if package_of(module) != package:
            continue
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names.add(node.name)
            elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
                names.add(node.id)
            elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
                names.add(node.attr)
            elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                names.add(node.target.id)
    return {n for n in names if n.startswith("_") and not n.startswith("__")}


def test_no_package_reads_another_packages_private_state():
    """``obj._name`` where ``_name`` is not defined in the reading package, and ``from x import _name`` across packages."""
    defined = {package: private_names_defined(package) for package in {package_of(m) for m in MODULES}}
    wrong = []
    for module, tree in MODULES.items():
        package = package_of(module)
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
                if not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")) and node.attr not in defined[package]:
                    wrong.append(f"{module}:{node.lineno} reads .{node.attr}")
        for imported, names, line in imports_of(module, tree):
            if package_of(imported) == package:
                continue
            private = [n for n in names if n.startswith("_") and not n.startswith("__")]
            private_module = [p for p in imported.split(".") if p.startswith("_") and not p.startswith("__")]
            if private or private_module:
                wrong.append(f"{module}:{line} imports private {imported} {private}")
    assert not wrong, "\n".join(wrong)


RUN_THE_ENV_SCRIPT = textwrap.dedent("""
    import json
    import sys

    import gymnasium

    import senseexpo_gym
    from senseexpo_gym.predictors import make_predictor, registered_predictors

    env = gymnasium.make("SenseExpo-v0")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    for name in registered_predictors():
        make_predictor(name)
    print(json.dumps(sorted(m for m in sys.modules if m == "senseexpo_gym.research" or m.startswith("senseexpo_gym.research."))))
""")


def test_running_the_env_loads_no_research_module():
    """Making and stepping the env and building every registered predictor imports nothing from ``research``.

    Run in a fresh interpreter: in this one, other tests' imports of ``research`` would leak in.
    """
    result = subprocess.run([sys.executable, "-c", RUN_THE_ENV_SCRIPT], cwd=PACKAGE_ROOT.parent, capture_output=True, text=True,
                            timeout=600, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert result.returncode == 0, result.stderr[-3000:]
    loaded = json.loads(result.stdout.strip().splitlines()[-1])
    assert loaded == [], f"the runtime imported research modules: {loaded}"
