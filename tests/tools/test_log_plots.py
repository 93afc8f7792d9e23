"""Plots of a log: every particle drawn its own way, solver counters on a log scale."""

from __future__ import annotations

import pytest

import pbmsim
from pbmsim.tools.plot import log_figure

from helpers import logged, scene_text

pytest.importorskip("matplotlib")

#: 20 free particles falling side by side: as many trajectories as `plot` draws at most.
DROPS = scene_text("particles:\n" + "".join(f"  - {{name: p{k}, x: [{k}, 0], v: [0, {k}]}}\n" for k in range(20))
                   + "forces:\n  - {type: gravity}\n", method="rk4", dt=0.01, duration=0.5)


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    return pbmsim.read_log(logged(DROPS, tmp_path_factory.mktemp("plots") / "drops.mcap"))


def test_every_trajectory_of_twenty_has_its_own_colour_and_line_style(log):
    ax = log_figure(log, "trajectory").axes[0]
    paths = [line for line in ax.get_lines() if line.get_linestyle() != "None"]
    assert len(paths) == 20
    assert len({(line.get_color(), line.get_linestyle()) for line in paths}) == 20
    assert len(ax.get_legend().get_texts()) == 20


def test_solver_counters_are_on_a_log_scale(log):
    assert log_figure(log, "stats").axes[0].get_yscale() == "log"


def test_trajectories_are_chosen_by_scene_selectors(log):
    ax = log_figure(log, "trajectory", particles=["p1", "p2"]).axes[0]
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["p1", "p2"]
