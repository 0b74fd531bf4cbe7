"""Batch inputs: photos, folders and lists of paths -> jobs with stable, unique folder names."""

from __future__ import annotations

import hashlib
import os
import re
import unicodedata
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator, Sequence

from lifelike.errors import InputFileError, UsageError

__all__ = ["IMAGE_SUFFIXES", "LIST_SUFFIXES", "BatchJob", "discover_inputs", "output_name", "plan_jobs", "file_sha256"]

#: Files taken from folders (case-insensitive); a file named explicitly is tried whatever its type.
IMAGE_SUFFIXES = frozenset({".jpg", ".jpeg", ".jpe", ".jfif", ".png", ".tif", ".tiff", ".webp", ".bmp", ".gif", ".mpo"})
#: A file with one of these suffixes is a list of inputs, one per line.
LIST_SUFFIXES = frozenset({".txt", ".lst", ".list"})
_NAME_HASH = 10  # hex digits of sha1(resolved path) in a folder name: 40 bits


@dataclass(frozen=True)
class BatchJob:
    """One photo to do: ``source`` (absolute path) -> ``OUTDIR/name/``."""

    source: Path
    name: str


def discover_inputs(inputs: Sequence[str | os.PathLike], *, exclude: str | os.PathLike | None = None) -> list[Path]:
    """Expand files, folders (recursive, image types only) and lists of paths into photos.

    Parameters
    ----------
    inputs : sequence of path-like
        A file is a photo, unless its suffix is in :data:`LIST_SUFFIXES`: then each non-blank
        line not starting with ``#`` is a photo or folder, relative to the list's own folder.
        Folders are walked recursively in sorted order, skipping hidden entries and ``exclude``.
    exclude : path-like, optional
        A folder never walked into (the batch's OUTDIR, whose pictures are images too).

    Returns
    -------
    list of Path
        Absolute, resolved, each once, in the order given. Missing entries of a list are kept
        (their job fails and is recorded); a missing command-line input raises.

    Raises
    ------
    InputFileError
        A command-line input does not exist, or a list cannot be read.
    """
    skip = Path(exclude).resolve() if exclude is not None else None
    found: dict[Path, None] = {}
    for item in inputs:
        path = Path(item)
        if not path.exists():
            raise InputFileError(f"{path}: no such file or folder; check the path")
        if path.is_file() and path.suffix.lower() in LIST_SUFFIXES:
            for entry in _read_list(path):
                if entry.is_dir():
                    found.update(dict.fromkeys(_walk(entry, skip)))
                else:
                    found[entry.resolve()] = None
        elif path.is_dir():
            found.update(dict.fromkeys(_walk(path, skip)))
        else:
            found[path.resolve()] = None
    return list(found)


def _read_list(path: Path) -> list[Path]:
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(f"{path}: cannot read the list of photos ({exc}); give a UTF-8 text file, one path a line") from None
    entries = [line.strip() for line in lines]
    return [path.parent / entry for entry in entries if entry and not entry.startswith("#")]


def _walk(folder: Path, skip: Path | None) -> Iterator[Path]:
    for root, dirs, files in os.walk(folder.resolve(), followlinks=False):
        here = Path(root)
        dirs[:] = sorted(d for d in dirs if not d.startswith(".") and (skip is None or (here / d).resolve() != skip))
        for name in sorted(files):
            if not name.startswith(".") and Path(name).suffix.lower() in IMAGE_SUFFIXES:
                yield (here / name).resolve()


def output_name(path: str | os.PathLike) -> str:
    """A stable, unique folder name for a photo: ``<safe stem>-<sha1 of the resolved path>``.

    The stem keeps letters and digits of any script (NFC), other characters become ``_``, so the
    name never holds a separator, ``..``, a leading dot or dash, and fits any file system's limit.
    """
    resolved = Path(path).resolve()
    stem = unicodedata.normalize("NFC", resolved.stem)
    stem = re.sub(r"[^\w-]+", "_", stem).strip("_-")[:48] or "photo"
    digest = hashlib.sha1(os.fsencode(str(resolved))).hexdigest()[:_NAME_HASH]
    return f"{stem}-{digest}"


def plan_jobs(photos: Iterable[Path]) -> list[BatchJob]:
    """One :class:`BatchJob` per photo; raises if two names collide (never in practice)."""
    jobs = [BatchJob(Path(p), output_name(p)) for p in photos]
    names = [job.name for job in jobs]
    if len(set(names)) != len(names):
        raise UsageError("two inputs map to the same output name; rename one of them")
    return jobs


def file_sha256(path: str | os.PathLike) -> str:
    """Hex sha256 of a file's bytes, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
