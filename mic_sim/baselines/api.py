"""``run_method_on_task``: what the CLI (``mic-sim generate --task T --method M``) and the bench call.

A task is duck-typed (``mic_sim.bench.tasks`` is not imported: nothing imports bench/). Accepted:

- a ``mic_sim.bench.tasks.Task``-like object: ``samples(n, seed, **task_kwargs)`` returning per-sample
  objects with ``prompt``, ``length``, ``seed`` and ``constraints``; the per-sample constraints are
  stacked into batch constraints (``stacking.stack_constraints``);
- an object with a method ``batch(n, seed)`` (or ``make_batch`` / ``instances`` / ``sample_batch``)
  returning a *task batch*;
- a task batch itself, or a callable ``(n, seed) -> task batch``.

A task batch is any object or dict with ``prompts`` (n,), ``lengths`` (n,), ``constraints`` (list,
per-motion targets batched on their leading axis) and optionally ``seeds`` (n,) (default
seed, seed+1, ...). Per-task hyper-parameters (e.g. ProgMoGen's lr/iters, IK's lr) come from the
task's optional ``method_overrides`` (a dict ``{method_name: {field: value}}`` or a callable
``method_overrides(method_name) -> dict``), else from the reference table by ``task.name``
(``reference.py``); explicit ``overrides`` win.
"""

from __future__ import annotations

from dataclasses import dataclass

from .base import MethodOutput
from .reference import reference_overrides
from .registry import get_method
from .stacking import stack_constraints

_BATCH_METHODS = ("batch", "make_batch", "instances", "sample_batch")


@dataclass
class TaskBatch:
    prompts: list
    lengths: list
    constraints: list
    seeds: list
    samples: list | None = None  # the task's per-sample objects, when it gave them


def _field(obj, name, default=None):
    if isinstance(obj, dict):
        return obj.get(name, default)
    return getattr(obj, name, default)


def resolve_task_batch(task, n: int, seed: int, task_kwargs: dict | None = None) -> TaskBatch:
    """Turn a task (see module docstring) into a :class:`TaskBatch` of n motions."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if callable(getattr(task, "samples", None)):
        items = list(task.samples(n, seed, **(task_kwargs or {})))
        if len(items) != n:
            raise ValueError(f"task gave {len(items)} samples for n = {n}")
        b = TaskBatch(
            [s.prompt for s in items],
            [int(s.length) for s in items],
            stack_constraints([s.constraints for s in items]),
            [int(s.seed) for s in items],
        )
        b.samples = items
        return b
    batch = None
    for meth in _BATCH_METHODS:
        fn = getattr(task, meth, None)
        if callable(fn):
            batch = fn(n, seed)
            break
    if batch is None:
        if _field(task, "constraints") is not None and _field(task, "prompts") is not None:
            batch = task
        elif callable(task):
            batch = task(n, seed)
        else:
            raise TypeError(
                f"cannot get a batch from task {task!r}: it needs batch(n, seed) or prompts/lengths/"
                f"constraints"
            )
    prompts, lengths, cons = _field(batch, "prompts"), _field(batch, "lengths"), _field(batch, "constraints")
    if prompts is None or lengths is None or cons is None:
        raise TypeError("a task batch needs prompts, lengths and constraints")
    prompts = [prompts] * n if isinstance(prompts, str) else list(prompts)
    lengths = [int(lengths)] * n if isinstance(lengths, int) else [int(v) for v in lengths]
    seeds = _field(batch, "seeds")
    seeds = [seed + k for k in range(len(prompts))] if seeds is None else [int(s) for s in seeds]
    if not len(prompts) == len(lengths) == len(seeds):
        raise ValueError(
            f"task batch sizes differ: {len(prompts)} prompts, {len(lengths)} lengths, {len(seeds)} seeds"
        )
    return TaskBatch(prompts, lengths, list(cons), seeds)


def task_overrides(task, method_name: str) -> dict:
    """The task's own ``method_overrides``, else the reference's per-task settings (``reference.py``)."""
    mo = _field(task, "method_overrides")
    if mo is None:
        name = _field(task, "name")
        return reference_overrides(name, method_name) if isinstance(name, str) else {}
    if callable(mo):
        return dict(mo(method_name) or {})
    return dict(mo.get(method_name, {}))


def run_method_on_task(
    method_name: str,
    task,
    n: int,
    seed: int = 0,
    prior=None,
    overrides: dict | None = None,
    task_kwargs: dict | None = None,
) -> MethodOutput:
    """Generate n motions of ``task`` with row ``method_name`` (prior: default checkpoint when None).

    ``info`` of the output gains ``task_batch`` (prompts, seeds, constraint names), ``metadata``,
    ``overrides`` (the hyper-parameters applied) and, for Task-like tasks, ``task_samples`` (the
    per-sample objects, for the task's own evaluation and ``postprocess``; not JSON-able).
    ``task_kwargs`` go to ``task.samples`` (e.g. ``simulation=True``).
    """
    params = {**task_overrides(task, method_name), **(overrides or {})}
    method = get_method(method_name, **params)
    batch = resolve_task_batch(task, n, seed, task_kwargs)
    if prior is None:
        from ..prior.model import load_prior

        prior = load_prior()
    out = method.generate(prior, batch.prompts, batch.lengths, batch.constraints, batch.seeds)
    out.info["task_batch"] = {
        "prompts": batch.prompts,
        "seeds": batch.seeds,
        "constraints": [getattr(c, "name", repr(c)) for c in batch.constraints],
    }
    out.info["metadata"] = method.metadata()
    out.info["overrides"] = params
    if batch.samples is not None:
        out.info["task_samples"] = batch.samples
    return out
