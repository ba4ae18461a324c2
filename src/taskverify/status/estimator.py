"""Runtime task status estimation: detector -> success or pose regression -> 3-D -> phase.

:meth:`TaskStatusEstimator.assess` reads like the paper's Fig. 1: detect the task's
object, target and successful outcome in every camera; if the success class is verified
above the threshold, the task is a success; otherwise regress the object's and target's
image-plane poses from their detected crops, triangulate both from two cameras, and place the
object on the task's trajectory (phase k) with the ProMP.

Rules (documented choices):

* Success score: per camera, the best success-class detection; fused over the cameras given
  by their mean (a camera that sees no success contributes 0), so both views must agree.
* A finished task that hides the object (``hides_object``: a peg in its hole; measured per
  task by ``train`` on the success captures, see
  :func:`taskverify.status.pipeline.success_object_scores`): the success score is
  ``min(s, 1 - o)``, with ``o`` the object class's score fused the same way: success is
  seen *and* no separate object is. The success class alone takes an object held over or
  against its target for the finished task (a peg standing on its block beside the hole);
  the object class, trained never to see the hidden object as one, does not. On the quick
  evaluation set of three models, the insertion success F1 went from 0.56 / 0.61 / 0.61
  (the success class alone, threshold 0.5; 0.50 / 0.38 / 0.29 at 0.7) to 0.75 / 0.81 /
  0.74 (threshold 0.5), the area under the ROC curve from 0.64 / 0.54 / 0.50 to 0.89 /
  0.91 / 0.80; where the finished task leaves the object in view
  (pliers on a strip, a closed toolbox) it would hurt, and is not applied. Except where
  the object is seen in two cameras *at* the learned goal (within the allowance of the
  gate below, in every direction; ``approach_gate`` on): what the object class sees there
  is the part that sticks out of the target (the top of a peg in its hole fired it at 0.70
  in the side camera), and the success score is ``s``. On the quick model of the README
  (the same networks judged both ways), insertion success F1 learned / novel / all went
  from 0.76 / 0.75 / 0.76 to 0.87 / 0.75 / 0.83 on the ``make demo`` evaluation set, and
  from 0.89 / 0.87 / 0.88 to 0.92 / 0.87 / 0.91 on a second one (``record --seed 1
  --episodes 2``): its false negatives, 7 in each, all went. On a ``background`` set it
  changed nothing (0.63 / 0.62 / 0.63).
* Short of the goal (``approach_gate``, on by default): a success claim is not believed
  when the object is also detected in two cameras and its relative position is short of the
  learned goal (the ProMP's mean at k = 1) by more than the task's depth tolerance
  (``[success] depth``) plus the spread of that goal across the demonstrations (the ProMP's
  standard deviation at k = 1), both along the direction the demonstrations arrived in
  (their mean motion over the last ``APPROACH_SPAN`` of the phase; for plier_strip 17
  degrees from straight down, see :func:`approach_axis`). The status is then in
  progress, with that relative position. The spread is there because instances differ in
  size (by their dimensions the novel plier's centre sits 10 mm above the learned ones'
  mean) and the regression in accuracy: at the depth tolerance alone, a novel plier's true
  successes, placed 22 mm short, were all refused. The success class at the detector's
  internal resolution takes a plier held over its strip for the finished task (all 31
  frames of the quick evaluation set with the plier 4-51 mm above where it finishes); the
  triangulated height tells many of them apart: on two quick models the plier_strip
  success F1 (learned / novel) went from 0.58 / 0.67 to 0.70 / 0.70 and from 0.61 / 0.67
  to 0.71 / 0.84. The gate is at the edge of the regression's accuracy: taken straight
  down (from where the mean was 3 cm from the goal), it raised the plier_strip F1 over
  all frames from 0.74 to 0.75 and from 0.72 to 0.79 on the two ``same``-condition sets
  above, but fell from 0.63 to 0.33 on a ``background`` one (``record --seed 2
  --condition background --episodes 2``), where the regression put the finished plier
  25 mm high and 22-34 mm aside, so the direction stays. Not applied where the finished
  task hides the object (there a detected object is already evidence against success,
  above): applied to insertion too, it refused a held peg 5 cm over its hole, but also
  all eight true successes of the novel chair leg, whose visible top sits 29 mm above
  where the learned pegs' does (F1 novel 0.87 -> 0.78 on the second set).
* Toolbox-like tasks, where object and target share a class: of the two best detections the
  one higher in the image (smaller y) is the object (it is held above the target).
* ``unknown`` when, in every camera, the object or the target is not detected.
* Static target (``static_target=True``, for guidance, where the target rests): the target's
  regressed image pose in each camera is remembered across calls and the median of what was
  seen is used, also in a frame where the target is hidden (the arm over it). Object and
  target are then regressed independently. :meth:`reset` forgets (a new trial).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from taskverify.dataset import read_cameras
from taskverify.errors import InputError
from taskverify.geometry import PinholeCamera, triangulate
from taskverify.motion import ProMP
from taskverify.status.bundle import read_manifest
from taskverify.tasks import TaskSpec, category_names, load_task
from taskverify.types import Detection, Pose2D, Status, TaskStatus, check_image

BACKENDS = ("auto", "torch", "onnx")
SUCCESS_SOURCES = ("verifier", "detector")
APPROACH_SPAN = 0.15  # phase span whose mean motion is the demonstrations' final approach


class TaskStatusEstimator:
    """Assess a task's status from one frame per camera.

    Parameters
    ----------
    detector : callable
        ``detector(images) -> list (per image) of lists of dicts`` with ``class_name``
        (``"task/class"``), ``box`` (xyxy) and ``score``, as
        :func:`taskverify.models.detect` returns.
    regressor : callable
        ``regressor(image, boxes (N, 4), class_names) -> (N, 3)`` poses ``x, y, theta``, as
        :func:`taskverify.models.predict_poses`.
    specs : dict task name -> TaskSpec
    cameras : dict task name -> dict camera name -> PinholeCamera
    promps : dict task name -> ProMP of the relative position (3-D), optional
    success_threshold, detection_threshold : float
    static_target : bool
        Remember the resting target's pose across calls (see the module docstring).
    hides_object : dict task name -> bool, optional
        Tasks whose finished state hides the object (see the module docstring).
    approach_gate : bool
        Disbelieve a success claim whose object is short of the goal (module docstring).
    verifier : VerifierModel, optional
        The success verifier (:mod:`taskverify.models.verifier`): when given, it judges
        success from crops around the detected target, in place of the detector's success
        class and the hidden-object rule.
    """

    def __init__(
        self,
        detector,
        regressor,
        specs: Mapping[str, TaskSpec],
        cameras: Mapping[str, Mapping[str, PinholeCamera]],
        promps: Mapping[str, ProMP] | None = None,
        success_threshold: float = 0.5,
        detection_threshold: float = 0.5,
        static_target: bool = False,
        hides_object: Mapping[str, bool] | None = None,
        approach_gate: bool = True,
        verifier=None,
    ):
        self.detector = detector
        self.regressor = regressor
        self.specs = dict(specs)
        self.cameras = {t: dict(c) for t, c in cameras.items()}
        self.promps = dict(promps or {})
        self.success_threshold = float(success_threshold)
        self.detection_threshold = float(detection_threshold)
        self.static_target = bool(static_target)
        self.hides_object = {t: bool(v) for t, v in (hides_object or {}).items()}
        self.approach_gate = bool(approach_gate)
        self.verifier = verifier
        self._approach = {t: approach_axis(p) for t, p in self.promps.items()}
        self._targets: dict[str, list[Pose2D]] = {}

    def reset(self) -> None:
        """Forget the remembered target poses (``static_target``): a new scene."""
        self._targets = {}

    # ------------------------------------------------------------------ loading
    @classmethod
    def load(
        cls,
        model_dir: str | os.PathLike,
        device: str = "cpu",
        backend: str = "auto",
        success_source: str | None = None,
        **overrides: Any,
    ) -> TaskStatusEstimator:
        """Load a model folder written by ``taskverify train`` (see :mod:`.bundle`).

        ``backend``: ``"torch"`` runs the checkpoints with PyTorch on ``device``; ``"onnx"``
        runs the graphs ``taskverify export MODEL_DIR --onnx`` wrote (``train`` writes them
        too) with onnxruntime on the CPU, about 1.4x faster there (see
        :mod:`taskverify.models.deploy`); ``"auto"`` (default) takes ``"onnx"`` when
        ``device`` is the CPU and the folder holds an export of its current weights, else
        ``"torch"``. Both give the same detections and poses within 1e-3 px.
        """
        root = Path(model_dir)
        man = read_manifest(root)
        names = man["class_names"]
        if backend not in BACKENDS:
            raise InputError(None, f"unknown backend {backend!r}; known: {BACKENDS}", "backend")
        export = None  # export.json, when the onnx backend is taken
        if backend == "auto":
            from taskverify.models.deploy import current_export

            if str(device).split(":")[0] == "cpu":
                export = current_export(root)
            backend = "torch" if export is None else "onnx"
        specs = {t: load_task(root / "tasks" / f"{t}.toml") for t in man["tasks"]}
        for t, spec in specs.items():
            if spec.name != t:
                raise InputError(
                    root / "tasks" / f"{t}.toml", f"holds task {spec.name!r}, not {t!r}"
                )
        if category_names(list(specs.values())) != list(names):
            raise InputError(
                root / "estimator.json",
                f"class_names {names} are not those of its tasks' specs",
                "class_names",
            )
        cams = {t: read_cameras(root / "cameras" / f"{t}.json") for t in man["tasks"]}
        promps = {
            t: ProMP.load(root / "promp" / f"{t}.npz")
            for t in man["tasks"]
            if (root / "promp" / f"{t}.npz").is_file()
        }
        thr = min(man["detection_threshold"], man["success_threshold"], 0.05)
        if backend == "onnx":
            from taskverify.models.deploy import load_onnx

            onnx_det, onnx_reg = load_onnx(root, meta=export)
            if onnx_det.class_names != list(names):
                raise InputError(
                    root / "onnx", f"exported for classes {onnx_det.class_names}, not {names}"
                )

            def detector(images):
                return onnx_det(images, score_threshold=thr)

            regressor = onnx_reg
        else:
            from taskverify.models import detect, load_detector, load_regressor, predict_poses

            det = load_detector(root / "detector", names, device=device)
            reg = load_regressor(root / "regressor", names, device=device)

            def detector(images):
                return detect(det, images, score_threshold=thr)

            def regressor(image, boxes, classes):
                return predict_poses(reg, image, boxes, classes)

        verifier = None
        source = success_source or man.get("success_source", "detector")
        if source not in SUCCESS_SOURCES:
            raise InputError(
                None, f"unknown success source {source!r}; known: {SUCCESS_SOURCES}", "success"
            )
        if source == "verifier":
            from taskverify.models.verifier import VerifierModel

            verifier = VerifierModel.load(root / "verifier", device=device)
            missing = [t for t in man["tasks"] if t not in verifier.tasks]
            if missing:
                raise InputError(root / "verifier", f"has no output for tasks {missing}")
        kw = {
            "verifier": verifier,
            "success_threshold": man["success_threshold"],
            "detection_threshold": man["detection_threshold"],
            "hides_object": man["success_hides_object"],
            **overrides,
        }
        est = cls(detector, regressor, specs, cams, promps, **kw)
        est.class_names = names
        est.backend = backend
        est.model_dir = root
        return est

    # ------------------------------------------------------------------ assess
    def assess(self, frames: Mapping[str, np.ndarray], task: str | None = None) -> TaskStatus:
        """The status of the scene seen in ``frames`` (camera name -> H x W x 3 uint8 RGB).

        ``task`` restricts the answer to one task; by default the task whose classes are
        detected most confidently is assessed.
        """
        names, images = self._check_frames(frames, task)
        detections = dict(zip(names, self.detector(images), strict=True))
        task = task or self._most_likely_task(detections)
        spec = self.specs[task]
        per_cam = {c: self._task_detections(spec, d) for c, d in detections.items()}
        hides = self.hides_object.get(task, False) and not spec.merged  # the part is the target too
        obj, tgt, conf = self._regress_poses(spec, per_cam, dict(zip(names, images, strict=True)))
        if self.static_target:
            tgt = self._remembered_targets(tgt)
            obj = {c: p for c, p in obj.items() if c in tgt}
        o3, t3 = self._position(task, obj), self._position(task, tgt)
        rel = self._relative_position(task, obj, tgt) if obj and tgt else None
        where = {"object_position": o3, "target_position": t3}
        gate = self.approach_gate
        if self.verifier is not None:
            imgs = dict(zip(names, images, strict=True))
            verdict = self._verify(spec, per_cam, imgs)
            success = 0.0 if verdict is None else verdict
            believed = not (gate and self.short_of_goal(task, rel))
        else:
            # A hidden-object task's object seen at its goal is what sticks out of the
            # target (a peg's top above its hole), not evidence against the success.
            success = self._success_score(per_cam, hides and not (gate and self.at_goal(task, rel)))
            verdict = success
            believed = not (gate and not hides and self.short_of_goal(task, rel))
        where["success_probability"] = verdict
        if success >= self.success_threshold and believed:
            # The poses, where the object and target are also detected, go along: a
            # controller that has not yet reached its goal may want to check the claim.
            return TaskStatus(Status.SUCCESS, success, task, obj, tgt, rel, 1.0, per_cam, **where)
        if not obj or not tgt:
            return TaskStatus(Status.UNKNOWN, 0.0, task, obj, tgt, detections=per_cam, **where)
        phase = self._phase(task, rel)
        return TaskStatus(Status.IN_PROGRESS, conf, task, obj, tgt, rel, phase, per_cam, **where)

    def _verify(self, spec: TaskSpec, per_cam, images) -> float | None:
        """The verifier's probability from a crop around the target in every camera that
        detects it (None when none does: nothing to judge)."""
        from taskverify.models.verifier import crop, target_window

        crops = []
        for cam, dets in per_cam.items():
            box = self._target_box(spec, dets)
            if box is None:
                continue
            window = target_window(box, self.verifier.context)
            crops.append(crop(images[cam], window, self.verifier.crop_size))
        return self.verifier.probability(spec.name, crops)

    def _target_box(self, spec: TaskSpec, dets: list[Detection]) -> np.ndarray | None:
        """The box the verifier's window is made around: the best target detection (of a
        merged task's two best part detections, the lower one: the object is held above),
        else the best success detection; None when neither is seen."""
        if spec.merged:
            parts = sorted((d for d in dets if d.label == "object"), key=lambda d: -d.score)
            if parts:
                return max(parts[:2], key=lambda d: d.center[1]).box
        else:
            tgts = [d for d in dets if d.label == "target"]
            if tgts:
                return max(tgts, key=lambda d: d.score).box
        succ = [d for d in dets if d.label == "success" and d.score >= self.detection_threshold]
        return max(succ, key=lambda d: d.score).box if succ else None

    # ------------------------------------------------------------------ steps
    def _check_frames(self, frames, task) -> tuple[list[str], list[np.ndarray]]:
        if not isinstance(frames, Mapping) or not frames:
            raise InputError(None, "expected a dict camera name -> image", "frames")
        if task is not None and task not in self.specs:
            raise InputError(
                None, f"unknown task {task!r}; this model knows {sorted(self.specs)}", "task"
            )
        known = set().union(*(c.keys() for c in self.cameras.values()))
        names, images = [], []
        for name, img in frames.items():
            if name not in known:
                raise InputError(
                    None,
                    f"unknown camera {name!r}; calibrated cameras are {sorted(known)}",
                    "frames",
                )
            cam = next(c[name] for c in self.cameras.values() if name in c)
            images.append(check_image(img, f"frames[{name!r}]", size=cam.size))
            names.append(name)
        return names, images

    def _most_likely_task(self, detections) -> str:
        scores = dict.fromkeys(self.specs, 0.0)
        for dets in detections.values():
            for d in dets:
                t = d["class_name"].split("/")[0]
                if t in scores:
                    scores[t] += float(d["score"])
        return max(scores, key=lambda t: (scores[t], t))

    def _task_detections(self, spec: TaskSpec, dets: list[dict]) -> list[Detection]:
        roles = {f"{spec.name}/{c}": r for r, c in spec.classes.items()}
        out = []
        for d in dets:
            cname = d["class_name"]
            if cname not in roles:
                continue
            role = roles[cname]
            if spec.merged and role == "target":
                role = "object"  # decided per camera in _regress_poses
            if role != "success" and d["score"] < self.detection_threshold:
                continue
            out.append(
                Detection(
                    spec.name, role, np.asarray(d["box"], float), float(np.clip(d["score"], 0, 1))
                )
            )
        return out

    def _success_score(self, per_cam: dict[str, list[Detection]], hides_object: bool) -> float:
        if not per_cam:
            return 0.0

        def fused(label: str) -> float:
            best = [
                max((d.score for d in ds if d.label == label), default=0.0)
                for ds in per_cam.values()
            ]
            return float(np.mean(best))

        success = fused("success")
        return min(success, 1.0 - fused("object")) if hides_object else success

    def _regress_poses(self, spec, per_cam, images):
        obj_pose: dict[str, Pose2D] = {}
        tgt_pose: dict[str, Pose2D] = {}
        scores = []
        for cam, dets in per_cam.items():
            objs = sorted((d for d in dets if d.label == "object"), key=lambda d: -d.score)
            tgts = sorted((d for d in dets if d.label == "target"), key=lambda d: -d.score)
            if spec.merged:
                pair = objs[:2]
                if len(pair) < 2:
                    continue
                pair.sort(key=lambda d: d.center[1])  # the held part is higher in the image
                o, t = pair
            else:
                if self.static_target and bool(objs) != bool(tgts):
                    # One of the two: regress it alone (the target's memory fills the gap).
                    d, role = (objs[0], "object") if objs else (tgts[0], "target")
                    pose = np.asarray(
                        self.regressor(
                            images[cam], d.box[None], [f"{spec.name}/{spec.classes[role]}"]
                        ),
                        float,
                    )
                    if np.all(np.isfinite(pose)):
                        (obj_pose if role == "object" else tgt_pose)[cam] = Pose2D(*pose[0])
                        scores.append(d.score)
                    continue
                if not objs or not tgts:
                    continue
                o, t = objs[0], tgts[0]
            cls_o = f"{spec.name}/{spec.classes['object']}"
            cls_t = f"{spec.name}/{spec.classes['target']}"
            poses = np.asarray(
                self.regressor(images[cam], np.stack([o.box, t.box]), [cls_o, cls_t]), float
            )
            if not np.all(np.isfinite(poses)):
                continue
            obj_pose[cam] = Pose2D(*poses[0])
            tgt_pose[cam] = Pose2D(*poses[1])
            scores.append(min(o.score, t.score))
            for i, d in enumerate(dets):  # attach the poses to the detections used
                if d is o:
                    dets[i] = Detection(d.task, "object", d.box, d.score, obj_pose[cam])
                elif d is t:
                    dets[i] = Detection(d.task, "target", d.box, d.score, tgt_pose[cam])
        return obj_pose, tgt_pose, float(np.mean(scores)) if scores else 0.0

    def _remembered_targets(self, tgt: dict[str, Pose2D]) -> dict[str, Pose2D]:
        """Add this frame's target poses to the memory; the per-camera medians of it."""
        for cam, pose in tgt.items():
            self._targets.setdefault(cam, []).append(pose)
        out = {}
        for cam, poses in self._targets.items():
            xy = np.median([p.xy for p in poses], axis=0)
            out[cam] = Pose2D(float(xy[0]), float(xy[1]), float(poses[-1].theta))
        return out

    def _position(self, task, poses: dict[str, Pose2D]) -> np.ndarray | None:
        """One part's centre (3,) in the world, triangulated from the cameras that see it
        (None with fewer than two)."""
        seen = [c for c in poses if c in self.cameras[task]]
        if len(seen) < 2:
            return None
        uv = np.stack([[poses[c].xy] for c in seen])  # (C, 1, 2)
        pts = triangulate([self.cameras[task][c] for c in seen], uv)
        return pts[0] if np.all(np.isfinite(pts)) else None

    def _relative_position(
        self, task, obj: dict[str, Pose2D], tgt: dict[str, Pose2D]
    ) -> np.ndarray | None:
        both = [c for c in obj if c in tgt and c in self.cameras[task]]
        if len(both) < 2:
            return None
        cams = [self.cameras[task][c] for c in both]
        uv = np.stack([[obj[c].xy, tgt[c].xy] for c in both])  # (C, 2, 2)
        pts = triangulate(cams, uv)
        if not np.all(np.isfinite(pts)):
            return None
        return pts[0] - pts[1]

    def _allowance(self, task: str) -> tuple[np.ndarray, np.ndarray, float] | None:
        """The learned goal, the approach direction and how far from the goal a finished
        task may be seen: the depth tolerance plus the goal's spread along the approach."""
        axis = self._approach.get(task)
        if axis is None:
            return None
        goal, direction, spread = axis
        return goal, direction, self.specs[task].success.depth + spread

    def short_of_goal(self, task: str, rel: np.ndarray | None) -> bool:
        """Whether ``rel`` (object minus target, metres) is short of the learned goal, along
        the final approach, by more than the allowance (module docstring); False when it
        cannot tell (no relative position, no ProMP)."""
        allowed = self._allowance(task)
        if rel is None or allowed is None:
            return False
        goal, direction, allowance = allowed
        return float(np.dot(goal - np.asarray(rel, float), direction)) > allowance

    def at_goal(self, task: str, rel: np.ndarray | None) -> bool:
        """Whether ``rel`` is within the allowance of the learned goal in every direction
        (module docstring); False when it cannot tell."""
        allowed = self._allowance(task)
        if rel is None or allowed is None:
            return False
        goal, _, allowance = allowed
        return float(np.linalg.norm(np.asarray(rel, float) - goal)) <= allowance

    def _phase(self, task, rel) -> float | None:
        promp = self.promps.get(task)
        if rel is None or promp is None:
            return None
        return float(np.clip(promp.estimate_phase(rel), 0.0, 1.0))


def approach_axis(promp: ProMP) -> tuple[np.ndarray, np.ndarray, float] | None:
    """The learned goal (mean at k = 1), the unit direction the mean arrives in over the
    last ``APPROACH_SPAN`` of the phase, and the goal's standard deviation along it
    (metres); None where the mean does not move there.

    Where the demonstrations finish early and hold, that motion is the holding's drift, not
    the approach (for insertion it points 39 degrees from straight up; the gate is not
    applied there). The direction from where the mean was 3 cm from the goal, which is
    within 8 degrees of straight down for all three built-in tasks, was tried and is not
    used: it made the plier_strip gate refuse every true success of the ``background``
    condition (module docstring)."""
    ends = np.asarray(promp.mean([1.0 - APPROACH_SPAN, 1.0]), float)
    if ends.shape != (2, 3):
        return None
    step = ends[1] - ends[0]
    norm = float(np.linalg.norm(step))
    if not np.isfinite(norm) or norm < 1e-4:
        return None
    direction = step / norm
    cov = np.asarray(promp.cov([1.0]), float)[0]
    spread = float(np.sqrt(max(float(direction @ cov @ direction), 0.0)))
    return ends[1], direction, spread
