"""The results store: one JSON file per finished cell under ``<root>/cells/``.

Each file is written to a temporary name, fsynced and moved into place with ``os.replace``, so a
reader sees either the whole row or nothing; a torn or corrupt file (e.g. from a disk-full or a
copy interrupted outside this code) is treated as not done and recomputed. Optional per-cell
arrays (generated joints, embeddings) go to ``<root>/arrays/<key>.npz`` *before* the JSON, so a
row on disk always has its arrays.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # not supported on every platform (e.g. Windows)
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that ``path`` is never observed half-written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    _fsync_dir(path.parent)


def _jsonable(obj: Any) -> Any:
    """Plain JSON types; non-finite floats become None (JSON has no NaN)."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    return obj


def array_digest(a) -> str:
    """SHA-256 (16 hex) of an array's float32 bytes (C order): how a cell that starts from a stored
    array (the shared warm start's x_T) records which one it read, checkable against the store."""
    import hashlib

    return hashlib.sha256(np.ascontiguousarray(np.asarray(a, dtype=np.float32)).tobytes()).hexdigest()[:16]


class ResultStore:
    """Finished cells of one run. ``root`` is ``results/<run>``."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.cells_dir = self.root / "cells"
        self.arrays_dir = self.root / "arrays"
        self.cells_dir.mkdir(parents=True, exist_ok=True)

    def cell_path(self, key: str) -> Path:
        return self.cells_dir / f"{key}.json"

    def arrays_path(self, key: str) -> Path:
        return self.arrays_dir / f"{key}.npz"

    def write(self, row: dict, arrays: dict[str, np.ndarray] | None = None) -> None:
        """Store one finished cell (``row["key"]`` names it); arrays first, then the row."""
        key = row["key"]
        if arrays:
            import io

            buf = io.BytesIO()
            np.savez_compressed(buf, **{k: np.asarray(v) for k, v in arrays.items()})
            atomic_write_bytes(self.arrays_path(key), buf.getvalue())
        data = json.dumps(_jsonable(row), sort_keys=True, allow_nan=False).encode()
        atomic_write_bytes(self.cell_path(key), data)

    def read(self, key: str) -> dict | None:
        """The row of ``key``, or None when absent or unreadable (torn / corrupt)."""
        path = self.cell_path(key)
        try:
            row = json.loads(path.read_bytes())
        except FileNotFoundError:
            return None
        except (json.JSONDecodeError, UnicodeDecodeError, OSError) as err:
            warnings.warn(f"ignoring unreadable cell file {path}: {err}", stacklevel=2)
            return None
        if not isinstance(row, dict) or row.get("key") != key:
            warnings.warn(f"ignoring malformed cell file {path}", stacklevel=2)
            return None
        return row

    def rows(self) -> list[dict]:
        out = []
        for path in sorted(self.cells_dir.glob("*.json")):
            row = self.read(path.stem)
            if row is not None:
                out.append(row)
        return out

    def done_keys(self, include_errors: bool = True) -> set[str]:
        """Keys with a readable row; error rows count unless ``include_errors`` is False."""
        return {r["key"] for r in self.rows() if include_errors or r.get("status") == "ok"}

    def load_arrays(self, key: str) -> dict[str, np.ndarray]:
        path = self.arrays_path(key)
        if not path.exists():
            return {}
        with np.load(path, allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files}

    def dataframe(self) -> pd.DataFrame:
        """One row per stored cell; metrics flattened to columns, timings as ``time_<name>``."""
        records, numeric = [], set()
        for r in self.rows():
            rec = {k: v for k, v in r.items() if k not in ("metrics", "timings", "info")}
            rec.update(r.get("metrics") or {})
            rec.update({f"time_{k}": v for k, v in (r.get("timings") or {}).items()})
            numeric.update(r.get("metrics") or {})
            numeric.update(f"time_{k}" for k in (r.get("timings") or {}))
            for k, v in (r.get("info") or {}).items():
                rec[f"info_{k}"] = json.dumps(v) if isinstance(v, (dict, list)) else v
            records.append(rec)
        df = pd.DataFrame.from_records(records)
        for col in numeric:  # JSON null (a NaN metric) -> NaN; booleans stay bool when complete
            if df[col].isna().any() or df[col].dtype == object:
                try:
                    df[col] = pd.to_numeric(df[col])
                except (TypeError, ValueError):
                    pass  # a non-numeric metric (e.g. a label) stays as it is
        if len(df):
            df = df.sort_values(["task", "method", "sample", "config_hash"], kind="stable").reset_index(
                drop=True
            )
        return df

    # run-level metadata: the config of the latest invocation and a log of invocations
    def write_manifest(self, manifest: dict) -> None:
        atomic_write_bytes(self.root / "run.json", json.dumps(_jsonable(manifest), indent=2).encode())

    def read_manifest(self) -> dict:
        path = self.root / "run.json"
        return json.loads(path.read_text()) if path.exists() else {}

    def append_log(self, entry: dict) -> None:
        """Append one JSON line to ``invocations.jsonl`` (fsynced; a torn last line is skipped on read)."""
        path = self.root / "invocations.jsonl"
        with open(path, "a", encoding="utf-8") as fh:
            fh.write(json.dumps(_jsonable(entry), sort_keys=True) + "\n")
            fh.flush()
            os.fsync(fh.fileno())

    def read_log(self) -> list[dict]:
        path = self.root / "invocations.jsonl"
        if not path.exists():
            return []
        out = []
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue  # a torn last line from a killed run
        return out
