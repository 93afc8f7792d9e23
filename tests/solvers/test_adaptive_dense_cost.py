"""An adaptive run without walls builds an interpolant only where a frame lands inside an internal
step: DOP853 (whose interpolant costs 3 evaluations) then evaluates the forces about as often as a
plain solve_ivp over the same span, and its states are the same bits as with every interpolant.
Frames that land inside one internal step are interpolated in one call, with the same bits."""

from __future__ import annotations

import numpy as np
import scipy.integrate

import pbmsim
from pbmsim.model.build import build
from pbmsim.solvers import make_solver
from pbmsim.engine.time_grid import frame_times
from pbmsim.solvers.portable_rk import PortableDOP853

from helpers import adaptive_text, build_text, drive, oscillator_body


def test_dop853_with_two_frames_costs_what_solve_ivp_costs_over_the_span():
    text = adaptive_text(oscillator_body(0.5), "dop853", rtol=1e-10, atol=1e-12, duration=2.0, interval=2.0)
    result = pbmsim.simulate(pbmsim.loads(text))
    system = build(pbmsim.loads(text)).system
    alone = scipy.integrate.solve_ivp(system.derivative, (0.0, 2.0), system.get_state(), method=PortableDOP853,
                                      rtol=1e-10, atol=1e-12)
    assert result.run.steps > 20  # many internal steps, none holding a frame
    assert result.run.nfev <= alone.nfev + 3  # at most one interpolant, not one per step
    np.testing.assert_array_equal(result.x[-1].ravel(), alone.y[:, -1][:4])


def test_frames_interpolated_together_are_the_bits_of_frames_interpolated_one_at_a_time():
    system = build_text(oscillator_body(0.5)).system
    times = frame_times(2.0, 0.003)  # several frames inside most internal steps, one at the end
    runs = []
    for landings in (None, times[:-1] + (times[1:] - times[:-1])):
        for method in ("rk45", "dop853"):
            solver = make_solver(method, system, rtol=1e-8, atol=1e-10, t_bound=2.0, keep_dense=False)
            solver.landings = landings
            runs.append((drive(solver, system.get_state(), times), solver.stats()))
    for alone, together in zip(runs[:2], runs[2:]):
        assert together[0].tobytes() == alone[0].tobytes()
        assert together[1] == alone[1]
