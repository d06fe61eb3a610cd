"""Strict reading of a JSON document into typed records, one field at a time.

A :class:`Fields` is one JSON object of a file, with the dotted path of where it sits
(``phrases[2].metrics``). Each accessor returns the field as its type or raises a
:class:`~cc_motiongen.errors.DataError` naming the file, the key (its whole path), what was
expected and what was found. Strict JSON has no NaN: the writers store a non-finite float as
``null``, so a ``null`` where a number must be is read back as NaN (:meth:`Fields.number`) and
where a number may be absent as None (:meth:`Fields.optional_number`).

The JSON values a record keeps as they are (a settings section as stored) are :data:`Scalar`
mappings: text, numbers, booleans and null, never nested. A JSON integer where a number is
read stays an integer, so a record read back is written back to the same bytes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

from cc_motiongen.errors import DataError

Scalar = str | int | float | bool | None
ScalarMap = Mapping[str, Scalar]


def _found(value: object) -> str:
    return f"{type(value).__name__} {value!r}"[:60]


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


class Fields:
    """One JSON object of ``file`` at ``where`` (empty at the top), read field by field."""

    def __init__(self, doc: object, file: str | Path, where: str = "") -> None:
        if not isinstance(doc, dict):
            raise DataError(
                "a JSON object is expected here",
                file=file,
                key=where or None,
                expected="an object",
                found=_found(doc),
            )
        self.doc: dict[str, object] = doc
        self.file = file
        self.where = where

    def key(self, name: str) -> str:
        """The dotted path of field ``name``."""
        return f"{self.where}.{name}" if self.where else name

    def fail(self, name: str, expected: str, found: str, why: str = "") -> DataError:
        """The error of field ``name``: the file, its path, what was expected and found."""
        message = why or "a field is missing or of the wrong type"
        return DataError(
            message, file=self.file, key=self.key(name), expected=expected, found=found
        )

    def has(self, name: str) -> bool:
        return name in self.doc

    def raw(self, name: str, expected: str) -> object:
        """The value of ``name`` as JSON holds it (absent: an error naming ``expected``)."""
        if name not in self.doc:
            raise self.fail(name, expected, "absent")
        return self.doc[name]

    def _typed(self, name: str, expected: str, ok: bool, value: object) -> None:
        if not ok:
            raise self.fail(name, expected, _found(value))

    def text(self, name: str) -> str:
        value = self.raw(name, "text")
        self._typed(name, "text", isinstance(value, str), value)
        assert isinstance(value, str)
        return value

    def optional_text(self, name: str) -> str | None:
        value = self.raw(name, "text or null")
        self._typed(name, "text or null", value is None or isinstance(value, str), value)
        return None if value is None else str(value)

    def flag(self, name: str) -> bool:
        value = self.raw(name, "true or false")
        self._typed(name, "true or false", isinstance(value, bool), value)
        return bool(value)

    def optional_flag(self, name: str) -> bool | None:
        value = self.raw(name, "true, false or null")
        self._typed(name, "true, false or null", value is None or isinstance(value, bool), value)
        return None if value is None else bool(value)

    def integer(self, name: str) -> int:
        value = self.raw(name, "an integer")
        ok = isinstance(value, int) and not isinstance(value, bool)
        self._typed(name, "an integer", ok, value)
        assert isinstance(value, int)
        return value

    def optional_integer(self, name: str) -> int | None:
        value = self.raw(name, "an integer or null")
        ok = value is None or (isinstance(value, int) and not isinstance(value, bool))
        self._typed(name, "an integer or null", ok, value)
        return None if value is None else int(value)  # type: ignore[call-overload]

    def number(self, name: str) -> float:
        """A number; ``null`` (a non-finite float as strict JSON stores it) is NaN."""
        return _as_number(
            self.raw(name, "a number"), lambda: self.fail(name, "a number", _found(self.doc[name]))
        )

    def optional_number(self, name: str) -> float | None:
        value = self.raw(name, "a number or null")
        self._typed(name, "a number or null", value is None or _is_number(value), value)
        return value  # type: ignore[return-value]  # an int stays an int

    def positive(self, name: str) -> float:
        """A positive finite number (a frame rate)."""
        value = self.number(name)
        if not (math.isfinite(value) and value > 0):
            raise self.fail(name, "> 0", repr(value), "must be a positive finite number")
        return value

    def node(self, name: str) -> Fields:
        return Fields(self.raw(name, "an object"), self.file, self.key(name))

    def optional_node(self, name: str) -> Fields | None:
        value = self.raw(name, "an object or null")
        return None if value is None else Fields(value, self.file, self.key(name))

    def items(self, name: str) -> list[object]:
        value = self.raw(name, "a list")
        self._typed(name, "a list", isinstance(value, list), value)
        assert isinstance(value, list)
        return value

    def nodes(self, name: str) -> list[Fields]:
        """A list of objects, each as :class:`Fields` at ``name[i]``."""
        where = self.key(name)
        return [Fields(v, self.file, f"{where}[{i}]") for i, v in enumerate(self.items(name))]

    def texts(self, name: str) -> tuple[str, ...]:
        values = self.items(name)
        for i, v in enumerate(values):
            self._typed(f"{name}[{i}]", "text", isinstance(v, str), v)
        return tuple(str(v) for v in values)

    def integers(self, name: str) -> tuple[int, ...]:
        values = self.items(name)
        for i, v in enumerate(values):
            ok = isinstance(v, int) and not isinstance(v, bool)
            self._typed(f"{name}[{i}]", "an integer", ok, v)
        return tuple(int(v) for v in values)  # type: ignore[call-overload]

    def numbers(self, name: str) -> tuple[float, ...]:
        """A list of numbers (``null``: NaN)."""
        values = self.items(name)
        return tuple(
            _as_number(v, lambda i=i, v=v: self.fail(f"{name}[{i}]", "a number", _found(v)))
            for i, v in enumerate(values)
        )

    def optional_numbers(self, name: str) -> tuple[float | None, ...]:
        """A list of numbers or nulls, each kept as it is."""
        values = self.items(name)
        for i, v in enumerate(values):
            self._typed(f"{name}[{i}]", "a number or null", v is None or _is_number(v), v)
        return tuple(values)  # type: ignore[arg-type]

    def names(self) -> list[str]:
        return list(self.doc)

    def number_map(self, name: str) -> dict[str, float]:
        """An object of numbers (``null``: NaN), in its order."""
        node = self.node(name)
        return {k: node.number(k) for k in node.names()}

    def scalar_map(self, name: str) -> dict[str, Scalar]:
        """An object of text, numbers, booleans and nulls (a settings section as stored)."""
        node = self.node(name)
        for k, v in node.doc.items():
            ok = v is None or isinstance(v, str | int | float | bool)
            node._typed(k, "text, a number, a boolean or null", ok, v)
        return dict(node.doc)  # type: ignore[arg-type]

    def optional_scalar_map(self, name: str) -> dict[str, Scalar] | None:
        if self.raw(name, "an object or null") is None:
            return None
        return self.scalar_map(name)


def _as_number(value: object, error: object) -> float:
    if value is None:
        return math.nan
    if not _is_number(value):
        assert callable(error)
        raise error()
    return value  # type: ignore[return-value]  # an int stays an int: it is written back so
