"""Atomic file output: results are complete or absent, never half-written."""

from __future__ import annotations

import csv
import gzip
import io
import json
import os
import tempfile
from pathlib import Path

import numpy as np


def check_out_folder(path) -> Path:
    """An output folder: ValueError if the path exists and is not a folder."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"output folder {path} is a file")
    return path


def atomic_write_bytes(path, data: bytes) -> None:
    """Write `data` to `path` through a temporary file in the same folder and a rename.

    In a multi-process run only process 0 writes (devices.is_writer)."""
    from cdmjax.swarm.devices import is_writer

    if not is_writer():
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp creates 0600; give results the usual mode
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path, text: str) -> None:
    """Atomically write a text file."""
    atomic_write_bytes(path, text.encode())


def atomic_write_json(path, obj) -> None:
    """Atomically write JSON (sorted keys, indented)."""
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def atomic_write_csv(path, rows: list[dict], fieldnames=None) -> None:
    """Atomically write a list of dicts as CSV (gzip-compressed when the name ends in .gz)."""
    fieldnames = fieldnames or (list(rows[0]) if rows else [])
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fieldnames, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: _fmt(r.get(k)) for k in fieldnames})
    if str(path).endswith(".gz"):
        # mtime=0: the same rows give the same bytes
        atomic_write_bytes(path, gzip.compress(buf.getvalue().encode(), mtime=0))
    else:
        atomic_write_text(path, buf.getvalue())


def atomic_write_npz(path, **arrays) -> None:
    """Atomically write a compressed .npz archive."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def read_csv(path) -> list[dict]:
    """Read a CSV file (or a .gz one) into a list of dicts (strings)."""
    opener = gzip.open if str(path).endswith(".gz") else open
    with opener(path, "rt", newline="") as f:
        return list(csv.DictReader(f))


def _fmt(v):
    if isinstance(v, float):
        return "nan" if np.isnan(v) else f"{v:.7g}"
    return v
