"""PortableRK45 and PortableDOP853 against scipy's RK45 and DOP853, closed forms and the bounds.

Problems: a damped oscillator (ω = 2 rad/s, ζ = 0.075), a Kepler orbit (e = 0.5, period 2π s) and a
small random stable linear system.

How close to scipy's results "the same algorithm" can be: one step from the same state with the
same step size agrees to rounding (measured at most 1.7e-13 relative). Over a whole run the step
sizes come from error estimates that are partly rounding noise, and the step-size control carries
that noise into later steps, times and states; scipy's solvers differ from themselves by as much
between two BLAS kernels of one machine. The whole-run bounds are about ten times the largest
difference measured either way (RK45 at rtol = 1e-6: times 1.1e-11, states 7.6e-12 relative;
DOP853 at rtol = 1e-3: times 1.6e-10, states 4.7e-10).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate

from pbmsim.solvers.portable_rk import PortableDOP853, PortableRK45

PAIRS = [(PortableRK45, "RK45"), (PortableDOP853, "DOP853")]
PAIR_IDS = ["rk45", "dop853"]
OMEGA, ZETA = 2.0, 0.075
RNG = np.random.default_rng(7)
MATRIX = RNG.standard_normal((6, 6)) - 3.0 * np.eye(6)


def oscillator(t, y):
    return np.array([y[1], -OMEGA**2 * y[0] - 2 * ZETA * OMEGA * y[1]])


def oscillator_exact(t):
    """x(t) [m] from x = 1 m, v = 0 at t = 0."""
    wd = OMEGA * math.sqrt(1 - ZETA**2)
    return math.exp(-ZETA * OMEGA * t) * (math.cos(wd * t) + ZETA * OMEGA / wd * math.sin(wd * t))


def kepler(t, y):
    r3 = (y[0] ** 2 + y[1] ** 2) ** 1.5
    return np.array([y[2], y[3], -y[0] / r3, -y[1] / r3])


def linear(t, y):
    return MATRIX @ y


PROBLEMS = {
    "oscillator": (oscillator, np.array([1.0, 0.0]), 10.0),
    "kepler": (kepler, np.array([0.5, 0.0, 0.0, math.sqrt(3.0)]), 4 * math.pi),
    "linear": (linear, RNG.standard_normal(6), 5.0),
}
#: Per method: (rtol of the whole-run comparison, bound on times, bound on states), relative.
WHOLE_RUN = {"RK45": (1e-6, 1e-10, 1e-10), "DOP853": (1e-3, 2e-9, 5e-9)}


def relative(a, b) -> float:
    return float(np.abs(np.asarray(a) - b).max() / np.abs(b).max())


@pytest.mark.parametrize("problem", sorted(PROBLEMS))
@pytest.mark.parametrize(("portable", "name"), PAIRS, ids=PAIR_IDS)
def test_one_step_from_the_same_state_and_step_size_agrees_with_scipys_to_rounding(portable, name, problem):
    fun, y0, t_end = PROBLEMS[problem]
    reference = scipy.integrate.solve_ivp(fun, (0.0, t_end), y0, method=name, rtol=1e-6, atol=1e-9)
    for k in range(0, len(reference.t) - 1, 5):
        t0, y, h = reference.t[k], reference.y[:, k], reference.t[k + 1] - reference.t[k]
        ours = portable(fun, t0, y, t_end, rtol=1e-6, atol=1e-9, first_step=h)
        theirs = getattr(scipy.integrate, name)(fun, t0, y, t_end, rtol=1e-6, atol=1e-9, first_step=h)
        ours.step()
        theirs.step()
        assert (ours.t, ours.nfev, ours.status) == (theirs.t, theirs.nfev, theirs.status)
        assert relative(ours.y, theirs.y) < 1e-12
        times = np.linspace(ours.t_old, ours.t, 7)
        assert relative(ours.dense_output()(times), theirs.dense_output()(times)) < 1e-12
        assert ours.nfev == theirs.nfev  # DOP853's interpolant: 3 more evaluations each


@pytest.mark.parametrize("problem", sorted(PROBLEMS))
@pytest.mark.parametrize(("portable", "name"), PAIRS, ids=PAIR_IDS)
def test_a_whole_run_takes_scipys_steps_and_evaluations_and_agrees_with_its_times_and_states(
    portable, name, problem
):
    fun, y0, t_end = PROBLEMS[problem]
    rtol, time_bound, state_bound = WHOLE_RUN[name]
    options = {"rtol": rtol, "atol": rtol * 1e-3}
    ours = scipy.integrate.solve_ivp(fun, (0.0, t_end), y0, method=portable, **options)
    theirs = scipy.integrate.solve_ivp(fun, (0.0, t_end), y0, method=name, **options)
    assert ours.status == theirs.status == 0
    assert len(ours.t) == len(theirs.t) > 5
    assert (ours.nfev, ours.njev, ours.nlu) == (theirs.nfev, 0, 0)
    assert relative(ours.t, theirs.t) < time_bound
    assert relative(ours.y, theirs.y) < state_bound


@pytest.mark.parametrize("problem", sorted(PROBLEMS))
@pytest.mark.parametrize(("portable", "name"), PAIRS, ids=PAIR_IDS)
def test_the_dense_output_of_a_whole_run_agrees_with_scipys(portable, name, problem):
    fun, y0, t_end = PROBLEMS[problem]
    rtol, _, state_bound = WHOLE_RUN[name]
    options = {"rtol": rtol, "atol": rtol * 1e-3, "dense_output": True}
    ours = scipy.integrate.solve_ivp(fun, (0.0, t_end), y0, method=portable, **options)
    theirs = scipy.integrate.solve_ivp(fun, (0.0, t_end), y0, method=name, **options)
    assert ours.nfev == theirs.nfev  # the interpolants' evaluations counted alike
    times = np.linspace(0.0, t_end, 301)
    assert relative(ours.sol(times), theirs.sol(times)) < state_bound
    for tau in times[::50]:  # one time at a time: the same values as a vector of times
        np.testing.assert_array_equal(ours.sol(tau), ours.sol(times)[:, list(times).index(tau)])


@pytest.mark.parametrize("portable", [PortableRK45, PortableDOP853], ids=PAIR_IDS)
def test_the_oscillator_at_tight_tolerances_matches_its_closed_form_everywhere(portable):
    fun, y0, t_end = PROBLEMS["oscillator"]
    run = scipy.integrate.solve_ivp(fun, (0.0, t_end), y0, method=portable, rtol=1e-10, atol=1e-12,
                                    dense_output=True)
    times = np.linspace(0.0, t_end, 201)
    exact = np.array([oscillator_exact(t) for t in times])
    assert np.abs(run.sol(times)[0] - exact).max() < 10 * 1e-10  # measured 6.3e-11 (RK45), 1.1e-10 (DOP853)


def test_dop853_closes_two_kepler_orbits_at_tight_tolerances():
    fun, y0, t_end = PROBLEMS["kepler"]
    run = scipy.integrate.solve_ivp(fun, (0.0, t_end), y0, method=PortableDOP853, rtol=1e-12, atol=1e-14)
    assert run.t[-1] == t_end
    assert np.abs(run.y[:, -1] - y0).max() < 1e-10  # measured 4.0e-12


@pytest.mark.parametrize(("portable", "order", "h"), [(PortableRK45, 5, 0.05), (PortableDOP853, 8, 0.2)],
                         ids=PAIR_IDS)
def test_with_fixed_steps_halving_the_step_divides_the_error_by_two_to_the_order(portable, order, h):
    fun, y0, _ = PROBLEMS["oscillator"]
    errors = []
    for h in (h, h / 2):  # measured: 5.25 (RK45), 8.00 (DOP853)
        # Tolerances so loose that every step is accepted, and max_step holds the step at h.
        run = scipy.integrate.solve_ivp(fun, (0.0, 2.0), y0, method=portable, rtol=1e3, atol=1e3,
                                        first_step=h, max_step=h)
        assert np.allclose(np.diff(run.t)[: round(2.0 / h)], h, rtol=1e-9, atol=0)  # then maybe a sliver
        errors.append(abs(run.y[0, -1] - oscillator_exact(2.0)))
    assert order - 0.35 < math.log2(errors[0] / errors[1]) < order + 0.35


@pytest.mark.parametrize("portable", [PortableRK45, PortableDOP853], ids=PAIR_IDS)
def test_the_steps_honour_max_step_and_end_exactly_on_t_bound_without_evaluating_past_it(portable):
    fun, y0, _ = PROBLEMS["kepler"]
    times = []

    def recorded(t, y):
        times.append(t)
        return fun(t, y)

    run = scipy.integrate.solve_ivp(recorded, (0.0, 3.3), y0, method=portable, rtol=1e-4, atol=1e-7,
                                    max_step=0.07, dense_output=True)
    assert run.status == 0 and run.t[-1] == 3.3
    assert np.diff(run.t).max() <= 0.07 * (1 + 1e-14)  # t + 0.07 − t rounds
    assert max(times) <= 3.3


@pytest.mark.parametrize("portable", [PortableRK45, PortableDOP853], ids=PAIR_IDS)
def test_an_empty_state_and_a_one_element_state_integrate(portable):
    empty = scipy.integrate.solve_ivp(lambda t, y: y, (0.0, 1.0), np.zeros(0), method=portable)
    assert empty.status == 0 and empty.t[-1] == 1.0 and empty.y.shape == (0, 2)
    decay = scipy.integrate.solve_ivp(lambda t, y: -2.0 * y, (0.0, 1.0), [1.0], method=portable,
                                      rtol=1e-10, atol=1e-12, dense_output=True)
    assert decay.y[0, -1] == pytest.approx(math.exp(-2.0), rel=1e-9)
    assert decay.sol(0.5)[0] == pytest.approx(math.exp(-1.0), rel=1e-9)


@pytest.mark.parametrize(("portable", "name"), PAIRS, ids=PAIR_IDS)
def test_a_blow_up_fails_with_scipys_message_near_the_singularity(portable, name):
    def blow_up(t, y):  # y = 1/(1 − t)
        return y * y

    ours = scipy.integrate.solve_ivp(blow_up, (0.0, 2.0), [1.0], method=portable)
    theirs = scipy.integrate.solve_ivp(blow_up, (0.0, 2.0), [1.0], method=name)
    assert ours.status == theirs.status == -1
    assert ours.message == theirs.message == "Required step size is less than spacing between numbers."
    assert ours.t[-1] == pytest.approx(theirs.t[-1], rel=1e-9)
    assert abs(ours.t[-1] - 1.0) < 1e-4


def test_tolerances_and_arguments_are_checked_as_scipy_checks_them():
    fun, y0, _ = PROBLEMS["oscillator"]
    with pytest.warns(UserWarning, match="`rtol` is too small"):
        PortableRK45(fun, 0.0, y0, 1.0, rtol=1e-20)
    with pytest.warns(UserWarning, match="`jac`"):
        PortableDOP853(fun, 0.0, y0, 1.0, jac=None)
    with pytest.raises(ValueError, match="atol"):
        PortableRK45(fun, 0.0, y0, 1.0, atol=-1.0)
    with pytest.raises(ValueError, match="atol"):
        PortableRK45(fun, 0.0, y0, 1.0, atol=[1e-6, 1e-6, 1e-6])
    with pytest.raises(ValueError, match="max_step"):
        PortableDOP853(fun, 0.0, y0, 1.0, max_step=0.0)
