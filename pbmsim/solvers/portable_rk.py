"""scipy's RK45 and DOP853 algorithms in arithmetic that rounds the same on every x86-64 CPU.

``PortableRK45`` (Dormand & Prince 1980, order 5(4), Shampine's quartic interpolant) and
``PortableDOP853`` (Hairer, Nørsett & Wanner, Solving ODEs I, §II.10: order 8 with 5th- and
3rd-order error estimates and a 7th-order interpolant) are ``scipy.integrate.OdeSolver``
subclasses that take scipy's steps: its tableaus (read from ``scipy.integrate.RK45`` and
``DOP853``), initial step selection, error norms, step-size control, ``max_step`` and ``t_bound``
handling and ``nfev`` counting. scipy forms the weighted sums of stages and the norms with BLAS,
whose kernels (and so whose rounding) depend on the CPU. Here every weighted sum is a fixed
sequence of elementwise ``*`` and ``+`` in tableau order, zero coefficients skipped, and every
squared norm is ``np.add.reduce(x * x)`` (numpy's pairwise sum of a contiguous 1-D array), so a
run is bit-identical on every CPU. The results equal scipy's up to rounding. Real states only.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.integrate import DOP853, RK45, DenseOutput, OdeSolver

from pbmsim.portable import power

#: scipy's step-size control (Hairer–Nørsett–Wanner §II.4): the safety factor on the predicted
#: step and the bounds on how much one step may shrink or grow it.
SAFETY = 0.9
MIN_FACTOR = 0.2
MAX_FACTOR = 10.0
EPS = float(np.finfo(float).eps)
#: scipy's sums go through BLAS, which raises no floating-point warnings. So that ours stay silent
#: too, steps (their derivative evaluations included) and interpolants run without overflow and
#: invalid-operation warnings; an overflow shows as a non-finite error norm, which rejects the step.
_quiet = np.errstate(over="ignore", invalid="ignore")


def _terms(weights) -> tuple[tuple[int, float], ...]:
    """The nonzero (index, weight) pairs of one row of coefficients, in index order."""
    return tuple((i, float(w)) for i, w in enumerate(weights) if w != 0)


class _Sums:
    """Weighted sums of the rows of K, ``S[r] = Σ w·K[i]`` over the terms ``rows[r]``, built a column
    at a time as K fills: column j goes into every row that weighs it with one product and one
    addition per run of consecutive rows (a Runge–Kutta tableau has few runs per column), instead of
    two operations per term. Each row still gets its terms in index order, starting from −0.0
    (−0.0 + x is x for every x, ±0 and non-finite x included), so every sum has the bits of the
    products added one by one in tableau order."""

    def __init__(self, rows, columns: int):
        self.size = len(rows)
        plan = []
        for j in range(columns):
            runs: list[list] = []
            for r, terms in enumerate(rows):
                weight = dict(terms).get(j)
                if weight is None:
                    continue
                if runs and runs[-1][1] == r:
                    runs[-1][1] += 1
                    runs[-1][2].append(weight)
                else:
                    runs.append([r, r + 1, [weight]])
            plan.append(tuple((lo, hi, np.array(weights)[:, None]) for lo, hi, weights in runs))
        self.plan = tuple(plan)

    def start(self, n: int) -> np.ndarray:
        """Empty sums for states of n elements."""
        return np.full((self.size, n), -0.0)

    def add(self, S: np.ndarray, j: int, k_j: np.ndarray) -> None:
        """Add column j, the stage ``k_j``, to the sums that weigh it."""
        for lo, hi, weights in self.plan[j]:
            S[lo:hi] += weights * k_j

    def bind(self, S: np.ndarray) -> tuple:
        """Per column, its (rows of S, weights): ``add`` with the views made once, for a step's sums."""
        return tuple(tuple((S[lo:hi], weights) for lo, hi, weights in runs) for runs in self.plan)


def _add(bound, k_j: np.ndarray) -> None:
    """``_Sums.add`` of one column through its bound views."""
    for rows, weights in bound:
        rows += weights * k_j


def step_sums(a_terms, b_terms, error_terms, n_stages: int) -> _Sums:
    """The sums of one step: stages 1 … n_stages − 1 (row s − 1 for stage s), B, the error rows."""
    return _Sums((*a_terms[1:n_stages], b_terms, *error_terms), n_stages + 1)


def _sum_of_squares(x: np.ndarray) -> np.float64:
    # A numpy scalar, as scipy's are: IEEE results (inf, nan) where a Python float would raise.
    return np.add.reduce(x * x)


def _rms(x: np.ndarray) -> np.float64:
    """Root mean square of a 1-D array (scipy's ``norm``)."""
    return np.sqrt(_sum_of_squares(x) / x.size)


def _tolerances(rtol, atol, n: int):
    """scipy's checks: rtol raised to 100 eps with a warning; atol ≥ 0, a scalar or shape (n,)."""
    if np.any(rtol < 100 * EPS):
        warnings.warn("At least one element of `rtol` is too small. "
                      f"Setting `rtol = np.maximum(rtol, {100 * EPS})`.", stacklevel=4)
        rtol = np.maximum(rtol, 100 * EPS)
    atol = np.asarray(atol)
    if atol.ndim > 0 and atol.shape != (n,):
        raise ValueError("`atol` has wrong shape.")
    if np.any(atol < 0):
        raise ValueError("`atol` must be positive.")
    return rtol, atol


class PortableRungeKutta(OdeSolver):
    """An embedded explicit Runge–Kutta pair stepped like scipy's ``RungeKutta``.

    A subclass gives the tableau as nonzero terms: ``A_TERMS[s]`` and ``C[s]`` for every row of K
    (row ``n_stages`` is f(t + h, y_new) and has no terms; DOP853's dense-output stages follow
    it), ``B_TERMS``, ``ERROR_TERMS`` (the rows its error norm weighs K by), its error norm and
    interpolant. A step's sums are ``STEP_SUMS`` (``step_sums``): row s − 1 feeds stage s, then
    come B and the error rows.
    """

    order: int
    error_estimator_order: int
    n_stages: int
    C: tuple[float, ...]
    A_TERMS: tuple
    B_TERMS: tuple
    ERROR_TERMS: tuple
    STEP_SUMS: _Sums

    def __init__(self, fun, t0, y0, t_bound, max_step=np.inf, rtol=1e-3, atol=1e-6,
                 vectorized=False, first_step=None, **extraneous):
        if extraneous:
            warnings.warn("The following arguments have no effect for a chosen solver: "
                          f"{', '.join(f'`{x}`' for x in extraneous)}.", stacklevel=2)
        super().__init__(fun, t0, y0, t_bound, vectorized)
        if max_step <= 0:
            raise ValueError("`max_step` must be positive.")
        self.max_step = max_step
        self.rtol, self.atol = _tolerances(rtol, atol, self.n)
        self.y_old = None
        self.h_previous = None
        self.f = self.fun(self.t, self.y)
        if first_step is None:
            self.h_abs = self._initial_step()
        elif first_step <= 0:
            raise ValueError("`first_step` must be positive.")
        elif first_step > abs(t_bound - t0):
            raise ValueError("`first_step` exceeds bounds.")
        else:
            self.h_abs = first_step
        self.K = np.empty((len(self.C), self.n))
        self.S = self.STEP_SUMS.start(self.n)  # the sums of the step being tried
        self._columns, self._rows = self.STEP_SUMS.bind(self.S), list(self.S)
        self.error_exponent = -1 / (self.error_estimator_order + 1)

    @_quiet
    def _initial_step(self) -> float:
        """scipy's ``select_initial_step`` (Hairer–Nørsett–Wanner §II.4) [s]; one evaluation."""
        t0, y0, f0, direction = self.t, self.y, self.f, self.direction
        if self.n == 0:
            return np.inf
        interval = abs(self.t_bound - t0)
        if interval == 0.0:
            return 0.0
        scale = self.atol + np.abs(y0) * self.rtol
        d0, d1 = _rms(y0 / scale), _rms(f0 / scale)
        h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
        h0 = min(h0, interval)
        f1 = self.fun(t0 + h0 * direction, y0 + h0 * direction * f0)
        d2 = _rms((f1 - f0) / scale) / h0
        if d1 <= 1e-15 and d2 <= 1e-15:
            h1 = max(1e-6, h0 * 1e-3)
        else:
            h1 = float(power(0.01 / max(d1, d2), 1 / (self.error_estimator_order + 1)))
        return min(100 * h0, h1, interval, self.max_step)

    def _fill(self, sums: _Sums, S: np.ndarray, first: int, t: float, y: np.ndarray, h: float) -> None:
        """Add every column of K to ``sums``, evaluating the stages from ``first`` on of a step of
        h [s] from (t, y) into K first (stage ``first + r`` from row r of the sums)."""
        K = self.K
        for j in range(len(sums.plan)):
            if j >= first:
                K[j] = self.fun(t + self.C[j] * h, y + S[j - first] * h)
            sums.add(S, j, K[j])

    @_quiet
    def _step_impl(self):
        """One step: trial steps until the error norm is below 1, each rejection shrinking h."""
        t, y = self.t, self.y
        min_step = 10 * abs(np.nextafter(t, self.direction * np.inf) - t)
        if self.h_abs > self.max_step:
            h_abs = self.max_step
        elif self.h_abs < min_step:
            h_abs = min_step
        else:
            h_abs = self.h_abs
        rejected = False
        while True:
            if h_abs < min_step:
                return False, self.TOO_SMALL_STEP
            t_new = t + h_abs * self.direction
            if self.direction * (t_new - self.t_bound) > 0:
                t_new = self.t_bound
            h = t_new - t
            h_abs = abs(h)
            K, rows, columns, n_stages = self.K, self._rows, self._columns, self.n_stages
            K[0] = self.f
            self.S.fill(-0.0)
            for s in range(1, n_stages):
                _add(columns[s - 1], K[s - 1])
                K[s] = self.fun(t + self.C[s] * h, y + rows[s - 1] * h)
            _add(columns[n_stages - 1], K[n_stages - 1])
            y_new = y + h * rows[n_stages - 1]
            f_new = self.fun(t + h, y_new)
            K[n_stages] = f_new
            _add(columns[n_stages], f_new)
            scale = self.atol + np.maximum(np.abs(y), np.abs(y_new)) * self.rtol
            error = self._error_norm(h, scale)
            if error < 1:
                break
            h_abs *= max(MIN_FACTOR, SAFETY * power(float(error), self.error_exponent))
            rejected = True
        # power of a Python float: its faster path, the same bits
        factor = MAX_FACTOR if error == 0 else min(MAX_FACTOR, SAFETY * power(float(error), self.error_exponent))
        if rejected:
            factor = min(1, factor)
        self.h_previous, self.y_old = h, y
        self.t, self.y, self.f = t_new, y_new, f_new
        self.h_abs = h_abs * factor
        return True, None

    def _error_norm(self, h: float, scale: np.ndarray) -> float:
        raise NotImplementedError


class PortableRK45(PortableRungeKutta):
    """Dormand & Prince 1980 order 5(4) pair, scipy's ``RK45`` step for step."""

    order, error_estimator_order, n_stages = RK45.order, RK45.error_estimator_order, RK45.n_stages
    C = (*map(float, RK45.C), 1.0)
    A_TERMS = (*map(_terms, RK45.A), ())
    B_TERMS = _terms(RK45.B)
    ERROR_TERMS = (_terms(RK45.E),)
    STEP_SUMS = step_sums(A_TERMS, B_TERMS, ERROR_TERMS, n_stages)
    #: Terms of the columns of P: the interpolant's power-series coefficients (Shampine 1986).
    P_TERMS = tuple(map(_terms, RK45.P.T))
    DENSE_SUMS = _Sums(P_TERMS, n_stages + 1)

    def _error_norm(self, h, scale):
        return _rms(self.S[self.n_stages] * h / scale)

    @_quiet
    def _dense_output_impl(self):
        Q = self.DENSE_SUMS.start(self.n)
        self._fill(self.DENSE_SUMS, Q, len(self.C), self.t_old, self.y_old, self.h_previous)
        return PowerSeriesDenseOutput(self.t_old, self.t, self.y_old, list(Q))


class PortableDOP853(PortableRungeKutta):
    """Hairer–Nørsett–Wanner's DOP853 (§II.10), scipy's ``DOP853`` step for step."""

    order, error_estimator_order, n_stages = DOP853.order, DOP853.error_estimator_order, DOP853.n_stages
    C = (*map(float, DOP853.C), 1.0, *map(float, DOP853.C_EXTRA))
    A_TERMS = (*map(_terms, DOP853.A), (), *map(_terms, DOP853.A_EXTRA))
    B_TERMS = _terms(DOP853.B)
    ERROR_TERMS = (_terms(DOP853.E5), _terms(DOP853.E3))
    STEP_SUMS = step_sums(A_TERMS, B_TERMS, ERROR_TERMS, n_stages)
    D_TERMS = tuple(map(_terms, DOP853.D))
    #: The interpolant's sums: its 3 extra stages' rows, then D's.
    DENSE_SUMS = _Sums(A_TERMS[n_stages + 1:] + D_TERMS, len(C))

    def _error_norm(self, h, scale):
        """The 5th-order estimate, damped where the 3rd-order one is much larger (§II.10)."""
        err5 = _sum_of_squares(self.S[self.n_stages] / scale)
        err3 = _sum_of_squares(self.S[self.n_stages + 1] / scale)
        if err5 == 0 and err3 == 0:
            return 0.0
        return abs(h) * err5 / np.sqrt((err5 + 0.01 * err3) * scale.size)

    @_quiet
    def _dense_output_impl(self):
        """The 7th-order interpolant; its 3 extra stages are evaluations counted in ``nfev``."""
        K, h, extra = self.K, self.h_previous, self.n_stages + 1
        S = self.DENSE_SUMS.start(self.n)
        self._fill(self.DENSE_SUMS, S, extra, self.t_old, self.y_old, h)
        delta_y = self.y - self.y_old
        F = [delta_y, h * K[0] - delta_y, 2 * delta_y - h * (self.f + K[0])]
        F += [h * d for d in S[len(self.C) - extra:]]
        return NestedDenseOutput(self.t_old, self.t, self.y_old, F)


class PowerSeriesDenseOutput(DenseOutput):
    """y(t) = y_old + h Σ_j Q[j] x^(j+1), x = (t − t_old)/h: the RK45 interpolant."""

    #: Many times at once give the bits of each time alone (the same operations, element-wise).
    batched = True

    def __init__(self, t_old, t, y_old, Q):
        super().__init__(t_old, t)
        self.h, self.y_old, self.Q = t - t_old, y_old, Q

    @_quiet
    def _call_impl(self, t):
        x = (t - self.t_old) / self.h
        Q, y_old = self.Q, self.y_old
        if t.ndim:  # one column per time
            x, Q, y_old = x[None, :], [q[:, None] for q in Q], y_old[:, None]
        x_k = x
        total = Q[0] * x_k
        for q in Q[1:]:
            x_k = x_k * x
            total += q * x_k
        return self.h * total + y_old


class NestedDenseOutput(DenseOutput):
    """y(t) = y_old + x(F0 + (1 − x)(F1 + x(F2 + (1 − x)(F3 + …)))): the DOP853 interpolant."""

    #: Many times at once give the bits of each time alone (the same operations, element-wise).
    batched = True

    def __init__(self, t_old, t, y_old, F):
        super().__init__(t_old, t)
        self.h, self.y_old, self.F = t - t_old, y_old, F

    @_quiet
    def _call_impl(self, t):
        x = (t - self.t_old) / self.h
        if t.ndim:  # one row per time, transposed at the end
            x = x[:, None]
            y = np.zeros((len(x), len(self.y_old)))
            y += self.F[-1]
        else:  # one time (a frame): Python floats, and the sum's start 0.0 + F[-1] in one operation
            x = float(x)
            y = self.F[-1] + 0.0
        y *= x
        one_minus_x = 1 - x
        for i, f in enumerate(self.F[-2::-1], start=1):
            y += f
            y *= x if i % 2 == 0 else one_minus_x
        y += self.y_old
        return y.T
