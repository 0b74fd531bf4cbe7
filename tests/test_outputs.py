"""The output folder's maps: they cover the face's box (not the whole photo), the exported UVs
address them exactly, the banded normal map is the normal map, and the report embeds the reduced
copies it is given instead of decoding the big files again (docs/design/pipeline.md, "Speed and memory at 16 MP")."""

from __future__ import annotations

import base64
import io
import json
import re

import numpy as np
import pytest
from PIL import Image


def _texels(uv: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Row and column of the texel whose centre a UV (v up) addresses."""
    width, height = size
    col = np.rint(uv[:, 0] * width - 0.5).astype(int)
    row = np.rint((1.0 - uv[:, 1]) * height - 0.5).astype(int)
    return row, col


def test_maps_cover_the_face_box_and_the_uvs_address_them(character, character_dir):
    from lifelike.detail.maps import displacement_map, normal_map
    from lifelike.io.gltf import read_glb
    from lifelike.pictures import to_uint8

    result = json.loads((character_dir / "result.json").read_text())
    x0, y0, x1, y1 = result["maps"]["box_px"]
    assert result["maps"]["size_px"] == [x1 - x0, y1 - y0] and result["maps"]["map_px_per_photo_px"] == 1.0
    # The face of the 500 px photo does not fill it: the maps are smaller than the photo ...
    assert (x1 - x0) * (y1 - y0) < 0.9 * character.photo.width * character.photo.height
    # ... but hold every vertex.
    pixel = character.mesh.pixel
    assert pixel[:, 0].min() >= x0 and pixel[:, 0].max() < x1 and pixel[:, 1].min() >= y0 and pixel[:, 1].max() < y1

    texture = np.asarray(Image.open(character_dir / "maps/photo.png"))
    normal = np.asarray(Image.open(character_dir / "maps/normal.png"))
    displacement = np.asarray(Image.open(character_dir / "maps/displacement.png"))
    assert texture.shape[:2] == normal.shape[:2] == displacement.shape == (y1 - y0, x1 - x0)

    scene = read_glb(character_dir / "face.glb")  # the pixel-aligned face (character.glb is the head)
    assert scene.mesh.n_vertices == character.mesh.n_vertices
    row, col = _texels(scene.mesh.uv, (x1 - x0, y1 - y0))
    # Each vertex's UV lands on the texel of its own pixel, and that texel holds the full-photo value.
    assert np.array_equal(col + x0, pixel[:, 0]) and np.array_equal(row + y0, pixel[:, 1])
    photo = to_uint8(character.photo.pixels)
    assert np.array_equal(texture[row, col], photo[pixel[:, 1], pixel[:, 0]])
    full_normal = normal_map(character.detail, character.coarse_surface)
    assert np.array_equal(normal[row, col], full_normal[pixel[:, 1], pixel[:, 0]])
    full_displacement, _ = displacement_map(character.detail, character.coarse_surface)
    assert np.array_equal(displacement[row, col], full_displacement[pixel[:, 1], pixel[:, 0]])
    assert (displacement != 32768).any()  # the wrinkles are in it


def test_capped_window_keeps_uvs_on_their_pixels():
    """A box larger than the cap is downscaled; the UVs still land where their pixel went."""
    from lifelike.outputs import MapWindow

    mask = np.zeros((2000, 3000), bool)
    mask[300:1700, 400:2900] = True
    pixels = np.array([[400, 300], [2899, 1699], [1234, 987]])
    window = MapWindow.around(mask, pixels, margin=8, max_side=500)
    assert window.box == (392, 292, 2908, 1708) and max(window.size) == 500
    assert window.scale == pytest.approx(500 / 2516)
    columns = np.broadcast_to(np.arange(3000, dtype=np.float32), mask.shape)
    fitted = window.fit(columns)
    assert (fitted.shape[1], fitted.shape[0]) == window.size
    uv = np.column_stack([(pixels[:, 0] + 0.5) / 3000, 1 - (pixels[:, 1] + 0.5) / 2000])
    row, col = _texels(window.uv(uv), window.size)
    # A texel averages 1/scale photo columns: it holds its pixel's column to within one texel.
    assert np.all(np.abs(fitted[row, col] - pixels[:, 0]) <= 1 / window.scale)
    assert window.document()["max_side_px"] == 4096


def test_banded_normal_map_is_the_normal_map(character, monkeypatch):
    from lifelike import output_maps
    from lifelike.detail.maps import normal_map

    window = output_maps.map_window(character)
    detail, surface = output_maps._crop_detail(character.detail, character.coarse_surface, window.slices)
    monkeypatch.setattr(output_maps, "_BAND_ROWS", 37)
    assert np.array_equal(output_maps._banded_normal_map(detail, surface), normal_map(detail, surface))


def test_contact_sheet_renders_a_sparser_grid_of_the_same_vertices(character, monkeypatch):
    from lifelike import output_maps

    monkeypatch.setattr(output_maps, "_SHEET_VERTICES", character.mesh.n_vertices // 5)
    keep, triangles = output_maps._sheet_mesh(character)
    step = character.stride * 3  # ceil(sqrt(5))
    assert 0 < len(keep) < character.mesh.n_vertices / 5
    assert np.all(character.mesh.pixel[keep] % step == 0) and triangles.max() < len(keep)
    sheet = output_maps._contact_sheet(character)
    assert sheet.shape == (2 * 320, 8 * 320, 3) and sheet.dtype == np.uint8
    panels = sheet.reshape(2, 320, 8, 320, 3).transpose(0, 2, 1, 3, 4).reshape(16, 320, 320, 3)
    shaded = (panels[:12] < 250).mean(axis=(1, 2, 3))
    assert np.all(shaded > 0.2)  # every rendered panel shows a face
    # Expressions differ from the neutral face (the deltas were applied to the sparse grid).
    assert all(np.abs(panels[k].astype(int) - panels[0]).mean() > 0.5 for k in range(1, 12))


def test_report_embeds_the_reduced_copy_it_is_given(tmp_path):
    from lifelike.viewer.report import MAX_EMBED_SIDE, write_report

    big = np.zeros((1000, MAX_EMBED_SIDE + 400, 3), np.uint8)
    big[..., 2] = 255  # blue on disk
    Image.fromarray(big).save(tmp_path / "big.png")
    reduced = np.zeros((500, (MAX_EMBED_SIDE + 400) // 2, 3), np.uint8)
    reduced[..., 0] = 255  # red in memory
    page = write_report(tmp_path, {}, {"big": tmp_path / "big.png"}, reduced={tmp_path / "big.png": reduced})
    html = page.read_text()
    data = re.search(r"src='data:image/jpeg;base64,([^']+)'", html).group(1)
    embedded = np.asarray(Image.open(io.BytesIO(base64.b64decode(data))).convert("RGB"))
    assert embedded.shape == reduced.shape and embedded[..., 0].mean() > 240 and embedded[..., 2].mean() < 15
    assert "href='big.png'" in html


def test_a_full_disk_while_the_pngs_are_written_leaves_nothing(character, tmp_path, monkeypatch):
    """The PNGs are written on worker threads: their OSError still becomes the one OutputError."""
    import errno
    from pathlib import Path

    from lifelike.errors import OutputError
    from lifelike.outputs import write_outputs

    real = Path.write_bytes

    def full(self, data):
        if self.name == "normal.png":
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(self, data)

    monkeypatch.setattr(Path, "write_bytes", full)
    with pytest.raises(OutputError, match="disk is full"):
        write_outputs(character, tmp_path / "out")
    assert list(tmp_path.iterdir()) == []  # neither OUTDIR nor the hidden staging folder


def test_the_exported_face_ends_on_smooth_loops_not_the_grid_staircase(character_dir, character):
    """The grid's border turns by 90 degrees at every cell; face.glb's border loops are smoothed
    (p90 of the turning angle under 25 degrees; before: 60-160)."""
    from lifelike.head.template import boundary_loops
    from lifelike.io.gltf import read_glb

    def turning(points):
        out, into = np.roll(points, -1, axis=0) - points, points - np.roll(points, 1, axis=0)
        cos = np.einsum("ij,ij->i", out, into) / (np.linalg.norm(out, axis=1) * np.linalg.norm(into, axis=1))
        return np.degrees(np.arccos(np.clip(cos, -1, 1)))

    scene = read_glb(character_dir / "face.glb")
    raw = character.mesh
    loops = [np.asarray(loop) for loop in boundary_loops(raw.triangles) if len(loop) >= 20]
    assert loops and np.array_equal(scene.mesh.triangles, raw.triangles)
    for loop in loops:
        assert np.percentile(turning(raw.vertices[loop]), 90) > 60  # the staircase the test would catch
        assert np.percentile(turning(scene.mesh.vertices[loop]), 90) < 25


def test_refusals_name_the_parameters_the_caller_spells(tmp_path):
    """The library's message names ``output`` / ``force``; the CLI's spelling replaces them."""
    from lifelike.errors import UsageError
    from lifelike.outputs import prepare_output

    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    with pytest.raises(UsageError) as refused:
        prepare_output(tmp_path / "full")
    assert refused.value.parameters == ("force",) and "--" not in str(refused.value)
    assert "use --force to replace" in refused.value.message_for({"force": "--force"})
    assert prepare_output(tmp_path / "full", force=True) == tmp_path / "full"
    (tmp_path / "file").write_text("x")
    with pytest.raises(UsageError) as refused:
        prepare_output(tmp_path / "file")
    assert refused.value.parameters == ("output",)
    assert refused.value.message_for({"output": "-o/--output"}).endswith("choose another -o/--output")
