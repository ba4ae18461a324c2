"""The evaluation protocol (docs/design.md §7): the estimator on every held-out evaluation
episode, results merged into ``Workspace(DIR).metrics_json`` (docs/design.md §3.2)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from taskverify.dataset import Workspace, find_episodes, write_json
from taskverify.dataset.metrics_file import read_metrics, update_metrics
from taskverify.errors import InputError
from taskverify.evaluation.evaluator import StatusEvaluator
from taskverify.tasks import TaskSpec
from taskverify.types import is_finite_number


def evaluate_workspace(
    ws: Workspace,
    specs: Sequence[TaskSpec],
    estimator=None,
    progress: bool = False,
    profile: str | None = None,
    estimators: Sequence[Any] | None = None,
    models: Sequence[Path] | None = None,
) -> dict:
    """Run the estimator on all evaluation episodes of ``specs``; write metrics.json.

    With several ``estimators`` (say, one per training seed; ``models`` their folders, for
    the record), each is evaluated on the same frames: the tables and ``predictions.json``
    are the first one's, and ``over_models`` gives, per task and split, the mean, standard
    deviation and values of the success F1, its ROC AUC and calibration error, and the
    fraction judged success per segment.

    Parameters
    ----------
    ws : Workspace
    specs : sequence of TaskSpec
        The tasks evaluated; each needs ``DIR/recordings/<task>/eval`` episodes.
    estimator : object with ``assess``, optional
        Default: ``TaskStatusEstimator.load(DIR/models)``.
    progress : bool
        A progress bar.
    profile : str, optional
        Recorded in metrics.json; default: the workspace's profile.
    estimators, models : sequences, optional
        Several estimators and their model folders (see above).

    Returns
    -------
    dict
        The whole metrics.json after the merge (``docs/design.md §3.2``).

    Raises
    ------
    InputError
        A malformed metrics.json, a model not trained for one of ``specs``, or a task
        without evaluation episodes.
    """
    from taskverify.status import TaskStatusEstimator

    read_metrics(ws.metrics_json)  # a malformed one is refused before any work
    ests = list(estimators or [estimator or TaskStatusEstimator.load(ws.models)])
    for est in ests:
        missing = [s.name for s in specs if s.name not in getattr(est, "specs", {s.name: s})]
        if missing:
            raise InputError(
                ws.models / "estimator.json",
                f"the model was trained for {sorted(est.specs)}, not {missing} "
                f"(run `taskverify train {ws.root}` with these tasks)",
            )
    episodes = {}
    for spec in specs:
        episodes[spec.name] = find_episodes(ws.episodes_dir(spec.name, "eval"))
        if not episodes[spec.name]:
            raise InputError(
                ws.episodes_dir(spec.name, "eval"),
                f"no evaluation episodes: run `taskverify record {ws.root} --task "
                f"{spec.name}` first",
            )
    results, predictions, seconds = [], [], 0.0
    for m, est in enumerate(ests):
        result, preds, elapsed = _evaluate_one(est, ws, specs, episodes, progress)
        results.append(result)
        if m == 0:
            predictions, seconds = preds, elapsed
    n_frames = max(1, len(predictions))
    result = results[0]
    sections = {
        "profile": profile or ws.check().get("profile", "quick"),
        "success_f1": result["success_f1"],
        "position_error_px": result["position_error_px"],
        "orientation_error_rad": result["orientation_error_rad"],
        "evaluation_details": result["details"],
        "assess_s_per_frame": {"all": seconds / n_frames},
    }
    other = _other_source(ests[0])
    if other is not None:
        # the other success judgment on the same frames, side by side (first model only)
        res, _, _ = _evaluate_one(other, ws, specs, episodes, progress)
        mine = "verifier" if getattr(ests[0], "verifier", None) is not None else "detector"
        sections["by_success_source"] = {
            src: {
                "success_f1": r["success_f1"],
                "judgment": {
                    t: {sp: _judgment_of(d) for sp, d in splits.items()}
                    for t, splits in r["details"].items()
                },
            }
            for src, r in ((mine, result), ("detector" if mine == "verifier" else "verifier", res))
        }
    if len(results) > 1:
        sections["over_models"] = {
            "models": [str(p) for p in (models or [])],
            **spread(results),
        }
    write_json(ws.evaluation / "predictions.json", predictions, indent=None)
    return update_metrics(ws.metrics_json, **sections)


def _judgment_of(details: dict) -> dict:
    keys = ("confusion", "success_auc", "calibration_error", "segments")
    return {k: details[k] for k in keys if k in details}


def _other_source(est):
    """The same estimator judging success the other way (the verifier <-> the paper's
    success class), where its model folder has both; None otherwise."""
    import copy

    verifier = getattr(est, "verifier", None)
    if verifier is None:
        folder = getattr(est, "model_dir", None)
        if folder is None or not (Path(folder) / "verifier" / "verifier.json").is_file():
            return None
        from taskverify.models.verifier import VerifierModel

        verifier = VerifierModel.load(Path(folder) / "verifier")
        other = copy.copy(est)
        other.verifier = verifier
        return other
    other = copy.copy(est)
    other.verifier = None
    return other


def spread(results: Sequence[dict]) -> dict:
    """Mean, standard deviation (population) and values over several evaluations' success
    F1, ROC AUC, calibration error and per-segment judged-success fractions."""
    import numpy as np

    def stat(values):
        v = [x for x in values if x is not None]
        if not v:
            return None
        return {"mean": float(np.mean(v)), "std": float(np.std(v)), "values": v}

    out: dict[str, dict] = {"success_f1": {}, "success_auc": {}, "calibration_error": {}}
    out["segments"] = {}
    first = results[0]
    for task, splits in first["success_f1"].items():
        for key in ("success_f1", "success_auc", "calibration_error", "segments"):
            out[key][task] = {}
        for split in splits:
            out["success_f1"][task][split] = stat(
                [r["success_f1"].get(task, {}).get(split) for r in results]
            )
            det = [r["details"].get(task, {}).get(split, {}) for r in results]
            for key in ("success_auc", "calibration_error"):
                out[key][task][split] = stat([d.get(key) for d in det])
            segs = sorted({s for d in det for s in d.get("segments", {})})
            out["segments"][task][split] = {
                s: stat([d.get("segments", {}).get(s, {}).get("judged_success") for d in det])
                for s in segs
            }
    return out


def _evaluate_one(est, ws: Workspace, specs, episodes, progress: bool):
    """One estimator over every evaluation frame: (result, predictions, seconds)."""
    ev = StatusEvaluator({s.name: s for s in specs})
    t0 = time.perf_counter()
    predictions = []
    for spec in specs:
        eps = episodes[spec.name]
        it = [(ep, i) for ep in eps for i in range(len(ep))]
        segments = {id(ep): _segments(ep) for ep in eps}
        if progress:
            from tqdm import tqdm

            it = tqdm(it, desc=f"evaluate {spec.name}", unit="frame")
        if hasattr(est, "reset"):
            est.reset()
        # frames of another size than their camera's are refused by name, not by assess
        sizes = {c: cam.size for c, cam in getattr(est, "cameras", {}).get(spec.name, {}).items()}
        for ep, i in it:
            truth = ep.truth(i)
            if truth is None:
                raise InputError(
                    ep.path, "evaluation frames need ground truth", f"frames[{i}].truth"
                )
            _check_truth(truth, ep.path, f"frames[{i}].truth")
            status = est.assess(ep.images(i, sizes), task=spec.name)
            seg = segments[id(ep)]
            ev.process(spec.name, ep.split, truth, status, seg[i] if seg else None)
            predictions.append(
                {
                    "episode": str(ep.root.relative_to(ws.root)),
                    "frame": i,
                    "split": ep.split,
                    "truth_success": bool(truth["success"]),
                    "segment": seg[i] if seg else None,
                    **status.to_dict(),
                }
            )
    return ev.evaluate(), predictions, time.perf_counter() - t0


def _segments(ep) -> list[str] | None:
    """The episode's per-frame segment names (the simulator's ``segments``), if it has
    one string per frame; None otherwise (a user's own recording)."""
    seg = ep.meta.get("segments")
    if isinstance(seg, list) and len(seg) == len(ep) and all(isinstance(s, str) for s in seg):
        return seg
    return None


def _check_truth(truth: dict, path: Path, where: str) -> None:
    """The ground truth fields the evaluator reads (see :mod:`taskverify.dataset.episode`)."""
    if not isinstance(truth.get("success"), bool):
        raise InputError(path, "expected true or false", f"{where}.success")
    views = truth.get("views", {})
    if not isinstance(views, dict):
        raise InputError(path, "expected an object camera -> parts", f"{where}.views")
    for cam, view in views.items():
        obj = view.get("object") if isinstance(view, dict) else None
        if not isinstance(view, dict) or not isinstance(obj, dict | None):
            raise InputError(path, "expected an object", f"{where}.views.{cam}")
        if obj and obj.get("visible"):
            for key in ("x", "y", "theta"):
                if not is_finite_number(obj.get(key)):
                    raise InputError(
                        path, "expected a finite number", f"{where}.views.{cam}.object.{key}"
                    )
