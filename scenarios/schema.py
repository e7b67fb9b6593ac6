"""A small strict schema for TOML tables: typed fields, ranges, unknown keys rejected, key paths in errors.

Every problem raises one `InputError` of the form  `FILE: key.path: what is wrong; allowed: ...`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from dogflow.errors import InputError

_MISSING = object()


@dataclass(frozen=True)
class Field:
    """One key: kind float | int | str | bool | "xy" (2 floats) | "xyz" (3 floats); no default = required."""

    kind: str
    default: Any = _MISSING
    lo: float = -math.inf
    hi: float = math.inf
    choices: Sequence[str] = ()
    doc: str = ""
    lo_open: bool = False

    @property
    def required(self) -> bool:
        return self.default is _MISSING

    def allowed(self) -> str:
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        kind = {"xy": "[x, y] in metres", "xyz": "[x, y, z] in metres"}.get(self.kind, f"a {self.kind}")
        if self.lo > -math.inf or self.hi < math.inf:
            left = "(" if self.lo_open else "["
            return f"{kind} in {left}{self.lo:g}, {self.hi:g}]"
        return kind


def required(kind: str, **kw: Any) -> Field:
    return Field(kind, **kw)


class Table:
    """Validates one TOML table against its fields."""

    def __init__(self, fields: Mapping[str, Field]):
        self.fields = dict(fields)

    def validate(self, raw: Any, path: str, source: str) -> dict[str, Any]:
        where = f"{source}: {path}" if path else source
        if not isinstance(raw, Mapping):
            raise InputError(f"{where}: expected a table, got {type(raw).__name__}")
        unknown = sorted(set(raw) - set(self.fields))
        if unknown:
            raise InputError(
                f"{where}.{unknown[0]}: unknown key; allowed keys: {', '.join(sorted(self.fields))}"
            )
        out: dict[str, Any] = {}
        for key, spec in self.fields.items():
            key_path = f"{path}.{key}" if path else key
            if key not in raw:
                if spec.required:
                    raise InputError(f"{source}: {key_path}: missing; expected {spec.allowed()}")
                out[key] = spec.default
                continue
            out[key] = _check_value(raw[key], spec, f"{source}: {key_path}")
        return out


def _check_value(value: Any, spec: Field, where: str) -> Any:
    def fail(problem: str) -> InputError:
        return InputError(f"{where}: {problem}; allowed: {spec.allowed()}")

    kind = spec.kind
    if kind == "bool":
        if not isinstance(value, bool):
            raise fail(f"{value!r} is not true/false")
        return value
    if kind == "str":
        if not isinstance(value, str):
            raise fail(f"{value!r} is not a string")
        if spec.choices and value not in spec.choices:
            raise fail(f"{value!r} is not allowed")
        return value
    if kind in ("xy", "xyz"):
        n = 2 if kind == "xy" else 3
        if not isinstance(value, list) or len(value) != n or not all(_is_number(v) for v in value):
            raise fail(f"{value!r} is not a list of {n} numbers")
        floats = [float(v) for v in value]
        if not all(math.isfinite(v) for v in floats):
            raise fail(f"{value!r} holds a non-finite number")
        return tuple(floats)
    if kind in ("float", "int"):
        if kind == "int" and not (isinstance(value, int) and not isinstance(value, bool)):
            raise fail(f"{value!r} is not an integer")
        if not _is_number(value):
            raise fail(f"{value!r} is not a number")
        number = float(value)
        if math.isnan(number):
            raise fail("nan is not a number")
        too_low = number <= spec.lo if spec.lo_open else number < spec.lo
        if too_low or number > spec.hi:
            raise fail(f"{value!r} is out of range")
        return int(value) if kind == "int" else number
    raise AssertionError(f"unknown field kind {kind}")


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def check_array_of_tables(raw: Any, path: str, source: str) -> list[Any]:
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise InputError(
            f"{source}: {path}: expected an array of tables ([[{path}]]), got {type(raw).__name__}"
        )
    return raw
