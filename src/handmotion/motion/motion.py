"""HandMotion: the one container for a hand's motion over time (DESIGN.md).

Per frame: ``global_orient (T, 3)`` and ``hand_pose (T, 15, 3)`` axis-angle (MANO
joint order, flat-hand relative), ``transl (T, 3)`` metres; one ``betas (10,)``
per track; ``fps``; ``side``; a ``valid (T,)`` mask (frames that carry real
motion rather than filled-in values) and an optional per-frame ``frame_confidence (T,)``.

File format (.npz, keys named as smplx and HaMeR name them): ``global_orient``,
``hand_pose``, ``betas``, ``transl``, ``is_right`` (bool, HaMeR's name), ``fps``,
``valid``, optional ``frame_confidence``, ``meta_json`` (provenance: config, seed, source),
plus any extra arrays a writer adds (e.g. ``joints_cam``), which ``load`` ignores.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any

import numpy as np
import torch

from handmotion.constants import CLIP_LENGTH, NUM_BETAS, SIDES
from handmotion.geometry.checks import check_shape
from handmotion.geometry.interpolate import resample_times, slerp_axis_angle, uniform_grid
from handmotion.hand.mirror import mirror_axis_angle, mirror_points
from handmotion.io import load_npz, save_npz



def _as_tensor(x: Any, dtype: torch.dtype | None = None) -> torch.Tensor:
    t = torch.as_tensor(x)
    if dtype is not None:
        t = t.to(dtype)
    elif not t.is_floating_point():
        t = t.to(torch.get_default_dtype())
    return t


@dataclasses.dataclass
class HandMotion:
    """A hand's motion: see the module docstring for fields, shapes and units."""

    global_orient: torch.Tensor
    transl: torch.Tensor
    hand_pose: torch.Tensor
    betas: torch.Tensor
    fps: float
    side: str = "right"
    valid: torch.Tensor | None = None
    frame_confidence: torch.Tensor | None = None
    meta: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        self.global_orient = _as_tensor(self.global_orient)
        dtype = self.global_orient.dtype
        self.transl = _as_tensor(self.transl, dtype)
        self.hand_pose = _as_tensor(self.hand_pose, dtype)
        self.betas = _as_tensor(self.betas, dtype)
        check_shape(self.global_orient, ("T", 3), "global_orient")
        T = self.global_orient.shape[0]
        check_shape(self.transl, (T, 3), "transl")
        check_shape(self.hand_pose, (T, 15, 3), "hand_pose")
        check_shape(self.betas, (NUM_BETAS,), "betas")
        self.valid = torch.ones(T, dtype=torch.bool) if self.valid is None else torch.as_tensor(self.valid).bool()
        check_shape(self.valid, (T,), "valid")
        if self.frame_confidence is not None:
            self.frame_confidence = _as_tensor(self.frame_confidence, dtype)
            check_shape(self.frame_confidence, (T,), "frame_confidence")
        if self.side not in SIDES:
            raise ValueError(f"side must be one of {SIDES}, got {self.side!r}")
        self.fps = float(self.fps)
        if not np.isfinite(self.fps) or self.fps <= 0:
            raise ValueError(f"fps must be positive, got {self.fps}")
        for name in ("global_orient", "transl", "hand_pose", "betas"):
            if not torch.isfinite(getattr(self, name)).all():
                raise ValueError(f"{name} contains NaN or inf")

    # --- basic properties -------------------------------------------------------------
    @property
    def num_frames(self) -> int:
        return self.global_orient.shape[0]

    def __len__(self) -> int:
        return self.num_frames

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.num_frames - 1) / self.fps

    @property
    def times(self) -> torch.Tensor:
        """(T,) frame time stamps in seconds, float64."""
        return torch.arange(self.num_frames, dtype=torch.float64) / self.fps

    def replace(self, **changes: Any) -> "HandMotion":
        """A copy with some fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)

    def to(self, dtype: torch.dtype | None = None, device: torch.device | str | None = None) -> "HandMotion":
        """A copy with the float tensors moved/cast (``valid`` stays bool)."""
        def move(t: torch.Tensor | None) -> torch.Tensor | None:
            return None if t is None else t.to(device=device, dtype=dtype if t.is_floating_point() else None)

        return self.replace(
            global_orient=move(self.global_orient), transl=move(self.transl), hand_pose=move(self.hand_pose),
            betas=move(self.betas), valid=self.valid.to(device), frame_confidence=move(self.frame_confidence),
        )

    # --- time ----------------------------------------------------------------------------
    def __getitem__(self, index: slice) -> "HandMotion":
        """Frames ``index`` (a slice with step 1) as a new HandMotion."""
        if not isinstance(index, slice) or index.step not in (None, 1):
            raise TypeError("HandMotion supports slicing by a slice with step 1, e.g. motion[10:50]")
        start, stop, _ = index.indices(self.num_frames)
        if stop - start < 1:
            raise ValueError(f"slice {index} of a {self.num_frames}-frame motion is empty")
        return self.replace(
            global_orient=self.global_orient[start:stop], transl=self.transl[start:stop],
            hand_pose=self.hand_pose[start:stop], valid=self.valid[start:stop],
            frame_confidence=None if self.frame_confidence is None else self.frame_confidence[start:stop],
        )

    def clips(self, length: int = CLIP_LENGTH, stride: int | None = None) -> list["HandMotion"]:
        """Cut into clips of ``length`` frames every ``stride`` frames (default: no
        overlap); a tail shorter than ``length`` is dropped."""
        stride = length if stride is None else stride
        if length < 1 or stride < 1:
            raise ValueError(f"length and stride must be positive, got {length}, {stride}")
        return [self[s : s + length] for s in range(0, self.num_frames - length + 1, stride)]

    def resample(self, fps: float) -> "HandMotion":
        """Resample to ``fps`` over the same duration: SLERP for rotations, linear for
        translation and frame_confidence. A new frame is valid when both source frames it
        is interpolated from are valid (or the one it coincides with)."""
        fps = float(fps)
        if fps <= 0:
            raise ValueError(f"fps must be positive, got {fps}")
        if abs(fps - self.fps) < 1e-9:
            return self.replace()
        dst = uniform_grid(self.duration, fps)
        i0, i1, alpha = resample_times(self.times, dst)
        a = alpha.to(self.global_orient.dtype)
        orient = slerp_axis_angle(self.global_orient[i0], self.global_orient[i1], a)
        pose = slerp_axis_angle(self.hand_pose[i0], self.hand_pose[i1], a[:, None].expand(-1, 15))
        transl = (1 - a)[:, None] * self.transl[i0] + a[:, None] * self.transl[i1]
        valid = torch.where(alpha <= 1e-9, self.valid[i0], torch.where(alpha >= 1 - 1e-9, self.valid[i1], self.valid[i0] & self.valid[i1]))
        conf = None if self.frame_confidence is None else (1 - a) * self.frame_confidence[i0] + a * self.frame_confidence[i1]
        return self.replace(global_orient=orient, transl=transl, hand_pose=pose, valid=valid, frame_confidence=conf, fps=fps)

    def retimed(self, speed: float) -> "HandMotion":
        """The same motion played ``speed`` times as fast, at the same fps (``speed`` < 1:
        slower, more frames; resampled as ``resample``). A retiming augmentation for
        prior training: real motion at another tempo."""
        speed = float(speed)
        if not speed > 0:
            raise ValueError(f"speed must be positive, got {speed}")
        return self.resample(self.fps / speed).replace(fps=self.fps)

    # --- handedness ----------------------------------------------------------------------
    def mirrored(self) -> "HandMotion":
        """The same motion as performed by the other hand (DESIGN.md mirror pair)."""
        return self.replace(
            global_orient=mirror_axis_angle(self.global_orient), hand_pose=mirror_axis_angle(self.hand_pose),
            transl=mirror_points(self.transl), side="left" if self.side == "right" else "right",
        )

    # --- geometry through a hand model ---------------------------------------------------------
    def _model_inputs(self, model: Any, chunk: slice) -> dict[str, torch.Tensor]:
        if getattr(model, "side", self.side) != self.side:
            raise ValueError(f"motion is a {self.side} hand but the hand model is {model.side}; load the {self.side} model")
        n = chunk.stop - chunk.start
        return dict(
            global_orient=self.global_orient[chunk], hand_pose=self.hand_pose[chunk],
            betas=self.betas.expand(n, -1), transl=self.transl[chunk],
        )

    def joints(self, model: Any, chunk_size: int = 4096) -> torch.Tensor:
        """(T, 21, 3) joint positions in OpenPose order, metres, via ``model.joints_only``."""
        outs = []
        for s in range(0, self.num_frames, chunk_size):
            sl = slice(s, min(s + chunk_size, self.num_frames))
            outs.append(model.joints_only(**self._model_inputs(model, sl)))
        return torch.cat(outs)

    def vertices(self, model: Any, chunk_size: int = 512) -> torch.Tensor:
        """(T, V, 3) mesh vertices, metres."""
        outs = []
        for s in range(0, self.num_frames, chunk_size):
            sl = slice(s, min(s + chunk_size, self.num_frames))
            outs.append(model(**self._model_inputs(model, sl)).vertices)
        return torch.cat(outs)

    # --- files ---------------------------------------------------------------------------
    def to_arrays(self) -> dict[str, np.ndarray]:
        """The file's arrays (see module docstring for the keys)."""
        arrays = {
            "global_orient": self.global_orient.detach().cpu().numpy(),
            "hand_pose": self.hand_pose.detach().cpu().numpy(),
            "betas": self.betas.detach().cpu().numpy(),
            "transl": self.transl.detach().cpu().numpy(),
            "is_right": np.array(self.side == "right"),
            "fps": np.array(self.fps),
            "valid": self.valid.cpu().numpy(),
        }
        if self.frame_confidence is not None:
            arrays["frame_confidence"] = self.frame_confidence.detach().cpu().numpy()
        return arrays

    def save(self, path: str | os.PathLike, extra: dict[str, np.ndarray] | None = None) -> None:
        """Write an .npz atomically; ``extra`` arrays (e.g. camera-frame joints) ride along."""
        save_npz(path, {**self.to_arrays(), **(extra or {})}, meta=self.meta)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "HandMotion":
        """Read a file written by ``save``."""
        arrays, meta = load_npz(path, what="hand motion file")
        missing = [k for k in ("global_orient", "hand_pose", "betas", "transl", "fps") if k not in arrays]
        if missing:
            raise ValueError(f"{path} is not a hand motion file: missing keys {missing}")
        return cls(
            global_orient=torch.from_numpy(arrays["global_orient"]),
            transl=torch.from_numpy(arrays["transl"]),
            hand_pose=torch.from_numpy(arrays["hand_pose"]),
            betas=torch.from_numpy(arrays["betas"].reshape(-1)),
            fps=float(arrays["fps"]),
            side="right" if bool(arrays.get("is_right", np.array(True))) else "left",
            valid=torch.from_numpy(arrays["valid"]) if "valid" in arrays else None,
            frame_confidence=torch.from_numpy(arrays["frame_confidence"]) if "frame_confidence" in arrays else None,
            meta=meta,
        )
