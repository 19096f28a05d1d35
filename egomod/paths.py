"""Where the shipped sites live, how a site is named on the command line, and its content hash.

The shipped sites (``office``, ``hospital``) are data: the repository's ``maps/`` folder, which
a wheel carries as the data-only package ``egomod.sites`` (``pip install .``). They are looked
up, first found wins, in

1. ``$EGOMOD_SITES`` (a folder of site folders; the older name ``EGOMOD_MAPS`` is honoured too),
2. the checkout's ``maps/`` when the package runs from a checkout (an editable install),
3. the installed package data, ``<site-packages>/egomod/sites``.

A site is given either by **name** or by **path**. A bare name (no path separator, not
starting with ``.`` or ``~``, not ending in ``.yaml``/``.yml``) is a shipped site's name and is
looked up in :func:`maps_dir` only, never in the working folder: ``office`` is the shipped
office even where the working folder holds a folder ``office``. Everything else is a path: to
a site folder (``./office``, ``maps/office``, ``/abs/site``) or to a file in one. A
:class:`os.PathLike` (e.g. a :class:`~pathlib.Path`) is always a path.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from egomod.errors import MapFormatError

PACKAGE_DIR = Path(__file__).resolve().parent
REPO_ROOT = PACKAGE_DIR.parent
"""The checkout's root when the package runs from a checkout (else the site-packages folder)."""

CHECKOUT_SITES = REPO_ROOT / "maps"
"""The shipped sites of a checkout (used when :data:`REPO_ROOT` holds ``pyproject.toml``)."""

PACKAGE_SITES = PACKAGE_DIR / "sites"
"""The shipped sites of a non-editable install (the package data ``egomod.sites``)."""

SITES_ENV = "EGOMOD_SITES"
"""Environment variable naming a folder of site folders; overrides the shipped sites."""

LEGACY_SITES_ENV = "EGOMOD_MAPS"
"""The former name of :data:`SITES_ENV`, still honoured when ``EGOMOD_SITES`` is unset."""

DEFAULT_SITE = "office"
"""The site that ``flowplan plan`` uses when no ``--map`` is given."""

SITE_HASH_FILES = (
    "site.yaml", "map.yaml", "map.pgm", "places.yaml", "routes.yaml", "flows.yaml",
    "camera.yaml", "cameras.yaml",
)
"""The files of a site folder that define its geometry and behaviour (with ``scenes/*.yaml``);
:func:`site_hash` covers these and nothing else."""

_YAML_SUFFIXES = (".yaml", ".yml")


def _is_checkout() -> bool:
    return (REPO_ROOT / "pyproject.toml").is_file() and CHECKOUT_SITES.is_dir()


def _sites_env() -> tuple[str, str] | None:
    """``(variable, value)`` of the sites override in effect, or None (empty = unset)."""
    for var in (SITES_ENV, LEGACY_SITES_ENV):
        value = os.environ.get(var)
        if value:
            return var, value
    return None


def maps_dir() -> Path:
    """The folder that holds the shipped sites.

    ``$EGOMOD_SITES`` (or the older ``$EGOMOD_MAPS``) if set, else the checkout's ``maps/``
    when running from a checkout, else the installed package data ``egomod/sites``.
    """
    env = _sites_env()
    if env is not None:
        return Path(env[1]).expanduser()
    return CHECKOUT_SITES if _is_checkout() else PACKAGE_SITES


def shipped_sites() -> list[str]:
    """Names of the site folders in :func:`maps_dir` (those with a ``site.yaml``), sorted."""
    root = maps_dir()
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir() if (p / "site.yaml").is_file())


def is_site_name(value: str | os.PathLike) -> bool:
    """Whether ``value`` names a shipped site (True) or is a path (False).

    A :class:`str` is a name when it has no path separator, does not start with ``.`` or
    ``~`` and does not end in ``.yaml``/``.yml``; an :class:`os.PathLike` is always a path.
    """
    if not isinstance(value, str):
        return False
    seps = {"/", os.sep} | ({os.altsep} if os.altsep else set())
    return (
        value != ""
        and not any(s in value for s in seps)
        and not value.startswith((".", "~"))
        and not value.lower().endswith(_YAML_SUFFIXES)
    )


def _shipped_site(name: str) -> Path:
    root = maps_dir()
    cand = root / name
    if cand.is_dir():
        return cand
    env = _sites_env()
    where = f"{root} (${env[0]})" if env is not None else str(root)
    if not root.is_dir():
        raise MapFormatError(f"no shipped site {name!r}: the sites folder {where} does not exist")
    raise MapFormatError(
        f"no shipped site {name!r}: the sites in {where} are {', '.join(shipped_sites()) or '-'}"
        f" (give a site folder as a path, e.g. ./{name})"
    )


def resolve_site(name_or_path: str | os.PathLike) -> Path:
    """The folder of a site given by shipped name or by a path to its folder (or a file in it).

    Parameters
    ----------
    name_or_path
        A shipped site's name (``"office"``, see :func:`is_site_name`), looked up in
        :func:`maps_dir` only; or a path to a site folder or to a file in one (``"./office"``,
        ``"maps/office"``, ``"/abs/site/site.yaml"``; ``~`` is expanded).

    Returns
    -------
    pathlib.Path
        The site folder (``maps_dir() / name`` for a name; the path, or the file's folder).

    Raises
    ------
    egomod.errors.MapFormatError
        For an unknown name (the message lists the shipped sites) or a path that does not
        exist.
    """
    if is_site_name(name_or_path):
        return _shipped_site(name_or_path)
    p = Path(name_or_path).expanduser()
    if p.is_dir():
        return p
    if p.is_file():
        return p.parent
    raise MapFormatError(f"site folder {str(name_or_path)!r} does not exist")


def _map_image(d: Path) -> Path | None:
    """The raster ``map.yaml`` names, when it is another file of the folder than ``map.pgm``."""
    import yaml

    try:
        image = yaml.safe_load((d / "map.yaml").read_text(encoding="utf-8")).get("image")
        p = (d / image).resolve()
        p.relative_to(d.resolve())
    except Exception:  # no or odd map.yaml: its own bytes are hashed anyway
        return None
    return p if p.is_file() else None


def site_files(site: str | os.PathLike) -> list[Path]:
    """The files :func:`site_hash` covers, sorted by relative path: those of
    :data:`SITE_HASH_FILES` that exist, the raster ``map.yaml`` names if it is not
    ``map.pgm``, and ``scenes/*.yaml``."""
    d = resolve_site(site)
    files = [d / n for n in SITE_HASH_FILES if (d / n).is_file()]
    image = _map_image(d) if (d / "map.yaml").is_file() else None
    if image is not None:
        rel = image.relative_to(d.resolve())
        if rel.as_posix() not in SITE_HASH_FILES:
            files.append(d / rel)
    files += [p for p in (d / "scenes").glob("*.yaml") if p.is_file()]
    return sorted(files, key=lambda p: p.relative_to(d).as_posix())


def site_hash(site: str | os.PathLike) -> str:
    """SHA-256 (hex, 64 characters) of a site's content: what its geometry and behaviour are.

    Covers the relative path and the bytes of every file of :func:`site_files` (``site.yaml``,
    ``map.yaml``, ``map.pgm``, ``places.yaml``, ``routes.yaml``, ``flows.yaml``,
    ``camera.yaml``/``cameras.yaml``, ``scenes/*.yaml``), in sorted order, each length-prefixed
    so that no two different sites hash alike. The trained and derived artefacts (``.pt``,
    ``.npz``, ``.png``, READMEs) are *not* covered: retraining a site's model does not change
    its hash. The folder's own path and name are not covered either, so a copy of a site
    hashes as the original. Datasets and checkpoints record it to refuse mixing sites.

    Parameters
    ----------
    site
        A shipped site's name or a path to a site folder (as :func:`resolve_site`).

    Raises
    ------
    egomod.errors.MapFormatError
        For a site that does not resolve, or a folder holding none of those files.
    """
    d = resolve_site(site)
    files = site_files(d)
    if not files:
        raise MapFormatError(
            f"site folder {d} holds none of {', '.join(SITE_HASH_FILES)} or scenes/*.yaml")
    h = hashlib.sha256()
    for f in files:
        rel = f.relative_to(d).as_posix().encode("utf-8")
        data = f.read_bytes()
        h.update(len(rel).to_bytes(8, "little") + rel)
        h.update(len(data).to_bytes(8, "little") + data)
    return h.hexdigest()


def portable_path(path: str | os.PathLike) -> str:
    """A file path as output metadata should record it: never the machine's install folder.

    A file inside the shipped sites (the checkout's ``maps/`` or the installed ``egomod/sites``)
    becomes ``maps/<site>/<file>``, as the repository names it, wherever it is installed; any
    other path is kept exactly as given (not resolved, so a relative path stays relative).
    """
    p = Path(path)
    try:
        full = p.resolve()
    except OSError:
        return str(path)
    for root in ((CHECKOUT_SITES,) if _is_checkout() else ()) + (PACKAGE_SITES,):
        try:
            return "maps/" + full.relative_to(root.resolve()).as_posix()
        except ValueError:
            continue
    return str(path)
