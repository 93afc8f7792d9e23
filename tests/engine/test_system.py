"""The particle system keeps the notes' contract, and its forces obey their laws."""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import build_text, simulate_text
from pbmsim.errors import SimulationFailure

CHAIN = """
defaults: {mass: 0.5, spring: {ks: 50, kd: 0.3}}
generators:
  - type: chain
    name: rope
    n: 4
    start: [0, 0]
    end: [3, 0]
    pin:
      - rope[0]
forces:
  - {type: gravity}
  - {type: drag, k: 0.1}
"""


def test_state_is_positions_then_velocities_with_dim_two_n_d():
    built = build_text(CHAIN)
    system = built.system
    assert system.dim == 2 * 4 * 2
    y = system.get_state()
    np.testing.assert_array_equal(y[:8].reshape(4, 2)[:, 0], [0, 1, 2, 3])
    np.testing.assert_array_equal(y[8:], 0)
    y[0] = 99.0
    assert system.get_state()[0] == 0.0  # get_state hands out a copy


def test_derivative_gathers_velocity_and_force_over_mass_and_clears_the_accumulator():
    system = build_text(CHAIN).system
    y = system.get_state()
    y[8:] = np.arange(8.0)
    first = system.derivative(0.0, y)
    second = system.derivative(0.0, y)
    np.testing.assert_array_equal(first, second)  # nothing left over in the accumulator
    np.testing.assert_array_equal(first[:8], y[8:])
    f = system.accumulate(0.0, *system.split(y)).copy()
    expected = (f / 0.5).ravel()
    expected[:2] = 0.0  # the nail
    np.testing.assert_array_equal(first[8:], expected)


@pytest.mark.parametrize("pins", [["rope[0]", "rope[2]"], ["rope[1]", "rope[2]"]], ids=["apart", "one run"])
def test_nailed_particles_get_exactly_zero_acceleration_even_under_an_infinite_force(pins):
    from pbmsim.engine.system import ParticleSystem

    class Infinite:  # an infinite pull on every particle
        kind, velocity_dependent = "test", False

        def add_forces(self, t, x, v, f):
            f += np.inf

    system = build_text(CHAIN.replace("      - rope[0]", "".join(f"      - {p}\n" for p in pins).rstrip())).system
    rows = [int(p[5]) for p in pins]
    system = ParticleSystem(names=system.particle_names, x=system.split(system.get_state())[0],
                            v=system.split(system.get_state())[1], mass=system.particle_mass,
                            fixed=system.particle_fixed, forces=[*system.forces, Infinite()])
    with np.errstate(invalid="ignore"):  # 0·inf at the nails, as in the run loop
        a = system.acceleration(0.0, system.get_state()).reshape(4, 2)
    assert np.all(a[rows] == 0.0)
    free = [i for i in range(4) if i not in rows]
    assert np.all(np.isinf(a[free]))


def test_a_large_scene_of_one_mass_gets_exactly_f_over_m_and_zero_on_its_nails():
    # Above a few thousand entries a uniform 1/m is applied as one float: the same products.
    cloth = """
defaults: {mass: 0.02, spring: {ks: 80, kd: 0.1}}
generators:
  - {type: grid, name: c, nx: 50, ny: 50, origin: [0, 0], along_i: [0.1, 0], along_j: [0, 0.1],
     structural: true, shear: true, pin: ["c[0,0]", "c[49,0]"]}
forces:
  - {type: gravity}
"""
    system = build_text(cloth).system
    y = system.get_state()
    y[y.size // 2 :] = np.random.default_rng(5).normal(size=y.size // 2)
    f = system.accumulate(0.0, *system.split(y)).copy()
    a = system.acceleration(0.0, y).reshape(f.shape)
    expected = f * (1.0 / 0.02)
    expected[system.particle_fixed] = 0.0
    assert np.array_equal(a, expected)


def test_only_the_force_types_a_scene_uses_are_built():
    kinds = [f.kind for f in build_text(CHAIN).system.forces]
    assert sorted(kinds) == ["drag", "gravity", "spring"]
    body = "particles:\n  - {name: p, x: [0, 0]}\nforces:\n  - {type: gravity}\n"
    assert [f.kind for f in build_text(body).system.forces] == ["gravity"]


def test_a_nailed_particle_stays_exactly_in_place_while_the_rest_moves(fixed_step_solver):
    result = simulate_text(CHAIN, duration=1.0, method=fixed_step_solver, dt=0.001, interval=0.1)
    x, v = result.particle("rope[0]")
    assert np.all(x == [0.0, 0.0]) and np.all(v == 0.0)
    assert np.abs(result.particle("rope[3]")[0][-1] - [3, 0]).max() > 0.1


def test_energies_and_momentum_count_the_free_particles_only():
    system = build_text(CHAIN).system  # rope[0] nailed at (0, 0); masses 0.5 kg; g = (0, -9.81)
    y = system.get_state()
    x, v = system.split(y)
    x[:, 1] = [5.0, 1.0, 2.0, 3.0]
    v[:] = [[7.0, 7.0], [1.0, 2.0], [0.0, -3.0], [2.0, 0.0]]  # the nail's velocity must not count
    e = system.energies(0.0, y)
    assert e["kinetic"] == pytest.approx(0.5 * 0.5 * (5.0 + 9.0 + 4.0))
    assert e["momentum"] == pytest.approx([0.5 * 3.0, 0.5 * -1.0])
    g = system.forces[[f.kind for f in system.forces].index("gravity")].weight[1, 1] / 0.5
    assert e["potential_gravity"] == pytest.approx(-0.5 * g * (1.0 + 2.0 + 3.0))


@pytest.mark.parametrize("n", [1, 7, 40])
def test_the_kinetic_energy_sums_each_speed_squared_component_by_component_in_order(n):
    # The logged energies are part of a golden log's bits: |v|² = (vx² + vy²) + vz², then the
    # particles in numpy's pairwise order, on every CPU.
    rng = np.random.default_rng(n)
    body = "\n".join(["particles:"] + [f"  - {{name: p{i}, x: [0, 0, 0], mass: {rng.uniform(0.1, 3):.6f}}}"
                                        for i in range(n)])
    system = build_text(body, dim=3).system
    y = system.get_state()
    _, v = system.split(y)
    v[:] = rng.standard_normal((n, 3)) * 10.0 ** rng.integers(-6, 6, (n, 3))
    squares = (v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1]) + v[:, 2] * v[:, 2]
    assert system.energies(0.0, y)["kinetic"] == 0.5 * float(np.add.reduce(system.particle_mass * squares))


@pytest.mark.parametrize("dim", [2, 3])
def test_spring_and_gravity_forces_are_minus_the_gradient_of_the_logged_potential(dim):
    zero = ", 0" if dim == 3 else ""
    body = f"""
particles:
  - {{name: a, x: [0.1, 0.2{zero}]}}
  - {{name: b, x: [1.3, -0.4{zero}], mass: 2}}
  - {{name: c, x: [0.7, 0.9{zero}], mass: 3}}
forces:
  - {{type: gravity}}
  - {{type: spring, a: a, b: b, ks: 70, rest: 0.8}}
  - {{type: spring, a: b, b: c, ks: 30, rest: 0.0}}
"""
    system = build_text(body, dim=dim).system
    rng = np.random.default_rng(3)
    y = system.get_state() + np.concatenate([rng.normal(0, 0.1, 3 * dim), np.zeros(3 * dim)])

    def potential(y):
        e = system.energies(0.0, y)
        return e["potential_gravity"] + e["potential_spring"]

    grad = np.zeros(3 * dim)
    for i in range(3 * dim):
        step = np.zeros_like(y)
        step[i] = 1e-6
        grad[i] = (potential(y + step) - potential(y - step)) / 2e-6
    force = system.accumulate(0.0, *system.split(y)).ravel()
    np.testing.assert_allclose(force, -grad, rtol=1e-6, atol=1e-6)


def test_coincident_particles_on_a_zero_length_spring_follow_the_closed_form():
    body = """
particles:
  - {name: a, x: [0, 0], v: [0.5, 0]}
  - {name: b, x: [0, 0], v: [-0.5, 0]}
forces:
  - {type: spring, a: a, b: b, ks: 100, kd: 0, rest: 0}
"""
    result = simulate_text(body, duration=0.1, method="rk4", dt=1e-4, interval=0.1)
    u = result.x[-1, 0, 0] - result.x[-1, 1, 0]
    omega = math.sqrt(2 * 100 / 1)
    assert u == pytest.approx(1.0 / omega * math.sin(omega * 0.1), abs=1e-9)
    assert u == pytest.approx(0.069846, abs=1e-6)


@pytest.mark.parametrize("relative_velocity", [0.0, 1.0])
def test_coincident_particles_on_a_spring_with_rest_length_stay_finite_and_keep_momentum(
    fixed_step_solver, relative_velocity
):
    body = f"""
particles:
  - {{name: a, x: [0, 0], v: [{relative_velocity / 2}, 0]}}
  - {{name: b, x: [0, 0], v: [{-relative_velocity / 2}, 0]}}
forces:
  - {{type: spring, a: a, b: b, ks: 100, kd: 1, rest: 1}}
"""
    result = simulate_text(body, duration=1.0, method=fixed_step_solver, dt=1e-3, interval=0.1)
    assert np.isfinite(result.x).all() and np.isfinite(result.v).all()
    momentum = np.array([d["momentum"] for d in result.diagnostics])
    np.testing.assert_allclose(momentum, 0.0, atol=1e-13)


def test_a_radial_mass_scaled_field_gives_the_kepler_orbit():
    body = """
particles:
  - {name: planet, x: [0.5, 0], v: [0, 1.7320508075688772]}
forces:
  - {type: field, kind: radial, center: [0, 0], strength: -1.0, falloff: 2, mass_scaled: true}
"""
    result = simulate_text(body, duration=2 * math.pi, method="rk4", dt=2 * math.pi / 20000, interval=math.pi / 2)
    x = result.particle("planet")[0]
    np.testing.assert_allclose(x[-1], [0.5, 0.0], atol=1e-8)  # the orbit closes after one period
    energy = 0.5 * np.sum(result.v[-1, 0] ** 2) - 1 / np.linalg.norm(x[-1])
    assert energy == pytest.approx(-0.5, abs=1e-9)


def test_kepler_position_at_t1_solves_keplers_equation():
    body = """
particles:
  - {name: planet, x: [0.5, 0], v: [0, 1.7320508075688772]}
forces:
  - {type: field, kind: radial, center: [0, 0], strength: -1.0, mass_scaled: true}
"""
    result = simulate_text(body, duration=1.0, method="rk4", dt=1e-4, interval=0.5)
    np.testing.assert_allclose(result.particle("planet")[0][-1], [-0.427967246, 0.863775701], atol=1e-8)


def test_a_vortex_pushes_perpendicular_to_the_radius_with_the_documented_magnitude():
    body = """
particles:
  - {name: p, x: [2, 0, 5]}
forces:
  - {type: field, kind: vortex, center: [0, 0, 0], strength: 3.0, falloff: 2, core: 1.0}
"""
    system = build_text(body, dim=3).system
    f = system.accumulate(0.0, *system.split(system.get_state()))
    # â × d = (0, 2, 0), |d⊥|² + core² = 5, f = 3 · (0, 2, 0) / 5
    np.testing.assert_allclose(f[0], [0.0, 1.2, 0.0], rtol=1e-15)


def test_an_expression_field_equals_the_same_law_written_as_a_built_in_field():
    particles = """
particles:
  - {name: a, x: [0.3, -0.2], v: [1, 2], mass: 2}
  - {name: b, x: [-1.5, 0.7], v: [-1, 0], mass: 1}
"""
    built_in = build_text(particles + """
forces:
  - {type: field, kind: radial, center: [0, 0], strength: -4.0, falloff: -1, mass_scaled: true}
  - {type: drag, k: 0.5}
""").system
    expression = build_text(particles + """
forces:
  - type: field
    kind: expression
    params: {k: 4.0, c: 0.5}
    fx: "-k*m*x - c*vx"
    fy: "-k*m*y - c*vy"
""").system
    y = built_in.get_state()
    np.testing.assert_allclose(expression.derivative(0.0, y), built_in.derivative(0.0, y), rtol=1e-14)


def test_a_blow_up_stops_at_the_first_non_finite_state_naming_particle_and_force():
    body = """
particles:
  - {name: nail, x: [0, 0], fixed: true}
  - {name: bob, x: [1.1, 0]}
forces:
  - {type: spring, a: nail, b: bob, ks: 10000, rest: 1}
"""
    with pytest.raises(SimulationFailure) as caught:
        simulate_text(body, duration=100.0, method="euler", dt=0.1, interval=1.0)
    failure = caught.value
    assert "particle 'bob'" in failure.reason and "spring" in failure.reason
    assert failure.result.status == "failed"
    assert 0 < failure.time < 100


def test_when_a_whole_state_goes_non_finite_the_blame_names_the_free_particle_pulled_hardest_not_a_nail():
    built = build_text(
        "particles:\n  - {name: nail, x: [0, 0], fixed: true}\n  - {name: bob, x: [1, 0]}\n"
        "  - {name: far, x: [0, 3]}\n"
        "forces:\n  - {type: spring, a: nail, b: bob, ks: 10, rest: 0.5}\n"
        "  - {type: spring, a: nail, b: far, ks: 1.0e6, rest: 1}\n",
        method="implicit_euler",
    )
    system = built.system
    y = system.get_state()
    particle, force = system.blame(0.0, y, np.full_like(y, np.nan))
    assert system.particle_names[particle] == "far" and force == "spring"
