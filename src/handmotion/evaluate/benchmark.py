"""The benchmark: the paper's ablation rows on synthetic and real-motion protocols.

Rows (``METHOD_ROWS``): per-frame initialisation, + SLERP over gaps, no prior
(pose smoothness), PCA prior, GMM prior, stage 1 (orientation, translation, shape
against the 2D keypoints, pose fixed) and stage 2 (HMP: + the prior's latent).
Columns: PA-MPJPE, RA-MPJPE (mm), RA-ACC (mm/frame^2, as HMP's code reports it; the
paper's tables name mm/s^2, i.e. these numbers times fps^2 = 900), and PA-MPVPE (mm),
F@5mm, F@15mm where the ground truth has a mesh.

Protocols (the evidence always comes from evaluate/simulate.py):

- ``synthetic``: held-out procedural motions of the built-in hand (seeds >= 1e9,
  never used for training) in front of a static camera, ``SimConfig()`` evidence;
  plus the occlusion-heavy subset (``OCCLUSION_HEAVY``: long gaps of 0.5-2 s like
  the paper's HO3D-OCC) as its own table. Ground truth: the motion's joints and
  openhand vertices.
- ``real``: the validation recordings of ``shared/data/real_motion/leap``
  (``LEAP_VALIDATION_RECORDINGS``), fitted to the built-in hand by IK
  (``trajectory_to_motion``); the same simulation. Ground truth: the IK-fitted
  joints; a second table against the recorded joints themselves (joint 0, Leap's
  palm centre, masked; root-aligned metrics then use the middle-finger MCP as root).
  Skipped with a message where the shared data folder is absent.

Evaluation choices (also printed under the tables):

- The per-frame row has no answer on frames without a detection; it is evaluated on
  the frames that have one (and its accelerations only where three consecutive
  frames do). Every other row is evaluated on every frame with ground truth.
- Metrics are pooled over every valid entry of every sequence (sequences are padded
  with masked frames, so accelerations never span two sequences).
- Vertex metrics use every ``vertex_stride``-th frame: exact F-scores over 2,876
  openhand vertices cost ~0.3 s per frame on one CPU core.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from tqdm.auto import tqdm

from handmotion import __version__
from handmotion.evaluate.metrics import WRIST, evaluate_motion
from handmotion.evaluate.simulate import OCCLUSION_HEAVY, SimConfig, simulate
from handmotion.evaluate.tables import JOINT_COLUMNS, VERTEX_COLUMNS, markdown_table, write_results
from handmotion.hand.joints import OPENPOSE_JOINT_NAMES
from handmotion.observe.observations import Observations

log = logging.getLogger(__name__)

#: (method, row label) in table order; methods are ``handmotion.fit`` methods.
METHOD_ROWS: tuple[tuple[str, str], ...] = (
    ("per-frame", "per-frame initialisation"),
    ("slerp", "+ SLERP over gaps"),
    ("no-prior", "no prior (pose smoothness)"),
    ("pca", "PCA prior"),
    ("gmm", "GMM prior"),
    ("stage1", "stage 1 (orient, transl, shape)"),
    ("hmp", "stage 2 (HMP)"),
)
METHODS: tuple[str, ...] = tuple(m for m, _ in METHOD_ROWS)
#: The prior each prior-based row loads with ``load_prior`` unless the caller passes one.
PRIOR_SPECS: dict[str, str] = {"no-prior": "none", "pca": "pca", "gmm": "gmm", "hmp": "default"}
#: Held-out evaluation seeds start here (training seeds are below).
EVAL_SEED_BASE = 10**9
PROTOCOLS = ("synthetic", "real", "all")
#: Root of the root-aligned metrics against recorded Leap joints (joint 0 is the palm centre there).
RECORDED_ROOT = OPENPOSE_JOINT_NAMES.index("middle1")
SHARED_DATA_ENV = "HANDMOTION_SHARED_DATA"


@dataclass(frozen=True)
class BenchmarkSettings:
    """Sizes of one benchmark run (``QUICK`` and ``FULL`` below)."""

    synthetic_sequences: int
    synthetic_frames: int
    real_recordings: tuple[str, ...] | None  # None: every validation recording
    real_max_frames: int | None  # crop real tracks to this many 30-fps frames (None: whole)
    fit_preset: str
    fit_iterations: tuple[int, int] | None = None  # overrides the preset's iterations (stage 1, stage 2)
    vertex_stride: int = 30
    standard: SimConfig = SimConfig()
    occlusion: SimConfig = OCCLUSION_HEAVY


#: ``--quick``: one short sequence per table, the ``fast`` fitting preset (under 5 minutes on 2 cores).
QUICK = BenchmarkSettings(synthetic_sequences=1, synthetic_frames=60, real_recordings=("pinch__right_31",),
                          real_max_frames=60, fit_preset="fast")
#: The full run: the numbers of docs/benchmarks.md (4 x 8 s per synthetic table, every validation recording).
FULL = BenchmarkSettings(synthetic_sequences=4, synthetic_frames=240, real_recordings=None, real_max_frames=None,
                         fit_preset="default")


def fit_config_for(settings: BenchmarkSettings, seed: int):
    """The FitConfig of a run: the named preset, with ``fit_iterations`` if given."""
    from handmotion.fit.config import paper_stages, preset

    config = preset(settings.fit_preset, seed=seed)
    if settings.fit_iterations is None:
        return config
    return dataclasses.replace(config, stages=paper_stages(settings.fit_iterations), preset=f"{settings.fit_preset}+iterations")


@dataclass
class EvalSequence:
    """One evaluation track: the evidence and its ground truth in the camera frame.

    gt_joints (T, 21, 3) metres, OpenPose order; gt_mask (T,) bool frames with ground
    truth; gt_joint_mask (T, 21) bool or None; gt_motion: the ground-truth HandMotion
    (camera frame, the sequence's side) where vertex metrics apply, else None;
    extra_gt: further ground truths by name, each ``(joints (T, 21, 3), joint_mask
    (T, 21), root)``; info: JSON-ready provenance (seeds, frames, missing fraction).
    """

    name: str
    observations: Observations
    gt_joints: torch.Tensor
    gt_mask: torch.Tensor
    gt_joint_mask: torch.Tensor | None = None
    gt_motion: Any = None
    extra_gt: dict[str, tuple[torch.Tensor, torch.Tensor, int]] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)


def shared_data_root(data_root: str | os.PathLike | None = None) -> Path:
    """``data_root``, else $HANDMOTION_SHARED_DATA, else ``<repo>/../shared/data``."""
    if data_root is not None:
        return Path(data_root)
    if os.environ.get(SHARED_DATA_ENV):
        return Path(os.environ[SHARED_DATA_ENV])
    return Path(__file__).resolve().parents[3].parent / "shared" / "data"


# ---------------------------------------------------------------- protocol sequences


def _from_simulation(name: str, sim, info: dict[str, Any], with_vertices: bool) -> EvalSequence:
    return EvalSequence(
        name=name, observations=sim.observations, gt_joints=sim.joints_cam,
        gt_motion=sim.motion_cam if with_vertices else None,
        gt_mask=torch.ones(sim.joints_cam.shape[0], dtype=torch.bool),
        info={**info, "frames": int(sim.joints_cam.shape[0]), "missing_fraction": float((~sim.present).mean())},
    )


def synthetic_sequences(settings: BenchmarkSettings, seed: int, model, occlusion_heavy: bool) -> list[EvalSequence]:
    """Held-out generated motions and their simulated evidence (deterministic in ``seed``):
    motion and simulation seed ``EVAL_SEED_BASE + 1000 seed + i`` (+500 for the
    occlusion-heavy subset, which therefore uses other motions)."""
    from handmotion.motion.synth import generate_motion

    config = settings.occlusion if occlusion_heavy else settings.standard
    subset = "occlusion" if occlusion_heavy else "standard"
    out = []
    for i in range(settings.synthetic_sequences):
        s = EVAL_SEED_BASE + 1000 * seed + (500 if occlusion_heavy else 0) + i
        sim = simulate(generate_motion(settings.synthetic_frames, s), model, seed=s, config=config)
        out.append(_from_simulation(f"synth-{subset}-{s}", sim, {"motion_seed": s, "sim_seed": s, "subset": subset}, True))
    return out


def _crop_trajectory(traj, seconds: float):
    keep = (traj.timestamps - traj.timestamps[0]) <= seconds + 1e-9
    return dataclasses.replace(traj, joints=traj.joints[keep], timestamps=traj.timestamps[keep], joint_mask=traj.joint_mask[keep])


def real_sequences(settings: BenchmarkSettings, seed: int, model, root: Path) -> list[EvalSequence]:
    """The Leap validation recordings through IK and the simulation (module docstring).
    Raises FileNotFoundError when the recordings are absent."""
    from handmotion.motion.datasets.trajectories import (
        LEAP_VALIDATION_RECORDINGS, TARGET_FPS, load_joint_trajectory, mirror_trajectory, resample_trajectory,
        trajectory_to_motion,
    )

    folder = root / "real_motion" / "leap"
    names = settings.real_recordings or LEAP_VALIDATION_RECORDINGS
    missing = [n for n in names if not (folder / f"{n}.npz").is_file()]
    if missing:
        raise FileNotFoundError(f"real-motion recordings {missing} not found in {folder} (set {SHARED_DATA_ENV})")
    out = []
    for k, name in enumerate(names):
        traj = load_joint_trajectory(folder / f"{name}.npz")
        if settings.real_max_frames is not None:
            traj = _crop_trajectory(traj, (settings.real_max_frames - 1) / TARGET_FPS)
        motion = trajectory_to_motion(traj, model)
        s = EVAL_SEED_BASE + 1000 * seed + 900 + k
        sim = simulate(motion, model, seed=s, config=settings.standard)
        # the recorded joints (right-hand, 30 fps, like the IK) carried into the camera frame
        recorded = resample_trajectory(mirror_trajectory(traj) if traj.side == "left" else traj, TARGET_FPS)
        T_cam_world = torch.tensor(sim.motion_cam.meta["T_cam_world"], dtype=torch.float64)
        rec_cam = recorded.joints @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
        seq = _from_simulation(f"real-{name}", sim, {"recording": name, "sim_seed": s, "side": traj.side}, False)
        seq.gt_mask = motion.valid.clone()
        seq.extra_gt["recorded"] = (rec_cam, recorded.joint_mask, RECORDED_ROOT)
        out.append(seq)
    return out


# ---------------------------------------------------------------- running the rows


def load_method_priors(methods: Sequence[str], priors: dict[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, str]]:
    """The prior of every prior-based method: ``priors[method]`` (a MotionPrior or a
    ``load_prior`` spec) or ``PRIOR_SPECS[method]``. Returns (loaded, skipped reasons)."""
    from handmotion.prior.base import load_prior

    loaded, skipped = {}, {}
    for method in methods:
        if method not in PRIOR_SPECS:
            continue
        spec = (priors or {}).get(method, PRIOR_SPECS[method])
        try:
            loaded[method] = load_prior(spec) if isinstance(spec, (str, os.PathLike)) else spec
        except FileNotFoundError as exc:
            skipped[method] = f"prior {str(spec)!r} not found"
            log.warning("benchmark: skipping %s: %s", method, exc)
    return loaded, skipped


def _prior_name(spec: Any, prior: Any) -> str:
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


def _finite(values: dict[str, float]) -> dict[str, float | None]:
    return {k: (v if isinstance(v, float) and math.isfinite(v) else None) for k, v in values.items()}


def evaluate_rows(
    sequences: Sequence[EvalSequence], models: dict[str, Any], fit_config, methods: Sequence[str],
    priors: dict[str, Any], skipped: dict[str, str], vertex_stride: int = 30, progress: bool = True,
    desc: str = "benchmark",
) -> dict[str, dict[str, Any]]:
    """Fit every sequence with every method and pool the metrics.

    ``models``: hand model per side ('right' is required: the fitter's model).
    Sequences with a ``gt_motion`` also get vertex metrics, on every
    ``vertex_stride``-th frame.

    Returns per method: ``{"label", "metrics": {...} (vs the main ground truth),
    "extra": {name: metrics}, "per_sequence": [...], "seconds"}`` or ``{"label",
    "skipped": reason}``.
    """
    from handmotion.fit import fit

    labels = dict(METHOD_ROWS)
    out: dict[str, dict[str, Any]] = {}
    todo = [m for m in methods if m not in skipped]
    bar = tqdm(total=len(todo) * len(sequences), desc=desc, disable=not progress)
    for method in methods:
        if method in skipped:
            out[method] = {"label": labels[method], "skipped": skipped[method]}
            continue
        config = fit_config.with_method(method)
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
            if method == "per-frame":  # no answer without a detection: evaluate where there is one
                mask &= result.init.present
            metrics = evaluate_motion(joints, seq.gt_joints, mask=mask, joint_mask=seq.gt_joint_mask)
            for key, value in (("pred", joints), ("gt", seq.gt_joints), ("mask", mask), ("jmask", seq.gt_joint_mask)):
                acc[key].append(value)
            entry = {"sequence": seq.name, "seconds": dt, "evaluated_frames": int(mask.sum()), **_finite(metrics)}
            if seq.gt_motion is not None:
                frames = torch.arange(0, joints.shape[0], vertex_stride)
                acc["pv"].append(_vertices_at(result.motion, model, frames))
                acc["gv"].append(_vertices_at(seq.gt_motion, model, frames))
                acc["vmask"].append(mask[frames])
            for name, (gt, jm, root) in seq.extra_gt.items():
                e = extra_acc.setdefault(name, {"pred": [], "gt": [], "mask": [], "jmask": [], "root": root})
                for key, value in (("pred", joints), ("gt", gt), ("mask", mask), ("jmask", jm)):
                    e[key].append(value)
                entry[f"vs {name}"] = _finite(evaluate_motion(joints, gt, mask=mask, joint_mask=jm, root=root))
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
            name: _finite(pooled_joint_metrics(e["pred"], e["gt"], e["mask"], e["jmask"], root=e["root"]))
            for name, e in extra_acc.items()
        }
        out[method] = {"label": labels[method], "metrics": _finite(metrics), "extra": extra,
                       "per_sequence": per_sequence, "seconds": seconds}
    bar.close()
    return out


# ---------------------------------------------------------------- targets and tables


def _metric(rows: dict[str, dict[str, Any]], method: str, key: str) -> float | None:
    row = rows.get(method, {})
    return None if "metrics" not in row else row["metrics"].get(key)


def check_targets(tables: dict[str, dict[str, dict[str, Any]]]) -> list[dict[str, Any]]:
    """The figures to reach (issue 8): stage 2's RA-ACC at most a third of per-frame's;
    stage 2's PA-MPJPE below every baseline; occlusion-heavy: stage 2's PA-MPJPE at
    least 15% below SLERP's. ``reached`` is None where a row is missing."""
    out = []
    for name, rows in tables.items():
        hmp_acc, pf_acc = _metric(rows, "hmp", "RA-ACC"), _metric(rows, "per-frame", "RA-ACC")
        out.append({"table": name, "target": "stage 2 RA-ACC <= per-frame RA-ACC / 3", "value": hmp_acc,
                    "threshold": None if pf_acc is None else pf_acc / 3,
                    "reached": None if hmp_acc is None or pf_acc is None else hmp_acc <= pf_acc / 3})
        hmp_pa = _metric(rows, "hmp", "PA-MPJPE")
        others = {m: _metric(rows, m, "PA-MPJPE") for m in METHODS if m != "hmp"}
        best = min((v for v in others.values() if v is not None), default=None)
        out.append({"table": name, "target": "stage 2 PA-MPJPE below every baseline", "value": hmp_pa,
                    "threshold": best, "reached": None if hmp_pa is None or best is None else hmp_pa < best})
        if name == "synthetic-occlusion":
            slerp = _metric(rows, "slerp", "PA-MPJPE")
            out.append({"table": name, "target": "stage 2 PA-MPJPE <= 0.85 x SLERP's", "value": hmp_pa,
                        "threshold": None if slerp is None else 0.85 * slerp,
                        "reached": None if hmp_pa is None or slerp is None else hmp_pa <= 0.85 * slerp})
    return out


_TITLES = {
    "synthetic-standard": "Synthetic: held-out generated motions (SimConfig defaults)",
    "synthetic-occlusion": "Synthetic, occlusion-heavy subset (OCCLUSION_HEAVY: long gaps 0.5-2 s)",
    "real": "Real motion: Leap validation recordings, against the IK-fitted joints",
}


def _table_rows(rows: dict[str, dict[str, Any]], extra: str | None = None) -> list[dict[str, Any]]:
    out = []
    for method, label in METHOD_ROWS:
        if method not in rows:
            continue
        row = rows[method]
        if "skipped" in row:
            out.append({"label": label, "skipped": row["skipped"]})
        else:
            out.append({"label": label, **(row["extra"][extra] if extra else row["metrics"])})
    return out


def render_markdown(report: dict[str, Any]) -> str:
    """The benchmark's markdown page from its JSON-ready report."""
    s = report["settings"]
    lines = [
        "# handmotion benchmark", "",
        f"Command: `{report['command']}` (seed {report['seed']}, fit preset `{s['fit_preset']}`, "
        f"handmotion {report['version']}, {report['machine']}, {report['seconds']:.0f} s).", "",
    ]
    for name, rows in report["tables"].items():
        info = report["sequences"][name]
        lines += [f"## {_TITLES[name]}", "",
                  f"{len(info)} sequences, {sum(i['frames'] for i in info)} frames at 30 fps, "
                  f"{100 * np.mean([i['missing_fraction'] for i in info]):.0f}% of frames without detection.", ""]
        columns = JOINT_COLUMNS + (VERTEX_COLUMNS if name.startswith("synthetic") else ())
        lines += [markdown_table(_table_rows(rows), columns), ""]
        if name == "real" and any("extra" in r and "recorded" in r["extra"] for r in rows.values()):
            lines += ["Against the recorded Leap joints (joint 0, the palm centre, masked; root-aligned metrics "
                      "with the middle-finger MCP as root):", "",
                      markdown_table(_table_rows(rows, "recorded"), JOINT_COLUMNS), ""]
    for name, reason in report.get("skipped_protocols", {}).items():
        lines += [f"## {name}", "", f"Skipped: {reason}", ""]
    if report["targets"]:
        lines += ["## Targets (issue 8)", "", "| table | target | stage 2 | threshold | reached |", "| --- | --- | ---: | ---: | --- |"]
        for t in report["targets"]:
            fmt = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
            reached = {True: "yes", False: "**no**", None: "n/a"}[t["reached"]]
            lines.append(f"| {t['table']} | {t['target']} | {fmt(t['value'])} | {fmt(t['threshold'])} | {reached} |")
        lines.append("")
    lines += ["## Notes", "",
              "- Per-frame row: no answer without a detection, so it is evaluated only on frames with one "
              "(its RA-ACC only where three consecutive frames have one); every other row on every frame with "
              "ground truth.",
              "- RA-ACC is in mm/frame² (HMP's code); multiply by fps² = 900 for the paper's mm/s².",
              f"- Vertex metrics (synthetic only: openhand meshes) on every {s['vertex_stride']}th frame; the real "
              "protocol has joints only.",
              "- Metrics are pooled over every valid entry of all sequences of a table.",
              "- Skipped rows: their prior could not be loaded (`handmotion.prior.load_prior`; the shipped "
              "checkpoints come from `handmotion prior train`).",
              "- Per-sequence numbers, loss terms at the end of each stage and timings: benchmark.json.", ""]
    return "\n".join(lines)


def run_benchmark(
    protocol: str = "all",
    quick: bool = False,
    out_dir: str | os.PathLike | None = None,
    seed: int = 0,
    progress: bool = True,
    *,
    settings: BenchmarkSettings | None = None,
    methods: Sequence[str] = METHODS,
    priors: dict[str, Any] | None = None,
    data_root: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """Run the benchmark and (with ``out_dir``) write ``benchmark.md`` and ``benchmark.json``.

    Args:
        protocol: "synthetic", "real" or "all".
        quick: the ``QUICK`` sizes (under 5 minutes on 2 cores) instead of ``FULL``.
        out_dir: results folder (created; the two files are written atomically).
        seed: shifts every evaluation seed (``EVAL_SEED_BASE + 1000 seed + i``) and
            seeds the fitter.
        progress: progress bars.
        settings: explicit sizes (overrides ``quick``).
        methods: the rows to run (default all of ``METHODS``).
        priors: per method a MotionPrior or ``load_prior`` spec (default ``PRIOR_SPECS``);
            rows whose prior is missing are skipped with the reason.
        data_root: the shared data folder (default $HANDMOTION_SHARED_DATA or
            ``<repo>/../shared/data``); the real protocol is skipped where it is absent.

    Returns:
        The JSON-ready report: settings, seeds, ``tables`` (per table, per method the
        pooled metrics or the skip reason, per-sequence numbers), ``targets``.
    """
    from handmotion.hand import load_hand_model

    if protocol not in PROTOCOLS:
        raise ValueError(f"protocol must be one of {PROTOCOLS}, got {protocol!r}")
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ValueError(f"unknown methods {unknown}; choose from {METHODS}")
    settings = settings or (QUICK if quick else FULL)
    t_start = time.perf_counter()
    model = load_hand_model("openhand", side="right")
    fit_config = fit_config_for(settings, seed)
    loaded, skipped = load_method_priors(methods, priors)
    tables, sequences_info, skipped_protocols = {}, {}, {}

    subsets: list[tuple[str, list[EvalSequence]]] = []
    if protocol in ("synthetic", "all"):
        for heavy, name in ((False, "synthetic-standard"), (True, "synthetic-occlusion")):
            subsets.append((name, synthetic_sequences(settings, seed, model, occlusion_heavy=heavy)))
    if protocol in ("real", "all"):
        try:
            subsets.append(("real", real_sequences(settings, seed, model, shared_data_root(data_root))))
        except FileNotFoundError as exc:
            skipped_protocols["real"] = str(exc)
            log.warning("benchmark: real protocol skipped: %s", exc)
    for name, seqs in subsets:
        tables[name] = evaluate_rows(seqs, {"right": model}, fit_config, methods, loaded, skipped,
                                     settings.vertex_stride, progress, desc=name)
        sequences_info[name] = [{"name": s.name, **s.info} for s in seqs]

    report = {
        "what": "handmotion benchmark (issue 8): ablation rows on synthetic and real-motion protocols",
        "command": f"handmotion benchmark --protocol {protocol}{' --quick' if settings is QUICK else ''}"
                   f"{'' if settings in (QUICK, FULL) else ' (custom settings)'}",
        "version": __version__, "seed": seed, "protocol": protocol,
        "machine": f"{platform.machine()}, {torch.get_num_threads()} torch threads",
        "settings": dataclasses.asdict(settings), "fit_config": dataclasses.asdict(fit_config),
        "priors": {m: _prior_name((priors or {}).get(m, PRIOR_SPECS[m]), p) for m, p in loaded.items()},
        "sequences": sequences_info, "skipped_protocols": skipped_protocols, "tables": tables,
        "targets": check_targets(tables),
        "units": {"PA-MPJPE": "mm", "RA-MPJPE": "mm", "MPJPE": "mm", "RA-ACC": "mm/frame^2", "PA-MPVPE": "mm",
                  "F@5": "fraction", "F@15": "fraction"},
    }
    report["seconds"] = time.perf_counter() - t_start
    if out_dir is not None:
        write_results(out_dir, "benchmark", render_markdown(report), report)
    return report
