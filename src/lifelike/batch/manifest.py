"""The batch manifest (one JSON line per finished photo, appended atomically) and OUTDIR upkeep."""

from __future__ import annotations

import fcntl
import json
import logging
import os
import re
import shutil
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Iterator

from lifelike.errors import UsageError

__all__ = ["MANIFEST", "MANIFEST_SCHEMA", "PhotoSummary", "append_manifest", "read_manifest", "outputs_complete",
           "remove_stale_staging"]

logger = logging.getLogger(__name__)

MANIFEST = "manifest.jsonl"
MANIFEST_SCHEMA = "lifelike.batch/1"
_STAGING = re.compile(r"^\..+\.(tmp|old|run)-[^/]+$")  # write_outputs' staging / swap folders, job markers


@dataclass(frozen=True)
class PhotoSummary:
    """What one photo's job did: one manifest line.

    Attributes
    ----------
    input : str                 absolute path of the photo.
    name : str                  its folder under OUTDIR.
    sha256 : str or None        hex digest of the file's bytes (None if unreadable).
    status : str                ``"ok"`` or ``"failed"``.
    error : str or None         the one-line message of a failure.
    error_type : str or None    the error class (``NoFaceError``, ...).
    error_parameters : list of str
        The library parameters ``error`` names (:attr:`~lifelike.errors.LifelikeError.parameters`):
        the CLI writes them as its flags when it shows the failure.
    exit_code : int             what ``lifelike reconstruct`` would exit with (0 when ok).
    seconds : float             wall time of the job on its worker.
    cpu_seconds : float         CPU time of the worker process during the job (one thread per job).
    outputs : dict[str, str]    role -> path relative to OUTDIR (empty when failed).
    warnings : list[str]
    worker : str                ``host:pid`` that ran it.
    """

    input: str
    name: str
    sha256: str | None
    status: str
    error: str | None
    error_type: str | None
    exit_code: int
    seconds: float
    cpu_seconds: float = 0.0
    outputs: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    worker: str = ""
    error_parameters: list = field(default_factory=list)

    def record(self) -> dict:
        """The manifest line's JSON object."""
        finished = datetime.now(timezone.utc).isoformat(timespec="seconds")
        return {"schema": MANIFEST_SCHEMA, **asdict(self), "finished": finished}


def append_manifest(path: str | os.PathLike, record: dict) -> None:
    """Append one complete JSON line with a single ``O_APPEND`` write, then ``fsync``."""
    line = (json.dumps(record, ensure_ascii=False) + "\n").encode("utf-8")
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            written = os.write(fd, line)
            if written != len(line):  # only on a full disk; the reader skips the torn line
                raise OSError(28, "short write to the manifest (disk full?)")
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError as exc:
        from lifelike.io.atomic import output_error

        raise output_error(path, exc) from None


def read_manifest(path: str | os.PathLike) -> dict[str, dict]:
    """The last record of each output name; torn or garbled lines are skipped with a warning."""
    records: dict[str, dict] = {}
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        return records
    for number, line in enumerate(data.split(b"\n"), 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line.decode("utf-8"))
            records[record["name"]] = record
        except (ValueError, KeyError, TypeError):
            logger.warning("%s line %d is incomplete (a killed run?); that photo will be redone", path, number)
    return records


def _close_torn_line(path: Path) -> None:
    """End a torn last line (a kill mid-write) so the next append starts a line of its own."""
    try:
        with open(path, "rb") as handle:
            handle.seek(0, os.SEEK_END)
            if handle.tell() == 0:
                return
            handle.seek(-1, os.SEEK_END)
            torn = handle.read(1) != b"\n"
    except FileNotFoundError:
        return
    if torn:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND)
        try:
            os.write(fd, b"\n")
            os.fsync(fd)
        finally:
            os.close(fd)


def outputs_complete(outdir: str | os.PathLike, name: str) -> bool:
    """True if ``OUTDIR/name/result.json`` parses and every file it lists exists and is non-empty."""
    folder = Path(outdir) / name
    try:
        result = json.loads((folder / "result.json").read_text(encoding="utf-8"))
        return all((folder / rel).is_file() and (folder / rel).stat().st_size > 0 for rel in result["files"].values())
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return False


def remove_stale_staging(outdir: str | os.PathLike) -> int:
    """Remove the hidden staging folders (``.<name>.tmp-*``, ``.<name>.old-*``) and job markers
    (``.<name>.run-*``) a killed run left; return how many."""
    removed = 0
    for entry in Path(outdir).iterdir():
        if _STAGING.match(entry.name):
            if entry.is_dir():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)
            removed += 1
    if removed:
        logger.info("removed %d unfinished staging folder(s) in %s", removed, outdir)
    return removed


@contextmanager
def _locked(manifest: Path) -> Iterator[None]:
    """Hold an exclusive lock on the manifest for the whole batch (released even by kill -9)."""
    fd = os.open(manifest, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise UsageError(f"another lifelike batch is writing into {manifest.parent}; wait for it to finish or choose another -o") from None
        yield
    finally:
        os.close(fd)
