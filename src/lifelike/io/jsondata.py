"""Results as JSON data: the one conversion of numpy values for ``result.json`` and glTF extras."""

from __future__ import annotations

import numpy as np

__all__ = ["jsonable"]


def jsonable(value, *, digits: int | None = None, strict: bool = True):
    """``value`` with numpy scalars and arrays turned into JSON types, NaN and infinities into None.

    Parameters
    ----------
    value : dict, list, tuple, ndarray, numpy scalar, str, int, float, bool or None
        Dict keys become strings, tuples lists.
    digits : int, optional
        Round every float to this many decimals (``result.json``: 6, so that a file compares
        across runs and platforms); None keeps them.
    strict : bool
        Raise ``ValueError`` on anything else (glTF extras must be JSON); False passes it through.
    """
    if isinstance(value, dict):
        return {str(k): jsonable(v, digits=digits, strict=strict) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v, digits=digits, strict=strict) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist(), digits=digits, strict=strict)
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        if not np.isfinite(value):
            return None  # JSON has no NaN
        return value if digits is None else round(value, digits)
    if value is None or isinstance(value, (str, int, bool)) or not strict:
        return value
    raise ValueError(f"extras must be JSON data, got {type(value).__name__}")
