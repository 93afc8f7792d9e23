"""``pbmsim new``: start a scene from a commented template (``pbmsim/templates/*.yaml``)."""

import re
from pathlib import Path
from typing import Optional

import typer

from pbmsim.cli.app import app, fail
from pbmsim.cli.outputs import check_output, write_output
from pbmsim.errors import CommandError, Position, UserError

#: The templates, each a valid scene: ``pbmsim/templates/<name>.yaml``.
TEMPLATES = ("empty", "bouncing", "chain", "cloth")
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_-]{0,63}$")  # the scene format's `name`


def template_text(template: str, name: str) -> str:
    """The template's text with ``name:`` set to ``name``, after the schema modeline (so that an
    editor with the YAML language server checks and completes it as it is typed)."""
    from importlib import resources

    from pbmsim.scene.schema import modeline

    text = resources.files("pbmsim").joinpath("templates", f"{template}.yaml").read_text(encoding="utf-8")
    return modeline() + re.sub(r"(?m)^name: .*$", f"name: {name}", text, count=1)


@app.command()
def new(
    name: str = typer.Argument(..., help="The scene's name (letters, digits, _ and -); the file is NAME.yaml unless -o."),
    template: str = typer.Option("empty", "--template", "-t", help=f"Start from: {', '.join(TEMPLATES)}."),
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="The scene file to write; default NAME.yaml here."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing file."),
) -> None:
    """Write a commented starter scene that validates and runs as it is.

    Example: pbmsim new flag --template cloth && pbmsim run flag.yaml
    """
    from pbmsim.errors import did_you_mean

    path = output if output is not None else Path(f"{name}.yaml")
    try:
        if template not in TEMPLATES:
            raise CommandError.at(Position("--template"), f"unknown template '{template}'{did_you_mean(template, TEMPLATES)}; "
                                                          f"choose one of: {', '.join(TEMPLATES)}")
        if not _NAME.match(name):
            raise CommandError.at(Position(name), "is not a scene name: start with a letter or _, then letters, digits, _ "
                                                  "or - (at most 64); e.g. my_scene")
        check_output(path, force=force, what="scene", example="scene.yaml")
        write_output(path, template_text(template, name).encode("utf-8"), force=force, what="scene")
    except UserError as error:
        fail(error)
    typer.echo(f"wrote {path} (template {template}); next: pbmsim run {path}")
