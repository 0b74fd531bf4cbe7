"""report.html: self-contained (every picture resolves offline), tables from whatever result.json holds."""

from __future__ import annotations

import base64
import io
import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from lifelike.viewer.report import MAX_EMBED_SIDE, write_report

RESULT = {
    "schema": "lifelike.result/1",
    "lifelike_version": "0.1.0",
    "input": {"path": None, "width": 849, "height": 1273},
    "mesh": {"vertices": 123456, "triangles": 245000},
    "detail": {"nW": 33, "E_tot_coarse": 0.25054, "E_tot": 0.24961, "E_wri_coarse": 0.24591, "E_wri": 0.23583, "seconds": 3.27},
    "hair": {"hairs_up": "766(61)", "counts": {"up": 766, "up_added": 61, "low": 10251, "low_added": 510}},
    "seconds": {"load": 0.1, "landmarks": 0.5, "dense_mesh": 0.7, "lighting": 0.4, "detail": 3.27, "hair": 6.0, "export": 0.9},
    "landmarks": {"points_2d_px": [[float(i), float(i)] for i in range(478)]},
    "warnings": ["photo downscaled <by> 2"],
}


class _Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.images, self.links, self.other = [], [], []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "img":
            self.images.append(attrs["src"])
        elif tag == "a":
            self.links.append(attrs["href"])
        elif tag in ("script", "link", "iframe"):
            self.other.append(tag)


def _picture(path: Path, size, seed: int) -> Path:
    rng = np.random.default_rng(seed)
    Image.fromarray(rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)).save(path)
    return path


@pytest.fixture()
def outdir(tmp_path):
    out = tmp_path / "out"
    (out / "maps").mkdir(parents=True)
    photo = _picture(tmp_path / "photo.jpg", (849, 1273), 0)  # outside OUTDIR, like the user's photo
    _picture(out / "landmarks.png", (300, 400), 1)
    _picture(out / "maps" / "wrinkles.png", (2400, 1800), 2)  # larger than MAX_EMBED_SIDE
    _picture(out / "expressions.png", (800, 200), 3)
    return out, photo


def _check_self_contained(page: Path) -> _Links:
    parser = _Links()
    parser.feed(page.read_text(encoding="utf-8"))
    assert parser.other == []  # no script, style sheet or frame to fetch
    for src in parser.images:
        match = re.fullmatch(r"data:(image/(?:png|jpeg));base64,(.+)", src, flags=re.S)
        assert match, src[:60]
        with Image.open(io.BytesIO(base64.b64decode(match.group(2)))) as image:
            image.load()
            assert image.format.lower() in match.group(1) and max(image.size) <= MAX_EMBED_SIDE
    for href in parser.links:
        assert not re.match(r"[a-z]+:", href) and (page.parent / href).is_file(), href
    return parser


def test_every_picture_resolves_and_tables_read_result_json(outdir):
    out, photo = outdir
    result = {**RESULT, "input": {**RESULT["input"], "path": str(photo)}}
    pictures = {"landmarks": Path("landmarks.png"), "wrinkles": out / "maps" / "wrinkles.png", "hair M/O/H": Path("maps/hair.png")}
    page = write_report(out, result, pictures)
    assert page == out / "report.html"
    parser = _check_self_contained(page)
    # input (from result.json), landmarks, wrinkles (reduced, linked), the contact sheet; hair is missing
    assert len(parser.images) == 4
    assert parser.links == ["maps/wrinkles.png"]
    text = page.read_text(encoding="utf-8")
    assert "missing (hair.png)" in text
    for expected in ("849x1273", ">33<", "0.2505", "0.2496", "0.2459", "0.2358", "766(61)", "10251(510)", "123456"):
        assert expected in text, expected
    assert text.index("<h2>Expressions</h2>") > 0
    assert "<td>rig</td><td><span class=\"na\">not run</span>" in text.replace("'", '"')
    assert "<td>hair</td><td>6.000</td>" in text and "<th>total</th><th>11.870</th>" in text
    assert text.index("<td>detail</td>") < text.index("<td>export</td>") < text.index("<td>rig</td>")  # as run
    assert "photo downscaled &lt;by&gt; 2" in text  # escaped
    assert "... 478 items" in text  # long lists shortened


def test_missing_stages_say_not_run(tmp_path):
    minimal = {"input": {"width": 10, "height": 20}, "seconds": {"load": 0.2}}
    text = write_report(tmp_path, minimal, {}).read_text(encoding="utf-8").replace("'", '"')
    for row in ("Wrinkles nW", "E(d) detailed, all", "Hairs up. (densified)", "Hairs lo. (densified)", "Blendshapes"):
        assert f"<td>{row}</td><td><span class=\"na\">not run</span></td>" in text, row
    assert "<h2>Expressions</h2>" not in text
    for stage in ("detail", "hair", "rig"):
        assert f"<td>{stage}</td><td><span class=\"na\">not run</span></td>" in text
    assert _check_self_contained(tmp_path / "report.html").images == []
