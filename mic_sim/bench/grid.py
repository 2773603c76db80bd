"""The benchmark grid: which (task, method, sample) cells each paper table needs.

A cell is keyed by ``(task, method, sample, config_hash)`` and never by table, so a cell shared by
several tables (MIC on HSI-2 is in Tables 1, 3, 4 and 5) is computed once; tables select from the
store. Per-sample seeds depend only on the base seed, the task and the sample index, so every
method sees the same seed for the same sample and nothing depends on execution order.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from typing import Any

# Canonical task ids (the paper's names) and method ids (stable, file-name safe) with the labels the
# paper prints. Other parts may register more methods through ``BenchConfig.method_configs``.
TASKS = ("HSI-1", "HSI-2", "HSI-3", "GEO-1", "HOI-1")

METHOD_LABELS: dict[str, str] = {
    "mdm": "MDM (Unconstrained)",
    "mdm_edit": "MDM Edit",
    "priormdm": "PriorMDM",
    "ik": "IK",
    "ik_reg": "IK+Reg.",
    "dno": "DNO",
    "progmogen": "ProgMoGen",
    "realign": "ReAlign",
    "baseline_a": "Baseline A",
    "baseline_b": "Baseline B",
    "baseline_c": "Baseline C",
    "baseline_d": "Baseline D",
    "mic": "MIC",
    "mic_separate": "Separate handling",
    "mic_no_regulation": "w/o regulation",
    "mic_no_allocation": "w/o allocation",
    "mic_no_coordination": "w/o coordination",
}

# Per-sample metrics every cell reports and the table columns derived from them.
SAMPLE_METRICS = ("skating", "max_acc", "c_err", "success", "passed")
TABLE_METRICS = ("skating", "max_acc", "c_err", "unsucc", "pass")
SET_METRICS = ("fid", "diversity", "r_prec_top3")
METRIC_LABELS = {
    "skating": "Skating↓",
    "max_acc": "Max Acc.↓",
    "c_err": "C.Err.↓",
    "unsucc": "Unsucc.↓",
    "pass": "Pass↑",
    "fid": "FID↓",
    "diversity": "Diversity→",
    "r_prec_top3": "R-prec.(Top3)↑",
}

# The paper's protocol, used for footnotes on deviations (Sec. 4 and the ProgMoGen benchmark it follows:
# BENCHMARK-REFERENCE.md Sec. 1-2): 32 motions per task, 544 for HSI-1, DDIM-100, the official MDM.
PAPER_PROTOCOL: dict[str, Any] = {
    "samples": {"HSI-1": 544, "HSI-2": 32, "HSI-3": 32, "GEO-1": 32, "HOI-1": 32},
    "steps": 100,
    "prior": "official MDM humanml_trans_enc_512 (HumanML3D)",
    "mic_samples_m": 16,
}

# What fits the 2-core CPU the benchmark is meant to finish on in under two hours (issue #8): the
# same grid, fewer samples, a 10-step DDIM chain for every row, and smaller optimisation budgets.
# Every number here becomes a footnote of every table it touches (``protocol_notes``).
# Warm-ups follow the reference's share of the budget (DNO: 50 of 300 iterations) when the budget is
# cut: DNO's fixed 50 would spend half of 100 iterations, and half of MIC's 50, at a reduced rate.
_MIC_CPU = {"warm_start_iters": 50, "warm_start_warmup": 8,
            "config": {"eta": 0.0, "simulation_window": [0.0, 0.6], "simulation_stride": 3,
                       "objective_clip": 1.0}}
PROTOCOLS: dict[str, dict[str, Any]] = {
    "paper": {"samples": dict(PAPER_PROTOCOL["samples"]), "steps": PAPER_PROTOCOL["steps"],
              "method_configs": {}, "notes": []},
    "cpu": {
        "samples": {"HSI-1": 8, "HSI-2": 6, "HSI-3": 8, "GEO-1": 4, "HOI-1": 4},
        "steps": 10,
        "method_configs": {
            "dno": {"iters": 100, "warmup": 17},
            **{m: _MIC_CPU for m in ("mic", "mic_separate", "mic_no_regulation", "mic_no_allocation",
                                     "mic_no_coordination")},
        },
        "notes": [
            "CPU protocol (`--protocol cpu`, the default of `tox -e bench`): every row samples with the "
            "same 10-step DDIM chain (paper: 100) so that the whole grid fits about an hour on 2 cores.",
            "MIC rows: 50 warm-start iterations (DNO's optimiser through the same 10-step chain, lr "
            "warm-up 8 iterations), then "
            "the step-wise control with DDIM eta = 0 (control enters as the mean shift sigma_c u, see "
            "mic_sim.control.controller) so that the warm-started x_T keeps its meaning; the simulation "
            "criterion is queried on every 3rd step with normalised t <= 0.6 (paper: every step); each "
            "objective control is bounded to RMS 1 noise unit over its scope (MICConfig.objective_clip; "
            "the paper has no bound).",
            "DNO: 100 iterations (reference editing evaluation: 300) with a 17-iteration lr warm-up "
            "(reference: 50 of 300; the same share of the budget).",
        ],
    },
}
# --quick: one sample per task and small optimisation budgets: a smoke run of every row in minutes.
_MIC_QUICK = {"warm_start_iters": 10, "config": {"eta": 0.0, "simulation_window": [0.0, 0.6],
                                                 "simulation_stride": 3}}
QUICK_METHOD_CONFIGS: dict[str, dict] = {
    "dno": {"iters": 20},
    "progmogen": {"iters": 10, "lr_epochs": None},
    **{m: _MIC_QUICK for m in ("mic", "mic_separate", "mic_no_regulation", "mic_no_allocation",
                               "mic_no_coordination")},
}

_T1_BASE = ("mdm", "ik", "ik_reg", "dno", "progmogen", "realign", "mic")
_T1_EDIT = ("mdm", "mdm_edit", "priormdm", "ik", "ik_reg", "dno", "progmogen", "realign", "mic")


@dataclass(frozen=True)
class TableSpec:
    """One paper table: ``rows`` is an ordered tuple of (task, method); ``metrics`` its columns."""

    name: str
    title: str
    rows: tuple[tuple[str, str], ...]
    metrics: tuple[str, ...] = TABLE_METRICS

    @property
    def tasks(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(t for t, _ in self.rows))


TABLES: dict[str, TableSpec] = {
    "table1": TableSpec(
        "table1",
        "Table 1: open-set constraints (HSI-2, HSI-3, GEO-1, HOI-1)",
        tuple(("HSI-2", m) for m in _T1_BASE)
        + tuple(("HSI-3", m) for m in _T1_BASE)
        + tuple(("GEO-1", m) for m in _T1_EDIT)
        + tuple(("HOI-1", m) for m in _T1_EDIT),
    ),
    "table2": TableSpec(
        "table2",
        "Table 2: known scenario (HSI-1)",
        tuple(
            ("HSI-1", m) for m in ("mdm", "mdm_edit", "ik", "ik_reg", "dno", "progmogen", "realign", "mic")
        ),
        TABLE_METRICS + SET_METRICS,
    ),
    "table3": TableSpec(
        "table3",
        "Table 3: criterion-based constraint formulation (HSI-2)",
        tuple(("HSI-2", m) for m in ("baseline_a", "baseline_b", "baseline_c", "baseline_d", "mic")),
    ),
    "table4": TableSpec(
        "table4",
        "Table 4: unified mechanism (HSI-2)",
        (("HSI-2", "mic_separate"), ("HSI-2", "mic")),
    ),
    "table5": TableSpec(
        "table5",
        "Table 5: constraint coordination (HSI-2)",
        tuple(("HSI-2", m) for m in ("mic_no_regulation", "mic_no_allocation", "mic_no_coordination", "mic")),
    ),
}


# Tables that are not in the paper, selectable with ``--tables`` but not run by default. ``rows_hsi3``:
# every comparison row on HSI-3 (issue #7's C.Err and wall-time measurement); it shares the Table 1
# HSI-3 cells, so after the protocol run it computes only the rows Table 1 does not have.
EXTRA_TABLES: dict[str, TableSpec] = {
    "rows_hsi3": TableSpec(
        "rows_hsi3",
        "Every comparison row on HSI-3 (not a paper table; paper values from Table 1 where it has the row)",
        tuple(("HSI-3", m) for m in METHOD_LABELS),
    ),
    # issue #6's measurement: MIC (with the simulation criterion) against unconstrained sampling,
    # meant for --samples 32
    "mic_vs_mdm": TableSpec(
        "mic_vs_mdm",
        "MIC against unconstrained sampling on HSI-2 and HSI-3 (not a paper table)",
        (("HSI-2", "mdm"), ("HSI-2", "mic"), ("HSI-3", "mdm"), ("HSI-3", "mic")),
    ),
}
ALL_TABLES: dict[str, TableSpec] = {**TABLES, **EXTRA_TABLES}


def stable_hash(obj: Any, n: int = 12) -> str:
    """A hash of a JSON-able object that is stable across processes and Python versions."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:n]


def prior_fingerprint(prior: str) -> str:
    """SHA-256 (16 hex) of the prior checkpoint a cell runs with: "shipped" resolves like
    ``load_prior`` does ($MIC_SIM_PRIOR, else the shipped file). It enters every cell's hash, so a
    retrained or swapped prior recomputes the cells instead of silently reusing old ones."""
    from pathlib import Path

    if prior in ("shipped", "", None):
        from ..prior.model import default_checkpoint_path

        path = Path(default_checkpoint_path())
    else:
        path = Path(prior)
    try:
        st = path.stat()
    except OSError:
        return f"unavailable:{path}"
    return _file_sha(str(path.resolve()), st.st_size, st.st_mtime_ns)


def task_revision(task: str) -> int:
    """The task definition's revision (``mic_sim.bench.tasks.Task.revision``) for a grid task id."""
    from .tasks import get_task

    return int(get_task(task).revision)


def sim_fingerprint() -> str:
    """Hash (12 hex) of the simulation check's shipped calibration (every threshold and bound). It
    enters every cell's hash like the prior's: the Pass column and MIC's criterion depend on it, so a
    recalibrated check recomputes the cells instead of mixing verdicts of two calibrations."""
    from ..sim.check import Calibration

    return stable_hash(asdict(Calibration.load()))


@lru_cache(maxsize=32)
def _file_sha(path: str, size: int, mtime_ns: int) -> str:
    """Cached by (path, size, mtime): a rewritten file is hashed again."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def sample_seed(base_seed: int, task: str, sample: int) -> int:
    """The seed of sample ``sample`` of ``task``: the same for every method, independent of order."""
    digest = hashlib.sha256(f"{int(base_seed)}|{task}|{int(sample)}".encode()).digest()
    return int.from_bytes(digest[:4], "little") & 0x7FFFFFFF


@dataclass(frozen=True)
class Cell:
    """One unit of work: sample ``sample`` of ``task`` generated by ``method`` under ``config``."""

    task: str
    method: str
    sample: int
    seed: int
    config_hash: str
    config: dict = field(default_factory=dict, compare=False, hash=False)

    @property
    def key(self) -> str:
        """File-name safe and unique per (task, method, sample, config hash)."""
        task = self.task.replace("/", "_")
        return f"{task}__{self.method}__{self.sample:05d}__{self.config_hash}"

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class BenchConfig:
    """Everything that fixes a run's numbers. ``samples``/``steps`` of None mean the paper protocol.

    ``quick`` uses ``quick_samples`` per task and ``quick_steps`` (a smoke run). ``method_configs`` and
    ``task_configs`` are opaque per-method / per-task settings handed to the cell function; they enter
    the cell's config hash, so changing them recomputes exactly the cells they affect.
    """

    tables: tuple[str, ...] = tuple(TABLES)
    seed: int = 10
    samples: int | dict[str, int] | None = None
    steps: int | None = None
    quick: bool = False
    quick_samples: int = 1
    quick_steps: int = 10
    protocol: str = "paper"
    prior: str = "shipped"
    device: str = "cpu"
    method_configs: dict[str, dict] = field(default_factory=dict)
    task_configs: dict[str, dict] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"unknown protocol {self.protocol!r}; known: {sorted(PROTOCOLS)}")

    def n_samples(self, task: str) -> int:
        if isinstance(self.samples, dict) and task in self.samples:
            return int(self.samples[task])
        if isinstance(self.samples, int):
            return self.samples
        if self.quick:
            return self.quick_samples
        return int(PROTOCOLS[self.protocol]["samples"][task])

    def n_steps(self) -> int:
        if self.steps is not None:
            return int(self.steps)
        return self.quick_steps if self.quick else int(PROTOCOLS[self.protocol]["steps"])

    def method_config(self, method: str) -> dict:
        """The protocol's settings of a row (``--quick``'s when quick), under the run's own."""
        base = QUICK_METHOD_CONFIGS if self.quick else PROTOCOLS[self.protocol]["method_configs"]
        out = dict(base.get(method, {}))
        own = dict(self.method_configs.get(method, {}))
        if "config" in out and "config" in own:
            own["config"] = {**out["config"], **own["config"]}
        out.update(own)
        return out

    def protocol_notes(self) -> list[str]:
        return [] if self.quick else list(PROTOCOLS[self.protocol]["notes"])

    def cell_config(self, task: str, method: str) -> dict:
        """What the cell function receives and what its hash covers (never the table).

        ``n_samples`` is included because a task's sample draw may depend on it (``Task.samples(n, seed)``
        draws its per-sample seeds without replacement), so a cell reads its sample as
        ``task.samples(config["n_samples"], config["seed"])[cell.sample]``.
        """
        out = {
            "task": task,
            "method": method,
            "n_samples": self.n_samples(task),
            "seed": int(self.seed),
            "steps": self.n_steps(),
            "quick": bool(self.quick),
            "prior": self.prior,
            "prior_sha256": prior_fingerprint(self.prior),
            "sim_calibration": sim_fingerprint(),
            "device": self.device,
            "method_config": self.method_config(method),
            "task_config": self.task_configs.get(task, {}),
            "extra": self.extra,
        }
        revision = task_revision(task)
        if revision != 1:  # absent for revision 1, so the cells stored before revisions stay valid
            out["task_revision"] = revision
        return out

    def to_dict(self) -> dict:
        out = asdict(self)
        out["tables"] = list(self.tables)
        return out


def table_specs(names: tuple[str, ...] | list[str]) -> list[TableSpec]:
    unknown = [n for n in names if n not in ALL_TABLES]
    if unknown:
        raise ValueError(f"unknown table(s) {unknown}; known: {sorted(ALL_TABLES)}")
    return [ALL_TABLES[n] for n in names]


def build_grid(config: BenchConfig) -> list[Cell]:
    """All cells the selected tables need, each (task, method, sample) once, in a fixed order."""
    pairs: dict[tuple[str, str], None] = {}
    for spec in table_specs(config.tables):
        for task, method in spec.rows:
            if task not in TASKS:
                raise ValueError(f"table {spec.name}: unknown task {task!r}")
            pairs[(task, method)] = None
    cells = []
    for task, method in pairs:
        cfg = config.cell_config(task, method)
        h = stable_hash(cfg)
        for s in range(config.n_samples(task)):
            cells.append(Cell(task, method, s, sample_seed(config.seed, task, s), h, cfg))
    return cells
