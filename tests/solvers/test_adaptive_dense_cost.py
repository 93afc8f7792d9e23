"""An adaptive run without walls builds an interpolant only where a frame lands inside an internal
step: DOP853 (whose interpolant costs 3 evaluations) then evaluates the forces about as often as a
plain solve_ivp over the same span, and its states are the same bits as with every interpolant."""

from __future__ import annotations

import numpy as np
import scipy.integrate

import pbmsim
from pbmsim.model.build import build
from pbmsim.solvers.portable_rk import PortableDOP853

from helpers import adaptive_text, oscillator_body


def test_dop853_with_two_frames_costs_what_solve_ivp_costs_over_the_span():
    text = adaptive_text(oscillator_body(0.5), "dop853", rtol=1e-10, atol=1e-12, duration=2.0, interval=2.0)
    result = pbmsim.simulate(pbmsim.loads(text))
    system = build(pbmsim.loads(text)).system
    alone = scipy.integrate.solve_ivp(system.derivative, (0.0, 2.0), system.get_state(), method=PortableDOP853,
                                      rtol=1e-10, atol=1e-12)
    assert result.run.steps > 20  # many internal steps, none holding a frame
    assert result.run.nfev <= alone.nfev + 3  # at most one interpolant, not one per step
    np.testing.assert_array_equal(result.x[-1].ravel(), alone.y[:, -1][:4])
