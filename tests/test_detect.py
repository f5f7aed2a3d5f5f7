"""Detection front end: TTA statistics with a fake detector, MediaPipe result parsing,
intrinsics, and detect() end to end (MediaPipe on the shared real video when present)."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import av
import numpy as np
import pytest

from conftest import require
from handmotion.geometry.camera import default_intrinsics
from handmotion.observe.detect import detect, resolve_intrinsics
from handmotion.observe.detection import HandDetection
from handmotion.observe.mediapipe_detector import detections_from_result, side_from_label
from handmotion.observe.observations import Observations
from handmotion.observe.tta import (
    apply_affine,
    confidence_from_sigma,
    keypoint_sigma_px,
    sample_view_transforms,
    tta_keypoint_sigma,
)

W, H = 240, 200


def coordinate_image() -> np.ndarray:
    """R = x, G = y, B = 255: after any warp, a pixel's (R, G) says where it came from."""
    y, x = np.mgrid[0:H, 0:W]
    return np.stack([x, y, np.full_like(x, 255)], axis=-1).astype(np.uint8)


class FakeDetector:
    """Finds the warp a view was made with from the coordinate image, and reports the true
    keypoints of each hand moved by +offset (even successful calls) or -offset (odd ones),
    in the frame's coordinates, so their spread over views is exactly ``offset`` per axis."""

    def __init__(self, hands: list[np.ndarray], offsets: list[np.ndarray], miss_calls=(), stray: bool = False):
        self.hands, self.offsets, self.miss_calls, self.stray = hands, offsets, set(miss_calls), stray
        self.calls = self.found = 0

    def __call__(self, image: np.ndarray) -> list[HandDetection]:
        call, self.calls = self.calls, self.calls + 1
        if call in self.miss_calls:
            return []
        v, u = np.nonzero(image[..., 2] == 255)
        view_to_frame, *_ = np.linalg.lstsq(np.stack([u, v, np.ones_like(u)], 1).astype(float),
                                            image[v, u, :2].astype(float), rcond=None)  # (3, 2)
        A = np.vstack([view_to_frame.T, [0.0, 0.0, 1.0]])
        frame_to_view = np.linalg.inv(A)[:2]
        sign = 1.0 if self.found % 2 == 0 else -1.0
        self.found += 1
        dets = [HandDetection(apply_affine(kp + sign * off[:, None], frame_to_view), "right", 0.9)
                for kp, off in zip(self.hands, self.offsets)]
        if self.stray:
            dets.append(HandDetection(apply_affine(self.hands[0] + 500.0, frame_to_view), "left", 0.9))
        return dets[::-1]


def hand_keypoints(center, seed: int) -> np.ndarray:
    return np.asarray(center, dtype=float) + np.random.default_rng(seed).uniform(-30, 30, (21, 2))


def test_tta_recovers_known_spread() -> None:
    kp = hand_keypoints((120, 100), 0)
    d = np.linspace(0.0, 5.0, 21)  # per-joint spread, px
    fake = FakeDetector([kp], [d], miss_calls=(0, 5, 8))
    (sigma, n_found), = tta_keypoint_sigma(coordinate_image(), [HandDetection(kp, "right", 0.9)], fake,
                                           np.random.default_rng(0), n_views=11)
    assert fake.calls == 11 and n_found == 8  # views without the hand are skipped
    np.testing.assert_allclose(sigma, d, atol=0.02)
    np.testing.assert_allclose(confidence_from_sigma(sigma, 4.0), np.clip(1 - d / 4.0, 0, 1), atol=0.01)


def test_tta_matches_hands_and_ignores_strays() -> None:
    kp_a, kp_b = hand_keypoints((70, 100), 1), hand_keypoints((170, 100), 2)
    fake = FakeDetector([kp_a, kp_b], [np.full(21, 2.0), np.zeros(21)], stray=True)
    dets = [HandDetection(kp_a, "right", 0.9), HandDetection(kp_b, "left", 0.9)]
    (sig_a, n_a), (sig_b, n_b) = tta_keypoint_sigma(coordinate_image(), dets, fake, np.random.default_rng(1), n_views=6)
    assert n_a == n_b == 6
    np.testing.assert_allclose(sig_a, 2.0, atol=0.02)
    np.testing.assert_allclose(sig_b, 0.0, atol=0.02)


def test_tta_fallback_and_reproducible_views() -> None:
    kp = hand_keypoints((120, 100), 3)
    fake = FakeDetector([kp], [np.ones(21)], miss_calls=range(1, 11))
    assert tta_keypoint_sigma(coordinate_image(), [HandDetection(kp, "right", 0.9)], fake,
                              np.random.default_rng(0)) == [(None, 1)]
    views = sample_view_transforms(500, np.array([50.0, 60.0]), np.random.default_rng(4))
    again = sample_view_transforms(500, np.array([50.0, 60.0]), np.random.default_rng(4))
    np.testing.assert_array_equal(views, again)
    linear = views[:, :, :2]
    scale = np.sqrt(np.linalg.det(linear))
    angle = np.degrees(np.abs(np.arctan2(linear[:, 0, 1], linear[:, 0, 0])))
    assert scale.min() >= 0.9 - 1e-9 and scale.max() < 1.1
    assert angle.min() >= 15 - 1e-9 and angle.max() < 45
    assert 0.3 < (linear[:, 0, 1] > 0).mean() < 0.7  # both directions
    np.testing.assert_allclose(apply_affine(np.array([[50.0, 60.0]]), views[0]), [[50.0, 60.0]])  # about the centre


def test_sigma_and_confidence_formulas() -> None:
    views = np.array([[[0.0, 0.0]], [[2.0, 4.0]]])  # (V=2, 1, 2): std 1 in x, 2 in y
    np.testing.assert_allclose(keypoint_sigma_px(views), [np.sqrt((1 + 4) / 2)])
    np.testing.assert_allclose(confidence_from_sigma(np.array([0.0, 1.0, 4.0, 9.0]), 4.0), [1.0, 0.75, 0.0, 0.0])
    with pytest.raises(ValueError, match="at least 2 views"):
        keypoint_sigma_px(views[:1])
    with pytest.raises(ValueError, match="gamma_px"):
        confidence_from_sigma(np.zeros(3), 0.0)


def fake_result(label: str, score: float, with_world: bool = True):
    points = [SimpleNamespace(x=0.01 * i, y=0.5, z=0.0) for i in range(21)]
    world = [SimpleNamespace(x=0.001 * i, y=0.0, z=0.002) for i in range(21)]
    classes = SimpleNamespace(classification=[SimpleNamespace(label=label, score=score)])
    return SimpleNamespace(multi_hand_landmarks=[SimpleNamespace(landmark=points)],
                           multi_hand_world_landmarks=[SimpleNamespace(landmark=world)] if with_world else None,
                           multi_handedness=[classes])


def test_mediapipe_labels_and_result_parsing() -> None:
    assert side_from_label("Left") == "right" and side_from_label("Right") == "left"  # MediaPipe assumes selfie input
    with pytest.raises(ValueError, match="handedness label"):
        side_from_label("Both")
    (det,) = detections_from_result(fake_result("Left", 0.93), width=200, height=100)
    assert det.side == "right" and det.side_score == pytest.approx(0.93)
    np.testing.assert_allclose(det.keypoints2d_px[:, 0], 2.0 * np.arange(21))  # x * width
    np.testing.assert_allclose(det.keypoints2d_px[:, 1], 50.0)
    np.testing.assert_allclose(det.landmarks3d_m[5], [0.005, 0.0, 0.002])
    assert detections_from_result(fake_result("Right", 0.8, with_world=False), 200, 100)[0].landmarks3d_m is None
    empty = SimpleNamespace(multi_hand_landmarks=None, multi_hand_world_landmarks=None, multi_handedness=None)
    assert detections_from_result(empty, 200, 100) == []


def test_resolve_intrinsics(tmp_path: Path) -> None:
    K, source = resolve_intrinsics(None, 640, 480)
    np.testing.assert_allclose(K, default_intrinsics(640, 480).numpy())
    assert "default" in source and "60" in source
    K, _ = resolve_intrinsics({"fx": 500, "fy": 510, "cx": 320, "cy": 240}, 640, 480)
    np.testing.assert_allclose(K, [[500, 0, 320], [0, 510, 240], [0, 0, 1]])
    path = tmp_path / "cam.json"
    path.write_text(json.dumps({"K": K.tolist()}))
    K2, source = resolve_intrinsics(path, 640, 480)
    np.testing.assert_allclose(K2, K)
    assert str(path) in source
    np.testing.assert_allclose(resolve_intrinsics(K.tolist(), 640, 480)[0], K)
    with pytest.raises(FileNotFoundError, match="nope.json"):
        resolve_intrinsics(tmp_path / "nope.json", 640, 480)
    with pytest.raises(ValueError, match="lacks"):
        resolve_intrinsics({"fx": 500}, 640, 480)
    with pytest.raises(ValueError, match="pinhole"):
        resolve_intrinsics(-np.eye(3), 640, 480)


def write_plain_video(path: Path, n: int = 8) -> None:
    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264", rate=30)
        stream.width, stream.height, stream.pix_fmt = 96, 64, "yuv420p"
        for i in range(n):
            img = np.full((64, 96, 3), 30 * i % 255, np.uint8)
            for packet in stream.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)


def test_detect_no_hands_writes_nothing(tmp_path: Path) -> None:
    require("mediapipe")
    video = tmp_path / "empty_scene.mp4"
    write_plain_video(video)
    out = tmp_path / "out"
    with pytest.raises(ValueError, match="no hands detected in .*empty_scene.mp4"):
        detect(video, out_dir=out, tta=False, model_complexity=0, progress=False)
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty_scene.mp4"]


def test_detect_refuses_non_empty_out_dir(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="not empty"):
        detect(tmp_path / "whatever.mp4", out_dir=out)
    with pytest.raises(FileNotFoundError, match="whatever.mp4"):
        detect(tmp_path / "whatever.mp4", out_dir=out, overwrite=True)
    assert (out / "keep.txt").read_text() == "mine"


def test_detect_real_video_one_right_hand(shared_data: Path, tmp_path: Path) -> None:
    require("mediapipe")
    video = shared_data / "videos" / "human_hand_video.mp4"
    if not video.is_file():
        pytest.skip(f"{video} not found")
    out = tmp_path / "detect"
    tracks = detect(video, out_dir=out, max_frames=30, tta_views=3, model_complexity=0, progress=False)
    assert len(tracks) == 1
    (obs,) = tracks
    assert obs.side == "right" and obs.num_frames == 30 and obs.detected_fraction > 0.9
    assert obs.image_size == (1280, 720) and obs.fps == pytest.approx(30.0)
    np.testing.assert_allclose(obs.timestamps, np.arange(30) / 30.0, atol=1e-6)
    present = obs.present
    assert 0.3 < obs.confidence[present].mean() <= 1.0 and (obs.confidence[~present] == 0).all()
    assert obs.landmarks3d is not None and np.abs(obs.landmarks3d[present]).max() < 0.3  # metres, hand-centred
    kp = obs.keypoints2d_px[present]
    assert (kp[..., 0] > 0).all() and (kp[..., 0] < 1280).all() and (kp[..., 1] > 0).all() and (kp[..., 1] < 720).all()
    assert obs.meta["side_decision"]["label_vote"] > 0.5 and obs.meta["side_decision"]["geometry_vote"] > 0.5
    assert sorted(p.name for p in out.iterdir()) == ["detect_summary.json", "keypoints.mp4", "track_0.npz"]
    back = Observations.load(out / "track_0.npz")
    np.testing.assert_array_equal(back.keypoints2d_px, obs.keypoints2d_px)
    summary = json.loads((out / "detect_summary.json").read_text())
    assert summary["tracks"][0]["side"] == "right" and summary["n_frames"] == 30
    assert summary["settings"]["tta_views"] == 3
    with av.open(str(out / "keypoints.mp4")) as container:
        assert container.streams.video[0].frames == 30
    # the same clip declared mirrored is flipped back: it then shows a left hand, by labels and by geometry
    (flipped,) = detect(video, max_frames=10, tta=False, model_complexity=0, progress=False, mirrored_input=True)
    assert flipped.side == "left" and flipped.meta["side_decision"]["geometry_vote"] < -0.5
    assert flipped.meta["side_decision"]["label_vote"] < -0.5
    np.testing.assert_allclose(flipped.keypoints2d_px[0, :, 0], 1280 - obs.keypoints2d_px[0, :, 0], atol=15)


def test_detect_in_two_processes_matches_one(shared_data: Path) -> None:
    require("mediapipe")
    video = shared_data / "videos" / "human_hand_video.mp4"
    if not video.is_file():
        pytest.skip(f"{video} not found")
    options = dict(max_frames=8, tta_views=2, model_complexity=0, progress=False)
    (one,) = detect(video, workers=1, **options)
    (two,) = detect(video, workers=2, **options)
    assert two.meta["detector"]["workers"] == 2 and one.meta["detector"]["workers"] == 1
    np.testing.assert_array_equal(one.timestamps, two.timestamps)
    assert one.present.all() and two.present.all()
    # the chunks differ only where the second one starts with a palm-detector search
    np.testing.assert_array_equal(one.keypoints2d_px[:4], two.keypoints2d_px[:4])
    np.testing.assert_array_equal(one.confidence[:4], two.confidence[:4])
    assert np.linalg.norm(one.keypoints2d_px[4:] - two.keypoints2d_px[4:], axis=-1).mean() < 3.0
    with pytest.raises(ValueError, match="workers"):
        detect(video, workers=0, **options)
