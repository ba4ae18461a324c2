"""Model checkpoints: safetensors weights with a JSON config beside them, nothing pickled.

A checkpoint folder holds

* ``model.safetensors``: the weights (``state_dict``), safetensors metadata ``step``;
* ``optimizer.safetensors``: the optimiser state (SGD momentum or AdamW moments) by
  parameter name, for resuming;
* ``config.json``: ``format`` (``taskverify-detector`` / ``taskverify-regressor``),
  ``version``, ``class_names``, ``symmetry_orders`` (regressor), ``architecture`` (the
  ``TrainConfig`` fields that shape the network), ``train`` (the whole TrainConfig),
  ``seed``, ``step``, ``iterations``, ``complete``, ``config_hash``, ``history``.

Each file is written atomically (temporary file, then ``os.replace``), and a save is a
small transaction, so a save killed at any moment leaves a checkpoint that loads: the new
weights and optimiser state are written as ``model.next.safetensors`` and
``optimizer.next.safetensors`` first, then ``config.json`` (the commit point: it names the
step), then the ``.next`` files are renamed over the old ones. A reader that finds a weights
file one step behind ``config.json`` finishes the save from the ``.next`` file (which holds
the step the config names); ``.next`` files of a save killed before its config are ignored
and overwritten by the next save. The step recorded in each file must agree.

Loading checks everything it relies on and raises :class:`InputError` naming the file and
the problem: a missing folder or file, a truncated file, another format, other classes than
expected, missing or unexpected tensors, or tensors of other shapes.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from torch import nn

from taskverify.config import TrainConfig
from taskverify.dataset.io import read_json, write_bytes, write_json
from taskverify.errors import InputError

MODEL_FILE = "model.safetensors"
OPTIMIZER_FILE = "optimizer.safetensors"
NEXT = ".next"  # model.next.safetensors: written before config.json, renamed after it
CONFIG_FILE = "config.json"
VERSION = 1
FORMATS = {"detector": "taskverify-detector", "regressor": "taskverify-regressor"}
ARCHITECTURE = {
    "detector": (
        "detector_backbone",
        "detector_widths",
        "detector_min_size",
        "detector_max_size",
        "detector_object_sizes",
        "detector_aspect_ratios",
        "detector_head_dim",
        "detector_roi_pool",
        "detector_roi_size",
        "detector_rois_per_image",
        "detector_rpn_pre_nms",
        "detector_rpn_post_nms",
    ),
    "regressor": (
        "regressor_backbone",
        "regressor_crop",
        "regressor_head_dim",
        "regressor_square_crop",
        "regressor_crop_context",
        "regressor_mirror_average",
    ),
}
# Architecture fields added since the first model folders, with the value those folders
# were trained for (a folder without the field behaves as it did)
ARCHITECTURE_BEFORE = {"regressor_mirror_average": False}
# Architecture fields since removed, with the one value the code still builds: a folder
# that names one at that value loads as before, at another it is refused
ARCHITECTURE_REMOVED = {"detector_agnostic_boxes": False}


def architecture(kind: str, cfg: TrainConfig) -> dict[str, Any]:
    """The fields of ``cfg`` that determine the network of ``kind`` (JSON-ready)."""
    d = dataclasses.asdict(cfg)
    return {k: list(d[k]) if isinstance(d[k], tuple) else d[k] for k in ARCHITECTURE[kind]}


def config_from_architecture(arch: Mapping[str, Any], path: Path) -> TrainConfig:
    """A TrainConfig with the checkpoint's architecture fields (others at their defaults),
    each type-checked as a ``--set train.FIELD=VALUE`` would be."""
    from taskverify.config import Config

    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    for k, kept in ARCHITECTURE_REMOVED.items():
        if k in arch and arch[k] != kept:
            raise InputError(
                path, f"trained with {k} = {arch[k]!r}, an option since removed", "architecture"
            )
    arch = {k: v for k, v in arch.items() if k not in ARCHITECTURE_REMOVED}
    arch = {k: v for k, v in ARCHITECTURE_BEFORE.items() if k not in arch} | dict(arch)
    unknown = sorted(set(arch) - fields, key=str)
    if unknown:
        raise InputError(path, f"unknown architecture fields {unknown}", "architecture")
    try:
        return Config().with_overrides({f"train.{k}": v for k, v in arch.items()}).train
    except InputError as exc:
        field = (exc.field or "").removeprefix("train.")
        raise InputError(path, exc.problem, f"architecture.{field}") from exc


# ----------------------------------------------------------------------------- writing
def save_checkpoint(
    directory: str | os.PathLike,
    kind: str,
    model: nn.Module,
    config: Mapping[str, Any],
    optimizer: torch.optim.Optimizer | None = None,
) -> None:
    """Write weights, optimiser state and ``config.json`` (with ``config["step"]``).

    Parameters
    ----------
    directory : path
    kind : ``"detector"`` or ``"regressor"``
    model : nn.Module
    config : mapping
        The JSON content besides ``format`` and ``version`` (must hold ``step``).
    optimizer : torch.optim.SGD or AdamW, optional
        Its per-parameter state goes to ``optimizer.safetensors``.
    """
    from safetensors.torch import save

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    meta = {"format": FORMATS[kind], "step": str(int(config["step"]))}
    tensors = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    files = [MODEL_FILE]
    write_bytes(_next(directory / MODEL_FILE), save(tensors, meta))
    if optimizer is not None:
        files.append(OPTIMIZER_FILE)
        write_bytes(
            _next(directory / OPTIMIZER_FILE), save(_optimizer_state(model, optimizer), meta)
        )
    write_json(directory / CONFIG_FILE, {"format": FORMATS[kind], "version": VERSION, **config})
    for name in files:  # committed: the new files take the final names
        os.replace(_next(directory / name), directory / name)


def _next(path: Path) -> Path:
    """``model.safetensors`` -> ``model.next.safetensors``."""
    return path.with_name(path.stem + NEXT + path.suffix)


def _step_of(path: Path) -> str | None:
    """The ``step`` in a safetensors file's metadata, or None if it cannot be read."""
    from safetensors import safe_open

    try:
        with safe_open(str(path), framework="pt", device="cpu") as f:
            return (f.metadata() or {}).get("step")
    except Exception:
        return None


def _settled(path: Path, step: int | None) -> Path:
    """``path``, after finishing a save that was killed after its config.json: when ``path``
    is not at ``step`` and its ``.next`` file is, the ``.next`` file takes its place."""
    nxt = _next(path)
    if step is not None and nxt.is_file() and _step_of(nxt) == str(step):
        if not path.is_file() or _step_of(path) != str(step):
            os.replace(nxt, path)
    return path


_OPTIMIZER_STATES = ("momentum_buffer", "exp_avg", "exp_avg_sq", "step")

# Optimiser state key -> prefix in optimizer.safetensors (SGD's momentum keeps its old name).
_STATE_PREFIX = {"momentum_buffer": "momentum"}


def _optimizer_state(model: nn.Module, optimizer: torch.optim.Optimizer) -> dict:
    """Every tensor of the optimiser's per-parameter state, as ``"<state>/<parameter>"``.

    SGD keeps ``momentum/<name>``; AdamW ``exp_avg/``, ``exp_avg_sq/`` and ``step/``.
    """
    out = {}
    for name, p in model.named_parameters():
        for key, value in optimizer.state.get(p, {}).items():
            if isinstance(value, torch.Tensor):
                prefix = _STATE_PREFIX.get(key, key)
                out[f"{prefix}/{name}"] = value.detach().cpu().contiguous()
    return out


# ----------------------------------------------------------------------------- reading
def read_config(directory: str | os.PathLike, kind: str) -> dict[str, Any]:
    """Read and check ``config.json`` of a ``kind`` checkpoint folder."""
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(directory, f"{kind} checkpoint folder not found")
    path = directory / CONFIG_FILE
    cfg = read_json(path)
    if not isinstance(cfg, dict):
        raise InputError(path, "expected a JSON object")
    if cfg.get("format") != FORMATS[kind]:
        raise InputError(
            path,
            f"not a {kind} checkpoint: format {cfg.get('format')!r}, expected {FORMATS[kind]!r}",
            "format",
        )
    if cfg.get("version") != VERSION:
        raise InputError(path, f"unsupported version {cfg.get('version')!r}", "version")
    names = cfg.get("class_names")
    if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
        raise InputError(path, f"expected a list of class names, got {names!r}", "class_names")
    if not isinstance(cfg.get("architecture"), dict):
        raise InputError(path, "missing or not an object", "architecture")
    step = cfg.get("step")
    if isinstance(step, bool) or not isinstance(step, int) or step < 0:
        raise InputError(path, f"expected a step count >= 0, got {step!r}", "step")
    return cfg


def check_classes(path: Path, found: Sequence[str], expected: Sequence[str] | None) -> None:
    """Raise unless the checkpoint's classes are the expected ones, in order."""
    if expected is not None and list(found) != list(expected):
        raise InputError(
            path,
            f"trained for classes {list(found)}, expected {list(expected)}",
            "class_names",
        )


def read_tensors(path: Path, step: int | None = None) -> dict[str, torch.Tensor]:
    """Tensors of a safetensors file (checked complete, and from ``step`` if given)."""
    from safetensors import safe_open

    path = _settled(path, step)
    if not path.is_file():
        raise InputError(path, "file not found")
    try:
        with safe_open(str(path), framework="pt", device="cpu") as f:
            meta = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except Exception as exc:  # the Rust reader raises its own error types
        raise InputError(path, f"truncated or corrupt safetensors file ({exc})") from exc
    if step is not None and meta.get("step") != str(step):
        raise InputError(
            path,
            f"holds step {meta.get('step')} but {CONFIG_FILE} says step {step} "
            "(interrupted while saving?); delete the folder to train again",
        )
    return tensors


def load_weights(model: nn.Module, path: Path, step: int | None = None) -> None:
    """Load a safetensors state dict into ``model``, checking names and shapes first."""
    tensors = read_tensors(path, step)
    expected = model.state_dict()
    _check_state(path, tensors, expected)
    bad = [f"{k} {tensors[k].dtype}" for k, v in expected.items() if tensors[k].dtype != v.dtype]
    if bad:
        raise InputError(path, f"tensors of the wrong dtype: {_few(bad)}")
    model.load_state_dict(tensors, strict=True)


def load_optimizer(
    directory: str | os.PathLike, model: nn.Module, optimizer: torch.optim.Optimizer, step: int
) -> None:
    """Restore the optimiser state saved by :func:`save_checkpoint` (SGD or AdamW)."""
    path = Path(directory) / OPTIMIZER_FILE
    tensors = read_tensors(path, step)
    params = dict(model.named_parameters())
    names = {v: k for k, v in _STATE_PREFIX.items()}
    for key, buf in tensors.items():
        prefix, _, name = key.partition("/")
        state_key = names.get(prefix, prefix)
        if name not in params or state_key not in _OPTIMIZER_STATES:
            raise InputError(path, f"tensor {key} does not match the model's parameters")
        p = params[name]
        if state_key != "step" and p.shape != buf.shape:
            raise InputError(path, f"tensor {key} does not match the model's parameters")
        if state_key == "step":  # AdamW keeps its step count as a float32 scalar on the CPU
            optimizer.state[p][state_key] = buf.to(torch.float32).clone()
        else:
            optimizer.state[p][state_key] = buf.to(p.device, p.dtype).clone()


def _few(items: list[str], n: int = 4) -> str:
    more = f" and {len(items) - n} more" if len(items) > n else ""
    return ", ".join(items[:n]) + more


def _check_state(path: Path, tensors: Mapping[str, Any], expected: Mapping[str, Any]) -> None:
    """Names and shapes of ``tensors`` (tensors or safetensors slices) against ``expected``."""
    missing = [k for k in expected if k not in tensors]
    unexpected = [k for k in tensors if k not in expected]
    if missing:
        raise InputError(path, f"missing tensors {_few(missing)} (another network?)")
    if unexpected:
        raise InputError(path, f"unexpected tensors {_few(unexpected)} (another network?)")
    bad = []
    for k, v in expected.items():
        t = tensors[k]
        shape = tuple(t.shape) if hasattr(t, "shape") else tuple(t.get_shape())
        if shape != tuple(v.shape):
            bad.append(f"{k} {shape} (expected {tuple(v.shape)})")
    if bad:
        raise InputError(path, f"tensors of the wrong shape: {_few(bad)}")


def _check_file_against(path: Path, expected: Mapping[str, Any], step: int | None = None) -> None:
    """Check the tensor names and shapes in a safetensors header without reading the data."""
    from safetensors import safe_open

    path = _settled(path, step)
    if not path.is_file():
        raise InputError(path, "file not found")
    try:
        with safe_open(str(path), framework="pt", device="cpu") as f:
            slices = {k: f.get_slice(k) for k in f.keys()}
            _check_state(path, slices, expected)
    except InputError:
        raise
    except Exception as exc:  # the Rust reader raises its own error types
        raise InputError(path, f"truncated or corrupt safetensors file ({exc})") from exc


def _build(directory: Path, kind: str, class_names: Sequence[str] | None, builder):
    """Build the network ``config.json`` describes and load its weights.

    The network is first built on PyTorch's ``meta`` device (no memory), and its tensor
    names and shapes are checked against the weights file's header, so a config that
    describes a huge or another network is refused before anything is allocated.
    """
    cfg = read_config(directory, kind)
    path = directory / CONFIG_FILE
    check_classes(path, cfg["class_names"], class_names)
    train_cfg = config_from_architecture(cfg["architecture"], path)

    def build(device: str):
        try:
            with torch.device(device):
                return builder(cfg, train_cfg)
        except InputError as exc:
            raise InputError(path, exc.problem, exc.field) from exc
        except Exception as exc:  # whatever the network's constructors make of bad values
            raise InputError(path, f"cannot build the {kind} it describes: {exc}") from exc

    skeleton = build("meta")
    _check_file_against(directory / MODEL_FILE, skeleton.state_dict(), cfg["step"])
    del skeleton
    model = build("cpu")
    load_weights(model, directory / MODEL_FILE, cfg["step"])
    model.eval()
    model.checkpoint_config = cfg
    return model


def load_detector(
    directory: str | os.PathLike,
    class_names: Sequence[str] | None = None,
    device: str | torch.device = "cpu",
    **parts: nn.Module,
):
    """Load a detector saved by :func:`taskverify.models.train_detector`.

    Parameters
    ----------
    directory : path
        The checkpoint folder.
    class_names : sequence of str, optional
        The classes the caller expects; other classes raise :class:`InputError`.
    device : str or torch.device
    **parts
        Injected parts (``backbone=...``) for a detector trained with custom parts.

    Returns
    -------
    FasterRCNN in eval mode, with ``class_names`` and ``checkpoint_config`` attributes.
    """
    from taskverify.models.detector import build_detector

    model = _build(
        Path(directory),
        "detector",
        class_names,
        lambda cfg, tc: build_detector(cfg["class_names"], tc, **parts),
    )
    return model.to(device, memory_format=torch.channels_last)  # as trained, see train.py


def load_regressor(
    directory: str | os.PathLike,
    class_names: Sequence[str] | None = None,
    device: str | torch.device = "cpu",
):
    """Load a pose regressor saved by :func:`taskverify.models.train_regressor`.

    Parameters and errors as :func:`load_detector`; ``config.json`` must also give
    ``symmetry_orders`` for every class.

    Returns
    -------
    PoseRegressor in eval mode.
    """
    from taskverify.models.regressor import build_regressor

    def builder(cfg, tc):
        orders = cfg.get("symmetry_orders")
        path = Path(directory) / CONFIG_FILE
        if not isinstance(orders, dict) or not all(
            isinstance(v, int) and not isinstance(v, bool) for v in orders.values()
        ):
            raise InputError(path, f"expected class -> integer, got {orders!r}", "symmetry_orders")
        return build_regressor(cfg["class_names"], orders, tc)

    model = _build(Path(directory), "regressor", class_names, builder)
    return model.to(device)
