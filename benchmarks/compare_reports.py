"""Compare two benchmark report folders row by row (e.g. the same grid run on two priors).

    python benchmarks/compare_reports.py REPORTS_A REPORTS_B [--names A B] [--out FILE.md] [--plot FILE.png]

Reads every ``*.csv`` with ``task`` / ``label`` columns that both folders have (subfolders too), joins
the rows on (task, label) and prints, per table, each metric of A next to B. Rows that only one folder
has are listed, not dropped silently. Nothing is recomputed.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from mic_sim.bench.report import to_markdown

METRICS = ("skating", "max_acc", "c_err", "unsucc", "pass", "fid", "diversity", "r_prec_top3")


def compare_table(a: pd.DataFrame, b: pd.DataFrame, names: tuple[str, str]) -> tuple[pd.DataFrame, list[str]]:
    """(side-by-side frame, notes on unmatched rows) for one table."""
    keys = ["task", "label"]
    for df, n in ((a, names[0]), (b, names[1])):
        missing = [k for k in keys if k not in df.columns]
        if missing:
            raise ValueError(f"{n}: table lacks columns {missing}")
    metrics = [m for m in METRICS if m in a.columns and m in b.columns]
    m = a[keys + ["n"] + metrics].merge(b[keys + ["n"] + metrics], on=keys, how="outer",
                                        suffixes=(f" {names[0]}", f" {names[1]}"), indicator=True, sort=False)
    notes = [f"only in {names[0] if s == 'left_only' else names[1]}: {t} / {lab}"
             for t, lab, s in zip(m["task"], m["label"], m["_merge"]) if s != "both"]
    m = m[m["_merge"] == "both"].drop(columns="_merge")
    for n in names:  # the outer join made the counts float
        m[f"n {n}"] = m[f"n {n}"].astype(int)
    cols = keys + [f"n {names[0]}", f"n {names[1]}"]
    for metric in metrics:
        cols += [f"{metric} {names[0]}", f"{metric} {names[1]}"]
    return m[cols], notes


def _fmt(df: pd.DataFrame) -> pd.DataFrame:
    out = df.copy()
    for c in out.columns:
        if pd.api.types.is_float_dtype(out[c]):
            out[c] = [("-" if pd.isna(v) else f"{v:.3f}") for v in out[c]]
    return out


PLOT_METRICS = ("c_err", "unsucc", "pass", "skating")


def plot_comparison(tables: dict[str, pd.DataFrame], names: tuple[str, str], path: Path) -> None:
    """Paired horizontal bars, A against B, for each table (rows) and metric (columns)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tables = {k: t for k, t in tables.items() if any(f"{m} {names[0]}" in t for m in PLOT_METRICS)}
    if not tables:
        raise ValueError("nothing to plot: no table has C.Err / unsuccess / Pass / skating")
    heights = [max(1.5, 0.28 * len(t) + 0.8) for t in tables.values()]
    fig, axes = plt.subplots(len(tables), len(PLOT_METRICS), figsize=(15, sum(heights)), squeeze=False,
                             gridspec_kw={"height_ratios": heights})
    for r, (tname, t) in enumerate(tables.items()):
        labels = [f"{a} / {b}" for a, b in zip(t["task"], t["label"])]
        y = range(len(t))
        for c, metric in enumerate(PLOT_METRICS):
            ax = axes[r][c]
            for k, (n, color) in enumerate(zip(names, ("tab:blue", "tab:orange"))):
                col = f"{metric} {n}"
                if col in t:
                    ax.barh([v + (0.2 if k else -0.2) for v in y], t[col], height=0.4, color=color, label=n)
            ax.set_yticks(list(y))
            ax.set_yticklabels(labels if c == 0 else [], fontsize=7)
            ax.invert_yaxis()
            ax.set_title(f"{tname}: {metric}", fontsize=9)
            ax.tick_params(axis="x", labelsize=7)
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--names", nargs=2, default=None, help="column suffixes (default: the folder names)")
    ap.add_argument("--out", type=Path, default=None, help="also write the comparison as markdown")
    ap.add_argument("--plot", type=Path, default=None, help="also draw the paired bars as a PNG")
    args = ap.parse_args(argv)
    names = tuple(args.names) if args.names else (args.a.name, args.b.name)
    if names[0] == names[1]:
        names = (names[0] + " (A)", names[1] + " (B)")
    def csvs(root: Path) -> set[str]:  # relative paths, subfolders included (e.g. mic_vs_mdm_32/)
        return {p.relative_to(root).as_posix() for p in root.rglob("*.csv")}

    common = sorted(csvs(args.a) & csvs(args.b), key=lambda n: (n.count("/"), n))
    parts = [f"# {names[0]} vs {names[1]}\n", f"`{args.a}` against `{args.b}`.\n"]
    shown: dict[str, pd.DataFrame] = {}
    for name in common:
        a, b = pd.read_csv(args.a / name), pd.read_csv(args.b / name)
        if not {"task", "label"} <= set(a.columns) or not {"task", "label"} <= set(b.columns):
            continue
        table, notes = compare_table(a, b, names)
        title = name[: -len(".csv")]
        parts.append(f"\n## {title}\n\n" + to_markdown(_fmt(table)) + "\n")
        if notes:
            parts.append("\n" + "".join(f"- {n}\n" for n in notes))
        shown[title] = table
    if not shown:
        raise SystemExit(f"no comparable tables in both {args.a} and {args.b}")
    text = "".join(parts) + "\n"
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    if args.plot:
        plot_comparison(shown, names, args.plot)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
