"""Reading video: rotation flag, sub-sampling, time range, clear errors."""

import numpy as np
import pytest

from lifelike.errors import InputFileError, LifelikeError, UsageError, VideoError
from lifelike.video.reader import read_video


@pytest.fixture(scope="module")
def counter_video(tmp_path_factory):
    """A 40-frame 10 fps clip whose frame i has brightness 5 i (so frames are identifiable)."""
    import cv2

    path = tmp_path_factory.mktemp("video") / "counter.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 48))
    assert writer.isOpened()
    for i in range(40):
        frame = np.full((48, 64, 3), 5 * i, np.uint8)
        frame[:8, :16] = (0, 0, 255)  # a red block top-left (BGR) to check channel order
        writer.write(frame)
    writer.release()
    return path


def test_all_frames_rgb_and_times(counter_video):
    v = read_video(counter_video)
    assert v.pixels.shape == (40, 48, 64, 3) and v.pixels.dtype == np.uint8
    np.testing.assert_allclose(v.times, np.arange(40) / 10.0, atol=1e-6)
    assert v.fps == pytest.approx(10.0)
    red = v.pixels[0, 2, 2]
    assert red[0] > 200 and red[2] < 50  # RGB, not BGR
    brightness = v.pixels[:, 30, 40, 1].astype(float)
    np.testing.assert_allclose(brightness, 5 * np.arange(40), atol=4)


def test_step_and_time_range(counter_video):
    v = read_video(counter_video, step=3, start=1.0, end=3.0)
    assert list(v.indices) == [12, 15, 18, 21, 24, 27]
    np.testing.assert_allclose(v.pixels[:, 30, 40, 1].astype(float), 5 * v.indices, atol=4)
    p = v.photo(0)
    assert p.pixels.dtype == np.float32 and p.pixels.max() <= 1.0 and p.width == 64


def test_errors(tmp_path, counter_video):
    with pytest.raises(InputFileError):
        read_video(tmp_path / "missing.mp4")
    with pytest.raises(InputFileError):
        read_video(tmp_path)
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"this is not a video" * 100)
    with pytest.raises(VideoError) as err:
        read_video(junk)
    assert "junk.mp4" in str(err.value) and isinstance(err.value, LifelikeError)
    with pytest.raises(VideoError):
        read_video(counter_video, start=100.0)
    with pytest.raises(UsageError, match="^step must be at least 1") as err:
        read_video(counter_video, step=0)
    assert err.value.parameters == ("step",) and err.value.message_for({"step": "--step"}).startswith("--step must")
    from lifelike.errors import LimitExceededError

    with pytest.raises(LimitExceededError, match="use step, start or end to take fewer frames") as err:
        read_video(counter_video, max_bytes=48 * 64 * 3 * 5)
    assert err.value.parameters == ("step", "start", "end")
    with pytest.raises(UsageError):
        read_video(counter_video, start=2.0, end=1.0)


def test_rotation_flag_is_honoured(shared_video):
    import cv2

    v = read_video(shared_video, start=3.0, end=3.2)
    assert v.rotation == 90
    assert v.shape == (480, 640)  # stored as 480 x 640 portrait pixels, shown landscape
    cap = cv2.VideoCapture(str(shared_video))
    cap.set(cv2.CAP_PROP_ORIENTATION_AUTO, 1)
    cap.set(cv2.CAP_PROP_POS_FRAMES, int(v.indices[0]))
    ok, bgr = cap.read()
    cap.release()
    assert ok and bgr.shape == (480, 640, 3)
    assert np.abs(bgr[:, :, ::-1].astype(int) - v.pixels[0]).mean() < 1.0


@pytest.mark.parametrize("content", [b"", b"this is a text file, not a video\n" * 20], ids=["empty", "text"])
def test_a_bad_video_prints_only_the_one_line_error(tmp_path, content):
    """Neither OpenCV's ``[ WARN:0@0.4] global cap.cpp ... open VIDEOIO(FFMPEG)`` nor FFmpeg's
    ``moov atom not found`` reaches the user; OpenCV's log level is restored after the open."""
    import subprocess
    import sys

    import cv2

    bad = tmp_path / "clip.mp4"
    bad.write_bytes(content)
    done = subprocess.run([sys.executable, "-m", "lifelike.cli", "animate", str(bad), "--rig", str(tmp_path / "rig.glb"),
                           "-o", str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    lines = done.stderr.strip().splitlines()
    assert done.returncode not in (0, 1) and len(lines) == 1 and lines[0].startswith("error: "), done.stderr
    assert "clip.mp4" in lines[0] and not (tmp_path / "out").exists()
    level = cv2.getLogLevel()
    with pytest.raises(VideoError):
        read_video(bad)
    assert cv2.getLogLevel() == level
