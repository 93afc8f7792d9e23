"""The ``pbmsim`` command line: ``app`` is the typer application, ``main`` the console script."""

from pbmsim.cli.app import app, main
from pbmsim.cli import scene_commands, log_commands, bench_commands  # noqa: E402,F401  (register the commands)
from pbmsim.cli import new_command, plot_commands, sweep_commands  # noqa: E402,F401

__all__ = ["app", "main"]
