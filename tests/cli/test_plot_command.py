"""`pbmsim plot`: PNGs of a log's energy, trajectories and solver statistics and of a bench CSV,
never over an existing file, and one message with exit 2 for every kind of bad input."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
from typer.testing import CliRunner

import pbmsim.tools.bench.plot as bench_plot
from helpers import SWING
from pbmsim.tools.bench.report import csv_text
from pbmsim.tools.bench.sweep import Row
from pbmsim.cli import app

REPO = Path(__file__).resolve().parents[2]


def pbmsim(*args: str | Path):
    result = CliRunner().invoke(app, [str(a) for a in args])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


@pytest.fixture(scope="module")
def swing(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("swing")
    (tmp / "swing.yaml").write_text(SWING)
    assert pbmsim("run", tmp / "swing.yaml", "-o", tmp / "swing.mcap", "-q").exit_code == 0
    return tmp / "swing.mcap"


@pytest.fixture
def log(swing, tmp_path) -> Path:
    """The swing log in a directory of its own (so default outputs do not meet)."""
    copy = tmp_path / "swing.mcap"
    copy.write_bytes(swing.read_bytes())
    return copy


@pytest.mark.parametrize("quantity", ["energy", "trajectory", "stats"])
def test_plot_writes_a_png_named_after_the_log_and_quantity_next_to_it(log, quantity):
    result = pbmsim("plot", log, "--quantity", quantity)
    png = log.with_name(f"swing-{quantity}.png")
    assert result.exit_code == 0, result.output
    assert result.stdout == f"wrote {png}\n"
    assert png.stat().st_size > 10_000 and png_size(png) == (800, 500)


def test_plot_draws_chosen_particles_of_a_3d_log_on_chosen_axes(tmp_path):
    out = tmp_path / "box.png"
    result = pbmsim("plot", REPO / "scenes" / "golden" / "particles_in_a_box.mcap", "--quantity", "trajectory",
                    "-p", "a", "-p", "c", "--axes", "xz", "-o", out)
    assert result.exit_code == 0, result.output
    assert png_size(out) == (800, 500)


def test_plot_draws_the_work_precision_plot_of_a_bench_csv(tmp_path):
    rows = [Row("kepler", solver, "dt", dt, steps=n, nfev=4 * n, time_min_s=1e-4 * n, time_median_s=1e-4 * n,
                err_final=err, err_l2=err, err_max=err)
            for solver in ("rk4", "verlet") for dt, n, err in ((0.01, 100, 1e-4), (0.005, 200, 1e-6))]
    csv = tmp_path / "kepler.csv"
    csv.write_text(csv_text(rows))
    result = pbmsim("plot", csv)
    assert result.exit_code == 0, result.output
    assert png_size(tmp_path / "kepler.png")[0] > 0


def test_plot_never_overwrites_a_png_without_force(log):
    png = log.with_name("swing-energy.png")
    png.write_bytes(b"precious")
    result = pbmsim("plot", log)
    assert result.exit_code == 2 and result.stderr == f"{png}: the file already exists; pass --force to overwrite it\n"
    assert png.read_bytes() == b"precious"
    assert pbmsim("plot", log, "--force").exit_code == 0 and png_size(png) == (800, 500)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--quantity", "energi"], "--quantity: unknown quantity 'energi' (did you mean 'energy'?); choose one of: energy, trajectory, stats"),
        (["--quantity", "trajectory", "-p", "bobb"], "--particle: unknown particle or group 'bobb' (did you mean 'bob'?); it has: nail, bob"),
        (["--quantity", "trajectory", "--axes", "xz"], "--axes: 'xz' is not two different axes of this 2-D log; give one of: xy, yx"),
        (["-o", "plot.jpg"], "plot.jpg: pbmsim plot writes a PNG; give a file name ending in .png"),
    ],
    ids=["unknown quantity", "unknown particle", "axes", "not png"],
)
def test_bad_options_are_one_message_and_exit_2(log, args, message):
    result = pbmsim("plot", log, *args)
    assert result.exit_code == 2
    assert result.stderr == message + "\n"
    assert not list(log.parent.glob("*.png"))


def test_a_file_that_is_not_a_log_is_one_message_and_exit_2(tmp_path):
    notes = tmp_path / "notes.mcap"
    notes.write_text("hello\n")
    result = pbmsim("plot", notes)
    assert result.exit_code == 2
    assert result.stderr == f"{notes}: not an MCAP file (it starts with b'hello\\n'); give a log written by `pbmsim run`\n"


def test_a_log_without_diagnostics_cannot_plot_energy(tmp_path):
    scene = tmp_path / "quiet.yaml"
    scene.write_text(SWING.replace("output: {interval: 0.1}", "output: {interval: 0.1, diagnostics: false}"))
    assert pbmsim("run", scene, "-o", tmp_path / "quiet.mcap", "-q").exit_code == 0
    result = pbmsim("plot", tmp_path / "quiet.mcap")
    assert result.exit_code == 2 and result.stderr.count("\n") == 1
    assert "the log has no diagnostics" in result.stderr


def test_a_csv_that_is_not_from_bench_is_one_message_at_its_header(tmp_path):
    csv = tmp_path / "table.csv"
    csv.write_text("a,b\n1,2\n")
    result = pbmsim("plot", csv)
    assert result.exit_code == 2
    assert result.stderr.startswith(f"{csv}:1:1: not a CSV file of `pbmsim bench --csv`: no column 'problem'")


def test_without_matplotlib_plot_says_which_extra_to_install(log, monkeypatch):
    def missing():
        raise bench_plot.PlotUnavailable()

    monkeypatch.setattr(bench_plot, "load_matplotlib", missing)
    result = pbmsim("plot", log)
    assert result.exit_code == 2
    assert result.stderr == "pbmsim plot needs matplotlib: pip install 'pbmsim[plot]'\n"
