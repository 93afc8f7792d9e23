"""The ``pbmsim`` command line: ``app`` is the typer application, ``main`` the console script.

``OPENBLAS_NUM_THREADS`` defaults to 1 (see below). SIGINT and SIGTERM are taken over first
(``pbmsim.cli.signals``), before typer and the commands are imported, so that a Ctrl-C during
start-up too ends in one line and exit 130, not a traceback.

The modules of commands take their annotations as objects, not ``from __future__ import
annotations`` strings: typer reads the signature of every command whenever the command line is
built, and would compile and evaluate each string.
"""

import os

# One OpenBLAS thread unless the user asks for more: nothing pbmsim steps goes through BLAS (its
# bits must not depend on a BLAS kernel), and starting OpenBLAS's thread pool when numpy loads
# costs a small scene's run a noticeable part of its start-up. Set before anything imports numpy.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from pbmsim.cli import signals  # noqa: E402

signals.install()

from pbmsim.cli.app import app, main  # noqa: E402
from pbmsim.cli import scene_commands, log_commands, bench_commands  # noqa: E402,F401  (register the commands)
from pbmsim.cli import new_command, plot_commands, render_command, sweep_commands  # noqa: E402,F401

__all__ = ["app", "main"]
