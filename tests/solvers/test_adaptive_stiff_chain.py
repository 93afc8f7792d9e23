"""The adaptive solvers on a stiff problem (HARD_CASES §2.4, a hanging chain scaled down to 30
masses and 0.5 s): Radau and BDF agree with a tight DOP853 reference, use the analytic sparse
Jacobian (or a probed pattern) instead of dense finite differences, and count their evaluations
and rejected steps as scipy does."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate
import scipy.sparse

from helpers import build_text, drive
from pbmsim.solvers.adaptive import AdaptiveSolver


CHAIN_MASSES = 30
CHAIN_DURATION = 0.5
CHAIN = f"""
defaults:
  mass: 0.01
  spring: {{ks: 10000.0, kd: 20.0}}
generators:
  - type: chain
    name: rope
    n: {CHAIN_MASSES}
    start: [-1, 0]
    end: [1, 0]
    pin: ['rope[0]', 'rope[-1]']
forces:
  - {{type: gravity}}
"""


class ColouredFiniteDifferenceJacobian:
    """A sparse Jacobian by finite differences on the springs' pattern, for tests until the
    analytic ``JacobianAssembler`` exists: particles two springs apart share no row, so they are
    perturbed together (a chain needs 3 colours · 2d columns); evaluations are counted here, not
    in the solver's nfev."""

    def __init__(self, system):
        self.system = system
        n, d = system.n_particles, system.space_dim
        neighbours = [{i} for i in range(n)]
        for force in system.forces:
            if force.kind == "spring":
                pairs = zip(np.r_[force.spring_a, force.linear_a], np.r_[force.spring_b, force.linear_b])
                for a, b in pairs:
                    neighbours[a].add(int(b))
                    neighbours[b].add(int(a))
        colour = [-1] * n
        for j in range(n):
            taken = {colour[k] for i in neighbours[j] for k in neighbours[i]}
            colour[j] = min(set(range(n + 1)) - taken)
        self.neighbours, self.colour = neighbours, colour
        self.colours = max(colour) + 1
        self.evaluations = 0
        self.calls = 0

    def __call__(self, t, y):
        system = self.system
        n, d = system.n_particles, system.space_dim
        half = n * d
        self.calls += 1
        f0 = system.derivative(t, y)
        self.evaluations += 1
        rows, cols, values = [], [], []
        for c in range(self.colours):
            members = [j for j in range(n) if self.colour[j] == c]
            for k in range(2 * d):
                columns = np.array([(j * d + k) if k < d else (half + j * d + k - d) for j in members])
                step = 1e-7 * np.maximum(1.0, np.abs(y[columns]))
                probe = y.copy()
                probe[columns] += step
                df = system.derivative(t, probe) - f0
                self.evaluations += 1
                for j, column, h in zip(members, columns, step):
                    for i in self.neighbours[j]:
                        for r in (*range(i * d, i * d + d), *range(half + i * d, half + i * d + d)):
                            rows.append(r)
                            cols.append(column)
                            values.append(df[r] / h)
        return scipy.sparse.csc_matrix((values, (rows, cols)), shape=(y.size, y.size))


def run_chain(method, rtol, atol, *, jacobian=None):
    system = build_text(CHAIN).system
    jac = jacobian(system) if jacobian else None
    solver = AdaptiveSolver(system, method, rtol=rtol, atol=atol, jacobian=jac)
    solver.t_bound = CHAIN_DURATION
    states = drive(solver, system.get_state(), np.linspace(0.0, CHAIN_DURATION, 11))
    return states[-1], solver, jac


@pytest.fixture(scope="module")
def chain_runs():
    runs = {
        "reference": run_chain("dop853", 1e-8, 1e-10),
        "radau": run_chain("radau", 1e-4, 1e-6, jacobian=ColouredFiniteDifferenceJacobian),
        "radau_pattern": run_chain("radau", 1e-4, 1e-6),
        "bdf": run_chain("bdf", 1e-4, 1e-6, jacobian=ColouredFiniteDifferenceJacobian),
    }
    return runs


def position_error(y, reference):
    half = y.size // 2
    return float(np.abs(y[:half] - reference[:half]).max())


def test_the_stiff_chain_state_has_the_expected_size_and_the_chain_sags():
    system = build_text(CHAIN).system
    assert system.dim == 4 * CHAIN_MASSES
    y, _, _ = run_chain("radau", 1e-3, 1e-5)
    assert y[1 : 2 * CHAIN_MASSES : 2].min() < -0.03  # fell under gravity (0.038 m at 0.5 s)


@pytest.mark.parametrize("run", ["radau", "radau_pattern", "bdf"])
def test_stiff_chain_radau_and_bdf_agree_with_a_tight_dop853_reference(chain_runs, run):
    reference = chain_runs["reference"][0]
    y, solver, _ = chain_runs[run]
    # measured: Radau 8.6e-8, BDF 1.0e-5 at rtol = 1e-4, atol = 1e-6
    bound = {"radau": 1e-6, "radau_pattern": 1e-6, "bdf": 1e-4}[run]
    assert position_error(y, reference) < bound
    assert solver.stats()["restarts"] == 1


def test_stiff_chain_radau_needs_far_fewer_evaluations_than_dop853_or_dense_finite_differences(chain_runs):
    y, radau, jac = chain_runs["radau"]
    stats = radau.stats()
    n_state = y.size
    # Dense finite differences cost one evaluation per state component for every Jacobian.
    dense_fd_count = stats["nfev"] + n_state * stats["njev"]
    ours = stats["nfev"] + jac.evaluations  # the test Jacobian's own evaluations included
    assert ours < dense_fd_count / 3
    pattern = chain_runs["radau_pattern"][1].stats()["nfev"]  # jac_sparsity: scipy's grouped FD
    assert pattern < dense_fd_count / 3
    dop853 = chain_runs["reference"][1]
    assert stats["nfev"] < dop853.stats()["nfev"] / 10
    assert radau.steps < dop853.steps / 5


@pytest.mark.parametrize("run", ["radau", "bdf"])
def test_the_jacobian_callable_is_used_and_scipy_never_differentiates_densely(chain_runs, run):
    y, solver, jac = chain_runs[run]
    stats = solver.stats()
    assert stats["njev"] > 0 and stats["nlu"] > 0
    assert jac.calls == stats["njev"]  # every Jacobian scipy used came from the callable
    # A dense finite-difference Jacobian would call fun once per state component (120 here):
    assert stats["nfev"] / stats["njev"] < y.size / 2


def test_without_a_jacobian_the_probed_pattern_makes_few_evaluations_per_jacobian(chain_runs):
    y, solver, _ = chain_runs["radau_pattern"]
    _, with_callable, _ = chain_runs["radau"]
    stats = solver.stats()
    n, d = CHAIN_MASSES, 2
    assert solver.probe_nfev == n + 1  # one base evaluation and one per particle, once
    pattern = solver.jacobian_pattern
    assert pattern.shape == (y.size, y.size)
    # [[0, I], [C⊗1, C⊗1]] with C tridiagonal in particles, except that the two nailed ends'
    # rows (zero acceleration) keep only their diagonal: 3n − 4 particle blocks of d×d.
    assert pattern[: y.size // 2].nnz == y.size // 2
    assert pattern.nnz == y.size // 2 + 2 * d * d * (3 * n - 4)
    # The same trajectory, step for step, as with the callable; the difference in evaluations is
    # scipy's grouped finite differences, a handful per Jacobian instead of 120.
    assert stats["steps"] == with_callable.stats()["steps"]
    per_jacobian = (stats["nfev"] - solver.probe_nfev - with_callable.stats()["nfev"]) / stats["njev"]
    # scipy groups this pattern's 120 columns into 15 (measured: 15.0 per Jacobian)
    assert 2 * d <= per_jacobian <= 16


def test_the_rejected_counts_of_radau_and_bdf_match_scipys_own_retries(monkeypatch):
    radau = pytest.importorskip("scipy.integrate._ivp.radau")
    bdf = pytest.importorskip("scipy.integrate._ivp.bdf")
    if not hasattr(radau, "solve_collocation_system") or not hasattr(bdf, "solve_bdf_system"):
        pytest.skip("scipy's private step functions moved")
    trials = []

    def spy_radau(fun, t, y, h, *args, **kwargs):
        trials.append((t, h))
        return original_radau(fun, t, y, h, *args, **kwargs)

    def spy_bdf(fun, t_new, *args, **kwargs):
        trials.append((None, t_new))
        return original_bdf(fun, t_new, *args, **kwargs)

    original_radau, original_bdf = radau.solve_collocation_system, bdf.solve_bdf_system
    monkeypatch.setattr(radau, "solve_collocation_system", spy_radau)
    monkeypatch.setattr(bdf, "solve_bdf_system", spy_bdf)
    for method in ("radau", "bdf"):
        trials.clear()
        _, solver, _ = run_chain(method, 1e-5, 1e-7)
        distinct = len(set(trials))  # Newton retries after a new Jacobian reuse (t, h)
        assert solver.rejected == distinct - solver.steps
        assert solver.rejected > 0
