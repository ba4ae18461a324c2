"""End to end through the real CLI with tiny budgets: record, extract, synth, train,
evaluate, report for one task (the toolbox: three instances, the smallest task)."""

import json
import subprocess
import sys

TINY = [
    "record.demo_frames=16",
    "record.success_captures=3",
    "record.eval_frames=6",
    "record.background_episodes=1",
    "record.background_frames=2",
    "extract.particles=60",
    "extract.proposals=60",
    "synth.count=48",
    "train.detector_iterations=8",
    "train.regressor_iterations=8",
    "train.val_every=8",
    "train.val_images=4",
    "train.detector_batch=2",
    "train.regressor_batch=8",
    "train.verifier_steps=4",
    "train.verifier_bank=16",
    "train.verifier_batch=8",
]


def test_demo_runs_every_stage(tmp_path):
    out = tmp_path / "ws"
    args = [
        sys.executable,
        "-m",
        "taskverify.cli.main",
        "demo",
        "--quick",
        "--out",
        str(out),
        "--task",
        "toolbox",
    ]
    for s in TINY:
        args += ["--set", s]
    r = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    metrics = json.loads((out / "evaluation" / "metrics.json").read_text())
    f1 = metrics["success_f1"]["toolbox"]
    assert set(f1) == {"learned", "novel", "all"}
    assert all(0.0 <= v <= 1.0 for v in f1.values())
    for stage in ("record", "extract", "synth", "train", "evaluate"):
        assert metrics["timing_s"][stage] > 0
    details = metrics["evaluation_details"]["toolbox"]["all"]
    assert details["frames"] == 3 * 6  # every evaluation frame was assessed
    html = (out / "report" / "index.html").read_text()
    assert f"{f1['all']:.3f}" in html  # the report carries the measured number
    assert (out / "report" / "trajectories_toolbox.png").stat().st_size > 1000
    assert (out / "models" / "estimator.json").is_file()
    # Re-running finds every stage up to date.
    r2 = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert r2.returncode == 0, r2.stderr[-3000:]
    assert r2.stdout.count("up to date") >= 4, r2.stdout
