"""Initial per-frame hand parameters for the fitter, from whatever evidence exists.

In order of preference:
1. external per-frame estimates stored in the Observations (``init_*`` fields: any
   per-frame regressor's MANO output, the paper's plug-and-play path);
2. per-frame metric 3D landmarks (a detector's "world" landmarks) through inverse
   kinematics, translation solved from the 2D keypoints and K (motion/ik.py);
3. 2D keypoints alone: a flat hand placed per frame by PnP (OpenCV's solvePnP).

Frames without an estimate are then filled: SLERP for rotations and linear
interpolation for translation between the nearest frames that have one, holding
the nearest value before the first and after the last (geometry/interpolate.py).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import torch

from handmotion.geometry.interpolate import fill_gaps_axis_angle, fill_gaps_linear
from handmotion.hand.joints import OPENPOSE_JOINT_NAMES
from handmotion.motion.motion import HandMotion
from handmotion.observe.observations import Observations

log = logging.getLogger(__name__)

@dataclass(frozen=True)
class Initialization:
    """The initial motion (right hand, at the observations' frame rate), which frames
    hold a real per-frame estimate (``present`` (T,) bool), and its ``source``:
    "external", "landmarks3d" or "keypoints2d" (recorded in the results)."""

    motion: HandMotion
    present: torch.Tensor
    source: str


def _from_external(obs: Observations) -> tuple[dict[str, np.ndarray], np.ndarray]:
    T = obs.num_frames
    betas = obs.init_betas if obs.init_betas is not None else np.zeros(10)
    present = obs.init_present.copy()
    if betas.ndim == 2:
        betas = betas[present].mean(0) if present.any() else np.zeros(10)
    return dict(
        global_orient=obs.init_global_orient if obs.init_global_orient is not None else np.zeros((T, 3)),
        hand_pose=obs.init_hand_pose if obs.init_hand_pose is not None else np.zeros((T, 15, 3)),
        transl=obs.init_transl if obs.init_transl is not None else np.zeros((T, 3)),
        betas=betas,
    ), present


#: Keypoints that stay put when the fingers flex: the wrist and the four finger MCPs.
PALM_KEYPOINTS = tuple(OPENPOSE_JOINT_NAMES.index(n) for n in ("wrist", "index1", "middle1", "ring1", "pinky1"))
#: Keypoints below this confidence are not used by the 2D-only initialisation.
MIN_PNP_CONFIDENCE = 0.3
#: Frames in the running median of the 2D-only initialisation's depth (0.5 s at 30 fps).
PNP_DEPTH_MEDIAN_FRAMES = 15


def _from_keypoints2d(obs: Observations, model) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Flat hand, per frame: the rotation and translation that best reproject its palm
    (wrist and finger MCPs, rigid whatever the fingers do) onto the detected
    keypoints, by OpenCV's SQPnP; frames with fewer than 4 confident palm points
    have no estimate."""
    import cv2

    T = obs.num_frames
    rest = model.joints_only(torch.zeros(3, dtype=torch.float64), torch.zeros(15, 3, dtype=torch.float64))
    obj = rest.detach().cpu().numpy().astype(np.float64)[list(PALM_KEYPOINTS)]  # (5, 3)
    orient = np.zeros((T, 3))
    transl = np.zeros((T, 3))
    present = np.zeros(T, dtype=bool)
    for t in np.flatnonzero(obs.present):
        use = obs.confidence[t, list(PALM_KEYPOINTS)] > MIN_PNP_CONFIDENCE
        if use.sum() < 4:
            continue
        image_pts = obs.keypoints2d_px[t, list(PALM_KEYPOINTS)][use].astype(np.float64)
        ok, rvec, tvec = cv2.solvePnP(obj[use], image_pts, obs.K, None,
                                      flags=cv2.SOLVEPNP_SQPNP)
        if ok and tvec[2, 0] > 0:
            orient[t], transl[t], present[t] = rvec[:, 0], tvec[:, 0], True
    # A palm is nearly planar and small, so per-frame PnP depth is noisy; the depth of a
    # hand changes slowly, so take a running median of it and slide each frame's
    # translation along its own viewing ray to that depth.
    idx = np.flatnonzero(present)
    if len(idx):
        z = transl[idx, 2]
        half = PNP_DEPTH_MEDIAN_FRAMES // 2
        z_med = np.array([np.median(z[max(0, i - half) : i + half + 1]) for i in range(len(idx))])
        transl[idx] *= (z_med / z)[:, None]
    return dict(global_orient=orient, hand_pose=np.zeros((T, 15, 3)), transl=transl, betas=np.zeros(10)), present


def _from_landmarks(obs: Observations, model) -> tuple[dict[str, np.ndarray], np.ndarray]:
    from handmotion.motion.ik import ik_from_landmarks

    motion = ik_from_landmarks(
        landmarks3d=torch.tensor(obs.landmarks3d),
        keypoints2d_px=torch.tensor(obs.keypoints2d_px),
        K=torch.tensor(obs.K),
        confidence=torch.tensor(obs.confidence),
        model=model,
        present=torch.tensor(obs.present),
        fps=obs.fps,
    )
    arrays = {k: getattr(motion, k).detach().cpu().numpy().astype(np.float64) for k in ("global_orient", "hand_pose", "transl", "betas")}
    return arrays, motion.valid.cpu().numpy() & obs.present


def initialize(obs: Observations, model, fill_gaps: bool = True) -> Initialization:
    """Initial right-hand motion for ``obs`` (already mirrored to a right hand, see
    fit/api.py) with the right-hand ``model``.

    With ``fill_gaps`` frames without an estimate are filled (SLERP / linear);
    without it they hold zeros and ``motion.valid`` is False there (the "per-frame"
    baseline, which has no answer for them).
    """
    if obs.init_present is not None:
        arrays, present, source = *_from_external(obs), "external"
    elif obs.landmarks3d is not None:
        arrays, present, source = *_from_landmarks(obs, model), "landmarks3d"
    else:
        arrays, present, source = *_from_keypoints2d(obs, model), "keypoints2d"
    if not present.any():
        raise ValueError(
            f"track {obs.track_id}: no frame has an initial estimate ({source}); "
            "it needs at least one detected frame with confident keypoints"
        )
    valid = torch.from_numpy(present)
    times = torch.tensor(obs.timestamps)
    orient = torch.tensor(np.asarray(arrays["global_orient"], dtype=np.float64))
    pose = torch.tensor(np.asarray(arrays["hand_pose"], dtype=np.float64))
    transl = torch.tensor(np.asarray(arrays["transl"], dtype=np.float64))
    if fill_gaps:
        orient = fill_gaps_axis_angle(orient, valid, times)
        pose = fill_gaps_axis_angle(pose, valid, times)
        transl = fill_gaps_linear(transl, valid, times)
    motion = HandMotion(
        global_orient=orient, transl=transl, hand_pose=pose,
        betas=torch.tensor(np.asarray(arrays["betas"], dtype=np.float64).reshape(10)),
        fps=obs.fps, side="right", valid=valid if not fill_gaps else torch.ones_like(valid),
        meta={"init_source": source},
    )
    log.info("track %d: initial estimates from %s on %d/%d frames", obs.track_id, source, int(valid.sum()), len(valid))
    return Initialization(motion=motion, present=valid, source=source)
