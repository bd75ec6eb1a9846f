"""What every file section shares: the strict, frozen base model and the field types."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

#: finite (a duration, step or time of inf or nan is always a mistake)
PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Vector = list[float]
ScalarOrVector = float | list[float]
Matrix = list[list[float]]
_Pair = Field(min_length=2, max_length=2)


class Section(BaseModel):
    """A table of a file (scenario or campaign): unknown keys are errors, values are not
    coerced (strict), and a loaded file is immutable."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)
