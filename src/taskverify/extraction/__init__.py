"""Trajectory extraction (paper II-A/B): appearance models learned from one view,
probabilistic appearance-based pose estimation (PAPE) and tracking in the image plane,
triangulated 3-D trajectories of the object relative to the target, and the location of
the completed task in the success captures.

The stage that runs it over a workspace is :mod:`taskverify.stages.extract`
(``taskverify extract DIR [--task NAME] [--workers N]``).

Pieces, in the order the method uses them: :mod:`.labels` (the user's annotation: label
masks, labelled centres), :mod:`.features` (edge, gradient and colour densities of an
image), :mod:`.model` (the appearance model from an image and a mask, or a box refined by
GrabCut: :func:`mask_from_box`), :mod:`.pose` (the search in one image: modes, the
estimate) with its steps :mod:`.hough` (proposals), :mod:`.scoring` (pose geometry, kernel
correlation score) and :mod:`.annealing` (refinement, covariance), :mod:`.tracking`
(particle filter), :mod:`.trajectory` (triangulation, outliers, yaw, phase),
:mod:`.demos` (a demonstration tracked in every camera and triangulated), :mod:`.success`
(the completed assembly in the success captures), :mod:`.cutouts` (the parts cut out for
synthesis), :mod:`.settings` (the config as each piece's parameters), :mod:`.accuracy`
(the only reader of ground truth).

What the user gives
-------------------
Images only, plus one annotation: the mask of object and target in frame 0 of each
demonstration (the model view; label values from the episode's ``mask_labels``) and of
the completed assembly (union of the object and target masks) in frame 0 of the first
success capture of each instance. Nothing else from the masks or the ``truth`` of a
recording is read, except by :mod:`.accuracy` to measure the result.

Output format (``DIR/extraction/<task>/``)
-----------------------------------------
All files are written atomically; ``DIR/extraction/done-<task>.json`` records the
``config_hash(cfg.extract)`` they were made with, and a re-run with the same config skips.

``cutouts/<instance>/<camera>_<role>_<n>.png``
    RGBA PNG (alpha = mask, 0 or 255) cropped to the mask's box; ``role`` is ``object``,
    ``target`` or ``success``. ``n = 0`` is the model view (its own mask); ``n >= 1`` come
    from confidently tracked frames (score >= ``cutout_min_score``), with the model mask
    warped to the estimated pose.

``cutouts.json``
    A list of ``{"instance", "camera", "role", "file" (relative to this folder),
    "center": [x, y] (the part's centre in crop pixels), "theta" (image angle of its
    principal axis, radians, wrapped to the task's symmetry order), "source":
    {"episode": path relative to the workspace, "frame": i}, "box": [x0, y0, x1, y1]}``.
    ``box`` is the crop in the source frame with pixel-edge bounds: crop pixel ``(0, 0)``
    is source pixel ``(x0 + 0.5, y0 + 0.5)``, so the centre in the source frame is
    ``center + [x0 + 0.5, y0 + 0.5]``.

``trajectories.json``
    ::

        {"task", "symmetry_order", "cameras": [names],
         "demos": [{"episode" (relative to the workspace), "instance",
                    "frames": [{"index", "time" (s), "phase" (k in [0, 1], by time),
                                "views": {cam: {"object": {"x", "y", "theta", "scale",
                                                           "score", "lost"},
                                                "target": {...}}},
                                "object_position": [x, y, z] | null,
                                "target_position": [x, y, z] | null,
                                "relative_position": [dx, dy, dz] | null,
                                "relative_yaw": float | null}]}],
         "success": [{"episode", "instance",
                      "frames": [{"index", "views": {cam: {"box", "center", "theta",
                                                            "score", "lost"}}}]}]}

    ``x, y`` (pixels) is where the part's labelled centre lands (the image of its visual
    hull's centroid for the held object, the centroid of its model-view mask for the target;
    :func:`.labels.labelled_centres`); ``theta`` radians as in :mod:`taskverify.types`;
    ``scale`` relative to the model view; ``score`` the detection score normalised by the
    model's self-match (1 is perfect); ``lost`` when ``score < lost_score`` (the pose is
    then not to be trusted).
    Positions are metres in the world frame: the part's *anchor*, the 3-D point its
    model-view centres agree on best, carried by each camera's estimated image transform
    and triangulated from the cameras that did not lose the part
    (:func:`.trajectory.anchor_track`); null where fewer than two did, where the views
    disagree by more than ``max_reprojection_px`` or where the point jumps more than
    ``max_jump_m`` from its neighbours. ``relative_position`` is object minus target.
    ``relative_yaw`` is the yaw (about world z) of the object's 3-D principal axis minus
    the target's, wrapped to the symmetry order, null while either axis is within 30
    degrees of vertical (its yaw is then undefined) or the cameras do not fix it. In
    ``success``, ``box`` is the ``xyxy`` box of the assembly's model mask moved to the
    found pose (null if it falls outside the image).

``accuracy.json`` (only where the recordings carry ground truth)
    ``{"<task>": {"position_px", "orientation_rad", "relative_position_mm" (medians),
    "lost_fraction", "frames_per_s", ...}}``; see :func:`.accuracy.task_accuracy`.
"""

from taskverify.extraction.demos import extract_demo
from taskverify.extraction.features import FeatureParams, ImageFeatures, compute_features
from taskverify.extraction.hough import hough_proposals
from taskverify.extraction.model import (
    AppearanceModel,
    ModelParams,
    learn_model,
    mask_from_box,
    principal_axis,
)
from taskverify.extraction.pose import Mode, PoseEstimate, SearchParams, estimate_pose
from taskverify.extraction.scoring import score_poses
from taskverify.extraction.success import extract_success
from taskverify.extraction.tracking import PoseTracker, TrackParams, track_sequence

__all__ = [
    "AppearanceModel",
    "FeatureParams",
    "ImageFeatures",
    "Mode",
    "ModelParams",
    "PoseEstimate",
    "PoseTracker",
    "SearchParams",
    "TrackParams",
    "compute_features",
    "estimate_pose",
    "extract_demo",
    "extract_success",
    "hough_proposals",
    "learn_model",
    "mask_from_box",
    "principal_axis",
    "score_poses",
    "track_sequence",
]
