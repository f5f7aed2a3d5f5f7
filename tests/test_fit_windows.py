"""Windows over long sequences: coverage, blending, seams."""

from __future__ import annotations

import pytest
import torch

from handmotion.fit.windows import make_layout, split_windows, stitch_rotmats, stitch_values
from handmotion.geometry.rotations import axis_angle_to_rotmat, geodesic_distance


@pytest.mark.parametrize("num_frames", [1, 50, 128, 129, 300, 1000])
def test_layout_covers_every_frame(num_frames):
    layout = make_layout(num_frames, 128, 16)
    covered = torch.zeros(num_frames)
    covered.index_add_(0, layout.index.reshape(-1), layout.weights.reshape(-1).float())
    torch.testing.assert_close(covered, torch.ones(num_frames))  # weights sum to one per frame
    if num_frames > 128:
        assert int(layout.starts[-1]) + 128 == num_frames
        assert (layout.starts[1:] - layout.starts[:-1] <= 112).all()


def test_split_then_stitch_is_identity():
    layout = make_layout(300, 128, 16)
    x = torch.randn(300, 5, dtype=torch.float64)
    torch.testing.assert_close(stitch_values(split_windows(x, layout), layout), x)


def test_stitched_rotations_have_no_seam():
    """Two windows that disagree by a constant offset are cross-faded: the largest
    frame-to-frame step is a fraction of the disagreement, not a jump."""
    layout = make_layout(240, 128, 16)
    B = layout.num_windows
    aa = torch.zeros(B, 128, 3, dtype=torch.float64)
    aa[..., 2] = torch.arange(B, dtype=torch.float64)[:, None] * 0.2  # each window rotated 0.2 rad more
    R = stitch_rotmats(axis_angle_to_rotmat(aa), layout)
    steps = geodesic_distance(R[1:], R[:-1])
    shared = int(layout.starts[0]) + 128 - int(layout.starts[1])
    assert float(steps.max()) <= 0.2 / shared * 1.05 + 1e-9
