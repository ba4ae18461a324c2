"""The pose regressor: box crop + class one-hot -> the object's x, y and theta.

As in the paper (II-A): the image is cropped to a box (jittered true boxes in training,
detected boxes at inference) and resized to ``crop x crop``; a conv net (AlexNet-like, five
conv layers, in the paper profile; a small one in the quick profile) gives pooled features,
the class one-hot is concatenated to them and three fully connected layers regress the pose.

Output coding (the network's four outputs), see :func:`encode_pose` / :func:`decode_pose`:

* ``(u, v)``: the object centre minus the crop window's centre, divided by the window's
  width and height (the window is the box, or a square around it, see
  :func:`crop_windows`). A window-relative offset is what a crop can see; decoding gives
  full-image pixels.
* ``(c, s) ~ (cos n theta, sin n theta)`` with n the class's symmetry order: angles equal
  modulo ``2 pi / n`` map to the same point, so the target has no wrap discontinuity.

Cropping uses :func:`torchvision.ops.roi_align` with ``aligned=False``, whose sampling
grid puts pixel i's value at coordinate i, which is taskverify's pixel-centre convention
(docs/design.md §5), so a box crops exactly the pixels it names.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn
from torchvision.ops import Conv2dNormActivation, roi_align

from taskverify.config import TrainConfig
from taskverify.errors import InputError
from taskverify.geometry.angles import wrap_to_symmetry
from taskverify.models.losses import angle_from_vector, angle_vector
from taskverify.types import check_image

BACKBONES = ("small", "alexnet")
_MEAN = (0.485, 0.456, 0.406)  # ImageNet statistics, as torchvision's detection transform
_STD = (0.229, 0.224, 0.225)


def class_symmetry_orders(specs: Sequence[Any]) -> dict[str, int]:
    """``"task/class" -> symmetry order`` of every detector class of ``specs``.

    A task spec declares one order, that of its object's in-plane angle; its target and
    success classes share it (the angle of an assembly is the object's).

    Parameters
    ----------
    specs : sequence of TaskSpec

    Returns
    -------
    dict str -> int
        Order n >= 1: the class's angle is defined modulo 2 pi / n.
    """
    return {f"{s.name}/{c}": int(s.symmetry_order) for s in specs for c in s.detector_classes}


# ----------------------------------------------------------------------------- coding
def encode_pose(
    boxes: torch.Tensor, centers: torch.Tensor, thetas: torch.Tensor, orders: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Regression targets of true poses relative to boxes.

    Parameters
    ----------
    boxes : tensor, shape (B, 4), xyxy pixels
    centers : tensor, shape (B, 2), pixels
    thetas : tensor, shape (B,), radians
    orders : tensor, shape (B,), symmetry orders

    Returns
    -------
    offset : tensor, shape (B, 2)
        ``((x - box_cx) / box_w, (y - box_cy) / box_h)``.
    vec : tensor, shape (B, 2)
        ``(cos n theta, sin n theta)``.
    """
    ctr, size = _box_center_size(boxes)
    return (centers - ctr) / size, angle_vector(thetas, orders)


def decode_pose(
    boxes: torch.Tensor, raw: torch.Tensor, orders: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Network outputs -> poses in the full image.

    Parameters
    ----------
    boxes : tensor, shape (B, 4), xyxy pixels (the boxes the crops were taken from)
    raw : tensor, shape (B, 4): ``(u, v, c, s)``
    orders : tensor, shape (B,)

    Returns
    -------
    xy : tensor, shape (B, 2), pixels
    theta : tensor, shape (B,), radians in ``[-pi / n, pi / n]``
    """
    ctr, size = _box_center_size(boxes)
    return ctr + raw[:, :2] * size, angle_from_vector(raw[:, 2:], orders)


def _box_center_size(boxes: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    ctr = (boxes[:, :2] + boxes[:, 2:]) / 2.0
    size = (boxes[:, 2:] - boxes[:, :2]).clamp(min=1.0)
    return ctr, size


def jitter_boxes(
    boxes: np.ndarray,
    rng: np.random.Generator,
    shift: float,
    scale: float,
    image_size: tuple[int, int],
) -> np.ndarray:
    """Randomly shift and rescale boxes, as a detector's boxes are off the truth.

    Parameters
    ----------
    boxes : array, shape (N, 4), xyxy pixels
    rng : numpy Generator
    shift : float
        Centre shift, uniform in ``+- shift`` times the box width (x) and height (y).
    scale : float
        Width and height each multiplied by ``exp(U(-log(1 + scale), log(1 + scale)))``.
    image_size : (width, height)
        The result is clipped to the image and at least 2 px wide and high.

    Returns
    -------
    array, shape (N, 4), float32
    """
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    n = len(boxes)
    ctr = (boxes[:, :2] + boxes[:, 2:]) / 2
    size = np.maximum(boxes[:, 2:] - boxes[:, :2], 1.0)
    ctr = ctr + rng.uniform(-shift, shift, (n, 2)) * size
    size = size * np.exp(rng.uniform(-np.log1p(scale), np.log1p(scale), (n, 2)))
    out = np.concatenate([ctr - size / 2, ctr + size / 2], axis=1)
    w, h = image_size
    out[:, [0, 2]] = out[:, [0, 2]].clip(0, w - 1)
    out[:, [1, 3]] = out[:, [1, 3]].clip(0, h - 1)
    out[:, 2:] = np.maximum(out[:, 2:], out[:, :2] + 2.0)
    return out.astype(np.float32)


def crop_windows(boxes: torch.Tensor, square: bool = True, context: float = 0.1) -> torch.Tensor:
    """The image windows the regressor crops for ``boxes`` (B, 4) xyxy -> (B, 4) xyxy.

    ``square``: a square centred on the box, of side the box's longer side x
    ``(1 + context)``, so the crop keeps the object's aspect and orientation (a box
    stretched to a square shows a peg that fills it the same way at any angle). Otherwise
    the box grown by ``context`` on each axis (``context = 0``: the box itself, the paper's
    crop). Windows may reach past the image; RoI-align reads zeros there.
    """
    ctr = (boxes[:, :2] + boxes[:, 2:]) / 2.0
    size = (boxes[:, 2:] - boxes[:, :2]).clamp(min=1.0)
    if square:
        size = size.max(dim=1, keepdim=True).values.expand(-1, 2)
    half = size * (1.0 + context) / 2.0
    return torch.cat([ctr - half, ctr + half], dim=1)


def crop_boxes(image: torch.Tensor, boxes: torch.Tensor, size: int) -> torch.Tensor:
    """Crop and resize boxes of one image with bilinear RoI-align (:func:`crop_frames`).

    Parameters
    ----------
    image : tensor, shape (3, H, W), float
    boxes : tensor, shape (N, 4), xyxy pixels (pixel centres at integers)
    size : int
        Output side, pixels.

    Returns
    -------
    tensor, shape (N, 3, size, size)
    """
    index = torch.zeros(len(boxes), dtype=torch.int64, device=boxes.device)
    return crop_frames(image[None], boxes, index, size)


def crop_frames(
    images: torch.Tensor, boxes: torch.Tensor, index: torch.Tensor, size: int
) -> torch.Tensor:
    """Crop and resize boxes of a batch of images with bilinear RoI-align.

    Parameters
    ----------
    images : tensor, shape (B, 3, H, W), float
    boxes : tensor, shape (N, 4), xyxy pixels (pixel centres at integers)
    index : tensor, shape (N,), int
        The image of each box.
    size : int
        Output side, pixels.

    Returns
    -------
    tensor, shape (N, 3, size, size)
    """
    rois = torch.cat([index[:, None].to(images.dtype), boxes.to(images.dtype)], dim=1)
    return roi_align(
        images,
        rois,
        output_size=size,
        spatial_scale=1.0,
        sampling_ratio=-1,  # adaptive: about one sample per input pixel (antialiased)
        aligned=False,  # see the module docstring
    )


# ----------------------------------------------------------------------------- networks
class SmallRegressorFeatures(nn.Module):
    """Five 3x3 conv + GroupNorm + ReLU layers, max-pooled after 1, 2, 4 and 5.

    The quick profile's stand-in for AlexNet's conv layers. Shapes: input (B, 3, S, S),
    output (B, widths[-1], S / 16, S / 16); ``out_features`` is its flattened size.
    """

    def __init__(self, crop: int = 64, widths: Sequence[int] = (24, 48, 64, 96, 128)):
        super().__init__()
        if crop % 16:
            raise InputError(None, f"the small regressor needs a crop divisible by 16, got {crop}")
        layers, c_in = [], 3
        for i, w in enumerate(widths):
            layers.append(Conv2dNormActivation(c_in, w, 3, norm_layer=lambda c: nn.GroupNorm(8, c)))
            if i in (0, 1, 3, 4):
                layers.append(nn.MaxPool2d(2))
            c_in = w
        self.body = nn.Sequential(*layers)
        self.out_features = int(widths[-1]) * (crop // 16) ** 2

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x)


def alexnet_features(crop: int = 227) -> tuple[nn.Module, int]:
    """torchvision's AlexNet conv layers and last pooling (5 conv, 3 max-pools), untrained.

    Returns the module (input (B, 3, crop, crop), output (B, 256, 6, 6) for crop 227)
    and its flattened output size.
    """
    from torchvision.models import alexnet

    net = alexnet(weights=None)
    features = nn.Sequential(net.features, net.avgpool)  # avgpool: adaptive, to 6 x 6
    return features, 256 * 6 * 6


class PoseRegressor(nn.Module):
    """Crops + class labels -> ``(u, v, c, s)`` (see the module docstring for the coding).

    Parameters
    ----------
    class_names : sequence of str
        Detector classes; label k is ``class_names[k - 1]``.
    symmetry_orders : mapping str -> int
        Symmetry order of every class.
    features : nn.Module
        Conv layers; output (B, C, h, w) with ``C * h * w == feature_dim``.
    feature_dim : int
    crop : int
        Input side, pixels.
    head_dim : int
        Width of the two hidden fully connected layers.
    square_crop, crop_context : bool, float
        The window cropped around each box (:func:`crop_windows`).
    dropout : float
        Dropout before each hidden layer's output (AlexNet's 0.5 in the paper profile).
    init_std : float
        N(0, init_std) for the output layer; the hidden layers are He-initialised.
    mirror_average : bool
        In eval mode, run each crop and its left-right mirror image and average the two
        poses (the mirror's one mirrored back: ``u -> -u`` and ``theta -> pi - theta``):
        a regressor that turns a part the same way in both images, a bias of its
        one-sided training views, is cancelled; what it sees alike in both is kept
        (:meth:`mirror_back`). Training runs the crops as given.
    """

    def __init__(
        self,
        class_names: Sequence[str],
        symmetry_orders: Mapping[str, int],
        features: nn.Module,
        feature_dim: int,
        crop: int,
        head_dim: int = 256,
        dropout: float = 0.0,
        init_std: float = 0.01,
        square_crop: bool = True,
        crop_context: float = 0.1,
        mirror_average: bool = False,
    ):
        super().__init__()
        self.mirror_average = bool(mirror_average)
        self.square_crop = bool(square_crop)
        self.crop_context = float(crop_context)
        if not (math.isfinite(self.crop_context) and 0.0 <= self.crop_context <= 3.0):
            raise InputError(
                None, f"crop context must be in [0, 3], got {crop_context}", "crop_context"
            )
        self.class_names = list(class_names)
        missing = [c for c in self.class_names if c not in symmetry_orders]
        if missing:
            raise InputError(None, f"no symmetry order for classes {missing}", "symmetry_orders")
        self.symmetry_orders = {c: int(symmetry_orders[c]) for c in self.class_names}
        if any(n < 1 for n in self.symmetry_orders.values()):
            raise InputError(None, f"orders must be >= 1: {self.symmetry_orders}")
        self.crop = int(crop)
        self.features = features
        k = len(self.class_names)
        self.head = nn.Sequential(
            nn.Linear(feature_dim + k, head_dim),
            nn.ReLU(inplace=True),
            nn.Dropout(dropout),
            nn.Linear(head_dim, head_dim),
            nn.ReLU(inplace=True),
            nn.Dropout(dropout),
            nn.Linear(head_dim, 4),
        )
        for m in self.modules():
            if isinstance(m, nn.Conv2d | nn.Linear):
                nn.init.kaiming_normal_(m.weight, mode="fan_in", nonlinearity="relu")
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
        nn.init.normal_(self.head[-1].weight, std=init_std)
        orders = [self.symmetry_orders[c] for c in self.class_names]
        self.register_buffer("orders", torch.tensor(orders, dtype=torch.int64), persistent=False)
        self.register_buffer("mean", torch.tensor(_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_STD).view(1, 3, 1, 1), persistent=False)

    def windows(self, boxes: torch.Tensor) -> torch.Tensor:
        """The windows this network crops for ``boxes`` (:func:`crop_windows`)."""
        return crop_windows(boxes, self.square_crop, self.crop_context)

    def crops(self, image: torch.Tensor, boxes: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The network's input for ``boxes`` (N, 4) of ``image`` (3, H, W) float in [0, 1]:
        crops (N, 3, crop, crop) and their windows (N, 4), which decode the outputs."""
        win = self.windows(boxes)
        return crop_boxes(image, win, self.crop), win

    def label_orders(self, labels: torch.Tensor) -> torch.Tensor:
        """Symmetry orders of 1-based ``labels``, shape (B,)."""
        return self.orders[labels - 1]

    def forward(self, crops: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """crops (B, 3, crop, crop) float in [0, 1], labels (B,) 1-based -> (B, 4)."""
        if self.training or not self.mirror_average:
            return self._raw(crops, labels)
        n = crops.shape[0]
        raw = self._raw(torch.cat([crops, crops.flip(-1)]), torch.cat([labels, labels]))
        return 0.5 * (raw[:n] + self.mirror_back(raw[n:], self.label_orders(labels)))

    @staticmethod
    def mirror_back(raw: torch.Tensor, orders: torch.Tensor) -> torch.Tensor:
        """Outputs ``(u, v, c, s)`` for a left-right mirrored crop -> those for the crop.

        Mirroring takes the offset ``u`` to ``-u`` and theta to ``pi - theta``, so the
        angle vector ``(cos n theta, sin n theta)`` to ``((-1)^n c, -(-1)^n s)``; the same
        map takes them back.
        """
        sign = 1.0 - 2.0 * (orders % 2).to(raw.dtype)  # (-1)^n
        return torch.stack([-raw[:, 0], raw[:, 1], sign * raw[:, 2], -sign * raw[:, 3]], 1)

    def _raw(self, crops: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        x = self.features((crops - self.mean) / self.std).flatten(1)
        onehot = nn.functional.one_hot(labels - 1, len(self.class_names)).to(x.dtype)
        return self.head(torch.cat([x, onehot], dim=1))


def build_regressor(
    class_names: Sequence[str],
    symmetry_orders: Mapping[str, int],
    cfg: TrainConfig | None = None,
    features: nn.Module | None = None,
    feature_dim: int | None = None,
) -> PoseRegressor:
    """A :class:`PoseRegressor` with ``cfg.regressor_backbone`` features unless given.

    Parameters
    ----------
    class_names : sequence of str
        Detector classes ``"task/class"``; label k is ``class_names[k - 1]``.
    symmetry_orders : mapping class name -> int
        Every class's in-plane symmetry order (:func:`class_symmetry_orders`).
    cfg : TrainConfig, optional
        Crop side, head width, crop shape and mirror averaging (default: the quick
        profile's).
    features : nn.Module, optional
        A feature extractor of crops (B, 3, crop, crop) in [0, 1] to use instead.
    feature_dim : int, optional
        Its flattened output size (measured on a zero crop if not given).

    Returns
    -------
    PoseRegressor
        Freshly initialised.

    Raises
    ------
    InputError
        An unknown ``cfg.regressor_backbone``.
    """
    cfg = cfg or TrainConfig()
    crop = cfg.regressor_crop
    dropout = 0.0
    if features is None:
        if cfg.regressor_backbone == "small":
            features = SmallRegressorFeatures(crop)
            feature_dim = features.out_features
        elif cfg.regressor_backbone == "alexnet":
            features, feature_dim = alexnet_features(crop)
            dropout = 0.5
        else:
            raise InputError(
                None,
                f"unknown regressor backbone {cfg.regressor_backbone!r}; known: {BACKBONES}",
            )
    if feature_dim is None:
        with torch.no_grad():
            feature_dim = int(features(torch.zeros(1, 3, crop, crop)).flatten(1).shape[1])
    return PoseRegressor(
        class_names,
        symmetry_orders,
        features,
        feature_dim,
        crop,
        head_dim=cfg.regressor_head_dim,
        dropout=dropout,
        init_std=cfg.init_std,
        square_crop=cfg.regressor_square_crop,
        crop_context=cfg.regressor_crop_context,
        mirror_average=cfg.regressor_mirror_average,
    )


# ----------------------------------------------------------------------------- inference
@torch.no_grad()
def predict_poses(
    model: PoseRegressor,
    image: np.ndarray,
    boxes: np.ndarray,
    labels: Sequence[int | str],
) -> np.ndarray:
    """Regress the poses of boxes in one image.

    Parameters
    ----------
    model : PoseRegressor
    image : array, shape (H, W, 3), uint8 RGB
        Checked (an InputError says what is wrong).
    boxes : array, shape (N, 4), xyxy pixels (e.g. detections)
    labels : sequence of N ints (1-based) or class names ``"task/class"``

    Returns
    -------
    array, shape (N, 3): x, y (pixels, full image) and theta (radians, wrapped to the
    class's symmetry period).
    """
    from taskverify.models.detector import frame_tensors

    image, boxes, lab = check_pose_inputs(model.class_names, image, boxes, labels)
    frames = frame_tensors([image], model.orders.device)
    return regress_frames(model, frames, np.zeros(len(boxes), np.int64), boxes, lab)


@torch.no_grad()
def regress_frames(
    model: PoseRegressor,
    frames: Sequence[torch.Tensor],
    index: np.ndarray,
    boxes: np.ndarray,
    labels: Sequence[int],
) -> np.ndarray:
    """Regress the poses of boxes in several frames with one forward pass.

    The boxes of every frame are cropped from their frame, and all crops go through the
    network together (one batch for all the cameras of an assessment).

    Parameters
    ----------
    model : PoseRegressor
    frames : sequence of tensors (3, H, W) float in [0, 1] on the model's device
        As :func:`~taskverify.models.detector.frame_tensors` makes them (the tensors the
        detector took); trusted.
    index : array (N,) int
        The frame of each box.
    boxes : array (N, 4) float32, xyxy pixels
    labels : sequence of N ints, 1-based, in ``1..len(model.class_names)`` (trusted)

    Returns
    -------
    array, shape (N, 3): x, y (pixels, full image) and theta (radians, wrapped to the
    class's symmetry period), in the order of ``boxes``.
    """
    if len(boxes) == 0:
        return np.zeros((0, 3))
    was_training = model.training
    model.eval()
    try:
        device = model.orders.device
        win = model.windows(torch.from_numpy(boxes).to(device))
        index = np.asarray(index)
        dtype = frames[int(index[0])].dtype
        crops = torch.empty(len(boxes), 3, model.crop, model.crop, device=device, dtype=dtype)
        for i in np.unique(index):
            rows = torch.from_numpy(np.flatnonzero(index == i)).to(device)
            crops[rows] = crop_boxes(frames[int(i)], win[rows], model.crop)
        lab_t = torch.as_tensor(np.asarray(labels, np.int64), device=device)
        return finish_poses(win, model(crops, lab_t), model.label_orders(lab_t))
    finally:
        model.train(was_training)


def check_pose_inputs(
    class_names: Sequence[str], image: np.ndarray, boxes: np.ndarray, labels: Sequence[int | str]
) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Checked ``image``, ``boxes`` as float32 (N, 4) and 1-based integer labels."""
    image = check_image(image)
    boxes = np.asarray(boxes, np.float32).reshape(-1, 4)
    if len(boxes) != len(labels):
        raise InputError(None, f"{len(boxes)} boxes but {len(labels)} labels", "labels")
    index = {c: k + 1 for k, c in enumerate(class_names)}
    try:
        lab = [index[v] if isinstance(v, str) else int(v) for v in labels]
    except KeyError as exc:
        raise InputError(None, f"unknown class {exc.args[0]!r}", "labels") from exc
    if not all(1 <= v <= len(class_names) for v in lab):
        raise InputError(None, f"labels must be in 1..{len(class_names)}, got {lab}")
    return image, boxes, lab


def finish_poses(windows: torch.Tensor, raw: torch.Tensor, orders: torch.Tensor) -> np.ndarray:
    """Raw network outputs of the crops of ``windows`` (:func:`crop_windows`) -> (N, 3)
    ``x, y, theta`` (theta symmetry-wrapped)."""
    xy, theta = decode_pose(windows, raw, orders)
    xy, theta, orders = xy.cpu().numpy(), theta.cpu().numpy(), orders.cpu().numpy()
    theta = np.array([wrap_to_symmetry(t, int(n)) for t, n in zip(theta, orders, strict=True)])
    return np.concatenate([xy, theta[:, None]], axis=1).astype(np.float64)


def add_poses(
    model: PoseRegressor, images: Sequence[np.ndarray], detections: Sequence[list[dict]]
) -> list[list[dict]]:
    """Every detection dict of :func:`~.detector.detect` with its regressed pose added.

    Parameters
    ----------
    model : PoseRegressor
    images : sequence of arrays (H, W, 3) uint8 RGB
    detections : sequence of lists of dict
        Per image, the detections (``"box"`` xyxy pixels, ``"class_name"``).

    Returns
    -------
    list of lists of dict
        Copies of the detection dicts with ``"pose": (x, y, theta)``: pixels in the full
        image and radians, wrapped to the class's symmetry period (see
        :func:`predict_poses`).
    """
    out = []
    for image, dets in zip(images, detections, strict=True):
        poses = predict_poses(
            model,
            image,
            np.array([d["box"] for d in dets], np.float32).reshape(-1, 4),
            [d["class_name"] for d in dets],
        )
        out.append(
            [d | {"pose": tuple(float(v) for v in p)} for d, p in zip(dets, poses, strict=True)]
        )
    return out
