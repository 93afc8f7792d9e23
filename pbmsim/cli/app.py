"""The ``pbmsim`` command line. User mistakes become one message each and an exit code:

====  =====================================================================
0     success
1     a comparison found a difference (replay --verify, diff, check)
2     bad input: scene, log file or command line (nothing was written)
3     the simulation failed (e.g. a non-finite state); the log is kept, marked failed
130   interrupted by Ctrl-C; the log is kept, marked interrupted
143   terminated by SIGTERM; the log is kept, marked interrupted
====  =====================================================================
"""

from __future__ import annotations

import signal
import sys

import typer

from pbmsim.errors import Terminated, UserError

app = typer.Typer(
    add_completion=True,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Simulate Witkin & Baraff particle systems from YAML scene files and log them to MCAP.",
)


def fail(error: UserError) -> None:
    """Print every problem of a user error, one per line, and exit with its code."""
    for problem in error.problems:
        typer.echo(str(problem), err=True)
    raise typer.Exit(error.exit_code)


def _terminate(signum, frame):
    raise Terminated()


def main() -> None:
    signal.signal(signal.SIGTERM, _terminate)
    try:
        app()
    except UserError as error:  # raised outside a command's own handling
        for problem in error.problems:
            print(problem, file=sys.stderr)
        sys.exit(error.exit_code)
