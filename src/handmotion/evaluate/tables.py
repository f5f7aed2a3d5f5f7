"""Result tables: rows of metrics -> markdown, and the benchmark's results folder files.

A table is a list of rows, each a dict with ``"label"`` and either metric values
(keys of ``columns``) or ``"skipped"`` (the reason, printed in place of the numbers).
Missing or non-finite values print as ``-``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from handmotion.io import atomic_path, write_json


@dataclass(frozen=True)
class Column:
    """One metric column: the key in a row, its header (with unit) and number format."""

    key: str
    header: str
    fmt: str = "{:.2f}"


#: The paper's joint columns (mm; RA-ACC mm/frame^2 as HMP's code reports it).
JOINT_COLUMNS: tuple[Column, ...] = (
    Column("PA-MPJPE", "PA-MPJPE (mm)"),
    Column("RA-MPJPE", "RA-MPJPE (mm)"),
    Column("RA-ACC", "RA-ACC (mm/frame²)"),
)
#: Vertex columns, where the ground truth has a mesh.
VERTEX_COLUMNS: tuple[Column, ...] = (
    Column("PA-MPVPE", "PA-MPVPE (mm)"),
    Column("F@5", "F@5mm", "{:.3f}"),
    Column("F@15", "F@15mm", "{:.3f}"),
)


def _cell(value: Any, fmt: str) -> str:
    if value is None or not isinstance(value, (int, float)) or not math.isfinite(value):
        return "-"
    return fmt.format(value)


def markdown_table(rows: Sequence[dict[str, Any]], columns: Sequence[Column], label_header: str = "method") -> str:
    """A GitHub markdown table: one line per row; skipped rows name their reason."""
    lines = [
        "| " + " | ".join([label_header, *(c.header for c in columns)]) + " |",
        "|" + "|".join([" --- "] + [" ---: "] * len(columns)) + "|",
    ]
    for row in rows:
        if row.get("skipped"):
            cells = [f"skipped: {row['skipped']}"] + [""] * (len(columns) - 1)
        else:
            cells = [_cell(row.get(c.key), c.fmt) for c in columns]
        lines.append("| " + " | ".join([str(row["label"]), *cells]) + " |")
    return "\n".join(lines)


def write_results(out_dir: str | os.PathLike, name: str, markdown: str, payload: dict[str, Any]) -> tuple[Path, Path]:
    """Write ``out_dir/<name>.md`` and ``out_dir/<name>.json`` (each atomically; the
    folder is created). Returns both paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md_path, json_path = out / f"{name}.md", out / f"{name}.json"
    write_json(json_path, payload)
    with atomic_path(md_path) as tmp:
        tmp.write_text(markdown.rstrip() + "\n")
    return md_path, json_path
