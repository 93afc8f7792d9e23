"""The timeline: attach, detach, nail, release, drag, set, enable/disable — at exact times."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from helpers import FIXED_STEP_SOLVERS, build_text, scene_text
import pbmsim
from pbmsim.model.build import build
from pbmsim.errors import SceneError
from pbmsim.run.loop import Recorder, RunSettings, run

G = 9.81


def run_events(body: str, **head):
    built = build(pbmsim.loads(scene_text(body, **head)))
    recorder = Recorder()
    run(built, RunSettings.from_scene(built), sinks=[recorder])
    times = np.array(recorder.times)
    states = np.array(recorder.states)
    n = built.system.n_particles
    d = built.system.space_dim
    x = states[:, : n * d].reshape(len(times), n, d)
    v = states[:, n * d :].reshape(len(times), n, d)
    return recorder, times, x, v


MOUSE = """
particles:
  - {name: p, x: [0, 0], mass: 1}
forces:
  - {type: drag, k: 1}
events:
  - kind: drag
    from: 0
    until: UNTIL
    particle: p
    ks: 25
    kd: 4
    path:
      - {t: 0, x: [0, 0]}
      - {t: 10, x: [20, 0]}
"""


def test_a_mouse_spring_dragged_at_constant_speed_lags_by_minus_c_u_over_ks_after_the_transient():
    _, times, x, _ = run_events(MOUSE.replace("UNTIL", "5"), duration=5.0, method="rk4", dt=1e-3, interval=0.5)
    lag = x[:, 0, 0] - 2.0 * times
    assert lag[1] == pytest.approx(-0.191512726, abs=1e-8)  # e(0.5), the transient
    assert lag[-1] == pytest.approx(-0.080000798, abs=1e-8)  # e(5)
    assert lag[-1] == pytest.approx(-1.0 * 2.0 / 25.0, abs=1e-5)  # the steady lag −c u / ks


def test_the_work_a_mouse_spring_does_shows_in_the_energy_bookkeeping():
    body = MOUSE.replace("  - {type: drag, k: 1}\n", "").replace("forces:\n", "").replace("UNTIL", "3")
    recorder, *_ = run_events(body, duration=3.0, method="rk4", dt=1e-3, interval=0.5)
    for d in recorder.diagnostics[1:]:
        gained = d["total"] - recorder.diagnostics[0]["total"]  # kinetic + mouse spring energy
        assert gained == pytest.approx(d["work_mouse"], rel=2e-5)  # trapezoidal work: O(dt²)
    assert recorder.diagnostics[-1]["work_mouse"] > 1.0


CHAIN = """
defaults: {mass: 0.1, spring: {ks: 200, kd: 0.2}}
generators:
  - type: chain
    name: rope
    n: 5
    start: [0, 0]
    end: [2, 0]
    pin:
      - rope[0]
forces:
  - {type: gravity}
events:
  - {kind: nail, at: 0.4321, particle: "rope[2]"}
"""


@pytest.mark.parametrize("solver", FIXED_STEP_SOLVERS)
def test_a_particle_nailed_mid_run_stays_exactly_in_place_while_the_rest_moves(solver):
    recorder, times, x, v = run_events(CHAIN, duration=1.0, method=solver, dt=0.01, interval=0.05)
    nail = [e for e in recorder.events if e["kind"] == "nail"]
    assert nail == [{"t": 0.4321, "kind": "nail", "particles": ["rope[2]"], "rows": [2]}]
    after = times > 0.4321
    assert np.all(x[after, 2] == x[after][0, 2]) and np.all(v[after, 2] == 0.0)
    assert np.abs(x[after, 4] - x[after][0, 4]).max() > 1e-3


RELEASE = """
particles:
  - {name: ball, x: [0, 2], fixed: true}
forces:
  - {type: gravity}
events:
  - {kind: release, at: 0.37, particle: ball, v: [1, 0]}
"""


@pytest.mark.parametrize("solver", ["midpoint", "rk4", "verlet"])
def test_release_gives_the_free_fall_closed_form_from_the_release_time(solver):
    _, times, x, _ = run_events(RELEASE, duration=1.0, method=solver, dt=0.01, interval=0.1)
    s = np.clip(times - 0.37, 0, None)
    np.testing.assert_allclose(x[:, 0, 0], s, atol=1e-12)
    np.testing.assert_allclose(x[:, 0, 1], 2 - 0.5 * G * s**2, atol=1e-12)


@pytest.mark.parametrize("solver", FIXED_STEP_SOLVERS)
def test_events_land_exactly_on_their_times_even_between_steps(solver):
    # dt = 0.01 does not divide 0.37: the run takes a shortened step to land on it.
    recorder, times, x, v = run_events(RELEASE, duration=0.5, method=solver, dt=0.01, interval=0.1)
    release = [e for e in recorder.events if e["kind"] == "release"]
    assert release[0]["t"] == 0.37
    assert x[3, 0, 1] == 2.0  # nailed at t = 0.3
    # Every method updates velocity exactly under constant gravity, so v(0.4) = −g (0.4 − 0.37)
    # holds to round-off only if the release happened exactly at 0.37.
    assert v[4, 0, 1] == pytest.approx(-G * 0.03, abs=1e-12)
    assert v[4, 0, 0] == 1.0


ATTACH = """
particles:
  - {name: a, x: [0, 0], mass: 1}
  - {name: b, x: [1.5, 0], mass: 3}
events:
  - {kind: attach, at: 0.3, spring: tie, a: a, b: b, ks: 30, kd: 0, rest: 1.0}
"""


def test_attach_starts_the_two_body_oscillation_at_the_event_time():
    _, times, x, _ = run_events(ATTACH, duration=2.3, method="rk4", dt=1e-3, interval=0.1)
    separation = np.linalg.norm(x[:, 1] - x[:, 0], axis=1)
    omega = math.sqrt(30 / 0.75)
    expected = np.where(times < 0.3, 1.5, 1 + 0.5 * np.cos(omega * np.clip(times - 0.3, 0, None)))
    np.testing.assert_allclose(separation, expected, atol=1e-8)


def test_attach_without_rest_takes_the_distance_at_the_event_and_detach_removes_it():
    body = """
particles:
  - {name: nail, x: [0, 0], fixed: true}
  - {name: bob, x: [1, 0]}
forces:
  - {type: gravity}
events:
  - {kind: attach, at: 0.2, spring: rod, a: nail, b: bob, ks: 1000}
  - {kind: detach, at: 0.7, spring: rod}
"""
    recorder, times, x, v = run_events(body, duration=1.2, method="rk4", dt=1e-3, interval=0.1)
    attach = [e for e in recorder.events if e["kind"] == "attach"][0]
    assert attach["rest"] == pytest.approx(math.hypot(1, 0.5 * G * 0.2**2), abs=1e-12)
    k = int(round(0.7 / 0.1))
    s = times[k:] - 0.7  # after the detach: free flight from the state at 0.7 s
    np.testing.assert_allclose(x[k:, 1, 0], x[k, 1, 0] + v[k, 1, 0] * s, atol=1e-10)
    np.testing.assert_allclose(x[k:, 1, 1], x[k, 1, 1] + v[k, 1, 1] * s - 0.5 * G * s**2, atol=1e-10)


def test_set_changes_a_named_forces_parameter_and_disable_switches_a_force_off():
    body = """
particles:
  - {name: ball, x: [0, 0]}
forces:
  - {type: gravity, name: g}
  - {type: field, kind: uniform, name: push, force: [1, 0]}
events:
  - {kind: set, at: 0.5, target: g, values: {g: [0, -5]}}
  - {kind: disable, at: 0.5, force: push}
  - {kind: enable, at: 0.8, force: push}
"""
    _, times, x, _ = run_events(body, duration=1.0, method="rk4", dt=1e-3, interval=0.1)
    y_half, vy_half = -0.5 * G * 0.25, -G * 0.5
    s = times[-1] - 0.5
    assert x[-1, 0, 1] == pytest.approx(y_half + vy_half * s - 0.5 * 5 * s**2, abs=1e-10)
    # x: pushed until 0.5, coasting 0.5–0.8, pushed again from 0.8
    x05, v05 = 0.5 * 0.25, 0.5
    expected_x = x05 + v05 * 0.5 + 0.5 * 0.2**2
    assert x[-1, 0, 0] == pytest.approx(expected_x, abs=1e-10)


@pytest.mark.parametrize(
    "events, message",
    [
        ("  - {kind: nail, at: 0.5, particle: bobb}", "unknown particle or group 'bobb' (did you mean 'bob'?)"),
        ("  - {kind: nail, at: 5, particle: bob}", "the event is at 5 s, after the run ends (duration 1 s)"),
        ("  - {kind: detach, at: 0.5, spring: rope}", "no spring named 'rope' exists at 0.5 s"),
        ("  - {kind: release, at: 0.5, particle: bob}", "'bob' is not nailed at 0.5 s"),
        ("  - {kind: disable, at: 0.5, force: wnd}", "no force named 'wnd' (did you mean 'wind'?)"),
        ("  - {kind: set, at: 0.5, target: wind, values: {omega: fast}}", "the new value of 'omega' is not valid"),
        ("  - {kind: set, at: 0.5, target: wind, values: {type: drag}}", "'type' cannot be changed by `set`"),
        (
            "  - {kind: drag, from: 0.1, until: 0.6, particle: bob, ks: 1, path: [{t: 0, x: [0, 0]}]}\n"
            "  - {kind: drag, from: 0.5, until: 0.9, particle: bob, ks: 1, path: [{t: 0, x: [0, 0]}]}",
            "'bob' is already dragged until 0.6 s; drags of one particle must not overlap",
        ),
        ("  - {kind: drag, from: 0.6, until: 0.2, particle: bob, ks: 1, path: [{t: 0, x: [0, 0]}]}", "'until' (0.2 s) must come after 'from' (0.6 s)"),
        ("  - {kind: attach, at: 0.2, spring: wind, a: bob, b: ann}", "a force or spring named 'wind' already exists"),
    ],
)
def test_timeline_mistakes_are_reported_with_positions_before_anything_runs(events, message):
    body = f"""
particles:
  - {{name: bob, x: [0, 0]}}
  - {{name: ann, x: [1, 0]}}
forces:
  - {{type: field, kind: wind, name: wind, amplitude: [1, 0], omega: 2}}
events:
{events}
"""
    with pytest.raises(SceneError) as caught:
        build_text(body)
    text = str(caught.value)
    assert message in text
    assert re.match(r"<scene>:1[0-9]:\d+: ", text)  # at the event's own line


def test_a_run_with_events_can_be_repeated_and_gives_the_same_frames():
    built = build(pbmsim.loads(scene_text(CHAIN, duration=1.0, method="rk4", dt=0.01, interval=0.1)))
    first, second = Recorder(), Recorder()
    run(built, RunSettings.from_scene(built), sinks=[first])
    run(built, RunSettings.from_scene(built), sinks=[second])
    assert all(np.array_equal(a, b) for a, b in zip(first.states, second.states))


CREATE = """
particles:
  - {name: a, x: [0, 1]}
forces:
  - {type: gravity}
walls:
  - {name: floor, point: [0, 0], normal: [0, 1], restitution: 0.5}
events:
  - {kind: create, at: 0.55, particle: {name: drop, x: [0.5, 2], v: [0.2, -1]}}
  - kind: create
    at: 0.8
    generator: {type: chain, name: rope, n: 3, start: [1, 3], end: [2, 3], ks: 50}
  - {kind: attach, at: 0.9, spring: catch, a: drop, b: "rope[0]", ks: 10}
"""


@pytest.mark.parametrize("solver", ["rk4", "verlet"])
def test_a_particle_created_mid_run_starts_exactly_at_the_event_time_with_its_state(solver):
    result = pbmsim.simulate(build_text(CREATE, duration=1.0, method=solver, dt=0.01, interval=0.05))
    assert result.names == ["a", "drop", "rope[0]", "rope[1]", "rope[2]"]
    x, v = result.particle("drop")
    k = np.searchsorted(result.times, 0.55)
    assert np.isnan(x[:k]).all()  # not there before it is created
    free = result.times <= 0.9  # until the attach at 0.9 s, it falls freely
    s = result.times[k:][free[k:]] - 0.55
    np.testing.assert_allclose(x[k:][free[k:], 0], 0.5 + 0.2 * s, atol=1e-12)
    np.testing.assert_allclose(x[k:][free[k:], 1], 2 - s - 0.5 * G * s**2, atol=1e-12)


def test_created_particles_feel_forces_walls_and_springs_and_the_log_records_layouts(tmp_path):
    from pbmsim.log.reader import read_log
    from pbmsim.run.log_sink import record_run
    from pbmsim.log.writer import LogWriter

    built = build_text(CREATE, duration=3.0, method="rk4", dt=1e-3, interval=0.05)
    result, path = record_run(built, RunSettings.from_scene(built), LogWriter(tmp_path / "c.mcap"), command=["test"])
    log = read_log(path)
    layouts = [e for e in log.events if e["kind"] == "layout"]
    assert [e["layout"] for e in layouts] == [1, 2]
    assert layouts[-1]["particle_names"] == ["a", "drop", "rope[0]", "rope[1]", "rope[2]"]
    assert [f.layout for f in log.frames if f.t < 0.55] == [0] * 11
    last = log.frames[-1]
    assert last.layout == 2 and last.x.size == 10
    assert np.all(last.x.reshape(5, 2)[:, 1] >= -1e-12)  # the floor stops the created ones too
    assert any(e["kind"] == "collision" and e["particle"] == "drop" for e in log.events)


def test_a_name_used_before_its_creation_is_refused_saying_when_it_is_created():
    body = CREATE + '  - {kind: nail, at: 0.3, particle: drop}\n'
    with pytest.raises(SceneError) as caught:
        build_text(body, duration=2.0)
    assert "unknown particle or group 'drop'" in str(caught.value)
    assert "'drop' is created only at 0.55 s" in str(caught.value)


def test_a_create_with_a_name_that_exists_is_refused():
    body = CREATE.replace("name: drop,", "name: a,")
    with pytest.raises(SceneError, match="the name 'a' is already used"):
        build_text(body, duration=2.0)


def test_a_particle_created_behind_a_wall_is_refused_at_the_event():
    body = CREATE.replace("x: [0.5, 2]", "x: [0.5, -2]")
    with pytest.raises(SceneError, match=r"'drop' would be created behind wall 'floor' \(-2 m\)"):
        build_text(body, duration=2.0)


def test_set_cannot_give_a_wall_a_zero_normal():
    body = CREATE + "  - {kind: set, at: 1.0, target: floor, values: {normal: [0, 0]}}\n"
    with pytest.raises(SceneError, match="the wall normal would be zero"):
        build_text(body, duration=2.0)


# -- walls moved by `set`, particles released behind them ----------------------------------------

WALLED = """
particles:
  - {name: ball, x: [0, 0], v: [1, 0]}
  - {name: pin, x: [3, 0.5], fixed: true}
walls:
  - {name: floor, point: [0, -1], normal: [0, 1]}
events:
"""


@pytest.mark.parametrize(("events", "message"), [
    pytest.param("  - {kind: set, at: 0, target: floor, values: {point: [0, 0.25]}}\n",
                 "14:47: 'ball' would be left behind wall 'floor' (-0.25 m) at 0 s; move the wall so that the particle "
                 "stays on its free side", id="set-at-time-0"),
    pytest.param("  - {kind: set, at: 0.5, target: floor, values: {point: [0, 1]}}\n"
                 "  - {kind: release, at: 0.75, particle: pin}\n",
                 "15:41: 'pin' would be released behind wall 'floor' (-0.5 m) at 0.75 s; nail it on the free side first",
                 id="release-of-a-nail-the-wall-passed"),
    pytest.param("  - {kind: nail, at: 0.5, particle: ball, point: [0, -2]}\n"
                 "  - {kind: release, at: 0.75, particle: ball}\n",
                 "15:41: 'ball' would be released behind wall 'floor' (-1 m) at 0.75 s; nail it on the free side first (a nail with `point`), or move the wall", id="nailed-behind-then-released"),
])
def test_an_event_that_leaves_a_known_particle_behind_a_wall_is_refused_at_build_time(events, message):
    with pytest.raises(SceneError) as caught:
        build_text(WALLED + events, duration=1.0)
    assert str(caught.value).startswith(f"<scene>:{message}")


def test_a_nail_behind_a_wall_is_allowed_while_it_stays_nailed():
    build_text(WALLED + "  - {kind: set, at: 0.5, target: floor, values: {point: [0, 1]}}\n", duration=1.0)


def test_a_wall_moved_past_a_moving_particle_puts_it_back_onto_the_plane_and_logs_it():
    # Where the ball is at 0.5 s is known only by running: it is projected, not refused.
    body = WALLED.replace("v: [1, 0]}", "v: [1, -1]}") + (
        "  - {kind: set, at: 0.5, target: floor, values: {point: [0, 0.5]}}\n")
    recorder, times, x, v = run_events(body, duration=1.0, interval=0.25)
    (event,) = [e for e in recorder.events if e["kind"] == "set"]
    assert event["t"] == 0.5 and event["projected"] == ["ball"]
    at = list(times).index(0.5)
    assert x[at, 0, 1] == 0.5 and x[at, 0, 0] == pytest.approx(0.5)  # onto the plane, where it was along it
    assert v[at, 0].tolist() == [1.0, 0.0]  # the velocity into the wall is gone, the rest kept
    assert np.all(x[at:, 0, 1] >= 0.5 - 1e-12)


def test_a_run_of_many_rebuilds_does_not_count_its_selectors_against_the_limit_again():
    # Checked once at build time (about 400 indices); 120 rebuilds of 400 each would pass 10,000.
    from pbmsim.limits import Limits

    toggles = "\n".join(f"  - {{at: {0.001 * (i + 1):.3f}, kind: disable, force: g}}\n"
                        f"  - {{at: {0.001 * (i + 1) + 0.0005:.4f}, kind: enable, force: g}}" for i in range(60))
    text = scene_text(f"""
generators:
  - {{type: chain, name: rope, n: 200, start: [0, 0], end: [1, 0], pin: ["rope[0]"]}}
forces:
  - {{type: gravity, name: g, applies_to: "*"}}
  - {{type: drag, k: 0.01, applies_to: "*"}}
events:
{toggles}
""", method="symplectic_euler", dt=0.0005, duration=0.1)
    result = pbmsim.simulate(pbmsim.loads(text, limits=Limits(selected=10_000)))
    assert result.run.status == "ok" and result.times[-1] == 0.1
