"""The timeline: the notes' interactive operations (create, attach, drag, nail) at exact times."""

from typing import Annotated, Literal, Union

from pydantic import ConfigDict, Field

from pbmsim.scene.particle_specs import GeneratorSpec, ParticleSpec
from pbmsim.scene.spec_base import Name, NonNegative, Selection, Selector, Spec, Vector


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

    model_config = ConfigDict(extra="forbid", strict=True, populate_by_name=True, frozen=True)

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
