"""The walls of a scene: planes particles bounce off and rest on."""

from typing import Annotated

from pydantic import Field

from pbmsim.scene.spec_base import Name, NonNegative, Positive, Selection, Spec, Vector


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
