"""Time every stage of `handmotion fit` on the shared real video and on a long looped
copy of it, as ratios to the video's duration, with peak memory.

Usage: python benchmarks/pipeline_speed.py [--long-seconds 600] [--skip-long] [--short-seconds S]

``--short-seconds S`` cuts the shared video to its first S seconds (packets copied)
first; with ``PYTHONPATH`` pointing at another checkout's ``src`` the same command
times that version (the before/after comparison in docs/speed.md).

Each case runs ``handmotion.pipeline.run`` (what ``handmotion fit VIDEO -o OUT`` runs,
default settings, progress bars on stderr) in a fresh subprocess, so that its peak
resident memory is its own: the parent process's peak (fitting, writing, overlay) and
the largest detection worker's peak (``RUSAGE_CHILDREN``) are reported separately.
Decoding alone is timed first (frames to RGB arrays, nothing else). Stage wall times come
from the run's ``summary.json`` (``timings_s``: detect = decode + tracking + TTA
confidence + linking; fit = initialisation + both stages, all tracks; write_files =
motion/observation files, plots, glTF; overlay = overlay.mp4); "end to end" is the wall
time of ``run`` including model and prior loading. CPU seconds per stage are the run's
process CPU time sampled at the stage boundaries, plus the detection workers' CPU time
for the detect stage: on a shared machine the wall clock mostly measures the other jobs,
while CPU time is what a quiet machine's wall clock approaches (for one process; about
half of it for detection spread over two workers on two cores).

The long input is the shared video looped (packets copied, no re-encoding) to
``--long-seconds``: the same 1280x720 frames, so the same per-frame work at every
stage, at a length where memory and progress matter.

The machine is shared: the 1-minute load average is printed beside every case.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import av

sys.path.insert(0, str(Path(__file__).resolve().parent))
from detect_speed import default_video  # noqa: E402

CASE = r"""
import json, resource, sys, time, itertools
from pathlib import Path
video, out = Path(sys.argv[1]), Path(sys.argv[2])
from handmotion.observe.video import iter_frames, probe_video
info = probe_video(video)
t0 = time.perf_counter()
n = sum(1 for _ in iter_frames(video))
decode_s = time.perf_counter() - t0
from handmotion import pipeline
import threading
samples, done = [], threading.Event()
def sample():
    while not done.is_set():
        samples.append((time.perf_counter(), time.process_time()))
        done.wait(0.2)
sampler = threading.Thread(target=sample, daemon=True)
t0 = time.perf_counter()
sampler.start()
result = pipeline.run(video, out, overwrite=True)
total_s = time.perf_counter() - t0
done.set(); sampler.join()
samples.append((time.perf_counter(), time.process_time()))
# stages run in this order after model loading; CPU seconds of this process in each
order = [k for k in ("detect", "fit", "write_files", "overlay") if k in result.summary["timings_s"]]
start = t0 + total_s - sum(result.summary["timings_s"][k] for k in order)
cpu_at = lambda t: min(samples, key=lambda s: abs(s[0] - t))[1]
cpu_s = {{}}
for k in order:
    end = start + result.summary["timings_s"][k]
    cpu_s[k] = cpu_at(end) - cpu_at(start)
    start = end
children = resource.getrusage(resource.RUSAGE_CHILDREN)
cpu_s["detect"] += children.ru_utime + children.ru_stime  # the detection workers
cpu_s["end_to_end"] = samples[-1][1] - samples[0][1] + children.ru_utime + children.ru_stime
print(json.dumps({{"duration_s": info.duration, "frames": info.n_frames, "width": info.width, "height": info.height,
                  "fps": info.fps, "decode_s": decode_s, "end_to_end_s": total_s, "cpu_s": cpu_s,
                  "timings_s": result.summary["timings_s"],
                  "tracks": [{{"frames": t["frames"], "side": t["side"]}} for t in result.summary["tracks"]],
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "peak_rss_workers_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024}}))
"""

def loop_video(source: Path, target: Path, seconds: float) -> Path:
    """``source`` repeated (packets copied, time stamps shifted) until ``seconds`` long."""
    with av.open(str(source)) as inp, av.open(str(target), "w", format="mp4") as out:
        stream_in = inp.streams.video[0]
        stream_out = out.add_stream(template=stream_in)
        offset, written_s, step = 0, 0.0, None
        while written_s < seconds:
            inp.seek(0)
            last = 0
            for packet in inp.demux(stream_in):
                if packet.dts is None:
                    continue
                step = step or packet.duration or 1
                last = max(last, packet.pts + (packet.duration or step))
                if (packet.pts + offset) * stream_in.time_base >= seconds:
                    continue
                packet.pts += offset
                packet.dts += offset
                packet.stream = stream_out
                out.mux(packet)
            offset += last
            written_s = float(offset * stream_in.time_base)
    return target


def run_case(video: Path) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        load = os.getloadavg()[0]
        proc = subprocess.run([sys.executable, "-c", CASE.format(), str(video), str(Path(tmp) / "out")],
                              stdout=subprocess.PIPE, text=True, check=True)
        result = json.loads(proc.stdout.strip().splitlines()[-1])
        result["load"] = (load + os.getloadavg()[0]) / 2
        return result


def print_rows(name: str, r: dict) -> None:
    d = r["duration_s"]
    t, cpu = r["timings_s"], r["cpu_s"]
    rows = [("decode (alone)", r["decode_s"], float("nan"), None), ("detect + TTA confidence", t["detect"], cpu["detect"], 0.7),
            ("fit", t["fit"], cpu["fit"], None), ("write files", t["write_files"], cpu["write_files"], None),
            ("overlay", t.get("overlay", float("nan")), cpu.get("overlay", float("nan")), 0.2),
            ("end to end", r["end_to_end_s"], cpu["end_to_end"], 1.5)]
    for stage, seconds, cpu_seconds, target in rows:
        cpu = "| | |" if math.isnan(cpu_seconds) else f"| {cpu_seconds:.1f} | {cpu_seconds / d:.2f}x |"
        print(f"| {name} | {stage} | {seconds:.1f} | {seconds / d:.2f}x {cpu} {'' if target is None else f'{target}x'} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--video", type=Path, default=default_video())
    parser.add_argument("--long-seconds", type=float, default=600.0)
    parser.add_argument("--skip-long", action="store_true")
    parser.add_argument("--short-seconds", type=float, default=None)
    args = parser.parse_args()
    if not args.video.is_file():
        raise SystemExit(f"video not found: {args.video}; set HANDMOTION_SHARED_DATA or pass --video")
    with tempfile.TemporaryDirectory() as tmp:
        cases = [(args.video.name, args.video)]
        if args.short_seconds is not None:
            cut = loop_video(args.video, Path(tmp) / "short.mp4", args.short_seconds)
            cases = [(f"{args.video.stem}, first {args.short_seconds:g} s", cut)]
        if not args.skip_long:
            long_video = loop_video(args.video, Path(tmp) / "long.mp4", args.long_seconds)
            cases.append((f"{args.video.stem} looped to {args.long_seconds:g} s", long_video))
        results = []
        for name, video in cases:
            started = time.perf_counter()
            results.append((name, run_case(video)))
            print(f"{name}: {time.perf_counter() - started:.0f} s", file=sys.stderr)
    print(f"{os.cpu_count()} CPUs, shared machine, default settings\n")
    print("| input | stage | wall s | wall / video duration | CPU s (all processes) | CPU / video duration | target |")
    print("|---|---|---|---|---|---|---|")
    for name, r in results:
        print_rows(name, r)
    print("\n| input | duration s | frames | size | tracks | peak RSS main process MB | peak RSS detection worker MB | load (1-min avg) |")
    print("|---|---|---|---|---|---|---|---|")
    for name, r in results:
        tracks = ", ".join(f"{t['side']} {t['frames']}" for t in r["tracks"])
        print(f"| {name} | {r['duration_s']:.1f} | {r['frames']} | {r['width']}x{r['height']} | {tracks} "
              f"| {r['peak_rss_mb']:.0f} | {r['peak_rss_workers_mb']:.0f} | {r['load']:.1f} |")


if __name__ == "__main__":
    main()
