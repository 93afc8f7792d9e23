"""`pbmsim new`: every template is a commented scene that validates and runs, named as asked,
never written over an existing file without --force."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

import pbmsim
from pbmsim.cli import app
from pbmsim.cli.new_command import TEMPLATES
from pbmsim.model.build import build


def pbmsim_cli(*args: str | Path):
    result = CliRunner().invoke(app, [str(a) for a in args])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result


@pytest.mark.parametrize("template", TEMPLATES)
def test_every_template_writes_a_commented_scene_that_validates_and_runs(template, tmp_path):
    path = tmp_path / "mine.yaml"
    result = pbmsim_cli("new", "my_scene", "--template", template, "-o", path)
    assert result.exit_code == 0, result.output
    assert result.stdout == f"wrote {path} (template {template}); next: pbmsim run {path}\n"
    text = path.read_text()
    assert text.splitlines()[1].startswith("# A starter scene made by `pbmsim new`") and "\nname: my_scene\n" in text
    scene = pbmsim.load(path)
    assert scene.spec.name == "my_scene"
    result = pbmsim.simulate(build(scene), duration=0.05)
    assert result.run.status == "ok" and np_finite(result.x)


def np_finite(x) -> bool:
    import numpy as np

    return bool(np.isfinite(x).all())


def test_new_writes_name_dot_yaml_in_the_current_directory_by_default(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert pbmsim_cli("new", "drop").exit_code == 0
    assert pbmsim.load(tmp_path / "drop.yaml").spec.name == "drop"


def test_new_never_overwrites_a_file_without_force(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("precious")
    result = pbmsim_cli("new", "s", "-o", path)
    assert result.exit_code == 2 and result.stderr == f"{path}: the file already exists; pass --force to overwrite it\n"
    assert path.read_text() == "precious"
    assert pbmsim_cli("new", "s", "-o", path, "--force", "-t", "chain").exit_code == 0
    assert pbmsim.load(path).spec.name == "s"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["s", "-t", "clth"], "--template: unknown template 'clth' (did you mean 'cloth'?); choose one of: empty, bouncing, chain, cloth"),
        (["9lives"], "9lives: is not a scene name: start with a letter or _, then letters, digits, _ or - (at most 64); e.g. my_scene"),
    ],
)
def test_a_bad_template_or_name_is_one_message_and_exit_2(tmp_path, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    result = pbmsim_cli("new", *args)
    assert result.exit_code == 2 and result.stderr == message + "\n"
    assert not list(tmp_path.iterdir())


def test_a_new_scene_starts_with_the_modeline_of_the_installed_schema(tmp_path):
    from pbmsim.scene.schema import installed_path

    result = CliRunner().invoke(app, ["new", "flag", "-t", "cloth", "-o", str(tmp_path / "flag.yaml")])
    assert result.exit_code == 0, result.output
    first = (tmp_path / "flag.yaml").read_text().splitlines()[0]
    assert first == f"# yaml-language-server: $schema={installed_path().as_uri()}"
