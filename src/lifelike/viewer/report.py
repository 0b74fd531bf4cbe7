"""``report.html``: one page that shows what the pipeline did to one photo.

The page is self-contained: every picture is embedded as a ``data:`` URI (pictures larger than
:data:`MAX_EMBED_SIDE` pixels are embedded as a reduced copy that links to the full file when that
file lies inside OUTDIR), and it has no script, font or style sheet from elsewhere, so it opens
offline, mailed or moved. It holds the input, each stage's picture, the thesis-style tables for this
photo (Table 5.1: resolution, nW, E(d) of Eq. (2.10) for the coarse and the detailed surface, hairs
on the upper / lower face with the densified ones in parentheses; seconds per stage; stages that did
not run say "not run"), the expressions' contact sheet when ``expressions.png`` exists, and all
other numbers of ``result.json``.
"""

from __future__ import annotations

import base64
import html
import io
import json
import logging
import math
import os
from pathlib import Path

import numpy as np

from lifelike.io.atomic import atomic_write_text

__all__ = ["write_report", "report_html", "MAX_EMBED_SIDE", "STAGE_ORDER"]

logger = logging.getLogger(__name__)

#: Pictures with a longer side are embedded reduced to this size (the page stays a few MB).
MAX_EMBED_SIDE = 1600
#: The pipeline's stages: the seconds table lists result.json's in their order (the order they ran),
#: then these if missing, as "not run".
STAGE_ORDER = ("load", "landmarks", "dense_mesh", "lighting", "hair_maps", "detail", "mesh", "hair", "rig", "export")
_NOT_RUN = '<span class="na">not run</span>'
_STYLE = """
body{font:14px/1.4 system-ui,sans-serif;margin:24px auto;max-width:1200px;padding:0 16px;color:#222}
h1{font-size:22px}h2{font-size:17px;margin-top:28px;border-bottom:1px solid #ddd}
table{border-collapse:collapse;margin:8px 0}td,th{border:1px solid #ccc;padding:3px 10px;text-align:right}
th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}.na{color:#999;font-style:italic}
figure{display:inline-block;margin:6px;vertical-align:top;max-width:380px}figure img{max-width:100%;border:1px solid #ccc}
figcaption{font-size:12px;color:#555}.sheet img{max-width:100%;border:1px solid #ccc}
pre{background:#f6f6f6;padding:8px;overflow:auto;font-size:12px;max-height:480px}.warn{color:#a40}
"""


def write_report(outdir: os.PathLike | str, result: dict, pictures: dict[str, Path], *,
                 reduced: dict | None = None) -> Path:
    """Write ``OUTDIR/report.html`` (atomically) and return its path.

    Parameters
    ----------
    outdir : path
        The output folder; relative picture paths are read from it.
    result : dict
        ``result.json``'s content; any keys may be missing (their rows say "not run").
    pictures : dict of str -> path
        Caption -> picture (PNG/JPEG), in the order they are shown; ``"input"`` first when given
        (default: ``result["input"]["path"]`` when that file exists). ``expressions.png`` in
        OUTDIR (or a picture captioned ``"expressions"``) becomes the contact-sheet section.
    reduced : dict of path -> (h, w, 3) uint8, optional
        Copies, at most :data:`MAX_EMBED_SIDE` on a side, of pictures larger than that (keyed by
        their path as in ``pictures``): embedded instead of decoding the file again (a 16 MP PNG
        takes a second to decode).

    Returns
    -------
    Path
        ``OUTDIR/report.html``.
    """
    outdir = Path(outdir)
    path = outdir / "report.html"
    atomic_write_text(path, report_html(outdir, result, pictures, reduced=reduced))
    logger.info("wrote %s", path)
    return path


def report_html(outdir: os.PathLike | str, result: dict, pictures: dict[str, Path], *,
                reduced: dict | None = None) -> str:
    """The page :func:`write_report` writes, as a string."""
    outdir = Path(outdir)
    reduced = {_resolve(outdir, Path(k)).resolve(): v for k, v in (reduced or {}).items()}
    pictures = {str(k): Path(v) for k, v in pictures.items()}
    source = (result.get("input") or {}).get("path")
    if "input" not in pictures and source and Path(source).is_file():
        pictures = {"input": Path(source), **pictures}
    sheet = pictures.pop("expressions", None) or (outdir / "expressions.png")
    title = html.escape(Path(source).name if source else outdir.name)
    parts = [f"<!doctype html><html lang='en'><head><meta charset='utf-8'><title>lifelike: {title}</title>",
             f"<style>{_STYLE}</style></head><body><h1>lifelike: {title}</h1>"]
    parts += [f"<p class='warn'>warning: {html.escape(str(w))}</p>" for w in result.get("warnings") or []]
    parts.append("<h2>Pictures</h2>")
    parts += [_figure(outdir, caption, p, reduced) for caption, p in pictures.items()]
    parts += ["<h2>Results (thesis Table 5.1 for this photo)</h2>", _table5(result),
              "<h2>Seconds per stage</h2>", _seconds(result.get("seconds") or {})]
    if _resolve(outdir, sheet).is_file():
        parts += ["<h2>Expressions</h2><div class='sheet'>", _img(outdir, sheet, "expressions contact sheet", reduced),
                  "</div>"]
    parts += ["<h2>Everything in result.json</h2>", f"<pre>{html.escape(json.dumps(_shorten(result), indent=1))}</pre>"]
    if result.get("lifelike_version") or result.get("schema"):
        parts.append(f"<p>lifelike {html.escape(str(result.get('lifelike_version', '?')))}, result schema "
                     f"{html.escape(str(result.get('schema', '?')))}</p>")
    parts.append("</body></html>")
    return "\n".join(parts)


def _resolve(outdir: Path, path: Path) -> Path:
    return path if path.is_absolute() else outdir / path


def _figure(outdir: Path, caption: str, path: Path, reduced: dict) -> str:
    if not _resolve(outdir, path).is_file():
        return f"<figure><figcaption>{html.escape(caption)}: <span class='na'>missing ({html.escape(path.name)})</span></figcaption></figure>"
    return f"<figure>{_img(outdir, path, caption, reduced)}<figcaption>{html.escape(caption)}</figcaption></figure>"


def _img(outdir: Path, path: Path, alt: str, reduced: dict) -> str:
    """An <img> with the picture as a data: URI (reduced if large, linking to the full file)."""
    from PIL import Image

    full = _resolve(outdir, path)
    data = full.read_bytes()
    with Image.open(io.BytesIO(data)) as image:  # reads the header only
        big = max(image.size) > MAX_EMBED_SIDE
        mime = Image.MIME.get(image.format or "", "")
        if big or mime not in ("image/png", "image/jpeg"):
            copy = reduced.get(full.resolve())
            if copy is not None and max(copy.shape[:2]) <= MAX_EMBED_SIDE:
                image = Image.fromarray(np.ascontiguousarray(copy if copy.ndim == 2 else copy[..., :3]))
            else:
                image = image.convert("RGB")
                image.thumbnail((MAX_EMBED_SIDE, MAX_EMBED_SIDE))
            buffer = io.BytesIO()
            image.save(buffer, format="JPEG", quality=88)
            data, mime = buffer.getvalue(), "image/jpeg"
    tag = f"<img alt='{html.escape(alt)}' src='data:{mime};base64,{base64.b64encode(data).decode()}'>"
    try:
        relative = full.resolve().relative_to(outdir.resolve())
    except ValueError:
        return tag
    return f"<a href='{html.escape(relative.as_posix())}'>{tag}</a>" if big else tag


def _section(result: dict, *names: str) -> dict | None:
    for name in names:
        value = result.get(name)
        if isinstance(value, dict):
            return value
        stages = result.get("stages")
        if isinstance(stages, dict) and isinstance(stages.get(name), dict):
            return stages[name]
    return None


def _get(section: dict | None, *keys: str):
    if section is None:
        return None
    for key in keys:
        value = section
        for part in key.split("."):
            value = value.get(part) if isinstance(value, dict) else None
        if value is not None:
            return value
    return None


def _cell(section: dict | None, *keys: str) -> str:
    if section is None:
        return _NOT_RUN
    value = _get(section, *keys)
    if value is None:
        return "<span class='na'>-</span>"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.4g}"
    return html.escape(str(value))


def _hairs(hair: dict | None, side: str) -> str:
    """``n(added)`` as in Table 5.1, from a ready string or from the counts."""
    if hair is None:
        return _NOT_RUN
    text = _get(hair, f"hairs_{side}")
    if text is not None:
        return html.escape(str(text))
    n, added = _get(hair, f"counts.{side}", side), _get(hair, f"counts.{side}_added", f"{side}_added")
    return _NOT_RUN if n is None else html.escape(f"{n}({added if added is not None else 0})")


def _table5(result: dict) -> str:
    source = result.get("input") or {}
    detail = _section(result, "detail", "wrinkles")
    hair = _section(result, "hair")
    rig = _section(result, "rig", "expressions")
    mesh = result.get("mesh") if isinstance(result.get("mesh"), dict) else None
    rows = [
        ("Image resolution", html.escape(f"{source['width']}x{source['height']}") if "width" in source else _NOT_RUN),
        ("Mesh vertices", _cell(mesh, "vertices")),
        ("Wrinkles nW", _cell(detail, "nW", "n_wrinkles", "count")),
        ("E(d) coarse, all (Eq. 2.10)", _cell(detail, "E_tot_coarse", "energy_total_coarse")),
        ("E(d) coarse, wrinkles", _cell(detail, "E_wri_coarse", "energy_wrinkle_coarse")),
        ("E(d) detailed, all", _cell(detail, "E_tot", "energy_total")),
        ("E(d) detailed, wrinkles", _cell(detail, "E_wri", "energy_wrinkle")),
        ("Hairs up. (densified)", _hairs(hair, "up")),
        ("Hairs lo. (densified)", _hairs(hair, "low")),
        ("Blendshapes", _cell(rig, "n_blendshapes", "blendshapes", "count")),
        ("Time (s), detail", _cell({**(result.get("seconds") or {}), **detail}, "seconds", "detail") if detail is not None else _NOT_RUN),
    ]
    body = "".join(f"<tr><td>{name}</td><td>{value}</td></tr>" for name, value in rows)
    return f"<table><tr><th>quantity</th><th>this photo</th></tr>{body}</table>"


def _seconds(seconds: dict) -> str:
    names = list(seconds) + [s for s in STAGE_ORDER if s not in seconds]  # as run, then what did not
    rows, total = [], 0.0
    for name in names:
        value = seconds.get(name)
        if isinstance(value, (int, float)):
            total += float(value)
            rows.append(f"<tr><td>{html.escape(name)}</td><td>{float(value):.3f}</td></tr>")
        else:
            rows.append(f"<tr><td>{html.escape(name)}</td><td>{_NOT_RUN}</td></tr>")
    rows.append(f"<tr><th>total</th><th>{total:.3f}</th></tr>")
    return f"<table><tr><th>stage</th><th>seconds</th></tr>{''.join(rows)}</table>"


def _shorten(value, depth: int = 0):
    """result.json for reading: long lists (landmark coordinates) cut to their first items."""
    if isinstance(value, dict):
        return {str(k): _shorten(v, depth + 1) for k, v in value.items()}
    if isinstance(value, list):
        return [_shorten(v, depth + 1) for v in value[:8]] + ([f"... {len(value)} items"] if len(value) > 8 else [])
    return value
