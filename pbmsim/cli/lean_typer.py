"""Two things typer does for every command line that pbmsim's do not need, avoided:

* Drawing help imports typer's ``rich_utils``, which imports rich.markdown (markdown-it) for
  ``rich_markup_mode="markdown"`` and rich.traceback (rich.pretty) for pretty exceptions: pbmsim
  uses neither, and they cost more than the rest of the help. ``light_help_renderer`` imports
  ``rich_utils`` with stand-ins for the one class it takes from each.
* A flag not given on the command line whose default is None (``--help``, and typer's
  ``--install-completion`` and ``--show-completion``) is coerced by a pydantic adapter built for
  the purpose, which imports pydantic (``pbmsim replay --help`` would import it for that alone);
  a flag whose value is already a bool is not. ``false_by_default`` makes their default False,
  which their callbacks take as "not given", as they take None.
"""

from __future__ import annotations

import importlib
import sys
import types

#: The modules typer's help renderer imports that help in rich markup never uses, with the one
#: class it takes from each.
UNUSED_BY_HELP = {"rich.markdown": "Markdown", "rich.traceback": "Traceback"}


class _Deferred(type):
    """A stand-in for a class of a module not imported yet: calling it, reading an attribute of it
    or an isinstance check imports the module and uses the real class."""

    def real(cls):
        return getattr(importlib.import_module(cls.module_name), cls.__name__)

    def __call__(cls, *args, **kwargs):
        return cls.real()(*args, **kwargs)

    def __getattr__(cls, name):
        return getattr(cls.real(), name)

    def __instancecheck__(cls, instance):
        return isinstance(instance, cls.real())


def light_help_renderer() -> None:
    """Import typer's help renderer (once) with stand-ins for the classes it takes from the
    modules ``UNUSED_BY_HELP``, so that drawing help does not import them; a stand-in imports its
    module if it is ever used. The stand-in modules leave ``sys.modules`` straight after, so any
    other import of them gets the real one. A typer that takes more from them is imported the
    usual way."""
    if "typer.rich_utils" in sys.modules:
        return
    stand_ins = {}
    for module_name, class_name in UNUSED_BY_HELP.items():
        if module_name not in sys.modules:
            stand_ins[module_name] = types.ModuleType(module_name)
            setattr(stand_ins[module_name], class_name, _Deferred(class_name, (), {"module_name": module_name}))
    sys.modules.update(stand_ins)
    try:
        importlib.import_module("typer.rich_utils")
    except ImportError:
        pass  # a typer that imports more of these modules: imported below, with them
    finally:
        for module_name, module in stand_ins.items():
            if sys.modules.get(module_name) is module:
                del sys.modules[module_name]
    importlib.import_module("typer.rich_utils")


def lightly_drawn(format_help):
    """``format_help`` (a command's) with typer's help renderer imported by ``light_help_renderer``
    first."""
    def format_lightly(ctx, formatter):
        light_help_renderer()
        return format_help(ctx, formatter)
    return format_lightly


def false_by_default(param) -> None:
    """Make the default of a flag False where it is None (see the module docstring)."""
    if getattr(param, "is_flag", False) and param.default is None and _annotation(param) is bool:
        param.default = False


def _annotation(param):
    return getattr(getattr(param, "type_descriptor", None), "validation_annotation", None)
