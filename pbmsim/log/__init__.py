"""MCAP logs of pbmsim runs: :class:`LogWriter` writes one, :func:`read_log` reads it back.

The layout (topics, schemas, metadata, the scene attachment) is described in
:mod:`pbmsim.log.writer`; the bit-exact state encoding in :mod:`pbmsim.log.cdr`. The names below
are imported on first use, so that a run, which only writes, does not import the reader.
"""

__all__ = ["Log", "LogWriter", "StateFrame", "read_log"]


def __getattr__(name):
    if name == "LogWriter":
        from pbmsim.log.writer import LogWriter

        return LogWriter
    if name in __all__:
        from pbmsim.log import reader

        return getattr(reader, name)
    raise AttributeError(f"module 'pbmsim.log' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
