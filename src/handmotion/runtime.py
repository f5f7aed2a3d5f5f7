"""Runtime settings shared by the compute-heavy steps.

``intra_op_threads(n)`` runs a block with PyTorch's intra-op thread count set to
``n`` and restores it afterwards. The fitter and the inverse kinematics work on
small tensors (hundreds of frames, 3x3 matrices), where intra-op threads only add
synchronisation: measured on the 2-core CI machine, one 300-frame fit took 9.8 s on
one thread and 271 s on two while another process kept the cores busy
(docs/fitting.md). One thread per fit is the default; run several tracks or videos
in parallel processes to use more cores.
"""

from __future__ import annotations

import contextlib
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
