"""A local web server for the three.js viewer of an output folder.

The server binds to ``127.0.0.1`` only and serves exactly three trees, nothing else:

* ``/`` and ``/_viewer/...``: the viewer's own page and script (package data beside this module)
  and ``/_viewer/config.json``, generated per request (which GLB to load, the preset mixes, what
  is missing);
* ``/_three/...``: the three.js ES modules of the pinned npm package (``node_modules/three``,
  installed by ``make js`` / ``npm ci``; never a CDN, the machines are offline);
* ``/out/...``: the files inside OUTDIR.

Every request path is decoded once and refused (403) when any segment is ``..`` or ``.``, empty
(``//``: an absolute path after the prefix), holds a backslash, a NUL or a drive colon, or when the
resolved file (symlinks followed) lies outside its tree. Only GET and HEAD are answered, and only
for a ``Host`` naming this machine (a page elsewhere cannot read OUTDIR by DNS rebinding).
"""

from __future__ import annotations

import json
import logging
import mimetypes
import os
import shutil
import sys
import threading
import webbrowser
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from urllib.parse import unquote, urlsplit

from lifelike.errors import InputFileError, UsageError

__all__ = ["ViewerServer", "view", "check", "find_three", "viewer_config", "THREE_VERSION", "PRESET_NAMES", "resolve_inside"]

logger = logging.getLogger(__name__)

#: The three.js version pinned in package.json; the page is written against its API.
THREE_VERSION = "0.187.0"
#: The expressions of the thesis (Sec. 4.4, Fig. 4.7), one button each in the viewer.
PRESET_NAMES = ("surprise", "kiss", "pain", "angry", "sing", "smile", "sad")
_STATIC = Path(__file__).resolve().parent
_STATIC_FILES = {"index.html", "viewer.js"}
_TYPES = {
    ".js": "text/javascript", ".mjs": "text/javascript", ".html": "text/html; charset=utf-8",
    ".json": "application/json", ".glb": "model/gltf-binary", ".gltf": "model/gltf+json",
    ".bin": "application/octet-stream", ".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg",
    ".webp": "image/webp", ".css": "text/css", ".usda": "text/plain; charset=utf-8",
    ".obj": "text/plain; charset=utf-8", ".mtl": "text/plain; charset=utf-8", ".txt": "text/plain; charset=utf-8",
}
MISSING_THREE = ("three.js {version} is not installed (the lifelike wheel carries it): run `make js` (or `npm ci`) "
                 "in the lifelike source folder, or set LIFELIKE_THREE_DIR to a folder holding node_modules/three")


def find_three(start: Path | None = None) -> Path | None:
    """The folder of the npm package ``three`` (holding ``build/three.module.js``), or None.

    Looked for in ``$LIFELIKE_THREE_DIR`` (the package folder itself or a folder with
    ``node_modules/three``), then in the copy the wheel carries (``viewer/three``, made by
    ``tools/build_assets.py``), then in ``node_modules/three`` of this source checkout and its
    parents (an editable install), then of ``start`` (default: the current folder) and its parents.
    """
    candidates = []
    env = os.environ.get("LIFELIKE_THREE_DIR")
    if env:
        candidates += [Path(env), Path(env) / "node_modules" / "three"]
    candidates.append(_STATIC / "three")
    for base in (_STATIC, Path(start or Path.cwd()).resolve()):
        candidates += [p / "node_modules" / "three" for p in (base, *base.parents)]
    for path in candidates:
        if (path / "build" / "three.module.js").is_file() and (path / "examples" / "jsm").is_dir():
            return path.resolve()
    return None


def _three_version(root: Path) -> str | None:
    try:
        return str(json.loads((root / "package.json").read_text(encoding="utf-8")).get("version"))
    except (OSError, ValueError):
        return None


def resolve_inside(root: Path, relative: str) -> Path | None:
    """The file ``relative`` (an already decoded URL path) inside ``root``, or None if refused.

    Refused: empty, ``.`` or ``..`` segments, backslashes, NULs, colons (drive letters), and any
    path whose real location (symlinks resolved) is outside ``root``'s real location.
    """
    if not relative or any(c in relative for c in ("\\", "\0", ":")):
        return None
    parts = relative.split("/")
    if any(p in ("", ".", "..") for p in parts):
        return None
    real_root = os.path.realpath(root)
    target = os.path.realpath(os.path.join(real_root, *parts))
    if os.path.commonpath([real_root, target]) != real_root:
        return None
    return Path(target)


def _glb_name(outdir: Path) -> str | None:
    """Which GLB of OUTDIR the page loads: character.glb, result.json's, or the only one."""
    if (outdir / "character.glb").is_file():
        return "character.glb"
    result = _read_result(outdir)
    named = (result.get("files") or {}).get("glb") if isinstance(result.get("files"), dict) else None
    if isinstance(named, str) and resolve_inside(outdir, named) is not None and (outdir / named).is_file():
        return named
    found = sorted(p.name for p in outdir.glob("*.glb") if p.is_file())
    return found[0] if found else None


def _read_result(outdir: Path) -> dict:
    try:
        data = json.loads((outdir / "result.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _preset_mixes(result: dict) -> dict[str, dict[str, float]]:
    """Weights per thesis-7 expression in units of the rig's targets.

    A target named like the preset wins in the page; these mixes are the fallback: those
    ``result.json`` describes (``rig.presets`` / ``rig.mixes`` / ``presets``: name -> {target:
    weight}), else the package's ARKit recipes (``data/thesis7_arkit.json``).
    """
    rig = result.get("rig") if isinstance(result.get("rig"), dict) else {}
    for described in (rig.get("presets"), rig.get("mixes"), result.get("presets")):
        if isinstance(described, dict) and described:
            mixes = {k: v for k, v in described.items() if k in PRESET_NAMES and isinstance(v, dict)}
            if mixes:
                return {k: {str(u): float(w) for u, w in v.items()} for k, v in mixes.items()}
    recipes = json.loads(resources.files("lifelike").joinpath("data/thesis7_arkit.json").read_text(encoding="utf-8"))
    return {k: {u: float(w) for u, w in recipes[k].items()} for k in PRESET_NAMES if k in recipes}


def viewer_config(outdir: Path, three_dir: Path | None) -> dict:
    """What the page needs before it loads anything (served as ``/_viewer/config.json``)."""
    result = _read_result(outdir)
    glb = _glb_name(outdir)
    version = _three_version(three_dir) if three_dir else None
    errors = []
    if three_dir is None:
        errors.append(MISSING_THREE.format(version=THREE_VERSION))
    if glb is None:
        errors.append(f"no .glb file in {outdir.name}/: run `lifelike reconstruct PHOTO -o {outdir.name}` first")
    if version and version != THREE_VERSION:
        logger.warning("three.js %s found, the viewer is written for %s (run `npm ci`)", version, THREE_VERSION)
    return {
        "glb": f"out/{glb}" if glb else None,
        # the pixel-aligned face beside the head (the page's "face only" toggle)
        "face_glb": "out/face.glb" if glb == "character.glb" and (outdir / "face.glb").is_file() else None,
        "three": {"found": three_dir is not None, "version": version, "expected": THREE_VERSION},
        "presets": _preset_mixes(result),
        "preset_names": list(PRESET_NAMES),
        "title": outdir.name,
        "report": "out/report.html" if (outdir / "report.html").is_file() else None,
        "errors": errors,
    }


class _Handler(BaseHTTPRequestHandler):
    server: "_Server"
    server_version = "lifelike-viewer"
    sys_version = ""

    def do_GET(self) -> None:  # noqa: N802 (http.server's naming)
        self._answer(body=True)

    def do_HEAD(self) -> None:  # noqa: N802
        self._answer(body=False)

    def _refuse_method(self) -> None:
        self.send_error(HTTPStatus.METHOD_NOT_ALLOWED, "only GET and HEAD")

    do_POST = do_PUT = do_DELETE = do_PATCH = do_OPTIONS = _refuse_method

    def log_message(self, format: str, *args) -> None:  # noqa: A002 (http.server's signature)
        logger.debug("%s %s", self.address_string(), format % args)

    def _answer(self, body: bool) -> None:
        host = (self.headers.get("Host") or "").rsplit(":", 1)[0].strip("[]").lower()
        if host not in ("127.0.0.1", "localhost", "::1"):
            self.send_error(HTTPStatus.FORBIDDEN, "this viewer answers requests for 127.0.0.1 only")
            return
        raw = self.path
        if not raw.startswith("/"):  # absolute-form "http://host/..." or "*"
            self.send_error(HTTPStatus.FORBIDDEN)
            return
        try:
            path = unquote(urlsplit(raw).path, errors="strict")
        except (UnicodeDecodeError, ValueError):
            self.send_error(HTTPStatus.BAD_REQUEST, "the path is not valid UTF-8")
            return
        if path in ("/", "/index.html"):
            self._send_file(_STATIC / "index.html", body)
        elif path == "/_viewer/config.json":
            data = json.dumps(viewer_config(self.server.outdir, self.server.three_dir)).encode()
            self._send_bytes(data, "application/json", body)
        elif path.startswith("/_viewer/"):
            name = path[len("/_viewer/"):]
            self._send_file(_STATIC / name if name in _STATIC_FILES else None, body)
        elif path.startswith("/_three/"):
            if self.server.three_dir is None:
                self.send_error(HTTPStatus.NOT_FOUND, MISSING_THREE.format(version=THREE_VERSION))
                return
            self._send_tree(self.server.three_dir, path[len("/_three/"):], body)
        elif path.startswith("/out/"):
            self._send_tree(self.server.outdir, path[len("/out/"):], body)
        elif path == "/favicon.ico":
            self.send_response(HTTPStatus.NO_CONTENT)
            self.end_headers()
        else:
            self.send_error(HTTPStatus.NOT_FOUND)

    def _send_tree(self, root: Path, relative: str, body: bool) -> None:
        target = resolve_inside(root, relative)
        if target is None:
            self.send_error(HTTPStatus.FORBIDDEN, "path outside the served folder")
            return
        self._send_file(target, body)

    def _send_file(self, path: Path | None, body: bool) -> None:
        if path is None or not path.is_file():
            self.send_error(HTTPStatus.NOT_FOUND)
            return
        kind = _TYPES.get(path.suffix.lower()) or mimetypes.guess_type(path.name)[0] or "application/octet-stream"
        try:
            stream = path.open("rb")
        except OSError:
            self.send_error(HTTPStatus.FORBIDDEN, "cannot read the file")
            return
        with stream:  # streamed: a GLB of hundreds of MB is not held in memory
            self._headers(kind, os.fstat(stream.fileno()).st_size)
            if body:
                shutil.copyfileobj(stream, self.wfile, 1 << 20)

    def _send_bytes(self, data: bytes, kind: str, body: bool) -> None:
        self._headers(kind, len(data))
        if body:
            self.wfile.write(data)

    def _headers(self, kind: str, length: int) -> None:
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(length))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.end_headers()


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True  # restart on the same port at once (a live listener still refuses)

    def __init__(self, address, outdir: Path, three_dir: Path | None):
        self.outdir = outdir
        self.three_dir = three_dir
        super().__init__(address, _Handler)

    def handle_error(self, request, client_address) -> None:
        """A browser that reloads mid-download is not an error worth a traceback on stderr."""
        error = sys.exc_info()[1]
        if isinstance(error, (ConnectionError, TimeoutError)):
            logger.debug("%s: %s", client_address, error)
        else:
            logger.exception("viewer request from %s failed", client_address)


class ViewerServer:
    """The viewer of one output folder, served on ``127.0.0.1:port``.

    Parameters
    ----------
    outdir : path
        The folder ``lifelike reconstruct`` wrote (holding ``character.glb``).
    port : int
        TCP port; 0 picks a free one (see :attr:`port`).
    three_dir : path, optional
        The npm package ``three``; default :func:`find_three`. Without it (or given a folder
        without ``build/three.module.js``) the page says what to run instead of the viewer.

    Examples
    --------
    >>> with ViewerServer("out", port=0) as server:  # doctest: +SKIP
    ...     print(server.url)
    """

    def __init__(self, outdir: os.PathLike | str, port: int = 0, *, three_dir: os.PathLike | str | None = None):
        outdir = Path(outdir)
        if not outdir.is_dir():
            raise InputFileError(f"{outdir} is not a folder; give the output folder of `lifelike reconstruct`")
        if not 0 <= int(port) <= 65535:
            raise UsageError(f"port {port} is not in 0..65535; choose another", parameters=("port",))
        self.outdir = outdir.resolve()
        self.three_dir = find_three() if three_dir is None else Path(three_dir).resolve()
        if self.three_dir is not None and not (self.three_dir / "build" / "three.module.js").is_file():
            self.three_dir = None
        if self.three_dir is None:
            logger.warning(MISSING_THREE.format(version=THREE_VERSION))
        try:
            self._httpd = _Server(("127.0.0.1", int(port)), self.outdir, self.three_dir)
        except OSError as exc:
            raise UsageError(f"cannot listen on 127.0.0.1:{port} ({exc.strerror}); choose another port",
                             parameters=("port",)) from None
        self._thread: threading.Thread | None = None

    @property
    def port(self) -> int:
        return int(self._httpd.server_address[1])

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/"

    def start(self) -> "ViewerServer":
        """Serve in a background (daemon) thread; returns self."""
        self._thread = threading.Thread(target=self._httpd.serve_forever, kwargs={"poll_interval": 0.05},
                                        name="lifelike-viewer", daemon=True)
        self._thread.start()
        return self

    def serve_forever(self) -> None:
        """Serve in this thread until :meth:`close` or KeyboardInterrupt."""
        self._httpd.serve_forever()

    def close(self) -> None:
        if self._thread is not None:
            self._httpd.shutdown()
            self._thread.join()
            self._thread = None
        self._httpd.server_close()

    def __enter__(self) -> "ViewerServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()


def view(outdir: os.PathLike | str, port: int = 8765, *, open_browser: bool = True, on_ready=None) -> None:
    """Serve the viewer of ``outdir`` until Ctrl-C (the ``lifelike view`` command).

    Parameters
    ----------
    outdir : path
    port : int
        0 picks a free port.
    open_browser : bool
        Open the page in the default browser.
    on_ready : callable(str), optional
        Called with the URL once the server listens (the CLI prints it).
    """
    server = ViewerServer(outdir, port)
    if _glb_name(server.outdir) is None:
        server.close()
        raise InputFileError(f"{outdir} holds no .glb file; run `lifelike reconstruct PHOTO -o {outdir}` first")
    if on_ready is not None:
        on_ready(server.url)
    if open_browser:
        threading.Thread(target=webbrowser.open, args=(server.url,), daemon=True).start()
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.close()


def check(outdir: os.PathLike | str) -> dict:
    """Serve the viewer of ``outdir`` on a free port, fetch what the page loads, stop (``view --check``).

    Fetched: the page, its script, ``config.json``, the character's GLB and every three.js module
    the page imports (``three``, ``OrbitControls``, ``GLTFLoader`` and what they import). Returns
    ``{"url", "three_dir", "three_version", "glb", "fetched"}``.

    Raises
    ------
    InputFileError
        ``outdir`` is no output folder (no .glb).
    MissingDependencyError
        three.js is not found, or a module it needs is missing.
    """
    import http.client
    import posixpath
    import re

    from lifelike.errors import MissingDependencyError

    with ViewerServer(outdir, port=0) as server:
        config = viewer_config(server.outdir, server.three_dir)
        if config["glb"] is None:
            raise InputFileError(f"{outdir} holds no .glb file; run `lifelike reconstruct PHOTO -o {outdir}` first")
        if server.three_dir is None:
            raise MissingDependencyError(MISSING_THREE.format(version=THREE_VERSION))
        todo = ["index.html", "_viewer/viewer.js", "_viewer/config.json", config["glb"], "_three/build/three.module.js",
                "_three/examples/jsm/controls/OrbitControls.js", "_three/examples/jsm/loaders/GLTFLoader.js"]
        fetched: dict[str, int] = {}
        while todo:
            path = todo.pop(0)
            if path in fetched:
                continue
            connection = http.client.HTTPConnection("127.0.0.1", server.port, timeout=30)
            connection.request("GET", "/" + path)
            response = connection.getresponse()
            body = response.read()
            connection.close()
            if response.status != HTTPStatus.OK:
                raise MissingDependencyError(f"the viewer could not load /{path} (HTTP {response.status}); "
                                             "reinstall lifelike, or run `make js` in a source checkout")
            fetched[path] = len(body)
            if path.startswith("_three/") and path.endswith(".js"):  # relative imports of three's modules
                folder = path.rsplit("/", 1)[0]
                for spec in re.findall(rb"""from\s*['"](\.{1,2}/[^'"]+)['"]""", body):
                    todo.append(posixpath.normpath(posixpath.join(folder, spec.decode())))
        return {"url": server.url, "three_dir": str(server.three_dir), "three_version": config["three"]["version"],
                "glb": config["glb"], "fetched": fetched}
