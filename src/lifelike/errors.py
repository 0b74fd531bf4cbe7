"""The one exception family of the library, and the CLI exit code of each class of failure.

Every failure a user can cause (a bad file, no face, a template that does not fit, a limit hit)
raises a subclass of :class:`LifelikeError` whose message says what is wrong and what to do. The
CLI prints that message on one line and exits with the class's ``exit_code``; anything else is a
bug and keeps its traceback.
"""

from __future__ import annotations

import re
from collections.abc import Mapping

__all__ = [
    "LifelikeError",
    "UsageError",
    "InputFileError",
    "ImageDecodeError",
    "DecompressionBombError",
    "NoFaceError",
    "MeshInputError",
    "TemplateError",
    "VideoError",
    "LimitExceededError",
    "OutputError",
    "MissingDependencyError",
    "EXIT_CODES",
]


class LifelikeError(Exception):
    """Base class: a failure with a message a person can act on.

    A message that names a parameter of the library (``max_pixels``, ``face``) lists it in
    ``parameters``; :meth:`message_for` then writes each such name as the caller spells it (the CLI
    passes its table of flags, so a library user reads ``max_pixels`` and a CLI user ``--max-pixels``).
    """

    exit_code = 1

    def __init__(self, message: str = "", *, parameters: tuple[str, ...] = ()):
        super().__init__(message)
        self.parameters = tuple(parameters)

    def message_for(self, spelling: Mapping[str, str]) -> str:
        """The message with every named parameter found in ``spelling`` replaced by its spelling there.

        A name inside a path (``/data/face/clip.mp4``, ``face.mp4``) or a longer word (``faces``)
        stays as it is: only the name between spaces, punctuation or brackets is the parameter.
        """
        message = str(self)
        for name in self.parameters:
            if name in spelling:
                message = re.sub(rf"(?<![\w\-/\\.]){re.escape(name)}(?![\w\-/\\]|\.\w)", spelling[name], message)
        return message


class UsageError(LifelikeError):
    """Wrong arguments or options (an existing output folder without ``--force``...)."""

    exit_code = 2


class InputFileError(LifelikeError):
    """The input path is missing, unreadable, empty or a folder."""

    exit_code = 3


class ImageDecodeError(InputFileError):
    """The file is not an image we can decode, or it is truncated or corrupt."""

    exit_code = 4


class DecompressionBombError(ImageDecodeError):
    """The image header declares more pixels than the hard safety limit."""

    exit_code = 5


class NoFaceError(LifelikeError):
    """No usable face was found (none at all, or too small / cut by the border)."""

    exit_code = 6


class MeshInputError(LifelikeError):
    """A mesh file is malformed: NaN vertices, indices out of range, no triangles..."""

    exit_code = 7


class TemplateError(LifelikeError):
    """An expression template is unusable (no morph targets, does not fit the face...)."""

    exit_code = 8


class VideoError(LifelikeError):
    """A video cannot be read, or no frame in it has a trackable face."""

    exit_code = 9


class LimitExceededError(LifelikeError):
    """A configured time, memory or size limit was hit; the message names the limit."""

    exit_code = 10


class OutputError(LifelikeError):
    """The output cannot be written (permissions, disk full...); nothing partial is left."""

    exit_code = 11


class MissingDependencyError(LifelikeError):
    """An optional dependency or asset is absent; the message gives the command that installs it."""

    exit_code = 12


#: Exit code of every error class, for the README's table and the CLI.
EXIT_CODES = {
    cls.__name__: cls.exit_code
    for cls in (
        LifelikeError,
        UsageError,
        InputFileError,
        ImageDecodeError,
        DecompressionBombError,
        NoFaceError,
        MeshInputError,
        TemplateError,
        VideoError,
        LimitExceededError,
        OutputError,
        MissingDependencyError,
    )
}
