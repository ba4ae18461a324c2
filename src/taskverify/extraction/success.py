"""The completed assembly located in every success capture of an instance: the
``success`` entries of ``trajectories.json`` (the format is in :mod:`taskverify.extraction`)."""

from __future__ import annotations

import zlib
from typing import Any

import numpy as np

from taskverify.config import ExtractConfig
from taskverify.dataset import Episode
from taskverify.errors import InputError
from taskverify.extraction.cutouts import CutoutCollector, mask_box, warped_mask_inside
from taskverify.extraction.features import compute_features
from taskverify.extraction.labels import label_masks
from taskverify.extraction.model import learn_model
from taskverify.extraction.pose import estimate_pose
from taskverify.extraction.settings import feature_params, model_params, search_params
from taskverify.tasks.spec import TaskSpec


def extract_success(
    episodes: list[Episode],
    cameras: dict,
    spec: TaskSpec,
    cfg: ExtractConfig,
    cutouts: CutoutCollector | None = None,
    progress=None,
) -> list[dict[str, Any]]:
    """Locate the completed assembly in every success capture of one instance.

    The appearance model of the assembly (per camera) is learned from the first frame of
    the first capture, with the union of the object and target masks as its mask; every
    frame of every capture is then searched over the whole image.

    Parameters
    ----------
    episodes : list of Episode
        The success captures of one instance; the first frame of the first carries the
        object and target masks.
    cameras : dict name -> PinholeCamera
    spec : TaskSpec
    cfg : ExtractConfig
    cutouts : optional
        Where the assembly's cut-outs (the model view, confidently found frames) go.
    progress : tqdm-like, optional
        Updated once per camera-frame.

    Returns
    -------
    list of dict
        One ``trajectories.json`` ``success`` entry per capture (with ``"_ep"``, its
        Episode, for the caller to turn into a path).

    Raises
    ------
    InputError
        A missing or unusable mask in the model view.
    """
    if not episodes:
        return []
    first = episodes[0]
    cams = [c for c in first.cameras if c in cameras]
    fp, mp, sp = feature_params(cfg), model_params(cfg), search_params(cfg)
    rng = np.random.default_rng([cfg.seed, zlib.crc32(b"success/" + first.instance.encode())])
    order = spec.symmetry_order
    models = {}
    for cam in cams:
        image0 = first.image(0, cam)
        masks = label_masks(first, cam, 0)
        union = masks["object"] | masks["target"]
        try:
            models[cam] = learn_model(image0, union, order, mp, fp, rng)
        except InputError as exc:
            raise InputError(
                first.path, f"success assembly in camera {cam!r}: {exc.problem}", "masks"
            ) from exc
        if cutouts is not None:
            cutouts.add(
                first.instance,
                cam,
                "success",
                image0,
                union,
                models[cam].center,
                models[cam].theta0,
                first,
                0,
            )
    out = []
    budget = cfg.cutouts_per_demo
    for ep in episodes:
        frames = []
        for i in range(len(ep)):
            v = {}
            for cam in cams:
                image = ep.image(i, cam)
                model = models[cam]
                est = estimate_pose(model, compute_features(image, fp), sp, rng, cfg.lost_score)
                m = model.warped_mask(est.pose, (image.shape[1], image.shape[0]))
                v[cam] = {
                    "box": mask_box(m),
                    "center": [float(est.pose[0]), float(est.pose[1])],
                    "theta": float(est.theta),
                    "score": float(est.score),
                    "lost": bool(est.lost or not m.any()),
                }
                if (
                    cutouts is not None
                    and budget > 0
                    and (ep is not first or i > 0)
                    and est.score >= cfg.cutout_min_score
                ):
                    mm = warped_mask_inside(model, est.pose, (image.shape[1], image.shape[0]))
                    if mm is not None and cutouts.count[(ep.instance, cam, "success")] <= budget:
                        cutouts.add(
                            ep.instance, cam, "success", image, mm, est.pose[:2], est.theta, ep, i
                        )
                if progress is not None:
                    progress.update(1)
            frames.append({"index": int(ep.frames[i].get("index", i)), "views": v})
        out.append({"episode": None, "instance": ep.instance, "frames": frames, "_ep": ep})
    return out
