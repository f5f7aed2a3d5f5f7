"""Running the benchmark's rows: every method of fit/methods.py's table fitted to every
evaluation sequence, metrics pooled over sequences.

Evaluation choices: a method whose record scores ``"estimated"`` frames (the
per-frame row: no answer without a detection) is evaluated only on frames with a
per-frame estimate (its accelerations only where three consecutive frames have one);
every other row on every frame with ground truth. Metrics are pooled over every valid
entry of every sequence (sequences are padded with masked frames, so accelerations
never span two sequences). Vertex metrics use every ``vertex_stride``-th frame: exact
F-scores over 2,876 openhand vertices cost ~0.3 s per frame on one CPU core.
"""

from __future__ import annotations

import os
import time
import logging
from typing import Any, Sequence

import torch
from tqdm.auto import tqdm

from handmotion.evaluate.metrics import WRIST, evaluate_motion, finite_or_none
from handmotion.evaluate.protocols import EvalSequence
from handmotion.fit.config import FitConfig, preset
from handmotion.fit.methods import get_method

log = logging.getLogger(__name__)


def method_configs(preset_name: str, methods: Sequence[str], seed: int,
                   iterations: tuple[int, int] | None = None) -> dict[str, FitConfig]:
    """One FitConfig per method: ``preset(preset_name, method, seed, iterations)``, whose
    stages are exactly what runs for that row."""
    return {m: preset(preset_name, method=m, seed=seed, iterations=iterations) for m in methods}


def prior_spec(method: str, priors: dict[str, Any] | None = None) -> Any:
    """What a prior-based row fits with: ``priors[method]`` (a MotionPrior or a
    ``load_prior`` spec) or its record's prior."""
    return (priors or {}).get(method, get_method(method).prior)


def load_method_priors(methods: Sequence[str], priors: dict[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, str]]:
    """The prior of every prior-based method (``prior_spec``). Returns (loaded, skipped
    reasons)."""
    from handmotion.prior.loading import load_prior

    loaded, skipped = {}, {}
    for method in methods:
        if not get_method(method).uses_prior:
            continue
        spec = prior_spec(method, priors)
        try:
            loaded[method] = load_prior(spec) if isinstance(spec, (str, os.PathLike)) else spec
        except FileNotFoundError as exc:
            skipped[method] = f"prior {str(spec)!r} not found"
            log.warning("benchmark: skipping %s: %s", method, exc)
    return loaded, skipped


def prior_name(spec: Any, prior: Any) -> str:
    """How a row's prior is recorded: its load_prior spec, or the class of a passed-in prior."""
    return str(spec) if isinstance(spec, (str, os.PathLike)) else type(prior).__name__


def _padded(tensors: Sequence[torch.Tensor], length: int) -> torch.Tensor:
    return torch.stack([torch.cat([t, t.new_zeros(length - t.shape[0], *t.shape[1:])]) for t in tensors])


def pooled_joint_metrics(
    preds: Sequence[torch.Tensor], gts: Sequence[torch.Tensor], masks: Sequence[torch.Tensor],
    joint_masks: Sequence[torch.Tensor | None] | None = None, root: int = WRIST,
) -> dict[str, float]:
    """evaluate_motion pooled over sequences of different lengths: (T_i, 21, 3) metres
    each, frame masks (T_i,), optional joint masks (T_i, 21); padded with masked frames."""
    T = max(p.shape[0] for p in preds)
    jm = None
    if joint_masks is not None:
        jm = _padded([torch.ones(p.shape[:2], dtype=torch.bool) if m is None else m for p, m in zip(preds, joint_masks)], T)
    return evaluate_motion(_padded(preds, T), _padded(gts, T), mask=_padded(masks, T), joint_mask=jm, root=root)


def _vertices_at(motion, model, frames: torch.Tensor) -> torch.Tensor:
    m = motion.to(torch.float64)
    with torch.no_grad():
        return model(
            global_orient=m.global_orient[frames], hand_pose=m.hand_pose[frames],
            betas=m.betas.expand(len(frames), -1), transl=m.transl[frames],
        ).vertices.to(torch.float64)


def evaluate_rows(
    sequences: Sequence[EvalSequence], models: dict[str, Any], configs: dict[str, FitConfig],
    priors: dict[str, Any], skipped: dict[str, str], vertex_stride: int = 30, progress: bool = True,
    desc: str = "benchmark",
) -> dict[str, dict[str, Any]]:
    """Fit every sequence with every method of ``configs`` (method -> FitConfig, in row
    order; ``method_configs``) and pool the metrics.

    ``models``: hand model per side ('right' is required: the fitter's model).
    Sequences with a ``gt_motion`` also get vertex metrics, on every
    ``vertex_stride``-th frame.

    Returns per method: ``{"label", "metrics": {...} (vs the main ground truth),
    "extra": {name: metrics}, "per_sequence": [...], "seconds"}`` or ``{"label",
    "skipped": reason}``.
    """
    from handmotion.fit import fit

    out: dict[str, dict[str, Any]] = {}
    todo = [m for m in configs if m not in skipped]
    bar = tqdm(total=len(todo) * len(sequences), desc=desc, disable=not progress)
    for method, config in configs.items():
        record = get_method(method)
        if method in skipped:
            out[method] = {"label": record.label, "skipped": skipped[method]}
            continue
        acc: dict[str, list] = {"pred": [], "gt": [], "mask": [], "jmask": [], "pv": [], "gv": [], "vmask": []}
        extra_acc: dict[str, dict[str, list]] = {}
        per_sequence, seconds = [], 0.0
        for seq in sequences:
            bar.set_postfix_str(f"{method} {seq.name}")
            t0 = time.perf_counter()
            result = fit(seq.observations, prior=priors.get(method), config=config, model=models["right"])
            dt = time.perf_counter() - t0
            seconds += dt
            model = models[result.motion.side]
            with torch.no_grad():
                joints = result.motion.joints(model).to(torch.float64)
            mask = seq.gt_mask.clone()
            if record.scored_frames == "estimated":  # no answer without an estimate: evaluate where there is one
                mask &= result.init.present
            metrics = evaluate_motion(joints, seq.gt_joints, mask=mask, joint_mask=seq.gt_joint_mask)
            for key, value in (("pred", joints), ("gt", seq.gt_joints), ("mask", mask), ("jmask", seq.gt_joint_mask)):
                acc[key].append(value)
            entry = {"sequence": seq.name, "seconds": dt, "evaluated_frames": int(mask.sum()), **finite_or_none(metrics)}
            if seq.gt_motion is not None:
                frames = torch.arange(0, joints.shape[0], vertex_stride)
                acc["pv"].append(_vertices_at(result.motion, model, frames))
                acc["gv"].append(_vertices_at(seq.gt_motion, model, frames))
                acc["vmask"].append(mask[frames])
            for name, (gt, jm, root) in seq.extra_gt.items():
                e = extra_acc.setdefault(name, {"pred": [], "gt": [], "mask": [], "jmask": [], "root": root})
                for key, value in (("pred", joints), ("gt", gt), ("mask", mask), ("jmask", jm)):
                    e[key].append(value)
                entry[f"vs {name}"] = finite_or_none(evaluate_motion(joints, gt, mask=mask, joint_mask=jm, root=root))
            entry["stages"] = {s.name: {k: v for k, v in s.final.items()} for s in result.stages}
            per_sequence.append(entry)
            bar.update(1)
        jmasks = acc["jmask"] if any(m is not None for m in acc["jmask"]) else None
        metrics = pooled_joint_metrics(acc["pred"], acc["gt"], acc["mask"], jmasks)
        if acc["pv"]:
            pv, gv, vm = torch.cat(acc["pv"])[None], torch.cat(acc["gv"])[None], torch.cat(acc["vmask"])[None]
            pj = torch.zeros(pv.shape[:2] + (21, 3), dtype=pv.dtype)  # joints unused here
            vertex = evaluate_motion(pj, pj, pv, gv, mask=vm)
            metrics.update({k: vertex[k] for k in ("PA-MPVPE", "F@5", "F@15")})
        extra = {
            name: finite_or_none(pooled_joint_metrics(e["pred"], e["gt"], e["mask"], e["jmask"], root=e["root"]))
            for name, e in extra_acc.items()
        }
        out[method] = {"label": record.label, "metrics": finite_or_none(metrics), "extra": extra,
                       "per_sequence": per_sequence, "seconds": seconds}
    bar.close()
    return out
