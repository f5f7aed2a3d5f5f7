"""Benchmark: full LBS vs the joints-only path of the hand layer, CPU, float32.

    python benchmarks/hand_layer.py [--model auto|openhand|random] [--frames 1000] [--threads 2] [--repeats 20]

``--model auto`` (default) uses the built-in openhand model when its asset
exists, else a random 778-vertex MANO-layout model (with pose correctives, as
real MANO has); ``random`` forces the MANO-sized model.
Prints a markdown table of milliseconds per call: the best (minimum) of the
repeats, which is robust to other load on the machine, and the median.
"""

from __future__ import annotations

import argparse
import logging
import statistics
import time

import numpy as np
import torch

from handmotion.hand import HandModel, load_hand_model
from handmotion.hand.joints import MANO_PARENTS

logger = logging.getLogger("benchmarks.hand_layer")


def random_model(num_vertices: int = 778, seed: int = 0) -> HandModel:
    """A random MANO-sized model: 778 vertices, 1538 faces, dense posedirs."""
    rng = np.random.default_rng(seed)
    weights = rng.dirichlet(np.full(16, 0.2), size=num_vertices)
    J_regressor = rng.dirichlet(np.full(num_vertices, 0.05), size=16)
    return HandModel(
        v_template=rng.uniform(-0.1, 0.1, (num_vertices, 3)),
        shapedirs=rng.normal(0, 0.005, (num_vertices, 3, 10)),
        posedirs=rng.normal(0, 0.005, (num_vertices, 3, 135)),
        J_regressor=J_regressor,
        weights=weights,
        parents=MANO_PARENTS,
        faces=rng.integers(0, num_vertices, (2 * num_vertices - 18, 3)),
        fingertip_vertex_ids=[745, 317, 444, 556, 673],
        side="right",
        name="random-778",
    )


def time_ms(fn, repeats: int) -> tuple[float, float]:
    """(best, median) wall time of ``fn()`` in milliseconds after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * min(times), 1e3 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", choices=("auto", "openhand", "random"), default="auto")
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.model == "random":
        model = random_model()
    else:
        try:
            model = load_hand_model("openhand", dtype=torch.float32)
        except FileNotFoundError as exc:
            if args.model == "openhand":
                raise
            logger.warning("%s; using a random 778-vertex model", exc)
            model = random_model()

    g = torch.Generator().manual_seed(0)
    n = args.frames
    go = torch.randn(n, 3, generator=g)
    hp = 0.5 * torch.randn(n, 15, 3, generator=g)
    betas = torch.randn(10, generator=g)
    transl = 0.1 * torch.randn(n, 3, generator=g)

    def forward_full():
        with torch.no_grad():
            model(go, hp, betas, transl)

    def forward_joints():
        with torch.no_grad():
            model.joints_only(go, hp, betas, transl)

    def backward(full: bool):
        def run():
            pose = hp.clone().requires_grad_(True)
            orient = go.clone().requires_grad_(True)
            if full:
                out = model(orient, pose, betas, transl).joints
            else:
                out = model.joints_only(orient, pose, betas, transl)
            out.square().sum().backward()
        return run

    reps = args.repeats
    rows = [
        ("full LBS (vertices + joints)", time_ms(forward_full, reps), time_ms(backward(True), reps)),
        ("joints only", time_ms(forward_joints, reps), time_ms(backward(False), reps)),
    ]
    print(f"model: {model.name} ({model.num_vertices} vertices, pose correctives: {model.has_pose_correctives}); "
          f"{n} frames, float32, CPU, torch {torch.__version__}, {args.threads} threads, {args.repeats} repeats; "
          "backward of the sum of squared joints wrt global_orient and hand_pose")
    print()
    print("| path | forward ms (best / median) | forward+backward ms (best / median) | forward us/frame (best) |")
    print("| --- | ---: | ---: | ---: |")
    for name, fwd, bwd in rows:
        print(f"| {name} | {fwd[0]:.2f} / {fwd[1]:.2f} | {bwd[0]:.2f} / {bwd[1]:.2f} | {1e3 * fwd[0] / n:.2f} |")
    print()
    (_, (full_fwd, _), (full_bwd, _)), (_, (joints_fwd, _), (joints_bwd, _)) = rows
    print(f"joints-only speed-up (best times): forward x{full_fwd / joints_fwd:.1f}, "
          f"forward+backward x{full_bwd / joints_bwd:.1f}")


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO)
    main()
