"""Photo loading: any ordinary image file -> a float RGB :class:`~lifelike.types.Photo`.

JPEG, PNG, TIFF, WebP, BMP and single-frame GIF are read with Pillow (EXIF orientation applied);
16-bit and float images are decoded by OpenCV (Pillow flattens them to 8 bits). Every failure
raises a :class:`~lifelike.errors.LifelikeError` subclass whose message says what to do.

Two size limits, on purpose different:

* ``max_pixels`` (default 40 MP): a *large* photo is downscaled to it, with a warning; detail
  finer than the face's pores gains nothing and costs memory.
* ``bomb_pixels`` (default 250 MP): a header that declares more pixels than this is refused
  *before decoding* (a decompression bomb: a few kB that decode to gigabytes).
"""

from __future__ import annotations

import io
import logging
import os
import threading
import warnings
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np
from PIL import Image, ImageOps, UnidentifiedImageError

from lifelike.errors import DecompressionBombError, ImageDecodeError, InputFileError, LifelikeError
from lifelike.types import Photo

__all__ = ["load_photo", "photo_from_array", "save_png", "encode_png", "DEFAULT_MAX_PIXELS", "DEFAULT_BOMB_PIXELS"]

logger = logging.getLogger(__name__)

DEFAULT_MAX_PIXELS = 40_000_000
DEFAULT_BOMB_PIXELS = 250_000_000
#: Below this many pixels on the short side no face can be measured.
MIN_SIDE = 32
_SUPPORTED = {"JPEG", "PNG", "TIFF", "WEBP", "BMP", "GIF", "MPO"}
_PILLOW_LIMIT_LOCK = threading.Lock()


def load_photo(
    path: str | os.PathLike,
    *,
    max_pixels: int = DEFAULT_MAX_PIXELS,
    bomb_pixels: int = DEFAULT_BOMB_PIXELS,
) -> Photo:
    """Read a photo as float32 RGB in [0, 1].

    Parameters
    ----------
    path : path-like
        The image file.
    max_pixels : int, optional
        Photos with more pixels are downscaled (area interpolation) to this many, with a warning.
    bomb_pixels : int, optional
        Headers declaring more pixels than this are refused before decoding.

    Returns
    -------
    Photo
        ``pixels`` (h, w, 3) float32, EXIF orientation applied; ``scale`` < 1 if downscaled.

    Raises
    ------
    InputFileError
        Missing, unreadable, empty or a folder; or smaller than 32 px on a side.
    ImageDecodeError
        Not an image, an unsupported format, truncated/corrupt data, or an animation.
    DecompressionBombError
        The header declares more than ``bomb_pixels`` pixels.
    """
    path = Path(path)
    if max_pixels <= 0 or bomb_pixels <= 0:
        raise ValueError("max_pixels and bomb_pixels must be positive")
    if not path.exists():
        raise InputFileError(f"{path}: no such file; check the path")
    if path.is_dir():
        raise InputFileError(f"{path}: is a folder, not an image; give one photo file")
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise InputFileError(f"{path}: cannot be read ({exc.strerror}); check its permissions") from None
    if size == 0:
        raise InputFileError(f"{path}: the file is empty (0 bytes); re-export or re-download it")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputFileError(f"{path}: cannot be read ({exc.strerror}); check its permissions") from None

    pixels = _decode(data, str(path), bomb_pixels)
    original_size = (pixels.shape[1], pixels.shape[0])
    if min(original_size) < MIN_SIDE:
        raise InputFileError(
            f"{path}: the image is only {original_size[0]}x{original_size[1]} pixels; "
            f"a face needs a photo at least {MIN_SIDE} px on each side (ideally 500+)"
        )
    pixels, scale = _limit_pixels(pixels, max_pixels, str(path))
    return Photo(pixels=pixels, path=str(path), original_size=original_size, scale=scale)


def photo_from_array(array: np.ndarray, *, path: str | None = None) -> Photo:
    """Wrap an in-memory image (uint8/uint16/float, grey/RGB/RGBA) as a :class:`Photo`."""
    pixels = _to_float_rgb(np.asarray(array))
    return Photo(pixels=pixels, path=path, original_size=(pixels.shape[1], pixels.shape[0]))


@contextmanager
def _pillow_bomb_limit(pixels: int):
    """Pillow's decompression-bomb guard set to ``pixels`` for this decode only, then restored.

    ``Image.MAX_IMAGE_PIXELS`` is a module global of Pillow: the host application's value is
    put back afterwards (even on errors), and decodes of this module take turns, so a host's
    own concurrent ``Image.open`` sees at worst our limit, never none.
    """
    with _PILLOW_LIMIT_LOCK:
        previous = Image.MAX_IMAGE_PIXELS
        Image.MAX_IMAGE_PIXELS = pixels
        try:
            yield
        finally:
            Image.MAX_IMAGE_PIXELS = previous


def _decode(data: bytes, name: str, bomb_pixels: int) -> np.ndarray:
    try:
        with warnings.catch_warnings(), _pillow_bomb_limit(bomb_pixels):
            # Pillow warns above its limit and refuses twice above it; our header check below is
            # the one that counts (one clear error). It also warns about corrupt EXIF on stderr:
            # no warning may break the CLI's one-line errors.
            warnings.simplefilter("ignore")
            image = Image.open(io.BytesIO(data))  # reads the header only
            width, height = image.size
            if width * height > bomb_pixels:
                raise DecompressionBombError(
                    f"{name}: the header declares {width}x{height} = {width * height / 1e6:.0f} MP, "
                    f"above the {bomb_pixels / 1e6:.0f} MP safety limit (a decompression bomb?); "
                    "if the photo is genuine, downscale it first or raise bomb_pixels",
                    parameters=("bomb_pixels",),
                )
            if image.format not in _SUPPORTED:
                raise ImageDecodeError(
                    f"{name}: {image.format} images are not supported; save it as JPEG or PNG"
                )
            if getattr(image, "n_frames", 1) > 1 and image.format != "MPO":
                raise ImageDecodeError(
                    f"{name}: an animated {image.format} with {image.n_frames} frames; "
                    "export the one frame you want as PNG or JPEG"
                )
            orientation = image.getexif().get(0x0112, 1)
            if image.mode in ("I;16", "I;16B", "I;16L", "I", "F") or _is_high_bit_depth(image, data):
                pixels = _decode_high_bit_depth(data, name)
                if pixels is None:
                    pixels = _to_float_rgb(np.asarray(image))
                pixels = _apply_orientation(pixels, orientation)
            else:
                image = ImageOps.exif_transpose(image)
                pixels = _pil_to_float_rgb(image)
    except UnidentifiedImageError:
        if data[:4] in (b"II*\x00", b"MM\x00*"):  # TIFF layouts Pillow cannot read (float RGB...)
            return _decode_tiff(data, name, bomb_pixels)
        raise ImageDecodeError(
            f"{name}: not an image file (or a format we cannot read); give a JPEG, PNG, TIFF or WebP photo"
        ) from None
    except LifelikeError:
        raise
    except Image.DecompressionBombError as exc:  # twice above the limit: Pillow refuses before we look
        raise DecompressionBombError(
            f"{name}: above the {bomb_pixels / 1e6:.0f} MP safety limit ({_short(exc)}); "
            "if the photo is genuine, downscale it first or raise bomb_pixels",
            parameters=("bomb_pixels",),
        ) from None
    except Exception as exc:  # untrusted data: Pillow raises OSError, ValueError, TypeError, IndexError...
        raise ImageDecodeError(
            f"{name}: the image data is corrupt or truncated ({_short(exc)}); re-export or re-download it"
        ) from None
    if not np.isfinite(pixels).all():
        raise ImageDecodeError(f"{name}: the image contains NaN or infinite values; re-export it")
    return pixels


def _decode_tiff(data: bytes, name: str, bomb_pixels: int) -> np.ndarray:
    import tifffile

    try:
        with tifffile.TiffFile(io.BytesIO(data)) as tiff:
            page = tiff.pages[0]
            height, width = page.shape[:2]
            if width * height > bomb_pixels:
                raise DecompressionBombError(
                    f"{name}: the header declares {width}x{height} pixels, above the "
                    f"{bomb_pixels / 1e6:.0f} MP safety limit; downscale it first or raise bomb_pixels",
                    parameters=("bomb_pixels",),
                )
            array = page.asarray()
    except DecompressionBombError:
        raise
    except Exception as exc:  # tifffile raises many types for bad data
        raise ImageDecodeError(f"{name}: the TIFF data is corrupt or unsupported ({_short(exc)}); save it as PNG") from None
    return _to_float_rgb(array)


def _short(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return text[:120]


def _is_high_bit_depth(image: Image.Image, data: bytes) -> bool:
    # Pillow opens 16-bit RGB PNGs and TIFFs as 8-bit "RGB", silently dropping the low byte.
    if image.format == "PNG":
        return len(data) > 24 and data[24] > 8  # IHDR bit depth
    bits = getattr(image, "tag_v2", {}).get(258) if hasattr(image, "tag_v2") else None
    if bits is None:
        return False
    bits = bits if isinstance(bits, tuple) else (bits,)
    return max(bits) > 8


def _decode_high_bit_depth(data: bytes, name: str) -> np.ndarray | None:
    array = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED | cv2.IMREAD_IGNORE_ORIENTATION)
    if array is None:
        return None
    if array.ndim == 3 and array.shape[2] == 3:
        array = array[:, :, ::-1]  # OpenCV's BGR
    elif array.ndim == 3 and array.shape[2] == 4:
        array = array[:, :, [2, 1, 0, 3]]
    return _to_float_rgb(array)


def _pil_to_float_rgb(image: Image.Image) -> np.ndarray:
    if image.mode == "P":
        image = image.convert("RGBA")
    if image.mode in ("CMYK", "YCbCr", "LAB", "HSV"):
        image = image.convert("RGB")
    elif image.mode in ("1", "L", "LA", "RGB", "RGBA", "PA"):
        image = image.convert("RGBA" if "A" in image.mode else "RGB")
    else:
        image = image.convert("RGB")
    return _to_float_rgb(np.asarray(image))


def _to_float_rgb(array: np.ndarray) -> np.ndarray:
    if array.size == 0:
        raise ImageDecodeError("the image has no pixels")
    if array.dtype in (np.uint8, np.uint16):
        # One float32 copy, divided in place (the same bits as ``/``): a 16 MP photo is 192 MB a copy.
        pixels = array.astype(np.float32)
        np.divide(pixels, 255.0 if array.dtype == np.uint8 else 65535.0, out=pixels)
        if pixels.ndim == 3 and pixels.shape[2] == 3:
            return np.ascontiguousarray(pixels)  # already in [0, 1]
    elif array.dtype in (np.int32, np.uint32):
        pixels = array.astype(np.float32) / max(float(array.max()), 1.0)
    elif array.dtype.kind == "f":
        pixels = array.astype(np.float32)
        if pixels.size and np.isfinite(pixels).all() and pixels.max() > 1.0:
            pixels = pixels / pixels.max()
    elif array.dtype == bool:
        pixels = array.astype(np.float32)
    else:
        raise ImageDecodeError(f"unsupported pixel type {array.dtype}")
    if pixels.ndim == 2:
        pixels = np.repeat(pixels[:, :, None], 3, axis=2)
    elif pixels.ndim == 3 and pixels.shape[2] == 2:  # grey + alpha
        pixels = _over_grey(np.repeat(pixels[:, :, :1], 3, axis=2), pixels[:, :, 1:])
    elif pixels.ndim == 3 and pixels.shape[2] == 4:
        pixels = _over_grey(pixels[:, :, :3], pixels[:, :, 3:])
    elif not (pixels.ndim == 3 and pixels.shape[2] == 3):
        raise ImageDecodeError(f"unsupported image layout {array.shape}")
    return np.ascontiguousarray(np.clip(pixels, 0.0, 1.0), dtype=np.float32)


def _over_grey(rgb: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    # Transparent areas become mid grey: neither a black nor a white halo around a cut-out face.
    return rgb * alpha + 0.5 * (1.0 - alpha)


def _apply_orientation(pixels: np.ndarray, orientation: int) -> np.ndarray:
    """EXIF orientation (1-8) -> upright pixels, as ``ImageOps.exif_transpose`` does."""
    ops = {
        2: lambda a: a[:, ::-1],
        3: lambda a: a[::-1, ::-1],
        4: lambda a: a[::-1, :],
        5: lambda a: np.swapaxes(a, 0, 1),
        6: lambda a: np.rot90(a, -1),
        7: lambda a: np.swapaxes(a[::-1, ::-1], 0, 1),
        8: lambda a: np.rot90(a, 1),
    }
    op = ops.get(int(orientation))
    return np.ascontiguousarray(op(pixels)) if op else pixels


def _limit_pixels(pixels: np.ndarray, max_pixels: int, name: str) -> tuple[np.ndarray, float]:
    height, width = pixels.shape[:2]
    if width * height <= max_pixels:
        return pixels, 1.0
    scale = float(np.sqrt(max_pixels / (width * height)))
    new_size = (max(1, int(width * scale)), max(1, int(height * scale)))
    logger.warning(
        "%s: %dx%d is above the %.0f MP pixel limit; downscaled to %dx%d (raise --max-pixels to keep it)",
        name, width, height, max_pixels / 1e6, *new_size,
    )
    resized = cv2.resize(pixels, new_size, interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(resized, dtype=np.float32), new_size[0] / width


def save_png(path: str | os.PathLike, image: np.ndarray, *, bits: int = 8) -> None:
    """Save an RGB (or grey) image as PNG, 8 or 16 bits per channel (see :func:`encode_png`).

    Encoded in memory and written by Python, so a full disk raises ``OSError`` (which the output
    stage turns into an ``OutputError`` naming the folder) instead of libpng printing on stderr.
    """
    Path(path).write_bytes(encode_png(image, bits=bits))


#: zlib level 1 with the run-length strategy: on photos, normal maps and masks it is 2-3x faster
#: than level 3 and the files are as small or smaller (measured in docs/design/exports.md, "PNG at zlib level 1").
_PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]


def encode_png(image: np.ndarray, *, bits: int = 8) -> bytes:
    """An RGB (or grey) image as PNG file bytes, 8 or 16 bits per channel.

    Parameters
    ----------
    image : (h, w, 3) or (h, w) uint8, uint16, bool or float in [0, 1]
    bits : {8, 16}
        For float input: the bit depth to quantise to.

    Returns
    -------
    bytes
        The PNG file (lossless; also what a glTF texture embeds).
    """
    array = np.asarray(image)
    if array.dtype == bool:
        array = array.astype(np.uint8) * 255
    if array.dtype != np.uint8 and array.dtype != np.uint16:
        scale = 255.0 if bits == 8 else 65535.0
        # float32 is exact enough for 16-bit counts and half the memory of a float64 copy.
        quantised = np.multiply(array, np.float32(scale), dtype=np.float32)
        quantised += np.float32(0.5)
        np.clip(quantised, 0, scale, out=quantised)
        array = quantised.astype(np.uint8 if bits == 8 else np.uint16)
    if array.ndim == 3:
        array = array[:, :, ::-1]  # OpenCV encodes BGR (it copies a non-contiguous view itself)
    ok, encoded = cv2.imencode(".png", np.ascontiguousarray(array), _PNG_PARAMS)
    if not ok:
        raise ValueError(f"cannot encode a PNG (shape {array.shape}, {array.dtype})")
    return encoded.tobytes()
