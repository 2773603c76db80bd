"""The generated analysis of results.md on hand-made cells whose answer is known."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from mic_sim.bench import analysis


def cells(method: str, c_err, success, sim_passed, passed, speed, prompt="a person walks forward"):
    n = len(c_err)
    return pd.DataFrame({
        "key": [f"HSI-3__{method}__{s:05d}__h" for s in range(n)], "task": "HSI-3", "method": method,
        "sample": range(n), "status": "ok", "c_err": c_err, "success": success, "sim_passed": sim_passed,
        "passed": passed, "skating": 0.1, "max_acc": 0.1, "root_speed": speed,
        "root_travel": np.asarray(speed) * 5.0, "text_match": 0.4, "info_prompt": prompt})


N = 6
ROWS = pd.concat([
    cells("mdm", [0.40] * N, [False] * N, [True] * N, [False] * N, [1.0] * N),
    cells("warm_start", [0.10, 0.12, 0.09, 0.11, 0.10, 0.13], [False] * N, [True] * N, [False] * N,
          [0.8] * N),
    # MIC lower than the warm start on every sample: sign-flip p = 2 / 2^6
    cells("mic", [0.01, 0.02, 0.00, 0.01, 0.03, 0.02], [True] * N, [True] * N, [True] * 3 + [False] * 3,
          [0.9] * N),
    cells("mic_no_warm_start", [0.30] * N, [False] * N, [False] * N, [False] * N, [1.1] * N),
    # DNO: the lowest C.Err, but it stands still
    cells("dno", [0.0] * N, [True] * N, [True] * N, [True] * N, [0.05, 0.1, 0.02, 0.04, 0.5, 0.03]),
], ignore_index=True)
TASKS = {"HSI-3": ["mdm", "dno", "warm_start", "mic_no_warm_start", "mic"]}


def test_paired_comparison_on_known_cells():
    c = analysis.paired(ROWS, "HSI-3", "mic", "warm_start", "c_err")
    assert c["n"] == N and c["diff"] == pytest.approx(-0.0933, abs=1e-3) and c["p"] == pytest.approx(2 / 64)
    assert c["hi"] < 0 and c["test"] == "sign-flip"
    u = analysis.paired(ROWS, "HSI-3", "mic", "warm_start", "unsucc")
    assert u["diff"] == -1.0 and u["p"] == pytest.approx(2 / 64) and u["test"] == "exact McNemar"
    # Pass (generated) vs Pass (tracked): MIC passes the check everywhere and succeeds everywhere
    assert analysis.sample_values(ROWS[ROWS.method == "mic"], "pass").tolist() == [1.0] * N
    tracked = analysis.sample_values(ROWS[ROWS.method == "mic"], "pass_tracked")
    assert tracked.tolist() == [1.0] * 3 + [0.0] * 3
    table = analysis.paired_table(ROWS, TASKS)
    assert set(table["method"]) == {"mdm", "dno", "warm_start", "mic_no_warm_start"}
    assert set(table["metric"]) == set(analysis.PAIRED_METRICS)


def test_the_analysis_says_what_each_part_adds_and_who_stopped_walking():
    text = analysis.analysis_markdown(ROWS, TASKS)
    assert "### HSI-3 (6 MIC motions)" in text
    ws = next(line for line in text.splitlines() if "What the warm start achieves" in line)
    assert "better than unconstrained sampling on C.Err. (p = 0.031)" in ws
    step = next(line for line in text.splitlines() if "adds over the warm start" in line)
    assert "C.Err. 0.108 → 0.015 (Δ −0.093 [" in step
    assert "MIC's step-wise control improves on C.Err. (p = 0.031), Unsucc. (p = 0.031)" in step
    assert "no difference detectable at p < 0.05 on Pass" in step  # both pass the check: no discordant pair
    alone = next(line for line in text.splitlines() if "step-wise control alone" in line)
    assert "better than unconstrained sampling on C.Err. (p = 0.031)" in alone
    wins = next(line for line in text.splitlines() if "Where a baseline beats MIC" in line)
    # one tie (MIC's sample 2 is 0.000 too): 4 of the 64 sign assignments reach the mean, p = 0.0625
    assert "DNO: C.Err. 0.000 vs MIC 0.015 (p = 0.062), Pass (tracked) 1.000 vs MIC 0.500" in wins
    assert "MDM" not in wins
    walk = next(line for line in text.splitlines() if "**Walking**" in line)
    assert "DNO (5 of 6, median 0.04 m/s)" in walk and "MIC (" not in walk
    assert "MDM (Unconstrained): 0 of 6 slow, median 1.00 m/s" in walk


def test_walking_needs_a_walking_prompt():
    rows = ROWS.assign(info_prompt="a person waves")
    assert analysis.walking_table(rows, TASKS).empty
    assert "**Walking**" not in analysis.analysis_markdown(rows, TASKS)
