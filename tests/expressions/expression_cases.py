"""What the expression tests share: the variables and params they compile with, an environment of
arrays to evaluate in, and short ways to refuse or evaluate a source."""

from __future__ import annotations

import numpy as np
import pytest

from pbmsim.expressions import ExpressionError, compile_expression

VARIABLES = ["x", "y", "vx", "vy", "t", "m"]
PARAMS = {"k": 2.0, "c": 0.5}
SIZE = 5


def make_env(size: int = SIZE) -> dict:
    rng = np.random.default_rng(1)
    env = {name: rng.normal(size=size) for name in VARIABLES if name != "t"}
    env["t"] = 0.25
    return env


def refuse(source: str, **kwargs) -> ExpressionError:
    kwargs.setdefault("variables", VARIABLES)
    kwargs.setdefault("params", PARAMS)
    with pytest.raises(ExpressionError) as info:
        compile_expression(source, **kwargs)
    return info.value


def evaluate(source: str, env: dict | None = None, params=PARAMS) -> np.ndarray:
    env = make_env() if env is None else env
    return compile_expression(source, variables=VARIABLES, params=params)(env, len(env["x"]))
