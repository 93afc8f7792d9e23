"""The times a run lands on: its frame times, how many steps a fixed-step run takes (known before
it starts), and the bounds on both.

The run loop steps on the grid t0 + k·dt (``pbmsim.solvers.base.grid_step``) and lands on every
frame and event time: a frame off the grid costs one shortened step more, and an event restarts
the grid. So a run takes about duration/dt steps, one more per frame when the frames are not on
the grid, and one more per event. Below 2⁵² steps, dt exceeds the resolution of every time of the
run, so each grid time t0 + (k+1)·dt comes after t0 + k·dt; from 2⁵³ on, time stops advancing
(t + dt == t) whatever the limit, so such runs are refused.
"""

from __future__ import annotations

import math

import numpy as np

from pbmsim.limits import count_text, how_to_raise

#: Frame times closer than this fraction of the interval to ``duration`` merge with it.
TIME_SLACK = 1e-9

#: Steps from which the grid time t0 + k·dt may stop growing with k.
GRID_STEPS = 4_503_599_627_370_496.0  # 2**52
#: Relative slack within which the frame interval counts as a whole number of steps.
_ON_GRID = 1e-9


def fixed_steps(duration: float, dt: float, interval: float, *, events: int = 0) -> float:
    """The steps [steps] a run of ``duration`` [s] with steps ``dt`` [s] and a frame every
    ``interval`` [s] takes, at most (inf when dt is too small to count)."""
    whole = duration / dt
    per_frame = interval / dt
    on_grid = math.isfinite(per_frame) and abs(per_frame - round(per_frame)) <= _ON_GRID * max(1.0, per_frame)
    return whole + (0.0 if on_grid and per_frame >= 1 else duration / interval) + events


def steps_problem(duration: float, dt: float, interval: float, limits, *, events: int = 0,
                  what: str = "'solver.dt'") -> str | None:
    """What is wrong with a fixed-step run that takes more steps than the limit ``steps`` (or
    so many that its time stops advancing), else None; ``what`` names the step to make longer."""
    steps = fixed_steps(duration, dt, interval, events=events)
    if steps <= limits.steps and steps < GRID_STEPS:
        return None
    count = count_text(int(min(steps, 1e300)))
    if steps >= GRID_STEPS and steps <= limits.steps:
        return (f"the run would take {count} steps of {dt:g} s over {duration:g} s, and after 2**52 steps its "
                f"time may stop advancing (t + dt == t): make {what} longer or the duration shorter")
    return (f"the run would take {count} steps of {dt:g} s over {duration:g} s; the limit is {limits.steps:,}: "
            f"make {what} longer or the duration shorter, or {how_to_raise('steps')}")


def scene_steps_problem(spec, limits) -> str | None:
    """``steps_problem`` of a fixed-step scene as written (None for an adaptive one)."""
    dt = spec.solver.dt
    if dt is None:
        return None
    return steps_problem(spec.duration, dt, spec.output.interval, limits, events=len(spec.events or ()))


def frame_times(duration: float, interval: float) -> np.ndarray:
    """0, interval, 2·interval, … below ``duration``, then ``duration`` itself [s]."""
    count = int(np.floor(duration / interval * (1 + TIME_SLACK)))
    times = np.arange(count + 1) * interval
    times = times[times < duration * (1 - TIME_SLACK)]
    return np.append(times, duration)


def frames_problem(duration: float, interval: float, limits) -> str | None:
    """What is wrong with a run of ``duration`` [s] with a frame every ``interval`` [s] when it
    writes more frames than the limit ``frames`` (the run loop lays every frame time out before
    the first step), else None."""
    frames = duration / interval
    if frames <= limits.frames:
        return None
    return (f"the run would write {count_text(int(min(frames, 1e300)))} frames ({duration:g} s, one every "
            f"{interval:g} s); the limit is {limits.frames:,}: make 'output.interval' longer or the duration "
            f"shorter, or {how_to_raise('frames')}")
