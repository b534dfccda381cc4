"""The OpenCV camera on video files written here with cv2.VideoWriter."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from jaxcur.robot.backends.opencv_camera import OpenCVCamera
from jaxcur.robot.geometry import IMAGE_SHAPE
from jaxcur.robot.seams import Camera, CameraError

COLOURS_RGB = [(220, 30, 20), (20, 180, 40), (30, 60, 220), (240, 210, 30), (128, 128, 128)]


def _write_video(path, colours, size=(640, 480), fourcc="MJPG") -> None:
    """Solid RGB frames, written the way OpenCV expects them: BGR."""
    width, height = size
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 10.0, size)
    assert writer.isOpened(), f"cv2.VideoWriter cannot write {fourcc} to {path}"
    for rgb in colours:
        frame = np.empty((height, width, 3), np.uint8)
        frame[:] = rgb[::-1]
        writer.write(frame)
    writer.release()


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    path = tmp_path_factory.mktemp("video") / "colours.avi"
    _write_video(path, COLOURS_RGB)
    return path


def test_frames_are_rgb_in_order(video):
    with OpenCVCamera(video) as camera:
        assert isinstance(camera, Camera)
        for rgb in COLOURS_RGB:
            frame = camera.snapshot()
            assert frame.shape == IMAGE_SHAPE
            assert frame.dtype == np.uint8
            assert frame.flags.c_contiguous
            mean = frame.reshape(-1, 3).mean(axis=0)
            assert np.abs(mean - rgb).max() < 8, (mean, rgb)  # MJPG is lossy
        with pytest.raises(CameraError, match=r"colours\.avi.*end of the file"):
            camera.snapshot()


def test_warmup_discards_frames(video):
    with OpenCVCamera(str(video), warmup=2) as camera:
        mean = camera.snapshot().reshape(-1, 3).mean(axis=0)
    assert np.abs(mean - COLOURS_RGB[2]).max() < 8


def test_warmup_past_the_end_raises(video):
    with pytest.raises(CameraError, match="no frame"):
        OpenCVCamera(video, warmup=len(COLOURS_RGB) + 1)


def test_other_sizes_are_resized(tmp_path):
    path = tmp_path / "small.mp4"
    _write_video(path, COLOURS_RGB[:2], size=(320, 240), fourcc="mp4v")
    with OpenCVCamera(path) as camera:
        frame = camera.snapshot()
    assert frame.shape == IMAGE_SHAPE
    assert np.abs(frame.reshape(-1, 3).mean(axis=0) - COLOURS_RGB[0]).max() < 10
    with OpenCVCamera(path, size=(160, 100)) as camera:
        assert camera.snapshot().shape == (100, 160, 3)


def test_a_missing_file_raises_at_construction(tmp_path):
    missing = tmp_path / "nothing.avi"
    with pytest.raises(CameraError, match=r"nothing\.avi.*cannot open"):
        OpenCVCamera(missing)


def test_snapshot_after_close_raises(video):
    camera = OpenCVCamera(video)
    camera.close()
    camera.close()  # idempotent
    with pytest.raises(CameraError, match="closed"):
        camera.snapshot()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"size": (640,)}, "size="),
        ({"size": (0, 480)}, "size="),
        ({"warmup": -1}, "warmup="),
        ({"source": 1.5}, "source="),
    ],
)
def test_bad_arguments(video, kwargs, message):
    kwargs = {"source": video, **kwargs}
    with pytest.raises(ValueError, match=message):
        OpenCVCamera(**kwargs)


def test_a_video_recorded_from_the_sim_drives_perception(tmp_path):
    """The camera adapter replays the stand-in's frames, and perception sees the same blocks
    in them as in the frames themselves (MJPG is lossy: centroids within a pixel)."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from jaxcur.robot.backends.sim import Sim, SimCamera
    from jaxcur.robot.pipeline.perception import detect
    from jaxcur.robot.reporting.video import VideoWriter
    from jaxcur.robot.simtools.scenes import random_scene

    sim = Sim()
    try:
        camera, rng, frames = SimCamera(sim), np.random.default_rng(5), []
        path = tmp_path / "sim.avi"
        with VideoWriter(path, fps=2) as writer:
            for _ in range(3):
                random_scene(sim, rng)
                frames.append(camera.snapshot())
                writer.append(frames[-1])
    finally:
        sim.close()
    with OpenCVCamera(path) as replay:
        for frame in frames:
            seen, direct = detect(replay.snapshot()), detect(frame)
            assert set(seen) == set(direct) and direct
            for colour, d in direct.items():
                assert np.hypot(*np.subtract(seen[colour].centroid, d.centroid)) < 1.0
        with pytest.raises(CameraError):
            replay.snapshot()
