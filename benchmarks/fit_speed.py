"""Fitting speed, memory, accuracy against a long-budget fit, and window seams.

Run: ``python benchmarks/fit_speed.py [--threads 1] [--quick]``; the latest output
is recorded in docs/fitting.md. Each case runs in a fresh subprocess so that its
peak resident memory (ru_maxrss) is its own; the timed fit follows a 2 + 2 iteration
warm-up fit of the same track in that process.

Cases (held-out generated motion, simulated evidence with 30% of frames missing):
- 300 frames (10 s) and 1,800 frames (1 min) with the ``default`` preset;
- the same 300 frames with the default weights and 400 + 400 iterations (long budget),
  and with the ``paper`` preset (the paper's weights, 400 + 400);
- memory only (2 + 2 iterations) for 1 min and 10 min of frames;
- seams: acceleration of the fitted joints at window boundaries against the interior.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

CASE = r"""
import json, resource, sys, time, dataclasses
import numpy as np, torch
torch.set_num_threads(2)  # the machine: 2 cores; the fit sets its own below
from handmotion.evaluate.metrics import evaluate_motion
from handmotion.evaluate.simulate import SimConfig, simulate
from handmotion.fit import fit, preset
from handmotion.fit.windows import make_layout
from handmotion.hand import load_hand_model
from handmotion.motion.synth import generate_motion
from handmotion.prior import load_prior

frames, name, iters = {frames}, "{preset}", {iters}
model = load_hand_model("openhand")
prior = load_prior("default")
sim = simulate(generate_motion(frames, 1_000_000_900), model, seed=9, config=SimConfig(missing_fraction=0.3))
config = preset(name, iterations=None if iters is None else tuple(iters))
config = dataclasses.replace(config, num_threads={threads})
# warm-up (issue 14 times the fit "after a warm-up"): a 2 + 2 iteration fit of the same
# track, so one-time costs (first calls into the math libraries, allocations) are not timed
fit(sim.observations, prior=prior, config=dataclasses.replace(preset(name, iterations=(2, 2)), num_threads={threads}), model=model)
t0 = time.perf_counter()
res = fit(sim.observations, prior=prior, config=config, model=model)
seconds = time.perf_counter() - t0
with torch.no_grad():
    joints = res.motion.joints(model).double()
m = evaluate_motion(joints, sim.joints_cam)
# acceleration (mm/frame^2, root-relative) at window boundaries vs the interior
acc = (joints[2:] - 2 * joints[1:-1] + joints[:-2]) - (sim.joints_cam[2:] - 2 * sim.joints_cam[1:-1] + sim.joints_cam[:-2])
acc_fit = ((joints[2:] - 2 * joints[1:-1] + joints[:-2]) - (joints[2:, :1] - 2 * joints[1:-1, :1] + joints[:-2, :1])).norm(dim=-1).mean(-1) * 1000
layout = make_layout(frames, 128, 16)
edges = set()
for b in range(1, layout.num_windows):
    s = int(layout.starts[b]); e = int(layout.starts[b - 1]) + 128
    edges.update(range(max(s - 2, 1), min(e + 2, frames - 1)))
idx = np.array(sorted(i - 1 for i in edges if 1 <= i < frames - 1), dtype=int)
inner = np.setdiff1d(np.arange(frames - 2), idx)
seam = {{"boundary_acc": float(acc_fit[idx].mean()) if len(idx) else None, "interior_acc": float(acc_fit[inner].mean())}}
print(json.dumps({{"frames": frames, "preset": name, "iterations": iters, "seconds": seconds,
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "stages": {{s.name: round(s.seconds, 2) for s in res.stages}}, "metrics": m, "seam": seam}}))
"""


def run_case(frames: int, preset: str, iters, threads: int, label: str) -> dict:
    code = CASE.format(frames=frames, preset=preset, iters=iters, threads=threads)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return {**json.loads(out.stdout.strip().splitlines()[-1]), "label": label}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1, help="intra-op threads of the fit (FitConfig.num_threads)")
    parser.add_argument("--quick", action="store_true", help="skip the 10-minute memory case")
    args = parser.parse_args()
    cases = [(300, "default", None, "default"), (300, "fast", None, "fast"),
             (300, "default", [400, 400], "long budget (default weights, 400+400 it.)"),
             (300, "paper", None, "paper preset (400+400 it.)"), (1800, "default", None, "default"),
             (1800, "default", [2, 2], "memory only (2+2 it.)")]
    if not args.quick:
        cases.append((18000, "default", [2, 2], "memory only (2+2 it.)"))
    rows = []
    t0 = time.time()
    for frames, preset, iters, label in cases:
        r = run_case(frames, preset, iters, args.threads, label)
        rows.append(r)
        print(json.dumps(r), file=sys.stderr, flush=True)
    print(f"fit threads: {args.threads}; total benchmark time {time.time() - t0:.0f} s\n")
    print("| frames | preset / iterations | wall s | stage 1 s | stage 2 s | peak RSS MB | PA-MPJPE | RA-MPJPE | RA-ACC | seam acc / interior acc (mm/f^2) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        label = r["label"]
        m, s = r["metrics"], r["seam"]
        seam = "-" if s["boundary_acc"] is None else f"{s['boundary_acc']:.2f} / {s['interior_acc']:.2f}"
        print(f"| {r['frames']} | {label} | {r['seconds']:.1f} | {r['stages'].get('stage1', 0):.1f} | "
              f"{r['stages'].get('stage2', 0):.1f} | {r['peak_rss_mb']:.0f} | {m['PA-MPJPE']:.2f} | {m['RA-MPJPE']:.2f} | "
              f"{m['RA-ACC']:.2f} | {seam} |")


if __name__ == "__main__":
    main()
