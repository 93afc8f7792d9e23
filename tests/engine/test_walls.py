"""Walls against closed forms: bounces (S4), resting contact (S5), inclines and friction (S6),
tunnelling (S11), many particles, tilted planes and corners."""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import BOUNCING_BALL, FIXED_STEP_SOLVERS, build_text, scene_text, simulate_text
import pbmsim
from pbmsim.model.build import build
from pbmsim.errors import SceneError
from pbmsim.run.loop import Recorder, RunSettings, run

G, KR = 9.81, 0.8
T0 = math.sqrt(2 / G)
SECOND_ORDER = ["midpoint", "rk4", "verlet"]

BALL = BOUNCING_BALL


def run_with_events(body: str, *, method: str, dt: float, **head):
    built = build(pbmsim.loads(scene_text(body, method=method, dt=dt, **head)))
    recorder = Recorder()
    result = run(built, RunSettings.from_scene(built), sinks=[recorder])
    return recorder, result


def impact_time(n: int) -> float:
    return T0 * (1 + 2 * KR * (1 - KR**n) / (1 - KR))


def apexes(times, heights) -> list[float]:
    """Apex of each flight from a parabola through the three frames around each maximum."""
    out = []
    for k in range(1, len(heights) - 1):
        if heights[k] > heights[k - 1] and heights[k] >= heights[k + 1] and heights[k] > 0:
            a, b, c = np.polyfit(times[k - 1 : k + 2], heights[k - 1 : k + 2], 2)
            out.append(c - b * b / (4 * a))
    return out


@pytest.mark.parametrize("solver", SECOND_ORDER)
def test_bounce_times_match_the_closed_form_for_the_first_ten_impacts(solver):
    recorder, _ = run_with_events(BALL, method=solver, dt=1e-3, duration=3.7, interval=0.1)
    hits = [e["t"] for e in recorder.events if e["kind"] == "collision"][:10]
    np.testing.assert_allclose(hits, [impact_time(n) for n in range(10)], atol=1e-10)
    assert impact_time(1) == pytest.approx(1.173961467, abs=1e-9)


@pytest.mark.parametrize("solver", SECOND_ORDER)
def test_apex_heights_after_each_bounce_are_kr_to_the_2n_within_1e5(solver):
    recorder, _ = run_with_events(BALL, method=solver, dt=1e-3, duration=2.3, interval=1e-3)
    heights = np.array([s[1] for s in recorder.states])
    found = apexes(np.array(recorder.times), heights)[:3]
    np.testing.assert_allclose(found, [0.64, 0.4096, 0.262144], atol=1e-5)


def test_first_order_solvers_bounce_with_first_order_errors():
    errors = []
    for dt in (2e-3, 1e-3, 5e-4):
        recorder, _ = run_with_events(BALL, method="symplectic_euler", dt=dt, duration=1.5, interval=0.5)
        hits = [e["t"] for e in recorder.events if e["kind"] == "collision"][:2]
        errors.append(abs(hits[1] - impact_time(1)))
    assert errors[-1] < 1e-2
    assert errors[0] / errors[1] == pytest.approx(2, abs=0.3)
    assert errors[1] / errors[2] == pytest.approx(2, abs=0.3)


@pytest.mark.parametrize("solver", SECOND_ORDER)
def test_a_bouncing_ball_comes_to_rest_at_t_infinity_within_the_switch_bound(solver):
    recorder, _ = run_with_events(BALL, method=solver, dt=1e-3, duration=5.0, interval=0.5)
    rest = [e for e in recorder.events if e["kind"] == "contact"]
    assert len(rest) == 1
    last = [e for e in recorder.events if e["kind"] == "collision"][-1]
    t_inf = T0 * (1 + KR) / (1 - KR)
    assert t_inf == pytest.approx(4.063712769, abs=1e-9)
    # Switching at impact k shortens the motion by the time the remaining bounces would take.
    bound = 2 * KR * last["normal_speed"] / (G * (1 - KR))
    assert abs(rest[0]["t"] - t_inf) <= bound * (1 + 1e-6)
    final = recorder.states[-1]
    assert final[1] == 0.0 and final[2] == 0.0 and final[3] == 0.0
    assert recorder.diagnostics[-1]["resting_contacts"] == 1
    assert recorder.diagnostics[-1]["contact_force"] == pytest.approx(G, rel=1e-12)


def test_symplectic_euler_comes_to_rest_with_a_first_order_error_in_the_time():
    t_inf = T0 * (1 + KR) / (1 - KR)
    errors = []
    for dt in (1e-3, 5e-4):
        recorder, _ = run_with_events(BALL, method="symplectic_euler", dt=dt, duration=5.0, interval=0.5)
        rest = [e for e in recorder.events if e["kind"] == "contact"]
        assert len(rest) == 1 and recorder.states[-1][1] == 0.0
        errors.append(abs(rest[0]["t"] - t_inf))
    assert errors[0] < 0.2
    assert errors[0] / errors[1] == pytest.approx(2, abs=0.4)


def test_forward_euler_gains_energy_in_flight_so_it_needs_a_larger_rest_speed():
    recorder, _ = run_with_events(BALL, method="euler", dt=1e-3, duration=6.0, interval=0.5)
    assert not [e for e in recorder.events if e["kind"] == "contact"]  # a bounce cycle, no rest
    held = BALL.replace("restitution: 0.8}", "restitution: 0.8, rest_speed: 0.1}")
    recorder, _ = run_with_events(held, method="euler", dt=1e-3, duration=6.0, interval=0.5)
    assert [e for e in recorder.events if e["kind"] == "contact"]
    assert recorder.states[-1][1] == 0.0


RESTING = """
particles:
  - {name: ball, x: [0.3, 0], mass: 2}
forces:
  - {type: gravity}
walls:
  - {point: [0, 0], normal: [0, 1], restitution: 0.5}
"""


@pytest.mark.parametrize("solver", FIXED_STEP_SOLVERS)
def test_a_ball_at_rest_on_a_floor_stays_exactly_at_rest_with_contact_force_mg(solver):
    recorder, result = run_with_events(RESTING, method=solver, dt=0.01, duration=30.0, interval=3.0)
    assert result.steps == 3_000
    states = np.array(recorder.states)
    assert np.abs(states[:, 1]).max() <= 1e-12
    assert np.abs(states[:, 2:]).max() <= 1e-12
    assert states[-1, 0] == 0.3
    for d in recorder.diagnostics:
        assert abs(d["contact_force"] - 2 * G) <= 1e-9 * 2 * G


def incline(mu: float, v0: float = 0.0, *, static: float | None = None) -> str:
    theta = math.radians(30)
    down = (math.cos(theta), -math.sin(theta))
    normal = (math.sin(theta), math.cos(theta))
    statics = f", static_friction: {static}" if static is not None else ""
    return f"""
particles:
  - {{name: block, x: [0, 0], v: [{v0 * down[0]!r}, {v0 * down[1]!r}]}}
forces:
  - {{type: gravity}}
walls:
  - {{name: slope, point: [0, 0], normal: [{normal[0]!r}, {normal[1]!r}], restitution: 0, friction: {mu}{statics}}}
"""


def slide_distance(result) -> np.ndarray:
    return np.linalg.norm(result.x[:, 0], axis=1)


@pytest.mark.parametrize("solver", SECOND_ORDER)
def test_a_block_slides_down_a_frictionless_incline_at_g_sin_theta(solver):
    result = simulate_text(incline(0.0), method=solver, dt=1e-3, duration=1.0, interval=0.5)
    assert slide_distance(result)[-1] == pytest.approx(0.5 * G * 0.5 * 1.0, abs=1e-9)  # 2.4525 m


@pytest.mark.parametrize("solver", SECOND_ORDER)
def test_kinetic_friction_slows_the_slide_to_g_sin_minus_mu_cos(solver):
    result = simulate_text(incline(0.2), method=solver, dt=1e-3, duration=1.0, interval=0.5)
    assert slide_distance(result)[-1] == pytest.approx(1.602929079, abs=1e-8)
    assert np.linalg.norm(result.v[-1, 0]) == pytest.approx(3.205858158, abs=1e-8)


@pytest.mark.parametrize("solver", FIXED_STEP_SOLVERS)
def test_stick_slip_stops_at_the_closed_form_time_and_then_stays_put_exactly(solver):
    recorder, _ = run_with_events(incline(0.7, 2.0), method=solver, dt=1e-3, duration=3.0, interval=0.01)
    stops = [e for e in recorder.events if e["kind"] == "stick"]
    assert len(stops) == 1
    assert stops[0]["t"] == pytest.approx(1.919392340, abs=2e-3)
    states = np.array(recorder.states)
    times = np.array(recorder.times)
    after = times > stops[0]["t"]
    assert np.all(states[after, 2:] == 0.0)  # |v| = 0 exactly
    assert np.all(states[after, :2] == states[after][0, :2])  # and it does not creep
    assert np.linalg.norm(states[-1, :2]) == pytest.approx(1.919392340, abs=5e-3)


def test_static_friction_larger_than_kinetic_holds_a_block_that_kinetic_friction_would_not():
    held = simulate_text(incline(0.5, static=0.6), method="rk4", dt=1e-3, duration=1.0, interval=0.5)
    assert np.all(held.x[:, 0] == 0.0)
    slides = simulate_text(incline(0.5), method="rk4", dt=1e-3, duration=1.0, interval=0.5)
    assert slide_distance(slides)[-1] == pytest.approx(0.5 * G * (0.5 - 0.5 * math.cos(math.radians(30))), abs=1e-8)


FAST = """
particles:
  - {name: bullet, x: [0, 0], v: [100, 0]}
walls:
  - {name: slab, point: [1.03, 0], normal: [-1, 0], restitution: 1}
"""


@pytest.mark.parametrize("solver", FIXED_STEP_SOLVERS)
def test_a_100_m_per_s_particle_does_not_tunnel_and_reflects_at_the_exact_time(solver):
    recorder, _ = run_with_events(FAST, method=solver, dt=1e-3, duration=0.02, interval=0.01)
    hit = [e for e in recorder.events if e["kind"] == "collision"]
    assert len(hit) == 1 and hit[0]["t"] == pytest.approx(0.0103, abs=1e-15)
    assert recorder.states[-1][0] == pytest.approx(0.06, abs=1e-12)


CLOTH_ON_FLOOR = """
defaults: {mass: 0.01, spring: {ks: 50, kd: 0.05}}
generators:
  - type: grid
    name: cloth
    nx: 12
    ny: 12
    origin: [-0.5, 0.3, -0.5]
    along_i: [1, 0, 0]
    along_j: [0, 0.2, 1]
    shear: true
forces:
  - {type: gravity}
walls:
  - {name: floor, point: [0, 0, 0], normal: [0, 1, 0], restitution: 0.2, friction: 0.4}
"""


@pytest.mark.parametrize("solver", ["symplectic_euler", "rk4"])
def test_a_cloth_dropped_on_a_floor_never_ends_a_step_behind_it(solver):
    recorder, result = run_with_events(CLOTH_ON_FLOOR, dim=3, method=solver, dt=1e-3, duration=1.5, interval=0.01)
    states = np.array(recorder.states)
    heights = states[:, : 12 * 12 * 3].reshape(len(states), -1, 3)[:, :, 1]
    assert np.isfinite(states).all()
    assert heights.min() >= -1e-12
    assert recorder.diagnostics[-1]["resting_contacts"] == 144
    assert len({e["particle"] for e in recorder.events if e["kind"] == "collision"}) == 144


def test_a_bounce_off_a_tilted_plane_reverses_only_the_normal_velocity_scaled_by_kr():
    body = """
particles:
  - {name: p, x: [0, 1, 0], v: [1, -2, 0.5]}
walls:
  - {name: tilted, point: [0, 0, 0], normal: [0.3, 1, -0.2], restitution: 0.6}
"""
    result = simulate_text(body, dim=3, method="rk4", dt=1e-3, duration=1.0, interval=1.0)
    n = np.array([0.3, 1, -0.2]) / np.linalg.norm([0.3, 1, -0.2])
    v0 = np.array([1, -2, 0.5])
    expected = v0 - (1 + 0.6) * (v0 @ n) * n
    np.testing.assert_allclose(result.v[-1, 0], expected, atol=1e-12)


def test_particles_in_a_box_corner_stay_inside_every_wall():
    body = """
particles:
  - {name: a, x: [0.5, 0.5, 0.5], v: [3, -7, 2]}
  - {name: b, x: [0.2, 0.8, 0.3], v: [-5, 1, -4]}
forces:
  - {type: gravity}
walls:
  - {point: [0, 0, 0], normal: [0, 1, 0], restitution: 0.9}
  - {point: [0, 0, 0], normal: [1, 0, 0], restitution: 0.9}
  - {point: [1, 0, 0], normal: [-1, 0, 0], restitution: 0.9}
  - {point: [0, 0, 0], normal: [0, 0, 1], restitution: 0.9}
  - {point: [0, 0, 1], normal: [0, 0, -1], restitution: 0.9}
"""
    recorder, _ = run_with_events(body, dim=3, method="verlet", dt=1e-3, duration=3.0, interval=0.005)
    x = np.array(recorder.states)[:, :6].reshape(-1, 2, 3)
    assert x[..., 1].min() >= -1e-12
    assert x[..., [0, 2]].min() >= -1e-12 and x[..., [0, 2]].max() <= 1 + 1e-12
    assert len([e for e in recorder.events if e["kind"] == "collision"]) > 10


@pytest.mark.parametrize("restitution", [1.0, 0.7, 0.0])
def test_energy_never_increases_through_a_collision(restitution):
    body = BALL.replace("restitution: 0.8", f"restitution: {restitution}")
    recorder, _ = run_with_events(body, method="rk4", dt=1e-3, duration=3.0, interval=0.001)
    energy = np.array([d["total"] for d in recorder.diagnostics])
    assert np.all(np.diff(energy) <= 1e-12)
    if restitution == 1.0:
        np.testing.assert_allclose(energy, energy[0], atol=1e-10)


def test_a_wall_applies_only_to_its_selection():
    body = """
particles:
  - {name: stopped, x: [0, 1]}
  - {name: ghost, x: [1, 1]}
forces:
  - {type: gravity}
walls:
  - {point: [0, 0], normal: [0, 1], restitution: 0, applies_to: stopped}
"""
    result = simulate_text(body, method="rk4", dt=1e-3, duration=1.0, interval=0.5)
    assert result.particle("stopped")[0][-1, 1] == 0.0
    assert result.particle("ghost")[0][-1, 1] == pytest.approx(1 - 0.5 * G, abs=1e-9)


def test_a_particle_that_starts_behind_a_wall_is_refused_with_a_position():
    body = BALL.replace("x: [0, 1]", "x: [0, -0.5]")
    with pytest.raises(SceneError) as caught:
        build_text(body)
    assert "particle 'ball' starts behind wall 'floor' (-0.5 m)" in str(caught.value)
    assert ":13:5:" in str(caught.value)  # the wall's entry


#: Valid but absurd numbers next to walls: the first step is non-finite.
ABSURD = """
particles:
  - {name: a, x: [0, 0], fixed: true}
  - {name: b, x: [1, -1], v: [1e308, 0], mass: 1e-300}
forces:
  - {type: gravity, g: [1e308, -1e308]}
  - {type: spring, a: a, b: b, ks: 1e308}
walls:
  - {name: floor, point: [0, -1], normal: [0, 1], friction: 0.3, static_friction: 0.5}
  - {name: side, point: [5, 0], normal: [-1, 0]}
"""


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize("solver", ["euler", "verlet", "implicit_euler", "rk45"])
def test_a_blow_up_against_walls_is_reported_by_name_without_numpy_warnings(solver):
    from pbmsim.engine.stability import stability_advice
    from pbmsim.errors import SimulationFailure

    from helpers import adaptive_text

    text = adaptive_text(ABSURD, solver) if solver == "rk45" else scene_text(ABSURD, method=solver, dt=0.1)
    built = build(pbmsim.loads(text))
    if solver not in ("rk45", "implicit_euler"):
        assert "no dt is small enough" in stability_advice(built.system, solver, 0.1)
    with pytest.raises(SimulationFailure) as caught:
        pbmsim.simulate(built, dt=None if solver == "rk45" else 0.1)
    assert ("at particle '" if solver != "rk45" else "the adaptive solver rk45") in caught.value.reason
