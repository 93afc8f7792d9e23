"""The state path (forces, walls, collisions, timeline, solvers, run loop) uses only operations
whose bits are the same on every x86-64 CPU: + − × ÷ and sqrt in a fixed order (docs/
scene-format.md, "Portable results"). BLAS products (``@``, ``dot``, ``einsum``, ``linalg``) and
numpy's transcendental ufuncs (``np.sin``, ``np.power`` …, SIMD code chosen per CPU) are not."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "pbmsim"
#: What makes the bits of a state, and everything it imports for that.
STATE_PATH = sorted(
    [*(PACKAGE / "engine").rglob("*.py"), *(PACKAGE / "solvers").rglob("*.py"), *(PACKAGE / "model").rglob("*.py"),
     *(PACKAGE / "portable").rglob("*.py"), PACKAGE / "run" / "loop.py", PACKAGE / "expressions.py"]
)
#: numpy and math functions whose results are not correctly rounded, or that reach BLAS/LAPACK.
FORBIDDEN = {
    "dot", "vdot", "inner", "outer", "matmul", "tensordot", "einsum", "kron", "linalg", "norm",
    "sin", "cos", "tan", "arcsin", "arccos", "arctan", "arctan2", "sinh", "cosh", "tanh",
    "arcsinh", "arccosh", "arctanh", "exp", "exp2", "expm1", "log", "log2", "log10", "log1p",
    "power", "float_power", "hypot", "cbrt", "pow", "asin", "acos", "atan", "atan2", "asinh",
    "acosh", "atanh", "erf", "erfc", "gamma", "lgamma",
}
#: (file, what the scan reports, or "*" for the whole file) → why it is safe there.
ALLOWED = {
    ("solvers/implicit.py", "'@' (a BLAS product)"): "scipy.sparse matrix-vector products: C loops in CSR order",
    ("engine/jacobians.py", "'@' (a BLAS product)"): "scipy.sparse products that assemble the sparse Jacobian",
}


def _module_names(tree: ast.AST) -> set[str]:
    """Local names bound to numpy, numpy.linalg or math."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.asname or a.name for a in node.names if a.name in ("numpy", "math", "numpy.linalg")}
        elif isinstance(node, ast.ImportFrom) and node.module in ("numpy", "math", "numpy.linalg"):
            names |= {a.asname or a.name for a in node.names if a.name in FORBIDDEN}
    return names


def _offences(path: Path, allowed: dict | None = None) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    modules = _module_names(tree)
    found = []
    for node in ast.walk(tree):
        where = f"{path.relative_to(PACKAGE)}:{getattr(node, 'lineno', 0)}"
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.MatMult):
            found.append(f"{where}: '@' (a BLAS product)")
        elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow):
            integers = all(isinstance(side, ast.Constant) and type(side.value) is int for side in (node.left, node.right))
            if not integers and not (isinstance(node.right, ast.Constant) and node.right.value == 2):
                found.append(f"{where}: '**' other than squaring (pow)")
        elif isinstance(node, ast.Attribute) and node.attr in FORBIDDEN:
            base = node.value
            if isinstance(base, ast.Name) and base.id in modules | {"np", "math", "numpy"}:
                found.append(f"{where}: {base.id}.{node.attr}")
            elif node.attr in ("dot", "einsum", "linalg"):
                found.append(f"{where}: .{node.attr}")
        elif isinstance(node, ast.Name) and node.id in modules and node.id in FORBIDDEN:
            found.append(f"{where}: {node.id} (imported from numpy or math)")
    found.sort(key=lambda line: int(line.split(":")[1]))
    name = str(path.relative_to(PACKAGE))
    allowed = ALLOWED if allowed is None else allowed
    return [line for line in found if (name, line.split(": ", 1)[1]) not in allowed]


def _allowed(path: Path) -> bool:
    return (str(path.relative_to(PACKAGE)), "*") in ALLOWED


@pytest.mark.parametrize("path", STATE_PATH, ids=[str(p.relative_to(PACKAGE)) for p in STATE_PATH])
def test_the_state_path_uses_only_portable_arithmetic(path):
    assert path.exists()
    assert _allowed(path) or _offences(path) == []


def test_every_allowance_is_still_needed():
    for (name, what), _ in ALLOWED.items():
        path = PACKAGE / name
        assert path in STATE_PATH, name
        if what != "*":
            assert what in [line.split(": ", 1)[1] for line in _offences(path, allowed={})], (name, what)


def test_the_scan_finds_each_kind_of_non_portable_call(tmp_path):
    sample = PACKAGE / "engine" / "_scan_sample.py"
    sample.write_text(
        "import numpy as np\nimport math\nfrom numpy import exp\n"
        "a = b @ c\nd = np.dot(b, c)\ne = np.linalg.norm(b)\nf = np.power(b, 1.5)\n"
        "g = math.sin(1.0)\nh = exp(b)\ni = b ** 3\nj = b.dot(c)\nk = b ** 2\n"
    )
    try:
        found = _offences(sample)
    finally:
        sample.unlink()
    assert [line.split(": ", 1)[1] for line in found] == [
        "'@' (a BLAS product)", "np.dot", "np.linalg", "np.power", "math.sin", "exp (imported from numpy or math)",
        "'**' other than squaring (pow)", ".dot",
    ]
