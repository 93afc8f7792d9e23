"""Particles, the generators that make many at once (chains, grids), and their defaults."""

from typing import Annotated, Literal, Union

from pydantic import Field

from pbmsim.scene.spec_base import Name, NonNegative, Positive, Selector, Spec, Vector, empty_list


class SpringDefaultsSpec(Spec):
    ks: NonNegative = Field(100.0, description="Default spring stiffness [N/m].")
    kd: NonNegative = Field(0.0, description="Default spring damping [N*s/m].")


class DefaultsSpec(Spec):
    """Values used wherever a particle or spring does not give its own."""

    mass: Positive = Field(1.0, description="Default particle mass [kg].")
    spring: SpringDefaultsSpec = Field(default_factory=SpringDefaultsSpec)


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
        default_factory=empty_list, description="Members to nail, e.g. `NAME[0]`, `NAME[-1]`."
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
        default_factory=empty_list, description="Members to nail, e.g. `NAME[0,-1]`, `NAME[*,-1]`."
    )


GeneratorSpec = Annotated[Union[ChainSpec, GridSpec], Field(discriminator="type")]
