"""Optional libraries, imported when a feature asks for one: the whole import with a Ctrl-C
waiting for its end (stopped inside a C extension's initialization, an import fails as if the
library were missing), and when it is missing, one message naming the extra that brings it."""

from __future__ import annotations

import importlib

from pbmsim.interrupts import critical


def load(module: str, *, what: str, extra: str):
    """The module ``module``; ModuleNotFoundError "WHAT needs MODULE, which is not installed: pip
    install "pbmsim[EXTRA]"" when it cannot be imported."""
    try:
        with critical():
            return importlib.import_module(module)
    except ImportError:
        raise ModuleNotFoundError(f'{what} needs {module}, which is not installed: pip install "pbmsim[{extra}]"') from None
