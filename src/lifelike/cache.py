"""Arrays that take seconds to build and never change for the same inputs, kept on disk.

One folder, ``$XDG_CACHE_HOME/lifelike`` (``~/.cache/lifelike``): the templates built from the
anny wheel (:func:`lifelike.rig.templates.cached_build`) and the landmark basis of a rig that a
performance drives (:func:`lifelike.video.performance.rig_landmarks`). Every entry is one
``.npz`` named by a hash of what it was built from, so a changed input or recipe simply builds a
new entry; nothing is ever pickled.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Callable

import numpy as np

from lifelike.errors import OutputError
from lifelike.io.atomic import atomic_path

__all__ = ["cache_dir", "cached_arrays"]

logger = logging.getLogger(__name__)


def cache_dir() -> Path:
    """``$XDG_CACHE_HOME/lifelike``, or ``~/.cache/lifelike``."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "lifelike"


def cached_arrays(path: Path, build: Callable[[], dict[str, np.ndarray]], what: str) -> dict[str, np.ndarray]:
    """The arrays in ``path`` (an ``.npz``), or ``build()``'s, saved there for next time.

    An unreadable entry is rebuilt with a warning; a folder that cannot be written only costs the
    build next time. The entry is written through :func:`lifelike.io.atomic.atomic_path` (a
    temporary name, then a rename), so two processes building the same entry at once (a batch's
    workers) never read a half-written file.
    """
    if path.is_file():
        try:
            with np.load(path, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            logger.warning("ignoring unreadable cache %s (%s); rebuilding", path, exc)
    data = build()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            np.savez(tmp, **data)
    except (OSError, OutputError) as exc:
        logger.warning("could not cache %s in %s (%s); it will be rebuilt next time", what, path.parent, exc)
    return data
