"""The Python API as a host application sees it: nothing of the host's process state changes.

Runs on matplotlib's bundled Grace Hopper portrait (no shared data needed).
"""

from __future__ import annotations

import io
import json
import signal
import subprocess
import sys
import typing
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import lifelike
from lifelike.errors import DecompressionBombError, OutputError, UsageError
from lifelike.io.images import load_photo
from lifelike.pipeline import Character, ReconstructOptions, reconstruct

FAST = ReconstructOptions(stride=4, wrinkles=False, hair=False, expressions=None)


@pytest.fixture(scope="module")
def portrait() -> Path:
    import matplotlib.cbook

    return Path(matplotlib.cbook.get_sample_data("grace_hopper.jpg", asfileobj=False))


def _png(width: int, height: int) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(np.full((height, width, 3), 128, np.uint8)).save(buffer, format="PNG")
    return buffer.getvalue()


@pytest.mark.parametrize("host_limit", [None, 1_000, 89_478_485])
def test_decoding_leaves_pillows_bomb_guard_as_the_host_set_it(tmp_path, host_limit, monkeypatch):
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", host_limit)
    small = tmp_path / "small.png"
    small.write_bytes(_png(64, 48))
    assert load_photo(small).pixels.shape == (48, 64, 3)  # our limit applies, not the host's 1000 px
    assert Image.MAX_IMAGE_PIXELS == host_limit
    with pytest.raises(DecompressionBombError, match="safety limit"):
        load_photo(small, bomb_pixels=1_000)  # above our limit, whatever the host allows
    assert Image.MAX_IMAGE_PIXELS == host_limit
    with pytest.raises(DecompressionBombError, match="safety limit"):
        load_photo(small, bomb_pixels=1_000 // 4)  # twice above it: Pillow refuses first, same error
    assert Image.MAX_IMAGE_PIXELS == host_limit


def test_the_api_arms_no_alarm_unless_asked(portrait, tmp_path, monkeypatch):
    armed: list[float] = []
    real_setitimer = signal.setitimer

    def recording_setitimer(which, seconds, *interval):
        if which == signal.ITIMER_REAL and seconds:
            armed.append(seconds)
        return real_setitimer(which, seconds, *interval)

    monkeypatch.setattr(signal, "setitimer", recording_setitimer)
    handler = signal.getsignal(signal.SIGALRM)
    character = lifelike.reconstruct(portrait, FAST)
    assert ReconstructOptions().stage_timeout is None and armed == []
    assert signal.getsignal(signal.SIGALRM) is handler

    reconstruct(portrait, ReconstructOptions(stride=4, wrinkles=False, hair=False, expressions=None, stage_timeout=600))
    assert armed and set(armed) == {600}  # asked for: every stage is timed, then the handler is put back
    assert signal.getsignal(signal.SIGALRM) is handler

    assert isinstance(character, lifelike.Character) and lifelike.reconstruct is reconstruct
    result = character.save(tmp_path / "out")
    assert json.loads((tmp_path / "out" / "result.json").read_text()) == json.loads(json.dumps(result))
    assert (tmp_path / "out" / "character.glb").stat().st_size > 0
    with pytest.raises((OutputError, UsageError)):
        character.save(tmp_path / "out")  # not empty: only with force
    character.save(tmp_path / "out", force=True)


def test_character_fields_are_typed():
    from lifelike.detail.recover import DetailResult
    from lifelike.hair.pipeline import HairResult
    from lifelike.head.output import Head
    from lifelike.rig.transfer import Rig

    names = {"DetailResult": DetailResult, "HairResult": HairResult, "Head": Head, "Rig": Rig}
    hints = typing.get_type_hints(Character, localns=names)
    assert hints["detail"] == DetailResult | None and hints["hair"] == HairResult | None
    assert hints["rig"] == Rig | None and hints["head"] == Head | None
    assert (resources.files("lifelike") / "py.typed").is_file()


def test_import_is_light_and_python_m_runs_the_cli():
    code = "import sys, lifelike; print(sorted(m for m in ('lifelike.pipeline', 'cv2', 'mediapipe') if m in sys.modules))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"
    done = subprocess.run([sys.executable, "-m", "lifelike", "--version"], capture_output=True, text=True)
    assert done.returncode == 0 and lifelike.__version__ in done.stdout
