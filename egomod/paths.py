"""Where the shipped sites live, and how a site is named on the command line.

The sites are data in the repository's ``maps/`` folder (next to the packages; the project is
installed editable from a checkout, ``pip install -e .``). ``EGOMOD_MAPS`` overrides the folder.
A site is given either by name (``office``) or by a path to its folder or to a file in it.
"""

from __future__ import annotations

import os
from pathlib import Path

from egomod.errors import MapFormatError

REPO_ROOT = Path(__file__).resolve().parent.parent

DEFAULT_SITE = "office"
"""The site that ``flowplan plan`` uses when no ``--map`` is given."""


def maps_dir() -> Path:
    """The folder that holds the shipped sites (``$EGOMOD_MAPS`` or ``<repo>/maps``)."""
    return Path(os.environ.get("EGOMOD_MAPS", REPO_ROOT / "maps"))


def shipped_sites() -> list[str]:
    """Names of the site folders shipped in :func:`maps_dir` (those with a ``site.yaml``)."""
    root = maps_dir()
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir() if (p / "site.yaml").is_file())


def resolve_site(name_or_path: str | os.PathLike) -> Path:
    """The folder of a site given by shipped name or by a path to the folder (or a file in it).

    Raises :class:`~egomod.errors.MapFormatError` listing the shipped sites when neither
    exists.
    """
    p = Path(name_or_path)
    if p.is_dir():
        return p
    if p.is_file():
        return p.parent
    cand = maps_dir() / str(name_or_path)
    if cand.is_dir():
        return cand
    raise MapFormatError(
        f"no site {str(name_or_path)!r}: not a folder or file, and not one of the shipped "
        f"sites {shipped_sites()} in {maps_dir()}"
    )
