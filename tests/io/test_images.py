"""Photo loading: every format and layout the brief lists, and every failure with its error."""

from __future__ import annotations

import io
import logging
import struct
import zlib

import numpy as np
import pytest
from PIL import Image, ImageOps

from lifelike.errors import DecompressionBombError, ImageDecodeError, InputFileError, LifelikeError
from lifelike.io.images import load_photo


@pytest.fixture(scope="module")
def rgb() -> np.ndarray:
    rng = np.random.default_rng(0)
    base = np.linspace(0, 255, 96 * 64 * 3).reshape(96, 64, 3)
    return np.clip(base + rng.normal(0, 20, base.shape), 0, 255).astype(np.uint8)


def test_real_photo(photo_paths):
    photo = load_photo(photo_paths["028"])
    assert photo.pixels.shape == (1000, 1000, 3) and photo.pixels.dtype == np.float32
    assert 0 <= photo.pixels.min() and photo.pixels.max() <= 1 and photo.scale == 1.0


@pytest.mark.parametrize("fmt,suffix", [("JPEG", "jpg"), ("PNG", "png"), ("TIFF", "tif"), ("WEBP", "webp"), ("BMP", "bmp")])
def test_formats(tmp_path, rgb, fmt, suffix):
    path = tmp_path / f"photo.{suffix}"
    Image.fromarray(rgb).save(path, fmt, **({"quality": 95} if fmt in ("JPEG", "WEBP") else {}))
    photo = load_photo(path)
    assert photo.pixels.shape == (96, 64, 3)
    tolerance = 12 / 255 if fmt in ("JPEG", "WEBP") else 1e-6
    assert np.abs(photo.pixels - rgb / 255).mean() < tolerance


@pytest.mark.parametrize("orientation", range(1, 9))
def test_exif_orientation_is_applied(tmp_path, rgb, orientation):
    image = Image.fromarray(rgb)
    exif = image.getexif()
    exif[0x0112] = orientation
    path = tmp_path / f"o{orientation}.png"
    image.save(path, exif=exif.tobytes())
    expected = np.asarray(ImageOps.exif_transpose(Image.open(path))) / 255
    assert np.allclose(load_photo(path).pixels, expected, atol=1e-6)


def test_grey_rgba_palette_cmyk(tmp_path, rgb):
    Image.fromarray(rgb[:, :, 0]).save(tmp_path / "grey.png")
    grey = load_photo(tmp_path / "grey.png").pixels
    assert np.allclose(grey[:, :, 0], grey[:, :, 2]) and np.allclose(grey[:, :, 0], rgb[:, :, 0] / 255, atol=1e-6)

    rgba = np.dstack([rgb, np.full(rgb.shape[:2], 255, np.uint8)])
    rgba[:10, :10, 3] = 0
    Image.fromarray(rgba).save(tmp_path / "rgba.png")
    pixels = load_photo(tmp_path / "rgba.png").pixels
    assert np.allclose(pixels[:10, :10], 0.5) and np.allclose(pixels[20:, 20:], rgb[20:, 20:] / 255, atol=1e-6)

    palette = Image.fromarray(rgb).convert("P", palette=Image.ADAPTIVE, colors=64)
    palette.info["transparency"] = 0
    palette.save(tmp_path / "palette.png", transparency=0)
    assert load_photo(tmp_path / "palette.png").pixels.shape == (96, 64, 3)

    Image.fromarray(rgb).convert("CMYK").save(tmp_path / "cmyk.jpg", quality=95)
    cmyk = load_photo(tmp_path / "cmyk.jpg").pixels
    assert np.abs(cmyk - rgb / 255).mean() < 0.05


def test_16_bit_and_float(tmp_path, rgb):
    import cv2
    import tifffile

    sixteen = (rgb.astype(np.uint16) * 257)
    sixteen[0, 0] = [1, 2, 3]  # a value no 8-bit image holds
    cv2.imwrite(str(tmp_path / "16.png"), sixteen[:, :, ::-1])
    photo = load_photo(tmp_path / "16.png")
    assert photo.pixels[0, 0, 0] == pytest.approx(1 / 65535, abs=1e-7)
    assert np.allclose(photo.pixels[1:], rgb[1:] / 255, atol=1e-6)
    tifffile.imwrite(tmp_path / "16.tif", sixteen, photometric="rgb")
    assert np.allclose(load_photo(tmp_path / "16.tif").pixels[1:], rgb[1:] / 255, atol=1e-6)
    tifffile.imwrite(tmp_path / "float.tif", (rgb / 255).astype(np.float32), photometric="rgb")
    assert np.allclose(load_photo(tmp_path / "float.tif").pixels, rgb / 255, atol=1e-6)


def test_pixel_limit_downscales_with_a_warning(tmp_path, rgb, caplog):
    Image.fromarray(rgb).save(tmp_path / "p.png")
    with caplog.at_level(logging.WARNING, logger="lifelike"):
        photo = load_photo(tmp_path / "p.png", max_pixels=96 * 64 // 4)
    assert photo.pixels.shape[:2] == (48, 32) and photo.scale == pytest.approx(0.5)
    assert photo.original_size == (64, 96) and "pixel limit" in caplog.text


def _png_header_only(width: int, height: int) -> bytes:
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"")) + chunk(b"IEND", b"")


@pytest.mark.parametrize(
    "name,content,error,words",
    [
        ("empty.jpg", b"", InputFileError, "empty"),
        ("text.jpg", b"this is not an image\n" * 10, ImageDecodeError, "not an image"),
        ("bomb.png", _png_header_only(50000, 50000), DecompressionBombError, "safety limit"),
    ],
)
def test_bad_files(tmp_path, name, content, error, words):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(error, match=words) as info:
        load_photo(path)
    assert "\n" not in str(info.value)


def test_truncated_jpeg_and_png(tmp_path, rgb):
    for fmt in ("JPEG", "PNG"):
        buffer = io.BytesIO()
        Image.fromarray(np.tile(rgb, (4, 4, 1))).save(buffer, fmt)
        path = tmp_path / f"cut.{fmt.lower()}"
        path.write_bytes(buffer.getvalue()[: len(buffer.getvalue()) // 2])
        with pytest.raises(ImageDecodeError, match="corrupt or truncated"):
            load_photo(path)


def test_missing_folder_tiny_animated(tmp_path, rgb):
    with pytest.raises(InputFileError, match="no such file"):
        load_photo(tmp_path / "nope.jpg")
    with pytest.raises(InputFileError, match="folder"):
        load_photo(tmp_path)
    Image.fromarray(rgb[:1, :1]).save(tmp_path / "one.png")
    with pytest.raises(InputFileError, match="1x1"):
        load_photo(tmp_path / "one.png")
    frames = [Image.fromarray(np.roll(rgb, k, axis=1)) for k in range(3)]
    frames[0].save(tmp_path / "anim.gif", save_all=True, append_images=frames[1:])
    with pytest.raises(ImageDecodeError, match="animated"):
        load_photo(tmp_path / "anim.gif")


def test_every_error_is_one_family():
    for error in (InputFileError, ImageDecodeError, DecompressionBombError):
        assert issubclass(error, LifelikeError)
    codes = {InputFileError.exit_code, ImageDecodeError.exit_code, DecompressionBombError.exit_code}
    assert len(codes) == 3 and 0 not in codes
