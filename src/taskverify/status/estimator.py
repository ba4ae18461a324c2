"""Runtime task status estimation: detector -> success or pose regression -> 3-D -> phase.

:meth:`TaskStatusEstimator.assess` follows the paper's Fig. 1: detect the task's object,
target and successful outcome in every camera; if success is verified above the threshold,
the task is a success; otherwise regress the object's and target's image-plane poses from
their detected crops, triangulate both from two cameras, and place the object on the task's
trajectory (phase k) with the ProMP. Two rules keep the success class from taking a held
object for the finished task (the hidden-object rule and the approach gate, see
:meth:`TaskStatusEstimator.assess`); they and the optional success verifier are the
departures from the paper described in ``docs/method.md``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from taskverify.errors import InputError
from taskverify.geometry import PinholeCamera, triangulate
from taskverify.geometry.target_memory import TargetMemory
from taskverify.motion import ProMP
from taskverify.status.loading import estimator_parts
from taskverify.tasks import TaskSpec, category_names
from taskverify.types import Detection, Pose2D, Role, Status, TaskStatus, check_image

APPROACH_SPAN = 0.15  # phase span whose mean motion is the demonstrations' final approach


class TaskStatusEstimator:
    """Assess a task's status from one frame per camera.

    A frame takes one way through :meth:`assess`: checked there, made into one float
    tensor by ``prepare``, which the detector and the regressor both take (neither checks
    it again); the detector's outputs are typed detections (task, role, box, score) from
    the start, and the regressor sees every camera's boxes in one call.

    Parameters
    ----------
    detector : callable
        ``detector(frames) -> list (per frame) of lists of Detection``, best score first,
        of every task's classes (:func:`taskverify.models.detector.detect_frames`);
        ``frames`` is what ``prepare`` made.
    regressor : callable
        ``regressor(frames, index (N,), boxes (N, 4) float32, labels (N,)) -> (N, 3)``
        poses ``x, y`` (pixels), ``theta`` (radians) of box i in ``frames[index[i]]``, the
        labels 1-based into ``class_names``
        (:func:`taskverify.models.regressor.regress_frames`).
    specs : dict task name -> TaskSpec
    cameras : dict task name -> dict camera name -> PinholeCamera
    promps : dict task name -> ProMP of the relative position (3-D, metres), optional
    success_threshold, detection_threshold : float
        In [0, 1]. A detection of the object or target below ``detection_threshold`` is
        ignored; success is claimed at a fused success score of ``success_threshold`` or
        more.
    static_target : bool
        Remember the resting target's image pose across calls (for guidance, where the
        target rests): the per-camera median of what was seen is used, also in a frame
        where the arm hides the target, and object and target are regressed independently.
        :meth:`reset` forgets (a new trial).
    hides_object : dict task name -> bool, optional
        Tasks whose finished state hides the object (a peg in its hole), as ``train``
        measures it (:func:`taskverify.status.hidden_object.success_object_scores`); see
        :meth:`_success_score`.
    approach_gate : bool
        Disbelieve a success claim whose object is short of the learned goal
        (:meth:`short_of_goal`).
    verifier : VerifierModel, optional
        The success verifier (:mod:`taskverify.models.verifier`): when given, it judges
        success from crops around the detected target, in place of the detector's success
        class and the hidden-object rule.
    class_names : sequence of str, optional
        The networks' classes ``"task/class"``, label k is ``class_names[k - 1]``;
        default: those of ``specs`` in order (:func:`taskverify.tasks.category_names`).
    prepare : callable, optional
        ``prepare(images) -> frames``: the networks' input made from the checked uint8
        (H, W, 3) frames, one float tensor (3, H, W) in [0, 1] per frame
        (:func:`taskverify.models.detector.frame_tensors`); default: the images as they
        are (for networks that take them so, such as test doubles).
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
        class_names: Sequence[str] | None = None,
        prepare: Callable[[list[np.ndarray]], Sequence[Any]] = list,
    ):
        self.detector = detector
        self.regressor = regressor
        self.prepare = prepare
        self.specs = dict(specs)
        names = category_names(list(self.specs.values())) if class_names is None else class_names
        self.class_names = list(names)
        index = {c: k + 1 for k, c in enumerate(self.class_names)}
        missing = [c for c in category_names(list(self.specs.values())) if c not in index]
        if missing:
            raise InputError(None, f"no network class for {missing}", "class_names")
        # the regressor's label of each task's roles (a merged task's object and target
        # share theirs): the class names are looked up here, once
        self._labels = {
            (t, role): index[f"{t}/{spec.classes[role]}"]
            for t, spec in self.specs.items()
            for role in Role
        }
        self.cameras = {t: dict(c) for t, c in cameras.items()}
        self.promps = dict(promps or {})
        self.success_threshold = float(success_threshold)
        self.detection_threshold = float(detection_threshold)
        self.static_target = bool(static_target)
        self.hides_object = {t: bool(v) for t, v in (hides_object or {}).items()}
        self.approach_gate = bool(approach_gate)
        self.verifier = verifier
        self._approach = {t: approach_axis(p) for t, p in self.promps.items()}
        self._targets = TargetMemory()

    def reset(self) -> None:
        """Forget the remembered target poses (``static_target``): a new scene."""
        self._targets.reset()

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

        Parameters
        ----------
        model_dir : path
            The model folder (``docs/formats.md``).
        device : str
            Torch device of the ``"torch"`` backend and the verifier (``"cpu"``, ``"cuda"``).
        backend : {"auto", "torch", "onnx"}
            ``"torch"`` runs the checkpoints with PyTorch on ``device``; ``"onnx"`` runs the
            graphs ``taskverify export MODEL_DIR --onnx`` wrote (``train`` writes them too)
            with onnxruntime on the CPU, the faster path there (see
            :mod:`taskverify.models.deploy`); ``"auto"`` takes ``"onnx"`` when ``device``
            is the CPU and the folder holds an export of its current weights, else
            ``"torch"``. Both give the same detections and poses within 1e-3 px.
        success_source : {"detector", "verifier"}, optional
            What judges success; default: the folder's ``success_source``, else
            ``"detector"`` (the paper's success class).
        **overrides
            Keyword arguments of the constructor, replacing the folder's values.

        Returns
        -------
        TaskStatusEstimator
            With ``backend`` and ``model_dir`` set.

        Raises
        ------
        InputError
            A missing or foreign folder, an unknown ``backend`` or ``success_source``, specs,
            classes or an export that do not match the manifest, a verifier without an
            output for one of the tasks.
        """
        root = Path(model_dir)
        parts, backend = estimator_parts(root, device, backend, success_source)
        est = cls(**{**parts, **overrides})
        est.backend = backend
        est.model_dir = root
        return est

    # ------------------------------------------------------------------ assess
    def assess(self, frames: Mapping[str, np.ndarray], task: str | None = None) -> TaskStatus:
        """The status of the scene seen in ``frames``.

        Parameters
        ----------
        frames : mapping camera name -> array (H, W, 3) uint8 RGB
            One frame per camera, each of its calibrated size.
        task : str, optional
            The task to assess; by default the one whose classes are detected most
            confidently (summed scores).

        Returns
        -------
        TaskStatus
            ``success`` when the success score reaches ``success_threshold`` and the claim
            is believed; else ``unknown`` when the object or the target has no image pose in
            any camera; else
            ``in_progress`` with the poses, the relative position (object minus target,
            metres, from two cameras) and the phase on the ProMP. A success carries the
            poses too where they were seen (a controller short of its goal may check the
            claim). ``success_probability`` is the score judged, None where the verifier
            saw no target.

        Raises
        ------
        InputError
            ``frames`` not a non-empty mapping, an unknown task or camera, or an image of
            the wrong shape, dtype or size.

        Notes
        -----
        The success score is the detector's (:meth:`_success_score`), or the verifier's
        probability on crops around the target when one is given. Two rules keep a held
        object from passing for the finished task (``docs/method.md``):

        * hidden object (``hides_object``, not for merged tasks): a separately detected
          object counts against success, except where the object is seen at the learned
          goal (:meth:`at_goal`, with ``approach_gate``): there the object class sees what
          sticks out of the target (a peg's top above its hole);
        * approach gate (``approach_gate``, tasks that do not hide the object, and every
          task with the verifier): a claim is not believed when the object is short of the
          learned goal (:meth:`short_of_goal`); the status is then ``in_progress``.
        """
        names, images = self._check_frames(frames, task)  # the one check of the frames
        tensors = self.prepare(images)  # one per frame, for both networks
        detections = dict(zip(names, self.detector(tensors), strict=True))
        task = task or self._most_likely_task(detections)
        spec = self.specs[task]
        per_cam = {c: self._task_detections(spec, d) for c, d in detections.items()}
        hides = self.hides_object.get(task, False) and not spec.merged  # the part is the target too
        obj, tgt, conf = self._regress_poses(spec, per_cam, tensors)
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
        from taskverify.geometry.windows import crop, target_window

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
            parts = sorted((d for d in dets if d.label is Role.OBJECT), key=lambda d: -d.score)
            if parts:
                return max(parts[:2], key=lambda d: d.center[1]).box
        else:
            tgts = [d for d in dets if d.label is Role.TARGET]
            if tgts:
                return max(tgts, key=lambda d: d.score).box
        succ = [d for d in dets if d.label is Role.SUCCESS and d.score >= self.detection_threshold]
        return max(succ, key=lambda d: d.score).box if succ else None

    # ------------------------------------------------------------------ steps
    def _check_frames(self, frames, task) -> tuple[list[str], list[np.ndarray]]:
        """The camera names and their images, each checked against its calibrated size:
        the only check a frame gets on its way through :meth:`assess`."""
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

    def _most_likely_task(self, detections: Mapping[str, list[Detection]]) -> str:
        """The task whose detections score most in sum (ties: the later name)."""
        scores = dict.fromkeys(self.specs, 0.0)
        for dets in detections.values():
            for d in dets:
                if d.task in scores:
                    scores[d.task] += d.score
        return max(scores, key=lambda t: (scores[t], t))

    def _task_detections(self, spec: TaskSpec, dets: list[Detection]) -> list[Detection]:
        """``spec``'s detections of one camera, in the detector's order: the success class's
        all, the object's and target's those of ``detection_threshold`` or more (a merged
        task's parts come as objects from the detector, told apart in _regress_poses)."""
        return [
            d
            for d in dets
            if d.task == spec.name
            and (d.label is Role.SUCCESS or d.score >= self.detection_threshold)
        ]

    def _success_score(self, per_cam: dict[str, list[Detection]], hides_object: bool) -> float:
        """The detector's success score in [0, 1], fused over the cameras.

        Per camera the best success-class detection, and their mean (a camera that sees no
        success gives 0), so every view must agree. With ``hides_object`` the score is
        ``min(s, 1 - o)``, ``o`` the object class's score fused the same way: success seen
        *and* no separate object. The success class alone takes an object held over or
        against its target for the finished task; the object class, trained never to see
        the hidden object as one, does not. Where the finished task leaves the object in
        view (pliers on a strip, a closed toolbox) the rule would refuse true successes, so
        it is only applied where ``train`` found the object hidden (``docs/method.md``).
        """
        if not per_cam:
            return 0.0

        def fused(role: Role) -> float:
            best = [
                max((d.score for d in ds if d.label is role), default=0.0)
                for ds in per_cam.values()
            ]
            return float(np.mean(best))

        success = fused(Role.SUCCESS)
        return min(success, 1.0 - fused(Role.OBJECT)) if hides_object else success

    def _regress_poses(
        self, spec: TaskSpec, per_cam: dict[str, list[Detection]], frames: Sequence[Any]
    ) -> tuple[dict[str, Pose2D], dict[str, Pose2D], float]:
        """Regress the object's and target's image poses in every camera that sees both.

        The best detection of each role is used; for a merged task (object and target share
        a class, the toolbox) of the two best part detections the one higher in the image
        (smaller y) is the object, held above its target. With ``static_target`` a camera
        that sees only one of them regresses it alone (the target's memory fills the gap).
        Every camera's boxes go to the regressor in one call; a camera whose poses are not
        all finite gives none. The poses found are attached to the detections used (in
        place in ``per_cam``).

        Parameters
        ----------
        spec : TaskSpec
        per_cam : dict camera name -> list of Detection
            In the order of ``frames``.
        frames : sequence
            What ``prepare`` made of the frames, one per camera.

        Returns
        -------
        obj_pose, tgt_pose : dict camera name -> Pose2D
        confidence : float
            Mean over the cameras of the lower of the two detection scores (0 for none).
        """
        asked: list[tuple[str, int, list[tuple[Detection, Role]]]] = []  # camera, frame, parts
        for i, (cam, dets) in enumerate(per_cam.items()):
            objs = sorted((d for d in dets if d.label is Role.OBJECT), key=lambda d: -d.score)
            tgts = sorted((d for d in dets if d.label is Role.TARGET), key=lambda d: -d.score)
            if spec.merged:
                pair = objs[:2]
                if len(pair) < 2:
                    continue
                pair.sort(key=lambda d: d.center[1])  # the held part is higher in the image
                asked.append((cam, i, [(pair[0], Role.OBJECT), (pair[1], Role.TARGET)]))
            elif self.static_target and bool(objs) != bool(tgts):
                # One of the two: regress it alone (the target's memory fills the gap).
                asked.append((cam, i, [(objs[0], Role.OBJECT) if objs else (tgts[0], Role.TARGET)]))
            elif objs and tgts:
                asked.append((cam, i, [(objs[0], Role.OBJECT), (tgts[0], Role.TARGET)]))
        parts = [(i, d, role) for _, i, ps in asked for d, role in ps]
        poses = np.zeros((0, 3))
        if parts:
            poses = np.asarray(
                self.regressor(
                    frames,
                    np.array([i for i, _, _ in parts], np.int64),
                    np.stack([d.box for _, d, _ in parts]).astype(np.float32),
                    np.array([self._labels[(spec.name, role)] for _, _, role in parts], np.int64),
                ),
                float,
            )
        obj_pose: dict[str, Pose2D] = {}
        tgt_pose: dict[str, Pose2D] = {}
        scores = []
        row = 0
        for cam, _, ps in asked:
            mine, row = poses[row : row + len(ps)], row + len(ps)
            if not np.all(np.isfinite(mine)):
                continue
            if len(ps) == 1:
                (d, role), pose = ps[0], Pose2D(*mine[0])
                (obj_pose if role is Role.OBJECT else tgt_pose)[cam] = pose
                scores.append(d.score)
                continue
            (o, _), (t, _) = ps
            obj_pose[cam], tgt_pose[cam] = Pose2D(*mine[0]), Pose2D(*mine[1])
            scores.append(min(o.score, t.score))
            dets = per_cam[cam]
            for k, d in enumerate(dets):  # attach the poses to the detections used
                if d is o:
                    dets[k] = Detection(d.task, Role.OBJECT, d.box, d.score, obj_pose[cam])
                elif d is t:
                    dets[k] = Detection(d.task, Role.TARGET, d.box, d.score, tgt_pose[cam])
        return obj_pose, tgt_pose, float(np.mean(scores)) if scores else 0.0

    def _remembered_targets(self, tgt: dict[str, Pose2D]) -> dict[str, Pose2D]:
        """Add this frame's target poses to the memory; the per-camera medians of it."""
        for cam, pose in tgt.items():
            self._targets.add(cam, pose.xy, pose.theta)
        return self._targets.poses()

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
        """Whether ``rel`` is short of the learned goal by more than the allowance.

        The learned goal is the ProMP's mean at k = 1; "short" is measured along the
        direction the demonstrations arrived in (:func:`approach_axis`); the allowance is the
        task's depth tolerance (``[success] depth``) plus the goal's standard deviation
        along that direction. The spread is there because instances differ in size and the
        regression in accuracy: at the depth tolerance alone, true successes of a novel
        instance would be refused (``docs/method.md``). The success class takes an object
        held over its target for the finished task; its triangulated height tells it apart.

        Parameters
        ----------
        task : str
        rel : array (3,) metres or None
            Object minus target.

        Returns
        -------
        bool
            False when it cannot tell (no relative position, no ProMP, no approach).
        """
        allowed = self._allowance(task)
        if rel is None or allowed is None:
            return False
        goal, direction, allowance = allowed
        return float(np.dot(goal - np.asarray(rel, float), direction)) > allowance

    def at_goal(self, task: str, rel: np.ndarray | None) -> bool:
        """Whether ``rel`` (object minus target, (3,) metres) is within the allowance of
        :meth:`short_of_goal` of the learned goal in every direction; False when it cannot
        tell."""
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
    """The direction of the demonstrations' final approach, for the approach gate.

    Returns
    -------
    tuple (goal, direction, spread) or None
        The learned goal (the mean at k = 1, (3,) metres), the unit direction (3,) the
        mean arrives in over the last ``APPROACH_SPAN`` of the phase, and the goal's
        standard deviation along it (metres); None where the mean does not move there.

    Notes
    -----
    Where the demonstrations finish early and hold (insertion), that motion is the holding's
    drift, not the approach; the gate is not applied to such tasks, which hide their object.
    The mean's final motion, not the direction from farther back, keeps the gate tolerant
    of a regression biased sideways (``docs/method.md``).
    """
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
