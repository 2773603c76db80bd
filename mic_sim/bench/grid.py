"""The benchmark grid: which (task, method, sample) cells each paper table needs.

A cell is keyed by ``(task, method, sample, config_hash)`` and never by table, so a cell shared by
several tables (MIC on HSI-2 is in Tables 1, 3, 4 and 5) is computed once; tables select from the
store. Per-sample seeds depend only on the base seed, the task and the sample index, so every
method sees the same seed for the same sample and nothing depends on execution order.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path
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
    "warm_start": "Warm start only",
    "mic_no_warm_start": "MIC, no warm start",
    "mic": "MIC",
    "mic_separate": "Separate handling",
    "mic_no_regulation": "w/o regulation",
    "mic_no_allocation": "w/o allocation",
    "mic_no_coordination": "w/o coordination",
}

# Per-sample metrics every cell reports (required) and the table columns derived from them.
# ``passed`` is the tracked form (the check passes in the task's scene AND the task succeeds on the
# simulated, tracked motion); ``sim_passed`` is the check alone, from which the report derives the
# paper-comparable ``pass`` = sim_passed AND success (on the generated motion).
SAMPLE_METRICS = ("skating", "max_acc", "c_err", "success", "passed", "sim_passed")
# Optional per-sample diagnostics (NaN where a cell does not report them): the pelvis's ground-plane
# path length (m) and mean speed (m/s), and the evaluator's cosine between motion and prompt.
DIAGNOSTIC_METRICS = ("root_travel", "root_speed", "text_match")
TABLE_METRICS = ("skating", "max_acc", "c_err", "unsucc", "pass", "pass_tracked", "root_travel", "text_match")
RATE_METRICS = ("unsucc", "pass", "pass_tracked")  # Wilson intervals; the others are means (bootstrap)
SET_METRICS = ("fid", "diversity", "r_prec_top3")
METRIC_LABELS = {
    "skating": "Skating↓",
    "max_acc": "Max Acc.↓",
    "c_err": "C.Err.↓",
    "unsucc": "Unsucc.↓",
    "pass": "Pass↑",
    "pass_tracked": "Pass (tracked)↑",
    "root_travel": "Travel (m)",
    "text_match": "Text match",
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

# MIC's rows: the paper's method, its Table 4/5 ablations and "MIC, no warm start" (Eqs. 9-13 alone).
MIC_ROWS = ("mic", "mic_separate", "mic_no_regulation", "mic_no_allocation", "mic_no_coordination",
            "mic_no_warm_start")
TABLE3_BASELINES = ("baseline_a", "baseline_b", "baseline_c", "baseline_d")
# Rows that start from the run's one shared warm start (issue #18): the paper's ablations change the
# criterion handling or the coordination, not the initialisation. A row's ``method_configs`` entry
# ``{"warm_start": false}`` makes it start from the seed's x_T instead.
WARM_STARTED = ("mic", "mic_separate", "mic_no_regulation", "mic_no_allocation", "mic_no_coordination",
                *TABLE3_BASELINES)
WARM_START = "warm_start"  # the warm start's own row, "Warm start only"
OURS = (*MIC_ROWS, WARM_START)  # everything that is not a comparison baseline
# The warm start's budget is DNO's row's (so that "MIC vs DNO" reads as "DNO plus MIC's step-wise
# control vs DNO"): these settings are copied from the run's DNO configuration.
WARM_START_FROM_DNO = ("iters", "lr", "warmup", "decorrelate_scale", "normalize_grad", "guidance")
DNO_ODE_STEPS = 10  # DNOParams.ode_steps: DNO's own differentiable chain (BENCHMARK-REFERENCE Sec. 5)
# Rows that query the simulation criterion on candidates, and so follow the protocol's query schedule.
SIMULATION_SCHEDULED = (*MIC_ROWS, "baseline_b", "baseline_c", "baseline_d")
# Every row that starts from the shared warm start samples with the deterministic chain the warm start
# was optimised through (DDIM eta = 0; criterion control enters as the mean shift sigma_c u, see
# mic_sim.control.controller), in every protocol: otherwise the optimised x_T loses its meaning.
ROW_DEFAULTS: dict[str, dict] = {
    **{m: {"config": {"eta": 0.0}} for m in MIC_ROWS},
    **{m: {"eta": 0.0} for m in TABLE3_BASELINES},
}

# What fits the 2-core CPU the benchmark is meant to finish on in under two hours (issue #8): the
# same grid, fewer samples, a 10-step DDIM chain for every row, and smaller optimisation budgets.
# Every setting here becomes a footnote of every table it touches (``BenchConfig.protocol_notes`` and
# the rows' deviations). Each protocol has:
#   samples: motions per task and row;  steps: DDIM steps of every row's chain;
#   simulation: MIC's (and Baselines B-D's) simulation-criterion query schedule, ``window`` in
#     normalised t and ``stride`` in steps (the paper: every step, [0, 1] and 1);
#   method_configs: per-row settings under the run's own (``--config-json``);  notes: extra footnotes.
# Warm-ups follow the reference's share of the budget (DNO: 50 of 300 iterations) when the budget is
# cut: DNO's fixed 50 would spend half of 100 iterations at a reduced rate.
EVERY_STEP = {"window": [0.0, 1.0], "stride": 1}
PROTOCOLS: dict[str, dict[str, Any]] = {
    "paper": {"samples": dict(PAPER_PROTOCOL["samples"]), "steps": PAPER_PROTOCOL["steps"],
              "simulation": dict(EVERY_STEP), "method_configs": {}, "notes": []},
    "cpu": {
        "samples": {"HSI-1": 8, "HSI-2": 6, "HSI-3": 8, "GEO-1": 4, "HOI-1": 4},
        "steps": 10,
        "simulation": {"window": [0.0, 0.6], "stride": 3},
        "method_configs": {
            "dno": {"iters": 100, "warmup": 17},
            **{m: {"config": {"objective_clip": 1.0}} for m in MIC_ROWS},
        },
        "notes": [
            "CPU protocol (`--protocol cpu`, the default of `tox -e bench`): every row samples with the "
            "same short DDIM chain so that the whole grid fits about an hour on 2 cores; each objective "
            "control of MIC's rows is bounded to RMS 1 noise unit over its scope "
            "(MICConfig.objective_clip; the paper has no bound).",
        ],
    },
    # The issue #18 target for the CPU machine once the prior samples fast enough (not the default, not
    # timed yet): DDIM 50, 16 motions per open-set task (32 for HSI-1), the simulation criterion on
    # every step as in the paper. Raise the defaults by running `--protocol cpu_target`.
    "cpu_target": {
        "samples": {"HSI-1": 32, "HSI-2": 16, "HSI-3": 16, "GEO-1": 16, "HOI-1": 16},
        "steps": 50,
        "simulation": dict(EVERY_STEP),
        "method_configs": {
            "dno": {"iters": 100, "warmup": 17},
            **{m: {"config": {"objective_clip": 1.0}} for m in MIC_ROWS},
        },
        "notes": [
            "CPU target protocol (`--protocol cpu_target`): DDIM 50 for every row, 16 motions per "
            "open-set task, the simulation criterion queried on every step; each objective control of "
            "MIC's rows is bounded to RMS 1 noise unit over its scope (MICConfig.objective_clip).",
        ],
    },
}
# --quick: one sample per task and small optimisation budgets: a smoke run of every row in minutes.
QUICK_SIMULATION = {"window": [0.0, 0.6], "stride": 3}
QUICK_METHOD_CONFIGS: dict[str, dict] = {
    "dno": {"iters": 20, "warmup": 3},
    "progmogen": {"iters": 10, "lr_epochs": None},
}

# Wherever MIC appears, two rows of ours go before it (issue #18): "Warm start only" (the shared warm
# start sampled with no step-wise control) and "MIC, no warm start" (Eqs. 9-13 alone); with Table 5
# they show what each part of MIC adds.
WITH_MIC = (WARM_START, "mic_no_warm_start", "mic")
_T1_BASE = ("mdm", "ik", "ik_reg", "dno", "progmogen", "realign", *WITH_MIC)
_T1_EDIT = ("mdm", "mdm_edit", "priormdm", "ik", "ik_reg", "dno", "progmogen", "realign", *WITH_MIC)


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
        tuple(("HSI-1", m) for m in ("mdm", "mdm_edit", "ik", "ik_reg", "dno", "progmogen", "realign",
                                     *WITH_MIC)),
        TABLE_METRICS + SET_METRICS,
    ),
    "table3": TableSpec(
        "table3",
        "Table 3: criterion-based constraint formulation (HSI-2)",
        tuple(("HSI-2", m) for m in (*TABLE3_BASELINES, *WITH_MIC)),
    ),
    "table4": TableSpec(
        "table4",
        "Table 4: unified mechanism (HSI-2)",
        tuple(("HSI-2", m) for m in ("mic_separate", *WITH_MIC)),
    ),
    "table5": TableSpec(
        "table5",
        "Table 5: constraint coordination (HSI-2)",
        tuple(("HSI-2", m) for m in ("mic_no_regulation", "mic_no_allocation", "mic_no_coordination",
                                     *WITH_MIC)),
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
        tuple((t, m) for t in ("HSI-2", "HSI-3") for m in ("mdm", *WITH_MIC)),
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
    retrained or swapped prior recomputes the cells instead of silently reusing old ones.

    An official id (``official:CKPT,stats=DIR,...``) hashes every file it loads
    (``mic_sim.prior.official.prior_files``: the checkpoint, its args.json, Mean.npy / Std.npy and a
    given CLIP file), each by name and content."""
    if prior in ("shipped", "", None):
        from ..prior.model import default_checkpoint_path

        prior = os.environ.get("MIC_SIM_PRIOR") or str(default_checkpoint_path())
    from ..prior.official import OFFICIAL_PREFIX, parse_prior_spec, prior_files

    prior = os.fspath(prior)
    if prior.startswith(OFFICIAL_PREFIX):
        checkpoint = Path(parse_prior_spec(prior)[0])
        if not checkpoint.is_file():
            return f"unavailable:{checkpoint}"
        return stable_hash([[f.name, file_fingerprint(f)] for f in prior_files(prior)], 16)
    return file_fingerprint(Path(prior))


def file_fingerprint(path: str | os.PathLike) -> str:
    """SHA-256 (16 hex) of a file's content (cached by path, size and mtime), or ``unavailable:PATH``."""
    path = Path(path)
    try:
        st = path.stat()
    except OSError:
        return f"unavailable:{path}"
    return _file_sha(str(path.resolve()), st.st_size, st.st_mtime_ns)


def task_data_rows(task: str, task_data: str | None = None) -> list:
    """The rows (prompts, lengths, targets) a grid task reads from ``task_data``: the shipped JSON when
    None, a task-data JSON file (``mic-sim tasks freeze --out``), or a dataset folder (ours or a
    HumanML3D folder), drawn from its test split as ``tasks freeze`` does (``tasks.load_task_data``)."""
    from .tasks import get_task

    return get_task(task, data=load_task_data_cached(task_data)).rows()


def task_data_fingerprint(task: str, task_data: str | None = None) -> str:
    """Hash (16 hex) of the rows a task reads from its task data (:func:`task_data_rows`). It enters
    every cell's hash, so cells made on different task data (another --data folder, a re-frozen
    tasks.json) never mix; HOI-1, whose rows are fixed, gets the same hash whatever the data."""
    return _rows_hash(task, *_task_data_key(task_data))


def load_task_data_cached(task_data: str | None = None) -> dict:
    """``tasks.load_task_data`` for a task-data id (None, a JSON file or a dataset folder), cached per
    process while the file (or the folder's split files) are unchanged: a folder is drawn once."""
    return _load_task_data(*_task_data_key(task_data))


def _task_data_key(task_data: str | None) -> tuple[str, bool, tuple]:
    """(resolved path, is a folder, size / mtime stamp of what a draw reads): the caches' key."""
    from .tasks import TASK_DATA_FILE

    path = Path(task_data) if task_data else TASK_DATA_FILE
    if path.is_dir():
        parts = [path / f"{s}.txt" for s in ("test", "all")] + [path / "test.npz", path / "captions.jsonl"]
        stamp = tuple((p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in parts if p.is_file())
    else:
        st = path.stat() if path.is_file() else None
        stamp = (st.st_size, st.st_mtime_ns) if st else ()
    return str(path.resolve()), path.is_dir(), stamp


@lru_cache(maxsize=8)
def _load_task_data(path: str, is_dir: bool, stamp: tuple) -> dict:
    from .tasks import load_task_data

    return load_task_data(data_dir=path) if is_dir else load_task_data(path=path)


@lru_cache(maxsize=64)
def _rows_hash(task: str, path: str, is_dir: bool, stamp: tuple) -> str:
    from .tasks import get_task

    return stable_hash(get_task(task, data=_load_task_data(path, is_dir, stamp)).rows(), 16)


def evaluator_fingerprint(evaluator: str | None = None) -> str:
    """Hash (16 hex) of the text-motion evaluator's files: ``shipped`` (or None) is the shipped
    checkpoint, a path one of ours, ``t2m:DIR[,data=HML_DIR]`` the T2M evaluator's checkpoint, mean /
    std and GloVe files (and the data folder's Mean / Std and test split list). Every cell's
    ``text_match`` comes from it, and the set metrics (FID, Diversity, R-precision) of the tables."""
    if evaluator in (None, "", "shipped"):  # as load_evaluator resolves it: $MIC_SIM_EVALUATOR, else ours
        from ..metrics.evaluator import EVALUATOR_FILE

        evaluator = os.environ.get("MIC_SIM_EVALUATOR") or str(EVALUATOR_FILE)
    evaluator = os.fspath(evaluator)
    if not evaluator.startswith("t2m:"):
        return file_fingerprint(evaluator)
    from ..errors import UserError
    from ..metrics.t2m_evaluator import find_t2m_files, parse_t2m_spec

    root, data = parse_t2m_spec(evaluator)
    try:
        found = find_t2m_files(root)
    except UserError:
        return f"unavailable:{root}"
    files = [found["checkpoint"], found["mean"], found["std"]]
    files += [found["glove"] / f"our_vab_{k}" for k in ("data.npy", "words.pkl", "idx.pkl")]
    if data is not None:
        files += [data / n for n in ("Mean.npy", "Std.npy", "test.txt")]
    return stable_hash([[Path(f).name, file_fingerprint(f)] for f in files], 16)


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
    """One unit of work: sample ``sample`` of ``task`` generated by ``method`` under ``config``.

    ``deps``: keys of the cells this one starts from (the shared warm start), which the runner computes
    first; ``inputs``: their stored arrays (key -> {name: array}), attached by the runner just before
    the cell is submitted. Neither enters the key: the dependency is in the config (its hash).
    """

    task: str
    method: str
    sample: int
    seed: int
    config_hash: str
    config: dict = field(default_factory=dict, compare=False, hash=False)
    deps: tuple[str, ...] = field(default=(), compare=False, hash=False)
    inputs: dict = field(default_factory=dict, compare=False, hash=False, repr=False)

    @property
    def key(self) -> str:
        """File-name safe and unique per (task, method, sample, config hash)."""
        return cell_key(self.task, self.method, self.sample, self.config_hash)

    def to_dict(self) -> dict:
        return {k: v for k, v in asdict(self).items() if k != "inputs"}


def cell_key(task: str, method: str, sample: int, config_hash: str) -> str:
    return f"{task.replace('/', '_')}__{method}__{int(sample):05d}__{config_hash}"


# Revision of what a cell reports: 2 adds ``sim_passed`` and the diagnostics (root travel, text match),
# so cells stored before are recomputed instead of leaving those columns half empty.
CELL_REVISION = 2


def _merge(*layers: dict) -> dict:
    """Row settings, later layers winning; MICConfig overrides under ``config`` merge key by key."""
    out: dict = {}
    for layer in layers:
        layer = dict(layer or {})
        if "config" in layer and "config" in out:
            layer["config"] = {**out["config"], **(layer["config"] or {})}
        out.update(layer)
    return out


@dataclass
class BenchConfig:
    """Everything that fixes a run's numbers. ``samples``/``steps`` of None mean the protocol's.

    ``quick`` uses ``quick_samples`` per task and ``quick_steps`` (a smoke run). ``simulation``
    (``{"window": [lo, hi], "stride": k}``) replaces the protocol's simulation query schedule of MIC's
    rows and Baselines B-D. ``method_configs`` and ``task_configs`` are opaque per-method / per-task
    settings handed to the cell function; they enter the cell's config hash, so changing them
    recomputes exactly the cells they affect.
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
    # DDIM timestep spacing: "prior" = the prior's own (trailing for ours, MDM's leading for the official
    # stack; mic_sim.prior.sampler.space_timesteps), or "leading" / "trailing" for every row
    spacing: str = "prior"
    device: str = "cpu"
    # None: the shipped task data; else a task-data JSON or a dataset folder (``--data`` / ``--task-data``)
    task_data: str | None = None
    # the text-motion evaluator of text_match and the set metrics ("shipped": $MIC_SIM_EVALUATOR or ours)
    evaluator: str = "shipped"
    method_configs: dict[str, dict] = field(default_factory=dict)
    task_configs: dict[str, dict] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    simulation: dict[str, Any] | None = None

    def __post_init__(self):
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"unknown protocol {self.protocol!r}; known: {sorted(PROTOCOLS)}")
        if self.spacing not in ("prior", "leading", "trailing"):
            raise ValueError(f"spacing must be prior, leading or trailing, got {self.spacing!r}")
        if isinstance(self.samples, dict):
            unknown = sorted(set(self.samples) - set(TASKS))
            if unknown:
                raise ValueError(f"samples for unknown task(s) {unknown}; known: {', '.join(TASKS)}")
        if self.task_data is not None and not Path(self.task_data).exists():
            raise ValueError(f"task data {self.task_data}: no such file or folder")
        sched = self.simulation_schedule()
        lo, hi = sched["window"]
        if not (0.0 <= lo <= hi <= 1.0) or int(sched["stride"]) < 1:
            raise ValueError(f"simulation schedule needs 0 <= lo <= hi <= 1 and stride >= 1, got {sched}")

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

    def simulation_schedule(self) -> dict:
        """``{"window": [lo, hi], "stride": k}``: on which DDIM steps MIC's rows and Baselines B-D query
        the simulation criterion (the run's own, else --quick's, else the protocol's)."""
        base = QUICK_SIMULATION if self.quick else PROTOCOLS[self.protocol]["simulation"]
        out = {**base, **(self.simulation or {})}
        return {"window": [float(out["window"][0]), float(out["window"][1])], "stride": int(out["stride"])}

    def _schedule_layer(self, method: str) -> dict:
        if method not in SIMULATION_SCHEDULED:
            return {}
        s = self.simulation_schedule()
        sched = {"simulation_window": list(s["window"]), "simulation_stride": s["stride"]}
        return {"config": sched} if method in MIC_ROWS else sched

    def method_config(self, method: str) -> dict:
        """A row's settings: every protocol's row defaults (``ROW_DEFAULTS``), the simulation query
        schedule, the protocol's (``--quick``'s when quick) and the run's own, later ones winning.

        The warm start's (``warm_start``) starts from DNO's row's budget (``WARM_START_FROM_DNO``), so
        that it equals DNO's whatever the protocol; the run may still set its own.
        """
        base = QUICK_METHOD_CONFIGS if self.quick else PROTOCOLS[self.protocol]["method_configs"]
        own = self.method_configs.get(method, {})
        if method == WARM_START:
            dno = self.method_config("dno")
            budget = {k: dno[k] for k in WARM_START_FROM_DNO if k in dno}
            return _merge(budget, base.get(method, {}), own)
        return _merge(ROW_DEFAULTS.get(method, {}), self._schedule_layer(method), base.get(method, {}), own)

    def uses_warm_start(self, method: str) -> bool:
        """Does this row start from the run's shared warm start (``WARM_STARTED``, not switched off)?"""
        return method in WARM_STARTED and self.method_config(method).get("warm_start", True) is not False

    def warm_start_hash(self, task: str) -> str:
        return stable_hash(self.cell_config(task, WARM_START))

    def protocol_notes(self) -> list[str]:
        """Run-level footnotes generated from the resolved settings (never typed per run)."""
        notes = [] if self.quick else list(PROTOCOLS[self.protocol]["notes"])
        s = self.simulation_schedule()
        lo, hi = s["window"]
        if s["stride"] == 1 and (lo, hi) == (0.0, 1.0):
            notes.append("MIC's rows and Baselines B-D query the simulation criterion on every DDIM step "
                         "(as the paper).")
        else:
            every = "every step" if s["stride"] == 1 else f"every {_ordinal(s['stride'])} step"
            notes.append(f"MIC's rows and Baselines B-D query the simulation criterion on {every} with "
                         f"normalised t in [{lo:g}, {hi:g}] (paper: every step); on the other steps it adds "
                         "no control (mic_sim.bench.grid.PROTOCOLS, --sim-stride / --sim-window).")
        started = [METHOD_LABELS.get(m, m) for m in WARM_STARTED if self.uses_warm_start(m)]
        if started:
            ws, dno = self.method_config(WARM_START), self.method_config("dno")
            differ = {k: (ws.get(k), dno.get(k)) for k in WARM_START_FROM_DNO if ws.get(k) != dno.get(k)}
            budget = ("Its optimisation budget equals DNO's row's (the Warm start only row's note gives it)."
                      if not differ else "Its budget differs from DNO's row's: " + ", ".join(
                          f"{k} {a} (DNO: {'default' if b is None else b})" for k, (a, b) in differ.items())
                      + ".")
            dno_chain = int(dno.get("ode_steps", DNO_ODE_STEPS))
            if dno_chain != self.n_steps():
                budget += (f" DNO's row differentiates through its own {dno_chain}-step chain, the warm "
                           f"start through the rows' {self.n_steps()}-step chain (an iteration costs more).")
            notes.append(
                "One warm start per task sample, computed once (the 'Warm start only' row) and shared by "
                f"{', '.join(started)}; every row that starts from it samples with DDIM eta = 0, the "
                "deterministic chain it was optimised through (controls enter as the mean shift "
                f"sigma_c u, mic_sim.control.controller). {budget}")
        return notes

    def cell_config(self, task: str, method: str) -> dict:
        """What the cell function receives and what its hash covers (never the table).

        ``n_samples`` is included because a task's sample draw may depend on it (``Task.samples(n, seed)``
        draws its per-sample seeds without replacement), so a cell reads its sample as
        ``task.samples(config["n_samples"], config["seed"])[cell.sample]``. A row that starts from the
        shared warm start carries ``warm_start`` = the warm start's hash and settings, so a changed warm
        start recomputes its dependents. Hashed inputs: the prior's files (``prior_sha256``), the check's
        calibration, the rows the task reads from its task data (``task_data_sha256``; ``task_data`` is
        None for the shipped JSON) and the evaluator behind ``text_match`` (``evaluator_sha256``).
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
            "spacing": self.spacing,
            "sim_calibration": sim_fingerprint(),
            "task_data": self.task_data,
            "task_data_sha256": task_data_fingerprint(task, self.task_data),
            "evaluator": self.evaluator,
            "evaluator_sha256": evaluator_fingerprint(self.evaluator),
            "device": self.device,
            "method_config": self.method_config(method),
            "task_config": self.task_configs.get(task, {}),
            "extra": self.extra,
            "cell_revision": CELL_REVISION,
        }
        revision = task_revision(task)
        if revision != 1:  # absent for revision 1, so the cells stored before revisions stay valid
            out["task_revision"] = revision
        if self.uses_warm_start(method):
            out["warm_start"] = {"hash": self.warm_start_hash(task),
                                 "method_config": self.method_config(WARM_START)}
        return out

    def to_dict(self) -> dict:
        out = asdict(self)
        out["tables"] = list(self.tables)
        return out


def _ordinal(k: int) -> str:
    return f"{k}{'th' if 10 <= k % 100 <= 20 else {1: 'st', 2: 'nd', 3: 'rd'}.get(k % 10, 'th')}"


def warm_start_key(cell_config: dict, sample: int) -> str | None:
    """The key of the shared warm-start cell a dependent cell (its ``cell_config``) starts from."""
    ws = cell_config.get("warm_start")
    if not ws:
        return None
    return cell_key(cell_config["task"], WARM_START, sample, ws["hash"])


def table_specs(names: tuple[str, ...] | list[str]) -> list[TableSpec]:
    unknown = [n for n in names if n not in ALL_TABLES]
    if unknown:
        raise ValueError(f"unknown table(s) {unknown}; known: {sorted(ALL_TABLES)}")
    return [ALL_TABLES[n] for n in names]


def build_grid(config: BenchConfig) -> list[Cell]:
    """All cells the selected tables need, each (task, method, sample) once, in a fixed order.

    A row that starts from the shared warm start depends on the warm-start cell of its (task, sample),
    which is added to the grid even when no selected table prints the "Warm start only" row.
    """
    pairs: dict[tuple[str, str], None] = {}
    for spec in table_specs(config.tables):
        for task, method in spec.rows:
            if task not in TASKS:
                raise ValueError(f"table {spec.name}: unknown task {task!r}")
            if config.uses_warm_start(method):
                pairs[(task, WARM_START)] = None
            pairs[(task, method)] = None
    cells = []
    for task, method in pairs:
        cfg = config.cell_config(task, method)
        h = stable_hash(cfg)
        for s in range(config.n_samples(task)):
            ws = warm_start_key(cfg, s)
            cells.append(Cell(task, method, s, sample_seed(config.seed, task, s), h, cfg,
                              deps=(ws,) if ws else ()))
    return cells
