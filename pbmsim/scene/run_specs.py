"""The run settings of a scene: how to integrate it, what its log records, how it is checked."""

import sys
from typing import Annotated, Literal

from pydantic import AfterValidator, Field

from pbmsim.scene.spec_base import NonNegative, Positive, Spec
from pbmsim.solvers import METHOD_NAMES

#: The smallest relative tolerance the adaptive methods can meet: 100 float64 round-offs (scipy's
#: solvers raise a smaller one to it, with a warning).
RTOL_FLOOR = 100 * sys.float_info.epsilon


def _meetable_rtol(value: float) -> float:
    if value < RTOL_FLOOR:
        raise ValueError(f"must be at least {RTOL_FLOOR:.5g}, the smallest tolerance float64 arithmetic can meet "
                         "(100 round-offs)")
    return value


class SolverSpec(Spec):
    """How to integrate the equations of motion."""

    method: Literal[METHOD_NAMES] = Field(
        "symplectic_euler",
        description=(
            "Fixed-step (need `dt`): `euler` (forward, order 1), `midpoint` (RK2, order 2), `rk4` "
            "(classic Runge-Kutta, order 4), `symplectic_euler` (semi-implicit, order 1, bounded "
            "energy), `verlet` (velocity Verlet, order 2, bounded energy), `implicit_euler` "
            "(linearized backward Euler of Baraff & Witkin 1998, order 1, unconditionally stable). "
            "Adaptive (take `rtol`, `atol`): `rk45`, `dop853` (explicit), `radau`, `bdf` (stiff, "
            "with the analytic sparse Jacobian)."
        ),
    )
    dt: Positive | None = Field(
        None, description="Step size [s] of a fixed-step method (required for them). The last step before a frame or event is shortened to land on it."
    )
    rtol: Annotated[Positive, AfterValidator(_meetable_rtol)] = Field(
        1e-6,
        description=f"Relative tolerance of an adaptive method; at least {RTOL_FLOOR:.5g} (100 float64 round-offs).",
        json_schema_extra={"minimum": RTOL_FLOOR},
    )
    atol: Positive = Field(1e-9, description="Absolute tolerance of an adaptive method [m, m/s].")
    max_step: Positive | None = Field(None, description="Largest internal step of an adaptive method [s].")
    backend: Literal["auto", "numpy", "compiled"] = Field(
        "auto",
        description=(
            "Where forces are evaluated: `numpy` (always available), `compiled` (numba kernels, "
            "`pip install \"pbmsim[fast]\"`; falls back to numpy with a warning when numba is "
            "missing), or `auto`: compiled when numba is installed and (particles + springs) x steps "
            "exceeds 3e7, numpy otherwise. Both give bit-identical results; the log records which ran."
        ),
    )


class OutputSpec(Spec):
    """What the log records."""

    interval: Positive = Field(
        0.01,
        description=(
            "Time between state frames [s], independent of `dt`. Frames are written at k*interval "
            "for every k with k*interval < duration, and at `duration`."
        ),
    )
    diagnostics: bool = Field(True, description="Write energies and momentum with every frame.")
    viz: bool = Field(False, description="Also write Foxglove visualization channels, as `pbmsim run --viz` does.")


class CheckSpec(Spec):
    """Tolerances for `pbmsim check`: a frame value a matches its golden b when
    |a - b| <= atol + rtol * |b|. The defaults demand bit-identical frames."""

    atol: NonNegative = Field(0.0, description="Absolute tolerance [m for positions, m/s for velocities].")
    rtol: NonNegative = Field(0.0, description="Relative tolerance (dimensionless).")
