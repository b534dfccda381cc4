"""An OpenCV camera behind the `Camera` seam: a device index, a video file, or an HTTP
snapshot URL.

`OpenCVCamera(0)` opens the first video device (V4L2 on Linux); `OpenCVCamera("run.avi")`
replays a recording, one frame per `snapshot()`, and raises `CameraError` at its end, so a
play loop can be run offline on a video of the real set-up or of the MuJoCo stand-in
(any file OpenCV's FFmpeg backend reads: MJPG .avi, mp4v .mp4, FFV1 ...). Frames come back
as RGB (OpenCV decodes to BGR).

Size. A device is asked for `size` (width, height) through CAP_PROP_FRAME_WIDTH/HEIGHT;
drivers may ignore that, and files have their own size, so every frame of another size is
resized to `size` (INTER_AREA when shrinking, INTER_LINEAR when enlarging). A different
aspect ratio is stretched, not cropped: calibrate the camera (table homography) on the
frames this class returns, never on raw device frames. The default is
`geometry.IMAGE_SIZE` (640, 480), the frame the play loop expects.

Snapshots. A source that is an `http://` or `https://` URL is fetched once a frame
(`SnapshotCamera`): an IP camera's still-image endpoint, or the simulated SO-101 rig's
(`jaxcur-fake-so101 --physics`). Each frame is then taken when it is asked for; a video
stream over HTTP would hand back frames buffered while the arm moved.
"""

from __future__ import annotations

import dataclasses
import os
import urllib.error
import urllib.request

import cv2
import numpy as np

from jaxcur.core.checks import check_int, fail, is_int
from jaxcur.robot.geometry import IMAGE_SIZE
from jaxcur.robot.seams import CameraError


@dataclasses.dataclass(frozen=True)
class CameraConfig:
    """The rig's camera in a config file (`robot.camera`): what to open, how long to settle."""

    source: int | str = 0  # a cv2.VideoCapture device index, a video file path, or a URL
    warmup: int = 20  # frames dropped while a webcam's auto-exposure settles

    def __post_init__(self) -> None:
        if not (is_int(self.source) or (isinstance(self.source, str) and self.source)):
            fail(
                "camera.source",
                self.source,
                "expected a device index, a file path or an http(s):// snapshot URL",
            )
        check_int("camera.warmup", self.warmup, 0)

    def open(self) -> OpenCVCamera | SnapshotCamera:
        """The camera this config names: a `SnapshotCamera` for a URL."""
        if is_url(self.source):
            return SnapshotCamera(str(self.source), warmup=self.warmup)
        return OpenCVCamera(self.source, warmup=self.warmup)


def is_url(source: object) -> bool:
    """Whether a camera source is an HTTP(S) snapshot URL."""
    return isinstance(source, str) and source.startswith(("http://", "https://"))


def _to_rgb(frame: np.ndarray, size: tuple[int, int], source: object) -> np.ndarray:
    """A decoded OpenCV frame (BGR, BGRA or grey, uint8) -> RGB uint8 at `size` (width,
    height); CameraError naming `source` for any other frame."""
    if frame.dtype != np.uint8:
        raise CameraError(f"camera {source!r}: {frame.dtype} frames, expected uint8")
    if frame.ndim == 2:
        rgb = cv2.cvtColor(frame, cv2.COLOR_GRAY2RGB)
    elif frame.ndim == 3 and frame.shape[2] == 3:
        rgb = cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
    elif frame.ndim == 3 and frame.shape[2] == 4:
        rgb = cv2.cvtColor(frame, cv2.COLOR_BGRA2RGB)
    else:
        raise CameraError(f"camera {source!r}: frames of shape {frame.shape}")
    width, height = size
    if rgb.shape[:2] != (height, width):
        shrink = rgb.shape[0] * rgb.shape[1] > width * height
        interpolation = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
        rgb = cv2.resize(rgb, (width, height), interpolation=interpolation)
    return np.ascontiguousarray(rgb)


def _check_warmup(warmup: int) -> None:
    if isinstance(warmup, bool) or not isinstance(warmup, int) or warmup < 0:
        raise ValueError(f"warmup={warmup!r}: expected an integer >= 0")


def _check_size(size: tuple[int, int]) -> tuple[int, int]:
    if len(size) != 2 or not all(
        isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in size
    ):
        raise ValueError(f"size={size!r}: expected (width, height), two positive integers")
    return int(size[0]), int(size[1])


class OpenCVCamera:
    """`cv2.VideoCapture` on a device index or a video file path, as a `Camera`.

    `warmup` frames are read and discarded at construction (let a webcam's auto-exposure
    and white balance settle; 10-30 is typical, 0 for files). Raises `CameraError`, naming
    the source, when the source cannot be opened or a warm-up frame cannot be read.
    """

    def __init__(
        self,
        source: int | str | os.PathLike[str],
        size: tuple[int, int] = IMAGE_SIZE,
        warmup: int = 0,
    ) -> None:
        self.size = _check_size(size)
        _check_warmup(warmup)
        if isinstance(source, bool) or not isinstance(source, (int, str, os.PathLike)):
            raise ValueError(f"source={source!r}: expected a device index or a file path")
        self.source: int | str = source if isinstance(source, int) else os.fspath(source)
        self._capture: cv2.VideoCapture | None = cv2.VideoCapture(self.source)
        if not self._capture.isOpened():
            self._capture.release()
            self._capture = None
            raise CameraError(f"camera {self.source!r}: cannot open the device or file")
        if isinstance(self.source, int):
            self._capture.set(cv2.CAP_PROP_FRAME_WIDTH, self.size[0])
            self._capture.set(cv2.CAP_PROP_FRAME_HEIGHT, self.size[1])
        for _ in range(warmup):
            self._read()

    def _read(self) -> np.ndarray:
        if self._capture is None:
            raise CameraError(f"camera {self.source!r}: closed")
        ok, frame = self._capture.read()
        if not ok or frame is None:
            raise CameraError(
                f"camera {self.source!r}: no frame (end of the file, or the device was "
                "unplugged or stopped)"
            )
        return frame

    def snapshot(self) -> np.ndarray:
        """The next frame as RGB uint8 of shape (height, width, 3), `IMAGE_SHAPE` by default."""
        return _to_rgb(self._read(), self.size, self.source)

    def close(self) -> None:
        """Releases the device or file; later snapshots raise `CameraError`."""
        if self._capture is not None:
            self._capture.release()
            self._capture = None

    def __enter__(self) -> OpenCVCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SnapshotCamera:
    """A camera that serves one still image per HTTP GET of `url` (PNG, JPEG or any format
    `cv2.imdecode` reads), as a `Camera`: each snapshot is fetched when asked for, so it
    shows the scene as it is then. `warmup` frames are fetched and dropped at construction;
    the first fetch checks that the URL answers with an image. CameraError, naming the
    URL, for no answer within `timeout` seconds, an HTTP error or a body that is no image.
    """

    def __init__(
        self,
        url: str,
        size: tuple[int, int] = IMAGE_SIZE,
        warmup: int = 0,
        timeout: float = 10.0,
    ) -> None:
        if not is_url(url):
            raise ValueError(f"url={url!r}: expected an http:// or https:// URL")
        self.size = _check_size(size)
        _check_warmup(warmup)
        if not timeout > 0:
            raise ValueError(f"timeout={timeout!r}: expected seconds > 0")
        self.source, self.timeout = url, float(timeout)
        for _ in range(max(warmup, 1)):
            self.snapshot()

    def snapshot(self) -> np.ndarray:
        """The scene now, as RGB uint8 of shape (height, width, 3), `IMAGE_SHAPE` by default."""
        try:
            with urllib.request.urlopen(self.source, timeout=self.timeout) as answer:
                body = answer.read()
        except (urllib.error.URLError, OSError) as error:  # HTTPError is a URLError
            raise CameraError(f"camera {self.source!r}: no snapshot ({error})") from error
        frame = cv2.imdecode(np.frombuffer(body, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
        if frame is None:
            raise CameraError(
                f"camera {self.source!r}: the answer ({len(body)} bytes) is not an image"
            )
        return _to_rgb(frame, self.size, self.source)

    def close(self) -> None:
        """Nothing is held between snapshots."""

    def __enter__(self) -> SnapshotCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
