"""Adaptive solvers: RK45, DOP853, Radau and BDF behind the fixed-step interface.

rk45 and dop853 are ``pbmsim.solvers.portable_rk``'s ports of scipy's algorithms, with sums that
round the same on every CPU, so their runs are bit-identical everywhere; radau and bdf are scipy's
own, whose LAPACK/SuperLU linear algebra is not bit-portable across CPUs.

``AdaptiveSolver(system, method, rtol, atol, *, max_step, jacobian)`` offers what a ``FixedStepSolver``
offers, plus ``name``, ``adaptive = True``, ``dense(t)``, ``last_internal_times`` and
``jacobian_pattern``; ``ADAPTIVE_SOLVERS`` holds one subclass per method.

``step(t, y, h)`` takes the ``OdeSolver``'s internal steps and lands exactly on ``t + h`` with the
interpolant of the internal step that reaches or passes it (or that step's own state if it ends on
``t + h``, as it does at ``t_bound``).

* **Continuing.** The ``OdeSolver`` lives on while each call starts where the last ended: the same
  ``t`` within 4 ulps (``h = target − t`` then ``t = target`` can differ from ``t + h`` by an ulp) and
  ``y`` the very array the last call returned, unchanged (compared bit for bit with a copy). A continued run
  takes exactly the internal steps of one ``solve_ivp`` call over the same span (same ``t_bound``).
* **Restarting.** Anything else (a new array, one changed in place, another ``t``, ``reset()``) starts
  a new ``OdeSolver`` at ``(t, y)``: step size and BDF history from before a discontinuity are not valid
  after it (HARD_CASES §3). Each start is counted in ``restarts`` and costs an initial-step selection
  (2 evaluations), for Radau/BDF also a Jacobian and an LU.
* **The bound.** ``t_bound`` [s] (default +inf) goes to the ``OdeSolver``; the runner sets it to the
  run's duration so that no force is evaluated past the end (with +inf the last frame may be
  interpolated back). Setting it drops the live solver; a call ending beyond it raises
  ``ValueError`` (an ulp past it is clipped to it).

* **Landings.** ``landings`` (None, or the ascending times ``t + h`` the caller expects to ask
  for, as the run loop sets it) lets a call that lands inside an internal step evaluate the step's
  interpolant at once at every landing inside it, for the calls to come; pbmsim's own RK45 and
  DOP853 interpolants give the same bits that way (``batched``). Any other time is evaluated alone.

``dense(τ)`` evaluates, for τ in the last call's span, the interpolants of the internal steps
overlapping it; ``last_internal_times`` gives their boundaries (first ≤ t, last ≥ t + h). DOP853's
interpolant costs 3 evaluations per step (in ``nfev``); ``keep_dense=False`` keeps only the one landing needed.

Jacobians. Radau and BDF get ``jacobian(t, y) → scipy.sparse matrix`` as ``jac``, or else a
``jac_sparsity`` pattern (``jacobian_pattern``), so that scipy's finite differences perturb
independent columns together: ``pbmsim.solvers.sparsity`` probes it once per solver at the first
state (n + 1 evaluations, in ``nfev`` and ``probe_nfev``). RK45 and DOP853 ignore ``jacobian``.

``stats()`` (summed over restarts): ``steps`` accepted, ``calls``, ``restarts``, ``nfev`` (every
evaluation, counted in ``fun``: stages, initial steps, dense output, scipy's finite-difference columns
and the probe), scipy's ``njev`` and ``nlu`` (0 for RK), and ``rejected``, from the evaluations inside
each ``OdeSolver.step()`` (a retry has a smaller step, so its own stage times): RK evaluations /
``n_stages``; BDF distinct evaluation times after the step's start (a Newton retry after a new
Jacobian keeps the step); Radau ⌊those / 3⌋ (three collocation times per attempt).

The step guard. A failed ``OdeSolver`` raises ``SimulationFailure`` with its message and time. A scene
far too stiff for the method makes steps of picoseconds and never finishes: ``max_steps`` (the
``adaptive_steps`` limit, read when the solver is made) bounds the step attempts of one call, and
after ``GUARD_AFTER`` accepted steps since the call began or the solver restarted, a call predicted to
need ``PREDICTED_MARGIN`` times that is stopped at once (the margin because steps often grow after a
start). Either raises ``SimulationFailure`` naming the step size, the time and what to try; so does
an accepted step past the ``steps`` limit of the whole run. Counting steps, not wall time, keeps runs
deterministic. scipy is imported on first use, not with pbmsim.
"""

from __future__ import annotations

import importlib
import math
from typing import Callable, ClassVar

import numpy as np

from pbmsim.errors import SimulationFailure
from pbmsim.limits import current, how_to_raise
from pbmsim.solvers import BY_NAME

#: pbmsim name → (module, class) of its ``OdeSolver``.
ODE_CLASS = {"rk45": ("pbmsim.solvers.portable_rk", "PortableRK45"), "radau": ("scipy.integrate", "Radau"),
             "dop853": ("pbmsim.solvers.portable_rk", "PortableDOP853"), "bdf": ("scipy.integrate", "BDF")}
IMPLICIT = frozenset({"radau", "bdf"})
#: The least rtol an OdeSolver takes without a warning; a smaller --rtol is raised to it, silently.
RTOL_FLOOR = 100 * float(np.finfo(np.float64).eps)
#: Two times within this many ulps are the same time (see the module doc, "Continuing").
_ULPS = 4.0
#: Accepted steps after a (re)start before the step guard predicts (a start's first steps are small).
GUARD_AFTER = 100
#: A call predicted to need this many times ``max_steps`` is stopped before it gets there.
PREDICTED_MARGIN = 10


def _ode_class(method: str) -> type:
    module, name = ODE_CLASS[method]
    return getattr(importlib.import_module(module), name)


def _same_time(a: float, b: float) -> bool:
    apart = abs(a - b)  # math.ulp, not np.spacing: Python floats, twice a frame
    return apart <= _ULPS * math.ulp(max(abs(a), abs(b))) and apart != math.inf


class AdaptiveSolver:
    """An ``OdeSolver`` stepped to exact times; see the module doc for every rule."""

    adaptive: ClassVar[bool] = True
    #: No many-steps call: each call already takes every internal step to its end time.
    advance = None

    def __init__(self, system, method: str = "rk45", rtol: float = 1e-6, atol: float = 1e-9, *,
                 max_step: float = np.inf, jacobian: Callable | None = None, keep_dense: bool = True,
                 max_steps: int | None = None):
        if method not in ODE_CLASS:
            raise ValueError(f"unknown adaptive method {method!r}; one of {sorted(ODE_CLASS)}")
        self.system = system
        self.name = method
        self.order = BY_NAME[method].order  # nominal (BDF: the highest it uses)
        self.rtol, self.atol, self.max_step = rtol, atol, max_step
        self.jacobian = jacobian
        self.keep_dense = keep_dense
        if max_steps is None:
            max_steps = current().adaptive_steps
        #: Bound on internal step attempts (see the module doc, "The step guard").
        self.max_steps = int(max_steps)
        #: Bound on the accepted steps of the whole run (the limit ``steps``).
        self.total_steps = current().steps
        self._since = (np.nan, 0)  # (time, accepted steps) when the call began or the solver restarted
        self._call_attempts = 0  # step attempts (steps + rejected) when the call began
        self._call_end = np.nan
        self._t_bound = np.inf
        self.nfev = self.steps = self.rejected = self.restarts = self.calls = 0
        #: Evaluations spent on the sparsity probe (already included in ``nfev``).
        self.probe_nfev = 0
        self._banked = {"njev": 0, "nlu": 0}
        self._ode = None  # the live OdeSolver
        self._interp = None  # dense output of the live solver's last internal step, if made
        self._segments: list = []  # interpolants of the last call
        self._call_span = (np.nan, np.nan)
        self._y_last = None  # the array the last call returned …
        self._y_check = None  # … and the bytes of its contents
        self._t_last = np.nan
        self._pattern = None  # jac_sparsity from the probe, kept across restarts
        self._trial_times: list | None = None  # evaluation times inside one OdeSolver.step()
        #: Times calls are expected to land on (see the module doc, "Landings").
        self.landings: np.ndarray | None = None
        self._landed: tuple = (None, {})  # (the interpolant, its states at landings inside its step)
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
        """dy/dt = [v, f/m], counted (every evaluation the OdeSolver makes goes through here)."""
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
        """The state was changed from outside: the next ``step`` starts a new OdeSolver."""
        self._ode = None
        self._interp = None

    def step(self, t: float, y: np.ndarray, h: float) -> np.ndarray:
        t, h = float(t), float(h)
        if not 0.0 <= h < math.inf:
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
        y_new = ode.y.copy() if ode.t == t_end else self._land(t_end)
        if not self.keep_dense:
            segments = [self._interp] if self._interp is not None and self._interp.t_max >= t_end else []
        self._segments = segments
        self._call_span = (t, t_end)
        self._t_last = t_end
        self._y_last = y_new
        self._y_check = y_new.tobytes()
        return y_new

    def screened(self, y_new: np.ndarray) -> np.ndarray:  # the finiteness screen reads all of it
        return y_new

    def stats(self) -> dict[str, int]:
        live = self._ode
        njev, nlu = self._banked["njev"] + (live.njev if live else 0), self._banked["nlu"] + (live.nlu if live else 0)
        return {"steps": self.steps, "nfev": self.nfev, "njev": njev, "nlu": nlu, "rejected": self.rejected,
                "restarts": self.restarts, "calls": self.calls}

    # -- dense output of the last call ---------------------------------------------------------

    def dense(self, t: float) -> np.ndarray:
        """The state at ``t`` [s] from the interpolants of the internal steps the last call
        overlapped (``last_internal_times``: the last may reach past the call's end)."""
        start, end = self._call_span
        if self._y_last is not None and (t == end or _same_time(t, end)):
            return self._y_last.copy()
        segments = self._segments
        covered = segments[0].t_min if segments else end
        reach = max(end, segments[-1].t_max) if segments else end
        if _same_time(t, covered):
            t = covered
        if not covered <= t <= reach:
            raise ValueError(f"t = {t!r} s is outside the last step's interpolated span [{covered!r}, {reach!r}]")
        for segment in segments:
            if segment.t_min <= t <= segment.t_max:
                return np.array(segment(t), dtype=np.float64)
        raise AssertionError("the kept interpolants are not contiguous")  # the internal steps are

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
            and y.tobytes() == self._y_check
        )

    def _start(self, t: float, y: np.ndarray) -> None:
        y0 = np.array(y, dtype=np.float64)  # a copy: the caller may change y later
        if not np.isfinite(y0).all():
            raise SimulationFailure(
                reason=f"{self.name}: cannot start from a non-finite state at t = {t:.9g} s", time=t
            )
        options = {"rtol": max(self.rtol, RTOL_FLOOR), "atol": self.atol, "max_step": self.max_step}
        if self.name in IMPLICIT:
            if self.jacobian is not None:
                options["jac"] = self.jacobian
            else:
                options["jac_sparsity"] = self._sparsity(t, y0)
        self._bank()
        self._trial_times = None
        self._ode = _ode_class(self.name)(self.fun, t, y0, self._t_bound, **options)
        self._interp = None
        self.restarts += 1
        self._since = (t, self.steps)

    def _bank(self) -> None:
        """Add the counters of the OdeSolver about to be replaced to the totals."""
        if self._ode is not None:
            self._banked["njev"] += self._ode.njev
            self._banked["nlu"] += self._ode.nlu
            self._ode = None

    def _advance(self, t_end: float) -> None:
        """One internal step, with its rejected attempts counted."""
        ode = self._ode
        t0 = ode.t
        self._trial_times, self._calls_in_step = [], 0
        try:
            message = ode.step()
        except (ValueError, RuntimeError) as exc:  # LAPACK's LinAlgError is a ValueError, SuperLU's a RuntimeError
            if "singular" not in str(exc).lower():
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
        if self.steps > self.total_steps:
            reason = (f"the adaptive solver {self.name} took more than {self.total_steps:,} steps in all, at "
                      f"t = {t:.9g} s; loosen rtol/atol or shorten the duration, or {how_to_raise('steps')}")
            raise SimulationFailure(reason=reason, time=t, details={"method": self.name, "steps": self.steps})
        attempts = self.steps + self.rejected - self._call_attempts
        started, steps_then = self._since
        taken = self.steps - steps_then
        average = (t - started) / taken if taken else np.nan
        predicted = float(attempts)
        if taken >= GUARD_AFTER and average > 0:
            predicted += (self._call_end - t) / average
        if attempts <= self.max_steps and predicted <= PREDICTED_MARGIN * self.max_steps:
            return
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

    @property
    def jacobian_pattern(self):
        """The Jacobian's sparsity pattern found by probing (scipy.sparse), or None if not probed."""
        return self._pattern

    def _land(self, t_end: float) -> np.ndarray:
        """The state at ``t_end`` from the interpolant of the last internal step, which passes it;
        with ``landings`` evaluated at once at all of them inside that step (module doc)."""
        interp = self._dense_of_last_step()
        if self._landed[0] is not interp and self.landings is not None and getattr(interp, "batched", False):
            landings = self.landings
            ahead = landings[np.searchsorted(landings, t_end, "right"):np.searchsorted(landings, self._ode.t)]
            times = np.concatenate(([t_end], ahead))
            self._landed = (interp, dict(zip(times.tolist(), interp(times).T)))
        owner, states = self._landed
        state = states.get(t_end) if owner is interp else None
        return state.copy() if state is not None else np.array(interp(t_end), dtype=np.float64)

    def _dense_of_last_step(self):
        if self._interp is None:
            self._interp = self._ode.dense_output()
        return self._interp

    def _sparsity(self, t: float, y: np.ndarray):
        if self._pattern is None:
            from pbmsim.solvers.sparsity import probe_pattern

            before = self.nfev
            self._pattern = probe_pattern(self.system, self.fun, t, y)
            self.probe_nfev += self.nfev - before
        return self._pattern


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
ADAPTIVE_SOLVERS: dict[str, type[AdaptiveSolver]] = {c.name: c for c in (RK45Solver, DOP853Solver, RadauSolver, BDFSolver)}
