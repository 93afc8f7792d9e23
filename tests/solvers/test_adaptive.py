"""The adaptive solvers (scipy RK45, DOP853, Radau, BDF) stepped to exact frame times.

Systems come from inline YAML; the solvers are driven by a small loop like the run loop's
(h = the time to the next frame). References: HARD_CASES S2 (damped oscillator), S13 (Kepler),
§2.4 (stiff hanging chain, scaled down to 30 masses and 0.5 s).
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
import scipy.integrate
import scipy.sparse

from helpers import build_text, drive, oscillator_body
from pbmsim.errors import SimulationFailure
from pbmsim.engine.time_grid import frame_times
from pbmsim.solvers.adaptive import ADAPTIVE_SOLVERS, AdaptiveSolver
from pbmsim.solvers.portable_rk import PortableDOP853, PortableRK45

METHODS = ["rk45", "dop853", "radau", "bdf"]
#: The OdeSolver each method runs, for solve_ivp (rk45 and dop853: the portable ports of scipy's).
ODE_METHOD = {"rk45": PortableRK45, "dop853": PortableDOP853, "radau": "Radau", "bdf": "BDF"}


def oscillator_exact(t, kd):
    w, zeta, amplitude = 10.0, kd / 20.0, 0.5
    if zeta < 1:
        wd = w * math.sqrt(1 - zeta**2)
        return 1 + np.exp(-zeta * w * t) * (amplitude * np.cos(wd * t) + zeta * w * amplitude / wd * np.sin(wd * t))
    if zeta == 1:
        return 1 + (amplitude + w * amplitude * t) * np.exp(-w * t)
    s1, s2 = -zeta * w + w * math.sqrt(zeta**2 - 1), -zeta * w - w * math.sqrt(zeta**2 - 1)
    c1 = -s2 * amplitude / (s1 - s2)
    return 1 + c1 * np.exp(s1 * t) + (amplitude - c1) * np.exp(s2 * t)


TABLE = {
    0: (1.270151153, 1.141831093, 0.580464235),
    2: (1.284485945, 1.049275334, 0.831574160),
    20: (1.367879441, 1.020213841, 1.000249700),
    50: (1.424108069, 1.184119565, 1.064846607),
}
#: Global error allowed, in units of rtol. BDF's local error control lets its global error grow
#: further over 1.6 undamped periods: measured 25·rtol (undamped), 6·rtol (underdamped) at
#: rtol = 1e-6 against RK45 2.9, DOP853 4.9 and Radau 0.03.
ERROR_IN_RTOL = {"rk45": 10, "dop853": 10, "radau": 10, "bdf": 50}


@pytest.mark.parametrize("kd", sorted(TABLE), ids=["undamped", "underdamped", "critical", "overdamped"])
@pytest.mark.parametrize("method", METHODS)
def test_every_method_matches_the_damped_oscillator_table_at_01_05_and_1_s(method, kd):
    system = build_text(oscillator_body(kd)).system
    rtol = 1e-6
    solver = AdaptiveSolver(system, method, rtol=rtol, atol=1e-9)
    solver.t_bound = 1.0
    states = drive(solver, system.get_state(), [0.0, 0.1, 0.5, 1.0])
    x = states[1:, 2]  # the bob's x
    np.testing.assert_allclose(x, TABLE[kd], rtol=0, atol=ERROR_IN_RTOL[method] * rtol)
    assert solver.stats()["restarts"] == 1


@pytest.mark.parametrize("method", METHODS)
def test_steps_land_exactly_on_frame_times_that_are_not_internal_step_ends(method):
    system = build_text(oscillator_body(2)).system
    solver = AdaptiveSolver(system, method, rtol=1e-10, atol=1e-12)
    solver.t_bound = 1.0
    times = frame_times(1.0, 0.0137)  # 73 frames at irregular multiples, then 1.0
    t, y = 0.0, system.get_state()
    internal = set()
    for target in times[1:]:
        target = float(target)
        y = solver.step(t, y, target - t)
        assert solver.t == target  # the returned state is at exactly the requested time
        bounds = solver.last_internal_times
        assert bounds[0] <= t and bounds[-1] >= target
        internal.update(bounds.tolist())
        assert y[2] == pytest.approx(oscillator_exact(target, 2), abs=1e-8)
        t = target
    interpolated = [float(s) for s in times[1:-1] if float(s) not in internal]
    assert len(interpolated) >= len(times) - 4  # almost every frame came from an interpolant
    assert t == 1.0 and solver.last_internal_times[-1] == 1.0  # the last step ended on t_bound


def test_frames_closer_than_one_internal_step_reuse_it_without_new_evaluations():
    system = build_text(oscillator_body(20)).system  # critically damped: long smooth steps
    solver = AdaptiveSolver(system, "dop853", rtol=1e-4, atol=1e-6)
    solver.t_bound = 1.0
    times = np.linspace(0.0, 1.0, 401)
    states = drive(solver, system.get_state(), times)
    assert solver.steps < 40 < len(times)  # many frames per internal step
    np.testing.assert_allclose(states[:, 2], oscillator_exact(times, 20), atol=5e-5)  # 1.1e-5
    assert solver.stats()["restarts"] == 1


# --- continuing and restarting ------------------------------------------------------------------


@pytest.mark.parametrize("method", METHODS)
def test_a_continued_100_frame_run_restarts_once_and_equals_solve_ivp_with_t_eval(method):
    system = build_text(oscillator_body(2)).system
    rtol, atol = 1e-6, 1e-9
    solver = AdaptiveSolver(system, method, rtol=rtol, atol=atol)
    solver.t_bound = 1.0
    times = frame_times(1.0, 0.01)
    assert len(times) == 101
    states = drive(solver, system.get_state(), times)
    assert solver.stats()["restarts"] == 1
    assert solver.stats()["calls"] == 100
    options = {}
    if method in ("radau", "bdf"):
        options["jac_sparsity"] = solver.jacobian_pattern  # the same finite differences as ours
    reference = scipy.integrate.solve_ivp(
        system.derivative, (0.0, 1.0), system.get_state(), method=ODE_METHOD[method],
        t_eval=times, rtol=rtol, atol=atol, **options,
    )
    # The same internal steps and interpolants. Not bitwise: scipy's Radau and BDF interpolants
    # are matrix products, which round differently on a vector of times (solve_ivp) than at one
    # time (we), and at a frame that ends an internal step solve_ivp interpolates where we return
    # the step's own state — measured at most 4.4e-16, i.e. a couple of ulps.
    np.testing.assert_allclose(states, reference.y.T, rtol=0, atol=4e-15)


def test_a_new_state_array_with_the_same_values_restarts():
    system = build_text(oscillator_body(2)).system
    solver = AdaptiveSolver(system, "rk45")
    y = solver.step(0.0, system.get_state(), 0.1)
    y = solver.step(0.1, y, 0.1)
    assert solver.stats()["restarts"] == 1
    y = solver.step(0.2, y.copy(), 0.1)
    assert solver.stats()["restarts"] == 2
    y = solver.step(0.3, y, 0.1)
    assert solver.stats()["restarts"] == 2


def test_a_state_changed_in_place_or_a_different_time_or_reset_restarts():
    system = build_text(oscillator_body(2)).system
    solver = AdaptiveSolver(system, "dop853")
    y = solver.step(0.0, system.get_state(), 0.1)
    y[2] += 1e-3  # the same array object, changed (as a collision response does)
    y = solver.step(0.1, y, 0.1)
    assert solver.stats()["restarts"] == 2
    y = solver.step(0.25, y, 0.1)  # not where the last call ended
    assert solver.stats()["restarts"] == 3
    solver.reset()
    y = solver.step(0.35, y, 0.1)
    assert solver.stats()["restarts"] == 4
    y = solver.step(0.45, y, 0.1)
    assert solver.stats()["restarts"] == 4


def test_a_restart_matches_a_fresh_solver_started_at_the_same_state():
    system = build_text(oscillator_body(2)).system
    first = AdaptiveSolver(system, "rk45")
    y = first.step(0.0, system.get_state(), 0.3)
    start = y.copy()
    continued = first.step(0.3, y.copy(), 0.2)  # a new array: restart
    fresh = AdaptiveSolver(system, "rk45").step(0.3, start, 0.2)
    np.testing.assert_array_equal(continued, fresh)


def test_an_end_within_an_ulp_of_the_last_counts_as_the_same_time():
    system = build_text(oscillator_body(2)).system
    solver = AdaptiveSolver(system, "rk45")
    t1 = 0.1 + 0.2  # 0.30000000000000004
    y = solver.step(0.0, system.get_state(), t1)
    y = solver.step(0.3, y, 0.1)  # the run loop's frame time, an ulp below
    assert solver.stats()["restarts"] == 1


def test_the_step_ends_exactly_on_t_bound_and_refuses_to_go_past_it():
    system = build_text(oscillator_body(2)).system
    solver = AdaptiveSolver(system, "rk45")
    solver.t_bound = 0.7
    y = solver.step(0.0, system.get_state(), 0.35)
    y = solver.step(0.35, y, 0.35)
    assert solver.t == 0.7
    # The integrator's own end state, not an interpolant's: the bits of solve_ivp's last state.
    alone = scipy.integrate.solve_ivp(system.derivative, (0.0, 0.7), system.get_state(), method=ODE_METHOD["rk45"],
                                      rtol=solver.rtol, atol=solver.atol)
    np.testing.assert_array_equal(y, alone.y[:, -1])
    with pytest.raises(ValueError, match="t_bound"):
        solver.step(0.7, y, 0.1)


def test_dense_evaluates_the_interpolants_across_the_whole_last_call():
    system = build_text(oscillator_body(2)).system
    solver = AdaptiveSolver(system, "rk45", rtol=1e-10, atol=1e-12)
    y = solver.step(0.0, system.get_state(), 0.2)
    y = solver.step(0.2, y, 0.3)  # starts inside the internal step carried over
    bounds = solver.last_internal_times
    assert len(bounds) > 3 and bounds[0] <= 0.2 < bounds[1] and bounds[-1] >= 0.5
    for tau in np.linspace(0.2, 0.5, 31):
        assert solver.dense(tau)[2] == pytest.approx(oscillator_exact(tau, 2), abs=1e-8)
    np.testing.assert_array_equal(solver.dense(0.5), y)
    with pytest.raises(ValueError):
        solver.dense(0.1)
    with pytest.raises(ValueError):
        solver.dense(0.6)


# --- S13: Kepler orbit --------------------------------------------------------------------------

KEPLER = """
particles:
  - {name: planet, x: [0.5, 0], v: [0, 1.7320508075688772], mass: 1}
forces:
  - {type: field, kind: radial, center: [0, 0], strength: -1.0, falloff: 2, mass_scaled: true}
"""


def kepler_position(t, e=0.5, a=1.0):
    """Start at pericentre; Kepler's equation M = E − e sin E solved by Newton's method."""
    mean = t  # n = 1 (k = a = 1)
    big_e = mean + e
    for _ in range(50):
        big_e -= (big_e - e * math.sin(big_e) - mean) / (1 - e * math.cos(big_e))
    return np.array([a * (math.cos(big_e) - e), a * math.sqrt(1 - e * e) * math.sin(big_e)])


def test_kepler_orbit_e05_with_dop853_at_rtol_1e10_matches_keplers_equation():
    system = build_text(KEPLER).system
    solver = AdaptiveSolver(system, "dop853", rtol=1e-10, atol=1e-12)
    solver.t_bound = 1.0
    states = drive(solver, system.get_state(), [0.0, 0.5, 1.0])
    np.testing.assert_allclose(kepler_position(1.0), [-0.427967246, 0.863775701], atol=5e-10)
    np.testing.assert_allclose(states[-1, :2], [-0.427967246, 0.863775701], atol=1e-9)
    np.testing.assert_allclose(states[-1, :2], kepler_position(1.0), atol=1e-9)  # measured 4e-10
    np.testing.assert_allclose(states[1, :2], kepler_position(0.5), atol=1e-9)


# --- §2.4: the stiff hanging chain --------------------------------------------------------------

def test_the_rk_evaluation_count_is_exactly_stages_times_attempts():
    system = build_text(oscillator_body(2)).system
    for method, stages in (("rk45", 6), ("dop853", 12)):
        solver = AdaptiveSolver(system, method, rtol=1e-9, atol=1e-12, keep_dense=False)
        solver.t_bound = 1.0
        drive(solver, system.get_state(), [0.0, 0.5, 1.0])
        dense_extra = 3 if method == "dop853" else 0  # DOP853's interpolant: 3 more stages
        interpolated = 1  # only the step that passes 0.5 needed an interpolant; 1.0 is t_bound
        expected = 2 + stages * (solver.steps + solver.rejected) + dense_extra * interpolated
        assert solver.nfev == expected
        assert solver.rejected > 0  # the initial step guess is rejected on this problem
        # keep_dense=False: the last call ended on t_bound, so only its end state is kept.
        assert solver.dense(1.0)[2] == pytest.approx(oscillator_exact(1.0, 2), abs=1e-7)
        with pytest.raises(ValueError):
            solver.dense(0.75)


# --- errors, registry, start-up -----------------------------------------------------------------


BLOW_UP = """
particles:
  - {name: p, x: [0, 0], mass: 1}
forces:
  - type: field
    kind: expression
    fx: "1 / (1 - t)**2"
"""


def test_a_scipy_failure_raises_simulation_failure_with_the_message_and_time():
    system = build_text(BLOW_UP).system  # v = 1/(1 − t) − 1 blows up at t = 1
    solver = AdaptiveSolver(system, "rk45")
    solver.t_bound = 2.0
    with pytest.raises(SimulationFailure) as caught:
        solver.step(0.0, system.get_state(), 2.0)
    failure = caught.value
    assert "Required step size is less than spacing between numbers" in failure.reason
    assert "rk45" in failure.reason
    assert failure.time == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("name", METHODS)
def test_the_registry_makes_each_method_by_name_with_tolerances(name):
    system = build_text(oscillator_body(2)).system
    cls = ADAPTIVE_SOLVERS[name]
    solver = cls(system, rtol=1e-5, atol=1e-8)
    assert cls.name == name == solver.name and cls.adaptive is True
    assert (solver.rtol, solver.atol) == (1e-5, 1e-8)
    assert set(solver.stats()) >= {"steps", "nfev", "njev", "nlu", "rejected", "restarts"}
    y = solver.step(0.0, system.get_state(), 0.1)
    assert y[2] == pytest.approx(TABLE[2][0], abs=1e-3)


def test_importing_the_adaptive_module_does_not_import_scipy_integrate():
    code = "import sys, pbmsim.solvers.adaptive; print('scipy.integrate' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# -- the step guard ------------------------------------------------------------------------------

#: A spring too stiff or too damped for an explicit method (KEY: ks or kd on 1 kg).
STIFF = """
particles:
  - {name: a, x: [0, 0], fixed: true}
  - {name: b, x: [1, 0.1]}
forces:
  - {type: gravity}
  - {type: spring, a: a, b: b, KEY}
"""


def stiff_run(key: str, method: str = "rk45", **limits):
    """Run STIFF with ``key`` (e.g. "kd: 1e12"); return the SimulationFailure it must end in."""
    import time

    import pbmsim
    from helpers import adaptive_text
    from pbmsim.limits import DEFAULT_LIMITS

    text = adaptive_text(STIFF.replace("KEY", key), method, rtol=1e-6, atol=1e-9, interval=0.1)
    scene = pbmsim.loads(text, limits=DEFAULT_LIMITS.replace(**limits))
    started = time.perf_counter()
    with pytest.raises(SimulationFailure) as caught:
        pbmsim.simulate(scene)
    assert time.perf_counter() - started < 60  # a bound on a hang, not a speed assertion
    return caught.value


def test_a_hopelessly_stiff_scene_stops_at_once_naming_the_step_size_and_what_to_try():
    failure = stiff_run("kd: 1e12")  # rk45 would need about 3e10 steps of 3e-12 s to reach the first frame
    assert failure.details["steps"] <= 2 * 100  # stopped by the prediction, long before the limit
    assert failure.reason.startswith("the adaptive solver rk45 is taking steps of 3.38e-12 s on average at t = ")
    assert "the scene is too stiff for rk45: try radau, bdf or implicit_euler" in failure.reason
    assert failure.reason.endswith("raise it with --limit adaptive_steps=N or PBMSIM_MAX_ADAPTIVE_STEPS=N")
    assert failure.result.status == "failed" and failure.result.reason == failure.reason


def test_a_merely_slow_stiff_run_stops_at_its_limit_of_steps_per_frame():
    failure = stiff_run("ks: 1e8", adaptive_steps=100)  # rk45 needs about 400 steps per frame
    assert "took more than 100 steps to get from one frame to the next" in failure.reason
    assert 100 < failure.details["steps"] <= 110  # one step may bring rejected attempts with it


def test_the_step_limit_is_the_one_in_force_when_the_solver_is_made():
    from pbmsim.limits import DEFAULT_LIMITS, current, using

    system = build_text(oscillator_body(2)).system
    assert AdaptiveSolver(system, "rk45").max_steps == current().adaptive_steps
    with using(DEFAULT_LIMITS.replace(adaptive_steps=7)):
        assert AdaptiveSolver(system, "bdf").max_steps == 7
    assert AdaptiveSolver(system, "rk45", max_steps=9).max_steps == 9


@pytest.mark.parametrize("raised", [ValueError("Singular matrix"), RuntimeError("Factor is exactly singular")],
                         ids=["lapack", "superlu"])
def test_a_singular_newton_matrix_fails_the_run_with_its_time_and_other_errors_are_not_hidden(monkeypatch, raised):
    def failing(self):
        raise raised

    monkeypatch.setattr(scipy.integrate.Radau, "step", failing)
    system = build_text(oscillator_body(2)).system
    with pytest.raises(SimulationFailure, match="the Newton matrix is singular"):
        AdaptiveSolver(system, "radau").step(0.0, system.get_state(), 0.1)
    monkeypatch.setattr(scipy.integrate.Radau, "step", lambda self: (_ for _ in ()).throw(ValueError("a bug")))
    with pytest.raises(ValueError, match="a bug"):
        AdaptiveSolver(system, "radau").step(0.0, system.get_state(), 0.1)
