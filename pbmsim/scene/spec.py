"""The scene format, version 1: pydantic models that are the single source of truth.

``schemas/scene.schema.json`` is generated from these models (``pbmsim schema``) and a test fails
when the committed copy is stale. Every model forbids unknown keys and is strict (no silent
conversion of strings to numbers). Units are SI and are stated in every description.

Checks that need the whole scene (vector lengths against ``dim``, names, selectors, expressions)
are done when the scene is built, where positions are still known: see ``pbmsim.engine.build``.
"""

from __future__ import annotations

from typing import Annotated, Literal, Union

import sys

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field

from pbmsim.solvers import METHOD_NAMES

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Vector = Annotated[
    list[Finite],
    Field(min_length=2, max_length=3, description="A vector with exactly `dim` components."),
]
Name = Annotated[
    str,
    Field(
        pattern=r"^[A-Za-z_][A-Za-z0-9_\-]{0,63}$",
        description="A name: a letter or '_' then letters, digits, '_' or '-' (at most 64).",
    ),
]
Selector = Annotated[
    str,
    Field(
        max_length=200,
        description=(
            "Particles by name: `bob` (a particle), `rope` or `rope[*]` (a whole group), `rope[0]`, "
            "`rope[-1]`, `rope[2:5]` (chain members), `cloth[3,4]`, `cloth[0,*]`, `cloth[*,-1]` "
            "(grid members), or `*` (every particle)."
        ),
    ),
]
Selection = Union[Selector, list[Selector]]
Identifier = Annotated[
    str,
    Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]{0,63}$", description="A name usable in expressions."),
]


def _whole_number(value):
    # Literal[1] would accept True and 1.0 (they equal 1); a format version or dim is neither.
    if isinstance(value, (bool, float)):
        raise ValueError("must be a whole number")
    return value


WholeNumber = BeforeValidator(_whole_number)


#: The smallest relative tolerance the adaptive methods can meet: 100 float64 round-offs (scipy's
#: solvers raise a smaller one to it, with a warning).
RTOL_FLOOR = 100 * sys.float_info.epsilon


def _meetable_rtol(value: float) -> float:
    if value < RTOL_FLOOR:
        raise ValueError(f"must be at least {RTOL_FLOOR:.5g}, the smallest tolerance float64 arithmetic can meet "
                         "(100 round-offs)")
    return value


class Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


# ----------------------------------------------------------------------------------------------
# Run settings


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


class SpringDefaultsSpec(Spec):
    ks: NonNegative = Field(100.0, description="Default spring stiffness [N/m].")
    kd: NonNegative = Field(0.0, description="Default spring damping [N*s/m].")


class DefaultsSpec(Spec):
    """Values used wherever a particle or spring does not give its own."""

    mass: Positive = Field(1.0, description="Default particle mass [kg].")
    spring: SpringDefaultsSpec = Field(default_factory=SpringDefaultsSpec)


# ----------------------------------------------------------------------------------------------
# Particles and generators


class ParticleSpec(Spec):
    """One Newtonian particle: position, velocity, mass (the notes' x, v, m)."""

    name: Name
    x: Vector = Field(description="Initial position [m].")
    v: Vector | None = Field(None, description="Initial velocity [m/s]; zero when omitted.")
    mass: Positive | None = Field(None, description="Mass [kg]; `defaults.mass` when omitted.")
    fixed: bool = Field(False, description="A nail: infinite mass, never moves (its velocity must be zero).")


class SpringParamsSpec(Spec):
    ks: NonNegative | None = Field(None, description="Stiffness [N/m]; `defaults.spring.ks` when omitted.")
    kd: NonNegative | None = Field(None, description="Damping [N*s/m]; `defaults.spring.kd` when omitted.")


SpringChoice = Annotated[
    Union[bool, SpringParamsSpec],
    Field(description="`true` (default stiffness and damping), `false` (none), or `{ks, kd}`."),
]


class ChainSpec(Spec):
    """`n` particles evenly spaced from `start` to `end`, consecutive ones joined by springs.

    Members are named `NAME[0]` … `NAME[n-1]`."""

    type: Literal["chain"]
    name: Name
    n: int = Field(ge=2, description="Number of particles.")
    start: Vector = Field(description="Position of the first particle [m].")
    end: Vector = Field(description="Position of the last particle [m].")
    mass: Positive | None = Field(None, description="Mass of each particle [kg].")
    ks: NonNegative | None = Field(None, description="Spring stiffness [N/m].")
    kd: NonNegative | None = Field(None, description="Spring damping [N*s/m].")
    rest: NonNegative | None = Field(
        None, description="Rest length of each spring [m]; the initial spacing when omitted."
    )
    pin: list[Selector] = Field(
        default_factory=list, description="Members to nail, e.g. `NAME[0]`, `NAME[-1]`."
    )


class GridSpec(Spec):
    """A cloth of nx x ny particles spanning a parallelogram, joined by springs.

    Particle `NAME[i,j]` sits at origin + i/(nx-1)*along_i + j/(ny-1)*along_j. Structural springs
    join direct neighbours, shear springs diagonal neighbours, bend springs every second particle
    along i and j. Rest lengths are the initial distances."""

    type: Literal["grid"]
    name: Name
    nx: int = Field(ge=2, description="Particles along i.")
    ny: int = Field(ge=2, description="Particles along j.")
    origin: Vector = Field(description="Position of `NAME[0,0]` [m].")
    along_i: Vector = Field(description="Vector from `NAME[0,0]` to `NAME[nx-1,0]` [m].")
    along_j: Vector = Field(description="Vector from `NAME[0,0]` to `NAME[0,ny-1]` [m].")
    mass: Positive | None = Field(None, description="Mass of each particle [kg].")
    structural: SpringChoice = True
    shear: SpringChoice = False
    bend: SpringChoice = False
    pin: list[Selector] = Field(
        default_factory=list, description="Members to nail, e.g. `NAME[0,-1]`, `NAME[*,-1]`."
    )


GeneratorSpec = Annotated[Union[ChainSpec, GridSpec], Field(discriminator="type")]


# ----------------------------------------------------------------------------------------------
# Forces


class ForceBase(Spec):
    name: Name | None = Field(None, description="Optional name of this force (unique among forces).")


class TargetedForce(ForceBase):
    applies_to: Selection = Field("*", description="The particles this force acts on (default: all).")


class GravitySpec(TargetedForce):
    """Constant gravity, f = m g."""

    type: Literal["gravity"]
    g: Vector | None = Field(
        None, description="Acceleration of gravity [m/s^2]; 9.81 along -y when omitted."
    )


class DragSpec(TargetedForce):
    """Viscous drag, f = -k v."""

    type: Literal["drag"]
    k: NonNegative = Field(description="Drag coefficient [N*s/m].")


class SpringSpec(ForceBase):
    """A damped spring between two particles (the notes' law).

    f_a = -[ks(|dx| - r) + kd (dv.dx)/|dx|] dx/|dx|, f_b = -f_a with dx = x_a - x_b. A spring with
    rest length 0 uses the linear form f_a = -ks dx - kd dv, its exact limit."""

    type: Literal["spring"]
    a: Selector = Field(description="First end: exactly one particle.")
    b: Selector = Field(description="Second end: exactly one particle.")
    ks: NonNegative | None = Field(None, description="Stiffness [N/m]; `defaults.spring.ks` when omitted.")
    kd: NonNegative | None = Field(None, description="Damping [N*s/m]; `defaults.spring.kd` when omitted.")
    rest: NonNegative | None = Field(
        None, description="Rest length [m]; the initial distance when omitted."
    )


class FieldBase(TargetedForce):
    type: Literal["field"]
    mass_scaled: bool = Field(
        False,
        description="Multiply the field by each particle's mass (the field is then an acceleration [m/s^2]).",
    )


class UniformFieldSpec(FieldBase):
    """A constant force, f = F."""

    kind: Literal["uniform"]
    force: Vector = Field(description="The force [N] (an acceleration [m/s^2] when mass_scaled).")


class RadialFieldSpec(FieldBase):
    """A central field, f = strength * d / (|d|^2 + core^2)^((falloff+1)/2) with d = x - center.

    strength > 0 repels, < 0 attracts; falloff 2 is an inverse-square law."""

    kind: Literal["radial"]
    center: Vector = Field(description="Centre of the field [m].")
    strength: Finite = Field(description="Strength [N*m^falloff]; negative attracts.")
    falloff: Finite = Field(
        2.0, description="Exponent of the distance law (dimensionless): 2 inverse-square, -1 linear (a harmonic trap)."
    )
    core: NonNegative = Field(0.0, description="Softening radius [m] that keeps the field finite at the centre.")


class VortexFieldSpec(FieldBase):
    """A swirl around an axis, f = strength * (axis x d) / (|d_perp|^2 + core^2)^(falloff/2).

    d is x - center and d_perp its part normal to the axis. falloff 0 turns like a rigid body, 1
    gives a constant tangential force, 2 a free (1/r) vortex."""

    kind: Literal["vortex"]
    center: Vector = Field(description="A point on the axis [m].")
    axis: Vector | None = Field(
        None, description="Axis direction (normalized here); +z when omitted; not allowed in 2-D (always +z)."
    )
    strength: Finite = Field(description="Strength [N*m^(falloff-1)]; positive turns counter-clockwise about the axis.")
    falloff: NonNegative = Field(1.0, description="Exponent of the distance law (dimensionless).")
    core: NonNegative = Field(0.0, description="Softening radius [m].")


class WindFieldSpec(FieldBase):
    """A sinusoidal wind, f = amplitude * sin(omega t + phase)."""

    kind: Literal["wind"]
    amplitude: Vector = Field(description="Amplitude F0 [N].")
    omega: Finite = Field(description="Angular frequency [rad/s].")
    phase: Finite = Field(0.0, description="Phase [rad].")


class ExpressionFieldSpec(FieldBase):
    """A force given by expressions over x, y, z, vx, vy, vz [m, m/s], t [s], m [kg] and params.

    Allowed: numbers, + - * / % **, comparisons, and/or/not, `a if c else b`, and the functions
    sin cos tan arcsin arccos arctan arctan2 sinh cosh tanh exp log log10 log2 sqrt abs floor ceil
    sign hypot minimum maximum where clip. `**` takes a number or a param (|p| <= 64) as exponent."""

    kind: Literal["expression"]
    # The length is checked when the scene is built, against the limit `expression_chars`
    # (500 characters by default, configurable: see docs/limits.md), so it is not in the schema.
    fx: str = Field("0", description="Force along x [N]; at most 500 characters unless the limit expression_chars is raised.")
    fy: str = Field("0", description="Force along y [N]; at most 500 characters unless the limit expression_chars is raised.")
    fz: str | None = Field(None, description="Force along z [N] (3-D only); at most 500 characters unless the limit expression_chars is raised.")
    params: dict[Identifier, Finite] = Field(
        default_factory=dict, description="Named constants the expressions may use."
    )


FieldSpec = Annotated[
    Union[UniformFieldSpec, RadialFieldSpec, VortexFieldSpec, WindFieldSpec, ExpressionFieldSpec],
    Field(discriminator="kind"),
]
ForceSpec = Annotated[Union[GravitySpec, DragSpec, SpringSpec, FieldSpec], Field(discriminator="type")]


# ----------------------------------------------------------------------------------------------
# Walls


class WallSpec(Spec):
    """A plane wall: the half-space behind the plane through `point` with normal `normal` is solid.

    A particle reaching the plane while heading in bounces: V' = V_T - k_r V_N, at the collision
    time inside the step. A particle on the plane, not moving across it and pushed into it rests
    on it: the wall cancels the normal part of the force (F' = F_T) and Coulomb friction acts."""

    name: Name | None = Field(None, description="Optional name of this wall (unique among walls).")
    point: Vector = Field(description="A point on the plane [m].")
    normal: Vector = Field(description="Normal pointing to the free side; normalized here; not zero.")
    restitution: Annotated[float, Field(ge=0, le=1)] = Field(
        1.0, description="Coefficient of restitution k_r (dimensionless, 0 to 1)."
    )
    friction: NonNegative = Field(0.0, description="Kinetic Coulomb friction coefficient mu_k (dimensionless).")
    static_friction: NonNegative | None = Field(
        None, description="Static friction coefficient mu_s (dimensionless); `friction` when omitted."
    )
    epsilon: Positive | None = Field(
        None,
        description="Contact tolerance [m]: a particle this close counts as on the wall; 1e-9 of the scene's size when omitted.",
    )
    rest_speed: Positive | None = Field(
        None,
        description=(
            "Normal speed [m/s] below which a bounce ends in resting contact (the Zeno switch); "
            "when omitted, 2*a*h with a the normal acceleration pressing the particle in and h the step."
        ),
    )
    applies_to: Selection = Field("*", description="The particles this wall stops (default: all).")


# ----------------------------------------------------------------------------------------------
# The timeline: the notes' interactive operations (create, attach, drag, nail) at exact times


class AtEvent(Spec):
    at: Annotated[float, Field(ge=0, allow_inf_nan=False)] = Field(
        description="Time of the event [s]; the run lands exactly on it (a shorter step if needed)."
    )


class CreateEvent(AtEvent):
    """Add a particle, or a whole generator group, with the state it is given."""

    kind: Literal["create"]
    particle: ParticleSpec | None = Field(None, description="The particle to create.")
    generator: GeneratorSpec | None = Field(None, description="A chain or grid to create.")


class AttachEvent(AtEvent):
    """Add a named spring between two particles."""

    kind: Literal["attach"]
    spring: Name = Field(description="Name of the new spring (for a later `detach`).")
    a: Selector = Field(description="First end: exactly one particle.")
    b: Selector = Field(description="Second end: exactly one particle.")
    ks: NonNegative | None = Field(None, description="Stiffness [N/m]; `defaults.spring.ks` when omitted.")
    kd: NonNegative | None = Field(None, description="Damping [N*s/m]; `defaults.spring.kd` when omitted.")
    rest: NonNegative | None = Field(None, description="Rest length [m]; the distance at the event when omitted.")


class DetachEvent(AtEvent):
    """Remove a named spring (a `spring` force with a name, or one made by `attach`)."""

    kind: Literal["detach"]
    spring: Name = Field(description="Name of the spring to remove.")


class NailEvent(AtEvent):
    """Fix particles where they are (or move them to `point`) with zero velocity."""

    kind: Literal["nail"]
    particle: Selection = Field(description="The particles to nail.")
    point: Vector | None = Field(None, description="Where to nail a single particle [m]; where it is when omitted.")


class ReleaseEvent(AtEvent):
    """Free nailed particles, with zero velocity or `v`."""

    kind: Literal["release"]
    particle: Selection = Field(description="The particles to free.")
    v: Vector | None = Field(None, description="Velocity after release [m/s]; zero when omitted.")


class PathKeySpec(Spec):
    t: Annotated[float, Field(ge=0, allow_inf_nan=False)] = Field(description="Time of this key [s].")
    x: Vector = Field(description="Target position at that time [m].")


class DragEvent(Spec):
    """The notes' mouse spring: f = -ks (x - p(t)) - kd (v - p'(t)) between a particle and a
    target moving along a path (linear between keys, held before the first and after the last),
    active from `from` until `until`."""

    model_config = ConfigDict(extra="forbid", strict=True, populate_by_name=True)

    kind: Literal["drag"]
    start: Annotated[float, Field(ge=0, allow_inf_nan=False)] = Field(alias="from", description="Start [s].")
    until: Annotated[float, Field(gt=0, allow_inf_nan=False)] = Field(description="End [s].")
    particle: Selector = Field(description="The dragged particle.")
    ks: NonNegative = Field(description="Mouse spring stiffness [N/m].")
    kd: NonNegative = Field(0.0, description="Damping on the velocity relative to the target [N*s/m].")
    path: list[PathKeySpec] = Field(min_length=1, description="Target keys (t, x), in increasing t.")


class SetEvent(AtEvent):
    """Change parameters of a named force or wall, e.g. `{g: [0, -5]}` or `{restitution: 0.3}`."""

    kind: Literal["set"]
    target: Name = Field(description="Name of a force or a wall.")
    values: dict[str, object] = Field(description="Fields to change, as in the force's or wall's own entry.")


class EnableEvent(AtEvent):
    """Switch a named force on (`enable`) or off (`disable`)."""

    kind: Literal["enable", "disable"]
    force: Name = Field(description="Name of the force.")


EventSpec = Annotated[
    Union[CreateEvent, AttachEvent, DetachEvent, NailEvent, ReleaseEvent, DragEvent, SetEvent, EnableEvent],
    Field(discriminator="kind"),
]


# ----------------------------------------------------------------------------------------------
# Golden checks


class CheckSpec(Spec):
    """Tolerances for `pbmsim check`: a frame value a matches its golden b when
    |a - b| <= atol + rtol * |b|. The defaults demand bit-identical frames."""

    atol: NonNegative = Field(0.0, description="Absolute tolerance [m for positions, m/s for velocities].")
    rtol: NonNegative = Field(0.0, description="Relative tolerance (dimensionless).")


# ----------------------------------------------------------------------------------------------
# The scene


class SceneSpec(Spec):
    """A pbmsim scene: particles, the forces between them, and how to run it."""

    model_config = ConfigDict(
        extra="forbid",
        strict=True,
        title="pbmsim scene",
        json_schema_extra={"additionalProperties": False},
    )

    version: Annotated[Literal[1], WholeNumber] = Field(description="Scene format version; must be 1.")
    name: Name = Field(description="Scene name; the default log is `<name>.mcap`.")
    description: str = Field("", max_length=10_000, description="Free text.")
    dim: Annotated[Literal[2, 3], WholeNumber] = Field(3, description="Number of spatial dimensions.")
    duration: Positive = Field(description="Simulated time [s].")
    solver: SolverSpec
    output: OutputSpec = Field(default_factory=OutputSpec)
    defaults: DefaultsSpec = Field(default_factory=DefaultsSpec)
    particles: list[ParticleSpec] = Field(default_factory=list)
    generators: list[GeneratorSpec] = Field(default_factory=list)
    forces: list[ForceSpec] = Field(default_factory=list)
    walls: list[WallSpec] = Field(default_factory=list)
    events: list[EventSpec] = Field(default_factory=list, description="The timeline, in any order.")
    check: CheckSpec = Field(default_factory=CheckSpec, description="Tolerances for golden-log checks.")
