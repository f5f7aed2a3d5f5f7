"""Protocol 3 (rendered held-out real motion through the whole pipeline), quick variant:
one 2 s Leap recording the prior never saw, rendered with an occluder, detected by
MediaPipe and fitted; about a minute on 2 cores."""

from __future__ import annotations

import json
import math

import pytest
import torch

from handmotion.hand import load_hand_model, mirror_hand_model
from handmotion.motion import HandMotion
from handmotion.motion.datasets.trajectories import LEAP_VALIDATION_RECORDINGS
from handmotion.rendered import FLEXION_ROWS, QUICK, ROWS, flexion_r, run_rendered


@pytest.fixture(scope="module")
def quick_report(shared_data, tmp_path_factory):
    out = tmp_path_factory.mktemp("rendered")
    return run_rendered(QUICK, out_dir=out, data_root=shared_data, progress=False), out


def test_quick_rendered_protocol(quick_report):
    report, out = quick_report
    assert set(QUICK.recordings) <= set(LEAP_VALIDATION_RECORDINGS)  # held out from the prior's training
    rows = report["rows"]
    assert list(rows) == [label for label, _, _ in ROWS]
    for label in ("per-frame (detected frames)", "per-frame + SLERP", "fitted (HMP)", "fitted (HMP), occluded"):
        m = rows[label]
        assert m["frames"] > 0, label
        for key in ("PA-MPJPE", "RA-MPJPE", "RA-ACC"):
            assert m[key] is not None and math.isfinite(m[key]), (label, key)
    rec = report["recordings"][0]
    assert rec["tracks"] == 1 and rec["detected_fraction"] > 0.5 and rec["occluded_frames"] > 0
    # one recording: its own numbers are the pooled ones (same estimate, same frames)
    assert rec["fitted_pa_mpjpe"] == pytest.approx(rows["fitted (HMP)"]["PA-MPJPE"])
    assert rec["per_frame_pa_mpjpe"] == pytest.approx(rows["per-frame (detected frames)"]["PA-MPJPE"])
    # today's code with margin: the fit is hand-scale accurate and beats the per-frame estimate
    assert rows["fitted (HMP)"]["PA-MPJPE"] < 25.0
    assert rows["fitted (HMP)"]["PA-MPJPE"] < rows["per-frame (detected frames)"]["PA-MPJPE"]
    assert rows["fitted (HMP)"]["RA-ACC"] < rows["per-frame (detected frames)"]["RA-ACC"] / 2
    on_disk = json.loads((out / "rendered.json").read_text())
    assert on_disk["rows"] == rows and "fitted (HMP)" in (out / "rendered.md").read_text()
    assert list(report["flexion_r"]) == [label for label, _ in FLEXION_ROWS]
    assert "Finger flexion against the rendered motion" in (out / "rendered.md").read_text()


def test_missing_recordings_name_the_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="HANDMOTION_SHARED_DATA"):
        run_rendered(QUICK, data_root=tmp_path, progress=False)


def test_flexion_r_scores_each_finger_against_the_rendered_motion():
    """The rendered motion's own joints score r = 1 on every finger, so does its mirror
    image posed by the left hand (a hand fitted as left), a hand bending the other way
    scores about -1, and frames left out by the detected mask do not count."""
    model = load_hand_model("openhand", side="right")
    T = 12
    bend = torch.linspace(0.3, 1.0, T, dtype=torch.float64)[:, None, None]  # every finger's flexion grows

    def joints(amount: torch.Tensor, hand=model, mirror: bool = False) -> torch.Tensor:
        pose = torch.zeros(T, 15, 3, dtype=torch.float64)
        pose[..., 2] = amount[..., 0]  # every finger joint about its z axis
        motion = HandMotion(torch.zeros(T, 3), torch.zeros(T, 3), pose, torch.zeros(10), fps=30.0)
        with torch.no_grad():
            return (motion.mirrored() if mirror else motion).joints(hand).double()

    gt = joints(bend)
    detected = torch.ones(T, dtype=torch.bool)
    detected[-3:] = False
    wrong_after = gt.clone()
    wrong_after[-3:] = joints(1.3 - bend)[-3:]  # only on frames the detector missed
    cases = {"same": gt, "mirrored": joints(bend, mirror_hand_model(model), mirror=True), "reversed": joints(1.3 - bend),
             "same where detected": wrong_after}
    for name, pred in cases.items():
        r = flexion_r([pred], [gt], [detected])
        assert set(r) == {"thumb", "index", "middle", "ring", "pinky"}
        if name == "reversed":  # flexion is not linear in the joint angle: nearly -1
            assert all(v < -0.99 for v in r.values()), r
        else:
            assert all(v == pytest.approx(1.0, abs=1e-6) for v in r.values()), (name, r)
