"""The evaluation protocol (DESIGN 7): the estimator on every held-out evaluation episode,
results merged into ``Workspace(DIR).metrics_json`` (DESIGN 3.2)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

from taskverify.dataset import Workspace, find_episodes, read_json, write_json
from taskverify.errors import InputError
from taskverify.evaluation.evaluator import StatusEvaluator
from taskverify.tasks import TaskSpec
from taskverify.types import is_finite_number


def read_metrics(path: Path) -> dict:
    """metrics.json as a dict ({} when missing); InputError if it is not one (the file is
    then left as it is: nothing is merged into it)."""
    doc = read_json(path) if path.is_file() else {}
    if not isinstance(doc, dict):
        raise InputError(path, "not a metrics file (expected an object): left as it is")
    return doc


def update_metrics(path: Path, **sections) -> dict:
    """Merge ``sections`` into metrics.json (task-level dicts are merged, not replaced)."""
    doc = read_metrics(path)
    for key, value in sections.items():
        if isinstance(value, dict) and isinstance(doc.get(key), dict):
            doc[key] = {**doc[key], **value}
        else:
            doc[key] = value
    write_json(path, doc)
    return doc


def evaluate_workspace(
    ws: Workspace,
    specs: Sequence[TaskSpec],
    estimator=None,
    progress: bool = False,
    profile: str | None = None,
) -> dict:
    """Run the estimator on all evaluation episodes of ``specs``; write metrics.json."""
    from taskverify.status import TaskStatusEstimator

    read_metrics(ws.metrics_json)  # a malformed one is refused before any work
    est = estimator or TaskStatusEstimator.load(ws.models)
    missing = [s.name for s in specs if s.name not in getattr(est, "specs", {s.name: s})]
    if missing:
        raise InputError(
            ws.models / "estimator.json",
            f"the model was trained for {sorted(est.specs)}, not {missing} "
            f"(run `taskverify train {ws.root}` with these tasks)",
        )
    ev = StatusEvaluator({s.name: s for s in specs})
    n_frames, t0 = 0, time.perf_counter()
    predictions = []
    for spec in specs:
        episodes = find_episodes(ws.episodes_dir(spec.name, "eval"))
        if not episodes:
            raise InputError(
                ws.episodes_dir(spec.name, "eval"),
                f"no evaluation episodes: run `taskverify record {ws.root} --task "
                f"{spec.name}` first",
            )
        it = [(ep, i) for ep in episodes for i in range(len(ep))]
        if progress:
            from tqdm import tqdm

            it = tqdm(it, desc=f"evaluate {spec.name}", unit="frame")
        for ep, i in it:
            truth = ep.truth(i)
            if truth is None:
                raise InputError(
                    ep.path, "evaluation frames need ground truth", f"frames[{i}].truth"
                )
            _check_truth(truth, ep.path, f"frames[{i}].truth")
            status = est.assess(ep.images(i), task=spec.name)
            ev.process(spec.name, ep.split, truth, status)
            predictions.append(
                {
                    "episode": str(ep.root.relative_to(ws.root)),
                    "frame": i,
                    "split": ep.split,
                    "truth_success": bool(truth["success"]),
                    **status.to_dict(),
                }
            )
            n_frames += 1
    elapsed = time.perf_counter() - t0
    result = ev.evaluate()
    write_json(ws.evaluation / "predictions.json", predictions, indent=None)
    doc = update_metrics(
        ws.metrics_json,
        profile=profile or ws.check().get("profile", "quick"),
        success_f1=result["success_f1"],
        position_error_px=result["position_error_px"],
        orientation_error_rad=result["orientation_error_rad"],
        evaluation_details=result["details"],
        assess_s_per_frame={"all": elapsed / max(1, n_frames)},
    )
    return doc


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
