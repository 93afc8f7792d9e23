"""The forces of a scene: gravity, drag, springs and fields (built-in kinds and expressions)."""

from typing import Annotated, Literal, Union

from pydantic import Field

from pbmsim.scene.spec_base import Finite, Identifier, Name, NonNegative, Selection, Selector, Spec, Vector, empty_dict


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
        default_factory=empty_dict, description="Named constants the expressions may use."
    )


FieldSpec = Annotated[
    Union[UniformFieldSpec, RadialFieldSpec, VortexFieldSpec, WindFieldSpec, ExpressionFieldSpec],
    Field(discriminator="kind"),
]
ForceSpec = Annotated[Union[GravitySpec, DragSpec, SpringSpec, FieldSpec], Field(discriminator="type")]
