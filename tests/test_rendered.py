"""Protocol 3 (rendered held-out real motion through the whole pipeline), quick variant:
one 2 s Leap recording the prior never saw, rendered with an occluder, detected by
MediaPipe and fitted; about a minute on 2 cores."""

from __future__ import annotations

import json
import math

import pytest

from handmotion.motion.datasets.trajectories import LEAP_VALIDATION_RECORDINGS
from handmotion.rendered import QUICK, ROWS, run_rendered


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


def test_missing_recordings_name_the_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="HANDMOTION_SHARED_DATA"):
        run_rendered(QUICK, data_root=tmp_path, progress=False)
