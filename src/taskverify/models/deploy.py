"""ONNX export of a model folder and an onnxruntime inference path.

``taskverify export MODEL_DIR --onnx`` (:func:`export_onnx`) writes::

    MODEL_DIR/onnx/detector.onnx     the whole Faster R-CNN: resize, backbone, RPN, NMS,
                                     RoI pooling, box head and post-processing
    MODEL_DIR/onnx/regressor.onnx    crop (RoI-align) of boxes in a batch of images + pose
                                     network -> raw outputs (u, v, c, s)
    MODEL_DIR/onnx/export.json       format, version, opset, and the SHA-256 of the weights
                                     each graph was exported from

:func:`load_onnx` returns the two graphs run by onnxruntime, each with the two ways in of
the PyTorch path: called, they check their input as :func:`~.detector.detect` and
:func:`~.regressor.predict_poses` do; :meth:`OnnxDetector.detect_frames` and
:meth:`OnnxRegressor.poses` take the float frames of :func:`onnx_frames`, made once per
frame and shared, and trust them (the status estimator checked them). The pose decoding
(box-relative offsets to pixels, the angle from its vector, the symmetry wrap) is the same
PyTorch code as the default path, on the graph's outputs. A graph whose weights file has
changed since the export (a retrain) is refused rather than silently run.

The export uses PyTorch's TorchScript-based ONNX exporter (``dynamo=False``), which
torchvision's detection models support (its own ONNX tests use it); the detector graph takes
one image of any size, the regressor a batch of images of one size and any number of boxes
in them (all the cameras of an assessment in one run).
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from taskverify.dataset.io import atomic_path, error_line, read_json, write_json
from taskverify.errors import InputError
from taskverify.types import Detection, Role, check_image, is_finite_number

ONNX_DIR = "onnx"
FORMAT = "taskverify-onnx"
VERSION = 2  # 2: regressor.onnx takes a batch of images
OPSET = 17
DETECTOR_FILE = "detector.onnx"
REGRESSOR_FILE = "regressor.onnx"
EXPORT_FILE = "export.json"


def installed(*modules: str) -> bool:
    """Whether all ``modules`` can be imported (checked without importing them)."""
    return all(importlib.util.find_spec(m) is not None for m in modules)


def _require_onnxruntime(what: str):
    try:
        import onnxruntime
    except ImportError as exc:
        raise InputError(
            None,
            f"{what} needs onnxruntime, which is not installed (pip install onnx onnxruntime)",
            "backend",
        ) from exc
    return onnxruntime


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


class _RegressorGraph(nn.Module):
    """What ``regressor.onnx`` computes: the crops and the network, not the decoding.

    Inputs: images (B, 3, H, W) float in [0, 1], boxes (N, 4) xyxy pixels, index (N,) the
    image of each box, labels (N,) 1-based; output (N, 4) raw ``(u, v, c, s)``.
    """

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(
        self,
        images: torch.Tensor,
        boxes: torch.Tensor,
        index: torch.Tensor,
        labels: torch.Tensor,
    ):
        from taskverify.models.regressor import crop_frames

        crops = crop_frames(images, self.model.windows(boxes), index, self.model.crop)
        return self.model(crops, labels)


@contextlib.contextmanager
def _quiet():
    # The tracer warns about every Python-side shape computation in torchvision's detection
    # code (correct for the traced graph, which takes sizes from the input); not actionable.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def export_onnx(model_dir: str | os.PathLike, opset: int = OPSET) -> Path:
    """Export a model folder's detector and regressor to ``MODEL_DIR/onnx/``.

    Parameters
    ----------
    model_dir : path
        A folder written by ``taskverify train`` (see :mod:`taskverify.models.bundle`).
    opset : int
        ONNX opset (RoI-align with the pixel convention of the default path needs >= 16).

    Returns
    -------
    Path of the ``onnx`` folder. Each file is written atomically, ``export.json`` last, so
    an interrupted export leaves no graph that loads.
    """
    try:
        import onnx  # noqa: F401  (the exporter serialises through it)
    except ImportError as exc:
        raise InputError(
            None, "ONNX export needs the onnx package (pip install onnx onnxruntime)"
        ) from exc
    from taskverify.models.bundle import read_manifest
    from taskverify.models.checkpoint import MODEL_FILE, load_detector, load_regressor

    if opset < 16:
        raise InputError(None, f"need opset >= 16 (RoI-align's pixel convention), got {opset}")
    root = Path(model_dir)
    names = read_manifest(root)["class_names"]
    det = load_detector(root / "detector", names).to(memory_format=torch.contiguous_format)
    reg = load_regressor(root / "regressor", names)
    out = root / ONNX_DIR
    out.mkdir(parents=True, exist_ok=True)
    (out / EXPORT_FILE).unlink(missing_ok=True)  # the old graphs stop loading from here on
    w, h = 400, 320
    image = torch.rand(3, h, w, generator=torch.Generator().manual_seed(0))
    with _quiet(), torch.no_grad(), atomic_path(out / DETECTOR_FILE) as tmp:
        torch.onnx.export(
            det,
            ([image],),
            str(tmp),
            opset_version=opset,
            dynamo=False,
            input_names=["image"],
            output_names=["boxes", "labels", "scores"],
            dynamic_axes={
                "image": {1: "height", 2: "width"},
                "boxes": {0: "n"},
                "labels": {0: "n"},
                "scores": {0: "n"},
            },
        )
    boxes = torch.tensor([[10.0, 20.0, 90.0, 120.0], [150.0, 60.0, 260.0, 200.0]])
    index = torch.tensor([0, 1], dtype=torch.int64)
    labels = torch.tensor([1, 2], dtype=torch.int64)
    images = torch.stack([image, image.flip(-1)])
    with _quiet(), torch.no_grad(), atomic_path(out / REGRESSOR_FILE) as tmp:
        torch.onnx.export(
            _RegressorGraph(reg).eval(),
            (images, boxes, index, labels),
            str(tmp),
            opset_version=opset,
            dynamo=False,
            input_names=["images", "boxes", "index", "labels"],
            output_names=["raw"],
            dynamic_axes={
                "images": {0: "batch", 2: "height", 3: "width"},
                "boxes": {0: "n"},
                "index": {0: "n"},
                "labels": {0: "n"},
                "raw": {0: "n"},
            },
        )
    write_json(
        out / EXPORT_FILE,
        {
            "format": FORMAT,
            "version": VERSION,
            "opset": opset,
            "torch": torch.__version__,
            "class_names": list(names),
            "detector": {
                "weights_sha256": file_sha256(root / "detector" / MODEL_FILE),
                "score_threshold": float(det.roi_heads.score_thresh),
            },
            "regressor": {
                "weights_sha256": file_sha256(root / "regressor" / MODEL_FILE),
                "crop": int(reg.crop),
                "square_crop": reg.square_crop,
                "crop_context": reg.crop_context,
                "symmetry_orders": reg.symmetry_orders,
            },
        },
    )
    return out


def read_export(model_dir: str | os.PathLike) -> dict[str, Any]:
    """Read and check ``MODEL_DIR/onnx/export.json`` against the model folder's weights."""
    from taskverify.models.checkpoint import MODEL_FILE

    root = Path(model_dir)
    path = root / ONNX_DIR / EXPORT_FILE
    if not path.is_file():
        raise InputError(path, "no ONNX export; run `taskverify export MODEL_DIR --onnx`")
    meta = read_json(path)
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise InputError(path, f"not a taskverify ONNX export (format {FORMAT!r} expected)")
    if meta.get("version") != VERSION:
        raise InputError(
            path,
            f"unsupported version {meta.get('version')!r} (this taskverify writes {VERSION}); "
            "run `taskverify export MODEL_DIR --onnx` again",
            "version",
        )
    for kind in ("detector", "regressor"):
        part = meta.get(kind)
        if not isinstance(part, dict) or not isinstance(part.get("weights_sha256"), str):
            raise InputError(path, "missing or malformed", kind)
        weights = root / kind / MODEL_FILE
        if not weights.is_file():
            raise InputError(weights, "file not found")
        if file_sha256(weights) != part["weights_sha256"]:
            raise InputError(
                path,
                f"the {kind} was exported from other weights than {weights} "
                "(retrained since?); run `taskverify export MODEL_DIR --onnx` again",
                kind,
            )
    orders = meta["regressor"].get("symmetry_orders")
    crop = meta["regressor"].get("crop")
    names = meta.get("class_names")
    if not (isinstance(names, list) and all(isinstance(n, str) for n in names)):
        raise InputError(path, "expected a list of class names", "class_names")
    if not (
        isinstance(orders, dict)
        and set(orders) == set(names)
        and all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in orders.values())
    ):
        raise InputError(path, "expected class -> symmetry order >= 1", "symmetry_orders")
    if isinstance(crop, bool) or not isinstance(crop, int) or crop < 1:
        raise InputError(path, f"expected a crop size >= 1, got {crop!r}", "crop")
    square, context = meta["regressor"].get("square_crop"), meta["regressor"].get("crop_context")
    if not isinstance(square, bool):
        raise InputError(path, f"expected true or false, got {square!r}", "square_crop")
    if not is_finite_number(context) or not 0.0 <= context <= 3.0:
        raise InputError(path, f"expected a number in [0, 3], got {context!r}", "crop_context")
    return meta


def current_export(model_dir: str | os.PathLike) -> dict[str, Any] | None:
    """``export.json`` (checked, see :func:`read_export`) when onnxruntime is installed and
    ``model_dir`` has an export of its current weights, else None."""
    if not installed("onnxruntime") or not (Path(model_dir) / ONNX_DIR / EXPORT_FILE).is_file():
        return None
    try:
        return read_export(model_dir)
    except InputError:
        return None


def has_current_export(model_dir: str | os.PathLike) -> bool:
    """Whether onnxruntime is installed and ``model_dir`` has an export of its weights."""
    return current_export(model_dir) is not None


# Input and output names of the graphs :func:`export_onnx` writes, per file name.
GRAPH_SIGNATURES = {
    DETECTOR_FILE: (["image"], ["boxes", "labels", "scores"]),
    REGRESSOR_FILE: (["images", "boxes", "index", "labels"], ["raw"]),
}


def _session(path: Path, threads: int | None):
    ort = _require_onnxruntime("the onnx backend")
    if not path.is_file():
        raise InputError(path, "file not found; run `taskverify export MODEL_DIR --onnx`")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(threads or torch.get_num_threads())
    opts.inter_op_num_threads = 1
    # Two sessions (detector, regressor) run one after the other: threads that spin-wait
    # after a call would take the cores from the next one.
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    try:
        session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime's own error types
        raise InputError(path, f"cannot load the ONNX graph ({error_line(exc)[:200]})") from exc
    inputs = [i.name for i in session.get_inputs()]
    outputs = [o.name for o in session.get_outputs()]
    want = GRAPH_SIGNATURES.get(path.name)
    if want is not None and (inputs, outputs) != want:
        raise InputError(
            path,
            f"not a graph taskverify exported: inputs {inputs}, outputs {outputs} "
            f"(expected {want[0]}, {want[1]}); run `taskverify export MODEL_DIR --onnx`",
        )
    return _Checked(session, path)


class _Checked:
    """An onnxruntime session whose failures while running (a graph that loads but does
    not compute what its names promise) are InputErrors naming its file."""

    def __init__(self, session, path: Path):
        self.session, self.path = session, path

    def run(self, outputs, feeds):
        try:
            return self.session.run(outputs, feeds)
        except Exception as exc:  # onnxruntime's own error types
            raise InputError(self.path, f"the ONNX graph failed ({error_line(exc)[:200]})") from exc


def onnx_frames(images: Sequence[np.ndarray]) -> np.ndarray | list[np.ndarray]:
    """uint8 (H, W, 3) RGB arrays -> float32 (3, H, W) arrays in [0, 1]: the one input of
    each frame that both graphs take.

    Frames of one size (the cameras of an assessment) come as one C-contiguous
    (B, 3, H, W) array, which the regressor graph takes as it is and whose rows the
    detector graph takes one by one; frames of several sizes as a list of C-contiguous
    (3, H, W) arrays. The images are trusted (checked by the caller).
    """
    scale = np.float32(255)
    if len({im.shape for im in images}) > 1:
        return [np.ascontiguousarray(im.transpose(2, 0, 1), np.float32) / scale for im in images]
    h, w = images[0].shape[:2] if len(images) else (0, 0)
    batch = np.empty((len(images), 3, h, w), np.float32)
    for i, im in enumerate(images):
        np.divide(im.transpose(2, 0, 1), scale, out=batch[i], dtype=np.float32)
    return batch


class OnnxDetector:
    """``detector.onnx`` in onnxruntime: called like :func:`~.detector.detect`, or on
    prepared frames like :func:`~.detector.detect_frames` (:meth:`detect_frames`)."""

    def __init__(self, session, class_names: Sequence[str]):
        self.session = session
        self.class_names = list(class_names)

    def __call__(
        self, images: Sequence[np.ndarray], score_threshold: float = 0.05
    ) -> list[list[dict[str, Any]]]:
        """Detection dicts of :func:`~.detector.detect` for checked uint8 RGB ``images``."""
        from taskverify.models.detector import detection_dicts

        frames = onnx_frames([check_image(im, f"images[{i}]") for i, im in enumerate(images)])
        return [
            detection_dicts(self.class_names, *out, score_threshold) for out in self._run(frames)
        ]

    def detect_frames(
        self,
        frames: np.ndarray | Sequence[np.ndarray],
        roles: Sequence[tuple[str, Role]],
        score_threshold: float = 0.05,
    ) -> list[list[Detection]]:
        """Typed detections per frame of :func:`onnx_frames`' ``frames`` (trusted), as
        :func:`~.detector.detect_frames`; ``roles`` gives every label's task and role."""
        from taskverify.models.detector import typed_detections

        return [typed_detections(roles, *out, score_threshold) for out in self._run(frames)]

    def _run(self, frames: np.ndarray | Sequence[np.ndarray]):
        """The graph's boxes (N, 4), labels (N,) and scores (N,) per frame; an InputError
        naming the graph when they are not of those shapes."""
        for x in frames:
            boxes, labels, scores = self.session.run(None, {"image": x})
            n = len(boxes) if np.ndim(boxes) == 2 else -1
            if np.shape(boxes) != (n, 4) or np.shape(labels) != (n,) or np.shape(scores) != (n,):
                raise InputError(
                    getattr(self.session, "path", DETECTOR_FILE),
                    f"the graph returned boxes {np.shape(boxes)}, labels {np.shape(labels)}, "
                    f"scores {np.shape(scores)}; expected (N, 4), (N,), (N,)",
                )
            yield boxes, labels, scores


class OnnxRegressor:
    """``regressor.onnx`` in onnxruntime: called like :func:`~.regressor.predict_poses`, or
    on prepared frames like :func:`~.regressor.regress_frames` (:meth:`poses`)."""

    def __init__(self, session, class_names: Sequence[str], meta: dict[str, Any]):
        self.session = session
        self.class_names = list(class_names)
        self.orders = torch.tensor([meta["symmetry_orders"][c] for c in self.class_names])
        self.square_crop, self.crop_context = meta["square_crop"], float(meta["crop_context"])

    def __call__(self, image: np.ndarray, boxes: np.ndarray, labels) -> np.ndarray:
        """Poses (N, 3) of ``boxes`` in a checked uint8 RGB ``image``; ``labels`` 1-based
        ints or class names."""
        from taskverify.models.regressor import check_pose_inputs

        image, boxes, lab = check_pose_inputs(self.class_names, image, boxes, labels)
        return self.poses(onnx_frames([image]), np.zeros(len(boxes), np.int64), boxes, lab)

    def poses(
        self,
        frames: np.ndarray | Sequence[np.ndarray],
        index: np.ndarray,
        boxes: np.ndarray,
        labels: Sequence[int],
    ) -> np.ndarray:
        """Poses (N, 3) ``x, y, theta`` of ``boxes`` (N, 4) float32, box i in
        ``frames[index[i]]`` (:func:`onnx_frames`; trusted), with labels 1-based (trusted).

        One run of the graph for the frames of each size (an assessment's cameras share
        one, the batch :func:`onnx_frames` made), in the order of ``boxes``.
        """
        from taskverify.models.regressor import crop_windows, finish_poses

        if len(boxes) == 0:
            return np.zeros((0, 3))
        index = np.asarray(index, np.int64)
        lab = np.asarray(labels, np.int64)
        if isinstance(frames, np.ndarray):  # one size, one batch already
            groups = [(frames, np.arange(len(boxes)), index)]
        else:
            groups = []
            used = [int(i) for i in np.unique(index)]
            for shape in dict.fromkeys(frames[i].shape for i in used):
                group = [i for i in used if frames[i].shape == shape]
                rows = np.flatnonzero(np.isin(index, group))
                local = np.searchsorted(group, index[rows])  # into the stacked group
                groups.append((np.stack([frames[i] for i in group]), rows, local))
        raw = np.empty((len(boxes), 4), np.float32)
        for images, rows, local in groups:
            feed = {"images": images, "boxes": boxes[rows], "index": local, "labels": lab[rows]}
            (out,) = self.session.run(None, feed)
            if np.shape(out) != (len(rows), 4):
                raise InputError(
                    getattr(self.session, "path", REGRESSOR_FILE),
                    f"the graph returned {np.shape(out)} for {len(rows)} boxes; expected (N, 4)",
                )
            raw[rows] = out
        lab_t = torch.from_numpy(lab)
        win = crop_windows(torch.from_numpy(boxes), self.square_crop, self.crop_context)
        return finish_poses(win, torch.from_numpy(raw), self.orders[lab_t - 1])


def load_onnx(
    model_dir: str | os.PathLike, threads: int | None = None, meta: dict[str, Any] | None = None
) -> tuple[OnnxDetector, OnnxRegressor]:
    """The exported detector and regressor of a model folder, run by onnxruntime.

    Parameters
    ----------
    model_dir : path
        A model folder with an ``onnx/`` export of its current weights.
    threads : int, optional
        onnxruntime's intra-op threads (default: PyTorch's thread count).
    meta : dict, optional
        ``export.json`` as :func:`read_export` or :func:`current_export` just returned it
        (saves hashing the weights again); read and checked here otherwise.
    """
    root = Path(model_dir)
    meta = read_export(root) if meta is None else meta
    det = _session(root / ONNX_DIR / DETECTOR_FILE, threads)
    reg = _session(root / ONNX_DIR / REGRESSOR_FILE, threads)
    names = meta["class_names"]
    return OnnxDetector(det, names), OnnxRegressor(reg, names, meta["regressor"])


def check_parity(
    model_dir: str | os.PathLike, images: Sequence[np.ndarray] | None = None
) -> dict[str, float | int]:
    """Largest differences between the onnxruntime and PyTorch paths of a model folder.

    Runs both detectors on ``images`` (default: two procedural 400 x 320 frames) and both
    regressors on their detections plus a fixed grid of boxes, for every class.

    Returns
    -------
    dict with ``detections`` (how many were compared), ``box_px`` (largest box-corner
    difference), ``position_px`` and ``theta_rad`` (largest pose differences, the angle
    symmetry-aware).

    Raises
    ------
    InputError
        If the two paths detect different objects (the export does not match its weights).
    """
    from taskverify.geometry.angles import angular_distance
    from taskverify.models import detect, load_detector, load_regressor, predict_poses
    from taskverify.synth.backgrounds import procedural_background

    root = Path(model_dir)
    onnx_det, onnx_reg = load_onnx(root)
    names = onnx_det.class_names
    det = load_detector(root / "detector", names)
    reg = load_regressor(root / "regressor", names)
    if images is None:
        from taskverify.dataset import read_cameras

        rng = np.random.default_rng(0)
        sizes = {
            cam.size
            for f in sorted((root / "cameras").glob("*.json"))
            for cam in read_cameras(f).values()
        } or {(400, 320)}
        images = [procedural_background(rng, w, h) for w, h in sorted(sizes) for _ in range(2)]
    out = {"detections": 0, "box_px": 0.0, "position_px": 0.0, "theta_rad": 0.0}
    grid = np.array([[40, 30, 140, 130], [200, 100, 260, 220], [10, 200, 390, 310]], np.float32)
    for ours, theirs, image in zip(detect(det, images), onnx_det(images), images, strict=True):
        out["detections"] += len(ours)
        out["box_px"] = max(out["box_px"], _match_detections(root, ours, theirs))
        h, w = image.shape[:2]
        boxes = np.concatenate([np.array([d["box"] for d in ours]).reshape(-1, 4), grid])
        boxes[:, [0, 2]] = boxes[:, [0, 2]].clip(0, w - 1)
        boxes[:, [1, 3]] = boxes[:, [1, 3]].clip(0, h - 1)
        for cname in names:
            p = predict_poses(reg, image, boxes, [cname] * len(boxes))
            q = onnx_reg(image, boxes, [cname] * len(boxes))
            dtheta = angular_distance(p[:, 2], q[:, 2], reg.symmetry_orders[cname])
            out["position_px"] = max(out["position_px"], float(np.abs(p[:, :2] - q[:, :2]).max()))
            out["theta_rad"] = max(out["theta_rad"], float(dtheta.max()))
    return out


def _match_detections(root: Path, ours: list[dict], theirs: list[dict]) -> float:
    """Largest box difference between two detection lists of one image, matched per class
    by nearest box (near-equal scores may come out in either order); raises if they differ."""
    worst = 0.0
    classes = {d["class_name"] for d in ours} | {d["class_name"] for d in theirs}
    for cname in sorted(classes):
        a = [d["box"] for d in ours if d["class_name"] == cname]
        b = [d["box"] for d in theirs if d["class_name"] == cname]
        if len(a) != len(b):
            raise InputError(
                root / ONNX_DIR,
                f"onnxruntime finds {len(b)} {cname} where PyTorch finds {len(a)}",
            )
        left = list(b)
        for box in a:
            dist = [float(np.abs(box - other).max()) for other in left]
            i = int(np.argmin(dist))
            worst = max(worst, dist[i])
            left.pop(i)
    return worst
