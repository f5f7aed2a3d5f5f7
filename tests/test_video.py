"""Video reading and writing on small generated videos (no shared data needed)."""

from __future__ import annotations

import struct
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np
import pytest

from handmotion.observe.video import (
    Mp4Writer,
    display_rotation_cw,
    iter_frames,
    probe_video,
    rotate_image,
)

W, H, N = 64, 48, 12


def colour_frame(i: int, w: int = W, h: int = H) -> np.ndarray:
    """A frame whose colour changes with i and with a white block at the top-left corner."""
    img = np.zeros((h, w, 3), np.uint8)
    img[..., 0] = 20 * i
    img[..., 1] = 255 - 20 * i
    img[:12, :16] = 255
    return img


def write_test_video(path: Path, n: int = N, fps: int = 10, pts_steps: list[int] | None = None) -> None:
    """Encode n frames with PyAV; ``pts_steps`` (in 1/1000 s) gives variable frame timing."""
    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264", rate=fps)
        stream.width, stream.height, stream.pix_fmt = W, H, "yuv420p"
        if pts_steps is not None:
            stream.codec_context.time_base = Fraction(1, 1000)
        pts = 0
        for i in range(n):
            frame = av.VideoFrame.from_ndarray(colour_frame(i), format="rgb24")
            if pts_steps is not None:
                frame.pts, frame.time_base = pts, Fraction(1, 1000)
                pts += pts_steps[i]
            for packet in stream.encode(frame):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)


def set_track_rotation(path: Path, out: Path, a: int, b: int, c: int, d: int) -> None:
    """Copy an mp4 with the 2x2 part of its track header matrix (tkhd, version 0) replaced."""
    data = bytearray(path.read_bytes())
    at = data.find(b"tkhd")
    assert at > 0 and data[at + 4] == 0
    offset = at + 4 + 4 + 20 + 8 + 8  # version/flags, times/id/duration, reserved, layer...volume
    matrix = list(struct.unpack(">9i", data[offset : offset + 36]))
    matrix[0], matrix[1], matrix[3], matrix[4] = a << 16, b << 16, c << 16, d << 16
    data[offset : offset + 36] = struct.pack(">9i", *matrix)
    out.write_bytes(bytes(data))


@pytest.fixture
def video(tmp_path: Path) -> Path:
    path = tmp_path / "clip.mp4"
    write_test_video(path)
    return path


@pytest.fixture(params=["mp4", "mkv"])  # Matroska has no frame count in its header: counted
def any_video(request, tmp_path: Path) -> Path:
    path = tmp_path / f"clip.{request.param}"
    write_test_video(path)
    return path


def test_probe_and_stream(any_video: Path) -> None:
    video = any_video
    info = probe_video(video)
    assert (info.width, info.height, info.n_frames, info.rotation) == (W, H, N, 0)
    assert info.fps == pytest.approx(10.0)
    assert info.duration == pytest.approx(1.2, abs=0.11)
    frames = iter_frames(video)
    assert not isinstance(frames, list)  # a generator: frames come one at a time
    first = next(frames)
    assert first.index == 0 and first.time_s == 0.0 and first.image_rgb.shape == (H, W, 3)
    rest = list(frames)
    assert [f.index for f in rest] == list(range(1, N))
    np.testing.assert_allclose([f.time_s for f in [first, *rest]], np.arange(N) / 10.0, atol=1e-9)
    # lossy but close to the encoded colours, block at the top left
    for f in (first, rest[-1]):
        assert np.abs(f.image_rgb.astype(int)[24:, 20:] - colour_frame(f.index)[24:, 20:]).mean() < 8
        assert f.image_rgb[:10, :14].mean() > 230
    # starting later: the same indices, time stamps and images from there on
    later = list(iter_frames(video, start=7))
    assert [f.index for f in later] == list(range(7, N)) and later[0].time_s == pytest.approx(0.7)
    np.testing.assert_array_equal(later[0].image_rgb, rest[6].image_rgb)
    assert list(iter_frames(video, start=N)) == []
    with pytest.raises(ValueError, match="start"):
        next(iter_frames(video, start=-1))


def test_variable_frame_rate_timestamps(tmp_path: Path) -> None:
    steps = [100, 100, 50, 50, 200, 100, 100, 300, 100, 100, 100, 100]
    path = tmp_path / "vfr.mp4"
    write_test_video(path, pts_steps=steps)
    times = [f.time_s for f in iter_frames(path)]
    np.testing.assert_allclose(times, np.concatenate([[0.0], np.cumsum(steps[:-1])]) / 1000.0, atol=1e-6)


def test_display_rotation_matrix() -> None:
    fixed = lambda *m: np.array([*m, 0, 0, 0, 0, 0, 1 << 30][:9], dtype=np.int64)  # noqa: E731
    one = 1 << 16
    assert display_rotation_cw(fixed(one, 0, 0, 0, one, 0)) == 0
    assert display_rotation_cw(fixed(0, one, 0, -one, 0, 0)) == 90
    assert display_rotation_cw(fixed(-one, 0, 0, 0, -one, 0)) == 180
    assert display_rotation_cw(fixed(0, -one, 0, one, 0, 0)) == 270


def test_rotate_image() -> None:
    img = np.arange(6).reshape(2, 3)
    np.testing.assert_array_equal(rotate_image(img, 90), [[3, 0], [4, 1], [5, 2]])
    np.testing.assert_array_equal(rotate_image(img, 180), img[::-1, ::-1])
    np.testing.assert_array_equal(rotate_image(rotate_image(img, 90), 270), img)
    with pytest.raises(ValueError, match="multiple of 90"):
        rotate_image(img, 45)


@pytest.mark.parametrize("matrix, rotation", [((0, 1, -1, 0), 90), ((0, -1, 1, 0), 270), ((-1, 0, 0, -1), 180)])
def test_rotation_metadata_applied(video: Path, tmp_path: Path, matrix, rotation) -> None:
    rotated = tmp_path / f"rot{rotation}.mp4"
    set_track_rotation(video, rotated, *matrix)
    info = probe_video(rotated)
    assert info.rotation == rotation
    expected_size = (H, W) if rotation in (90, 270) else (W, H)
    assert (info.width, info.height) == expected_size
    frame = next(iter_frames(rotated))
    assert frame.image_rgb.shape == (info.height, info.width, 3)
    # the white block starts at the top-left; a clockwise rotation by 90 takes it to the top-right
    corner = {90: (slice(0, 10), slice(-10, None)), 180: (slice(-10, None), slice(-10, None)),
              270: (slice(-10, None), slice(0, 10))}[rotation]
    assert frame.image_rgb[corner].mean() > 230


def test_image_folder(tmp_path: Path) -> None:
    folder = tmp_path / "images"
    folder.mkdir()
    for i in range(5):  # names sort in frame order; a non-image is ignored
        cv2.imwrite(str(folder / f"frame_{i:03d}.png"), cv2.cvtColor(colour_frame(i), cv2.COLOR_RGB2BGR))
    (folder / "notes.txt").write_text("not an image")
    info = probe_video(folder, fps=25)
    assert (info.width, info.height, info.n_frames, info.fps, info.is_image_folder) == (W, H, 5, 25.0, True)
    frames = list(iter_frames(folder, fps=25))
    np.testing.assert_array_equal(next(iter_frames(folder, fps=25, mirror=True)).image_rgb, frames[0].image_rgb[:, ::-1])
    np.testing.assert_allclose([f.time_s for f in frames], np.arange(5) / 25.0)
    np.testing.assert_array_equal(frames[3].image_rgb, colour_frame(3))  # png is lossless, RGB order kept
    (fourth, fifth) = iter_frames(folder, fps=25, start=3)
    assert fourth.index == 3 and fourth.time_s == pytest.approx(3 / 25) and fifth.index == 4
    np.testing.assert_array_equal(fourth.image_rgb, frames[3].image_rgb)
    with pytest.raises(ValueError, match="frame rate"):
        probe_video(folder)
    cv2.imwrite(str(folder / "frame_999.png"), np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(ValueError, match="one size"):
        list(iter_frames(folder, fps=25))


def test_bad_inputs(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="missing.mp4"):
        probe_video(tmp_path / "missing.mp4")
    with pytest.raises(FileNotFoundError, match="missing.mp4"):
        next(iter_frames(tmp_path / "missing.mp4"))
    fake = tmp_path / "text.mp4"
    fake.write_text("this is not a video\n" * 20)
    with pytest.raises(ValueError, match="is not a readable video"):
        probe_video(fake)
    with pytest.raises(ValueError, match="is not a readable video"):
        next(iter_frames(fake))
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="zero frames"):
        probe_video(empty, fps=30)


def test_zero_frame_video(tmp_path: Path) -> None:
    # AVI keeps an empty video stream; MP4 drops a track without frames altogether
    for name, codec, message in (("zero.avi", "mpeg4", "zero video frames"), ("zero.mp4", "libx264", "no video stream")):
        path = tmp_path / name
        with av.open(str(path), "w") as out:
            stream = out.add_stream(codec, rate=10)
            stream.width, stream.height, stream.pix_fmt = W, H, "yuv420p"
            out.start_encoding()
        with pytest.raises(ValueError, match=message):
            probe_video(path)
        with pytest.raises(ValueError, match=message):
            list(iter_frames(path))


def test_writer_round_trip_and_odd_size(tmp_path: Path) -> None:
    path = tmp_path / "out.mp4"
    with Mp4Writer(path, fps=15) as writer:
        for i in range(6):
            writer.write(colour_frame(i, 63, 47))
    assert [p.name for p in tmp_path.iterdir()] == ["out.mp4"]  # no temporary left behind
    info = probe_video(path)
    assert (info.width, info.height, info.n_frames) == (64, 48, 6)  # padded to even size
    assert info.fps == pytest.approx(15.0)
    frames = list(iter_frames(path))
    # grey levels; 0.8 with the OpenCV I420 conversion (3.6 through libswscale)
    assert np.abs(frames[2].image_rgb.astype(int)[20:47, 20:63] - colour_frame(2, 63, 47)[20:, 20:]).mean() < 2


@pytest.mark.parametrize("frames", [1, 4 * Mp4Writer.QUEUE_FRAMES])  # raised by close; by a later write
def test_writer_raises_the_encoding_threads_error_and_leaves_nothing(tmp_path: Path, monkeypatch, frames) -> None:
    path = tmp_path / "out.mp4"
    path.write_bytes(b"previous")
    calls = []

    def failing_encode(self, image_rgb):
        calls.append(image_rgb.shape)
        raise RuntimeError("encoder failed")

    monkeypatch.setattr(Mp4Writer, "_encode", failing_encode)
    with pytest.raises(RuntimeError, match="encoder failed"):
        with Mp4Writer(path, fps=10) as writer:
            for i in range(frames):  # never blocks on a full queue after the error
                writer.write(colour_frame(i))
    assert calls == [(H, W, 3)]  # the first frame only: nothing is encoded after the error
    assert not writer._thread.is_alive()
    assert path.read_bytes() == b"previous"
    assert [p.name for p in tmp_path.iterdir()] == ["out.mp4"]


def test_writer_is_atomic(tmp_path: Path) -> None:
    path = tmp_path / "out.mp4"
    path.write_bytes(b"previous")
    with pytest.raises(RuntimeError, match="boom"):
        with Mp4Writer(path, fps=10) as writer:
            writer.write(colour_frame(0))
            raise RuntimeError("boom")
    assert path.read_bytes() == b"previous"
    assert [p.name for p in tmp_path.iterdir()] == ["out.mp4"]
    with pytest.raises(ValueError, match="differs"):
        with Mp4Writer(path, fps=10) as writer:
            writer.write(colour_frame(0))
            writer.write(colour_frame(1, 32, 32))
    assert path.read_bytes() == b"previous"
    with pytest.raises(ValueError, match="no frames"):
        Mp4Writer(path, fps=10).close()
    assert [p.name for p in tmp_path.iterdir()] == ["out.mp4"]
