"""The base of every configuration section: frozen, no unknown keys, strict values.

No infinite or NaN float anywhere (``allow_inf_nan=False``), and no boolean where an integer
goes: pydantic's lax mode reads ``steps: true`` as 1, which is never what a user meant.
"""

from __future__ import annotations

import types
import typing
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationInfo, field_validator


class Section(BaseModel):
    """Base of every configuration section: frozen, no unknown keys, strict values: no
    infinite or NaN float, no boolean where an integer goes (``steps: true`` is not 1)."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    @field_validator("*", mode="before")
    @classmethod
    def _no_bool_for_int(cls, value: Any, info: ValidationInfo) -> Any:
        name = info.field_name
        if isinstance(value, bool) and name and _integer_field(cls.model_fields[name].annotation):
            raise ValueError(f"expected an integer, found the boolean {value}")
        return value


def _integer_field(annotation: Any) -> bool:
    """Whether a field's type is ``int`` (or ``int | None``)."""
    if annotation is int:
        return True
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return int in typing.get_args(annotation) and bool not in typing.get_args(annotation)
    return False
