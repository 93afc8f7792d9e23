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

import os
import sys

import typer

from pbmsim.cli.help_text import PlainGroup
from pbmsim.errors import Terminated, UserError, one_line

#: The environment variable a shell's completion script sets (click's naming: _<PROG>_COMPLETE).
COMPLETE_VAR = "_PBMSIM_COMPLETE"

app = typer.Typer(
    cls=PlainGroup,
    add_completion=True,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
    help="Simulate Witkin & Baraff particle systems from YAML scene files and log them to MCAP.",
)


def _print_version(asked: bool) -> None:
    if asked:
        from pbmsim.fingerprint import package_version

        typer.echo(f"pbmsim {package_version('pbmsim')}")
        raise typer.Exit(0)


@app.callback()
def _options(version: bool = typer.Option(False, "--version", callback=_print_version, is_eager=True,
                                          help="Print pbmsim's version and exit.")) -> None:
    """Simulate Witkin & Baraff particle systems from YAML scene files and log them to MCAP."""


def fail(error: UserError) -> None:
    """Print every problem of a user error, one per line (escaped: it may quote a file), and exit
    with its code."""
    for problem in error.problems:
        typer.echo(one_line(str(problem)), err=True)
    raise typer.Exit(error.exit_code)


def check_backend_option(backend: str | None) -> None:
    """Refuse a --backend that is not auto, numpy or compiled."""
    from pbmsim.engine.backends.compiled import BACKENDS

    if backend is not None and backend not in BACKENDS:
        from pbmsim.errors import CommandError, Position
        from pbmsim.errors import did_you_mean

        raise CommandError.at(
            Position("--backend"),
            f"unknown backend '{backend}'{did_you_mean(backend, BACKENDS)}; choose one of: {', '.join(BACKENDS)}",
        )


def _click_exceptions():
    """click's exception classes: typer ≥ 0.2x carries its own copy of click, older ones use it."""
    try:
        from typer._click import exceptions
    except ImportError:
        from click import exceptions
    return exceptions


def main() -> None:
    """The console script: run the command of ``sys.argv``, then exit with its code."""
    from pbmsim.cli import signals

    signals.install()  # already done by importing pbmsim.cli; again for a caller that did not
    try:
        code = _command_code(sys.argv[1:])
    except (KeyboardInterrupt, Terminated) as stop:  # anywhere: in click, a command, a message
        code = signals.stopped(stop)
    except Exception as error:
        # A stop raised where Python wraps what is raised (e.g. in a class body's __set_name__,
        # as a RuntimeError) is still a stop.
        stop = signals.stop_behind(error)
        if stop is None:
            raise
        code = signals.stopped(stop)
    signals.closing()
    sys.exit(code)


def _option_meant(name: str, options: list[str]) -> str:
    """`` (did you mean --x?)`` for an option close to ``name`` by its letters, else ""."""
    from pbmsim.errors import closest

    words = {option.lstrip("-"): option for option in options}
    close = closest(name.lstrip("-"), words)
    return f" (did you mean {words[close]}?)" if close is not None else ""


def _command_code(args: list[str]) -> int:
    """Run the command of ``args``; its exit code, with user errors said in one line each."""
    click = _click_exceptions()
    try:
        return _invoke(args)
    except UserError as error:  # raised outside a command's own handling
        for problem in error.problems:
            print(one_line(str(problem)), file=sys.stderr)
        return error.exit_code
    except click.UsageError as error:
        command = error.ctx.command_path if error.ctx is not None else "pbmsim"
        message = error.format_message().rstrip(".")
        if isinstance(error, click.NoSuchOption):  # click's suggestion counts the dashes alike: --bogus ~ --host
            message = f"No such option: {error.option_name}{_option_meant(error.option_name, error.possibilities or [])}"
        print(f"{command}: {message}; see '{command} --help'", file=sys.stderr)
        return 2
    except click.ClickException as error:  # e.g. a file option that cannot be opened
        print(f"pbmsim: {error.format_message()}", file=sys.stderr)
        return error.exit_code
    except typer.Abort:  # Ctrl-C or end of input at a prompt
        raise KeyboardInterrupt from None


def _invoke(args: list[str]) -> int:
    """Parse ``args`` and run the command, as typer's own main does, except that Ctrl-C is not
    caught here: typer would turn it into a silent exit 130, and click into a blank line."""
    import errno

    import typer.main

    command = typer.main.get_command(app)
    instruction = os.environ.get(COMPLETE_VAR)
    if instruction:  # a shell's completion request: answered, then exit (as typer's own main does)
        from typer.completion import shell_complete

        return shell_complete(command, {}, "pbmsim", COMPLETE_VAR, instruction)
    try:
        with command.make_context("pbmsim", args) as ctx:
            result = command.invoke(ctx)
    except typer.Exit as done:  # a command's own exit code, and --help
        return done.exit_code
    except OSError as error:
        if error.errno != errno.EPIPE:
            raise
        # The reader of stdout went away (e.g. `| head`): exit quietly, as typer does.
        try:
            from typer._click.utils import PacifyFlushWrapper
        except ImportError:
            from click.utils import PacifyFlushWrapper

        sys.stdout = PacifyFlushWrapper(sys.stdout)
        sys.stderr = PacifyFlushWrapper(sys.stderr)
        return 1
    return result if isinstance(result, int) else 0
