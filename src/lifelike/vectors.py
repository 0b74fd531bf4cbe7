"""Small vector helpers shared by every stage."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["unit_rows", "euler_degrees"]


def unit_rows(a: np.ndarray) -> np.ndarray:
    """``a`` with each vector along the last axis scaled to unit length; zero (and NaN) vectors become zero."""
    length = np.linalg.norm(a, axis=-1, keepdims=True)
    return np.where(length > 0, a / np.where(length > 0, length, 1.0), 0.0)


def euler_degrees(rotation: np.ndarray) -> dict[str, float]:
    """Yaw (about the down axis), pitch (about right) and roll (about forward), in degrees."""
    r = rotation
    yaw = math.degrees(math.atan2(-r[2, 0], r[2, 2]))
    pitch = math.degrees(math.asin(float(np.clip(r[2, 1], -1, 1))))
    roll = math.degrees(math.atan2(r[1, 0], r[0, 0]))
    return {"yaw": round(yaw, 3), "pitch": round(pitch, 3), "roll": round(roll, 3)}
