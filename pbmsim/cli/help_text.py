"""How commands, options and arguments read in help and usage lines: placeholders in words a user
writes (SCENE, FILE, NUMBER), never Python's types (``<list[float]>``); flags shown as flags; and
help texts shown as written: typer renders them as rich markup, which would take "[s]" or
"pbmsim[fast]" for a style and drop it, so they are escaped."""

from __future__ import annotations

import enum
import typing
from pathlib import Path

from typer.core import TyperGroup

from pbmsim.cli.lean_typer import false_by_default, light_help_renderer, lightly_drawn


class PlainGroup(TyperGroup):
    """The ``pbmsim`` group: every command's placeholders plain (``plain_metavars``), however the
    command line is built (the console script, typer's test runner)."""

    def make_context(self, *args, **kwargs):
        # Here, not at construction: typer adds its completion options after it.
        if not getattr(self, "plain", False):
            plain_metavars(self)
            self.plain = True
        return super().make_context(*args, **kwargs)

    def format_help(self, ctx, formatter):
        light_help_renderer()
        return super().format_help(ctx, formatter)

#: Placeholders by the value's type.
BY_TYPE = {float: "NUMBER", int: "N", str: "TEXT", Path: "FILE"}
#: Placeholders by parameter name, where the name says more than the type.
BY_NAME = {"golden": "DIR", "reference": "LOG", "at": "SECONDS", "dt": "SECONDS", "duration": "SECONDS",
           "particle": "NAME", "problem": "NAME", "solver": "NAME", "backend": "NAME", "template": "NAME",
           "quantity": "NAME", "axes": "AXES", "scheduler": "NAME", "set": "KEY=VALUES", "jobs": "N",
           "viz_every": "N", "rtol": "NUMBER", "atol": "NUMBER"}


def plain_metavars(command) -> None:
    """Give every argument and option of ``command`` and its subcommands a plain placeholder
    unless one was written for it: arguments their own name in capitals (SCENE, LOG), options a
    word for what they take (a choice its values, a|b|c); flags none."""
    for sub in getattr(command, "commands", {}).values():
        plain_metavars(sub)
    command.help = _escaped(command.help)
    command.get_help_option = _flag_shown_as_flag(command.get_help_option)  # made per context
    if not isinstance(command, PlainGroup):
        command.format_help = lightly_drawn(command.format_help)
    for param in command.params:
        false_by_default(param)
        param.help = _escaped(getattr(param, "help", None))
        if getattr(param, "is_flag", False) or _value_type(param) is bool:
            param.display_type_rich = _no_type  # a flag takes no value: no <bool>
            continue
        if param.metavar is not None:
            continue
        if param.param_type_name == "argument":
            param.metavar = param.name.upper()
            # The help says what the argument is; typer would add a type such as <list[Path]>.
            param.display_type_rich = _no_type
            continue
        kind = _value_type(param)
        if isinstance(kind, type) and issubclass(kind, enum.Enum):
            param.metavar = "|".join(str(member.value) for member in kind)
        else:
            param.metavar = BY_NAME.get(param.name) or BY_TYPE.get(kind, "VALUE")


def _escaped(text: str | None) -> str | None:
    """``text`` with every "[" taken literally by rich markup."""
    return None if text is None else text.replace("[", "\\[")


def _flag_shown_as_flag(make_help_option):
    def help_option(ctx):
        option = make_help_option(ctx)
        if option is not None:
            option.display_type_rich = _no_type
            false_by_default(option)
        return option
    return help_option


def _no_type(ctx) -> None:
    return None


def _value_type(param):
    """The type of one value of ``param`` (of each, for a repeatable option)."""
    annotation = getattr(getattr(param, "type_descriptor", None), "annotation", None)
    if typing.get_origin(annotation) in (list, tuple):
        annotation = typing.get_args(annotation)[0]
    if typing.get_origin(annotation) is typing.Union:  # Optional[X]
        annotation = next(a for a in typing.get_args(annotation) if a is not type(None))
    return annotation
