"""Shared helpers of the XML readers: safe parsing and one-line errors naming file and element."""

from __future__ import annotations

import math
import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path

from egomod.errors import ImportFormatError

MAX_XML_BYTES = 1 << 30
"""Largest XML file read (1 GiB); a real site's CLiFF-map is a few tens of MB."""

_DECL = re.compile(rb"<!\s*(DOCTYPE|ENTITY)", re.IGNORECASE)


def parse(path: str | os.PathLike, what: str) -> ET.Element:
    """The root element of the XML file ``path``; ``what`` names the format in messages.

    Document type and entity declarations are refused before parsing: neither format uses
    them, and refusing them closes entity-expansion attacks ("billion laughs") and external
    entities without a third-party parser.
    """
    path = Path(path)
    if not path.is_file():
        raise ImportFormatError(f"{path}: no such {what} file")
    size = path.stat().st_size
    if size > MAX_XML_BYTES:
        raise ImportFormatError(f"{path}: {size} bytes is larger than the {what} limit of "
                                f"{MAX_XML_BYTES} bytes")
    data = path.read_bytes()
    if not data.strip():
        raise ImportFormatError(f"{path}: empty {what} file")
    if _DECL.search(data):
        raise ImportFormatError(f"{path}: {what} files may not contain DOCTYPE or ENTITY "
                                "declarations")
    try:
        return ET.fromstring(data)
    except ET.ParseError as exc:
        line, col = exc.position
        msg = str(exc).split(":")[0]
        raise ImportFormatError(f"{path}: not well-formed XML ({msg} at line {line}, "
                                f"column {col + 1})") from None


def text_of(elem: ET.Element | None) -> str:
    return "" if elem is None or elem.text is None else elem.text.strip()


def number(path: Path, parent: ET.Element, tag: str, where: str, *, empty=None,
           integer: bool = False) -> float:
    """The finite number in ``parent/<tag>``; ``empty`` (if not None) stands for an empty tag."""
    elem = parent.find(tag)
    if elem is None:
        raise ImportFormatError(f"{path}: {where} lacks <{tag}>")
    txt = text_of(elem)
    if txt == "" and empty is not None:
        return empty
    try:
        v = int(txt) if integer else float(txt)
    except ValueError:
        kind = "an integer" if integer else "a number"
        raise ImportFormatError(f"{path}: {where} <{tag}> is {txt!r}, not {kind}") from None
    if not math.isfinite(v):
        raise ImportFormatError(f"{path}: {where} <{tag}> is {txt!r}, not finite")
    return v


def fmt(v: float) -> str:
    """Shortest text that reads back as the same float."""
    return repr(float(v))
