"""A cheap check of a fixed explicit step against the scene's stiffest spring and damping modes.

Estimates (free particles only; a nail is an infinite mass):

* ω_max [rad/s], the fastest spring oscillation, from Gershgorin's bound on M^(−1/2) K M^(−1/2)
  with each spring's block taken at rest length (norm ks): for particle i,
  ω_i² ≤ Σ_s ks_s/m_i + Σ_(s, other end j free) ks_s/√(m_i m_j).
  Exact for one spring to a nail (ω² = ks/m) and for two equal masses, and it is the 1-D chain
  bound 2√(ks/m) of HARD_CASES S8 for a chain.
* λ_max [1/s], the fastest damping rate (the overdamped, real eigenvalue of M⁻¹D), the same
  bound with kd for ks plus drag k_i/m_i: 4kd/m in a damped chain, as HARD_CASES §2.4 measures.

Fields are left out (their stiffness depends on where particles are). The rule, per method (the
limits are HARD_CASES S8's exact linear-stability limits of the test equation):

* hω_max above the undamped limit: rk4 2√2, symplectic_euler 2, verlet 2. Euler and midpoint
  gain energy on an undamped oscillation at every h (×(1 + (hω)²) and ×(1 + (hω)⁴/4) per step),
  so their limit is where the fastest mode's energy would double in one of its periods:
  hω = 0.111 (euler) and 0.772 (midpoint);
* h·λ_max above the real-axis limit: 2 for euler, midpoint, symplectic_euler and verlet,
  2.785 for rk4.

The step checked is the one the run loop takes (``step_taken``): solver.dt, or less where frames
or events come closer together. Mixed damped oscillations have somewhat different limits (S8's
table); this is advice, not a guarantee. implicit_euler is unconditionally stable, and adaptive
methods choose their own step.
"""

from __future__ import annotations

import math

import numpy as np

#: Largest stable hω on an undamped oscillation (euler, midpoint: energy doubling per period).
UNDAMPED_LIMIT = {
    "euler": 0.111, "midpoint": 0.772, "rk4": 2.0 * math.sqrt(2.0), "symplectic_euler": 2.0, "verlet": 2.0,
}
#: Largest stable h·λ for a real, decaying mode (pure damping).
DAMPING_LIMIT = {"euler": 2.0, "midpoint": 2.0, "rk4": 2.785293563, "symplectic_euler": 2.0, "verlet": 2.0}
#: Suggested dt is this fraction of the limit: a margin for the bounds' roughness.
MARGIN = 0.9


def stiffest_modes(system) -> tuple[np.ndarray, np.ndarray]:
    """Per-particle bounds (ω_i² [1/s²], λ_i [1/s]); zero for nails and untouched particles."""
    n = system.n_particles
    free = ~system.particle_fixed
    mass = system.particle_mass
    stiffness = np.zeros(n)  # Σ ks/m_i + Σ ks/√(m_i m_j), in 1/s²
    damping = np.zeros(n)  # the same with kd, in 1/s
    for force in system.forces:
        if force.kind == "spring":
            ends = [
                (force.spring_a, force.spring_b, force.spring_ks, force.spring_kd),
                (force.linear_a, force.linear_b, force.linear_ks[:, 0], force.linear_kd[:, 0]),
            ]
            for a, b, ks, kd in ends:
                for i, j in ((a, b), (b, a)):
                    coupling = np.where(free[j], 1.0 / np.sqrt(mass[i] * mass[j]), 0.0)
                    weight = 1.0 / mass[i] + coupling
                    stiffness += np.bincount(i, weights=ks * weight, minlength=n)
                    damping += np.bincount(i, weights=kd * weight, minlength=n)
        elif force.kind == "drag":
            damping += force.k[:, 0] / mass
        elif force.kind == "mouse":  # a spring to a target: like a nail at the far end
            stiffness += np.bincount(force.index, weights=force.ks[:, 0], minlength=n) / mass
            damping += np.bincount(force.index, weights=force.kd[:, 0], minlength=n) / mass
    stiffness[~free] = 0.0
    damping[~free] = 0.0
    return stiffness, damping


def step_taken(settings, timeline=None) -> float:
    """The largest step [s] the run loop takes under ``settings`` (a ``RunSettings`` of a fixed-
    step method): solver.dt, unless frames and ``timeline``'s times all come closer together (the
    loop lands on each, so a gap shorter than dt is one step of that gap)."""
    from pbmsim.engine.time_grid import frame_times

    times = {float(t) for t in frame_times(settings.duration, settings.interval)}
    times.update(t for t in (timeline.times if timeline is not None else ()) if t <= settings.duration)
    return float(min(settings.dt, np.diff(sorted(times)).max(initial=0.0)))


def _exceeds(value: float, limit: float) -> str:
    """The text `value > limit`, with the digits (3 at least) that make it visibly true."""
    for digits in range(3, 18):
        a, b = f"{value:.{digits}g}", f"{limit:.{digits}g}"
        if float(a) > float(b):
            break
    return f"{a} > {b}"


def stability_advice(system, method: str, dt: float, *, requested: float | None = None) -> str | None:
    """One line of advice when the step ``dt`` [s] exceeds ``method``'s stability limit, else
    None. ``requested``: solver.dt [s], when the run loop takes a shorter step (see
    ``step_taken``); the message then names both."""
    if method not in UNDAMPED_LIMIT or system.n_particles == 0:
        return None
    with np.errstate(all="ignore"):  # an absurd stiffness overflows to inf: the advice says so
        stiffness, damping = stiffest_modes(system)
    spring_i, damp_i = int(np.argmax(stiffness)), int(np.argmax(damping))
    omega, rate = math.sqrt(stiffness[spring_i]), float(damping[damp_i])
    problems = []  # (suggested dt, message)
    step = f"a step of {dt:.6g} s"
    if requested is not None and requested != dt:
        step += f" (solver.dt = {requested:.6g} s, shortened to land on every frame and event)"
    limit = UNDAMPED_LIMIT[method]
    if dt * omega > limit:
        name = system.particle_names[spring_i]
        if method in ("euler", "midpoint"):
            what = (f"{method} gains energy on every undamped oscillation, and at {step} the "
                    f"stiffest spring mode (ω ≈ {omega:.4g} rad/s at '{name}') more than doubles its "
                    f"energy each period (hω = {_exceeds(dt * omega, limit)})")
        else:
            what = (f"{step} is past {method}'s stability limit for the stiffest spring mode "
                    f"(ω ≈ {omega:.4g} rad/s at '{name}': hω = {_exceeds(dt * omega, limit)})")
        problems.append((MARGIN * limit / omega, what))
    limit = DAMPING_LIMIT[method]
    if dt * rate > limit:
        name = system.particle_names[damp_i]
        what = (f"{step} is past {method}'s stability limit for the fastest damping "
                f"(rate ≈ {rate:.4g} 1/s at '{name}': h·rate = {_exceeds(dt * rate, limit)})")
        problems.append((MARGIN * limit / rate, what))
    if not problems:
        return None
    suggested, what = min(problems)
    if not suggested > 0.0:  # ω or the rate overflowed float64: no step is small enough
        return f"{what}; no dt is small enough: make the springs softer, the damping smaller or the masses larger"
    return f"{what}; use dt ≤ {suggested:.3g} s or the implicit_euler solver"
