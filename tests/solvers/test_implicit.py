"""BW98 linearized implicit Euler and the stability advice (HARD_CASES S2, S8, S10, §2.1)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from helpers import FIXED_STEP_SOLVERS, build_text, run_recorded, scene_text
from pbmsim.engine.jacobians import JacobianAssembler
from pbmsim.engine.stability import stability_advice
from pbmsim.errors import SimulationFailure
from pbmsim.run.loop import Recorder, RunSettings
from pbmsim.run.loop import run as run_scene
from pbmsim.solvers import SOLVERS
from pbmsim.solvers.implicit import ImplicitEuler

# Until the lead registers "implicit_euler" (SOLVERS and the scene schema), these tests build the
# system from a scene and step the solver directly.


def run(solver, y: np.ndarray, h: float, steps: int) -> np.ndarray:
    """States after 0 … ``steps`` steps of size ``h`` [s] from t = 0."""
    states = [y]
    for k in range(steps):
        y = solver.step(k * h, y, h)
        states.append(y)
    return np.array(states)


def spring_to_nail(*, ks: float, kd: float = 0.0, rest: float = 1.0, x0: float = 1.5, mass: float = 1.0) -> str:
    return f"""
particles:
  - {{name: nail, x: [0, 0], fixed: true}}
  - {{name: bob, x: [{x0}, 0], mass: {mass}}}
forces:
  - {{type: spring, a: bob, b: nail, ks: {ks}, kd: {kd}, rest: {rest}}}
"""


def oscillator_exact(t, *, kd=2.0, ks=100.0, m=1.0, r=1.0, x0=1.5):
    """HARD_CASES S2, underdamped (ζ = 0.1)."""
    w = math.sqrt(ks / m)
    zeta = kd / (2 * math.sqrt(ks * m))
    wd = w * math.sqrt(1 - zeta**2)
    A = x0 - r
    return r + np.exp(-zeta * w * t) * (A * np.cos(wd * t) + zeta * w * A / wd * np.sin(wd * t))


def test_observed_order_on_the_damped_oscillator_is_one_within_0_15():
    errors = []
    for k in range(8, 12):
        h = 2.0**-k
        built = build_text(spring_to_nail(ks=100, kd=2))
        states = run(ImplicitEuler(built.system), built.system.get_state(), h, 2**k)
        every = 2 ** (k - 3)  # frames every 0.125 s, so the error is not read at one time only
        t = np.arange(0, 2**k + 1, every) * h
        x = states[::every, 2]  # bob's x
        errors.append(np.abs(x - oscillator_exact(t)).max())
    slopes = [math.log2(a / b) for a, b in zip(errors[:-1], errors[1:])]
    assert np.mean(slopes[-2:]) == pytest.approx(1.0, abs=0.15)


LINEAR = """
particles:
  - {name: nail, x: [0, 0], fixed: true}
  - {name: a, x: [0.6, -0.3], v: [0.4, 1.0], mass: 1.5}
  - {name: b, x: [1.4, 0.5], v: [-0.7, 0.2], mass: 0.5}
forces:
  - {type: spring, a: a, b: nail, ks: 120, kd: 1.5, rest: 0.0}
  - {type: spring, a: a, b: b, ks: 60, kd: 0.5, rest: 0.0}
  - {type: drag, k: 0.2}
"""


def test_one_step_on_linear_springs_equals_exact_backward_euler():
    # Forces linear in the state (zero-length springs, drag; the nail at the origin): the BW98
    # step is then backward Euler itself, y⁺ = (I − hJ)⁻¹ y.
    system = build_text(LINEAR).system
    y = system.get_state()
    h = 0.05
    J = JacobianAssembler(system).system_jacobian(0.0, y).toarray()
    expected = np.linalg.solve(np.eye(y.size) - h * J, y)
    got = ImplicitEuler(system, rtol=1e-14).step(0.0, y, h)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)


def test_a_stiff_spring_at_h_omega_10_stays_bounded_and_decays_over_200_steps():
    # HARD_CASES S8: ks = 1e4, m = 1 (ω = 100 rad/s), stretch 0.1, h = 0.1.
    built = build_text(spring_to_nail(ks=1e4, x0=1.1))
    solver = ImplicitEuler(built.system)
    states = run(solver, built.system.get_state(), 0.1, 200)
    stretch = np.abs(states[:, 2] - 1.0)
    assert np.isfinite(states).all()
    assert stretch.max() <= 0.1 + 1e-12
    assert stretch[-1] < 1e-6 * stretch[0]
    assert np.all(np.abs(states[:, 3]) < 1e-12)  # it stays on its line


@pytest.mark.parametrize("method", FIXED_STEP_SOLVERS)
def test_the_explicit_methods_blow_up_on_the_same_stiff_spring(method):
    built = build_text(spring_to_nail(ks=1e4, x0=1.1))
    solver = SOLVERS[method](built.system)
    y = built.system.get_state()
    with np.errstate(all="ignore"):
        for k in range(200):
            y = solver.step(k * 0.1, y, 0.1)
            if not np.abs(y).max() < 1e6:
                break
    assert not np.abs(y).max() < 1e6, f"{method} stayed bounded"
    assert k < 10  # S8: within 4–8 steps


def test_an_undamped_oscillator_loses_energy_by_one_over_one_plus_h_omega_squared_per_step():
    body = """
particles:
  - {name: nail, x: [0, 0], fixed: true}
  - {name: bob, x: [0.1, 0.05], v: [0.3, -0.2], mass: 1}
forces:
  - {type: spring, a: bob, b: nail, ks: 100, rest: 0.0}
"""
    built = build_text(body)
    h, omega = 0.05, 10.0
    states = run(ImplicitEuler(built.system), built.system.get_state(), h, 20)
    x, v = states[:, 2:4], states[:, 6:8]
    energy = 0.5 * np.sum(v**2, axis=1) + 0.5 * 100 * np.sum(x**2, axis=1)
    np.testing.assert_allclose(energy[1:] / energy[:-1], 1 / (1 + (h * omega) ** 2), rtol=1e-12)


CLOTH = """
defaults: {mass: 0.01, spring: {ks: 5000, kd: 0.5}}
generators:
  - {type: grid, name: cloth, nx: 20, ny: 20, origin: [0, 0], along_i: [1, 0], along_j: [0, -1],
     shear: true, pin: ["cloth[0,0]", "cloth[-1,0]"]}
forces:
  - {type: gravity}
"""


def test_a_conjugate_gradient_failure_raises_simulation_failure_with_the_reason(monkeypatch):
    system = build_text(CLOTH).system
    solver = ImplicitEuler(system)
    monkeypatch.setattr(solver, "max_iterations", 1)
    with pytest.raises(SimulationFailure) as caught:
        solver.step(0.25, system.get_state(), 0.05)
    failure = caught.value
    assert "conjugate gradients did not converge" in failure.reason
    assert "t = 0.25 s" in failure.reason and "try a smaller dt" in failure.reason
    assert failure.time == 0.25 and failure.details["iterations"] == 1
    assert failure.details["relative_residual"] > solver.rtol


def test_the_cloth_step_converges_and_the_counters_say_what_it_cost():
    system = build_text(CLOTH).system
    solver = ImplicitEuler(system)
    states = run(solver, system.get_state(), 0.02, 5)
    assert np.isfinite(states).all()
    stats = solver.stats()
    assert stats["steps"] == stats["nfev"] == stats["njev"] == stats["linear_solves"] == 5
    assert 5 <= stats["cg_iterations"] <= 5 * solver.max_iterations


def test_nailed_particles_stay_exactly_in_place():
    body = """
defaults: {mass: 0.5, spring: {ks: 500, kd: 0.3}}
generators:
  - {type: chain, name: rope, n: 6, start: [0, 0], end: [5, 0], pin: ["rope[0]", "rope[3]"]}
forces:
  - {type: gravity}
  - {type: drag, k: 0.1}
"""
    built = build_text(body)
    y0 = built.system.get_state()
    states = run(ImplicitEuler(built.system), y0, 0.05, 100)
    x, v = states[:, :12].reshape(-1, 6, 2), states[:, 12:].reshape(-1, 6, 2)
    for nail in (0, 3):
        assert np.all(x[:, nail] == y0[:12].reshape(6, 2)[nail]) and np.all(v[:, nail] == 0.0)
    assert np.abs(x[-1, 5] - [5, 0]).max() > 0.1


def test_a_mass_ratio_of_a_million_runs_and_keeps_the_centre_of_mass_still():
    # HARD_CASES S10: m1 = 1e6, m2 = 1, ks = 100, r = 1, stretch 0.1; Jacobi scaling makes the
    # solve well conditioned.
    body = """
particles:
  - {name: heavy, x: [0, 0], mass: 1.0e6}
  - {name: light, x: [1.1, 0], mass: 1}
forces:
  - {type: spring, a: heavy, b: light, ks: 100, rest: 1.0}
"""
    built = build_text(body)
    solver = ImplicitEuler(built.system)
    states = run(solver, built.system.get_state(), 0.01, 1000)
    mass = np.array([1e6, 1.0])
    com = (mass[:, None] * states[:, :4].reshape(-1, 2, 2)).sum(axis=1) / mass.sum()
    assert np.abs(com - com[0]).max() < 1e-12
    assert np.abs(states[:, 0]).max() > 1e-8  # the heavy one does move
    assert solver.cg_iterations <= 4 * solver.linear_solves


# --- time-dependent forces: taken at the step's end ------------------------------------------------


def dragged_at_constant_speed(*, c: float, ks: float, u: float, until: float) -> str:
    """A particle on a mouse spring (ks, and kd = 4 on the relative velocity) whose target moves
    at u from the origin, with viscous drag c: the steady lag x − u t is −c u / ks."""
    return f"""
particles:
  - {{name: p, x: [0, 0], mass: 1}}
forces:
  - {{type: drag, k: {c}}}
events:
  - kind: drag
    from: 0
    until: {until}
    particle: p
    ks: {ks}
    kd: 4
    path:
      - {{t: 0, x: [0, 0]}}
      - {{t: {until}, x: [{u * until}, 0]}}
"""


@pytest.mark.parametrize("h", [0.3, 0.1, 0.05, 0.02, 0.007])
def test_a_mouse_spring_dragged_at_constant_speed_lags_by_exactly_minus_c_u_over_ks_at_every_step(h):
    # Backward Euler's fixed point is the exact steady state when the target is taken at t + h;
    # taken at t, the lag would be −c u/ks − u h. Frames from 14 s on, the last at the drag's end.
    c, ks, u = 1.0, 25.0, 2.0
    recorder = run_recorded(scene_text(dragged_at_constant_speed(c=c, ks=ks, u=u, until=20.0), duration=20.0,
                                       method="implicit_euler", dt=h, interval=2.0))
    t, states = np.array(recorder.times), np.array(recorder.states)
    late = t >= 14.0
    np.testing.assert_allclose(states[late, 0] - u * t[late], -c * u / ks, rtol=0, atol=1e-12)
    np.testing.assert_allclose(states[late, 2], u, rtol=0, atol=1e-11)


def test_one_implicit_step_under_a_sinusoidal_wind_takes_the_force_at_the_step_s_end():
    # f(t) alone: backward Euler gives v⁺ = v + h f(t + h)/m exactly.
    body = """
particles:
  - {name: p, x: [0, 0], v: [0.5, 0], mass: 2}
forces:
  - {type: field, kind: wind, amplitude: [3, -1], omega: 2.0, phase: 0.25}
"""
    system = build_text(body).system
    t, h = 0.4, 0.1
    got = ImplicitEuler(system).step(t, system.get_state(), h)
    force = np.array([3.0, -1.0]) * math.sin(2.0 * (t + h) + 0.25)
    v = np.array([0.5, 0.0]) + h * force / 2.0
    np.testing.assert_allclose(got, np.concatenate([h * v, v]), rtol=0, atol=1e-15)


# --- portability: no BLAS, no LAPACK in the step ----------------------------------------------------


def test_implicit_steps_with_fields_springs_and_a_mouse_spring_call_neither_lapack_nor_blas(monkeypatch):
    # eigh, dot, einsum and norm pick kernels (and with them rounding) per CPU: the step must not
    # reach them, so that its bits are the same on every machine.
    body = """
defaults: {mass: 0.2, spring: {ks: 300, kd: 0.4}}
generators:
  - {type: chain, name: rope, n: 5, start: [0, 0, 0], end: [2, 0.3, 0.1], pin: ["rope[0]"]}
forces:
  - {type: gravity}
  - {type: drag, k: 0.1}
  - {type: field, kind: radial, center: [1, -1, 0.5], strength: -2.0, falloff: 2, core: 0.1}
  - {type: field, kind: expression, fx: "-x*vy", fy: "x*y - vz", fz: "-z", applies_to: ["rope[*]"]}
events:
  - kind: drag
    from: 0
    until: 0.3
    particle: "rope[-1]"
    ks: 40
    kd: 1
    path:
      - {t: 0, x: [2, 0.3, 0.1]}
      - {t: 0.3, x: [2.5, 0, 0.4]}
"""
    built = build_text(body, dim=3, duration=0.4, method="implicit_euler", dt=0.02, interval=0.1)
    settings = dataclasses.replace(RunSettings.from_scene(built), diagnostics=False)  # steps only

    def refused(*args, **kwargs):
        raise AssertionError("the implicit step reached BLAS or LAPACK")

    for name in ("dot", "vdot", "inner", "einsum", "tensordot"):
        monkeypatch.setattr(np, name, refused)
    for name in ("eigh", "eig", "eigvalsh", "solve", "norm", "cholesky", "lstsq"):
        monkeypatch.setattr(np.linalg, name, refused)
    recorder = Recorder()
    run_scene(built, settings, sinks=[recorder])
    assert recorder.times[-1] == 0.4 and np.isfinite(recorder.states[-1]).all()


# --- stability advice ---------------------------------------------------------------------------


@pytest.fixture
def oscillator_system():
    return build_text(spring_to_nail(ks=100)).system  # ω = 10 rad/s


def test_stability_advice_warns_for_rk4_at_h_omega_3_and_not_at_2(oscillator_system):
    advice = stability_advice(oscillator_system, "rk4", 0.3)
    assert advice is not None and "rk4" in advice and "implicit_euler" in advice
    assert "dt ≤ 0.255 s" in advice  # 0.9 × 2√2 / ω
    assert stability_advice(oscillator_system, "rk4", 0.2) is None


def test_stability_advice_warns_for_symplectic_euler_at_h_omega_2_1(oscillator_system):
    assert "symplectic_euler" in stability_advice(oscillator_system, "symplectic_euler", 0.021 * 10)
    assert stability_advice(oscillator_system, "symplectic_euler", 0.19) is None


def test_stability_advice_is_silent_for_implicit_euler(oscillator_system):
    assert stability_advice(oscillator_system, "implicit_euler", 10.0) is None


def test_stability_advice_sees_the_drag_limit_of_explicit_euler():
    body = "particles:\n  - {name: p, x: [0, 0]}\nforces:\n  - {type: drag, k: 1000}\n"
    system = build_text(body).system  # kd/m = 1000: Euler needs h < 0.002
    assert "damping" in stability_advice(system, "euler", 0.0021)
    assert stability_advice(system, "euler", 0.0019) is None
