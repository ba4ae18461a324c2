"""Synthetic training images composited around the demonstrated trajectories."""

from taskverify.synth.compose import BLENDS, Cutout, mask_box, paste, paste_matrix
from taskverify.synth.generator import Sample, SynthGenerator
from taskverify.synth.sources import PoseTrack, TaskSources, load_task_sources
from taskverify.synth.writer import build_generator, generate_dataset, preview_sheet

__all__ = [
    "BLENDS",
    "Cutout",
    "PoseTrack",
    "Sample",
    "SynthGenerator",
    "TaskSources",
    "build_generator",
    "generate_dataset",
    "load_task_sources",
    "mask_box",
    "paste",
    "paste_matrix",
    "preview_sheet",
]
