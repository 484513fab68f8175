"""A small reader for validating nested JSON once, naming every field by its JSON path.

Used only by gcs.mission; kept apart so the mission module reads as a description of
the format rather than as type checking.
"""

from __future__ import annotations

import math
from typing import Any

from gcs.errors import MissionError

_TYPE_NAMES = {dict: "an object", list: "a list", str: "a string", bool: "true or false"}


class Obj:
    """A JSON object at `path`; take keys with req/opt, then call done() to reject unknown ones."""

    def __init__(self, value: Any, path: str):
        if not isinstance(value, dict):
            raise MissionError(f"{path}: expected an object, got {_describe(value)}")
        self.value, self.path, self._seen = value, path, set()

    def at(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def has(self, key: str) -> bool:
        return key in self.value

    def raw(self, key: str, default: Any = ..., *, required: bool = False) -> Any:
        self._seen.add(key)
        if key not in self.value:
            if required or default is ...:
                raise MissionError(f"{self.at(key)}: missing (required)")
            return default
        return self.value[key]

    def obj(self, key: str, *, required: bool = True) -> "Obj":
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
        return number(self.raw(key, default), self.at(key), lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open)

    def pos(self, key: str, default: Any = ...) -> float:
        """A number > 0."""
        return self.num(key, default, lo=0.0, lo_open=True)

    def nonneg(self, key: str, default: Any = ...) -> float:
        return self.num(key, default, lo=0.0)

    def int(self, key: str, default: Any = ..., *, lo: int = 1, hi: int | None = None) -> int:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise MissionError(f"{self.at(key)}: expected a whole number, got {_describe(v)}")
        if v < lo:
            raise MissionError(f"{self.at(key)}: must be at least {lo}, got {v}")
        if hi is not None and v > hi:
            raise MissionError(f"{self.at(key)}: must be at most {hi}, got {v}")
        return v

    def str(self, key: str, default: Any = ..., *, choices: tuple[str, ...] | None = None) -> str:
        v = self.raw(key, default)
        if not isinstance(v, str) or not v:
            raise MissionError(f"{self.at(key)}: expected a non-empty string, got {_describe(v)}")
        if choices is not None and v not in choices:
            raise MissionError(f"{self.at(key)}: must be one of {', '.join(choices)}, got {v!r}")
        return v

    def bool(self, key: str, default: Any = ...) -> bool:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise MissionError(f"{self.at(key)}: expected true or false, got {_describe(v)}")
        return v

    def vec(self, key: str, n: int, default: Any = ...) -> tuple[float, ...]:
        return vector(self.raw(key, default), self.at(key), n)

    def list(self, key: str, default: Any = ...) -> list:
        v = self.raw(key, default)
        if not isinstance(v, list):
            raise MissionError(f"{self.at(key)}: expected a list, got {_describe(v)}")
        return v


def number(v: Any, path: str, *, lo=None, hi=None, lo_open=False, hi_open=False) -> float:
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
