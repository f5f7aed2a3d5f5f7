"""Overlays: one frame with several hand meshes, and whole videos with tracks that cover
part of the video, optionally beside a raw keypoint panel."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from handmotion.constants import TRACK_PALETTE_RGB, track_color
from handmotion.geometry.camera import default_intrinsics, project_points
from handmotion.hand import load_hand_model
from handmotion.motion.motion import HandMotion
from handmotion.observe.observations import Observations
from handmotion.observe.video import iter_frames, probe_video
from handmotion.render.overlay import (
    OverlayTrack,
    motion_frame_indices,
    render_overlay,
    write_overlay_video,
)

W, H, N = 160, 120, 10
K = default_intrinsics(W, H)
PALM_TO_CAMERA = torch.tensor([1.2092, 1.2092, 1.2092])  # fingers up, palm facing the camera


@pytest.fixture(scope="module")
def model():
    return load_hand_model("openhand")


def still_motion(x: float, frames: int, **meta) -> HandMotion:
    return HandMotion(global_orient=PALM_TO_CAMERA.expand(frames, 3), transl=torch.tensor([x, 0.06, 0.45]).expand(frames, 3),
                      hand_pose=torch.zeros(frames, 15, 3), betas=torch.zeros(10), fps=10.0, meta=meta)


def background(i: int) -> np.ndarray:
    img = np.full((H, W, 3), 40, np.uint8)
    img[..., 2] = 20 * i
    return img


def hand_pixels(motion: HandMotion, model) -> tuple[np.ndarray, np.ndarray]:
    px = project_points(motion.vertices(model)[0].double(), K).numpy()
    return np.clip(np.round(px[:, 1]).astype(int), 0, H - 1), np.clip(np.round(px[:, 0]).astype(int), 0, W - 1)


def test_palette_is_distinct_and_cycles():
    assert len(set(TRACK_PALETTE_RGB)) == len(TRACK_PALETTE_RGB) >= 6
    assert track_color(0) == TRACK_PALETTE_RGB[0] and track_color(len(TRACK_PALETTE_RGB)) == TRACK_PALETTE_RGB[0]


def test_render_overlay_draws_each_mesh_in_its_colour(model):
    frame = background(0)
    original = frame.copy()
    left, right = still_motion(-0.05, 1), still_motion(0.06, 1)
    meshes = [(m.vertices(model)[0], model.faces, c) for m, c in ((left, (230, 159, 0)), (right, (86, 180, 233)))]
    out = render_overlay(frame, meshes, K)
    np.testing.assert_array_equal(frame, original)
    assert out.shape == frame.shape and out.dtype == np.uint8
    for motion, colour in ((left, (230, 159, 0)), (right, (86, 180, 233))):
        rows, cols = hand_pixels(motion, model)
        drawn = out[rows, cols].astype(float)
        # semi-transparent: between the background and the (shaded) mesh colour, tinted towards the colour
        tint = drawn.mean(0) - original[rows, cols].mean(0)
        assert np.corrcoef(tint, np.asarray(colour) - 40)[0, 1] > 0.8
    assert (out[:5, :5] == original[:5, :5]).all()
    # a hand seen from behind the camera draws nothing
    behind = [(v * torch.tensor([1.0, 1.0, -1.0]), f, c) for v, f, c in meshes]
    np.testing.assert_array_equal(render_overlay(frame, behind, K), frame)


def test_motion_frame_indices_from_meta():
    np.testing.assert_array_equal(motion_frame_indices(still_motion(0, 3)), [0, 1, 2])
    np.testing.assert_array_equal(motion_frame_indices(still_motion(0, 3, frame_offset=4)), [4, 5, 6])
    np.testing.assert_array_equal(motion_frame_indices(still_motion(0, 2, first_frame=7)), [7, 8])


def test_overlay_video_keeps_frame_count_and_rate_and_tracks_their_frames(tmp_path, model):
    frames = [background(i) for i in range(N)]
    full = still_motion(-0.05, N)
    partial = still_motion(0.06, 4)  # shown on video frames 3..6 only
    out = tmp_path / "overlay.mp4"
    written = write_overlay_video(iter(frames), [(full, model), OverlayTrack(partial, model, None, np.arange(3, 7))], K,
                                  out, fps=10.0, progress=False)
    assert written == N
    info = probe_video(out)
    assert info.n_frames == N and abs(info.fps - 10.0) < 1e-6 and (info.width, info.height) == (W, H)
    rows_full, cols_full = hand_pixels(full, model)
    rows_part, cols_part = hand_pixels(partial, model)
    for f in iter_frames(out):
        diff_full = np.abs(f.image_rgb[rows_full, cols_full].astype(float) - frames[f.index][rows_full, cols_full]).mean()
        diff_part = np.abs(f.image_rgb[rows_part, cols_part].astype(float) - frames[f.index][rows_part, cols_part]).mean()
        assert diff_full > 30
        assert (diff_part > 30) == (3 <= f.index <= 6), (f.index, diff_part)


def test_side_by_side_panel_shows_raw_keypoints(tmp_path, model):
    motion = still_motion(0.0, N)
    kp = project_points(motion.joints(model).double(), K).numpy()
    present = np.arange(N) % 2 == 0
    obs = Observations(keypoints2d_px=np.where(present[:, None, None], kp, 0.0), confidence=present[:, None] * np.ones((N, 21)),
                       present=present, image_size=(W, H), K=K.numpy(), fps=10.0, timestamps=np.arange(N) / 10.0,
                       side="right", meta={"first_frame": 0})
    out = tmp_path / "sbs.mp4"
    write_overlay_video(iter(frames := [background(i) for i in range(N)]), [(motion, model)], K, out, side_by_side=True,
                        observations=[obs], fps=10.0, progress=False)
    wrist = np.round(kp[0, 0]).astype(int)
    for f in iter_frames(out):
        assert f.image_rgb.shape == (H, 2 * W, 3)
        panel = f.image_rgb[:, :W].astype(float)
        near_wrist = panel[wrist[1] - 1 : wrist[1] + 2, wrist[0] - 1 : wrist[0] + 2].reshape(-1, 3).mean(0)
        changed = np.abs(near_wrist - frames[f.index][wrist[1], wrist[0]]).max()
        assert (changed > 40) == present[f.index], (f.index, changed)
        overlay = f.image_rgb[:, W:].astype(float)
        assert np.abs(overlay - frames[f.index]).max() > 40


def test_overlay_video_input_errors(tmp_path, model):
    with pytest.raises(ValueError, match="fps is required"):
        write_overlay_video(iter([background(0)]), [], K, tmp_path / "a.mp4", progress=False)
    with pytest.raises(ValueError, match="frame_indices"):
        write_overlay_video(iter([background(0)]), [OverlayTrack(still_motion(0, 3), model, None, np.arange(2))], K,
                            tmp_path / "b.mp4", fps=10.0, progress=False)
    with pytest.raises(ValueError, match="left hand"):
        left = still_motion(0, 2).replace(side="left")
        write_overlay_video(iter([background(0)]), [(left, model)], K, tmp_path / "c.mp4", fps=10.0, progress=False)
    assert not (tmp_path / "c.mp4").exists()


def test_half_resolution_rendering_matches_full_resolution(model):
    from handmotion.render.raster import scale_intrinsics

    # the scaled camera sees a point where the resampled image has it: u' = (u + 0.5) s - 0.5
    point = torch.tensor([[0.03, -0.02, 0.5]], dtype=torch.float64)
    u = project_points(point, K).numpy()[0]
    u_half = project_points(point, torch.from_numpy(scale_intrinsics(K, 0.5, 0.25))).numpy()[0]
    np.testing.assert_allclose(u_half, (u + 0.5) * [0.5, 0.25] - 0.5)
    w, h = 640, 480
    K_big = default_intrinsics(w, h)
    frame = np.full((h, w, 3), 60, np.uint8)
    meshes = [(still_motion(0.0, 1).vertices(model)[0] * torch.tensor([1.0, 1.0, 0.6]), model.faces, (230, 159, 0))]
    full = render_overlay(frame, meshes, K_big).astype(float)
    half = render_overlay(frame, meshes, K_big, render_scale=0.5).astype(float)
    covered_full, covered_half = (full != 60).any(-1), (half != 60).any(-1)
    assert covered_full.mean() > 0.05  # the hand fills a good part of the frame
    iou = (covered_full & covered_half).sum() / (covered_full | covered_half).sum()
    assert iou > 0.9 and np.abs(full - half).mean() < 2.0
    with pytest.raises(ValueError, match="render_scale"):
        render_overlay(frame, meshes, K_big, render_scale=0.0)
