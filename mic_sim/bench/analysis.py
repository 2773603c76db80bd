"""Per-sample values, intervals, paired comparisons and the generated analysis of results.md.

Everything here is computed from the stored cells of the current grid; nothing is typed per run.

- :func:`sample_values` turns cells into one value per sample for every table metric (the two Pass
  forms included) and :func:`interval` gives its 95 % interval (``mic_sim.bench.stats``);
- :func:`paired_table` compares MIC with every other row of a task on the samples both have (the
  rows share seeds, prompts, lengths and targets per sample): Δ = MIC - row, a paired bootstrap
  interval of Δ, and a p-value (exact McNemar for rates, paired sign-flip permutation test for
  means);
- :func:`walking_table` finds the rows that stopped walking where the prompt asks for walking;
- :func:`analysis_markdown` writes, per task, what the warm start achieves, what MIC's step-wise
  control adds over it, what the step-wise control does alone and where a baseline beats MIC.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from . import stats
from .grid import METHOD_LABELS, OURS, RATE_METRICS, WARM_START

# Seed of every bootstrap in the reports (each (task, row, metric) draws its own stream from it).
BOOTSTRAP_SEED = 0
# "Stopped walking": a motion whose prompt asks for walking and whose pelvis moves slower than this on
# average over the motion (ground-plane path length / duration); real walks move at about 1 m/s.
STOP_SPEED = 0.3  # m/s
# A row stopped walking when at least this share of its walking-prompt motions are that slow.
STOP_SHARE = 0.5
# A paired difference with p below this is called a difference in the generated analysis (no
# correction for the many comparisons: read the p-values as a screen, not as a confirmation).
ALPHA = 0.05
# direction in which a metric is better (+1 higher, -1 lower); the diagnostics have none
BETTER = {"c_err": -1, "unsucc": -1, "pass": 1, "pass_tracked": 1, "skating": -1, "max_acc": -1}
PAIRED_METRICS = ("c_err", "unsucc", "pass", "pass_tracked", "skating", "max_acc", "root_travel",
                  "text_match")
TASK_METRICS = ("c_err", "unsucc", "pass", "pass_tracked")  # the analysis' verdicts
SHORT = {"c_err": "C.Err.", "unsucc": "Unsucc.", "pass": "Pass", "pass_tracked": "Pass (tracked)",
         "skating": "Skating", "max_acc": "Max Acc.", "root_travel": "Travel", "text_match": "Text match"}


# ----------------------------------------------------------------------------------- per sample
def _column(ok: pd.DataFrame, col: str) -> np.ndarray:
    if col not in ok or not len(ok):
        return np.full(len(ok), np.nan)
    return pd.to_numeric(ok[col], errors="coerce").astype(float).to_numpy()


def sample_values(ok: pd.DataFrame, metric: str) -> np.ndarray:
    """Per-sample values of a table metric over the cells ``ok`` (in their order; NaN = not reported).

    ``unsucc`` = 1 - success; ``pass`` = sim_passed AND success (the check passes in the task's scene
    and the task succeeds on the generated motion: paper-comparable); ``pass_tracked`` = passed (the
    check passes and the task succeeds on the simulated, tracked motion); the others are the cell's
    metric of that name.
    """
    if metric == "unsucc":
        return 1.0 - _column(ok, "success")
    if metric == "pass":
        sim, succ = _column(ok, "sim_passed"), _column(ok, "success")
        return np.where(np.isfinite(sim) & np.isfinite(succ), (sim > 0.5) & (succ > 0.5), np.nan)
    if metric == "pass_tracked":
        return _column(ok, "passed")
    return _column(ok, metric)


def interval(values: np.ndarray, metric: str, seed: int) -> tuple[float, float]:
    """95 % Wilson interval for a rate metric, 95 % percentile bootstrap of the mean otherwise."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if metric in RATE_METRICS:
        return stats.wilson_interval(int(np.sum(v > 0.5)), len(v))
    return stats.bootstrap_mean_ci(v, seed=seed)


def ok_cells(rows: pd.DataFrame, task: str, method: str) -> pd.DataFrame:
    """The successful cells of (task, method), indexed by sample."""
    if not len(rows):
        return rows
    sel = rows[(rows["task"] == task) & (rows["method"] == method) & (rows["status"] == "ok")]
    return sel.drop_duplicates("sample").set_index("sample").sort_index()


# ----------------------------------------------------------------------------------- paired
def paired(rows: pd.DataFrame, task: str, a: str, b: str, metric: str, seed: int = BOOTSTRAP_SEED
           ) -> dict | None:
    """Row ``a`` against row ``b`` of ``task`` on the samples both have: n, mean_a, mean_b,
    diff = mean(a - b), its paired bootstrap 95 % interval (lo, hi), p and the test's name; None when
    either row has no cell."""
    ca, cb = ok_cells(rows, task, a), ok_cells(rows, task, b)
    common = ca.index.intersection(cb.index) if len(ca) and len(cb) else []
    if not len(common):
        return None
    va, vb = sample_values(ca.loc[common], metric), sample_values(cb.loc[common], metric)
    out = stats.paired_comparison(va, vb, binary=metric in RATE_METRICS,
                                  seed=stats.stream_seed(seed, "paired", task, a, b, metric))
    return {"task": task, "a": a, "b": b, "metric": metric, **out}


def paired_table(rows: pd.DataFrame, task_methods: dict[str, list[str]], reference: str = "mic",
                 seed: int = BOOTSTRAP_SEED) -> pd.DataFrame:
    """MIC (``reference``) against every other row of each task it appears in, every paired metric.

    One record per (task, row, metric): n pairs, the reference's and the row's means on those
    samples, diff = reference - row, lo / hi (paired bootstrap 95 %), p and the test."""
    recs = []
    for task, methods in task_methods.items():
        if reference not in methods:
            continue
        for m in methods:
            if m == reference:
                continue
            for metric in PAIRED_METRICS:
                c = paired(rows, task, reference, m, metric, seed)
                if c is None:
                    continue
                recs.append({"task": task, "method": m, "label": METHOD_LABELS.get(m, m),
                             "reference": reference, "metric": metric, "n": c["n"],
                             "reference_mean": c["mean_a"], "method_mean": c["mean_b"], "diff": c["diff"],
                             "lo": c["lo"], "hi": c["hi"], "p": c["p"], "test": c["test"]})
    cols = ["task", "method", "label", "reference", "metric", "n", "reference_mean", "method_mean", "diff",
            "lo", "hi", "p", "test"]
    return pd.DataFrame(recs, columns=cols)


def _num(x, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    return f"{float(x):.{digits}f}".replace("-", "−")


def _p(p) -> str:
    if p is None or (isinstance(p, float) and math.isnan(p)):
        return "p –"
    return "p < 0.001" if p < 0.001 else f"p = {p:.3f}"


def _plural(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def _signed(x) -> str:
    text = _num(x)
    return text if text.startswith(("−", "–")) or float(text.replace("−", "-")) == 0 else "+" + text


def _delta(c: dict) -> str:
    ci = "" if math.isnan(c["lo"]) else f" [{_num(c['lo'])}, {_num(c['hi'])}]"
    return f"{_signed(c['diff'])}{ci}, {_p(c['p'])}"


def paired_markdown(table: pd.DataFrame, metrics=("c_err", "unsucc", "pass", "pass_tracked", "skating",
                                                   "root_travel")) -> str:
    """Per task: one line per row, Δ = MIC - row [paired bootstrap 95 %], p, for ``metrics``."""
    if not len(table):
        return "No task has MIC and another row with cells in common.\n"
    parts = []
    for task, g in table.groupby("task", sort=False):
        head = ["Row", "pairs"] + [f"Δ {SHORT[m]}" for m in metrics]
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for _, gm in g.groupby("method", sort=False):
            by = {r["metric"]: r for r in gm.to_dict("records")}
            cells = [str(gm["label"].iloc[0]), str(int(gm["n"].iloc[0]))]
            cells += [_delta(by[m]) if m in by else "–" for m in metrics]
            lines.append("| " + " | ".join(cells) + " |")
        parts.append(f"#### {task}\n\n" + "\n".join(lines) + "\n")
    return "\n".join(parts)


# ----------------------------------------------------------------------------------- walking
def walking_table(rows: pd.DataFrame, task_methods: dict[str, list[str]], stop_speed: float = STOP_SPEED
                  ) -> pd.DataFrame:
    """Per (task, row): motions whose prompt asks for walking (``tasks.WALK_RE``), how many of them move
    slower than ``stop_speed`` (the pelvis's mean ground speed), their median speed, and whether the
    row stopped walking (at least ``STOP_SHARE`` of them slow)."""
    from .tasks import WALK_RE

    recs = []
    for task, methods in task_methods.items():
        for m in methods:
            ok = ok_cells(rows, task, m)
            if not len(ok) or "info_prompt" not in ok:
                continue
            walk = ok["info_prompt"].astype(str).map(lambda t: bool(WALK_RE.search(t))).to_numpy()
            speed = _column(ok, "root_speed")[walk]
            speed = speed[np.isfinite(speed)]
            if not len(speed):
                continue
            slow = int(np.sum(speed < stop_speed))
            recs.append({"task": task, "method": m, "label": METHOD_LABELS.get(m, m), "walking": len(speed),
                         "slow": slow, "median_speed": float(np.median(speed)),
                         "stopped": slow >= STOP_SHARE * len(speed)})
    return pd.DataFrame(recs, columns=["task", "method", "label", "walking", "slow", "median_speed",
                                       "stopped"])


def walking_markdown(walk: pd.DataFrame, task: str) -> str | None:
    g = walk[walk["task"] == task] if len(walk) else walk
    if not len(g):
        return None
    n = int(g["walking"].max())
    stopped = g[g["stopped"]]
    ref = g[g["method"] == "mdm"]
    ref_txt = (f" (MDM (Unconstrained): {int(ref['slow'].iloc[0])} of {int(ref['walking'].iloc[0])} slow, "
               f"median {_num(ref['median_speed'].iloc[0], 2)} m/s)") if len(ref) else ""
    if not len(stopped):
        return (f"no row stopped walking (pelvis slower than {STOP_SPEED:g} m/s on at least half of the "
                f"{n} walking prompts){ref_txt}.")
    rows = ", ".join(f"{r.label} ({r.slow} of {r.walking}, median {_num(r.median_speed, 2)} m/s)"
                     for r in stopped.itertuples())
    return (f"the prompts ask for walking in {_plural(n, 'sample')}; these rows stopped walking (pelvis "
            f"slower than {STOP_SPEED:g} m/s on at least half of them): {rows}{ref_txt}.")


# ----------------------------------------------------------------------------------- analysis
def _line(c: dict | None, metric: str) -> str | None:
    if c is None or c["n"] == 0:
        return None
    return f"{SHORT[metric]} {_num(c['mean_b'])} → {_num(c['mean_a'])} (Δ {_delta(c)})"


def _verdict(comparisons: dict[str, dict], better: str, worse: str) -> str:
    """'better on X (p = ..); worse on Y; no detectable difference on Z' over ``comparisons``."""
    up, down, same = [], [], []
    for metric, c in comparisons.items():
        if c is None or not np.isfinite(c["p"]):
            continue
        d = BETTER.get(metric, 0) * c["diff"]
        if c["p"] < ALPHA and d > 0:
            up.append(f"{SHORT[metric]} ({_p(c['p'])})")
        elif c["p"] < ALPHA and d < 0:
            down.append(f"{SHORT[metric]} ({_p(c['p'])})")
        else:
            same.append(SHORT[metric])
    parts = []
    if up:
        parts.append(f"{better} on {', '.join(up)}")
    if down:
        parts.append(f"{worse} on {', '.join(down)}")
    if same:
        parts.append(f"no difference detectable at p < {ALPHA:g} on {', '.join(same)}")
    return "; ".join(parts) if parts else "no paired samples"


def _comparison_bullet(rows, task, a, b, title, better, worse, seed) -> str | None:
    comps = {m: paired(rows, task, a, b, m, seed) for m in TASK_METRICS}
    if all(c is None for c in comps.values()):
        return None
    n = max(c["n"] for c in comps.values() if c is not None)
    lines = [_line(c, m) for m, c in comps.items()]
    la, lb = METHOD_LABELS.get(a, a), METHOD_LABELS.get(b, b)
    return (f"- **{title}** ({la} against {lb}, {_plural(n, 'paired sample')}; {lb} → {la}): "
            + "; ".join(x for x in lines if x) + f". Verdict: {_verdict(comps, better, worse)}.")


def _baseline_bullet(rows, task, methods, seed) -> str | None:
    """Baselines (not our rows) whose mean beats MIC's on the same samples: on the task metrics (C.Err.,
    Unsucc., both Pass) always, on Skating / Max Acc. only where the difference is significant."""
    if "mic" not in methods:
        return None
    wins = []
    for b in methods:
        if b in OURS:
            continue
        items = []
        for metric, sign in BETTER.items():
            c = paired(rows, task, "mic", b, metric, seed)
            if c is None or not np.isfinite(c["diff"]) or sign * c["diff"] >= 0:
                continue  # the baseline is not better than MIC here
            significant = c["p"] < ALPHA
            if metric not in TASK_METRICS and not significant:
                continue
            items.append(f"{SHORT[metric]} {_num(c['mean_b'])} vs MIC {_num(c['mean_a'])} "
                         f"({_p(c['p'])}{'*' if significant else ''})")
        if items:
            wins.append(f"{METHOD_LABELS.get(b, b)}: " + ", ".join(items))
    if not wins:
        return ("- **Where a baseline beats MIC**: nowhere (no baseline's mean is better than MIC's on "
                "C.Err., Unsucc. or either Pass, nor significantly on Skating or Max Acc.).")
    return ("- **Where a baseline beats MIC** (its mean on the same samples; * = p < "
            f"{ALPHA:g}): " + "; ".join(wins) + ".")


def analysis_markdown(rows: pd.DataFrame, task_methods: dict[str, list[str]], seed: int = BOOTSTRAP_SEED,
                      walk: pd.DataFrame | None = None) -> str:
    """The generated analysis of results.md: per task with MIC, what the warm start achieves (Warm start
    only vs MDM), what MIC's step-wise control adds over it (MIC vs Warm start only), what the step-wise
    control does alone (MIC, no warm start vs MDM), where a baseline beats MIC, and which rows stopped
    walking. Paired on the same samples; intervals are paired bootstrap 95 %; p from the exact McNemar
    test (rates) or the paired sign-flip test (means)."""
    walk = walking_table(rows, task_methods) if walk is None else walk
    counts = sorted({len(ok_cells(rows, t, "mic")) for t, ms in task_methods.items() if "mic" in ms})
    size = (f"{_plural(counts[0], 'motion')} a row" if len(counts) == 1 else
            f"{counts[0]}-{counts[-1]} motions a row") if counts else "few motions"
    smallest = (f" (the smallest p with {counts[0]} pairs is {2 / 2 ** counts[0]:.3g})"
                if counts and counts[0] else "")
    out = ["## Analysis (generated from the stored cells)", "",
           "Δ = the first-named row minus the second on the same samples, with a paired bootstrap 95 % "
           "interval and a p-value (exact McNemar test for Unsucc. / Pass / Pass (tracked); paired "
           "sign-flip permutation test of the mean difference for C.Err.), two-sided, not corrected for "
           f"the number of comparisons; 'difference' means p < {ALPHA:g}. With {size}, only large effects "
           f"can show{smallest}.", ""]
    for task, methods in task_methods.items():
        if "mic" not in methods:
            continue
        n = len(ok_cells(rows, task, "mic"))
        out.append(f"### {task} ({_plural(n, 'MIC motion')})")
        out.append("")
        bullets = []
        if WARM_START in methods and "mdm" in methods:
            bullets.append(_comparison_bullet(rows, task, WARM_START, "mdm", "What the warm start achieves",
                                              "better than unconstrained sampling",
                                              "worse than unconstrained sampling", seed))
        if WARM_START in methods:
            bullets.append(_comparison_bullet(rows, task, "mic", WARM_START,
                                              "What MIC's step-wise control adds over the warm start",
                                              "MIC's step-wise control improves",
                                              "MIC's step-wise control hurts", seed))
        if "mic_no_warm_start" in methods and "mdm" in methods:
            bullets.append(_comparison_bullet(rows, task, "mic_no_warm_start", "mdm",
                                              "MIC's step-wise control alone (Eqs. 9-13, no warm start)",
                                              "better than unconstrained sampling",
                                              "worse than unconstrained sampling", seed))
        bullets.append(_baseline_bullet(rows, task, methods, seed))
        w = walking_markdown(walk, task)
        if w:
            bullets.append(f"- **Walking**: {w}")
        out += [b for b in bullets if b] + [""]
    if len(out) == 6:
        out.append("No task of this run has MIC.")
    return "\n".join(out) + "\n"


__all__ = ["ALPHA", "BETTER", "BOOTSTRAP_SEED", "PAIRED_METRICS", "STOP_SPEED", "analysis_markdown",
           "interval", "ok_cells", "paired", "paired_markdown", "paired_table", "sample_values",
           "walking_markdown", "walking_table"]
