"""The ``pbmsim`` command line. User mistakes become one message each and an exit code:

====  =====================================================================
0     success
1     a comparison found a difference (replay --verify, diff, check)
2     bad input: scene, log file or command line (nothing was written)
3     the simulation failed (e.g. a non-finite state); the log is kept, marked failed;
      for sweep: some run failed (its row in sweep.csv says why)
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


def check_backend_option(backend: str | None) -> None:
    """Refuse a --backend that is not auto, numpy or compiled."""
    from pbmsim.engine.compiled import BACKENDS

    if backend is not None and backend not in BACKENDS:
        from pbmsim.errors import CommandError, Position
        from pbmsim.scene.messages import did_you_mean

        raise CommandError.at(
            Position("--backend"),
            f"unknown backend '{backend}'{did_you_mean(backend, BACKENDS)}; choose one of: {', '.join(BACKENDS)}",
        )


def _terminate(signum, frame):
    raise Terminated()


def _click_exceptions():
    """click's exception classes: typer ≥ 0.2x carries its own copy of click, older ones use it."""
    try:
        from typer._click import exceptions
    except ImportError:
        from click import exceptions
    return exceptions


def main() -> None:
    click = _click_exceptions()
    signal.signal(signal.SIGTERM, _terminate)
    try:
        # Not standalone: click's usage errors come here, to be said in one line like every
        # other mistake (click would draw a box of several).
        code = app(standalone_mode=False, prog_name="pbmsim")
    except UserError as error:  # raised outside a command's own handling
        for problem in error.problems:
            print(problem, file=sys.stderr)
        sys.exit(error.exit_code)
    except click.UsageError as error:
        command = error.ctx.command_path if error.ctx is not None else "pbmsim"
        message = error.format_message().rstrip(".")
        print(f"{command}: {message}; see '{command} --help'", file=sys.stderr)
        sys.exit(2)
    except click.ClickException as error:  # e.g. a file option that cannot be opened
        print(f"pbmsim: {error.format_message()}", file=sys.stderr)
        sys.exit(error.exit_code)
    except typer.Abort:  # Ctrl-C at a prompt
        sys.exit(130)
    sys.exit(code if isinstance(code, int) else 0)
