"""usd-core's own validators (``UsdValidation``, what ``usdchecker`` runs) as a test helper."""

from __future__ import annotations

from pathlib import Path


def usd_problems(path: Path) -> list[str]:
    """Every problem that all of usd-core's registered validators report for the stage at ``path``."""
    from pxr import Usd, UsdValidation

    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    errors = UsdValidation.ValidationContext(validators).Validate(Usd.Stage.Open(str(path)))
    return [f"{e.GetName()}: {e.GetMessage()}" for e in errors]
