"""The sweep's parts: a plan of one task per combination, with readable unique log names, and
runs whose every ending, even a bug, becomes a row."""

from __future__ import annotations

from pathlib import Path

from pbmsim.tools import sweep, sweep_plan, sweep_summary


def test_log_names_are_indexed_and_keep_only_file_safe_characters(scene, tmp_path):
    tasks = sweep_plan.plan(scene, ["particles.bob.x=[1, 0],[2, 0]"], ["rk4"], tmp_path, force=False)
    assert [Path(t.log).name for t in tasks] == ["swing-0_particles.bob.x=1_0_rk4.mcap", "swing-1_particles.bob.x=2_0_rk4.mcap"]
    assert [t.params for t in tasks] == [(("particles.bob.x", "[1, 0]"),), (("particles.bob.x", "[2, 0]"),)]


def test_without_overrides_a_sweep_is_one_run_of_the_scene_as_it_is(scene, tmp_path):
    (task,) = sweep_plan.plan(scene, [], [], tmp_path, force=False)
    assert Path(task.log).name == "swing-0.mcap" and task.params == () and task.method is None
    assert b"no overrides" in task.source


def test_a_bug_inside_one_run_becomes_an_error_row(scene, tmp_path, monkeypatch):
    (task,) = sweep_plan.plan(scene, [], [], tmp_path, force=False)

    def broken(*args, **kwargs):
        raise ZeroDivisionError("division by zero")

    monkeypatch.setattr("pbmsim.model.build.build", broken)
    row = sweep.run_task(task)
    assert (row.status, row.reason) == ("error", "ZeroDivisionError: division by zero")
    header, line = sweep_summary.csv_rows([row])
    assert dict(zip(header, line))["status"] == "error"
