"""Runtime task status estimation (the trained detector + regressor + ProMP)."""

from taskverify.models.bundle import read_manifest, write_bundle
from taskverify.status.estimator import TaskStatusEstimator

__all__ = ["TaskStatusEstimator", "read_manifest", "write_bundle"]
