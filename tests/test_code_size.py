"""Every Python file of the project stays readable in one sitting: at most 400 lines a file and
60 lines a function, in the package, its tests and its benchmarks."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MAX_FILE_LINES = 400
MAX_FUNCTION_LINES = 60


def python_files() -> list[Path]:
    return sorted(p for folder in ("pbmsim", "tests", "benchmarks") for p in (REPO / folder).rglob("*.py"))


def too_long(path: Path) -> list[str]:
    text = path.read_text(encoding="utf-8")
    where = path.relative_to(REPO)
    found = [f"{where}: {text.count(chr(10))} lines"] if text.count("\n") > MAX_FILE_LINES else []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            length = node.end_lineno - node.lineno + 1
            if length > MAX_FUNCTION_LINES:
                found.append(f"{where}:{node.lineno}: {node.name} is {length} lines")
    return found


@pytest.mark.parametrize("folder", ["pbmsim", "tests", "benchmarks"])
def test_no_file_is_over_400_lines_and_no_function_over_60(folder):
    assert [line for p in python_files() if p.relative_to(REPO).parts[0] == folder for line in too_long(p)] == []
