"""What each drawn frame shows, from a log alone: the particles' positions of the frame, and the
springs, walls and mouse springs in effect then. The topology comes from the scene attached to
the log, built and taken through its timeline at the times its events happen (create, attach,
detach, drag), so a drawing follows the run as the log records it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Picture:
    """One frame to draw. ``x`` (n, d) [m]; springs as rows ``a``, ``b``, ``rest`` and ``strain`` (l − r)/r
    (0 for springs of rest length 0); walls as (point, unit normal); mouse springs as (row,
    target [m])."""

    t: float
    x: np.ndarray
    a: np.ndarray
    b: np.ndarray
    rest: np.ndarray  # [m]; 0 for a spring of rest length 0
    strain: np.ndarray
    walls: list
    mouse: list


class Topology:
    """The model's system as its timeline changes it, for frames in time order."""

    def __init__(self, model):
        self.system = model.system
        self.timeline = model.timeline
        self.world = None if model.timeline is None else model.timeline.world.for_run()
        self.pending = [] if model.timeline is None else model.timeline.times  # as the run rebuilt it

    def at(self, t: float, x: np.ndarray, v: np.ndarray):
        """The system in effect at ``t`` [s], given the frame's state there (x, v) [m, m/s]."""
        while self.pending and self.pending[0] <= t:
            n = self.system.n_particles  # created particles are appended: the rows before them
            xs, vs = np.array(x[:n], np.float64), np.array(v[:n], np.float64)
            _, self.system = self.timeline.apply_due(self.pending.pop(0), self.world, self.system, xs, vs)
        return self.system


def picture(system, t: float, x: np.ndarray) -> Picture:
    """What ``system`` shows at ``t`` with positions ``x``."""
    a, b, rest, strain = [], [], [], []
    for force in system.forces:
        if force.kind != "spring":
            continue
        dx = x[force.spring_a] - x[force.spring_b]
        length = np.sqrt(np.sum(dx * dx, axis=1))
        a += [force.spring_a, force.linear_a]
        b += [force.spring_b, force.linear_b]
        rest += [force.spring_rest, np.zeros(len(force.linear_a))]
        strain += [(length - force.spring_rest) / force.spring_rest, np.zeros(len(force.linear_a))]
    walls = [] if system.walls is None else list(zip(system.walls.point, system.walls.normal))
    mouse = []
    for force in system.forces:
        if force.kind == "mouse":
            targets, _ = force.target(t)
            mouse += [(int(row), target) for row, target in zip(force.index, targets)]
    join = lambda parts, kind: np.concatenate(parts).astype(kind) if parts else np.zeros(0, kind)  # noqa: E731
    return Picture(t, x, join(a, np.int64), join(b, np.int64), join(rest, np.float64), join(strain, np.float64), walls,
                   mouse)


def build_model(log):
    """The model of the scene attached to ``log`` (a ``pbmsim.log.reader.Log``)."""
    from pbmsim.log.untrusted import plain, short
    from pbmsim.model.build import build
    from pbmsim.scene.scene_file import parse_scene

    return build(parse_scene(log.scene_bytes, f"{short(log.scene_name, 80)} (attached to {plain(log.path)})"))


def frame_state(log, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Positions [m] and velocities [m/s] (n, d) of frame ``k`` of ``log``."""
    d = int(log.run["dim"])
    frame = log.frames[k]
    return np.asarray(frame.x, np.float64).reshape(-1, d), np.asarray(frame.v, np.float64).reshape(-1, d)


def pictures(log, chosen: list[int]):
    """The Pictures of the frames ``chosen`` (indices into ``log.frames``, increasing)."""
    topology = Topology(build_model(log))
    for k in chosen:
        x, v = frame_state(log, k)
        system = topology.at(log.frames[k].t, x, v)
        yield picture(system, log.frames[k].t, x)


def frames_at_fps(times: list[float], fps: float) -> list[int]:
    """The frames to draw at ``fps`` pictures per second of simulated time: the first frame, then
    each first frame at least 1/fps after the last drawn one, and always the last frame."""
    chosen, next_time = [], -np.inf
    for k, t in enumerate(times):
        if t >= next_time - 1e-12:
            chosen.append(k)
            next_time = t + 1.0 / fps
    if times and chosen[-1] != len(times) - 1:
        chosen.append(len(times) - 1)
    return chosen
