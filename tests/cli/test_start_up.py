"""Start-up imports only what the command needs: help draws no scene, log or markdown machinery, and
a run of a scene without fields or walls imports neither. Checked in a fresh process, from
``python -X importtime``, which names every module the process imports."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from pbmsim.fingerprint import package_version

CHAIN = Path(__file__).parents[2] / "benchmarks" / "scenes" / "chain_10.yaml"
#: What help never needs: the scene's and the log's libraries, and the parts of rich that only
#: markdown help and pretty tracebacks use.
NOT_FOR_HELP = ["numpy", "pydantic", "yaml", "mcap", "scipy", "importlib.metadata", "rich.markdown", "markdown_it",
                "rich.traceback", "rich.pretty"]
#: What a scene of springs and gravity never needs: field laws, walls, scipy, numba, matplotlib.
NOT_FOR_A_CHAIN = ["pbmsim.engine.forces.fields", "pbmsim.portable", "pbmsim.engine.walls", "scipy", "numba",
                   "matplotlib"]


def _imported(args: list[str], cwd: Path) -> set[str]:
    """Every module ``python -X importtime -m pbmsim ARGS`` imports."""
    result = subprocess.run([sys.executable, "-X", "importtime", "-m", "pbmsim", *args],
                            capture_output=True, text=True, cwd=cwd, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    return {line.rsplit("|", 1)[-1].strip() for line in result.stderr.splitlines() if line.startswith("import time:")}


@pytest.mark.parametrize("args", [["--help"], ["run", "--help"]])
def test_help_imports_neither_numpy_nor_pydantic_nor_yaml_nor_mcap_nor_rich_markdown(args, tmp_path):
    imported = _imported(args, tmp_path)
    assert "typer" in imported and "rich.console" in imported  # the list is read right
    assert [name for name in NOT_FOR_HELP if name in imported] == []


def test_a_chain_run_imports_no_field_laws_nor_walls_nor_heavy_modules(tmp_path):
    imported = _imported(["run", str(CHAIN), "-o", str(tmp_path / "c.mcap"), "-q", "--duration", "0.01"], tmp_path)
    assert "numpy" in imported and "pbmsim.engine.forces.spring" in imported
    assert [name for name in NOT_FOR_A_CHAIN if name in imported] == []


def test_the_help_renderers_markdown_is_rich_markdown_once_it_is_used():
    from pbmsim.cli.lean_typer import light_help_renderer

    light_help_renderer()
    from rich.markdown import Markdown
    from typer import rich_utils

    assert isinstance(rich_utils.Markdown("**bold**"), Markdown)


def test_a_package_not_installed_has_version_absent():
    assert package_version("no-such-distribution-of-pbmsim") == "absent"
