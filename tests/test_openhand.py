"""The built-in openhand model: the generator, the shipped asset, its geometry and shape space."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from handmotion.hand import load_hand_model
from handmotion.hand.joints import FINGERS, MANO_JOINT_NAMES, MANO_PARENTS, OPENPOSE_JOINT_NAMES
from handmotion.hand.openhand import (
    HAND_BREADTH_MM,
    HAND_LENGTH_MM,
    SHAPE_FACTORS,
    SIZE_SD,
    default_asset_path,
    generate_openhand,
    hand_geometry,
    to_arrays,
)
from handmotion.hand.openhand_surface import edge_face_counts, face_normals

KEYS = {
    "v_template", "shapedirs", "posedirs", "J_regressor", "weights", "kintree_table", "f",
    "hands_components", "hands_mean", "fingertip_vertex_ids",
    "generator_version", "description", "shape_factors", "sources",
}
DISTAL = {finger: MANO_JOINT_NAMES.index(f"{finger}3") for finger in FINGERS}


@pytest.fixture(scope="module")
def generated():
    return generate_openhand()


@pytest.fixture(scope="module")
def shipped() -> dict[str, np.ndarray]:
    with np.load(default_asset_path(), allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def test_shipped_asset_is_what_the_generator_makes(generated, shipped) -> None:
    assert default_asset_path().stat().st_size < 2 * 2**20
    regenerated = to_arrays(generated)
    assert set(shipped) == set(regenerated) == KEYS
    for key, value in regenerated.items():
        assert shipped[key].dtype == value.dtype and shipped[key].shape == value.shape, key
        if value.dtype.kind == "f":
            np.testing.assert_allclose(shipped[key], value, atol=1e-6, rtol=0, err_msg=key)
        else:
            np.testing.assert_array_equal(shipped[key], value, err_msg=key)
    assert shipped["v_template"].dtype == np.float32 and shipped["f"].dtype == np.int64
    assert 1000 <= len(shipped["v_template"]) <= 3000


def test_layout_is_manos(shipped) -> None:
    num_verts = len(shipped["v_template"])
    assert shipped["shapedirs"].shape == (num_verts, 3, 10)
    assert shipped["posedirs"].shape == (num_verts, 3, 135) and not shipped["posedirs"].any()
    assert shipped["J_regressor"].shape == (16, num_verts)
    assert shipped["weights"].shape == (num_verts, 16)
    np.testing.assert_array_equal(shipped["kintree_table"][0, 1:], MANO_PARENTS[1:])
    np.testing.assert_array_equal(shipped["hands_components"], np.eye(45))
    assert not shipped["hands_mean"].any()


def test_mesh_is_closed_and_wound_outward(generated) -> None:
    assert (edge_face_counts(generated.faces) == 2).all()  # watertight, manifold edges
    v, f = generated.vertices, generated.faces
    assert len(np.unique(f)) == len(v)
    volume_cm3 = np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6e3
    assert 200 < volume_cm3 < 500  # positive: outward winding; an adult hand is ~300-450 ml
    normals = face_normals(v, f)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    centres = v[f].mean(axis=1)
    sdf = hand_geometry()[2].sdf
    outward = sdf(centres + 0.3 * normals) > sdf(centres - 0.3 * normals)
    assert outward.mean() > 0.999


def test_realistic_dimensions_and_orientation() -> None:
    model = load_hand_model("openhand").to(torch.float64)
    out = model(torch.zeros(3, dtype=torch.float64), torch.zeros(15, 3, dtype=torch.float64))
    v, joints = out.vertices.numpy() * 1e3, out.joints.numpy() * 1e3
    tip = {f: joints[OPENPOSE_JOINT_NAMES.index(f"{f}_tip")] for f in FINGERS}
    assert np.abs(joints[0]).max() < 1e-3  # the wrist joint is at the origin
    assert abs(np.linalg.norm(tip["middle"]) - HAND_LENGTH_MM) < 2.0
    assert tip["middle"][0] < -170 and tip["thumb"][2] > 60  # fingers -x, thumb +z
    weights = model.weights.numpy()
    not_thumb = weights[:, [MANO_JOINT_NAMES.index(f"thumb{k}") for k in (1, 2, 3)]].sum(1) < 0.5
    mcp_x = [joints[OPENPOSE_JOINT_NAMES.index(f"{f}1"), 0] for f in ("index", "pinky")]
    band = not_thumb & (v[:, 0] < max(mcp_x)) & (v[:, 0] > min(mcp_x))
    assert abs(np.ptp(v[band, 2]) - HAND_BREADTH_MM) < 3.0
    # the palm faces -y: the palm-side surface below the middle metacarpal is at negative y
    palm = not_thumb & (np.abs(v[:, 0] + 50) < 5) & (np.abs(v[:, 2]) < 10)
    assert v[palm, 1].min() < -10 and v[palm, 1].max() > 10
    index_dir = tip["index"] - joints[OPENPOSE_JOINT_NAMES.index("index1")]
    thumb_dir = tip["thumb"] - joints[OPENPOSE_JOINT_NAMES.index("thumb1")]
    cos = index_dir @ thumb_dir / np.linalg.norm(index_dir) / np.linalg.norm(thumb_dir)
    assert 35 < np.rad2deg(np.arccos(cos)) < 55  # thumb about 45 deg from the index, like MANO


def test_skinning_weights_are_a_partition(generated) -> None:
    w = generated.weights
    assert (w >= 0).all()
    np.testing.assert_allclose(w.sum(1), 1.0, atol=1e-12)
    assert (w.max(0) > 0.99).all()  # every joint fully owns some vertices


def test_fingertip_vertices_are_at_the_distal_ends(generated) -> None:
    v, w, tips = generated.vertices, generated.weights, generated.fingertip_vertex_ids
    designed_tips = hand_geometry()[1]
    for k, finger in enumerate(FINGERS):
        distal = DISTAL[finger]
        assert w[tips[k]].argmax() == distal
        bone = designed_tips[k] - generated.joints[distal]
        along = (v - generated.joints[distal]) @ (bone / np.linalg.norm(bone))
        on_segment = w[:, distal] > 0.5
        assert along[tips[k]] >= along[on_segment].max() - 1.0, finger  # within 1 mm of the farthest point
        assert np.linalg.norm(v[tips[k]] - designed_tips[k]) < 2.0


def test_joint_regressor_reproduces_and_follows_the_joints(generated) -> None:
    reg = generated.J_regressor
    assert (reg >= 0).all()
    np.testing.assert_allclose(reg.sum(1), 1.0, atol=1e-9)
    np.testing.assert_allclose(reg @ generated.vertices, generated.joints, atol=1e-3)  # mm
    assert ((reg > 0).sum(1) >= 4).all()
    for k, factor in enumerate(generated.factor_order):
        z = np.eye(10)[factor]
        moved = reg @ (generated.vertices + generated.shapedirs[:, :, k])
        np.testing.assert_allclose(moved, hand_geometry(z)[0], atol=0.5, err_msg=SHAPE_FACTORS[factor].name)


def test_shape_space_is_ordered_and_first_coefficient_is_size(generated) -> None:
    variance = (generated.shapedirs**2).sum(axis=(0, 1))
    assert (np.diff(variance) <= 0).all()
    assert SHAPE_FACTORS[generated.factor_order[0]].name == "size"
    assert sorted(generated.factor_order) == list(range(10))
    model = load_hand_model("openhand").to(torch.float64)
    zero = torch.zeros(3, dtype=torch.float64), torch.zeros(15, 3, dtype=torch.float64)
    tip = OPENPOSE_JOINT_NAMES.index("middle_tip")
    lengths = {}
    for beta0 in (-1.0, 0.0, 1.0):
        betas = torch.zeros(10, dtype=torch.float64)
        betas[0] = beta0
        lengths[beta0] = float(model(*zero, betas).joints[tip].norm())
    assert lengths[1.0] / lengths[0.0] - 1 == pytest.approx(SIZE_SD, rel=0.05)
    assert 1 - lengths[-1.0] / lengths[0.0] == pytest.approx(SIZE_SD, rel=0.05)


def test_random_shapes_stay_plausible(generated) -> None:
    rng = np.random.default_rng(0)
    base = hand_geometry()[1][FINGERS.index("middle")]
    for _ in range(20):
        betas = rng.standard_normal(10)
        v = generated.vertices + generated.shapedirs @ betas
        length = np.linalg.norm(v[generated.fingertip_vertex_ids[FINGERS.index("middle")]])
        assert 0.7 * np.linalg.norm(base) < length < 1.3 * np.linalg.norm(base)
        reg_joints = generated.J_regressor @ v
        bones = np.linalg.norm(reg_joints[1:] - reg_joints[list(MANO_PARENTS[1:])], axis=1)
        assert bones.min() > 10.0  # no collapsed segment (mm)
