"""Joint names, orders and name-built mappings (handmotion.hand.joints)."""

import numpy as np
import pytest
import torch

from handmotion.hand import joints as J


def test_mano_parents_match_the_official_kinematic_tree():
    assert J.MANO_PARENTS == (-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14)
    assert J.MANO_JOINT_NAMES[:4] == ("wrist", "index1", "index2", "index3")
    assert J.MANO_JOINT_NAMES[13:] == ("thumb1", "thumb2", "thumb3")
    assert len(J.HAND_POSE_JOINT_NAMES) == 15 and "wrist" not in J.HAND_POSE_JOINT_NAMES


def test_mano_to_openpose_matches_the_facts_sheet():
    facts = [0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20]
    assert J.MANO21_TO_OPENPOSE.tolist() == facts
    assert J.MANO_TO_OPENPOSE.tolist() == facts


def test_orders_have_21_unique_names_and_the_same_set():
    for order in (J.OPENPOSE_JOINT_NAMES, J.MANO21_JOINT_NAMES, J.MEDIAPIPE_JOINT_NAMES):
        assert len(order) == 21 and len(set(order)) == 21
    assert set(J.OPENPOSE_JOINT_NAMES) == set(J.MANO21_JOINT_NAMES)
    # OpenPose: 0 wrist, 1-4 thumb, 5-8 index, 9-12 middle, 13-16 ring, 17-20 pinky
    assert J.OPENPOSE_JOINT_NAMES[4] == "thumb_tip" and J.OPENPOSE_JOINT_NAMES[5] == "index1"
    assert J.OPENPOSE_JOINT_NAMES[13:17] == ("ring1", "ring2", "ring3", "ring_tip")
    assert J.MANO21_JOINT_NAMES[16:] == ("thumb_tip", "index_tip", "middle_tip", "ring_tip", "pinky_tip")


def test_mappings_round_trip_on_numpy_and_torch():
    x = np.random.default_rng(0).normal(size=(2, 21, 3))
    back = x[:, J.MANO21_TO_OPENPOSE][:, J.OPENPOSE_TO_MANO21]
    np.testing.assert_array_equal(back, x)
    t = torch.as_tensor(x)
    np.testing.assert_array_equal(t[..., J.MANO21_TO_OPENPOSE, :].numpy(), x[:, J.MANO21_TO_OPENPOSE])
    np.testing.assert_array_equal(x[:, J.OPENPOSE_TO_MANO16], x[:, J.OPENPOSE_TO_MANO21[:16]])


def test_joint_index_map_selects_by_name():
    idx = J.joint_index_map(("a", "b", "c"), ("c", "a"))
    assert idx.dtype == np.int64 and idx.tolist() == [2, 0]


def test_joint_index_map_names_missing_and_duplicated_joints():
    with pytest.raises(ValueError, match="thumb_tip"):
        J.joint_index_map(J.MANO_JOINT_NAMES, J.OPENPOSE_JOINT_NAMES)
    with pytest.raises(ValueError, match="not unique"):
        J.joint_index_map(("a", "a"), ("a",))


def test_fingertip_variants_and_choice():
    assert J.fingertip_vertex_ids() == (745, 317, 444, 556, 673)  # default: manopth / DexYCB
    assert J.fingertip_vertex_ids("smplx") == (744, 320, 443, 554, 671)
    assert J.fingertip_vertex_ids("ho3d") == (744, 333, 444, 555, 672)
    assert J.fingertip_vertex_ids([1, 2, 3, 4, 5]) == (1, 2, 3, 4, 5)
    with pytest.raises(ValueError, match="unknown fingertip variant"):
        J.fingertip_vertex_ids("mano")
    with pytest.raises(ValueError, match="expected 5"):
        J.fingertip_vertex_ids([1, 2, 3])
