"""MCAP logs of pbmsim runs: :class:`LogWriter` writes one, :func:`read_log` reads it back.

The layout (topics, schemas, metadata, the scene attachment) is described in
:mod:`pbmsim.log.writer`; the bit-exact state encoding in :mod:`pbmsim.log.cdr`.
"""

from pbmsim.log.reader import Log, StateFrame, read_log
from pbmsim.log.writer import LogWriter

__all__ = ["Log", "LogWriter", "StateFrame", "read_log"]
