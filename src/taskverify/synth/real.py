"""The demonstration frames themselves as training images, labelled by extraction.

Synthetic composites vary what the demonstrations do not show; the demonstrations show what
the evaluation and the guided trials will look like (this table, these cameras, this light,
a hand on the object). Both go into the training set. Labels come from the extraction
stage only (``trajectories.json`` and ``cutouts.json``), never from ground truth:

* a part's box is its frame-0 cut-out's mask moved by the tracked pose (x, y, theta,
  scale) of that frame and camera: the *whole* part, also where the hand hides it, as the
  synthetic labels give the true centre of a partly hidden part;
* phases: a demonstration ends with the task done and held (the recording convention, see
  docs/own-cameras.md, "What to record"), so frames at phase
  >= ``SUCCESS_PHASE`` are labelled the *success* class (box: the union of the object's
  and the target's), frames at phase <= ``PROGRESS_PHASE`` the object and the target, and
  the frames in between, where the insertion happens and neither label is sure, are left
  out;
* a frame (camera) where the object or the target is lost is left out: an unlabelled part
  would teach the detector that it is background;
* success captures: their extracted success box, centre and angle.

Each sample keeps the generator's label format (see :mod:`taskverify.synth.generator`).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from taskverify.dataset import Episode, Workspace, read_json, safe_relpath
from taskverify.errors import InputError
from taskverify.geometry.angles import wrap_to_symmetry
from taskverify.synth.compose import Cutout, paste_matrix
from taskverify.synth.generator import Sample
from taskverify.synth.sources import TaskSources
from taskverify.tasks import TaskSpec

SUCCESS_PHASE = 0.85
PROGRESS_PHASE = 0.7
MIN_BOX_PX = 4.0


def pose_box(cut: Cutout, x: float, y: float, theta: float, scale: float, size) -> list | None:
    """The image box (xyxy, clipped to ``size`` = (W, H)) of ``cut`` placed at a pose.

    ``theta`` and ``scale`` are the pose's (as tracked); the cut-out is turned by
    ``theta - cut.theta`` and scaled by ``scale / cut.scale``, as the generator pastes it.
    None when less than ``MIN_BOX_PX`` of it is inside the image.
    """
    ys, xs = np.nonzero(cut.rgba[..., 3] > 127)
    if xs.size == 0:
        return None
    M = paste_matrix(cut, x, y, theta - cut.theta, scale / max(cut.scale, 1e-6))
    pts = np.stack([xs, ys], 1).astype(float)
    uv = pts @ M[:, :2].T + M[:, 2]
    W, H = size
    x0, y0 = np.clip(uv.min(0) - 0.5, 0, [W, H])
    x1, y1 = np.clip(uv.max(0) + 0.5, 0, [W, H])
    if x1 - x0 < MIN_BOX_PX or y1 - y0 < MIN_BOX_PX:
        return None
    return [float(x0), float(y0), float(x1), float(y1)]


def _frame0_cutouts(src: TaskSources) -> dict[tuple[str, str, str], Cutout]:
    """(episode, camera, role) -> the cut-out made from that demonstration's first frame."""
    out = {}
    for (role, cam), cuts in src.cutouts.items():
        for c in cuts:
            episode, frame = c.source
            if frame == 0 and episode:
                out.setdefault((episode, cam, role), c)
    return out


def real_samples(
    ws: Workspace, spec: TaskSpec, src: TaskSources, categories: list[str]
) -> Iterator[tuple[str, int, str, Sample]]:
    """``(episode, frame, camera, Sample)`` for each labelled demonstration frame and view.

    Learned instances only (as the rest of synthesis).
    """
    root = ws.extraction(spec.name)
    traj_path = root / "trajectories.json"
    traj = read_json(traj_path)
    learned = {i.name for i in spec.instances_in("learned")}
    cat = {
        role: categories.index(f"{spec.name}/{spec.classes[role]}") + 1
        for role in ("object", "target", "success")
    }
    cuts = _frame0_cutouts(src)
    order = spec.symmetry_order

    def label(role, box, center=None, theta=None, phase=None, inst="", cam=""):
        return {
            "category_id": cat[role],
            "role": role,
            "task": spec.name,
            "instance": inst,
            "phase": phase,
            "box": box,
            "center": center,
            "theta": theta,
            "visible_fraction": None,
            "camera": cam,
        }

    def learned_episodes(key: str):
        """(index, entry, instance, episode path, Episode) of the learned instances' entries."""
        for i, entry in enumerate(traj.get(key, [])):
            if entry.get("instance") in learned:
                rel = entry.get("episode", "")
                ep = Episode.load(safe_relpath(ws.root, rel, traj_path))
                yield i, entry, entry["instance"], rel, ep

    for _, demo, inst, rel, ep in learned_episodes("demos"):
        for fr in demo.get("frames", []):
            phase = fr.get("phase")
            if phase is None or PROGRESS_PHASE < phase < SUCCESS_PHASE:
                continue
            index = int(fr["index"])
            for cam, view in fr.get("views", {}).items():
                o, t = view.get("object"), view.get("target")
                if not o or not t or o.get("lost", True) or t.get("lost", True):
                    continue
                co, ct = cuts.get((rel, cam, "object")), cuts.get((rel, cam, "target"))
                if co is None or ct is None:
                    continue
                image = ep.image(index, cam)
                size = (image.shape[1], image.shape[0])
                bo = pose_box(co, o["x"], o["y"], o["theta"], o.get("scale", 1.0), size)
                bt = pose_box(ct, t["x"], t["y"], t["theta"], t.get("scale", 1.0), size)
                if bo is None or bt is None:
                    continue
                if phase >= SUCCESS_PHASE:
                    box = [
                        min(bo[0], bt[0]),
                        min(bo[1], bt[1]),
                        max(bo[2], bt[2]),
                        max(bo[3], bt[3]),
                    ]
                    center = [(box[0] + box[2]) / 2, (box[1] + box[3]) / 2]
                    theta = float(wrap_to_symmetry(t["theta"], order))
                    labels = [label("success", box, center, theta, 1.0, inst, cam)]
                else:
                    labels = [
                        label(
                            "object",
                            bo,
                            [float(o["x"]), float(o["y"])],
                            float(wrap_to_symmetry(o["theta"], order)),
                            float(phase),
                            inst,
                            cam,
                        ),
                        label(
                            "target",
                            bt,
                            [float(t["x"]), float(t["y"])],
                            float(wrap_to_symmetry(t["theta"], order)),
                            None,
                            inst,
                            cam,
                        ),
                    ]
                yield rel, index, cam, Sample(image, labels)
    for s, cap, inst, rel, ep in learned_episodes("success"):
        for fr in cap.get("frames", []):
            index = int(fr["index"])
            for cam, v in fr.get("views", {}).items():
                if not v or v.get("lost", True) or "box" not in v:
                    continue
                try:
                    box = [float(b) for b in v["box"]]
                    center = [float(c) for c in v["center"]]
                except (TypeError, ValueError, KeyError) as exc:
                    raise InputError(
                        traj_path, f"bad success view: {exc}", f"success[{s}]"
                    ) from exc
                if box[2] - box[0] < MIN_BOX_PX or box[3] - box[1] < MIN_BOX_PX:
                    continue
                theta = float(wrap_to_symmetry(v.get("theta", 0.0), order))
                lab = label("success", box, center, theta, 1.0, inst, cam)
                yield rel, index, cam, Sample(ep.image(index, cam), [lab])
