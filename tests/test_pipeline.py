"""End to end: `handmotion fit` on a short generated video (and the shared real video)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import bvhio
import numpy as np
import pygltflib
import pytest
import torch

from conftest import PIPELINE_FRAMES as FRAMES  # the `video` and `results` fixtures live in conftest.py
from handmotion.hand import load_hand_model
from handmotion.motion import HandMotion
from handmotion.observe.observations import Observations
from handmotion.observe.video import probe_video
from handmotion.pipeline import run


def test_results_folder_has_every_output(results, video):
    out, result = results
    names = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    assert {"summary.json", "overlay.mp4", "hand.glb", "plots/confidence.png", "plots/jitter.png"} <= names
    track = result.summary["tracks"][0]
    tid = track["track"]
    assert {f"tracks/{tid}/motion.npz", f"tracks/{tid}/observations.npz", f"tracks/{tid}/motion.bvh",
            f"plots/loss_track{tid}.png"} <= names
    bvh = bvhio.readAsBvh(str(out / "tracks" / str(tid) / "motion.bvh"))
    assert bvh.FrameCount == track["frames"] and bvh.Root.Name == "wrist"
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no temporary left behind


def test_summary_records_input_settings_and_tracks(results):
    out, _ = results
    summary = json.loads((out / "summary.json").read_text())
    assert summary["input"]["frames"] == FRAMES and summary["input"]["width"] == 640
    assert summary["settings"]["fast"] is True and summary["seed"] == 0
    assert summary["intrinsics"]["K"][0][0] > 0 and "source" in summary["intrinsics"]
    t = summary["tracks"][0]
    assert t["side"] == "right" and 0 < t["detected_fraction"] <= 1
    # frames with evidence whose returned pose is SLERP (FitConfig.gap_anchor_fraction): some, not all
    assert 0 <= t["weak_frames_interpolated"] < t["detected_fraction"] * t["frames"]
    assert set(t["stages"]) == {"stage1", "stage2"}
    assert all(np.isfinite(v) for v in t["stages"]["stage2"]["final_loss_terms"].values())


def test_console_summary_names_the_weak_frames(results):
    """The one-screen summary says how many detected frames got the interpolated pose, and
    says nothing of it when there are none."""
    import copy

    from handmotion.pipeline import format_summary

    out, result = results
    summary = copy.deepcopy(result.summary)
    summary["tracks"][0]["weak_frames_interpolated"] = 3
    assert "(3 of them weak, their pose interpolated)" in format_summary(summary, out)
    summary["tracks"][0]["weak_frames_interpolated"] = 0
    assert "weak" not in format_summary(summary, out)


def test_motion_file_loads_and_matches_its_joints(results):
    out, result = results
    tid = result.summary["tracks"][0]["track"]
    motion = HandMotion.load(out / "tracks" / str(tid) / "motion.npz")
    with np.load(out / "tracks" / str(tid) / "motion.npz") as data:
        joints = data["joints_cam"]
        vertices = data["vertices_cam"]
    model = load_hand_model("openhand")
    np.testing.assert_allclose(motion.to(torch.float32).joints(model).numpy(), joints, atol=1e-5)
    assert vertices.shape == (len(motion), model.num_vertices, 3)
    assert joints[:, :, 2].min() > 0.1  # in front of the camera
    Observations.load(out / "tracks" / str(tid) / "observations.npz")


def test_overlay_has_input_frame_count_and_rate(results, video):
    out, _ = results
    info = probe_video(out / "overlay.mp4")
    src = probe_video(video[0])
    assert info.n_frames == src.n_frames and abs(info.fps - src.fps) < 1e-6
    assert info.width == 2 * src.width  # side by side


def test_glb_parses_with_one_animation_per_track(results):
    out, result = results
    gltf = pygltflib.GLTF2().load(str(out / "hand.glb"))
    assert len(gltf.skins) == len(result.summary["tracks"]) and len(gltf.animations) >= 1


def test_existing_output_is_refused_without_overwrite(results, video):
    out, _ = results
    with pytest.raises(FileExistsError, match="overwrite"):
        run(video[0], out, progress=False, tta=False, fast=True)


def test_cli_reports_bad_input_with_exit_code_2(tmp_path):
    cli = [sys.executable, "-m", "handmotion.cli"]
    missing = subprocess.run(cli + ["fit", str(tmp_path / "nope.mp4"), "-o", str(tmp_path / "o")], capture_output=True, text=True)
    assert missing.returncode == 2 and "not found" in missing.stderr
    junk = tmp_path / "junk.mp4"
    junk.write_text("this is not a video")
    bad = subprocess.run(cli + ["fit", str(junk), "-o", str(tmp_path / "o2")], capture_output=True, text=True)
    assert bad.returncode == 2 and "readable video" in bad.stderr
    assert not (tmp_path / "o2").exists()
    mano = subprocess.run(cli + ["fit", str(junk), "-o", str(tmp_path / "o3"), "--hand-model", str(tmp_path / "MANO_RIGHT.pkl")],
                          capture_output=True, text=True)
    assert mano.returncode == 2 and "mano.is.tue.mpg.de" in mano.stderr


def test_shared_real_video(shared_data, tmp_path):
    video = shared_data / "videos" / "human_hand_video.mp4"
    if not video.exists():
        pytest.skip(f"{video} not found")
    # the first 2 s keep the test short; the full video is measured in docs/pipeline.md
    frames = tmp_path / "frames"
    frames.mkdir()
    import cv2

    from handmotion.observe.video import iter_frames

    for frame in iter_frames(video):
        if frame.index >= 60:
            break
        cv2.imwrite(str(frames / f"{frame.index:04d}.png"), frame.image_rgb[..., ::-1])
    result = run(frames, tmp_path / "out", progress=False, fps=30.0, tta=False, fast=True, model_complexity=0)
    tracks = result.summary["tracks"]
    assert len(tracks) == 1 and tracks[0]["side"] == "right" and tracks[0]["detected_fraction"] > 0.9
    assert (tmp_path / "out" / "overlay.mp4").exists()


def _truncated_copy(video: Path, path: Path, keep: float) -> Path:
    """The video re-encoded with its index first (faststart), then cut to ``keep`` of its bytes:
    the container still announces every frame, decoding stops at the cut."""
    import av

    from handmotion.observe.video import iter_frames

    with av.open(str(path), mode="w", options={"movflags": "faststart"}) as out:
        stream = None
        for frame in iter_frames(video):
            if stream is None:
                stream = out.add_stream("libx264", rate=30)
                stream.height, stream.width = frame.image_rgb.shape[:2]
                stream.pix_fmt = "yuv420p"
            for packet in stream.encode(av.VideoFrame.from_ndarray(frame.image_rgb, format="rgb24")):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    return path


def test_truncated_video_warns_and_records_frames_read(video, tmp_path, caplog):
    truncated = _truncated_copy(video[0], tmp_path / "cut.mp4", keep=0.7)
    assert probe_video(truncated).n_frames == FRAMES
    with caplog.at_level("WARNING"):
        result = run(truncated, tmp_path / "out", progress=False, intrinsics=video[1], tta=False, fast=True)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["input"]["frames"] == FRAMES and 8 <= summary["input"]["frames_read"] < FRAMES
    assert summary == json.loads(json.dumps(result.summary))
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert any(f"read {summary['input']['frames_read']} of the {FRAMES} frames" in w for w in warnings), warnings
