"""The value types of the scene format and the strict model every part of it is built on.

Every model forbids unknown keys and is strict (no silent conversion of strings to numbers).

The modules of the models take their annotations as objects, not ``from __future__ import
annotations`` strings, which pydantic would evaluate one by one when it builds each model (that
building is most of what loading a scene costs at start-up).
"""

from typing import Annotated, Union

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field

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


# Default factories of Python's own: pydantic reads a default factory's signature to learn whether
# it takes the validated data, and the signature of the builtin ``list`` or ``dict`` is parsed
# from text (about a millisecond each); a function's is at hand.
def empty_list() -> list:
    """A new empty list: the default of a list field."""
    return []


def empty_dict() -> dict:
    """A new empty mapping: the default of a mapping field."""
    return {}


class Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)
