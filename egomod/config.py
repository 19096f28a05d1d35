"""The one way a config dataclass is built from a mapping or a YAML file (DESIGN.md §3).

Every component has a frozen dataclass; :func:`from_mapping` builds one from a dict (a YAML
file's, a checkpoint's), refusing unknown keys and naming where the mapping came from;
:func:`load_yaml_mapping` reads a YAML file that must hold a mapping.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Mapping
from dataclasses import fields
from pathlib import Path
from typing import Any, TypeVar

import yaml

from egomod.errors import ConfigError
from egomod.io import one_line

T = TypeVar("T")


def from_mapping(cls: type[T], d: Any, *, where: str, required: tuple[str, ...] = ()) -> T:
    """``cls(**d)`` for a dataclass ``cls``, with one-line :class:`ConfigError`s naming ``where``.

    An unknown key (the known ones are listed), a missing ``required`` key, a value of the wrong
    type (``TypeError``) or one the dataclass rejects (its own ``ConfigError``) are errors.
    """
    if not isinstance(d, Mapping):
        raise ConfigError(f"{where}: must be a mapping, got {type(d).__name__}")
    known = {f.name for f in fields(cls)}
    unknown = sorted(str(k) for k in d if k not in known)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown} (known: {sorted(known)})")
    missing = [k for k in required if k not in d]
    if missing:
        raise ConfigError(f"{where}: missing key(s) {missing}")
    try:
        return cls(**dict(d))
    except ConfigError as exc:
        msg = str(exc)
        raise ConfigError(msg if msg.startswith(where) else f"{where}: {msg}") from None
    except TypeError as exc:  # e.g. a list where a number belongs
        raise ConfigError(f"{where}: {exc}") from None


class DuplicateKeyError(yaml.YAMLError):
    """A mapping of a YAML text repeats a key (PyYAML alone would keep the last silently).

    ``args`` are ``(key, first_line, second_line)``, lines counted from 1.
    """

    def __str__(self) -> str:
        key, first, second = self.args
        return f"key {key!r} is given twice (lines {first} and {second})"


@functools.cache
def unique_key_loader(strings: bool):
    """PyYAML's safe loader (or, with ``strings``, its all-text base loader) that refuses a
    repeated key in a mapping, which PyYAML would otherwise let the last one win silently.

    ``yaml.load(text, Loader=unique_key_loader(False))`` raises :class:`DuplicateKeyError`
    (a ``yaml.YAMLError``) on a repeat.
    """
    base = yaml.BaseLoader if strings else yaml.SafeLoader

    class Loader(base):
        def construct_mapping(self, node, deep=False):
            seen: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":  # '<<' merges are no repeats
                    continue
                key = self.construct_object(key_node, deep=True)
                line = key_node.start_mark.line + 1
                try:
                    if key in seen:
                        raise DuplicateKeyError(key, seen[key], line)
                    seen[key] = line
                except TypeError:  # an unhashable key: PyYAML reports it itself
                    break
            return super().construct_mapping(node, deep=deep)

    return Loader


def safe_load_unique(text: str):
    """``yaml.safe_load(text)``, refusing a key repeated in one mapping.

    Raises :class:`DuplicateKeyError` (a ``yaml.YAMLError``, so a caller's YAML error handling
    reports it) naming the key and both lines.
    """
    return yaml.load(text, Loader=unique_key_loader(False))


def load_yaml_mapping(path: str | os.PathLike, *, what: str = "config",
                      error: type[Exception] = ConfigError, strings: bool = False) -> dict:
    """The mapping in a YAML file (an empty file is ``{}``); one-line errors naming the file.

    ``error`` is the exception class raised (a site file raises ``MapFormatError``). A key
    repeated in one mapping is an error naming the key and both lines. With ``strings``, every
    scalar stays text (YAML's failsafe schema) for a caller that converts values the way
    another reader does (nav2's yaml-cpp reads ``3e-1`` as a number, PyYAML as text).
    """
    path = Path(path)
    try:
        d = yaml.load(path.read_text(encoding="utf-8"), Loader=unique_key_loader(strings))
    except DuplicateKeyError as exc:
        raise error(f"{path}: {exc}; remove or rename one") from None
    except FileNotFoundError:
        raise error(f"{what} file {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"cannot read {what} file {path}: {exc}") from None
    except yaml.YAMLError as exc:
        raise error(f"{path}: not valid YAML: {one_line(exc)}") from None
    if d is None:
        return {}
    if not isinstance(d, dict):
        raise error(f"{path}: a {what} file must be a YAML mapping, got {d!r}")
    return d
