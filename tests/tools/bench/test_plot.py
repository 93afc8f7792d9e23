"""`pbmsim bench --plot`: a readable PNG, nothing dropped silently, a clear message without matplotlib.

matplotlib is in the ``test`` extra, so these run in CI; they are not skipped without it.
"""

from __future__ import annotations

import builtins
import struct

import pytest
from typer.testing import CliRunner

import pbmsim.cli.bench_commands  # noqa: F401  (registers `bench` on the app)
from pbmsim.tools.bench.plot import MISSING, figure, write_plot
from pbmsim.tools.bench.sweep import Row
from pbmsim.cli.app import app

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def bench(*args):
    result = CliRunner().invoke(app, ["bench", *map(str, args)])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result


def png_size(data: bytes) -> tuple[int, int]:
    """(width, height) from the IHDR chunk, which must follow the signature."""
    assert data[:8] == PNG_SIGNATURE
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def at(problem, solver, knob, value, seconds, err, note=""):
    return Row(problem, solver, knob, value, steps=10, nfev=40, time_min_s=seconds, time_median_s=seconds,
               err_final=err, err_l2=err, err_max=err, note=note)


def test_a_quick_sweep_writes_a_valid_png(tmp_path):
    out = tmp_path / "wp.png"
    result = bench("--quick", "--problem", "damped_oscillator", "--problem", "kepler", "-s", "rk4", "-s", "verlet",
                   "-s", "dop853", "--plot", out)
    assert result.exit_code == 0, result.output
    data = out.read_bytes()
    assert len(data) > 0
    width, height = png_size(data)
    assert width > 400 and height > 300


def test_the_plot_never_overwrites_an_existing_png_without_force(tmp_path):
    out = tmp_path / "wp.png"
    out.write_bytes(b"keep me")
    result = bench("--quick", "--problem", "drag_projectile", "-s", "rk4", "--plot", out)
    assert result.exit_code == 2 and "--force" in result.output and str(out) in result.output
    assert out.read_bytes() == b"keep me"
    result = bench("--quick", "--problem", "drag_projectile", "-s", "rk4", "--plot", out, "--force")
    assert result.exit_code == 0, result.output
    assert out.read_bytes()[:8] == PNG_SIGNATURE


def test_write_plot_refuses_an_existing_file_itself(tmp_path):
    out = tmp_path / "wp.png"
    out.write_bytes(b"keep me")
    with pytest.raises(FileExistsError):
        write_plot([at("p", "rk4", "dt", 0.1, 0.01, 1e-3)], out)
    assert out.read_bytes() == b"keep me"


def test_the_plot_must_be_a_png_and_its_directory_must_exist(tmp_path):
    result = bench("--quick", "--problem", "drag_projectile", "-s", "rk4", "--plot", tmp_path / "wp.pdf")
    assert result.exit_code == 2 and ".png" in result.output
    result = bench("--quick", "--problem", "drag_projectile", "-s", "rk4", "--plot", tmp_path / "nowhere" / "wp.png")
    assert result.exit_code == 2 and "does not exist" in result.output
    assert list(tmp_path.iterdir()) == []


def test_without_matplotlib_the_plot_is_one_message_and_exit_2_before_any_sweep(tmp_path, monkeypatch):
    real_import = builtins.__import__

    def no_matplotlib(name, *args, **kwargs):
        if name == "matplotlib" or name.startswith("matplotlib."):
            raise ImportError(f"No module named '{name}'")
        return real_import(name, *args, **kwargs)

    def no_sweep(*args, **kwargs):
        raise AssertionError("the sweep ran although the plot cannot be drawn")

    monkeypatch.setattr(builtins, "__import__", no_matplotlib)
    monkeypatch.setattr("pbmsim.tools.bench.sweep.sweep", no_sweep)
    out = tmp_path / "wp.png"
    result = bench("--quick", "--problem", "damped_oscillator", "-s", "rk4", "--plot", out)
    assert result.exit_code == 2
    assert result.output.strip() == MISSING == '--plot needs matplotlib: pip install "pbmsim[plot]"'
    assert not out.exists()


def test_blowups_and_skipped_points_are_listed_in_the_panel_legend_not_dropped():
    rows = [
        at("chain", "rk4", "dt", 0.01, None, None, note="blowup"),
        at("chain", "rk4", "dt", 0.005, None, None, note="blowup"),
        at("chain", "rk4", "dt", 0.0025, 0.2, 1e-6),
        at("chain", "rk4", "dt", 0.00125, 0.4, 1e-8),
        at("chain", "euler", "dt", 0.01, None, None, note="blowup"),  # nothing measured at all
        at("chain", "dop853", "rtol", 1e-3, 0.1, 1e-5),
        at("chain", "dop853", "rtol", 1e-11, None, None, note="skipped: predicted 30 s > budget 20 s"),
        at("ball", "rk4", "dt", 0.01, 0.01, 0.0),  # an exact answer: drawn at the bottom, not lost
    ]
    fig = figure(rows)
    chain, ball = (ax for ax in fig.axes if ax.get_visible())
    assert chain.get_title() == "chain" and ball.get_title() == "ball"
    legend = [t.get_text() for t in chain.get_legend().get_texts()]
    assert legend == ["rk4: 2 blow-ups", "euler: 1 blow-up", "dop853: 1 skipped"]
    assert ball.get_legend() is None
    # the figure legend names every solver, the all-blown-up one too, and the front marker
    names = [t.get_text() for t in fig.legends[0].get_texts()]
    assert names == ["rk4", "euler", "dop853 (rtol)", "Pareto front"]
    assert ball.has_data()


def test_a_solver_has_the_same_colour_and_marker_whichever_solvers_it_is_plotted_with():
    def drawn(solvers):
        rows = [at("ball", s, "dt", dt, 0.1 * dt, dt) for s in solvers for dt in (0.01, 0.005)]
        ax = next(a for a in figure(rows).axes if a.get_visible())
        return {line.get_color(): line.get_marker() for line in ax.get_lines() if line.get_label() != "_nolegend_"
                and line.get_linestyle() != "None"}

    alone = drawn(["rk4"])
    with_others = drawn(["euler", "verlet", "rk4"])
    assert alone and set(alone.items()) <= set(with_others.items())
