"""The particle system, with exactly the interface the course notes give a solver.

1. ``dim`` — the length of the phase-space state, 2·n·d for n particles in d dimensions.
2. ``get_state()`` / ``set_state(y)`` — the state as one flat float64 vector laid out as
   ``[x (n×d, row-major), v (n×d, row-major)]``: all positions [m], then all velocities [m/s].
   (The notes interleave x1 v1 x2 v2 …; two blocks let numpy view x and v without copying.)
3. ``derivative(t, y)`` — clear the force accumulator, let every force object add in, gather
   ``[v, f/m]``. Nailed particles have inverse mass 0 and so get zero acceleration.

A documented extension for solvers that split x and v (symplectic Euler, Verlet):
``acceleration(t, y)`` returns only the f/m half, and ``split(y)`` gives (x, v) views.
"""

from __future__ import annotations

import copy

import numpy as np

from pbmsim.engine.forces.base import Force, squared_norms



class ParticleSystem:
    def __init__(
        self,
        *,
        names: list[str],
        x: np.ndarray,
        v: np.ndarray,
        mass: np.ndarray,
        fixed: np.ndarray,
        forces: list[Force],
        walls=None,
    ):
        n, d = x.shape
        self.n_particles, self.space_dim = n, d
        self.particle_names = list(names)
        #: Masses [kg]; the inverse is 0 for nailed particles (infinite mass).
        self.particle_mass = np.asarray(mass, np.float64)
        self.particle_fixed = np.asarray(fixed, bool)
        self.particle_inv_mass = np.where(self.particle_fixed, 0.0, 1.0 / self.particle_mass)
        # Per component (n·d, flat): f/m as one 1-D multiply, cheaper than broadcasting an
        # (n, 1) column over (n, d) rows of 3, whose loop runs row by row (the same products).
        self._inv_mass_flat = np.repeat(self.particle_inv_mass, d)
        # Masses with zeros on nails, for the energies and momentum of the free particles [kg].
        self._free_mass = np.where(self.particle_fixed, 0.0, self.particle_mass)
        self._free_mass_column = self._free_mass[:, None]
        fixed_rows = np.flatnonzero(self.particle_fixed)
        # The nailed particles' entries of the flat acceleration: a slice when they are one run,
        # else their component indices (a 1-D assignment costs less than a fancy assignment of
        # rows of a reshaped view, which shows on small scenes); None: no nails.
        self._fixed_entries = None
        if fixed_rows.size:
            run = fixed_rows[-1] - fixed_rows[0] + 1 == fixed_rows.size
            self._fixed_entries = (slice(int(fixed_rows[0]) * d, (int(fixed_rows[-1]) + 1) * d) if run
                                   else (fixed_rows[:, None] * d + np.arange(d)).ravel())
        self.forces = list(forces)
        #: The scene's walls (a ``WallSet``) or None; resting contacts act inside ``acceleration``.
        self.walls = walls
        # Friction on a wall reads velocities too.
        self.velocity_dependent = any(f.velocity_dependent for f in self.forces) or bool(
            walls is not None and np.any(walls.mu_kinetic > 0)
        )
        #: What the walls' resting contacts did in the last derivative evaluation (a
        #: ``walls.ContactForces``, or None), which the collision stepper decides by at the step's end.
        self.contact_forces = None
        #: The force accumulator [N], reused by every evaluation.
        self.particle_f = np.zeros((n, d))
        #: The compiled backend's kernels (``pbmsim.engine.backends.compiled.attach``), or None for numpy.
        self.compiled = None
        self._state = np.concatenate([np.asarray(x, np.float64).ravel(), np.asarray(v, np.float64).ravel()])
        self.time = 0.0

    def for_run(self) -> "ParticleSystem":
        """This system as one run starts it: the same particles and force objects, with a state,
        time, accumulator, backend and resting contacts of its own, so that a run changes
        nothing of this object and every run of it starts alike."""
        run = copy.copy(self)  # the accumulator is scratch, rewritten by every evaluation: shared
        run._state = self._state.copy()
        run.compiled = None
        run.walls = None if self.walls is None else self.walls.for_run()
        run.contact_forces = None
        return run

    # -- the solver interface ------------------------------------------------------------------

    @property
    def dim(self) -> int:
        return self._state.size

    def get_state(self) -> np.ndarray:
        return self._state.copy()

    def set_state(self, y: np.ndarray, t: float | None = None) -> None:
        self._state[:] = y
        if t is not None:
            self.time = t

    def split(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Views (x, v) of shape (n, d) into the flat state ``y``."""
        half = y.size // 2
        return y[:half].reshape(self.n_particles, self.space_dim), y[half:].reshape(
            self.n_particles, self.space_dim
        )

    def accumulate(self, t: float, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Clear the accumulator and let every force object add in; returns the accumulator [N]."""
        f = self.particle_f
        if self.compiled is None:
            f.fill(0.0)
            rest = self.forces
        else:
            self.compiled.accumulate(x, v, f)
            rest = self.compiled.rest
        for force in rest:
            force.add_forces(t, x, v, f)
        return f

    def acceleration(self, t: float, y: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """f/m as a flat (n·d) array [m/s²], zero for nailed particles; written into ``out`` (a
        flat C-contiguous n·d array) when given, else into a new array."""
        x, v = self.split(y)
        f = self.accumulate(t, x, v)
        if self.walls is not None:
            self.contact_forces = self.walls.apply_contacts(x, v, f)
        a = np.multiply(f.reshape(-1), self._inv_mass_flat, out)  # out positionally: see spring.py
        if self._fixed_entries is not None:
            a[self._fixed_entries] = 0.0  # exactly, even when a force there is inf (0·inf is NaN)
        return a

    def derivative(self, t: float, y: np.ndarray) -> np.ndarray:
        """dy/dt = [v, f/m] at time ``t`` [s] for the state ``y``."""
        half = y.size // 2
        out = np.empty_like(y)
        out[:half] = y[half:]
        out[half:] = self.acceleration(t, y)
        return out

    # -- bookkeeping ---------------------------------------------------------------------------

    def energies(self, t: float, y: np.ndarray) -> dict[str, float]:
        """Kinetic, gravitational and spring potential and total energy [J]; momentum [kg·m/s]."""
        x, v = self.split(y)
        # Sums in numpy's fixed pairwise order, not BLAS: the diagnostics are logged, and their bits
        # must not depend on the CPU either.
        speed2 = squared_norms(v)
        kinetic = 0.5 * float(np.add.reduce(self._free_mass * speed2))
        gravity = spring = mouse = 0.0
        for force in self.forces:
            kind = force.kind
            if kind == "gravity":
                gravity += force.potential_energy(t, x)
            elif kind == "spring":
                spring += force.potential_energy(t, x)
            elif kind == "mouse":
                mouse += force.potential_energy(t, x)
        contact = {}
        if self.walls is not None:
            count, force = self.walls.contact_summary(v, self.accumulate(t, x, v))
            contact = {"resting_contacts": count, "contact_force": force}
        energies = {
            **contact,
            "kinetic": kinetic,
            "potential_gravity": gravity,
            "potential_spring": spring,
            "total": kinetic + gravity + spring + mouse,
        }
        if any(f.kind == "mouse" for f in self.forces):
            energies["potential_mouse"] = mouse
        energies["momentum"] = np.add.reduce(self._free_mass_column * v, axis=0).tolist()
        return energies

    def jacobians(self):
        """The forces' Jacobians K = ∂f/∂x [N/m] and D = ∂f/∂v [N·s/m] as sparse matrices on a
        pattern fixed now (:class:`pbmsim.engine.jacobians.JacobianAssembler`: ``fill(t, x, v)``,
        ``system_jacobian(t, y)``), for implicit solvers. scipy.sparse is imported only here."""
        from pbmsim.engine.jacobians import JacobianAssembler

        return JacobianAssembler(self)

    def blame(self, t: float, y_last: np.ndarray, y_bad: np.ndarray) -> tuple[int, str]:
        """After a non-finite state ``y_bad``: its first bad particle and the force type to blame.

        Evaluates each force type alone at ``y_last`` (the last finite state, time ``t``) and names
        the first whose contribution to that particle is non-finite, or else the largest there.
        A nail is named only when no free particle went bad; when every free particle did (an
        implicit solve fails as a whole), the one with the largest force at ``y_last`` is named."""
        xb, vb = self.split(y_bad)
        bad = ~np.isfinite(xb).all(axis=1) | ~np.isfinite(vb).all(axis=1)
        free = ~self.particle_fixed
        x, v = self.split(y_last)
        if (bad & free).any():
            bad &= free
        if free.any() and bad[free].all() and free.sum() > 1:
            with np.errstate(all="ignore"):
                size = np.abs(self.accumulate(t, x, v)).max(axis=1)
            size = np.where(free, np.nan_to_num(size, nan=np.inf), -1.0)
            particle = int(np.argmax(size))
        else:
            particle = int(np.argmax(bad)) if bad.any() else 0
        worst, worst_size = "none", -1.0
        for force in self.forces:
            f = np.zeros_like(self.particle_f)
            with np.errstate(all="ignore"):
                force.add_forces(t, x, v, f)
            row = f[particle]
            if not np.isfinite(row).all():
                return particle, force.kind
            size = float(np.abs(row).max()) if row.size else 0.0
            if size > worst_size:
                worst, worst_size = force.kind, size
        return particle, worst
