"""Shared fixtures: a tiny toy COCO set (80 x 64 images) and a tiny training config."""

import pytest

from taskverify.config import TrainConfig
from taskverify.models.toy import write_toy_coco


@pytest.fixture(scope="session")
def toy_coco(tmp_path_factory):
    """12 toy images of 80 x 64 pixels, objects 12-30 px long, as COCO + JPEG files."""
    folder = tmp_path_factory.mktemp("toy")
    return write_toy_coco(folder, 12, seed=5, width=80, height=64, length_range=(12.0, 30.0))


@pytest.fixture
def tiny_cfg():
    """Training settings sized for the tests: full 80 x 64 resolution, a few steps."""
    return TrainConfig(
        detector_min_size=64,
        detector_max_size=80,
        detector_iterations=4,
        detector_batch=2,
        detector_lr=0.01,
        detector_warmup=2,
        detector_rois_per_image=32,
        detector_rpn_pre_nms=200,
        detector_rpn_post_nms=100,
        regressor_crop=32,
        regressor_iterations=4,
        regressor_batch=4,
        regressor_warmup=2,
        val_fraction=0.25,
        val_every=2,
        val_images=3,
        checkpoint_every=2,
        threads=1,
        device="cpu",
    )
