"""Run the Khronos glTF validator (npm ``gltf-validator``) on a file and return its report."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "tests" / "js" / "validate_gltf.mjs"
PACKAGE = REPO / "node_modules" / "gltf-validator"


def validate_gltf(path: os.PathLike | str) -> dict:
    """The validator's JSON report of ``path`` (``report["issues"]["numErrors"]`` ...).

    Skips the test when node or the npm package is absent (``make js`` installs it); under
    ``CI=true`` that is a failure instead.
    """
    node = shutil.which("node")
    if node is None or not PACKAGE.is_dir():
        message = "the glTF validator needs node and node_modules/gltf-validator (run `make js`)"
        if os.environ.get("CI") == "true":
            pytest.fail(message)
        pytest.skip(message)
    done = subprocess.run([node, str(SCRIPT), str(path)], capture_output=True, text=True, cwd=REPO, timeout=300)
    if done.returncode != 0:
        raise RuntimeError(f"gltf-validator failed on {path}: {done.stderr.strip()[-2000:]}")
    return json.loads(done.stdout)


def issues(report: dict, severity: int) -> list[dict]:
    """Messages of one severity: 0 error, 1 warning, 2 info, 3 hint."""
    return [m for m in report["issues"]["messages"] if m["severity"] == severity]
