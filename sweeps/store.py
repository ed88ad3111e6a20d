"""The sweep's output folder: one Parquet file per finished chunk, and a manifest.

``DIR/cases/chunk-00007.parquet`` holds chunk 7's rows; it is written under a temporary
name and renamed, so a file that exists is complete. ``DIR/manifest.json`` records the
configuration's digest, so ``--resume`` continues only the sweep that was started there.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from control_core.validation import ParameterError
from sweeps.config import SweepConfig

CASES_DIR = "cases"
MANIFEST = "manifest.json"
CONFIG_COPY = "sweep.toml"
_CHUNK = re.compile(r"chunk-(\d{5})\.parquet$")


def chunk_path(out_dir: Path, chunk: int) -> Path:
    """Parquet file of ``chunk``."""
    return out_dir / CASES_DIR / f"chunk-{chunk:05d}.parquet"


def prepare(out_dir: Path, config: SweepConfig, *, resume: bool) -> set[int]:
    """Create or reopen the folder; returns the chunks already done (empty unless resuming).

    Raises:
        ParameterError: The folder holds another sweep, or results without ``--resume``.
    """
    manifest = out_dir / MANIFEST
    if manifest.exists():
        recorded = json.loads(manifest.read_text(encoding="utf-8")).get("digest")
        if recorded != config.digest():
            raise ParameterError("--out", f"{out_dir} holds a sweep of another configuration; choose another folder")
        done = done_chunks(out_dir)
        if done and not resume:
            raise ParameterError(
                "--out", f"{out_dir} already holds {len(done)} finished chunks; add --resume to continue"
            )
        return done if resume else set()
    (out_dir / CASES_DIR).mkdir(parents=True, exist_ok=True)
    info = {"digest": config.digest(), "cases": config.cases, "chunks": config.n_chunks, "seed": config.seed}
    manifest.write_text(json.dumps(info, indent=2), encoding="utf-8")
    (out_dir / CONFIG_COPY).write_text(config.source, encoding="utf-8")
    return set()


def done_chunks(out_dir: Path) -> set[int]:
    """Indices of the chunks whose file is complete."""
    folder = out_dir / CASES_DIR
    if not folder.is_dir():
        return set()
    return {int(m.group(1)) for p in folder.iterdir() if (m := _CHUNK.match(p.name))}


def write_chunk(out_dir: Path, chunk: int, columns: dict[str, Any]) -> Path:
    """Write one chunk's rows (atomically: a temporary file renamed)."""
    path = chunk_path(out_dir, chunk)
    tmp = path.with_suffix(".parquet.tmp")
    pq.write_table(pa.table(columns), tmp)
    os.replace(tmp, path)
    return path


def read_dataset(out_dir: Path) -> pa.Table:
    """Every finished chunk's rows, in chunk order."""
    paths = sorted((out_dir / CASES_DIR).glob("chunk-*.parquet"))
    if not paths:
        raise ParameterError("--out", f"{out_dir} holds no finished chunk")
    return pa.concat_tables([pq.read_table(p) for p in paths])
