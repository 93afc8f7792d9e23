"""pbmsim: YAML scene → pydantic spec (validated, with file:line:col errors) → built engine (only
what the scene needs) → chosen solver → MCAP log → replay, diff, golden checks.

The particle-system design of Witkin & Baraff's SIGGRAPH course notes *Physically Based Modeling*.
The public API (``load``, ``loads``, ``simulate``, ``read_log``; docs/python-api.md) is imported
on first use so that ``pbmsim`` itself imports nothing heavy.
"""

__version__ = "0.1.0"
__all__ = ["load", "loads", "simulate", "read_log"]


def __getattr__(name):
    if name in __all__:
        from pbmsim import api

        return getattr(api, name)
    raise AttributeError(f"module 'pbmsim' has no attribute {name!r}")


def __dir__():
    """The lazy API too, for dir() and tab completion."""
    return sorted(set(globals()) | set(__all__))
