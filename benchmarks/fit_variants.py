"""Building fit-config variants for the tuning scripts (real_motion_diagnostics.py,
rendered_tuning.py, video_tuning.py): one stage's or every stage's loss weights,
iterations or learning-rate schedule replaced, and the ``--variants`` name filter."""

from __future__ import annotations

import dataclasses
from typing import Sequence, TypeVar

from handmotion.fit.methods import without_residual

T = TypeVar("T")


def replace_stage(config, name: str | None = None, iterations: int | None = None, **weights):
    """``config`` with the stage called ``name`` (None: every stage) given other
    ``iterations`` and/or loss ``weights`` (LossWeights fields)."""
    stages = tuple(
        dataclasses.replace(s, iterations=s.iterations if iterations is None else iterations,
                            weights=dataclasses.replace(s.weights, **weights)) if name in (None, s.name) else s
        for s in config.stages)
    return dataclasses.replace(config, stages=stages)


def replace_schedule(config, **schedule):
    """``config`` with these learning-rate schedule fields (StageConfig's ``lr``,
    ``lr_step``, ``lr_gamma``, ``lr_anneal``, ``lr_warmup``) in every stage."""
    return dataclasses.replace(config, stages=tuple(dataclasses.replace(s, **schedule) for s in config.stages))


def with_residual(config, weight: float, smooth: float, stage: str = "stage2"):
    """``config`` whose ``stage`` frees the per-frame pose residual on the decoded pose,
    held by |r|^2 (``weight``) and its velocity (``smooth``); both 0 and no variable:
    without it."""
    if not (weight or smooth):
        return dataclasses.replace(config, stages=tuple(without_residual(s) if s.name == stage else s for s in config.stages))
    stages = tuple(dataclasses.replace(s, variables=without_residual(s).variables + ("pose_residual",)) if s.name == stage
                   else s for s in config.stages)
    return replace_stage(dataclasses.replace(config, stages=stages), stage, residual=weight, residual_smooth=smooth)


#: (size, velocity) weights of the pose residual the tuning scripts try on the 3D weight 3e5.
RESIDUAL_WEIGHTS = ((10.0, 0.0), (10.0, 0.3), (10.0, 1.0), (100.0, 1.0), (10.0, 3.0), (10.0, 10.0), (3.0, 3.0), (10.0, 30.0))


def residual_variants(base, prefix: str = "", extra: tuple = ()) -> dict:
    """The pose residual's variants of the shipped ``base`` (size 10, velocity 3, 3D weight
    1e5): the default before it (none, 3D 3e5), ``RESIDUAL_WEIGHTS`` and ``extra`` on the 3D
    weight 3e5, velocity 10 and lighter residuals on 1e5, and the prior's decode over gaps
    (``FitConfig.gap_pose`` "fitted"; the base returns SLERP); names start with ``prefix``."""
    before = replace_stage(base, "stage2", landmarks3d=3e5)
    out = {f"{prefix}without the pose residual, 3D weight 3e5 (the default before the residual)": with_residual(before, 0.0, 0.0)}
    for w, ws in extra + RESIDUAL_WEIGHTS:
        out[f"{prefix}pose residual {w:g}, smoothness {ws:g}, 3D weight 3e5"] = with_residual(before, w, ws)
    out[f"{prefix}pose residual 10, smoothness 10, 3D weight 1e5"] = with_residual(base, 10.0, 10.0)
    for w, ws in ((3.0, 3.0), (1.0, 1.0)):
        out[f"{prefix}pose residual {w:g}, smoothness {ws:g}, 3D weight 1e5"] = with_residual(base, w, ws)
    out[f"{prefix}gap pose: the fitted pose (decoded by the prior, the paper's)"] = dataclasses.replace(base, gap_pose="fitted")
    return out


#: (lo, hi) ramps of the detector's handedness certainty the tuning scripts try (FitConfig.handedness_ramp).
HANDEDNESS_RAMPS = ((0.5, 0.9), (0.6, 0.9), (0.5, 0.75))


def handedness_variants(base) -> dict:
    """``base`` without the handedness ramp (the default before it) and with each of
    ``HANDEDNESS_RAMPS``."""
    out = {"handedness certainty ramp off (the default before it)": dataclasses.replace(base, handedness_ramp=None)}
    out.update({f"handedness certainty ramp {lo:g} -> {hi:g}": dataclasses.replace(base, handedness_ramp=(lo, hi))
                for lo, hi in HANDEDNESS_RAMPS})
    return out


#: ``FitConfig.kp2d_reference_px`` values the tuning scripts try (hand sizes in pixels).
KP2D_REFERENCE_PX = (150.0, 250.0, 350.0)  # 250: the default


def kp2d_reference_variants(base) -> dict:
    """``base`` with its 2D weights in image pixels (the default before), held for hands
    of each of ``KP2D_REFERENCE_PX`` pixels and weighed up for smaller ones, and per hand
    size both ways (larger hands lighter, ``FitConfig.kp2d_reference_lightens``)."""
    out = {"2D weight in image pixels (the default before)": dataclasses.replace(base, kp2d_reference_px=None)}
    out.update({f"2D weight up for hands under {s:g} px": dataclasses.replace(base, kp2d_reference_px=s)
                for s in KP2D_REFERENCE_PX})
    out.update({f"2D weight per hand size, held for a {s:g} px hand": dataclasses.replace(
        base, kp2d_reference_px=s, kp2d_reference_lightens=True) for s in KP2D_REFERENCE_PX})
    return out


#: ``FitConfig.gap_transl_accel`` values the tuning scripts try (the stages' weight is 0.1;
#: 3: the default).
GAP_TRANSL_ACCEL = (0.3, 1.0, 3.0, 10.0, 30.0)


def gap_root_variants(base) -> dict:
    """``base`` with the root over frames without evidence left to Adam (the default
    before), solved exactly (``FitConfig.solve_gap_root``), and solved with each of
    ``GAP_TRANSL_ACCEL`` as its acceleration weight (``FitConfig.gap_transl_accel``)."""
    out = {"root over gaps left to Adam (the default before)": dataclasses.replace(base, solve_gap_root=False),
           "root over gaps solved, at the stages' acceleration weight": dataclasses.replace(
               base, solve_gap_root=True, gap_transl_accel=None)}
    for w in GAP_TRANSL_ACCEL:
        out[f"root over gaps solved, gap acceleration weight {w:g}"] = dataclasses.replace(
            base, solve_gap_root=True, gap_transl_accel=w)
    return out


#: ``FitConfig.gap_anchor_fraction`` values the tuning scripts try.
GAP_ANCHOR_FRACTIONS = (0.25, 0.5, 0.75, 0.9, 1.0, 1.25)


def gap_anchor_variants(base) -> dict:
    """``base`` with every frame with evidence anchoring the SLERP of the pose over gaps
    (the default before), and with weak frames (under ``GAP_ANCHOR_FRACTIONS`` of the
    track's median summed confidence) filled by it (``FitConfig.gap_anchor_fraction``)."""
    out = {"gap pose anchored on every frame with evidence (the default before)": dataclasses.replace(
        base, gap_anchor_fraction=None)}
    out.update({f"gap pose anchored on frames of at least {f:g} x the median confidence": dataclasses.replace(
        base, gap_anchor_fraction=f) for f in GAP_ANCHOR_FRACTIONS})
    return out


#: ``FitConfig.gap_root_fraction`` values the tuning scripts try.
GAP_ROOT_FRACTIONS = (0.1, 0.25, 0.5, 0.75)


def gap_root_weak_variants(base) -> dict:
    """``base`` with the root solved over frames without evidence only (the default) and
    over the frames of weak evidence too, under each of ``GAP_ROOT_FRACTIONS`` of the
    track's median summed confidence (``FitConfig.gap_root_fraction``)."""
    out = {"root solved over frames without evidence only (the default)": dataclasses.replace(
        base, gap_root_fraction=None)}
    out.update({f"root solved over frames under {f:g} x the median confidence too": dataclasses.replace(
        base, gap_root_fraction=f) for f in GAP_ROOT_FRACTIONS})
    return out


#: ``StageConfig.lr_anneal`` and ``lr_warmup`` fractions the tuning scripts try (every stage).
LR_ANNEAL_FRACTIONS = (0.1, 0.2, 0.33, 0.5)
LR_WARMUP_FRACTIONS = (0.05, 0.1, 0.2)


def lr_schedule_variants(base) -> dict:
    """``base`` with every stage's learning rate falling linearly towards zero over its
    last ``LR_ANNEAL_FRACTIONS`` of iterations (``StageConfig.lr_anneal``) and rising
    linearly over its first ``LR_WARMUP_FRACTIONS`` (``lr_warmup``), each ramp also off
    (the default before)."""
    out = {"learning rate not annealed (the default before)": replace_schedule(base, lr_anneal=0.0)}
    out.update({f"learning rate annealed over the last {f:g} of each stage": replace_schedule(base, lr_anneal=f)
                for f in LR_ANNEAL_FRACTIONS})
    out["learning rate without warmup (the default before)"] = replace_schedule(base, lr_warmup=0.0)
    out.update({f"learning rate warmed up over the first {f:g} of each stage": replace_schedule(base, lr_warmup=f)
                for f in LR_WARMUP_FRACTIONS})
    return out


#: Stage-2 prior weights the tuning scripts try (3: the default's).
PRIOR_WEIGHTS = (1.0, 10.0, 30.0, 100.0)


def prior_weight_variants(base) -> dict:
    """``base`` with each of ``PRIOR_WEIGHTS`` as stage 2's prior weight."""
    return {f"stage-2 prior weight {w:g}": replace_stage(base, "stage2", prior=w) for w in PRIOR_WEIGHTS}


#: ``FitConfig.init_shape_sd_m`` values the tuning scripts try (metres).
INIT_SHAPE_SD_M = (0.0055, 0.01)


def init_shape_variants(base) -> dict:
    """``base`` with the initial IK's own shape fit (None) and with the shape from noise-
    corrected bone lengths under a prior of each of ``INIT_SHAPE_SD_M``."""
    out = {"initial shape: the IK's own fit": dataclasses.replace(base, init_shape_sd_m=None)}
    out.update({f"initial shape from debiased bone lengths, {1000 * s:g} mm": dataclasses.replace(
        base, init_shape_sd_m=s) for s in INIT_SHAPE_SD_M})
    return out


#: ``FitConfig.init_ik_sweeps`` values the tuning scripts try.
INIT_IK_SWEEPS = (3, 6, 12)


def init_ik_variants(base) -> dict:
    """``base`` with the initial IK's own warm starts (None) and with each of
    ``INIT_IK_SWEEPS`` sweeps restarting every frame from its neighbours either side."""
    out = {"initial IK: its own warm starts": dataclasses.replace(base, init_ik_sweeps=None)}
    out.update({f"initial IK: {n} sweeps from the neighbours": dataclasses.replace(base, init_ik_sweeps=n)
                for n in INIT_IK_SWEEPS})
    return out


#: Stage-2 orientation data weights (the pull to the initial estimate's orientation; the
#: default's 10) and orientation smoothness weights (the default's 1) the tuning scripts try.
ORIENT_WEIGHTS = (3.0, 1.0, 0.0)
ORIENT_SMOOTH_WEIGHTS = (3.0, 10.0)


def orientation_variants(base) -> dict:
    """``base`` with each of ``ORIENT_WEIGHTS`` as stage 2's orientation data weight and
    each of ``ORIENT_SMOOTH_WEIGHTS`` as its orientation smoothness weight."""
    out = {f"stage-2 orientation data weight {w:g}": replace_stage(base, "stage2", orient=w) for w in ORIENT_WEIGHTS}
    out.update({f"stage-2 orientation smoothness {w:g}": replace_stage(base, "stage2", orient_smooth=w)
                for w in ORIENT_SMOOTH_WEIGHTS})
    return out


#: Stage-2 acceleration weights the tuning scripts try, each term alone (the default has
#: both: ``DEFAULT_ORIENT_ACCEL_WEIGHT`` and ``DEFAULT_RESIDUAL_ACCEL_WEIGHT``): of the hand's
#: orientation (rad^2/s^4) and of the pose residual (rad^2/s^4, summed over joints).
ORIENT_ACCEL_WEIGHTS = (3e-4, 1e-3, 3e-3, 1e-2)
RESIDUAL_ACCEL_WEIGHTS = (3e-3, 1e-2, 3e-2, 1e-1)


def acceleration_variants(base) -> dict:
    """``base`` without stage 2's acceleration terms, and with each of
    ``ORIENT_ACCEL_WEIGHTS`` as its orientation's alone and each of
    ``RESIDUAL_ACCEL_WEIGHTS`` as its pose residual's alone."""
    out = {"stage-2 without acceleration terms (the default before)": replace_stage(
        base, "stage2", orient_accel=0.0, residual_accel=0.0)}
    out.update({f"stage-2 orientation acceleration {w:g} alone": replace_stage(
        base, "stage2", orient_accel=w, residual_accel=0.0) for w in ORIENT_ACCEL_WEIGHTS})
    out.update({f"stage-2 residual acceleration {w:g} alone": replace_stage(
        base, "stage2", orient_accel=0.0, residual_accel=w) for w in RESIDUAL_ACCEL_WEIGHTS})
    return out


#: ``FitConfig.gap_orient_accel`` values the tuning scripts try (against the stages'
#: velocity weight of 1: the time over which the hand keeps its angular velocity into a gap
#: is about their square root, in seconds; 0.1: the default).
GAP_ORIENT_ACCEL = (0.1, 0.3, 1.0, 3.0, 10.0)


def gap_orientation_variants(base) -> dict:
    """``base`` with SLERP of the orientation over gaps (the default before) and with
    each of ``GAP_ORIENT_ACCEL`` as the acceleration weight of its solve there
    (``FitConfig.gap_orient_accel``)."""
    out = {"gap orientation by SLERP (the default before)": dataclasses.replace(base, gap_orient_accel=0.0)}
    out.update({f"gap orientation acceleration {w:g}": dataclasses.replace(base, gap_orient_accel=w)
                for w in GAP_ORIENT_ACCEL})
    return out


#: Stage 2's ``pose_accel`` weights the tuning scripts try (the local pose's acceleration,
#: decoded pose times residual, averaged over joints; 3e-3: the default).
POSE_ACCEL_WEIGHTS = (3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 0.1)


def pose_acceleration_variants(base) -> dict:
    """``base`` without stage 2's acceleration term of the whole local pose
    (``LossWeights.pose_accel``) and with each of ``POSE_ACCEL_WEIGHTS`` as its weight."""
    out = {"stage-2 without pose acceleration (the default before)": replace_stage(base, "stage2", pose_accel=0.0)}
    out.update({f"stage-2 pose acceleration {w:g}": replace_stage(base, "stage2", pose_accel=w)
                for w in POSE_ACCEL_WEIGHTS})
    return out


def shared_variants(base) -> dict:
    """The families every tuning script runs on ``base``: the 2D weight by hand size, the
    root and the weak frames over gaps, the learning-rate schedule, the stage-2 prior
    weight, the initial shape, the initial IK's warm sweeps, stage 2's orientation terms, its
    acceleration terms, the orientation over gaps, the local pose's acceleration."""
    out: dict = {}
    for family in (kp2d_reference_variants, gap_root_variants, gap_root_weak_variants, gap_anchor_variants, lr_schedule_variants,
                   prior_weight_variants, init_shape_variants, init_ik_variants, orientation_variants,
                   acceleration_variants, gap_orientation_variants, pose_acceleration_variants):
        out.update(family(base))
    return out


def pick(variants: dict[str, T], patterns: Sequence[str] | None) -> dict[str, T]:
    """The variants whose name contains one of ``patterns`` (None: all of them)."""
    return {k: v for k, v in variants.items() if patterns is None or any(p in k for p in patterns)}
