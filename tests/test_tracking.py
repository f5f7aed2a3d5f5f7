"""Tracking, handedness and duplicate suppression on synthetic detection lists (no MediaPipe)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from handmotion.hand.joints import FINGERS, OPENPOSE_JOINT_NAMES
from handmotion.observe.detection import HandDetection
from handmotion.observe.tracking import (
    Track,
    chirality_score,
    decide_side,
    keypoint_distance,
    link_tracks,
    suppress_duplicates,
)

J = {name: i for i, name in enumerate(OPENPOSE_JOINT_NAMES)}
FPS = 30.0


def right_hand_points(flexion_rad: float = 0.5) -> np.ndarray:
    """(21, 3) metres: a right hand in the built-in model's frame (fingers along -x, palm
    facing -y, thumb on +z), fingers flexed by ``flexion_rad`` per joint (a positive
    rotation about +z moves a finger towards the palm)."""
    p = np.zeros((21, 3))
    mcp_z = {"index": 0.025, "middle": 0.005, "ring": -0.014, "pinky": -0.032}
    mcp_x = {"index": -0.090, "middle": -0.092, "ring": -0.086, "pinky": -0.078}
    lengths = {"index": (0.040, 0.022, 0.020), "middle": (0.045, 0.026, 0.021),
               "ring": (0.041, 0.026, 0.021), "pinky": (0.033, 0.018, 0.020)}
    for finger in FINGERS[1:]:
        point = np.array([mcp_x[finger], 0.0, mcp_z[finger]])
        p[J[f"{finger}1"]] = point
        for k, (name, length) in enumerate(zip(("2", "3", "_tip"), lengths[finger]), start=1):
            angle = k * flexion_rad
            point = point + length * np.array([-np.cos(angle), -np.sin(angle), 0.0])
            p[J[f"{finger}{name}"]] = point
    thumb = np.array([[-0.020, -0.010, 0.020], [-0.045, -0.020, 0.040], [-0.065, -0.025, 0.050],
                      [-0.085, -0.030, 0.055]])
    p[[J["thumb1"], J["thumb2"], J["thumb3"], J["thumb_tip"]]] = thumb
    return p


def mirror_x(points: np.ndarray) -> np.ndarray:
    return points * np.array([-1.0, 1.0, 1.0])


def detection_at(center_px, side: str = "right", score: float = 0.9, scale_px: float = 100.0,
                 world: np.ndarray | None = None, seed: int = 0) -> HandDetection:
    """A detection whose 21 keypoints form a fixed random shape of size ~``scale_px`` around ``center_px``."""
    shape = np.random.default_rng(seed).uniform(-0.35, 0.35, (21, 2)) * scale_px
    return HandDetection(np.asarray(center_px, dtype=np.float64) + shape, side, score, world)


def test_chirality_right_positive_mirror_negative() -> None:
    rotations = Rotation.random(20, random_state=0).as_matrix()
    right = right_hand_points() @ rotations.transpose(0, 2, 1) + np.array([0.1, -0.2, 0.5])  # (20, 21, 3)
    left = mirror_x(right)
    assert (chirality_score(right) > 0.1).all()
    assert (chirality_score(left) < -0.1).all()
    np.testing.assert_allclose(chirality_score(left), -chirality_score(right), atol=1e-12)
    np.testing.assert_allclose(chirality_score(right * 100.0), chirality_score(right), atol=1e-12)  # unit-free
    flat = right_hand_points(flexion_rad=0.0)
    flat[[J["thumb2"], J["thumb3"], J["thumb_tip"]], 1] = 0.0  # thumb in the palm plane too
    assert abs(float(chirality_score(flat))) < 1e-9  # a flat hand carries no evidence
    with pytest.raises(ValueError, match=r"\(\.\.\., 21, 3\)"):
        chirality_score(np.zeros((21, 2)))


def test_duplicates_suppressed_keeping_higher_score() -> None:
    a = detection_at((100, 100), score=0.8, seed=1)
    dup = HandDetection(a.keypoints2d_px + 3.0, "left", 0.95)  # same hand, mislabelled, higher score
    other = detection_at((400, 100), seed=2)
    kept, dropped = suppress_duplicates([a, other, dup])
    assert dropped == 1 and kept == [other, dup]
    # overlapping hands (same box) whose keypoints differ are both kept
    clasped = detection_at((110, 100), seed=7)
    assert keypoint_distance(a, clasped) > 0.25
    assert suppress_duplicates([a, clasped]) == ([a, clasped], 0)
    assert suppress_duplicates([]) == ([], 0)


def two_hand_sequence(n: int = 60, swap_every: int = 4, gap: range = range(20, 26)) -> list[list[HandDetection]]:
    """Right hand moving right along y=200, left hand moving left along y=300; the right
    hand is missing in ``gap``; every ``swap_every``-th frame the labels are swapped and
    the detection order is reversed."""
    rng = np.random.default_rng(0)
    frames = []
    for f in range(n):
        swapped = f % swap_every == 0
        right = detection_at((100 + 4 * f + rng.normal(0, 1), 200), "left" if swapped else "right", 0.7, seed=1)
        left = detection_at((500 - 4 * f + rng.normal(0, 1), 320), "right" if swapped else "left", 0.9, seed=2)
        dets = [left] if f in gap else [right, left]
        frames.append(dets[::-1] if swapped else dets)
    return frames


def test_two_hands_stable_ids_through_gaps_and_label_swaps() -> None:
    frames = two_hand_sequence()
    tracks = link_tracks(frames, np.arange(len(frames)) / FPS)
    assert len(tracks) == 2
    by_side = {decide_side(t).side: t for t in tracks}
    assert set(by_side) == {"right", "left"}
    right, left = by_side["right"], by_side["left"]
    assert right.frame_indices == tuple(f for f in range(60) if f not in range(20, 26))  # one track across the gap
    assert left.frame_indices == tuple(range(60))
    assert all(abs(d.centroid_px[1] - 200) < 40 for d in right.detections)  # never picked up the other hand
    assert all(abs(d.centroid_px[1] - 320) < 40 for d in left.detections)
    assert decide_side(right).n_label_flips == 13 and decide_side(left).n_label_flips == 15  # swaps at f % 4 == 0
    assert [t.track_id for t in tracks] == [0, 1]


def test_long_gap_starts_a_new_track_and_spurious_dropped() -> None:
    frames = [[detection_at((100 + f, 100))] if f < 10 or f >= 30 else [] for f in range(40)]
    frames[5].append(detection_at((600, 400), seed=3))  # a one-frame false positive
    tracks = link_tracks(frames, np.arange(40) / FPS, max_gap_s=0.5)
    assert [t.frame_indices for t in tracks] == [tuple(range(10)), tuple(range(30, 40))]  # 20 frames > 0.5 s
    assert [t.track_id for t in tracks] == [0, 1]
    merged = link_tracks(frames, np.arange(40) / FPS, max_gap_s=1.0)
    assert [len(t.frame_indices) for t in merged] == [20]


def test_jump_gate_and_max_hands() -> None:
    frames = [[detection_at((100, 100))] for _ in range(5)] + [[detection_at((900, 100))] for _ in range(5)]
    tracks = link_tracks(frames, np.arange(10) / FPS)
    assert [t.frame_indices for t in tracks] == [tuple(range(5)), tuple(range(5, 10))]  # a teleport is a new hand
    crowded = [[detection_at((100 + 200 * k, 100), score=0.5 + 0.1 * k, seed=k) for k in range(4)] for _ in range(6)]
    tracks = link_tracks(crowded, np.arange(6) / FPS, max_hands=2)
    assert len(tracks) == 2 and {round(t.detections[0].side_score, 1) for t in tracks} == {0.8, 0.7}
    with pytest.raises(ValueError, match="timestamps"):
        link_tracks(crowded, np.arange(5) / FPS)


def make_track(sides_scores, worlds=None) -> Track:
    worlds = worlds if worlds is not None else [None] * len(sides_scores)
    dets = tuple(detection_at((100, 100), s, p, world=w) for (s, p), w in zip(sides_scores, worlds))
    return Track(0, tuple(range(len(dets))), dets)


def test_decide_side_votes() -> None:
    # labels only: a score-weighted vote
    decision = decide_side(make_track([("left", 0.9)] * 6 + [("right", 0.6)] * 4))
    assert decision.side == "left" and decision.geometry_vote is None and decision.n_label_flips == 4
    assert decision.label_vote == pytest.approx((6 * -0.8 + 4 * 0.2) / 10)
    # weak wrong labels are overruled by clear right-hand geometry, and the reverse for left
    right = right_hand_points() @ Rotation.random(random_state=1).as_matrix().T
    weak_left = [("left", 0.6)] * 8
    decision = decide_side(make_track(weak_left, [right] * 8))
    assert decision.side == "right" and decision.geometry_vote > 0.9 and decision.label_vote == pytest.approx(-0.2)
    assert decide_side(make_track([("right", 0.6)] * 8, [mirror_x(right)] * 8)).side == "left"
    # with the geometry weight off, the labels decide
    assert decide_side(make_track(weak_left, [right] * 8), geometry_weight=0.0).side == "left"


def test_a_gap_is_bridged_when_the_hand_geometry_overrules_swapped_labels() -> None:
    """One hand, still, labelled left before a 0.6 s gap and right after it (a hand seen
    from the back: the rendered pinch__right_31 split this way). Its 3D landmarks are a
    right hand throughout, so the two halves are one track; when they are a left hand
    before the gap too, labels and geometry agree that the sides differ: two tracks."""
    right = right_hand_points() @ Rotation.random(random_state=2).as_matrix().T
    times = np.arange(48) / FPS

    def frames(world_before: np.ndarray) -> list[list[HandDetection]]:
        return [[detection_at((300, 200), "left", 0.9, world=world_before, seed=1)] if f < 15 else
                [] if f < 33 else [detection_at((300, 200), "right", 0.9, world=right, seed=1)] for f in range(48)]

    assert [len(t.frame_indices) for t in link_tracks(frames(right), times)] == [30]
    assert [len(t.frame_indices) for t in link_tracks(frames(mirror_x(right)), times)] == [15, 15]


def ids_by_seed(track: Track) -> set[int]:
    """Which synthetic hands (told apart by their keypoint shape seeds 1 and 2) a track holds."""
    shapes = {s: detection_at((0, 0), seed=s).keypoints2d_px for s in (1, 2)}
    centred = {s: shape - shape.mean(0) for s, shape in shapes.items()}
    return {min(centred, key=lambda s: np.abs(d.keypoints2d_px - d.centroid_px - centred[s]).max())
            for d in track.detections}


def test_crossing_hands_keep_their_identity() -> None:
    """Right hand moving right, left hand moving left (20 px/frame, ~0.2 hand sizes),
    crossing in the middle where only the nearer one is detected for four frames."""
    frames = []
    for f in range(40):
        right = detection_at((100 + 20 * f, 200), "right", 0.9, seed=1)
        left = detection_at((880 - 20 * f, 215), "left", 0.9, seed=2)
        frames.append([right] if 18 <= f < 22 else [left, right])
    tracks = link_tracks(frames, np.arange(40) / FPS)
    assert len(tracks) == 2
    assert [len(ids_by_seed(t)) for t in tracks] == [1, 1] and ids_by_seed(tracks[0]) != ids_by_seed(tracks[1])
    for t in tracks:
        xs = np.array([d.centroid_px[0] for d in t.detections])
        assert (np.diff(xs) > 0).all() or (np.diff(xs) < 0).all()  # never jumped onto the other hand


def test_touching_hands_with_label_noise_stay_two_tracks() -> None:
    """Two hands 0.4 hand sizes apart moving together (the shared ASL clips reach 0.3),
    each label wrong on every fifth frame."""
    rng = np.random.default_rng(3)
    frames = []
    for f in range(45):
        base = np.array([200 + 3 * f, 300 + 2 * np.sin(f / 5)])
        wrong = f % 5 == 0
        a = detection_at(base + rng.normal(0, 1, 2), "left" if wrong else "right", 0.8, seed=1)
        b = detection_at(base + [40, 0] + rng.normal(0, 1, 2), "right" if wrong else "left", 0.8, seed=2)
        frames.append([b, a] if f % 2 else [a, b])
    tracks = link_tracks(frames, np.arange(45) / FPS)
    assert len(tracks) == 2
    assert sorted(len(t.frame_indices) for t in tracks) == [45, 45]
    assert [len(ids_by_seed(t)) for t in tracks] == [1, 1] and ids_by_seed(tracks[0]) != ids_by_seed(tracks[1])


def right_hand_gap(n: int, gone: range, before_px, after_px) -> list[list[HandDetection]]:
    """A left hand still at (500, 300) on every frame; a right hand at ``before_px`` before
    the frames ``gone``, at ``after_px`` after them."""
    frames = []
    for f in range(n):
        dets = [detection_at((500, 300), "left", 0.95, seed=2)]
        if f < gone.start or f >= gone.stop:
            dets.append(detection_at(before_px if f < gone.start else after_px, "right", 0.95, seed=1))
        frames.append(dets)
    return frames


def test_two_second_gap_bridged_where_the_hand_reappears() -> None:
    """A right hand seen for 1 s, gone for just under 2 s (frames 30-87), back 3 hand sizes
    higher: one track with max_gap_s=2, two with max_gap_s=1; the left hand is untouched."""
    frames = right_hand_gap(150, range(30, 88), (150, 420), (150, 120))
    times = np.arange(150) / FPS
    tracks = link_tracks(frames, times, max_gap_s=2.0)
    assert sorted(len(t.frame_indices) for t in tracks) == [92, 150]
    right = next(t for t in tracks if len(t.frame_indices) == 92)
    assert right.first_frame == 0 and right.last_frame == 149 and ids_by_seed(right) == {1}
    assert len(link_tracks(frames, times, max_gap_s=1.0)) == 3


def test_gap_not_bridged_across_another_track_of_the_hand() -> None:
    """The issue's ASL case: a right hand at waist height (frames 0-19) rises fast to the
    chest and is re-detected there from frame 24 on (a new tracklet) while the left hand is
    seen throughout; a lone right detection at the waist at frame 60 must not be linked to
    the waist tracklet across frames that already show two hands: the waist tracklet
    continues in the chest one, and the lone detection stays alone (dropped as too short)."""
    frames = right_hand_gap(70, range(20, 24), (150, 450), (200, 200))
    frames[60].append(detection_at((150, 450), "right", 0.6, seed=3))
    tracks = link_tracks(frames, np.arange(70) / FPS, max_gap_s=2.0)
    assert len(tracks) == 2
    right = next(t for t in tracks if ids_by_seed(t) == {1})
    assert right.frame_indices == tuple(range(20)) + tuple(range(24, 70))
    assert all(d.centroid_px[1] < 300 for f, d in zip(right.frame_indices, right.detections) if f >= 24)


def test_fast_run_across_a_gap_is_no_outlier() -> None:
    """A hand seen low on frame 0, then rising fast: frames 5-8 and 10-20 on a smooth path.
    The straight line from frame 0 to frame 10 passes more than a hand size from frames
    5-8, but frame 8 sits within a hand size of frame 10: no excursion away and back, so
    nothing is rejected (the shared clip night lost four correct frames this way)."""
    path = {0: (100.0, 500.0), **{5 + k: (300.0 + 10 * k, 200.0 - 5 * k) for k in range(4)},
            **{10 + k: (380.0 + 10 * k, 240.0 + 5 * k) for k in range(11)}}
    frames = [[detection_at(path[f], "right", 0.9, seed=1)] if f in path else [] for f in range(21)]
    tracks = link_tracks(frames, np.arange(21) / FPS)
    assert [t.frame_indices for t in tracks] == [tuple(sorted(path))]
    assert tracks[0].rejected_frames == ()


def test_outlier_jump_rejected_and_fast_motion_kept() -> None:
    """A hand moving 0.3 hand sizes per frame (fast, kept) whose detection jumps 1.5 hand
    sizes sideways on frames 20-22 and back (rejected: those frames become a gap)."""
    frames = []
    for f in range(40):
        y = 300 + (150 if 20 <= f <= 22 else 0)
        frames.append([detection_at((100 + 30 * f, y), "right", 0.9, seed=1)])
    tracks = link_tracks(frames, np.arange(40) / FPS)
    assert len(tracks) == 1
    assert tracks[0].rejected_frames == (20, 21, 22)
    assert tracks[0].frame_indices == tuple(f for f in range(40) if not 20 <= f <= 22)
    steady = [[detection_at((100 + 30 * f, 300), "right", 0.9, seed=1)] for f in range(40)]
    assert link_tracks(steady, np.arange(40) / FPS)[0].rejected_frames == ()
    # a genuine move that stays (a step, not an excursion) is no outlier either
    stepped = [[detection_at((100, 300 + (150 if f >= 20 else 0)), "right", 0.9, seed=1)] for f in range(40)]
    assert [t.rejected_frames for t in link_tracks(stepped, np.arange(40) / FPS, max_jump=2.0)] == [()]
