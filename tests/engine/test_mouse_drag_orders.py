"""A mouse spring's drag against its closed form: every fixed-step method keeps its order across
the path's keys and the drag's end (HARD_CASES: the notes' mouse spring, events)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import build_text
from pbmsim.run.loop import Recorder, RunSettings, run

MASS, KS, KD = 1.0, 25.0, 4.0
ORDERS = {"euler": 1, "midpoint": 2, "rk4": 4, "symplectic_euler": 1, "verlet": 2, "implicit_euler": 1}


def drag_scene(keys: list[tuple[float, tuple[float, float]]]) -> str:
    """One particle at rest at the first key, dragged from the first key time until the last."""
    path = "\n".join(f"      - {{t: {t!r}, x: [{x!r}, {y!r}]}}" for t, (x, y) in keys)
    (x0, y0) = keys[0][1]
    return f"""
particles:
  - {{name: p, x: [{x0!r}, {y0!r}], mass: {MASS}}}
events:
  - kind: drag
    from: {keys[0][0]!r}
    until: {keys[-1][0]!r}
    particle: p
    ks: {KS}
    kd: {KD}
    path:
{path}
"""


def exact(keys, t_end: float) -> np.ndarray:
    """The state [x, v] at ``t_end`` after the drag. Between keys the lag e = x − p(t) is a free
    damped oscillation (m e'' + kd e' + ks e = 0); at a key e' jumps by −Δṗ; after the last key
    the spring is gone and the particle flies on at constant velocity."""
    gamma = KD / (2 * MASS)
    wd = math.sqrt(KS / MASS - gamma**2)
    times = np.array([t for t, _ in keys])
    points = np.array([x for _, x in keys], float)
    rates = np.diff(points, axis=0) / np.diff(times)[:, None]
    e, de = np.zeros(2), -rates[0]  # at rest on the target: e' = v − ṗ
    for k, tau in enumerate(np.diff(times)):
        b = (de + gamma * e) / wd
        decay, c, s = math.exp(-gamma * tau), math.cos(wd * tau), math.sin(wd * tau)
        e, de = decay * (e * c + b * s), decay * (de * c - (wd * e + gamma * b) * s)
        if k + 1 < len(rates):
            de = de - (rates[k + 1] - rates[k])
    v = de + rates[-1]
    return np.concatenate([points[-1] + e + v * (t_end - times[-1]), v])


def final_state(keys, method: str, dt: float, t_end: float) -> np.ndarray:
    built = build_text(drag_scene(keys), duration=t_end, method=method, dt=dt, interval=0.25)
    recorder = Recorder()
    run(built, RunSettings.from_scene(built), sinks=[recorder])
    assert recorder.times[-1] == t_end
    return recorder.states[-1]


def observed_orders(keys, method: str, t_end: float = 1.5) -> list[float]:
    reference = exact(keys, t_end)
    errors = [np.abs(final_state(keys, method, dt, t_end) - reference).max() for dt in (0.01, 0.005, 0.0025)]
    return [math.log2(a / b) for a, b in zip(errors, errors[1:])]


@pytest.mark.parametrize("method", ORDERS)
def test_a_drag_ending_on_its_last_key_keeps_every_method_s_order(method):
    # until = the last key's time: the last step's end still sees the target move.
    keys = [(0.0, (0.0, 0.0)), (1.0, (1.0, 0.0))]
    assert observed_orders(keys, method) == pytest.approx([ORDERS[method]] * 2, abs=0.15)


@pytest.mark.parametrize("method", ORDERS)
def test_a_drag_through_keys_on_a_frame_and_between_steps_keeps_every_method_s_order(method):
    # 0.5 is a frame time, 0.737 falls between steps: the run lands on both.
    keys = [(0.1, (0.0, 0.0)), (0.5, (1.0, 0.0)), (0.737, (1.0, 0.6)), (1.2, (0.2, 0.9))]
    assert observed_orders(keys, method) == pytest.approx([ORDERS[method]] * 2, abs=0.15)


def test_the_closed_form_matches_a_fine_rk4_run():
    keys = [(0.1, (0.0, 0.0)), (0.5, (1.0, 0.0)), (0.737, (1.0, 0.6)), (1.2, (0.2, 0.9))]
    np.testing.assert_allclose(final_state(keys, "rk4", 1e-3, 1.5), exact(keys, 1.5), rtol=0, atol=1e-10)


def test_a_drag_s_keys_add_no_records_to_the_event_log():
    keys = [(0.1, (0.0, 0.0)), (0.5, (1.0, 0.0)), (0.737, (1.0, 0.6)), (1.2, (0.2, 0.9))]
    built = build_text(drag_scene(keys), duration=1.5, dt=0.01, interval=0.25)
    recorder = Recorder()
    run(built, RunSettings.from_scene(built), sinks=[recorder])
    assert [(e["t"], e["kind"]) for e in recorder.events] == [(0.1, "drag_start"), (1.2, "drag_end")]
