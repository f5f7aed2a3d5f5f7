"""Initial per-frame hand parameters for the fitter, from whatever evidence exists.

In order of preference:
1. external per-frame estimates stored in the Observations (``init_*`` fields: any
   per-frame regressor's MANO output, the paper's plug-and-play path);
2. per-frame metric 3D landmarks (a detector's "world" landmarks) through inverse
   kinematics (motion/ik.py), translation solved from the 2D keypoints and K
   (``ik_from_landmarks``);
3. 2D keypoints alone: a flat hand placed per frame by PnP (OpenCV's solvePnP).

Frames without an estimate are then filled, once, by time stamp: SLERP for rotations and linear
interpolation for translation between the nearest frames that have one, holding
the nearest value before the first and after the last (geometry/interpolate.py).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch

from handmotion.constants import NUM_BETAS, PRIOR_FPS
from handmotion.geometry.camera import check_intrinsics, translation_from_keypoints2d
from handmotion.geometry.checks import check_shape
from handmotion.geometry.interpolate import fill_gaps_axis_angle, fill_gaps_linear
from handmotion.fit.evidence import Evidence
from handmotion.hand.joints import NUM_FINGER_JOINTS, NUM_KEYPOINTS, OPENPOSE_JOINT_NAMES
from handmotion.hand.mirror import mirror_hand_model
from handmotion.motion.ik import IKConfig, fit_ik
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


def _from_external(ev: Evidence) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    T = ev.num_frames
    zeros = ev.keypoints2d_px.new_zeros
    present = ev.init_present.clone()
    betas = ev.init_betas if ev.init_betas is not None else zeros(NUM_BETAS)
    if betas.dim() == 2:
        betas = betas[present].mean(0) if bool(present.any()) else zeros(NUM_BETAS)
    return dict(
        global_orient=ev.init_global_orient if ev.init_global_orient is not None else zeros(T, 3),
        hand_pose=ev.init_hand_pose if ev.init_hand_pose is not None else zeros(T, NUM_FINGER_JOINTS, 3),
        transl=ev.init_transl if ev.init_transl is not None else zeros(T, 3),
        betas=betas,
    ), present


#: Keypoints that stay put when the fingers flex: the wrist and the four finger MCPs.
PALM_KEYPOINTS = tuple(OPENPOSE_JOINT_NAMES.index(n) for n in ("wrist", "index1", "middle1", "ring1", "pinky1"))
#: Keypoints below this confidence are not used by the 2D-only initialisation.
MIN_PNP_CONFIDENCE = 0.3
#: Frames in the running median of the 2D-only initialisation's depth (0.5 s at 30 fps).
PNP_DEPTH_MEDIAN_FRAMES = 15


def _from_keypoints2d(ev: Evidence, model) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """Flat hand, per frame: the rotation and translation that best reproject its palm
    (wrist and finger MCPs, rigid whatever the fingers do) onto the detected
    keypoints, by OpenCV's SQPnP; frames with fewer than 4 confident palm points
    have no estimate. (OpenCV works on numpy: converted here and back.)"""
    import cv2

    T = ev.num_frames
    rest = model.joints_only(torch.zeros(3, dtype=torch.float64), torch.zeros(NUM_FINGER_JOINTS, 3, dtype=torch.float64))
    obj = rest.detach().cpu().numpy().astype(np.float64)[list(PALM_KEYPOINTS)]  # (5, 3)
    keypoints = ev.keypoints2d_px.cpu().numpy().astype(np.float64)
    confidence = ev.confidence.cpu().numpy()
    K = ev.K.cpu().numpy().astype(np.float64)
    orient = np.zeros((T, 3))
    transl = np.zeros((T, 3))
    present = np.zeros(T, dtype=bool)
    for t in np.flatnonzero(ev.present.cpu().numpy()):
        use = confidence[t, list(PALM_KEYPOINTS)] > MIN_PNP_CONFIDENCE
        if use.sum() < 4:
            continue
        image_pts = keypoints[t, list(PALM_KEYPOINTS)][use]
        ok, rvec, tvec = cv2.solvePnP(obj[use], image_pts, K, None, flags=cv2.SOLVEPNP_SQPNP)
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
    like = ev.keypoints2d_px
    return dict(global_orient=like.new_tensor(orient), hand_pose=like.new_zeros(T, NUM_FINGER_JOINTS, 3),
                transl=like.new_tensor(transl), betas=like.new_zeros(NUM_BETAS)), torch.from_numpy(present).to(ev.present.device)


def ik_from_landmarks(
    landmarks3d: torch.Tensor,
    keypoints2d_px: torch.Tensor,
    K: torch.Tensor,
    confidence: torch.Tensor,
    model: Any,
    present: torch.Tensor,
    fps: float = PRIOR_FPS,
    side: str = "right",
    betas: torch.Tensor | None = None,
    config: IKConfig = IKConfig(),
) -> HandMotion:
    """Per-frame hand parameters in the camera frame from a detector's metric landmarks.

    Args:
        landmarks3d: (T, 21, 3) hand-centred metric landmarks (metres, camera axes, any
            origin per frame: the fit's translation absorbs it), OpenPose order.
        keypoints2d_px: (T, 21, 2) pixels; K: (3, 3) intrinsics; confidence: (T, 21) in [0, 1].
        model: a HandModel (see ``fit_ik``); present: (T,) bool, frames with a detection.
        fps, side, betas, config: as in ``fit_ik``.

    Returns:
        HandMotion in the camera frame: orientation, pose and betas from IK on the
        landmarks (weights = confidence), translation per frame from the 2D keypoints
        (``geometry.camera.translation_from_keypoints2d``). ``valid`` is False where the
        frame is not present, has too few confident joints or no translation solution;
        those frames are not filled here (``initialize`` fills every frame without an
        estimate once, by time stamp). ``frame_confidence`` is the mean keypoint confidence
        of the frame.
    """
    landmarks3d = torch.as_tensor(landmarks3d).to(torch.float64)
    check_shape(landmarks3d, ("T", NUM_KEYPOINTS, 3), "landmarks3d")
    T = landmarks3d.shape[0]
    keypoints2d_px = torch.as_tensor(keypoints2d_px).to(torch.float64)
    check_shape(keypoints2d_px, (T, NUM_KEYPOINTS, 2), "keypoints2d_px")
    confidence = torch.as_tensor(confidence).to(torch.float64)
    check_shape(confidence, (T, NUM_KEYPOINTS), "confidence")
    present = torch.as_tensor(present).bool()
    check_shape(present, (T,), "present")
    K = torch.as_tensor(K).to(torch.float64)
    check_intrinsics(K)
    weights = confidence.clamp(min=0) * present[:, None]
    fit = fit_ik(landmarks3d, model, weights, betas=betas, fps=fps, side=side, config=config)
    motion = fit.motion
    # joints of the fitted hand without translation, in the side's own frame
    joints_local = _joints_without_translation(motion, model)
    transl, ok = translation_from_keypoints2d(joints_local, keypoints2d_px, K, weights)
    valid = motion.valid & present & ok
    frame_conf = (confidence * present[:, None]).mean(-1)
    return motion.replace(transl=transl, valid=valid, frame_confidence=frame_conf, meta={**motion.meta, "source": "ik_from_landmarks"})


def _joints_without_translation(motion: HandMotion, model: Any) -> torch.Tensor:
    """(T, 21, 3) joints of ``motion`` posed by the ``motion.side`` version of ``model`` with zero translation."""
    side_model = model if getattr(model, "side", "right") == motion.side else mirror_hand_model(model)
    return motion.replace(transl=torch.zeros_like(motion.transl)).joints(side_model)


def landmark_ik_config(shape_sd_m: float | None, sweeps: int | None = None) -> IKConfig:
    """The IK settings of the initialisation from a detector's landmarks: the IK's defaults
    (both None), or with ``shape_sd_m`` (metres) the shape estimated from bone lengths corrected
    for the landmarks' noise (``IKConfig.betas_length_debias``), under a shape prior that
    takes a landmark distance to be known to about ``shape_sd_m`` (prior weight
    ``shape_sd_m^2`` per unit^2 of betas, motion/ik_shape.py), and no least-squares round
    on the joint positions (which fits the landmarks' noise into the shape); with
    ``sweeps``, that many warm sweeps restarting every frame from the solutions of the
    nearest valid frames either side (``IKConfig.warm_from_neighbours``, no cost threshold).

    The neighbours' restarts matter where a frame's own start is ill-posed: the analytic
    start aligns the palm joints (wrist and finger MCPs), and with two or three of them
    missing (a detector's zero-confidence keypoints) it can land the hand turned far from
    the truth, in a minimum the frame's Levenberg-Marquardt does not leave (docs/ik.md)."""
    config = IKConfig() if shape_sd_m is None else IKConfig(
        betas_prior_weight=shape_sd_m**2, betas_rounds=0, betas_length_debias=True)
    if sweeps is None:
        return config
    return replace(config, warm_sweeps=sweeps, warm_from_neighbours=True, restart_cost_ratio=0.0,
                   restart_cost_floor_m2=0.0)


def _from_landmarks(ev: Evidence, model, shape_sd_m: float | None,
                    sweeps: int | None) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    motion = ik_from_landmarks(ev.landmarks3d, ev.keypoints2d_px, ev.K, ev.confidence, model, ev.present, fps=ev.fps,
                               config=landmark_ik_config(shape_sd_m, sweeps))
    return {k: getattr(motion, k).detach() for k in ("global_orient", "hand_pose", "transl", "betas")}, motion.valid


def initialize(evidence: Evidence | Observations, model, fill_gaps: bool = True,
               shape_sd_m: float | None = None, ik_sweeps: int | None = None) -> Initialization:
    """Initial right-hand motion for a track's evidence (already mirrored to a right
    hand, see fit/api.py; Observations are converted with ``Evidence.from_observations``)
    with the right-hand ``model``; ``shape_sd_m`` and ``ik_sweeps``: the shape estimate and
    the neighbours' warm sweeps of the IK on landmarks (``landmark_ik_config``;
    ``FitConfig.init_shape_sd_m``, ``FitConfig.init_ik_sweeps``).

    With ``fill_gaps`` frames without an estimate are filled (SLERP / linear, by time
    stamp); without it they hold zeros and ``motion.valid`` is False there (the
    "per-frame" baseline, which has no answer for them). The motion is float64 on the
    evidence's device.
    """
    ev = Evidence.from_observations(evidence) if isinstance(evidence, Observations) else evidence
    if ev.init_present is not None:
        arrays, present, source = *_from_external(ev), "external"
    elif ev.landmarks3d is not None:
        arrays, present, source = *_from_landmarks(ev, model, shape_sd_m, ik_sweeps), "landmarks3d"
    else:
        arrays, present, source = *_from_keypoints2d(ev, model), "keypoints2d"
    valid = present & ev.present if source != "external" else present
    if not bool(valid.any()):
        raise ValueError(
            f"track {ev.track_id}: no frame has an initial estimate ({source}); "
            "it needs at least one detected frame with confident keypoints"
        )
    orient, pose, transl = (arrays[k].to(torch.float64) for k in ("global_orient", "hand_pose", "transl"))
    if fill_gaps:
        times = ev.times_s
        orient = fill_gaps_axis_angle(orient, valid, times)
        pose = fill_gaps_axis_angle(pose, valid, times)
        transl = fill_gaps_linear(transl, valid, times)
    motion = HandMotion(
        global_orient=orient, transl=transl, hand_pose=pose, betas=arrays["betas"].to(torch.float64).reshape(NUM_BETAS),
        fps=ev.fps, side="right", valid=valid if not fill_gaps else torch.ones_like(valid),
        meta={"init_source": source},
    )
    log.info("track %d: initial estimates from %s on %d/%d frames", ev.track_id, source, int(valid.sum()), len(valid))
    return Initialization(motion=motion, present=valid, source=source)
