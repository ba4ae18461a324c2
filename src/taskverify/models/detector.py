"""The detector: one Faster R-CNN for every task's object, target and success classes.

torchvision's :class:`~torchvision.models.detection.FasterRCNN` does the method (RPN,
RoI pooling, box head, losses, post-processing); this module only supplies the parts it
has no version of: the two backbones the paper's set-up calls for, built to train from
scratch (no weights are ever downloaded), anchors sized for this data, RoI max-pooling
(:class:`RoIPool`, as the paper's network; torchvision pools with RoI-align only) and an
optional class-agnostic box predictor. The backbones (``small`` for the quick profile,
the paper's ``zf``) are in :mod:`taskverify.models.backbones`.

Class list: label 0 is the background and label ``k`` is ``class_names[k - 1]``, a name
``"task/class"`` (see :func:`detector_class_names`); :func:`class_roles` gives each label's
task and :class:`~taskverify.types.Role`, which the status estimator's detections carry.

Two ways in: :func:`detect` checks its images and returns dicts (for tools and training);
:func:`detect_frames` takes the float tensors of :func:`frame_tensors`, which the pose
regressor shares, trusts them (the estimator checked the frames) and returns
:class:`~taskverify.types.Detection` objects.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn
from torchvision.models.detection import FasterRCNN
from torchvision.models.detection.anchor_utils import AnchorGenerator
from torchvision.models.detection.faster_rcnn import FastRCNNPredictor, TwoMLPHead
from torchvision.models.detection.rpn import RPNHead
from torchvision.ops import MultiScaleRoIAlign, roi_pool

from taskverify.config import TrainConfig
from taskverify.errors import InputError
from taskverify.models.backbones import build_backbone, he_init, normal_init
from taskverify.types import IMAGE_HEIGHT, Detection, Role, check_image


def detector_class_names(specs: Iterable[Any]) -> list[str]:
    """The detector's classes: ``"task/class"`` for each spec's ``detector_classes``.

    Parameters
    ----------
    specs : iterable of TaskSpec
        In the order they should be numbered (label 1 is the first spec's first class).

    Returns
    -------
    list of str
        ``"task/class"``; label k is entry k - 1 (0 is the background).

    Raises
    ------
    InputError
        Two specs give the same class name (a task named twice).
    """
    names: list[str] = []
    for spec in specs:
        names += [f"{spec.name}/{c}" for c in spec.detector_classes]
    if len(set(names)) != len(names):
        raise InputError(None, f"duplicate detector classes {names}", "tasks")
    return names


def class_roles(class_names: Sequence[str], specs: Iterable[Any]) -> list[tuple[str, Role]]:
    """What each detector label is: entry k - 1 is label k's task and role.

    Parameters
    ----------
    class_names : sequence of str
        The detector's classes ``"task/class"`` (label k is ``class_names[k - 1]``).
    specs : iterable of TaskSpec
        The tasks the classes are of.

    Returns
    -------
    list of (task name, Role)
        A merged task's shared class (object and target are one class, the toolbox) is its
        ``Role.OBJECT``: which of two such parts is the target is decided per camera.

    Raises
    ------
    InputError
        A class of no task in ``specs``.
    """
    roles: dict[str, tuple[str, Role]] = {}
    for spec in specs:
        for role in Role:
            merged = spec.merged and role is Role.TARGET
            roles.setdefault(
                f"{spec.name}/{spec.classes[role]}", (spec.name, Role.OBJECT if merged else role)
            )
    missing = [c for c in class_names if c not in roles]
    if missing:
        raise InputError(None, f"detector classes {missing} are of none of the tasks", "tasks")
    return [roles[c] for c in class_names]


def _feature_scale(features: torch.Tensor, image_shapes: list[tuple[int, int]]) -> float:
    """Feature cells per input pixel, inferred as torchvision's poolers do: the power of two
    nearest to the feature map's height over the tallest image's."""
    height = max(s[0] for s in image_shapes)
    return 2.0 ** round(math.log2(features.shape[-2] / height))


class RoIPool(nn.Module):
    """Fast R-CNN's RoI max-pooling over one feature map, as FasterRCNN's ``box_roi_pool``.

    torchvision's Faster R-CNN pools with RoI-align only; the paper's (py-faster-rcnn's ZF
    net) used RoI max-pooling, whose backward pass on a CPU is about six times cheaper than
    RoI-align's at two samples per bin (the largest single cost of a quick-profile step).
    Wraps :func:`torchvision.ops.roi_pool`; the scale is inferred like
    :class:`~torchvision.ops.MultiScaleRoIAlign` does.

    Parameters
    ----------
    output_size : int
        Side of the pooled grid.
    """

    def __init__(self, output_size: int):
        super().__init__()
        self.output_size = int(output_size)

    def forward(
        self,
        features: dict[str, torch.Tensor],
        boxes: list[torch.Tensor],
        image_shapes: list[tuple[int, int]],
    ) -> torch.Tensor:
        """features {"0": (B, C, h, w)}, boxes per image (N_i, 4) -> (sum N_i, C, s, s)."""
        x = features["0"]
        return roi_pool(x, boxes, self.output_size, _feature_scale(x, image_shapes))


def _bin_weights(
    start: torch.Tensor, length: torch.Tensor, bins: int, samples: int, size: int
) -> torch.Tensor:
    """RoI-align's interpolation weights along one axis, averaged over each bin's samples.

    Parameters
    ----------
    start, length : tensors, shape (R,)
        The RoIs' start and length along the axis, in feature-map cells (``length`` >= 1).
    bins, samples : int
        Output bins and sampling points per bin.
    size : int
        The feature map's extent along the axis.

    Returns
    -------
    tensor, shape (R, bins, size)
        ``w[r, i, h]``: the weight of feature row ``h`` in bin ``i`` of RoI ``r``, with the
        bilinear interpolation and border rules of torchvision's CPU and CUDA kernels
        (a sample more than one cell outside the map counts as zero, one between -1 and 0
        or past the last cell is clamped to it).
    """
    dt, dev = start.dtype, start.device
    offs = (
        torch.arange(bins, device=dev, dtype=dt)[:, None]
        + (torch.arange(samples, device=dev, dtype=dt)[None, :] + 0.5) / samples
    )
    y = start[:, None, None] + (length / bins)[:, None, None] * offs  # (R, bins, samples)
    valid = ((y >= -1.0) & (y <= size)).to(dt) / samples
    y = y.clamp(min=0.0)
    low = y.floor().long()
    at_end = low >= size - 1
    low = low.clamp(max=size - 1)
    high = torch.where(at_end, low, low + 1)
    frac = torch.where(at_end, torch.zeros_like(y), y - low.to(dt))
    w = torch.zeros(start.shape[0], bins, size, device=dev, dtype=dt)
    w.scatter_add_(2, low, (1.0 - frac) * valid)
    w.scatter_add_(2, high, frac * valid)
    return w


def separable_roi_align(
    features: torch.Tensor,
    boxes: Sequence[torch.Tensor],
    output_size: int,
    spatial_scale: float,
    sampling_ratio: int,
) -> torch.Tensor:
    """:func:`torchvision.ops.roi_align` (``aligned=False``, ``sampling_ratio`` > 0) as two
    matrix products per image, for a faster backward pass.

    RoI-align's value in bin ``(i, j)`` is the mean of bilinear samples on a regular grid,
    and bilinear weights factor into a row and a column weight, so a RoI's pooled features
    are ``A_y F A_x^T`` with ``A_y`` (bins x H) and ``A_x`` (bins x W) the per-axis weights
    averaged over each bin's samples. torchvision's CPU backward scatters every sample's
    four weighted gradients one by one, a large share of a quick-profile training step;
    forward and backward through these products are several times faster and equal to
    torchvision's to 1e-5 (``benchmarks/bench_train.py``).
    The boxes carry no gradient (the RPN's proposals are detached), as in torchvision.

    Parameters
    ----------
    features : tensor, shape (B, C, H, W)
    boxes : sequence of B tensors, shape (N_b, 4)
        ``x1, y1, x2, y2`` in input-image pixels, per image.
    output_size : int
        Side of the pooled grid.
    spatial_scale : float
        Feature cells per input pixel.
    sampling_ratio : int
        Samples per bin along each axis (> 0).

    Returns
    -------
    tensor, shape (sum N_b, C, output_size, output_size)
    """
    if sampling_ratio <= 0:
        raise ValueError(f"sampling_ratio must be positive, got {sampling_ratio}")
    height, width = features.shape[-2:]
    out = []
    for b, bx in enumerate(boxes):
        with torch.no_grad():
            s = bx.detach().to(features.dtype) * spatial_scale
            ay = _bin_weights(
                s[:, 1], (s[:, 3] - s[:, 1]).clamp(min=1.0), output_size, sampling_ratio, height
            )
            ax = _bin_weights(
                s[:, 0], (s[:, 2] - s[:, 0]).clamp(min=1.0), output_size, sampling_ratio, width
            )
        rows = torch.einsum("chw,rjw->rchj", features[b], ax)
        out.append(torch.einsum("rih,rchj->rcij", ay, rows))
    return torch.cat(out)


class FastTrainRoIAlign(MultiScaleRoIAlign):
    """torchvision's single-map :class:`~torchvision.ops.MultiScaleRoIAlign`, computed by
    :func:`separable_roi_align` while training.

    The same function either way (to 1e-5); in evaluation, scripting and ONNX export it is
    torchvision's own module and kernel, so inference and the exported graph are unchanged.
    The scale is inferred as torchvision does (the nearest power of two of feature size
    over image size).
    """

    def __init__(self, output_size: int, sampling_ratio: int = 2):
        super().__init__(["0"], output_size=output_size, sampling_ratio=sampling_ratio)

    def forward(
        self,
        x: dict[str, torch.Tensor],
        boxes: list[torch.Tensor],
        image_shapes: list[tuple[int, int]],
    ) -> torch.Tensor:
        if not self.training or torch.jit.is_scripting() or torch.jit.is_tracing():
            return super().forward(x, boxes, image_shapes)
        feat = x["0"]
        scale = _feature_scale(feat, image_shapes)
        return separable_roi_align(feat, boxes, self.output_size[0], scale, self.sampling_ratio)


def build_roi_pool(kind: str, size: int) -> nn.Module:
    """``"pool"`` (:class:`RoIPool`) or ``"align"`` (RoI-align, 2 samples per bin axis;
    :class:`FastTrainRoIAlign`)."""
    if kind == "pool":
        return RoIPool(size)
    if kind == "align":
        return FastTrainRoIAlign(size, sampling_ratio=2)
    raise InputError(None, f"unknown RoI pooling {kind!r}; known: pool, align")


# ----------------------------------------------------------------------------- detector
def anchor_sizes(cfg: TrainConfig) -> tuple[float, ...]:
    """Anchor sizes in the network's internal pixels, from ``cfg.detector_object_sizes``.

    The object sizes are given in full-image pixels (at the paper's 320-pixel image
    height); torchvision resizes the shorter side to ``detector_min_size`` before the
    backbone, so the anchors shrink by the same factor.
    """
    scale = cfg.detector_min_size / IMAGE_HEIGHT
    return tuple(float(s) * scale for s in cfg.detector_object_sizes)


def build_detector(
    class_names: Sequence[str],
    cfg: TrainConfig | None = None,
    backbone: nn.Module | None = None,
    rpn_head: nn.Module | None = None,
    box_head: nn.Module | None = None,
    box_predictor: nn.Module | None = None,
) -> FasterRCNN:
    """Faster R-CNN over ``class_names`` (+ background), composed from injected parts.

    Parts not given are built from ``cfg``: the backbone ``cfg.detector_backbone``; one
    feature map with anchors of :func:`anchor_sizes` x ``cfg.detector_aspect_ratios``; an
    RPN head; a two-layer MLP box head of ``cfg.detector_head_dim`` on
    ``cfg.detector_roi_size`` squares pooled by ``cfg.detector_roi_pool``; the class/box
    predictor. The new heads are
    initialised as in the paper: hidden layers He (there is no pretrained model to take them
    from), output layers N(0, ``cfg.init_std``) (the box regression N(0, init_std / 10), as
    in py-faster-rcnn).

    Parameters
    ----------
    class_names : sequence of str
        Detector classes ``"task/class"``; label k is ``class_names[k - 1]``.
    cfg : TrainConfig, optional
    backbone : nn.Module, optional
        Must have an ``out_channels`` attribute and return one feature map.

    Returns
    -------
    FasterRCNN
        With attribute ``class_names`` (list of str). Inputs: list of (3, H, W) float
        images in [0, 1]; boxes in input pixels.
    """
    cfg = cfg or TrainConfig()
    names = list(class_names)
    if not names or len(set(names)) != len(names):
        raise InputError(None, f"need unique, non-empty class names, got {names}", "class_names")
    if backbone is None:
        backbone = build_backbone(cfg.detector_backbone, cfg.detector_widths)
    channels = int(backbone.out_channels)
    ratios = tuple(float(r) for r in cfg.detector_aspect_ratios)
    anchors = AnchorGenerator(sizes=(anchor_sizes(cfg),), aspect_ratios=(ratios,))
    if rpn_head is None:
        rpn_head = RPNHead(channels, anchors.num_anchors_per_location()[0])
        normal_init(rpn_head, cfg.init_std)
    roi = cfg.detector_roi_size
    if box_head is None:
        box_head = TwoMLPHead(channels * roi * roi, cfg.detector_head_dim)
        he_init(box_head)
    if box_predictor is None:
        box_predictor = FastRCNNPredictor(cfg.detector_head_dim, len(names) + 1)
        normal_init(box_predictor.cls_score, cfg.init_std)
        normal_init(box_predictor.bbox_pred, cfg.init_std / 10)
    model = FasterRCNN(
        backbone,
        num_classes=None,
        min_size=cfg.detector_min_size,
        max_size=cfg.detector_max_size,
        rpn_anchor_generator=anchors,
        rpn_head=rpn_head,
        rpn_pre_nms_top_n_train=cfg.detector_rpn_pre_nms,
        rpn_post_nms_top_n_train=cfg.detector_rpn_post_nms,
        rpn_pre_nms_top_n_test=cfg.detector_test_pre_nms,
        rpn_post_nms_top_n_test=cfg.detector_test_post_nms,
        box_head=box_head,
        box_predictor=box_predictor,
        box_batch_size_per_image=cfg.detector_rois_per_image,
        box_detections_per_img=50,
    )
    # FasterRCNN accepts only a MultiScaleRoIAlign as box_roi_pool; RoIPool has its interface.
    model.roi_heads.box_roi_pool = build_roi_pool(cfg.detector_roi_pool, roi)
    model.class_names = names
    return model


def frame_tensors(
    images: Sequence[np.ndarray], device: torch.device | str = "cpu"
) -> list[torch.Tensor]:
    """uint8 (H, W, 3) RGB arrays -> float (3, H, W) tensors in [0, 1] on ``device``.

    The one tensor of each frame that the detector (:func:`detect_frames`) and the pose
    regressor (:func:`~taskverify.models.regressor.regress_frames`) both take. The images
    are trusted (checked by the caller, :func:`images_to_tensors` checks).
    """
    return [
        torch.from_numpy(np.ascontiguousarray(im)).to(device).permute(2, 0, 1) / 255.0
        for im in images
    ]


def images_to_tensors(images: Sequence[np.ndarray], device: torch.device | str = "cpu"):
    """:func:`frame_tensors` of ``images`` once each is checked to be uint8 (H, W, 3) RGB."""
    return frame_tensors([check_image(im, f"images[{i}]") for i, im in enumerate(images)], device)


def _outputs(
    model: FasterRCNN, frames: Sequence[torch.Tensor], batch_size: int
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The detector's boxes (N, 4), labels (N,) and scores (N,) per frame, best first."""
    was_training = model.training
    model.eval()
    results = []
    try:
        for start in range(0, len(frames), batch_size):
            for out in model(list(frames[start : start + batch_size])):
                results.append(
                    (
                        out["boxes"].cpu().numpy(),
                        out["labels"].cpu().numpy(),
                        out["scores"].cpu().numpy(),
                    )
                )
    finally:
        model.train(was_training)
    return results


@torch.no_grad()
def detect(
    model: FasterRCNN,
    images: Sequence[np.ndarray],
    score_threshold: float = 0.05,
    batch_size: int = 8,
) -> list[list[dict[str, Any]]]:
    """Run the detector on RGB images.

    Parameters
    ----------
    model : FasterRCNN
        From :func:`build_detector` or :func:`taskverify.models.load_detector`.
    images : sequence of arrays, shape (H, W, 3), uint8 RGB
        Checked (an InputError names the first that is not).
    score_threshold : float
        Detections scoring below are dropped.
    batch_size : int

    Returns
    -------
    list (one per image) of lists of dicts, best score first, each with ``class_name``
    (``"task/class"``), ``task``, ``name`` (the class within the task), ``label``
    (1-based int), ``box`` (array (4,), xyxy pixels of the input image) and ``score``
    (float in [0, 1]).
    """
    device = next(model.parameters()).device
    results: list[list[dict[str, Any]]] = []
    for start in range(0, len(images), batch_size):
        batch = images_to_tensors(images[start : start + batch_size], device)
        for out in _outputs(model, batch, batch_size):
            results.append(detection_dicts(model.class_names, *out, score_threshold))
    return results


@torch.no_grad()
def detect_frames(
    model: FasterRCNN,
    frames: Sequence[torch.Tensor],
    roles: Sequence[tuple[str, Role]],
    score_threshold: float = 0.05,
    batch_size: int = 8,
) -> list[list[Detection]]:
    """Run the detector on frame tensors; typed detections.

    Parameters
    ----------
    model : FasterRCNN
    frames : sequence of tensors (3, H, W) float in [0, 1]
        As :func:`frame_tensors` makes them; trusted.
    roles : sequence of (task, Role)
        Every label's (:func:`class_roles`).
    score_threshold : float
    batch_size : int

    Returns
    -------
    list (one per frame) of lists of Detection, best score first (:func:`typed_detections`).
    """
    return [
        typed_detections(roles, *out, score_threshold)
        for out in _outputs(model, frames, batch_size)
    ]


def typed_detections(
    roles: Sequence[tuple[str, Role]],
    boxes: np.ndarray,
    labels: np.ndarray,
    scores: np.ndarray,
    score_threshold: float,
) -> list[Detection]:
    """One frame's detector outputs as :class:`~taskverify.types.Detection` objects (those
    scoring >= ``score_threshold``, the score clipped to [0, 1]), in the order given.

    ``labels`` are 1-based; ``roles[k - 1]`` is label k's task and role (:func:`class_roles`).
    """
    dets = []
    for box, label, score in zip(boxes, labels, scores, strict=True):
        if score < score_threshold:
            continue
        task, role = roles[int(label) - 1]
        dets.append(
            Detection(task, role, np.asarray(box, np.float64), float(np.clip(score, 0.0, 1.0)))
        )
    return dets


def detection_dicts(
    class_names: Sequence[str],
    boxes: np.ndarray,
    labels: np.ndarray,
    scores: np.ndarray,
    score_threshold: float,
) -> list[dict[str, Any]]:
    """One image's detector outputs as :func:`detect`'s dicts (those >= ``score_threshold``)."""
    dets = []
    for box, label, score in zip(boxes, labels, scores, strict=True):
        if score < score_threshold:
            continue
        cname = class_names[int(label) - 1]
        task, _, name = cname.rpartition("/")
        dets.append(
            {
                "class_name": cname,
                "task": task,
                "name": name,
                "label": int(label),
                "box": np.asarray(box, np.float64),
                "score": float(score),
            }
        )
    return dets
