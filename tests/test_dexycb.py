"""DexYCB loader on a generated folder (labels npz, meta/intrinsics/mano yml files) with
random MANO-layout models; the yml subset reader; evaluate_dataset on a left hand."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from handmotion.evaluate.dexycb import find_dexycb_sequences, load_dexycb_sequence, parse_simple_yaml
from handmotion.evaluate.evaluate_dataset import evaluate_dataset, simulated_observations
from handmotion.hand import load_hand_model

T = 10
MISSING = 4
SERIAL = "836212060125"
CALIB = "20200709-subject-01"
INTRINSICS_YML = """color:
  fx: 616.5
  fy: 617.0
  ppx: 318.2
  ppy: 243.1
depth:
  fx: 387.0
  fy: 387.0
  ppx: 321.0
  ppy: 238.0
"""


def write_fake_dexycb(root, models: dict, side: str, seed=0):
    """calibration/ + one subject/sequence/serial folder; frame MISSING without the hand."""
    rng = np.random.default_rng(seed)
    (root / "calibration" / "intrinsics").mkdir(parents=True)
    (root / "calibration" / "intrinsics" / f"{SERIAL}_640x480.yml").write_text(INTRINSICS_YML)
    betas = rng.normal(0.0, 0.5, 10)
    (root / "calibration" / f"mano_{CALIB}_{side}").mkdir()
    (root / "calibration" / f"mano_{CALIB}_{side}" / "mano.yml").write_text("betas:\n" + "".join(f"- {b!r}\n" for b in betas))
    seq = root / "20200709-subject-01" / "20200709_141754"
    (seq / SERIAL).mkdir(parents=True)
    (seq / "meta.yml").write_text(
        f"num_frames: {T}\nserials:\n- '{SERIAL}'\n- '932122060857'\nycb_ids:\n- 2\nycb_grasp_ind: 0\n"
        f"mano_sides:\n- {side}\nmano_calib:\n- {CALIB}_{side}\npcd_calib: null  # comment\n"
    )
    model = models[side]
    orient = np.array([np.pi, 0.0, 0.0]) + rng.normal(0.0, 0.2, (T, 3))
    pca = rng.normal(0.0, 0.5, (T, 45))
    transl = np.array([0.0, 0.05, 0.6]) + rng.normal(0.0, 0.01, (T, 3))
    comps, mean = model.hands_components.double().numpy(), model.hands_mean.double().numpy()
    hand_pose = (pca @ comps + mean).reshape(T, 15, 3)
    d = torch.float64
    joints = model.joints_only(torch.tensor(orient, dtype=d), torch.tensor(hand_pose, dtype=d),
                               torch.tensor(betas, dtype=d).expand(T, 10), torch.tensor(transl, dtype=d)).numpy()
    for t in range(T):
        pose_m = np.r_[orient[t], pca[t], transl[t]][None].astype(np.float32)
        j3 = joints[t][None].astype(np.float32)
        if t == MISSING:
            pose_m, j3 = np.zeros_like(pose_m), -np.ones_like(j3)
        np.savez(seq / SERIAL / f"labels_{t:06d}.npz", pose_m=pose_m, joint_3d=j3, joint_2d=np.zeros((1, 21, 2), np.float32),
                 pose_y=np.zeros((1, 4, 3)), seg=np.zeros((4, 4), np.uint8))
    return seq, joints, hand_pose


@pytest.fixture
def mano_dir(tmp_path, mano_file):
    folder = tmp_path / "mano"
    folder.mkdir()
    for side in ("right", "left"):
        path, _ = mano_file(num_vertices=778, side=side, seed=2)
        shutil.copy(path, folder / path.name)
    return folder


@pytest.fixture
def models(mano_dir):
    return {s: load_hand_model(mano_dir / f"MANO_{s.upper()}.pkl", side=s, dtype=torch.float64) for s in ("right", "left")}


def test_yaml_subset():
    assert parse_simple_yaml(INTRINSICS_YML)["color"] == {"fx": 616.5, "fy": 617.0, "ppx": 318.2, "ppy": 243.1}
    parsed = parse_simple_yaml("a: 1\nb:\n- 'x'\n- 2.5\nc: [1, -2e-1]\nd: null\ne: text\n# note\n")
    assert parsed == {"a": 1, "b": ["x", 2.5], "c": [1, -0.2], "d": None, "e": "text"}
    with pytest.raises(ValueError, match="not understood"):
        parse_simple_yaml("a: 1\njust words\n")


@pytest.mark.parametrize("side", ["right", "left"])
def test_loader(tmp_path, models, side):
    seq_dir, joints, hand_pose = write_fake_dexycb(tmp_path / "dex", models, side)
    assert find_dexycb_sequences(tmp_path / "dex") == [(seq_dir, SERIAL)]  # the second serial has no labels
    seq = load_dexycb_sequence(seq_dir, SERIAL, models)
    assert seq.side == side and seq.num_frames == T and seq.name.endswith(f"20200709_141754/{SERIAL}")
    np.testing.assert_allclose(seq.K, [[616.5, 0, 318.2], [0, 617.0, 243.1], [0, 0, 1]])
    ok = np.arange(T) != MISSING
    assert seq.valid.numpy().tolist() == ok.tolist()
    np.testing.assert_allclose(seq.joints_cam.numpy()[ok], joints[ok], atol=1e-6)
    np.testing.assert_allclose(seq.motion.hand_pose.numpy()[ok], hand_pose[ok], atol=1e-5)
    with torch.no_grad():
        posed = seq.motion.joints(models[side]).numpy()
    np.testing.assert_allclose(posed[ok], joints[ok], atol=1e-5)


def test_left_hand_simulated_evidence_lands_on_the_left_hand(tmp_path, models):
    seq_dir, joints, _ = write_fake_dexycb(tmp_path / "dex", models, "left")
    seq = load_dexycb_sequence(seq_dir, SERIAL, models)
    obs = simulated_observations(seq, seed=7)
    assert obs.side == "left" and not obs.present[MISSING]
    uvw = joints @ seq.K.T
    truth = uvw[..., :2] / uvw[..., 2:]
    use = obs.present[:, None] & (obs.confidence > 0)
    err = np.linalg.norm(obs.keypoints2d_px - truth, axis=-1)[use]
    assert np.median(err) < 5.0  # detector-like noise around the true projections


def test_missing_left_model(tmp_path, models):
    seq_dir, _, _ = write_fake_dexycb(tmp_path / "dex", models, "left")
    with pytest.raises(FileNotFoundError, match="MANO_LEFT"):
        load_dexycb_sequence(seq_dir, SERIAL, {"right": models["right"]})


def test_evaluate_dataset_left(tmp_path, models, mano_dir):
    write_fake_dexycb(tmp_path / "dex", models, "left")
    report = evaluate_dataset("dexycb", tmp_path / "dex", mano_dir, out_dir=tmp_path / "eval",
                              methods=("per-frame", "slerp", "stage1"), fit_iterations=(3, 3), vertex_stride=3,
                              progress=False)
    for method in ("per-frame", "slerp", "stage1"):
        m = report["rows"][method]["metrics"]
        assert all(np.isfinite(m[k]) for k in ("MPJPE", "PA-MPJPE", "RA-MPJPE", "PA-MPVPE", "F@5"))
        assert m["PA-MPJPE"] <= m["RA-MPJPE"]
    # the fit starts from corrupted per-frame estimates of the same hand: errors are hand-sized at most
    assert report["rows"]["slerp"]["metrics"]["RA-MPJPE"] < 100.0
    assert "dexycb" in (tmp_path / "eval" / "dexycb.md").read_text()
