"""Tables 1-5, the timing table and the error list, from a results store.

Tables select the cells of the current grid (by key) from the store, aggregate them per
(task, method), put the paper's printed numbers beside ours and attach footnotes generated from the
run config, the task/method metadata callables and the store (failed or missing cells). Nothing
here is typed per run.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from . import analysis, stats
from .analysis import BOOTSTRAP_SEED, interval, sample_values
from .grid import (
    METHOD_LABELS,
    METRIC_LABELS,
    PAPER_PROTOCOL,
    SET_METRICS,
    TABLE_METRICS,
    BenchConfig,
    TableSpec,
    build_grid,
    table_specs,
)
from .runner import bench_wall_time
from .store import ResultStore, atomic_write_bytes

# set_metrics_fn(task, method, rows, load_arrays) -> {"fid": ..., "diversity": ..., "r_prec_top3": ...}
SetMetricsFn = Callable[[str, str, pd.DataFrame, Callable[[str], dict]], dict]
# meta_fn(name) -> {"label": str, "deviations": [str, ...], ...}; missing keys are fine
MetaFn = Callable[[str], dict]

PAPER_SUFFIX = "_paper"


def load_paper_table(name: str) -> pd.DataFrame:
    """The paper's Table ``name`` ("table1".."table5") as transcribed in ``paper_tables/``; for a
    table that is not the paper's, every (task, method) the paper prints anywhere (first table wins)."""
    files = resources.files("mic_sim.bench").joinpath("paper_tables")
    if files.joinpath(f"{name}.csv").is_file():
        with files.joinpath(f"{name}.csv").open("r") as fh:
            return pd.read_csv(fh)
    frames = []
    for i in range(1, 6):
        with files.joinpath(f"table{i}.csv").open("r") as fh:
            frames.append(pd.read_csv(fh))
    return pd.concat(frames, ignore_index=True).drop_duplicates(["task", "method"]).reset_index(drop=True)


def select_cells(store_df: pd.DataFrame, config: BenchConfig) -> pd.DataFrame:
    """The stored rows that belong to the current grid (other configs' cells are ignored)."""
    if store_df.empty:
        return store_df
    keys = {c.key for c in build_grid(config)}
    return store_df[store_df["key"].isin(keys)].reset_index(drop=True)


def aggregate(
    rows: pd.DataFrame,
    spec: TableSpec,
    config: BenchConfig,
    set_metrics_fn: SetMetricsFn | None = None,
    store: ResultStore | None = None,
    seed: int = BOOTSTRAP_SEED,
) -> pd.DataFrame:
    """One row per (task, method) of ``spec``: sample means over the successful cells, with intervals.

    ``unsucc`` = 1 - mean(success), ``pass`` = mean(sim_passed AND success), ``pass_tracked`` =
    mean(passed) (see :func:`sample_values`); each metric ``m`` gets ``m_lo`` / ``m_hi``, its 95 %
    Wilson interval (rates) or percentile bootstrap interval of the mean (seeded by ``seed`` and the
    (task, method, metric)). Set-level metrics (FID, Diversity, R-precision) come from
    ``set_metrics_fn`` on the same cells.
    """
    out = []
    for task, method in spec.rows:
        sel = rows[(rows["task"] == task) & (rows["method"] == method)] if len(rows) else rows
        ok = sel[sel["status"] == "ok"] if len(sel) else sel
        if len(ok) and "sample" in ok:
            ok = ok.sort_values("sample", kind="stable")
        rec = {
            "task": task,
            "method": method,
            "n": len(ok),
            "n_error": int((sel["status"] != "ok").sum()) if len(sel) else 0,
            "n_planned": config.n_samples(task),
        }
        for m in TABLE_METRICS:
            v = sample_values(ok, m)
            finite = v[np.isfinite(v)]
            rec[m] = float(finite.mean()) if len(finite) else math.nan
            rec[f"{m}_lo"], rec[f"{m}_hi"] = interval(v, m, stats.stream_seed(seed, task, method, m))
        if any(m in spec.metrics for m in SET_METRICS):
            vals = {}
            if set_metrics_fn is not None and len(ok):
                ok_sorted = ok.sort_values("sample").reset_index(drop=True)
                loader = store.load_arrays if store is not None else (lambda key: {})
                vals = set_metrics_fn(task, method, ok_sorted, loader) or {}
            for m in SET_METRICS:
                rec[m] = float(vals[m]) if m in vals and vals[m] is not None else math.nan
            rec["evaluator"] = str(vals["evaluator"]) if vals.get("evaluator") else None  # who computed them
        out.append(rec)
    return pd.DataFrame(out)


@dataclass
class Table:
    spec: TableSpec
    data: pd.DataFrame  # tidy: task, method, label, n..., metric, metric_paper, notes
    footnotes: list[str] = field(default_factory=list)

    def display(self, intervals: bool = True) -> pd.DataFrame:
        """The printed layout: Task, Method, then each metric as ours [95 % interval] / paper (where
        the paper prints the metric), then notes."""
        d = self.data
        cols = {
            "Task": d["task"],
            "Method": d["label"],
            "n": d["n"].astype(str) + "/" + d["n_planned"].astype(str),
        }
        for m in self.spec.metrics:
            if intervals and f"{m}_lo" in d:
                cols[f"{METRIC_LABELS[m]} ours"] = [
                    _fmt_ci(v, lo, hi) for v, lo, hi in zip(d[m], d[f"{m}_lo"], d[f"{m}_hi"])]
            else:
                cols[f"{METRIC_LABELS[m]} ours"] = d[m].map(_fmt)
            if d[m + PAPER_SUFFIX].notna().any():
                cols[f"{METRIC_LABELS[m]} paper"] = d[m + PAPER_SUFFIX].map(_fmt)
        cols["Notes"] = d["notes"]
        return pd.DataFrame(cols)


def _nan(x) -> bool:
    return x is None or (isinstance(x, float) and math.isnan(x))


def _fmt(x) -> str:
    if _nan(x):
        return "–"
    return f"{float(x):.3f}"


def _fmt_ci(x, lo, hi) -> str:
    """"0.044 [0.020, 0.070]"; the value alone where there is no interval (n < 2 for a mean)."""
    if _nan(x) or _nan(lo) or _nan(hi):
        return _fmt(x)
    return f"{float(x):.3f} [{float(lo):.3f}, {float(hi):.3f}]"


def _method_meta(fn: MetaFn | None, method: str, cell_config: dict) -> dict:
    """``fn(method, cell_config)`` when the hook takes the run's cell config, else ``fn(method)``."""
    if fn is None:
        return {}
    try:
        n_params = len(inspect.signature(fn).parameters)
    except (TypeError, ValueError):
        n_params = 1
    return fn(method, cell_config) if n_params >= 2 else fn(method)


def _label(method: str, meta: dict) -> str:
    return str(meta.get("label") or METHOD_LABELS.get(method, method))


def protocol_footnotes(config: BenchConfig, spec: TableSpec) -> list[str]:
    """Run-level deviations from the paper's protocol (prior, sample counts, steps)."""
    notes = []
    notes.append(
        f"Prior: {config.prior} (paper: {PAPER_PROTOCOL['prior']}); absolute numbers are not expected "
        "to match."
    )
    if config.task_data:  # the folder's / file's name only: reports carry no machine paths
        name, what = Path(config.task_data).name, "Task data (prompts, lengths, HSI-1's head targets)"
        notes.append(f"{what}: drawn from the test split of {name} (--data), as `mic-sim tasks freeze` does."
                     if Path(config.task_data).is_dir() else f"{what}: {name} (--task-data).")
    for task in spec.tasks:
        n, paper_n = config.n_samples(task), PAPER_PROTOCOL["samples"][task]
        if n != paper_n:
            notes.append(f"{task}: {n} samples per row (paper: {paper_n}).")
    if config.n_steps() != PAPER_PROTOCOL["steps"]:
        notes.append(f"DDIM steps: {config.n_steps()} (paper: {PAPER_PROTOCOL['steps']}).")
    if config.device != "cpu":
        notes.append(f"Cells ran on {config.device}: bit-for-bit determinism is only promised on the CPU.")
    if config.quick:
        notes.append("Quick smoke run (--quick): one sample per task, 10 DDIM steps and small optimisation "
                     "budgets (mic_sim.bench.grid.QUICK_METHOD_CONFIGS): a smoke test, not a result.")
    notes += config.protocol_notes()
    if any(m in spec.metrics for m in SET_METRICS):
        for task in spec.tasks:
            n = config.n_samples(task)
            if n < 32:
                notes.append(
                    f"{task}: FID, Diversity and R-precision from {n} motions per row; R-precision ranks "
                    f"each motion among its {n} prompts (one batch of {n}; paper: batches of 32, chance "
                    f"top-3 = 3/32), FID from {n} embeddings: not comparable with the paper's."
                )
    if config.seed != 10:
        notes.append(
            f"Base seed {config.seed} (ProgMoGen protocol: 10); per-sample seeds are derived, not drawn."
        )
    notes += definition_notes(spec)
    return notes


def definition_notes(spec: TableSpec) -> list[str]:
    """What the columns mean (reports/README.md says the same): both Pass forms, the intervals, the
    diagnostics."""
    notes = []
    if "pass" in spec.metrics or "pass_tracked" in spec.metrics:
        notes.append("Pass = the simulation check passes in the task's scene AND the task succeeds on the "
                     "generated motion (the paper's sense, comparable with its column); Pass (tracked) = the "
                     "check passes AND the task succeeds on the simulated (tracked) motion, within the same "
                     "5 cm tolerance (stricter).")
    notes.append("Intervals [lo, hi]: 95 % Wilson score intervals for the rates (Unsucc., Pass, Pass "
                 "(tracked)); 95 % percentile bootstrap intervals of the mean for the others (2,000 "
                 f"resamples, seed {BOOTSTRAP_SEED} per task, row and metric; none for fewer than 2 "
                 "motions). Paired comparisons with MIC on the same samples are in results.md.")
    if "root_travel" in spec.metrics or "text_match" in spec.metrics:
        notes.append("Degenerate-motion diagnostics (not in the paper): Travel = ground-plane path length of "
                     "the pelvis (m, mic_sim.metrics.gait.root_travel); Text match = cosine between the "
                     "project evaluator's embeddings of the motion and of its prompt "
                     "(mic_sim.metrics.evaluator; compare with the unconstrained row).")
    return notes


def build_table(
    spec: TableSpec,
    rows: pd.DataFrame,
    config: BenchConfig,
    set_metrics_fn: SetMetricsFn | None = None,
    store: ResultStore | None = None,
    method_meta: MetaFn | None = None,
    task_meta: MetaFn | None = None,
) -> Table:
    agg = aggregate(rows, spec, config, set_metrics_fn, store)
    paper = load_paper_table(spec.name).set_index(["task", "method"])
    footnotes = protocol_footnotes(config, spec)
    note_ids: dict[str, int] = {}

    def note(text: str) -> int:
        if text not in note_ids:
            footnotes.append(text)
            note_ids[text] = len(footnotes)
        return note_ids[text]

    task_refs = {
        task: [
            note(f"{task}: {dev}") for dev in ((task_meta(task) if task_meta else {}).get("deviations") or [])
        ]
        for task in spec.tasks
    }
    labels, notes = [], []
    for rec in agg.itertuples(index=False):
        meta = _method_meta(method_meta, rec.method, config.cell_config(rec.task, rec.method))
        labels.append(_label(rec.method, meta))
        refs = list(task_refs[rec.task])
        refs += [note(f"{_label(rec.method, meta)}: {d}") for d in (meta.get("deviations") or [])]
        if rec.n_error:
            refs.append(
                note(
                    f"{rec.task} / {_label(rec.method, meta)}: {rec.n_error} of {rec.n_planned} "
                    "cells failed and are excluded (see errors.csv)."
                )
            )
        missing = rec.n_planned - rec.n - rec.n_error
        if missing > 0:
            refs.append(
                note(
                    f"{rec.task} / {_label(rec.method, meta)}: {missing} of {rec.n_planned} cells "
                    "not computed yet (rerun the bench to resume)."
                )
            )
        notes.append(" ".join(f"[{i}]" for i in sorted(set(refs))))
    agg.insert(2, "label", labels)
    agg["notes"] = notes
    for m in spec.metrics:
        agg[m + PAPER_SUFFIX] = [
            float(paper.loc[(t, me), m]) if (t, me) in paper.index and m in paper.columns else math.nan
            for t, me in zip(agg["task"], agg["method"])
        ]
    if any(m in spec.metrics for m in SET_METRICS) and set_metrics_fn is None:
        note("FID, Diversity and R-precision were not computed (no set-metric function given).")
    for text in dict.fromkeys(e for e in agg.get("evaluator", []) if isinstance(e, str) and e):
        note(f"FID, Diversity and R-precision computed by {text}; evaluator id {config.evaluator!r} "
             "(--evaluator; its files' hash is in every cell's config, and Text match comes from it too).")
    return Table(spec, agg, footnotes)


def build_tables(store: ResultStore, config: BenchConfig, **kwargs) -> dict[str, Table]:
    rows = select_cells(store.dataframe(), config)
    return {
        spec.name: build_table(spec, rows, config, store=store, **kwargs)
        for spec in table_specs(config.tables)
    }


# ----------------------------------------------------------------------------------------- writers
def to_markdown(df: pd.DataFrame) -> str:
    """A GitHub pipe table (no ``tabulate`` dependency)."""

    def esc(v) -> str:
        return str(v).replace("|", "\\|")

    header = "| " + " | ".join(esc(c) for c in df.columns) + " |"
    sep = "|" + "|".join("---" for _ in df.columns) + "|"
    body = ["| " + " | ".join(esc(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join([header, sep, *body])


_LATEX_SPECIAL = {
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\^{}",
    "\\": r"\textbackslash{}",
    "↓": r"$\downarrow$",
    "↑": r"$\uparrow$",
    "→": r"$\rightarrow$",
    "–": "--",
}


def latex_escape(text: str) -> str:
    return "".join(_LATEX_SPECIAL.get(ch, ch) for ch in str(text))


def to_latex(df: pd.DataFrame, caption: str, footnotes: list[str]) -> str:
    """A booktabs table (no Jinja2 dependency); footnotes as a numbered list under it."""
    lines = [
        r"\begin{table}[t]",
        r"\centering",
        r"\caption{" + latex_escape(caption) + "}",
        r"\resizebox{\linewidth}{!}{%",
        r"\begin{tabular}{" + "l" * 2 + "r" * (len(df.columns) - 2) + "}",
        r"\toprule",
        " & ".join(latex_escape(c) for c in df.columns) + r" \\",
        r"\midrule",
    ]
    lines += [" & ".join(latex_escape(v) for v in row) + r" \\" for row in df.itertuples(index=False)]
    lines += [r"\bottomrule", r"\end{tabular}}"]
    if footnotes:
        lines.append(r"\par\footnotesize")
        lines += [f"[{i}] {latex_escape(t)}\\\\" for i, t in enumerate(footnotes, 1)]
    lines.append(r"\end{table}")
    return "\n".join(lines) + "\n"


def table_markdown(table: Table) -> str:
    parts = [f"### {table.spec.title}", "", to_markdown(table.display()), ""]
    parts += [f"[{i}] {t}  " for i, t in enumerate(table.footnotes, 1)]
    return "\n".join(parts) + "\n"


def write_table(table: Table, out_dir: str | Path) -> dict[str, Path]:
    out_dir = Path(out_dir)
    paths = {ext: out_dir / f"{table.spec.name}.{ext}" for ext in ("md", "csv", "tex")}
    atomic_write_bytes(paths["md"], table_markdown(table).encode())
    csv = table.data.copy()
    atomic_write_bytes(paths["csv"], csv.to_csv(index=False, float_format="%.6g").encode())
    atomic_write_bytes(paths["tex"], to_latex(table.display(), table.spec.title, table.footnotes).encode())
    return paths


# ------------------------------------------------------------------------------------- timing
# The parts a method's timer books (mic_sim.control.gradient.Timer, baselines' timers).
SPLIT_PARTS = ("denoiser", "backward", "constraints", "simulation")


def timing_table(rows: pd.DataFrame, store: ResultStore | None = None) -> pd.DataFrame:
    """Per-motion wall time of every method (the cell's ``generate_s`` if reported, else the whole cell),
    its split into denoiser / backward / constraints / simulation / other (means per motion; ``check_s``
    = the evaluation's own simulation check, not part of the method) and the bench's total (sum of
    cell times, and wall time of all invocations). A row that starts from the shared warm start also
    gets ``warm_start_s`` (the mean time of the warm-start cells its cells read: computed once, shared by
    every such row) and ``with_warm_start_s`` = per motion + warm start, what one motion costs from
    scratch."""
    ok = rows[rows["status"] == "ok"] if len(rows) else rows
    out = []
    if len(ok):
        gen = ok["time_generate_s"] if "time_generate_s" in ok else ok["time_cell_s"]
        by_key = dict(zip(ok["key"], gen.fillna(ok["time_cell_s"])))
        for method, g in ok.groupby("method", sort=False):
            per = (
                g["time_generate_s"]
                if "time_generate_s" in g and g["time_generate_s"].notna().all()
                else g["time_cell_s"]
            )
            rec = {
                "method": method,
                "label": METHOD_LABELS.get(method, method),
                "motions": len(g),
                "per_motion_mean_s": float(per.mean()),
                "per_motion_median_s": float(per.median()),
            }
            # where a motion's time goes (means per motion; "other" = the rest of generation)
            booked = 0.0
            for part in SPLIT_PARTS:
                col = f"time_method_{part}_s"
                v = float(g[col].fillna(0.0).mean()) if col in g else 0.0
                rec[f"{part}_s"] = v
                booked += v
            rec["other_s"] = max(rec["per_motion_mean_s"] - booked, 0.0)
            rec["check_s"] = float(g["time_check_s"].mean()) if "time_check_s" in g else math.nan
            rec["cell_total_s"] = float(g["time_cell_s"].sum())
            ws = [by_key.get(k) for k in g.get("info_warm_start_key", pd.Series(dtype=object)).dropna()]
            ws = [v for v in ws if v is not None]
            rec["warm_start_s"] = float(np.mean(ws)) if ws else math.nan
            rec["with_warm_start_s"] = rec["per_motion_mean_s"] + rec["warm_start_s"] if ws else math.nan
            out.append(rec)
    df = pd.DataFrame(
        out,
        columns=["method", "label", "motions", "per_motion_mean_s", "per_motion_median_s",
                 *[f"{p}_s" for p in SPLIT_PARTS], "other_s", "check_s", "warm_start_s", "with_warm_start_s",
                 "cell_total_s"],
    )
    if len(df):  # the paper's row order, then any other method by name
        order = {m: i for i, m in enumerate(METHOD_LABELS)}
        df = df.sort_values("method").sort_values(
            "method", key=lambda s: s.map(lambda m: order.get(m, len(order))), kind="stable"
        )
        df = df.reset_index(drop=True)
    total = {
        "method": "bench-total",
        "label": "bench total (all cells / wall time of all invocations)",
        "motions": int(len(rows)),
        "per_motion_mean_s": math.nan,
        "per_motion_median_s": math.nan,
        "cell_total_s": float(rows["time_cell_s"].sum()) if len(rows) else 0.0,
        "wall_total_s": bench_wall_time(store) if store is not None else math.nan,
    }
    return pd.concat([df, pd.DataFrame([total])], ignore_index=True)


def write_timing(df: pd.DataFrame, out_dir: str | Path) -> dict[str, Path]:
    out_dir = Path(out_dir)
    show = df.copy()
    for c in [c for c in show.columns if c.endswith("_s")]:
        if c in show:
            show[c] = show[c].map(
                lambda x: "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3f}"
            )
    md = "### Timing (seconds; per motion = one cell)\n\n" + to_markdown(show.drop(columns=["method"])) + "\n"
    paths = {"md": out_dir / "timing.md", "csv": out_dir / "timing.csv"}
    atomic_write_bytes(paths["md"], md.encode())
    atomic_write_bytes(paths["csv"], df.to_csv(index=False, float_format="%.6g").encode())
    return paths


def error_table(rows: pd.DataFrame) -> pd.DataFrame:
    cols = ["task", "method", "sample", "seed", "error"]
    if not len(rows):
        return pd.DataFrame(columns=cols)
    err = rows[rows["status"] != "ok"]
    return err[cols].reset_index(drop=True)


def write_reports(
    store: ResultStore | str | Path,
    config: BenchConfig,
    out_dir: str | Path,
    set_metrics_fn: SetMetricsFn | None = None,
    method_meta: MetaFn | None = None,
    task_meta: MetaFn | None = None,
    scene_plot=None,
    plots: bool = True,
    command: str | None = None,
    motion_samples: int = 2,
    render: bool = True,
) -> dict[str, Path]:
    """Every table (md/csv/tex), timing, errors and (optionally) the plots into ``out_dir``; ``render``:
    also the simulated humanoid per task (MuJoCo's offscreen renderer; skipped without OpenGL)."""
    store = store if isinstance(store, ResultStore) else ResultStore(store)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = select_cells(store.dataframe(), config)
    tables = {
        spec.name: build_table(spec, rows, config, set_metrics_fn, store, method_meta, task_meta)
        for spec in table_specs(config.tables)
    }
    written: dict[str, Path] = {}
    for name, table in tables.items():
        for ext, p in write_table(table, out_dir).items():
            written[f"{name}.{ext}"] = p
    for ext, p in write_timing(timing_table(rows, store), out_dir).items():
        written[f"timing.{ext}"] = p
    errs = error_table(rows)
    atomic_write_bytes(out_dir / "errors.csv", errs.to_csv(index=False).encode())
    written["errors.csv"] = out_dir / "errors.csv"
    if plots:
        from . import plots as _plots

        written.update(
            _plots.write_plots(tables, rows, store, out_dir, scene_plot=scene_plot, n_samples=motion_samples,
                               render=render)
        )
    task_methods = task_rows(tables)
    paired = analysis.paired_table(rows, task_methods)
    atomic_write_bytes(out_dir / "paired.csv", paired.to_csv(index=False, float_format="%.6g").encode())
    written["paired.csv"] = out_dir / "paired.csv"
    walk = analysis.walking_table(rows, task_methods)
    summary = [f"# Benchmark results ({store.root.name})", ""]
    if command:
        summary += ["Produced by:", "", "```", command, "```", ""]
    summary += [table_markdown(t) for t in tables.values()]
    summary += [
        analysis.analysis_markdown(rows, task_methods, walk=walk),
        "## Paired comparisons: MIC against every other row",
        "",
        "Δ = MIC - row on the samples both have (the rows share each sample's seed, prompt, length and "
        "targets) [paired bootstrap 95 % interval], p two-sided: exact McNemar test for Unsucc., Pass and "
        "Pass (tracked); paired sign-flip permutation test of the mean difference (exact over all 2^n "
        "sign assignments up to n = 16) for the means; no correction for multiple comparisons. Every "
        "metric is in paired.csv.",
        "",
        analysis.paired_markdown(paired),
        (out_dir / "timing.md").read_text(),
        f"Errors: {len(errs)} cell(s), listed in errors.csv.",
        "",
    ]
    atomic_write_bytes(out_dir / "results.md", "\n".join(summary).encode())
    written["results.md"] = out_dir / "results.md"
    return written


def task_rows(tables: dict[str, Table]) -> dict[str, list[str]]:
    """Per task, its rows over all tables in first-seen order (a row shared by tables once)."""
    out: dict[str, list[str]] = {}
    for t in tables.values():
        for task, method in t.spec.rows:
            out.setdefault(task, [])
            if method not in out[task]:
                out[task].append(method)
    return out


def tables_equal(a: dict[str, Table], b: dict[str, Table]) -> bool:
    """Same tables, numbers compared exactly (determinism checks)."""
    if a.keys() != b.keys():
        return False
    for k in a:
        try:
            pd.testing.assert_frame_equal(a[k].data, b[k].data, check_exact=True)
        except AssertionError:
            return False
    return True


__all__ = [
    "Table",
    "aggregate",
    "build_table",
    "build_tables",
    "error_table",
    "load_paper_table",
    "protocol_footnotes",
    "select_cells",
    "tables_equal",
    "timing_table",
    "to_latex",
    "to_markdown",
    "write_reports",
    "write_table",
]
