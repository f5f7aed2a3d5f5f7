"""Build a ClipSet from any mix of motion sources, and summarise one.

Sources: an AMASS folder (subsets chosen by top-level folder), a GRAB folder, a folder
of 21-joint trajectories (fitted by IK), and N procedurally generated clips. Every
source becomes right-hand HandMotions at 30 fps, cut into clips of 128 frames:

- motion capture (AMASS, GRAB): non-overlapping clips, as the official HMP code;
- joint trajectories: overlapping clips every ``trajectory_clip_stride`` = 32 frames,
  because the recordings are short (the Leap tracks are 1-14 s; a clip is 4.3 s). Each
  recording is cut once per playback speed in ``trajectory_speeds`` (default: 1, as
  recorded; ``HandMotion.retimed``): real motion at other tempos, and a recording too
  short for a clip as recorded gives clips slowed down. A recording (at a speed) shorter
  than one clip is skipped (not padded) and counted in ``meta['skipped_short']`` when no
  speed gives it a clip; the short ones still serve the real-motion benchmark. Every
  speed of a recording keeps its source id, so it lands in one split;
- generated clips: one 128-frame clip each.

Train/validation split, by source sequence (no sequence in both splits):

- motion capture: a seeded random ``val_fraction`` of the sequences. The key is the
  sequence, not the file, so the same GRAB take read from AMASS (``amass:GRAB/s1/x``)
  and from GRAB's own files (``grab:s1/x``) lands in one split;
- joint trajectories: a folder holding any of ``LEAP_VALIDATION_RECORDINGS`` is split by
  that fixed list (the real-motion benchmark uses the same list); other folders get a
  seeded random split;
- generated clips: a seeded random ``val_fraction`` of the clips.

Generated-clip seeds: training clip sets use master seeds in ``TRAINING_SEEDS``
(0..999999); evaluation uses master seeds >= ``EVAL_SEED_BASE`` (10**9, handmotion/constants.py), so no
evaluation clip is ever trained on. Clip ``i`` of master seed ``s`` is the ``i``-th
child of ``SeedSequence(s)`` (``synth.generate_clips``); its source id is
``'synth:seed=<s>/<i>'``.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import os
from collections import Counter
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

import numpy as np
import torch
from tqdm.auto import tqdm

from handmotion import __version__
from handmotion.constants import CLIP_LENGTH, EVAL_SEED_BASE, PRIOR_FPS, TRAJECTORY_CLIP_STRIDE, TRAJECTORY_SPEEDS
from handmotion.geometry.rotations import axis_angle_to_rotmat, geodesic_distance
from handmotion.hand.joints import HAND_POSE_JOINT_NAMES
from handmotion.hand.mano import load_hand_model
from handmotion.motion.clipset import SPLITS, ClipSet, source_kind
from handmotion.motion.datasets.amass import DEFAULT_SUBSETS, iter_amass
from handmotion.motion.datasets.grab import iter_grab
from handmotion.motion.datasets.trajectories import LEAP_VALIDATION_RECORDINGS, load_joint_trajectory, trajectory_to_motion
from handmotion.motion.ik import IKConfig
from handmotion.motion.motion import HandMotion
from handmotion.motion.synth import generate_clips
from handmotion.provenance import command_line

logger = logging.getLogger(__name__)

TRAINING_SEEDS = range(0, 10**6)
MOCAP_KINDS = ("amass", "grab")
ZERO_GLOBAL_MOTION_KINDS = ("amass",)  # global_orient / transl are zeros for these (datasets.amass)


def mocap_sequence_key(source: str) -> str:
    """The take a motion-capture source id refers to, across datasets:
    ``'amass:GRAB/s1/x'`` and ``'grab:s1/x'`` both give ``'GRAB/s1/x'``."""
    kind, name = source.split(":", 1)
    return f"GRAB/{name}" if kind == "grab" else name


def random_val_keys(keys: Sequence[str], val_fraction: float, seed: int, group: int) -> set[str]:
    """A seeded random ``val_fraction`` of the distinct ``keys`` (at least one when the
    fraction is positive and there are two or more keys). ``group`` makes the draw of
    each source group independent."""
    unique = sorted(set(keys))
    n_val = int(round(val_fraction * len(unique)))
    if val_fraction > 0 and len(unique) >= 2:
        n_val = min(max(n_val, 1), len(unique) - 1)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(group)]))
    return {unique[i] for i in rng.permutation(len(unique))[:n_val]}


def _trajectory_motions(folder: Path, hand_model: Any, ik_config: IKConfig | None, progress: bool) -> Iterator[HandMotion]:
    """IK-fitted motions of the trajectories in ``folder``; folder errors raise at the call."""
    if not folder.is_dir():
        raise FileNotFoundError(f"trajectory folder not found: {folder}")
    files = sorted(folder.glob("*.npz"))
    if not files:
        raise FileNotFoundError(f"no .npz joint trajectories in {folder}")
    model = load_hand_model("openhand", side="right") if hand_model is None else hand_model

    def motions() -> Iterator[HandMotion]:
        for path in tqdm(files, desc="IK on trajectories", unit="track", disable=not progress):
            yield trajectory_to_motion(load_joint_trajectory(path), model, ik_config)

    return motions()


def _synth_motions(n_synth: int, synth_seed: int) -> list[HandMotion]:
    if int(synth_seed) not in TRAINING_SEEDS:
        raise ValueError(f"synth_seed {synth_seed} is outside the training seed range 0..{TRAINING_SEEDS.stop - 1}; "
                         f"seeds >= {EVAL_SEED_BASE} are reserved for evaluation")
    logger.info("generating %d clips from master seed %d", n_synth, synth_seed)
    clips = generate_clips(int(n_synth), seed=int(synth_seed), num_frames=CLIP_LENGTH, fps=PRIOR_FPS)
    return [m.replace(meta={**m.meta, "source": f"synth:seed={int(synth_seed)}/{i}"}) for i, m in enumerate(clips)]


def prepare_clipset(
    out_path: str | os.PathLike,
    amass_dir: str | os.PathLike | None = None,
    amass_subsets: Sequence[str] = DEFAULT_SUBSETS,
    grab_dir: str | os.PathLike | None = None,
    trajectories_dir: str | os.PathLike | None = None,
    n_synth: int = 0,
    synth_seed: int = 0,
    val_fraction: float = 0.1,
    seed: int = 0,
    progress: bool = True,
    *,
    trajectory_clip_stride: int = TRAJECTORY_CLIP_STRIDE,
    trajectory_speeds: Sequence[float] = TRAJECTORY_SPEEDS,
    hand_model: Any = None,
    ik_config: IKConfig | None = None,
) -> ClipSet:
    """Build the clip set from the given sources (module docstring), write it to
    ``out_path`` atomically and return it.

    ``trajectory_speeds``: playback speeds the trajectories are cut at (positive,
    distinct; 1 = as recorded). ``hand_model``: the right hand model the trajectories are
    fitted with (default: the built-in openhand); ``ik_config``: the IK settings (default:
    IKConfig()). Raises ValueError when no source is given or no clip results.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction}")
    if n_synth < 0 or trajectory_clip_stride < 1:
        raise ValueError(f"n_synth must be >= 0 and trajectory_clip_stride >= 1, got {n_synth}, {trajectory_clip_stride}")
    speeds = tuple(float(v) for v in trajectory_speeds)
    if not speeds or not all(v > 0 for v in speeds) or len(set(speeds)) != len(speeds):
        raise ValueError(f"trajectory_speeds must be distinct positive numbers, got {list(trajectory_speeds)}")
    if amass_dir is None and grab_dir is None and trajectories_dir is None and n_synth == 0:
        raise ValueError("no motion source: give an AMASS folder, a GRAB folder, a trajectory folder or n_synth > 0")
    out_path = Path(out_path)
    if not out_path.parent.is_dir():
        raise FileNotFoundError(f"cannot write {out_path}: folder {out_path.parent} does not exist")

    streams: list[Iterable[HandMotion]] = []
    if amass_dir is not None:
        streams.append(iter_amass(amass_dir, amass_subsets, progress=progress))
    if grab_dir is not None:
        streams.append(iter_grab(grab_dir, progress=progress))
    if trajectories_dir is not None:
        streams.append(_trajectory_motions(Path(trajectories_dir), hand_model, ik_config, progress))
    synth = [] if n_synth == 0 else _synth_motions(n_synth, synth_seed)

    clips: list[HandMotion] = []
    skipped_short: list[str] = []
    read_sources: set[str] = set()
    for motion in itertools.chain.from_iterable(streams):  # cut as they come: only the clips stay in memory
        read_sources.add(motion.meta["source"])
        if source_kind(motion.meta["source"]) in MOCAP_KINDS:
            cut = [c.to(torch.float32) for c in motion.clips(CLIP_LENGTH)]
        else:
            cut = [c.to(torch.float32) for v in speeds for c in motion.retimed(v).clips(CLIP_LENGTH, trajectory_clip_stride)]
        if not cut:
            skipped_short.append(motion.meta["source"])
        clips += cut
    clips += synth
    if not clips:
        raise ValueError(f"no clip of {CLIP_LENGTH} frames could be cut from the sources "
                         f"({len(skipped_short)} sequences were shorter than {CLIP_LENGTH / PRIOR_FPS:.1f} s)")
    sources = [c.meta["source"] for c in clips]
    splits = _assign_splits(sources, val_fraction, seed, read_sources)

    traj_stems = {s.split(":", 1)[1] for s in read_sources if source_kind(s) not in MOCAP_KINDS}
    meta = {
        "builder": "handmotion.motion.prepare.prepare_clipset",
        "command": command_line(),
        "args": {
            "amass_dir": None if amass_dir is None else str(amass_dir), "amass_subsets": list(amass_subsets),
            "grab_dir": None if grab_dir is None else str(grab_dir),
            "trajectories_dir": None if trajectories_dir is None else str(trajectories_dir),
            "n_synth": int(n_synth), "synth_seed": int(synth_seed), "val_fraction": float(val_fraction),
            "seed": int(seed), "trajectory_clip_stride": int(trajectory_clip_stride),
            "trajectory_speeds": list(speeds), "ik_config": dataclasses.asdict(ik_config) if ik_config is not None else None,
        },
        "package_version": __version__,
        "clip_length": CLIP_LENGTH, "fps": PRIOR_FPS,
        "clip_strides": {"mocap": CLIP_LENGTH, "trajectories": int(trajectory_clip_stride), "synth": CLIP_LENGTH},
        "counts": _counts(sources, splits),
        "skipped_short": sorted(set(skipped_short)),
        "zero_global_motion_kinds": list(ZERO_GLOBAL_MOTION_KINDS),
        "leap_validation_recordings": sorted(traj_stems & set(LEAP_VALIDATION_RECORDINGS)),
        "seed_convention": {"training": [TRAINING_SEEDS.start, TRAINING_SEEDS.stop - 1], "evaluation_min": EVAL_SEED_BASE},
    }
    clipset = ClipSet.from_motions(clips, sources, splits, meta=meta)
    clipset.save(out_path)
    logger.info("wrote %d clips (%s) to %s", len(clipset), dict(Counter(splits)), out_path)
    return clipset


def _assign_splits(sources: Sequence[str], val_fraction: float, seed: int, read_sources: set[str]) -> list[str]:
    """'train' / 'val' per clip from its source id (module docstring). ``read_sources``:
    every sequence read, with or without clips (a trajectory folder follows the fixed
    validation list when it holds any listed recording, long enough for a clip or not)."""
    kinds = [source_kind(s) for s in sources]
    val: set[str] = set()
    mocap = [s for s, k in zip(sources, kinds) if k in MOCAP_KINDS]
    val_keys = random_val_keys([mocap_sequence_key(s) for s in mocap], val_fraction, seed, group=0)
    val |= {s for s in mocap if mocap_sequence_key(s) in val_keys}
    val |= random_val_keys([s for s, k in zip(sources, kinds) if k == "synth"], val_fraction, seed, group=1)
    for group, kind in enumerate(sorted(set(kinds) - set(MOCAP_KINDS) - {"synth"}), start=2):
        traj = [s for s, k in zip(sources, kinds) if k == kind]
        stems = {s.split(":", 1)[1] for s in read_sources if source_kind(s) == kind}
        if stems & set(LEAP_VALIDATION_RECORDINGS):
            val |= {s for s in traj if s.split(":", 1)[1] in LEAP_VALIDATION_RECORDINGS}
        else:
            val |= random_val_keys(traj, val_fraction, seed, group=group)
    return ["val" if s in val else "train" for s in sources]


def _counts(sources: Sequence[str], splits: Sequence[str]) -> dict[str, dict[str, dict[str, int]]]:
    """{kind: {split: {"clips": n, "sources": n}}}."""
    out: dict[str, dict[str, dict[str, int]]] = {}
    for kind in sorted({source_kind(s) for s in sources}):
        out[kind] = {}
        for split in SPLITS:
            chosen = [s for s, sp in zip(sources, splits) if sp == split and source_kind(s) == kind]
            out[kind][split] = {"clips": len(chosen), "sources": len(set(chosen))}
    return out


def clipset_stats(path: str | os.PathLike) -> dict[str, Any]:
    """Summary of a clip set file: clip/source/frame/second counts per source kind and
    split, and pose statistics (per-joint rotation angle from the flat hand, degrees;
    mean angular speed, degrees per second)."""
    clipset = ClipSet.load(path)
    N, L = len(clipset), clipset.clip_length
    counts = _counts(clipset.source.tolist(), clipset.split.tolist())
    for per_split in counts.values():
        for entry in per_split.values():
            entry["frames"] = entry["clips"] * L
            entry["seconds"] = entry["frames"] / clipset.fps
    pose = clipset.hand_pose.double()
    angle_deg = torch.rad2deg(pose.norm(dim=-1))  # (N, L, 15)
    if L >= 2:
        R = axis_angle_to_rotmat(pose)
        speed = torch.rad2deg(geodesic_distance(R[:, 1:], R[:, :-1])) * clipset.fps  # (N, L-1, 15)
        mean_speed = speed.mean(dim=(0, 1)) if N else torch.zeros(15, dtype=torch.float64)
    else:
        mean_speed = torch.zeros(15, dtype=torch.float64)
    flat = angle_deg.reshape(-1, 15)
    per_joint = {
        name: {
            "mean_angle_deg": float(flat[:, j].mean()) if N else 0.0,
            "std_angle_deg": float(flat[:, j].std(unbiased=False)) if N else 0.0,
            "max_angle_deg": float(flat[:, j].max()) if N else 0.0,
            "mean_speed_deg_s": float(mean_speed[j]),
        }
        for j, name in enumerate(HAND_POSE_JOINT_NAMES)
    }
    return {
        "path": str(path), "clips": N, "clip_length": L, "fps": clipset.fps,
        "frames": N * L, "seconds": N * L / clipset.fps,
        "splits": {split: int((clipset.split == split).sum()) for split in SPLITS},
        "by_kind": counts,
        "pose": {
            "mean_angle_deg": float(flat.mean()) if N else 0.0,
            "mean_speed_deg_s": float(mean_speed.mean()),
            "per_joint": per_joint,
        },
        "meta": {k: clipset.meta[k] for k in ("builder", "package_version", "args", "skipped_short") if k in clipset.meta},
    }


def format_stats(stats: dict[str, Any]) -> str:
    """A readable multi-line summary of ``clipset_stats``."""
    lines = [
        f"clip set {stats['path']}: {stats['clips']} clips x {stats['clip_length']} frames at {stats['fps']:g} fps "
        f"({stats['frames']} frames, {stats['seconds']:.1f} s); "
        + ", ".join(f"{split} {n}" for split, n in stats["splits"].items()),
        "",
        f"{'kind':<10}{'split':<7}{'clips':>8}{'sources':>9}{'frames':>10}{'seconds':>10}",
    ]
    for kind, per_split in stats["by_kind"].items():
        for split, e in per_split.items():
            lines.append(f"{kind:<10}{split:<7}{e['clips']:>8}{e['sources']:>9}{e['frames']:>10}{e['seconds']:>10.1f}")
    pose = stats["pose"]
    lines += [
        "",
        f"pose: mean joint angle from the flat hand {pose['mean_angle_deg']:.1f} deg, mean angular speed {pose['mean_speed_deg_s']:.1f} deg/s",
        f"{'joint':<10}{'mean deg':>10}{'std deg':>10}{'max deg':>10}{'deg/s':>10}",
    ]
    for name, j in pose["per_joint"].items():
        lines.append(f"{name:<10}{j['mean_angle_deg']:>10.1f}{j['std_angle_deg']:>10.1f}{j['max_angle_deg']:>10.1f}{j['mean_speed_deg_s']:>10.1f}")
    skipped = stats.get("meta", {}).get("skipped_short")
    if skipped:
        lines += ["", f"{len(skipped)} sequences were shorter than one clip and skipped"]
    return "\n".join(lines)
