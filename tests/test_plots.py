"""Diagnostic plots: PNGs are written (atomically) with the expected content size, and the
keypoint acceleration they show is computed exactly."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from handmotion.render.plots import (
    TrackKeypoints,
    keypoint_acceleration_px,
    plot_confidence,
    plot_jitter,
    plot_loss_curves,
)

T = 40


def tracks(seed: int = 0) -> list[TrackKeypoints]:
    rng = np.random.default_rng(seed)
    out = []
    for k, (first, n) in enumerate(((0, T), (10, T - 15))):
        present = rng.uniform(size=n) > 0.2
        conf = rng.uniform(0.3, 1.0, (n, 21)) * present[:, None]
        t = np.arange(n)[:, None, None]
        smooth = 100 + 2 * t + 0.1 * t**2 + np.zeros((n, 21, 2))
        raw = smooth + rng.normal(0, 3, smooth.shape)
        out.append(TrackKeypoints(f"track {k}", conf, present, first, raw, smooth))
    return out


def read_png(path) -> np.ndarray:
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    image = cv2.imread(str(path))
    assert image is not None and image.std() > 10  # not blank
    return image


def test_keypoint_acceleration_is_the_second_difference():
    t = np.arange(8, dtype=float)
    x = np.stack([0.5 * 3.0 * t**2, 4.0 * t], -1)[:, None, :].repeat(21, 1)  # acceleration 3 px/frame^2 in u
    valid = np.ones(8, dtype=bool)
    valid[5] = False
    acc = keypoint_acceleration_px(x, valid)
    assert np.isnan(acc[[0, 4, 5, 6, 7]]).all()
    np.testing.assert_allclose(acc[[1, 2, 3]], 3.0)
    with pytest.raises(ValueError, match="valid"):
        keypoint_acceleration_px(x, valid[:3])


def test_confidence_and_jitter_plots(tmp_path):
    plot_confidence(tmp_path / "confidence.png", tracks())
    plot_jitter(tmp_path / "jitter.png", tracks())
    conf, jit = read_png(tmp_path / "confidence.png"), read_png(tmp_path / "jitter.png")
    assert conf.shape[1] == jit.shape[1] == 1000 and conf.shape[0] > jit.shape[0]  # two panels per track vs one
    one = tmp_path / "one.png"
    plot_confidence(one, tracks()[:1])
    assert read_png(one).shape[0] < conf.shape[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["confidence.png", "jitter.png", "one.png"]  # no temp files


def test_loss_curves(tmp_path):
    history = {
        "stage1": [{"total": 10.0 * 0.9**i, "keypoints": 9.0 * 0.9**i, "shape": 0.0} for i in range(30)],
        "stage2": [{"total": 1.0 / (i + 1), "prior": 0.3} for i in range(20)],
        "empty": [],
    }
    plot_loss_curves(tmp_path / "loss.png", history)
    image = read_png(tmp_path / "loss.png")
    assert image.shape[1] == 1000  # two non-empty stages, 5 inches each at 100 dpi
    with pytest.raises(ValueError, match="empty"):
        plot_loss_curves(tmp_path / "none.png", {"a": []})


def test_plot_input_errors(tmp_path):
    with pytest.raises(ValueError, match="at least one"):
        plot_confidence(tmp_path / "x.png", [])
    with pytest.raises(ValueError, match="confidence"):
        TrackKeypoints("bad", np.zeros((5, 20)), np.zeros(5, bool))
    no_fit = TrackKeypoints("raw only", np.zeros((5, 21)), np.zeros(5, bool), keypoints2d_px=np.zeros((5, 21, 2)))
    with pytest.raises(ValueError, match="raw only"):
        plot_jitter(tmp_path / "x.png", [no_fit])
    with pytest.raises(FileNotFoundError):
        plot_confidence(tmp_path / "missing" / "x.png", tracks())
    assert not list(tmp_path.iterdir())
