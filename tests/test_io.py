"""Atomic output: nothing half-written, existing results refused unless overwrite."""

from __future__ import annotations

import os

import numpy as np
import pytest

from handmotion.io import atomic_dir, atomic_path, load_npz, save_npz


def test_atomic_path_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "result.json"
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("partial")
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_atomic_path_writes_ordinary_permissions(tmp_path):
    with atomic_path(tmp_path / "a.txt") as tmp:
        tmp.write_text("ok")
    mode = os.stat(tmp_path / "a.txt").st_mode & 0o777
    assert mode & 0o044  # readable by group/others under a normal umask, not mkstemp's 0600


def test_atomic_dir_refuses_existing_and_replaces_with_overwrite(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with pytest.raises(FileExistsError, match="overwrite"):
        with atomic_dir(out):
            pass
    with atomic_dir(out, overwrite=True) as tmp:
        (tmp / "new.txt").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_atomic_dir_failure_keeps_previous_results(tmp_path):
    out = tmp_path / "out"
    with atomic_dir(out) as tmp:
        (tmp / "a.txt").write_text("a")
    with pytest.raises(ValueError):
        with atomic_dir(out, overwrite=True) as tmp:
            (tmp / "b.txt").write_text("b")
            raise ValueError("bad input")
    assert sorted(p.name for p in out.iterdir()) == ["a.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_npz_round_trip_with_meta(tmp_path):
    save_npz(tmp_path / "x.npz", {"a": np.arange(3)}, meta={"seed": 1})
    arrays, meta = load_npz(tmp_path / "x.npz")
    assert arrays["a"].tolist() == [0, 1, 2] and meta == {"seed": 1}
