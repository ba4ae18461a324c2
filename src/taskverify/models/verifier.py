"""The success verifier: a small CNN that judges, from a full-resolution crop around the
target in every camera, whether the task is done.

The paper decides success with a Faster R-CNN class of its own ("the successful outcome"),
scored at the detector's internal resolution on the whole frame. That class fires on what
*looks like* the finished assembly: an object held at, over or beside its target. The
verifier looks only at the target's neighbourhood, at the camera's own resolution, and is
trained on exactly those near misses (see :mod:`taskverify.synth.verdicts`), so it
learns the few pixels that tell a peg in its hole from a peg on the hole's rim.

Contract:

* a *window* is ``(cx, cy, side)`` in image pixels: a square of ``side`` around the target;
  :func:`~taskverify.geometry.windows.target_window` makes it from a box (``CONTEXT`` times
  the box's longer side), :func:`~taskverify.geometry.windows.crop` resamples it to
  ``crop x crop`` pixels (``uint8``, RGB) — the same for the training crops
  (:mod:`taskverify.synth.verdicts`) and at inference;
* :class:`SuccessVerifier` maps crops ``(N, 3, crop, crop)`` in [0, 1] and task indices
  ``(N,)`` to logits ``(N,)``; the cameras of one frame are fused by the mean of their
  logits, whose sigmoid is the probability that the task is done (not recalibrated:
  ``docs/experiments/verifier-holdout-calibration.md``);
* :class:`VerifierModel` is the loaded folder: weights (safetensors), ``verifier.json``
  (tasks, crop size, widths, context), and ``probability(task, crops)``.

See ``docs/method.md`` (*Success verification*) for how the training set is made.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from taskverify.dataset.io import read_json, write_bytes, write_json
from taskverify.errors import InputError
from taskverify.geometry.windows import CONTEXT, CROP

FORMAT = "taskverify-verifier"
VERSION = 1
WEIGHTS = "model.safetensors"
CONFIG = "verifier.json"


def to_tensor(crops: np.ndarray | Sequence[np.ndarray]) -> torch.Tensor:
    """(N, S, S, 3) uint8 -> (N, 3, S, S) float in [0, 1]."""
    arr = crops if isinstance(crops, np.ndarray) else np.stack(list(crops))
    arr = np.ascontiguousarray(arr)
    return torch.from_numpy(arr).permute(0, 3, 1, 2).float().div_(255.0)


class SuccessVerifier(nn.Module):
    """A small CNN over target crops with one logit per task.

    Four stride-2 convolutions (each 3x3 but the first 5x5, batch norm, ReLU) take a
    ``crop``-pixel crop to a ``crop / 16`` grid, which a 1x1 convolution thins and a linear
    layer reads *whole*: where the object stands on the target is the answer, so the
    features are not pooled away. One shared trunk learns from every task; each task has
    its own output.

    Parameters
    ----------
    tasks : sequence of str
        Task names, in the order of the output logits.
    crop : int
        Input side in pixels (a multiple of 16).
    widths : four ints
        Channels of the four convolutions.
    """

    def __init__(self, tasks: Sequence[str], crop: int = CROP, widths=(32, 48, 64, 96)):
        super().__init__()
        if crop % 16:
            raise ValueError(f"crop must be a multiple of 16, got {crop}")
        self.tasks = list(tasks)
        self.crop = int(crop)
        self.widths = tuple(int(w) for w in widths)
        layers: list[nn.Module] = []
        c_in = 3
        for i, c in enumerate(widths):
            k = 5 if i == 0 else 3
            layers += [
                nn.Conv2d(c_in, c, k, stride=2, padding=k // 2, bias=False),
                nn.BatchNorm2d(c),
                nn.ReLU(inplace=True),
            ]
            c_in = c
        layers += [nn.Conv2d(c_in, 32, 1), nn.ReLU(inplace=True)]
        self.features = nn.Sequential(*layers)
        grid = crop // 16
        self.head = nn.Sequential(
            nn.Flatten(),
            nn.Dropout(0.3),
            nn.Linear(32 * grid * grid, 128),
            nn.ReLU(inplace=True),
            nn.Linear(128, len(self.tasks)),
        )

    def forward(self, crops: torch.Tensor, task_index: torch.Tensor) -> torch.Tensor:
        """Logits (N,) of crops (N, 3, crop, crop) in [0, 1] for their tasks (N,) int."""
        x = (crops - 0.5) / 0.25
        out = self.head(self.features(x))
        return out.gather(1, task_index.long().view(-1, 1)).squeeze(1)


class VerifierModel:
    """A trained verifier: the network and its crop settings."""

    def __init__(
        self,
        net: SuccessVerifier,
        context: float = CONTEXT,
        device: str | torch.device = "cpu",
    ):
        self.net = net.eval().to(device)
        self.device = torch.device(device)
        self.tasks = list(net.tasks)
        self.crop_size = net.crop
        self.context = float(context)

    def logits(self, task: str, crops: Sequence[np.ndarray]) -> np.ndarray:
        """Raw logits (N,) of N crops (S, S, 3) uint8 of one task."""
        if not len(crops):
            return np.zeros(0)
        idx = torch.full((len(crops),), self.tasks.index(task), dtype=torch.long)
        with torch.no_grad():
            out = self.net(to_tensor(crops).to(self.device), idx.to(self.device))
        return out.cpu().numpy().astype(float)

    def probability(self, task: str, crops: Sequence[np.ndarray]) -> float | None:
        """The probability that ``task`` is done, from one crop per camera (the sigmoid of
        the mean logit); None without any crop (nothing to judge)."""
        if task not in self.tasks:
            raise InputError(None, f"the verifier knows {self.tasks}, not {task!r}", "task")
        if not len(crops):
            return None
        z = float(np.mean(self.logits(task, crops)))
        return float(1.0 / (1.0 + np.exp(-z)))

    # ------------------------------------------------------------------ files
    def save(self, folder: str | os.PathLike, extra: Mapping[str, Any] | None = None) -> None:
        """Write ``model.safetensors`` then ``verifier.json`` (the commit point)."""
        from safetensors.torch import save

        root = Path(folder)
        state = {k: v.detach().cpu().contiguous() for k, v in self.net.state_dict().items()}
        write_bytes(root / WEIGHTS, save(state))
        write_json(
            root / CONFIG,
            {
                "format": FORMAT,
                "version": VERSION,
                "tasks": self.tasks,
                "crop": self.crop_size,
                "widths": list(self.net.widths),
                "context": self.context,
                **dict(extra or {}),
            },
        )

    @classmethod
    def load(cls, folder: str | os.PathLike, device: str = "cpu") -> VerifierModel:
        """Load a folder :meth:`save` wrote; InputError naming the file on anything else."""
        from safetensors import SafetensorError
        from safetensors.torch import load_file

        root = Path(folder)
        cfg_path, w_path = root / CONFIG, root / WEIGHTS
        for p in (cfg_path, w_path):
            if not p.is_file():
                raise InputError(p, "missing: not a trained verifier (run `taskverify train`)")
        cfg = read_json(cfg_path)
        if not isinstance(cfg, dict) or cfg.get("format") != FORMAT:
            raise InputError(cfg_path, f"not a {FORMAT} file", "format")
        if cfg.get("version") != VERSION:
            raise InputError(cfg_path, f"unsupported version {cfg.get('version')!r}", "version")
        tasks = cfg.get("tasks")
        if not (isinstance(tasks, list) and tasks and all(isinstance(t, str) for t in tasks)):
            raise InputError(cfg_path, "expected a list of task names", "tasks")
        size, context = cfg.get("crop"), cfg.get("context")
        if not (isinstance(size, int) and 16 <= size <= 512 and size % 16 == 0):
            raise InputError(
                cfg_path, f"expected a multiple of 16 in [16, 512], got {size!r}", "crop"
            )
        if not (isinstance(context, int | float) and 1.0 <= context <= 10.0):
            raise InputError(cfg_path, f"expected a number in [1, 10], got {context!r}", "context")
        widths = cfg.get("widths")
        if not (
            isinstance(widths, list)
            and len(widths) == 4
            and all(isinstance(w, int) and 1 <= w <= 1024 for w in widths)
        ):
            raise InputError(cfg_path, f"expected four channel counts, got {widths!r}", "widths")
        net = SuccessVerifier(tasks, crop=size, widths=widths)
        try:
            state = load_file(str(w_path))
        except (SafetensorError, OSError, ValueError) as exc:
            raise InputError(w_path, f"unreadable weights: {exc}") from exc
        expected = net.state_dict()
        if set(state) != set(expected) or any(
            tuple(state[k].shape) != tuple(v.shape) for k, v in expected.items()
        ):
            raise InputError(w_path, "weights do not fit the verifier its config describes")
        net.load_state_dict(state)
        return cls(net, float(context), device)


# ------------------------------------------------------------------------------ training
def train_verifier(
    sources: Sequence[Any],
    render,
    tasks: Sequence[str],
    steps: int = 1500,
    batch: int = 64,
    lr: float = 2e-3,
    seed: int = 0,
    device: str = "cpu",
    progress: bool | None = None,
    crop: int = CROP,
    bank: int = 2000,
    widths: Sequence[int] = (32, 48, 64, 96),
    context: float = CONTEXT,
) -> tuple[VerifierModel, dict[str, Any]]:
    """Train a verifier on crop sources.

    Parameters
    ----------
    sources : sequence of objects with ``label`` (0 or 1), ``task``, ``instance``
        (:class:`taskverify.synth.verdicts.CropSource`).
    render : callable ``(source, rng) -> (S, S, 3) uint8``
        Draws one augmented crop (:meth:`taskverify.synth.verdicts.CropRenderer.render`).
    tasks : task names, the network's outputs in this order.
    steps, batch, lr : the AdamW schedule (cosine decay to 5 % of ``lr``); each batch
        holds done and not-done crops of one task in equal numbers.
    seed : int
    crop : int
        The crops' side (what ``render`` draws), a multiple of 16.
    bank : int
        Crops rendered per task and label before training, drawn from at every step.
    widths : four ints
        The network's channels (:class:`SuccessVerifier`).
    context : float
        The windows' size relative to the target box (what the sources were made with);
        saved with the model, so that the estimator crops alike.

    Returns
    -------
    (VerifierModel, stats)
        ``stats``: ``seconds``, ``steps``, ``loss`` (the mean of the last 100 steps),
        ``sources``: per task, how many of each kind.
    """
    import time

    t0 = time.perf_counter()
    tasks = list(tasks)
    torch.manual_seed(seed)
    rng = np.random.default_rng([seed, 4242])
    pools: dict[tuple[int, int], list] = {}
    for s in sources:
        pools.setdefault((tasks.index(s.task), int(s.label)), []).append(s)
    usable = sorted({t for t, _ in pools if (t, 0) in pools and (t, 1) in pools})
    if not usable:
        raise InputError(None, "no task has both done and not-done crops to learn from")
    net = SuccessVerifier(tasks, crop=crop, widths=widths).to(device)
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda k: 0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(k, steps) / steps))
    )
    losses: list[float] = []
    from tqdm import tqdm

    show = progress if progress is not None else sys.stderr.isatty()
    bar = tqdm(total=steps, desc="train verifier", unit="step", disable=not show)
    # A bank of rendered crops per task and label, drawn from at every step: rendering
    # (pastes, photometric noise) costs as much as a training step, and each crop is seen
    # a few times, mirrored at random.
    banks = {
        key: np.stack([render(pool[i], rng) for i in rng.integers(len(pool), size=bank)])
        for key, pool in sorted(pools.items())
        if key[0] in usable
    }
    net.train()
    half = batch // 2
    for _ in range(steps):
        t = usable[int(rng.integers(len(usable)))]
        crops = np.concatenate(
            [banks[(t, lab)][rng.integers(len(banks[(t, lab)]), size=half)] for lab in (0, 1)]
        )
        flip = rng.random(len(crops)) < 0.5
        crops[flip] = crops[flip, :, ::-1]
        x = to_tensor(crops).to(device)
        y = torch.tensor([0.0] * half + [1.0] * half, device=device)
        idx = torch.full((2 * half,), t, dtype=torch.long, device=device)
        loss = nn.functional.binary_cross_entropy_with_logits(net(x, idx), y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        losses.append(float(loss.detach()))
        bar.update(1)
    bar.close()
    model = VerifierModel(net, context=context, device=device)
    counts: dict[str, dict[str, int]] = {}
    for s in sources:
        c = counts.setdefault(s.task, {})
        c[s.kind] = c.get(s.kind, 0) + 1
    stats = {
        "seconds": time.perf_counter() - t0,
        "steps": steps,
        "loss": float(np.mean(losses[-100:])) if losses else None,
        "sources": counts,
    }
    return model, stats
