"""The shape of the code, checked: layers, no import circles, public names between modules.

The import contracts live in ``pyproject.toml`` (``[tool.importlinter]``) and are checked by
import-linter on the static import graph (imports inside functions and under ``TYPE_CHECKING``
count). The private-name rule is this project's own and is checked here on the syntax trees.
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("nsim_theory", "lattice")
MAX_MODULE_LINES = 600
LINT = "import sys; from importlinter.cli import lint_imports_command; sys.argv[0] = 'lint-imports'; lint_imports_command()"


def _modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _absolute(module: str, path: Path, node: ast.ImportFrom) -> str:
    """The absolute dotted name an ``ImportFrom`` refers to, from the module that holds it."""
    if node.level == 0:
        return node.module or ""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    base = package[:len(package) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _private_attributes_defined(tree: ast.AST) -> set[str]:
    """Private attribute names a module defines: ``self._x = ...`` and class-level ``_x``."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store) and _is_private(node.attr):
            names.add(node.attr)
        elif isinstance(node, ast.ClassDef):
            for item in node.body:
                targets = item.targets if isinstance(item, ast.Assign) else \
                    [item.target] if isinstance(item, ast.AnnAssign) else []
                names.update(t.id for t in targets if isinstance(t, ast.Name) and _is_private(t.id))
                if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef)) and _is_private(item.name):
                    names.add(item.name)
    return names


TREES = {m: ast.parse(p.read_text(), filename=str(p)) for m, p in MODULES.items()}
DEFINED = {m: _private_attributes_defined(t) for m, t in TREES.items()}


def private_crossings(module: str, tree: ast.AST, path: Path, defined: dict[str, set[str]] = DEFINED) -> list[str]:
    """Every use in ``module`` of a private name that belongs to another project module.

    Three forms: ``from other import _name``; ``other._name`` where ``other`` is an imported
    project module; ``obj._attr`` (``obj`` not ``self``/``cls``) where ``_attr`` is an attribute
    that only other project modules define.
    """
    found = []
    module_aliases: dict[str, str] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            source = _absolute(module, path, node)
            if source.split(".")[0] not in PACKAGES:
                continue
            for alias in node.names:
                if source + "." + alias.name in MODULES:
                    module_aliases[alias.asname or alias.name] = source + "." + alias.name
                elif _is_private(alias.name) and source != module:
                    found.append(f"line {node.lineno}: from {source} import {alias.name}")
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] in PACKAGES and alias.asname:
                    module_aliases[alias.asname] = alias.name
    own = defined.get(module, set())
    elsewhere = set().union(*(names for m, names in defined.items() if m != module))
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Attribute) and _is_private(node.attr)):
            continue
        value = node.value
        if isinstance(value, ast.Name) and value.id in module_aliases:
            if module_aliases[value.id] != module:
                found.append(f"line {node.lineno}: {value.id}._{node.attr[1:]} ({module_aliases[value.id]})")
        elif not (isinstance(value, ast.Name) and value.id in ("self", "cls")) \
                and node.attr in elsewhere and node.attr not in own:
            found.append(f"line {node.lineno}: ._{node.attr[1:]} (an attribute of another module's objects)")
    return found


def test_the_import_contracts_hold():
    """Layers point down, nsim_theory never imports lattice, no circles, private modules stay home."""
    # a fresh interpreter in the repository root: the test run's own sys.path holds tests/, whose
    # lattice/ folder would shadow the package for the graph builder
    run = subprocess.run([sys.executable, "-c", LINT, "--config", str(ROOT / "pyproject.toml"), "--no-cache"],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_private_name_crosses_a_module_line(module):
    assert private_crossings(module, TREES[module], MODULES[module]) == []


def test_the_private_name_rule_catches_each_form():
    """The rule flags a planted crossing of each kind and leaves a module's own names alone."""
    planted = ast.parse("from .geometry import _private_helper\n"
                        "from lattice.network import geometry as G\n"
                        "G._hidden()\n"
                        "def f(law):\n    return law._theirs, law._mine, self._theirs\n")
    defined = {"lattice.network.boundaries": {"_mine"}, "nsim_theory.laws": {"_theirs"}}
    found = private_crossings("lattice.network.boundaries", planted, MODULES["lattice.network.boundaries"],
                              defined)
    assert found == ["line 1: from lattice.network.geometry import _private_helper",
                     "line 3: G._hidden (lattice.network.geometry)",
                     "line 5: ._theirs (an attribute of another module's objects)"]


@pytest.mark.parametrize("module", sorted(MODULES))
def test_modules_stay_small(module):
    lines = MODULES[module].read_text().count("\n")
    assert lines <= MAX_MODULE_LINES, f"{module} has {lines} lines; split it by job"


HISTORY = re.compile(r"\bissues? #?\d+\b", re.IGNORECASE)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_code_says_what_it_does_now(module):
    """Issue numbers belong in commit messages and docs/, not in the code's comments."""
    text = MODULES[module].read_text()
    hits = [f"line {i}: {line.strip()}" for i, line in enumerate(text.splitlines(), 1) if HISTORY.search(line)]
    assert hits == []
