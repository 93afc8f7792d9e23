"""Sparse force Jacobians: analytic blocks against finite differences, definiteness, fixed pattern."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import build_text
from pbmsim.engine.forces.mouse import MouseSprings
from pbmsim.engine.jacobians import JacobianAssembler
from pbmsim.engine.system import ParticleSystem


def mixed_scene(dim: int) -> str:
    """Every scene force type with a Jacobian: damped law springs, a zero-length spring, drag,
    gravity, a radial field and an expression field reading positions and velocities; one nail."""
    z = lambda value: f", {value}" if dim == 3 else ""  # noqa: E731
    fz = ', fz: "x*y - vz"' if dim == 3 else ""
    return f"""
particles:
  - {{name: nail, x: [0, 0{z(0)}], fixed: true}}
  - {{name: a, x: [1.1, 0.2{z(0.1)}], mass: 1.5}}
  - {{name: b, x: [1.9, 0.9{z(-0.3)}], mass: 0.7}}
  - {{name: c, x: [0.4, 1.3{z(0.5)}], mass: 2}}
forces:
  - {{type: gravity}}
  - {{type: drag, k: 0.3, applies_to: [a, c]}}
  - {{type: spring, a: a, b: nail, ks: 70, kd: 1.3, rest: 0.8}}
  - {{type: spring, a: a, b: b, ks: 50, kd: 0.7, rest: 1.6}}
  - {{type: spring, a: c, b: a, ks: 40, kd: 0.9, rest: 0.5}}
  - {{type: spring, a: b, b: c, ks: 30, kd: 0.4, rest: 0.0}}
  - {{type: field, kind: radial, center: [0.1, -0.2{z(0.3)}], strength: -2.0, falloff: 2, core: 0.1}}
  - {{type: field, kind: expression, applies_to: [b, c], fx: "-k*x*vy", fy: "sin(x)*vx + y*y"{fz}, params: {{k: 1.5}}}}
"""


def with_mouse_springs(system):
    """The same system plus two mouse springs on particle 'a' (repeated) and one on 'c'."""
    d = system.space_dim
    path = (np.array([0.0, 1.0]), np.array([np.full(d, 0.5), np.full(d, -0.5)]))
    mouse = MouseSprings([1, 1, 3], [30.0, 10.0, 20.0], [2.0, 0.5, 1.0], [path, path, path])
    x, v = system.split(system.get_state())
    return ParticleSystem(
        names=system.particle_names, x=x, v=v, mass=system.particle_mass, fixed=system.particle_fixed,
        forces=[*system.forces, mouse],
    )


def random_configuration(system, seed: int):
    rng = np.random.default_rng(seed)
    x, v = (arr.copy() for arr in system.split(system.get_state()))
    free = ~system.particle_fixed
    x[free] += rng.normal(scale=0.3, size=x[free].shape)
    v[free] = rng.normal(size=v[free].shape)
    return x, v


def free_dofs(system) -> np.ndarray:
    return np.repeat(~system.particle_fixed, system.space_dim)


def finite_difference(system, t, x, v, *, wrt: str, step: float = 1e-6) -> np.ndarray:
    """Dense central differences of ``accumulate`` with nail rows and columns zeroed."""
    size = x.size
    out = np.zeros((size, size))
    for j in range(size):
        plus, minus = [x.copy(), v.copy()], [x.copy(), v.copy()]
        k = 0 if wrt == "x" else 1
        plus[k].ravel()[j] += step
        minus[k].ravel()[j] -= step
        f_plus = system.accumulate(t, *plus).ravel().copy()
        f_minus = system.accumulate(t, *minus).ravel().copy()
        out[:, j] = (f_plus - f_minus) / (2 * step)
    free = free_dofs(system)
    out[~free] = 0.0
    out[:, ~free] = 0.0
    return out


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", range(5))
def test_exact_jacobians_match_central_differences_of_every_force_type_on_random_configurations(dim, seed):
    system = with_mouse_springs(build_text(mixed_scene(dim), dim=dim).system)
    x, v = random_configuration(system, seed)
    K, D = JacobianAssembler(system).fill(0.3, x, v, definite=False)
    for analytic, wrt in ((K, "x"), (D, "v")):
        numeric = finite_difference(system, 0.3, x, v, wrt=wrt)
        scale = np.abs(numeric).max()
        assert np.abs(analytic.toarray() - numeric).max() <= 1e-6 * scale


def test_definite_matrices_are_symmetric_and_negative_semidefinite_with_compressed_springs():
    body = """
particles:
  - {name: nail, x: [0, 0, 0], fixed: true}
  - {name: a, x: [0.3, 0.1, 0.0]}
  - {name: b, x: [0.5, 0.4, 0.2]}
  - {name: c, x: [0.1, 0.6, -0.1]}
forces:
  - {type: spring, a: a, b: nail, ks: 100, kd: 2, rest: 1.0}
  - {type: spring, a: a, b: b, ks: 80, kd: 1, rest: 1.0}
  - {type: spring, a: b, b: c, ks: 60, kd: 3, rest: 1.0}
  - {type: spring, a: c, b: a, ks: 90, kd: 1, rest: 1.0}
  - {type: field, kind: radial, center: [0, 0, 0], strength: -5.0, falloff: 2, core: 0.05}
"""
    system = build_text(body, dim=3).system
    x, v = random_configuration(system, 7)
    x *= 0.4  # every spring much shorter than its rest length
    assembler = JacobianAssembler(system)
    K_exact = assembler.fill(0.0, x, v, definite=False)[0].toarray()
    # The compressed springs' transverse stiffness is positive: the exact K is indefinite …
    assert np.linalg.eigvalsh(0.5 * (K_exact + K_exact.T)).max() > 1.0
    K, D = (m.toarray() for m in assembler.fill(0.0, x, v, definite=True))
    for matrix in (K, D):
        np.testing.assert_array_equal(matrix, matrix.T)
        # … and the clamped one is not.
        assert np.linalg.eigvalsh(matrix).max() <= 1e-12 * np.abs(matrix).max()


def eigh_negative_part(blocks: np.ndarray) -> np.ndarray:
    """The negative semidefinite part of each block's symmetric part, by LAPACK's eigh."""
    sym = 0.5 * (blocks + np.swapaxes(blocks, 1, 2))
    w, V = np.linalg.eigh(sym)
    return (V * np.minimum(w, 0.0)[:, None, :]) @ np.swapaxes(V, 1, 2)


#: One field entry per scene, so that each diagonal block of K (and D) is that entry's alone.
FIELDS = {
    (2, "radial"): "{type: field, kind: radial, center: [0.1, -0.2], strength: -2.0, falloff: 2, core: 0.1}",
    (3, "radial"): "{type: field, kind: radial, center: [0.1, -0.2, 0.3], strength: -2.0, falloff: 2, core: 0.1}",
    (2, "expression"): '{type: field, kind: expression, fx: "-x*vy + y", fy: "x*y - vx"}',
    (3, "expression"): '{type: field, kind: expression, fx: "-x*vy + y", fy: "x*y - vz", fz: "z*vx - 3*x"}',
}


def diagonal_blocks(matrix: np.ndarray, n: int, d: int) -> np.ndarray:
    return np.stack([matrix[i * d:(i + 1) * d, i * d:(i + 1) * d] for i in range(n)])


@pytest.mark.parametrize("dim, field", FIELDS)
def test_a_field_s_definite_blocks_are_the_eigh_negative_part_of_its_exact_blocks_to_1e_14(dim, field):
    rng = np.random.default_rng(11)
    n = 40
    points = "\n".join(f"  - {{name: p{k}, x: {rng.normal(size=dim).tolist()}, v: {rng.normal(size=dim).tolist()}}}"
                       for k in range(n))
    system = build_text(f"particles:\n{points}\nforces:\n  - {FIELDS[dim, field]}\n", dim=dim).system
    x, v = system.split(system.get_state())
    assembler = JacobianAssembler(system)
    exact = [diagonal_blocks(m.toarray(), n, dim) for m in assembler.fill(0.2, x, v, definite=False)]
    definite = [diagonal_blocks(m.toarray(), n, dim) for m in assembler.fill(0.2, x, v, definite=True)]
    mixed = 0
    for blocks, got in zip(exact, definite):
        scale = np.abs(blocks).max(axis=(1, 2))[:, None, None]
        assert np.all(np.abs(got - eigh_negative_part(blocks)) <= 1e-14 * scale)
        np.testing.assert_array_equal(got, np.swapaxes(got, 1, 2))
        w = np.linalg.eigvalsh(0.5 * (blocks + np.swapaxes(blocks, 1, 2)))
        mixed += int(np.sum((w[:, 0] < 0) & (w[:, -1] > 0)))
    assert mixed >= 10  # blocks of both signs: their negative part is neither 0 nor the block


def test_the_sparsity_pattern_is_fixed_across_fills():
    system = build_text(mixed_scene(3), dim=3).system
    assembler = JacobianAssembler(system)
    K0, D0 = assembler.fill(0.0, *random_configuration(system, 1))
    indptr, indices, first = K0.indptr, K0.indices, K0.data.copy()
    for seed in (2, 3):
        for definite in (True, False):
            K, D = assembler.fill(0.0, *random_configuration(system, seed), definite=definite)
            assert K is K0 and D is D0
            for matrix in (K, D):
                assert matrix.indptr is indptr and matrix.indices is indices
                assert matrix.nnz == assembler.nnz
    assert not np.array_equal(K.data, first)  # the values did change
    assert np.all(np.diff(indptr) > 0)  # every row has its diagonal at least


def test_rows_and_columns_of_nailed_particles_are_zero():
    body = """
defaults: {mass: 0.5, spring: {ks: 50, kd: 0.3}}
generators:
  - {type: chain, name: rope, n: 5, start: [0, 0], end: [4, 0], pin: ["rope[0]", "rope[2]"]}
forces:
  - {type: drag, k: 0.1}
  - {type: field, kind: vortex, center: [1, 1], strength: 2.0}
"""
    system = build_text(body).system
    x, v = random_configuration(system, 4)
    nailed = ~free_dofs(system)
    for definite in (True, False):
        for matrix in JacobianAssembler(system).fill(0.0, x, v, definite=definite):
            dense = matrix.toarray()
            assert np.all(dense[nailed] == 0.0) and np.all(dense[:, nailed] == 0.0)
            assert np.abs(dense[~nailed][:, ~nailed]).max() > 0.0


def test_coincident_spring_ends_give_zero_blocks_as_the_force_is_zero_there():
    body = """
particles:
  - {name: a, x: [0.5, 0.5]}
  - {name: b, x: [0.5, 0.5]}
forces:
  - {type: spring, a: a, b: b, ks: 100, kd: 2, rest: 1.0}
"""
    system = build_text(body).system
    x, v = system.split(system.get_state())
    K, D = JacobianAssembler(system).fill(0.0, x, v + [[1.0, 0.0], [0.0, 0.0]], definite=False)
    assert np.all(K.data == 0.0) and np.all(D.data == 0.0)
    zero_length = body.replace("rest: 1.0", "rest: 0.0")
    system = build_text(zero_length).system
    K, D = JacobianAssembler(system).fill(0.0, *system.split(system.get_state()))
    eye = np.eye(2)
    np.testing.assert_array_equal(K.toarray(), -100 * np.block([[eye, -eye], [-eye, eye]]))
    np.testing.assert_array_equal(D.toarray(), -2 * np.block([[eye, -eye], [-eye, eye]]))


def test_system_jacobian_matches_finite_differences_of_the_derivative():
    system = build_text(mixed_scene(2)).system
    x, v = random_configuration(system, 5)
    y = np.concatenate([x.ravel(), v.ravel()])
    J = JacobianAssembler(system).system_jacobian(0.2, y)
    assert J.format == "csc" and J.shape == (y.size, y.size)
    step = 1e-6
    numeric = np.empty((y.size, y.size))
    for j in range(y.size):
        e = np.zeros_like(y)
        e[j] = step
        numeric[:, j] = (system.derivative(0.2, y + e) - system.derivative(0.2, y - e)) / (2 * step)
    # A nail's columns are zero by design (its state never changes), so compare the others.
    free = np.concatenate([free_dofs(system)] * 2)
    dense = J.toarray()
    assert np.abs(dense[:, free] - numeric[:, free]).max() <= 1e-6 * np.abs(numeric).max()
    half = y.size // 2
    np.testing.assert_array_equal(dense[:half], np.hstack([np.zeros((half, half)), np.eye(half)]))
    assert np.all(dense[half:][~free_dofs(system)] == 0.0)  # M⁻¹ = 0 on a nail's rows


def test_a_force_type_without_a_jacobian_is_refused_rather_than_treated_as_zero():
    system = build_text(mixed_scene(2)).system

    class Unknown:
        kind, velocity_dependent = "magnet", False

    system.forces.append(Unknown())
    with pytest.raises(NotImplementedError, match="'magnet'"):
        JacobianAssembler(system)
