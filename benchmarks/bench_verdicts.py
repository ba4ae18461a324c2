"""The success-judgment protocol: several training seeds on a validation set and test sets.

Records (once; skipped when already there) evaluation-only workspaces beside each other:

* ``val``: seed 101, ``same``, 3 episodes per instance: every choice is made here;
* ``test_same``: seed 202, ``same``, 5 episodes per instance;
* ``test_background``: seed 303, ``background`` (other cloth, clutter, light), 3;
* ``test_camera``: seed 404, ``camera`` (the camera turned 2-4 degrees), 3.

Then, for each training seed, copies the trained model folder of ``WS`` (``make demo``'s
``runs/demo``) and trains again what ``--retrain`` names on ``WS``'s data with that seed:
``verifier`` (the success verifier alone, on the same detector) or ``all`` (detector,
regressor and verifier: ``taskverify train`` with ``--seed``). Every set is evaluated with
every seed's model, judging success both ways (the verifier and the paper's success class);
the table gives per set, task, split and judgment the success F1 (mean and standard
deviation over the seeds; with ``--retrain verifier`` the seeds share one detector, whose
success class is then judged once, standard deviation 0), the ROC AUC, the calibration
error, and the fraction of near misses (hover, touch, insert-not-at-depth frames) judged
not success and of hold frames judged success.

Writes ``OUT/verdicts.json`` and ``OUT/verdicts.md``. Run:
``python benchmarks/bench_verdicts.py [runs/demo] [--out runs/verdicts] [--seeds 0,1,2]
[--sets val,test_same,...] [--retrain verifier|all]``: about an hour and a half on two
CPU cores with ``--retrain verifier`` (recording the sets about 25 minutes of it).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

SETS = {
    "val": (101, 3, "same"),
    "test_same": (202, 5, "same"),
    "test_background": (303, 3, "background"),
    "test_camera": (404, 3, "camera"),
}
TASKS = ("insertion", "plier_strip", "toolbox")
NEAR_MISS = ("hover (not)", "touch (not)", "insert (not)")


def taskverify(*args: str) -> None:
    exe = Path(sys.executable).with_name("taskverify")
    subprocess.run([str(exe), *args], check=True)


def record(folder: Path, seed: int, episodes: int, condition: str) -> None:
    """An evaluation-only workspace: no demonstrations, captures or empty scenes."""
    for task in TASKS:
        taskverify(
            "record", str(folder), "--task", task, "--seed", str(seed), "--episodes",
            str(episodes), "--condition", condition, "--set", "record.demos_per_instance=0",
            "--set", "record.success_captures=0", "--set", "record.background_episodes=0",
        )  # fmt: skip


def seed_model(ws: Path, out: Path, seed: int, retrain: str) -> Path:
    """A model folder for ``seed``: ``ws``'s, with the verifier (or everything) retrained."""
    from taskverify.config import Config
    from taskverify.dataset import Workspace
    from taskverify.models.verifier_training import train_success_verifier
    from taskverify.tasks import load_task

    folder = out / f"models_seed{seed}"
    if (folder / "estimator.json").is_file():
        return folder
    if retrain == "all":
        copy = out / f"workspace_seed{seed}"
        if not copy.exists():
            shutil.copytree(ws, copy, ignore=shutil.ignore_patterns("models", "evaluation"))
        taskverify("train", str(copy), "--seed", str(seed))
        shutil.copytree(copy / "models", folder)
        return folder
    tmp = out / f"models_seed{seed}.partial"
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(ws / "models", tmp)
    cfg = Config.profile("quick", seed=seed)
    specs = [load_task(t) for t in TASKS]
    shutil.rmtree(tmp / "verifier", ignore_errors=True)
    train_success_verifier(Workspace(ws), specs, cfg, tmp / "verifier", progress=False)
    man = json.loads((tmp / "estimator.json").read_text())
    man["success_source"] = "verifier"
    (tmp / "estimator.json").write_text(json.dumps(man, indent=1))
    tmp.rename(folder)
    return folder


def evaluate(set_dir: Path, models: list[Path], source: str) -> dict:
    from taskverify.dataset import Workspace
    from taskverify.evaluation.protocol import evaluate_workspace
    from taskverify.status import TaskStatusEstimator
    from taskverify.tasks import load_task

    ests = [TaskStatusEstimator.load(m, success_source=source) for m in models]
    doc = evaluate_workspace(
        Workspace(set_dir), [load_task(t) for t in TASKS], estimators=ests, models=models
    )
    return doc.get("over_models") or {}, doc


def stream(set_dir: Path, switch: float) -> dict:
    """Per task, frame-by-frame against the stream filter on the first model's predictions
    (``predictions.json`` of the last evaluation): F1, delay, misses, false calls."""
    from collections import defaultdict

    from taskverify.evaluation.metrics import stream_metrics
    from taskverify.status.stream import SuccessFilter

    preds = json.loads((set_dir / "evaluation" / "predictions.json").read_text())
    episodes = defaultdict(list)
    for p in preds:
        episodes[(p["task"], p["episode"])].append(p)
    out = {}
    for task in TASKS:
        eps = [
            (
                [r["success_probability"] for r in sorted(rows, key=lambda r: r["frame"])],
                [r["truth_success"] for r in sorted(rows, key=lambda r: r["frame"])],
            )
            for (t, _), rows in episodes.items()
            if t == task
        ]
        filt = SuccessFilter(switch=switch)
        out[task] = {
            "frames": stream_metrics(eps),
            "filter": stream_metrics(eps, claim=filt.run),
        }
    return out


def single(by_source: dict, task: str, split: str) -> dict:
    """:func:`summary`'s cells for one evaluation (``by_success_source`` of metrics.json)."""
    f1 = by_source.get("success_f1", {}).get(task, {}).get(split)
    j = by_source.get("judgment", {}).get(task, {}).get(split, {})
    segs = j.get("segments", {})
    near = [segs[s]["judged_success"] for s in NEAR_MISS if segs.get(s)]
    hold = segs.get("hold (success)")
    return {
        "f1": None if f1 is None else (f1, 0.0),
        "auc": None if j.get("success_auc") is None else (j["success_auc"], 0.0),
        "calibration_error": None
        if j.get("calibration_error") is None
        else (j["calibration_error"], 0.0),
        "near_miss_refused": None if not near else float(1 - np.mean(near)),
        "hold_judged_success": None if not hold else hold["judged_success"],
    }


def summary(over: dict, task: str, split: str) -> dict:
    def cell(key):
        v = over.get(key, {}).get(task, {}).get(split)
        return None if v is None else (v["mean"], v["std"])

    segs = over.get("segments", {}).get(task, {}).get(split, {})
    near = [segs[s]["mean"] for s in NEAR_MISS if segs.get(s)]
    hold = segs.get("hold (success)")
    return {
        "f1": cell("success_f1"),
        "auc": cell("success_auc"),
        "calibration_error": cell("calibration_error"),
        "near_miss_refused": None if not near else float(1 - np.mean(near)),
        "hold_judged_success": None if not hold else hold["mean"],
    }


def markdown(doc: dict) -> list[str]:
    """The lines of ``verdicts.md`` from ``verdicts.json``'s content (also used by
    ``benchmarks/results_page.py`` for docs/results.md)."""

    def fmt(v, pct=False):
        if v is None:
            return "–"
        if isinstance(v, (tuple, list)):
            return f"{v[0]:.3f} ± {v[1]:.3f}"
        return f"{v:.0%}" if pct else f"{v:.3f}"

    lines = [
        f"Seeds {doc['seeds']}, retrained: {doc['retrain']}.",
        "",
        "| set | task | split | judged by | F1 | ROC AUC | calibration error | near misses "
        "refused | holds judged success |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for key, r in doc["table"].items():
        name, task, split, source = key.split("/")
        lines.append(
            f"| {name} | {task} | {split} | {source} | {fmt(r['f1'])} | {fmt(r['auc'])} | "
            f"{fmt(r['calibration_error'])} | {fmt(r['near_miss_refused'], True)} | "
            f"{fmt(r['hold_judged_success'], True)} |"
        )
    lines += [
        "",
        f"Streams (first seed; filter switch probability {doc['switch']}): frame F1, delay "
        "from the first done frame to the first claim (frames), episodes never claimed, "
        "false claims per episode.",
        "",
        "| set | judged by | task | per frame: F1 / delay / missed / false | filtered |",
        "|---|---|---|---|---|",
    ]
    for key, per_task in doc["stream"].items():
        name, source = key.split("/")
        for task, m in per_task.items():
            cells = [
                f"{fmt(v['f1'])} / {fmt(v['delay_frames'])} / {fmt(v['missed_fraction'], True)}"
                f" / {fmt(v['false_calls_per_episode'])}"
                for v in (m["frames"], m["filter"])
            ]
            lines.append(f"| {name} | {source} | {task} | {cells[0]} | {cells[1]} |")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "ws",
        type=Path,
        nargs="?",
        default=Path("runs/demo"),
        help="a trained workspace (default: make demo's runs/demo)",
    )
    ap.add_argument("--out", type=Path, default=Path("runs/verdicts"))
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--sets", default=",".join(SETS))
    ap.add_argument("--retrain", choices=("verifier", "all"), default="verifier")
    ap.add_argument(
        "--switch", type=float, default=0.1, help="the stream filter's switch probability"
    )
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    seeds = [int(s) for s in args.seeds.split(",")]
    sets = args.sets.split(",")
    for name in sets:
        seed, episodes, condition = SETS[name]
        if not (args.out / name / "recordings").is_dir():
            record(args.out / name, seed, episodes, condition)
    models = [seed_model(args.ws, args.out, s, args.retrain) for s in seeds]
    table, streams = {}, {}
    for name in sets:
        sources = ("verifier", "detector") if args.retrain == "all" else ("verifier",)
        for source in sources:
            over, doc = evaluate(args.out / name, models, source)
            streams[f"{name}/{source}"] = stream(args.out / name, args.switch)
            for task in TASKS:
                for split in ("learned", "novel", "all"):
                    table[f"{name}/{task}/{split}/{source}"] = summary(over, task, split)
        if args.retrain == "verifier":
            # every seed shares the detector: its success class, judged once, beside
            det = doc.get("by_success_source", {}).get("detector", {})
            for task in TASKS:
                for split in ("learned", "novel", "all"):
                    table[f"{name}/{task}/{split}/detector"] = single(det, task, split)
    doc = {
        "seeds": seeds,
        "retrain": args.retrain,
        "switch": args.switch,
        "table": table,
        "stream": streams,
    }
    (args.out / "verdicts.json").write_text(json.dumps(doc, indent=1))
    lines = markdown(doc)
    (args.out / "verdicts.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
