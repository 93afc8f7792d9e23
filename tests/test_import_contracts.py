"""The package's imports go one way and hold no circles (the contracts in pyproject.toml, checked
by import-linter), and no module takes a private name from another."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_the_import_contracts_of_pyproject_hold():
    command = [sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command; "
               "sys.argv = ['lint-imports']; lint_imports_command()"]
    result = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    assert "BROKEN" not in result.stdout and " 0 broken." in result.stdout


def private_imports(root: Path) -> list[str]:
    """``file:line: from pbmsim.x import _y`` for every private name taken from another module."""
    found = []
    for path in sorted(root.rglob("*.py")):
        own = ".".join(path.relative_to(REPO).with_suffix("").parts)
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("pbmsim") and node.module != own:
                for alias in node.names:
                    if alias.name.startswith("_") and not alias.name.startswith("__"):
                        found.append(f"{path.relative_to(REPO)}:{node.lineno}: from {node.module} import {alias.name}")
    return found


def test_no_module_of_the_package_imports_a_private_name_of_another():
    assert private_imports(REPO / "pbmsim") == []


def test_no_test_imports_a_private_name_of_the_package():
    assert private_imports(REPO / "tests") == []


def private_reads(root: Path) -> list[str]:
    """``file:line: obj._name`` for every private attribute read on something other than ``self``
    or ``cls`` whose name the file itself does not define (as a function, a class or an
    assignment ``x._name = …``): private state read across modules. ``os._exit`` is public API."""
    found = []
    for path in sorted(root.rglob("*.py")):
        if "node_modules" in path.parts:
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        defined = {node.name for node in ast.walk(tree) if isinstance(node, (ast.FunctionDef, ast.ClassDef))}
        defined |= {node.attr for node in ast.walk(tree)
                    if isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store)}
        for node in ast.walk(tree):
            if not (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")):
                continue
            if isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"):
                continue
            if node.attr in defined or ast.unparse(node) == "os._exit":
                continue
            found.append(f"{path.relative_to(REPO)}:{node.lineno}: {ast.unparse(node)}")
    return found


def test_no_module_of_the_package_reads_a_private_attribute_of_another():
    assert private_reads(REPO / "pbmsim") == []


def test_no_test_or_benchmark_reads_a_private_attribute():
    assert private_reads(REPO / "tests") + private_reads(REPO / "benchmarks") == []
