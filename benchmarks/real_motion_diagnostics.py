"""Diagnostics of the real-motion fixed point (issue 12): where does the fit lose accuracy
against its own per-frame initialisation on real motion?

Training split only (recordings the shipped prior was trained on; the reporting split is
``LEAP_VALIDATION_RECORDINGS``). Each variant changes one thing of a row's ``default``
fit; printed: PA-MPJPE (all frames, inside gaps) and RA-ACC against the recorded joints.

    PYTHONPATH=src python benchmarks/real_motion_diagnostics.py                # exact evidence
    PYTHONPATH=src python benchmarks/real_motion_diagnostics.py --noisy --seconds 3 \\
        --names grab__right_12 flapping__left_23                               # the protocol's detector
    PYTHONPATH=src python benchmarks/real_motion_diagnostics.py --noisy --seconds 4 --training-split \\
        --methods hmp --variants "scale" "default" "smoothness"               # the 3D term's scale
    PYTHONPATH=src python benchmarks/real_motion_diagnostics.py --noisy exact-2d --seconds 4 \\
        --training-split --methods hmp --variants "hmp default"               # one error source removed
    PYTHONPATH=src python benchmarks/real_motion_diagnostics.py --noisy --seconds 4 --training-split \\
        --methods hmp --variants "hmp default" --by-region                    # RA-MPJPE, RA-ACC in and out of gaps
    PYTHONPATH=src python benchmarks/real_motion_diagnostics.py --noisy --seconds 4 --training-split \\
        --methods hmp --variants "hmp default" --seed 1                       # another draw of the detector's noise
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

import torch

from handmotion.evaluate import real_motion as rm
from handmotion.fit import fit
from handmotion.fit.config import preset
from handmotion.hand import load_hand_model
from handmotion.motion.datasets.trajectories import LEAP_VALIDATION_RECORDINGS, leap_training_recordings
from handmotion.runtime import shared_data_root

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fit_variants import pick, replace_stage, residual_variants, shared_variants  # noqa: E402

TUNING = ("grab__right_12", "gun__right_1")

#: ``--noisy`` detectors: the protocol's, and the protocol's with one source of error removed.
DETECTORS = {
    "protocol": rm.DetectorSim(),
    "exact-2d": dataclasses.replace(rm.DetectorSim(), kp_noise_px=0.0, joint_dropout=0.0),
    "exact-3d": dataclasses.replace(rm.DetectorSim(), landmark_noise_m=0.0, landmark_corr_noise_m=0.0),
    "no-correlated-3d": dataclasses.replace(rm.DetectorSim(), landmark_corr_noise_m=0.0),
}


def variants(method: str) -> dict[str, object]:
    """Name -> FitConfig for ``method`` (or a row name of the protocol for the references)."""
    base = preset("default", method=method)
    out = {f"{method} default": base, f"{method} without the 3D landmark term": replace_stage(base, "stage2", landmarks3d=0.0)}
    if method in ("hmp", "pca"):  # the clip priors
        out[f"{method} 0 iterations (prior's encode-decode of the init)"] = replace_stage(
            replace_stage(base, "stage1", iterations=0), "stage2", iterations=0)
        out.update(residual_variants(base, f"{method} ", extra=((1.0, 0.0), (100.0, 0.0), (1.0, 0.1), (10.0, 0.1), (1.0, 1.0))))
    if method == "hmp":
        out["hmp without the 3D term, no 2D term in stage 2"] = replace_stage(base, "stage2", landmarks3d=0.0, kp2d=0.0)
        out["hmp without the 3D term, prior weight 0"] = replace_stage(base, "stage2", landmarks3d=0.0, prior=0.0)
        out["hmp without the 3D term, Geman-McClure 5 px"] = dataclasses.replace(
            replace_stage(base, "stage2", landmarks3d=0.0), gm_sigma_px=5.0)
        for w in (3e4, 5e4, 1e5, 2e5, 1e6):
            out[f"hmp 3D landmark weight {w:g}"] = replace_stage(base, "stage2", landmarks3d=w)
        for mm in (10, 20, 30, 50):
            out[f"hmp 3D Geman-McClure scale {mm} mm"] = dataclasses.replace(base, gm_sigma_m=mm / 1000)
        out["hmp 3D scale 30 mm, weight 1.5e5"] = dataclasses.replace(
            replace_stage(base, "stage2", landmarks3d=1.5e5), gm_sigma_m=0.03)
        out["hmp with pose smoothness 1 (as the no-prior row)"] = replace_stage(base, "stage2", pose_smooth=1.0)
        for w in (0.02, 0.2, 0.5):
            out[f"hmp 2D weight {w:g} in stage 2"] = replace_stage(base, "stage2", kp2d=w)
        out.update({f"hmp {k}": v for k, v in shared_variants(base).items()})
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=1.5, help="crop of each recording")
    ap.add_argument("--names", nargs="*", default=list(TUNING))
    ap.add_argument("--noisy", nargs="?", const="protocol", choices=sorted(DETECTORS), default=None,
                    help="a simulated detector (DETECTORS; alone: the protocol's) instead of exact evidence")
    ap.add_argument("--methods", nargs="*", default=["hmp", "pca", "gmm", "no-prior"])
    ap.add_argument("--training-split", action="store_true",
                    help="every recording outside LEAP_VALIDATION_RECORDINGS instead of --names")
    ap.add_argument("--variants", nargs="*", default=None, help="run only the variants whose name contains one of these")
    ap.add_argument("--seed", type=int, default=0,
                    help="seed of the simulated detector's noise, dropout and gaps (the protocol's: 0)")
    ap.add_argument("--by-region", action="store_true",
                    help="also print each variant's RA-MPJPE and RA-ACC inside the gaps and outside them (the "
                         "latter beside a still hand's)")
    args = ap.parse_args()
    if args.training_split:
        folder = shared_data_root() / "real_motion" / "leap"
        args.names = leap_training_recordings(folder)
    if set(args.names) & set(LEAP_VALIDATION_RECORDINGS):
        raise SystemExit("tune on the training split only (not LEAP_VALIDATION_RECORDINGS)")
    model = load_hand_model("openhand", side="right")
    sim = DETECTORS[args.noisy] if args.noisy else rm.EXACT
    seqs = rm.real_sequences(shared_data_root() / "real_motion" / "leap", args.names, seed=args.seed, sim=sim,
                             max_seconds=args.seconds)
    print(f"{f'detector {args.noisy!r}' if args.noisy else 'exact'} evidence (seed {args.seed}), {args.names}, "
          f"first {args.seconds} s")

    def show(name, m, seconds):
        fmt = lambda v: "  -  " if v is None or not math.isfinite(v) else f"{v:6.2f}"  # noqa: E731
        print(f"| {name} | {fmt(m['PA-MPJPE'])} | {fmt(m['PA-MPJPE gaps'])} | {fmt(m['RA-ACC'])} | {seconds:.0f} |", flush=True)

    print(f"RA-ACC of a hand held still (the recorded motion's own acceleration): {rm.still_hand_acceleration(seqs):.2f}")
    print("| variant | PA-MPJPE (mm) | in gaps (mm) | RA-ACC (mm/frame²) | s |\n| --- | ---: | ---: | ---: | ---: |")
    for row in ("landmarks", "interpolation", "per-frame", "ik-floor"):
        t0 = time.perf_counter()
        show(row, rm.evaluate_rows(seqs, [row], model)[row]["metrics"], time.perf_counter() - t0)
    regions = []  # (label, (T,) frame masks per track, a still hand's RA-ACC there) with --by-region
    if args.by_region:
        for label, masks in (("inside gaps", [s.gap for s in seqs]), ("outside gaps", [~s.gap for s in seqs])):
            regions.append((label, masks, rm.still_hand_acceleration(seqs, masks)))
    for method in args.methods:
        for name, config in pick(variants(method), args.variants).items():
            t0 = time.perf_counter()
            preds = []
            for s in seqs:
                r = fit(s.observations, config=config, model=model)
                with torch.no_grad():
                    preds.append(r.motion.joints(model).to(torch.float64))
            show(name, rm._metrics(preds, seqs, [torch.ones(p.shape[0], dtype=torch.bool) for p in preds]), time.perf_counter() - t0)
            for label, masks, still in regions:
                print(f"|   {label}: RA-MPJPE {rm.pooled_joint_error(preds, seqs, masks, 'RA-MPJPE'):.2f} mm; RA-ACC (accelerations "
                      f"of three frames there) {rm.pooled_acceleration_error(preds, seqs, masks):.2f}, a still hand "
                      f"{still:.2f} | | | | |", flush=True)


if __name__ == "__main__":
    main()
