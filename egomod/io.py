"""Small file helpers shared by every writer: atomic writes and JSON headers."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file next to ``path`` and move it onto ``path`` only on success.

    A reader never sees a half-written file: the data goes to a temporary file in the same
    directory (so the final ``os.replace`` is a same-filesystem rename, atomic on POSIX),
    which is flushed and fsync'ed before the rename. If the body raises, the temporary file
    is removed and ``path`` is left as it was.

    Parameters
    ----------
    path
        Final destination. Its parent directory must exist.
    mode
        ``"wb"`` (default) or ``"w"`` (text, UTF-8).
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_write mode must be 'wb' or 'w', got {mode!r}")
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp makes 0600 files; give the result the mode a plain open() would (the old
        # file's mode when replacing one, else 0666 minus the umask).
        try:
            perm = os.stat(path).st_mode & 0o7777
        except FileNotFoundError:
            umask = os.umask(0)
            os.umask(umask)
            perm = 0o666 & ~umask
        os.fchmod(fd, perm)
        with os.fdopen(fd, mode, **({"encoding": "utf-8"} if mode == "w" else {})) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def git_sha(start: str | os.PathLike | None = None) -> str | None:
    """The git commit of the checkout that holds this package (or ``start``), if any.

    Read from ``.git`` directly (no subprocess), so it is cheap enough to stamp into every
    output file. Returns ``None`` outside a git checkout.
    """
    here = Path(start) if start is not None else Path(__file__).resolve().parent
    for d in (here, *here.parents):
        git = d / ".git"
        if git.is_dir():
            head = (git / "HEAD").read_text().strip()
            if not head.startswith("ref: "):
                return head
            ref = head[5:]
            ref_file = git / ref
            if ref_file.exists():
                return ref_file.read_text().strip()
            packed = git / "packed-refs"
            if packed.exists():
                for line in packed.read_text().splitlines():
                    if line.endswith(" " + ref):
                        return line.split()[0]
            return None
    return None


def one_line(exc: BaseException) -> str:
    """An exception's message on one line (YAML parser errors span several), for CLI errors."""
    return " ".join(str(exc).split())
