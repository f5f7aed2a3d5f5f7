"""AMASS: hand motion from the SMPL-H and SMPL-X body motion files.

AMASS npz files (facts sheet, shared/reference/facts-hand-anatomy-and-formats.md):
``poses`` (T, 156) SMPL-H (root 0:3, body 3:66, left hand 66:111, right hand
111:156) or (T, 165) SMPL-X (left hand 75:120, right hand 120:165); ``trans`` (T, 3);
the frame rate under ``mocap_framerate`` (SMPL-H) or ``mocap_frame_rate`` (SMPL-X);
``gender`` as str or bytes. Hand poses are flat-hand relative, in MANO joint order.
Files without ``poses`` but with ``betas`` (the per-subject ``shape.npz`` files in
AMASS folders) are skipped silently.

Each captured hand becomes one right-hand HandMotion at 30 fps (processing in
``handmotion.motion.datasets.mocap``). Only the local finger motion is kept:
``global_orient`` and ``transl`` are zeros (the prior models local finger motion, as
in the paper; the wrist's global rotation would need the body's kinematic chain) and
``betas`` are zeros. ``meta['source']`` is ``'amass:<subset>/<subject>/<sequence>'``
(file stem without ``_poses`` / ``_stageii``); both hands of a file share it.
"""

from __future__ import annotations

import logging
import os
import zipfile
import zlib
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
import torch
from tqdm.auto import tqdm

from handmotion.motion.datasets.mocap import mocap_hand_to_motion
from handmotion.motion.motion import HandMotion

logger = logging.getLogger(__name__)

DEFAULT_SUBSETS: tuple[str, ...] = ("GRAB", "TCDHands", "SAMP")  # the AMASS subsets with hand articulation (paper, Sec. 4)
HAND_SLICES: dict[int, dict[str, slice]] = {
    156: {"left": slice(66, 111), "right": slice(111, 156)},  # SMPL-H
    165: {"left": slice(75, 120), "right": slice(120, 165)},  # SMPL-X
}
MODEL_NAMES = {156: "smplh", 165: "smplx"}
FRAMERATE_KEYS = ("mocap_framerate", "mocap_frame_rate")
_STEM_SUFFIXES = ("_poses", "_stageii")


def amass_source_id(path: Path, root: Path) -> str:
    """``'amass:GRAB/s1/apple_eat_1'`` for ``root/GRAB/s1/apple_eat_1_stageii.npz``."""
    rel = path.relative_to(root).with_suffix("")
    stem = rel.name
    for suffix in _STEM_SUFFIXES:
        if stem.endswith(suffix) and len(stem) > len(suffix):
            stem = stem[: -len(suffix)]
    return "amass:" + (rel.parent / stem).as_posix()


def load_amass_hands(path: str | os.PathLike, source: str | None = None) -> list[HandMotion]:
    """The captured hands of one AMASS file as right-hand HandMotions at 30 fps
    (left first, then right; empty for shape-only files and uncaptured hands).

    ``source``: the id stored in ``meta['source']`` (default ``'amass:<file stem>'``).
    Raises FileNotFoundError for a missing file, ValueError for an npz that is not an
    AMASS motion file.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"AMASS file not found: {path}")
    source = source or f"amass:{path.stem}"
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as exc:  # zipfile errors differ by failure mode
        raise ValueError(f"{path} is not a readable .npz file: {exc}") from exc
    with data:
        keys = set(data.files)
        if "poses" not in keys:
            if "betas" in keys:
                logger.debug("%s: shape-only AMASS file, skipped", path)
                return []
            raise ValueError(f"{path} is not an AMASS motion file: no 'poses' (keys: {sorted(keys)})")
        rate_key = next((k for k in FRAMERATE_KEYS if k in keys), None)
        if rate_key is None:
            raise ValueError(f"{path} is not an AMASS motion file: no frame rate ({' or '.join(FRAMERATE_KEYS)})")
        try:
            poses = np.asarray(data["poses"], dtype=np.float64)
            fps = float(data[rate_key])
            gender = data["gender"].item() if "gender" in keys else None
        except (ValueError, TypeError) as exc:
            raise ValueError(f"{path} is not an AMASS motion file: {exc}") from exc
        except (zipfile.BadZipFile, zlib.error, EOFError, OSError) as exc:  # a damaged member
            raise ValueError(f"{path} is damaged ({type(exc).__name__}: {exc}); download it again") from exc
    if poses.ndim != 2 or poses.shape[1] not in HAND_SLICES:
        raise ValueError(f"{path}: poses must be (T, 156) SMPL-H or (T, 165) SMPL-X, got {poses.shape}")
    if not np.isfinite(fps) or fps <= 0:
        raise ValueError(f"{path}: frame rate must be positive, got {fps}")
    if isinstance(gender, bytes):
        gender = gender.decode()
    meta = {"source": source, "dataset": "amass", "model": MODEL_NAMES[poses.shape[1]], "native_fps": fps, "gender": gender}
    motions = []
    for side, cols in HAND_SLICES[poses.shape[1]].items():
        hand_pose = torch.from_numpy(poses[:, cols].reshape(-1, 15, 3))
        motion = mocap_hand_to_motion(hand_pose, fps, side, meta)
        if motion is not None:
            motions.append(motion)
    return motions


def find_amass_files(root: str | os.PathLike, subsets: Sequence[str] = DEFAULT_SUBSETS) -> list[Path]:
    """The .npz files under ``root/<subset>/`` for each subset (sorted). Raises
    FileNotFoundError when ``root`` or every requested subset folder is missing."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"AMASS folder not found: {root}")
    present = [s for s in subsets if (root / s).is_dir()]
    for s in subsets:
        if s not in present:
            logger.warning("AMASS subset %s not found under %s; skipped", s, root)
    if not present:
        found = sorted(p.name for p in root.iterdir() if p.is_dir())
        raise FileNotFoundError(f"none of the AMASS subsets {list(subsets)} is a folder in {root} (found: {found}); "
                                "extract the AMASS archives there, one folder per subset")
    return sorted(p for s in present for p in (root / s).rglob("*.npz"))


def iter_amass(root: str | os.PathLike, subsets: Sequence[str] = DEFAULT_SUBSETS, progress: bool = True) -> Iterator[HandMotion]:
    """Every captured hand of every file of ``subsets`` under ``root``, as
    ``load_amass_hands`` returns them. A missing folder raises here, at the call."""
    root = Path(root)
    files = find_amass_files(root, subsets)

    def motions() -> Iterator[HandMotion]:
        for path in tqdm(files, desc="AMASS files", unit="file", disable=not progress):
            yield from load_amass_hands(path, source=amass_source_id(path, root))

    return motions()
