"""Report pieces that need no trained model: the guided-trial strip and the tables."""

import json

import numpy as np

from taskverify.control.guidance import PLAN_PHASES
from taskverify.dataset import Workspace, read_image, write_image
from taskverify.evaluation.figures import plan_updates_figure, trial_strip
from taskverify.evaluation.tables import tables


def test_trial_strip_picks_evenly_spaced_steps(tmp_path):
    ws = Workspace(tmp_path)
    folder = tmp_path / "guidance" / "insertion" / "same-trial00"
    folder.mkdir(parents=True)
    for i in range(9):
        write_image(folder / f"step-{i:02d}.png", np.full((320, 800, 3), 20 * i, np.uint8))
    name, img = trial_strip(ws, "insertion", n=4)
    assert name == "same-trial00"
    assert img.shape == (2 * 160, 2 * 400, 3)  # 4 half-size pairs, two per row
    # steps 0, 3, 5, 8 (evenly spaced, first and last kept): their grey levels
    assert [int(img[r, c].min()) for r, c in ((100, 5), (100, 405), (260, 5), (260, 405))] == [
        0,
        60,
        100,
        160,
    ]
    assert trial_strip(ws, "toolbox") is None


def test_tables_carry_the_measured_numbers_beside_the_paper():
    metrics = {
        "success_f1": {"insertion": {"learned": 0.8125, "novel": 0.5, "all": 0.75}},
        "guidance": {
            "insertion": {
                "same": {"rate": 0.9, "trials": 20, "open_loop_rate": 0.05, "mean_steps": 12.0}
            }
        },
        "timing_s": {"record": 55.0, "train": 400.0},
    }
    tabs = {name: rows for name, _, rows in tables(metrics)}
    table_i = next(rows for name, rows in tabs.items() if name.startswith("Table I:"))
    assert table_i[0][0] == "insertion" and table_i[0][1].startswith("0.812")
    guidance = next(rows for name, rows in tabs.items() if name.startswith("Robot guidance"))
    assert guidance[0][2] == "90% of 20"
    timing = next(rows for name, rows in tabs.items() if name.startswith("Time per stage"))
    assert timing == [["55", "400"]]


def _trial_with_plans(tmp_path, records):
    folder = tmp_path / "guidance" / "insertion" / "same-trial01"
    folder.mkdir(parents=True)
    write_image(folder / "step-00.png", np.zeros((32, 80, 3), np.uint8))
    line = {"trial": 1, "mode": "closed", "records": records, "true_relative": None}
    (folder.parent / "same.jsonl").write_text(
        json.dumps({"trial": 0, "mode": "closed", "records": []}) + "\n" + json.dumps(line) + "\n"
    )
    return Workspace(tmp_path)


def test_plan_figure_draws_the_recorded_plans(tmp_path):
    plan = np.c_[np.zeros((len(PLAN_PHASES), 2)), 0.1 - 0.1 * PLAN_PHASES]
    steps = [
        {
            "observation": "used",
            "phase": k,
            "relative_position": [0, 0, 0.1 - k / 10],
            "plan": (plan + 0.01 * i).tolist(),
        }
        for i, k in enumerate((0.0, 0.3, 0.6))
    ]
    ws = _trial_with_plans(tmp_path, steps)
    out = tmp_path / "plan.png"
    assert plan_updates_figure(ws, "insertion", out) == "same-trial01"
    img = read_image(out)
    assert img.shape[1] > 600 and img.std() > 10  # three panels with lines drawn
    assert plan_updates_figure(ws, "toolbox", tmp_path / "none.png") is None


def test_plan_figure_leaves_out_a_malformed_record(tmp_path):
    steps = [{"observation": "used", "phase": "soon", "relative_position": "here", "plan": [[1]]}]
    ws = _trial_with_plans(tmp_path, steps)
    assert plan_updates_figure(ws, "insertion", tmp_path / "plan.png") is None
    assert not (tmp_path / "plan.png").exists()


def test_the_judgment_tables_give_precision_recall_and_the_segments():
    from taskverify.evaluation.tables import verdict_tables

    metrics = {
        "success_f1": {"plier_strip": {"all": 0.6}},
        "evaluation_details": {
            "plier_strip": {
                "all": {
                    "confusion": {"tp": 3, "fp": 1, "fn": 3, "tn": 13},
                    "success_auc": 0.9,
                    "calibration_error": 0.12,
                    "segments": {"hover (not)": {"frames": 4, "judged_success": 0.25}},
                }
            }
        },
    }
    tabs = {name: rows for name, _, rows in verdict_tables(metrics)}
    row = tabs["Success judgment per frame"][0]
    # frames, tp, fp, fn, tn, precision 3/4, recall 3/6, F1, AUC, calibration error
    assert row[2:] == ["20", "3", "1", "3", "13", "0.75", "0.50", "0.60", "0.900", "0.120"]
    seg = next(rows for name, rows in tabs.items() if name.startswith("Frames judged success"))
    assert seg == [["plier_strip", "hover (not)", "4", "25%"]]
