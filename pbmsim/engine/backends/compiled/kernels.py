"""The compiled force and step kernels (numba), imported only when the compiled backend runs.

Every kernel performs the numpy path's floating-point operations in the numpy path's order, so
the two backends give bit-identical states (tested). That fixes three things that a free-hand C
loop would do differently:

* forces are added spring by spring, −F into the first end and then +F into the second, the
  order of the numpy path's ``np.add.at`` over its (a, b) pairs;
* the formulas are the numpy path's: l⁻² = 1/(dx·dx), l⁻¹ = √l⁻², scale = ks − (ks·r)·l⁻¹
  + ((dv·dx)·l⁻²)·kd, dot products summed left to right;
* no fused multiply-add and no reassociation: numba compiles without ``fastmath``, so LLVM may
  not contract a·b + c into an FMA.

``cache=True`` keeps the machine code in ``__pycache__`` so only the first run on a machine pays
for compilation (about a second per kernel).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def start_rows(lo, hi, v, f, weight, drag):
    """Rows lo..hi−1 of f set to gravity, then drag subtracted: f = 0 + m·g − k·v [N] (an empty
    ``weight``/``drag`` means the scene has no such force)."""
    d = f.shape[1]
    for i in range(lo, hi):
        for c in range(d):
            f[i, c] = 0.0 + weight[i, c] if weight.shape[0] else 0.0  # 0.0 + (−0.0) is +0.0, as in numpy
        if drag.shape[0]:
            for c in range(d):
                f[i, c] -= drag[i] * v[i, c]


@njit(cache=True, nogil=True, inline="always")
def _law_scale(length2, dvdx, ks, kd, ks_rest, damped, eps2):
    """F/dx of one spring: ks − (ks·r)·l⁻¹ + ((dv·dx)·l⁻²)·kd, or 0 for coincident ends (no
    direction, no force)."""
    if length2 <= eps2:
        return 0.0
    inv_length2 = 1.0 / length2
    scale = ks - ks_rest * np.sqrt(inv_length2)
    if damped:
        scale = scale + (dvdx * inv_length2) * kd
    return scale


@njit(cache=True, nogil=True, inline="always")
def springs_3d(lo, hi, first, last, own, x, v, f, a, b, ks, kd, ks_rest, damped, eps2):
    """The spring law for d = 3 on slots first..last−1, spring by spring, −F into the first end
    and then +F into the second, adding only into rows lo..hi−1 (``own``: every end of these
    slots is such a row, so no end needs the test); unsigned bounds."""
    for s in range(np.uint64(first), np.uint64(last)):  # unsigned: no wraparound test per index
        i, j = np.uint64(a[s]), np.uint64(b[s])  # unsigned: no negative-index wraparound test
        dx0 = x[i, 0] - x[j, 0]
        dx1 = x[i, 1] - x[j, 1]
        dx2 = x[i, 2] - x[j, 2]
        length2 = (dx0 * dx0 + dx1 * dx1) + dx2 * dx2
        dvdx = ((v[i, 0] - v[j, 0]) * dx0 + (v[i, 1] - v[j, 1]) * dx1) + (v[i, 2] - v[j, 2]) * dx2
        scale = _law_scale(length2, dvdx, ks[s], kd[s], ks_rest[s], damped, eps2)
        f0, f1, f2 = dx0 * scale, dx1 * scale, dx2 * scale
        if own or lo <= i < hi:
            f[i, 0] += -f0
            f[i, 1] += -f1
            f[i, 2] += -f2
        if own or lo <= j < hi:
            f[j, 0] += f0
            f[j, 1] += f1
            f[j, 2] += f2


@njit(cache=True, nogil=True, inline="always")
def springs_any_d(lo, hi, first, last, own, x, v, f, a, b, ks, kd, ks_rest, damped, eps2):
    """``springs_3d`` in any dimension."""
    d = x.shape[1]
    for s in range(np.uint64(first), np.uint64(last)):  # unsigned: no wraparound test per index
        i, j = np.uint64(a[s]), np.uint64(b[s])  # unsigned: no negative-index wraparound test
        length2 = 0.0
        for c in range(d):
            dx = x[i, c] - x[j, c]
            length2 = length2 + dx * dx if c > 0 else dx * dx
        dvdx = 0.0
        for c in range(d):
            term = (v[i, c] - v[j, c]) * (x[i, c] - x[j, c])
            dvdx = dvdx + term if c > 0 else term
        scale = _law_scale(length2, dvdx, ks[s], kd[s], ks_rest[s], damped, eps2)
        if own or lo <= i < hi:
            for c in range(d):
                f[i, c] += -((x[i, c] - x[j, c]) * scale)
        if own or lo <= j < hi:
            for c in range(d):
                f[j, c] += (x[i, c] - x[j, c]) * scale


@njit(cache=True, nogil=True)
def add_springs(x, v, f, a, b, ks, kd, ks_rest, damped, eps2):
    """The damped-spring law (see ``pbmsim.engine.forces.spring``) for springs with r > 0:
    spring by spring, −F into the first end, then +F into the second."""
    n, m = np.uint64(x.shape[0]), np.uint64(a.shape[0])
    if x.shape[1] == 3:  # written out for d = 3: the same operations, in registers
        springs_3d(np.uint64(0), n, np.uint64(0), m, True, x, v, f, a, b, ks, kd, ks_rest, damped, eps2)
    else:
        springs_any_d(np.uint64(0), n, np.uint64(0), m, True, x, v, f, a, b, ks, kd, ks_rest, damped, eps2)


@njit(cache=True, nogil=True)
def accumulate(x, v, f, weight, drag, a, b, ks, kd, ks_rest, damped, eps2):
    """Clear f and add gravity, drag and springs, in the numpy path's order of force objects.
    An empty ``weight``/``drag``/``a`` means the scene has no such force."""
    start_rows(0, f.shape[0], v, f, weight, drag)
    if a.shape[0]:
        add_springs(x, v, f, a, b, ks, kd, ks_rest, damped, eps2)


@njit(cache=True, nogil=True, inline="always")
def grid_step(t0, k, dt, target, slack):
    """(h [s], whether it is a whole dt) of the next step on the grid t0 + k·dt towards
    ``target``, as ``pbmsim.solvers.base.grid_step`` takes it; the grid goes on at (t0, k + 1)
    after a whole step and starts again at (target, 0) after a shortened one."""
    whole = t0 + (k + 1) * dt <= target + slack * dt
    return (dt if whole else target - (t0 + k * dt)), whole


@njit(cache=True, nogil=True, inline="always")
def kick_drift(i, h, x, v, f, fixed, inv_mass):
    """One symplectic Euler step of particle i over h [s]: v += h·f/m, then x += h·v (a nail's
    acceleration is exactly 0); whether its new x and v are finite."""
    finite = True
    for c in range(x.shape[1]):
        acc = 0.0 if fixed[i] else f[i, c] * inv_mass[i]
        vel = v[i, c] + h * acc
        pos = x[i, c] + h * vel
        v[i, c] = vel
        x[i, c] = pos
        finite = finite and np.isfinite(pos) and np.isfinite(vel)
    return finite


@njit(cache=True, nogil=True)
def symplectic_euler_steps(y, t0, k, dt, target, slack, max_steps, fixed, inv_mass, f, weight, drag, a, b, ks, kd,
                           ks_rest, damped, eps2):
    """Symplectic Euler on ``y`` in place to ``target`` [s], exactly as the run loop steps
    (``pbmsim.solvers.base.grid_step``: whole steps dt [s] on the grid t0 + k·dt, a shortened
    last one to a target off the grid); at most ``max_steps`` steps (−1: no limit).

    Returns (steps taken, t0, k of the grid reached, ok); when a step gives a non-finite state it
    stops with ``ok`` False, that state in ``y`` and the step not counted."""
    n, d = f.shape
    half = n * d
    x = y[:half].reshape((n, d))
    v = y[half:].reshape((n, d))
    steps = 0
    while t0 + k * dt < target - slack * dt and steps != max_steps:
        h, whole = grid_step(t0, k, dt, target, slack)
        accumulate(x, v, f, weight, drag, a, b, ks, kd, ks_rest, damped, eps2)
        finite = True
        for i in range(n):
            finite = kick_drift(i, h, x, v, f, fixed, inv_mass) and finite
        if not finite:
            return steps, t0, k, False
        t0, k = (t0, k + 1) if whole else (target, 0)
        steps += 1
    return steps, t0, k, True
