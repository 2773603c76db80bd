"""Run a benchmark grid into a results store, resumably.

``run_bench`` builds the grid of the selected tables, skips every cell already in the store, runs
the rest on an executor and writes each row the moment it arrives (single writer: the driver), so
an interrupted run (Ctrl-C, a killed process) loses only cells in flight and a rerun resumes.

Cells that start from another cell's output (``Cell.deps``: the rows that start from the shared warm
start) run in waves: every cell whose dependencies are stored runs first (the warm starts first within
it), then the cells they release, each with its dependencies' stored arrays attached
(``Cell.inputs``) just before it is submitted. A dependent of a failed cell is stored as an error row
without running (``--retry-errors`` recomputes both).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import os
import platform
import time
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

from tqdm.auto import tqdm

from .executors import (
    CellFunction,
    Executor,
    as_cell_function,
    cell_function_name,
    crash_row,
    make_executor,
)
from .grid import BenchConfig, Cell, build_grid
from .store import ResultStore


@dataclass
class RunSummary:
    total: int
    skipped: int
    computed: int
    errors: int
    wall_s: float
    interrupted: bool
    store: ResultStore
    stored: int = -1  # cells of the grid on disk at the end (a Ctrl-C can land between write and count)

    def line(self) -> str:
        state = "interrupted" if self.interrupted else "done"
        stored = self.stored if self.stored >= 0 else self.skipped + self.computed
        text = (
            f"{state}: {stored}/{self.total} cells stored "
            f"({self.computed} new, {self.skipped} resumed, {self.errors} new errors) in {self.wall_s:.1f}s "
            f"-> {self.store.root}"
        )
        if self.errors:
            text += "\nerror cells are kept as done; see reports/errors.csv, rerun with --retry-errors"
        return text


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def pending_cells(cells: list[Cell], store: ResultStore, retry_errors: bool = False) -> list[Cell]:
    done = store.done_keys(include_errors=not retry_errors)
    return [c for c in cells if c.key not in done]


def run_bench(
    config: BenchConfig,
    cell_fn,
    store: ResultStore | str | Path,
    executor: Executor | str = "process",
    workers: int | None = None,
    progress: bool = True,
    retry_errors: bool = False,
    max_restarts: int = 3,
    executor_kwargs: dict | None = None,
) -> RunSummary:
    """Compute every missing cell of ``config``'s tables; returns a summary (does not raise on Ctrl-C).

    ``cell_fn`` is a ``"module:function"`` string, a :class:`CellFunction` or (serial executor / tests)
    a picklable callable. ``executor`` is an :class:`Executor` or one of "process", "serial", "ray".
    """
    store = store if isinstance(store, ResultStore) else ResultStore(store)
    fn = as_cell_function(cell_fn)
    if isinstance(fn, CellFunction):
        fn.check()
    cells = build_grid(config)
    todo = pending_cells(cells, store, retry_errors)
    own_executor = not isinstance(executor, Executor)
    ex = make_executor(executor, workers, **(executor_kwargs or {})) if own_executor else executor
    started = time.perf_counter()
    store.write_manifest(
        {
            "config": config.to_dict(),
            "cell_function": cell_function_name(fn),
            "cells": len(cells),
            "updated": _now(),
            "python": platform.python_version(),
        }
    )
    store.append_log(
        {
            "event": "start",
            "at": _now(),
            "pid": os.getpid(),
            "executor": ex.name,
            "todo": len(todo),
            "workers": getattr(ex, "workers", None),
            "cells": len(cells),
        }
    )
    computed = errors = restarts = 0
    interrupted = False
    bar = tqdm(
        total=len(cells),
        initial=len(cells) - len(todo),
        desc="bench",
        unit="cell",
        disable=not progress,
        dynamic_ncols=True,
        smoothing=0.05,
    )
    remaining = {c.key: c for c in todo}
    status = {r["key"]: r.get("status") for r in store.rows()}

    def attach(cell: Cell) -> Cell:
        if not cell.deps:
            return cell
        return dataclasses.replace(cell, inputs={d: store.load_arrays(d) for d in cell.deps})

    def record(cell: Cell, row: dict, arrays: dict) -> None:
        nonlocal computed, errors
        store.write(row, arrays)
        status[cell.key] = row["status"]
        remaining.pop(cell.key, None)
        computed += 1
        if row["status"] != "ok":
            errors += 1
            bar.set_postfix(errors=errors, refresh=False)
        bar.update(1)

    try:
        while remaining:
            wave, failed = next_wave(remaining.values(), status)
            for cell, dep in failed:
                record(cell, dependency_error_row(cell, dep, store.read(dep)), {})
            if not wave:
                continue
            try:
                for cell, row, arrays in ex.run(fn, wave, prepare=attach):
                    record(cell, row, arrays)
            except BrokenProcessPool:
                # A worker died (e.g. killed by the OOM killer): finished cells are stored, start a
                # fresh pool for the rest; a cell that kills every pool is not retried forever.
                restarts += 1
                ex.shutdown(cancel=True)
                if restarts > max_restarts:
                    raise RuntimeError(
                        f"worker processes died {restarts} times; {len(remaining)} cells left; rerun to "
                        "resume (or use --executor serial to see the crash)"
                    ) from None
    except KeyboardInterrupt:
        interrupted = True
    except Exception as err:
        # Ctrl-C inside a library's cleanup can surface as another error whose context is the
        # KeyboardInterrupt (zipfile closing the npz being serialised raises ValueError): still an
        # interrupt. Nothing half-written is stored: a cell's files are written atomically after it is
        # serialised in memory.
        if not caused_by_interrupt(err):
            raise
        interrupted = True
    finally:
        bar.close()
        if own_executor or interrupted:
            ex.shutdown(cancel=interrupted)
        wall = time.perf_counter() - started
        store.append_log(
            {
                "event": "end",
                "at": _now(),
                "pid": os.getpid(),
                "computed": computed,
                "errors": errors,
                "wall_s": wall,
                "interrupted": interrupted,
                "remaining": len(remaining),
            }
        )
    summary = RunSummary(len(cells), len(cells) - len(todo), computed, errors, wall, interrupted, store)
    if interrupted:
        keys = {c.key for c in cells}
        summary.stored = len(keys & store.done_keys())
    return summary


def caused_by_interrupt(err: BaseException) -> bool:
    """Whether a KeyboardInterrupt is in ``err``'s chain of causes and contexts."""
    seen = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, KeyboardInterrupt):
            return True
        seen.add(id(err))
        err = err.__cause__ or err.__context__
    return False


def next_wave(cells, status: dict[str, str | None]) -> tuple[list[Cell], list[tuple[Cell, str]]]:
    """(cells whose dependencies are all stored ok, warm starts first; (cell, failed dependency) pairs).

    ``status``: key -> "ok" / "error" of the stored cells. A cell waits while a dependency is still
    to be computed; one whose dependency is stored as an error, or is neither stored nor pending, fails.
    """
    cells = list(cells)
    pending = {c.key for c in cells}
    ready, failed = [], []
    for c in cells:
        bad = next((d for d in c.deps if d not in pending and status.get(d) != "ok"), None)
        if bad is not None:
            failed.append((c, bad))
        elif not any(d in pending for d in c.deps):
            ready.append(c)
    if not ready and not failed and cells:
        raise RuntimeError(f"cyclic cell dependencies among {len(cells)} cells, e.g. {cells[0].key}")
    # cells others depend on first, so that the next wave is released as early as possible
    needed = {d for c in cells for d in c.deps}
    ready.sort(key=lambda c: c.key not in needed)
    return ready, failed


def dependency_error_row(cell: Cell, dep: str, dep_row: dict | None) -> dict:
    """The error row of a cell whose dependency failed (it is not run)."""
    row = crash_row(cell, "")
    why = (dep_row or {}).get("error") or "not in the store"
    row["error"] = f"DependencyFailed: {dep} failed ({why})"
    return row


def bench_wall_time(store: ResultStore) -> float:
    """Total wall time of all invocations that wrote into this store (for the timing table)."""
    return float(sum(e.get("wall_s", 0.0) for e in store.read_log() if e.get("event") == "end"))
