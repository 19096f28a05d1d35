"""The one way a config dataclass is built from a mapping or a YAML file (DESIGN.md §3).

Every component has a frozen dataclass; :func:`from_mapping` builds one from a dict (a YAML
file's, a checkpoint's), refusing unknown keys and naming where the mapping came from;
:func:`load_yaml_mapping` reads a YAML file that must hold a mapping.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import fields
from pathlib import Path
from typing import Any, TypeVar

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


def load_yaml_mapping(path: str | os.PathLike, *, what: str = "config",
                      error: type[Exception] = ConfigError) -> dict:
    """The mapping in a YAML file (an empty file is ``{}``); one-line errors naming the file.

    ``error`` is the exception class raised (a site file raises ``MapFormatError``).
    """
    import yaml

    path = Path(path)
    try:
        d = yaml.safe_load(path.read_text(encoding="utf-8"))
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
