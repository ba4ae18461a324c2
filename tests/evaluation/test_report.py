"""Report pieces that need no trained model: the guided-trial strip and the tables."""

import numpy as np

from taskverify.dataset import Workspace, write_image
from taskverify.evaluation.report import tables, trial_strip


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
