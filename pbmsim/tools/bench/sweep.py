"""Sweep each problem × solver over its accuracy knob and measure error, work and wall time.

* Fixed-step solvers: dt = T/2^k for k in the problem's range, so every step size lands on the
  common output grid (interval T/64) exactly. Points needing more than ``max_steps`` steps are
  skipped (a row with a ``skipped:`` note).
* Adaptive solvers (class attribute ``adaptive = True``): rtol = 1e-3 … 1e-11, atol = rtol·1e-2,
  through ``pbmsim.simulate(..., rtol=, atol=)``; while ``simulate`` has no such keywords they
  get one ``skipped:`` row each. ``sweep(rtols={problem: values})`` sets other rtol values per
  problem (``COARSE_RTOLS``, one per 2 decades, halves the cost of a slow problem).

Per point (HARD_CASES §4):

* errors on the frames, positions of the free particles only (nails would dilute the mean) [m]:
  ``err_final`` = max |x − x_ref| at the last frame, ``err_l2`` = √(mean over frames, particles and
  components of the squared error), ``err_max`` = max over all of them;
* ``energy_err`` = max_t |E(t) − E_ref(t)| / max_t |E_ref(t)|, against the reference's energy
  history (not E(0): a damped scene loses energy physically), where the problem defines E;
* ``steps`` and ``nfev`` from the run's RunResult (deterministic);
* wall time with ``time.perf_counter`` around ``pbmsim.simulate`` (building the scene is not
  timed): the first run is the warm-up and gives the errors; then 3 timed repeats if the warm-up
  took < 0.5 s, 1 if < 4 s, none above (the warm-up time is kept, note ``timed once``);
  ``time_min_s`` and ``time_median_s`` of the repeats. ``--quick`` uses 1 repeat;
* a point whose warm-up is predicted to exceed ``point_budget_s`` (from the previous point, × 2
  per halving of dt) is skipped;
* a blow-up — SimulationFailure, a non-finite state, or |x| > 1e12 m — is a row with
  note ``blowup`` and the steps/nfev done until then, never a missing point.

The observed order (``observed_order``, from err_l2, and ``observed_order_final``, from
err_final) is the least-squares slope of log(error) against log(dt) over the finest 4 points
that did not blow up and whose error is above the problem's ``error_floor`` (round-off or the
reference's own error would flatten the slope). Final-time error alone can hide the order on
periodic problems (symplectic Euler on Kepler), so both are reported.
"""

from __future__ import annotations

import inspect
import math
import statistics
import time
from dataclasses import dataclass, fields
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

from pbmsim.tools.bench.problems import Problem

#: rtol values of the adaptive sweep (atol = rtol·ATOL_FACTOR).
ADAPTIVE_RTOLS = tuple(10.0**-p for p in range(3, 12))
QUICK_RTOLS = (1e-3, 1e-5, 1e-7)
#: rtol one per 2 decades over the full range, for problems whose adaptive runs are slow.
COARSE_RTOLS = tuple(10.0**-p for p in range(3, 12, 2))
ATOL_FACTOR = 1e-2
#: Points of the fixed-step sweep needing more steps than this are skipped.
MAX_STEPS = 200_000
#: Skip a point whose warm-up run is predicted to take longer than this [s].
POINT_BUDGET_S = 20.0
#: Positions beyond this [m] count as a blow-up even while still finite.
DIVERGED = 1e12
#: Points used for the observed order.
ORDER_POINTS = 4


@dataclass
class Row:
    """One point of a sweep (one CSV line). Times [s], errors [m]; None where not measured."""

    problem: str
    solver: str
    knob: str  # "dt" [s] or "rtol" (dimensionless)
    value: float
    steps: int | None = None
    nfev: int | None = None
    time_min_s: float | None = None
    time_median_s: float | None = None
    err_final: float | None = None
    err_l2: float | None = None
    err_max: float | None = None
    observed_order: float | None = None
    note: str = ""
    observed_order_final: float | None = None
    energy_err: float | None = None

    @property
    def measured(self) -> bool:
        """A run that finished: its errors and costs mean something."""
        return not self.note.startswith(("blowup", "skipped", "unsupported"))


COLUMNS = [f.name for f in fields(Row)]


def simulate_accepts_tolerances() -> bool:
    """Does ``pbmsim.simulate`` take ``rtol``/``atol`` (for adaptive solvers) yet?"""
    import pbmsim

    return "rtol" in inspect.signature(pbmsim.simulate).parameters


def solver_settings(name: str, problem: Problem, *, quick: bool,
                    rtols: Sequence[float] | None = None) -> tuple[str, list[float]]:
    """(knob, values) of the sweep of solver ``name`` on ``problem``, coarsest first.

    ``rtols`` replaces the adaptive sweep's values (``--quick`` or not)."""
    from pbmsim.solvers import BY_NAME

    method = BY_NAME[name]
    if method.kind == "adaptive":
        if rtols is not None:
            return "rtol", sorted(rtols, reverse=True)
        return "rtol", list(QUICK_RTOLS if quick else ADAPTIVE_RTOLS)
    if quick:
        start = problem.quick_start.get(method.order, problem.quick_start[1])
        ks = range(start, start + 3)
    else:
        ks = range(problem.k_range[0], problem.k_range[1] + 1)
    return "dt", [problem.duration / 2**k for k in ks]


def sweep(
    problems: Iterable[Problem],
    solvers: Iterable[str],
    *,
    quick: bool = False,
    max_steps: int = MAX_STEPS,
    point_budget_s: float = POINT_BUDGET_S,
    repeats: int | None = None,
    on_row: Callable[[Row], None] | None = None,
    rtols: Mapping[str, Sequence[float]] | None = None,
    backend: str | None = None,
) -> list[Row]:
    """Every row of every problem × solver sweep, in that order.

    ``rtols``: adaptive rtol values by problem name, for the problems named (see ``sweep_one``);
    ``backend``: what every point runs on (None: each scene's own)."""
    rows: list[Row] = []
    solvers = list(solvers)
    for problem in problems:
        for name in solvers:
            rows.extend(sweep_one(problem, name, quick=quick, max_steps=max_steps,
                                  point_budget_s=point_budget_s, repeats=repeats, on_row=on_row,
                                  rtols=(rtols or {}).get(problem.name), backend=backend))
    return rows


def sweep_one(problem: Problem, solver: str, *, quick: bool = False, max_steps: int = MAX_STEPS,
              point_budget_s: float = POINT_BUDGET_S, repeats: int | None = None,
              on_row: Callable[[Row], None] | None = None,
              rtols: Sequence[float] | None = None, backend: str | None = None) -> list[Row]:
    """The rows of one problem × solver sweep, with the observed orders filled in.

    ``repeats``: timed runs after the warm-up (default 3, or 1 with ``quick``); fewer for slow
    points, see the module doc. ``rtols``: the adaptive sweep's values instead of the default."""
    knob, values = solver_settings(solver, problem, quick=quick, rtols=rtols)
    emit = on_row or (lambda row: None)
    if knob == "rtol" and not simulate_accepts_tolerances():
        row = Row(problem.name, solver, knob, math.nan,
                  note="skipped: adaptive solver, but pbmsim.simulate takes no rtol/atol yet")
        emit(row)
        return [row]
    target = _Target(problem)
    if repeats is None:
        repeats = 1 if quick else 3
    rows: list[Row] = []
    # Cost grows ×2 per halving of dt (∝ 1/dt); per decade of rtol an adaptive method's cost grows
    # by 10^(1/order), at most ×2.5 for the low orders.
    def growth(coarser: float, finer: float) -> float:
        ratio = coarser / finer
        return ratio if knob == "dt" else 2.5 ** math.log10(ratio)

    last: tuple[float, float] | None = None  # (value, warm-up time [s]) of the last point that ran
    for value in values:
        predicted = 0.0 if last is None else last[1] * growth(last[0], value)
        steps_needed = math.ceil(problem.duration / value * (1 - 1e-9)) if knob == "dt" else 0
        if steps_needed > max_steps:
            row = Row(problem.name, solver, knob, value, note=f"skipped: {steps_needed} steps > cap {max_steps}")
        elif predicted > point_budget_s:
            row = Row(problem.name, solver, knob, value,
                      note=f"skipped: predicted {predicted:.0f} s > budget {point_budget_s:g} s")
        else:
            row, warm = run_point(problem, solver, knob, value, target, repeats=repeats, backend=backend)
            last = (value, warm)
        rows.append(row)
        emit(row)
    fill_orders(rows, problem.error_floor)
    return rows


class _Target:
    """The reference frames of a problem, computed once per sweep: positions, energies, mask."""

    def __init__(self, problem: Problem):
        self.problem = problem
        self.times = problem.grid()
        self.x, self.v = problem.reference(self.times)
        self.free = ~problem.build().system.particle_fixed
        self.energy = None
        if problem.energy is not None:
            self.energy = problem.energy(self.times, self.x, self.v)

    def at(self, times: np.ndarray):
        """Reference (x, v, E) at ``times``: the cached grid, or a fresh evaluation if they differ."""
        same = len(times) == len(self.times) and np.allclose(times, self.times, rtol=0,
                                                              atol=1e-9 * self.problem.duration)
        if same:
            return self.x, self.v, self.energy
        x, v = self.problem.reference(times)
        energy = None if self.problem.energy is None else self.problem.energy(times, x, v)
        return x, v, energy


def run_point(problem: Problem, solver: str, knob: str, value: float, target: _Target, *,
              repeats: int = 3, backend: str | None = None) -> tuple[Row, float]:
    """One measured point and its warm-up wall time [s]."""
    import pbmsim
    from pbmsim.errors import SimulationFailure, UserError

    kwargs = {"dt": value} if knob == "dt" else {"rtol": value, "atol": value * ATOL_FACTOR}
    row = Row(problem.name, solver, knob, value)

    def once():
        built = problem.build()  # a run changes its system's state: a fresh one each time
        started = time.perf_counter()
        result = pbmsim.simulate(built, solver=solver, backend=backend, **kwargs)
        return result, time.perf_counter() - started

    started = time.perf_counter()
    try:
        with np.errstate(all="ignore"):
            result, warm = once()
    except SimulationFailure as failure:
        outcome = getattr(failure, "result", None)
        if outcome is not None:
            row.steps, row.nfev = outcome.steps, outcome.nfev
        row.note = "blowup"
        return row, time.perf_counter() - started
    except (UserError, NotImplementedError) as error:
        row.note = "unsupported: " + str(error).replace("\n", "; ")
        return row, time.perf_counter() - started
    row.steps, row.nfev = result.run.steps, result.run.nfev
    if not np.isfinite(result.x).all() or np.abs(result.x).max() > DIVERGED:
        row.note = "blowup"
        return row, warm
    x_ref, _, energy_ref = target.at(result.times)
    error = np.abs(result.x - x_ref)[:, target.free]
    row.err_final = float(error[-1].max()) if error.size else 0.0
    row.err_l2 = float(np.sqrt(np.mean(error**2))) if error.size else 0.0
    row.err_max = float(error.max()) if error.size else 0.0
    if energy_ref is not None:
        energy = problem.energy(result.times, result.x, result.v)
        scale = float(np.abs(energy_ref).max()) or 1.0
        row.energy_err = float(np.abs(energy - energy_ref).max() / scale)
    timings = [warm]
    count = repeats if warm < 0.5 else (1 if warm < 4.0 else 0)
    if count:
        timings = [once()[1] for _ in range(count)]
    else:
        row.note = "timed once"
    row.time_min_s = min(timings)
    row.time_median_s = statistics.median(timings)
    return row, warm


def observed_order(knobs: list[float], errors: list[float | None], floor: float) -> float | None:
    """Least-squares slope of log(error) vs log(knob) over the finest ORDER_POINTS usable points."""
    usable = [(k, e) for k, e in zip(knobs, errors) if e is not None and math.isfinite(e) and e > floor]
    usable = sorted(usable)[:ORDER_POINTS]  # the finest (smallest dt) first
    if len(usable) < 2:
        return None
    logs = np.log([[k, e] for k, e in usable])
    slope = np.polyfit(logs[:, 0], logs[:, 1], 1)[0]
    return float(slope)


def fill_orders(rows: list[Row], floor: float) -> None:
    """Put the sweep's observed orders (dt sweeps only) on each of its measured rows."""
    measured = [r for r in rows if r.measured and r.knob == "dt"]
    if not measured:
        return
    knobs = [r.value for r in measured]
    order_l2 = observed_order(knobs, [r.err_l2 for r in measured], floor)
    order_final = observed_order(knobs, [r.err_final for r in measured], floor)
    for row in measured:
        row.observed_order, row.observed_order_final = order_l2, order_final
