"""Per-frame detection of a video in contiguous chunks, one process per chunk.

``detect_chunk`` runs the per-frame stages (hand tracking, which merges tracked hands that
converge onto one, and crop TTA confidence) on frames [start, stop) of a video; ``run_chunks`` runs several chunks
at once and joins them in frame order. Each chunk's tracker starts with a palm-detector
search; the TTA views are seeded per frame, so a frame's result does not depend on the
chunking except through that search.

Workers are fresh interpreters (``python -m handmotion.observe.chunks``), not forks:
forking a process that already ran MediaPipe or TFLite threads corrupts the child's
heap, and the ``spawn`` start method re-runs the caller's main script in every worker.
A worker reads one pickled ``ChunkJob`` from stdin and writes pickled messages to its
original stdout (anything else it prints goes to stderr): ``("progress", n)``, then
``("done", ChunkResult)`` or ``("error", exception)``.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
import pickle
import queue
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any, BinaryIO, Callable, Iterable

import numpy as np
from tqdm import tqdm

from handmotion.observe.detection import HandDetection
from handmotion.observe.hand_tracker import HandTracker
from handmotion.observe.tta import confidence_from_sigma, crop_tta_sigma
from handmotion.observe.video import Frame, iter_frames

#: Detection processes at most, by default, and the fewest frames a process gets.
MAX_WORKERS = 4
MIN_CHUNK_FRAMES = 150
#: Workers report progress every this many frames.
PROGRESS_EVERY = 10


@dataclasses.dataclass(frozen=True)
class ChunkJob:
    """Frames [start, stop) of ``source`` and the per-frame settings (see ``detect``)."""

    source: Path
    fps: float | None
    mirror: bool
    start: int
    stop: int
    tracker_options: dict[str, Any]
    tta: bool
    tta_views: int
    tta_gamma_px: float
    seed: int


@dataclasses.dataclass
class ChunkResult:
    """Per frame the detections (keypoint confidence set) and the time stamp; the tracked
    hands the tracker merged as duplicates (``HandTracker.n_merged``), the frames on
    which the palm detector ran and its detections the landmark network did not confirm
    (``HandTracker.n_unconfirmed``), the frames on which it ran again with the tracked hands
    painted out and the hands that found (``n_beside_searches``, ``n_found_beside``)."""

    frames: list[list[HandDetection]]
    times: list[float]
    n_duplicates: int = 0
    n_searches: int = 0
    n_unconfirmed: int = 0
    n_beside_searches: int = 0
    n_found_beside: int = 0


#: ChunkResult's counters, each the HandTracker counter it is read from (summed over chunks).
_COUNTERS = {"n_duplicates": "n_merged", "n_searches": "n_searches", "n_unconfirmed": "n_unconfirmed",
             "n_beside_searches": "n_beside_searches", "n_found_beside": "n_found_beside"}


def default_workers(n_frames: int) -> int:
    """Detection processes for a video of ``n_frames``: one per available CPU (at most
    ``MAX_WORKERS``), each with at least ``MIN_CHUNK_FRAMES`` frames."""
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cpus, MAX_WORKERS, n_frames // MIN_CHUNK_FRAMES))


def detect_stream(frames_in: Iterable[Frame], tracker_options: dict[str, Any], tta: bool, tta_views: int,
                  tta_gamma_px: float, seed: int, report: Callable[[int], None]) -> ChunkResult:
    """Run the per-frame stages on ``frames_in`` (consecutive frames of one video, in
    order); ``tracker_options`` are ``HandTracker``'s; ``report(n)`` as frames are done."""
    result = ChunkResult([], [])
    with HandTracker(**tracker_options) as tracker:
        for frame in frames_in:
            detections = tracker(frame.image_rgb)
            if tta and detections:
                rng = np.random.default_rng([seed, frame.index])
                sigmas = crop_tta_sigma(frame.image_rgb, detections, tracker.landmarks, rng, tta_views)
                confidences = [confidence_from_sigma(sigma, tta_gamma_px) for sigma in sigmas]
            else:
                confidences = [np.full(21, det.side_score) for det in detections]
            result.frames.append([dataclasses.replace(d, keypoint_confidence=c) for d, c in zip(detections, confidences)])
            result.times.append(frame.time_s)
            if len(result.frames) % PROGRESS_EVERY == 0:
                report(PROGRESS_EVERY)
        for field, counter in _COUNTERS.items():
            setattr(result, field, getattr(tracker, counter))
    report(len(result.frames) % PROGRESS_EVERY)
    return result


def detect_chunk(job: ChunkJob, report: Callable[[int], None]) -> ChunkResult:
    """``detect_stream`` on the frames of ``job``."""
    frames_in = itertools.islice(iter_frames(job.source, job.fps, job.mirror, start=job.start), job.stop - job.start)
    return detect_stream(frames_in, job.tracker_options, job.tta, job.tta_views, job.tta_gamma_px, job.seed, report)


def _read_messages(chunk: int, stream: BinaryIO, messages: "queue.Queue") -> None:
    """Forward a worker's pickled messages to ``messages`` as (chunk, kind, payload);
    (chunk, "eof", None) when its stdout closes."""
    try:
        while True:
            kind, payload = pickle.load(stream)
            messages.put((chunk, kind, payload))
    except EOFError:
        pass
    except Exception as exc:  # a truncated message: the worker died while writing
        messages.put((chunk, "error", RuntimeError(f"detection worker {chunk} sent a broken message ({exc})")))
    messages.put((chunk, "eof", None))


def _start_worker(job: ChunkJob) -> subprocess.Popen:
    package_root = str(Path(__file__).resolve().parents[2])  # the folder holding handmotion/
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (package_root, os.environ.get("PYTHONPATH")) if p)}
    proc = subprocess.Popen([sys.executable, "-m", "handmotion.observe.chunks"], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, env=env)
    proc.stdin.write(pickle.dumps(job))
    proc.stdin.close()
    return proc


def run_chunks(jobs: list[ChunkJob], progress: bool) -> ChunkResult:
    """Run the chunks (in this process when there is one, else one worker process each)
    and join their results in frame order; a worker's exception is raised here."""
    with tqdm(total=sum(j.stop - j.start for j in jobs), desc="detect", disable=not progress) as bar:
        if len(jobs) == 1:
            return detect_chunk(jobs[0], bar.update)
        messages: queue.Queue = queue.Queue()
        procs = [_start_worker(job) for job in jobs]
        readers = [threading.Thread(target=_read_messages, args=(i, p.stdout, messages), daemon=True)
                   for i, p in enumerate(procs)]
        for reader in readers:
            reader.start()
        results: dict[int, ChunkResult] = {}
        try:
            open_streams = len(procs)
            while open_streams:
                chunk, kind, payload = messages.get()
                if kind == "progress":
                    bar.update(payload)
                elif kind == "done":
                    results[chunk] = payload
                elif kind == "error":
                    raise payload
                else:  # eof
                    open_streams -= 1
                    if chunk not in results:
                        code = procs[chunk].wait()
                        raise RuntimeError(f"detection worker {chunk} exited (code {code}) without a result; "
                                           "see the messages above, or run with workers=1")
        finally:
            for proc in procs:
                if proc.poll() is None:
                    proc.kill()
                proc.wait()
    joined = ChunkResult([], [])
    for i in range(len(jobs)):
        joined.frames += results[i].frames
        joined.times += results[i].times
        for field in _COUNTERS:
            setattr(joined, field, getattr(joined, field) + getattr(results[i], field))
    return joined


def _worker_main() -> None:
    """Entry point of a worker process (see the module docstring)."""
    out = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # stray prints (native libraries too) go to stderr
    job = pickle.load(sys.stdin.buffer)
    import cv2

    cv2.setNumThreads(1)  # one process per core already

    def send(kind: str, payload: Any) -> None:
        pickle.dump((kind, payload), out)
        out.flush()

    try:
        send("done", detect_chunk(job, lambda n: send("progress", n)))
    except Exception as exc:  # handed to the parent, which raises it
        send("error", exc)
    out.close()


if __name__ == "__main__":
    # run the imported module's copy, so that results pickle as handmotion.observe.chunks.*
    from handmotion.observe.chunks import _worker_main as main

    main()
