"""Helpers shared by the benchmark scripts: data paths, photo sets, tables, JSON."""

from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path

import numpy as np

from lifelike.testing.data import shared_data

REPO = Path(__file__).resolve().parents[1]
_DATA = shared_data(REPO)
SHARED_DATA, PHOTOS, ICT_NPZ = _DATA.root, _DATA.photos, _DATA.ict_npz


def shared_photos() -> dict[str, np.ndarray]:
    """The shared CC0 photos and scikit-image's astronaut, as float RGB arrays."""
    import skimage.data

    from lifelike.io.images import load_photo

    photos = {}
    for path in sorted(PHOTOS.glob("*.jpg")):
        photos[path.stem] = load_photo(path).pixels
    photos["astronaut"] = skimage.data.astronaut().astype(np.float32) / 255.0
    return photos


def upscale(pixels: np.ndarray, factor: float) -> np.ndarray:
    import cv2

    if factor == 1:
        return pixels
    h, w = pixels.shape[:2]
    return cv2.resize(pixels, (int(round(w * factor)), int(round(h * factor))), interpolation=cv2.INTER_CUBIC)


def median(values) -> float:
    return float(statistics.median(values))


def print_table(title: str, columns: list[str], rows: list[list]) -> None:
    """A plain-text table on stdout."""
    text = [[_fmt(v) for v in row] for row in rows]
    widths = [max(len(c), *(len(r[i]) for r in text)) if text else len(c) for i, c in enumerate(columns)]
    print(f"\n## {title}\n")
    print("| " + " | ".join(c.ljust(w) for c, w in zip(columns, widths)) + " |")
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for row in text:
        print("| " + " | ".join(v.rjust(w) for v, w in zip(row, widths)) + " |")
    sys.stdout.flush()


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.3f}" if abs(value) < 100 else f"{value:.1f}"
    return str(value)


def write_json(path: str | None, payload: dict) -> None:
    if path:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(payload, indent=1) + "\n")
        print(f"\nwrote {path}")
