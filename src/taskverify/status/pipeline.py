"""The ``train`` stage: detector + regressor on the synthetic images, a ProMP per task from
the extracted trajectories, bundled into ``Workspace(DIR).models`` for the estimator."""

from __future__ import annotations

import shutil
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from taskverify.config import Config, config_hash
from taskverify.dataset import Workspace, read_cameras, read_json
from taskverify.errors import InputError
from taskverify.models.bundle import write_bundle
from taskverify.motion import ProMP
from taskverify.tasks import TaskSpec, category_names
from taskverify.types import is_finite_number as finite_number

MIN_DEMO_FRAMES = 5  # a demonstration with fewer triangulated frames is not used
COVER_PHASE = 0.1  # a demo covers the task if it is triangulated within this of k = 0 and 1
HIDDEN_OBJECT_SCORE = 0.5  # below this on the success captures, success hides the object


def success_object_scores(
    detector, ws: Workspace, specs: Sequence[TaskSpec], batch: int = 8
) -> dict[str, float]:
    """Per task, the median object-class score of ``detector`` on its success captures.

    Every frame and camera of ``DIR/recordings/<task>/success/`` counts (the user's images
    of the finished task; no ground truth is read). A task without success captures, or
    whose object and target share a class (the toolbox's parts), is left out.
    :func:`train_stage` keeps, per task, whether this is below ``HIDDEN_OBJECT_SCORE``:
    the finished task then hides the object (a peg in its hole), and the estimator takes a
    separately detected object as evidence against success (see
    :mod:`taskverify.status.estimator`). The threshold separates the built-in tasks
    widely (``docs/results.md``).

    Parameters
    ----------
    detector : FasterRCNN
        The trained detector (:func:`taskverify.models.detect` runs it).
    ws : Workspace
    specs : sequence of TaskSpec
    batch : int
        Images per detector call.

    Returns
    -------
    dict task name -> float
        The median score in [0, 1].
    """
    from taskverify.dataset import find_episodes
    from taskverify.models import detect

    out = {}
    for spec in specs:
        folder = ws.recordings(spec.name) / "success"
        if spec.merged or not folder.is_dir():  # merged: the object's class is the target's
            continue
        images = [
            ep.image(i, cam)
            for ep in find_episodes(folder)
            if ep.kind == "success"
            for i in range(len(ep))
            for cam in ep.cameras
        ]
        if not images:
            continue
        name = f"{spec.name}/{spec.classes['object']}"
        best = [
            max((d["score"] for d in dets if d["class_name"] == name), default=0.0)
            for dets in detect(detector, images, score_threshold=0.05, batch_size=batch)
        ]
        out[spec.name] = float(np.median(best))
    return out


def relative_trajectories(
    trajectories_json: str | Path,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per learned demo: relative positions (T_i, 3) metres and their phases (T_i,).

    A frame without a relative position or phase (``null``) is skipped; anything else that
    is not the extraction's format (see :mod:`taskverify.extraction`) raises InputError.
    """
    path = Path(trajectories_json)
    doc = read_json(path)
    if not isinstance(doc, dict):
        raise InputError(path, "expected a JSON object")
    demos = doc.get("demos", [])
    if not isinstance(demos, list):
        raise InputError(path, "expected a list", "demos")
    trajs, phases = [], []
    for d, demo in enumerate(demos):
        frames = demo.get("frames", []) if isinstance(demo, dict) else None
        if not isinstance(frames, list):
            raise InputError(path, "expected an object with a list of frames", f"demos[{d}]")
        rows = []
        for f, fr in enumerate(frames):
            where = f"demos[{d}].frames[{f}]"
            if not isinstance(fr, dict):
                raise InputError(path, "expected an object", where)
            rel, ph = fr.get("relative_position"), fr.get("phase")
            if rel is None or ph is None:
                continue
            if not (finite_number(ph) and 0.0 <= ph <= 1.0):
                raise InputError(path, f"expected a number in [0, 1], got {ph!r}", f"{where}.phase")
            if not (isinstance(rel, list) and len(rel) == 3 and all(map(finite_number, rel))):
                raise InputError(
                    path, f"expected 3 finite numbers, got {rel!r}", f"{where}.relative_position"
                )
            rows.append((float(ph), [float(v) for v in rel]))
        if len(rows) < MIN_DEMO_FRAMES:
            continue
        ph = np.array([r[0] for r in rows], float)
        order = np.argsort(ph, kind="stable")
        trajs.append(np.array([r[1] for r in rows], float)[order])
        phases.append(ph[order])
    return trajs, phases


def covering(phases: Sequence[np.ndarray], margin: float = COVER_PHASE) -> list[int]:
    """Indices of the demonstrations triangulated from phase <= ``margin`` to >= 1 - margin."""
    return [i for i, k in enumerate(phases) if k[0] <= margin and k[-1] >= 1.0 - margin]


def fit_task_promp(ws: Workspace, spec: TaskSpec, n_basis: int = 12) -> ProMP:
    """The ProMP of the object's position relative to the target, from the demos.

    Only the demonstrations that are triangulated from start to end (:func:`covering`)
    are used when there are any: each is fitted by its own ridge regression, and one whose
    relative positions stop early (the object lost in a camera as it goes into its hole)
    leaves the weights of the basis functions beyond its last frame all but free; their
    extreme values then swing the mean far off the task (``docs/method.md``). Without any
    covering demonstration, all of them are used.

    Raises
    ------
    InputError
        ``trajectories.json`` missing or malformed, or no demonstration with
        ``MIN_DEMO_FRAMES`` triangulated frames.
    """
    path = ws.extraction(spec.name) / "trajectories.json"
    trajs, phases = relative_trajectories(path)
    if not trajs:
        raise InputError(
            path,
            f"no demonstration of {spec.name!r} has {MIN_DEMO_FRAMES} or "
            "more triangulated frames: cannot learn its trajectory",
        )
    keep = covering(phases) or list(range(len(trajs)))
    return ProMP(3, n_basis=n_basis).fit([trajs[i] for i in keep], [phases[i] for i in keep])


def train_success_verifier(
    ws: Workspace, specs: Sequence[TaskSpec], cfg: Config, folder: Path, progress=None
) -> dict:
    """Build the verifier's crop sources from the workspace, train it and save it to
    ``folder`` (see :mod:`taskverify.models.verifier`, :mod:`taskverify.synth.verdicts`)."""
    from taskverify.models.train import resolve_device, torch_settings
    from taskverify.models.verifier import train_verifier as _train_verifier
    from taskverify.synth.sources import load_task_sources
    from taskverify.synth.verdicts import CropRenderer, crop_sources

    tc = cfg.train
    sources = []
    for spec in specs:
        sources += crop_sources(ws, spec, load_task_sources(ws, spec), tc.verifier_context)
    renderer = CropRenderer({s.name: s for s in specs}, seed=cfg.seed)
    device = str(resolve_device(tc.device))
    with torch_settings(tc.threads, deterministic=device == "cpu"):
        model, stats = _train_verifier(
            sources,
            renderer.render,
            [s.name for s in specs],
            steps=tc.verifier_steps,
            batch=tc.verifier_batch,
            lr=tc.verifier_lr,
            seed=cfg.seed,
            device=device,
            progress=progress,
            bank=tc.verifier_bank,
            widths=tc.verifier_widths,
            context=tc.verifier_context,
        )
    model.net.to("cpu")
    # written beside the old one and swapped in whole: a run killed here keeps the old
    partial = folder.with_name(folder.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    model.save(partial, extra={"seed": cfg.seed, "stats": stats})
    old = folder.with_name(folder.name + ".old")
    shutil.rmtree(old, ignore_errors=True)
    if folder.exists():
        folder.rename(old)
    partial.rename(folder)
    shutil.rmtree(old, ignore_errors=True)
    return stats


def train_stage(
    ws: Workspace, specs: Sequence[TaskSpec], cfg: Config, progress: bool | None = None
) -> dict:
    """Train both networks (resumable), fit the ProMPs and write the model bundle.

    With onnx and onnxruntime installed (they are dependencies), the bundle's ONNX export
    (:func:`taskverify.models.deploy.export_onnx`) is written too."""
    from taskverify.models import class_symmetry_orders, train_detector, train_regressor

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
        return {"skipped": True}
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
    return stats


def _last(result) -> dict:
    hist = getattr(result, "history", None) or []
    return {k: v for k, v in hist[-1].items() if isinstance(v, int | float)} if hist else {}
