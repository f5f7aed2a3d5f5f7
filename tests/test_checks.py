"""The shape-check helper (handmotion.geometry.checks.check_shape)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from handmotion.geometry import check_shape


@pytest.mark.parametrize(
    ("shape", "expected"),
    [
        ((15, 3), ("...", 15, 3)),
        ((4, 7, 15, 3), ("...", 15, 3)),
        ((15, 3), (15, 3)),
        ((8, 15, 3), ("T", 15, 3)),
        ((8, 15, 3), (None, None, 3)),
        ((8, 8), ("T", "T")),
        ((2, 5, 21, 21), ("...", "T", "J", "J")),
        ((3,), ("...",)),
        ((), ()),
        ((), ("...",)),
    ],
)
def test_matching_shapes_pass(shape, expected):
    check_shape(torch.zeros(shape), expected, "x")


@pytest.mark.parametrize(
    ("shape", "expected", "message"),
    [
        ((15, 4), ("...", 15, 3), r"hand_pose: expected shape \(\.\.\., 15, 3\), got \(15, 4\)"),
        ((3,), ("...", 15, 3), r"hand_pose: expected shape \(\.\.\., 15, 3\), got \(3,\)"),
        ((2, 15, 3), (15, 3), r"hand_pose: expected shape \(15, 3\), got \(2, 15, 3\)"),
        ((8, 9), ("T", "T"), r"hand_pose: expected shape \(T, T\), got \(8, 9\)"),
        ((8, 15, 2), ("T", None, 3), r"hand_pose: expected shape \(T, None, 3\), got \(8, 15, 2\)"),
    ],
)
def test_mismatch_message_names_argument_expected_and_actual(shape, expected, message):
    with pytest.raises(ValueError, match=message):
        check_shape(torch.zeros(shape), expected, "hand_pose")


def test_numpy_arrays_are_checked_too():
    check_shape(np.zeros((10, 21, 3)), ("T", 21, 3), "joints")
    with pytest.raises(ValueError, match=r"joints: expected shape \(T, 21, 3\), got \(10, 20, 3\)"):
        check_shape(np.zeros((10, 20, 3)), ("T", 21, 3), "joints")


def test_torch_size_as_expected_shape():
    a = torch.zeros(2, 5, 3)
    check_shape(torch.ones(2, 5, 3), a.shape, "target")
    with pytest.raises(ValueError, match=r"target: expected shape \(2, 5, 3\), got \(2, 4, 3\)"):
        check_shape(torch.ones(2, 4, 3), a.shape, "target")
