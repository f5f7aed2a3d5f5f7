"""The ``handmotion`` command line: parse -> config -> library call.

Every command is thin: it validates paths, builds the library's config and calls one
function. Errors the user can fix (missing files, bad input) exit with code 2 and
one clear line; ``--verbose`` shows the log and full tracebacks.
"""

from __future__ import annotations

import functools
import inspect
import logging
import sys
from pathlib import Path
from typing import Any, Callable, NamedTuple, Optional

import typer

from handmotion.constants import (
    CLIP_LENGTH,
    DEMO_SEED,
    EVAL_SEED_BASE,
    TRAJECTORY_CLIP_STRIDE,
    TRAJECTORY_SPEEDS,
    TTA_VIEWS,
)
from handmotion.errors import HandmotionError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Temporally coherent 3D hand motion from video.")
data_app = typer.Typer(no_args_is_help=True, help="Build and inspect motion training sets.")
prior_app = typer.Typer(no_args_is_help=True, help="Train motion priors.")
app.add_typer(data_app, name="data")
app.add_typer(prior_app, name="prior")

#: Exceptions that mean "bad input" (clear message, exit 2) rather than a bug; the
#: library raises them, with a message that names the problem, where it knows it.
USER_ERRORS = (HandmotionError, FileNotFoundError, FileExistsError, PermissionError, ValueError)


def _setup_logging(verbose: bool) -> None:
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")


def _command(fn: Callable) -> Callable:
    """Wrap a command: logging set-up, native log lines silenced unless --verbose, and
    user errors -> one line on stderr, exit 2."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from handmotion.console import native_stderr_silenced

        verbose = kwargs.get("verbose", False)
        with native_stderr_silenced(not verbose):  # MediaPipe's C++ log lines only with --verbose
            _setup_logging(verbose)
            try:
                return fn(*args, **kwargs)
            except USER_ERRORS as exc:
                if verbose:
                    raise
                typer.echo("error: " + " ".join(str(exc).split()), err=True)  # one line, always
                raise typer.Exit(code=2)

    return wrapper


def _progress() -> bool:
    """Progress bars on a terminal only: piped or logged stderr keeps to messages
    (a failed run's output is then its one error line)."""
    return sys.stderr.isatty()


VERBOSE = typer.Option(False, "--verbose/--quiet", help="Show the log, MediaPipe's own log lines and tracebacks on error.")


@app.command()
@_command
def demo(
    out: Path = typer.Option(Path("out/demo"), "-o", "--out", help="Results folder."),
    seed: int = typer.Option(DEMO_SEED, help=f"Seed of the held-out generated motion (evaluation seeds are >= {EVAL_SEED_BASE})."),
    seconds: float = typer.Option(5.0, help="Length of the demo clip in seconds."),
    overwrite: bool = typer.Option(False, "--overwrite/--no-overwrite", help="Replace an existing results folder."),
    verbose: bool = VERBOSE,
) -> None:
    """Run the whole method on a built-in example with known ground truth."""
    from handmotion.demo import run_demo

    summary = run_demo(out, seed=seed, seconds=seconds, overwrite=overwrite, progress=_progress())
    typer.echo(summary)


def parse_intrinsics(text: Optional[str]):
    """``--intrinsics``: "fx,fy,cx,cy" in pixels, or the path of a JSON file; None: the
    documented default from the image size (observe/detect.py resolve_intrinsics)."""
    if text is None:
        return None
    if "," in text:
        try:
            fx, fy, cx, cy = (float(v) for v in text.split(","))
        except ValueError as exc:
            raise ValueError(f"--intrinsics expects fx,fy,cx,cy (4 numbers) or a JSON file, got {text!r}") from exc
        return {"fx": fx, "fy": fy, "cx": cx, "cy": cy}
    return Path(text)


INTRINSICS = typer.Option(None, help="Camera intrinsics: fx,fy,cx,cy in pixels, or a JSON file (fx, fy, cx, cy or K). "
                                      "Default: principal point at the centre, 60 deg horizontal field of view.")


@app.command()
@_command
def detect(
    video: Path = typer.Argument(..., help="Video file or folder of images."),
    out: Path = typer.Option(..., "-o", "--out", help="Output folder (one Observations file per track, keypoints.mp4)."),
    max_hands: int = typer.Option(2, help="Hands per frame."),
    tta: bool = typer.Option(True, "--tta/--no-tta", help="Keypoint confidence from test-time augmentation."),
    tta_views: int = typer.Option(TTA_VIEWS, help="Augmented views per frame (the paper: 11)."),
    model_complexity: int = typer.Option(1, help="MediaPipe model: 0 (lite, faster) or 1 (full)."),
    intrinsics: Optional[str] = INTRINSICS,
    mirrored: bool = typer.Option(False, "--mirrored/--not-mirrored", help="The video is mirrored (selfie camera)."),
    fps: Optional[float] = typer.Option(None, help="Frame rate of a folder of images."),
    seed: int = typer.Option(0, help="Seed of the augmentation."),
    overwrite: bool = typer.Option(False, "--overwrite/--no-overwrite", help="Replace an existing output folder."),
    verbose: bool = VERBOSE,
) -> None:
    """Detect and track hands: 2D keypoints, confidence, handedness, metric landmarks."""
    from handmotion.observe.detect import detect as run_detect

    tracks = run_detect(video, out_dir=out, max_hands=max_hands, tta=tta, tta_views=tta_views,
                        model_complexity=model_complexity, intrinsics=parse_intrinsics(intrinsics),
                        mirrored_input=mirrored, fps=fps, seed=seed, overwrite=overwrite, progress=_progress())
    for obs in tracks:
        typer.echo(f"track {obs.track_id}: {obs.side} hand, {obs.num_frames} frames, {100 * obs.detected_fraction:.0f}% detected")
    typer.echo(f"written: {out}")


class FitOption(NamedTuple):
    """One option of `handmotion fit` (shared by `handmotion batch`): the command's
    parameter name, its type, its typer.Option and the RunOptions fields it sets."""

    name: str
    annotation: Any
    option: Any
    to_run_options: Callable[[Any], dict[str, Any]]


def _same(field: str) -> Callable[[Any], dict[str, Any]]:
    return lambda value: {field: value}


#: Every `handmotion fit` option, in --help order: what `fit` and `batch` pass to pipeline.run.
FIT_OPTIONS = (
    FitOption("hand_model", str, typer.Option("openhand", help="openhand (built in) or a MANO_RIGHT.pkl / .npz path."),
              _same("hand_model")),
    FitOption("prior", Optional[Path], typer.Option(None, help="Motion prior checkpoint (default: the shipped prior)."),
              lambda v: {"prior": str(v) if v else None}),
    FitOption("intrinsics", Optional[str], INTRINSICS, lambda v: {"intrinsics": parse_intrinsics(v)}),
    FitOption("max_hands", int, typer.Option(2, help="Hands per frame."), _same("max_hands")),
    FitOption("tta", bool, typer.Option(True, "--tta/--no-tta", help="Keypoint confidence from test-time augmentation (slower)."),
              _same("tta")),
    FitOption("fast", bool, typer.Option(False, "--fast/--full", help="Fewer fitting iterations and the lite detector."),
              _same("fast")),
    FitOption("device", str, typer.Option("cpu", help="cpu or cuda."), _same("device")),
    FitOption("save_vertices", bool, typer.Option(False, "--save-vertices/--no-save-vertices",
                                                  help="Store mesh vertices per frame."), _same("save_vertices")),
    FitOption("bvh_units", str, typer.Option("m", help="Length unit of tracks/<id>/motion.bvh: m or cm."), _same("bvh_units")),
    FitOption("side_by_side", bool, typer.Option(False, "--side-by-side/--overlay-only",
                                                 help="Add the raw keypoints next to the overlay."), _same("side_by_side")),
    FitOption("mirrored", bool, typer.Option(False, "--mirrored/--not-mirrored", help="The video is mirrored (selfie camera)."),
              _same("mirrored_input")),
    FitOption("fps", Optional[float], typer.Option(None, help="Frame rate of a folder of images."), _same("fps")),
    FitOption("seed", int, typer.Option(0, help="Seed (augmentation and fitting)."), _same("seed")),
    FitOption("overwrite", bool, typer.Option(False, "--overwrite/--no-overwrite",
                                              help="Replace an existing results folder (batch: redo finished videos)."),
              _same("overwrite")),
)


def _with_fit_options(fn: Callable) -> Callable:
    """Give a command every FIT_OPTIONS option (before its --verbose); the command gets
    them as one keyword ``run_options``: a dict of RunOptions fields."""
    params = [p for p in inspect.signature(fn).parameters.values() if p.name != "run_options"]
    at = next(i for i, p in enumerate(params) if p.name == "verbose")
    added = [inspect.Parameter(o.name, inspect.Parameter.POSITIONAL_OR_KEYWORD, default=o.option, annotation=o.annotation)
             for o in FIT_OPTIONS]

    @functools.wraps(fn)
    def wrapper(**kwargs):
        run_options: dict[str, Any] = {}
        for o in FIT_OPTIONS:
            run_options.update(o.to_run_options(kwargs.pop(o.name)))
        return fn(**kwargs, run_options=run_options)

    wrapper.__signature__ = inspect.Signature(params[:at] + added + params[at:])
    wrapper.__annotations__ = {**{k: v for k, v in fn.__annotations__.items() if k != "run_options"},
                               **{o.name: o.annotation for o in FIT_OPTIONS}}
    return wrapper


@app.command("fit")
@_command
@_with_fit_options
def fit_command(
    video: Path = typer.Argument(..., help="Video file, folder of images, or an Observations .npz."),
    out: Path = typer.Option(..., "-o", "--out", help="Results folder."),
    verbose: bool = VERBOSE,
    *,
    run_options: dict,
) -> None:
    """Recover 3D hand motion from a video: detect, fit with the motion prior, write results."""
    from handmotion.pipeline import format_summary, run

    result = run(video, out, progress=_progress(), **run_options)
    typer.echo(format_summary(result.summary, out))


@app.command("batch")
@_command
@_with_fit_options
def batch_command(
    inputs: list[str] = typer.Argument(..., help="Video or Observations files, folders (searched for videos), "
                                                 "list files (.txt: one path or URI a line) or fsspec URIs."),
    out: Path = typer.Option(..., "-o", "--out", help="Output folder: OUT/<video id>/ as `handmotion fit` writes it, "
                                                      "and the manifest OUT/batch.jsonl."),
    address: Optional[str] = typer.Option(None, help="Ray cluster to run on (auto, or HEAD_IP:6379); default "
                                                     "$RAY_ADDRESS, else a local Ray on this machine's cores."),
    cpus_per_task: int = typer.Option(1, help="CPUs Ray reserves for each video."),
    verbose: bool = VERBOSE,
    *,
    run_options: dict,
) -> None:
    """Fit many videos, one Ray task each, with the options of `fit`: resumable, failures isolated, a manifest."""
    from handmotion.batch import format_batch, run_batch

    rows = run_batch(inputs, out, address=address, cpus_per_task=cpus_per_task, progress=_progress(), **run_options)
    typer.echo(format_batch(rows, out))
    if any(row["status"] == "failed" for row in rows):
        raise typer.Exit(code=2)


@app.command()
@_command
def view(
    out: Path = typer.Argument(..., help="Results folder (of `handmotion fit` or `handmotion demo`)."),
    browser: bool = typer.Option(True, "--browser/--no-browser", help="Open report.html in the web browser."),
    port: int = typer.Option(0, help="Port on 127.0.0.1 (0: a free one)."),
    verbose: bool = VERBOSE,
) -> None:
    """Serve a results folder on localhost and open its report.html; Ctrl-C stops."""
    from handmotion.view import make_server, report_url, serve

    server = make_server(out, port)
    typer.echo(f"serving {out} at {report_url(server)} (Ctrl-C to stop)")
    serve(server, open_browser=browser)


@data_app.command("prepare")
@_command
def data_prepare(
    out: Path = typer.Option(..., "-o", "--out", help="Clip-set file to write (.npz)."),
    amass: Optional[Path] = typer.Option(None, help="AMASS root folder (SMPL-H or SMPL-X npz files)."),
    amass_subsets: str = typer.Option("GRAB,TCDHands,SAMP", help="Comma-separated AMASS sub-datasets (top-level folders)."),
    grab: Optional[Path] = typer.Option(None, help="GRAB folder of its own npz files."),
    trajectories: Optional[Path] = typer.Option(None, help="Folder of 21-joint trajectory npz files."),
    trajectory_speeds: str = typer.Option(",".join(f"{v:g}" for v in TRAJECTORY_SPEEDS),
                                          help="Comma-separated playback speeds the trajectories are cut at "
                                          "(1 = as recorded, the shipped prior; 0.6 = slowed down)."),
    trajectory_stride: int = typer.Option(TRAJECTORY_CLIP_STRIDE, help="Frames between the starts of overlapping "
                                          "trajectory clips."),
    synth: int = typer.Option(0, help=f"Number of generated {CLIP_LENGTH}-frame clips to add."),
    synth_seed: int = typer.Option(0, help=f"First seed of the generated clips (training seeds are < {EVAL_SEED_BASE})."),
    val_fraction: float = typer.Option(0.1, help="Fraction of source sequences held out for validation."),
    seed: int = typer.Option(0, help="Seed of the train/validation split."),
    overwrite: bool = typer.Option(False, "--overwrite/--no-overwrite", help="Replace an existing clip-set file."),
    verbose: bool = VERBOSE,
) -> None:
    """Build a training set of prior-length clips (128 frames at 30 fps) from any mix of sources."""
    from handmotion.io import check_output_file
    from handmotion.motion.prepare import clipset_stats, format_stats, prepare_clipset

    try:
        speeds = tuple(float(v) for v in trajectory_speeds.split(",") if v.strip())
    except ValueError:
        raise ValueError(f"--trajectory-speeds must be comma-separated numbers such as 0.6,1, got {trajectory_speeds!r}") from None
    check_output_file(out, overwrite)
    prepare_clipset(
        out, amass_dir=amass, amass_subsets=tuple(s for s in amass_subsets.split(",") if s), grab_dir=grab,
        trajectories_dir=trajectories, n_synth=synth, synth_seed=synth_seed, val_fraction=val_fraction, seed=seed,
        progress=_progress(), trajectory_clip_stride=trajectory_stride, trajectory_speeds=speeds,
    )
    typer.echo(format_stats(clipset_stats(out)))


@data_app.command("stats")
@_command
def data_stats(path: Path = typer.Argument(..., help="Clip-set file."), verbose: bool = VERBOSE) -> None:
    """Print a summary of a clip set."""
    from handmotion.motion.prepare import clipset_stats, format_stats

    typer.echo(format_stats(clipset_stats(path)))


@prior_app.command("train")
@_command
def prior_train(
    data: Path = typer.Option(..., help="Clip-set file from `handmotion data prepare`."),
    out: Path = typer.Option(..., "-o", "--out", help="Training folder (checkpoints, log, loss curve)."),
    epochs: int = typer.Option(50, help="Training epochs (the shipped prior: 50)."),
    batch_size: int = typer.Option(16, help="Clips per batch (the shipped prior: 16)."),
    latent_dim: int = typer.Option(256, help="Latent dimension (the paper uses 1024)."),
    device: str = typer.Option("cpu", help="cpu or cuda."),
    seed: int = typer.Option(0, help="Seed (training is deterministic for a seed on CPU)."),
    resume: bool = typer.Option(False, "--resume/--no-resume", help="Continue from OUT/last.pt."),
    verbose: bool = VERBOSE,
) -> None:
    """Train the VAE motion prior (and fit the PCA and GMM baselines on the same clips)."""
    from handmotion.prior.train import train_prior

    if not resume and out.is_dir() and any(out.iterdir()):
        raise FileExistsError(f"training folder {out} already exists and is not empty; pass --resume to continue "
                              "its run or choose another folder")
    train_prior(data, out, epochs=epochs, batch_size=batch_size, latent_dim=latent_dim, device=device, seed=seed,
                resume=resume, progress=_progress())


@app.command()
@_command
def benchmark(
    protocol: str = typer.Option("all", help="synthetic, real, all, real-motion (real recorded motion, detector-like "
                                             "evidence), rendered (held-out real motion rendered, detected and fitted "
                                             "by the whole pipeline) or video (real clips with painted occluders)."),
    quick: bool = typer.Option(False, "--quick/--full", help="A small, fast run (what the tests run)."),
    out: Path = typer.Option(Path("out/benchmark"), "-o", "--out",
                             help="Folder for benchmark.md and benchmark.json (video.md and video.json)."),
    seed: int = typer.Option(0, help="Seed of the protocol."),
    cache: Path = typer.Option(Path("out/cache/video"), "--cache", help="Video protocol: folder of cached detections."),
    overwrite: bool = typer.Option(False, "--overwrite/--no-overwrite", help="Replace an existing output folder."),
    verbose: bool = VERBOSE,
) -> None:
    """The paper's ablation tables (per-frame, SLERP, no prior, PCA, GMM, stage 1, stage 2),
    or the video protocol's scores."""
    from handmotion.evaluate.benchmark import PROTOCOLS, run_benchmark
    from handmotion.io import atomic_dir

    names = (*PROTOCOLS, "real-motion", "rendered", "video")
    if protocol not in names:
        raise ValueError(f"--protocol must be one of {names}, got {protocol!r}")
    with atomic_dir(out, overwrite=overwrite) as tmp:
        if protocol == "real-motion":
            from handmotion.evaluate.real_motion import run_real_motion

            run_real_motion(quick=quick, out_dir=tmp, seed=seed, progress=_progress())
        elif protocol == "rendered":
            from handmotion.rendered import FULL, QUICK, run_rendered

            run_rendered(QUICK if quick else FULL, out_dir=tmp, seed=seed, progress=_progress())
        elif protocol == "video":
            from handmotion.evaluate.video_protocol import QUICK as VIDEO_QUICK, VideoSettings, run_video_protocol

            run_video_protocol(VIDEO_QUICK if quick else VideoSettings(), cache_dir=cache, out_dir=tmp,
                               progress=_progress())
        else:
            run_benchmark(protocol, quick=quick, out_dir=tmp, seed=seed, progress=_progress())
    report = {"real-motion": "real_motion.md", "rendered": "rendered.md", "video": "video.md"}.get(protocol, "benchmark.md")
    typer.echo((out / report).read_text())


@app.command()
@_command
def evaluate(
    dataset: str = typer.Option(..., help="ho3d or dexycb."),
    root: Path = typer.Option(..., help="Dataset root folder."),
    mano: Path = typer.Option(..., help="MANO_RIGHT.pkl (or its folder, with MANO_LEFT.pkl)."),
    out: Path = typer.Option(Path("out/evaluate"), "-o", "--out", help="Folder for the result tables."),
    keypoints: str = typer.Option("simulated", help="detect (MediaPipe on the images) or simulated (projected ground truth + noise)."),
    max_sequences: Optional[int] = typer.Option(None, help="Evaluate at most this many sequences."),
    seed: int = typer.Option(0, help="Seed."),
    overwrite: bool = typer.Option(False, "--overwrite/--no-overwrite", help="Replace an existing output folder."),
    verbose: bool = VERBOSE,
) -> None:
    """Run the method on HO3D v3 or DexYCB and report the paper's metrics."""
    from handmotion.evaluate.evaluate_dataset import evaluate_dataset
    from handmotion.io import atomic_dir

    if dataset not in ("ho3d", "dexycb"):
        raise ValueError(f"--dataset must be ho3d or dexycb, got {dataset!r}")
    with atomic_dir(out, overwrite=overwrite) as tmp:
        evaluate_dataset(dataset, root, mano, out_dir=tmp, keypoints=keypoints, max_sequences=max_sequences, seed=seed,
                         progress=_progress())
    typer.echo((out / f"{dataset}.md").read_text())


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
