"""DexYCB annotation loader -> LabeledSequence (one hand, one camera).

Layout (Chao et al., CVPR 2021)::

    <root>/<subject>/<sequence>/meta.yml              serials, mano_sides, mano_calib, num_frames
    <root>/<subject>/<sequence>/<serial>/labels_000000.npz, color_000000.jpg, ...
    <root>/calibration/intrinsics/<serial>_640x480.yml  color: fx, fy, ppx, ppy
    <root>/calibration/mano_<calib>/mano.yml           betas: [10 values]

``labels_*.npz``: ``pose_m`` (1, 51) = 3 global rotation + 45 MANO PCA coefficients
(manopth, ``flat_hand_mean=False``: ``hands_mean`` is added, see
``HandModel.hand_pose_from_pca(pca, add_mean=True)``) + 3 translation, in the OpenCV
camera frame; ``joint_3d`` (1, 21, 3) metres, camera frame, OpenPose order (manopth's
fingertips); ``joint_2d`` (1, 21, 2). A frame without the hand holds zeros in
``pose_m`` and -1 in ``joint_3d``: it is marked invalid. DexYCB records at 30 fps.

The yml files are parsed by a small reader of the subset they use (nested mappings
by indentation, ``- item`` lists, ``[a, b]`` flow lists, scalars), since PyYAML is not
a dependency.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from handmotion.evaluate.labeled import LabeledSequence
from handmotion.motion.motion import HandMotion

DEXYCB_FPS = 30.0
DEXYCB_IMAGE_SIZE = (640, 480)


# ---------------------------------------------------------------- the yml subset


def _scalar(text: str) -> Any:
    text = text.strip()
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"":
        return text[1:-1]
    if text.startswith("[") and text.endswith("]"):
        inner = text[1:-1].strip()
        return [_scalar(x) for x in inner.split(",")] if inner else []
    if text in ("null", "~", ""):
        return None
    if text in ("true", "false"):
        return text == "true"
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def parse_simple_yaml(text: str) -> dict[str, Any]:
    """The YAML subset of DexYCB's files (module docstring) -> nested dicts/lists.
    Raises ValueError on lines it does not understand."""
    lines = []
    for raw in text.splitlines():
        line = raw.split(" #")[0].rstrip() if not raw.lstrip().startswith("#") else ""
        if line.strip() and line.strip() != "---":
            lines.append((len(line) - len(line.lstrip()), line.strip()))

    def block(i: int, indent: int) -> tuple[Any, int]:
        if i < len(lines) and lines[i][1].startswith("- "):
            items = []
            while i < len(lines) and lines[i][0] == indent and lines[i][1].startswith("- "):
                items.append(_scalar(lines[i][1][2:]))
                i += 1
            return items, i
        out: dict[str, Any] = {}
        while i < len(lines) and lines[i][0] == indent:
            key, sep, value = lines[i][1].partition(":")
            if not sep:
                raise ValueError(f"yml line not understood: {lines[i][1]!r}")
            key = str(_scalar(key))
            i += 1
            if value.strip():
                out[key] = _scalar(value)
            elif i < len(lines) and (lines[i][0] > indent or (lines[i][0] == indent and lines[i][1].startswith("- "))):
                out[key], i = block(i, lines[i][0])
            else:
                out[key] = None
        return out, i

    if not lines:
        return {}
    result, end = block(0, lines[0][0])
    if end != len(lines) or not isinstance(result, dict):
        raise ValueError(f"yml line not understood: {lines[min(end, len(lines) - 1)][1]!r}")
    return result


def read_yml(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise FileNotFoundError(f"DexYCB file not found: {path}")
    return parse_simple_yaml(path.read_text())


# ---------------------------------------------------------------- sequences


def find_dexycb_sequences(root: str | os.PathLike) -> list[tuple[Path, str]]:
    """(sequence folder, camera serial) of every sequence under ``root`` (folders with
    a meta.yml, up to two levels down) whose camera folder holds labels, sorted."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"DexYCB folder not found: {root}")
    out = []
    for meta in sorted([*root.glob("*/meta.yml"), *root.glob("*/*/meta.yml")]):
        for serial in read_yml(meta).get("serials") or []:
            if any((meta.parent / str(serial)).glob("labels_*.npz")):
                out.append((meta.parent, str(serial)))
    return out


def _calibration_dir(seq_dir: Path) -> Path:
    for parent in seq_dir.parents:
        if (parent / "calibration").is_dir():
            return parent / "calibration"
    raise FileNotFoundError(f"no calibration folder above {seq_dir}; expected <root>/calibration (DexYCB's layout)")


def dexycb_intrinsics(calibration: Path, serial: str) -> np.ndarray:
    """K (3, 3) of a camera's colour stream from ``intrinsics/<serial>_640x480.yml``."""
    c = read_yml(calibration / "intrinsics" / f"{serial}_{DEXYCB_IMAGE_SIZE[0]}x{DEXYCB_IMAGE_SIZE[1]}.yml")["color"]
    return np.array([[c["fx"], 0.0, c["ppx"]], [0.0, c["fy"], c["ppy"]], [0.0, 0.0, 1.0]], dtype=np.float64)


def load_dexycb_sequence(seq_dir: str | os.PathLike, serial: str, models: dict[str, Any], fps: float = DEXYCB_FPS) -> LabeledSequence:
    """Read one hand of one DexYCB sequence as seen by camera ``serial``.

    ``models``: MANO models by side ('right', 'left'); the sequence's side (meta.yml
    ``mano_sides``) must be present (its PCA basis decodes ``pose_m``).
    """
    seq_dir = Path(seq_dir)
    meta = read_yml(seq_dir / "meta.yml")
    side = str((meta.get("mano_sides") or ["right"])[0])
    if side not in models:
        raise FileNotFoundError(f"{seq_dir}: a {side} hand needs the MANO_{side.upper()}.pkl model; pass it with the MANO path")
    model = models[side]
    calibration = _calibration_dir(seq_dir)
    K = dexycb_intrinsics(calibration, serial)
    calib = (meta.get("mano_calib") or [None])[0]
    betas = np.zeros(10)
    if calib is not None:
        betas = np.asarray(read_yml(calibration / f"mano_{calib}" / "mano.yml")["betas"], dtype=np.float64).reshape(10)
    cam_dir = seq_dir / serial
    labels = sorted(cam_dir.glob("labels_*.npz"))
    T = len(labels)
    pose_m = np.zeros((T, 51))
    joints = np.zeros((T, 21, 3))
    for t, path in enumerate(labels):
        with np.load(path) as data:
            pose_m[t] = np.asarray(data["pose_m"], dtype=np.float64).reshape(51)
            joints[t] = np.asarray(data["joint_3d"], dtype=np.float64).reshape(21, 3)
    valid = np.any(pose_m != 0, axis=1) & np.all(joints != -1, axis=(1, 2))
    valid_t = torch.from_numpy(valid)
    pca = torch.from_numpy(pose_m[:, 3:48]).to(model.v_template.dtype)
    with torch.no_grad():
        hand_pose = model.hand_pose_from_pca(pca, add_mean=True).to(torch.float64)
    zero = ~valid_t[:, None]
    motion = HandMotion(
        global_orient=torch.from_numpy(pose_m[:, :3]).masked_fill(zero, 0.0),
        transl=torch.from_numpy(pose_m[:, 48:]).masked_fill(zero, 0.0),
        hand_pose=hand_pose.masked_fill(zero[..., None], 0.0), betas=torch.from_numpy(betas), fps=fps, side=side,
        valid=valid_t, meta={"source": "dexycb", "sequence": seq_dir.name, "serial": serial},
    )
    images = [cam_dir / p.name.replace("labels_", "color_").replace(".npz", ".jpg") for p in labels]
    return LabeledSequence(
        name=f"{seq_dir.parent.name}/{seq_dir.name}/{serial}", side=side, fps=fps, K=K, image_size=DEXYCB_IMAGE_SIZE,
        image_paths=images if all(p.is_file() for p in images) else [],
        joints_cam=torch.from_numpy(joints).masked_fill(zero[..., None], 0.0), valid=valid_t, motion=motion,
    )
