"""The ``train`` stage: detector + regressor on the synthetic images, the success verifier,
a ProMP per task from the extracted trajectories, bundled into ``Workspace(DIR).models``
for the estimator."""

from __future__ import annotations

import time
from collections.abc import Sequence

from taskverify.config import Config, config_hash
from taskverify.dataset import Workspace
from taskverify.errors import InputError
from taskverify.stages.base import UP_TO_DATE, StageSummary
from taskverify.tasks import TaskSpec


def run(
    workspace: Workspace, specs: Sequence[TaskSpec], config: Config, progress: bool
) -> StageSummary:
    """Train the networks (resumable), fit the ProMPs and write the model bundle.

    Skipped when done with the same ``config.train``, ``config.status``, classes, seed and
    synthetic dataset. With onnx and onnxruntime installed (they are dependencies), the
    bundle's ONNX export (:func:`taskverify.models.deploy.export_onnx`) is written too.

    Parameters
    ----------
    workspace, specs, config, progress
        As every stage (:class:`taskverify.stages.base.Stage`).

    Returns
    -------
    StageSummary
        ``details``: ``{"skipped": True}``, or what ``DIR/models/done.json`` records: the
        seconds of each network's training (``detector_s``, ``regressor_s``,
        ``verifier_s``, ``export_s``), the verifier's statistics, the success-capture
        object scores and each network's last logged losses.

    Raises
    ------
    InputError
        No synthetic dataset, or extraction outputs the ProMP fit cannot use.
    """
    started = time.perf_counter()  # imports included
    from taskverify.dataset import read_cameras
    from taskverify.models import class_symmetry_orders, train_detector, train_regressor
    from taskverify.models.bundle import write_bundle
    from taskverify.models.verifier_training import train_success_verifier
    from taskverify.status.hidden_object import HIDDEN_OBJECT_SCORE, success_object_scores
    from taskverify.status.promp_fit import fit_task_promp
    from taskverify.tasks import category_names

    ws, cfg = workspace, config
    coco = ws.synth / "annotations.json"
    if not coco.is_file():
        raise InputError(coco, f"missing: run `taskverify synth {ws.root}` first")
    names = category_names(specs)
    key = config_hash(
        cfg.train,
        cfg.status,
        names,
        cfg.seed,
        (ws.synth / "done.json").read_text() if (ws.synth / "done.json").exists() else "",
    )
    if ws.is_done("models", key):
        return StageSummary.since(
            started, "train", specs, [ws.models], UP_TO_DATE, True, {"skipped": True}
        )
    t0 = time.perf_counter()
    det = train_detector(
        coco, ws.models / "detector", cfg.train, class_names=names, seed=cfg.seed, progress=progress
    )
    t1 = time.perf_counter()
    reg = train_regressor(
        coco,
        ws.models / "regressor",
        class_symmetry_orders(specs),
        cfg.train,
        class_names=names,
        seed=cfg.seed,
        progress=progress,
    )
    t2 = time.perf_counter()
    verifier_stats = train_success_verifier(ws, specs, cfg, ws.models / "verifier", progress)
    t2v = time.perf_counter()
    hidden = success_object_scores(det.model, ws, specs)
    promps = {s.name: fit_task_promp(ws, s) for s in specs}
    cameras = {s.name: read_cameras(ws.cameras_json(s.name)) for s in specs}
    write_bundle(
        ws.models,
        list(specs),
        cameras,
        promps,
        names,
        cfg.status.success_threshold,
        cfg.status.detection_threshold,
        extra={
            "profile": cfg.profile_name,
            "seed": cfg.seed,
            "success_object_score": hidden,
            "success_hides_object": {t: v < HIDDEN_OBJECT_SCORE for t, v in hidden.items()},
            "success_source": cfg.status.success_source,
        },
    )
    t3 = time.perf_counter()
    export_s = None
    from taskverify.models.deploy import export_onnx, installed

    if installed("onnx", "onnxruntime"):
        export_onnx(ws.models)  # the estimator's faster CPU path (backend "auto")
        export_s = time.perf_counter() - t3
    stats = {
        "detector_s": t1 - t0,
        "regressor_s": t2 - t1,
        "verifier_s": t2v - t2,
        "verifier": {k: v for k, v in verifier_stats.items() if k != "sources"},
        "export_s": export_s,
        "success_object_score": hidden,
        "detector": _last(det),
        "regressor": _last(reg),
    }
    ws.mark_done("models", key, **stats)
    text = (
        f"detector {stats['detector_s']:.0f} s, regressor {stats['regressor_s']:.0f} s, "
        f"verifier {stats['verifier_s']:.0f} s"
    )
    return StageSummary.since(started, "train", specs, [ws.models], text, details=stats)


def _last(result) -> dict:
    """The numbers of a training's last logged step (its ``history``), or {}."""
    hist = getattr(result, "history", None) or []
    return {k: v for k, v in hist[-1].items() if isinstance(v, int | float)} if hist else {}
