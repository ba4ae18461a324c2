"""Which tasks' finished state hides the object (a peg in its hole): the trained detector's
object-class score on the user's success captures, kept in the model folder's manifest
(``success_hides_object``) for the estimator."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from taskverify.dataset import Workspace
from taskverify.tasks import TaskSpec

HIDDEN_OBJECT_SCORE = 0.5  # below this on the success captures, success hides the object


def success_object_scores(
    detector, ws: Workspace, specs: Sequence[TaskSpec], batch: int = 8
) -> dict[str, float]:
    """Per task, the median object-class score of ``detector`` on its success captures.

    Every frame and camera of ``DIR/recordings/<task>/success/`` counts (the user's images
    of the finished task; no ground truth is read). A task without success captures, or
    whose object and target share a class (the toolbox's parts), is left out. The train
    stage (:mod:`taskverify.stages.train`) keeps, per task, whether this is below
    ``HIDDEN_OBJECT_SCORE``: the finished task then hides the object (a peg in its hole),
    and the estimator takes a separately detected object as evidence against success (see
    :mod:`taskverify.status.estimator`). The threshold separates the built-in tasks widely
    (``docs/results.md``).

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
