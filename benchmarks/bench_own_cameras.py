"""Not a timing: the own-camera path against the simulator's native workspace (issue #32).

Builds two workspaces of the same recordings, every step through the real CLI:

* ``NATIVE``: ``taskverify record`` (the profile's sizes, seed 0, condition ``same``), then
  ``extract``, ``synth``, ``train --seed S`` per training seed and ``evaluate``;
* ``MINE``: the same recordings as a user would have them, nothing of the simulator's
  truth carried over: ``record --calibration`` renders checkerboard views and
  ``calibrate`` writes ``cameras.json`` from those images alone; every demonstration,
  success capture and evaluation episode of ``NATIVE`` is exported as plain files (the
  first camera a folder of its frames' image files, the others a video) and brought in
  with ``import``; ``annotate`` marks the parts in frame 0 of each demonstration and the
  assembly in the first frame of each success capture (boxes around the truth's visible
  boxes, padded, refined by GrabCut); ``label`` marks the evaluation frames that are
  done. The empty-scene captures, which ``import`` does not take, are given to ``synth``
  as ``--backgrounds`` image files (``--no-backgrounds``: not at all). Then the same
  ``extract``, ``synth``, ``train`` and ``evaluate`` as ``NATIVE``.

Compares the calibration with the simulator's cameras (centre distance, rotation angle,
RMS reprojection error), times ``import`` (frame sets per second, a folder and a video per
set), scores ``MINE``'s extraction against ``NATIVE``'s truth (its ``trajectories.json``
paired with the native episodes of the same names and the true cameras, as
``extraction/<task>/accuracy.json`` is made) and compares the evaluations (Tables I-III
over the training seeds, mean and standard deviation). ``MINE``'s evaluation episodes
carry only the labelled success flags, so its pose errors and per-segment numbers are
also given with ``MINE``'s models run on ``MINE``'s frames but scored against the native
truth (the library's evaluator, not the CLI): ``mine_scored_with_native_truth``.

Writes ``--json`` (default ``OUT/own_cameras.json``) and ``--md`` (default
``OUT/own_cameras.md``), and prints the table; ``--render JSON`` only writes ``--md`` again
from an earlier result file (the manual's page: ``--render docs/data/own_cameras.json --md
docs/own-cameras-results.md``). Resumable: a re-run skips what is done. Run:
``python benchmarks/bench_own_cameras.py [--out runs/own_cameras] [--task insertion]
[--seeds 0,1,2] [--json FILE] [--set SECTION.FIELD=VALUE ...]``: about an hour on two CPU
cores at the quick profile (training six models is most of it).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import platform
import shutil
import subprocess
import sys
import time
from datetime import date
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
PAD_PX = 4  # around the truth's visible box, as a user draws it (tests/test_own_cameras.py)
SPLITS = ("learned", "novel", "all")
# accuracy.json's errors compared (lower is better) and the acceptance's ratio
ACCURACY_KEYS = (
    "position_px",
    "orientation_rad",
    "relative_position_mm",
    "lost_fraction",
    "target_position_px",
    "position_px_p90",
    "orientation_rad_p90",
    "relative_position_mm_p90",
    "relative_missing_fraction",
    "labelled_centre_offset_px",
    "tracking_position_px",
    "tracking_orientation_rad",
    "tracking_relative_position_mm",
    "success_box_iou",
    "success_lost_fraction",
    "camera_frames",
)
HEADLINE = ("position_px", "orientation_rad", "relative_position_mm", "lost_fraction")


class Runner:
    """The CLI, with every command and its wall time logged under ``OUT/logs``."""

    def __init__(self, out: Path):
        self.logs = out / "logs"
        self.logs.mkdir(parents=True, exist_ok=True)
        self.commands: list[dict] = []
        self.exe = str(Path(sys.executable).with_name("taskverify"))

    def _record(self, argv: list[str], seconds: float, how: str) -> None:
        self.commands.append({"argv": ["taskverify", *argv], "seconds": seconds, "how": how})
        with open(self.logs / "commands.txt", "a") as f:
            f.write(f"{seconds:9.2f} s  taskverify {' '.join(argv)}\n")

    def sub(self, name: str, *argv: str) -> float:
        """A separate process (the heavy stages); its output in ``logs/NAME.log``."""
        log = self.logs / f"{name}.log"
        t0 = time.perf_counter()
        with open(log, "w") as f:
            rc = subprocess.run([self.exe, *argv], stdout=f, stderr=subprocess.STDOUT).returncode
        dt = time.perf_counter() - t0
        self._record(list(argv), dt, "subprocess")
        if rc != 0:
            tail = log.read_text()[-4000:]
            raise SystemExit(f"taskverify {' '.join(argv)} failed (exit {rc}):\n{tail}")
        return dt

    def inproc(self, *argv: str) -> float:
        """In this process (``taskverify.cli.main.main``): the many light calls, timed
        without the interpreter's start-up."""
        from taskverify.cli.main import main

        buf = io.StringIO()
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(buf):
            rc = main(list(argv))
        dt = time.perf_counter() - t0
        self._record(list(argv), dt, "in-process")
        with open(self.logs / "inproc.log", "a") as f:
            f.write(buf.getvalue())
        if rc != 0:
            raise SystemExit(f"taskverify {' '.join(argv)} failed (exit {rc}): {buf.getvalue()}")
        return dt


def sets_args(sets: list[str]) -> list[str]:
    return [a for s in sets for a in ("--set", s)]


# ------------------------------------------------------------------ calibration
def calibration_errors(truth_json: Path, mine: Path, task: str) -> dict:
    """Per camera: the calibrated camera against the simulator's (``truth.json``)."""
    truth = json.loads(truth_json.read_text())["cameras"]
    cams = json.loads((mine / "recordings" / task / "cameras.json").read_text())["cameras"]
    fit = json.loads((mine / "recordings" / task / "calibration.json").read_text())["cameras"]
    out = {}
    for name, t in sorted(truth.items()):
        c = cams[name]
        rt, tt = np.array(t["R"]), np.array(t["t"])
        rc, tc = np.array(c["R"]), np.array(c["t"])
        centre_t, centre_c = -rt.T @ tt, -rc.T @ tc
        cos = (np.trace(rc @ rt.T) - 1) / 2
        kt, kc = np.array(t["K"]), np.array(c["K"])
        out[name] = {
            "centre_error_mm": 1000 * float(np.linalg.norm(centre_c - centre_t)),
            "rotation_error_deg": float(np.degrees(np.arccos(np.clip(cos, -1, 1)))),
            "focal_error_percent": float(
                100 * np.mean([kc[0, 0] / kt[0, 0] - 1, kc[1, 1] / kt[1, 1] - 1])
            ),
            "principal_point_error_px": float(np.linalg.norm(kc[:2, 2] - kt[:2, 2])),
            "distortion": c.get("distortion"),
            "rms_px": fit[name]["rms_px"],
            "world_rms_px": fit[name]["world_rms_px"],
            "views_kept": fit[name]["views"],
            "board_found": fit[name]["found"],
            "images": fit[name]["images"],
        }
    return out


# ------------------------------------------------------------------ export and import
def export_episode(ep, dest: Path, folder_cams: set[str], codec: str) -> dict[str, Path]:
    """The user's files of one episode: a folder of the frames' image files for each
    camera in ``folder_cams`` (the recorded files copied), a video for the others."""
    import cv2

    sources = {}
    for cam in ep.cameras:
        if cam in folder_cams:
            folder = dest / cam
            if not folder.is_dir():
                tmp = dest / f"{cam}.partial"
                shutil.rmtree(tmp, ignore_errors=True)
                tmp.mkdir(parents=True)
                for i in range(len(ep)):
                    src = ep.root / ep.frames[i]["images"][cam]
                    shutil.copy(src, tmp / f"{i:06d}{src.suffix}")
                tmp.rename(folder)
            sources[cam] = folder
            continue
        ext, fourcc = (".avi", "MJPG") if codec == "mjpg" else (".mp4", "mp4v")
        video = dest / f"{cam}{ext}"
        if not video.is_file():
            dest.mkdir(parents=True, exist_ok=True)
            tmp = dest / f"{cam}.partial{ext}"
            h, w = ep.image(0, cam).shape[:2]
            writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*fourcc), 10, (w, h))
            for i in range(len(ep)):
                writer.write(np.ascontiguousarray(ep.image(i, cam)[..., ::-1]))
            writer.release()
            tmp.rename(video)
        sources[cam] = video
    return sources


def decode_rate(videos: list[Path]) -> dict:
    """Frames per second of reading the videos alone (``FrameSource``, as ``import`` does)."""
    from taskverify.dataset.frames import FrameSource

    n, t0 = 0, time.perf_counter()
    for v in videos:
        for _ in FrameSource(v):
            n += 1
    dt = time.perf_counter() - t0
    return {"videos": len(videos), "frames": n, "seconds": dt, "frames_per_s": n / dt}


def import_repeats(mine: Path, files: Path, task: str, repeats: int = 3) -> dict:
    """``import`` of every exported episode again, ``repeats`` times, each into a fresh
    scratch workspace with ``mine``'s cameras.json (in this process): frame sets per
    second of each repeat (the best is the least disturbed by other work)."""
    from taskverify.cli.main import main as cli
    from taskverify.dataset import Episode

    rates = []
    for r in range(repeats):
        ws = files.parent / "import-timing" / f"ws{r}"
        shutil.rmtree(ws, ignore_errors=True)
        (ws / "recordings" / task).mkdir(parents=True)
        shutil.copy(mine / "recordings" / task / "cameras.json", ws / "recordings" / task)
        n, secs = 0, 0.0
        for kind in ("demo", "success", "eval"):
            for ep_files in sorted((files / kind).iterdir()):
                ep = Episode.load(mine / "recordings" / task / kind / ep_files.name)
                argv = ["import", str(ws), "--task", task, "--kind", kind, "--instance",
                        ep.instance, "--name", ep_files.name]  # fmt: skip
                for cam in ep.cameras:
                    src = ep_files / cam
                    if not src.is_dir():
                        src = next(ep_files.glob(f"{cam}.*"))
                    argv += ["--camera", f"{cam}={src}"]
                t0 = time.perf_counter()
                with contextlib.redirect_stdout(io.StringIO()):
                    rc = cli(argv)
                secs += time.perf_counter() - t0
                if rc != 0:
                    raise SystemExit(f"taskverify {' '.join(argv)} failed (exit {rc})")
                n += len(ep)
        rates.append(n / secs)
        shutil.rmtree(ws)
    return {"frame_sets": n, "frame_sets_per_s": rates, "best": max(rates)}


def _padded(box, w: int, h: int) -> str:
    x0, y0, x1, y1 = box
    x0, y0 = max(0.0, x0 - PAD_PX), max(0.0, y0 - PAD_PX)
    x1, y1 = min(w - 1.0, x1 + PAD_PX), min(h - 1.0, y1 + PAD_PX)
    return f"{x0:g},{y0:g},{x1:g},{y1:g}"


def _iou(a: np.ndarray, b: np.ndarray) -> float | None:
    union = (a | b).sum()
    return float((a & b).sum() / union) if union else None


def ranges(flags: list[bool]) -> str:
    """``[F, T, T, F, T]`` -> ``"1-2,4"``; ``"none"`` without a done frame."""
    out, i = [], 0
    while i < len(flags):
        if flags[i]:
            j = i
            while j + 1 < len(flags) and flags[j + 1]:
                j += 1
            out.append(f"{i}-{j}" if j > i else str(i))
            i = j + 1
        else:
            i += 1
    return ",".join(out) or "none"


def build_mine(run: Runner, native: Path, mine: Path, files: Path, task: str, codec: str) -> dict:
    """Export, import, annotate and label every episode of ``native``; the import times
    and the annotations' masks against the native ones."""
    from taskverify.dataset import Episode, find_episodes

    imp = {"episodes": 0, "frame_sets": 0, "camera_frames": 0, "seconds": 0.0, "by_kind": {}}
    annot = {"demo": {"object": [], "target": []}, "success": {"assembly": []}, "missing": []}
    labels = {}
    videos = []
    for kind in ("demo", "success", "eval"):
        k = {"episodes": 0, "frame_sets": 0, "seconds": 0.0}
        for ep in find_episodes(native / "recordings" / task / kind):
            folder_cams = {sorted(ep.cameras)[0]}
            src = export_episode(ep, files / kind / ep.root.name, folder_cams, codec)
            videos += [p for c, p in src.items() if c not in folder_cams]
            mine_ep = mine / "recordings" / task / kind / ep.root.name
            argv = ["import", str(mine), "--task", task, "--kind", kind]
            argv += ["--instance", ep.instance, "--name", ep.root.name]
            for cam in ep.cameras:
                argv += ["--camera", f"{cam}={src[cam]}"]
            if not (mine_ep / "episode.json").is_file():
                dt = run.inproc(*argv)
                k["episodes"] += 1
                k["frame_sets"] += len(ep)
                k["seconds"] += dt
                imp["camera_frames"] += len(ep) * len(ep.cameras)
            if kind == "eval":
                flags = [bool(ep.truth(i)["success"]) for i in range(len(ep))]
                labels[ep.root.name] = ranges(flags)
                run.inproc("label", str(mine_ep), "--success", labels[ep.root.name])
                continue
            truth = ep.truth(0)["views"]
            mine_loaded = Episode.load(mine_ep)
            for cam in ep.cameras:
                h, w = ep.image(0, cam).shape[:2]
                argv = ["annotate", str(mine_ep), "--camera", cam]
                roles = ("object", "target") if kind == "demo" else ("success",)
                boxes = {r: truth[cam].get(r, {}).get("box") for r in roles}
                if any(b is None for b in boxes.values()):
                    annot["missing"].append(f"{kind}/{ep.root.name}/{cam}: {boxes}")
                    continue
                if kind == "demo":
                    argv += [f"--object={_padded(boxes['object'], w, h)}"]
                    argv += [f"--target={_padded(boxes['target'], w, h)}"]
                else:
                    argv += [f"--object={_padded(boxes['success'], w, h)}"]
                if not _annotated(mine_ep, cam):
                    run.inproc(*argv)
                    mine_loaded = Episode.load(mine_ep)
                m, n = mine_loaded.mask(0, cam), ep.mask(0, cam)
                if kind == "demo":
                    annot["demo"]["object"].append(_iou(m == 1, n == 1))
                    annot["demo"]["target"].append(_iou(m == 2, n == 2))
                else:
                    annot["success"]["assembly"].append(_iou(m > 0, (n == 1) | (n == 2)))
        imp["by_kind"][kind] = {
            **k,
            "frame_sets_per_s": k["frame_sets"] / k["seconds"] if k["seconds"] else None,
        }
        for key in ("episodes", "frame_sets", "seconds"):
            imp[key] += k[key]
    if imp["seconds"]:
        imp["frame_sets_per_s"] = imp["frame_sets"] / imp["seconds"]
        imp["camera_frames_per_s"] = imp["camera_frames"] / imp["seconds"]
    imp["video_decode"] = decode_rate(videos)
    imp["codec"] = codec
    ious = {
        f"{kind}/{role}": {
            "median": float(np.median([v for v in vals if v is not None])),
            "min": float(np.min([v for v in vals if v is not None])),
            "n": len(vals),
        }
        for kind in ("demo", "success")
        for role, vals in annot[kind].items()
        if vals
    }
    return {"import": imp, "annotation_mask_iou": ious, "annotation_missing": annot["missing"],
            "labels": labels}  # fmt: skip


def _annotated(ep_dir: Path, cam: str) -> bool:
    doc = json.loads((ep_dir / "episode.json").read_text())
    return bool((doc["frames"][0].get("masks") or {}).get(cam))


def export_backgrounds(native: Path, task: str, dest: Path) -> Path | None:
    """The native empty-scene captures' frames as an image folder (for ``synth
    --backgrounds``: ``import`` takes demo, success and eval episodes only)."""
    from taskverify.dataset import find_episodes

    eps = find_episodes(native / "recordings" / task / "background")
    if not eps:
        return None
    if not dest.is_dir():
        tmp = dest.with_name(dest.name + ".partial")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        for ep in eps:
            for i in range(len(ep)):
                for cam in ep.cameras:
                    src = ep.root / ep.frames[i]["images"][cam]
                    shutil.copy(src, tmp / f"{ep.root.name}-{cam}-{i:03d}{src.suffix}")
        tmp.rename(dest)
    return dest


# ------------------------------------------------------------------ extraction
def accuracy_against_native(ws: Path, native: Path, task: str) -> dict:
    """``task_accuracy`` of ``ws``'s ``trajectories.json``, each entry paired with the
    native episode of its name (the truth) and the true cameras, as
    ``stages.extract.extract_task`` makes ``accuracy.json``."""
    from taskverify.dataset import Episode, read_cameras
    from taskverify.extraction.accuracy import task_accuracy
    from taskverify.tasks import load_task

    traj = json.loads((ws / "extraction" / task / "trajectories.json").read_text())
    rec = native / "recordings" / task

    def paired(entries, kind):
        return [(Episode.load(rec / kind / Path(e["episode"]).name), e) for e in entries]

    cameras = read_cameras(rec / "cameras.json")
    acc = task_accuracy(
        paired(traj["demos"], "demo"), paired(traj["success"], "success"), cameras,
        load_task(task), 0.0,
    )  # fmt: skip
    acc.pop("frames_per_s")
    return acc


def extract_seed_copies(run: Runner, ws: Path, label: str, task: str, seeds: list[int],
                        sets: list[str], out: Path) -> dict[int, Path]:  # fmt: skip
    """The extraction again with ``extract.seed`` S (its particle noise and subsampling),
    each in a copy of ``ws``'s demonstrations and success captures
    (``OUT/extract-seeds/LABEL-seedS``): how much the accuracy moves with the seed alone."""
    folders = {0: ws}
    for s in seeds:
        if s == 0:
            continue
        copy = out / "extract-seeds" / f"{label}-seed{s}"
        if not (copy / "workspace.json").is_file():
            tmp = copy.with_name(copy.name + ".partial")
            shutil.rmtree(tmp, ignore_errors=True)
            tmp.mkdir(parents=True)
            shutil.copy(ws / "workspace.json", tmp)
            if (ws / "tasks").is_dir():
                shutil.copytree(ws / "tasks", tmp / "tasks")
            rec = ws / "recordings" / task
            for kind in ("demo", "success"):
                shutil.copytree(rec / kind, tmp / "recordings" / task / kind)
            for f in rec.glob("*.json"):
                shutil.copy(f, tmp / "recordings" / task)
            tmp.rename(copy)
        run.sub(f"extract-{label}-seed{s}", "extract", str(copy), "--task", task, "--workers",
                "1", *sets_args(sets), "--set", f"extract.seed={s}")  # fmt: skip
        folders[s] = copy
    return folders


def mean_std(rows: list[dict], keys) -> dict:
    out = {}
    for k in keys:
        v = [r[k] for r in rows if r.get(k) is not None]
        out[k] = {"mean": float(np.mean(v)), "std": float(np.std(v)), "values": v} if v else None
    return out


# ------------------------------------------------------------------ training, evaluation
def train_seeds(run: Runner, ws: Path, label: str, seeds: list[int], sets: list[str]) -> dict:
    """``train --seed S`` per seed, each model folder moved to ``ws/models-seedS``."""
    times = {}
    for s in seeds:
        folder = ws / f"models-seed{s}"
        if (folder / "estimator.json").is_file():
            continue
        times[s] = run.sub(f"train-{label}-seed{s}", "train", str(ws), "--seed", str(s),
                           *sets_args(sets))  # fmt: skip
        (ws / "models").rename(folder)
    return times


def evaluate_seeds(
    run: Runner, ws: Path, label: str, seeds: list[int], models_in: Path | None = None
) -> tuple[dict, dict]:
    """``evaluate --model`` per seed (its metrics.json kept as ``metrics-seedS.json``),
    then once with every seed's model (``over_models``: mean and spread). The models are
    ``models_in/models-seedS`` (default ``ws``'s own)."""
    per, times = {}, {}
    models_in = models_in or ws
    ev = ws / "evaluation"
    for s in seeds:
        keep = ev / f"metrics-seed{s}.json"
        if not keep.is_file():
            (ev / "metrics.json").unlink(missing_ok=True)
            times[s] = run.sub(f"evaluate-{label}-seed{s}", "evaluate", str(ws), "--model",
                               str(models_in / f"models-seed{s}"))  # fmt: skip
            shutil.copy(ev / "metrics.json", keep)
        per[s] = json.loads(keep.read_text())
    models = [a for s in seeds for a in ("--model", str(models_in / f"models-seed{s}"))]
    last = ev / "metrics.json"
    over = json.loads(last.read_text()).get("over_models", {}) if last.is_file() else {}
    if over.get("models") != [str(models_in / f"models-seed{s}") for s in seeds]:
        last.unlink(missing_ok=True)
        times["all"] = run.sub(f"evaluate-{label}-all", "evaluate", str(ws), *models)
        over = json.loads(last.read_text()).get("over_models", {})
    return {"per_seed": per, "over_models": over}, times


def test_set(run: Runner, out: Path, native: Path, mine: Path, task: str, codec: str,
             seeds: list[int], seed: int, episodes: int) -> dict:  # fmt: skip
    """Both workspaces' models on a separate, larger evaluation recording that no choice
    looked at: ``record`` (seed ``seed``, ``episodes`` per instance, condition ``same``,
    evaluation episodes only) into ``OUT/native_test``; the same episodes exported and
    brought into ``OUT/mine_test`` (``MINE``'s calibrated cameras) with ``import`` and
    ``label``. ``NATIVE``'s models are evaluated on the first, ``MINE``'s on the second,
    and both are also scored against the native truth (per segment)."""
    nt, mt = out / "native_test", out / "mine_test"
    run.sub("record-native-test", "record", str(nt), "--task", task, "--seed", str(seed),
            "--episodes", str(episodes), "--condition", "same",
            "--set", "record.demos_per_instance=0", "--set", "record.success_captures=0",
            "--set", "record.background_episodes=0")  # fmt: skip
    rec = mt / "recordings" / task
    if not (rec / "cameras.json").is_file():
        rec.mkdir(parents=True, exist_ok=True)
        shutil.copy(mine / "workspace.json", mt / "workspace.json")
        if (mine / "tasks").is_dir():
            shutil.copytree(mine / "tasks", mt / "tasks", dirs_exist_ok=True)
        for name in ("cameras.json", "calibration.json"):
            if (mine / "recordings" / task / name).is_file():
                shutil.copy(mine / "recordings" / task / name, rec / name)
    built = build_mine(run, nt, mt, out / "files_test", task, codec)
    evals = {
        "native": evaluate_seeds(run, nt, "native-test", seeds, native)[0],
        "mine": evaluate_seeds(run, mt, "mine-test", seeds, mine)[0],
    }
    ev = {k: over_seeds([tables(evals[k]["per_seed"][s], task) for s in seeds]) for k in evals}
    scored = score_with_native_truth(mt, nt, task, [mine / f"models-seed{s}" for s in seeds])
    scored_native = score_with_native_truth(
        nt, nt, task, [native / f"models-seed{s}" for s in seeds]
    )
    frames = ev["native"]["all"].get("frames")
    return {
        "seed": seed,
        "episodes_per_instance": episodes,
        "frames": frames["values"][0] if frames else None,
        "evaluation": {**ev, "difference": difference(ev)},
        "over_models": {k: evals[k]["over_models"] for k in evals},
        "mine_scored_with_native_truth": scored,
        "native_scored_same_way": scored_native,
        "eval_labels": built["labels"],
    }


def difference(ev: dict) -> dict:
    """Per split and number: ``MINE``'s mean over the seeds less ``NATIVE``'s."""
    return {
        split: {
            k: (
                None
                if ev["native"][split].get(k) is None or ev["mine"][split].get(k) is None
                else ev["mine"][split][k]["mean"] - ev["native"][split][k]["mean"]
            )
            for k in ev["native"][split]
        }
        for split in SPLITS
    }


def tables(metrics: dict, task: str) -> dict:
    """The numbers of Tables I-III of one metrics.json, per split, flat."""
    out = {}
    by = metrics.get("by_success_source", {})
    for split in SPLITS:
        row = {"success_f1": metrics["success_f1"].get(task, {}).get(split)}
        for src, doc in by.items():
            row[f"success_f1_{src}"] = doc["success_f1"].get(task, {}).get(split)
            j = doc.get("judgment", {}).get(task, {}).get(split, {})
            row[f"success_auc_{src}"] = j.get("success_auc")
            row[f"calibration_error_{src}"] = j.get("calibration_error")
        pos = metrics["position_error_px"].get(task, {}).get(split) or {}
        row["position_px_detector"] = pos.get("detector")
        row["position_px_regression"] = pos.get("regression")
        row["orientation_rad"] = metrics["orientation_error_rad"].get(task, {}).get(split)
        d = metrics.get("evaluation_details", {}).get(task, {}).get(split, {})
        row["localised_fraction"] = d.get("localised_fraction")
        row["frames"] = d.get("frames")
        out[split] = row
    return out


def over_seeds(rows: list[dict]) -> dict:
    """Per split and number: mean, std (population) and the values over the seeds."""
    out = {}
    for split in SPLITS:
        out[split] = {}
        for key in rows[0][split]:
            v = [r[split][key] for r in rows if r[split].get(key) is not None]
            out[split][key] = (
                {"mean": float(np.mean(v)), "std": float(np.std(v)), "values": v} if v else None
            )
    return out


def score_with_native_truth(ws: Path, native: Path, task: str, models: list[Path]) -> dict:
    """``ws``'s models on ``ws``'s evaluation frames, scored against the native episodes'
    truth and segments (what ``evaluation.protocol`` does, with the truth taken from the
    native episode of the same name): per model and success source, Tables I-III."""
    from taskverify.dataset import Episode, Workspace, find_episodes
    from taskverify.evaluation.evaluator import StatusEvaluator
    from taskverify.evaluation.protocol import _segments
    from taskverify.status import TaskStatusEstimator

    spec = Workspace(ws).task_spec(task)
    eps = find_episodes(ws / "recordings" / task / "eval")
    nat = {ep.root.name: Episode.load(native / "recordings" / task / "eval" / ep.root.name)
           for ep in eps}  # fmt: skip
    out = {}
    for src in ("detector", "verifier"):
        rows, segs = [], []
        for m in models:
            est = TaskStatusEstimator.load(m, success_source=src)
            ev = StatusEvaluator({task: spec})
            est.reset()
            sizes = {c: cam.size for c, cam in est.cameras.get(task, {}).items()}
            for ep in eps:
                n = nat[ep.root.name]
                seg = _segments(n)
                for i in range(len(ep)):
                    status = est.assess(ep.images(i, sizes), task=task)
                    ev.process(task, ep.split, n.truth(i), status, seg[i] if seg else None)
            res = ev.evaluate()
            doc = {
                "success_f1": res["success_f1"],
                "position_error_px": res["position_error_px"],
                "orientation_error_rad": res["orientation_error_rad"],
                "evaluation_details": res["details"],
            }
            t = tables(doc, task)
            for split in SPLITS:
                d = res["details"].get(task, {}).get(split, {})
                t[split]["success_auc"] = d.get("success_auc")
                t[split]["calibration_error"] = d.get("calibration_error")
            rows.append(t)
            segs.append(res["details"].get(task, {}).get("all", {}).get("segments", {}))
        out[src] = over_seeds(rows)
        names = sorted({s for d in segs for s in d})
        out[src]["segments_all"] = {
            s: {
                "mean": float(np.mean([d[s]["judged_success"] for d in segs if s in d])),
                "std": float(np.std([d[s]["judged_success"] for d in segs if s in d])),
                "frames": segs[0].get(s, {}).get("frames"),
            }
            for s in names
        }
    return out


# ------------------------------------------------------------------ the table
def _f(v, digits=3) -> str:
    if v is None:
        return "–"
    if isinstance(v, dict):
        return f"{v['mean']:.{digits}f} ± {v['std']:.{digits}f}"
    return f"{v:.{digits}f}"


def page(lines: list[str]) -> str:
    """The table as a page of the manual: a title, where it comes from, the table."""
    head = [
        "# Your own cameras against the simulator's own workspace",
        "",
        "Written by `python benchmarks/bench_own_cameras.py` (what it runs: its module "
        "docstring); the numbers are in [data/own_cameras.json](data/own_cameras.json). "
        "How to bring your cameras in: [own-cameras.md](own-cameras.md).",
        "",
    ]
    return "\n".join(head + lines) + "\n"


def markdown(doc: dict) -> list[str]:
    task = doc["task"]
    lines = [
        f"Own cameras vs native, task {task}, {doc['profile']} profile, training seeds "
        f"{doc['seeds']}{' (overrides: ' + ', '.join(doc['sets']) + ')' if doc['sets'] else ''}; "
        f"success_f1 is judged by the models' own success source ({doc['success_source']}).",
        "",
        "| calibration | centre error (mm) | rotation error (deg) | focal error (%) | "
        "RMS (px) | world view RMS (px) | views kept |",
        "|---|---|---|---|---|---|---|",
    ]
    for cam, c in doc["calibration"].items():
        lines.append(
            f"| {cam} | {c['centre_error_mm']:.2f} | {c['rotation_error_deg']:.3f} | "
            f"{c['focal_error_percent']:+.2f} | {c['rms_px']:.3f} | {c['world_rms_px']:.3f} | "
            f"{c['views_kept']} of {c['images']} |"
        )
    imp = doc["import"]
    lines += [
        "",
        f"Import: {imp['episodes']} episodes, {imp['frame_sets']} frame sets in "
        f"{imp['seconds']:.1f} s: {_f(imp.get('frame_sets_per_s'), 1)} frame sets/s "
        f"({_f(imp.get('camera_frames_per_s'), 1)} camera-frames/s; a folder of images and "
        f"a {imp['codec']} video per set); the videos read alone "
        f"{imp['video_decode']['frames_per_s']:.0f} frames/s."
        + (
            f" Again at the end, {len(imp['repeated']['frame_sets_per_s'])} times: "
            + ", ".join(f"{v:.1f}" for v in imp["repeated"]["frame_sets_per_s"])
            + " frame sets/s; the videos alone "
            + ", ".join(f"{d['frames_per_s']:.0f}" for d in imp["repeated"]["video_decode"])
            + " frames/s."
            if imp.get("repeated")
            else ""
        ),
        "",
        "| extraction (extraction seed 0) | native | mine | mine / native |",
        "|---|---|---|---|",
    ]
    ex = doc["extraction"]
    for key in ACCURACY_KEYS:
        r = ex["ratio"].get(key)
        lines.append(
            f"| {key} | {_f(ex['native'].get(key))} | {_f(ex['mine'].get(key))} | "
            f"{'–' if r is None else f'{r:.3f}'} |"
        )
    xs = ex.get("extract_seeds", [0])
    if len(xs) > 1:
        lines += [
            "",
            f"| extraction, mean ± std over extraction seeds {xs} | native | mine | "
            "ratio of means |",
            "|---|---|---|---|",
        ]
        for key in ACCURACY_KEYS:
            r = ex["ratio_of_means"].get(key)
            lines.append(
                f"| {key} | {_f(ex['over_extract_seeds']['native'].get(key))} | "
                f"{_f(ex['over_extract_seeds']['mine'].get(key))} | "
                f"{'–' if r is None else f'{r:.3f}'} |"
            )
    lines += evaluation_tables(doc, "evaluation")
    test = doc.get("test_set")
    if test:
        lines += [
            "",
            f"**Separate test recording** (seed {test['seed']}, {test['episodes_per_instance']} "
            f"evaluation episodes per instance, {test['frames']} frames; NATIVE's models on "
            "its native episodes, MINE's on the same episodes brought in with import and "
            "label):",
        ]
        lines += evaluation_tables(test, "test set")
    acc = doc["acceptance"]
    lines += [
        "",
        "Acceptance: extraction within 10 % (seed 0) "
        + ", ".join(
            f"{k} {'yes' if v else 'no'}" for k, v in acc["extraction_within_10pct"].items()
        )
        + "; (means over the extraction seeds) "
        + ", ".join(
            f"{k} {'yes' if v else 'no'}"
            for k, v in acc.get("extraction_means_within_10pct", {}).items()
        )
        + f"; success F1 (all) within 0.05: {'yes' if acc['f1_within_0.05'] else 'no'} "
        f"({acc['f1_difference']:+.3f})"
        + "".join(
            f"; on the test recording, judged by the {src}: "
            f"{'yes' if acc['test_f1_within_0.05'][src] else 'no'} ({_f(d)})"
            for src, d in acc.get("test_f1_difference", {}).items()
        )
        + ".",
    ]
    return lines


def evaluation_tables(doc: dict, name: str) -> list[str]:
    """The evaluation table of ``doc`` (the main run's or the test set's) and, where it has
    them, the scores against the native truth and the per-segment table."""
    lines = [
        "",
        f"| {name} (mean ± std over seeds) | split | native | mine | mine - native |",
        "|---|---|---|---|---|",
    ]
    ev = doc["evaluation"]
    for key in ev["native"]["all"]:
        if key == "frames":
            continue
        for split in SPLITS:
            n, m = ev["native"][split].get(key), ev["mine"][split].get(key)
            d = ev["difference"][split].get(key)
            lines.append(f"| {key} | {split} | {_f(n)} | {_f(m)} | {_f(d)} |")
    st = doc.get("mine_scored_with_native_truth")
    if st:
        lines += [
            "",
            "MINE's models on MINE's frames scored against the native truth (library), "
            "beside NATIVE's the same way:",
            "",
            "| judged by | number | split | native | mine |",
            "|---|---|---|---|---|",
        ]
        for src in ("detector", "verifier"):
            for key in ("success_f1", "position_px_regression", "orientation_rad"):
                for split in SPLITS:
                    n = doc["native_scored_same_way"][src][split].get(key)
                    m = st[src][split].get(key)
                    lines.append(f"| {src} | {key} | {split} | {_f(n)} | {_f(m)} |")
        lines += [
            "",
            "Per segment, fraction judged success (all splits; MINE's against the native "
            "segments):",
            "",
            "| judged by | segment | frames | native | mine |",
            "|---|---|---|---|---|",
        ]
        for src in ("detector", "verifier"):
            nat = doc["native_scored_same_way"][src]["segments_all"]
            for seg, m in st[src]["segments_all"].items():
                lines.append(f"| {src} | {seg} | {m['frames']} | {_f(nat.get(seg))} | {_f(m)} |")
    return lines


# ------------------------------------------------------------------ main
def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n")[0],
        epilog="See the module docstring (benchmarks/bench_own_cameras.py) for what is run.",
    )
    ap.add_argument(
        "--out",
        type=Path,
        default=Path("runs/own_cameras"),
        help="work folder, made if new (default runs/own_cameras)",
    )
    ap.add_argument("--task", default="insertion", help="a built-in task (default insertion)")
    ap.add_argument("--seeds", default="0,1,2", help="training seeds (default 0,1,2)")
    ap.add_argument("--json", type=Path, help="result file (default OUT/own_cameras.json)")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="config override passed to record, extract, synth and train (repeatable; for "
        "tiny smoke runs)",
    )
    ap.add_argument("--codec", choices=("mjpg", "mp4v"), default="mjpg", help="the videos' codec")
    ap.add_argument(
        "--extract-seeds",
        default="0,1,2",
        help="extraction seeds (extract.seed) the accuracy is measured over (default 0,1,2; "
        "0 is the extraction the models are trained on, the others run in copies)",
    )
    ap.add_argument(
        "--test-seed", type=int, default=202, help="seed of the separate test recording"
    )
    ap.add_argument(
        "--test-episodes",
        type=int,
        default=5,
        help="evaluation episodes per instance of the separate test recording (default 5; 0: none)",
    )
    ap.add_argument(
        "--no-backgrounds",
        action="store_true",
        help="do not give MINE's synth the native empty-scene frames as --backgrounds",
    )
    ap.add_argument("--md", type=Path, help="the table page (default OUT/own_cameras.md)")
    ap.add_argument(
        "--render", type=Path, metavar="JSON", help="only write --md again from this result file"
    )
    args = ap.parse_args()
    if args.render:
        doc = json.loads(args.render.read_text())
        (args.md or args.render.with_suffix(".md")).write_text(page(markdown(doc)))
        return 0
    out: Path = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    task, sets = args.task, args.set
    seeds = [int(s) for s in args.seeds.split(",")]
    xseeds = [int(s) for s in args.extract_seeds.split(",")]
    if 0 not in xseeds:
        ap.error("--extract-seeds must include 0 (the extraction the models are trained on)")
    native, cal, mine, files = out / "native", out / "cal", out / "mine", out / "files"
    run = Runner(out)
    wall: dict[str, float] = {}

    def stage(name, fn, *a):
        t0 = time.perf_counter()
        r = fn(*a)
        wall[name] = wall.get(name, 0.0) + time.perf_counter() - t0
        print(f"[{time.strftime('%H:%M:%S')}] {name}: {wall[name]:.0f} s", flush=True)
        return r

    # NATIVE recordings and the board views
    stage("record native", run.sub, "record-native", "record", str(native), "--task", task,
          "--seed", "0", *sets_args(sets))  # fmt: skip
    truth_json = cal / "calibration" / task / "truth.json"
    if not truth_json.is_file():
        stage("record calibration", run.sub, "record-calibration", "record", str(cal), "--task",
              task, "--seed", "0", "--calibration")  # fmt: skip
    truth = json.loads(truth_json.read_text())
    if not (mine / "recordings" / task / "cameras.json").is_file():
        b = truth["board"]
        argv = ["calibrate", str(mine), "--task", task, "--board", f"{b['cols']}x{b['rows']}",
                "--square", f"{b['square']:g}"]  # fmt: skip
        for cam in sorted(truth["cameras"]):
            argv += ["--images", f"{cam}={cal / 'calibration' / task / cam}"]
        argv += ["--board-pose", ",".join(f"{v:.10g}" for v in truth["board_pose"])]
        stage("calibrate", run.sub, "calibrate", *argv)
    calib = calibration_errors(truth_json, mine, task)

    # MINE: export, import, annotate, label
    built = stage("export + import + annotate + label", build_mine, run, native, mine, files,
                  task, args.codec)  # fmt: skip
    times = out / "import_times.json"
    if built["import"]["episodes"]:
        times.write_text(json.dumps(built["import"], indent=1))
    elif times.is_file():  # a re-run: the import times of the run that imported
        built["import"] = json.loads(times.read_text())
    bg = None if args.no_backgrounds else export_backgrounds(native, task, files / "backgrounds")

    # the stages, NATIVE and MINE alike
    for label, ws in (("native", native), ("mine", mine)):
        stage(f"extract {label}", run.sub, f"extract-{label}", "extract", str(ws), "--task",
              task, "--workers", "1", *sets_args(sets))  # fmt: skip
    copies = {}  # extraction seed -> workspace, for the accuracy's spread
    for label, ws in (("native", native), ("mine", mine)):
        copies[label] = stage(f"extract {label}, other seeds", extract_seed_copies, run, ws,
                              label, task, xseeds, sets, out)  # fmt: skip
    for label, ws in (("native", native), ("mine", mine)):
        extra = ["--backgrounds", str(bg)] if (label == "mine" and bg) else []
        stage(f"synth {label}", run.sub, f"synth-{label}", "synth", str(ws), "--task", task,
              *extra, *sets_args(sets))  # fmt: skip
    for label, ws in (("native", native), ("mine", mine)):
        stage(f"train {label}", train_seeds, run, ws, label, seeds, sets)
    evals = {}
    for label, ws in (("native", native), ("mine", mine)):
        evals[label], _ = stage(f"evaluate {label}", evaluate_seeds, run, ws, label, seeds)

    # extraction accuracy, over the extraction seeds
    per_seed = {"native": {}, "mine": {}}
    mismatch = {}
    for s in xseeds:
        folder = copies["native"][s]
        acc = json.loads((folder / "extraction" / task / "accuracy.json").read_text())[task]
        recomputed = accuracy_against_native(folder, native, task)
        mismatch.update(
            {f"seed{s}/{k}": (acc.get(k), v) for k, v in recomputed.items() if acc.get(k) != v}
        )
        acc.pop("frames_per_s", None)
        per_seed["native"][s] = acc
        per_seed["mine"][s] = accuracy_against_native(copies["mine"][s], native, task)
    nat_acc, mine_acc = per_seed["native"][0], per_seed["mine"][0]
    over = {k: mean_std(list(per_seed[k].values()), ACCURACY_KEYS) for k in per_seed}

    def ratio(a, b):
        return b / a if a and b is not None else None

    extraction = {
        "native": nat_acc,
        "mine": mine_acc,
        "ratio": {k: ratio(nat_acc.get(k), mine_acc.get(k)) for k in ACCURACY_KEYS},
        "extract_seeds": xseeds,
        "per_extract_seed": per_seed,
        "over_extract_seeds": over,
        "ratio_of_means": {
            k: ratio(*(over[w][k]["mean"] if over[w][k] else None for w in ("native", "mine")))
            for k in ACCURACY_KEYS
        },
        "native_recomputed_mismatch": mismatch,
    }

    # evaluation
    ev = {
        label: over_seeds([tables(evals[label]["per_seed"][s], task) for s in seeds])
        for label in ("native", "mine")
    }
    diff = difference(ev)
    built["import"]["repeated"] = stage("import again", import_repeats, mine, files, task)
    built["import"]["repeated"]["video_decode"] = [decode_rate(sorted(files.glob("*/*/*.avi")) or
                                                   sorted(files.glob("*/*/*.mp4")))
                                                   for _ in range(3)]  # fmt: skip
    scored = stage("score with native truth", score_with_native_truth, mine, native, task,
                   [mine / f"models-seed{s}" for s in seeds])  # fmt: skip
    scored_native = stage("score native the same way", score_with_native_truth, native, native,
                          task, [native / f"models-seed{s}" for s in seeds])  # fmt: skip
    test = None
    if args.test_episodes:
        test = stage("test set", test_set, run, out, native, mine, task, args.codec, seeds,
                     args.test_seed, args.test_episodes)  # fmt: skip

    # the library scoring reproduces the CLI's numbers where both exist (native truth)
    scoring_matches = all(
        np.allclose(
            scored_native[src][split]["success_f1"]["values"],
            ev["native"][split][f"success_f1_{src}"]["values"],
        )
        for src in ("detector", "verifier")
        for split in SPLITS
        if scored_native[src][split].get("success_f1")
        and ev["native"][split].get(f"success_f1_{src}")
    )
    f1d = diff["all"]["success_f1"]
    test_f1d = (
        {
            src: test["evaluation"]["difference"]["all"].get(f"success_f1_{src}")
            for src in ("detector", "verifier")
        }
        if test
        else {}
    )
    doc = {
        "task": task,
        "profile": "quick",
        "seeds": seeds,
        "sets": sets,
        "date": date.today().isoformat(),
        "machine": f"{platform.machine()}, {len(__import__('os').sched_getaffinity(0))} cores",
        "commit": _git("rev-parse", "HEAD").strip(),
        # the code run is the working tree's: its files not as committed
        "src_uncommitted": [
            line for line in _git("status", "--porcelain", "src").splitlines() if line
        ],
        "success_source": json.loads((native / "models-seed0" / "estimator.json").read_text()).get(
            "success_source"
        ),
        "scoring_matches_cli": scoring_matches,
        "calibration": calib,
        "import": built["import"],
        "annotation_mask_iou": built["annotation_mask_iou"],
        "annotation_missing": built["annotation_missing"],
        "eval_labels": built["labels"],
        "mine_backgrounds": str(bg) if bg else None,
        "extraction": extraction,
        "evaluation": {**ev, "difference": diff},
        "over_models": {k: evals[k]["over_models"] for k in evals},
        "mine_scored_with_native_truth": scored,
        "native_scored_same_way": scored_native,
        "test_set": test,
        "acceptance": {
            # mine's error at most 1.1 x native's: extraction seed 0, and the seeds' means
            "extraction_within_10pct": {
                k: (extraction["ratio"][k] is not None and extraction["ratio"][k] <= 1.1)
                if nat_acc.get(k)
                else mine_acc.get(k) == nat_acc.get(k)
                for k in HEADLINE
            },
            "extraction_means_within_10pct": {
                k: extraction["ratio_of_means"][k] is not None
                and extraction["ratio_of_means"][k] <= 1.1
                for k in HEADLINE
            },
            "f1_difference": f1d,
            "f1_within_0.05": f1d is not None and abs(f1d) <= 0.05,
            # the same on the separate test recording, per success source
            "test_f1_difference": test_f1d,
            "test_f1_within_0.05": {
                k: v is not None and abs(v) <= 0.05 for k, v in test_f1d.items()
            },
        },
        "wall_s": wall_times(out, wall),
        "train_s": train_times(out),
        "commands": all_commands(out),
    }
    path = args.json or out / "own_cameras.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=1) + "\n")
    lines = markdown(doc)
    (args.md or out / "own_cameras.md").write_text(page(lines))
    print("\n".join(lines))
    if mismatch:
        print(f"warning: native accuracy recomputed differs: {mismatch}", file=sys.stderr)
    return 0


def wall_times(out: Path, wall: dict[str, float]) -> dict[str, float]:
    """Each stage's wall time, the longest of this run's and the earlier runs' (a re-run
    skips what is done, in a second), kept in ``OUT/wall_s.json``; and their sum."""
    path = out / "wall_s.json"
    old = json.loads(path.read_text()) if path.is_file() else {}
    merged = {k: max(v, old.get(k, 0.0)) for k, v in wall.items()}
    merged = {**old, **merged}
    merged.pop("total", None)
    path.write_text(json.dumps(merged, indent=1))
    return {**merged, "total": sum(merged.values())}


def train_times(out: Path) -> dict[str, str]:
    """The last line of each training's log (its detector, regressor and verifier times)."""
    return {
        p.stem: p.read_text().strip().splitlines()[-1]
        for p in sorted((out / "logs").glob("train-*.log"))
    }


def all_commands(out: Path) -> list[str]:
    """Every command run in ``OUT`` (all runs; ``logs/commands.txt``), once each with its
    longest time."""
    best: dict[str, float] = {}
    path = out / "logs" / "commands.txt"
    for line in path.read_text().splitlines() if path.is_file() else []:
        secs, _, cmd = line.strip().partition(" s  ")
        best[cmd] = max(best.get(cmd, 0.0), float(secs))
    return [f"{t:.1f} s  {c}" for c, t in best.items()]


def _git(*argv: str) -> str:
    try:
        return subprocess.run(
            ["git", *argv], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        return ""


if __name__ == "__main__":
    sys.exit(main())
