"""The play video (cf. the paper's video of the real run, §IV-B): written frame by frame,
in segments a crash cannot corrupt, and read back to join them."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from types import TracebackType

import cv2
import numpy as np

from jaxcur.io import files
from jaxcur.robot.geometry import IMAGE_SIZE

FOURCC = {".mp4": "mp4v", ".avi": "MJPG"}  # codec by container; see VideoWriter


def read_video(path: str | os.PathLike) -> Iterator[np.ndarray]:
    """The frames of a video file as RGB uint8 arrays, in order (`cv2.VideoCapture`).

    Raises:
      OSError: naming the file, if OpenCV cannot open it.
    """
    capture = cv2.VideoCapture(os.fspath(path))
    if not capture.isOpened():
        capture.release()
        raise OSError(f"could not read the video {path}")
    try:
        while True:
            ok, image = capture.read()
            if not ok:
                return
            yield cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    finally:
        capture.release()


class VideoWriter:
    """Writes the play video (cf. the paper's video of the real run, §IV-B) frame by frame.

    Frames stream to a temporary file beside `path`, which `close()` moves onto `path`; a
    writer left by an exception (as a context manager), or closed with no frames, leaves
    nothing at `path`.

    Codec by the path's extension: `.mp4` uses "mp4v" (MPEG-4 Part 2) through OpenCV's FFmpeg
    backend, which the opencv-python wheels include (H.264 "avc1" needs an encoder they
    lack). Where a build has no FFmpeg, opening an `.mp4` raises; an `.avi` path is the
    fallback: "MJPG" through OpenCV's built-in AVI writer, which needs no FFmpeg.

    Args:
      path: the video file, `.mp4` or `.avi`.
      fps: frames per second.
      size: (width, height) in pixels; frames are RGB uint8 arrays [height, width, 3].
    """

    def __init__(
        self, path: str | os.PathLike, fps: float = 4, size: tuple[int, int] = IMAGE_SIZE
    ) -> None:
        self.path = Path(path)
        if self.path.suffix not in FOURCC:
            raise ValueError(f"video path {self.path}: expected one of {sorted(FOURCC)}")
        self.size = (int(size[0]), int(size[1]))
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # OpenCV picks the container by the extension, so the temporary name keeps it
        # (files.atomic_path's names end in .tmp); files.write_atomic then moves it.
        fd, tmp = tempfile.mkstemp(
            dir=self.path.parent, prefix=f".{self.path.name}.", suffix=f".tmp{self.path.suffix}"
        )
        os.close(fd)
        self._tmp = Path(tmp)
        # cv2's stubs lack VideoWriter_fourcc (it exists at runtime)
        fourcc = cv2.VideoWriter_fourcc(*FOURCC[self.path.suffix])  # type: ignore[attr-defined]
        self._writer = cv2.VideoWriter(str(self._tmp), fourcc, float(fps), self.size)
        if not self._writer.isOpened():
            self._tmp.unlink(missing_ok=True)
            raise RuntimeError(
                f"OpenCV cannot write {self.path} with codec {FOURCC[self.path.suffix]!r} "
                "(no FFmpeg video backend in this build?); an .avi path (MJPG) needs none"
            )
        self._frames = 0
        self._closed = False

    @property
    def frames_written(self) -> int:
        return self._frames

    def append(self, frame: np.ndarray) -> None:
        """Adds one RGB uint8 frame of shape [height, width, 3]."""
        if self._closed:
            raise RuntimeError(f"the video writer for {self.path} is closed")
        frame = np.asarray(frame)
        expected = (self.size[1], self.size[0], 3)
        if frame.shape != expected:
            raise ValueError(
                f"frame shape {frame.shape} does not match {expected}, an RGB frame of "
                f"size={self.size} (width, height)"
            )
        if frame.dtype != np.uint8:
            raise TypeError(f"frame dtype {frame.dtype}: expected uint8 RGB")
        self._writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))  # OpenCV writes BGR
        self._frames += 1

    def close(self) -> None:
        """Finishes the video and moves it onto `path` (with no frames, writes nothing)."""
        if self._closed:
            return
        self._closed = True
        self._writer.release()
        try:
            if self._frames and self._tmp.stat().st_size == 0:
                # OpenCV's writer reports no failure of its own (a full disk, say)
                raise OSError(f"could not write {self.path}: the video is empty")
            if self._frames:
                files.write_atomic(self.path, lambda tmp: os.replace(self._tmp, tmp))
        finally:
            self._tmp.unlink(missing_ok=True)

    def _discard(self) -> None:
        self._closed = True
        self._writer.release()
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self._discard()
