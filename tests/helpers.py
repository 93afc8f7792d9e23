"""Helpers for tests: scenes written as YAML text inside the test itself, and a stand-in system
for solver tests."""

from __future__ import annotations

import textwrap

import numpy as np

import pbmsim
from pbmsim.model.build import build

FIXED_STEP_SOLVERS = ["euler", "midpoint", "rk4", "symplectic_euler", "verlet"]


def grid_spring_ends(nx: int, ny: int, *, both_shears: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """End indices (a, b) of an nx×ny grid's structural and shear springs, particle i + nx·j at
    column i of row j, sorted by first end (as ``Springs`` holds them)."""
    grid = np.arange(nx * ny).reshape(ny, nx)
    pairs = [(grid[:, :-1], grid[:, 1:]), (grid[:-1, :], grid[1:, :]), (grid[:-1, :-1], grid[1:, 1:])]
    if both_shears:
        pairs.append((grid[:-1, 1:], grid[1:, :-1]))
    a = np.concatenate([first.ravel() for first, _ in pairs])
    b = np.concatenate([second.ravel() for _, second in pairs])
    order = np.argsort(a, kind="stable")
    return a[order], b[order]


def scene_text(body: str, *, dim: int = 2, duration: float = 1.0, method: str = "rk4",
               dt: float = 0.01, interval: float = 0.125, name: str = "test") -> str:
    """A complete scene around ``body`` (particles, forces …)."""
    head = (
        f"version: 1\nname: {name}\ndim: {dim}\nduration: {duration!r}\n"
        f"solver: {{method: {method}, dt: {dt!r}}}\noutput: {{interval: {interval!r}}}\n"
    )
    return head + textwrap.dedent(body)


def hanging_cloth(n: int, **head) -> str:
    """A scene of an n×n 3-D cloth (structural and shear springs, 10 g masses, ks = 200 N/m) nailed
    at two corners under gravity, on symplectic Euler; ``head`` as for ``scene_text``."""
    return scene_text(f"""
        defaults: {{mass: 0.01, spring: {{ks: 200, kd: 0.02}}}}
        generators:
          - {{type: grid, name: cloth, nx: {n}, ny: {n}, origin: [0, 0, 0], along_i: [1, 0, 0], along_j: [0, 0, 1],
             structural: true, shear: true, pin: ["cloth[0,0]", "cloth[-1,0]"]}}
        forces:
          - {{type: gravity}}
        """, **{"dim": 3, "method": "symplectic_euler", "dt": 0.0005, **head})


def simulate_text(body: str, *, solver: str | None = None, dt: float | None = None, **head):
    return pbmsim.simulate(build(pbmsim.loads(scene_text(body, **head))), solver=solver, dt=dt)


def build_text(body: str, **head):
    return build(pbmsim.loads(scene_text(body, **head)))


#: HARD_CASES S4: a ball dropped from 1 m onto a floor with restitution 0.8.
BOUNCING_BALL = """
particles:
  - {name: ball, x: [0, 1]}
forces:
  - {type: gravity}
walls:
  - {name: floor, point: [0, 0], normal: [0, 1], restitution: 0.8}
"""


def adaptive_text(body: str, method: str, *, rtol: float = 1e-10, atol: float = 1e-12, **head) -> str:
    """A complete scene for an adaptive method (tolerances instead of dt)."""
    text = scene_text(body, method=method, **head)
    return text.replace(f"solver: {{method: {method}, dt: {head.get('dt', 0.01)!r}}}",
                        f"solver: {{method: {method}, rtol: {rtol!r}, atol: {atol!r}}}")


def logged(text: str, path):
    """Simulate a complete scene text into the log ``path`` (as pbmsim run writes it); the path."""
    pbmsim.simulate(pbmsim.loads(text), log=path)
    return path


def run_recorded(text: str):
    """Run a complete scene text; return the Recorder (frames, diagnostics, events)."""
    from pbmsim.run.loop import Recorder, RunSettings, run

    built = build(pbmsim.loads(text))
    recorder = Recorder()
    run(built, RunSettings.from_scene(built), sinks=[recorder])
    return recorder


#: A complete small scene for command-line tests: a bob swinging on a spring from a nail.
SWING = """\
version: 1
name: swing
dim: 2
duration: 1.0
solver: {method: verlet, dt: 0.001}
output: {interval: 0.1}
particles:
  - {name: nail, x: [0, 0], fixed: true}
  - {name: bob, x: [1, 0]}
forces:
  - {type: gravity}
  - {type: spring, a: nail, b: bob, ks: 1000, kd: 0.1}
"""


#: HARD_CASES S2: a bob on a damped spring (ks = 100, rest 1) to a nail, released at 1.5 m.
def oscillator_body(kd: float) -> str:
    return f"""
particles:
  - {{name: nail, x: [0, 0], fixed: true}}
  - {{name: bob, x: [1.5, 0], mass: 1}}
forces:
  - {{type: spring, a: bob, b: nail, ks: 100, kd: {kd}, rest: 1.0}}
"""


def nudge_gravity(monkeypatch) -> None:
    """Make every gravity built from now on one ulp stronger: a change of code that a replay,
    diff or golden check must notice, whichever backend or code path adds gravity in."""
    import numpy as np

    from pbmsim.engine.forces.gravity import Gravity

    built = Gravity.__init__

    def nudged(self, weight, free):
        built(self, np.nextafter(weight, np.inf), free)

    monkeypatch.setattr(Gravity, "__init__", nudged)


def default_sigint() -> None:
    """``preexec_fn`` for a child that a test will Ctrl-C: a shell that started the tests in the
    background set SIGINT to ignored, and children inherit that, so restore the default."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


class GivenAccelerations:
    """A stand-in system for solver tests whose accelerations are given (any values: huge, inf,
    NaN), whatever the state."""

    space_dim = 3

    def __init__(self, a):
        self.a = a

    def acceleration(self, t, y, out=None):
        return np.copyto(out, self.a) if out is not None else self.a.copy()


def drive(solver, y0, times):
    """Step from times[0] through every later time, like the run loop; states at every time."""
    t, y = float(times[0]), y0
    states = [y0.copy()]
    for target in times[1:]:
        target = float(target)
        y = solver.step(t, y, target - t)
        assert solver.t == min(t + (target - t), solver.t_bound)
        t = target
        states.append(y.copy())
    return np.array(states)


# --- S2: the damped oscillator ------------------------------------------------------------------
