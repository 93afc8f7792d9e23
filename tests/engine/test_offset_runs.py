"""Offset runs (pbmsim/engine/backends/offset_runs.py): a mesh's spring families found from the
springs' ends alone, evaluated on slices of the state with the forces of a plain loop over the
springs, and with the compiled backend's bits."""

from __future__ import annotations

import numpy as np
import pytest

import pbmsim
from pbmsim.model.build import build
from pbmsim.engine.backends import offset_runs
from pbmsim.engine.backends.offset_runs import BLOCK, MAX_HOLE, MIN_RUN, find_runs
from pbmsim.engine.forces.spring import Springs
from pbmsim.engine.backends.spring_law import BROADCAST_MAX
from helpers import grid_spring_ends, scene_text


def _plain_loop(x, v, a, b, ks, kd, rest):
    """The notes' law spring by spring: f_a = −[ks (l − r) + kd (dv·n)] n, f_b = −f_a."""
    f = np.zeros_like(x)
    for s in range(len(a)):
        dx = x[a[s]] - x[b[s]]
        length = np.sqrt(dx @ dx)
        n = dx / length
        fa = -(ks[s] * (length - rest[s]) + kd[s] * ((v[a[s]] - v[b[s]]) @ n)) * n
        f[a[s]] += fa
        f[b[s]] -= fa
    return f


def _grid_state(nx, ny, d, seed=0):
    """Particles near a unit-spaced nx×ny grid (in the first d axes), moving at random."""
    rng = np.random.default_rng(seed)
    j, i = np.divmod(np.arange(nx * ny), nx)
    x = np.zeros((nx * ny, d))
    x[:, 0] = i
    if d > 1:
        x[:, 1] = j
    x += 0.05 * rng.normal(size=x.shape)
    return x, rng.normal(size=x.shape)


def _springs(a, b, x, *, kd=0.3, seed=1):
    rng = np.random.default_rng(seed)
    m = len(a)
    ks, rest = rng.uniform(50, 150, m), np.linalg.norm(x[a] - x[b], axis=1) * rng.uniform(0.8, 1.2, m)
    return Springs(a, b, ks, np.full(m, kd), rest, length_epsilon=1e-12), (ks, np.full(m, kd), rest)


def _forces(springs, x, v):
    f = np.zeros(x.shape)  # C-ordered, as the system's accumulator
    springs.add_forces(0.0, x, v, f)
    return f


def test_a_grids_structural_and_shear_springs_are_four_runs_with_a_filler_at_each_row_end():
    a, b = grid_spring_ends(20, 20)
    found, rest = find_runs(a, b)
    assert len(rest) == 0
    assert sorted(offset for _, offset, _ in found) == [1, 19, 20, 21]
    first, _, horizontal = next(run for run in found if run[1] == 1)
    assert first == 0 and len(horizontal) == 20 * 20 - 1  # from particle 0 to 398
    assert np.array_equal(np.flatnonzero(horizontal < 0), np.arange(19, 399, 20))  # each row's last
    members = np.concatenate([springs[springs >= 0] for *_, springs in found])
    assert np.array_equal(np.sort(members), np.arange(len(a)))  # every spring once
    for first, offset, springs in found:
        slots = np.flatnonzero(springs >= 0)
        low, high = np.minimum(a, b)[springs[slots]], np.maximum(a, b)[springs[slots]]
        assert np.array_equal(low, first + slots) and np.array_equal(high, low + offset)


def test_springs_given_higher_numbered_end_first_join_the_same_runs():
    a, b = grid_spring_ends(20, 20)
    flip = np.arange(len(a)) % 3 == 0
    found, rest = find_runs(np.where(flip, b, a), np.where(flip, a, b))
    assert len(rest) == 0 and [run[:2] for run in found] == [run[:2] for run in find_runs(a, b)[0]]


def test_a_repeated_spring_a_spring_to_itself_and_a_short_family_stay_with_the_gathered_springs():
    chain = np.arange(300)
    a = np.r_[chain[:-1], 7, 12, np.arange(0, MIN_RUN - 1) * 2]
    b = np.r_[chain[1:], 8, 12, np.arange(0, MIN_RUN - 1) * 2 + 50]
    found, rest = find_runs(a, b)
    assert [(first, offset) for first, offset, _ in found] == [(0, 1)]
    assert len(found[0][2]) == 299 and np.all(found[0][2] >= 0)
    # the repeated 7–8, the 12–12, and the MIN_RUN − 1 springs of offset 50 (holes of one slot)
    assert np.array_equal(rest, np.arange(299, len(a)))


def test_a_hole_wider_than_max_hole_ends_a_run_and_a_family_mostly_of_holes_is_none():
    first_ends = np.r_[np.arange(200), np.arange(200 + MAX_HOLE + 1, 400 + MAX_HOLE + 1)]
    found, rest = find_runs(first_ends, first_ends + 3)
    assert [(first, len(springs)) for first, _, springs in found] == [(0, 200), (200 + MAX_HOLE + 1, 200)]
    sparse = np.arange(0, 3 * MIN_RUN * 3, 3)  # one spring every third particle: two fillers each
    found, rest = find_runs(sparse, sparse + 1)
    assert found == [] and len(rest) == len(sparse)


@pytest.mark.parametrize("d", [1, 2, 3])
@pytest.mark.parametrize("mesh", ["grid", "chain of MIN_RUN springs"])
def test_runs_give_the_forces_of_a_plain_loop_over_the_springs(d, mesh):
    x, v = _grid_state(24, 24, d)
    a, b = grid_spring_ends(24, 24)
    if d == 1:  # along a line: a chain and its second neighbours
        a, b = np.r_[np.arange(575), np.arange(574)], np.r_[np.arange(1, 576), np.arange(2, 576)]
    if mesh != "grid":  # one run of one block of at most BROADCAST_MAX slots: the broadcast product
        a, b = np.arange(MIN_RUN), np.arange(1, MIN_RUN + 1)
    springs, parameters = _springs(a, b, x)
    assert springs.runs is not None and len(springs.gathered[0]) == 0  # all in runs
    if mesh != "grid":
        assert sum(size for _, _, size, _ in springs.runs.layout[0]) <= BROADCAST_MAX
    expected = _plain_loop(x, v, a, b, *parameters)
    np.testing.assert_allclose(_forces(springs, x, v), expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())


def test_without_damping_runs_read_no_velocities():
    x, v = _grid_state(24, 24, 3)
    a, b = grid_spring_ends(24, 24)
    springs, (ks, kd, rest) = _springs(a, b, x, kd=0.0)
    expected = _plain_loop(x, v, a, b, ks, kd, rest)
    got = _forces(springs, x, np.full_like(v, np.nan))  # NaN velocities must not reach a force
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())


def test_fillers_between_coincident_particles_and_a_spring_of_coincident_ends_add_no_force_and_no_nan():
    x, v = _grid_state(24, 24, 3)
    a, b = grid_spring_ends(24, 24)
    springs, parameters = _springs(a, b, x)  # rest lengths from the grid, then:
    x[24] = x[23]  # the filler slot 23 → 24 (row 0's last, row 1's first) joins coincident particles
    x[101] = x[100]  # and the horizontal spring 100 → 101 has coincident ends
    with np.errstate(divide="ignore", invalid="ignore"):  # as the run loop evaluates
        got = _forces(springs, x, v)
    assert np.all(np.isfinite(got))
    keep = ~((a == 100) & (b == 101))  # a spring of coincident ends adds nothing (HARD_CASES S9)
    expected = _plain_loop(x, v, a[keep], b[keep], *(p[keep] for p in parameters))
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())


def test_with_strided_arrays_runs_give_the_same_bits():
    x, v = _grid_state(30, 30, 3)
    a, b = grid_spring_ends(30, 30)
    springs, _ = _springs(a, b, x)
    assert np.array_equal(_forces(springs, np.asfortranarray(x), np.asfortranarray(v)), _forces(springs, x, v))


def test_a_hanging_chain_of_many_particles_at_its_closed_form_equilibrium_does_not_accelerate():
    # Spring i (from the top) carries the weight of the n − 1 − i particles below it, so it is
    # stretched by (n − 1 − i) m g / ks: at those positions every free particle is at rest.
    n, m, ks, g = 300, 0.01, 5000.0, 9.81
    text = scene_text(f"""
        generators:
          - {{type: chain, name: rope, n: {n}, start: [0, 0], end: [0, -3], pin: ["rope[0]"],
             mass: {m}, ks: {ks}, kd: 0.5}}
        forces:
          - {{type: gravity, g: [0, -{g}]}}
        """, dim=2)
    system = build(pbmsim.loads(text)).system
    springs = next(force for force in system.forces if force.kind == "spring")
    assert springs.runs is not None
    rest = 3.0 / (n - 1)
    below = np.arange(n - 1, 0, -1)  # particles below spring i
    y = np.zeros(4 * n)
    y[1 : 2 * n : 2] = -np.r_[0.0, np.cumsum(rest + below * m * g / ks)]
    acceleration = system.acceleration(0.0, y).reshape(n, 2)
    assert np.abs(acceleration).max() < 1e-9 * g


def test_a_cloth_of_several_blocks_is_added_in_the_compiled_loops_order_to_the_bit():
    pytest.importorskip("numba")
    from pbmsim.engine.backends.compiled import kernels

    x, v = _grid_state(90, 90, 3, seed=4)
    a, b = grid_spring_ends(90, 90)
    rng = np.random.default_rng(5)
    extra_a = rng.integers(0, 8100, 500)  # and springs in no run, between particles far apart
    extra_b = (extra_a + rng.integers(1, 8100, 500)) % 8100
    a, b = np.r_[a, extra_a], np.r_[b, extra_b]
    springs, _ = _springs(a, b, x)
    order = springs.evaluation_order()
    assert springs.runs is not None and len(springs.runs.layout) > 1  # several blocks
    assert len(springs.gathered[0]) >= 500 and len(order[0]) > len(a)  # gathered too; fillers as springs
    assert sum(len(pieces) for pieces in springs.runs.layout) > 4  # the runs cut into pieces
    f_numpy = _forces(springs, x, v)
    f_loop = np.zeros_like(x)
    kernels.add_springs(x, v, f_loop, *order, springs.law_damped, springs.length_epsilon**2)
    assert np.array_equal(f_numpy, f_loop)


def test_the_evaluation_order_has_every_spring_once_and_fillers_of_zero_stiffness():
    x, _ = _grid_state(40, 40, 3)
    a, b = grid_spring_ends(40, 40)
    springs, (ks, kd, rest) = _springs(a, b, x)
    order_a, order_b, order_ks, order_kd, order_ks_rest = springs.evaluation_order()
    real = order_ks > 0
    assert np.all((order_kd[~real] == 0) & (order_ks_rest[~real] == 0))
    # Fillers at the rows' ends: of the horizontal (offset 1) and both shear families (nx ± 1);
    # the vertical family (offset nx) has none.
    assert set((order_b[~real] - order_a[~real]).tolist()) == {1, 39, 41}
    pairs = {(int(p), int(q)) for p, q in zip(np.minimum(a, b), np.maximum(a, b))}
    assert sorted(zip(order_a[real].tolist(), order_b[real].tolist())) == sorted(pairs)
    assert len(springs.runs.layout) == -(-len(order_a) // BLOCK)


def test_a_scene_forced_off_runs_gives_the_same_states_to_round_off(monkeypatch):
    text = scene_text("""
        generators:
          - {type: grid, name: cloth, nx: 30, ny: 30, origin: [0, 0, 0], along_i: [1, 0, 0], along_j: [0, 0, 1],
             structural: {ks: 80, kd: 0.3}, shear: {ks: 20, kd: 0.1}, pin: ["cloth[0,0]", "cloth[29,0]"]}
        forces:
          - {type: gravity}
        """, dim=3, method="symplectic_euler", dt=0.002, duration=0.2)
    with_runs = pbmsim.simulate(pbmsim.loads(text), backend="numpy")
    monkeypatch.setattr(offset_runs, "MIN_RUN", 10**9)
    chunked = build(pbmsim.loads(text))
    assert next(force for force in chunked.system.forces if force.kind == "spring").runs is None
    without = pbmsim.simulate(chunked, backend="numpy")
    np.testing.assert_allclose(with_runs.x, without.x, rtol=0, atol=1e-12)  # the sums' order differs
