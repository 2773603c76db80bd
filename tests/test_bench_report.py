"""Reports: paper transcription, tables with paper numbers beside ours, footnotes, writers, plots."""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import pandas as pd
import pytest
import test_bench_fakes as fakes

from mic_sim.bench import report
from mic_sim.bench.grid import TABLES, BenchConfig
from mic_sim.bench.runner import run_bench
from mic_sim.bench.store import ResultStore

PAPER = Path(os.environ.get("MIC_SIM_PAPER_TEXT", "/work/shared/paper/MIC-arXiv-2607.01990.txt"))
NUM = re.compile(r"^(.*?)((?:\s+\d+\.\d{3})+)\s*$")


def paper_rows(text: str, start: str, end: str | None) -> list[tuple[str, list[str]]]:
    """(label, numbers) of each data line between two table captions of the paper text."""
    block = text.split(start, 1)[1]
    if end:
        block = block.split(end, 1)[0]
    out = []
    for line in block.splitlines():
        m = NUM.match(line)
        if m and not line.startswith(("Table", "Task")):
            label = re.sub(r"\s*\[[^\]]*\]", "", m.group(1)).strip()
            out.append((label, m.group(2).split()))
    return out


@pytest.mark.skipif(not PAPER.exists(), reason="paper text not available")
def test_paper_tables_match_the_paper_text():
    text = PAPER.read_text(encoding="utf-8")
    caps = [
        "Table 1:",
        "Table 2:",
        "Table 3:",
        "Table 4:",
        "Table 5:",
        "Impact of the constraint coordination mechanism. In MIC",
    ]
    for i, name in enumerate(TABLES):
        ours = report.load_paper_table(name)
        end = "4.1.1" if name == "table2" else caps[i + 1]
        printed = paper_rows(text, caps[i], end)
        metrics = [c for c in ours.columns if c not in ("task", "method", "label")]
        if name == "table1":  # two tasks side by side per line, two blocks
            tasks = list(dict.fromkeys(ours["task"]))
            n1 = (ours["task"] == tasks[0]).sum()
            first, second = printed[:n1], printed[n1:]
            expected = [(t, lab, nums[:5]) for lab, nums in first for t in [tasks[0]]]
            expected += [(tasks[1], lab, nums[5:]) for lab, nums in first]
            expected += [(tasks[2], lab, nums[:5]) for lab, nums in second]
            expected += [(tasks[3], lab, nums[5:]) for lab, nums in second]
        else:
            expected = [(ours["task"].iloc[0], lab, nums) for lab, nums in printed]
        assert len(expected) == len(ours), name
        got = {(r["task"], r["label"]): [f"{r[m]:.3f}" for m in metrics] for r in ours.to_dict("records")}
        for task, label, nums in expected:
            assert got[(task, label)] == nums, (name, task, label)


def run_fake(tmp_path, **kw):
    kw.setdefault("tables", ("table1", "table2", "table4"))
    kw.setdefault("samples", 3)
    cfg = BenchConfig(**kw)
    store = ResultStore(tmp_path / "res")
    run_bench(cfg, fakes.bench_cell, store, executor="serial", progress=False)
    return cfg, store


def test_table_has_paper_numbers_beside_ours_and_generated_footnotes(tmp_path):
    cfg, store = run_fake(tmp_path, extra={"fail": [["dno", 0]]})
    tables = report.build_tables(
        store, cfg, method_meta=fakes.bench_method_meta, task_meta=fakes.bench_task_meta
    )
    t1 = tables["table1"].data
    row = t1[(t1.task == "HSI-2") & (t1.method == "mic")].iloc[0]
    assert row["c_err_paper"] == 0.009 and row["pass_paper"] == 0.875
    rows = store.dataframe()
    mine = rows[(rows.task == "HSI-2") & (rows.method == "mic")]
    assert row["c_err"] == pytest.approx(mine["c_err"].mean())
    assert row["unsucc"] == pytest.approx(1 - mine["success"].mean())
    # Pass: the check in the scene AND the task on the generated motion; Pass (tracked): on the tracked one
    generated = mine["sim_passed"].astype(bool) & mine["success"].astype(bool)
    assert row["pass"] == pytest.approx(generated.mean())
    assert row["pass_tracked"] == pytest.approx(mine["passed"].mean())
    assert row["pass_lo"] <= row["pass"] <= row["pass_hi"]
    assert row["c_err_lo"] <= row["c_err"] <= row["c_err_hi"]
    dno = t1[(t1.task == "HSI-2") & (t1.method == "dno")].iloc[0]
    assert dno["n"] == 2 and dno["n_error"] == 1
    notes = tables["table1"].footnotes
    text = "\n".join(notes)
    assert "HSI-2: 3 samples per row (paper: 32)" in text
    assert "Prior: shipped" in text
    assert "1 of 3 cells failed" in text and "fake note" in text
    assert "DDIM steps:" not in text  # steps follow the protocol here
    # every note is referenced from a row or is a run-level note
    run_level = len(report.protocol_footnotes(cfg, TABLES["table1"]))
    referenced = set(" ".join(t1["notes"]).split())
    assert referenced == {f"[{i}]" for i in range(run_level + 1, len(notes) + 1)}
    failed = next(i for i, n in enumerate(notes, 1) if "1 of 3 cells failed" in n)
    assert f"[{failed}]" in dno["notes"].split()
    shown = tables["table1"].display()
    assert {"C.Err.↓ ours", "C.Err.↓ paper"} <= set(shown.columns)
    assert shown.loc[(t1.task == "HSI-2") & (t1.method == "mic"), "C.Err.↓ paper"].item() == "0.009"
    # Table 4 shares the MIC HSI-2 cells with Table 1: same numbers
    t4 = tables["table4"].data
    assert t4[t4.method == "mic"]["c_err"].item() == row["c_err"]
    t2 = tables["table2"]
    assert t2.data["fid"].isna().all() and any("FID" in n for n in t2.footnotes)


def test_set_metrics_and_quick_footnotes(tmp_path):
    cfg, store = run_fake(tmp_path, tables=("table2",), quick=True, samples=None)
    t2 = report.build_tables(store, cfg, set_metrics_fn=fakes.bench_set_metrics)["table2"]
    assert t2.data["n"].eq(1).all() and t2.data["fid"].notna().all()
    assert t2.data["fid_paper"].iloc[0] == 0.545
    text = "\n".join(t2.footnotes)
    assert "HSI-1: 1 samples per row (paper: 544)" in text and "DDIM steps: 10 (paper: 100)" in text
    assert "Quick smoke run" in text


def test_missing_cells_are_footnoted(tmp_path):
    cfg, store = run_fake(tmp_path, tables=("table4",))
    next(iter(sorted(store.cells_dir.glob("HSI-2__mic__*.json")))).unlink()
    t4 = report.build_tables(store, cfg)["table4"]
    assert t4.data.set_index("method").loc["mic", "n"] == 2
    assert any("1 of 3 cells not computed" in n for n in t4.footnotes)


def test_writers_and_plots(tmp_path):
    cfg, store = run_fake(tmp_path, tables=("table2", "table4"), extra={"fail": [["mic", 2]]})
    fakes.SCENE_CALLS.clear()
    out = tmp_path / "reports"
    written = report.write_reports(
        store,
        cfg,
        out,
        set_metrics_fn=fakes.bench_set_metrics,
        method_meta=fakes.bench_method_meta,
        task_meta=fakes.bench_task_meta,
        scene_plot=fakes.bench_scene_plot,
        command="mic-sim bench run --samples 3",
        motion_samples=1,
        render=False,  # the simulation figures: tests/test_bench_plots.py
    )
    for name in ("table2", "table4"):
        for ext in ("md", "csv", "tex"):
            assert (out / f"{name}.{ext}").stat().st_size > 100
    md = (out / "table4.md").read_text()
    assert (
        "| HSI-2 | MIC | 2/3 |" in md and "0.875" in md and "[1] Prior" in md and "1 of 3 cells failed" in md
    )
    tex = (out / "table2.tex").read_text()
    assert r"\toprule" in tex and r"C.Err.$\downarrow$ paper" in tex and "IK+Reg." in tex
    csv = pd.read_csv(out / "table2.csv")
    assert {"fid", "fid_paper", "notes"} <= set(csv.columns) and csv["fid"].notna().all()
    timing = pd.read_csv(out / "timing.csv")
    assert timing["method"].iloc[-1] == "bench-total" and timing["wall_total_s"].iloc[-1] > 0
    mic_t = timing.set_index("method").loc["mic"]
    assert mic_t["motions"] == 2 * 3 - 2  # HSI-1 and HSI-2 x 3 samples, sample 2 fails in each
    assert mic_t["per_motion_mean_s"] == pytest.approx(0.0015)  # the cells' generate_s (samples 0, 1)
    # the split: means per motion of what the method booked, the rest as "other"
    assert mic_t["simulation_s"] == pytest.approx(0.0004) and mic_t["denoiser_s"] == pytest.approx(0.0003)
    assert mic_t["backward_s"] == 0.0 and mic_t["other_s"] == pytest.approx(0.0015 - 0.0007)
    errs = pd.read_csv(out / "errors.csv")
    assert len(errs) == 2 and "fake failure" in errs["error"][0]
    for task in ("HSI-1", "HSI-2"):
        assert (out / "figures" / f"metrics_{task}.png").exists()
        assert (out / "figures" / f"motions_{task}.png").exists()
    assert (out / "figures" / "pass_reasons.png").exists()
    assert not (out / "figures" / "simulation_HSI-1.png").exists()
    # on each motion row's top view: HSI-1, MIC, the best baseline and unconstrained MDM; HSI-2 (Table 4
    # only): MIC alone, no baseline there
    assert fakes.SCENE_CALLS == ["HSI-1"] * 3 + ["HSI-2"]
    results = (out / "results.md").read_text()
    assert "mic-sim bench run --samples 3" in results
    assert written["results.md"].exists()
    # both Pass columns, with intervals, in every table, CSV and the results page
    assert "Pass↑ ours" in md and "Pass (tracked)↑ ours" in md and "Travel (m) ours" in md
    assert re.search(r"\| \d\.\d{3} \[\d\.\d{3}, \d\.\d{3}\] \|", md)
    assert {"pass", "pass_lo", "pass_hi", "pass_tracked", "pass_tracked_lo", "c_err_lo", "root_travel",
            "text_match_hi"} <= set(csv.columns)
    # the generated analysis and the paired comparisons (MIC against every other row)
    assert "## Analysis (generated from the stored cells)" in results
    assert "What MIC's step-wise control adds over the warm start" in results and "Verdict:" in results
    assert "## Paired comparisons: MIC against every other row" in results
    paired = pd.read_csv(out / "paired.csv")
    assert set(paired["method"]) == {"mic_separate", "warm_start", "mic_no_warm_start", "mdm", "mdm_edit",
                                     "ik", "ik_reg", "dno", "progmogen", "realign"}
    assert set(paired["test"]) == {"exact McNemar", "sign-flip"}
    # the timing table books the shared warm start once, and gives what a motion costs from scratch
    assert mic_t["warm_start_s"] == pytest.approx(0.0015)  # the warm-start cells' generate_s (samples 0, 1)
    assert mic_t["with_warm_start_s"] == pytest.approx(0.003)
    assert math.isnan(timing.set_index("method").loc["mdm", "warm_start_s"])


def test_best_baseline_prefers_pass_then_unsucc():
    from mic_sim.bench.plots import best_baseline

    d = pd.DataFrame(
        {
            "method": ["mic", "mdm", "ik", "dno", "realign"],
            "n": [3, 3, 3, 3, 0],
            "pass": [0.9, 0.9, 0.5, 0.5, 1.0],
            "unsucc": [0.1, 0.0, 0.3, 0.2, 0.0],
            "c_err": [0.0, 0.0, 0.1, 0.2, 0.0],
        }
    )
    assert best_baseline(d) == "dno"  # unconstrained MDM is never "the best baseline"


def test_markdown_and_latex_escape():
    df = pd.DataFrame({"a|b": ["x_y"], "c": ["50%"]})
    assert report.to_markdown(df).splitlines()[0] == r"| a\|b | c |"
    tex = report.to_latex(df, "cap & more", ["note_1"])
    assert r"x\_y" in tex and r"50\%" in tex and r"cap \& more" in tex and r"note\_1" in tex
    assert math.isnan(
        report.aggregate(
            pd.DataFrame(columns=["task", "method", "status"]), TABLES["table4"], BenchConfig(samples=1)
        )["c_err"].iloc[0]
    )


def test_extra_table_of_every_row_shares_cells_and_borrows_paper_numbers(tmp_path):
    from mic_sim.bench.grid import METHOD_LABELS, build_grid

    cfg, store = run_fake(tmp_path, tables=("table1", "rows_hsi3"), samples=1)
    assert BenchConfig().tables == tuple(TABLES)  # not run by default
    hsi3 = {c.method: c.key for c in build_grid(cfg) if c.task == "HSI-3"}
    assert set(hsi3) == set(METHOD_LABELS)  # each (task, method) once, though both tables list it
    t = report.build_tables(store, cfg)
    rows = t["rows_hsi3"].data.set_index("method")
    assert len(rows) == len(METHOD_LABELS) and rows["n"].eq(1).all()
    t1 = t["table1"].data.set_index(["task", "method"])
    assert rows.loc["mic", "c_err"] == t1.loc[("HSI-3", "mic"), "c_err"]
    assert rows.loc["mic", "c_err_paper"] == 0.004  # Table 1's HSI-3 MIC
    assert math.isnan(rows.loc["baseline_b", "c_err_paper"])  # the paper has no HSI-3 Baseline B


def test_compare_reports_pairs_rows_and_lists_unmatched(tmp_path):
    """benchmarks/compare_reports.py: joins on (task, label), keeps each side's value, reports rows only
    one folder has, and writes the markdown."""
    mod = _benchmark_script("compare_reports")
    a = pd.DataFrame({"task": ["HSI-2", "HSI-3"], "label": ["MIC", "MIC"], "n": [6, 8],
                      "c_err": [0.044, 0.0], "pass": [0.0, 1.0]})
    b = pd.DataFrame({"task": ["HSI-3", "HSI-2", "GEO-1"], "label": ["MIC", "MIC", "DNO"], "n": [8, 6, 4],
                      "c_err": [0.001, 0.116, 0.1], "pass": [0.875, 0.0, 0.0]})
    table, notes = mod.compare_table(a, b, ("A", "B"))
    row = table[table.task == "HSI-2"].iloc[0]
    assert row["c_err A"] == 0.044 and row["c_err B"] == 0.116
    assert table[table.task == "HSI-3"].iloc[0]["pass B"] == 0.875
    assert notes == ["only in B: GEO-1 / DNO"]
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a.to_csv(tmp_path / "a" / "table1.csv", index=False)
    b.to_csv(tmp_path / "b" / "table1.csv", index=False)
    out = tmp_path / "cmp.md"
    assert mod.main([str(tmp_path / "a"), str(tmp_path / "b"), "--names", "A", "B", "--out", str(out)]) == 0
    text = out.read_text()
    assert "| HSI-2 | MIC | 6 | 6 | 0.044 | 0.116 |" in text and "only in B: GEO-1 / DNO" in text


def _benchmark_script(name: str):
    from _scripts import benchmark_script

    return benchmark_script(name)


def test_hsi2_data_support_finds_the_lowest_dip_between_standing_frames(tmp_path, capsys):
    """benchmarks/hsi2_data_support.py: the dip counts only between two standing frames; a clip that
    lies down and stays down has none; mirrored clips are skipped."""
    import numpy as np

    mod = _benchmark_script("hsi2_data_support")
    assert mod.down_and_up(np.array([1.6, 1.0, 0.4, 1.0, 1.6]), 1.5) == 0.4
    assert mod.down_and_up(np.array([1.6, 1.0, 0.1, 0.1]), 1.5) == float("inf")  # lies down, stays
    assert mod.down_and_up(np.array([0.2, 1.6, 0.8, 1.6]), 1.5) == 0.8  # before standing: not a dip
    heads = [np.array([1.6, 0.4, 1.6]), np.array([1.6, 0.1, 0.1]), np.array([1.6, 0.3, 1.6])]
    joints = np.zeros((9, 22, 3), np.float32)
    joints[:, 15, 1] = np.concatenate(heads)
    np.savez(tmp_path / "train.npz", joints=joints, offsets=np.array([0, 3, 6, 9]),
             ids=np.array(["a", "b", "aM"]), mirrored=np.array([False, False, True]))
    assert mod.main(["--data", str(tmp_path), "--splits", "train"]) == 0
    out = capsys.readouterr().out
    assert "2 clips, 6 frames" in out and "and back up: 1" in out and "in 2 clips" in out
