"""Runtime settings shared by the compute-heavy steps.

``intra_op_threads(n)`` runs a block with PyTorch's intra-op thread count set to
``n`` and restores it afterwards. The fitter and the inverse kinematics work on
small tensors (hundreds of frames, 3x3 matrices), where intra-op threads only add
synchronisation (docs/fitting.md, "Speed": a second thread makes the fit slower on
the 2-vCPU machine, and spins against any other busy process). One thread per fit is
the default; run several tracks or videos in parallel processes to use more cores.

``flushed_denormals()`` runs a block with subnormal floats flushed to zero on the
calling thread. Some of the shipped decoder's activations and gradients fall into the
subnormal range (below 1.2e-38), where x86 arithmetic is many times slower; flushed, a
fit runs about twice as fast and its result does not move (docs/fitting.md,
``benchmarks/fit_speed.py``).

Also here: where the shared real data is found (``shared_data_root``) and the one
device check (``check_device``).
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Iterator

import torch


@contextlib.contextmanager
def intra_op_threads(n: int | None) -> Iterator[None]:
    """Set ``torch.set_num_threads(n)`` inside the block (``None``: leave it alone)."""
    if n is None:
        yield
        return
    if n < 1:
        raise ValueError(f"thread count must be >= 1, got {n}")
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _denormals_flushed() -> bool:
    """Whether this thread currently flushes subnormal floats (a subnormal operand reads as 0)."""
    tiny = torch.tensor([1e-40], dtype=torch.float32)
    return bool((tiny * 1.0).item() == 0.0)


@contextlib.contextmanager
def flushed_denormals() -> Iterator[None]:
    """Flush subnormal floats to zero (``torch.set_flush_denormal``) inside the block and
    restore this thread's previous mode afterwards. CPUs without the mode leave it off."""
    before = _denormals_flushed()
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(before)


#: Environment variable naming the shared real-data folder (tests, benchmarks, protocols).
SHARED_DATA_ENV = "HANDMOTION_SHARED_DATA"


def shared_data_root(data_root: str | os.PathLike | None = None) -> Path:
    """The shared real-data folder: ``data_root``, else $HANDMOTION_SHARED_DATA, else
    ``<repo>/../shared/data`` (a source checkout's neighbour). Not checked for existence."""
    if data_root is not None:
        return Path(data_root)
    if os.environ.get(SHARED_DATA_ENV):
        return Path(os.environ[SHARED_DATA_ENV])
    return Path(__file__).resolve().parents[2].parent / "shared" / "data"


def check_device(device: str | torch.device) -> str:
    """``device`` as a string after checking it: "cpu", "cuda" or "cuda:N", the CUDA ones
    only where a CUDA device is available. ValueError naming the problem otherwise."""
    text = str(device)
    if text != "cpu" and text != "cuda" and not text.startswith("cuda:"):
        raise ValueError(f"device must be cpu or cuda (cuda:N), got {text!r}")
    if text.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device {text} requested but no CUDA device is available; use --device cpu")
    return text
