"""The scene format, version 1: pydantic models that are the single source of truth.

``schemas/scene.schema.json`` is generated from these models (``pbmsim schema``) and a test fails
when the committed copy is stale. Every model forbids unknown keys and is strict (no silent
conversion of strings to numbers). Units are SI and are stated in every description.

Checks that need the whole scene (vector lengths against ``dim``, names, selectors, expressions)
are done when the scene is built, where positions are still known: see ``pbmsim.model.build``.

The models live by topic (``spec_base``: value types; ``run_specs``, ``particle_specs``,
``force_specs``, ``wall_specs``, ``event_specs``); this module holds the root ``SceneSpec`` and
names every model of the format (``__all__``), so callers reach them all as ``spec.X``.
"""

from typing import Annotated, Literal

from pydantic import ConfigDict, Field

from pbmsim.scene.event_specs import (
    AtEvent,
    AttachEvent,
    CreateEvent,
    DetachEvent,
    DragEvent,
    EnableEvent,
    EventSpec,
    NailEvent,
    PathKeySpec,
    ReleaseEvent,
    SetEvent,
)
from pbmsim.scene.force_specs import (
    DragSpec,
    ExpressionFieldSpec,
    FieldBase,
    FieldSpec,
    ForceBase,
    ForceSpec,
    GravitySpec,
    RadialFieldSpec,
    SpringSpec,
    TargetedForce,
    UniformFieldSpec,
    VortexFieldSpec,
    WindFieldSpec,
)
from pbmsim.scene.particle_specs import (
    ChainSpec,
    DefaultsSpec,
    GeneratorSpec,
    GridSpec,
    ParticleSpec,
    SpringChoice,
    SpringDefaultsSpec,
    SpringParamsSpec,
)
from pbmsim.scene.run_specs import RTOL_FLOOR, CheckSpec, OutputSpec, SolverSpec
from pbmsim.scene.spec_base import (
    Finite,
    Identifier,
    Name,
    NonNegative,
    Positive,
    Selection,
    Selector,
    Spec,
    Vector,
    WholeNumber,
    empty_list,
)
from pbmsim.scene.wall_specs import WallSpec

__all__ = [
    "SceneSpec",
    # value types
    "Finite", "Identifier", "Name", "NonNegative", "Positive", "Selection", "Selector", "Spec", "Vector",
    "WholeNumber",
    # run settings
    "RTOL_FLOOR", "CheckSpec", "OutputSpec", "SolverSpec",
    # particles and generators
    "ChainSpec", "DefaultsSpec", "GeneratorSpec", "GridSpec", "ParticleSpec", "SpringChoice",
    "SpringDefaultsSpec", "SpringParamsSpec",
    # forces
    "DragSpec", "ExpressionFieldSpec", "FieldBase", "FieldSpec", "ForceBase", "ForceSpec", "GravitySpec",
    "RadialFieldSpec", "SpringSpec", "TargetedForce", "UniformFieldSpec", "VortexFieldSpec", "WindFieldSpec",
    # walls
    "WallSpec",
    # events
    "AtEvent", "AttachEvent", "CreateEvent", "DetachEvent", "DragEvent", "EnableEvent", "EventSpec",
    "NailEvent", "PathKeySpec", "ReleaseEvent", "SetEvent",
]


class SceneSpec(Spec):
    """A pbmsim scene: particles, the forces between them, and how to run it."""

    model_config = ConfigDict(
        extra="forbid",
        strict=True,
        frozen=True,  # a loaded scene is what its bytes say: change it by `set=` or --set, not in place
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
    particles: list[ParticleSpec] = Field(default_factory=empty_list)
    generators: list[GeneratorSpec] = Field(default_factory=empty_list)
    forces: list[ForceSpec] = Field(default_factory=empty_list)
    walls: list[WallSpec] = Field(default_factory=empty_list)
    events: list[EventSpec] = Field(default_factory=empty_list, description="The timeline, in any order.")
    check: CheckSpec = Field(default_factory=CheckSpec, description="Tolerances for golden-log checks.")
