"""Small file helpers shared by every writer: atomic writes, output-folder locks, git SHA,
file hashes."""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import re
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from egomod.errors import LockedError, WriteError

STALE_TEMP_AGE_S = 24 * 3600.0
"""A temporary file of :func:`atomic_write` untouched for this long [s] is stale, whoever
made it (a live writer touches its file as it writes; this also covers a reused pid)."""

LOCK_FILE = ".lock"
"""The lock file of an output folder (:func:`exclusive_lock`)."""


def _write_error(path: Path, exc: OSError) -> WriteError:
    """``exc`` as a :class:`WriteError` that names ``path`` (not a temporary file)."""
    reason = exc.strerror or str(exc)
    if isinstance(exc, FileNotFoundError) and not path.parent.is_dir():
        reason += f" (folder {path.parent} does not exist)"
    return WriteError(f"cannot write {path}: {reason}", exc.errno, exc.strerror, str(path))


def _pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists (on this machine); True where it cannot be told."""
    if os.name == "nt":  # os.kill(pid, 0) would terminate the process there
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # PermissionError: it exists, another user's
        return True
    return True


def remove_stale_temps(path: str | os.PathLike) -> list[Path]:
    """Remove the temporary files that killed writers of ``path`` left next to it.

    :func:`atomic_write` names its temporary file ``.NAME.<pid>.<random>.tmp``. One whose
    writer is no longer alive is removed, and so is any (also the older pid-less
    ``.NAME.<random>.tmp``) untouched for :data:`STALE_TEMP_AGE_S`; the temporary file of a
    live concurrent writer is kept. The pid is only checked on this machine: two machines
    writing one destination on a shared filesystem are not told apart (the output-folder
    lock, :func:`exclusive_lock`, is the guard against two writers). Returns what was removed.
    """
    path = Path(path)
    pattern = re.compile(re.escape(f".{path.name}.") + r"(?:(\d+)\.)?[A-Za-z0-9_]+\.tmp")
    removed = []
    try:
        entries = list(os.scandir(path.parent))
    except OSError:
        return removed
    now = time.time()
    for entry in entries:
        m = pattern.fullmatch(entry.name)
        if m is None:
            continue
        try:
            old = now - entry.stat(follow_symlinks=False).st_mtime > STALE_TEMP_AGE_S
            if old or (m.group(1) is not None and not _pid_alive(int(m.group(1)))):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
        except OSError:  # removed meanwhile, or not ours to remove
            pass
    return removed


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file next to ``path`` and move it onto ``path`` only on success.

    A reader never sees a half-written file: the data goes to a temporary file in the same
    directory (so the final ``os.replace`` is a same-filesystem rename, atomic on POSIX),
    which is flushed and fsync'ed before the rename. If the body raises, the temporary file
    is removed and ``path`` is left as it was. The temporary file is
    ``.NAME.<pid>.<random>.tmp``; those left by killed writers of ``path`` are removed on the
    next write (:func:`remove_stale_temps`).

    Parameters
    ----------
    path
        Final destination. Its parent directory must exist.
    mode
        ``"wb"`` (default) or ``"w"`` (text, UTF-8).

    Raises
    ------
    WriteError
        (an :class:`OSError` too) when the file cannot be made, written or moved into place;
        its message and ``filename`` name ``path``, e.g. ``cannot write /x/y/out.npz: No such
        file or directory (folder /x/y does not exist)``. An OS error raised by the body that
        names another file is passed on as it is.
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_write mode must be 'wb' or 'w', got {mode!r}")
    path = Path(path)
    remove_stale_temps(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp",
                                   dir=path.parent)
    except OSError as exc:
        raise _write_error(path, exc) from exc
    in_body = False
    try:
        # mkstemp makes 0600 files; give the result the mode a plain open() would (the old
        # file's mode when replacing one, else 0666 minus the umask).
        try:
            perm = os.stat(path).st_mode & 0o7777
        except FileNotFoundError:
            umask = os.umask(0)
            os.umask(umask)
            perm = 0o666 & ~umask
        with os.fdopen(fd, mode, **({"encoding": "utf-8"} if mode == "w" else {})) as fh:
            os.fchmod(fh.fileno(), perm)
            in_body = True
            yield fh
            in_body = False
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        # Our own steps, and the body's writes to fh (ENOSPC names no file): name `path`.
        if (isinstance(exc, OSError) and not isinstance(exc, WriteError)
                and (not in_body or exc.filename in (None, tmp))):
            raise _write_error(path, exc) from exc
        raise


@contextlib.contextmanager
def exclusive_lock(folder: str | os.PathLike, *, what: str = "a writer") -> Iterator[Path]:
    """Hold ``folder/.lock`` exclusively for the body: one writer per output folder.

    The folder is made (with its parents) if missing, and removed again if the body leaves it
    empty. A second process asking for the lock is refused at once. The lock is an
    ``fcntl.flock`` on the open file, so it vanishes with its process (``kill -9``
    included): a killed run leaves no stale lock, at most a ``.lock`` file nobody holds. The
    file holds the holder's pid and ``what`` for the refusal message, and is removed on exit.
    Where ``fcntl`` is missing (Windows) or the filesystem cannot lock, the body runs
    unlocked.

    Parameters
    ----------
    folder
        The output folder.
    what
        The holder, named in another process's refusal (e.g. ``"egomod train"``).

    Yields
    ------
    Path
        The lock file.

    Raises
    ------
    LockedError
        ``data/x is being written by pid 1234 (egomod simulate): wait for it to end or use
        another --out``.
    WriteError
        ``folder`` cannot be made (a file of that name, no permission).
    """
    folder = Path(folder)
    lock = folder / LOCK_FILE
    if folder.exists() and not folder.is_dir():
        raise WriteError(f"cannot write {lock}: {folder} is not a folder", errno.ENOTDIR,
                         os.strerror(errno.ENOTDIR), str(lock))
    created = not folder.exists()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _write_error(lock, exc) from exc
    try:
        import fcntl
    except ImportError:  # Windows: no flock
        fcntl = None
    fd = None
    try:
        while fcntl is not None:
            try:
                fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise _write_error(lock, exc) from exc
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 200, 0).decode("utf-8", "replace").split(maxsplit=1)
                os.close(fd)
                fd = None
                pid = holder[0] if holder else "unknown"
                by = f" ({holder[1].strip()})" if len(holder) > 1 else ""
                raise LockedError(f"{folder} is being written by pid {pid}{by}: wait for it "
                                  "to end or use another --out") from None
            except OSError:  # ENOLCK: a filesystem without locks
                os.close(fd)
                fd = None
                break
            # The holder removes the file on exit: if it did between our open and flock, we
            # locked a file nobody else will see; lock the new one instead.
            try:
                st, now = os.fstat(fd), os.stat(lock)
                if (st.st_dev, st.st_ino) == (now.st_dev, now.st_ino):
                    break
            except FileNotFoundError:
                pass
            os.close(fd)
            fd = None
        if fd is not None:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()} {what}\n".encode())
        yield lock
    finally:
        if fd is not None:
            with contextlib.suppress(OSError):
                os.unlink(lock)  # while still holding it: see the inode check above
            os.close(fd)
        if created:
            with contextlib.suppress(OSError):
                folder.rmdir()  # only if the body left it empty


def file_sha256(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes, read in 1 MiB blocks (a dataset's shards and scene
    files in its manifest; a person segmenter in an encoder's config)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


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
