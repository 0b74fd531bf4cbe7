"""Atomic file writes: a file is either written completely or not at all.

Every writer of :mod:`lifelike.io` writes to a temporary file in the destination folder and
``os.replace``-s it onto the final name only when the writer returned normally, so a crash, a full
disk or an exception midway never leaves a partial file behind. ``OSError`` of the kinds a user can
fix (no space, no permission, read-only file system, missing folder) becomes
:class:`lifelike.errors.OutputError` with a message that names the path and the fix.
"""

from __future__ import annotations

import errno
import logging
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from lifelike.errors import OutputError

__all__ = ["atomic_path", "atomic_write_bytes", "atomic_write_text", "output_error"]

logger = logging.getLogger(__name__)

_FIXES = {
    errno.ENOSPC: "the disk is full; free some space or choose another output folder",
    errno.EDQUOT: "the disk quota is exceeded; free some space or choose another output folder",
    errno.EACCES: "permission denied; choose a folder you can write to",
    errno.EPERM: "operation not permitted; choose a folder you can write to",
    errno.EROFS: "the file system is read-only; choose a writable output folder",
    errno.ENOENT: "the folder does not exist; create it first or choose another output folder",
    errno.ENOTDIR: "a part of the path is not a folder; choose another output path",
    errno.EISDIR: "the path is a folder; give a file name",
}


def output_error(path: os.PathLike | str, exc: OSError) -> OutputError:
    """Turn an ``OSError`` raised while writing ``path`` into an :class:`OutputError`."""
    fix = _FIXES.get(exc.errno, "check the output path and try again")
    reason = exc.strerror or type(exc).__name__
    return OutputError(f"cannot write {os.fspath(path)}: {reason} ({fix})")


@contextmanager
def atomic_path(path: os.PathLike | str) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; move it onto ``path`` on success.

    Parameters
    ----------
    path : path-like
        The final file. Its folder must exist.

    Yields
    ------
    tmp : Path
        A fresh, empty file in the same folder (same file system, so the final ``os.replace`` is
        atomic). Write the whole file there. It keeps ``path``'s suffix, because some writers
        (usd-core) choose the format by suffix.

    Raises
    ------
    OutputError
        The temporary file cannot be created, written or moved (disk full, permissions, ...).
        The temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    try:
        fd, name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}", dir=path.parent)
        os.close(fd)
    except OSError as exc:
        raise output_error(path, exc) from exc
    tmp = Path(name)
    try:
        yield tmp
        # mkstemp creates mode 0600; give the result the usual umask-based permissions.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except OSError as exc:
        _remove(tmp)
        raise output_error(path, exc) from exc
    except BaseException:
        _remove(tmp)
        raise
    logger.debug("wrote %s", path)


def atomic_write_bytes(path: os.PathLike | str, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        # no fsync: the promise is "no partial file when a writer fails", not power-loss durability,
        # and syncing a 100 MB file costs more than writing it
        tmp.write_bytes(data)


def atomic_write_text(path: os.PathLike | str, text: str) -> None:
    """Write ``text`` (UTF-8, ``\\n`` line ends) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def _remove(tmp: Path) -> None:
    try:
        tmp.unlink()
    except FileNotFoundError:
        pass
    except OSError:  # pragma: no cover - nothing more can be done about it
        logger.warning("could not remove temporary file %s", tmp)
