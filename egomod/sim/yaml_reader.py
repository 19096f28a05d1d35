"""Typed access to parsed YAML, with the file and the field path in every error.

Scene files (:mod:`egomod.sim.scene`) and flow templates (:mod:`egomod.sim.families`) are read
through one :class:`FieldReader`, so that every bad value is reported the same way:
``<file>: <field path>: <what is wrong>`` as a :class:`~egomod.errors.ConfigError`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from egomod.errors import ConfigError

Point = tuple[float, float]


class FieldReader:
    """Typed access to the parsed YAML of one file.

    Parameters
    ----------
    source
        The file (or name) that error messages start with.
    places
        Place name → place (anything with ``.x`` and ``.y`` [m], or an ``(x, y)`` pair), used to
        resolve points given by name; None when no places are known.
    """

    def __init__(self, source: str, places: Mapping[str, Any] | None) -> None:
        self.source = source
        self.places = places

    def error(self, f: str, msg: str) -> ConfigError:
        """The :class:`ConfigError` for field ``f`` (``""`` is the top level)."""
        return ConfigError(f"{self.source}: {f or '<top level>'}: {msg}")

    def mapping(self, value, f: str, *, allowed, required=()) -> dict:
        """``value`` checked to be a mapping with only ``allowed`` and all ``required`` keys."""
        if not isinstance(value, dict):
            raise self.error(f, f"must be a mapping, got {type(value).__name__} {value!r}")
        for k in value:
            if k not in allowed:
                raise self.error(f"{f}.{k}" if f else str(k),
                                 f"unknown key {k!r} (allowed: {', '.join(allowed)})")
        for k in required:
            if k not in value:
                raise self.error(f, f"missing required key {k!r}")
        return value

    def named(self, value, f: str) -> dict:
        """A mapping of non-empty string names to definitions."""
        if not isinstance(value, dict):
            raise self.error(f, f"must be a mapping of name -> definition, got {value!r}")
        for k in value:
            if not isinstance(k, str) or not k:
                raise self.error(f, f"names must be non-empty strings, got {k!r}")
        return value

    def choice(self, value, f: str, choices, *, what: str) -> str:
        """``value`` checked to be one of ``choices`` (``what`` names it in the error)."""
        if value not in choices:
            raise self.error(f, f"unknown {what} {value!r}; expected one of "
                                f"{', '.join(choices)}")
        return value

    def steps(self, value, f: str, *, minimum: int = 2) -> list:
        """A list of at least ``minimum`` items (journey steps, a route's ``via``)."""
        if not isinstance(value, list) or len(value) < minimum:
            raise self.error(f, f"must be a list of at least {minimum} steps, got {value!r}")
        return value

    def number(self, value, f: str, *, minimum: float | None = None,
               exclusive: bool = False, maximum: float | None = None) -> float:
        """A finite number, optionally bounded below (``exclusive``: strictly) and above."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(f, f"must be a number, got {value!r}")
        v = float(value)
        if not math.isfinite(v):
            raise self.error(f, f"must be finite, got {value!r}")
        if minimum is not None and (v <= minimum if exclusive else v < minimum):
            raise self.error(f, f"must be {'>' if exclusive else '>='} {minimum}, got {value!r}")
        if maximum is not None and v > maximum:
            raise self.error(f, f"must be <= {maximum}, got {value!r}")
        return v

    def integer(self, value, f: str, *, minimum: int | None = None) -> int:
        """An integer (not a bool), optionally ``>= minimum``."""
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(f, f"must be an integer, got {value!r}")
        if minimum is not None and value < minimum:
            raise self.error(f, f"must be >= {minimum}, got {value}")
        return int(value)

    def int_range(self, value, f: str, *, minimum: int = 0) -> tuple[int, int]:
        """``[lo, hi]`` integers with ``minimum <= lo <= hi``; a bare integer means ``[n, n]``."""
        if isinstance(value, int) and not isinstance(value, bool):
            value = [value, value]
        if not isinstance(value, list) or len(value) != 2:
            raise self.error(f, f"must be an integer or [min, max], got {value!r}")
        lo = self.integer(value[0], f"{f}[0]", minimum=minimum)
        hi = self.integer(value[1], f"{f}[1]", minimum=minimum)
        if hi < lo:
            raise self.error(f, f"[min, max] with min <= max, got {value!r}")
        return lo, hi

    def num_range(self, value, f: str, *, minimum: float = 0.0,
                  exclusive: bool = False) -> tuple[float, float]:
        """``[lo, hi]`` numbers with ``lo <= hi``; a bare number means ``[v, v]``."""
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = [value, value]
        if not isinstance(value, list) or len(value) != 2:
            raise self.error(f, f"must be a number or [min, max], got {value!r}")
        lo = self.number(value[0], f"{f}[0]", minimum=minimum, exclusive=exclusive)
        hi = self.number(value[1], f"{f}[1]", minimum=minimum, exclusive=exclusive)
        if hi < lo:
            raise self.error(f, f"[min, max] with min <= max, got {value!r}")
        return lo, hi

    def point(self, value, f: str) -> Point:
        """A place name (resolved through :attr:`places`) or ``[x, y]`` in metres."""
        if isinstance(value, str):
            if self.places is None:
                raise self.error(f, f"place {value!r} given by name, but no places are known "
                                    f"(pass places=, or keep the scene in <site>/scenes/)")
            if value not in self.places:
                raise self.error(f, f"unknown place {value!r} (known: "
                                    f"{', '.join(sorted(self.places))})")
            p = self.places[value]
            return (float(p.x), float(p.y)) if hasattr(p, "x") else (float(p[0]), float(p[1]))
        if isinstance(value, (list, tuple)) and len(value) == 2:
            return (self.number(value[0], f"{f}[0]"), self.number(value[1], f"{f}[1]"))
        raise self.error(f, f"a point is a place name or [x, y] in metres, got {value!r}")

    def points(self, value, f: str) -> tuple[Point, ...]:
        """A non-empty list of points."""
        if not isinstance(value, list) or not value:
            raise self.error(f, f"must be a non-empty list of points, got {value!r}")
        return tuple(self.point(v, f"{f}[{k}]") for k, v in enumerate(value))
