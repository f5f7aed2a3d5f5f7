"""Shape checks: the one helper every public function uses to validate tensors."""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

Dim = int | str | None


def check_shape(x: torch.Tensor | np.ndarray, expected: Sequence[Dim], name: str) -> None:
    """Raise ValueError unless ``x.shape`` matches ``expected``.

    ``expected`` lists the trailing dimensions. An entry ``None`` or a string
    (a symbolic name such as ``"T"``) matches any size; equal strings must have
    equal sizes. A leading ``...`` entry allows any batch prefix.

    Example: ``check_shape(pose, ("...", 15, 3), "hand_pose")``.
    """
    shape = tuple(x.shape)
    dims = list(expected)
    batch = bool(dims) and dims[0] == "..."
    if batch:
        dims = dims[1:]
    ok = len(shape) >= len(dims) if batch else len(shape) == len(dims)
    bound: dict[str, int] = {}
    if ok:
        tail = shape[len(shape) - len(dims):] if dims else ()
        for got, want in zip(tail, dims):
            if isinstance(want, int) and got != want:
                ok = False
            elif isinstance(want, str):
                if bound.setdefault(want, got) != got:
                    ok = False
    if not ok:
        want_txt = "(" + ", ".join("..." if d == "..." else str(d) for d in expected) + ")"
        raise ValueError(f"{name}: expected shape {want_txt}, got {shape}")
