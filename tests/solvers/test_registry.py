"""Every registered solver runs scenes through the same run loop, with walls and events too."""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import BOUNCING_BALL, adaptive_text, run_recorded, scene_text, simulate_text
import pbmsim
from pbmsim.errors import SceneError
from pbmsim.solvers import ADAPTIVE, FIXED_STEP, SOLVERS

OSCILLATOR = """
particles:
  - {name: nail, x: [0, 0], fixed: true}
  - {name: bob, x: [1.5, 0], mass: 1}
forces:
  - {type: spring, a: bob, b: nail, ks: 100, kd: 2, rest: 1.0}
"""


def test_the_registry_lists_fixed_step_and_adaptive_methods_and_builds_each_lazily():
    assert list(SOLVERS) == list(FIXED_STEP + ADAPTIVE)
    for name in SOLVERS:
        assert SOLVERS[name].__name__


@pytest.mark.parametrize("method", ADAPTIVE)
def test_adaptive_methods_from_a_scene_match_the_damped_oscillator(method):
    scene = pbmsim.loads(adaptive_text(OSCILLATOR, method, duration=1.0, interval=0.1))
    result = pbmsim.simulate(scene)
    x = result.particle("bob")[0][:, 0]
    for t, expected in ((0.1, 1.284485945), (0.5, 1.049275334), (1.0, 0.831574160)):
        k = int(round(t / 0.1))
        assert result.times[k] == pytest.approx(t, abs=1e-15)
        assert x[k] == pytest.approx(expected, abs=1e-6 if method == "bdf" else 1e-8)
    assert result.diagnostics[-1]["nfev"] == result.run.nfev > 0


def test_implicit_euler_from_a_scene_is_stable_far_past_the_explicit_limit():
    body = OSCILLATOR.replace("ks: 100, kd: 2", "ks: 10000, kd: 0")
    result = simulate_text(body, method="implicit_euler", dt=0.1, duration=20.0, interval=1.0)
    x = result.particle("bob")[0][:, 0]
    assert np.all(np.abs(x - 1.0) <= 0.5 + 1e-12)  # never grows
    assert abs(x[-1] - 1.0) < 1e-6  # and decays (artificial damping 1/(1+(hω)²) per step)
    assert result.diagnostics[-1]["linear_solves"] == 200


@pytest.mark.parametrize("method", ["rk45", "dop853", "radau"])
def test_adaptive_methods_locate_bounces_on_their_own_interpolant(method):
    recorder = run_recorded(adaptive_text(BOUNCING_BALL, method, duration=2.0, interval=0.05))
    t0, kr = math.sqrt(2 / 9.81), 0.8
    hits = [e["t"] for e in recorder.events if e["kind"] == "collision"][:3]
    expected = [t0 * (1 + 2 * kr * (1 - kr**n) / (1 - kr)) for n in range(3)]
    np.testing.assert_allclose(hits, expected, atol=1e-7)


def test_an_adaptive_method_lands_exactly_on_event_times():
    body = """
particles:
  - {name: ball, x: [0, 2], fixed: true}
forces:
  - {type: gravity}
events:
  - {kind: release, at: 0.37, particle: ball}
"""
    result = pbmsim.simulate(pbmsim.loads(adaptive_text(body, "dop853", duration=1.0, interval=0.1)))
    s = np.clip(result.times - 0.37, 0, None)
    np.testing.assert_allclose(result.particle("ball")[0][:, 1], 2 - 0.5 * 9.81 * s**2, atol=1e-9)


def test_a_fixed_step_method_without_dt_and_an_adaptive_one_with_dt_are_refused():
    text = scene_text(OSCILLATOR, method="rk4").replace(", dt: 0.01", "")
    with pytest.raises(SceneError, match="'rk4' is a fixed-step method and needs 'dt'"):
        build_text_from(text)
    text = scene_text(OSCILLATOR, method="radau")
    with pytest.raises(SceneError, match="'radau' is adaptive and takes rtol and atol, not dt"):
        build_text_from(text)


def build_text_from(text: str):
    from pbmsim.model.build import build

    return build(pbmsim.loads(text))
