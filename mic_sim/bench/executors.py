"""Where cells run: in-process, in a spawn process pool (default) or on a Ray cluster.

The runner depends on the real benchmark only through a *cell function*
``fn(cell: Cell) -> dict`` returning ``{"metrics": {...}, "pass_reason": str, "timings": {...},
"arrays": {...}, "info": {...}}`` (only ``metrics`` is required; it must hold every name in
``grid.SAMPLE_METRICS``). Worker processes receive it as a picklable :class:`CellFunction`
(``"package.module:attr"``), resolved once per process, so heavy set-up (loading the prior) can be
cached by the cell code and nothing unpicklable crosses process boundaries.
"""

from __future__ import annotations

import importlib
import multiprocessing as mp
import os
import signal
import sys
import time
import traceback
import warnings
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Any

from .grid import SAMPLE_METRICS, Cell

THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS")


@dataclass(frozen=True)
class CellFunction:
    """A picklable reference ``"module:attr"`` to a cell function.

    With ``factory=True`` the target is called once per process with ``kwargs`` and must return the
    cell function (e.g. one that closes over a loaded prior).
    """

    target: str
    kwargs: dict = field(default_factory=dict, hash=False, compare=False)
    factory: bool = False

    def resolve(self) -> Callable[[Cell], dict]:
        cached = _RESOLVED.get(self.cache_key)
        if cached is not None:
            return cached
        module_name, sep, attr = self.target.partition(":")
        if not sep or not module_name or not attr:
            raise ValueError(f"cell function must look like 'package.module:function', got {self.target!r}")
        obj: Any = importlib.import_module(module_name)
        for part in attr.split("."):
            obj = getattr(obj, part)
        fn = obj(**self.kwargs) if self.factory else obj
        if not callable(fn):
            raise TypeError(f"{self.target} is not callable")
        _RESOLVED[self.cache_key] = fn
        return fn

    def check(self) -> None:
        """Fail fast in the driver (a typo would otherwise store every cell as an error row)."""
        module_name, sep, attr = self.target.partition(":")
        if not sep or not module_name or not attr:
            raise ValueError(f"cell function must look like 'package.module:function', got {self.target!r}")
        obj: Any = importlib.import_module(module_name)
        for part in attr.split("."):
            obj = getattr(obj, part)
        if not callable(obj):
            raise TypeError(f"{self.target} is not callable")

    @property
    def cache_key(self) -> tuple:
        return (self.target, self.factory, tuple(sorted((k, repr(v)) for k, v in self.kwargs.items())))

    @property
    def name(self) -> str:
        return self.target


_RESOLVED: dict[tuple, Callable] = {}


def as_cell_function(fn: str | CellFunction | Callable) -> CellFunction | Callable:
    if isinstance(fn, str):
        return CellFunction(fn)
    if isinstance(fn, CellFunction) or callable(fn):
        return fn
    raise TypeError(f"not a cell function: {fn!r}")


def cell_function_name(fn: CellFunction | Callable) -> str:
    if isinstance(fn, CellFunction):
        return fn.name
    return f"{getattr(fn, '__module__', '?')}:{getattr(fn, '__qualname__', repr(fn))}"


def limit_threads(n: int = 1) -> None:
    """Keep each worker to ``n`` intra-op threads (N workers x M threads would oversubscribe)."""
    for var in THREAD_ENV:
        os.environ[var] = str(n)
    torch = sys.modules.get("torch")  # import torch only if the cell code already did
    if torch is not None:
        torch.set_num_threads(n)


# How often a worker checks that the process that started it is still alive (seconds).
PARENT_POLL_S = 1.0
# Set to 1 to skip prctl(PR_SET_PDEATHSIG) and rely on the portable poll alone (tests use it).
NO_PDEATHSIG_ENV = "MIC_SIM_NO_PDEATHSIG"


def _set_pdeathsig() -> bool:
    """Linux: ask the kernel to SIGKILL this process when its parent dies (prctl PR_SET_PDEATHSIG).

    The kernel ties it to the parent *thread* that created the worker; the pool's workers are created by
    the thread that submits cells (the runner's), so the poll in :func:`watch_parent` stays as the
    fallback everywhere (and the only mechanism off Linux)."""
    if not sys.platform.startswith("linux") or os.environ.get(NO_PDEATHSIG_ENV) == "1":
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) == 0  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        return False


def watch_parent(parent_pid: int, poll_s: float = PARENT_POLL_S) -> None:
    """Exit this process as soon as ``parent_pid`` is no longer its parent (the parent died, e.g. by
    kill -9, and the worker was re-parented): a worker must not compute on as an orphan. A daemon thread
    polls ``os.getppid()``; on Linux ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` also kills it at once."""
    import threading

    _set_pdeathsig()
    if os.getppid() != parent_pid:  # the parent died before the worker got here
        os._exit(1)

    def poll():
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent_pid:
                os._exit(1)  # no cleanup: the driver that would store our result is gone

    threading.Thread(target=poll, name="mic-sim-parent-watch", daemon=True).start()


def _worker_init(threads: int, parent_pid: int | None = None) -> None:
    # Ctrl-C goes to the whole process group; the parent handles it and stops the workers, so a
    # worker must not die mid-cell with a KeyboardInterrupt traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent_pid is not None:
        watch_parent(parent_pid)
    limit_threads(threads)


def execute_cell(fn: CellFunction | Callable, cell: Cell, threads: int | None = None) -> tuple[dict, dict]:
    """Run one cell; never raises for a failing cell: returns (row, arrays) with status ok/error."""
    if threads is not None:
        limit_threads(threads)
    row: dict[str, Any] = {
        "key": cell.key,
        "task": cell.task,
        "method": cell.method,
        "sample": cell.sample,
        "seed": cell.seed,
        "config_hash": cell.config_hash,
    }
    t0 = time.perf_counter()
    arrays: dict = {}
    try:
        func = fn.resolve() if isinstance(fn, CellFunction) else fn
        out = func(cell)
        if "torch" in sys.modules and threads is not None:
            limit_threads(threads)  # the cell imported torch itself: apply the limit for the next cell
        if not isinstance(out, dict) or not isinstance(out.get("metrics"), dict):
            raise TypeError(
                f"cell function must return a dict with a 'metrics' dict, got {type(out).__name__}"
            )
        missing = [m for m in SAMPLE_METRICS if m not in out["metrics"]]
        if missing:
            raise KeyError(f"cell function returned no metric(s) {missing}")
        row.update(
            status="ok",
            error=None,
            metrics=dict(out["metrics"]),
            pass_reason=str(out.get("pass_reason", "ok" if out["metrics"]["passed"] else "unknown")),
            info=dict(out.get("info") or {}),
        )
        timings = dict(out.get("timings") or {})
        arrays = dict(out.get("arrays") or {})
    except Exception as err:  # a failing cell is a result, not a crash of the run
        row.update(
            status="error",
            error=f"{type(err).__name__}: {err}",
            traceback="".join(traceback.format_exception(err))[-4000:],
            metrics={},
            pass_reason="error",
            info={},
        )
        timings = {}
    timings["cell_s"] = time.perf_counter() - t0
    row["timings"] = timings
    return row, arrays


def crash_row(cell: Cell, message: str) -> dict:
    """The error row of a cell whose worker process died (no Python exception to report)."""
    return {
        "key": cell.key,
        "task": cell.task,
        "method": cell.method,
        "sample": cell.sample,
        "seed": cell.seed,
        "config_hash": cell.config_hash,
        "status": "error",
        "error": f"WorkerCrash: {message}",
        "metrics": {},
        "pass_reason": "error",
        "info": {},
        "timings": {},
    }


class Executor:
    """Runs cells and yields ``(cell, row, arrays)`` as each finishes (in completion order).

    ``prepare(cell) -> cell``, when given, is applied to each cell just before it is submitted (the
    runner attaches the stored arrays a cell starts from, so only the cells in flight hold them).
    """

    name = "base"

    def run(self, fn, cells: Iterable[Cell], prepare: Callable[[Cell], Cell] | None = None
            ) -> Iterator[tuple[Cell, dict, dict]]:
        raise NotImplementedError

    def shutdown(self, cancel: bool = False) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        self.shutdown(cancel=exc_type is not None)


class SerialExecutor(Executor):
    """In the calling process, in grid order (debugging; the cell function need not be picklable)."""

    name = "serial"

    def __init__(self, threads: int | None = None):
        self.threads = threads

    def run(self, fn, cells, prepare=None):
        for cell in cells:
            row, arrays = execute_cell(fn, prepare(cell) if prepare else cell, self.threads)
            yield cell, row, arrays


class ProcessExecutor(Executor):
    """A ``ProcessPoolExecutor`` with the spawn start method (safe with torch and MuJoCo)."""

    name = "process"

    def __init__(self, workers: int | None = None, threads: int = 1):
        self.workers = max(1, int(workers or os.cpu_count() or 1))
        self.threads = threads
        self._pool: ProcessPoolExecutor | None = None
        self._prepare: Callable[[Cell], Cell] = lambda c: c

    def _ensure_pool(self, workers: int | None = None) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                max_workers=workers or self.workers,
                mp_context=mp.get_context("spawn"),
                initializer=_worker_init,
                initargs=(self.threads, os.getpid()),
            )
        return self._pool

    def run(self, fn, cells, prepare=None):
        # Keep a bounded window in flight so an interrupt cancels little and memory stays flat.
        self._prepare = prepare or (lambda c: c)
        window = 4 * self.workers
        queue = deque(cells)
        pending: dict = {}
        while queue or pending:
            pool = self._ensure_pool()
            broken: list[Cell] = []
            while queue and len(pending) < window:
                cell = queue.popleft()
                try:
                    pending[pool.submit(execute_cell, fn, self._prepare(cell), self.threads)] = cell
                except BrokenProcessPool:
                    broken.append(cell)
                    break
            while pending and not broken:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    cell = pending.pop(fut)
                    try:
                        row, arrays = fut.result()
                    except BrokenProcessPool:
                        broken.append(cell)
                        continue
                    yield cell, row, arrays
                    if queue and not broken:
                        nxt = queue.popleft()
                        try:
                            pending[pool.submit(execute_cell, fn, self._prepare(nxt), self.threads)] = nxt
                        except BrokenProcessPool:
                            broken.append(nxt)
            if broken:
                # A worker died (segfault, OOM kill, os._exit): every cell in flight is a suspect. Rerun
                # the suspects one at a time in a one-worker pool; the one that kills it is the culprit
                # and is stored as an error row, so a crashing cell cannot stall the run.
                suspects = broken + list(pending.values())
                pending.clear()
                self.shutdown(cancel=True)
                yield from self._isolate(fn, suspects)

    def _isolate(self, fn, suspects: list[Cell]):
        for cell in suspects:
            pool = self._ensure_pool(workers=1)
            try:
                row, arrays = pool.submit(execute_cell, fn, self._prepare(cell), self.threads).result()
            except BrokenProcessPool as err:
                self.shutdown(cancel=True)
                row, arrays = crash_row(cell, f"worker process died while running this cell ({err})"), {}
            yield cell, row, arrays
        self.shutdown()

    def shutdown(self, cancel: bool = False) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        if cancel:
            terminate = getattr(pool, "terminate_workers", None)  # Python >= 3.14
            if terminate is not None:
                terminate()
            else:
                for proc in list((getattr(pool, "_processes", None) or {}).values()):
                    proc.terminate()
        pool.shutdown(wait=True, cancel_futures=cancel)


class RayExecutor(Executor):
    """Cells as Ray tasks (one CPU each) on a cluster: ``address`` None starts a local Ray.

    ``gpus_per_cell`` > 0 asks Ray for that share of a GPU per cell (cells with ``--device cuda``: Ray
    hides the GPUs from tasks that ask for none). ``local_mode=True`` runs tasks in the driver (Ray's
    old debugging mode); Ray versions that removed it get a local one-node cluster instead
    (``num_cpus`` workers), which is what the tests then use.
    """

    name = "ray"

    def __init__(
        self,
        address: str | None = None,
        threads: int = 1,
        local_mode: bool = False,
        num_cpus: int | None = None,
        init_kwargs: dict | None = None,
        gpus_per_cell: float = 0.0,
    ):
        try:
            import ray
        except ImportError as err:
            raise ImportError("--executor ray needs Ray: pip install 'mic-sim[ray]'") from err
        self.ray = ray
        self.threads = threads
        self._started = False
        if not ray.is_initialized():
            kwargs = dict(init_kwargs or {})
            if local_mode:
                kwargs["local_mode"] = True
            if num_cpus is not None and address is None:
                kwargs["num_cpus"] = num_cpus
            if address is None and "runtime_env" not in kwargs:
                # A local Ray's workers should import what the driver can (e.g. a hooks module found
                # through sys.path); on a real cluster pass runtime_env (working_dir / py_modules).
                path = os.pathsep.join(p for p in sys.path if p)
                kwargs["runtime_env"] = {"env_vars": {"PYTHONPATH": path}}
            try:
                ray.init(address=address, ignore_reinit_error=True, **kwargs)
            except RuntimeError as err:
                # Ray >= 2.5x removed local mode; a one-node local cluster is the closest stand-in.
                if not kwargs.pop("local_mode", False) or "local_mode" not in str(err):
                    raise
                warnings.warn(
                    f"Ray local mode unavailable ({err}); starting a local one-node Ray", stacklevel=2
                )
                ray.init(address=address, ignore_reinit_error=True, **kwargs)
            self._started = True
        self.gpus_per_cell = float(gpus_per_cell)
        resources = {"num_gpus": self.gpus_per_cell} if self.gpus_per_cell > 0 else {}
        self._remote = ray.remote(num_cpus=1, **resources)(execute_cell)
        self._refs: dict = {}

    def run(self, fn, cells, prepare=None):
        ray = self.ray
        fn_ref = ray.put(fn)
        prep = prepare or (lambda c: c)
        self._refs = {self._remote.remote(fn_ref, prep(cell), self.threads): cell for cell in cells}
        while self._refs:
            done, _ = ray.wait(list(self._refs), num_returns=1)
            for ref in done:
                cell = self._refs.pop(ref)
                row, arrays = ray.get(ref)
                yield cell, row, arrays

    def shutdown(self, cancel: bool = False) -> None:
        if cancel:
            for ref in list(self._refs):
                try:
                    self.ray.cancel(ref, force=True)
                except Exception:  # already finished or not cancellable in local mode
                    pass
        self._refs = {}
        if self._started:
            self.ray.shutdown()
            self._started = False


def make_executor(kind: str = "process", workers: int | None = None, threads: int = 1, **kwargs) -> Executor:
    if kind == "process":
        return ProcessExecutor(workers, threads)
    if kind == "serial":
        return SerialExecutor(threads)
    if kind == "ray":
        return RayExecutor(threads=threads, **kwargs)
    raise ValueError(f"unknown executor {kind!r}; choose process, serial or ray")
