"""The Foxglove visualization channels: every message fits Foxglove's published JSON Schema, and
what it draws follows the run (particles created, springs attached, walls, the mouse spring)."""

from __future__ import annotations

import base64
import hashlib
import json
import math
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

import pbmsim
from pbmsim.model.build import build
from pbmsim.log import read_log
from pbmsim.run.log_sink import record_run
from pbmsim.run.viz_sink import TOPICS, schema_bytes
from pbmsim.log.writer import LogWriter
from pbmsim.run.loop import RunSettings

REPO = Path(__file__).resolve().parents[2]
#: SHA-256 of the schema files of @foxglove/schemas 2.1.0 (folder jsonschema), as published.
PUBLISHED = {
    "foxglove.PointCloud": "d7f02398066355ce6fe15265fbe42da9dd5c5910c74a482224133ccd8187c7ba",
    "foxglove.SceneUpdate": "c555bc4dbe00705d2c7b3f37dc275389bb93d23fc7a458cd237944f436f5603d",
}
#: One scene per thing drawn: springs, walls (3-D), walls (2-D), a drag, created particles.
SCENES = {
    "hanging_cloth": {"/viz/particles", "/viz/springs"},
    "particles_in_a_box": {"/viz/particles", "/viz/walls"},
    "bouncing_ball": {"/viz/particles", "/viz/walls"},
    "dragged_rope": {"/viz/particles", "/viz/springs", "/viz/mouse"},
    "rain_on_springs": {"/viz/particles", "/viz/springs"},
}


def run_with_viz(scene: str | Path, path: Path, *, viz: bool | None = True, every: int = 1) -> Path:
    built = build(pbmsim.load(scene if isinstance(scene, Path) else REPO / "scenes" / f"{scene}.yaml"))
    writer = LogWriter(path, force=True, flush_seconds=math.inf)
    return record_run(built, RunSettings.from_scene(built), writer, command=["test"], viz=viz, viz_every=every)[1]


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("viz")
    return {scene: run_with_viz(scene, tmp / f"{scene}.mcap") for scene in SCENES}


def viz_messages(path: Path, topic: str | None = None):
    """(schema, channel, log_time, decoded message) of every /viz message, in time order."""
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            if channel.topic.startswith("/viz/") and topic in (None, channel.topic):
                yield schema, channel, message.log_time, json.loads(message.data)


def state_frames(path: Path):
    return read_log(path).frames


def decode_points(cloud: dict) -> np.ndarray:
    assert cloud["point_stride"] == 12 and [f["name"] for f in cloud["fields"]] == ["x", "y", "z"]
    return np.frombuffer(base64.b64decode(cloud["data"]), "<f4").reshape(-1, 3)


def the_entity(update: dict) -> dict:
    (entity,) = update["entities"]
    return entity


@pytest.mark.parametrize("scene", SCENES)
def test_every_viz_message_fits_foxglove_s_published_json_schema(logs, scene):
    validators = {}
    seen = set()
    for schema, channel, log_time, message in viz_messages(logs[scene]):
        assert (schema.encoding, channel.message_encoding) == ("jsonschema", "json")
        assert schema.name == TOPICS[channel.topic]
        if schema.name not in validators:
            assert schema.data == schema_bytes(schema.name)
            published = json.loads(schema.data)
            validators[schema.name] = jsonschema.validators.validator_for(published)(published)
        validators[schema.name].validate(message)
        stamp = message["timestamp"] if "timestamp" in message else the_entity(message)["timestamp"]
        assert stamp["sec"] * 10**9 + stamp["nsec"] == log_time
        seen.add(channel.topic)
    assert seen == SCENES[scene]


def test_the_packaged_schemas_are_the_published_ones_with_their_licence():
    for name in set(TOPICS.values()):
        assert hashlib.sha256(schema_bytes(name)).hexdigest() == PUBLISHED[name]
    licence = (REPO / "pbmsim" / "run" / "foxglove_schemas" / "LICENSE").read_text()
    assert "MIT License" in licence and "Foxglove Technologies" in licence


def test_the_point_cloud_holds_every_particle_of_its_frame_with_z_0_in_2d(logs):
    path = logs["rain_on_springs"]
    clouds = [m for *_, m in viz_messages(path, "/viz/particles")]
    frames = state_frames(path)
    assert len(clouds) == len(frames)
    counts = set()
    for frame, cloud in zip(frames, clouds):
        points = decode_points(cloud)
        np.testing.assert_array_equal(points[:, :2], frame.x.reshape(-1, 2).astype("<f4"))
        assert not points[:, 2].any()
        counts.add(len(points))
    assert counts == {7, 8, 9, 10, 11, 12}  # the net, then a drop created every 0.3 s


def test_the_spring_lines_follow_attached_springs(logs):
    path = logs["rain_on_springs"]
    events = read_log(path).events
    attached = [e["t"] for e in events if e["kind"] == "attach"]
    for _, _, log_time, update in viz_messages(path, "/viz/springs"):
        (line,) = the_entity(update)["lines"]
        t = log_time / 1e9
        springs = 6 + sum(1 for when in attached if when <= t + 1e-12)
        assert line["type"] == 2 and len(line["indices"]) == 2 * springs
        assert max(line["indices"]) < len(line["points"])


def test_the_cloth_s_lines_join_the_rows_of_its_springs(logs):
    _, _, _, update = next(viz_messages(logs["hanging_cloth"], "/viz/springs"))
    (line,) = the_entity(update)["lines"]
    built = build(pbmsim.load(REPO / "scenes" / "hanging_cloth.yaml"))
    assert len(line["indices"]) == 2 * built.spring_count
    first = built.system.get_state()[:300].reshape(100, 3)
    points = np.array([[p["x"], p["y"], p["z"]] for p in line["points"]])
    np.testing.assert_allclose(points, first, atol=1e-6)


def test_the_mouse_arrow_points_from_the_dragged_particle_to_its_target(logs):
    path = logs["dragged_rope"]
    frames = {f.t: f for f in state_frames(path)}
    arrows = {log_time / 1e9: the_entity(m)["arrows"] for *_, log_time, m in viz_messages(path, "/viz/mouse")}
    assert min(arrows) == pytest.approx(0.2)  # the drag starts at 0.2 s
    assert arrows[3.5] == []  # and has ended
    (arrow,) = arrows[1.0]
    tail = np.array([arrow["pose"]["position"][k] for k in "xyz"])
    np.testing.assert_allclose(tail[:2], frames[1.0].x[:2], atol=1e-5)
    tip = tail + rotate(arrow["pose"]["orientation"], [1, 0, 0]) * (arrow["shaft_length"] + arrow["head_length"])
    s = (1.0 - 0.2) / 1.3  # along the first leg of the path, (0, 0) to (-1.5, 0)
    np.testing.assert_allclose(tip, [-1.5 * s, 0, 0], atol=1e-5)


def test_each_wall_is_a_thin_cube_just_behind_its_plane(logs):
    _, _, _, update = next(viz_messages(logs["particles_in_a_box"], "/viz/walls"))
    cubes = the_entity(update)["cubes"]
    walls = pbmsim.load(REPO / "scenes" / "particles_in_a_box.yaml").spec.walls
    assert len(cubes) == len(walls) == 5
    for cube, wall in zip(cubes, walls):
        normal = np.array(wall.normal, float)
        assert rotate(cube["pose"]["orientation"], [0, 0, 1]) == pytest.approx(normal, abs=1e-8)
        centre = np.array([cube["pose"]["position"][k] for k in "xyz"])
        depth = cube["size"]["z"]
        assert (centre - np.array(wall.point)) @ normal == pytest.approx(-depth / 2, abs=1e-6)
        assert 0 < depth < 0.05 and min(cube["size"]["x"], cube["size"]["y"]) >= 0.8


def test_viz_every_n_draws_every_nth_frame(tmp_path):
    path = run_with_viz("projectile_drag", tmp_path / "p.mcap", every=10)
    times = [t / 1e9 for *_, t, _ in viz_messages(path)]
    assert times == pytest.approx([0.0, 0.5, 1.0, 1.5, 2.0])


def test_a_log_without_viz_has_exactly_the_three_pbmsim_channels(tmp_path):
    path = run_with_viz("hanging_cloth", tmp_path / "plain.mcap", viz=None)
    with open(path, "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert topics == {"/pbmsim/state", "/pbmsim/diagnostics", "/pbmsim/events"}


def test_output_viz_in_the_scene_adds_the_channels(tmp_path):
    scene = tmp_path / "drop.yaml"
    text = (REPO / "scenes" / "projectile_drag.yaml").read_text()
    scene.write_text(text.replace("output: {interval: 0.05}", "output: {interval: 0.05, viz: true}"))
    path = run_with_viz(scene, tmp_path / "drop.mcap", viz=None)
    assert {c.topic for _, c, _, _ in viz_messages(path)} == {"/viz/particles"}


def test_viz_channels_are_bit_identical_between_runs(tmp_path, monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "0")  # wall_seconds written as 0
    a = run_with_viz("dragged_rope", tmp_path / "a.mcap")
    b = run_with_viz("dragged_rope", tmp_path / "b.mcap")
    assert a.read_bytes() == b.read_bytes()


def rotate(q: dict, vector) -> np.ndarray:
    """``vector`` turned by the unit quaternion ``q`` ({x, y, z, w})."""
    u, w = np.array([q["x"], q["y"], q["z"]]), q["w"]
    v = np.asarray(vector, float)
    return v + 2 * np.cross(u, np.cross(u, v) + w * v)
