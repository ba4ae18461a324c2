"""The success verifier's training from a workspace: its crop sources built from the
extraction outputs, the training (:func:`taskverify.models.verifier.train_verifier`) and
the model folder swapped in whole."""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path

from taskverify.config import Config
from taskverify.dataset import Workspace
from taskverify.tasks import TaskSpec


def train_success_verifier(
    ws: Workspace, specs: Sequence[TaskSpec], cfg: Config, folder: Path, progress=None
) -> dict:
    """Build the verifier's crop sources from the workspace, train it and save it to
    ``folder`` (see :mod:`taskverify.models.verifier`, :mod:`taskverify.synth.verdicts`).

    ``cfg.train``'s ``verifier_*`` fields size the training, ``cfg.seed`` seeds it. The
    model is written beside ``folder`` and swapped in whole, so a run killed part-way
    keeps the old one. Returns the training's statistics (what
    :func:`~taskverify.models.verifier.train_verifier` returns).
    """
    from taskverify.models.train import resolve_device, torch_settings
    from taskverify.models.verifier import train_verifier as _train_verifier
    from taskverify.synth.sources import load_task_sources
    from taskverify.synth.verdicts import CropRenderer, crop_sources

    tc = cfg.train
    sources = []
    for spec in specs:
        sources += crop_sources(ws, spec, load_task_sources(ws, spec), tc.verifier_context)
    renderer = CropRenderer({s.name: s for s in specs}, seed=cfg.seed)
    device = str(resolve_device(tc.device))
    with torch_settings(tc.threads, deterministic=device == "cpu"):
        model, stats = _train_verifier(
            sources,
            renderer.render,
            [s.name for s in specs],
            steps=tc.verifier_steps,
            batch=tc.verifier_batch,
            lr=tc.verifier_lr,
            seed=cfg.seed,
            device=device,
            progress=progress,
            bank=tc.verifier_bank,
            widths=tc.verifier_widths,
            context=tc.verifier_context,
        )
    model.net.to("cpu")
    # written beside the old one and swapped in whole: a run killed here keeps the old
    partial = folder.with_name(folder.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    model.save(partial, extra={"seed": cfg.seed, "stats": stats})
    old = folder.with_name(folder.name + ".old")
    shutil.rmtree(old, ignore_errors=True)
    if folder.exists():
        folder.rename(old)
    partial.rename(folder)
    shutil.rmtree(old, ignore_errors=True)
    return stats
