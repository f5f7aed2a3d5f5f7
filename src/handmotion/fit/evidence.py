"""The evidence of one track as tensors: where Observations (numpy, observe/) enter the
fit they are converted once, here, and everything after (initialisation, objective)
reads these tensors (DESIGN.md: one boundary between numpy and torch on the main path).

Time base: ``times_s`` (T,) seconds from the track's first frame, from the
observations' time stamps; the prior's grid and the smoothness terms both use it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch

from handmotion.observe.detection import MIN_HAND_SCALE_PX
from handmotion.observe.observations import Observations

#: Observations fields carried over as tensors (float unless noted), each None where absent.
_ARRAY_FIELDS = ("keypoints2d_px", "confidence", "K", "landmarks3d", "handedness_score", "init_global_orient",
                 "init_hand_pose", "init_transl", "init_betas")
_MASK_FIELDS = ("present", "init_present")


@dataclass(frozen=True)
class Evidence:
    """One track's evidence (shapes as in Observations): keypoints2d_px (T, 21, 2) px,
    confidence (T, 21), present (T,) bool, K (3, 3), times_s (T,) float64 seconds from the
    first frame, landmarks3d (T, 21, 3) metres or None, handedness_score (T,) in [0, 1] or
    None, the external per-frame estimates ``init_*`` or None, the nominal ``fps``,
    ``side`` and ``track_id``."""

    keypoints2d_px: torch.Tensor
    confidence: torch.Tensor
    present: torch.Tensor
    K: torch.Tensor
    times_s: torch.Tensor
    fps: float
    side: str
    track_id: int
    landmarks3d: torch.Tensor | None = None
    handedness_score: torch.Tensor | None = None
    init_global_orient: torch.Tensor | None = None
    init_hand_pose: torch.Tensor | None = None
    init_transl: torch.Tensor | None = None
    init_betas: torch.Tensor | None = None
    init_present: torch.Tensor | None = None

    @classmethod
    def from_observations(cls, obs: Observations, dtype: torch.dtype = torch.float64,
                          device: torch.device | str = "cpu") -> "Evidence":
        """Convert ``obs`` (validated by Observations) once."""
        def tensor(name: str, kind: torch.dtype) -> torch.Tensor | None:
            value = getattr(obs, name)
            return None if value is None else torch.tensor(value, dtype=kind, device=device)

        times = torch.tensor(obs.timestamps, dtype=torch.float64, device=device)
        return cls(
            **{name: tensor(name, dtype) for name in _ARRAY_FIELDS},
            **{name: tensor(name, torch.bool) for name in _MASK_FIELDS},
            times_s=times - times[0], fps=float(obs.fps), side=obs.side, track_id=int(obs.track_id),
        )

    def weighted_by_handedness(self, lo: float, hi: float) -> "Evidence":
        """This evidence with its (T, 21) confidence times ``clip((c - lo) / (hi - lo), 0, 1)``,
        where c = max(s, 1 - s) is the detector's certainty about the hand's side from
        its (T,) handedness score s (which must be present). A detector that cannot tell a
        left from a right hand is unsure of the hand as a whole (MediaPipe's handedness
        drops on hands it half sees)."""
        if self.handedness_score is None:
            raise ValueError("weighted_by_handedness needs a handedness score")
        s = self.handedness_score.to(self.confidence.dtype)
        certainty = torch.maximum(s, 1.0 - s)
        ramp = ((certainty - lo) / (hi - lo)).clamp(0.0, 1.0)
        return dataclasses.replace(self, confidence=self.confidence * ramp[:, None])

    @property
    def hand_size_px(self) -> float:
        """The track's hand size in pixels: the median over frames with evidence of the
        keypoint bounding-box diagonal (keypoints with confidence > 0), at least
        ``MIN_HAND_SCALE_PX``."""
        seen = (self.confidence > 0) & self.present[:, None]  # (T, 21)
        frames = seen.sum(-1) >= 2
        if not bool(frames.any()):
            return MIN_HAND_SCALE_PX
        kp, mask = self.keypoints2d_px[frames], seen[frames, :, None]
        inf = torch.tensor(float("inf"), dtype=kp.dtype, device=kp.device)
        box = torch.where(mask, kp, -inf).amax(1) - torch.where(mask, kp, inf).amin(1)  # (F, 2)
        return max(float(torch.linalg.norm(box, dim=-1).median()), MIN_HAND_SCALE_PX)

    @property
    def num_frames(self) -> int:
        return int(self.present.shape[0])

    @property
    def frame_rate(self) -> torch.Tensor:
        """(T-1,) float64 1/s: the rate between consecutive frames (1 / their time step)."""
        return 1.0 / torch.diff(self.times_s).clamp(min=1e-6)

    def to(self, dtype: torch.dtype, device: torch.device | str) -> "Evidence":
        """The same evidence on ``device`` with its measurements in ``dtype`` (masks stay
        bool; ``times_s`` stays float64, the time base is never rounded)."""
        changes = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, torch.Tensor):
                keep = not value.is_floating_point() or f.name == "times_s"
                changes[f.name] = value.to(device=device, dtype=value.dtype if keep else dtype)
        return dataclasses.replace(self, **changes)
