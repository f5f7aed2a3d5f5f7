"""Video input and output: stream frames from any video FFmpeg reads (or a folder of
images), write mp4 for debug and overlay videos.

Frames are RGB uint8 ``(H, W, 3)`` numpy arrays yielded one at a time, never the
whole video in memory. Time stamps come from the stream (``pts * time_base``,
so variable frame rate is handled), counted from the first frame. The display
rotation stored in the container (an MP4 track matrix, exported by FFmpeg as
DISPLAYMATRIX side data) is applied, so frames come out the way a player shows
them and ``VideoInfo.width/height`` are the rotated size.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os
import queue
import threading
from fractions import Fraction
from pathlib import Path
from typing import Iterator, NamedTuple

import av
import cv2
import numpy as np

from handmotion.io import atomic_path

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
#: Frame rate assumed for a video whose container gives no rate and no duration.
FALLBACK_FPS = 30.0


@dataclasses.dataclass(frozen=True)
class VideoInfo:
    """What a frame source holds. ``width``/``height`` in pixels after rotation,
    ``fps`` nominal (average) rate, ``duration`` seconds, ``rotation`` the clockwise
    display rotation in degrees (0, 90, 180, 270) applied to every frame."""

    path: str
    width: int
    height: int
    fps: float
    n_frames: int
    duration: float
    rotation: int = 0
    is_image_folder: bool = False


class Frame(NamedTuple):
    """One decoded frame: index from 0, time in seconds from the first frame, RGB uint8 (H, W, 3)."""

    index: int
    time_s: float
    image_rgb: np.ndarray


def rotate_image(image: np.ndarray, rotation_cw_deg: int) -> np.ndarray:
    """Rotate an (H, W, ...) image clockwise by a multiple of 90 degrees."""
    if rotation_cw_deg % 90 != 0:
        raise ValueError(f"rotation must be a multiple of 90 degrees, got {rotation_cw_deg}")
    k = (rotation_cw_deg // 90) % 4
    return np.ascontiguousarray(np.rot90(image, k=-k)) if k else image


def display_rotation_cw(display_matrix: np.ndarray) -> int:
    """Clockwise display rotation (0, 90, 180, 270) from FFmpeg's 3x3 DISPLAYMATRIX
    (9 int32, 16.16 fixed point for the 2x2 part), the way ffmpeg's autorotate reads it
    (``-av_display_rotation_get``, rounded to the nearest multiple of 90)."""
    m = np.asarray(display_matrix, dtype=np.float64).reshape(-1)[:9] / 65536.0
    scale0, scale1 = math.hypot(m[0], m[3]), math.hypot(m[1], m[4])
    if scale0 == 0 or scale1 == 0:
        return 0
    ccw = -math.degrees(math.atan2(m[1] / scale1, m[0] / scale0))
    return int(round(-ccw / 90.0)) * 90 % 360


def _frame_rotation(frame: av.VideoFrame) -> int:
    for side_data in frame.side_data:
        if str(side_data.type) == "DISPLAYMATRIX":
            return display_rotation_cw(np.frombuffer(bytes(side_data), dtype="<i4"))
    return 0


def _check_exists(path: Path) -> None:
    if not path.exists():
        raise FileNotFoundError(f"video not found: {path}; pass a video file or a folder of images")


def _open(path: Path) -> av.container.InputContainer:
    try:
        container = av.open(str(path), mode="r")
    except av.error.FFmpegError as exc:
        raise ValueError(f"{path} is not a readable video: {exc}") from exc
    if not container.streams.video:
        container.close()
        raise ValueError(f"{path} is not a readable video: it has no video stream")
    return container


def _image_files(folder: Path) -> list[Path]:
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise ValueError(f"{folder} holds no images ({', '.join(IMAGE_SUFFIXES)}): zero frames")
    return files


def _read_image(path: Path) -> np.ndarray:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"{path} is not a readable image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _folder_fps(folder: Path, fps: float | None) -> float:
    if fps is None:
        raise ValueError(f"{folder} is a folder of images: give its frame rate (fps)")
    if not math.isfinite(fps) or fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    return float(fps)


def probe_video(path: str | os.PathLike, fps: float | None = None) -> VideoInfo:
    """VideoInfo of a video file or a folder of images (``fps`` required for folders,
    ignored for videos). The frame count comes from the container header, or from
    counting packets where the header has none."""
    path = Path(path)
    _check_exists(path)
    if path.is_dir():
        files = _image_files(path)
        rate = _folder_fps(path, fps)
        h, w = _read_image(files[0]).shape[:2]
        return VideoInfo(str(path), w, h, rate, len(files), len(files) / rate, 0, True)
    with _open(path) as container:
        stream = container.streams.video[0]
        rate = stream.average_rate or stream.guessed_rate or stream.base_rate
        n_frames = int(stream.frames)
        duration = float(stream.duration * stream.time_base) if stream.duration is not None else None
        try:
            first = next(container.decode(stream), None)
        except av.error.FFmpegError as exc:
            raise ValueError(f"{path} is not a readable video: no frame decodes ({exc})") from exc
    if first is None:
        raise ValueError(f"{path} holds zero video frames")
    if n_frames == 0:  # no count in the header (e.g. Matroska): count the packets
        with _open(path) as container:
            n_frames = sum(1 for packet in container.demux(container.streams.video[0]) if packet.size > 0)
    rotation = _frame_rotation(first)
    w, h = (first.height, first.width) if rotation in (90, 270) else (first.width, first.height)
    fps_value = float(rate) if rate else 0.0
    if duration is None:
        duration = n_frames / fps_value if fps_value > 0 else 0.0
    if fps_value <= 0:
        fps_value = n_frames / duration if duration > 0 else FALLBACK_FPS
        log.warning("%s has no frame rate in its header; using %.3f fps", path, fps_value)
    return VideoInfo(str(path), w, h, fps_value, n_frames, duration, rotation, False)


def iter_frames(path: str | os.PathLike, fps: float | None = None, mirror: bool = False,
                start: int = 0) -> Iterator[Frame]:
    """Stream the frames of a video file or folder of images (``fps`` required for
    folders) as :class:`Frame` tuples, display rotation applied; ``mirror`` flips them
    left-right (to undo a selfie camera's mirroring). ``start``: the first frame index
    to yield; earlier frames are decoded (indices and time stamps count from the
    stream's first frame) but not converted to RGB. A file that stops decoding part-way
    (truncated) yields the frames before the damage."""
    path = Path(path)
    _check_exists(path)
    if start < 0:
        raise ValueError(f"start must be at least 0, got {start}")
    if mirror:
        for frame in iter_frames(path, fps, start=start):
            yield frame._replace(image_rgb=np.ascontiguousarray(frame.image_rgb[:, ::-1]))
        return
    if path.is_dir():
        rate = _folder_fps(path, fps)
        size = None
        for i, file in enumerate(_image_files(path)):
            if i < start:
                continue
            image = _read_image(file)
            size = image.shape if size is None else size
            if image.shape != size:
                raise ValueError(f"{file} is {image.shape[1]}x{image.shape[0]}, the first image {size[1]}x{size[0]}: "
                                 "all images of a folder must have one size")
            yield Frame(i, i / rate, image)
        return
    with _open(path) as container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        nominal_dt = 1.0 / float(stream.average_rate) if stream.average_rate else 1.0 / FALLBACK_FPS
        t0: float | None = None
        previous = -nominal_dt
        index = 0
        try:
            for frame in container.decode(stream):
                if frame.time is None:
                    time_s = previous + nominal_dt
                else:
                    t0 = frame.time if t0 is None else t0
                    time_s = frame.time - t0
                previous = time_s
                if index < start:
                    index += 1
                    continue
                yield Frame(index, time_s, rotate_image(frame.to_ndarray(format="rgb24"), _frame_rotation(frame)))
                index += 1
        except av.error.FFmpegError as exc:
            if index == 0:
                raise ValueError(f"{path} is not a readable video: decoding failed at frame 0: {exc}") from exc
            # a truncated or damaged file: its frames up to the damage are used; the caller
            # compares the count with VideoInfo.n_frames (detect warns and records both)
            log.info("%s: decoding stopped at frame %d: %s", path, index, exc)
        if index == 0:
            raise ValueError(f"{path} holds zero video frames")


class Mp4Writer:
    """Write RGB uint8 frames to an H.264 mp4 (yuv420p), atomically: frames go to a
    temporary file next to ``path`` that is renamed onto ``path`` by ``close()``; if the
    ``with`` block raises, the temporary file is removed and ``path`` is untouched.
    Odd frame sizes are padded by one black row/column (yuv420p needs even sizes).

    Use as ``with Mp4Writer(path, fps) as writer: writer.write(image_rgb)``; ``crf`` and
    ``preset`` are libx264's quality and speed settings.

    Frames are converted and encoded by a background thread (OpenCV's conversion and the
    encoder release the GIL, so the caller's drawing of the next frame overlaps them;
    docs/speed.md, "Overlay"), at most ``QUEUE_FRAMES`` waiting. An error of that thread
    is raised by the next ``write`` or by ``close``.
    """

    #: Frames ``write`` may hand to the encoding thread before it waits for it.
    QUEUE_FRAMES = 4

    def __init__(self, path: str | os.PathLike, fps: float, crf: int = 23, preset: str = "veryfast") -> None:
        if not math.isfinite(fps) or fps <= 0:
            raise ValueError(f"fps must be positive, got {fps}")
        self.path = Path(path)
        self._stack = contextlib.ExitStack()
        tmp = self._stack.enter_context(atomic_path(self.path, suffix=".mp4"))
        self._container = av.open(str(tmp), mode="w", format="mp4")
        self._stream = self._container.add_stream("libx264", rate=Fraction(fps).limit_denominator(100000))
        self._stream.pix_fmt = "yuv420p"
        self._stream.options = {"crf": str(crf), "preset": preset}
        self._size: tuple[int, int] | None = None
        #: Frames accepted by ``write`` (all of them encoded once ``close`` returns).
        self.frames_written = 0
        self._queue: queue.Queue = queue.Queue(maxsize=self.QUEUE_FRAMES)
        self._error: BaseException | None = None  # the encoding thread's, raised in the caller's
        self._discard = False  # set by abort: the encoding thread drops what is still queued
        self._thread = threading.Thread(target=self._encode_queued, name="mp4-encoder", daemon=True)
        self._thread.start()

    def write(self, image_rgb: np.ndarray) -> None:
        """Append one (H, W, 3) uint8 RGB frame; every frame must have the first frame's size."""
        if image_rgb.ndim != 3 or image_rgb.shape[2] != 3 or image_rgb.dtype != np.uint8:
            raise ValueError(f"frame must be (H, W, 3) uint8 RGB, got {image_rgb.shape} {image_rgb.dtype}")
        h, w = image_rgb.shape[:2]
        if self._size is None:
            self._size = (w, h)
            self._stream.width, self._stream.height = w + w % 2, h + h % 2
        elif self._size != (w, h):
            raise ValueError(f"frame size {w}x{h} differs from the first frame's {self._size[0]}x{self._size[1]}")
        if self._error is not None:
            raise self._error
        # a copy either way: the caller may reuse its array while the frame waits
        padded = np.pad(image_rgb, ((0, h % 2), (0, w % 2), (0, 0))) if w % 2 or h % 2 else image_rgb.copy()
        self._queue.put(padded)
        self.frames_written += 1

    def _encode(self, image_rgb: np.ndarray) -> None:
        """Convert one padded frame and hand it to the encoder (encoding thread)."""
        # RGB -> I420 by OpenCV (BT.601 limited range, as libswscale's default, at about a
        # third of its cost on a 720p frame); the encoder then takes the planes as they are
        yuv = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2YUV_I420)
        for packet in self._stream.encode(av.VideoFrame.from_ndarray(yuv, format="yuv420p")):
            self._container.mux(packet)

    def _encode_queued(self) -> None:
        """The encoding thread: encode queued frames until ``None``; after an error or an
        ``abort``, keep taking frames (so ``write`` never waits on a full queue) without
        encoding them."""
        while (image := self._queue.get()) is not None:
            if self._error is None and not self._discard:
                try:
                    self._encode(image)
                except BaseException as exc:  # raised in the caller's thread by write/close
                    self._error = exc

    def _join(self) -> None:
        """Let the encoding thread finish the queued frames and stop."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()

    def close(self) -> None:
        """Flush, close and rename onto the target path. Raises ValueError if no frame was
        written, and the encoding thread's error if it had one."""
        try:
            self._join()
            if self._error is not None:
                raise self._error
            if self.frames_written == 0:
                raise ValueError(f"no frames were written to {self.path}")
            for packet in self._stream.encode():
                self._container.mux(packet)
            self._container.close()
        except BaseException as exc:
            self.abort(exc)
            raise
        self._stack.close()

    def abort(self, exc: BaseException | None = None) -> None:
        """Discard the temporary file; the target path is left as it was."""
        self._discard = True
        self._join()
        with contextlib.suppress(av.error.FFmpegError):
            self._container.close()
        err = exc if exc is not None else RuntimeError(f"writing {self.path} aborted")
        self._stack.__exit__(type(err), err, err.__traceback__)

    def __enter__(self) -> "Mp4Writer":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc is None:
            self.close()
        else:
            self.abort(exc)
