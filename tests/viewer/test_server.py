"""The viewer's HTTP server: what it serves, and that nothing outside its trees leaks."""

from __future__ import annotations

import http.client
import json
import os
import socket
import time

import pytest

from lifelike.errors import InputFileError, UsageError
from lifelike.viewer.server import MISSING_THREE, THREE_VERSION, ViewerServer, find_three, resolve_inside, viewer_config


@pytest.fixture()
def served(tmp_path):
    """OUTDIR with a GLB, a report and a symlink out; a secret file beside OUTDIR."""
    out = tmp_path / "out"
    (out / "maps").mkdir(parents=True)
    (out / "character.glb").write_bytes(b"glTF" + b"\0" * 60)
    (out / "maps" / "normal.png").write_bytes(b"\x89PNG fake")
    (out / "report.html").write_text("<html>report</html>")
    (tmp_path / "secret.txt").write_text("SECRET")
    (out / "escape.txt").symlink_to(tmp_path / "secret.txt")
    (out / "escape_dir").symlink_to(tmp_path)
    (out / "inside_link.png").symlink_to(out / "maps" / "normal.png")
    with ViewerServer(out, port=0) as server:
        yield server


def _get(server, path: str, method: str = "GET", host: str | None = None):
    connection = http.client.HTTPConnection("127.0.0.1", server.port, timeout=10)
    connection.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
    connection.putheader("Host", host or f"127.0.0.1:{server.port}")
    connection.endheaders()
    response = connection.getresponse()
    body = response.read()
    connection.close()
    return response.status, response.getheader("Content-Type"), body


def test_serves_page_modules_and_outdir_files(served):
    status, kind, body = _get(served, "/")
    assert status == 200 and kind.startswith("text/html") and b'type="importmap"' in body
    status, kind, body = _get(served, "/_viewer/viewer.js")
    assert status == 200 and kind == "text/javascript" and b"GLTFLoader" in body
    status, kind, body = _get(served, "/_three/build/three.module.js")
    assert status == 200 and kind == "text/javascript" and len(body) > 100_000
    status, kind, _ = _get(served, "/_three/examples/jsm/controls/OrbitControls.js")  # an add-on the page loads
    assert status == 200
    status, kind, body = _get(served, "/out/character.glb")
    assert status == 200 and kind == "model/gltf-binary" and body.startswith(b"glTF")
    assert _get(served, "/out/maps/normal.png")[0] == 200
    assert _get(served, "/out/inside_link.png")[0] == 200  # a symlink that stays inside is fine
    assert _get(served, "/out/character.glb", method="HEAD")[2] == b""


def test_config_names_the_glb_presets_and_report(served):
    status, kind, body = _get(served, "/_viewer/config.json")
    config = json.loads(body)
    assert status == 200 and kind == "application/json"
    assert config["glb"] == "out/character.glb" and config["report"] == "out/report.html"
    assert config["three"] == {"found": True, "version": THREE_VERSION, "expected": THREE_VERSION}
    assert config["errors"] == []
    assert set(config["presets"]) == {"surprise", "kiss", "pain", "angry", "sing", "smile", "sad"}
    from lifelike.rig.templates import thesis7_recipes

    assert config["presets"]["smile"]["mouthSmileLeft"] == thesis7_recipes()["smile"]["mouthSmileLeft"]


@pytest.mark.parametrize("path", [
    "/out/../secret.txt", "/out/%2e%2e/secret.txt", "/out/%2E%2E%2Fsecret.txt", "/out/..%2fsecret.txt",
    "/out/maps/../../secret.txt", "/out//etc/passwd", "/out/%2Fetc%2Fpasswd", "/out/./character.glb",
    "/out/escape.txt", "/out/escape_dir/secret.txt", "/out/..\\secret.txt", "/out/%5c..%5csecret.txt",
    "/out/C:/secret.txt", "/out/%00", "/_three/../../secret.txt", "/_three/%2e%2e/package.json",
    "/_viewer/../server.py", "/_viewer/server.py", "/_viewer/%2e%2e/server.py", "/../secret.txt",
    "/secret.txt", "/out/%ff%fe",
])
def test_refuses_paths_outside_the_served_trees(served, path):
    status, _, body = _get(served, path)
    assert status in (400, 403, 404), (path, status)
    assert b"SECRET" not in body and b"import" not in body


def test_refuses_other_hosts_and_methods(served):
    assert _get(served, "/out/character.glb", host="evil.example:80")[0] == 403  # DNS rebinding
    assert _get(served, "/out/character.glb", host="localhost")[0] == 200
    assert _get(served, "/out/character.glb", method="POST")[0] == 405
    assert _get(served, "http://127.0.0.1/out/character.glb")[0] == 403


def test_listens_on_loopback_only(served):
    assert served._httpd.server_address[0] == "127.0.0.1"
    outward = [a[4][0] for a in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET)]
    for address in {a for a in outward if not a.startswith("127.")}:
        with pytest.raises(OSError):
            socket.create_connection((address, served.port), timeout=2).close()


def test_resolve_inside(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "f").write_text("x")
    assert resolve_inside(tmp_path, "a/f") == (tmp_path / "a" / "f").resolve()
    for bad in ("", "a/../a/f", "/a/f", "a//f", "./a/f", "a\\f", "a/f\0", "c:/a"):
        assert resolve_inside(tmp_path, bad) is None, bad


def test_without_three_the_page_says_what_to_run(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "character.glb").write_bytes(b"glTF")
    with ViewerServer(out, port=0, three_dir=tmp_path / "nothing") as server:
        config = json.loads(_get(server, "/_viewer/config.json")[2])
        status, _, body = _get(server, "/_three/build/three.module.js")
    assert config["three"]["found"] is False
    assert config["errors"] == [MISSING_THREE.format(version=THREE_VERSION)]
    assert "make js" in config["errors"][0] and "npm ci" in config["errors"][0]
    assert status == 404


def test_find_three_from_env(tmp_path, monkeypatch):
    package = tmp_path / "node_modules" / "three"
    (package / "build").mkdir(parents=True)
    (package / "examples" / "jsm").mkdir(parents=True)
    (package / "build" / "three.module.js").write_text("//")
    monkeypatch.setenv("LIFELIKE_THREE_DIR", str(tmp_path))
    assert find_three() == package.resolve()
    monkeypatch.delenv("LIFELIKE_THREE_DIR")
    repo = find_three()
    assert repo is not None and (repo / "package.json").is_file()


def test_user_errors(tmp_path):
    with pytest.raises(InputFileError, match="not a folder"):
        ViewerServer(tmp_path / "missing")
    with pytest.raises(UsageError, match="port 70000 is not in 0..65535") as refused:
        ViewerServer(tmp_path, port=70000)
    assert refused.value.parameters == ("port",)  # the CLI writes it as --port
    with ViewerServer(tmp_path, port=0) as first:
        with pytest.raises(UsageError, match="choose another port"):
            ViewerServer(tmp_path, port=first.port)
    config = viewer_config(tmp_path, None)
    assert any("no .glb" in e for e in config["errors"])


def test_presets_from_result_json(tmp_path):
    (tmp_path / "character.glb").write_bytes(b"glTF")
    mixes = {"smile": {"happy": 0.8}, "kiss": {"pucker": 1.0}, "unrelated": {"x": 1.0}}
    (tmp_path / "result.json").write_text(json.dumps({"rig": {"presets": mixes}}))

    assert viewer_config(tmp_path, None)["presets"] == {"smile": {"happy": 0.8}, "kiss": {"pucker": 1.0}}
    os.remove(tmp_path / "character.glb")
    (tmp_path / "other.glb").write_bytes(b"glTF")
    assert viewer_config(tmp_path, None)["glb"] == "out/other.glb"


def test_view_serves_until_interrupted(served):
    """`view` (what the CLI calls) prints its URL, serves, and returns cleanly on Ctrl-C."""
    import _thread
    import signal
    import threading
    import urllib.request

    from lifelike.viewer.server import view

    seen = {}

    def fetch(url):
        try:
            with urllib.request.urlopen(url + "_viewer/config.json", timeout=30) as response:
                seen["config"] = json.loads(response.read())
        finally:  # a failed fetch fails the test below instead of leaving the server up
            _thread.interrupt_main()  # what Ctrl-C does

    # a process started in the background ignores SIGINT, and then interrupt_main does nothing
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        view(served.outdir, 0, open_browser=False, on_ready=lambda url: threading.Thread(target=fetch, args=(url,)).start())
    finally:
        signal.signal(signal.SIGINT, previous)
    assert seen["config"]["glb"] == "out/character.glb"


def test_cli_view_errors(tmp_path):
    from typer.testing import CliRunner

    from lifelike.cli import app

    runner = CliRunner()
    missing = runner.invoke(app, ["view", str(tmp_path / "missing"), "--no-browser"])
    assert missing.exit_code == InputFileError.exit_code and "not a folder" in missing.output
    empty = runner.invoke(app, ["view", str(tmp_path), "--no-browser", "--port", "0"])
    assert empty.exit_code == InputFileError.exit_code and "no .glb" in empty.output
    assert "--no-browser" in runner.invoke(app, ["view", "--help"]).output


def test_client_leaving_mid_download_is_quiet(tmp_path, capsys):
    (tmp_path / "character.glb").write_bytes(b"glTF" + bytes(32 << 20))  # 32 MB
    with ViewerServer(tmp_path, port=0) as server:
        with socket.create_connection(("127.0.0.1", server.port), timeout=10) as s:
            s.sendall(f"GET /out/character.glb HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n\r\n".encode())
            assert s.recv(64).startswith(b"HTTP/1.0 200")
        time.sleep(0.5)  # let the server's write hit the closed socket
        assert _get(server, "/out/character.glb", method="HEAD")[0] == 200  # still serving
    assert "Traceback" not in capsys.readouterr().err
