"""A small reader for validating nested JSON once, naming every field by its JSON path.

Used only by gcs.mission; kept apart so the mission module reads as a description of
the format rather than as type checking.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable
from typing import Any, Literal, TypeAlias, overload

from gcs.errors import MissionError

# Obj has getters named str and int: the annotations after them use these aliases
_Str: TypeAlias = str
_Int: TypeAlias = int

_TYPE_NAMES = {dict: "an object", list: "a list", str: "a string", bool: "true or false"}
_recording: list | None = None     # (path pattern, key, JSON Schema of the key, required) while record() runs


class Obj:
    """A JSON object at `path`; take keys with req/opt, then call done() to reject unknown ones."""

    def __init__(self, value: Any, path: str):
        if not isinstance(value, dict):
            raise MissionError(f"{path}: expected an object, got {_describe(value)}")
        self.value, self.path = value, path
        self._seen: set[str] = set()

    def at(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def has(self, key: str) -> bool:
        return key in self.value

    def _note(self, key: str, spec: dict, default: Any) -> None:
        """What this getter accepts, for the JSON Schema (record); nothing outside it."""
        if _recording is not None:
            if default is not ... and default is not None and not callable(default):
                spec = {**spec, "default": list(default) if isinstance(default, tuple) else default}
            _recording.append((re.sub(r"\[\d+\]", "[]", self.path), key, spec, default is ...))

    def raw(self, key: str, default: Any = ..., *, required: bool = False, spec: dict | None = None) -> Any:
        """The value as it is; `spec` says what it may be, for the JSON Schema only (the
        caller checks it)."""
        self._note(key, spec or {}, ... if required else default)
        self._seen.add(key)
        if key not in self.value:
            if required or default is ...:
                raise MissionError(f"{self.at(key)}: missing (required)")
            return default
        return self.value[key]

    def obj(self, key: str, *, required: bool = True) -> Obj:
        self._note(key, {"type": "object"}, ... if required else None)
        v = self.raw(key, None if not required else ..., required=required)
        return Obj({} if v is None else v, self.at(key))

    def done(self) -> None:
        unknown = sorted(set(self.value) - self._seen)
        if unknown:
            allowed = ", ".join(sorted(self._seen))
            raise MissionError(f"{self.at(unknown[0])}: unknown key (allowed here: {allowed})")

    # typed getters ---------------------------------------------------------------
    def num(self, key: str, default: Any = ..., *, lo: float | None = None, hi: float | None = None,
            lo_open: bool = False, hi_open: bool = False) -> float:
        spec: dict[str, Any] = {"type": "number"}
        if lo is not None:
            spec["exclusiveMinimum" if lo_open else "minimum"] = lo
        if hi is not None:
            spec["exclusiveMaximum" if hi_open else "maximum"] = hi
        self._note(key, spec, default)
        return number(self.raw(key, default), self.at(key), lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open)

    def pos(self, key: str, default: Any = ...) -> float:
        """A number > 0."""
        return self.num(key, default, lo=0.0, lo_open=True)

    def nonneg(self, key: str, default: Any = ...) -> float:
        return self.num(key, default, lo=0.0)

    def int(self, key: str, default: Any = ..., *, lo: int = 1, hi: int | None = None) -> int:
        self._note(key, {"type": "integer", "minimum": lo, **({} if hi is None else {"maximum": hi})}, default)
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise MissionError(f"{self.at(key)}: expected a whole number, got {_describe(v)}")
        if v < lo:
            raise MissionError(f"{self.at(key)}: must be at least {lo}, got {v}")
        if hi is not None and v > hi:
            raise MissionError(f"{self.at(key)}: must be at most {hi}, got {v}")
        return v

    def str(self, key: str, default: Any = ..., *, choices: tuple[str, ...] | None = None) -> str:
        self._note(key, {"type": "string", "minLength": 1, **({} if choices is None else {"enum": list(choices)})},
                   default)
        v = self.raw(key, default)
        if not isinstance(v, str) or not v:
            raise MissionError(f"{self.at(key)}: expected a non-empty string, got {_describe(v)}")
        if choices is not None and v not in choices:
            raise MissionError(f"{self.at(key)}: must be one of {', '.join(choices)}, got {v!r}")
        return v

    def bool(self, key: _Str, default: Any = ...) -> bool:
        self._note(key, {"type": "boolean"}, default)
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise MissionError(f"{self.at(key)}: expected true or false, got {_describe(v)}")
        return v

    @overload
    def vec(self, key: _Str, n: Literal[2], default: Any = ...) -> tuple[float, float]: ...
    @overload
    def vec(self, key: _Str, n: Literal[3], default: Any = ...) -> tuple[float, float, float]: ...

    def vec(self, key: _Str, n: _Int, default: Any = ...) -> tuple[float, ...]:
        self._note(key, {"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n}, default)
        return vector(self.raw(key, default), self.at(key), n)

    def list(self, key: _Str, default: Any = ...) -> list:
        self._note(key, {"type": "array"}, default)
        v = self.raw(key, default)
        if not isinstance(v, list):
            raise MissionError(f"{self.at(key)}: expected a list, got {_describe(v)}")
        return v


def number(v: Any, path: str, *, lo: float | None = None, hi: float | None = None, lo_open: bool = False,
           hi_open: bool = False) -> float:
    """A finite JSON number within [lo, hi] (open ends where asked)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise MissionError(f"{path}: expected a finite number, got {_describe(v)}")
    v = float(v)
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise MissionError(f"{path}: must be {'>' if lo_open else '>='} {lo:g}, got {v:g}")
    if hi is not None and (v > hi or (hi_open and v == hi)):
        raise MissionError(f"{path}: must be {'<' if hi_open else '<='} {hi:g}, got {v:g}")
    return v


def vector(v: Any, path: str, n: int) -> tuple[float, ...]:
    if not isinstance(v, list) or len(v) != n:
        raise MissionError(f"{path}: expected a list of {n} numbers, got {_describe(v)}")
    return tuple(number(x, f"{path}[{i}]") for i, x in enumerate(v))


def _describe(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, list):
        return f"a list of {len(v)}"
    for t, name in _TYPE_NAMES.items():
        if type(v) is t:
            return f"{name} {v!r}" if t is str else name
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."


def record(parse: Callable[[Any], Any], documents: Iterable[Any]) -> dict:
    """A JSON Schema (draft 2020-12) of what `parse` accepts, from the getters it calls on
    `documents` (valid ones, between them holding every kind of list item): each key's
    type, bounds, choices and default, required keys, unknown keys refused. Rules that
    span keys (v_min below v_max, one leader, ...) stay parse's, so the schema is a
    subset of the checks, what an editor can show while typing."""
    global _recording
    _recording = []
    try:
        for doc in documents:
            parse(doc)
        notes = _recording
    finally:
        _recording = None
    keys: dict[str, dict[str, dict]] = {}
    required: dict[str, set] = {}
    for pattern, key, spec, req in notes:
        have = keys.setdefault(pattern, {}).get(key, {})
        keys[pattern][key] = {**spec, **have} if len(have) > len(spec) else {**have, **spec}
        if req:
            required.setdefault(pattern, set()).add(key)

    def node(pattern: str) -> dict:
        props = {}
        for key, spec in keys.get(pattern, {}).items():
            child = f"{pattern}.{key}" if pattern else key
            if child in keys:
                spec = {**spec, "type": "object", **node(child)}
            if f"{child}[]" in keys:
                spec = {**spec, "items": {"type": "object", **node(f"{child}[]")}}
            props[key] = spec
        out = {"properties": props, "additionalProperties": False}
        if required.get(pattern):
            out["required"] = sorted(required[pattern])
        return out

    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "type": "object", **node("")}
