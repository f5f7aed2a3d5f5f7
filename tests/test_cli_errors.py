"""Every bad input to the command line: exit code 2, exactly one line on stderr (no
traceback), no output folder, no parent folder created for it, no temporary left.

One table: each case builds its input files in a fresh folder and gives the
arguments; the command runs in-process (typer's runner) so a case costs the
command's own work, not a Python start-up.
"""

from __future__ import annotations

import inspect
import pickle
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import av
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from handmotion.cli import app
from handmotion.evaluate.simulate import SimConfig, simulate
from handmotion.hand import load_hand_model
from handmotion.motion.synth import generate_motion
from conftest import random_mano_arrays, write_chumpy_pickle


def _runner() -> CliRunner:
    """A runner that keeps stderr apart (click < 8.2 needs mix_stderr=False; 8.2 always does)."""
    if "mix_stderr" in inspect.signature(CliRunner.__init__).parameters:
        return CliRunner(mix_stderr=False)
    return CliRunner()


def _plain_video(path: Path, frames: int = 8) -> Path:
    """A short clip of flat grey frames: readable, no hands."""
    with av.open(str(path), mode="w") as out:
        stream = out.add_stream("libx264", rate=30)
        stream.width, stream.height, stream.pix_fmt = 96, 64, "yuv420p"
        for i in range(frames):
            frame = av.VideoFrame.from_ndarray(np.full((64, 96, 3), 20 * i, np.uint8), format="rgb24")
            for packet in stream.encode(frame):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)
    return path


def _observations(path: Path) -> Path:
    """A valid 16-frame Observations file of simulated evidence."""
    model = load_hand_model("openhand")
    sim = simulate(generate_motion(16, 1_000_000_011), model, seed=3, config=SimConfig())
    sim.observations.save(path)
    return path


def _mano(folder: Path, drop: str | None = None) -> Path:
    arrays = random_mano_arrays(64, seed=0)
    if drop is not None:
        del arrays[drop]
    path = folder / "MANO_RIGHT.pkl"
    write_chumpy_pickle(path, arrays)
    return path


def _truncate(path: Path, fraction: float = 0.5) -> Path:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * fraction)])
    return path


def _write(path: Path, data: bytes | str) -> Path:
    (path.write_bytes if isinstance(data, bytes) else path.write_text)(data)
    return path


def _no_mediapipe(monkeypatch) -> None:
    for name in [m for m in sys.modules if m == "mediapipe" or m.startswith("mediapipe.")] or ["mediapipe"]:
        monkeypatch.setitem(sys.modules, name, None)  # `import mediapipe...` now raises ImportError


def _diverging_fit(monkeypatch) -> None:
    """Every loss evaluates to NaN: the optimiser's divergence guard restarts, then gives up."""
    from handmotion.fit import optimize

    monkeypatch.setattr(optimize, "_weighted_total", lambda terms, stage: sum(terms.values()) * float("nan"))


@dataclass(frozen=True)
class Case:
    """``args(d)`` builds the inputs in folder ``d`` and returns the arguments (``{out}``
    stands for the output folder); ``patch`` breaks something in-process first;
    ``expect``: a fragment of the one error line."""

    name: str
    args: Callable[[Path], list[str]]
    expect: str
    patch: Callable | None = None
    existing_out: bool = False


FAST = ["--fast", "--no-tta"]
CASES = [
    Case("missing input", lambda d: ["fit", str(d / "nope.mp4"), "-o", "{out}"], "input not found"),
    Case("text file named .mp4", lambda d: ["fit", str(_write(d / "junk.mp4", "not a video")), "-o", "{out}"],
         "readable video"),
    Case("empty file", lambda d: ["fit", str(_write(d / "empty.mp4", b"")), "-o", "{out}"], "empty.mp4"),
    Case("video without hands", lambda d: ["fit", str(_plain_video(d / "plain.mp4")), "-o", "{out}", *FAST],
         "no hands detected"),
    Case("detect: video without hands", lambda d: ["detect", str(_plain_video(d / "plain.mp4")), "-o", "{out}",
                                                   "--no-tta", "--model-complexity", "0"], "no hands detected"),
    Case("unwritable output folder (a file in the path)",
         lambda d: ["fit", str(_observations(d / "obs.npz")), "-o", str(_write(d / "afile", "x") / "out"), *FAST],
         "cannot create output folder"),
    Case("malformed intrinsics", lambda d: ["fit", str(_plain_video(d / "v.mp4")), "-o", "{out}",
                                            "--intrinsics", "1,2,3"], "--intrinsics expects"),
    Case("existing output folder", lambda d: ["fit", str(_observations(d / "obs.npz")), "-o", "{out}", *FAST],
         "pass --overwrite", existing_out=True),
    Case("benchmark into an existing folder", lambda d: ["benchmark", "--quick", "-o", "{out}"], "pass --overwrite",
         existing_out=True),
    Case("corrupt --hand-model pickle",
         lambda d: ["fit", str(_observations(d / "obs.npz")), "-o", "{out}", "--hand-model",
                    str(_write(d / "MANO_RIGHT.pkl", b"\x80\x02garbage" * 50)), *FAST], "not a readable MANO model file"),
    Case("truncated --hand-model pickle",
         lambda d: ["fit", str(_observations(d / "obs.npz")), "-o", "{out}", "--hand-model",
                    str(_truncate(_mano(d))), *FAST], "not a readable MANO model file"),
    Case("MANO file missing an array",
         lambda d: ["fit", str(_observations(d / "obs.npz")), "-o", "{out}", "--hand-model", str(_mano(d, drop="f")),
                    *FAST], "missing arrays ['f']"),
    Case("MANO pickle that would run code",
         lambda d: ["fit", str(_observations(d / "obs.npz")), "-o", "{out}", "--hand-model",
                    str(_write(d / "MANO_RIGHT.pkl", pickle.dumps({"f": _Exploit()}, protocol=2))), *FAST],
         "refusing to unpickle"),
    Case("truncated .npz hand model",
         lambda d: ["fit", str(_observations(d / "obs.npz")), "-o", "{out}", "--hand-model",
                    str(_truncate(_openhand_npz(d / "hand_right.npz"))), *FAST], "not a readable .npz hand model"),
    Case("truncated Observations file", lambda d: ["fit", str(_truncate(_observations(d / "obs.npz"))), "-o", "{out}",
                                                   *FAST], "not a readable .npz observations file"),
    Case("malformed Observations file", lambda d: ["fit", str(_malformed_observations(d / "obs.npz")), "-o", "{out}",
                                                   *FAST], "not a valid observations file"),
    Case("--prior not a checkpoint",
         lambda d: ["fit", str(_observations(d / "obs.npz")), "-o", "{out}", "--prior",
                    str(_write(d / "prior.pt", b"PK\x03\x04 not really")), *FAST], "not a handmotion prior checkpoint"),
    Case("--prior a torch file of something else",
         lambda d: ["fit", str(_observations(d / "obs.npz")), "-o", "{out}", "--prior", str(_torch_file(d / "w.pt")),
                    *FAST], "not a handmotion prior checkpoint"),
    Case("MediaPipe missing", lambda d: ["fit", str(_plain_video(d / "v.mp4")), "-o", "{out}", *FAST],
         "MediaPipe is needed", patch=_no_mediapipe),
    Case("fit divergence guard gives up", lambda d: ["fit", str(_observations(d / "obs.npz")), "-o", "{out}", *FAST],
         "diverged", patch=_diverging_fit),
    Case("data prepare onto an existing file",
         lambda d: ["data", "prepare", "-o", str(_write(d / "clips.npz", "mine")), "--synth", "2"], "pass --overwrite"),
    Case("data prepare: damaged AMASS file",
         lambda d: ["data", "prepare", "-o", str(d / "clips.npz"), "--amass", str(_damaged_amass(d / "amass")), "--synth", "0"],
         "amass.npz is damaged"),
    Case("data prepare: trajectory speeds not numbers",
         lambda d: ["data", "prepare", "-o", str(d / "clips.npz"), "--synth", "2", "--trajectory-speeds", "slow,1"],
         "--trajectory-speeds must be comma-separated numbers"),
    Case("data prepare: a trajectory speed of zero",
         lambda d: ["data", "prepare", "-o", str(d / "clips.npz"), "--synth", "2", "--trajectory-speeds", "0,1"],
         "trajectory_speeds must be distinct positive numbers"),
    Case("prior train: not a clip set",
         lambda d: ["prior", "train", "--data", str(_write(d / "c.npz", "x")), "-o", "{out}"], "not a readable"),
]


class _Exploit:
    def __reduce__(self):
        import os

        return (os.system, ("echo unpickled-code-ran",))


def _openhand_npz(path: Path) -> Path:
    from handmotion.hand.mano import save_hand_model_npz

    save_hand_model_npz(load_hand_model("openhand"), path)
    return path


def _malformed_observations(path: Path) -> Path:
    good = _observations(path)
    with np.load(good) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["image_size"] = np.array(640)  # a scalar where (w, h) belongs
    np.savez(path, **arrays)
    return path


def _damaged_amass(root: Path) -> Path:
    """An AMASS root whose one motion file has zeroed bytes inside its 'poses' member."""
    path = root / "GRAB" / "s1" / "amass.npz"
    path.parent.mkdir(parents=True)
    np.savez(path, poses=np.random.default_rng(0).normal(0, 0.1, (200, 156)), mocap_framerate=np.array(120.0))
    data = bytearray(path.read_bytes())
    data[len(data) // 3 : len(data) // 3 + 64] = bytes(64)
    path.write_bytes(bytes(data))
    return root


def _torch_file(path: Path) -> Path:
    torch.save({"weights": torch.zeros(3)}, path)
    return path


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bad_input_gives_one_line_and_exit_code_2(case: Case, tmp_path: Path, monkeypatch) -> None:
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    parent = tmp_path / "runs"
    out = parent / "a" / "out"  # two parent folders the command would have to create
    if case.existing_out:
        out.mkdir(parents=True)
        (out / "mine.txt").write_text("keep")
    args = [a.replace("{out}", str(out)) for a in case.args(inputs)]
    if case.patch is not None:
        case.patch(monkeypatch)
    result = _runner().invoke(app, args)
    lines = result.stderr.splitlines()
    assert result.exit_code == 2, (result.exit_code, result.stderr, repr(result.exception))
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert case.expect in lines[0] and "Traceback" not in result.stderr and "weights_only" not in lines[0]
    if case.existing_out:
        assert sorted(p.name for p in out.iterdir()) == ["mine.txt"]
        assert sorted(p.name for p in parent.iterdir()) == ["a"] and sorted(p.name for p in out.parent.iterdir()) == ["out"]
    else:
        assert not parent.exists(), sorted(p.relative_to(tmp_path).as_posix() for p in parent.rglob("*"))
    hidden = [p for p in tmp_path.rglob(".*")]
    assert not hidden, hidden


def test_verbose_shows_the_traceback(tmp_path: Path) -> None:
    result = _runner().invoke(app, ["fit", str(tmp_path / "nope.mp4"), "-o", str(tmp_path / "o"),
                                                      "--verbose"])
    assert result.exit_code != 2 and isinstance(result.exception, FileNotFoundError)
