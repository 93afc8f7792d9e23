"""Adaptive solvers: scipy's RK45, DOP853, Radau and BDF behind the fixed-step interface.

``AdaptiveSolver(system, method, rtol, atol, *, max_step, jacobian)`` offers what a
``FixedStepSolver`` offers (``system``, ``nfev``, ``steps``, ``step(t, y, h) → y_new``, ``reset()``,
``stats()``, ``acceleration``), plus ``name``, the class attribute ``adaptive = True``, ``dense(t)``
and ``last_internal_times``. The registry form is one subclass per method — ``RK45Solver``,
``DOP853Solver``, ``RadauSolver``, ``BDFSolver``, collected by name in ``ADAPTIVE_SOLVERS`` — so
that ``ADAPTIVE_SOLVERS["radau"](system, rtol=1e-6, atol=1e-9)`` makes one, like ``SOLVERS[name]``.

What ``step(t, y, h)`` does
---------------------------
It advances from ``t`` to ``t + h`` with the scipy ``OdeSolver``'s own adaptive internal steps, and
lands exactly on ``t + h`` by evaluating the dense output (the interpolant) of the internal step
that reaches or passes ``t + h``. If an internal step ends exactly at ``t + h`` (always so at
``t_bound``, where scipy clips its last step), the solver's own state is returned instead.

* **Continuing.** One scipy solver object stays alive across consecutive calls when a call starts
  where the previous one ended: the same ``t`` (equal within 4 ulps, because a run loop that
  computes ``h = target − t`` and then sets ``t = target`` can differ from ``t + h`` by an ulp) and
  ``y`` the very array object the previous call returned, with unchanged contents (compared with a
  private copy). The internal steps then continue, and an internal step that already passes the
  new end costs no new force evaluations. A continued run takes exactly the internal steps of one
  ``solve_ivp`` call over the same span (same ``t_bound``).
* **Restarting.** Anything else — a new array, an array changed in place, a different ``t``, or a
  ``reset()`` — starts a new scipy solver at ``(t, y)``: step-size and (for BDF) history from before
  a discontinuity are not valid after it (HARD_CASES §3). Each start is counted in ``restarts``
  (the first start counts, so an uninterrupted run has ``restarts == 1``). A restart costs a new
  initial-step selection (2 evaluations for every method), and for Radau/BDF a new Jacobian and LU.
* **The bound.** ``t_bound`` [s] (attribute, default +inf) is the ``t_bound`` given to scipy. The
  runner should set it to the run's duration before the first step: scipy's internal steps then
  never go past the end of the run (no force is evaluated beyond it) and the last internal step
  ends exactly on it. With +inf an internal step may pass the last frame, which is interpolated
  back. Setting ``t_bound`` drops the live scipy solver (the next call restarts); a call whose
  end is beyond ``t_bound`` raises ``ValueError`` (an ulp past it is clipped to it).

Dense output for root finding
-----------------------------
During each call the interpolant of every internal step overlapping ``[t, t + h]`` is kept (the
step carried over from the previous call included); ``dense(τ)`` evaluates it for ``τ`` in that
range, and ``last_internal_times`` gives the internal step boundaries (first ≤ t, last ≥ t + h).
For RK45, Radau and BDF an interpolant is free; DOP853's costs 3 extra evaluations per internal
step (counted in ``nfev``). ``keep_dense=False`` keeps only the interpolant that landing needed
(none when the call ended exactly on an internal step end, e.g. at ``t_bound``); ``dense`` then
covers only that last internal step, and always the call's end.

Jacobians (Radau, BDF)
----------------------
* ``jacobian(t, y) → scipy.sparse matrix`` (∂(dy/dt)/∂y, e.g.
  ``JacobianAssembler(system).system_jacobian``) is passed to scipy as ``jac``: scipy then never
  differentiates numerically.
* ``jacobian=None``: scipy's default dense finite differences (N evaluations per Jacobian) are never
  used. Instead a sparsity pattern goes to scipy as ``jac_sparsity``, so its finite differences
  perturb groups of independent columns together (a 2-D chain: 15 evaluations per Jacobian,
  whatever its length, against 8 per mass for dense differences). The pattern comes from a
  probe, made once per solver object and kept across restarts: at a randomly perturbed copy of
  the first state (so that no coupling vanishes by accident — a spring at its rest length has
  no transverse stiffness, a damper at dv = 0 has no ∂f/∂x), each particle's position and
  velocity are perturbed in turn (n evaluations, counted in ``nfev`` and in ``probe_nfev``) and
  every particle whose acceleration changes (bitwise, or became non-finite) is marked coupled
  to it. The pattern is then [[0, I], [C⊗1, C⊗1]] with C the
  particle coupling (the ∂a/∂v block is empty when no force depends on velocity), d×d blocks per
  particle pair. It relies on the state layout [x, v] with dx/dt = v (``pbmsim.engine.system``).
  A coupling that the probe cannot see (one that is exactly zero at the probed state) only slows
  Newton's convergence; it never changes the accepted solution beyond the tolerance.
* For RK45 and DOP853 ``jacobian`` is ignored.

Counters (``stats()``; all summed over restarts)
------------------------------------------------
* ``steps`` — accepted internal scipy steps. ``calls`` — calls of ``step``.
* ``nfev`` — every derivative evaluation, counted in our wrapper of ``fun``: stages, initial-step
  selection, DOP853 dense output, scipy's finite-difference Jacobian columns (which scipy's own
  ``nfev`` leaves out) and the sparsity probe.
* ``njev``, ``nlu`` — scipy's counts of Jacobian evaluations and LU factorizations (0 for RK).
* ``rejected`` — rejected internal step attempts. scipy does not report them; they are derived from
  the evaluations made inside each ``OdeSolver.step()``. Within one scipy step every retry uses a
  strictly smaller step size, so each attempt evaluates at its own stage times:
  RK45/DOP853: attempts = evaluations inside the step / ``n_stages`` (exact: an attempt is exactly
  n_stages evaluations). BDF: attempts = distinct evaluation times after the step's start (Newton
  and Jacobian both at the trial end time; a Newton retry after refreshing the Jacobian reuses the
  step size and is not a rejection). Radau: attempts = ⌊distinct times after the start / 3⌋ (three
  collocation times per attempt; the final f(t_new) may add one). Exact unless two trial step
  sizes happen to share an evaluation time bit for bit.
* ``restarts`` — scipy solvers started (see above).

Errors: a scipy failure (status 'failed', e.g. "Required step size is less than spacing between
numbers", or an exactly singular Newton matrix) raises ``pbmsim.errors.SimulationFailure`` with
scipy's message and the time reached.

The step guard
--------------
A scene far too stiff for the method (a spring with kd = 1e12 under rk45) makes scipy take
steps of picoseconds: it never fails, it just never finishes. ``max_steps`` (the limit
``adaptive_steps`` of ``pbmsim.limits``, read when the solver is made) bounds the internal step
attempts, accepted and rejected, of one call of ``step`` (the run loop makes one call per output
frame or event). Past it the call raises ``SimulationFailure`` (exit 3 from ``pbmsim run``) naming
the step size, the time and what to try instead. A call that is hopeless is stopped at once:
after ``GUARD_AFTER`` accepted steps (since the call began or the solver restarted) the attempts
so far plus the time left over the average step predict the call's total, and a prediction past
``PREDICTED_MARGIN`` times the bound stops it (the margin because step sizes often grow after a
start: radau on ks = 1e12 is 150 times faster later than its first 100 steps say). Counting
steps, not wall time, keeps runs deterministic.

scipy.integrate and scipy.sparse are imported on first use, never at pbmsim import time.
"""

from __future__ import annotations

from typing import Callable, ClassVar

import numpy as np

from pbmsim.errors import SimulationFailure

#: pbmsim name → scipy class name.
SCIPY_CLASS = {"rk45": "RK45", "dop853": "DOP853", "radau": "Radau", "bdf": "BDF"}
IMPLICIT = frozenset({"radau", "bdf"})
#: Nominal order (BDF: the highest it uses).
NOMINAL_ORDER = {"rk45": 5, "dop853": 8, "radau": 5, "bdf": 5}
#: Two times within this many ulps are the same time (see the module doc, "Continuing").
_ULPS = 4.0
#: Accepted steps after a (re)start before the step guard predicts (the first steps of a start
#: are small while scipy finds its step size).
GUARD_AFTER = 100
#: A call predicted to need this many times ``max_steps`` is stopped before it gets there.
PREDICTED_MARGIN = 10


def _scipy_integrate():
    import scipy.integrate

    return scipy.integrate


def _same_time(a: float, b: float) -> bool:
    return abs(a - b) <= _ULPS * np.spacing(max(abs(a), abs(b)))


class AdaptiveSolver:
    """A scipy ``OdeSolver`` stepped to exact times; see the module doc for every rule."""

    adaptive: ClassVar[bool] = True

    def __init__(
        self,
        system,
        method: str = "rk45",
        rtol: float = 1e-6,
        atol: float = 1e-9,
        *,
        max_step: float = np.inf,
        jacobian: Callable | None = None,
        keep_dense: bool = True,
        max_steps: int | None = None,
    ):
        if method not in SCIPY_CLASS:
            raise ValueError(f"unknown adaptive method {method!r}; one of {sorted(SCIPY_CLASS)}")
        self.system = system
        self.name = method
        self.order = NOMINAL_ORDER[method]
        self.rtol, self.atol, self.max_step = rtol, atol, max_step
        self.jacobian = jacobian
        self.keep_dense = keep_dense
        if max_steps is None:
            from pbmsim.limits import current

            max_steps = current().adaptive_steps
        #: Bound on internal step attempts (see the module doc, "The step guard").
        self.max_steps = int(max_steps)
        self._since = (np.nan, 0)  # (time, accepted steps) when the call began or the solver restarted
        self._call_attempts = 0  # step attempts (steps + rejected) when the call began
        self._call_end = np.nan
        self._t_bound = np.inf
        self.nfev = 0
        self.steps = 0
        self.rejected = 0
        self.restarts = 0
        self.calls = 0
        #: Evaluations spent on the sparsity probe (already included in ``nfev``).
        self.probe_nfev = 0
        self._banked = {"njev": 0, "nlu": 0}
        self._ode = None  # the live scipy OdeSolver
        self._interp = None  # dense output of the live solver's last internal step, if made
        self._segments: list = []  # interpolants of the last call
        self._call_span = (np.nan, np.nan)
        self._y_last = None  # the array the last call returned …
        self._y_check = None  # … and a private copy of its contents
        self._t_last = np.nan
        self._pattern = None  # jac_sparsity from the probe, kept across restarts
        self._trial_times: list | None = None  # evaluation times inside one scipy step
        self._calls_in_step = 0

    # -- the solver interface ------------------------------------------------------------------

    @property
    def t_bound(self) -> float:
        return self._t_bound

    @t_bound.setter
    def t_bound(self, value: float) -> None:
        self._t_bound = float(value)
        self._ode = None

    @property
    def t(self) -> float:
        """The time [s] of the state the last call returned (exactly the ``t + h`` it landed on)."""
        return self._t_last

    def fun(self, t: float, y: np.ndarray) -> np.ndarray:
        """dy/dt = [v, f/m], counted (every evaluation scipy makes goes through here)."""
        self.nfev += 1
        if self._trial_times is not None:
            self._calls_in_step += 1
            self._trial_times.append(t)
        return self.system.derivative(t, y)

    def acceleration(self, t: float, y: np.ndarray) -> np.ndarray:
        """Only the f/m half of the derivative, counted as one evaluation (collision response)."""
        self.nfev += 1
        return self.system.acceleration(t, y)

    def reset(self) -> None:
        """The state was changed from outside: the next ``step`` starts a new scipy solver."""
        self._ode = None
        self._interp = None

    def step(self, t: float, y: np.ndarray, h: float) -> np.ndarray:
        t, h = float(t), float(h)
        if not h >= 0.0 or not np.isfinite(h):
            raise ValueError(f"an adaptive step needs a finite h >= 0, got {h!r}")
        t_end = t + h
        if t_end > self._t_bound:
            if not _same_time(t_end, self._t_bound):
                raise ValueError(f"step to t = {t_end!r} s past the solver's t_bound = {self._t_bound!r} s")
            t_end = self._t_bound
        self.calls += 1
        self._call_attempts, self._call_end = self.steps + self.rejected, t_end
        self._since = (t, self.steps)  # a restart below moves it to the restart's time
        continuing = self._continues(t, y)
        if not continuing:
            self._start(t, y)
        ode = self._ode
        segments = []
        if continuing and self._interp is not None and self._interp.t_max > t:
            segments.append(self._interp)  # the internal step carried over already covers part
        while ode.t < t_end:
            self._advance(t_end)
            if self.keep_dense:
                segments.append(self._dense_of_last_step())
        if ode.t == t_end:
            y_new = ode.y.copy()
        else:
            y_new = np.array(self._dense_of_last_step()(t_end), dtype=np.float64)
        if not self.keep_dense:
            segments = [self._interp] if self._interp is not None and self._interp.t_max >= t_end else []
        self._segments = segments
        self._call_span = (t, t_end)
        self._t_last = t_end
        self._y_last = y_new
        self._y_check = y_new.copy()
        return y_new

    def stats(self) -> dict[str, int]:
        njev, nlu = self._banked["njev"], self._banked["nlu"]
        if self._ode is not None:
            njev += self._ode.njev
            nlu += self._ode.nlu
        return {
            "steps": self.steps,
            "nfev": self.nfev,
            "njev": njev,
            "nlu": nlu,
            "rejected": self.rejected,
            "restarts": self.restarts,
            "calls": self.calls,
        }

    # -- dense output of the last call ---------------------------------------------------------

    def dense(self, t: float) -> np.ndarray:
        """The state at ``t`` [s] inside the last call's span, from scipy's interpolants."""
        start, end = self._call_span
        if self._y_last is not None and (t == end or _same_time(t, end)):
            return self._y_last.copy()
        segments = self._segments
        covered = max(start, segments[0].t_min) if segments else end
        if _same_time(t, covered):
            t = covered
        if not covered <= t <= end:
            raise ValueError(f"t = {t!r} s is outside the last step's interpolated span [{covered!r}, {end!r}]")
        for segment in segments:
            if segment.t_min <= t <= segment.t_max:
                return np.array(segment(t), dtype=np.float64)
        raise AssertionError("the kept interpolants are not contiguous")  # scipy's steps are

    @property
    def last_internal_times(self) -> np.ndarray:
        """Boundaries [s] of the internal steps whose interpolants ``dense`` uses (ascending)."""
        if not self._segments:
            return np.array([])
        return np.array([self._segments[0].t_min] + [s.t_max for s in self._segments])

    # -- pieces --------------------------------------------------------------------------------

    def _continues(self, t: float, y: np.ndarray) -> bool:
        return (
            self._ode is not None
            and y is self._y_last
            and _same_time(t, self._t_last)
            and np.array_equal(y, self._y_check)
        )

    def _start(self, t: float, y: np.ndarray) -> None:
        integrate = _scipy_integrate()
        y0 = np.array(y, dtype=np.float64)  # a copy: the caller may change y later
        if not np.isfinite(y0).all():
            raise SimulationFailure(
                reason=f"{self.name}: cannot start from a non-finite state at t = {t:.9g} s", time=t
            )
        options = {"rtol": self.rtol, "atol": self.atol, "max_step": self.max_step}
        if self.name in IMPLICIT:
            if self.jacobian is not None:
                options["jac"] = self.jacobian
            else:
                options["jac_sparsity"] = self._sparsity(t, y0)
        self._bank()
        self._trial_times = None
        self._ode = getattr(integrate, SCIPY_CLASS[self.name])(self.fun, t, y0, self._t_bound, **options)
        self._interp = None
        self.restarts += 1
        self._since = (t, self.steps)

    def _bank(self) -> None:
        """Add the counters of the scipy solver about to be replaced to the totals."""
        if self._ode is not None:
            self._banked["njev"] += self._ode.njev
            self._banked["nlu"] += self._ode.nlu
            self._ode = None

    def _advance(self, t_end: float) -> None:
        """One internal scipy step, with its rejected attempts counted."""
        ode = self._ode
        t0 = ode.t
        self._trial_times, self._calls_in_step = [], 0
        try:
            message = ode.step()
        except (np.linalg.LinAlgError, RuntimeError) as exc:
            if isinstance(exc, RuntimeError) and "singular" not in str(exc):
                raise
            message = f"the Newton matrix is singular ({exc})"
            ode.status = "failed"
        finally:
            times, calls = self._trial_times, self._calls_in_step
            self._trial_times = None
        self._interp = None
        if ode.status == "failed":
            reason = (
                f"the adaptive solver {self.name} failed at t = {ode.t:.15g} s on its way to "
                f"t = {t_end:.15g} s: {str(message).rstrip('.')}; the state may have become non-finite or the "
                "problem too stiff for this method (try radau or bdf, or looser tolerances)"
            )
            raise SimulationFailure(reason=reason, time=float(ode.t), details={"method": self.name, "scipy": message})
        self.steps += 1
        if self.name in IMPLICIT:
            distinct = len({tau for tau in times if tau > t0})
            attempts = distinct // 3 if self.name == "radau" else distinct
        else:
            attempts = calls // ode.n_stages
        self.rejected += max(attempts - 1, 0)
        self._guard(float(ode.t))

    def _guard(self, t: float) -> None:
        """Stop a call that takes, or clearly will take, more than ``max_steps`` attempts."""
        attempts = self.steps + self.rejected - self._call_attempts
        started, steps_then = self._since
        taken = self.steps - steps_then
        average = (t - started) / taken if taken else np.nan
        predicted = float(attempts)
        if taken >= GUARD_AFTER and average > 0:
            predicted += (self._call_end - t) / average
        if attempts <= self.max_steps and predicted <= PREDICTED_MARGIN * self.max_steps:
            return
        from pbmsim.limits import how_to_raise

        if self.name in IMPLICIT:
            advice = "try implicit_euler with a fixed dt, looser tolerances, or softer springs and dampers"
        else:
            advice = "try radau, bdf or implicit_euler"
        step = f"steps of {average:.3g} s on average" if np.isfinite(average) else "tiny steps"
        if attempts > self.max_steps:
            what = f"took more than {self.max_steps:,} steps to get from one frame to the next, at t = {t:.9g} s ({step})"
        else:
            what = (f"is taking {step} at t = {t:.9g} s: reaching the next frame at {self._call_end:.9g} s would "
                    f"take about {predicted:.3g} steps, and the limit is {self.max_steps:,}")
        reason = (f"the adaptive solver {self.name} {what}; the scene is too stiff for {self.name}: {advice}, "
                  f"or {how_to_raise('adaptive_steps')}")
        raise SimulationFailure(reason=reason, time=t, details={"method": self.name, "steps": attempts,
                                                                "predicted_steps": predicted})

    def _dense_of_last_step(self):
        if self._interp is None:
            self._interp = self._ode.dense_output()
        return self._interp

    def _sparsity(self, t: float, y: np.ndarray):
        if self._pattern is None:
            self._pattern = self._probe_pattern(t, y)
        return self._pattern

    def _probe_pattern(self, t: float, y: np.ndarray):
        """jac_sparsity from per-particle perturbations (see the module doc, "Jacobians")."""
        import scipy.sparse as sparse

        system = self.system
        n, d = system.n_particles, system.space_dim
        half = y.size // 2
        x, v = y[:half], y[half:]
        scale = float(np.abs(x).max()) if x.size else 0.0
        scale = max(scale, float(np.ptp(x)) if x.size else 0.0, 1.0)
        v_scale = max(float(np.abs(v).max()) if v.size else 0.0, scale)
        rng = np.random.default_rng(20240611)
        base = y.copy()
        base[:half] += 1e-3 * scale * rng.standard_normal(half)
        base[half:] += 1e-3 * v_scale * rng.standard_normal(half)
        before = self.nfev
        with np.errstate(all="ignore"):
            f0 = self.fun(t, base)[half:]
            coupled = np.zeros((n, n), bool)
            for j in range(n):
                probe = base.copy()
                probe[j * d:(j + 1) * d] += 1e-4 * scale
                probe[half + j * d:half + (j + 1) * d] += 1e-4 * v_scale
                f = self.fun(t, probe)[half:]
                changed = (f != f0) | ~np.isfinite(f)
                coupled[changed.reshape(n, d).any(axis=1), j] = True
        self.probe_nfev += self.nfev - before
        np.fill_diagonal(coupled, True)
        block = sparse.kron(sparse.csr_matrix(coupled), np.ones((d, d)), format="csr")
        identity = sparse.identity(half, format="csr")
        dv_block = block if system.velocity_dependent else None
        pattern = sparse.bmat([[None, identity], [block, dv_block]], format="csc")
        return (pattern != 0).astype(np.int8).tocsc()


def _named(method: str, class_name: str) -> type[AdaptiveSolver]:
    """The registry's class for one method: ``cls(system, rtol=..., atol=..., **options)``."""

    def __init__(self, system, rtol: float = 1e-6, atol: float = 1e-9, **options):
        AdaptiveSolver.__init__(self, system, method, rtol, atol, **options)

    return type(class_name, (AdaptiveSolver,), {"name": method, "__init__": __init__, "__module__": __name__})


RK45Solver = _named("rk45", "RK45Solver")
DOP853Solver = _named("dop853", "DOP853Solver")
RadauSolver = _named("radau", "RadauSolver")
BDFSolver = _named("bdf", "BDFSolver")


#: The registry form: ``ADAPTIVE_SOLVERS[name](system, rtol=..., atol=..., jacobian=...)``.
ADAPTIVE_SOLVERS: dict[str, type[AdaptiveSolver]] = {
    cls.name: cls for cls in (RK45Solver, DOP853Solver, RadauSolver, BDFSolver)
}
