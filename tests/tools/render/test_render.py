"""pbmsim render: a run drawn from its log alone as PNG, GIF, MP4 or an HTML player, following
the timeline's topology, with one clear message for every mistake."""

from __future__ import annotations

import io
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

import pbmsim
from pbmsim.cli.app import app
from pbmsim.log.reader import read_log
from pbmsim.tools.render import pictures as P
from pbmsim.tools.render.raster import strain_colour

from helpers import scene_text

PIL = pytest.importorskip("PIL.Image")

#: A pendulum whose rod is attached at 0.2 s and detached at 0.6 s, above a floor.
ROD = scene_text("""
particles:
  - {name: nail, x: [0, 0], fixed: true}
  - {name: bob, x: [1, 0]}
forces:
  - {type: gravity}
walls:
  - {name: floor, point: [0, -3], normal: [0, 1]}
events:
  - {kind: attach, at: 0.2, spring: rod, a: nail, b: bob, ks: 500, kd: 0.5}
  - {kind: detach, at: 0.6, spring: rod}
""", method="rk4", dt=0.001, duration=1.0, interval=0.05)


@pytest.fixture(scope="module")
def log_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("render") / "rod.mcap"
    pbmsim.simulate(pbmsim.loads(ROD), log=path)
    return path


def _render(log_path, tmp_path, name, *args):
    target = tmp_path / name
    result = CliRunner().invoke(app, ["render", str(log_path), "-o", str(target), *args])
    assert result.exit_code == 0, result.output
    return target


def test_the_pictures_follow_the_springs_the_timeline_attaches_and_detaches(log_path):
    log = read_log(log_path)
    chosen = list(range(len(log.frames)))
    springs = {round(p.t, 6): len(p.a) for p in P.pictures(log, chosen)}
    assert springs[0.0] == 0 and springs[0.4] == 1 and springs[0.8] == 0
    assert all(len(p.walls) == 1 for p in P.pictures(log, chosen[:2]))


def test_a_png_is_the_chosen_size_and_not_blank(log_path, tmp_path):
    png = _render(log_path, tmp_path, "rod.png", "--size", "320x240", "--at", "0.4")
    image = PIL.open(png)
    assert image.size == (320, 240)
    pixels = np.asarray(image.convert("L"))
    assert (pixels < 200).mean() > 0.002  # particles, the rod, the floor, the text


def test_a_gif_has_a_picture_per_frame_at_the_chosen_rate(log_path, tmp_path):
    gif = _render(log_path, tmp_path, "rod.gif", "--fps", "10", "--size", "160x120")
    image = PIL.open(gif)
    log = read_log(log_path)
    assert image.n_frames == len(P.frames_at_fps([f.t for f in log.frames], 10.0)) == 11


def test_an_mp4_is_an_mp4(log_path, tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    mp4 = _render(log_path, tmp_path, "rod.mp4", "--fps", "10", "--size", "160x120")
    assert mp4.read_bytes()[4:8] == b"ftyp" and mp4.stat().st_size > 1000


def test_springs_are_coloured_by_strain():
    red, grey, blue = strain_colour(0.2), strain_colour(0.0), strain_colour(-0.2)
    assert red[0] > red[2] and blue[2] > blue[0] and grey[0] == grey[1] == grey[2]


@pytest.mark.parametrize(("args", "message"), [
    (["-o", "x.avi"], "ends in neither of .mp4, .gif, .png, .html"),
    (["--size", "big"], "--size: give WIDTHxHEIGHT in pixels"),
    (["--view", "top"], "--view: choose one of xy, xz, yz, 3d"),
    (["--fps", "0"], "--fps: must be above 0"),
])
def test_a_mistake_is_one_line_and_exit_2(log_path, tmp_path, args, message):
    result = CliRunner().invoke(app, ["render", str(log_path), *args])
    assert result.exit_code == 2 and message in result.output and "Traceback" not in result.output


def test_without_pillow_the_message_says_how_to_install_it(log_path, tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "PIL", None)  # as if Pillow were not installed
    result = CliRunner().invoke(app, ["render", str(log_path), "-o", str(tmp_path / "r.gif")])
    assert result.exit_code == 2 and 'needs PIL, which is not installed: pip install "pbmsim[render]"' in result.output


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
BROWSER_ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed")
def test_the_html_player_loads_offline_and_its_slider_shows_the_logged_frame(log_path, tmp_path):
    playwright = pytest.importorskip("playwright.sync_api")
    page_file = _render(log_path, tmp_path, "rod.html", "--fps", "20")
    text = page_file.read_text()
    assert "<script src" not in text and "http://" not in text.replace("http://json-schema", "")
    log = read_log(log_path)
    chosen = P.frames_at_fps([f.t for f in log.frames], 20.0)
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=BROWSER_ARGS)
        page = browser.new_page()
        errors: list[str] = []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.route("**/*", lambda route: route.continue_() if route.request.url.startswith("file:") else route.abort())
        page.goto(page_file.resolve().as_uri())
        k = 9
        page.eval_on_selector("#slider", f"s => {{ s.value = {k}; s.dispatchEvent(new Event('input')); }}")
        assert page.evaluate("window.pbmsim.frame") == k
        walls = page.evaluate("window.pbmsim.data.topologies.map(t => t.walls.length)")
        assert len(walls) >= 2 and set(walls) == {1}  # the rod comes and goes, the floor stays
        shown = np.array(page.evaluate(f"window.pbmsim.data.frames[{k}].x"))
        logged = np.asarray(log.frames[chosen[k]].x).reshape(-1, 2)
        np.testing.assert_allclose(shown, logged, atol=1e-5)
        assert page.evaluate("document.getElementById('clock').textContent") == f"t = {log.frames[chosen[k]].t:.3f} s"
        u, w = page.evaluate(f"window.pbmsim.screenPositions({k})[1]")  # bob, on the canvas
        box = page.locator("#view").bounding_box()
        page.mouse.move(box["x"] + u, box["y"] + w)
        assert page.evaluate("document.getElementById('hover').textContent").startswith("bob: x = [")
        shot = np.asarray(PIL.open(io.BytesIO(page.locator("#view").screenshot())).convert("L"))
        browser.close()
    assert errors == []
    assert (shot < 200).mean() > 0.001
